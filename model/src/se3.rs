//! SE(3) tools: the workspace metric (Eq. 3.16-3.17, 3.19 with the NOTES.md caveat), SLERP path
//! discretisation (Algorithm 2), the camera-to-base twist transform (Eq. 2.25, corrected) and
//! twist integration on SE(3).

use crate::{Twist, Vec5};
use nalgebra::{Isometry3, Matrix3, Translation3, UnitQuaternion, Vector3};

/// Weighted C-space distance (Eq. 3.16): `sqrt(sum_i w_i (qn_i - qm_i)^2)`.
pub fn cspace_distance(qn: &Vec5, qm: &Vec5, w: &Vec5) -> f64 {
    (qn - qm)
        .iter()
        .zip(w.iter())
        .map(|(d, w)| w * d * d)
        .sum::<f64>()
        .sqrt()
}

/// The thesis's rotation distance (Eq. 3.19), `1 - |Qn . Qm|`, in [0, 1]. It is **not** a metric
/// (superadditive: f(180 deg) = 1 > 2 f(90 deg)), so vservo does not use it for A* (NOTES.md).
pub fn rotation_distance_thesis(a: &UnitQuaternion<f64>, b: &UnitQuaternion<f64>) -> f64 {
    1.0 - a.coords.dot(&b.coords).abs().min(1.0)
}

/// Geodesic angle between two rotations, `2 acos |Qn . Qm|` (rad, in [0, pi]); the metric vservo
/// uses in place of Eq. 3.19.
pub fn geodesic_angle(a: &UnitQuaternion<f64>, b: &UnitQuaternion<f64>) -> f64 {
    // 2 acos|w| of the relative rotation, computed as 2 atan2(|v|, |w|): acos loses half the
    // digits near 0 (1e-8 rad for identical rotations).
    let d = a.inverse() * b;
    2.0 * d.imag().norm().atan2(d.w.abs())
}

/// Workspace distance (Eq. 3.17) with the geodesic angle in place of Eq. 3.19:
/// `w_t |t_n - t_m| + w_r * 2 acos |Qn . Qm|`. Units: `w_t` per metre, `w_r` per radian.
pub fn workspace_distance(a: &Isometry3<f64>, b: &Isometry3<f64>, w_t: f64, w_r: f64) -> f64 {
    w_t * (a.translation.vector - b.translation.vector).norm()
        + w_r * geodesic_angle(&a.rotation, &b.rotation)
}

/// Position and orientation residual `(|dp| m, angle rad)` between two poses.
pub fn pose_residual(a: &Isometry3<f64>, b: &Isometry3<f64>) -> (f64, f64) {
    (
        (a.translation.vector - b.translation.vector).norm(),
        geodesic_angle(&a.rotation, &b.rotation),
    )
}

/// The pose at fraction `s` in [0, 1] of the straight workspace path from `a` to `b`: linear in
/// translation, SLERP on the shorter arc in rotation (one step of Algorithm 2).
pub fn interpolate(a: &Isometry3<f64>, b: &Isometry3<f64>, s: f64) -> Isometry3<f64> {
    let t = a.translation.vector.lerp(&b.translation.vector, s);
    Isometry3::from_parts(Translation3::from(t), slerp(&a.rotation, &b.rotation, s))
}

/// Spherical linear interpolation on the shorter arc, as in Algorithm 2 (flip `Q'` when
/// `Q' . Q'' < 0`, fall back to normalised linear interpolation when the two are within `1e-9`).
pub fn slerp(a: &UnitQuaternion<f64>, b: &UnitQuaternion<f64>, s: f64) -> UnitQuaternion<f64> {
    let mut qa = a.coords;
    let qb = b.coords;
    let mut eta = qa.dot(&qb);
    if eta < 0.0 {
        qa = -qa;
        eta = -eta;
    }
    let (r, t) = if (1.0 - eta).abs() < 1e-9 {
        (1.0 - s, s)
    } else {
        let phi = eta.min(1.0).acos();
        let tau = 1.0 / phi.sin();
        (((1.0 - s) * phi).sin() * tau, (s * phi).sin() * tau)
    };
    UnitQuaternion::new_normalize(nalgebra::Quaternion::from(qa * r + qb * t))
}

/// PATHDISCRETIZE (Algorithm 2): `delta + 1` poses from `a` to `b` inclusive, evenly spaced along
/// the straight workspace path.
pub fn discretize(a: &Isometry3<f64>, b: &Isometry3<f64>, delta: usize) -> Vec<Isometry3<f64>> {
    let delta = delta.max(1);
    (0..=delta)
        .map(|i| interpolate(a, b, i as f64 / delta as f64))
        .collect()
}

