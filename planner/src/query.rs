//! The query (Algorithms 3-5): from the initial and desired images to a constrained path.
//!
//! 1. **Goal.** `G = estimate(s*, s_i)` (Eq. 3.1), `H = C^-1 G C`, every decomposition that puts
//!    the target in front of both cameras, a scaled reconstruction for each, the desired camera
//!    pose `bT_* = FK(q_init) iT_*` and every IK branch inside the limits ([`Robot::ik_all`]). Each
//!    (candidate, branch) is scored by what can be checked: its IK residual, the image it predicts
//!    at the pose it really reaches compared with the measured desired image, and whether it is
//!    collision-free and passes the view constraints. The valid ones are tried best first: those
//!    whose image error is within [`GOAL_TIE_PX`] of the best, nearest `q_init` first. A candidate
//!    whose image error exceeds the best candidate's (valid or not) by more than `fov_margin_px`
//!    is refused ([`GoalFault::NotTheDesiredImage`]): it is another goal. So is one whose
//!    reconstruction puts the target further below the floor than the least of the valid
//!    candidates' by more than [`FLOOR_TOLERANCE_M`] ([`GoalFault::TargetBelowFloor`]; not in the thesis, which
//!    has no floor): both solutions of the decomposition reproduce both images, and the camera
//!    cannot see through the floor. So is one on another elbow branch than `q_init`
//!    ([`GoalFault::OtherBranch`], [`Robot::branch`]; not in the thesis): the image-space
//!    controller follows the camera and keeps its branch. The ends may lie inside the margins by
//!    up to half ([`Margins::at_end`]); their links keep 90 % of their own distance.
//! 2. **Connect** `q_init` and `q_goal` to every one of their `neighbors_query` nearest roadmap
//!    nodes within `range` that the local planner reaches under every constraint (the thesis stops
//!    at the first; more links give A* more to choose from), and try the direct edge.
//! 3. **A\*** ([`crate::search`]) with PRMCONSTRAINT evaluated lazily and memoised per edge. A
//!    roadmap node whose own state fails the view constraints is never entered (memoised per
//!    node): every edge into it would fail at its last state, and under the view constraints
//!    that is most of the roadmap.
//! 4. **View samples** (not in the thesis), once no goal branch plans on the roadmap alone (every
//!    branch is then tried again): for a branch whose roadmap gives no path, an end no link,
//!    or fewer than `view_below_share` of the candidate nodes (the `5 k` nearest within `2 D` of
//!    either end) see the target: up to `view_samples` configurations whose camera views the
//!    reconstructed target are added to this query's graph, and A* runs again with the same memos;
//!    while it finds no path, up to `view_rounds` rounds in all, each drawing [`VIEW_GROWTH`]
//!    times more from the same stream (the earlier samples come first).
//!    Camera poses are drawn inside the cone of half-angle `view_cone_deg` about the target
//!    plane's normal (apex at the centroid) and at `view_depth_m = [min, max]` from the centroid:
//!    [`VIEW_BETWEEN`] of them between the ends' views as seen from the target (direction SLERP,
//!    depth interpolated, turned about the centroid by up to [`VIEW_SPREAD_DEG`], the camera's
//!    orientation to the target kept), the rest uniform on the cone's cap with the optical axis
//!    through the centroid and any roll ([`VIEW_ANY_ROLL`]; otherwise within
//!    [`VIEW_ROLL_SPREAD_DEG`] of a camera between the ends'). Each pose is mapped by IK on every
//!    branch and alias ([`Robot::ik_all`]); a configuration is kept when it passes the goal's
//!    checks (no contact, the margins, the start's elbow branch) and [`View::check`]. When the
//!    ends face the target from opposite sides of the base ([`Robot::faces`]), a
//!    [`VIEW_CROSSING`] share of the draws is on the way across instead: a waist reading between
//!    the ends', the camera in that arm plane (up to `view_depth_m[1]` out and up), the optical
//!    axis through the centroid's projection on the plane, which is as close to the target as a
//!    5-DOF arm can point, the image x axis across the plane or any roll. Of the other draws, a
//!    [`VIEW_AIMED`] share is in joint space: joints 1, 2, 3 and 5 uniform inside the limits and
//!    the wrist aimed at the target (`aim_wrist`). At most [`VIEW_DRAWS_PER_SAMPLE`]
//!    poses are drawn per wanted sample, from the roadmap seed's RNG stream [`VIEW_STREAM`] plus
//!    the goal's index, so a scenario plans the same way every time. Each sample is linked by the
//!    checker's edges (local planner, exact collision check, PRMCONSTRAINT) to its
//!    `neighbors_query` nearest samples and ends within [`VIEW_REACH`] `range`, and to those of
//!    its `neighbors_query` nearest roadmap nodes within `range` that see the target. The samples
//!    live in the query only: the roadmap and its file stay target-independent.
//!    [`SearchStats`] reports the candidate nodes, how many see the target, and the samples drawn,
//!    kept and connected. **Route graph** (not in the thesis): when no goal branch plans with view
//!    samples either (and `view_samples > 0`), in the last pass of [`Planner::plan`] (with the
//!    estimate alone when there is a fallback), each branch is tried once more with up to
//!    [`ROUTE_STATES`] view samples of their own stream, without searching the roadmap again,
//!    joined lazily ([`crate::route::RouteSearch`], Lazy PRM): each
//!    sample is linked unchecked to its [`ROUTE_K`] nearest within [`ROUTE_RADIUS`] `range`, and
//!    only the links of the shortest route are checked, with the same edges, until a route holds
//!    or [`ROUTE_ROUNDS`] searches are done. The view graph checks every link of far fewer
//!    samples; the route graph checks few links of many. A failure's message ends with the route
//!    graph's figures.
//! 5. **Budget** (not in the thesis): once the query has checked `max_query_states`
//!    configurations (both passes of [`Planner::plan`] together), no further goal branch,
//!    view-sampling round or route search starts, and the query fails `no_path` with the states spent and the
//!    tries done ([`PlanError::checked_states`]). It is a count, not a clock, so the same scenario
//!    plans the same way on every machine; the round under way ends first, so the states may pass
//!    the budget by one round's work.
//!
//! ## PRMCONSTRAINT (Algorithm 5), on every configuration of the local path
//! The local path's IK polyline is recomputed (it is deterministic), and every segment is split
//! in joint space until no feature, and no vertex of an obstacle box in or near the image, moves
//! more than `fov_margin_px / 2` (at least 1 px) between two checked states (the thesis bounds the
//! features alone, which lets a box nearer than the target hide a corner between two checked
//! states: [`crate::checker`]); every checked state must pass [`View::check`]: all features inside the image
//! by `fov_margin_px`, in front of the camera and of the target plane, and no occlusion. The
//! roadmap's edges were collision-checked at build time; the query's own edges (to `q_init`,
//! `q_goal`, shortcuts, the smoothed path) are collision-checked here with the same exact scheme.
//! Between two checked states a feature moves at most the step along a nearly straight line and
//! the border margin is concave along a straight line, so the margin holds between them up to the
//! curvature of the image motion over a few pixels.

