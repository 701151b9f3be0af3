//! The fuzz entries: one function per untrusted input format, run by the cargo-fuzz targets in
//! `fuzz/` and, on every corpus file and regression input, by the ordinary test
//! `tests/tests/fuzz_replay.rs` (CI builds no fuzzer). Each entry feeds the bytes to the real
//! reader and asserts its invariant: no panic, and what it accepts is within its stated ranges
//! and round-trips. A broken invariant panics, which the fuzzer reports as a crash.
//!
//! - [`scenario`]: `model::Scenario::from_toml_str` with its checks, then what `plan`, the plant
//!   and the daemon do first with an accepted scenario (the roadmap key, the query's input and
//!   goal candidates, the plant, a controller on a regulation reference, five closed-loop
//!   cycles).
//! - [`roadmap`]: `planner::Roadmap::from_bytes` (the roadmap cache reader) against the fixed
//!   context [`roadmap_context`], as given and with its key and checksum repaired so the fuzzer
//!   reaches the node and edge checks.
//! - [`reference`]: `model::Reference::from_json` (parse and `validate`), then the daemon's
//!   loading paths (`daemon::reference::from_model`, the wire form and `from_wire`), and a
//!   controller on the reference for a few cycles (a reference once hung the SVD).
//! - [`mcap`]: `runlog::reader::read_log_bytes`, the one reader of `inspect`, `export` and `plot`,
//!   and the scenario and reference stored in the log.

use model::scenario::{
    CONTROL_RATE_HZ_RANGE, JOINT_ACCEL_DEG_S2_RANGE, JOINT_SPEED_DEG_S_RANGE, MAX_DURATION_S_RANGE,
    MAX_INTRINSICS_UNCERTAINTY, MAX_NEIGHBORS, MAX_NODES, MAX_ROT_SPEED_DEG_S_RANGE,
    MAX_SPEED_M_S_RANGE, ZETA_RANGE,
};
use model::{Reference, Scenario};
use planner::{Roadmap, RoadmapKey, RoadmapParams};
use std::sync::OnceLock;

/// Closed-loop cycles an entry runs on an accepted scenario or reference.
const LOOP_CYCLES: u64 = 5;

/// `v` is in `[lo, hi]`; panics naming `key` otherwise (an accepted input out of its range).
fn within(key: &str, v: f64, (lo, hi): (f64, f64)) {
    assert!(
        (lo..=hi).contains(&v),
        "accepted {key} = {v:e} outside its range [{lo}, {hi}]"
    );
}

struct Quiet;
impl harness::Observer for Quiet {}

/// A few cycles of the daemon's controller on `r` against the scenario's plant: what a daemon
/// does with a reference it accepted.
fn run_briefly(sc: &Scenario, r: &Reference) {
    let Ok(run) = daemon::reference::from_model(r) else {
        return;
    };
    let cfg = control::ControllerConfig::from_scenario(sc);
    let ctrl = control::Controller::new(cfg, sc.robot.clone(), run);
    let Ok(mut plant) = harness::SimPlant::try_new(sc, Vec::new()) else {
        return;
    };
    let opts = harness::LoopOptions {
        max_cycles: LOOP_CYCLES,
        settle_s: None,
    };
    let sum = harness::closed_loop(ctrl, &mut plant, opts, &mut Quiet);
    assert!(sum.cycles <= LOOP_CYCLES);
}

