//! Pinhole camera (Eq. 2.1-2.6, 2.20), the interaction matrix of image points (Eq. 2.19) and its
//! depth-ratio form (Eq. 3.25-3.27), and a thresholded pseudo-inverse.
//!
//! Convention: positive focal lengths, camera x right, y down, z forward; pixel u right, v down.
//! The thesis's `alpha_u = -lambda K_u < 0` (Eq. 2.2-2.5) flips the image axes; vservo uses the
//! positive form of Eq. 2.19 everywhere.

use nalgebra::{DMatrix, Matrix3, Point2, Point3, Vector3};

/// Intrinsic parameters `C` (Eq. 2.5) in pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Intrinsics {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
}

impl Intrinsics {
    /// `C` of Eq. 2.5.
    pub fn matrix(&self) -> Matrix3<f64> {
        Matrix3::new(self.fx, 0.0, self.cx, 0.0, self.fy, self.cy, 0.0, 0.0, 1.0)
    }

    /// `C^-1`.
    pub fn inverse_matrix(&self) -> Matrix3<f64> {
        Matrix3::new(
            1.0 / self.fx,
            0.0,
            -self.cx / self.fx,
            0.0,
            1.0 / self.fy,
            -self.cy / self.fy,
            0.0,
            0.0,
            1.0,
        )
    }

    /// Every parameter times `(1 + e)`: the scenario's `intrinsics_error`.
    pub fn scaled(&self, e: f64) -> Intrinsics {
        Intrinsics {
            fx: self.fx * (1.0 + e),
            fy: self.fy * (1.0 + e),
            cx: self.cx * (1.0 + e),
            cy: self.cy * (1.0 + e),
        }
    }

    /// Each parameter times its own `(1 + delta_i)` (order fx, fy, cx, cy).
    pub fn scaled_each(&self, delta: [f64; 4]) -> Intrinsics {
        Intrinsics {
            fx: self.fx * (1.0 + delta[0]),
            fy: self.fy * (1.0 + delta[1]),
            cx: self.cx * (1.0 + delta[2]),
            cy: self.cy * (1.0 + delta[3]),
        }
    }

    /// Normalised coordinates `(x, y)` of a pixel (Eq. 2.20).
    pub fn normalize(&self, p: &Point2<f64>) -> Point2<f64> {
        Point2::new((p.x - self.cx) / self.fx, (p.y - self.cy) / self.fy)
    }

    /// Pixel of normalised coordinates (Eq. 2.6, `p = C m`).
    pub fn denormalize(&self, m: &Point2<f64>) -> Point2<f64> {
        Point2::new(self.fx * m.x + self.cx, self.fy * m.y + self.cy)
    }

    /// Pixel of a camera-frame point `M` (Eq. 2.1-2.6, `p = C M / Z`). No test of the sign of `Z`:
    /// the callers decide what a point behind the camera means.
    pub fn project(&self, p_c: &Point3<f64>) -> Point2<f64> {
        self.denormalize(&Point2::new(p_c.x / p_c.z, p_c.y / p_c.z))
    }

    /// Back-projection ray direction of a pixel, `m = C^-1 p` in homogeneous form (unnormalised,
    /// z = 1; Eq. 2.6, 2.20).
    pub fn ray(&self, p: &Point2<f64>) -> Vector3<f64> {
        let m = self.normalize(p);
        Vector3::new(m.x, m.y, 1.0)
    }
}

/// The set of intrinsics a relative uncertainty `u` allows around an estimate `C^`: every
/// parameter independently in `[(1 - u) p^, (1 + u) p^]`, i.e. `p = p^ (1 + delta)` with
/// `delta` in `[-u, u]^4` (order fx, fy, cx, cy). The scenario's `intrinsics_error = e` puts the
/// truth at `delta = 1 / (1 + e) - 1` for every parameter: inside the set when `u >= e / (1 + e)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IntrinsicsBox {
    pub estimate: Intrinsics,
    /// `u`, in `[0, 1)`.
    pub relative: f64,
}

impl IntrinsicsBox {
    /// The intrinsics at `delta` (fx, fy, cx, cy), each relative to the estimate.
    pub fn at(&self, delta: [f64; 4]) -> Intrinsics {
        self.estimate.scaled_each(delta)
    }

    /// The 16 corners (`delta_i = +-u`); empty when `u = 0` (the set is the estimate).
    pub fn corners(&self) -> Vec<Intrinsics> {
        if !(self.relative > 0.0) {
            return Vec::new();
        }
        let u = self.relative;
        (0..16u32)
            .map(|bits| {
                self.at(std::array::from_fn(
                    |i| if bits >> i & 1 == 1 { u } else { -u },
                ))
            })
            .collect()
    }
}

/// Distance (px) of a pixel inside the border of a `width_px x height_px` image: positive
/// inside, negative outside. The image spans `[0, width] x [0, height]`. The one definition of
/// the field-of-view margin (camera, controller, planner, run summary).
pub fn border_margin(p: &Point2<f64>, width_px: f64, height_px: f64) -> f64 {
    p.x.min(width_px - p.x).min(p.y).min(height_px - p.y)
}

