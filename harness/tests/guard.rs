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

/// `../shared/cases/case-collision-40.toml` with the reference the planner made for it before the
/// planner had margins: at 40 % intrinsics error the tracking error grew from 3 to 13 px in 0.4 s
/// and the plant latched a collision at 3.9 s.
#[test]
fn the_guard_stops_case_collision_40_before_the_camera_meets_the_upper_arm() {
    let sc = Scenario::load(&data("case-collision-40.toml")).expect("scenario");
    let text =
        std::fs::read_to_string(data("case-collision-40.reference.json")).expect("reference");
    let reference = model::Reference::from_json(&text).expect("reference json");
    let rr = daemon::reference::from_model(&reference).expect("reference");
    let cfg = ControllerConfig::from_scenario(&sc);
    let margin = cfg.control.min_clearance_m;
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

    assert_eq!(sum.mode, Mode::Fault);
    assert_eq!(watch.fault, Some(Fault::WouldCollide));
    assert_eq!(
        plant.out.counters.collisions, 0,
        "the plant saw no collision"
    );
    assert!(
        watch.min_clearance_m >= margin,
        "true clearance {:.4} m under the margin {margin} m",
        watch.min_clearance_m
    );
    let fault = watch
        .events
        .iter()
        .find(|e| e.event == EventKind::Fault)
        .expect("a fault event");
    assert!(
        fault
            .detail
            .starts_with("would_collide: camera vs link 0, clearance "),
        "{}",
        fault.detail
    );
}
