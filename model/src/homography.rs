//! Planar homography (Sec. 2.1.3): estimation by the normalised DLT, the Euclidean homography
//! (Eq. 2.15), its decomposition into `{R, t/d, n}` (Eq. 2.16) with the disambiguation of
//! NOTES.md, and the scaled partial 3-D reconstruction and image transfer of Sec. 3.2-3.3
//! (Eq. 3.1-3.6).
//!
//! ## Frames and conventions
//! - `F_*` is the desired camera frame, `F_i` the initial one, `F_k` any other (current) camera.
//!   Camera axes as in [`crate::camera`]: x right, y down, z along the optical axis.
//! - `a_t_b` (an `Isometry3`) maps frame-`b` coordinates into frame-`a` coordinates:
//!   `M_a = a_t_b * M_b`. So `iT_* = (iR_*, it_*)` with `M_i = iR_* M_* + it_*`.
//! - The target plane is `n*^T M_* = d*` with a **unit** normal `n*` in `F_*` and `d* > 0`
//!   (`n*` points from the desired camera towards the plane).
//! - `H = iH_* = iR_* + (it_* / d*) n*^T` (Eq. 2.16) maps plane points `M_i = H M_*` (Eq. 2.10),
//!   and normalised image points `alpha m_i = H m_*` (Eq. 2.11).
//! - `G = iG_* = C H C^-1` (Eq. 2.14) maps pixels `alpha p_i = G p_*` (Eq. 3.1): it maps the
//!   **desired** image to the **initial** image, so callers write `estimate(p_star, p_i)`.
//! - Normalised homogeneous coordinates `m = C^-1 p = [x, y, 1]^T` (Eq. 2.20).
//! - The depth ratio is `rho = Z / d*` (Eq. 3.3).
//!
//! ## Notes on the thesis
//! - Eq. 3.2's `r = d_i / d* = det(H)` holds only for `H` normalised to middle singular value 1
//!   with `det > 0` ([`normalize`]); Eq. 3.5 is then `C (kR_i + kt_i n_i^T / d_i) C^-1` with
//!   `n_i = iR_* n*`, `d_i = d* det(H)`, `kt_i` in metres (from kinematics) and `d*` estimated.
//! - Eq. 3.3 (NOTES.md): the translation in the numerator must be divided by `d*`; see
//!   [`depth_ratio`]. Eq. 3.4 (NOTES.md): `kR_i = bR_k^T bR_i`.
//! - Eq. 2.10 writes `M` homogeneous (4-vector) but `H` is 3x3: it acts on `[X Y Z]^T`.
//!   `C^+` in Eq. 2.14-2.15 is the plain inverse `C^-1`.
//! - Every exact decomposition gives the same `H`, so each visible candidate reproduces the
//!   desired image at its own desired pose: the two images alone cannot choose between the two
//!   visible candidates. The choice needs other knowledge: a normal hint ([`closest_normal`]),
//!   reachability of the implied desired pose, or a third view.

use crate::camera::Intrinsics;
use crate::error::ModelError;
use crate::linalg::nearest_rotation;
use nalgebra::{DMatrix, Isometry3, Matrix3, Point2, Point3, Rotation3, Translation3, Vector3};

/// Relative threshold on the singular values below which a configuration is degenerate.
const DEGENERATE_REL: f64 = 1e-9;
/// `H^T H = I` within this (max entry) after normalisation means a pure rotation (NOTES.md).
pub const PURE_ROTATION_TOL: f64 = 1e-3;

fn err(msg: impl Into<String>) -> ModelError {
    ModelError::Homography(msg.into())
}

/// `x > y`, false when either is NaN (reads better negated than `!(x > y)`).
fn above(x: f64, y: f64) -> bool {
    x > y
}

fn all_finite(points: &[Point2<f64>]) -> bool {
    points.iter().all(|p| p.x.is_finite() && p.y.is_finite())
}

/// Hartley's normalisation: the similarity that moves the centroid to the origin and makes the
/// mean distance to it `sqrt(2)`.
fn hartley(points: &[Point2<f64>]) -> Result<Matrix3<f64>, ModelError> {
    let n = points.len() as f64;
    let (sx, sy) = points
        .iter()
        .fold((0.0, 0.0), |(a, b), p| (a + p.x, b + p.y));
    let (cx, cy) = (sx / n, sy / n);
    let mean = points
        .iter()
        .map(|p| ((p.x - cx).powi(2) + (p.y - cy).powi(2)).sqrt())
        .sum::<f64>()
        / n;
    let scale_ref = 1.0 + cx.abs().max(cy.abs());
    if !above(mean, 1e-12 * scale_ref) {
        return Err(err("degenerate configuration: all points coincide"));
    }
    let s = std::f64::consts::SQRT_2 / mean;
    Ok(Matrix3::new(
        s,
        0.0,
        -s * cx,
        0.0,
        s,
        -s * cy,
        0.0,
        0.0,
        1.0,
    ))
}

fn apply(t: &Matrix3<f64>, p: &Point2<f64>) -> Point2<f64> {
    // t is a similarity (last row [0 0 1]).
    Point2::new(
        t[(0, 0)] * p.x + t[(0, 1)] * p.y + t[(0, 2)],
        t[(1, 0)] * p.x + t[(1, 1)] * p.y + t[(1, 2)],
    )
}

