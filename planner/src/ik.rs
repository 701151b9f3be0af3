//! Branch-continuation inverse kinematics for the local planner.
//!
//! [`Robot::ik_all`] returns every branch and every `2 pi` alias inside the limits, each with a
//! forward-kinematics residual: about 3 us a call. The local planner calls IK at every step of
//! every edge of the roadmap (tens of millions of calls for 50000 nodes), and only ever wants the
//! solution that continues the previous step. [`IkTracker::solve`] computes the same closest
//! reachable pose as [`Robot::ik_all`] (same construction: keep the camera centre, project the
//! optical axis on the arm plane, best roll; stretch the elbow when out of reach), evaluates the
//! four branches' joint angles only, and returns the branch and alias nearest the seed, or `None`
//! when that solution is outside the joint limits or the pose is singular. About 10x cheaper.
//!
//! The test `ik_tracker_matches_model` checks it against [`Robot::ik_nearest`].

use model::{Robot, Vec5, N_JOINTS};
use nalgebra::{Isometry3, Matrix3, Vector3};
use std::f64::consts::{PI, TAU};

/// Rounding allowed in the elbow's cosine before a pose counts as out of reach.
const REACH_TOLERANCE: f64 = 1e-9;
/// Seed elbow angles beyond this (rad) keep their elbow sign (see [`IkTracker::solve`]).
const ELBOW_SPLIT: f64 = 0.3;

/// Precomputed constants of the analytic IK of one robot.
#[derive(Debug, Clone)]
pub struct IkTracker {
    /// `5R_c^-1` (the mount's rotation, inverted).
    mount_rot_inv: Matrix3<f64>,
    /// Distance from the wrist centre to the camera centre along the optical axis (m).
    wrist_to_camera: f64,
    d1: f64,
    a2: f64,
    a3: f64,
    offset: [f64; N_JOINTS],
    sign: [f64; N_JOINTS],
    lower: Vec5,
    upper: Vec5,
}

impl IkTracker {
    /// Constants of `robot` (which must pass [`Robot::check_structure`]).
    pub fn new(robot: &Robot) -> Self {
        IkTracker {
            mount_rot_inv: robot
                .mount
                .rotation
                .inverse()
                .to_rotation_matrix()
                .into_inner(),
            wrist_to_camera: robot.dh[4].d + robot.mount.translation.vector.z,
            d1: robot.dh[0].d,
            a2: robot.dh[1].a,
            a3: robot.dh[2].a,
            offset: std::array::from_fn(|i| robot.dh[i].offset),
            sign: std::array::from_fn(|i| robot.dh[i].sign),
            lower: robot.lower,
            upper: robot.upper,
        }
    }

    /// The closest reachable configuration to the camera pose `target` on the branch and alias
    /// nearest `seed` (unweighted joint distance), or `None` when it is outside the joint limits
    /// or the pose is singular (optical axis perpendicular to the arm plane). Branches that
    /// cannot continue the seed (the other waist branch; the other elbow when the seed's elbow is
    /// bent by more than 0.3 rad) are not evaluated, so for a pose far from the seed's this may
    /// differ from [`Robot::ik_nearest`]; for a continuation step it is the same.
    pub fn solve(&self, target: &Isometry3<f64>, seed: &Vec5) -> Option<Vec5> {
        self.solve_reach(target, seed).map(|(q, _)| q)
    }

