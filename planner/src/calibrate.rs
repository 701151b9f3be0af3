//! Intrinsics from a few known arm motions at `q_init` (not in the thesis).
//!
//! The thesis plans with the estimated intrinsics `C^` and relies on the control law's
//! robustness to their error (Sec. 4.3). Planned under a `C^` 20 % off, the desired pose from
//! the homography is off, and the image path the arm follows under the law leaves the joint
//! path the planner certified. Before planning, the arm can make small joint motions `q_k` at
//! `q_init` whose camera motions the kinematics gives exactly. Each image of the target at a
//! `q_k` then constrains the intrinsics, whatever the target:
//!
//! - a corner `j` of the initial image `p_ij` lies on the ray `M_ij = z_j C^-1 p_ij` (camera
//!   frame at `q_init`, unknown depth `z_j`; Eq. 2.6, 2.20);
//! - at `q_k` it is seen at `p_kj = C (kT_i M_ij) / Z` (Eq. 2.1-2.6), with `kT_i = (bT_k)^-1 bT_i`
//!   from the forward kinematics (Eq. 2.8).
//!
//! The unknowns are `C = (fx, fy, cx, cy)` and the `n` depths; `m` probes of `n` corners give
//! `2 m n` equations, solved by Levenberg-Marquardt from `C^` ([`calibrate`]). Rotations of the
//! camera fix the focal lengths (a rotation moves the image by about `f` times its angle,
//! whatever the depth); the known translations then fix the depths. The target need not be
//! planar.
//!
//! Conventions: pixels as everywhere (Eq. 2.6); configurations in rad; depths in m.

use model::{Intrinsics, Robot, Vec5};
use nalgebra::{DMatrix, DVector, Isometry3, Point2, Point3};

/// Depths a triangulated corner may have (m): a table-top cell.
const MIN_DEPTH_M: f64 = 0.01;
const MAX_DEPTH_M: f64 = 10.0;
/// Depth of a corner the motions do not triangulate when no other corner is (m).
const NOMINAL_DEPTH_M: f64 = 0.5;
/// Largest relative standard deviation of an intrinsic accepted: the fit's
/// [`Calibration::relative_sigma_per_px`] times its RMS residual, at least [`NOISE_FLOOR_PX`].
pub const MAX_RELATIVE_STD: f64 = 0.01;
/// The least pixel noise [`MAX_RELATIVE_STD`] assumes, however well the probes fit.
pub const NOISE_FLOOR_PX: f64 = 0.05;
/// Most Levenberg-Marquardt iterations.
pub const MAX_ITERATIONS: usize = 100;
/// Fewest probes [`calibrate`] accepts: two independent motions leave 2 `n` (`n` >= 4)
/// equations more than unknowns.
pub const MIN_PROBES: usize = 2;
/// Largest RMS reprojection error (px) of an accepted calibration: several times any noise the
/// scenarios model after averaging, well below what a wrong solution leaves.
pub const MAX_RMS_PX: f64 = 2.0;
/// Largest relative change of a parameter from the prior: beyond it the prior, or the probes,
/// are not what they claim.
pub const MAX_RELATIVE_CHANGE: f64 = 0.6;

/// One probe: the arm at `q` (rad) and the target's corners it saw there (px, the order of the
/// initial image).
#[derive(Debug, Clone, PartialEq)]
pub struct Probe {
    pub q: Vec5,
    pub image: Vec<Point2<f64>>,
}

/// The result of [`calibrate`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Calibration {
    pub intrinsics: Intrinsics,
    /// RMS reprojection error over every probe and corner (px).
    pub rms_px: f64,
    /// RMS error of the prior `C^` with its own best depths (px): how much the probes disagreed
    /// with it.
    pub prior_rms_px: f64,
    pub iterations: usize,
    pub probes: usize,
    /// Largest standard deviation of an intrinsic, relative, per pixel of reprojection noise
    /// (the fit's Gauss-Newton covariance).
    pub relative_sigma_per_px: f64,
}

