//! `vservo eval [SCENARIO...] [--json]`: runs each scenario in lockstep, in process, and checks
//! it against its `[expect]` table.
//!
//! A run is: the reference (the planner's, with the roadmap built once and cached by its key —
//! see [`crate::shared::roadmap::cached_roadmap`] — or a regulation-only reference for classical IBVS), then the
//! in-process closed loop of `harness` (the daemon's per-cycle step, `runlog::Run::step`, against
//! sim-plant's `Plant` through the wire messages the processes exchange), one 1 ms tick per
//! cycle, until the run converged or held a lasting fault for `settle_s`, as
//! `vservo-daemon --exit-after-run` ends it, or `[control] max_duration_s` passed. Its summary
//! is `vservo inspect`'s, computed from the cycle records.
//!
//! The check: `outcome` must be what happened (`no_path` when the planner finds none), and every
//! bound given must hold whatever the outcome: `max_tracking_error_px`, `final_error_px` and
//! `occluded_feature_cycles` from above, `min_fov_margin_px` from below.
//!
//! `--stall KIND:AT_S:LEN_MS` (repeatable) runs every scenario once per stall instead, a
//! robustness check: `plant` stops the plant's messages for `LEN_MS` from `AT_S` (the daemon sees
//! the same inputs while the arm goes on obeying; `harness::Stall`), `daemon` runs no
//! cycle for as long (a descheduled daemon; `harness::DaemonStall`). Only the outcome is
//! checked then; the figures are reported.

use crate::shared::figures::plot;
use crate::shared::flags::CacheFlags;
use crate::shared::folder::folder_name;
use crate::shared::reference::{prepare_reference, PlanInfo};
use anyhow::Context;
use control::{Controller, ControllerConfig};
use harness::{closed_loop, DaemonStall, LoopOptions, Observer, PlantModel, SimPlant, Stall};
use model::scenario::Outcome;
use model::{Reference, Scenario};
use runlog::summary::{summarise, RunContext, Summary};
use runlog::writer::{LogConfig, LogWriter, RunInfo};
use runlog::{CycleRecord, EventRecord, Step};
use serde::Serialize;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::time::Instant;

mod random;

