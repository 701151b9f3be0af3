//! `vservo eval --random N --seed S`: the random-scene benchmark. Each scene of
//! `harness::random_scene` is generated from the seed and its index, validated, planned, then
//! run in lockstep closed loop (as `vservo eval` runs a scenario) once per row of the table:
//! every intrinsics error, pixel noise, `plan_with_true_intrinsics` setting and law asked for,
//! all on the same generated scenes (so each scene builds one roadmap, cached by its key).
//!
//! **Success** (the thesis's bounds, Sec. 4.2): the run converged, its tracking error stayed under
//! 10 px, the final error (mean over the last 0.5 s) is under 1 px plus twice the pixel noise, no
//! feature left the image or was occluded, and the arm never collided. `no_path` and every fault
//! count as failures.
//!
//! **Output.** One JSON line per run on stdout ([`RunLine`]), then the table on stderr. Every
//! failing scene is written to `--out DIR` as a TOML file that replays it with `vservo eval`
//! (its first line says how it failed). `--shard I/N` runs the scenes whose index is `I` modulo
//! `N`; `vservo eval --merge FILES...` reads the JSON lines of any number of runs or shards and
//! prints the table of all of them: the same table as one unsharded run.

use super::{eval_one, EvalResult};
use crate::shared::reference::PlanFigures;
use anyhow::Context;
use harness::random_scene::{
    generate, row_scenario, with_row, CameraModel, Row, SceneKind, SceneSpec,
};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// What `--random` runs.
#[derive(Debug, Clone)]
pub struct RandomArgs {
    pub n: u64,
    pub seed: u64,
    pub kinds: Vec<SceneKind>,
    pub errors: Vec<f64>,
    pub noise: Vec<f64>,
    /// `[estimate] intrinsics_uncertainty` of the rows.
    pub uncertainties: Vec<f64>,
    /// `[planner] view_samples` of the rows.
    pub view_samples: Vec<usize>,
    /// `[estimate] calibration_probe_deg` of the rows.
    pub calibration_probes_deg: Vec<f64>,
    pub plan_true: bool,
    pub classical: bool,
    pub camera: CameraModel,
    pub nodes: usize,
    /// `(i, n)`: the scenes whose index is `i` modulo `n`.
    pub shard: (u64, u64),
    pub out: Option<PathBuf>,
    pub cache: PathBuf,
}

/// One run of the benchmark (one JSON line).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RunLine {
    pub kind: SceneKind,
    pub seed: u64,
    pub scene: u64,
    /// The row of the table, e.g. `tracking, error 0.2, noise 0 px`.
    pub row: String,
    pub intrinsics_error: f64,
    pub noise_px: f64,
    pub plan_with_true_intrinsics: bool,
    /// `[estimate] intrinsics_uncertainty` the scene was planned over.
    #[serde(default)]
    pub intrinsics_uncertainty: f64,
    /// `[planner] view_samples` the scene was planned with.
    #[serde(default = "default_view_samples")]
    pub view_samples: usize,
    /// `[estimate] calibration_probe_deg` (0: no calibration).
    #[serde(default)]
    pub calibration_probe_deg: f64,
    /// What the calibration gave, when the row calibrates.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub calibration: Option<crate::shared::reference::CalibrationSummary>,
    pub law: String,
    /// Proposals the generator drew for this scene (1 = none rejected).
    pub proposals: u32,
    pub outcome: String,
    pub success: bool,
    /// Why it failed (empty on success): the planner's failure kind, the outcome, or the bound.
    pub reason: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_tracking_error_px: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub final_error_mean_px: Option<f64>,
    pub collisions: u64,
    pub wall_s: f64,
    /// The planning's own wall time (s) and configurations checked, found or not; absent for
    /// the classical law and in lines written before they were reported.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub plan_s: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub checked_states: Option<u64>,
    /// The plan's figures, when the planner found a path.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub plan: Option<PlanFigures>,
}

fn default_view_samples() -> usize {
    model::scenario::VIEW_SAMPLES
}

/// What varies between the rows, so that the labels name it.
#[derive(Debug, Clone, Copy)]
struct Varies {
    uncertainty: bool,
    view_samples: bool,
}