/// The projective homography `G` with `to_j ~ G from_j` (Eq. 2.13 / 3.1), by the normalised DLT
/// (Hartley & Zisserman, Alg. 4.2) from `n >= 4` correspondences (least squares for `n > 4`).
///
/// For the thesis's `iG_*` (Eq. 3.1, `alpha p_i = iG_* p_*`) call `estimate(p_star, p_i)`.
///
/// The result has unit Frobenius norm and the sign that makes the scale factors `alpha_j` of
/// Eq. 3.1 positive (for the majority of points, `(G from_j)_z > 0`).
///
/// # Errors
/// [`ModelError::Homography`] when the slices differ in length, hold fewer than 4 points, hold a
/// non-finite coordinate, or the configuration is degenerate: coincident points, all points on
/// one line, or three of four on one line (the DLT's null space is not one-dimensional, or its
/// solution is a singular matrix).
pub fn estimate(from: &[Point2<f64>], to: &[Point2<f64>]) -> Result<Matrix3<f64>, ModelError> {
    if from.len() != to.len() {
        return Err(err(format!(
            "{} points in one image but {} in the other",
            from.len(),
            to.len()
        )));
    }
    if from.len() < 4 {
        return Err(err(format!(
            "need at least 4 correspondences, got {}",
            from.len()
        )));
    }
    if !all_finite(from) || !all_finite(to) {
        return Err(err("non-finite pixel coordinate"));
    }
    let t_from = hartley(from)?;
    let t_to = hartley(to)?;

    // Design matrix of `x' x (Gn x) = 0`, two rows per point, padded with zero rows to at least 9
    // rows: nalgebra's SVD of a wide matrix is thin and would drop the null vector.
    let n = from.len();
    let mut a = DMatrix::<f64>::zeros((2 * n).max(9), 9);
    for (j, (pf, pt)) in from.iter().zip(to).enumerate() {
        let x = apply(&t_from, pf);
        let xp = apply(&t_to, pt);
        let r0 = [
            0.0,
            0.0,
            0.0,
            -x.x,
            -x.y,
            -1.0,
            xp.y * x.x,
            xp.y * x.y,
            xp.y,
        ];
        let r1 = [
            x.x,
            x.y,
            1.0,
            0.0,
            0.0,
            0.0,
            -xp.x * x.x,
            -xp.x * x.y,
            -xp.x,
        ];
        for c in 0..9 {
            a[(2 * j, c)] = r0[c];
            a[(2 * j + 1, c)] = r1[c];
        }
    }
    let svd = crate::linalg::svd(a, false, true)
        .map_err(|e| err(format!("SVD of the DLT system: {e}")))?;
    let s = &svd.singular_values; // sorted, descending
    if !above(s[7], DEGENERATE_REL * s[0]) {
        return Err(err(
            "degenerate configuration: the DLT has no unique solution (collinear points)",
        ));
    }
    let vt = svd.v_t.as_ref().ok_or_else(|| err("SVD without V"))?;
    let h = vt.row(8);
    let gn = Matrix3::new(h[0], h[1], h[2], h[3], h[4], h[5], h[6], h[7], h[8]);
    let sg = gn.singular_values(); // sorted, descending
    if !above(sg[2], DEGENERATE_REL * sg[0]) {
        return Err(err(
            "degenerate configuration: the best fit is a singular matrix (three or more \
             points collinear in one image)",
        ));
    }
    let t_to_inv = t_to
        .try_inverse()
        .ok_or_else(|| err("singular normalisation"))?;
    let mut g = t_to_inv * gn * t_from;
    let norm = g.norm();
    if !above(norm, 0.0) || !norm.is_finite() {
        return Err(err("non-finite homography"));
    }
    g /= norm;
    let votes: i64 = from
        .iter()
        .map(|p| {
            let z = g[(2, 0)] * p.x + g[(2, 1)] * p.y + g[(2, 2)];
            if z >= 0.0 {
                1
            } else {
                -1
            }
        })
        .sum();
    if votes < 0 {
        g = -g;
    }
    Ok(g)
}

/// The Euclidean homography `H = C^-1 G C` (Eq. 2.15) of a projective homography `G`
/// (Eq. 2.14). Its scale is that of `G`; [`decompose`] normalises it.
pub fn euclidean(g: &Matrix3<f64>, k: &Intrinsics) -> Matrix3<f64> {
    k.inverse_matrix() * g * k.matrix()
}

/// `H` normalised to middle singular value 1 and `det(H) > 0`, so that `det(H) = d_i / d*`
/// (Eq. 3.2, both cameras on the same side of the plane). `None` for non-finite or rank < 2
/// input.
pub fn normalize(h: &Matrix3<f64>) -> Option<Matrix3<f64>> {
    if !h.iter().all(|v| v.is_finite()) {
        return None;
    }
    let s = h.singular_values();
    if !above(s[1], DEGENERATE_REL * s[0]) {
        return None;
    }
    let mut hn = h / s[1];
    if hn.determinant() < 0.0 {
        hn = -hn;
    }
    Some(hn)
}

