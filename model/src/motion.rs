//! How far the arm's bodies can move along a joint path: the bound of Schwarzer, Saha & Latombe
//! ("Exact collision checking of robot paths", the thesis's [74]; the thesis, Sec. 3.5.2, only says
//! "collision checking"). The planner's edge check and the controller's execution guard both
//! certify motions with it against [`crate::Scene::clearance`].
//!
//! **The bound.** Along a joint path with total variation `TV_i = sum |dq_i|` per joint, every body
//! point moves at most `D = sum_i TV_i rho_i`, where `rho_5 = r_5(q_a)` and
//! `rho_i = r_i(q_a) + sum_{j>i} TV_j rho_j`, and `r_i(q)` ([`lever_arms`]) is the largest distance
//! from joint axis `i` to any point of a body that joint `i` moves (capsule end points plus radius,
//! the 8 corners of the camera box). The recursion accounts for `r_i` growing as the joints beyond
//! `i` move (joints before `i` move the axis and the bodies together). Every pair the scene checks
//! has at most one moving side or shares the joints before the two bodies, so `D` also bounds how
//! fast any checked distance can shrink: a configuration reached from `q_a` with per-joint
//! variations `TV` has a clearance of at least `clearance(q_a) - D`.

use crate::{Robot, Vec5, N_JOINTS};
use nalgebra::{Point3, Vector3};

/// `r_i(q)` of the module docs for the five joints (m).
pub fn lever_arms(robot: &Robot, q: &Vec5) -> [f64; N_JOINTS] {
    let frames = robot.link_frames(q);
    let origin = |i: usize| Point3::from(frames[i].translation.vector);
    let cb = &robot.camera_body;
    let h = cb.half_extents.abs();
    let cam: [Point3<f64>; 8] = std::array::from_fn(|k| {
        let s = |bit: usize| if k & (1 << bit) != 0 { 1.0 } else { -1.0 };
        frames[N_JOINTS]
            * Point3::from(cb.center + Vector3::new(s(0) * h.x, s(1) * h.y, s(2) * h.z))
    });
    let mut r = [0.0; N_JOINTS];
    for (i, ri) in r.iter_mut().enumerate() {
        // joint i+1 turns about z_i through o_i (frame i) and moves frames i+1..=5
        let axis_o = origin(i);
        let axis_z = frames[i].rotation * Vector3::z();
        let dist = |p: &Point3<f64>| {
            let v = p - axis_o;
            (v - axis_z * v.dot(&axis_z)).norm()
        };
        let mut m: f64 = 0.0;
        for l in &robot.links {
            if l.from_frame.max(l.to_frame) > i
                && l.from_frame <= N_JOINTS
                && l.to_frame <= N_JOINTS
            {
                m = m.max(dist(&origin(l.from_frame)).max(dist(&origin(l.to_frame))) + l.radius);
            }
        }
        if i == 0 {
            // the base column turns with the waist (it is symmetric about z0, kept for safety)
            m = m.max(dist(&origin(0)).max(dist(&origin(1))) + robot.base_radius);
        }
        for p in &cam {
            m = m.max(dist(p));
        }
        *ri = m;
    }
    r
}

/// The bound `D` of the module docs for a joint path with total variations `tv`, lever arms
/// `r` measured at its start.
pub fn displacement_bound(r: &[f64; N_JOINTS], tv: &[f64; N_JOINTS]) -> f64 {
    let mut rho = [0.0; N_JOINTS];
    let mut beyond = 0.0; // sum_{j>i} TV_j rho_j
    let mut d = 0.0;
    for i in (0..N_JOINTS).rev() {
        rho[i] = r[i] + beyond;
        beyond += tv[i] * rho[i];
        d += tv[i] * rho[i];
    }
    d
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// The bound really bounds the motion of every body point: compare with the sampled motion of
    /// capsule end points and camera corners along random chords.
    #[test]
    fn displacement_bound_covers_sampled_motion() {
        let robot = Robot::crs_a255(0.008);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let points = |q: &Vec5| -> Vec<Point3<f64>> {
            let f = robot.link_frames(q);
            let mut v: Vec<Point3<f64>> = (0..=N_JOINTS)
                .map(|i| Point3::from(f[i].translation.vector))
                .collect();
            let cb = &robot.camera_body;
            for k in 0..8 {
                let s = |bit: usize| if k & (1 << bit) != 0 { 1.0 } else { -1.0 };
                let h = cb.half_extents;
                v.push(
                    f[N_JOINTS]
                        * Point3::from(
                            cb.center + Vector3::new(s(0) * h.x, s(1) * h.y, s(2) * h.z),
                        ),
                );
            }
            v
        };
        for _ in 0..300 {
            let a = Vec5::from_fn(|i, _| rng.gen_range(robot.lower[i]..robot.upper[i]));
            let d = Vec5::from_fn(|_, _| rng.gen_range(-0.6..0.6));
            let tv: [f64; N_JOINTS] = std::array::from_fn(|i| d[i].abs());
            let bound = displacement_bound(&lever_arms(&robot, &a), &tv);
            let pa = points(&a);
            for k in 1..=50 {
                let q = a + d * (f64::from(k) / 50.0);
                for (p0, p1) in pa.iter().zip(points(&q)) {
                    assert!((p1 - p0).norm() <= bound + 1e-12);
                }
            }
        }
    }
}
