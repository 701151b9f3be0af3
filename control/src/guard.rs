//! The execution guard (not in the thesis): before a command is sent, the configurations it can
//! lead to, braking included, are checked against the collision scene and the joint limits, each
//! with a margin (`[control] min_clearance_m`, `[control] joint_limit_margin_deg`). The plan was
//! checked, but the executed path is not the planned one: under calibration error image-space
//! tracking deviates from it by tens of degrees in joint space.
//!
//! ## What is predicted
//! The plant holds by braking every joint at `accel_share * max_acceleration` (the plant's
//! `BRAKING_MARGIN`, the same 0.8), so from a joint at `q` moving at `v` the arm can stop at
//! `q + v |v| / (2 a)`. The guard covers, per joint, the interval spanned by the measured joint,
//! the new command and the stops from both (with the measured and the commanded velocity): a box
//! `B` in joint space that holds the arm until it stops if the next cycle holds.
//!
//! ## The checks
//! - **Joint limits**: `B` must stay `joint_limit_margin` inside each limit. A joint already in
//!   that band (a start next to a limit) may stay there, but not go deeper.
//! - **Clearance**: every configuration of `B` must keep `min_clearance` from every checked pair.
//!   From the box centre `c` with half widths `w`, every configuration of `B` has a clearance of at
//!   least `clearance(c) - D(r(c), w)` ([`model::motion`]); a box that this does not certify is
//!   split along its widest lever-arm-weighted joint, up to the guard's query cap (by default
//!   [`MAX_CLEARANCE_QUERIES`], [`Guard::with_max_queries`]). A box still not certified then
//!   counts as a violation (the guard never passes what it cannot prove).
//!
//! On a violation the command is not sent: the controller holds (the plant brakes, within the box
//! the previous cycle certified) and latches `would_collide` or `would_pass_joint_limit`.

use model::motion::{displacement_bound, lever_arms};
use model::scene::{Contact, Obstacle};
use model::{Robot, Scene, Vec5, N_JOINTS};

/// Largest number of clearance queries one check makes (each a few microseconds). At 8, a
/// random scene whose goal keeps 7.9 mm from the base was stopped 0.5 s before it (its braking
/// box, about 5 deg wide in the shoulder at 36 deg/s, was not certified in 8); 32 certify it.
pub const MAX_CLEARANCE_QUERIES: usize = 32;

/// The guard of one run: the scene and the margins.
#[derive(Debug, Clone)]
pub struct Guard {
    scene: Scene,
    /// `[control] min_clearance_m` (m).
    pub min_clearance_m: f64,
    /// `[control] joint_limit_margin_deg`, in rad.
    pub joint_limit_margin_rad: f64,
    /// Braking deceleration of each joint (rad/s^2).
    brake: Vec5,
    /// The clearance queries one check may make ([`MAX_CLEARANCE_QUERIES`]).
    max_queries: usize,
}

/// Why the guard refused a command.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Violation {
    /// A configuration the command can lead to comes closer than the margin to a body.
    Collision {
        /// The nearest pair found, when the scene has one.
        pair: Option<Contact>,
        /// The certified lower bound of the clearance over the predicted motion (m; <= 0 in
        /// contact).
        clearance_m: f64,
        /// The margin (m).
        margin_m: f64,
    },
    /// The command's motion goes deeper into the band next to a joint limit.
    JointLimit {
        /// Joint index (0-based).
        joint: usize,
        /// How far inside the limit the motion can reach (rad; negative: past it).
        inside_rad: f64,
        /// The margin (rad).
        margin_rad: f64,
    },
}

impl std::fmt::Display for Violation {
    /// E.g. `would_collide: camera vs obstacle 0, clearance 8.0 mm (margin 5.0 mm)`.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Violation::Collision {
                pair,
                clearance_m,
                margin_m,
            } => {
                f.write_str("would_collide: ")?;
                if let Some(p) = pair {
                    write!(f, "{p}, ")?;
                }
                write!(
                    f,
                    "clearance {:.1} mm (margin {:.1} mm)",
                    clearance_m * 1e3,
                    margin_m * 1e3
                )
            }
            Violation::JointLimit {
                joint,
                inside_rad,
                margin_rad,
            } => write!(
                f,
                "would_pass_joint_limit: joint {} within {:.2} deg of its limit (margin {:.2} deg)",
                joint + 1,
                inside_rad.to_degrees(),
                margin_rad.to_degrees()
            ),
        }
    }
}