fn row_label(row: &Row, varies: Varies) -> String {
    format!(
        "{}, error {}, noise {} px{}{}{}{}",
        row.law(),
        row.intrinsics_error,
        row.noise_px,
        if row.calibration_probe_deg > 0.0 {
            format!(", calibrated ({} deg probes)", row.calibration_probe_deg)
        } else {
            String::new()
        },
        if varies.uncertainty {
            format!(", uncertainty {}", row.intrinsics_uncertainty)
        } else {
            String::new()
        },
        if varies.view_samples {
            format!(", view samples {}", row.view_samples)
        } else {
            String::new()
        },
        if row.plan_with_true_intrinsics {
            ", planned with true intrinsics"
        } else {
            ""
        }
    )
}

/// Success and the reason of a failure (module docs).
fn judge(r: &EvalResult, noise_px: f64) -> (bool, String) {
    if let Some(f) = r.plan.as_ref().and_then(|p| p.failure.clone()) {
        // the planner's failure kind: `no_path`, `goal_unreachable`, `start_not_connectable`, ...
        let kind = f.split(':').next().unwrap_or("no_path").trim().to_string();
        return (false, kind);
    }
    let Some(s) = &r.summary else {
        return (false, r.outcome.clone());
    };
    if s.collisions > 0 {
        return (false, "collision".into());
    }
    // the cause before the outcome it led to (an occluded run ends in a time-out)
    if s.occluded_feature_cycles > 0 {
        return (false, "occluded".into());
    }
    if s.min_fov_margin_px.is_some_and(|m| m < 0.0) || s.lost_feature_cycles > 0 {
        return (false, "a feature left the image".into());
    }
    if r.outcome != "converged" {
        return (false, r.outcome.clone());
    }
    if s.max_tracking_error_px.is_some_and(|e| e >= 10.0) {
        return (false, "tracking error >= 10 px".into());
    }
    if s.final_error_mean_px
        .is_none_or(|e| e > 1.0 + 2.0 * noise_px)
    {
        return (false, "final error over 1 px + 2 sigma".into());
    }
    (true, String::new())
}

/// Runs the benchmark (module docs); prints the JSON lines and the table.
pub fn run(a: &RandomArgs) -> anyhow::Result<()> {
    if a.shard.1 == 0 || a.shard.0 >= a.shard.1 {
        anyhow::bail!(
            "--shard I/N needs 0 <= I < N, got {}/{}",
            a.shard.0,
            a.shard.1
        );
    }
    if let Some(d) = &a.out {
        std::fs::create_dir_all(d).with_context(|| format!("cannot create {}", d.display()))?;
    }
    let mut lines = Vec::new();
    let mut rows: Vec<Row> = Vec::new();
    for &intrinsics_error in &a.errors {
        for &noise_px in &a.noise {
            for &intrinsics_uncertainty in &a.uncertainties {
                for (&view_samples, &calibration_probe_deg) in a
                    .view_samples
                    .iter()
                    .flat_map(|v| a.calibration_probes_deg.iter().map(move |c| (v, c)))
                {
                    let row = Row {
                        intrinsics_error,
                        noise_px,
                        plan_with_true_intrinsics: false,
                        intrinsics_uncertainty,
                        view_samples,
                        classical: false,
                        calibration_probe_deg,
                    };
                    rows.push(row);
                    if a.plan_true {
                        rows.push(Row {
                            plan_with_true_intrinsics: true,
                            ..row
                        });
                    }
                    if a.classical && view_samples == a.view_samples[0] {
                        rows.push(Row {
                            classical: true,
                            ..row
                        });
                    }
                }
            }
        }
    }
    // the uncertainty and the view samples are named in the rows only when they vary
    let varies = Varies {
        uncertainty: a.uncertainties.len() > 1,
        view_samples: a.view_samples.len() > 1,
    };
    for &kind in &a.kinds {
        let spec = SceneSpec {
            kind,
            camera: a.camera,
            nodes: a.nodes,
        };
        for i in (0..a.n).filter(|i| i % a.shard.1 == a.shard.0) {
            let g = generate(&spec, a.seed, i).with_context(|| format!("scene {i}"))?;
            for row in &rows {
                let sc = row_scenario(&g.toml, row)
                    .map_err(|err| anyhow::anyhow!("scene {i}: {err}"))?;
                let r = eval_one(&sc, 0.5, None, &a.cache, None, false)?;
                let (success, reason) = judge(&r, row.noise_px);
                let s = r.summary.as_ref();
                let line = RunLine {
                    kind,
                    seed: a.seed,
                    scene: i,
                    row: row_label(row, varies),
                    intrinsics_error: row.intrinsics_error,
                    noise_px: row.noise_px,
                    plan_with_true_intrinsics: row.plan_with_true_intrinsics,
                    intrinsics_uncertainty: row.intrinsics_uncertainty,
                    view_samples: row.view_samples,
                    calibration_probe_deg: row.calibration_probe_deg,
                    calibration: r.plan.as_ref().and_then(|p| p.calibration.clone()),
                    law: row.law().into(),
                    proposals: g.proposals,
                    outcome: r.outcome.clone(),
                    success,
                    reason: reason.clone(),
                    max_tracking_error_px: s.and_then(|s| s.max_tracking_error_px),
                    final_error_mean_px: s.and_then(|s| s.final_error_mean_px),
                    collisions: s.map_or(0, |s| s.collisions),
                    wall_s: r.wall_s,
                    plan_s: r
                        .plan
                        .as_ref()
                        .and_then(|p| p.checked_states.map(|_| p.plan_s)),
                    checked_states: r.plan.as_ref().and_then(|p| p.checked_states),
                    plan: r.plan.as_ref().and_then(|p| p.figures.clone()),
                };
                println!("{}", serde_json::to_string(&line)?);
                if let (false, Some(dir)) = (success, &a.out) {
                    let text = with_row(&g.toml, row);
                    let name = format!(
                        "{}-{:.0}{}{}{}.toml",
                        sc.name,
                        row.intrinsics_error * 100.0,
                        if varies.uncertainty {
                            format!("-u{:.0}", row.intrinsics_uncertainty * 100.0)
                        } else {
                            String::new()
                        },
                        if varies.view_samples {
                            format!("-v{}", row.view_samples)
                        } else {
                            String::new()
                        },
                        if row.calibration_probe_deg > 0.0 {
                            format!("-c{}", row.calibration_probe_deg)
                        } else {
                            String::new()
                        }
                    );
                    let head = format!("# {}: {reason} (outcome {}).\n", line.row, r.outcome);
                    let expect = "\n[expect]\noutcome = \"converged\"\n";
                    std::fs::write(dir.join(name), head + &text + expect)?;
                }
                lines.push(line);
            }
        }
    }
    eprint!("{}", table(&lines));
    Ok(())
}