/// Arguments of `vservo eval`.
#[derive(clap::Args)]
pub struct Args {
    /// Scenario files, folders of them (every `*.toml` inside), or built-in names. Default:
    /// `scenarios/` if it exists, else the built-in scenarios.
    scenarios: Vec<String>,
    /// Print the results as JSON.
    #[arg(long)]
    json: bool,
    /// Also write each run's log, reference and figures into DIR/<scenario>/.
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// How long a run stays converged (or in a fault) before it ends (s, in [0, 3600]).
    #[arg(long, value_name = "S", default_value_t = 0.5, value_parser = |v: &str| model::text::number_in(v, (0.0, 3600.0)))]
    settle_s: f64,
    #[command(flatten)]
    cache: CacheFlags,
    /// Run each scenario once per stall KIND:AT_S:LEN_MS (KIND `plant`: its messages stop;
    /// `daemon`: no cycle runs), checking the outcome only, e.g. `--stall daemon:1.0:28`.
    #[arg(long, value_name = "KIND:AT_S:LEN_MS")]
    stall: Vec<StallSpec>,
    /// Run the random-scene benchmark instead: N generated scenes per kind, each planned and run
    /// once per row (error x noise [x plan with true intrinsics] [x classical]); one JSON line per
    /// run on stdout, the table on stderr, failing scenes as TOML files in --out. N in [1, 100000].
    #[arg(long, value_name = "N", conflicts_with_all = ["scenarios", "stall"], value_parser = clap::value_parser!(u64).range(1..=100_000))]
    random: Option<u64>,
    /// Seed of the random scenes.
    #[arg(long, default_value_t = 1, requires = "random")]
    seed: u64,
    /// Scene kinds, comma-separated: visibility, occlusion.
    #[arg(long, value_delimiter = ',', default_value = "visibility,occlusion", value_parser = parse_kind, requires = "random")]
    kind: Vec<harness::random_scene::SceneKind>,
    /// Intrinsics errors of the rows (relative), comma-separated, each in [0, 0.9].
    #[arg(long, value_delimiter = ',', default_value = "0,0.2,0.4", value_parser = parse_error, requires = "random")]
    errors: Vec<f64>,
    /// Pixel noise of the rows (px), comma-separated, each in [0, 10].
    #[arg(long, value_delimiter = ',', default_value = "0", value_parser = parse_noise, requires = "random")]
    noise: Vec<f64>,
    /// `[estimate] intrinsics_uncertainty` of the rows (relative), comma-separated, each in
    /// [0, 0.5]; a row per value (default: the scenario default).
    #[arg(long, value_delimiter = ',', value_parser = parse_uncertainty, requires = "random")]
    uncertainty: Vec<f64>,
    /// `[planner] view_samples` of the rows, comma-separated, each in [0, 10000]; a row per value
    /// (0: the roadmap alone; default: the scenario default). Classical IBVS runs on the first.
    #[arg(long, value_delimiter = ',', value_parser = |v: &str| model::text::count_in(v, (0, model::scenario::MAX_VIEW_SAMPLES)), requires = "random")]
    view_samples: Vec<usize>,
    /// `[estimate] calibration_probe_deg` of the rows, comma-separated, each in [0, 10]; a row
    /// per value (0, the default: no calibration; else the arm probes each joint by
    /// +-this many degrees at q_init and the planner and controller use the intrinsics found).
    #[arg(long, value_delimiter = ',', default_value = "0", value_parser = parse_probe, requires = "random")]
    calibration_probe_deg: Vec<f64>,
    /// Also run every row planned with the true intrinsics.
    #[arg(long, requires = "random")]
    plan_true_intrinsics: bool,
    /// Also run classical IBVS (Eq. 2.24) on the same scenes.
    #[arg(long, requires = "random")]
    classical: bool,
    /// The camera of the scenes: `random` (a new one per scene) or `thesis` (the Basler A102fc).
    #[arg(long, default_value = "random", value_parser = parse_camera, requires = "random")]
    camera: harness::random_scene::CameraModel,
    /// Roadmap nodes of each scene (1 to 1 000 000).
    #[arg(long, default_value_t = 50_000, value_parser = clap::value_parser!(u64).range(1..=1_000_000), requires = "random")]
    nodes: u64,
    /// Run one slice of the scenes: those whose index is I modulo N.
    #[arg(long, value_name = "I/N", value_parser = parse_shard, requires = "random")]
    shard: Option<(u64, u64)>,
    /// Print the table of the JSON lines of earlier `--random` runs or shards.
    #[arg(long, value_name = "FILE", num_args = 1.., conflicts_with_all = ["scenarios", "stall", "random"])]
    merge: Vec<PathBuf>,
}

fn parse_kind(s: &str) -> Result<harness::random_scene::SceneKind, String> {
    use harness::random_scene::SceneKind as K;
    match s {
        "visibility" => Ok(K::Visibility),
        "occlusion" => Ok(K::Occlusion),
        _ => Err(format!("`{s}`: expected visibility or occlusion")),
    }
}

fn parse_camera(s: &str) -> Result<harness::random_scene::CameraModel, String> {
    use harness::random_scene::CameraModel as C;
    match s {
        "random" => Ok(C::Random),
        "thesis" => Ok(C::Thesis),
        _ => Err(format!("`{s}`: expected random or thesis")),
    }
}

fn parse_in(s: &str, lo: f64, hi: f64) -> Result<f64, String> {
    model::text::number_in(s, (lo, hi))
}

fn parse_error(s: &str) -> Result<f64, String> {
    parse_in(s, 0.0, 0.9)
}

fn parse_uncertainty(s: &str) -> Result<f64, String> {
    parse_in(s, 0.0, model::scenario::MAX_INTRINSICS_UNCERTAINTY)
}

fn parse_probe(s: &str) -> Result<f64, String> {
    let (lo, hi) = model::scenario::CALIBRATION_PROBE_DEG_RANGE;
    parse_in(s, lo, hi)
}

fn parse_noise(s: &str) -> Result<f64, String> {
    parse_in(s, 0.0, 10.0)
}

