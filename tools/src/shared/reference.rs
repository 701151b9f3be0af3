//! The reference of a scenario for the subcommands: planned on the cached roadmap, or
//! regulation-only (classical IBVS), made the controller's (`inputs::controller_reference`).

use super::roadmap::cached_roadmap;
use model::scenario::Law;
use model::{Reference, Scenario};
use planner::inputs::{self, Estimate};
use planner::{PlanError, QueryInput};
use serde::Serialize;
use std::path::Path;
use std::time::Instant;

/// The regulation-only reference of `sc` for the query `input` (the desired image and its depth
/// ratios), made the controller's with `estimate`.
pub fn regulation_only(
    sc: &Scenario,
    input: &QueryInput,
    estimate: &Estimate,
) -> Result<Reference, PlanError> {
    let r = planner::query::regulation_only_reference(
        &sc.robot,
        &sc.scene,
        (sc.camera.width_px, sc.camera.height_px),
        &sc.planner,
        &sc.name,
        input,
    )?;
    Ok(inputs::controller_reference(estimate, r))
}

/// How the reference of a run was made.
#[derive(Debug, Clone, Serialize)]
pub struct PlanInfo {
    /// `planned` or `regulation_only`.
    pub kind: String,
    pub roadmap_reused: Option<bool>,
    pub roadmap_file: Option<String>,
    pub plan_s: f64,
    /// The planner's reason when it found no path.
    pub failure: Option<String>,
    /// The plan's figures, when it found one.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub figures: Option<PlanFigures>,
    /// Configurations the query checked, every pass, found or not (`[planner]
    /// max_query_states`); absent without a query.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub checked_states: Option<u64>,
    /// The intrinsics calibration (`[estimate] calibration_probe_deg`); absent without one.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub calibration: Option<CalibrationSummary>,
}

/// What the probes' calibration gave ([`planner::inputs::Estimate`]).
#[derive(Debug, Clone, Serialize, serde::Deserialize, PartialEq)]
pub struct CalibrationSummary {
    /// Probes used (those the arm could reach and that saw every corner).
    pub probes: usize,
    /// fx, fy, cx, cy (px) the controller and planner use: the calibration's, or the prior's when
    /// it failed.
    pub intrinsics_px: [f64; 4],
    /// Largest relative difference of those from the scenario's true camera.
    pub error_vs_true: f64,
    /// RMS reprojection error of the fit (px); absent when it failed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rms_px: Option<f64>,
    /// Largest relative standard deviation of an intrinsic per pixel of noise
    /// ([`planner::calibrate::Calibration::relative_sigma_per_px`]); absent when it failed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub relative_sigma_per_px: Option<f64>,
    /// Why it failed (the prior is then used).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub failure: Option<String>,
}

impl CalibrationSummary {
    /// The summary of `sc`'s calibration `est` ([`inputs::scenario_inputs`]), `None` when it
    /// asks for none.
    pub fn of(sc: &Scenario, est: &Estimate) -> Option<CalibrationSummary> {
        let c = est.calibration?;
        let (k, t) = (est.intrinsics, sc.camera.intrinsics);
        let (used, truth) = ([k.fx, k.fy, k.cx, k.cy], [t.fx, t.fy, t.cx, t.cy]);
        Some(CalibrationSummary {
            probes: est.probes,
            intrinsics_px: used,
            error_vs_true: (0..4)
                .map(|i| (used[i] / truth[i] - 1.0).abs())
                .fold(0.0, f64::max),
            rms_px: c.as_ref().ok().map(|c| c.rms_px),
            relative_sigma_per_px: c.as_ref().ok().map(|c| c.relative_sigma_per_px),
            failure: c.err().map(|e| e.to_string()),
        })
    }
}

impl PlanInfo {
    /// The planner's warning when the path holds over less than the `asked` intrinsics
    /// uncertainty ([`planner::PlanReport::fallback_warning`]).
    pub fn fallback_warning(&self, asked: f64) -> Option<String> {
        let held = self.figures.as_ref()?.uncertainty_held?;
        planner::PlanReport::fallback_warning(asked, held)
    }
}

