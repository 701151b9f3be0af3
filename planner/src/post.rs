//! Post-processing (Sec. 3.6-3.7 and Fig. 4.13-4.16): smoothing, re-discretisation, timing, the
//! C2 splines s*(t) and Psi(t), and the reference file.
//!
//! ## Smoothing (`[planner] smoothing`)
//! - `none`: the A* path as it is.
//! - `shortcut` (the default): every pair of waypoints `(i, j)`, `j > i + 1`, is tried as a
//!   direct local path under **every** constraint (IK polyline, exact collision check, view
//!   check, the margins of every planned state), and the chain of least cruise time is taken by a
//!   shortest-path pass over those links (the thesis reruns A* on the returned path; this is that
//!   search on the path's waypoints, minimising the duration at the cruise rate, not the node
//!   count). Then partial shortcuts (OMPL's `shortcutPath`): up to 6 rounds of 8 random pairs of
//!   vertices around a waypoint, each round taking the link that saves the most cruise time. The
//!   path with partial shortcuts is kept when its timed reference is shorter and no less smooth
//!   ([`PostProcessor::process`]).
//! - `spline`: `shortcut`, then the break points are removed (Fig. 4.16): the curve below leaves
//!   out the vertices within a blend distance of each interior waypoint (40 % of the shorter
//!   neighbouring leg). If the timed curve fails a check, the blend distances are halved (4
//!   tries) and then the smoothing is rejected: the curve through every vertex of the shortcut
//!   path is taken and the report says so.
//!
//! ## The smooth curve
//! No joint polyline is left in the reference: the path is the not-a-knot C2 cubic spline
//! `q(sigma)` in joint-space arc length (the weighted metric of Eq. 3.16) through the vertices
//! of the checked polyline (the IK states of the local paths, at most 0.1 rad apart), less those
//! the spline smoothing leaves out. At a waypoint that is not blended the curve still passes
//! through it, rounded within one vertex spacing.
//!
//! ## Timing
//! The curve is timed by TOPP-RA ([`crate::topp`]) on a grid of its knots and steps of at most
//! `grid_step_rad` (0.2 deg, any joint), under
//! - each joint's speed limit and `accel_share` (50 %) of its acceleration limit (the
//!   controller's feedback caps at 80 %);
//! - the camera speeds `max_speed_m_s` and `max_rot_speed_deg_s` (at 99.8 %: the caps hold at the
//!   grid points): with `J` the camera Jacobian, `|J_v q'(sigma)| sdot <= max_speed_m_s` and
//!   `|J_w q'(sigma)| sdot <= max_rot_speed`, bounds on `sdot^2` per grid point;
//! - the ramp: with `lambda` the cruise time (the time at the cruise rate, `d lambda / d sigma =
//!   g = max(|J_v q'| / max_speed_m_s, |J_w q'| / max_rot_speed, max_i |q_i'| / qdot_max_i)`),
//!   `|d^2 lambda / dt^2| <= 1 / min_ramp_s` (0.5 s from rest to the cruise rate, like the
//!   controller's resume ramp) over the first and last `min_ramp_s` of `lambda`, a further
//!   channel of TOPP-RA with `q' = g`, `q'' = g'` there (0 between). Over the whole path it
//!   made the speed recover slowly after each waypoint: on thesis-occlusion the image speed
//!   varied by 1.68x within a 0.25 s window beyond the quarter second after a waypoint;
//! - the image: each coordinate of each predicted feature is a channel (its `d/dsigma` and
//!   `d^2/dsigma^2` by finite differences on the grid) whose acceleration is at most
//!   `max_image_accel_px_s2` (1500 px/s^2). Without it, a waypoint of thesis-occlusion near the
//!   target was turned at about 4000 px/s^2 for 80 ms, and under image noise the tracking error
//!   reached 11.7 px (noise 0.5 px) and 18.2 px (1 px; the scenarios' bound is 10 px; 2.8 and
//!   5.8 px with the polyline timing); at 2500 px/s^2 still 10.5 px.
//!
//! It starts and ends at rest. The reference samples the timed curve at the grid points, and
//! between them at the sampling rules below (in `sigma`, at the profile's times); the first and
//! last sample are exactly `q_init` and the goal. The sampled joint polyline is then checked
//! against every constraint (limits with their margin, exact collision check, view check), and
//! its finite-difference joint speeds and accelerations against the limits. If a check fails at
//! every blend, the fall-back is the old polyline timing: the checked polyline itself,
//! re-discretised and timed vertex by vertex (below), and the report's smoothing says
//! `polyline timing` and why.
//!
//! ## Re-discretisation (Eq. 3.21-3.22)
//! A piece between two samples is split into `max(D_W / zeta, |dq|_inf / 1 deg, motion / 2 px,
//! dt / max_sample_dt_s)` equal pieces (in `sigma` on the curve; linear in joint space in the
//! fall-back, so that the samples stay on the checked polyline), and any piece still over 2 px
//! of feature motion, 1 deg of joint motion, `zeta` of workspace distance or `max_sample_dt_s`
//! (9 ms) is halved. `zeta` is a distance in the metric of Eq. 3.17 with `w_t` per metre and
//! `w_r` per radian (the thesis never states a unit).
//!
//! ## Polyline timing (the fall-back)
//! The path is walked at the cruise rate: each piece takes
//! `tau = max(|dt| / max_speed_m_s, angle / max_rot_speed, max_i |dq_i| / qdot_max_i)`, so the
//! camera moves at `max_speed_m_s` or `max_rot_speed_deg_s` unless a joint speed limit binds.
//! With `lambda` the accumulated cruise time and `f = d lambda / dt` in [0, 1], a trapezoidal
//! profile in `f^2` over `lambda` (forward and backward passes) starts and stops at rest with
//! `d^2 lambda / dt^2` at most `1 / min_ramp_s` and at most `accel_share * a_max_i / |dq_i/dlambda|`
//! per joint. Then the finite-difference joint accelerations of the sampled, piecewise linear
//! `q(t)` (corners included) are checked against `a_max_i` and the speed is lowered at every
//! offending vertex until they all pass. Pieces longer than `max_sample_dt_s` (< 10 ms) are split
//! and the profile recomputed, until none is.
//!
//! ## Splines and the goal blend
//! s*(t) and Psi(t) are one clamped C2 cubic spline (zero velocity at both ends) of
//! `[u_1, v_1, .., u_n, v_n, rho_1, .., rho_n]` through the samples. The samples' images are the
//! ones the reconstruction predicts (Eq. 3.6, 3.3) at the configurations the arm takes. The arm
//! may not reach the decomposed desired pose exactly (a 5-DOF arm, or wrong intrinsics); then the
//! predicted image at the end differs from the measured desired image, and the difference (pixels
//! and depth ratios) is blended in with a C2 smootherstep weight `10x^3 - 15x^4 + 6x^5` over the
//! last `blend_fraction` of the path, so that the last sample is exactly the measured desired
//! image. Its size is the reference's `goal_blend_px`.

