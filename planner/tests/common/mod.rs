//! Shared by the planner's tests: a scenario of `tests/data`, a plan on a roadmap built for it,
//! and the ground-truth checks of a planned reference (the true camera and the true scene).
#![allow(dead_code)]

use model::{Reference, Scenario, Vec5};
use planner::{inputs, Plan, PlanError, Roadmap, RoadmapParams};

/// `tests/data/<name>`, loaded.
pub fn case(name: &str) -> Scenario {
    let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(name);
    Scenario::load(&p).expect("scenario")
}

/// The scenario's roadmap, built.
pub fn roadmap(sc: &Scenario) -> Roadmap {
    planner::build(
        &sc.robot,
        &sc.scene,
        &RoadmapParams::from_config(&sc.planner),
        None,
    )
    .expect("roadmap")
}

/// Builds the scenario's roadmap and plans its query.
/// The scenario's goal candidates, scored (`planner::query::goal_candidates`).
pub fn candidates(sc: &Scenario) -> Vec<planner::query::GoalCandidate> {
    let input = inputs::scenario_query(sc).expect("images");
    let size = (sc.camera.width_px, sc.camera.height_px);
    planner::query::goal_candidates(&sc.robot, &sc.scene, size, &sc.planner, &input).expect("goals")
}

/// The scenario's goal candidates and, of them, the one whose predicted image is the desired
/// image (within 0.1 px).
pub fn goals(sc: &Scenario) -> (Vec<planner::query::GoalCandidate>, usize) {
    let goals = candidates(sc);
    let i = goals
        .iter()
        .position(|g| g.image_error_px < 0.1)
        .expect("the candidate that shows the desired image");
    (goals, i)
}

pub fn plan(sc: &Scenario) -> Result<Plan, PlanError> {
    let map = roadmap(sc);
    let input = inputs::scenario_query(sc).expect("images");
    inputs::scenario_planner(sc, &map).plan(&sc.name, &input)
}
use nalgebra::Point3;

/// What the 1 kHz ground-truth check measured.
#[derive(Debug, Clone, Copy, Default)]
pub struct Truth {
    /// Smallest margin of the spline s*(t) inside the image (px).
    pub spline_margin_px: f64,
    /// Smallest margin of the true features at q(t) (px).
    pub true_margin_px: f64,
    /// Largest |s*(t) - true projection at q(t)| (px).
    pub max_gap_px: f64,
    /// Smallest clearance of the arm at q(t) (m).
    pub min_clearance_m: f64,
    /// Ticks with a feature occluded (ray cast to the corner).
    pub occluded_ticks: usize,
    /// Ticks outside the joint limits.
    pub limit_ticks: usize,
    pub ticks: usize,
}

/// Checks `r` against the scenario's ground truth every millisecond.
pub fn check_truth(sc: &Scenario, r: &Reference) -> Truth {
    let spline = r.spline().expect("spline");
    let n = r.n_features();
    let mut out = Truth {
        spline_margin_px: f64::INFINITY,
        true_margin_px: f64::INFINITY,
        min_clearance_m: f64::INFINITY,
        ..Truth::default()
    };
    let steps = (r.duration_s / 1e-3).ceil() as usize;
    let mut v = vec![0.0; 3 * n];
    for i in 0..=steps {
        let t = (i as f64 * 1e-3).min(r.duration_s);
        spline.eval_into(t, &mut v, &mut []);
        let qa = r.q_at(t).expect("samples");
        let q = Vec5::from_fn(|j, _| qa[j]);
        if !sc.robot.within_limits(&q) {
            out.limit_ticks += 1;
        }
        out.min_clearance_m = out.min_clearance_m.min(sc.scene.clearance(&sc.robot, &q));
        let eye = Point3::from(sc.robot.fk(&q).translation.vector);
        for (j, (p, _)) in sc.true_image(&q).iter().enumerate() {
            let s = nalgebra::Point2::new(v[2 * j], v[2 * j + 1]);
            out.spline_margin_px = out.spline_margin_px.min(sc.camera.border_margin(&s));
            match p {
                Some(p) => {
                    out.true_margin_px = out.true_margin_px.min(sc.camera.border_margin(p));
                    out.max_gap_px = out.max_gap_px.max((p - s).norm());
                }
                None => out.true_margin_px = f64::NEG_INFINITY,
            }
            if sc.scene.occluder(&eye, &sc.target_corners_m[j]).is_some() {
                out.occluded_ticks += 1;
            }
        }
        out.ticks += 1;
    }
    out
}