/// A scenario file: parse and check, then the first steps of the plant and the daemon.
pub fn scenario(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let Ok(sc) = Scenario::from_toml_str(text, "fuzz.toml") else {
        return;
    };
    // the stated caps (README, scenario table)
    let p = &sc.planner;
    assert!((1..=MAX_NODES).contains(&p.nodes), "nodes {}", p.nodes);
    for k in [p.neighbors_build, p.neighbors_query] {
        assert!((1..=MAX_NEIGHBORS).contains(&k), "neighbours {k}");
    }
    within("planner.zeta", p.zeta, ZETA_RANGE);
    within(
        "planner.max_speed_m_s",
        p.max_speed_m_s,
        MAX_SPEED_M_S_RANGE,
    );
    within(
        "planner.max_rot_speed_deg_s",
        p.max_rot_speed_deg_s,
        MAX_ROT_SPEED_DEG_S_RANGE,
    );
    within("control.rate_hz", sc.control.rate_hz, CONTROL_RATE_HZ_RANGE);
    within(
        "control.max_duration_s",
        sc.control.max_duration_s,
        MAX_DURATION_S_RANGE,
    );
    // the limits are stored in rad; a relative slack for the conversion
    let deg = |(lo, hi): (f64, f64)| (lo * (1.0 - 1e-12), hi * (1.0 + 1e-12));
    for i in 0..model::N_JOINTS {
        within(
            "robot.max_velocity_deg_s",
            sc.robot.max_velocity[i].to_degrees(),
            deg(JOINT_SPEED_DEG_S_RANGE),
        );
        within(
            "robot.max_acceleration_deg_s2",
            sc.robot.max_acceleration[i].to_degrees(),
            deg(JOINT_ACCEL_DEG_S2_RANGE),
        );
    }
    within(
        "estimate.intrinsics_uncertainty",
        sc.intrinsics_uncertainty,
        (0.0, MAX_INTRINSICS_UNCERTAINTY),
    );
    assert!(
        (4..=8).contains(&sc.target_corners_m.len()),
        "{} target corners",
        sc.target_corners_m.len()
    );
    let k = sc.camera.intrinsics;
    for v in [k.fx, k.fy, k.cx, k.cy, sc.focal_length_m, sc.camera_rate_hz] {
        assert!(v.is_finite(), "accepted camera value {v}");
    }
    // the scenario's own text parses again
    assert!(Scenario::from_toml_str(&sc.text, "fuzz.toml").is_ok());

    // what `plan` computes around the roadmap: its key, the query's input and its goal
    // candidates (homography decomposition, IK, the refined goal); then the daemon and the plant
    let _ = RoadmapKey::compute(
        &sc.robot,
        &sc.scene,
        &RoadmapParams::from_config(&sc.planner),
    );
    if let Ok(input) = planner::inputs::scenario_query(&sc) {
        if planner::query::validate_input(&sc.robot, &input).is_ok() {
            let size = (sc.camera.width_px, sc.camera.height_px);
            let _ =
                planner::query::goal_candidates(&sc.robot, &sc.scene, size, &sc.planner, &input);
            // `vservo plan` itself, on a roadmap of the scenario's own robot and scene kept tiny
            // (PLAN_NODES nodes) so that an input costs milliseconds: the build, the query, the
            // post-processing and the reference (the class of "mutated scenarios panic plan")
            let mut small = sc.clone();
            small.planner.nodes = PLAN_NODES;
            small.planner.neighbors_build = small.planner.neighbors_build.min(PLAN_NODES);
            small.planner.neighbors_query = small.planner.neighbors_query.min(PLAN_NODES);
            small.planner.view_samples = small.planner.view_samples.min(PLAN_VIEW_SAMPLES);
            small.planner.view_rounds = 1;
            let params = RoadmapParams::from_config(&small.planner);
            if let Ok(map) = planner::build(&small.robot, &small.scene, &params, None) {
                if let Ok(plan) =
                    planner::inputs::scenario_planner(&small, &map).plan(&small.name, &input)
                {
                    plan.reference
                        .validate()
                        .expect("a planned reference validates");
                }
            }
        }
    }
    if let Ok(r) = harness::regulation_reference(&sc, &sc.q_goal) {
        run_briefly(&sc, &r);
    }
}

/// The fixed context the roadmap entry reads against: thesis-visibility with
/// [`ROADMAP_NODES`] nodes and [`ROADMAP_NEIGHBORS`] neighbours, the parameters of the seed file
/// (`vservo roadmap build --scenario thesis-visibility --nodes 16 --neighbors 6`).
pub fn roadmap_context() -> &'static (Scenario, RoadmapParams, RoadmapKey) {
    static CTX: OnceLock<(Scenario, RoadmapParams, RoadmapKey)> = OnceLock::new();
    CTX.get_or_init(|| {
        let mut sc = Scenario::resolve("thesis-visibility").expect("built-in scenario");
        sc.planner.nodes = ROADMAP_NODES;
        sc.planner.neighbors_build = ROADMAP_NEIGHBORS;
        let p = RoadmapParams::from_config(&sc.planner);
        let key = RoadmapKey::compute(&sc.robot, &sc.scene, &p);
        (sc, p, key)
    })
}