use crate::checker::{Checker, PathFailure};
use crate::local::LocalStats;
use crate::plan::QueryInput;
use crate::topp::{self, ToppError};
use model::camera::border_margin;
use model::reference::{ReferenceError, Sample, REFERENCE_VERSION};
use model::scenario::{PlannerConfig, Smoothing};
use model::spline::{CubicSpline, EndCondition};
use model::ModelError;
use model::{se3, Reference, Vec5, N_JOINTS};
use nalgebra::{Isometry3, Point2};
use rayon::prelude::*;

/// Options of the timing law and the sampling of the reference (module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TimingOptions {
    /// Shortest time to reach the cruise rate from rest (s): `d^2 lambda / dt^2 <= 1 / min_ramp_s`.
    pub min_ramp_s: f64,
    /// Share of each joint's acceleration limit the timing plans with (the controller caps at
    /// 80 %, `control::ACCEL_SHARE`).
    pub accel_share: f64,
    /// Largest joint step between two grid points of the time parameterisation (rad).
    pub grid_step_rad: f64,
    /// Largest acceleration of each image coordinate of each feature the timing plans with
    /// (px/s^2).
    pub max_image_accel_px_s2: f64,
    /// Longest time between two samples (s); below the reference's 10 ms.
    pub max_sample_dt_s: f64,
    /// Largest feature motion between two samples (px).
    pub max_feature_step_px: f64,
    /// Largest joint motion between two samples (rad).
    pub max_joint_step_rad: f64,
    /// Share of the path over which the goal difference is blended in.
    pub blend_fraction: f64,
}

impl Default for TimingOptions {
    fn default() -> Self {
        TimingOptions {
            min_ramp_s: 0.5,
            accel_share: 0.5,
            grid_step_rad: 0.2f64.to_radians(),
            max_image_accel_px_s2: 1500.0,
            max_sample_dt_s: 0.009,
            max_feature_step_px: 2.0,
            max_joint_step_rad: 1f64.to_radians(),
            blend_fraction: 0.3,
        }
    }
}

/// Why a smooth, time-optimally timed curve was rejected (the report names the reason).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SmoothingRejected {
    /// The joint spline through the kept vertices could not be made.
    #[error("{0}")]
    Spline(ModelError),
    /// The smoothed path fails a constraint.
    #[error("{0}")]
    Check(PathFailure),
    /// The time parameterisation failed.
    #[error("timing: {0}")]
    Timing(ToppError),
    /// The sampled joint path exceeds a joint's speed or acceleration limit.
    #[error("the samples take joint {joint} to {ratio:.3} of its {what} limit")]
    Limit {
        joint: usize,
        what: &'static str,
        ratio: f64,
    },
}

/// Why the reference could not be made from a checked path.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PostError {
    #[error("the reference spline failed: {0}")]
    Spline(ModelError),
    #[error("the planned reference is inconsistent: {0}")]
    Reference(ReferenceError),
}

/// The post-processed path: the reference, the joint path it follows, and its figures.
#[derive(Debug, Clone)]
pub struct Processed {
    pub reference: Reference,
    /// The certified joint path the reference follows (every vertex is a reference sample).
    pub path: Vec<Vec5>,
    /// Waypoints after smoothing, start and goal included.
    pub waypoints: usize,
    /// The smoothing applied (`none`, `shortcut`, `spline`, or `shortcut (spline rejected: ..)`).
    pub smoothing: String,
    /// Smallest margin of s*(t) inside the image, evaluated every millisecond (px).
    pub min_fov_margin_px: f64,
    /// Largest pixel difference blended in at the goal (module docs).
    pub goal_blend_px: f64,
    /// When the reference passes each interior waypoint (s).
    pub waypoint_times_s: Vec<f64>,
    /// The camera's path against the straight line between its ends.
    pub camera_path: CameraPath,
}

/// How far the camera travels along a path, against the straight line between its ends (issue
/// 14 item 2): the sums over the reference's samples of the distance between consecutive camera
/// centres and of the geodesic angle between consecutive orientations, and the same between the
/// first and the last pose alone.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct CameraPath {
    /// Distance the camera centre travels (m).
    pub length_m: f64,
    /// Angle the camera turns through (rad).
    pub turn_rad: f64,
    /// Distance between the end poses' centres (m).
    pub straight_m: f64,
    /// Geodesic angle between the end poses (rad).
    pub straight_rad: f64,
}

impl CameraPath {
    /// The figures of the camera poses `poses`, in travel order.
    pub fn of(poses: &[Isometry3<f64>]) -> CameraPath {
        let mut out = CameraPath::default();
        for w in poses.windows(2) {
            let (m, rad) = se3::pose_residual(&w[0], &w[1]);
            out.length_m += m;
            out.turn_rad += rad;
        }
        if let (Some(a), Some(b)) = (poses.first(), poses.last()) {
            (out.straight_m, out.straight_rad) = se3::pose_residual(a, b);
        }
        out
    }
}

/// The post-processing of one query's path (module docs). Like OMPL's path simplifier, which
/// needs only the space information, it needs only the validity checker of the query (its robot
/// and view model), the planner parameters of the scenario and the timing options.
pub struct PostProcessor<'c, 'a> {
    pub checker: &'c Checker<'a>,
    pub config: &'c PlannerConfig,
    pub timing: &'c TimingOptions,
}