/// One solution `{R, t/d, n}` of `H = R + (t/d) n^T` (Eq. 2.16).
///
/// - `r = iR_*`: rotation taking desired-frame coordinates into initial-frame coordinates,
///   `M_i = iR_* M_* + it_*`.
/// - `t_over_d = it_* / d*`: translation of that map, in `F_i`, divided by `d*` (dimensionless).
/// - `n = n*`: unit plane normal in `F_*`, with `n*^T M_* = d* > 0`.
///
/// A pure rotation (see [`decompose`]) is stored with `t_over_d = 0` exactly and `n = +z` of the
/// desired camera, a placeholder: the images carry no information on the plane then.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Candidate {
    pub r: Rotation3<f64>,
    pub t_over_d: Vector3<f64>,
    pub n: Vector3<f64>,
}

impl Candidate {
    /// True for the pure-rotation candidate of [`decompose`] (`t/d = 0` exactly): its `n` is a
    /// placeholder.
    pub fn is_rotation_only(&self) -> bool {
        self.t_over_d == Vector3::zeros()
    }

    /// The Euclidean homography `R + (t/d) n^T` of this candidate (Eq. 2.16).
    pub fn homography(&self) -> Matrix3<f64> {
        self.r.matrix() + self.t_over_d * self.n.transpose()
    }

    /// `d_i / d* = 1 + n_i . (it_* / d*)` with `n_i = iR_* n*` (Eq. 3.2: it equals `det(H)`).
    pub fn distance_ratio(&self) -> f64 {
        1.0 + (self.r * self.n).dot(&self.t_over_d)
    }
}

/// Every decomposition `{R, t/d, n}` of a Euclidean homography (Eq. 2.16).
///
/// `h` may have any scale and sign: it is first normalised ([`normalize`]) to middle singular
/// value 1 and `det > 0`, which assumes both cameras on the same side of the plane (true for an
/// opaque target seen in both images; Eq. 3.2 needs `det(H) = d_i / d* > 0`).
///
/// Method: the SVD construction of Faugeras & Lustman / Zhang (Ma, Soatto, Kosecka & Sastry,
/// *An Invitation to 3-D Vision*, Sec. 5.3.3), equivalent to Malis & Vargas 2007. With
/// `H^T H = V diag(s1^2, 1, s3^2) V^T` it returns `{R1, T1, N1}`, `{R2, T2, N2}`,
/// `{R1, -T1, -N1}`, `{R2, -T2, -N2}`: always 4 candidates outside the pure-rotation case. When
/// `t` is along `R n` (`s1 = 1` or `s3 = 1`) the first two pairs coincide; near that case the
/// decomposition is intrinsically ill-conditioned (a square-root branch point: a perturbation
/// `e` of `H` moves the solutions by about `sqrt(e)`). Use [`visible_candidates`] and
/// [`closest_normal`] to choose.
///
/// Pure rotation (`H^T H = I` within [`PURE_ROTATION_TOL`], max entry, after normalisation): one
/// candidate, `R` = the rotation nearest `H`, `t/d = 0`, `n = [0, 0, 1]` (a placeholder; the
/// normal is not observable, see [`Candidate::is_rotation_only`]).
///
/// Empty for non-finite input or `rank(h) < 2`.
pub fn decompose(h: &Matrix3<f64>) -> Vec<Candidate> {
    let Some(hn) = normalize(h) else {
        return Vec::new();
    };
    let Ok(svd) = crate::linalg::svd(hn, false, true) else {
        return Vec::new();
    }; // sorted, descending
    let s = svd.singular_values;
    let Some(vt) = svd.v_t else {
        return Vec::new();
    };
    let s1sq = (s[0] / s[1]).powi(2);
    let s3sq = (s[2] / s[1]).powi(2);
    let hth = hn.transpose() * hn - Matrix3::identity();
    if hth.amax() < PURE_ROTATION_TOL {
        let Some(r) = nearest_rotation(&hn) else {
            return Vec::new();
        };
        return vec![Candidate {
            r,
            t_over_d: Vector3::zeros(),
            n: Vector3::z(),
        }];
    }
    let v1: Vector3<f64> = vt.row(0).transpose();
    let v2: Vector3<f64> = vt.row(1).transpose();
    let v3: Vector3<f64> = vt.row(2).transpose();
    let a = (1.0 - s3sq).max(0.0).sqrt();
    let b = (s1sq - 1.0).max(0.0).sqrt();
    let c = (s1sq - s3sq).sqrt();
    let mut out = Vec::with_capacity(4);
    for u in [(a * v1 + b * v3) / c, (a * v1 - b * v3) / c] {
        let n = v2.cross(&u).normalize();
        let hv2 = hn * v2;
        let hu = hn * u;
        let uu = Matrix3::from_columns(&[v2, u, n]);
        let ww = Matrix3::from_columns(&[hv2, hu, hv2.cross(&hu)]);
        let Some(r) = nearest_rotation(&(ww * uu.transpose())) else {
            return Vec::new();
        };
        let t = (hn - r.matrix()) * n;
        for sign in [1.0, -1.0] {
            out.push(Candidate {
                r,
                t_over_d: sign * t,
                n: sign * n,
            });
        }
    }
    out
}

