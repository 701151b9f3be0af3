//! Post-processing (Sec. 3.6-3.7 and Fig. 4.13-4.16): smoothing, re-discretisation, timing, the
//! C2 splines s*(t) and Psi(t), and the reference file.
//!
//! ## Smoothing (`[planner] smoothing`)
//! - `none`: the A* path as it is.
//! - `shortcut`: every pair of waypoints `(i, j)`, `j > i + 1`, is tried as a direct local path
//!   under **every** constraint (IK polyline, exact collision check, view check), and the
//!   cheapest chain of waypoints is taken by a shortest-path pass over those links (the thesis
//!   reruns A* on the returned path; this is that search on the path's waypoints).
//! - `spline`: `shortcut`, then the break points are removed (Fig. 4.16): the joint path is
//!   re-interpolated by a not-a-knot cubic spline in arc length through its vertices, leaving out
//!   those within a blend distance of each interior waypoint (40 % of the shorter neighbouring
//!   leg), and sampled densely (steps of at most 0.02 rad). The smoothed path is re-checked
//!   against every constraint; if it fails the blend distances are halved (4 tries) and then the
//!   smoothing is rejected: the shortcut path is kept and the report says so.
//!
//! ## Re-discretisation (Eq. 3.21-3.22)
//! Each segment of the path is cut into `max(D_W / zeta, |dq|_inf / 1 deg, motion / 2 px)`
//! equal pieces (linear in joint space, so the samples stay on the checked polyline), and any
//! piece still over 2 px of feature motion, 1 deg of joint motion or `zeta` of workspace distance
//! is halved. `zeta` is a distance in the metric of Eq. 3.17 with `w_t` per metre and `w_r` per
//! radian (the thesis never states a unit).
//!
//! ## Timing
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
    /// Shortest time to reach the cruise rate from rest (s).
    pub min_ramp_s: f64,
    /// Share of each joint's acceleration limit given to speeding up and slowing down.
    pub accel_share: f64,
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
            max_sample_dt_s: 0.009,
            max_feature_step_px: 2.0,
            max_joint_step_rad: 1f64.to_radians(),
            blend_fraction: 0.3,
        }
    }
}

/// Why spline smoothing was rejected (the shortcut path is kept; the report names the reason).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SmoothingRejected {
    /// The joint spline through the kept vertices could not be made.
    #[error("{0}")]
    Spline(ModelError),
    /// The smoothed path fails a constraint at every blend distance tried.
    #[error("{0}")]
    Check(PathFailure),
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
    /// Extra factor on the speed cap at this vertex (timing).
    cap: f64,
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

/// Shortcut smoothing over the waypoints of `polys` (module docs).
fn shortcut(checker: &Checker, config: &PlannerConfig, polys: Vec<Vec<Vec5>>) -> Vec<Vec<Vec5>> {
    let l = polys.len() + 1;
    if l <= 2 {
        return polys;
    }
    let mut w: Vec<Vec5> = vec![polys[0][0]];
    w.extend(polys.iter().map(|p| *p.last().expect("non-empty")));
    let poses: Vec<Isometry3<f64>> = w.iter().map(|q| checker.lp.robot.fk(q)).collect();
    let cost =
        |i: usize, j: usize| se3::workspace_distance(&poses[i], &poses[j], config.w_t, config.w_r);
    let pairs: Vec<(usize, usize)> = (0..l)
        .flat_map(|i| (i + 2..l).map(move |j| (i, j)))
        .filter(|(i, j)| l <= 40 || j - i <= 12)
        .collect();
    let links: Vec<Option<Vec<Vec5>>> = pairs
        .par_iter()
        .map(|&(i, j)| {
            let mut st = LocalStats::default();
            checker.connect(&w[i], &w[j], &mut st).ok()
        })
        .collect();
    // shortest chain over the DAG i < j
    let mut best = vec![f64::INFINITY; l];
    let mut from: Vec<Option<(usize, Option<usize>)>> = vec![None; l];
    best[0] = 0.0;
    for j in 1..l {
        // the path's own edge
        let c = best[j - 1] + cost(j - 1, j);
        if c < best[j] {
            best[j] = c;
            from[j] = Some((j - 1, None));
        }
        for (k, &(a, b)) in pairs.iter().enumerate() {
            if b == j && links[k].is_some() {
                let c = best[a] + cost(a, j);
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
            Some(k) => links[k].take().expect("each link once"),
        });
        j = i;
    }
    out.reverse();
    out
}

