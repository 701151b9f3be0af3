//! The local planner `Delta` (Sec. 3.5.3): a straight line in the workspace (linear in the camera
//! centre, SLERP in orientation; Algorithm 2), followed by inverse kinematics at each step, and
//! the exact collision check of the resulting joint path.
//!
//! ## The local path is what the arm really does
//! A 5-DOF arm cannot follow an arbitrary SE(3) line (NOTES.md). At each step the IK returns the
//! closest reachable pose ([`crate::ik::IkTracker`], the construction of [`Robot::ik_all`])
//! continuing the previous step. The local path **is** the polyline in joint space through those
//! configurations (the reference's `q(t)` is also linear in joint space between its samples), and
//! every constraint is checked on that polyline. The edge is dropped when
//! - the IK fails or the continued branch leaves the joint limits ([`LocalFailure::Limits`]),
//! - a step cannot be made smaller than [`MAX_JOINT_STEP`] even at a path-fraction step of
//!   [`MIN_PATH_STEP`]: the IK jumps (a branch switch, a 2 pi alias or a singularity;
//!   [`LocalFailure::Jump`]),
//! - the path does not end at the far node's configuration ([`LocalFailure::EndMismatch`]),
//! - a state is on another elbow branch than the first ([`Robot::branch`], not in the thesis;
//!   [`LocalFailure::Jump`]): at the edge of the reach the closest reachable pose passes the
//!   stretched elbow onto the other elbow, which the image-space controller, following the
//!   camera, does not do (a random scene's plan did and the run ended at a joint limit).
//!
//! The path of an edge is computed from the first to the second configuration given; the roadmap
//! computes it from the lower node index to the higher and reverses it when walking the other
//! way, so an edge is one fixed path whichever way it is used.
//!
//! ## Exact (conservative) collision checking between checked states
//! The scheme of Schwarzer, Saha & Latombe ("Exact collision checking of robot paths", the
//! thesis's [74]): a piece of path between states `a` and `b` is free when a bound `D` on how far
//! any point of the arm can move along it is below `c(a) + c(b)`, the sum of the clearances at the
//! ends ([`Scene::clearance`], a certified lower bound). Otherwise the piece is split at its
//! middle and both halves are checked; a state with `c <= 0` is a collision.
//!
//! **The bound used.** Along a joint path with total variation `TV_i = sum |dq_i|` per joint,
//! every body point moves at most `D = sum_i TV_i rho_i`, where
//! `rho_5 = r_5(q_a)` and `rho_i = r_i(q_a) + sum_{j>i} TV_j rho_j`, and `r_i(q)` is the largest
//! distance from joint axis `i` to any point of a body that joint `i` moves (capsule end points
//! plus radius, the 8 corners of the camera box). The recursion accounts for `r_i` growing as the
//! joints beyond `i` move (joints before `i` move the axis and the bodies together). Every checked
//! pair has at most one moving side or shares the joints before the two bodies, so `D` also bounds
//! how fast any checked distance can shrink. Pieces are ranges of polyline vertices first, then
//! halves of a single joint-space chord; a chord shorter than [`MIN_CHORD`] that is still not
//! certified counts as a collision ([`LocalFailure::Uncertified`], a grazing contact).

use crate::ik::IkTracker;
use model::motion::{displacement_bound, lever_arms};
use model::{se3, Branch, Robot, Scene, Vec5, N_JOINTS};
use nalgebra::Isometry3;

/// Largest joint step (rad, any joint) between two consecutive IK states of a local path.
pub const MAX_JOINT_STEP: f64 = 0.1;
/// The local planner's revision, part of the roadmap key ([`crate::roadmap::RoadmapKey`]): 2
/// keeps every local path on its first state's IK branch ([`Robot::branch`]).
pub const REVISION: u32 = 2;
/// Smallest step in the path fraction `s` in [0, 1]; a step still above [`MAX_JOINT_STEP`] at
/// this size is a jump.
pub const MIN_PATH_STEP: f64 = 1.0 / 4096.0;
/// The far end's IK state must match the far node's configuration within this (rad, any joint).
pub const END_TOLERANCE: f64 = 1e-6;
/// A joint chord shorter than this (rad, any joint) that the clearance bound cannot certify is
/// reported as a collision.
pub const MIN_CHORD: f64 = 1e-7;