use crate::checker::{max_motion, Checker, PathFailure};
use crate::local::{path_branch, LocalPlanner, LocalStats, MarginFault, Margins, END_MARGIN_FLOOR};
use crate::plan::{FailureKind, Plan, PlanError, PlanReport, QueryInput, SearchStats};
use crate::post::{PostProcessor, TimingOptions};
use crate::roadmap::Roadmap;
use crate::search::{SearchGraph, SearchResult, Step};
use crate::uncertainty::Hypothesis;
use crate::view::{View, ViewFailure};
use model::camera::IntrinsicsBox;
use model::homography::{self, Reconstruction};
use model::scenario::{PlannerConfig, MAX_VIEW_SAMPLES};
use model::scene::Contact;
use model::{se3, Reference, Robot, Scene, Vec5};
use nalgebra::{Isometry3, Point2, Point3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::f64::consts::{PI, TAU};
use std::time::Instant;

/// Goal branches whose predicted image is within this of the best one (px) are equally good.
pub const GOAL_TIE_PX: f64 = 1.0;
/// How much further below the floor than the least of the valid candidates' a goal candidate's
/// reconstructed target may reach (m) before it is refused ([`GoalFault::TargetBelowFloor`]).
pub const FLOOR_TOLERANCE_M: f64 = 0.05;
/// The query's nodes are linked to the roadmap by widening the neighbour search until this many
/// links pass (or the widest search is done).
pub const MIN_LINKS: usize = 5;
/// View sampling draws at most this many camera poses per wanted sample.
pub const VIEW_DRAWS_PER_SAMPLE: usize = 50;
/// The share of view samples drawn with any roll; the others keep the image x axis of a camera
/// between the query's ends within [`VIEW_ROLL_SPREAD_DEG`].
pub const VIEW_ANY_ROLL: f64 = 0.25;
/// See [`VIEW_ANY_ROLL`] (deg).
pub const VIEW_ROLL_SPREAD_DEG: f64 = 30.0;
/// The share of view samples drawn between the ends' views ([`VIEW_SPREAD_DEG`]); the others are
/// uniform in the cone and the depth range.
pub const VIEW_BETWEEN: f64 = 0.75;
/// The share of view samples drawn on the way across when the query's ends face the target
/// from opposite sides of the base ([`Robot::faces`]).
pub const VIEW_CROSSING: f64 = 0.5;
/// The share of the other view samples drawn in joint space: the waist, shoulder, elbow and roll
/// uniform inside the limits and the wrist pitched to aim at the target (`aim_wrist`). A 5-DOF
/// arm's optical axis stays in its arm plane, so the target beside that plane is seen off the
/// image centre; these are the views a detour around an obstacle's shadow takes, which camera
/// poses aimed at the centroid reach only with the waist towards the target.
pub const VIEW_AIMED: f64 = 0.5;
/// The directions of view samples between the ends' views are turned by up to this (deg).
pub const VIEW_SPREAD_DEG: f64 = 45.0;
/// ... and their depths scaled by up to `exp(+-VIEW_DEPTH_SPREAD)`.
pub const VIEW_DEPTH_SPREAD: f64 = 0.3;
/// Each round of view sampling after the first (`[planner] view_rounds`) draws this many times
/// more samples than the last.
pub const VIEW_GROWTH: usize = 3;
/// View samples link to each other and to the query's ends within this many times `range`
/// (the ends' own links to the roadmap widen to 3 `range`).
pub const VIEW_REACH: f64 = 2.0;
/// The route graph (module docs, item 4) draws up to this many view samples of its own...
pub const ROUTE_STATES: usize = 10_000;
/// ... links each to its this many nearest ...
pub const ROUTE_K: usize = 20;
/// ... within this many times `range` ...
pub const ROUTE_RADIUS: f64 = 0.4;
/// ... and runs at most this many searches.
pub const ROUTE_ROUNDS: usize = 200;
/// The route graph's samples are drawn from the view samples' stream of the goal try's salt
/// (`SearchStats::goals_tried`) xor this.
const ROUTE_SALT: u64 = 1 << 20;
/// Camera poses drawn, then mapped by IK and checked in parallel, at a time.
const VIEW_BATCH: usize = 256;
/// The view samples' RNG stream of the roadmap seed (the roadmap draws from stream 0).
pub const VIEW_STREAM: u64 = 1 << 32;

fn fail(kind: FailureKind, message: impl Into<String>) -> PlanError {
    PlanError::new(kind, message)
}

/// Why a goal candidate is not valid.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum GoalFault {
    #[error("the arm collides there ({0:?})")]
    Collides(Contact),
    #[error("{0}")]
    View(ViewFailure),
    /// Inside the planner's margins.
    #[error("{0}")]
    Margin(MarginFault),
    /// On another elbow branch than `q_init` ([`Robot::branch`]): the image-space controller,
    /// following the camera, stays on the start's branch.
    #[error(
        "{goal} ({q_deg:.1?} deg), q_init {start}: the controller follows the camera and cannot \
         change the elbow branch"
    )]
    OtherBranch {
        goal: model::Branch,
        start: model::Branch,
        q_deg: [f64; 5],
    },
    /// The image predicted at the configuration is further from the measured desired image than
    /// the best candidate's by more than the field-of-view margin: another goal.
    #[error(
        "its predicted image is {error_px:.1} px from the desired image, the best candidate's \
         {best_px:.1} px (at most fov_margin_px = {limit_px} px more)"
    )]
    NotTheDesiredImage {
        error_px: f64,
        best_px: f64,
        limit_px: f64,
    },
    /// The decomposition puts the target further below the floor than the least of the valid
    /// candidates' by more than [`FLOOR_TOLERANCE_M`]: the floor is opaque, so a target seen
    /// through it is the decomposition's other solution (not in the thesis, which has no floor).
    #[error(
        "its reconstruction puts the target {below_m:.3} m below the floor, the least of the \
         valid candidates' {best_m:.3} m (at most {FLOOR_TOLERANCE_M} m more): the camera \
         cannot see through the floor"
    )]
    TargetBelowFloor { below_m: f64, best_m: f64 },
}

/// One (homography candidate, IK branch) for the goal.
#[derive(Debug, Clone)]
pub struct GoalCandidate {
    /// Index among the visible homography candidates.
    pub homography: usize,
    pub recon: Reconstruction,
    /// The desired camera pose of the decomposition, in the base frame.
    pub desired_pose: Isometry3<f64>,
    /// The configuration IK reaches.
    pub q: Vec5,
    pub residual_m: f64,
    pub residual_rad: f64,
    /// Largest distance between the image predicted at `q` and the measured desired image (px).
    pub image_error_px: f64,
    /// How far the reconstructed target's lowest point lies below the floor (m; 0 above it or
    /// without a floor).
    pub target_below_floor_m: f64,
    /// Collision-free and passing the view constraints, or why not.
    pub status: Result<(), GoalFault>,
}

impl GoalCandidate {
    /// The depth ratios `Z*/d*` of the decomposed desired pose (the reference's `rho_desired`).
    pub fn rho_desired(&self) -> Vec<f64> {
        self.recon
            .image_at(&self.recon.desired_pose_in_initial().inverse())
            .iter()
            .map(|(_, r)| *r)
            .collect()
    }
}

/// Checks a query's input.
pub fn validate_input(robot: &Robot, input: &QueryInput) -> Result<(), PlanError> {
    let n = input.s_init.len();
    if n < 4 || n != input.s_desired.len() {
        return Err(fail(
            FailureKind::InvalidInput,
            format!(
                "need at least 4 matched features in both images, got {} and {}",
                n,
                input.s_desired.len()
            ),
        ));
    }
    if input
        .s_init
        .iter()
        .chain(&input.s_desired)
        .any(|p| !(p.x.is_finite() && p.y.is_finite()))
    {
        return Err(fail(FailureKind::InvalidInput, "a pixel is not finite"));
    }
    let k = &input.intrinsics;
    if !([k.fx, k.fy, k.cx, k.cy].iter().all(|v| v.is_finite()) && k.fx > 0.0 && k.fy > 0.0) {
        return Err(fail(
            FailureKind::InvalidInput,
            "intrinsics must be finite with fx, fy > 0",
        ));
    }
    let u = input.intrinsics_uncertainty;
    if !(u.is_finite() && (0.0..=model::scenario::MAX_INTRINSICS_UNCERTAINTY).contains(&u)) {
        return Err(fail(
            FailureKind::InvalidInput,
            format!(
                "the intrinsics uncertainty must be in [0, {}], got {u}",
                model::scenario::MAX_INTRINSICS_UNCERTAINTY
            ),
        ));
    }
    if !(input.d_star.is_finite() && input.d_star > 0.0) {
        return Err(fail(
            FailureKind::InvalidInput,
            format!("d* must be positive, got {}", input.d_star),
        ));
    }
    if input.q_init.iter().any(|v| !v.is_finite()) || !robot.within_limits(&input.q_init) {
        return Err(fail(
            FailureKind::StartInvalid,
            "q_init is outside the joint limits",
        ));
    }
    Ok(())
}

/// Levenberg-Marquardt on the joint angles: the configuration near `q0` (an IK branch of the
/// decomposed desired pose) whose predicted image (Eq. 3.6) is closest, in the least-squares
/// sense, to the measured desired image. When the decomposed pose is reachable this is `q0`
/// itself; when it is not (a 5-DOF arm, wrong intrinsics), the IK's closest pose in SE(3) is in
/// general not the closest in the image, and this shrinks the goal blend. Stays inside the
/// joint limits.
pub fn refine_goal(robot: &Robot, view: &View, q0: &Vec5, s_desired: &[Point2<f64>]) -> Vec5 {
    let n = s_desired.len();
    let resid = |q: &Vec5| -> Option<nalgebra::DVector<f64>> {
        let pred = view.predict(&robot.fk(q));
        if !pred.min_margin.is_finite() && pred.min_margin < 0.0 {
            return None;
        }
        Some(nalgebra::DVector::from_fn(2 * n, |i, _| {
            let (p, d) = (&pred.px[i / 2], &s_desired[i / 2]);
            if i % 2 == 0 {
                p.x - d.x
            } else {
                p.y - d.y
            }
        }))
    };
    let Some(mut r) = resid(q0) else {
        return *q0;
    };
    let mut q = *q0;
    let mut cost = r.norm_squared();
    let mut mu = 1e-3;
    for _ in 0..30 {
        if cost < 1e-16 {
            break;
        }
        let mut j = nalgebra::DMatrix::zeros(2 * n, 5);
        let h = 1e-7;
        for c in 0..5 {
            let mut qh = q;
            qh[c] += h;
            let Some(rh) = resid(&qh) else {
                return q;
            };
            j.set_column(c, &((rh - &r) / h));
        }
        let jt = j.transpose();
        let a = &jt * &j;
        let g = &jt * &r;
        let mut improved = false;
        for _ in 0..8 {
            let mut m = a.clone();
            for d in 0..5 {
                m[(d, d)] += mu * (1.0 + a[(d, d)]);
            }
            let Some(step) = m.lu().solve(&(-&g)) else {
                break;
            };
            let mut qn = q + Vec5::from_fn(|i, _| step[i]);
            for i in 0..5 {
                qn[i] = qn[i].clamp(robot.lower[i], robot.upper[i]);
            }
            if let Some(rn) = resid(&qn) {
                let cn = rn.norm_squared();
                if cn < cost {
                    q = qn;
                    r = rn;
                    cost = cn;
                    mu = (mu * 0.3).max(1e-12);
                    improved = true;
                    break;
                }
            }
            mu *= 10.0;
        }
        if !improved {
            break;
        }
    }
    q
}