/// One sample of the path: configuration, camera pose, predicted image.
#[derive(Debug, Clone)]
struct Pt {
    q: Vec5,
    pose: Isometry3<f64>,
    px: Vec<Point2<f64>>,
    rho: Vec<f64>,
    /// Extra factor on the speed cap at this vertex (polyline timing).
    cap: f64,
    /// Arc length along the smooth curve (its timing).
    sigma: f64,
}

fn pt(checker: &Checker, q: Vec5) -> Pt {
    let pose = checker.lp.robot.fk(&q);
    let pred = checker.view.predict(&pose);
    Pt {
        q,
        pose,
        px: pred.px,
        rho: pred.rho,
        cap: 1.0,
        sigma: 0.0,
    }
}

fn motion(a: &Pt, b: &Pt) -> f64 {
    a.px.iter()
        .zip(&b.px)
        .map(|(p, q)| (p - q).norm())
        .fold(0.0, f64::max)
}

/// Concatenates polylines that join end to start.
fn concat(polys: &[Vec<Vec5>]) -> (Vec<Vec5>, Vec<usize>) {
    let mut out: Vec<Vec5> = Vec::new();
    let mut corners = Vec::new();
    for p in polys {
        if out.is_empty() {
            out.extend_from_slice(p);
        } else {
            corners.push(out.len() - 1);
            out.extend_from_slice(&p[1..]);
        }
    }
    (out, corners)
}

/// Cruise time of the joint polyline `poly` (module docs, [`cruise_time`]): the time the path
/// takes at the cruise rate, the duration the shortcut minimises.
fn poly_time(robot: &model::Robot, config: &PlannerConfig, poly: &[Vec5]) -> f64 {
    let poses: Vec<Isometry3<f64>> = poly.iter().map(|q| robot.fk(q)).collect();
    (1..poly.len())
        .map(|i| {
            piece_time(
                robot,
                config,
                (&poly[i - 1], &poses[i - 1]),
                (&poly[i], &poses[i]),
            )
        })
        .sum()
}

/// Pairs of vertices tried per round of the partial shortcuts (checked in parallel).
const PARTIAL_BATCH: usize = 8;
/// Rounds of partial shortcuts at most; a round that saves nothing ends them.
const PARTIAL_ROUNDS: usize = 6;
/// Least share of a sub-path's cruise time a partial shortcut must save to be taken.
const PARTIAL_MIN_SAVING: f64 = 0.02;

/// The cheapest chain over the path's waypoints (module docs): every pair `(i, j)`, `j > i + 1`,
/// is tried as a direct local path, and a shortest-path pass over the DAG of the path's own edges
/// and the links that passed takes the chain of least cruise time.
fn waypoint_shortcut(
    checker: &Checker,
    config: &PlannerConfig,
    polys: Vec<Vec<Vec5>>,
) -> Vec<Vec<Vec5>> {
    let l = polys.len() + 1;
    if l <= 2 {
        return polys;
    }
    let robot = checker.lp.robot;
    let mut w: Vec<Vec5> = vec![polys[0][0]];
    w.extend(polys.iter().map(|p| *p.last().expect("non-empty")));
    let pairs: Vec<(usize, usize)> = (0..l)
        .flat_map(|i| (i + 2..l).map(move |j| (i, j)))
        .filter(|(i, j)| l <= 40 || j - i <= 12)
        .collect();
    let links: Vec<Option<(Vec<Vec5>, f64)>> = pairs
        .par_iter()
        .map(|&(i, j)| {
            let mut st = LocalStats::default();
            let poly = checker.connect(&w[i], &w[j], &mut st).ok()?;
            let t = poly_time(robot, config, &poly);
            Some((poly, t))
        })
        .collect();
    let own: Vec<f64> = polys.iter().map(|p| poly_time(robot, config, p)).collect();
    // shortest chain over the DAG i < j
    let mut best = vec![f64::INFINITY; l];
    let mut from: Vec<Option<(usize, Option<usize>)>> = vec![None; l];
    best[0] = 0.0;
    for j in 1..l {
        // the path's own edge
        let c = best[j - 1] + own[j - 1];
        if c < best[j] {
            best[j] = c;
            from[j] = Some((j - 1, None));
        }
        for (k, &(a, _)) in pairs.iter().enumerate().filter(|(_, &(_, b))| b == j) {
            if let Some((_, t)) = &links[k] {
                let c = best[a] + t;
                if c < best[j] - 1e-12 {
                    best[j] = c;
                    from[j] = Some((a, Some(k)));
                }
            }
        }
    }
    let mut out = Vec::new();
    let mut j = l - 1;
    let mut polys: Vec<Option<Vec<Vec5>>> = polys.into_iter().map(Some).collect();
    let mut links = links;
    while j > 0 {
        let (i, link) = from[j].expect("reachable");
        out.push(match link {
            None => polys[i].take().expect("each edge once"),
            Some(k) => links[k].take().expect("each link once").0,
        });
        j = i;
    }
    out.reverse();
    out
}

/// A partial shortcut that passed: the vertices `a..=b` it replaces, its polyline and the cruise
/// time it saves (s).
struct Cut {
    a: usize,
    b: usize,
    link: Vec<Vec5>,
    saved: f64,
}