/// Skew-symmetric matrix `[t]x` (Eq. 2.26).
pub fn skew(t: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -t.z, t.y, t.z, 0.0, -t.x, -t.y, t.x, 0.0)
}

/// Camera twist to base twist (Eq. 2.25, corrected in NOTES.md):
/// `[v_b; w_b] = [bR_c, [bt_c]x bR_c; 0, bR_c] [v_c; w_c]`. The result is the spatial twist: `v_b`
/// is the velocity of the body point at the base origin, so that [`integrate_spatial`] of a pure
/// rotation about the optical centre leaves the camera centre fixed. The printed
/// `-bR_c [bt_c]x` makes every rotation add a false translation.
pub fn twist_camera_to_base(b_t_c: &Isometry3<f64>, twist_c: &Twist) -> Twist {
    let r = b_t_c.rotation.to_rotation_matrix();
    let t = b_t_c.translation.vector;
    let v_c = twist_c.fixed_rows::<3>(0).into_owned();
    let w_c = twist_c.fixed_rows::<3>(3).into_owned();
    let w_b = r * w_c;
    let v_b = r * v_c + skew(&t) * w_b; // Eq. 2.25 corrected: [t]x R w_c
    let mut out = Twist::zeros();
    out.fixed_rows_mut::<3>(0).copy_from(&v_b);
    out.fixed_rows_mut::<3>(3).copy_from(&w_b);
    out
}

/// Below this rotation angle (rad) the `[w]x^2` coefficients of [`exp_twist`] and [`log_body`]
/// are taken from their Taylor series: the closed forms subtract two nearly equal numbers and
/// keep only about `eps / theta^2` relative accuracy, while three terms of the series are exact
/// to `theta^6 / 362880 < 3e-30` here.
const SERIES_BELOW: f64 = 1e-4;

/// `(1 - cos theta) / theta^2`, computed as `(sin(theta/2) / (theta/2))^2 / 2`: no cancellation
/// at any angle (the direct form loses `eps / theta^2` relative, all of it just above 1e-8 rad).
fn one_minus_cos_over_sq(theta: f64) -> f64 {
    if theta == 0.0 {
        return 0.5;
    }
    let half = 0.5 * theta;
    let sinc = half.sin() / half;
    0.5 * sinc * sinc
}

/// `(theta - sin theta) / theta^3`: Taylor series `1/6 - theta^2/120 + theta^4/5040` below
/// [`SERIES_BELOW`], the closed form above (its relative error `~6 eps / theta^2 < 2e-7` there
/// is multiplied by `|[w]x^2| = theta^2`, so it costs at most ~`eps |v|` in the translation).
fn theta_minus_sin_over_cube(theta: f64) -> f64 {
    if theta < SERIES_BELOW {
        let t2 = theta * theta;
        1.0 / 6.0 - t2 * (1.0 / 120.0 - t2 / 5040.0)
    } else {
        (theta - theta.sin()) / (theta * theta * theta)
    }
}

/// `(1 - (theta/2) cot(theta/2)) / theta^2`, the `[w]x^2` coefficient of `V^-1` in [`log_body`].
/// It cancels like `(theta - sin theta)/theta^3`: Taylor series below [`SERIES_BELOW`]
/// (`1 - x cot x = x^2/3 + x^4/45 + 2 x^6/945 + ...`, `x = theta/2`), closed form above.
fn one_minus_half_cot_half_over_sq(theta: f64) -> f64 {
    if theta < SERIES_BELOW {
        let t2 = theta * theta;
        1.0 / 12.0 + t2 * (1.0 / 720.0 + t2 / 30240.0)
    } else {
        let half = 0.5 * theta;
        (1.0 - half * half.cos() / half.sin()) / (theta * theta)
    }
}

/// The exponential of a twist `[v; w]` (linear first): the rigid motion it produces in unit time,
/// `R = exp([w]x)` and `t = V v` with
/// `V = I + (1 - cos theta)/theta^2 [w]x + (theta - sin theta)/theta^3 [w]x^2`, `theta = |w|`.
/// Forms: `(sin(theta/2)/(theta/2))^2 / 2` for the `[w]x` coefficient, a Taylor series below
/// 1e-4 rad for the `[w]x^2` one, as the textbook forms cancel at small angles (thesis silent).
/// Every entry of `R` and `t` is then within 1e-15 of the exact exponential for `|v| <= 1`,
/// `theta <= pi` (`tests/se3_precision.rs`).
pub fn exp_twist(xi: &Twist) -> Isometry3<f64> {
    let v = xi.fixed_rows::<3>(0).into_owned();
    let w = xi.fixed_rows::<3>(3).into_owned();
    let theta = w.norm();
    let rot = UnitQuaternion::from_scaled_axis(w);
    let wx = skew(&w);
    let a = one_minus_cos_over_sq(theta);
    let b = theta_minus_sin_over_cube(theta);
    let vmat = Matrix3::identity() + wx * a + wx * wx * b;
    Isometry3::from_parts(Translation3::from(vmat * v), rot)
}