/// A plan's figures for the benchmark's JSON lines (from [`planner::PlanReport`]): the
/// reference's length, the camera's travel against the straight line, how many of the query's
/// candidate roadmap nodes saw the target, and the view samples it added.
#[derive(Debug, Clone, Serialize, serde::Deserialize, PartialEq)]
pub struct PlanFigures {
    pub duration_s: f64,
    pub waypoints: usize,
    pub camera_path_m: f64,
    pub camera_turn_deg: f64,
    pub straight_line_m: f64,
    pub straight_line_deg: f64,
    pub candidate_nodes: usize,
    pub candidate_nodes_visible: usize,
    pub view_samples: usize,
    /// The intrinsics uncertainty the path holds over (0 when the planner fell back to the
    /// estimate alone, [`planner::PlanReport::uncertainty_held`]); absent in lines written
    /// before it was reported.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub uncertainty_held: Option<f64>,
    /// True when the route graph found the path (`planner::query` module docs, item 4); absent
    /// in lines written before it existed, and when false.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub route: bool,
}

impl PlanFigures {
    pub fn of(r: &planner::PlanReport) -> PlanFigures {
        PlanFigures {
            duration_s: r.duration_s,
            waypoints: r.waypoints,
            camera_path_m: r.camera_path.length_m,
            camera_turn_deg: r.camera_path.turn_rad.to_degrees(),
            straight_line_m: r.camera_path.straight_m,
            straight_line_deg: r.camera_path.straight_rad.to_degrees(),
            candidate_nodes: r.search.candidate_nodes,
            candidate_nodes_visible: r.search.candidate_nodes_visible,
            view_samples: r.search.view_samples,
            uncertainty_held: Some(r.uncertainty_held),
            route: r.search.route_found,
        }
    }
}

/// The reference of `sc`: regulation-only for the classical law, else planned on the cached
/// roadmap. `Ok((None, info))` when the planner finds no path (`info.failure` says why).
pub fn prepare_reference(
    sc: &Scenario,
    cache: &Path,
) -> anyhow::Result<(Option<Reference>, PlanInfo)> {
    let t0 = Instant::now();
    let (input, estimate) = inputs::scenario_inputs(sc)?;
    let calibration = CalibrationSummary::of(sc, &estimate);
    if sc.control.law == Law::Classical {
        let r = regulation_only(sc, &input, &estimate);
        let info = |failure| PlanInfo {
            kind: "regulation_only".into(),
            roadmap_reused: None,
            roadmap_file: None,
            plan_s: t0.elapsed().as_secs_f64(),
            failure,
            figures: None,
            checked_states: None,
            calibration: calibration.clone(),
        };
        return Ok(match r {
            Ok(r) => (Some(r), info(None)),
            Err(e) => (None, info(Some(e.to_string()))),
        });
    }
    let (map, reused, file) = match cached_roadmap(sc, cache) {
        Ok(m) => m,
        // the scene leaves the planner no free space (e.g. an obstacle inside the clearance
        // margin of the fixed base): a result of the scene, not an error of the run
        Err(e) if e.downcast_ref::<planner::PlannerError>().is_some() => {
            let info = PlanInfo {
                kind: "planned".into(),
                roadmap_reused: None,
                roadmap_file: None,
                plan_s: t0.elapsed().as_secs_f64(),
                failure: Some(format!("roadmap_failed: {e}")),
                figures: None,
                checked_states: None,
                calibration,
            };
            return Ok((None, info));
        }
        Err(e) => return Err(e),
    };
    let planner = inputs::scenario_planner(sc, &map);
    let res = planner.plan(&sc.name, &input);
    let mut info = PlanInfo {
        kind: "planned".into(),
        roadmap_reused: Some(reused),
        roadmap_file: Some(file.display().to_string()),
        plan_s: t0.elapsed().as_secs_f64(),
        failure: None,
        figures: None,
        checked_states: None,
        calibration,
    };
    match res {
        Ok(p) => {
            info.figures = Some(PlanFigures::of(&p.report));
            info.checked_states = Some(p.report.search.checked_states);
            Ok((
                Some(inputs::controller_reference(&estimate, p.reference)),
                info,
            ))
        }
        Err(e) => {
            info.checked_states = Some(e.checked_states);
            info.failure = Some(e.to_string());
            Ok((None, info))
        }
    }
}