/// Why [`calibrate`] gave no intrinsics.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum CalibrationError {
    #[error("{found} usable probes, at least {MIN_PROBES} needed")]
    TooFewProbes { found: usize },
    #[error("probe {probe} has {found} corners, the initial image {expected}")]
    CornerCount {
        probe: usize,
        found: usize,
        expected: usize,
    },
    #[error("a pixel or a configuration is not finite")]
    NotFinite,
    #[error("the motions do not fix the intrinsics (singular normal equations)")]
    Degenerate,
    #[error(
        "the motions fix an intrinsic only to {:.2}% (one standard deviation; at most {:.2}% \
         accepted)",
        std * 100.0,
        MAX_RELATIVE_STD * 100.0
    )]
    Unobservable { std: f64 },
    #[error(
        "the fit leaves {rms_px:.2} px RMS reprojection error (at most {MAX_RMS_PX} px accepted)"
    )]
    Residual { rms_px: f64 },
    #[error(
        "the fit moves a parameter by {relative:.0}% of the prior (at most {:.0}% accepted)",
        MAX_RELATIVE_CHANGE * 100.0,
        relative = relative * 100.0
    )]
    FarFromPrior { relative: f64 },
}

/// The problem: the camera motions and the pixels.
struct Problem<'a> {
    s_init: &'a [Point2<f64>],
    /// `kT_i` of every probe.
    motions: Vec<Isometry3<f64>>,
    images: Vec<&'a [Point2<f64>]>,
    prior: Intrinsics,
}