    /// [`Self::solve`], and whether the camera centre was within reach (false: the elbow was
    /// stretched or folded as far as it goes and the centre is missed).
    pub fn solve_reach(&self, target: &Isometry3<f64>, seed: &Vec5) -> Option<(Vec5, bool)> {
        let r_c = target.rotation.to_rotation_matrix();
        let p = target.translation.vector;
        let z_c = r_c * Vector3::z();
        let x_c = r_c * Vector3::x();
        let horizontal = p.xy().norm();
        let phi = if horizontal > 1e-9 {
            p.y.atan2(p.x)
        } else {
            self.sign[0] * seed[0] + self.offset[0]
        };
        let n = Vector3::new(phi.sin(), -phi.cos(), 0.0);
        let z_in = z_c - n * z_c.dot(&n);
        if z_in.norm() < 1e-9 {
            return None;
        }
        let z = z_in.normalize();
        let x_in = x_c - z * x_c.dot(&z);
        let x = if x_in.norm() > 1e-9 {
            x_in.normalize()
        } else {
            n
        };
        let y = z.cross(&x);
        let r_reach = Matrix3::from_columns(&[x, y, z]);
        let r5 = r_reach * self.mount_rot_inv;
        let z5 = r5.column(2).into_owned();
        let x5 = r5.column(0).into_owned();
        let w = p - z * self.wrist_to_camera;
        let (a2, a3) = (self.a2, self.a3);

        // Only the waist branch nearest the seed's waist angle: the other one is pi away in
        // joint 1, never a continuation. Likewise only the seed's elbow sign when the seed's
        // elbow is clearly bent (the other branch is 2 |theta3| away). This is the nearest of the
        // four branches whenever a continuation within a small step exists.
        let seed_t1 = self.sign[0] * seed[0] + self.offset[0];
        let wrap = |a: f64| (a + PI).rem_euclid(TAU) - PI;
        let theta1 = if wrap(phi - seed_t1).abs() <= wrap(phi + PI - seed_t1).abs() {
            phi
        } else {
            phi + PI
        };
        let seed_t3 = self.sign[2] * seed[2] + self.offset[2];
        let elbows: &[f64] = if seed_t3 > ELBOW_SPLIT {
            &[1.0]
        } else if seed_t3 < -ELBOW_SPLIT {
            &[-1.0]
        } else {
            &[1.0, -1.0]
        };
        let mut best: Option<(f64, Vec5)> = None;
        let reached;
        {
            let (s1, c1) = theta1.sin_cos();
            let x1 = Vector3::new(c1, s1, 0.0);
            let z1 = Vector3::new(s1, -c1, 0.0);
            let r = w.dot(&x1);
            let h = w.z - self.d1;
            let c3_raw = (r * r + h * h - a2 * a2 - a3 * a3) / (2.0 * a2 * a3);
            reached = c3_raw.abs() <= 1.0 + REACH_TOLERANCE;
            let c3 = c3_raw.clamp(-1.0, 1.0);
            let acos3 = c3.acos();
            for &elbow in elbows {
                let theta3 = elbow * acos3;
                let theta2 = h.atan2(r) - (a3 * theta3.sin()).atan2(a2 + a3 * theta3.cos());
                let phi3 = theta2 + theta3;
                let x3 = x1 * phi3.cos() + Vector3::z() * phi3.sin();
                let y3 = z1.cross(&x3);
                let theta4 = z5.dot(&x3).atan2(-z5.dot(&y3));
                let x4 = x3 * theta4.cos() + y3 * theta4.sin();
                let theta5 = x5.dot(&z1).atan2(x5.dot(&x4));
                let thetas = [theta1, theta2, theta3, theta4, theta5];
                let q = Vec5::from_fn(|i, _| {
                    let qi = (thetas[i] - self.offset[i]) * self.sign[i];
                    // the alias nearest the seed
                    qi + TAU * ((seed[i] - qi) / TAU).round()
                });
                let d = (q - seed).norm_squared();
                if best.is_none_or(|(bd, _)| d < bd) {
                    best = Some((d, q));
                }
            }
        }
        let (_, mut q) = best?;
        for i in 0..N_JOINTS {
            // tolerate rounding right at the limits, as Robot::ik_all does
            if q[i] < self.lower[i] - 1e-12 || q[i] > self.upper[i] + 1e-12 {
                return None;
            }
            q[i] = q[i].clamp(self.lower[i], self.upper[i]);
        }
        Some((q, reached))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    #[test]
    fn ik_tracker_matches_model() {
        let robot = Robot::crs_a255(0.008);
        let ik = IkTracker::new(&robot);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let mut compared = 0;
        for _ in 0..4000 {
            let q = Vec5::from_fn(|i, _| rng.gen_range(robot.lower[i]..robot.upper[i]));
            // exact poses: the tracker returns the seed itself
            let t = robot.fk(&q);
            let got = ik.solve(&t, &q).expect("reachable pose inside the limits");
            assert!((got - q).amax() < 1e-7, "{got:?} vs {q:?}");
            // a nearby, in general unreachable pose, seeded by q
            let dq = Vec5::from_fn(|_, _| rng.gen_range(-0.05..0.05));
            let mut t2 = robot.fk(&(q + dq));
            t2.append_translation_mut(&nalgebra::Translation3::new(0.003, -0.002, 0.001));
            t2.rotation =
                nalgebra::UnitQuaternion::from_scaled_axis(Vector3::new(0.02, 0.01, -0.03))
                    * t2.rotation;
            let model = robot.ik_nearest(&t2, &q);
            if let (Some(a), Ok(b)) = (ik.solve(&t2, &q), model) {
                assert!((a - b.q).amax() < 1e-9, "{a:?} vs {:?}", b.q);
                compared += 1;
            }
        }
        assert!(compared > 3000, "{compared}");
    }
}