/// Partial shortcuts (OMPL's `shortcutPath`): pairs of vertices of the path with a waypoint
/// between them, drawn at random (seeded by `[planner] seed`), are tried as direct local paths;
/// each round takes the one that saves the most cruise time (at least [`PARTIAL_MIN_SAVING`] of
/// the sub-path's), so a corner is cut where the waypoints themselves cannot be joined.
fn partial_shortcut(
    checker: &Checker,
    config: &PlannerConfig,
    polys: Vec<Vec<Vec5>>,
) -> Vec<Vec<Vec5>> {
    use rand::{Rng, SeedableRng};
    let robot = checker.lp.robot;
    let (mut dense, corners) = concat(&polys);
    let mut corners: Vec<usize> = corners;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(config.seed ^ 0x5348_4f52_5443_5554);
    for _ in 0..PARTIAL_ROUNDS {
        if corners.is_empty() {
            break;
        }
        // a pair (a, b) around a random waypoint c, a < c < b
        let pairs: Vec<(usize, usize)> = (0..PARTIAL_BATCH)
            .map(|_| {
                let c = corners[rng.gen_range(0..corners.len())];
                (rng.gen_range(0..c), rng.gen_range(c + 1..dense.len()))
            })
            .collect();
        let tried: Vec<Option<Cut>> = pairs
            .par_iter()
            .map(|&(a, b)| {
                let old = poly_time(robot, config, &dense[a..=b]);
                let mut st = LocalStats::default();
                let link = checker.connect(&dense[a], &dense[b], &mut st).ok()?;
                let saved = old - poly_time(robot, config, &link);
                (saved > PARTIAL_MIN_SAVING * old).then_some(Cut { a, b, link, saved })
            })
            .collect();
        let Some(Cut { a, b, link, .. }) = tried
            .into_iter()
            .flatten()
            .max_by(|x, y| x.saved.total_cmp(&y.saved))
        else {
            break;
        };
        let shift = link.len() as isize - (b - a + 1) as isize;
        let mut next: Vec<usize> = corners.iter().copied().filter(|&c| c < a).collect();
        if a > 0 {
            next.push(a);
        }
        let b_new = (b as isize + shift) as usize;
        if b < dense.len() - 1 {
            next.push(b_new);
        }
        next.extend(
            corners
                .iter()
                .filter(|&&c| c > b)
                .map(|&c| (c as isize + shift) as usize),
        );
        dense.splice(a..=b, link);
        corners = next;
    }
    // back to polylines joined end to start, split at the waypoints
    let mut out = Vec::with_capacity(corners.len() + 1);
    let mut start = 0;
    for &c in corners.iter().chain(std::iter::once(&(dense.len() - 1))) {
        out.push(dense[start..=c].to_vec());
        start = c;
    }
    out
}

/// The path as a C2 curve in arc length (module docs): a not-a-knot cubic spline `q(sigma)`
/// through the vertices of `dense`, leaving out those within `frac` of the shorter neighbouring
/// leg of each interior waypoint (`corners`, indices into `dense`). Returns the spline and the
/// waypoints' `sigma`.
fn arc_spline(
    dense: &[Vec5],
    corners: &[usize],
    w: &Vec5,
    frac: f64,
) -> Result<(CubicSpline, Vec<f64>), ModelError> {
    // strictly increasing arc length
    let mut sigma = vec![0.0];
    let mut pts = vec![dense[0]];
    let mut corner_sigma = Vec::new();
    for (k, q) in dense.iter().enumerate().skip(1) {
        let d = se3::cspace_distance(q, pts.last().expect("non-empty"), w);
        if d > 1e-12 {
            sigma.push(sigma.last().expect("non-empty") + d);
            pts.push(*q);
        }
        if corners.contains(&k) {
            corner_sigma.push(*sigma.last().expect("non-empty"));
        }
    }
    let total = *sigma.last().expect("non-empty");
    let mut bounds = vec![0.0];
    bounds.extend(&corner_sigma);
    bounds.push(total);
    let blend: Vec<f64> = (1..bounds.len() - 1)
        .map(|c| frac * (bounds[c] - bounds[c - 1]).min(bounds[c + 1] - bounds[c]))
        .collect();
    let keep: Vec<usize> = (0..pts.len())
        .filter(|&k| {
            k == 0
                || k == pts.len() - 1
                || corner_sigma
                    .iter()
                    .zip(&blend)
                    .all(|(c, b)| *b == 0.0 || (sigma[k] - c).abs() > *b)
        })
        .collect();
    let t: Vec<f64> = keep.iter().map(|&k| sigma[k]).collect();
    let y: Vec<Vec<f64>> = keep
        .iter()
        .map(|&k| pts[k].iter().copied().collect())
        .collect();
    let spline = CubicSpline::interpolate(&t, &y, EndCondition::NotAKnot)?;
    Ok((spline, corner_sigma))
}

/// First and second derivatives of `y` over the increasing `grid` by finite differences (central
/// inside, one-sided at the ends).
fn grid_derivatives(grid: &[f64], y: &[f64]) -> (Vec<f64>, Vec<f64>) {
    let n = grid.len();
    let mut d1 = vec![0.0; n];
    let mut d2 = vec![0.0; n];
    if n < 2 {
        return (d1, d2);
    }
    for (i, d) in d1.iter_mut().enumerate() {
        let (a, b) = (i.saturating_sub(1), (i + 1).min(n - 1));
        *d = (y[b] - y[a]) / (grid[b] - grid[a]);
    }
    if n >= 3 {
        for i in 1..n - 1 {
            let (h0, h1) = (grid[i] - grid[i - 1], grid[i + 1] - grid[i]);
            d2[i] = 2.0 * ((y[i + 1] - y[i]) / h1 - (y[i] - y[i - 1]) / h0) / (h0 + h1);
        }
        d2[0] = d2[1];
        d2[n - 1] = d2[n - 2];
    }
    (d1, d2)
}

/// Share of `max_speed_m_s` and `max_rot_speed_deg_s` the curve's timing plans with: the caps
/// hold at the grid points, and between them the camera went 0.06 % over at 100 % (measured on
/// thesis-occlusion).
const CAMERA_SPEED_SHARE: f64 = 0.998;

/// A path sampled for the reference: its points, their times, the interior waypoints' times,
/// and (set by the caller) the waypoints left after smoothing, start and goal included.
struct Timed {
    pts: Vec<Pt>,
    t: Vec<f64>,
    waypoint_times_s: Vec<f64>,
    waypoints: usize,
}

/// Cruise time of a piece: `max(|dt| / max_speed_m_s, angle / max_rot_speed, max_i |dq_i| /
/// qdot_max_i)` (module docs).
fn cruise_time(robot: &model::Robot, config: &PlannerConfig, a: &Pt, b: &Pt) -> f64 {
    piece_time(robot, config, (&a.q, &a.pose), (&b.q, &b.pose))
}

/// [`cruise_time`] of the piece between two configurations and their camera poses.
fn piece_time(
    robot: &model::Robot,
    config: &PlannerConfig,
    a: (&Vec5, &Isometry3<f64>),
    b: (&Vec5, &Isometry3<f64>),
) -> f64 {
    let (p, ang) = se3::pose_residual(a.1, b.1);
    let dq = b.0 - a.0;
    let mut t = (p / config.max_speed_m_s)
        .max(ang / config.max_rot_speed_deg_s.to_radians())
        .max(1e-9);
    for j in 0..N_JOINTS {
        t = t.max(dq[j].abs() / robot.max_velocity[j]);
    }
    t
}