/// The plans' table (issue 14 items 1 and 2): per (kind, row) of the planned law, how many
/// scenes got a plan (and how many of those hold over the estimate alone: the query's
/// uncertainty set left no path, `[estimate] uncertainty_fallback`), the median share of the query's candidate roadmap nodes that saw the
/// target, and over the plans the reference's duration and the camera's travel (distance and
/// turn) over the straight line between its ends (p50 / p95; the distance ratio only where the
/// ends are 1 cm apart or more).
fn plan_table(groups: &BTreeMap<(String, String), Vec<&RunLine>>) -> String {
    let mut out = String::from(
        "\n| kind | row | planned (with the estimate alone) | candidates seeing the target (p50) | view samples (p50) | duration p50 / p95 (s) | camera path / straight p50 / p95 | turn / straight p50 / p95 |\n|---|---|---|---|---|---|---|---|\n",
    );
    let f = |x: Option<f64>, d: usize| x.map_or("-".into(), |x| format!("{x:.d$}"));
    for ((kind, row), v) in groups {
        if v.iter().any(|l| l.law == "classical") {
            continue;
        }
        let plans: Vec<&PlanFigures> = v.iter().filter_map(|l| l.plan.as_ref()).collect();
        let alone = v
            .iter()
            .filter(|l| {
                // planned with the true intrinsics, a query plans over no set
                !l.plan_with_true_intrinsics
                    && l.plan
                        .as_ref()
                        .and_then(|p| p.uncertainty_held)
                        .is_some_and(|held| {
                            planner::PlanReport::fell_back(l.intrinsics_uncertainty, held)
                        })
            })
            .count();
        let mut share: Vec<f64> = plans
            .iter()
            .filter(|p| p.candidate_nodes > 0)
            .map(|p| p.candidate_nodes_visible as f64 / p.candidate_nodes as f64)
            .collect();
        let mut samples: Vec<f64> = plans.iter().map(|p| p.view_samples as f64).collect();
        let mut duration: Vec<f64> = plans.iter().map(|p| p.duration_s).collect();
        let mut length: Vec<f64> = plans
            .iter()
            .filter(|p| p.straight_line_m >= 0.01)
            .map(|p| p.camera_path_m / p.straight_line_m)
            .collect();
        let mut turn: Vec<f64> = plans
            .iter()
            .filter(|p| p.straight_line_deg >= 1.0)
            .map(|p| p.camera_turn_deg / p.straight_line_deg)
            .collect();
        out += &format!(
            "| {kind} | {row} | {}/{} ({alone}) | {} | {} | {} / {} | {} / {} | {} / {} |\n",
            plans.len(),
            v.len(),
            f(pct(&mut share, 0.5), 3),
            f(pct(&mut samples, 0.5), 0),
            f(pct(&mut duration, 0.5), 1),
            f(pct(&mut duration, 0.95), 1),
            f(pct(&mut length, 0.5), 2),
            f(pct(&mut length, 0.95), 2),
            f(pct(&mut turn, 0.5), 2),
            f(pct(&mut turn, 0.95), 2),
        );
    }
    out
}