/// Nodes of the scenario entry's roadmap (its `plan`).
pub const PLAN_NODES: usize = 12;
/// At most this many query-time view samples, in one round, in the scenario entry's `plan` (the
/// sampling is exercised, at a cost of milliseconds).
pub const PLAN_VIEW_SAMPLES: usize = 4;

/// Nodes of the roadmap entry's context.
pub const ROADMAP_NODES: usize = 16;
/// Neighbours of the roadmap entry's context.
pub const ROADMAP_NEIGHBORS: usize = 6;

/// A roadmap file: read as given, then with the key and checksum repaired (so mutations reach
/// the checks after them). A file read is exactly the file written back.
pub fn roadmap(data: &[u8]) {
    use sha2::{Digest, Sha256};
    let (sc, p, key) = roadmap_context();
    let read = |b: &[u8]| {
        if let Ok(map) = Roadmap::from_bytes(b, &sc.robot, &sc.scene, p) {
            assert_eq!(
                map.to_bytes(),
                b,
                "a roadmap read is not the file written back"
            );
            assert_eq!(map.len(), p.nodes);
        }
    };
    read(data);
    const KEY_AT: usize = 12;
    if data.len() >= KEY_AT + 32 + 32 {
        let mut b = data.to_vec();
        b[KEY_AT..KEY_AT + 32].copy_from_slice(&key.0);
        let body = b.len() - 32;
        let sum: [u8; 32] = Sha256::digest(&b[..body]).into();
        b[body..].copy_from_slice(&sum);
        read(&b);
    }
}

/// A reference file: parse and validate; an accepted one serialises back to itself, loads on the
/// daemon's file path and on its shared-memory path with the same id, and runs a few cycles.
pub fn reference(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let Ok(r) = Reference::from_json(text) else {
        return;
    };
    let back = Reference::from_json(&r.to_json()).expect("an accepted reference re-reads");
    assert_eq!(back, r, "a reference does not round-trip through JSON");
    let Ok(run) = daemon::reference::from_model(&r) else {
        return;
    };
    let wire = daemon::reference::to_wire(&r).expect("a loaded reference has a wire form");
    let from_wire = daemon::reference::from_wire(&wire).expect("its wire form loads");
    assert_eq!(
        from_wire.id, run.id,
        "the two loading paths give different ids"
    );
    assert_eq!(from_wire.n, run.n);
    // the daemon's scenario check: its feature count (the built-ins have 4 corners)
    let sc = &roadmap_context().0;
    if run.n == sc.target_corners_m.len() {
        run_briefly(sc, &r);
    }
}

/// An MCAP run log: the tools' reader never panics, every record it returns is within the
/// schema's limits (`runlog::record::MAX_FEATURES`, `MAX_TEXT_BYTES`), and the scenario and
/// reference it stores read as files do.
pub fn mcap(data: &[u8]) {
    use runlog::record::{MAX_FEATURES, MAX_TEXT_BYTES};
    let Ok(log) = runlog::reader::read_log_bytes(data, runlog::reader::Topics::ALL) else {
        return;
    };
    for c in &log.cycles {
        let lens = [
            c.fs.len(),
            c.s_px.len(),
            c.s_star_px.len(),
            c.s_star_dot_px_s.len(),
            c.e_px.len(),
        ];
        assert!(
            lens.iter().all(|n| *n <= MAX_FEATURES),
            "cycle {} over the feature limit: {lens:?}",
            c.cycle
        );
    }
    for e in &log.events {
        assert!(e.detail.len() <= MAX_TEXT_BYTES, "event detail");
    }
    for (_, p) in &log.poses {
        assert!(p.frame_id.len() <= MAX_TEXT_BYTES, "pose frame_id");
    }
    if log.complete {
        assert!(log.truncated.is_none());
    }
    if let Ok(sc) = log.scenario() {
        scenario(sc.text.as_bytes());
    }
    if let Ok(r) = log.reference() {
        reference(r.to_json().as_bytes());
    }
}
