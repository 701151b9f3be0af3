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
use nalgebra::{Isometry3, Matrix3, Point2, Rotation3, Translation3, UnitQuaternion, Vector3};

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
    let (a, b) = plane_basis(n)?;
    let (ha, hb) = (h * a, h * b);
    let lambda = 0.5 * (ha.norm() + hb.norm());
    let hn = ha.cross(&hb).try_normalize(1e-12)?;
    if !(lambda > 0.0 && lambda.is_finite()) {
        return None;
    }
    // orthogonal Procrustes: the rotation closest to mapping (a, b, n) to (ha, hb, hn) / lambda
    let r = procrustes_in_plane(&ha, &hb, &hn, &a, &b, n)?;
    let t = (h * n / lambda - r * n) * d;
    if !t.iter().all(|x| x.is_finite()) {
        return None;
    }
    Some(Isometry3::from_parts(
        Translation3::from(t),
        UnitQuaternion::from_rotation_matrix(&r),
    ))
}

/// Two unit directions `(a, b)` in the plane of the unit normal `n`, with `(a, b, n)`
/// right-handed: `a` is `n` crossed with the axis least aligned with it.
fn plane_basis(n: &Vector3<f64>) -> Option<(Vector3<f64>, Vector3<f64>)> {
    let axis = if n.x.abs() <= n.y.abs() && n.x.abs() <= n.z.abs() {
        Vector3::x()
    } else if n.y.abs() <= n.z.abs() {
        Vector3::y()
    } else {
        Vector3::z()
    };
    let a = n.cross(&axis).try_normalize(1e-12)?;
    Some((a, n.cross(&a)))
}

/// The rotation nearest `M = [pa, pb, pn] [a, b, n]^T` (Frobenius; [`model::linalg::nearest_rotation`]
/// of `M`) for right-handed orthonormal `(a, b, n)` and a unit `pn` along `pa x pb`, in closed
/// form: `M = [e1, e2, pn] diag(A, 1) [a, b, n]^T` with `e1 = pa / |pa|`, `e2 = pn x e1` and
/// `A` 2 x 2 with `det A > 0`, so the problem leaves `pn` alone and is the planar Procrustes
/// problem of `A`: the turn `atan2(A21 - A12, A11 + A22)` about `pn`. It replaced the 3 x 3 SVD,
/// a third of a query's time over the set (perf on random-occlusion-1001-21).
fn procrustes_in_plane(
    pa: &Vector3<f64>,
    pb: &Vector3<f64>,
    pn: &Vector3<f64>,
    a: &Vector3<f64>,
    b: &Vector3<f64>,
    n: &Vector3<f64>,
) -> Option<Rotation3<f64>> {
    let e1 = pa.try_normalize(1e-12)?;
    let e2 = pn.cross(&e1);
    // A = [[e1.pa, e1.pb], [e2.pa, e2.pb]], e2.pa = 0
    let theta = (-e1.dot(pb)).atan2(pa.norm() + e2.dot(pb));
    let (s, c) = theta.sin_cos();
    let (ra, rb) = (e1 * c + e2 * s, e2 * c - e1 * s);
    let r = ra * a.transpose() + rb * b.transpose() + pn * n.transpose();
    r.iter()
        .all(|v| v.is_finite())
        .then(|| Rotation3::from_matrix_unchecked(r))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The closed form is the SVD's answer on perturbed homographies: scaled, sheared, and far
    /// from a rigid motion (the set's corners at 40 % error give such `H`).
    #[test]
    fn the_planar_procrustes_closed_form_is_the_nearest_rotation_of_the_svd() {
        let mut worst: f64 = 0.0;
        for i in 0..200 {
            let f = |k: u32| ((i * 7 + k * 13) as f64 * 0.618_034).fract() - 0.5;
            let n = Vector3::new(f(1), f(2), 1.0 + f(3)).normalize();
            let (a, b) = plane_basis(&n).expect("a unit normal");
            let r0 = Rotation3::from_euler_angles(3.0 * f(4), 3.0 * f(5), 3.0 * f(6));
            let shear = Matrix3::new(
                1.0 + f(7),
                0.8 * f(8),
                f(9),
                0.8 * f(10),
                1.0 + f(11),
                f(12),
                f(13),
                f(14),
                1.0 + f(15),
            );
            let h = r0.matrix() * shear * (2.0 + f(16));
            let (ha, hb) = (h * a, h * b);
            let hn = ha.cross(&hb).normalize();
            let lambda = 0.5 * (ha.norm() + hb.norm());
            let m = ha / lambda * a.transpose() + hb / lambda * b.transpose() + hn * n.transpose();
            let svd = model::linalg::nearest_rotation(&m).expect("svd");
            let closed = procrustes_in_plane(&(ha / lambda), &(hb / lambda), &hn, &a, &b, &n)
                .expect("closed form");
            worst = worst.max((svd.matrix() - closed.matrix()).amax());
            let rtr = closed.matrix().transpose() * closed.matrix();
            assert!((rtr - Matrix3::identity()).amax() < 1e-12);
            assert!((closed.matrix().determinant() - 1.0).abs() < 1e-12);
        }
        assert!(worst < 1e-9, "{worst}");
    }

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