/// The arm's state and the new command, as the guard sees them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Motion {
    /// Measured joints (rad) and velocities (rad/s).
    pub q_meas: Vec5,
    pub qdot_meas: Vec5,
    /// The command (rad) and its feed-forward velocity (rad/s).
    pub q_cmd: Vec5,
    pub qdot_cmd: Vec5,
}

impl Guard {
    /// The guard for a scene, with the margins (m, rad) and the braking deceleration of each
    /// joint (rad/s^2).
    pub fn new(
        obstacles: Vec<Obstacle>,
        floor_z: Option<f64>,
        min_clearance_m: f64,
        joint_limit_margin_rad: f64,
        brake: Vec5,
    ) -> Guard {
        Guard {
            scene: Scene::new(obstacles, floor_z),
            min_clearance_m,
            joint_limit_margin_rad,
            brake,
            max_queries: MAX_CLEARANCE_QUERIES,
        }
    }

    /// The same guard with at most `n` (at least 1) clearance queries per check.
    pub fn with_max_queries(mut self, n: usize) -> Guard {
        self.max_queries = n.max(1);
        self
    }

    /// The joint box `B` of the module docs: per joint `(lo, hi)` (rad).
    pub fn predicted_box(&self, m: &Motion) -> (Vec5, Vec5) {
        let stop = |q: &Vec5, v: &Vec5| {
            Vec5::from_fn(|i, _| q[i] + v[i] * v[i].abs() / (2.0 * self.brake[i]))
        };
        let pts = [
            m.q_meas,
            m.q_cmd,
            stop(&m.q_meas, &m.qdot_meas),
            stop(&m.q_cmd, &m.qdot_cmd),
        ];
        let lo = Vec5::from_fn(|i, _| pts.iter().map(|p| p[i]).fold(f64::INFINITY, f64::min));
        let hi = Vec5::from_fn(|i, _| pts.iter().map(|p| p[i]).fold(f64::NEG_INFINITY, f64::max));
        (lo, hi)
    }

    /// Checks a command ([`Motion`]); `Ok` with the certified clearance (m) over the predicted
    /// motion, or the violation.
    pub fn check(&self, robot: &Robot, m: &Motion) -> Result<f64, Violation> {
        let (lo, hi) = self.predicted_box(m);
        self.check_limits(robot, &m.q_meas, &lo, &hi)?;
        self.check_clearance(robot, &lo, &hi)
    }

    fn check_limits(
        &self,
        robot: &Robot,
        q_meas: &Vec5,
        lo: &Vec5,
        hi: &Vec5,
    ) -> Result<(), Violation> {
        let margin = self.joint_limit_margin_rad;
        // A joint may stay in the band it is in, never go deeper (1 nrad of rounding).
        const DEEPER: f64 = 1e-9;
        for i in 0..N_JOINTS {
            let below = lo[i] - robot.lower[i];
            let above = robot.upper[i] - hi[i];
            let deeper_low = below < margin && lo[i] < q_meas[i] - DEEPER;
            let deeper_high = above < margin && hi[i] > q_meas[i] + DEEPER;
            if deeper_low || deeper_high || !(below.is_finite() && above.is_finite()) {
                return Err(Violation::JointLimit {
                    joint: i,
                    inside_rad: if deeper_low { below } else { above },
                    margin_rad: margin,
                });
            }
        }
        Ok(())
    }

    fn check_clearance(&self, robot: &Robot, lo: &Vec5, hi: &Vec5) -> Result<f64, Violation> {
        let margin = self.min_clearance_m;
        let mut stack = vec![(*lo, *hi)];
        let mut queries = 0;
        let mut certified = f64::INFINITY;
        while let Some((a, b)) = stack.pop() {
            let centre = (a + b) * 0.5;
            let half: [f64; N_JOINTS] = std::array::from_fn(|i| 0.5 * (b[i] - a[i]));
            queries += 1;
            let (c, pair) = self.scene.nearest(robot, &centre);
            let r = lever_arms(robot, &centre);
            let bound = c - displacement_bound(&r, &half);
            if bound >= margin {
                certified = certified.min(bound);
                continue;
            }
            if c < margin || queries + stack.len() + 2 > self.max_queries {
                return Err(Violation::Collision {
                    pair,
                    clearance_m: if c < margin { c } else { bound },
                    margin_m: margin,
                });
            }
            // split along the joint whose motion moves the bodies the most
            let k = (0..N_JOINTS)
                .max_by(|&x, &y| (r[x] * half[x]).total_cmp(&(r[y] * half[y])))
                .unwrap_or(0);
            let (mut a2, mut b1) = (a, b);
            b1[k] = centre[k];
            a2[k] = centre[k];
            stack.push((a2, b));
            stack.push((a, b1));
        }
        Ok(certified)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Point3, UnitQuaternion, Vector3};