/// How far a decomposition's reconstructed target reaches below the scene's floor (m): the
/// largest `floor_z - z` of its points in the base frame, 0 when every point is above the floor
/// or there is no floor, infinite when a point is not finite.
fn target_below_floor(scene: &Scene, b_t_i: &Isometry3<f64>, recon: &Reconstruction) -> f64 {
    let Some(floor_z) = scene.floor_z else {
        return 0.0;
    };
    recon
        .points_initial()
        .iter()
        .map(|m| floor_z - (b_t_i * m).z)
        .fold(
            0.0,
            |a, d| if d.is_nan() { f64::INFINITY } else { a.max(d) },
        )
}

/// Every (visible homography candidate, IK branch) for the goal, scored (module docs), best
/// first: valid ones before invalid ones, then by image error.
pub fn goal_candidates(
    robot: &Robot,
    scene: &Scene,
    image_size: (u32, u32),
    config: &PlannerConfig,
    input: &QueryInput,
) -> Result<Vec<GoalCandidate>, PlanError> {
    let k = &input.intrinsics;
    let (vis, n_decompositions) =
        homography::visible_decompositions(k, &input.s_desired, &input.s_init)
            .map_err(|e| fail(FailureKind::InvalidInput, e.to_string()))?;
    if vis.is_empty() {
        return Err(fail(
            FailureKind::GoalUnreachable,
            format!(
                "none of the {n_decompositions} homography decompositions puts the target in front \
                 of both cameras"
            ),
        ));
    }
    let b_t_i = robot.fk(&input.q_init);
    let margins = Margins::from_config(config);
    let start_branch = robot.elbow_side(&input.q_init);
    let mut out = Vec::new();
    for (hi, cand) in vis.iter().enumerate() {
        let mut cand = *cand;
        if cand.is_rotation_only() {
            // the normal is not observable; any n gives the same H: take the initial optical axis
            cand.n = cand.r.inverse() * Vector3::z();
        }
        let Ok(recon) = Reconstruction::new(&cand, input.d_star, k, &input.s_init) else {
            continue;
        };
        let desired = b_t_i * recon.desired_pose_in_initial(); // bT_* = bT_i iT_*
        let target_below_floor_m = target_below_floor(scene, &b_t_i, &recon);
        let sols = match robot.ik_all(&desired, Some(robot.dh[0].theta(input.q_init[0]))) {
            Ok(s) => s,
            Err(_) => continue,
        };
        let view = View::new(
            &recon,
            &b_t_i,
            image_size,
            config.fov_margin_px,
            &scene.obstacles,
            config.geometric_verification,
        )
        .with_occlusion_margin(config.occlusion_margin_px);
        for s in sols {
            let q = refine_goal(robot, &view, &s.q, &input.s_desired);
            let (residual_m, residual_rad) = se3::pose_residual(&robot.fk(&q), &desired);
            let s = model::IkSolution {
                q,
                residual_m,
                residual_rad,
            };
            let pose = robot.fk(&s.q);
            // the desired image was measured: it decides occlusion at the goal
            let (pred, res) = view.check_measured(&pose);
            let err = max_motion(&pred.px, &input.s_desired);
            // the goal is an end: it may lie inside the margins by up to half (Margins::at_end)
            let status = if !robot.keeps_side(&input.q_init, &s.q) {
                Err(GoalFault::OtherBranch {
                    goal: robot.branch(&s.q),
                    start: start_branch,
                    q_deg: s.q.map(f64::to_degrees).into(),
                })
            } else if let Some(c) = scene.first_contact(robot, &s.q) {
                Err(GoalFault::Collides(c))
            } else {
                margins
                    .at_end(robot, scene, &s.q)
                    .map_err(GoalFault::Margin)
                    .and(res.map_err(GoalFault::View))
            };
            out.push(GoalCandidate {
                homography: hi,
                recon: recon.clone(),
                desired_pose: desired,
                q: s.q,
                residual_m: s.residual_m,
                residual_rad: s.residual_rad,
                image_error_px: if err.is_finite() { err } else { f64::INFINITY },
                target_below_floor_m,
                status,
            });
        }
    }
    // A candidate whose image is much further from the desired one than the best candidate's is
    // another goal: the decomposition's other solution, whose pose the arm cannot reach. Every
    // image predicted on the way to it is wrong: a random scene planned to such a goal at exact
    // calibration, its true goal being inside the margins, predicted 40-110 px off mid-path and
    // ran occluded. The goal blend stays within the field-of-view margin of the best.
    let best_px = out
        .iter()
        .map(|c| c.image_error_px)
        .fold(f64::INFINITY, f64::min);
    for c in &mut out {
        if c.status.is_ok() && !(c.image_error_px <= best_px + config.fov_margin_px) {
            c.status = Err(GoalFault::NotTheDesiredImage {
                error_px: c.image_error_px,
                best_px,
                limit_px: config.fov_margin_px,
            });
        }
    }
    // Both solutions of the decomposition reproduce both images exactly, so the image cannot
    // tell them apart; the floor can. A random visibility scene at exact calibration planned to
    // the other solution (its target up to 4.4 m under the table, depth ratios 3.6-12 instead
    // of about 1), and the tracking law with those depths drove the arm into a joint limit at once.
    // Only a valid candidate can outrank another: under a large calibration error every
    // reconstruction is off, and a random scene at 40 % error lost its only valid goal (1.0 m
    // under the floor) to an invalid one 2.5 cm under it.
    let best_m = out
        .iter()
        .filter(|c| c.status.is_ok())
        .map(|c| c.target_below_floor_m)
        .fold(f64::INFINITY, f64::min);
    for c in &mut out {
        if c.status.is_ok() && !(c.target_below_floor_m <= best_m + FLOOR_TOLERANCE_M) {
            c.status = Err(GoalFault::TargetBelowFloor {
                below_m: c.target_below_floor_m,
                best_m,
            });
        }
    }
    // valid first, then by image error; of candidates equally good to a micropixel (a 2 pi alias
    // of the tool roll is the same pose), the one nearer `q_init`: the roll unwrapped to the
    // shortest equivalent inside the limits
    let w: Vec5 = config.joint_weights.into();
    let from_start = |c: &GoalCandidate| (c.q - input.q_init).component_mul(&w).norm();
    let micro_px = |c: &GoalCandidate| (c.image_error_px * 1e6).round();
    out.sort_by(|a, b| {
        a.status
            .is_err()
            .cmp(&b.status.is_err())
            .then(micro_px(a).total_cmp(&micro_px(b)))
            .then(from_start(a).total_cmp(&from_start(b)))
    });
    Ok(out)
}

/// The query planner: a roadmap and the scene it was built for.
pub struct Planner<'a> {
    pub robot: &'a Robot,
    pub scene: &'a Scene,
    pub roadmap: &'a Roadmap,
    pub config: &'a PlannerConfig,
    /// Image size (px), for the view constraints.
    pub image_size: (u32, u32),
    pub timing: TimingOptions,
}

struct Link {
    node: u32,
    poly: Vec<Vec5>,
    cost: f64,
}

/// The memos and tallies of one goal's searches: the search on the roadmap and the one with view
/// samples share them (the same checker decides).
struct SearchState {
    /// Per roadmap edge: 0 unchecked, 1 passed, 2 failed.
    memo: Vec<u8>,
    /// Per roadmap node, likewise for its own state's view check.
    node_memo: Vec<u8>,
    node_states: u64,
    states: u64,
    /// Why the search was blocked, for a NoPath message (tallied, formatted only then).
    node_why: HashMap<ViewFailure, usize>,
    edge_why: HashMap<PathFailure, usize>,
    checked: usize,
    failed: usize,
}