/// An end inside the [`Margins`] keeps at least this share of each ([`Margins::at_end`]).
pub use model::scenario::END_MARGIN_FLOOR;
/// The paths of an end inside the [`Margins`] keep this share of the end's own distance.
pub const END_MARGIN_KEEP: f64 = 0.9;

/// Why a local path was rejected.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum LocalFailure {
    /// The continued IK branch leaves the joint limits or the pose is singular.
    Limits,
    /// The IK jumps between branches (or aliases) somewhere along the path.
    Jump,
    /// The path ends at a configuration other than the far node's.
    EndMismatch,
    /// A checked state collides.
    Collision,
    /// The clearance bound cannot certify a vanishingly short piece (grazing contact).
    Uncertified,
    /// The workspace line leaves the arm's reach: the IK state stretches (or folds) the elbow
    /// and misses the pose ([`LocalPlanner::reach_only`]).
    OutOfReach,
}

impl std::fmt::Display for LocalFailure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            LocalFailure::Limits => "leaves the joint limits (or a singular pose)",
            LocalFailure::Jump => "the inverse kinematics jumps between branches",
            LocalFailure::EndMismatch => "does not end at the far configuration",
            LocalFailure::Collision => "collides",
            LocalFailure::Uncertified => "grazes an obstacle (cannot be certified free)",
            LocalFailure::OutOfReach => "the workspace line leaves the arm's reach",
        })
    }
}

/// Counters of the work done by the local planner.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LocalStats {
    /// IK evaluations.
    pub ik_states: u64,
    /// Collision-checked states (clearance queries).
    pub checked_states: u64,
}

impl std::ops::AddAssign for LocalStats {
    fn add_assign(&mut self, o: Self) {
        self.ik_states += o.ik_states;
        self.checked_states += o.checked_states;
    }
}

/// The planner's safety margins (`[planner] joint_limit_margin_deg`, `[planner]
/// min_clearance_m`): every checked state keeps them, so the path leaves the execution guard's
/// (smaller) margins room for the tracking error. Not in the thesis.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Margins {
    /// Distance every state keeps from each joint limit (rad).
    pub joint_rad: f64,
    /// Clearance every state (and every point between checked states) keeps (m).
    pub clearance_m: f64,
}

impl Margins {
    /// The margins of a scenario's `[planner]` section.
    pub fn from_config(c: &model::scenario::PlannerConfig) -> Margins {
        Margins {
            joint_rad: c.joint_limit_margin_deg.to_radians(),
            clearance_m: c.min_clearance_m,
        }
    }

    /// True when `q` keeps the joint-limit margin.
    pub fn within_limits(&self, robot: &Robot, q: &Vec5) -> bool {
        (0..N_JOINTS).all(|i| {
            q[i] >= robot.lower[i] + self.joint_rad && q[i] <= robot.upper[i] - self.joint_rad
        })
    }

    /// Checks one configuration against both margins (one clearance query).
    pub fn check_state(&self, robot: &Robot, scene: &Scene, q: &Vec5) -> Result<(), MarginFault> {
        if !self.within_limits(robot, q) {
            return Err(MarginFault::JointLimit(Margins::limit_distance(robot, q)));
        }
        let c = scene.clearance(robot, q);
        if c <= self.clearance_m {
            return Err(MarginFault::Clearance(c));
        }
        Ok(())
    }

    /// The margins of the paths that leave or reach the end `q` (`q_init`, a goal; not in the
    /// thesis). Where `q` keeps these margins, these. Where it is inside one but keeps
    /// [`END_MARGIN_FLOOR`] of it, [`END_MARGIN_KEEP`] of its own distance: the arm starts where
    /// it is and the goal is where the image says, so a path may leave such an end but never
    /// comes much closer to the limit or the body. Closer than the floor: the fault.
    pub fn at_end(&self, robot: &Robot, scene: &Scene, q: &Vec5) -> Result<Margins, MarginFault> {
        let limit = Margins::limit_distance(robot, q);
        if limit < END_MARGIN_FLOOR * self.joint_rad {
            return Err(MarginFault::JointLimit(limit));
        }
        let c = scene.clearance(robot, q);
        if !(c > END_MARGIN_FLOOR * self.clearance_m) {
            return Err(MarginFault::Clearance(c));
        }
        Ok(Margins {
            joint_rad: self.joint_rad.min(END_MARGIN_KEEP * limit),
            clearance_m: self.clearance_m.min(END_MARGIN_KEEP * c),
        })
    }