fn parse_shard(s: &str) -> Result<(u64, u64), String> {
    let (i, n) = s
        .split_once('/')
        .ok_or_else(|| format!("`{s}`: expected I/N, e.g. 0/4"))?;
    let i: u64 = i
        .trim()
        .parse()
        .map_err(|_| format!("`{s}`: I is not a count"))?;
    let n: u64 = n
        .trim()
        .parse()
        .map_err(|_| format!("`{s}`: N is not a count"))?;
    if n == 0 || n > 10_000 || i >= n {
        return Err(format!("`{s}`: expected 0 <= I < N <= 10000"));
    }
    Ok((i, n))
}

/// What stalls in a `--stall` run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum StallKind {
    /// The plant's messages stop; the arm goes on obeying the commands.
    Plant,
    /// The daemon runs no cycle; the plant keeps the last command.
    Daemon,
}

/// A stall of `--stall KIND:AT_S:LEN_MS`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct StallSpec {
    pub kind: StallKind,
    /// Start on the run clock (s).
    pub at_s: f64,
    /// Length (ms).
    pub len_ms: f64,
}

impl std::str::FromStr for StallSpec {
    type Err = String;
    fn from_str(v: &str) -> Result<StallSpec, String> {
        let bad = |why: &str| {
            format!(
                "{v:?}: {why}; expected KIND:AT_S:LEN_MS with KIND plant or daemon, e.g. daemon:1.0:28"
            )
        };
        let parts: Vec<&str> = v.split(':').collect();
        let [kind, at, len] = parts[..] else {
            return Err(bad("three fields separated by ':' needed"));
        };
        let kind = match kind {
            "plant" => StallKind::Plant,
            "daemon" => StallKind::Daemon,
            _ => return Err(bad("unknown KIND")),
        };
        let num = |x: &str, what: &str| match x.parse::<f64>() {
            Ok(n) if n.is_finite() && n >= 0.0 => Ok(n),
            _ => Err(bad(&format!("{what} must be a number >= 0"))),
        };
        Ok(StallSpec {
            kind,
            at_s: num(at, "AT_S")?,
            len_ms: num(len, "LEN_MS")?,
        })
    }
}

impl std::fmt::Display for StallSpec {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let k = match self.kind {
            StallKind::Plant => "plant",
            StallKind::Daemon => "daemon",
        };
        write!(f, "{k} stall {} ms at {} s", self.len_ms, self.at_s)
    }
}

/// The metadata the daemon writes into its logs (the keys the tools read), for logs written here.
pub fn run_info(sc: &Scenario, reference: &Reference, run_id: &str, clock: &str) -> RunInfo {
    let mut info = RunInfo::for_scenario(
        sc,
        &reference.intrinsics(),
        reference.d_star_m,
        reference.to_json().into(),
        run_id,
        clock,
    );
    info.metadata.insert(
        "writer".into(),
        format!("vservo eval {}", env!("CARGO_PKG_VERSION")),
    );
    info
}

/// What an eval run keeps of the loop: every record, the log when there is one, the progress.
struct EvalObserver<'a> {
    records: Vec<CycleRecord>,
    log: Option<&'a LogWriter>,
    progress: Option<&'a indicatif::ProgressBar>,
}

impl Observer for EvalObserver<'_> {
    fn event(&mut self, e: &EventRecord) {
        if let Some(w) = self.log {
            w.event(e.clone());
        }
    }

    fn step(&mut self, step: &Step, _q_true: &model::Vec5) {
        if let Some(w) = self.log {
            w.cycle(step.record.clone());
            if let Some((t_ns, p)) = &step.pose {
                w.pose(*t_ns, p.clone());
            }
        }
        self.records.push(step.record.clone());
        let n = self.records.len() as u64;
        if let Some(p) = self.progress {
            if n.is_multiple_of(100) {
                p.set_position(n);
            }
        }
    }
}

