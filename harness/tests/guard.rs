//! The execution guard in the one per-cycle step, against sim-plant's plant: a run whose
//! tracking leads the arm toward a collision is stopped before it, with a reason that names the
//! bodies, and the arm's true clearance never falls under the guard's margin.

use control::controller::{Fault, Mode};
use control::{Controller, ControllerConfig};
use harness::{closed_loop, LoopOptions, Observer, SimPlant};
use model::{Scenario, Vec5};
use runlog::{EventKind, EventRecord, Step};
use std::path::Path;

/// Tracks the smallest true clearance of the plant's arm and the events.
struct Watch<'a> {
    sc: &'a Scenario,
    min_clearance_m: f64,
    events: Vec<EventRecord>,
    fault: Option<Fault>,
}

impl Observer for Watch<'_> {
    fn event(&mut self, e: &EventRecord) {
        self.events.push(e.clone());
    }
    fn step(&mut self, step: &Step, q_true: &Vec5) {
        self.fault = step.out.fault;
        let c = self.sc.scene.clearance(&self.sc.robot, q_true);
        self.min_clearance_m = self.min_clearance_m.min(c);
    }
}

fn data(name: &str) -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(name)
}

/// What a guarded closed-loop run of a stored scene and reference showed.
struct Guarded {
    mode: Mode,
    fault: Option<Fault>,
    plant_collisions: u64,
    min_clearance_m: f64,
    margin_m: f64,
    fault_detail: String,
}

/// Runs `tests/data/<name>.toml` with `<name>.reference.json` against sim-plant's plant.
fn run_guarded(name: &str) -> Guarded {
    let sc = Scenario::load(&data(&format!("{name}.toml"))).expect("scenario");
    let text = std::fs::read_to_string(data(&format!("{name}.reference.json"))).expect("reference");
    let reference = model::Reference::from_json(&text).expect("reference json");
    let rr = daemon::reference::from_model(&reference).expect("reference");
    let cfg = ControllerConfig::from_scenario(&sc);
    let margin_m = cfg.control.min_clearance_m;
    let ctrl = Controller::new(cfg, sc.robot.clone(), rr);
    let mut plant = SimPlant::new(&sc, vec![]);
    let mut watch = Watch {
        sc: &sc,
        min_clearance_m: f64::INFINITY,
        events: vec![],
        fault: None,
    };
    let opts = LoopOptions {
        max_cycles: 12_000,
        settle_s: Some(0.5),
    };
    let sum = closed_loop(ctrl, &mut plant, opts, &mut watch);
    let fault_detail = watch
        .events
        .iter()
        .find(|e| e.event == EventKind::Fault)
        .map(|e| e.detail.clone())
        .unwrap_or_default();
    Guarded {
        mode: sum.mode,
        fault: watch.fault,
        plant_collisions: plant.out.counters.collisions,
        min_clearance_m: watch.min_clearance_m,
        margin_m,
        fault_detail,
    }
}

/// The guard stopped the run with `would_collide`, before the plant saw a collision and with the
/// arm's true clearance above the margin.
fn assert_stopped_in_time(g: &Guarded) {
    assert_eq!(g.mode, Mode::Fault);
    assert_eq!(g.fault, Some(Fault::WouldCollide));
    assert_kept_the_margin(g);
}

/// The plant saw no collision and the arm's true clearance stayed above the guard's margin.
fn assert_kept_the_margin(g: &Guarded) {
    assert_eq!(g.plant_collisions, 0, "the plant saw no collision");
    assert!(
        g.min_clearance_m >= g.margin_m,
        "true clearance {:.4} m under the margin {} m",
        g.min_clearance_m,
        g.margin_m
    );
}

/// `../shared/cases/case-collision-40.toml` with the reference the planner made for it before the
/// planner had margins: at 40 % intrinsics error the tracking error grew from 3 to 13 px in 0.4 s
/// and the plant latched a collision at 3.9 s.
#[test]
fn the_guard_stops_case_collision_40_before_the_camera_meets_the_upper_arm() {
    let g = run_guarded("case-collision-40");
    assert_stopped_in_time(&g);
    assert!(
        g.fault_detail
            .starts_with("would_collide: camera vs link 0, clearance "),
        "{}",
        g.fault_detail
    );
}

/// A random occlusion scene (`eval --random --seed 1001`, scene 4) at 40 % intrinsics error,
/// planned with the estimate: the tracked image pulls the arm off the planned joint path (up to
/// 25 px of tracking error). The arm never comes within the guard's margin of a body and the
/// plant sees no collision (measured: 35.7 mm at the least); the run stops when a feature leaves
/// the image. (With 8 clearance queries per check the guard stopped it earlier, on "camera vs
/// link 0, clearance 5.0 mm (margin 5.0 mm)": a braking box it could not certify, not a body
/// nearing another.)
#[test]
fn a_random_scene_whose_tracking_pulls_the_arm_off_its_path_never_comes_within_the_margin() {
    let g = run_guarded("guard-obstacle-40");
    assert_eq!(g.mode, Mode::Fault);
    assert_eq!(g.fault, Some(Fault::FeatureOutside), "{}", g.fault_detail);
    assert_kept_the_margin(&g);
}

/// A random visibility scene (`eval --random --seed 1001`, scene 61) at 20 % intrinsics error,
/// planned with the estimate: the tracking leads the camera toward the arm's first link, and the
/// guard stops it (with [`control::guard::MAX_CLEARANCE_QUERIES`] queries a check), the arm's
/// true clearance 6.8 mm at the least against the margin's 5 mm.
#[test]
fn the_guard_stops_a_random_scene_whose_tracking_leads_the_camera_toward_the_arm() {
    let g = run_guarded("guard-link-20");
    assert_stopped_in_time(&g);
    // measured: "would_collide: camera vs link 0, clearance 4.9 mm (margin 5.0 mm)"
    assert!(
        g.fault_detail
            .starts_with("would_collide: camera vs link 0, clearance "),
        "{}",
        g.fault_detail
    );
}