/// The curve `spline` timed by TOPP-RA and sampled (module docs); `ends` are the exact first
/// and last configurations.
fn time_curve(
    checker: &Checker,
    config: &PlannerConfig,
    opts: &TimingOptions,
    spline: &CubicSpline,
    corner_sigma: &[f64],
    ends: (Vec5, Vec5),
) -> Result<Timed, SmoothingRejected> {
    let robot = checker.lp.robot;
    let q_of = |s: f64| -> Vec5 {
        let v = spline.value(s);
        Vec5::from_fn(|i, _| v[i])
    };
    // the grid: every knot, and steps of at most grid_step_rad between
    let knots = spline.knots();
    let mut grid = vec![knots[0]];
    for w in knots.windows(2) {
        let n = ((q_of(w[1]) - q_of(w[0])).amax() / opts.grid_step_rad)
            .ceil()
            .clamp(1.0, 1e6) as usize;
        grid.extend((1..=n).map(|i| w[0] + (w[1] - w[0]) * i as f64 / n as f64));
    }
    if grid.len() > topp::MAX_GRID {
        return Err(SmoothingRejected::Timing(ToppError::TooLarge(grid.len())));
    }
    // channels: the joints, the cruise rate lambda (its acceleration is the ramp), the image
    // coordinates of the features (their accelerations)
    let (v_max, w_max) = (
        config.max_speed_m_s,
        config.max_rot_speed_deg_s.to_radians(),
    );
    let mut joints = Vec::with_capacity(grid.len());
    let mut x_max = Vec::with_capacity(grid.len());
    let mut rate = Vec::with_capacity(grid.len());
    let mut image: Vec<Vec<f64>> = Vec::with_capacity(grid.len());
    for &s in &grid {
        let q = q_of(s);
        let d1 = Vec5::from_column_slice(&spline.derivative(s));
        let d2 = Vec5::from_column_slice(&spline.second_derivative(s));
        let twist = robot.jacobian_base(&q) * d1;
        let (lin, ang) = (
            twist.fixed_rows::<3>(0).norm(),
            twist.fixed_rows::<3>(3).norm(),
        );
        let camera = (lin / v_max).max(ang / w_max);
        let mut g = camera;
        for j in 0..N_JOINTS {
            g = g.max(d1[j].abs() / robot.max_velocity[j]);
        }
        rate.push(g);
        x_max.push((CAMERA_SPEED_SHARE / camera).powi(2));
        joints.push((d1, d2));
        let px = checker.view.predict(&robot.fk(&q)).px;
        image.push(px.iter().flat_map(|p| [p.x, p.y]).collect());
    }
    let n_img = image[0].len();
    let m = N_JOINTS + 1 + n_img;
    // the ramp holds over the first and last min_ramp_s of cruise time
    let mut lambda = vec![0.0; grid.len()];
    for i in 1..grid.len() {
        lambda[i] = lambda[i - 1] + 0.5 * (rate[i] + rate[i - 1]) * (grid[i] - grid[i - 1]);
    }
    let l_end = *lambda.last().expect("non-empty");
    let ramp_on: Vec<bool> = lambda
        .iter()
        .map(|l| *l <= opts.min_ramp_s || *l >= l_end - opts.min_ramp_s)
        .collect();
    let (rate_d1, _) = grid_derivatives(&grid, &rate);
    let mut dq = Vec::with_capacity(grid.len() * m);
    let mut ddq = Vec::with_capacity(grid.len() * m);
    for (i, (d1, d2)) in joints.iter().enumerate() {
        dq.extend(d1.iter().copied());
        let on = if ramp_on[i] { 1.0 } else { 0.0 };
        dq.push(on * rate[i]);
        ddq.extend(d2.iter().copied());
        ddq.push(on * rate_d1[i]);
        dq.extend(std::iter::repeat_n(0.0, n_img));
        ddq.extend(std::iter::repeat_n(0.0, n_img));
    }
    for k in 0..n_img {
        let y: Vec<f64> = image.iter().map(|v| v[k]).collect();
        let (d1, d2) = grid_derivatives(&grid, &y);
        for i in 0..grid.len() {
            dq[i * m + N_JOINTS + 1 + k] = d1[i];
            ddq[i * m + N_JOINTS + 1 + k] = d2[i];
        }
    }
    let mut velocity = robot.max_velocity.iter().copied().collect::<Vec<f64>>();
    velocity.extend(std::iter::repeat_n(f64::INFINITY, 1 + n_img));
    let mut acceleration: Vec<f64> = robot
        .max_acceleration
        .iter()
        .map(|a| a * opts.accel_share)
        .collect();
    acceleration.push(1.0 / opts.min_ramp_s);
    acceleration.extend(std::iter::repeat_n(opts.max_image_accel_px_s2, n_img));
    let x_max: Vec<f64> = x_max
        .into_iter()
        .map(|x| if x.is_nan() { f64::INFINITY } else { x })
        .collect();
    let profile = topp::parameterize(
        &topp::Path {
            s: &grid,
            dq: &dq,
            ddq: &ddq,
        },
        &topp::Limits {
            velocity: &velocity,
            acceleration: &acceleration,
            x_max: Some(&x_max),
        },
    )
    .map_err(SmoothingRejected::Timing)?;

    // the samples: the grid, split until every piece meets the sampling rules
    let at = |s: f64| {
        let mut p = pt(checker, q_of(s));
        p.sigma = s;
        p
    };
    let mut prev = at(grid[0]);
    let mut pts = vec![prev.clone()];
    let split = |a: &Pt, b: &Pt, f: f64| at(a.sigma + (b.sigma - a.sigma) * f);
    let dt = |a: &Pt, b: &Pt| profile.time_at(b.sigma) - profile.time_at(a.sigma);
    for &s in grid.iter().skip(1) {
        let next = at(s);
        refine(config, opts, &prev, &next, &mut pts, 0, &split, &dt);
        prev = next;
    }
    let (q0, q1) = ends;
    let last = pts.len() - 1;
    pts[0] = Pt {
        sigma: pts[0].sigma,
        ..pt(checker, q0)
    };
    pts[last] = Pt {
        sigma: pts[last].sigma,
        ..pt(checker, q1)
    };
    let t: Vec<f64> = pts.iter().map(|p| profile.time_at(p.sigma)).collect();
    if let Some(i) = (1..t.len()).find(|&i| !(t[i] > t[i - 1])) {
        return Err(SmoothingRejected::Timing(ToppError::NotIncreasing {
            index: i,
            value: t[i],
            prev: t[i - 1],
        }));
    }
    // the sampled, piecewise linear q(t) within the joints' speed and acceleration limits
    let dt: Vec<f64> = t.windows(2).map(|w| w[1] - w[0]).collect();
    let (vel, acc) = sampled_rates(&pts, &dt);
    for j in 0..N_JOINTS {
        let v = vel.iter().map(|v| v[j].abs()).fold(0.0, f64::max) / robot.max_velocity[j];
        let a = acc.iter().map(|a| a[j].abs()).fold(0.0, f64::max) / robot.max_acceleration[j];
        for (what, ratio) in [("speed", v), ("acceleration", a)] {
            if !(ratio <= 1.0) {
                return Err(SmoothingRejected::Limit {
                    joint: j + 1,
                    what,
                    ratio,
                });
            }
        }
    }
    let waypoint_times_s = corner_sigma.iter().map(|s| profile.time_at(*s)).collect();
    Ok(Timed {
        pts,
        t,
        waypoint_times_s,
        waypoints: 0,
    })
}