impl SearchState {
    fn new(roadmap: &Roadmap) -> Self {
        SearchState {
            memo: vec![0; roadmap.edges.len()],
            node_memo: vec![0; roadmap.len()],
            node_states: 0,
            states: 0,
            node_why: HashMap::new(),
            edge_why: HashMap::new(),
            checked: 0,
            failed: 0,
        }
    }
}

/// A checked edge at a view sample, between two nodes of the search graph.
struct ViewEdge {
    /// Graph indices ([`SearchGraph`]); `poly` runs from the first to the second.
    ends: (usize, usize),
    poly: Vec<Vec5>,
    cost: f64,
}

/// The query's view samples (module docs) and their checked edges.
#[derive(Default)]
struct ViewGraph {
    /// Camera pose of each sample (graph node `roadmap.len() + 2 + i`).
    poses: Vec<Isometry3<f64>>,
    edges: Vec<ViewEdge>,
}

impl ViewGraph {
    /// True when a checked edge ends at graph node `x`.
    fn touches(&self, x: usize) -> bool {
        self.edges.iter().any(|e| e.ends.0 == x || e.ends.1 == x)
    }

    /// `graph` with the samples and their edges.
    fn attach<'g>(&self, graph: SearchGraph<'g>) -> SearchGraph<'g> {
        let edges: Vec<(usize, usize, f64)> = self
            .edges
            .iter()
            .map(|e| (e.ends.0, e.ends.1, e.cost))
            .collect();
        graph.with_view_nodes(self.poses.clone(), &edges)
    }
}

/// A unit vector perpendicular to the unit vector `v`.
fn perp(v: &Vector3<f64>) -> Vector3<f64> {
    v.cross(&Vector3::x())
        .try_normalize(1e-6)
        .unwrap_or_else(|| v.cross(&Vector3::y()).normalize())
}

/// A rotation by an angle uniform in `[0, max]` (rad) about a random axis perpendicular to `v`.
fn random_turn(rng: &mut ChaCha8Rng, v: &Vector3<f64>, max: f64) -> UnitQuaternion<f64> {
    let axis = UnitQuaternion::from_axis_angle(
        &nalgebra::Unit::new_normalize(*v),
        rng.gen_range(0.0..TAU),
    ) * perp(v);
    UnitQuaternion::from_axis_angle(
        &nalgebra::Unit::new_normalize(axis),
        rng.gen_range(0.0..=max),
    )
}

/// Sets the wrist pitch `q[3]` so that the camera's optical axis passes through the projection
/// of `at` on the arm plane (the vertical plane of the waist), by at most 8 Newton steps on the
/// signed angle between them about the plane's normal. False when that angle stays above
/// 1 mrad or the wrist leaves its limits.
fn aim_wrist(robot: &Robot, q: &mut Vec5, at: &Point3<f64>) -> bool {
    let theta = robot.dh[0].theta(q[0]);
    let normal = Vector3::new(-theta.sin(), theta.cos(), 0.0);
    let on_plane = at - normal * normal.dot(&at.coords);
    let miss = |q: &Vec5| {
        let t = robot.fk(q);
        let z = t.rotation * Vector3::z();
        let v = on_plane - Point3::from(t.translation.vector);
        z.cross(&v).dot(&normal).atan2(z.dot(&v))
    };
    const H: f64 = 1e-4;
    for _ in 0..8 {
        let f = miss(q);
        if !(robot.lower[3]..=robot.upper[3]).contains(&q[3]) || !f.is_finite() {
            return false;
        }
        if f.abs() < 1e-3 {
            return true;
        }
        let mut qh = *q;
        qh[3] += H;
        let slope = (miss(&qh) - f) / H;
        if !(slope.abs() > 0.1) {
            return false;
        }
        q[3] -= f / slope;
    }
    false
}

/// Why `q` is not a valid state of a plan, the view aside: it collides, or it is inside the
/// planner's margins. `None` when it is valid.
fn state_fault(robot: &Robot, scene: &Scene, margins: &Margins, q: &Vec5) -> Option<GoalFault> {
    if let Some(c) = scene.first_contact(robot, q) {
        Some(GoalFault::Collides(c))
    } else {
        margins
            .check_state(robot, scene, q)
            .err()
            .map(GoalFault::Margin)
    }
}

fn summarize(failures: &BTreeMap<String, usize>) -> String {
    failures
        .iter()
        .map(|(k, v)| format!("{v} {k}"))
        .collect::<Vec<_>>()
        .join(", ")
}

/// `summarize` of failure counts keyed by their kind (sorted by the message).
fn tally<K: std::fmt::Display>(why: &HashMap<K, usize>) -> String {
    summarize(&why.iter().map(|(k, v)| (k.to_string(), *v)).collect())
}

impl<'a> Planner<'a> {
    /// The checker of one goal's reconstruction, with the corners of the uncertainty set that the
    /// measured images at `q_init` (camera pose `b_t_i`) and at `goal` allow; returns how many
    /// corners were dropped (no decomposition explains them, or they predict a measured end
    /// occluded, [`View::drop_contradicted`]).
    fn checker(
        &self,
        recon: &Reconstruction,
        b_t_i: &Isometry3<f64>,
        goal: &Vec5,
        input: &QueryInput,
    ) -> (Checker<'a>, usize) {
        let set = IntrinsicsBox {
            estimate: input.intrinsics,
            relative: input.intrinsics_uncertainty,
        };
        let (hypotheses, dropped) =
            Hypothesis::corners(&set, recon, &input.s_init, &input.s_desired);
        let mut checker = Checker {
            lp: LocalPlanner::new(self.robot, self.scene)
                .with_margins(Margins::from_config(self.config))
                .reach_only(),
            view: View::new(
                recon,
                b_t_i,
                self.image_size,
                self.config.fov_margin_px,
                &self.scene.obstacles,
                self.config.geometric_verification,
            )
            .with_occlusion_margin(self.config.occlusion_margin_px)
            .with_hypotheses(hypotheses),
            step_px: (0.5 * self.config.fov_margin_px).max(1.0),
            measured: vec![],
            end_margins: Margins::from_config(self.config),
        };
        let contradicted = checker
            .view
            .drop_contradicted(&[*b_t_i, self.robot.fk(goal)]);
        (checker, dropped + contradicted)
    }

    /// Links of `q` to its nearest roadmap nodes; `forward` = from `q` to the node.
    fn links(
        &self,
        checker: &Checker,
        q: &Vec5,
        failures: &mut BTreeMap<String, usize>,
        states: &mut u64,
    ) -> Vec<Link> {
        // k nearest within D first (Algorithm 3); with fewer than MIN_LINKS links, up to 5k within 2D,
        // then 21k within 3D (the thesis lets the query's k and D differ from the build's): under
        // the view constraints only a few per cent of the roadmap is usable at all
        let k = self.config.neighbors_query;
        let mut near: Vec<(usize, f64)> = Vec::new();
        let mut res: Vec<(usize, Result<Vec<Vec5>, PathFailure>, u64)> = Vec::new();
        for (widen, reach) in [(1, 1.0), (5, 2.0), (21, 3.0)] {
            let all = self
                .roadmap
                .nearest(q, k * widen, self.config.range * reach);
            let fresh: Vec<(usize, f64)> = all[near.len().min(all.len())..].to_vec();
            if fresh.is_empty() {
                break;
            }
            res.extend(
                fresh
                    .par_iter()
                    .map(|&(node, _)| {
                        let mut st = LocalStats::default();
                        let r = checker.connect(q, &self.roadmap.nodes[node], &mut st);
                        (node, r, st.checked_states)
                    })
                    .collect::<Vec<_>>(),
            );
            near = all;
            if res.iter().filter(|(_, r, _)| r.is_ok()).count() >= MIN_LINKS {
                break;
            }
        }
        let pose = self.robot.fk(q);
        let mut out = Vec::new();
        for (node, r, s) in res {
            *states += s;
            match r {
                Ok(poly) => out.push(Link {
                    node: node as u32,
                    poly,
                    cost: se3::workspace_distance(
                        &pose,
                        &self.roadmap.poses[node],
                        self.config.w_t,
                        self.config.w_r,
                    ),
                }),
                Err(e) => *failures.entry(e.to_string()).or_default() += 1,
            }
        }
        if near.is_empty() {
            *failures
                .entry(format!(
                    "(no roadmap node within range {})",
                    self.config.range
                ))
                .or_default() += 1;
        }
        out
    }