/// Runs the lockstep closed loop of `sc` on `reference` (see the module docs); records every
/// cycle, and writes them to `log` when given.
pub fn run_lockstep(
    sc: &Scenario,
    reference: &Reference,
    settle_s: f64,
    stall: Option<&StallSpec>,
    log: Option<&LogWriter>,
    progress: Option<&indicatif::ProgressBar>,
) -> anyhow::Result<Vec<CycleRecord>> {
    let rr = daemon::reference::from_model(reference).map_err(|e| anyhow::anyhow!("{e}"))?;
    let cfg = ControllerConfig::from_scenario(sc);
    let opts = LoopOptions::for_run(&cfg, settle_s);
    let ctrl = Controller::new(cfg, sc.robot.clone(), rr);
    let sim =
        SimPlant::try_new(sc, vec![]).map_err(|e| anyhow::anyhow!("plant parameters: {e}"))?;
    // the plant ticks 1 ms
    let ticks = |s: f64| (s * 1e3).round() as u64;
    let mut plant: Box<dyn PlantModel> = match stall {
        None => Box::new(sim),
        Some(s) => match s.kind {
            StallKind::Plant => Box::new(Stall::new(sim, ticks(s.at_s), ticks(s.len_ms * 1e-3))),
            StallKind::Daemon => {
                Box::new(DaemonStall::new(sim, ticks(s.at_s), ticks(s.len_ms * 1e-3)))
            }
        },
    };
    let mut obs = EvalObserver {
        records: Vec::new(),
        log,
        progress,
    };
    let sum = closed_loop(ctrl, plant.as_mut(), opts, &mut obs);
    if let Some(e) = sum.start_refused {
        anyhow::bail!("the run did not start: {e}");
    }
    Ok(obs.records)
}

/// The result of one scenario.
#[derive(Debug, Clone, Serialize)]
pub struct EvalResult {
    pub scenario: String,
    /// The stall of a `--stall` run (only the outcome is checked then).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub stall: Option<StallSpec>,
    pub file: String,
    pub expected: Option<String>,
    pub outcome: String,
    pub passed: bool,
    pub failures: Vec<String>,
    pub thesis: Option<String>,
    pub plan: Option<PlanInfo>,
    pub summary: Option<Summary>,
    pub wall_s: f64,
}

fn outcome_name(o: Outcome) -> String {
    model::text::name(&o)
}

/// Checks `s` (None: no plan) against `sc`'s `[expect]`.
pub fn check(sc: &Scenario, outcome: &str, s: Option<&Summary>) -> Vec<String> {
    let mut f = Vec::new();
    let Some(e) = &sc.expect else {
        return vec!["the scenario has no [expect] table".into()];
    };
    let want = outcome_name(e.outcome);
    if want != outcome {
        f.push(format!("outcome {outcome}, expected {want}"));
    }
    let Some(s) = s else { return f };
    if let (Some(b), Some(v)) = (e.max_tracking_error_px, s.max_tracking_error_px) {
        if v > b {
            f.push(format!("max tracking error {v:.3} px > {b} px"));
        }
    }
    if let Some(b) = e.final_error_px {
        match s.final_error_px {
            Some(v) if v <= b => {}
            Some(v) => f.push(format!("final error {v:.4} px > {b} px")),
            None => f.push("no final error (no usable features)".into()),
        }
    }
    if let Some(b) = e.final_error_mean_px {
        match s.final_error_mean_px {
            Some(v) if v <= b => {}
            Some(v) => f.push(format!(
                "final error over the last 0.5 s {v:.4} px > {b} px"
            )),
            None => f.push("no final error (no usable features)".into()),
        }
    }
    if let Some(b) = e.min_fov_margin_px {
        match s.min_fov_margin_px {
            Some(v) if v >= b => {}
            Some(v) => f.push(format!("min FOV margin {v:.1} px < {b} px")),
            None => f.push("no FOV margin (no measured features)".into()),
        }
    }
    if let Some(b) = e.occluded_feature_cycles {
        if s.occluded_feature_cycles > b {
            f.push(format!(
                "{} occluded feature cycles > {b}",
                s.occluded_feature_cycles
            ));
        }
    }
    f
}