/// The candidates that put every reference point in front of both cameras.
///
/// `m_star[j]` and `m_i[j]` are the normalised homogeneous coordinates `C^-1 p` of point `j` in
/// the desired and the initial image. With `d* > 0`, `Z_* = d* / (n* . m_*)` and
/// `Z_i = d_i / (n_i . m_i)`, `d_i = d* (1 + n_i . t/d)`, `n_i = R n*`: a candidate is kept when
/// `n* . m_*_j > 0`, `n_i . m_i_j > 0` for every `j` and `1 + n_i . t/d > 0`. Of the 4 candidates
/// of [`decompose`], at most 2 remain.
///
/// A pure-rotation candidate ([`Candidate::is_rotation_only`]) is kept when every ray agrees in
/// direction, `m_i_j . (R m_*_j) > 0`.
///
/// Empty when the slices differ in length or are empty (nothing can be verified).
pub fn visible_candidates(
    cands: &[Candidate],
    m_star: &[Vector3<f64>],
    m_i: &[Vector3<f64>],
) -> Vec<Candidate> {
    if m_star.len() != m_i.len() || m_star.is_empty() {
        return Vec::new();
    }
    cands
        .iter()
        .filter(|c| {
            if c.is_rotation_only() {
                return m_star
                    .iter()
                    .zip(m_i)
                    .all(|(ms, mi)| mi.dot(&(c.r * ms)) > 0.0);
            }
            let n_i = c.r * c.n;
            c.distance_ratio() > 0.0
                && m_star.iter().all(|m| c.n.dot(m) > 0.0)
                && m_i.iter().all(|m| n_i.dot(m) > 0.0)
        })
        .copied()
        .collect()
}

/// The decompositions of the homography between two images of the plane, kept when they put
/// every point in front of both cameras (Sec. 3.2): `G = estimate(s*, s)` (Eq. 3.1), the
/// Euclidean `H = C^-1 G C` (Eq. 2.15) with the (estimated) intrinsics `k`, [`decompose`], and
/// [`visible_candidates`] on the rays `C^-1 p`. The planner (initial image) and the controller
/// (current image) both start here. Returns the visible candidates and how many decompositions
/// there were.
///
/// # Errors
/// [`ModelError::Homography`] from [`estimate`].
pub fn visible_decompositions(
    k: &Intrinsics,
    desired_px: &[Point2<f64>],
    current_px: &[Point2<f64>],
) -> Result<(Vec<Candidate>, usize), ModelError> {
    let g = estimate(desired_px, current_px)?;
    let h = euclidean(&g, k);
    let cands = decompose(&h);
    let m_star: Vec<Vector3<f64>> = desired_px.iter().map(|p| k.ray(p)).collect();
    let m_cur: Vec<Vector3<f64>> = current_px.iter().map(|p| k.ray(p)).collect();
    Ok((visible_candidates(&cands, &m_star, &m_cur), cands.len()))
}

/// The candidate whose normal `n*` is closest in angle to `hint` (an expected normal in the
/// desired frame `F_*`, any length). A pure-rotation candidate is returned with `n` replaced by
/// the unit hint: its normal is not observable, and with `t/d = 0` any `n` gives the same `H`.
///
/// `None` when `cands` is empty or `hint` is zero or not finite.
pub fn closest_normal(cands: &[Candidate], hint: &Vector3<f64>) -> Option<Candidate> {
    let norm = hint.norm();
    if !above(norm, 0.0) || !norm.is_finite() {
        return None;
    }
    let h = hint / norm;
    let best = cands
        .iter()
        .filter(|c| c.n.iter().all(|v| v.is_finite()))
        .max_by(|a, b| a.n.dot(&h).total_cmp(&b.n.dot(&h)))?;
    let mut best = *best;
    if best.is_rotation_only() {
        best.n = h;
    }
    Some(best)
}

/// Depth ratio `rho_k = Z_k / d*` of a point on the plane (Eq. 3.3, corrected as in NOTES.md:
/// the translation is divided by `d*`):
/// `rho_k = (1 + n_k . (kt_* / d*)) / (n_k . m_k)`.
///
/// - `m_k`: normalised homogeneous coordinates `[x, y, 1]` of the point in `F_k`;
/// - `n_k = kR_i iR_* n*`: the unit plane normal in `F_k`;
/// - `k_t_star_over_d = (kR_i it_* + kt_i) / d*`: the translation of `kT_*`, in `F_k`, over `d*`.
///
/// The numerator is `d_k / d*`. Not finite when `n_k . m_k = 0` (the ray is parallel to the
/// plane); negative when the plane point is behind the camera.
pub fn depth_ratio(m_k: &Vector3<f64>, n_k: &Vector3<f64>, k_t_star_over_d: &Vector3<f64>) -> f64 {
    (1.0 + n_k.dot(k_t_star_over_d)) / n_k.dot(m_k)
}