    fn guard(obstacles: Vec<Obstacle>) -> (Robot, Guard) {
        let robot = Robot::crs_a255(0.008);
        let brake = robot.max_acceleration * 0.8;
        (
            robot,
            Guard::new(obstacles, Some(-0.05), 0.005, 0.5f64.to_radians(), brake),
        )
    }

    fn at_rest(q: Vec5) -> Motion {
        Motion {
            q_meas: q,
            qdot_meas: Vec5::zeros(),
            q_cmd: q,
            qdot_cmd: Vec5::zeros(),
        }
    }

    #[test]
    fn a_command_at_rest_far_from_everything_passes() {
        let (robot, g) = guard(vec![]);
        let q = Vec5::new(0.0, 0.8, -1.2, -0.6, 0.0);
        let c = g.check(&robot, &at_rest(q)).expect("free");
        assert!(c > 0.005);
    }

    #[test]
    fn the_braking_distance_is_part_of_the_prediction() {
        let (_robot, g) = guard(vec![]);
        let q = Vec5::new(0.0, 0.8, -1.2, -0.6, 0.0);
        let mut m = at_rest(q);
        m.qdot_cmd[0] = 2.0;
        let (lo, hi) = g.predicted_box(&m);
        // 2^2 / (2 * 0.8 * 8.7) = 0.287 rad
        assert!((hi[0] - q[0] - 4.0 / (2.0 * 0.8 * 8.7)).abs() < 1e-12);
        assert_eq!(lo[0], q[0]);
    }

    #[test]
    fn a_motion_that_brakes_into_a_box_is_refused_with_the_pair_named() {
        let robot = Robot::crs_a255(0.008);
        let q = Vec5::new(0.0, 0.8, -1.2, -0.6, 0.0);
        // a box 3 cm beyond the camera along the waist's turn
        let cam = robot.fk(&q).translation.vector;
        let probe = Vec5::new(0.15, 0.8, -1.2, -0.6, 0.0);
        let ahead = robot.fk(&probe).translation.vector;
        let b = Obstacle::new(
            Point3::from(ahead + (ahead - cam).normalize() * 0.03),
            Vector3::new(0.01, 0.01, 0.01),
            UnitQuaternion::identity(),
        );
        let (_, g) = guard(vec![b]);
        assert!(g.check(&robot, &at_rest(q)).is_ok());
        let mut m = at_rest(q);
        m.qdot_meas[0] = 2.5;
        m.qdot_cmd[0] = 2.5;
        let v = g.check(&robot, &m).expect_err("brakes into the box");
        let text = v.to_string();
        assert!(text.starts_with("would_collide: "), "{text}");
        assert!(text.contains("vs obstacle 0"), "{text}");
    }

    #[test]
    fn a_joint_in_the_limit_band_may_leave_it_but_not_go_deeper() {
        let (robot, g) = guard(vec![]);
        let mut q = Vec5::new(0.0, 0.8, -1.2, -0.6, 0.0);
        q[0] = robot.upper[0] - 0.2f64.to_radians();
        let mut m = at_rest(q);
        assert!(g.check(&robot, &m).is_ok(), "resting in the band");
        m.q_cmd[0] = q[0] - 0.001;
        m.qdot_cmd[0] = -1.0;
        assert!(g.check(&robot, &m).is_ok(), "leaving the band");
        m.q_cmd[0] = q[0] + 0.0001;
        m.qdot_cmd[0] = 0.1;
        let v = g.check(&robot, &m).expect_err("deeper");
        assert!(matches!(v, Violation::JointLimit { joint: 0, .. }), "{v}");
        assert!(v.to_string().starts_with("would_pass_joint_limit: joint 1"));
    }
}