/// A camera: intrinsics and image size.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Camera {
    pub intrinsics: Intrinsics,
    pub width_px: u32,
    pub height_px: u32,
}

impl Camera {
    /// The pixel and the depth `Z` of a point given in the camera frame (Eq. 2.1-2.4).
    /// `None` when the point is not in front of the camera (`Z <= 1e-9`).
    pub fn project(&self, p_c: &Point3<f64>) -> Option<(Point2<f64>, f64)> {
        if p_c.z <= 1e-9 {
            return None;
        }
        Some((self.intrinsics.project(p_c), p_c.z))
    }

    /// Distance (px) of a pixel inside the image border: positive inside, negative outside.
    /// The image spans `[0, width] x [0, height]`.
    pub fn border_margin(&self, p: &Point2<f64>) -> f64 {
        border_margin(p, f64::from(self.width_px), f64::from(self.height_px))
    }

    /// True when the pixel is inside the image by at least `margin_px`.
    pub fn in_image(&self, p: &Point2<f64>, margin_px: f64) -> bool {
        self.border_margin(p) >= margin_px
    }

    /// Back-projection ray direction (unnormalised, z = 1) of a pixel.
    pub fn ray(&self, p: &Point2<f64>) -> Vector3<f64> {
        self.intrinsics.ray(p)
    }
}

/// The `2n x 6` interaction matrix of `n` image points in pixels (Eq. 2.19):
/// `diag(fx, fy) [-1/Z 0 x/Z xy -(1+x^2) y; 0 -1/Z y/Z 1+y^2 -xy -x]` per point, with `x, y` from
/// Eq. 2.20. `s_dot = L [v; w]` for the camera twist in the camera frame.
pub fn interaction_matrix(k: &Intrinsics, pixels: &[Point2<f64>], depths: &[f64]) -> DMatrix<f64> {
    assert_eq!(pixels.len(), depths.len(), "one depth per point");
    let mut l = DMatrix::zeros(2 * pixels.len(), 6);
    for (j, (p, &z)) in pixels.iter().zip(depths).enumerate() {
        let m = k.normalize(p);
        let (x, y) = (m.x, m.y);
        let inv_z = 1.0 / z;
        let row_u = [-inv_z, 0.0, x * inv_z, x * y, -(1.0 + x * x), y];
        let row_v = [0.0, -inv_z, y * inv_z, 1.0 + y * y, -x * y, -x];
        for c in 0..6 {
            l[(2 * j, c)] = k.fx * row_u[c];
            l[(2 * j + 1, c)] = k.fy * row_v[c];
        }
    }
    l
}

/// The interaction matrix in its depth-ratio form (Eq. 3.25-3.27):
/// `diag(fx, fy) [A(s, rho) / d* | B(s)]` with `rho_j = Z_j / d*`. It equals
/// [`interaction_matrix`] with `Z_j = rho_j d*`.
pub fn interaction_matrix_rho(
    k: &Intrinsics,
    pixels: &[Point2<f64>],
    rho: &[f64],
    d_star: f64,
) -> DMatrix<f64> {
    assert_eq!(pixels.len(), rho.len(), "one depth ratio per point");
    let mut l = DMatrix::zeros(2 * pixels.len(), 6);
    for (j, (p, &r)) in pixels.iter().zip(rho).enumerate() {
        let m = k.normalize(p);
        let (x, y) = (m.x, m.y);
        // Eq. 3.26: A, scaled by 1/d*
        let a_u = [-1.0 / r, 0.0, x / r];
        let a_v = [0.0, -1.0 / r, y / r];
        // Eq. 3.27: B
        let b_u = [x * y, -(1.0 + x * x), y];
        let b_v = [1.0 + y * y, -x * y, -x];
        for c in 0..3 {
            l[(2 * j, c)] = k.fx * a_u[c] / d_star;
            l[(2 * j + 1, c)] = k.fy * a_v[c] / d_star;
            l[(2 * j, c + 3)] = k.fx * b_u[c];
            l[(2 * j + 1, c + 3)] = k.fy * b_v[c];
        }
    }
    l
}

/// Moore-Penrose pseudo-inverse by SVD, dropping singular values below `rel_threshold` times the
/// largest (ViSP's default is 1e-6).
pub fn pinv(m: &DMatrix<f64>, rel_threshold: f64) -> DMatrix<f64> {
    let Ok(svd) = crate::linalg::svd(m.clone(), true, true) else {
        return crate::linalg::nan_matrix(m.ncols(), m.nrows());
    };
    let smax = svd.singular_values.max();
    let tol = rel_threshold * smax;
    let (Some(u), Some(vt)) = (svd.u, svd.v_t) else {
        return crate::linalg::nan_matrix(m.ncols(), m.nrows());
    };
    let mut s_inv = DMatrix::zeros(vt.nrows(), u.ncols());
    for (i, &s) in svd.singular_values.iter().enumerate() {
        if s > tol && s > 0.0 {
            s_inv[(i, i)] = 1.0 / s;
        }
    }
    vt.transpose() * s_inv * u.transpose()
}