/// `--merge FILES...`: the table of the JSON lines in `files`.
pub fn merge(files: &[PathBuf]) -> anyhow::Result<()> {
    let mut lines = Vec::new();
    for f in files {
        lines.extend(read_lines(f)?);
    }
    print!("{}", table(&lines));
    Ok(())
}

fn read_lines(f: &Path) -> anyhow::Result<Vec<RunLine>> {
    let text =
        std::fs::read_to_string(f).with_context(|| format!("cannot read {}", f.display()))?;
    text.lines()
        .enumerate()
        .filter(|(_, l)| l.trim_start().starts_with('{'))
        .map(|(k, l)| {
            serde_json::from_str(l)
                .with_context(|| format!("{}:{}: not a run line", f.display(), k + 1))
        })
        .collect()
}

fn pct(v: &mut [f64], p: f64) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let k = ((p * (v.len() - 1) as f64).round() as usize).min(v.len() - 1);
    Some(v[k])
}

/// The table: one row per (kind, row), with success rate, tracking-error percentiles over the
/// successes, and failures by reason. Rows sorted by kind and label, so shards merge to the
/// same table.
pub fn table(lines: &[RunLine]) -> String {
    let mut groups: BTreeMap<(String, String), Vec<&RunLine>> = BTreeMap::new();
    for l in lines {
        let kind = model::text::name(&l.kind);
        groups.entry((kind, l.row.clone())).or_default().push(l);
    }
    let mut out = String::from(
        "| kind | row | scenes | success | tracking p50 / p95 (px) | collisions | failures |\n|---|---|---|---|---|---|---|\n",
    );
    for ((kind, row), v) in &groups {
        let ok = v.iter().filter(|l| l.success).count();
        let mut track: Vec<f64> = v
            .iter()
            .filter(|l| l.success)
            .filter_map(|l| l.max_tracking_error_px)
            .collect();
        let p50 = pct(&mut track, 0.5);
        let p95 = pct(&mut track, 0.95);
        let mut why: BTreeMap<&str, usize> = BTreeMap::new();
        for l in v.iter().filter(|l| !l.success) {
            *why.entry(l.reason.as_str()).or_default() += 1;
        }
        let f = |x: Option<f64>| x.map_or("-".into(), |x| format!("{x:.2}"));
        out += &format!(
            "| {kind} | {row} | {} | {ok}/{} ({:.0} %) | {} / {} | {} | {} |\n",
            v.len(),
            v.len(),
            100.0 * ok as f64 / v.len() as f64,
            f(p50),
            f(p95),
            v.iter().map(|l| l.collisions).sum::<u64>(),
            why.iter()
                .map(|(k, n)| format!("{n} {k}"))
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    out += &plan_table(&groups);
    let mut scenes: BTreeMap<(String, u64), u32> = BTreeMap::new();
    for l in lines {
        scenes.insert((model::text::name(&l.kind), l.scene), l.proposals);
    }
    let proposals: u32 = scenes.values().sum();
    if proposals > 0 {
        out += &format!(
            "generator: {} scenes from {proposals} proposals ({:.1} % rejected as geometrically invalid)\n",
            scenes.len(),
            100.0 * (proposals as f64 - scenes.len() as f64) / proposals as f64
        );
    }
    out
}