impl Problem<'_> {
    /// The intrinsics of `x = [fx, fy, cx, cy]` relative to the prior (`p = p^ (1 + x)`).
    fn intrinsics(&self, x: &DVector<f64>) -> Intrinsics {
        self.prior.scaled_each([x[0], x[1], x[2], x[3]])
    }

    /// Reprojection residuals (px) of `x = [C relative to the prior; ln z_j]`.
    fn residuals(&self, x: &DVector<f64>) -> DVector<f64> {
        let k = self.intrinsics(x);
        let n = self.s_init.len();
        let mut r = DVector::zeros(2 * n * self.motions.len());
        for (pk, (t, img)) in self.motions.iter().zip(&self.images).enumerate() {
            for j in 0..n {
                let m = Point3::from(k.ray(&self.s_init[j]) * x[4 + j].exp());
                let pc = t * m;
                // a point behind the probe camera: a large, smooth penalty rather than NaN
                let p = if pc.z > 1e-6 {
                    k.project(&pc)
                } else {
                    Point2::new(1e6, 1e6)
                };
                r[2 * (pk * n + j)] = p.x - img[j].x;
                r[2 * (pk * n + j) + 1] = p.y - img[j].y;
            }
        }
        r
    }

    /// Depth of each corner under the intrinsics `k` by linear triangulation over the probes
    /// (least squares along the initial ray). A corner the motions do not triangulate (they
    /// hardly translate the camera, or it lands behind) takes the median of the others, or
    /// [`NOMINAL_DEPTH_M`]: rotations fix the intrinsics whatever the depths.
    fn triangulate(&self, k: &Intrinsics) -> Vec<f64> {
        let z: Vec<Option<f64>> = (0..self.s_init.len())
            .map(|j| {
                let m = k.ray(&self.s_init[j]);
                let (mut num, mut den) = (0.0, 0.0);
                for (t, img) in self.motions.iter().zip(&self.images) {
                    // kM = z R m + t; its normalised image is n_k: (R m)_xy z + t_xy = n_k ((R m)_z z + t_z)
                    let rm = t.rotation * m;
                    let tr = t.translation.vector;
                    let nk = k.normalize(&img[j]);
                    for (a, b, nkc) in [(rm.x, tr.x, nk.x), (rm.y, tr.y, nk.y)] {
                        let coef = a - nkc * rm.z;
                        let rhs = nkc * tr.z - b;
                        num += coef * rhs;
                        den += coef * coef;
                    }
                }
                let z = num / den;
                (z.is_finite() && (MIN_DEPTH_M..=MAX_DEPTH_M).contains(&z)).then_some(z)
            })
            .collect();
        let mut known: Vec<f64> = z.iter().flatten().copied().collect();
        known.sort_by(f64::total_cmp);
        let fill = known
            .get(known.len() / 2)
            .copied()
            .unwrap_or(NOMINAL_DEPTH_M);
        z.into_iter().map(|z| z.unwrap_or(fill)).collect()
    }

    /// Forward-difference Jacobian of [`Self::residuals`] at `x` (`r` its residuals); the
    /// intrinsics' columns are left 0 unless `free_intrinsics`.
    fn jacobian(&self, x: &DVector<f64>, r: &DVector<f64>, free_intrinsics: bool) -> DMatrix<f64> {
        let mut jac = DMatrix::zeros(r.len(), x.len());
        for c in 0..x.len() {
            if c < 4 && !free_intrinsics {
                continue;
            }
            let h = 1e-7;
            let mut xh = x.clone();
            xh[c] += h;
            jac.set_column(c, &((self.residuals(&xh) - r) / h));
        }
        jac
    }

    /// The largest standard deviation of an intrinsic (relative) per pixel of reprojection
    /// noise at `x`, the depths eliminated (Schur complement of the normal equations); `None`
    /// when the motions leave an intrinsic unfixed.
    fn relative_sigma_per_px(&self, x: &DVector<f64>) -> Option<f64> {
        let r = self.residuals(x);
        let jtj = {
            let j = self.jacobian(x, &r, true);
            j.transpose() * j
        };
        let nz = x.len() - 4;
        let a = jtj.view((0, 0), (4, 4)).into_owned();
        let b = jtj.view((0, 4), (4, nz)).into_owned();
        let mut d = jtj.view((4, 4), (nz, nz)).into_owned();
        let scale = d.diagonal().amax().max(1e-300);
        for i in 0..nz {
            d[(i, i)] += 1e-9 * scale;
        }
        let schur = a - &b * d.cholesky()?.solve(&b.transpose());
        let cov = schur.cholesky()?.inverse();
        let s = cov.diagonal().amax().sqrt();
        s.is_finite().then_some(s)
    }

    fn rms(r: &DVector<f64>) -> f64 {
        (r.norm_squared() / r.len().max(1) as f64).sqrt()
    }

    /// Levenberg-Marquardt from `x` (forward-difference Jacobian), at most [`MAX_ITERATIONS`]
    /// iterations; `free` of the first four (the intrinsics) are varied, the depths always.
    fn solve(&self, mut x: DVector<f64>, free_intrinsics: bool) -> (DVector<f64>, f64, usize) {
        let nx = x.len();
        let mut r = self.residuals(&x);
        let mut cost = r.norm_squared();
        let mut mu = 1e-3;
        let mut iterations = 0;
        for _ in 0..MAX_ITERATIONS {
            iterations += 1;
            let jac = self.jacobian(&x, &r, free_intrinsics);
            let jtj = jac.transpose() * &jac;
            let g = jac.transpose() * &r;
            let mut improved = false;
            for _ in 0..20 {
                let mut a = jtj.clone();
                for d in 0..nx {
                    a[(d, d)] += mu * jtj[(d, d)].max(1e-9);
                }
                let Some(step) = a.cholesky().map(|c| c.solve(&(-&g))) else {
                    mu *= 10.0;
                    continue;
                };
                let xn = &x + &step;
                let rn = self.residuals(&xn);
                let cn = rn.norm_squared();
                if cn.is_finite() && cn < cost {
                    let done = cost - cn <= 1e-12 * cost.max(1e-300) || step.amax() < 1e-12;
                    x = xn;
                    r = rn;
                    cost = cn;
                    mu = (mu * 0.3).max(1e-12);
                    improved = !done;
                    break;
                }
                mu *= 10.0;
            }
            if !improved {
                break;
            }
        }
        (x, Self::rms(&r), iterations)
    }
}