/// Transfer of a pixel through a projective homography (Eq. 3.6): `alpha p_k = kG_i p_i`.
/// Returns `p_k` and `alpha`; `alpha <= 0` means the point is behind the camera `k` (or at
/// infinity) and `p_k` is then meaningless.
pub fn transfer(g: &Matrix3<f64>, p: &Point2<f64>) -> (Point2<f64>, f64) {
    let q = g * Vector3::new(p.x, p.y, 1.0);
    (Point2::new(q.x / q.z, q.y / q.z), q.z)
}

/// The scaled partial 3-D reconstruction of Sec. 3.2: the target plane and points in the initial
/// camera frame `F_i`, from one decomposition candidate, the estimated `d*` (m), the estimated
/// intrinsics and the initial pixels `p_i`.
///
/// Everything is metric only up to the error of `d*`: distances scale with it, depth ratios
/// `rho = Z / d*` seen from poses that also scale with it do not.
#[derive(Debug, Clone, PartialEq)]
pub struct Reconstruction {
    /// `iR_*`.
    r: Rotation3<f64>,
    /// `it_* = (t/d) d*`, in `F_i` (m).
    t: Vector3<f64>,
    /// Unit plane normal in `F_i`: `n_i = iR_* n*`.
    n_i: Vector3<f64>,
    /// Plane distance from the initial camera: `d_i = d* (1 + n_i . t/d)` (m).
    d_i: f64,
    /// Estimated `d*` (m).
    d_star: f64,
    /// Target points in `F_i`: `M_i = d_i m_i / (n_i . m_i)` (m).
    points_i: Vec<Point3<f64>>,
    /// Estimated intrinsics.
    k: Intrinsics,
}

impl Reconstruction {
    /// Builds the reconstruction (Eq. 3.2: `n_i = iR_* n*`, `d_i = d* det(H) =
    /// d* (1 + n_i . t/d)`; points `M_i = d_i m_i / (n_i . m_i)` with `m_i = C^-1 p_i`).
    ///
    /// A pure-rotation candidate uses its `n` as given (the placeholder `+z` of [`decompose`]
    /// or the hint put there by [`closest_normal`]).
    ///
    /// # Errors
    /// [`ModelError::Homography`] when `d_star` is not a positive finite number, the candidate or
    /// a pixel is not finite, the plane is behind the initial camera (`d_i <= 0`), or a pixel's
    /// ray does not meet the plane in front of the initial camera (`n_i . m_i <= 0`).
    pub fn new(
        cand: &Candidate,
        d_star: f64,
        k: &Intrinsics,
        p_i: &[Point2<f64>],
    ) -> Result<Self, ModelError> {
        if !above(d_star, 0.0) || !d_star.is_finite() {
            return Err(err(format!("d* must be positive and finite, got {d_star}")));
        }
        let finite = cand.r.matrix().iter().all(|v| v.is_finite())
            && cand.t_over_d.iter().all(|v| v.is_finite())
            && cand.n.iter().all(|v| v.is_finite());
        if !finite || !above(cand.n.norm(), 0.0) {
            return Err(err("candidate is not finite or has a zero normal"));
        }
        if !all_finite(p_i) {
            return Err(err("non-finite pixel coordinate"));
        }
        let n_star = cand.n.normalize();
        let n_i = cand.r * n_star; // Eq. 3.2: n_i = iR_* n*
        let d_i = d_star * (1.0 + n_i.dot(&cand.t_over_d)); // d_i = d* det(H)
        if !above(d_i, 0.0) {
            return Err(err(
                "the plane is not in front of the initial camera (d_i <= 0)",
            ));
        }
        let mut points_i = Vec::with_capacity(p_i.len());
        for (j, p) in p_i.iter().enumerate() {
            let m = k.ray(p);
            let den = n_i.dot(&m);
            if !above(den, 0.0) {
                return Err(err(format!(
                    "the ray of point {j} does not meet the plane in front of the initial camera"
                )));
            }
            points_i.push(Point3::from(m * (d_i / den)));
        }
        Ok(Self {
            r: cand.r,
            t: cand.t_over_d * d_star,
            n_i,
            d_i,
            d_star,
            points_i,
            k: *k,
        })
    }

    /// `iT_*`: maps desired-frame coordinates into initial-frame coordinates; translation
    /// `it_* = (t/d) d*` (m).
    pub fn desired_pose_in_initial(&self) -> Isometry3<f64> {
        Isometry3::from_parts(
            Translation3::from(self.t),
            nalgebra::UnitQuaternion::from_rotation_matrix(&self.r),
        )
    }

    /// The plane in `F_i`: unit normal `n_i` and distance `d_i` (m), `n_i^T M_i = d_i`.
    pub fn plane_initial(&self) -> (Vector3<f64>, f64) {
        (self.n_i, self.d_i)
    }

    /// The plane in `F_k` for a camera with `M_k = k_t_i * M_i`: `n_k = kR_i n_i`,
    /// `d_k = d_i + n_k . kt_i` (m). `d_k <= 0`: camera `k` is behind the plane.
    pub fn plane_at(&self, k_t_i: &Isometry3<f64>) -> (Vector3<f64>, f64) {
        let n_k = k_t_i.rotation * self.n_i;
        (n_k, self.d_i + n_k.dot(&k_t_i.translation.vector))
    }