/// A point at fraction `f` of the way from `a` to `b`.
type Split<'s> = dyn Fn(&Pt, &Pt, f64) -> Pt + 's;

/// Splits `a..b` until every piece meets the sampling rules (module docs); `split` makes the
/// points between, `dt` is the time of a piece (0 when not yet timed).
#[allow(clippy::too_many_arguments)]
fn refine(
    cfg: &PlannerConfig,
    opts: &TimingOptions,
    a: &Pt,
    b: &Pt,
    out: &mut Vec<Pt>,
    depth: u32,
    split: &Split,
    dt: &dyn Fn(&Pt, &Pt) -> f64,
) {
    let dw = se3::workspace_distance(&a.pose, &b.pose, cfg.w_t, cfg.w_r);
    let need = (dw / cfg.zeta)
        .max((b.q - a.q).amax() / opts.max_joint_step_rad)
        .max(motion(a, b) / opts.max_feature_step_px)
        .max(dt(a, b) / opts.max_sample_dt_s);
    if need <= 1.0 || depth > 24 {
        out.push(b.clone());
        return;
    }
    let n = if depth == 0 { need.ceil() as usize } else { 2 };
    let mut prev = a.clone();
    for i in 1..=n {
        let next = if i == n {
            b.clone()
        } else {
            split(a, b, i as f64 / n as f64)
        };
        refine(cfg, opts, &prev, &next, out, depth + 1, split, dt);
        prev = next;
    }
}

/// The polyline timing law (module docs, the fall-back): sample times for `pts`, splitting
/// pieces longer than `max_sample_dt_s` (which inserts points).
fn timing(
    checker: &Checker,
    config: &PlannerConfig,
    opts: &TimingOptions,
    pts: &mut Vec<Pt>,
) -> Vec<f64> {
    let robot = checker.lp.robot;
    let a_max = robot.max_acceleration;
    for _outer in 0..200 {
        let k = pts.len();
        if k < 2 {
            return vec![0.0; k];
        }
        // cruise time and joint rate of each piece
        let mut tau = vec![0.0; k - 1];
        let mut u = vec![Vec5::zeros(); k - 1];
        for i in 0..k - 1 {
            tau[i] = cruise_time(robot, config, &pts[i], &pts[i + 1]);
            u[i] = (pts[i + 1].q - pts[i].q) / tau[i];
        }
        // speed caps (f^2) at the vertices
        let mut cap2 = vec![1.0f64; k];
        cap2[0] = 0.0;
        cap2[k - 1] = 0.0;
        for i in 1..k - 1 {
            let du = u[i] - u[i - 1];
            let mut c: f64 = 1.0;
            for j in 0..N_JOINTS {
                if du[j].abs() > 1e-12 {
                    c = c.min(
                        (1.0 - opts.accel_share) * a_max[j] * 0.5 * (tau[i - 1] + tau[i])
                            / du[j].abs(),
                    );
                }
            }
            cap2[i] = c * pts[i].cap;
        }
        // tangential limit per piece: d^2 lambda / dt^2
        let acc: Vec<f64> = (0..k - 1)
            .map(|i| {
                let mut a = 1.0 / opts.min_ramp_s;
                for j in 0..N_JOINTS {
                    if u[i][j].abs() > 1e-12 {
                        a = a.min(opts.accel_share * a_max[j] / u[i][j].abs());
                    }
                }
                a
            })
            .collect();
        let mut f2 = cap2.clone();
        for i in 0..k - 1 {
            f2[i + 1] = f2[i + 1].min(f2[i] + 2.0 * acc[i] * tau[i]);
        }
        for i in (0..k - 1).rev() {
            f2[i] = f2[i].min(f2[i + 1] + 2.0 * acc[i] * tau[i]);
        }
        let f: Vec<f64> = f2.iter().map(|v| v.max(0.0).sqrt()).collect();
        let dt: Vec<f64> = (0..k - 1)
            .map(|i| {
                let s = f[i] + f[i + 1];
                if s > 1e-12 {
                    2.0 * tau[i] / s
                } else {
                    (2.0 * tau[i] / acc[i]).sqrt()
                }
            })
            .collect();
        // split long pieces
        if dt.iter().any(|d| *d > opts.max_sample_dt_s) {
            let mut out = Vec::with_capacity(pts.len() * 2);
            for i in 0..k - 1 {
                out.push(pts[i].clone());
                let n = (dt[i] / opts.max_sample_dt_s).ceil() as usize;
                for s in 1..n {
                    let q = pts[i].q + (pts[i + 1].q - pts[i].q) * (s as f64 / n as f64);
                    out.push(pt(checker, q));
                }
            }
            out.push(pts[k - 1].clone());
            *pts = out;
            continue;
        }
        // finite-difference joint accelerations of the sampled q(t)
        let (_, acc) = sampled_rates(pts, &dt);
        let mut worst: f64 = 1.0;
        let mut lowered = false;
        for (i, acc) in acc.iter().enumerate() {
            let ratio = (0..N_JOINTS)
                .map(|j| acc[j].abs() / a_max[j])
                .fold(0.0, f64::max);
            worst = worst.max(ratio);
            if ratio > 1.0 + 1e-9 && i > 0 && i < k - 1 {
                pts[i].cap *= 0.9 / ratio;
                lowered = true;
            }
        }
        if lowered {
            continue;
        }
        let mut t = vec![0.0; k];
        for i in 0..k - 1 {
            t[i + 1] = t[i] + dt[i];
        }
        return t;
    }
    // did not settle (should not happen): uniform slow timing as a fallback
    (0..pts.len())
        .map(|i| i as f64 * opts.max_sample_dt_s)
        .collect()
}