/// Spline smoothing of the break points (module docs).
fn spline_smooth(
    checker: &Checker,
    config: &PlannerConfig,
    polys: &[Vec<Vec5>],
) -> Result<Vec<Vec5>, SmoothingRejected> {
    let (dense, corners) = concat(polys);
    if corners.is_empty() {
        return Ok(dense);
    }
    let w: Vec5 = config.joint_weights.into();
    // strictly increasing arc length
    let mut sigma = vec![0.0];
    let mut pts = vec![dense[0]];
    let mut corner_sigma = Vec::new();
    for (k, q) in dense.iter().enumerate().skip(1) {
        let d = se3::cspace_distance(q, pts.last().expect("non-empty"), &w);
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
    let mut last_err = None;
    for attempt in 0..4 {
        let frac = 0.4 / f64::from(1 << attempt);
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
                        .all(|(c, b)| (sigma[k] - c).abs() > *b)
            })
            .collect();
        let t: Vec<f64> = keep.iter().map(|&k| sigma[k]).collect();
        let y: Vec<Vec<f64>> = keep
            .iter()
            .map(|&k| pts[k].iter().copied().collect())
            .collect();
        let spline = CubicSpline::interpolate(&t, &y, EndCondition::NotAKnot)
            .map_err(SmoothingRejected::Spline)?;
        let at = |s: f64| -> Vec5 {
            let v = spline.value(s);
            Vec5::from_fn(|i, _| v[i])
        };
        let mut out = vec![at(t[0])];
        for win in t.windows(2) {
            let (a, b) = (win[0], win[1]);
            let qa = at(a);
            let qb = at(b);
            // dense enough in the gaps, where the spline bends
            let n =
                (((qb - qa).amax() / 0.02).ceil() as usize).max(if b - a > 1e-6 { 4 } else { 1 });
            for i in 1..=n {
                out.push(at(a + (b - a) * i as f64 / n as f64));
            }
        }
        *out.first_mut().expect("non-empty") = dense[0];
        *out.last_mut().expect("non-empty") = *dense.last().expect("non-empty");
        let mut st = LocalStats::default();
        match checker.check_polyline(&out, &mut st) {
            Ok(_) => return Ok(out),
            Err(e) => last_err = Some(e),
        }
    }
    Err(SmoothingRejected::Check(
        last_err.expect("four attempts were checked"),
    ))
}

/// Splits `a..b` until every piece meets the sampling rules (module docs).
fn refine(
    checker: &Checker,
    cfg: &PlannerConfig,
    opts: &TimingOptions,
    a: &Pt,
    b: &Pt,
    out: &mut Vec<Pt>,
    depth: u32,
) {
    let dw = se3::workspace_distance(&a.pose, &b.pose, cfg.w_t, cfg.w_r);
    let need = (dw / cfg.zeta)
        .max((b.q - a.q).amax() / opts.max_joint_step_rad)
        .max(motion(a, b) / opts.max_feature_step_px);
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
            pt(checker, a.q + (b.q - a.q) * (i as f64 / n as f64))
        };
        refine(checker, cfg, opts, &prev, &next, out, depth + 1);
        prev = next;
    }
}