    /// The smaller of each margin.
    pub fn min(&self, other: &Margins) -> Margins {
        Margins {
            joint_rad: self.joint_rad.min(other.joint_rad),
            clearance_m: self.clearance_m.min(other.clearance_m),
        }
    }

    /// The smallest distance (rad) of `q` to a joint limit.
    pub fn limit_distance(robot: &Robot, q: &Vec5) -> f64 {
        (0..N_JOINTS)
            .map(|i| (q[i] - robot.lower[i]).min(robot.upper[i] - q[i]))
            .fold(f64::INFINITY, f64::min)
    }
}

/// Why a configuration breaks the [`Margins`].
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum MarginFault {
    /// Closer to a joint limit than `[planner] joint_limit_margin_deg` (the distance, rad).
    #[error("{:.2} deg from a joint limit, inside [planner] joint_limit_margin_deg", .0.to_degrees())]
    JointLimit(f64),
    /// Closer to a body than `[planner] min_clearance_m` (the clearance, m).
    #[error("clearance {:.1} mm, under [planner] min_clearance_m", .0 * 1e3)]
    Clearance(f64),
}

/// The local planner of one robot in one scene.
#[derive(Debug, Clone)]
pub struct LocalPlanner<'a> {
    pub robot: &'a Robot,
    pub scene: &'a Scene,
    /// The margins every checked state keeps (none by default).
    pub margins: Margins,
    /// The elbow branch every state must meet ([`Robot::branch`]); `None`: each path's first
    /// state's (the roadmap, which knows no query).
    pub branch: Option<Branch>,
    /// Refuse a workspace line that leaves the arm's reach ([`LocalFailure::OutOfReach`])
    /// instead of following the reach's edge with the elbow stretched (off by default: the
    /// roadmap's edges are the same with or without it at query time, which sets it).
    pub reach_only: bool,
    ik: IkTracker,
}

/// The elbow branch of a path from `qa` to `qb`: `qa`'s side ([`Robot::elbow_side`], which the
/// controller keeps even inside the stretched band), or `qb`'s branch where `qa` is exactly
/// stretched; `None` when neither has one. Checking each local path against its own first state
/// is not enough: a path of edges each starting near the stretched elbow can pass onto the other
/// elbow (thesis-occlusion's 50 000-node path went from +16 deg to -47.6 deg and back to -9 deg,
/// and its smooth curve was rejected for it); and a start inside the band must not leave it on
/// the other side (a random scene's plan went from -13 deg to +77 deg, while the arm kept to
/// -77 deg and met its shoulder limit).
pub fn path_branch(robot: &Robot, qa: &Vec5, qb: &Vec5) -> Option<Branch> {
    [robot.elbow_side(qa), robot.branch(qb)]
        .into_iter()
        .find(|b| b.0 != 0)
}

impl<'a> LocalPlanner<'a> {
    pub fn new(robot: &'a Robot, scene: &'a Scene) -> Self {
        LocalPlanner {
            robot,
            scene,
            margins: Margins::default(),
            branch: None,
            reach_only: false,
            ik: IkTracker::new(robot),
        }
    }

    /// The same planner keeping `margins`.
    pub fn with_margins(mut self, margins: Margins) -> Self {
        self.margins = margins;
        self
    }

    /// The same planner refusing workspace lines out of reach ([`Self::reach_only`]).
    pub fn reach_only(mut self) -> Self {
        self.reach_only = true;
        self
    }

    /// The same planner keeping every state on `branch` (`None`: each path's first state's).
    pub fn with_branch(mut self, branch: Option<Branch>) -> Self {
        self.branch = branch;
        self
    }

    /// The branch a path from `first` must keep: [`Self::branch`], else `first`'s.
    pub fn branch_from(&self, first: &Vec5) -> Branch {
        self.branch.unwrap_or_else(|| self.robot.branch(first))
    }

    /// True when `q` meets [`Self::branch`] (always without one).
    pub fn on_branch(&self, q: &Vec5) -> bool {
        self.branch.is_none_or(|b| self.robot.branch(q).meets(&b))
    }

    /// The IK polyline from `qa` to `qb` (both inside the limits): the first vertex is `qa`, the
    /// last the IK state at the far pose (equal to `qb` within [`END_TOLERANCE`]), consecutive
    /// vertices at most [`MAX_JOINT_STEP`] apart. Not collision-checked.
    pub fn ik_path(
        &self,
        qa: &Vec5,
        qb: &Vec5,
        stats: &mut LocalStats,
    ) -> Result<Vec<Vec5>, LocalFailure> {
        let ta = self.robot.fk(qa);
        let tb = self.robot.fk(qb);
        self.ik_path_poses(qa, &ta, &tb, Some(qb), stats)
    }