    /// A* on `graph` under the checker's constraints (module docs), memoised in `st`.
    fn search(
        &self,
        checker: &Checker,
        graph: &SearchGraph,
        st: &mut SearchState,
    ) -> Option<SearchResult> {
        let SearchState {
            memo,
            node_memo,
            node_states,
            states,
            node_why,
            edge_why,
            checked,
            failed,
        } = st;
        let mut node_ok = |i: usize| match node_memo[i] {
            1 => true,
            2 => false,
            // a node on the other elbow branch: no path through it keeps the path's
            _ if !checker.lp.on_branch(&self.roadmap.nodes[i]) => {
                node_memo[i] = 2;
                false
            }
            _ => {
                *node_states += 1;
                let res = checker.view.check(&self.roadmap.poses[i]).1;
                if let Err(f) = res {
                    *node_why.entry(f).or_default() += 1;
                }
                node_memo[i] = if res.is_ok() { 1 } else { 2 };
                res.is_ok()
            }
        };
        graph.astar_filtered(&mut node_ok, &mut |e| match memo[e as usize] {
            1 => true,
            2 => false,
            _ => {
                *checked += 1;
                let [a, b] = self.roadmap.edges[e as usize];
                let mut ls = LocalStats::default();
                let res = checker
                    .lp
                    .ik_path(
                        &self.roadmap.nodes[a as usize],
                        &self.roadmap.nodes[b as usize],
                        &mut ls,
                    )
                    .map_err(PathFailure::Local)
                    .and_then(|poly| checker.view_check(&poly, states).map_err(PathFailure::View));
                let ok = res.is_ok();
                if let Err(f) = res {
                    *failed += 1;
                    *edge_why.entry(f).or_default() += 1;
                }
                memo[e as usize] = if ok { 1 } else { 2 };
                ok
            }
        })
    }

    /// The query's candidate nodes: the roadmap nodes the link search of either end may try
    /// (the `5k` nearest within `2D`), sorted.
    fn candidate_nodes(&self, q_init: &Vec5, q_goal: &Vec5) -> Vec<usize> {
        let (k, d) = (5 * self.config.neighbors_query, 2.0 * self.config.range);
        let set: BTreeSet<usize> = [q_init, q_goal]
            .iter()
            .flat_map(|q| self.roadmap.nearest(q, k, d))
            .map(|(i, _)| i)
            .collect();
        set.into_iter().collect()
    }

    /// View samples ([`Self::view_samples`]) linked by checked edges (the checker's local
    /// planner, collision and view checks) to each other and to the query's ends, each to its
    /// `neighbors_query` nearest within `range`, and to those of its `neighbors_query` nearest
    /// roadmap nodes within `range` that see the target. Adds its figures to `stats`.
    #[allow(clippy::too_many_arguments)]
    fn view_graph(
        &self,
        checker: &Checker,
        q_init: &Vec5,
        q_goal: &Vec5,
        want: usize,
        salt: u64,
        stats: &mut SearchStats,
    ) -> ViewGraph {
        let (qs, draws) = self.query_view_samples(checker, q_init, q_goal, want, salt);
        let n = self.roadmap.len();
        let (k, range) = (self.config.neighbors_query, self.config.range);
        let w: Vec5 = self.config.joint_weights.into();
        // the query's own nodes by graph index - n: the start, the goal, the samples
        let own: Vec<Vec5> = [*q_init, *q_goal]
            .into_iter()
            .chain(qs.iter().copied())
            .collect();
        let near_roadmap: Vec<Vec<usize>> = qs
            .par_iter()
            .map(|q| {
                self.roadmap
                    .nearest(q, k, range)
                    .into_iter()
                    .map(|(i, _)| i)
                    .filter(|&i| checker.view.check(&self.roadmap.poses[i]).1.is_ok())
                    .collect()
            })
            .collect();
        let mut pairs: BTreeSet<(usize, usize)> = BTreeSet::new();
        for (i, q) in qs.iter().enumerate() {
            let me = n + 2 + i;
            let mut near: Vec<(f64, usize)> = own
                .iter()
                .enumerate()
                .map(|(j, p)| (se3::cspace_distance(q, p, &w), n + j))
                .filter(|&(d, x)| x != me && d <= VIEW_REACH * range)
                .collect();
            near.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
            pairs.extend(
                near.into_iter()
                    .take(k)
                    .map(|(_, x)| (x.min(me), x.max(me))),
            );
            pairs.extend(near_roadmap[i].iter().map(|&r| (r, me)));
        }
        let q_of = |x: usize| {
            if x < n {
                self.roadmap.nodes[x]
            } else {
                own[x - n]
            }
        };
        let pairs: Vec<(usize, usize)> = pairs.into_iter().collect();
        let checked: Vec<(Option<Vec<Vec5>>, u64)> = pairs
            .par_iter()
            .map(|&(a, b)| {
                let mut ls = LocalStats::default();
                let r = checker.connect(&q_of(a), &q_of(b), &mut ls).ok();
                (r, ls.checked_states)
            })
            .collect();
        let poses: Vec<Isometry3<f64>> = qs.iter().map(|q| self.robot.fk(q)).collect();
        let pose_of = |x: usize| {
            if x < n {
                self.roadmap.poses[x]
            } else {
                self.robot.fk(&own[x - n])
            }
        };
        let mut edges = Vec::new();
        let mut connected = vec![false; qs.len()];
        for (&(a, b), (poly, st)) in pairs.iter().zip(checked) {
            stats.checked_states += st;
            let Some(poly) = poly else { continue };
            for x in [a, b] {
                if x >= n + 2 {
                    connected[x - n - 2] = true;
                }
            }
            let cost =
                se3::workspace_distance(&pose_of(a), &pose_of(b), self.config.w_t, self.config.w_r);
            edges.push(ViewEdge {
                ends: (a, b),
                poly,
                cost,
            });
        }
        stats.view_draws += draws;
        stats.view_samples += qs.len();
        stats.view_samples_connected += connected.iter().filter(|c| **c).count();
        stats.view_edges += edges.len();
        ViewGraph { poses, edges }
    }

    /// [`Self::view_samples`] for the query from `q_init` to `q_goal`: their camera poses are the
    /// ends, and when they see the target from opposite sides of the base the waist readings
    /// between theirs are the way across.
    fn query_view_samples(
        &self,
        checker: &Checker,
        q_init: &Vec5,
        q_goal: &Vec5,
        want: usize,
        salt: u64,
    ) -> (Vec<Vec5>, usize) {
        let ends = (self.robot.fk(q_init), self.robot.fk(q_goal));
        // ends that see the target from opposite sides of the base: the waist must turn across
        let (centroid, _) = checker.view.target();
        let crossing = (self.robot.faces(q_init, &centroid) != self.robot.faces(q_goal, &centroid))
            .then(|| (q_init[0].min(q_goal[0]), q_init[0].max(q_goal[0])));
        self.view_samples(checker, (&ends.0, &ends.1), q_init, crossing, want, salt)
    }

    /// The route graph's answer when the view graph has no path (module docs, item 4): up to
    /// [`ROUTE_STATES`] view samples of their own stream, joined by [`crate::route::RouteSearch`]
    /// with the checker's edges. Returns the route's samples (graph nodes `first + i`) and its
    /// edges, or `None`. Adds its checked states to `states` and its figures to `stats`.
    #[allow(clippy::too_many_arguments)]
    fn route_graph(
        &self,
        checker: &Checker,
        q_init: &Vec5,
        q_goal: &Vec5,
        salt: u64,
        first: usize,
        budget_left: u64,
        states: &mut u64,
        stats: &mut SearchStats,
    ) -> Option<(Vec<Vec5>, Vec<ViewEdge>)> {
        let (qs, _) =
            self.query_view_samples(checker, q_init, q_goal, ROUTE_STATES, salt ^ ROUTE_SALT);
        stats.route_states += qs.len();
        let all: Vec<Vec5> = [*q_init, *q_goal].into_iter().chain(qs).collect();
        let spent = std::sync::atomic::AtomicU64::new(0);
        let mut rs = crate::route::RouteStats::default();
        let search = crate::route::RouteSearch {
            weights: self.config.joint_weights.into(),
            k: ROUTE_K,
            radius: ROUTE_RADIUS * self.config.range,
            max_rounds: ROUTE_ROUNDS,
        };
        let route = search.find(
            &all,
            (0, 1),
            |a, b| {
                let mut ls = LocalStats::default();
                let r = checker.connect(a, b, &mut ls).ok();
                spent.fetch_add(ls.checked_states, std::sync::atomic::Ordering::Relaxed);
                r
            },
            || spent.load(std::sync::atomic::Ordering::Relaxed) >= budget_left,
            &mut rs,
        );
        *states += spent.into_inner();
        stats.route_rounds += rs.rounds;
        stats.route_links_checked += rs.links_checked;
        let route = route?;
        // the route's own samples get graph indices from `first`; 0 and 1 are the ends
        let n = self.roadmap.len();
        let mut index: HashMap<usize, usize> = HashMap::from([(0, n), (1, n + 1)]);
        let mut nodes = Vec::new();
        let mut edges = Vec::new();
        for (a, b, poly) in route {
            let mut id = |x: usize| {
                *index.entry(x).or_insert_with(|| {
                    nodes.push(all[x]);
                    first + nodes.len() - 1
                })
            };
            let ends = (id(a), id(b));
            let cost = se3::workspace_distance(
                &self.robot.fk(&all[a]),
                &self.robot.fk(&all[b]),
                self.config.w_t,
                self.config.w_r,
            );
            edges.push(ViewEdge { ends, poly, cost });
        }
        stats.route_found = true;
        Some((nodes, edges))
    }