/// The timing law (module docs): sample times for `pts`, splitting pieces longer than
/// `max_sample_dt_s` (which inserts points).
fn timing(
    checker: &Checker,
    config: &PlannerConfig,
    opts: &TimingOptions,
    pts: &mut Vec<Pt>,
) -> (Vec<f64>, Vec<f64>) {
    let robot = checker.lp.robot;
    let v_max = config.max_speed_m_s;
    let w_max = config.max_rot_speed_deg_s.to_radians();
    let a_max = robot.max_acceleration;
    for _outer in 0..200 {
        let k = pts.len();
        if k < 2 {
            return (vec![0.0; k], vec![0.0; k]);
        }
        // cruise time and joint rate of each piece
        let mut tau = vec![0.0; k - 1];
        let mut u = vec![Vec5::zeros(); k - 1];
        for i in 0..k - 1 {
            let (p, a) = se3::pose_residual(&pts[i].pose, &pts[i + 1].pose);
            let dq = pts[i + 1].q - pts[i].q;
            let mut t = (p / v_max).max(a / w_max).max(1e-9);
            for j in 0..N_JOINTS {
                t = t.max(dq[j].abs() / robot.max_velocity[j]);
            }
            tau[i] = t;
            u[i] = dq / t;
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
        let vel: Vec<Vec5> = (0..k - 1)
            .map(|i| (pts[i + 1].q - pts[i].q) / dt[i])
            .collect();
        let mut worst: f64 = 1.0;
        let mut lowered = false;
        for i in 0..k {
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
            let acc = (v1 - v0) / (0.5 * (d0 + d1));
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
        let mut lambda = vec![0.0; k];
        for i in 0..k - 1 {
            lambda[i + 1] = lambda[i] + tau[i];
        }
        return (t, lambda);
    }
    // did not settle (should not happen): uniform slow timing as a fallback
    let k = pts.len();
    let t: Vec<f64> = (0..k).map(|i| i as f64 * opts.max_sample_dt_s).collect();
    (t.clone(), t)
}

fn smootherstep(x: f64) -> f64 {
    let x = x.clamp(0.0, 1.0);
    x * x * x * (10.0 + x * (-15.0 + 6.0 * x))
}

impl PostProcessor<'_, '_> {
    /// The smoothing of the scenario (module docs) over the path's local polylines; returns the
    /// smoothed polylines and what was applied.
    pub fn smooth(&self, polys: Vec<Vec<Vec5>>) -> (Vec<Vec<Vec5>>, String) {
        let (checker, config) = (self.checker, self.config);
        match config.smoothing {
            Smoothing::None => (polys, "none".to_string()),
            Smoothing::Shortcut => (shortcut(checker, config, polys), "shortcut".to_string()),
            Smoothing::Spline => {
                let short = shortcut(checker, config, polys);
                match spline_smooth(checker, config, &short) {
                    Ok(p) => (vec![p], "spline".to_string()),
                    Err(e) => (short, format!("shortcut (spline rejected: {e})")),
                }
            }
        }
    }

    /// From the checked path (local polylines in travel order, joined end to start) to the
    /// reference: smoothing, re-discretisation, timing, the goal blend towards the measured
    /// desired image and `rho_desired` (`Z*/d*` of the goal's reconstruction), the spline.
    /// `scenario` names the reference.
    pub fn process(
        &self,
        polys: Vec<Vec<Vec5>>,
        scenario: &str,
        input: &QueryInput,
        rho_desired: Vec<f64>,
    ) -> Result<Processed, PostError> {
        let (checker, opts) = (self.checker, self.timing);
        let (polys, smoothing) = self.smooth(polys);
        let waypoints = polys.len() + 1;
        let (dense, _) = concat(&polys);

        // re-discretisation
        let mut pts = vec![pt(checker, dense[0])];
        for q in dense.iter().skip(1) {
            let a = pts.last().expect("non-empty").clone();
            let b = pt(checker, *q);
            refine(checker, self.config, opts, &a, &b, &mut pts, 0);
        }
        let (t, lambda) = timing(checker, self.config, opts, &mut pts);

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
        })
    }
}