/// The finite-difference joint speeds of the sampled, piecewise linear `q(t)` through `pts`, one
/// per piece of duration `dt[i]`, and its accelerations, one per vertex, at rest before the first
/// and after the last.
fn sampled_rates(pts: &[Pt], dt: &[f64]) -> (Vec<Vec5>, Vec<Vec5>) {
    let k = pts.len();
    let vel: Vec<Vec5> = (0..k.saturating_sub(1))
        .map(|i| (pts[i + 1].q - pts[i].q) / dt[i])
        .collect();
    let acc = (0..k)
        .map(|i| {
            let (v0, d0) = if i == 0 {
                (Vec5::zeros(), 0.0)
            } else {
                (vel[i - 1], dt[i - 1])
            };
            let (v1, d1) = if i == k - 1 {
                (Vec5::zeros(), 0.0)
            } else {
                (vel[i], dt[i])
            };
            (v1 - v0) / (0.5 * (d0 + d1))
        })
        .collect();
    (vel, acc)
}

fn smootherstep(x: f64) -> f64 {
    let x = x.clamp(0.0, 1.0);
    x * x * x * (10.0 + x * (-15.0 + 6.0 * x))
}

impl PostProcessor<'_, '_> {
    /// The smoothed, sampled and timed path (module docs): the smooth curve timed by TOPP-RA at
    /// the first blend that passes every check, else the polyline timing. Returns it and the
    /// smoothing applied.
    fn sample(&self, polys: Vec<Vec<Vec5>>) -> (Timed, String) {
        let (checker, config, opts) = (self.checker, self.config, self.timing);
        let label = match config.smoothing {
            Smoothing::None => "none",
            Smoothing::Shortcut => "shortcut",
            Smoothing::Spline => "spline",
        };
        let (dense, corners) = concat(&polys);
        let blends: &[f64] = match config.smoothing {
            Smoothing::Spline => &[0.4, 0.2, 0.1, 0.05, 0.0],
            _ => &[0.0],
        };
        let w: Vec5 = config.joint_weights.into();
        let ends = (dense[0], *dense.last().expect("non-empty"));
        let mut spline_err = None;
        for &frac in blends {
            let timed = arc_spline(&dense, &corners, &w, frac)
                .map_err(SmoothingRejected::Spline)
                .and_then(|(spline, corner_sigma)| {
                    time_curve(checker, config, opts, &spline, &corner_sigma, ends)
                })
                .and_then(|timed| {
                    let q: Vec<Vec5> = timed.pts.iter().map(|p| p.q).collect();
                    let mut st = LocalStats::default();
                    checker
                        .check_polyline(&q, &mut st)
                        .map_err(SmoothingRejected::Check)?;
                    Ok(timed)
                });
            match timed {
                // a blended curve has no waypoint left between its ends
                Ok(timed) if frac > 0.0 => {
                    return (
                        Timed {
                            waypoints: 2,
                            ..timed
                        },
                        label.into(),
                    )
                }
                Ok(timed) => {
                    let timed = Timed {
                        waypoints: polys.len() + 1,
                        ..timed
                    };
                    return match spline_err {
                        None => (timed, label.into()),
                        Some(e) => (timed, format!("shortcut (spline rejected: {e})")),
                    };
                }
                Err(e) => spline_err = Some(e),
            }
        }
        // the fall-back: the checked polyline itself, re-discretised and timed vertex by vertex
        let e = spline_err.expect("a curve failed");
        let label = match config.smoothing {
            Smoothing::Spline => "shortcut".to_string(),
            _ => label.to_string(),
        };
        let mut pts = vec![pt(checker, dense[0])];
        let linear = |a: &Pt, b: &Pt, f: f64| pt(checker, a.q + (b.q - a.q) * f);
        for q in dense.iter().skip(1) {
            let a = pts.last().expect("non-empty").clone();
            let b = pt(checker, *q);
            refine(config, opts, &a, &b, &mut pts, 0, &linear, &|_, _| 0.0);
        }
        let t = timing(checker, config, opts, &mut pts);
        let waypoint_times_s = corners
            .iter()
            .filter_map(|&c| pts.iter().position(|p| p.q == dense[c]).map(|i| t[i]))
            .collect();
        let timed = Timed {
            pts,
            t,
            waypoint_times_s,
            waypoints: polys.len() + 1,
        };
        (
            timed,
            format!("{label} (polyline timing: smooth curve rejected: {e})"),
        )
    }