    /// Up to `[planner] view_samples` valid configurations whose camera views the reconstructed
    /// target (module docs), from at most [`VIEW_DRAWS_PER_SAMPLE`] camera poses per sample; the
    /// RNG is the roadmap seed's stream [`VIEW_STREAM`] `+ salt`. `ends` are the camera poses of
    /// the query's start and goal; `crossing` the waist readings the path must turn through when
    /// they face the target from opposite sides ([`Robot::faces`]). Returns the samples and the
    /// draws.
    fn view_samples(
        &self,
        checker: &Checker,
        ends: (&Isometry3<f64>, &Isometry3<f64>),
        start: &Vec5,
        crossing: Option<(f64, f64)>,
        want: usize,
        salt: u64,
    ) -> (Vec<Vec5>, usize) {
        let c = self.config;
        let max_draws = want.saturating_mul(VIEW_DRAWS_PER_SAMPLE);
        let mut rng = ChaCha8Rng::seed_from_u64(c.seed);
        rng.set_stream(VIEW_STREAM.wrapping_add(salt));
        let cone = c.view_cone_deg.to_radians();
        let [d_min, d_max] = c.view_depth_m;
        // the scenario's checks hold these; a configuration built in code may not
        if !((0.0..=PI / 2.0).contains(&cone) && d_min > 0.0 && d_min <= d_max && d_max.is_finite())
        {
            return (Vec::new(), 0);
        }
        let (centroid, normal) = checker.view.target();
        let normal = nalgebra::Unit::new_normalize(normal);
        // the ends as seen from the target: direction and distance
        let from_target = |t: &Isometry3<f64>| {
            let d = t.translation.vector - centroid.coords;
            (nalgebra::Unit::new_normalize(d), d.norm())
        };
        let (dir_a, depth_a) = from_target(ends.0);
        let (dir_b, depth_b) = from_target(ends.1);
        let margins = checker.lp.margins;
        // only the path's IK branch can be reached ([`LocalPlanner::one_branch`])
        let branch = checker.lp.branch_from(start);
        let (mut out, mut draws) = (Vec::new(), 0);
        while out.len() < want && draws < max_draws {
            let batch = VIEW_BATCH.min(max_draws - draws);
            let poses: Vec<Option<Isometry3<f64>>> = (0..batch)
                .map(|_| {
                    if let Some((lo, hi)) = crossing.filter(|_| rng.gen_bool(VIEW_CROSSING)) {
                        // a waist reading on the way across, the camera in its arm plane, the
                        // optical axis through the centroid's projection on that plane (the
                        // nearest it can point: the target is beside the plane), the image x
                        // axis (the longer side) across the plane or any roll
                        let theta = self.robot.dh[0].theta(rng.gen_range(lo..=hi));
                        let u = Vector3::new(theta.cos(), theta.sin(), 0.0);
                        let eye = Point3::from(
                            u * rng.gen_range(-0.5 * d_max..=d_max)
                                + Vector3::z() * rng.gen_range(0.0..=d_max),
                        );
                        let at =
                            Point3::from(u * u.dot(&centroid.coords)) + Vector3::z() * centroid.z;
                        let roll = if rng.gen_bool(0.5) {
                            rng.gen_range(-0.2..=0.2) + if rng.gen_bool(0.5) { 0.0 } else { PI }
                        } else {
                            rng.gen_range(-PI..=PI)
                        };
                        let across = Vector3::z().cross(&u);
                        return Some(crate::view::pose_looking_at(&eye, &at, &across, roll));
                    }
                    if rng.gen_bool(VIEW_AIMED) {
                        let r = self.robot;
                        let mut q = Vec5::from_fn(|i, _| rng.gen_range(r.lower[i]..=r.upper[i]));
                        return aim_wrist(r, &mut q, &centroid).then(|| r.fk(&q));
                    }
                    let lambda = rng.gen_range(0.0..=1.0);
                    // the orientation between the ends' (SLERP)
                    let between = ends.0.rotation.slerp(&ends.1.rotation, lambda);
                    if rng.gen_bool(VIEW_BETWEEN) {
                        // a camera between the ends' views as seen from the target, turned about
                        // the centroid by up to a spread that is itself log-uniform in [1/8, 1]
                        // of VIEW_SPREAD_DEG (dense near the ends and the arc between them),
                        // keeping the end cameras' orientation to the target
                        let mid = dir_a.slerp(&dir_b, lambda);
                        let scale = rng.gen_range(-(8f64.ln())..=0.0).exp();
                        let turn =
                            random_turn(&mut rng, &mid, scale * VIEW_SPREAD_DEG.to_radians());
                        let spread = scale * VIEW_DEPTH_SPREAD;
                        let depth = (depth_a + (depth_b - depth_a) * lambda)
                            * rng.gen_range(-spread..=spread).exp();
                        let dir = turn * mid.into_inner();
                        let inside = dir.angle(&normal) <= cone && (d_min..=d_max).contains(&depth);
                        return inside.then(|| {
                            Isometry3::from_parts(
                                nalgebra::Translation3::from(centroid.coords + dir * depth),
                                turn * between,
                            )
                        });
                    }
                    // uniform on the cone's spherical cap and in the depth range, the optical
                    // axis through the centroid, the image x axis of `between` rolled within
                    // VIEW_ROLL_SPREAD_DEG, or any roll
                    let tilt = rng.gen_range(cone.cos().min(1.0)..=1.0).acos();
                    let about = UnitQuaternion::from_axis_angle(&normal, rng.gen_range(0.0..TAU));
                    let dir =
                        about * (normal.into_inner() * tilt.cos() + perp(&normal) * tilt.sin());
                    let depth = rng.gen_range(d_min..=d_max);
                    let spread = if rng.gen_bool(VIEW_ANY_ROLL) {
                        PI
                    } else {
                        VIEW_ROLL_SPREAD_DEG.to_radians()
                    };
                    let roll = rng.gen_range(-spread..=spread);
                    Some(checker.view.pose_looking_at_target(
                        &dir,
                        depth,
                        &(between * Vector3::x()),
                        roll,
                    ))
                })
                .collect();
            draws += batch;
            let found: Vec<Vec<Vec5>> = poses
                .par_iter()
                .map(|pose| {
                    // every IK branch of the closest reachable pose
                    let Some(Ok(sols)) = pose.as_ref().map(|p| self.robot.ik_all(p, None)) else {
                        return Vec::new();
                    };
                    sols.into_iter()
                        .map(|s| s.q)
                        .filter(|q| {
                            self.robot.branch(q).meets(&branch)
                                && checker.view.check(&self.robot.fk(q)).1.is_ok()
                                && state_fault(self.robot, self.scene, &margins, q).is_none()
                        })
                        .collect()
                })
                .collect();
            for q in found.into_iter().flatten() {
                if out.len() < want {
                    out.push(q);
                }
            }
        }
        (out, draws)
    }

    /// Plans a reference for `input` (module docs). `scenario` names the reference. When no path
    /// holds over the intrinsics uncertainty set and `input.uncertainty_fallback`, it plans again
    /// with the estimate alone (not in the thesis): such a path keeps its constraints under the
    /// estimate only, which `PlanReport::uncertainty_held` = 0 says. Collisions do not depend on
    /// the intrinsics, so the fallback loosens only the view constraints. When both fail, the
    /// estimate's failure is returned, naming the set's. Both passes share one budget of
    /// `[planner] max_query_states` checked states: a set's pass that spent it all is not
    /// followed by the fallback.
    pub fn plan(&self, scenario: &str, input: &QueryInput) -> Result<Plan, PlanError> {
        let u = input.intrinsics_uncertainty;
        // the route graph is the last resort: it runs in the fallback's pass when there is one
        let fallback = input.uncertainty_fallback && u > 0.0;
        let over_set = self.plan_once(scenario, input, 0, !fallback);
        match over_set {
            Err(set_err)
                if fallback
                    && set_err.kind != FailureKind::InvalidInput
                    && set_err.checked_states < self.config.max_query_states =>
            {
                let estimate_only = QueryInput {
                    intrinsics_uncertainty: 0.0,
                    ..input.clone()
                };
                match self.plan_once(scenario, &estimate_only, set_err.checked_states, true) {
                    Ok(mut plan) => {
                        plan.report.query_ms += set_err.query_ms;
                        plan.report.search.checked_states += set_err.checked_states;
                        Ok(plan)
                    }
                    Err(mut e) => {
                        e.checked_states += set_err.checked_states;
                        e.message = format!(
                            "{} (with the estimate alone; over the {} % intrinsics set: {})",
                            e.message,
                            100.0 * u,
                            set_err.kind.code()
                        );
                        e.query_ms += set_err.query_ms;
                        Err(e)
                    }
                }
            }
            r => r,
        }
    }