/// The camera motion `kT_i` from `q_init` to `q` (Eq. 2.8).
fn motion(robot: &Robot, q_init: &Vec5, q: &Vec5) -> Isometry3<f64> {
    robot.fk(q).inverse() * robot.fk(q_init)
}

/// The intrinsics the probes show (module docs), from the prior `C^`. Refuses a fit that leaves
/// more than [`MAX_RMS_PX`] or moves a parameter by more than [`MAX_RELATIVE_CHANGE`].
pub fn calibrate(
    robot: &Robot,
    q_init: &Vec5,
    s_init: &[Point2<f64>],
    probes: &[Probe],
    prior: &Intrinsics,
) -> Result<Calibration, CalibrationError> {
    if probes.len() < MIN_PROBES {
        return Err(CalibrationError::TooFewProbes {
            found: probes.len(),
        });
    }
    let finite = |ps: &[Point2<f64>]| ps.iter().all(|p| p.x.is_finite() && p.y.is_finite());
    if !finite(s_init) || q_init.iter().any(|v| !v.is_finite()) {
        return Err(CalibrationError::NotFinite);
    }
    for (i, p) in probes.iter().enumerate() {
        if p.image.len() != s_init.len() {
            return Err(CalibrationError::CornerCount {
                probe: i,
                found: p.image.len(),
                expected: s_init.len(),
            });
        }
        if !finite(&p.image) || p.q.iter().any(|v| !v.is_finite()) {
            return Err(CalibrationError::NotFinite);
        }
    }
    let problem = Problem {
        s_init,
        motions: probes.iter().map(|p| motion(robot, q_init, &p.q)).collect(),
        images: probes.iter().map(|p| p.image.as_slice()).collect(),
        prior: *prior,
    };
    let depths = problem.triangulate(prior);
    let mut x0 = DVector::zeros(4 + s_init.len());
    for (j, z) in depths.iter().enumerate() {
        x0[4 + j] = z.ln();
    }
    // the prior's own fit (depths only), then everything
    let (x_prior, prior_rms_px, _) = problem.solve(x0, false);
    let (x, rms_px, iterations) = problem.solve(x_prior, true);
    if !rms_px.is_finite() || x.iter().any(|v| !v.is_finite()) {
        return Err(CalibrationError::Degenerate);
    }
    let sigma = problem
        .relative_sigma_per_px(&x)
        .ok_or(CalibrationError::Degenerate)?;
    let std = sigma * rms_px.max(NOISE_FLOOR_PX);
    if std > MAX_RELATIVE_STD {
        return Err(CalibrationError::Unobservable { std });
    }
    if rms_px > MAX_RMS_PX {
        return Err(CalibrationError::Residual { rms_px });
    }
    let relative = x.rows(0, 4).amax();
    if relative > MAX_RELATIVE_CHANGE {
        return Err(CalibrationError::FarFromPrior { relative });
    }
    Ok(Calibration {
        intrinsics: problem.intrinsics(&x),
        rms_px,
        prior_rms_px,
        iterations,
        probes: probes.len(),
        relative_sigma_per_px: sigma,
    })
}

