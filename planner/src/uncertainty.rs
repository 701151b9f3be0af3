//! Planning over an intrinsics uncertainty set (`[estimate] intrinsics_uncertainty`).
//!
//! The tracking law servoes the image to the planned `s*(t)` (Eq. 3.29). With intrinsics `C`
//! other than the estimate `C^`, the camera that shows `s*(t)` stands elsewhere, so the obstacles'
//! images move relative to the target's. A [`Hypothesis`] `C` of the set
//! ([`model::camera::IntrinsicsBox`]) re-does what the planner did with `C^`:
//! 1. **Reconstruction.** The homography of the measured images, decomposed with `C` (Eq. 3.1,
//!    2.15). Of its visible candidates, it takes the one whose normal is closest to the nominal
//!    one, scaled by `d*` (Eq. 3.2). So `C` enters the reconstruction, not only the projection.
//! 2. **Pose.** At a planned state with nominal camera pose `bT_k`, the planned image is the
//!    initial one moved by the plane's pixel homography `kG_i = C^ (kR_i + kt_i n_i^T / d_i) C^-1`
//!    (Eq. 3.5).
//!    - Under `C` the same pixels give `H = C^-1 kG_i C`. With the hypothesis's plane `(n, d)`
//!      in `F_i`, `H = lambda (R + t n^T / d)`.
//!    - So `R` is the rotation closest to `H` on two directions in the plane and on their
//!      normal (orthogonal Procrustes), and `t = d (H n / lambda - R n)`.
//!    - The thesis is silent on this pose; the nominal hypothesis (`C = C^`) gives back `bT_k`
//!      exactly.
//! 3. **View.** The hypothesis's target points and the obstacles are projected with `C` from
//!    that pose, under the same checks as the nominal view ([`crate::view::View`]).
//!
//! Its image at that pose can differ from `s*(t)` by the part of `s*(t)` that no pose explains
//! under `C`. The checks apply to the image it predicts, which is conservative for the field of
//! view.
//!
//! The planner checks the 16 corners of the set. The map from `C` to the image is nonlinear, so
//! the corners alone do not bound it; the test `planner/tests/uncertainty.rs` checks planned paths
//! against 1000 samples of the set besides its corners.

use model::camera::IntrinsicsBox;
use model::homography::{self, Reconstruction};
use model::Intrinsics;
use nalgebra::{Isometry3, Matrix3, Point2, Translation3, UnitQuaternion, Vector3};

/// One intrinsics hypothesis: `C` and the reconstruction the measured images give under it.
#[derive(Debug, Clone)]
pub struct Hypothesis {
    pub k: Intrinsics,
    pub recon: Reconstruction,
}

impl Hypothesis {
    /// The reconstruction under `k` (module docs, step 1): `None` when no decomposition under `k`
    /// puts the target in front of both cameras. Those intrinsics cannot have taken the measured
    /// images, so the set does not need them.
    pub fn new(
        k: Intrinsics,
        nominal: &Reconstruction,
        s_init: &[Point2<f64>],
        s_desired: &[Point2<f64>],
    ) -> Option<Hypothesis> {
        let (vis, _) = homography::visible_decompositions(&k, s_desired, s_init).ok()?;
        // the nominal normal in the desired frame: n* = iR_*^T n_i
        let (n_i, _) = nominal.plane_initial();
        let hint = nominal.desired_pose_in_initial().rotation.inverse() * n_i;
        let mut cand = homography::closest_normal(&vis, &hint)?;
        if cand.is_rotation_only() {
            cand.n = hint;
        }
        let recon = Reconstruction::new(&cand, nominal.d_star(), &k, s_init).ok()?;
        Some(Hypothesis { k, recon })
    }

    /// The hypotheses of the corners of `set` (module docs) for the nominal reconstruction, and how
    /// many corners no decomposition explains.
    pub fn corners(
        set: &IntrinsicsBox,
        nominal: &Reconstruction,
        s_init: &[Point2<f64>],
        s_desired: &[Point2<f64>],
    ) -> (Vec<Hypothesis>, usize) {
        let mut out = Vec::new();
        let mut dropped = 0;
        for k in set.corners() {
            match Hypothesis::new(k, nominal, s_init, s_desired) {
                Some(h) => out.push(h),
                None => dropped += 1,
            }
        }
        (out, dropped)
    }

    /// `kT_i` under this hypothesis for the pixel homography `g = kG_i` of the planned image
    /// (module docs, step 2). `None` when `g` maps the plane's directions to nothing.
    pub fn pose_for(&self, g: &Matrix3<f64>) -> Option<Isometry3<f64>> {
        let h = self.k.inverse_matrix() * g * self.k.matrix();
        let (n, d) = self.recon.plane_initial();
        plane_pose(&h, &n, d)
    }
}

/// `kT_i` with `h ~ lambda (R + t n^T / d)` for the unit plane normal `n` at distance `d` in
/// `F_i` (module docs, step 2).
pub fn plane_pose(h: &Matrix3<f64>, n: &Vector3<f64>, d: f64) -> Option<Isometry3<f64>> {
    // a unit direction in the plane: n crossed with the axis least aligned with it
    let axis = if n.x.abs() <= n.y.abs() && n.x.abs() <= n.z.abs() {
        Vector3::x()
    } else if n.y.abs() <= n.z.abs() {
        Vector3::y()
    } else {
        Vector3::z()
    };
    let a = n.cross(&axis).try_normalize(1e-12)?;
    let b = n.cross(&a);
    let (ha, hb) = (h * a, h * b);
    let lambda = 0.5 * (ha.norm() + hb.norm());
    let hn = ha.cross(&hb).try_normalize(1e-12)?;
    if !(lambda > 0.0 && lambda.is_finite()) {
        return None;
    }
    // orthogonal Procrustes: the rotation closest to mapping (a, b, n) to (ha, hb, hn) / lambda
    let m = ha / lambda * a.transpose() + hb / lambda * b.transpose() + hn * n.transpose();
    let r = model::linalg::nearest_rotation(&m)?;
    let t = (h * n / lambda - r * n) * d;
    if !t.iter().all(|x| x.is_finite()) {
        return None;
    }
    Some(Isometry3::from_parts(
        Translation3::from(t),
        UnitQuaternion::from_rotation_matrix(&r),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Rotation3;

    #[test]
    fn the_plane_pose_recovers_a_rigid_motion_from_its_homography() {
        let r = Rotation3::from_euler_angles(0.2, -0.3, 0.5);
        let t = Vector3::new(0.05, -0.02, 0.1);
        let n = Vector3::new(0.1, -0.2, 1.0).normalize();
        let d = 0.4;
        let h = (r.matrix() + t * n.transpose() / d) * 2.5;
        let pose = plane_pose(&h, &n, d).expect("pose");
        assert!((pose.translation.vector - t).norm() < 1e-12);
        assert!(pose.rotation.to_rotation_matrix().angle_to(&r) < 1e-12);
    }
}