/// Integrates a spatial (base-frame) twist for `dt`: `T <- exp(xi dt) T` (Eq. 2.32's integral).
pub fn integrate_spatial(b_t_c: &Isometry3<f64>, twist_b: &Twist, dt: f64) -> Isometry3<f64> {
    exp_twist(&(twist_b * dt)) * b_t_c
}

/// Integrates a body (camera-frame) twist for `dt`: `T <- T exp(xi dt)`; equal to
/// `integrate_spatial(T, twist_camera_to_base(T, xi), dt)`.
pub fn integrate_body(b_t_c: &Isometry3<f64>, twist_c: &Twist, dt: f64) -> Isometry3<f64> {
    b_t_c * exp_twist(&(twist_c * dt))
}

/// The twist (in the frame of `a`) that takes `a` to `b` in unit time: `log(a^-1 b)`.
/// The `[w]x^2` coefficient of `V^-1` is a Taylor series below 1e-4 rad, as in [`exp_twist`].
pub fn log_body(a: &Isometry3<f64>, b: &Isometry3<f64>) -> Twist {
    let d = a.inverse() * b;
    let w = d.rotation.scaled_axis();
    let theta = w.norm();
    let wx = skew(&w);
    // V^-1 = I - [w]x / 2 + (1 - (theta/2) cot(theta/2)) / theta^2 [w]x^2.
    let vinv = Matrix3::identity() - wx * 0.5 + wx * wx * one_minus_half_cot_half_over_sq(theta);
    let v = vinv * d.translation.vector;
    let mut out = Twist::zeros();
    out.fixed_rows_mut::<3>(0).copy_from(&v);
    out.fixed_rows_mut::<3>(3).copy_from(&w);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The three coefficients against 60-digit mpmath values (theta, a, b, c): relative error
    /// within 2 eps on the series side and the half-angle `a`, `20 eps / theta^2` for the closed
    /// forms of `b` and `c` above the switch. The old direct forms fail at 1.1e-8: `a` gave
    /// 0.918, `b` and `c` gave 0.
    #[test]
    fn coefficients_match_high_precision() {
        // theta, a, b, c (mpmath, 20 digits; parsed to the nearest f64).
        const CASES: &str = "
            1e-12    0.5                    0.16666666666666666667 0.083333333333333333333
            1.1e-08  0.49999999999999999496 0.16666666666666666566 0.083333333333333333501
            1e-06    0.49999999999995833333 0.16666666666665833333 0.083333333333334722222
            9.9e-05  0.49999999959162500013 0.16666666658499166669 0.083333333346945833337
            0.000101 0.49999999957495833348 0.16666666658165833335 0.083333333347501388892
            0.001    0.49999995833333472222 0.16666665833333353175 0.083333334722222255291
            0.1      0.4995834721974233904  0.16658335317184769318 0.083347225529927457499
            1.0      0.4596976941318602826  0.15852901519210349335 0.084756139143774040366
            3.0      0.22111027740004949525 0.10588444414593084363 0.099291970394002369646";
        let cases = CASES.lines().filter(|l| !l.trim().is_empty()).map(|l| {
            let x: Vec<f64> = l.split_whitespace().map(|s| s.parse().unwrap()).collect();
            (x[0], x[1], x[2], x[3])
        });
        let eps = f64::EPSILON;
        for (th, a, b, c) in cases {
            let closed = if th < SERIES_BELOW {
                2.0 * eps
            } else {
                20.0 * eps / (th * th)
            };
            let rel = |x: f64, y: f64| ((x - y) / y).abs();
            let ea = rel(one_minus_cos_over_sq(th), a);
            let eb = rel(theta_minus_sin_over_cube(th), b);
            let ec = rel(one_minus_half_cot_half_over_sq(th), c);
            assert!(ea <= 2.0 * eps, "a({th:e}): rel {ea:e}");
            assert!(eb <= closed.max(2.0 * eps), "b({th:e}): rel {eb:e}");
            assert!(ec <= closed.max(2.0 * eps), "c({th:e}): rel {ec:e}");
        }
        assert_eq!(one_minus_cos_over_sq(0.0), 0.5);
        assert_eq!(theta_minus_sin_over_cube(0.0), 1.0 / 6.0);
        assert_eq!(one_minus_half_cot_half_over_sq(0.0), 1.0 / 12.0);
    }
}