    /// From the checked path (local polylines in travel order, joined end to start) to the
    /// reference (module docs). The shortcut smoothing ([`Smoothing::Shortcut`], `Spline`) makes
    /// two candidates, the waypoint shortcut and that path with partial shortcuts; the partial
    /// one is kept when its reference is shorter in time and no less smooth by the measure of
    /// [`crate::smoothness`] (its local extrema within `3 + 2 x` its interior waypoints and its
    /// window ratio within 1.5, or no more of either than the other's). On thesis-occlusion (3000
    /// nodes) a partial shortcut cut 7.23 s to 6.57 s but turned a corner near the target where
    /// the image speed recovered 2.5x within a quarter second.
    pub fn process(
        &self,
        polys: Vec<Vec<Vec5>>,
        scenario: &str,
        input: &QueryInput,
        rho_desired: Vec<f64>,
    ) -> Result<Processed, PostError> {
        let (checker, config) = (self.checker, self.config);
        if config.smoothing == Smoothing::None {
            return self.reference_of(polys, scenario, input, rho_desired);
        }
        let base = waypoint_shortcut(checker, config, polys);
        let cut = partial_shortcut(checker, config, base.clone());
        let first = self.reference_of(base.clone(), scenario, input, rho_desired.clone())?;
        if cut == base {
            return Ok(first);
        }
        let Ok(second) = self.reference_of(cut, scenario, input, rho_desired) else {
            return Ok(first);
        };
        let smooth = |p: &Processed| {
            crate::smoothness::image_speed_extrema(&p.reference, &p.waypoint_times_s).ok()
        };
        let keep_second = match (smooth(&first), smooth(&second)) {
            (Some(a), Some(b)) => {
                b.meets_goal(second.waypoint_times_s.len())
                    || (b.extrema <= a.extrema && b.window_ratio <= a.window_ratio)
            }
            _ => false,
        };
        Ok(
            if keep_second && second.reference.duration_s < first.reference.duration_s {
                second
            } else {
                first
            },
        )
    }

    /// [`Self::process`] of one smoothed path.
    fn reference_of(
        &self,
        polys: Vec<Vec<Vec5>>,
        scenario: &str,
        input: &QueryInput,
        rho_desired: Vec<f64>,
    ) -> Result<Processed, PostError> {
        let (checker, opts) = (self.checker, self.timing);
        let (
            Timed {
                pts,
                t,
                waypoint_times_s,
                waypoints,
            },
            smoothing,
        ) = self.sample(polys);
        let robot = checker.lp.robot;
        let mut lambda = vec![0.0; pts.len()];
        for i in 1..pts.len() {
            lambda[i] = lambda[i - 1] + cruise_time(robot, self.config, &pts[i - 1], &pts[i]);
        }

        // the goal blend
        let n = input.s_desired.len();
        let end = pts.last().expect("non-empty");
        let dpx: Vec<nalgebra::Vector2<f64>> = input
            .s_desired
            .iter()
            .zip(&end.px)
            .map(|(d, p)| d - p)
            .collect();
        let drho: Vec<f64> = rho_desired
            .iter()
            .zip(&end.rho)
            .map(|(d, r)| d - r)
            .collect();
        let goal_blend_px = dpx.iter().map(|d| d.norm()).fold(0.0, f64::max);
        let l_end = *lambda.last().expect("non-empty");
        let l_start = l_end * (1.0 - opts.blend_fraction);
        let mut values: Vec<Vec<f64>> = Vec::with_capacity(pts.len());
        for (p, l) in pts.iter().zip(&lambda) {
            let w = if l_end > l_start {
                smootherstep((l - l_start) / (l_end - l_start))
            } else {
                1.0
            };
            let mut v = Vec::with_capacity(3 * n);
            for (px, d) in p.px.iter().zip(&dpx) {
                v.push(px.x + w * d.x);
                v.push(px.y + w * d.y);
            }
            for (r, d) in p.rho.iter().zip(&drho) {
                v.push(r + w * d);
            }
            values.push(v);
        }
        // exactly the measured images at both ends (the prediction at q_init is the initial image
        // up to rounding: the reconstruction was made from it)
        for (j, p) in input.s_init.iter().enumerate() {
            values[0][2 * j] = p.x;
            values[0][2 * j + 1] = p.y;
        }
        let last = values.last_mut().expect("non-empty");
        for (j, d) in input.s_desired.iter().enumerate() {
            last[2 * j] = d.x;
            last[2 * j + 1] = d.y;
        }
        last[2 * n..].copy_from_slice(&rho_desired);

        let (spline, duration) = if pts.len() >= 2 {
            let s = CubicSpline::interpolate(&t, &values, EndCondition::Clamped)
                .map_err(PostError::Spline)?;
            let d = s.t_end();
            (Some(s), d)
        } else {
            (None, 0.0)
        };

        // margin of s*(t) every millisecond
        let (w_img, h_img) = checker.view.image_size();
        let margin = |v: &[f64]| {
            (0..n)
                .map(|j| border_margin(&Point2::new(v[2 * j], v[2 * j + 1]), w_img, h_img))
                .fold(f64::INFINITY, f64::min)
        };
        let mut min_margin = values
            .iter()
            .map(|v| margin(v))
            .fold(f64::INFINITY, f64::min);
        if let Some(s) = &spline {
            let steps = (duration / 1e-3).ceil() as usize;
            let mut v = vec![0.0; 3 * n];
            for i in 0..=steps {
                s.eval_into((i as f64 * 1e-3).min(duration), &mut v, &mut []);
                min_margin = min_margin.min(margin(&v));
            }
        }

        let k = &input.intrinsics;
        let mut reference = Reference {
            version: REFERENCE_VERSION,
            scenario: scenario.to_string(),
            estimated_intrinsics: [k.fx, k.fy, k.cx, k.cy],
            d_star_m: input.d_star,
            s_init_px: input.s_init.iter().map(|p| [p.x, p.y]).collect(),
            s_desired_px: input.s_desired.iter().map(|p| [p.x, p.y]).collect(),
            rho_desired,
            regulation_only: false,
            duration_s: duration,
            segments: Vec::new(),
            samples: pts
                .iter()
                .zip(&t)
                .zip(&values)
                .map(|((p, t), v)| Sample {
                    t_s: *t,
                    q_rad: std::array::from_fn(|i| p.q[i]),
                    s_px: (0..n).map(|j| [v[2 * j], v[2 * j + 1]]).collect(),
                    rho: v[2 * n..].to_vec(),
                })
                .collect(),
            goal_blend_px,
        };
        match &spline {
            Some(s) => reference.set_spline(s),
            None => reference.regulation_only = true,
        }
        reference.validate().map_err(PostError::Reference)?;
        Ok(Processed {
            reference,
            path: pts.iter().map(|p| p.q).collect(),
            waypoints,
            smoothing,
            min_fov_margin_px: min_margin,
            goal_blend_px,
            waypoint_times_s,
            camera_path: CameraPath::of(&pts.iter().map(|p| p.pose).collect::<Vec<_>>()),
        })
    }
}