/// Plans, runs and checks one scenario (under `stall`, if given: the outcome only); writes its
/// log and figures into `out` when given.
pub fn eval_one(
    sc: &Scenario,
    settle_s: f64,
    stall: Option<&StallSpec>,
    cache: &Path,
    out: Option<&Path>,
    show_progress: bool,
) -> anyhow::Result<EvalResult> {
    let t0 = Instant::now();
    let (reference, plan) = prepare_reference(sc, cache)?;
    let mut res = EvalResult {
        scenario: sc.name.clone(),
        stall: stall.copied(),
        file: sc.origin.clone(),
        expected: sc.expect.as_ref().map(|e| outcome_name(e.outcome)),
        outcome: "no_path".into(),
        passed: false,
        failures: Vec::new(),
        thesis: sc.expect.as_ref().and_then(|e| e.thesis.clone()),
        plan: Some(plan),
        summary: None,
        wall_s: 0.0,
    };
    if let Some(r) = reference {
        let bar = show_progress.then(|| {
            let max = ((sc.control.max_duration_s + 1.0) * sc.control.rate_hz) as u64;
            let b = indicatif::ProgressBar::new(max);
            b.set_style(
                indicatif::ProgressStyle::with_template("{msg:28} [{bar:30}] {pos}/{len} cycles")
                    .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
                    .progress_chars("=> "),
            );
            b.set_message(sc.name.clone());
            b
        });
        let writer = match out {
            Some(dir) => {
                let d = dir.join(folder_name(&sc.name));
                std::fs::create_dir_all(&d)?;
                std::fs::write(d.join("reference.json"), r.to_json())?;
                let cfg = LogConfig {
                    dir: d.clone(),
                    ..LogConfig::default()
                };
                Some(LogWriter::start(
                    &cfg,
                    run_info(sc, &r, "run", "lockstep"),
                    true,
                )?)
            }
            None => None,
        };
        let recs = run_lockstep(sc, &r, settle_s, stall, writer.as_ref(), bar.as_ref())?;
        if let Some(b) = bar {
            b.finish_and_clear();
        }
        if let (Some(w), Some(dir)) = (writer, out) {
            let d = dir.join(folder_name(&sc.name));
            let stats = w.finish()?;
            if let Some(f) = stats.files.first() {
                let _ = std::fs::rename(f, d.join("run.mcap"));
            }
            if let Err(e) = plot(&d.join("run.mcap"), &d.join("plots")) {
                eprintln!("vservo eval: warning: plots of {}: {e:#}", sc.name);
            }
        }
        let ctx = RunContext::from_scenario(sc);
        let s = summarise(&ctx, &recs);
        res.outcome = s.outcome.clone();
        if let Some(dir) = out {
            std::fs::write(
                dir.join(folder_name(&sc.name)).join("summary.json"),
                serde_json::to_string_pretty(&s)?,
            )?;
        }
        res.summary = Some(s);
    }
    res.failures = check(sc, &res.outcome, res.summary.as_ref());
    if stall.is_some() {
        res.failures
            .retain(|f| f.starts_with("outcome") || f.starts_with("the scenario"));
    }
    res.passed = res.failures.is_empty();
    res.wall_s = t0.elapsed().as_secs_f64();
    Ok(res)
}

/// The scenario files (or built-in names) `args` name, in order.
pub fn scenario_list(args: &[String]) -> anyhow::Result<Vec<String>> {
    let mut out = Vec::new();
    let args: Vec<String> = if args.is_empty() {
        if Path::new("scenarios").is_dir() {
            vec!["scenarios".into()]
        } else {
            vec!["thesis-visibility".into(), "thesis-occlusion".into()]
        }
    } else {
        args.to_vec()
    };
    for a in args {
        let p = Path::new(&a);
        if p.is_dir() {
            let mut files: Vec<PathBuf> = std::fs::read_dir(p)
                .with_context(|| format!("cannot list {}", p.display()))?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|f| f.extension().is_some_and(|x| x == "toml"))
                .collect();
            files.sort();
            out.extend(files.into_iter().map(|f| f.display().to_string()));
        } else {
            out.push(a);
        }
    }
    Ok(out)
}

fn fmt(v: Option<f64>, d: usize) -> String {
    v.map_or("-".into(), |x| format!("{x:.d$}"))
}