    /// The estimated `d*` (m) this reconstruction was built with.
    pub fn d_star(&self) -> f64 {
        self.d_star
    }

    /// The intrinsics this reconstruction was built with (also used by [`Self::image_at`]).
    pub fn intrinsics(&self) -> &Intrinsics {
        &self.k
    }

    /// The target points in `F_i` (m), in the order of `p_i`.
    pub fn points_initial(&self) -> &[Point3<f64>] {
        &self.points_i
    }

    /// Depth ratios `rho_i = Z_i / d*` of the points in the initial image.
    pub fn depth_ratios_initial(&self) -> Vec<f64> {
        self.points_i.iter().map(|m| m.z / self.d_star).collect()
    }

    /// Pixel and depth ratio `rho = Z_k / d*` of every point seen from a camera `k` with
    /// `M_k = k_t_i * M_i` (Eq. 3.6 and 3.3), with the reconstruction's intrinsics.
    ///
    /// With `k_t_i = identity` this gives back `p_i`; with `k_t_i = iT_*^-1` the desired image
    /// and its depth ratios `Z_* / d*`. A point with `rho <= 0` is behind camera `k` (its pixel,
    /// `C M_k / Z_k`, is then meaningless and may be infinite).
    pub fn image_at(&self, k_t_i: &Isometry3<f64>) -> Vec<(Point2<f64>, f64)> {
        self.points_i
            .iter()
            .map(|m| {
                let mk = k_t_i * m;
                let px = self.k.project(&mk);
                (px, mk.z / self.d_star)
            })
            .collect()
    }

    /// The Euclidean homography `kH_i = kR_i + kt_i n_i^T / d_i` (Eq. 3.2, where
    /// `n_i = iR_* n*` and `d_i = d* det(iH_*)`): `M_k = kH_i M_i` for plane points.
    pub fn euclidean_homography_at(&self, k_t_i: &Isometry3<f64>) -> Matrix3<f64> {
        k_t_i.rotation.to_rotation_matrix().into_inner()
            + k_t_i.translation.vector * self.n_i.transpose() / self.d_i
    }

    /// The projective homography `kG_i = C (kR_i + kt_i n_i^T / d_i) C^-1` (Eq. 3.5), with
    /// `k_t_i` mapping `F_i` into `F_k` (Eq. 3.4 corrected: `kR_i = bR_k^T bR_i`,
    /// `kt_i = bR_k^T (bt_i - bt_k)`, i.e. `k_t_i = b_t_k^-1 * b_t_i`). Transfer pixels with
    /// [`transfer`] (Eq. 3.6); the scale `alpha_k` it returns is `Z_k / Z_i`.
    pub fn homography_at(&self, k_t_i: &Isometry3<f64>) -> Matrix3<f64> {
        self.k.matrix() * self.euclidean_homography_at(k_t_i) * self.k.inverse_matrix()
    }