    /// One pass of a query over `input`'s uncertainty set ([`Self::plan`]), after earlier passes
    /// checked `spent_before` states of the query's budget (`[planner] max_query_states`); with
    /// the route graph's pass when `route` (module docs, item 4).
    fn plan_once(
        &self,
        scenario: &str,
        input: &QueryInput,
        spent_before: u64,
        route: bool,
    ) -> Result<Plan, PlanError> {
        let t0 = Instant::now();
        let ms = |t: Instant| t.elapsed().as_secs_f64() * 1e3;
        let with_time = |mut e: PlanError| {
            e.query_ms = ms(t0);
            e
        };
        validate_input(self.robot, input).map_err(with_time)?;
        if let Some(c) = self.scene.first_contact(self.robot, &input.q_init) {
            return Err(with_time(fail(
                FailureKind::StartInvalid,
                format!("the arm collides at q_init ({c})"),
            )));
        }
        let margins = Margins::from_config(self.config);
        let start_margins = match margins.at_end(self.robot, self.scene, &input.q_init) {
            Ok(m) => m,
            Err(f) => {
                return Err(with_time(fail(
                    FailureKind::StartInvalid,
                    format!(
                        "at q_init: {f}, and under {END_MARGIN_FLOOR} of it, the least an end \
                         may keep"
                    ),
                )))
            }
        };
        let cands = goal_candidates(self.robot, self.scene, self.image_size, self.config, input)
            .map_err(with_time)?;
        let mut stats = SearchStats {
            goal_candidates: cands.len(),
            ..SearchStats::default()
        };
        let Some(best) = cands.iter().find(|c| c.status.is_ok()) else {
            let detail = cands
                .iter()
                .take(8)
                .map(|c| {
                    format!(
                        "candidate {} at {:.1} mm / {:.2} deg from the decomposed pose, image \
                         error {:.1} px: {}",
                        c.homography,
                        c.residual_m * 1e3,
                        c.residual_rad.to_degrees(),
                        c.image_error_px,
                        c.status
                            .as_ref()
                            .err()
                            .map_or("ok".to_string(), |s| s.to_string())
                    )
                })
                .collect::<Vec<_>>()
                .join("; ");
            return Err(with_time(fail(
                FailureKind::GoalUnreachable,
                if cands.is_empty() {
                    "no IK branch inside the joint limits reaches the decomposed desired pose"
                        .to_string()
                } else {
                    format!("no IK branch gives a valid goal configuration: {detail}")
                },
            )));
        };
        let tie = best.image_error_px + GOAL_TIE_PX;
        let mut tries: Vec<&GoalCandidate> = cands
            .iter()
            .filter(|c| c.status.is_ok() && c.image_error_px <= tie)
            .collect();
        tries.sort_by(|a, b| {
            let da = se3::cspace_distance(&a.q, &input.q_init, &self.config.joint_weights.into());
            let db = se3::cspace_distance(&b.q, &input.q_init, &self.config.joint_weights.into());
            da.total_cmp(&db)
        });

        let b_t_i = self.robot.fk(&input.q_init);
        let mut first_error: Option<PlanError> = None;
        // Every goal branch on the roadmap alone first, then again with view samples: a branch
        // the roadmap plans is never traded for one only view samples reach (thesis-occlusion's
        // first branch has no link; its view-sampled path ran at 27 px under 1 px of noise, the
        // roadmap's second branch at 8 px).
        // (view samples, route graph) of each pass
        let passes: &[(bool, bool)] = if self.config.view_samples > 0 && route {
            &[(false, false), (true, false), (false, true)]
        } else if self.config.view_samples > 0 {
            &[(false, false), (true, false)]
        } else {
            &[(false, false)]
        };
        let budget = self.config.max_query_states;
        for (k, goal, (with_views, with_route)) in passes
            .iter()
            .flat_map(|&v| tries.iter().enumerate().map(move |(k, &g)| (k, g, v)))
        {
            // once the query's checked states reach the budget, no goal branch or round starts
            if spent_before + stats.checked_states >= budget {
                break;
            }
            if with_views && k == 0 {
                // the pass with view samples is the fuller attempt: its failure is reported, and
                // the route pass's figures are appended to it (the end of `plan_once`)
                first_error = None;
            }
            stats.goals_tried += 1;
            let (mut checker, dropped) = self.checker(&goal.recon, &b_t_i, &goal.q, input);
            checker.measured = vec![input.q_init, goal.q];
            // the whole path keeps one elbow branch, not only each local path
            checker.lp = checker
                .lp
                .with_branch(path_branch(self.robot, &input.q_init, &goal.q));
            checker.end_margins = start_margins.min(
                &margins
                    .at_end(self.robot, self.scene, &goal.q)
                    .unwrap_or(margins),
            );
            stats.hypotheses = checker.view.hypotheses();
            stats.hypotheses_dropped = dropped;
            let mut states = 0u64;
            // the start state itself
            if let Err(f) = checker.view_check(&[input.q_init], &mut states) {
                first_error
                    .get_or_insert(fail(FailureKind::StartInvalid, format!("at q_init: {f}")));
                continue;
            }
            let (mut sf, mut gf) = (BTreeMap::new(), BTreeMap::new());
            let n = self.roadmap.len();
            // the route pass does not search the roadmap again: this branch's earlier passes
            // found no path on it, and the route's edges join the ends themselves
            let (start_links, goal_links, direct) = if with_route {
                (Vec::new(), Vec::new(), None)
            } else {
                let start_links = self.links(&checker, &input.q_init, &mut sf, &mut states);
                let goal_links = self.links(&checker, &goal.q, &mut gf, &mut states);
                let mut ls = LocalStats::default();
                let direct = checker.connect(&input.q_init, &goal.q, &mut ls).ok();
                states += ls.checked_states;
                stats.start_links = start_links.len();
                stats.goal_links = goal_links.len();

                // the roadmap nodes near the query's ends, and the share of them that see the
                // target
                let near = self.candidate_nodes(&input.q_init, &goal.q);
                let visible = near
                    .par_iter()
                    .filter(|&&i| checker.view.check(&self.roadmap.poses[i]).1.is_ok())
                    .count();
                states += near.len() as u64;
                stats.candidate_nodes = near.len();
                stats.candidate_nodes_visible = visible;
                (start_links, goal_links, direct)
            };
            let sampling = with_views;
            let share = stats.visible_share();
            let stuck = direct.is_none() && (start_links.is_empty() || goal_links.is_empty());
            let salt = stats.goals_tried as u64;
            let start_pose = b_t_i;
            let goal_pose = self.robot.fk(&goal.q);
            let (w_t, w_r) = (self.config.w_t, self.config.w_r);
            let graph = SearchGraph::new(
                self.roadmap,
                start_pose,
                goal_pose,
                start_links.iter().map(|l| (l.node, l.cost)).collect(),
                goal_links.iter().map(|l| (l.node, l.cost)).collect(),
                direct
                    .as_ref()
                    .map(|_| se3::workspace_distance(&start_pose, &goal_pose, w_t, w_r)),
                w_t,
                w_r,
            );
            let mut search = SearchState::new(self.roadmap);
            let linked =
                |views: &Option<ViewGraph>, x: usize| views.as_ref().is_some_and(|v| v.touches(x));
            // view samples before the first search when an end has no link or few candidate
            // nodes see the target, else after it fails; each further round draws VIEW_GROWTH
            // times more (the memos hold across the searches)
            let mut rounds_left = if sampling {
                self.config.view_rounds.max(1)
            } else {
                0
            };
            let mut want = self.config.view_samples;
            let mut views: Option<ViewGraph> = None;
            if sampling && (stuck || !(share >= self.config.view_below_share)) {
                views =
                    Some(self.view_graph(&checker, &input.q_init, &goal.q, want, salt, &mut stats));
                rounds_left -= 1;
            }
            let (mut start_ok, mut goal_ok, mut result);
            loop {
                start_ok = direct.is_some() || !start_links.is_empty() || linked(&views, n);
                goal_ok = direct.is_some() || !goal_links.is_empty() || linked(&views, n + 1);
                result = match (&views, start_ok && goal_ok) {
                    (_, false) => None,
                    (Some(v), true) => self.search(&checker, &v.attach(graph.clone()), &mut search),
                    (None, true) => self.search(&checker, &graph, &mut search),
                };
                if result.is_some() || rounds_left == 0 {
                    break;
                }
                let spent = spent_before
                    + stats.checked_states
                    + search.node_states
                    + search.states
                    + states;
                if spent >= budget {
                    break;
                }
                if views.is_some() {
                    want = want.saturating_mul(VIEW_GROWTH).min(MAX_VIEW_SAMPLES);
                }
                views =
                    Some(self.view_graph(&checker, &input.q_init, &goal.q, want, salt, &mut stats));
                rounds_left -= 1;
            }
            // the route graph, once the view graph's rounds found no path (module docs, item 4)
            let spent =
                spent_before + stats.checked_states + search.node_states + search.states + states;
            if result.is_none() && with_route && spent < budget {
                let v = views.get_or_insert_with(ViewGraph::default);
                let first = n + 2 + v.poses.len();
                if let Some((nodes, edges)) = self.route_graph(
                    &checker,
                    &input.q_init,
                    &goal.q,
                    salt,
                    first,
                    budget - spent,
                    &mut states,
                    &mut stats,
                ) {
                    v.poses.extend(nodes.iter().map(|q| self.robot.fk(q)));
                    v.edges.extend(edges);
                    (start_ok, goal_ok) = (true, true);
                    result = self.search(&checker, &v.attach(graph.clone()), &mut search);
                }
            }
            stats.checked_states += search.node_states + search.states + states;
            stats.edges_checked += search.checked;
            stats.edges_failed += search.failed;
            if !start_ok {
                first_error.get_or_insert(fail(
                    FailureKind::StartNotConnectable,
                    format!(
                        "no roadmap node is reachable from q_init under the constraints: {}; {}",
                        summarize(&sf),
                        stats.view_summary()
                    ),
                ));
                continue;
            }
            if !goal_ok {
                first_error.get_or_insert(fail(
                    FailureKind::GoalNotConnectable,
                    format!(
                        "no roadmap node reaches q_goal under the constraints: {}; {}",
                        summarize(&gf),
                        stats.view_summary()
                    ),
                ));
                continue;
            }
            let Some(found) = result else {
                let mut blocked = String::new();
                let nodes_out: usize = search.node_why.values().sum();
                if nodes_out > 0 {
                    blocked += &format!(
                        "; {nodes_out} roadmap nodes next to the search fail: {}",
                        tally(&search.node_why)
                    );
                }
                if search.failed > 0 {
                    blocked += &format!("; failed edges: {}", tally(&search.edge_why));
                }
                first_error.get_or_insert(fail(
                    FailureKind::NoPath,
                    format!(
                        "q_init ({} links) and q_goal ({} links) are on the roadmap but no path \
                         keeps the target in view, unoccluded and the arm free ({} edges \
                         checked, {} failed){}; {}",
                        start_links.len(),
                        goal_links.len(),
                        search.checked,
                        search.failed,
                        blocked,
                        stats.view_summary()
                    ),
                ));
                continue;
            };
            stats.expanded = found.expanded;
            let query_ms = ms(t0);

            // the path's polylines, in travel order
            let mut polys: Vec<Vec<Vec5>> = Vec::new();
            for (i, step) in found.steps.iter().enumerate().skip(1) {
                let from = found.nodes[i - 1];
                let poly = match *step {
                    Step::Roadmap(e) => {
                        let [a, b] = self.roadmap.edges[e as usize];
                        let mut st = LocalStats::default();
                        let mut p = checker
                            .lp
                            .ik_path(
                                &self.roadmap.nodes[a as usize],
                                &self.roadmap.nodes[b as usize],
                                &mut st,
                            )
                            .expect("edge passed its check");
                        if from == b as usize {
                            p.reverse();
                        }
                        p
                    }
                    Step::Start(l) => start_links[l].poly.clone(),
                    Step::Goal(l) => {
                        let mut p = goal_links[l].poly.clone();
                        p.reverse();
                        p
                    }
                    Step::Direct => direct.clone().expect("direct edge passed"),
                    Step::View(e) => {
                        let edge = &views.as_ref().expect("a view edge has its graph").edges[e];
                        let mut p = edge.poly.clone();
                        if from != edge.ends.0 {
                            p.reverse();
                        }
                        p
                    }
                    Step::Begin => unreachable!("only the first step begins"),
                };
                polys.push(poly);
            }
            let t_post = Instant::now();
            let post = PostProcessor {
                checker: &checker,
                config: self.config,
                timing: &self.timing,
            };
            let out = match post.process(polys, scenario, input, goal.rho_desired()) {
                Ok(out) => out,
                Err(e) => return Err(with_time(fail(FailureKind::NoPath, e.to_string()))),
            };
            let min_joint_margin_deg = out
                .path
                .iter()
                .map(|q| Margins::limit_distance(self.robot, q))
                .fold(f64::INFINITY, f64::min)
                .to_degrees();
            let min_clearance_m = out
                .path
                .iter()
                .map(|q| self.scene.clearance(self.robot, q))
                .fold(f64::INFINITY, f64::min);
            let report = PlanReport {
                min_joint_margin_deg,
                min_clearance_m,
                roadmap_nodes: self.roadmap.len(),
                path_nodes: found.nodes.len(),
                waypoints: out.waypoints,
                waypoint_times_s: out.waypoint_times_s,
                samples: out.reference.samples.len(),
                duration_s: out.reference.duration_s,
                min_fov_margin_px: out.min_fov_margin_px,
                query_ms,
                post_ms: ms(t_post),
                goal_blend_px: out.goal_blend_px,
                smoothing: out.smoothing,
                path_cost: found.cost,
                q_goal: goal.q,
                goal_residual_m: goal.residual_m,
                goal_residual_rad: goal.residual_rad,
                goal_image_error_px: goal.image_error_px,
                camera_path: out.camera_path,
                search: stats,
                uncertainty_held: input.intrinsics_uncertainty,
            };
            return Ok(Plan {
                reference: out.reference,
                report,
                path: out.path,
                reconstruction: goal.recon.clone(),
            });
        }
        let mut e = first_error
            .unwrap_or_else(|| fail(FailureKind::GoalUnreachable, "no goal candidate to try"));
        if stats.route_rounds > 0 {
            e.message = format!(
                "{}; then the route graph: {} samples, {} searches, {} links checked, no route",
                e.message, stats.route_states, stats.route_rounds, stats.route_links_checked
            );
        }
        if spent_before + stats.checked_states >= budget {
            let tried = stats.goals_tried;
            let of = passes.len() * tries.len();
            e.message = format!(
                "{}; the query stopped after {} checked states, its budget ([planner] \
                 max_query_states = {budget}), with {tried} of {of} goal tries done",
                e.message,
                spent_before + stats.checked_states
            );
        }
        e.checked_states = stats.checked_states;
        Err(with_time(e))
    }
}