/// The results as a table (Markdown, so it goes into the README as it is).
pub fn table(rs: &[EvalResult]) -> String {
    let mut s = String::from(
        "| scenario | expected | outcome | max tracking (px) | final (px) | min FOV margin (px) | occluded cycles | run (s) | result | thesis |\n|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for r in rs {
        let m = r.summary.as_ref();
        s.push_str(&format!(
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |\n",
            match &r.stall {
                Some(st) => format!("{} ({st})", r.scenario),
                None => r.scenario.clone(),
            },
            r.expected.clone().unwrap_or("-".into()),
            r.outcome,
            fmt(m.and_then(|m| m.max_tracking_error_px), 3),
            fmt(m.and_then(|m| m.final_error_px), 4),
            fmt(m.and_then(|m| m.min_fov_margin_px), 1),
            m.map_or("-".into(), |m| m.occluded_feature_cycles.to_string()),
            m.map_or("-".into(), |m| format!("{:.2}", m.duration_s)),
            if r.passed {
                "pass".to_string()
            } else {
                format!("FAIL: {}", r.failures.join("; "))
            },
            r.thesis.clone().unwrap_or_default(),
        ));
    }
    s
}

pub fn run(args: Args) -> anyhow::Result<()> {
    if !args.merge.is_empty() {
        return random::merge(&args.merge);
    }
    if let Some(n) = args.random {
        if n > 100_000 {
            anyhow::bail!("--random {n}: at most 100000 scenes");
        }
        return random::run(&random::RandomArgs {
            n,
            seed: args.seed,
            kinds: args.kind.clone(),
            errors: args.errors.clone(),
            noise: args.noise.clone(),
            uncertainties: if args.uncertainty.is_empty() {
                vec![model::scenario::INTRINSICS_UNCERTAINTY]
            } else {
                args.uncertainty.clone()
            },
            view_samples: if args.view_samples.is_empty() {
                vec![model::scenario::VIEW_SAMPLES]
            } else {
                args.view_samples.clone()
            },
            calibration_probes_deg: args.calibration_probe_deg.clone(),
            plan_true: args.plan_true_intrinsics,
            classical: args.classical,
            camera: args.camera,
            nodes: args.nodes as usize,
            shard: args.shard.unwrap_or((0, 1)),
            out: args.out.clone(),
            cache: args.cache.dir(),
        });
    }
    let list = scenario_list(&args.scenarios)?;
    if list.is_empty() {
        anyhow::bail!("no scenarios to evaluate");
    }
    let cache = args.cache.dir();
    let show = std::io::stderr().is_terminal() && !args.json;
    let mut results = Vec::new();
    let stalls: Vec<Option<&StallSpec>> = if args.stall.is_empty() {
        vec![None]
    } else {
        args.stall.iter().map(Some).collect()
    };
    for name in &list {
        let sc = match Scenario::resolve(name) {
            Ok(sc) => sc,
            Err(e) => {
                results.push(EvalResult {
                    scenario: name.clone(),
                    stall: None,
                    file: name.clone(),
                    expected: None,
                    outcome: "error".into(),
                    passed: false,
                    failures: vec![format!("{e}")],
                    thesis: None,
                    plan: None,
                    summary: None,
                    wall_s: 0.0,
                });
                continue;
            }
        };
        for &stall in &stalls {
            let r = match eval_one(&sc, args.settle_s, stall, &cache, args.out.as_deref(), show) {
                Ok(r) => r,
                Err(e) => EvalResult {
                    scenario: sc.name.clone(),
                    stall: stall.copied(),
                    file: sc.origin.clone(),
                    expected: sc.expect.as_ref().map(|e| outcome_name(e.outcome)),
                    outcome: "error".into(),
                    passed: false,
                    failures: vec![format!("{e:#}")],
                    thesis: sc.expect.as_ref().and_then(|e| e.thesis.clone()),
                    plan: None,
                    summary: None,
                    wall_s: 0.0,
                },
            };
            if show {
                eprintln!(
                    "{:<32} {:<14} {} ({:.1} s)",
                    r.scenario,
                    r.outcome,
                    if r.passed { "pass" } else { "FAIL" },
                    r.wall_s
                );
            }
            results.push(r);
        }
    }
    let failed = results.iter().filter(|r| !r.passed).count();
    if args.json {
        println!(
            "{}",
            serde_json::to_string_pretty(
                &serde_json::json!({ "results": results, "passed": results.len() - failed, "failed": failed })
            )?
        );
    } else {
        print!("{}", table(&results));
        println!("{} passed, {} failed", results.len() - failed, failed);
    }
    if failed > 0 {
        anyhow::bail!("{failed} of {} scenarios failed", results.len());
    }
    Ok(())
}