    /// The IK polyline along the straight workspace line from `ta` (the pose of `qa`) to `tb`;
    /// when `qb` is given the last state must match it.
    pub fn ik_path_poses(
        &self,
        qa: &Vec5,
        ta: &Isometry3<f64>,
        tb: &Isometry3<f64>,
        qb: Option<&Vec5>,
        stats: &mut LocalStats,
    ) -> Result<Vec<Vec5>, LocalFailure> {
        let span = qb.map_or(1.0, |qb| (qb - qa).amax());
        let mut ds = (MAX_JOINT_STEP / span.max(1e-12)).clamp(MIN_PATH_STEP, 1.0);
        let mut poly = Vec::with_capacity((1.0 / ds) as usize + 2);
        poly.push(*qa);
        let first_branch = self.branch_from(qa);
        let mut s = 0.0;
        let mut q = *qa;
        while s < 1.0 {
            let s1 = (s + ds).min(1.0);
            let pose = se3::interpolate(ta, tb, s1);
            stats.ik_states += 1;
            let Some((q1, reached)) = self.ik.solve_reach(&pose, &q) else {
                return Err(LocalFailure::Limits);
            };
            // along the reach's edge the elbow is stretched, where the image-space controller
            // cannot move the camera along the upper arm (a random scene's plan ran 6 s at the
            // stretched elbow and its run left the path by 32 px)
            if self.reach_only && !reached {
                return Err(LocalFailure::OutOfReach);
            }
            if !self.margins.within_limits(self.robot, &q1) {
                return Err(LocalFailure::Limits);
            }
            // the closest reachable pose passes the stretched elbow onto the other elbow, which a
            // controller that follows the camera does not do
            if !self.robot.branch(&q1).meets(&first_branch) {
                return Err(LocalFailure::Jump);
            }
            if (q1 - q).amax() > MAX_JOINT_STEP {
                if ds <= MIN_PATH_STEP {
                    return Err(LocalFailure::Jump);
                }
                ds = (ds * 0.5).max(MIN_PATH_STEP);
                continue;
            }
            let step = (q1 - q).amax();
            poly.push(q1);
            q = q1;
            s = s1;
            // aim the next step at 90 % of the joint step allowed
            let grow = if step > 1e-12 {
                (0.9 * MAX_JOINT_STEP / step).min(2.0)
            } else {
                2.0
            };
            ds = (ds * grow).clamp(MIN_PATH_STEP, 1.0);
        }
        if let Some(qb) = qb {
            if (q - qb).amax() > END_TOLERANCE {
                return Err(LocalFailure::EndMismatch);
            }
            // end exactly on the node
            *poly.last_mut().expect("non-empty") = *qb;
        }
        Ok(poly)
    }

    /// The clearance of a state, counted.
    fn clearance(&self, q: &Vec5, stats: &mut LocalStats) -> f64 {
        stats.checked_states += 1;
        self.scene.clearance(self.robot, q)
    }

    /// Certifies that the joint polyline `poly` is collision-free between and at its vertices
    /// (module docs). `Ok` means no point of any checked body pair comes closer than
    /// `margins.clearance_m` along the polyline (the bound's test is `D < (c_a - m) + (c_b - m)`).
    pub fn certify(&self, poly: &[Vec5], stats: &mut LocalStats) -> Result<(), LocalFailure> {
        let n = poly.len();
        if n == 0 {
            return Ok(());
        }
        let m = self.margins.clearance_m;
        let mut clear = vec![f64::NAN; n];
        let mut levers: Vec<Option<[f64; N_JOINTS]>> = vec![None; n];
        // prefix sums of |dq_i|
        let mut cum = vec![[0.0; N_JOINTS]; n];
        for k in 1..n {
            for i in 0..N_JOINTS {
                cum[k][i] = cum[k - 1][i] + (poly[k][i] - poly[k - 1][i]).abs();
            }
        }
        for k in [0, n - 1] {
            if clear[k].is_nan() {
                clear[k] = self.clearance(&poly[k], stats);
                if !(clear[k] > m) {
                    return Err(LocalFailure::Collision);
                }
            }
        }
        if n == 1 {
            return Ok(());
        }
        let mut stack = vec![(0usize, n - 1)];
        while let Some((a, b)) = stack.pop() {
            let r = *levers[a].get_or_insert_with(|| lever_arms(self.robot, &poly[a]));
            let tv: [f64; N_JOINTS] = std::array::from_fn(|i| cum[b][i] - cum[a][i]);
            if displacement_bound(&r, &tv) < (clear[a] - m) + (clear[b] - m) {
                continue;
            }
            if b - a >= 2 {
                let mid = (a + b) / 2;
                clear[mid] = self.clearance(&poly[mid], stats);
                if !(clear[mid] > m) {
                    return Err(LocalFailure::Collision);
                }
                stack.push((mid, b));
                stack.push((a, mid));
            } else {
                self.certify_chord(&poly[a], &poly[b], clear[a], clear[b], &r, stats)?;
            }
        }
        Ok(())
    }

