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

/// The exponential of a twist `[v; w]`: the rigid motion it produces in unit time.
pub fn exp_twist(xi: &Twist) -> Isometry3<f64> {
    let v = xi.fixed_rows::<3>(0).into_owned();
    let w = xi.fixed_rows::<3>(3).into_owned();
    let theta = w.norm();
    let rot = UnitQuaternion::from_scaled_axis(w);
    let wx = skew(&w);
    // V = I + (1 - cos)/theta^2 [w]x + (theta - sin)/theta^3 [w]x^2
    let (a, b) = if theta < 1e-8 {
        (0.5, 1.0 / 6.0)
    } else {
        (
            (1.0 - theta.cos()) / (theta * theta),
            (theta - theta.sin()) / (theta * theta * theta),
        )
    };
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
pub fn log_body(a: &Isometry3<f64>, b: &Isometry3<f64>) -> Twist {
    let d = a.inverse() * b;
    let w = d.rotation.scaled_axis();
    let theta = w.norm();
    let wx = skew(&w);
    let vinv = if theta < 1e-8 {
        Matrix3::identity() - wx * 0.5 + wx * wx / 12.0
    } else {
        let half = 0.5 * theta;
        Matrix3::identity() - wx * 0.5
            + wx * wx * ((1.0 - half * half.cos() / half.sin()) / (theta * theta))
    };
    let v = vinv * d.translation.vector;
    let mut out = Twist::zeros();
    out.fixed_rows_mut::<3>(0).copy_from(&v);
    out.fixed_rows_mut::<3>(3).copy_from(&w);
    out
}