/// A regulation-only reference (classical IBVS): the desired image and its depth ratios from the
/// best goal candidate's reconstruction (or the first visible decomposition when none is valid).
pub fn regulation_only_reference(
    robot: &Robot,
    scene: &Scene,
    image_size: (u32, u32),
    config: &PlannerConfig,
    scenario: &str,
    input: &QueryInput,
) -> Result<Reference, PlanError> {
    validate_input(robot, input)?;
    let cands = goal_candidates(robot, scene, image_size, config, input)?;
    let c = cands.first().ok_or_else(|| {
        fail(
            FailureKind::GoalUnreachable,
            "no IK branch reaches the decomposed desired pose",
        )
    })?;
    let rho = c.rho_desired();
    Ok(Reference::regulation_only(
        scenario,
        &input.intrinsics,
        input.d_star,
        input.s_init.iter().map(|p| [p.x, p.y]).collect(),
        input.s_desired.iter().map(|p| [p.x, p.y]).collect(),
        rho,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_aimed_wrist_puts_the_target_s_projection_on_the_optical_axis() {
        let robot = Robot::crs_a255(0.008);
        let at = Point3::new(0.35, -0.12, 0.0);
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let mut aimed = 0;
        for _ in 0..200 {
            let mut q = Vec5::from_fn(|i, _| rng.gen_range(robot.lower[i]..=robot.upper[i]));
            if !aim_wrist(&robot, &mut q, &at) {
                continue;
            }
            aimed += 1;
            assert!(robot.within_limits(&q));
            let t = robot.fk(&q);
            let theta = robot.dh[0].theta(q[0]);
            let normal = Vector3::new(-theta.sin(), theta.cos(), 0.0);
            let on_plane = at - normal * normal.dot(&at.coords);
            let v = (on_plane - Point3::from(t.translation.vector)).normalize();
            let z = t.rotation * Vector3::z();
            assert!(z.dot(&v) > (1e-3f64).cos(), "{q:?}: {}", z.angle(&v));
        }
        assert!(aimed > 50, "{aimed} of 200 aimed");
    }
}