    /// Certifies the joint-space chord from `qa` (clearance `ca`, lever arms `ra`) to `qb`
    /// (clearance `cb`) by bisection: every point keeps the clearance margin.
    fn certify_chord(
        &self,
        qa: &Vec5,
        qb: &Vec5,
        ca: f64,
        cb: f64,
        ra: &[f64; N_JOINTS],
        stats: &mut LocalStats,
    ) -> Result<(), LocalFailure> {
        let m = self.margins.clearance_m;
        let mut stack = vec![(*qa, *qb, ca, cb, *ra)];
        while let Some((a, b, ca, cb, ra)) = stack.pop() {
            let d = b - a;
            let tv: [f64; N_JOINTS] = std::array::from_fn(|i| d[i].abs());
            if displacement_bound(&ra, &tv) < (ca - m) + (cb - m) {
                continue;
            }
            if d.amax() < MIN_CHORD {
                return Err(LocalFailure::Uncertified);
            }
            let mid = (a + b) * 0.5;
            let cm = self.clearance(&mid, stats);
            if !(cm > m) {
                return Err(LocalFailure::Collision);
            }
            let rm = lever_arms(self.robot, &mid);
            stack.push((mid, b, cm, cb, rm));
            stack.push((a, mid, ca, cm, ra));
        }
        Ok(())
    }

    /// [`Self::ik_path`] then [`Self::certify`]: the full build-time edge check.
    pub fn connect(
        &self,
        qa: &Vec5,
        qb: &Vec5,
        stats: &mut LocalStats,
    ) -> Result<Vec<Vec5>, LocalFailure> {
        let poly = self.ik_path(qa, qb, stats)?;
        self.certify(&poly, stats)?;
        Ok(poly)
    }

    /// True when every state of `poly` is on one IK branch ([`Robot::branch`]): the planner's
    /// [`Self::branch`], else its first state's. The controller follows the camera and cannot
    /// change it.
    pub fn one_branch(&self, poly: &[Vec5]) -> bool {
        let Some(first) = poly.first().map(|q| self.branch_from(q)) else {
            return true;
        };
        poly.iter().all(|q| self.robot.branch(q).meets(&first))
    }

    /// The straight line in joint space from `qa` to `qb` (not in the thesis), split into equal
    /// steps of at most [`MAX_JOINT_STEP`], on one IK branch ([`Robot::branch`]), under the
    /// margins and the exact collision check. The query's own edges fall back on it where the
    /// workspace line cannot be followed ([`crate::checker::Checker::connect`]): its camera path
    /// bends where the straight line would leave the limits or the arm's reach.
    pub fn joint_line(
        &self,
        qa: &Vec5,
        qb: &Vec5,
        stats: &mut LocalStats,
    ) -> Result<Vec<Vec5>, LocalFailure> {
        // the joint box is convex: the line keeps the margins when both ends do
        if !(self.margins.within_limits(self.robot, qa)
            && self.margins.within_limits(self.robot, qb))
        {
            return Err(LocalFailure::Limits);
        }
        let steps = ((qb - qa).amax() / MAX_JOINT_STEP).ceil().clamp(1.0, 1e4) as usize;
        let poly: Vec<Vec5> = (0..=steps)
            .map(|i| qa + (qb - qa) * (i as f64 / steps as f64))
            .collect();
        if !self.one_branch(&poly) {
            return Err(LocalFailure::Jump);
        }
        self.certify(&poly, stats)?;
        Ok(poly)
    }
}