/// The probe configurations around `q_init`: each joint by `+-step_rad`, in joint order. The
/// waist, the pitch and the roll turn the camera about three axes, but a camera looking straight
/// down has the waist's along its optical axis, as is the roll's: the shoulder and the elbow then
/// add the translations that fix the other focal length.
pub fn probe_configurations(q_init: &Vec5, step_rad: f64) -> Vec<Vec5> {
    [0usize, 1, 2, 3, 4]
        .iter()
        .flat_map(|&i| {
            [1.0, -1.0].map(|s| {
                let mut q = *q_init;
                q[i] += s * step_rad;
                q
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn setup() -> (Robot, Vec5, Vec<Point3<f64>>, Intrinsics) {
        let robot = Robot::crs_a255(0.008);
        let q = Vec5::new(0.2, 0.9, -1.2, -0.9, 0.3);
        // a square 0.4 m in front of the camera, tilted, in the base frame
        let b_t_c = robot.fk(&q);
        let corners = [(-0.05, -0.05), (0.05, -0.05), (0.05, 0.05), (-0.05, 0.05)]
            .map(|(x, y)| b_t_c * Point3::new(x, y, 0.4 + 0.3 * x));
        let k = Intrinsics {
            fx: 800.0,
            fy: 790.0,
            cx: 320.0,
            cy: 240.0,
        };
        (robot, q, corners.to_vec(), k)
    }

    fn image(robot: &Robot, k: &Intrinsics, q: &Vec5, pts: &[Point3<f64>]) -> Vec<Point2<f64>> {
        let c_t_b = robot.fk(q).inverse();
        pts.iter().map(|p| k.project(&(c_t_b * p))).collect()
    }

    #[test]
    fn ten_probes_recover_intrinsics_twenty_percent_off_to_a_thousandth() {
        let (robot, q, pts, k) = setup();
        let s_init = image(&robot, &k, &q, &pts);
        let probes: Vec<Probe> = probe_configurations(&q, 3f64.to_radians())
            .into_iter()
            .map(|qk| Probe {
                q: qk,
                image: image(&robot, &k, &qk, &pts),
            })
            .collect();
        for e in [0.2, -0.2, 0.4] {
            let c = calibrate(&robot, &q, &s_init, &probes, &k.scaled(e)).expect("calibrates");
            let got = c.intrinsics;
            for (a, b) in [
                (got.fx, k.fx),
                (got.fy, k.fy),
                (got.cx, k.cx),
                (got.cy, k.cy),
            ] {
                assert!((a - b).abs() < 1e-3 * b, "error {e}: {got:?} against {k:?}");
            }
            assert!(c.rms_px < 1e-3, "{c:?}");
            assert!(c.prior_rms_px > 1.0, "the prior must disagree: {c:?}");
        }
    }

    #[test]
    fn probes_that_do_not_move_the_camera_are_refused_as_degenerate() {
        let (robot, q, pts, k) = setup();
        let s_init = image(&robot, &k, &q, &pts);
        let probes = vec![
            Probe {
                q,
                image: s_init.clone(),
            };
            3
        ];
        let e = calibrate(&robot, &q, &s_init, &probes, &k).unwrap_err();
        assert_eq!(e, CalibrationError::Degenerate);
    }

    #[test]
    fn rolling_about_the_optical_axis_alone_leaves_the_focal_length_unfixed_and_is_refused() {
        let (robot, q, pts, k) = setup();
        let s_init = image(&robot, &k, &q, &pts);
        let probes: Vec<Probe> = [5.0f64, -5.0, 10.0]
            .iter()
            .map(|d| {
                let mut qk = q;
                qk[4] += d.to_radians();
                Probe {
                    q: qk,
                    image: image(&robot, &k, &qk, &pts),
                }
            })
            .collect();
        let e = calibrate(&robot, &q, &s_init, &probes, &k.scaled(0.2)).unwrap_err();
        assert!(
            matches!(
                e,
                CalibrationError::Degenerate | CalibrationError::Unobservable { .. }
            ),
            "{e}"
        );
    }

    #[test]
    fn one_probe_is_too_few_and_a_short_image_is_named() {
        let (robot, q, pts, k) = setup();
        let s_init = image(&robot, &k, &q, &pts);
        let one = vec![Probe {
            q,
            image: s_init.clone(),
        }];
        assert_eq!(
            calibrate(&robot, &q, &s_init, &one, &k).unwrap_err(),
            CalibrationError::TooFewProbes { found: 1 }
        );
        let short = vec![
            Probe {
                q,
                image: s_init[..3].to_vec(),
            };
            2
        ];
        assert_eq!(
            calibrate(&robot, &q, &s_init, &short, &k).unwrap_err(),
            CalibrationError::CornerCount {
                probe: 0,
                found: 3,
                expected: 4
            }
        );
        let mut nan = one[0].clone();
        nan.image[2].x = f64::NAN;
        assert_eq!(
            calibrate(&robot, &q, &s_init, &[nan.clone(), nan], &k).unwrap_err(),
            CalibrationError::NotFinite
        );
    }
}