    /// Depth ratios `Z_k / d*` by the literal Eq. 3.3 (corrected) from the current normalised
    /// points `m_k` (e.g. transferred by [`Self::homography_at`]); equal to the `rho` of
    /// [`Self::image_at`].
    pub fn depth_ratios_at(&self, k_t_i: &Isometry3<f64>, m_k: &[Vector3<f64>]) -> Vec<f64> {
        let n_k = k_t_i.rotation * self.n_i;
        // kt_* = kR_i it_* + kt_i
        let k_t_star = k_t_i.rotation * self.t + k_t_i.translation.vector;
        let k_t_star_over_d = k_t_star / self.d_star;
        m_k.iter()
            .map(|m| depth_ratio(m, &n_k, &k_t_star_over_d))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::UnitQuaternion;

    fn k() -> Intrinsics {
        Intrinsics {
            fx: 1240.0,
            fy: 1240.0,
            cx: 694.0,
            cy: 519.0,
        }
    }

    fn square() -> Vec<Point2<f64>> {
        vec![
            Point2::new(500.0, 400.0),
            Point2::new(900.0, 420.0),
            Point2::new(880.0, 700.0),
            Point2::new(520.0, 680.0),
        ]
    }

    #[test]
    fn homography_estimate_maps_from_to_to() {
        let g_true = Matrix3::new(1.1, 0.05, 20.0, -0.03, 0.95, -15.0, 1e-5, -2e-5, 1.0);
        let from = square();
        let to: Vec<_> = from.iter().map(|p| transfer(&g_true, p).0).collect();
        let g = estimate(&from, &to).unwrap();
        for (p, q) in from.iter().zip(&to) {
            let (r, alpha) = transfer(&g, p);
            assert!((r - q).norm() < 1e-9, "{r} vs {q}");
            assert!(alpha > 0.0);
        }
        // Unit Frobenius norm, proportional to the truth with a positive factor.
        assert!((g.norm() - 1.0).abs() < 1e-12);
        let gt = g_true / g_true.norm();
        assert!((g - gt).norm() < 1e-9);
    }

    #[test]
    fn homography_estimate_rejects_bad_input() {
        let sq = square();
        assert!(estimate(&sq[..3], &sq[..3]).is_err());
        assert!(estimate(&sq, &sq[..3]).is_err());
        let mut nan = sq.clone();
        nan[2].x = f64::NAN;
        assert!(estimate(&nan, &sq).is_err());
        assert!(estimate(&sq, &nan).is_err());
        let mut inf = sq.clone();
        inf[1].y = f64::INFINITY;
        assert!(estimate(&sq, &inf).is_err());
        // All on one line, in both images.
        let line: Vec<_> = (0..6)
            .map(|i| {
                let a = 47.3 * f64::from(i);
                Point2::new(100.0 + a, 200.0 + std::f64::consts::SQRT_2 * a)
            })
            .collect();
        match estimate(&line, &line) {
            Err(ModelError::Homography(m)) => assert!(m.contains("no unique solution"), "{m}"),
            other => panic!("{other:?}"),
        }
        // Nearly collinear: 1e-7 px off the line is numerically the same.
        let mut near = line.clone();
        near[2].y += 1e-7;
        near[4].x -= 1e-7;
        assert!(estimate(&near, &near).is_err());
        // Collinear in one image only.
        let six: Vec<_> = (0..6)
            .map(|i| {
                let a = f64::from(i);
                Point2::new(
                    400.0 + 60.0 * a.cos() * a,
                    300.0 + 50.0 * (1.3 * a).sin() * a,
                )
            })
            .collect();
        assert!(estimate(&line, &six).is_err());
        assert!(estimate(&six, &line).is_err());
        // Three of four collinear.
        let three = vec![
            Point2::new(100.0, 100.0),
            Point2::new(200.0, 200.0),
            Point2::new(300.0, 300.0),
            Point2::new(100.0, 400.0),
        ];
        assert!(estimate(&three, &sq).is_err());
        assert!(estimate(&sq, &three).is_err());
        // Coincident points.
        let same = vec![Point2::new(10.0, 10.0); 5];
        assert!(estimate(&same, &same).is_err());
        // A good configuration passes (the checks above are not vacuous).
        assert!(estimate(&sq, &sq).is_ok());
        assert!(estimate(&six, &six).is_ok());
    }

    #[test]
    fn homography_euclidean_inverts_eq_2_14() {
        let h = Matrix3::new(0.9, 0.1, 0.05, -0.1, 1.0, 0.02, 0.01, 0.03, 1.1);
        let g = k().matrix() * h * k().inverse_matrix();
        assert!((euclidean(&g, &k()) - h).norm() < 1e-12);
    }

    #[test]
    fn homography_decompose_bad_input_is_empty() {
        let mut h = Matrix3::identity();
        h[(0, 1)] = f64::NAN;
        assert!(decompose(&h).is_empty());
        assert!(decompose(&Matrix3::zeros()).is_empty());
        // rank 1
        let v = Vector3::new(1.0, 2.0, 3.0);
        assert!(decompose(&(v * v.transpose())).is_empty());
    }

    #[test]
    fn homography_decompose_sign_and_scale_invariant() {
        let r = Rotation3::from_euler_angles(0.2, -0.3, 0.4);
        let t = Vector3::new(0.3, -0.1, 0.2);
        let n = Vector3::new(0.1, -0.2, 1.0).normalize();
        let h = r.matrix() + t * n.transpose();
        for scale in [1.0, -3.7, 1e-3] {
            let c = decompose(&(h * scale));
            assert_eq!(c.len(), 4);
            assert!(c.iter().any(|c| (c.r.matrix() - r.matrix()).norm() < 1e-12
                && (c.t_over_d - t).norm() < 1e-12
                && (c.n - n).norm() < 1e-12));
            // Eq. 3.2: det(H) = d_i / d* for every candidate.
            let det = normalize(&(h * scale)).unwrap().determinant();
            for ci in &c {
                assert!((ci.distance_ratio() - det).abs() < 1e-12);
                assert!((ci.homography() - normalize(&h).unwrap()).norm() < 1e-12);
            }
        }
    }

    #[test]
    fn homography_translation_along_normal() {
        // t parallel to R n: a double singular value, the two pairs of solutions coincide to
        // about sqrt(eps) (the problem's own conditioning there).
        let r = Rotation3::from_euler_angles(0.1, 0.2, -0.1);
        let n = Vector3::new(0.0, 0.3, 1.0).normalize();
        for a in [-0.4, 0.5] {
            let t = (r * n) * a;
            let c = decompose(&(r.matrix() + t * n.transpose()));
            assert_eq!(c.len(), 4, "{c:?}");
            assert!(c.iter().any(|c| (c.r.matrix() - r.matrix()).norm() < 1e-6
                && (c.t_over_d - t).norm() < 1e-6
                && (c.n - n).norm() < 1e-6));
            let same = |x: &Candidate, y: &Candidate| {
                (x.r.matrix() - y.r.matrix()).norm() + (x.n - y.n).norm() < 1e-6
            };
            let distinct = (0..4)
                .filter(|&i| !(0..i).any(|j| same(&c[i], &c[j])))
                .count();
            assert_eq!(distinct, 2);
        }
    }

    #[test]
    fn homography_closest_normal_and_rotation_only_hint() {
        let r = Rotation3::from_euler_angles(0.1, 0.2, -0.1);
        let rot = Candidate {
            r,
            t_over_d: Vector3::zeros(),
            n: Vector3::z(),
        };
        let hint = Vector3::new(0.0, 2.0, 2.0);
        let got = closest_normal(&[rot], &hint).unwrap();
        assert!((got.n - hint.normalize()).norm() < 1e-15);
        assert!(closest_normal(&[rot], &Vector3::zeros()).is_none());
        assert!(closest_normal(&[], &hint).is_none());
        let a = Candidate {
            r,
            t_over_d: Vector3::x(),
            n: Vector3::new(0.0, 0.6, 0.8),
        };
        let b = Candidate {
            r,
            t_over_d: Vector3::y(),
            n: Vector3::new(0.6, 0.0, 0.8),
        };
        assert_eq!(closest_normal(&[a, b], &Vector3::x()).unwrap(), b);
        assert_eq!(closest_normal(&[a, b], &Vector3::y()).unwrap(), a);
    }

    #[test]
    fn homography_visible_needs_both_cameras() {
        // Passes the desired-camera test (n* . m_* > 0) but puts the plane behind the initial
        // camera's rays (n_i . m_i < 0).
        let m = [Vector3::new(0.1, 0.0, 1.0), Vector3::new(-0.1, 0.05, 1.0)];
        let c = Candidate {
            r: Rotation3::from_axis_angle(&Vector3::y_axis(), 2.0),
            t_over_d: Vector3::new(0.0, 0.0, 1e-3),
            n: Vector3::z(),
        };
        assert!(c.distance_ratio() > 0.0);
        assert!(visible_candidates(&[c], &m, &m).is_empty());
        let ok = Candidate {
            r: Rotation3::identity(),
            ..c
        };
        assert_eq!(visible_candidates(&[ok], &m, &m).len(), 1);
        // And the desired-camera test alone.
        let flipped = Candidate { n: -ok.n, ..ok };
        assert!(visible_candidates(&[flipped], &m, &m).is_empty());
    }

    #[test]
    fn homography_visible_candidates_length_mismatch_is_empty() {
        let c = Candidate {
            r: Rotation3::identity(),
            t_over_d: Vector3::x(),
            n: Vector3::z(),
        };
        let m = [Vector3::z(); 4];
        assert_eq!(visible_candidates(&[c], &m, &m).len(), 1);
        assert!(visible_candidates(&[c], &m, &m[..3]).is_empty());
        assert!(visible_candidates(&[c], &[], &[]).is_empty());
    }

    #[test]
    fn homography_reconstruction_rejects_bad_input() {
        let c = Candidate {
            r: Rotation3::identity(),
            t_over_d: Vector3::new(0.1, 0.0, 0.0),
            n: Vector3::z(),
        };
        let p = square();
        assert!(Reconstruction::new(&c, 0.5, &k(), &p).is_ok());
        assert!(Reconstruction::new(&c, 0.0, &k(), &p).is_err());
        assert!(Reconstruction::new(&c, -1.0, &k(), &p).is_err());
        assert!(Reconstruction::new(&c, f64::NAN, &k(), &p).is_err());
        let mut bad = p.clone();
        bad[0].y = f64::NAN;
        assert!(Reconstruction::new(&c, 0.5, &k(), &bad).is_err());
        // Plane behind the initial camera: 1 + n_i . t/d <= 0.
        let behind = Candidate {
            t_over_d: Vector3::new(0.0, 0.0, -1.5),
            ..c
        };
        assert!(Reconstruction::new(&behind, 0.5, &k(), &p).is_err());
        // A ray that misses the plane in front of the camera (plane tilted 89 deg).
        let tilted = Candidate {
            n: Vector3::new(1.0, 0.0, 0.02).normalize(),
            ..c
        };
        let left = [Point2::new(10.0, 500.0)];
        assert!(Reconstruction::new(&tilted, 0.5, &k(), &left).is_err());
    }

    #[test]
    fn homography_rho_is_scale_invariant_in_d_star() {
        let c = Candidate {
            r: Rotation3::from_euler_angles(0.1, -0.2, 0.05),
            t_over_d: Vector3::new(0.2, -0.1, 0.1),
            n: Vector3::new(0.1, 0.1, 1.0).normalize(),
        };
        let a = Reconstruction::new(&c, 0.5, &k(), &square()).unwrap();
        let b = Reconstruction::new(&c, 0.8, &k(), &square()).unwrap();
        let ia = a.image_at(&a.desired_pose_in_initial().inverse());
        let ib = b.image_at(&b.desired_pose_in_initial().inverse());
        for ((pa, ra), (pb, rb)) in ia.iter().zip(&ib) {
            assert!((pa - pb).norm() < 1e-9);
            assert!((ra - rb).abs() < 1e-12);
        }
        // But a metric displacement (from kinematics) does depend on d*.
        let k_t_i = Isometry3::from_parts(
            Translation3::new(0.05, 0.0, 0.0),
            UnitQuaternion::identity(),
        );
        let (pa, _) = a.image_at(&k_t_i)[0];
        let (pb, _) = b.image_at(&k_t_i)[0];
        assert!((pa - pb).norm() > 1.0);
    }
}
