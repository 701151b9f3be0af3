//! In-process closed loop: the pure controller against sim-plant's `Plant` (default servo:
//! 20 Hz, damping 1, velocity feed-forward; 1 kHz camera without latency), no IPC.
//!
//! The reference is not the planner's: it is the straight joint-space line from `q_init` to the
//! goal configuration (the IK branch of the goal pose nearest `q_init`, as a planner that picks
//! the goal by IK would), time-scaled to the planner's default speed limits (0.10 m/s, 30 deg/s)
//! with a smoothstep, its true images splined (`harness::joint_line_reference`, which
//! checks every sample against the field of view).

use control::controller::{CmdMode, Fault, Mode, Projection};
use control::{Controller, ControllerConfig};
use harness::SimPlant;
use harness::{
    joint_line_reference, regulation_reference, run_closed_loop, DaemonStall, RunSummary, Stall,
};
use model::scenario::{Interaction, Law};
use model::{Scenario, Vec5};
use runlog::CycleRecord;
use sim_plant::FaultSpec;

/// The tracking gain of these tests (1/s); see the README's gain design.
const GAIN: f64 = 100.0;

fn visibility(intrinsics_error: f64) -> Scenario {
    let mut sc = Scenario::resolve("thesis-visibility").expect("built-in scenario");
    sc.estimated_intrinsics = sc.camera.intrinsics.scaled(intrinsics_error);
    harness::goal_on_start_branch(&mut sc);
    sc.control.gain = GAIN;
    sc
}

fn run(
    sc: &Scenario,
    reference: &model::Reference,
    cfg_edit: impl FnOnce(&mut ControllerConfig),
    faults: Vec<FaultSpec>,
    max_cycles: u64,
) -> (RunSummary, Vec<CycleRecord>) {
    let mut cfg = ControllerConfig::from_scenario(sc);
    cfg_edit(&mut cfg);
    let rr = daemon::reference::from_model(reference).expect("reference");
    let ctrl = Controller::new(cfg, sc.robot.clone(), rr);
    let mut plant = SimPlant::new(sc, faults);
    run_closed_loop(&ctrl, &mut plant, max_cycles, Some(0.2))
}

/// [`run`] with the plant's messages stalled for `len` ticks from tick `at` ([`Stall`]).
fn run_stalled(
    sc: &Scenario,
    reference: &model::Reference,
    at: u64,
    len: u64,
    max_cycles: u64,
) -> (RunSummary, Vec<CycleRecord>) {
    let cfg = ControllerConfig::from_scenario(sc);
    let rr = daemon::reference::from_model(reference).expect("reference");
    let ctrl = Controller::new(cfg, sc.robot.clone(), rr);
    let mut plant = Stall::new(SimPlant::new(sc, vec![]), at, len);
    run_closed_loop(&ctrl, &mut plant, max_cycles, Some(0.2))
}

fn assert_tracks(intrinsics_error: f64) {
    let sc = visibility(intrinsics_error);
    let r = joint_line_reference(&sc, 0.0).expect("the joint line stays in view");
    let (s, recs) = run(&sc, &r, |_| {}, vec![], 30_000);
    assert_eq!(s.mode, Mode::Converged, "{s:?}");
    assert!(s.max_tracking_error_px <= 2.0, "max tracking error {s:?}");
    assert!(s.final_error_px <= 0.1, "final error {s:?}");
    assert!(s.min_fov_margin_px >= 0.0, "left the image {s:?}");
    // every record saw all four features visible
    assert!(recs.iter().all(|r| r.fs == "vvvv"));
    // converged within 1 s of the end of the reference
    assert!(s.converged_at_s.unwrap() <= r.duration_s + 1.0, "{s:?}");
    // the command never exceeded the speed limits
    let vmax = sc.robot.max_velocity;
    for rec in &recs {
        for i in 0..5 {
            assert!(rec.qdot_cmd[i].abs() <= vmax[i] + 1e-12);
            assert!(rec.q_cmd[i] >= sc.robot.lower[i] && rec.q_cmd[i] <= sc.robot.upper[i]);
        }
    }
}

#[test]
fn tracking_converges_at_0_percent_calibration_error() {
    assert_tracks(0.0);
}

#[test]
fn tracking_converges_at_45_percent_calibration_error() {
    assert_tracks(0.45);
}

#[test]
fn tracking_converges_at_minus_45_percent_calibration_error() {
    assert_tracks(-0.45);
}

#[test]
fn terminal_regulation_reaches_the_desired_image_with_a_biased_d_star() {
    // Sec. 4.3: d* off by 20%: the tracked path ends off the goal; joint-space IBVS regulates
    // the remaining error to convergence.
    let mut sc = visibility(0.0);
    sc.d_star_error = 0.2;
    let r = joint_line_reference(&sc, 0.0).unwrap();
    let (s, recs) = run(&sc, &r, |_| {}, vec![], 30_000);
    assert_eq!(s.mode, Mode::Converged, "{s:?}");
    assert!(s.final_error_px <= 0.1, "{s:?}");
    assert!(recs
        .iter()
        .any(|r| r.law == control::controller::LawUsed::Terminal));
}

fn classical(sc: &mut Scenario, interaction: Interaction, gain: f64) {
    sc.control.law = Law::Classical;
    sc.control.interaction = interaction;
    sc.control.gain = gain;
}

#[test]
fn classical_ibvs_converges_on_a_small_displacement() {
    for interaction in [
        Interaction::Desired,
        Interaction::Current,
        Interaction::Mean,
    ] {
        for projection in [Projection::Image, Projection::Euclidean] {
            let mut sc = visibility(0.0);
            let goal = sc.q_init + Vec5::new(2.0, 3.0, -3.0, 2.0, 5.0).map(f64::to_radians);
            sc.q_goal = goal;
            classical(&mut sc, interaction, 2.0);
            let r = regulation_reference(&sc, &goal).unwrap();
            let (s, recs) = run(
                &sc,
                &r,
                |c| c.strong_projection = projection,
                vec![],
                10_000,
            );
            assert_eq!(
                s.mode,
                Mode::Converged,
                "{interaction:?} {projection:?} {s:?}"
            );
            assert!(s.final_error_px < 0.1);
            // a wrong sign would grow the error: it must fall from the start
            let e0 = recs[0].err_max_px.unwrap();
            let e100 = recs[100].err_max_px.unwrap();
            assert!(e100 < e0, "{interaction:?} {projection:?}: {e0} -> {e100}");
        }
    }
}

#[test]
fn classical_ibvs_fails_on_thesis_visibility() {
    // The thesis's law as printed: Eq. 2.24 with the desired interaction matrix, the twist
    // integrated on SE(3) and the closest reachable pose (Eq. 2.32): the target leaves the image
    // (with `recover` the run would resume once it is back, and converge).
    let mut sc = visibility(0.0);
    classical(&mut sc, Interaction::Desired, 1.0);
    sc.control.recover = false;
    let goal = sc.q_goal;
    let r = regulation_reference(&sc, &goal).unwrap();
    let (s, _) = run(
        &sc,
        &r,
        |c| c.strong_projection = Projection::Euclidean,
        vec![],
        40_000,
    );
    assert_eq!(s.mode, Mode::Fault, "{s:?}");
    assert!(s.min_fov_margin_px < 0.0, "{s:?}");
    // With the current interaction matrix and the image projection it converges on this
    // displacement.
    let mut sc = visibility(0.0);
    classical(&mut sc, Interaction::Current, 1.0);
    let (s, _) = run(&sc, &r, |_| {}, vec![], 40_000);
    assert_eq!(s.mode, Mode::Converged, "{s:?}");
    assert!(s.min_fov_margin_px > 0.0, "{s:?}");
    // It failed only at the full acceleration without the anti-windup (the saturated loop).
    let (s, _) = run(
        &sc,
        &r,
        |c| {
            c.accel_share = 1.0;
            c.windup_rad = f64::INFINITY;
        },
        vec![],
        40_000,
    );
    assert_eq!(s.mode, Mode::Fault, "at the full acceleration: {s:?}");
}

/// A stall of the plant's messages (the daemon sees nothing new for `len` ticks, the arm goes on
/// obeying) at several points of thesis-visibility's path: the run faults on the stale joint
/// state, resumes from the arm's measured motion and converges. At the plant's full acceleration
/// (`accel_share = 1`) and with a resume from rest, a stall of 22 ms at 0.27 s lost the target at
/// gain 100/s. At the default gain.
#[test]
fn a_stalled_plant_is_survived() {
    let mut sc = visibility(0.0);
    sc.control.gain = model::scenario::ControlConfig::default().gain;
    let r = joint_line_reference(&sc, 0.0).unwrap();
    for (at, len) in [(273, 22), (273, 200), (1000, 24), (4000, 25)] {
        let (s, recs) = run_stalled(&sc, &r, at, len, 12_000);
        assert!(
            recs.iter().any(|x| x.fault == Some(Fault::StaleJointState)),
            "stall {at}+{len}: no fault"
        );
        assert_eq!(s.mode, Mode::Converged, "stall {at}+{len}: {s:?}");
        assert!(s.min_fov_margin_px > 0.0, "stall {at}+{len}: {s:?}");
    }
}

/// A descheduled daemon (no cycle for 28-50 ms, the plant keeping the last command) at several
/// points of thesis-visibility's path: the run goes on and converges. Without the anti-windup
/// (`windup_rad`) and with the reference clock following the uncapped `dt`, 4 of these 5 lost
/// the target at gain 100/s. At the default gain.
#[test]
fn a_stalled_daemon_is_survived() {
    let mut sc = visibility(0.0);
    sc.control.gain = model::scenario::ControlConfig::default().gain;
    let r = joint_line_reference(&sc, 0.0).unwrap();
    let cfg = ControllerConfig::from_scenario(&sc);
    let rr = daemon::reference::from_model(&r).expect("reference");
    let ctrl = Controller::new(cfg, sc.robot.clone(), rr);
    for (at, len) in [(273, 28), (1000, 28), (3000, 28), (5000, 50)] {
        let mut plant = DaemonStall::new(SimPlant::new(&sc, vec![]), at, len);
        let (s, recs) = run_closed_loop(&ctrl, &mut plant, 12_000, Some(0.2));
        // the cycle after the gap saw it whole
        assert!(
            recs.iter().any(|x| x.dt_s > 0.9e-3 * len as f64),
            "stall {at}+{len}: no long cycle"
        );
        assert_eq!(s.mode, Mode::Converged, "stall {at}+{len}: {s:?}");
        assert!(s.min_fov_margin_px > 0.0, "stall {at}+{len}: {s:?}");
    }
}

/// Runs thesis-visibility with a fault at 2 s; returns the records.
fn with_fault(f: FaultSpec, recover: bool) -> (RunSummary, Vec<CycleRecord>) {
    let mut sc = visibility(0.0);
    sc.control.recover = recover;
    let r = joint_line_reference(&sc, 0.0).unwrap();
    run(&sc, &r, |_| {}, vec![f], 12_000)
}

fn first_fault(recs: &[CycleRecord]) -> &CycleRecord {
    recs.iter()
        .find(|r| r.mode == Mode::Fault)
        .expect("a fault")
}

#[test]
fn frozen_camera_is_stale_within_the_bound_and_holds() {
    let (s, recs) = with_fault(FaultSpec::freeze_camera(2.0, 100), true);
    let f = first_fault(&recs);
    assert_eq!(f.fault, Some(Fault::StaleFeatures));
    // stale once the frame is older than max(3 periods, 20 ms) = 20 ms: the first tick after
    assert!(f.age_s > 0.020 && f.age_s < 0.0215, "age {}", f.age_s);
    assert!(f.tick <= 2000 + 22, "fault at tick {}", f.tick);
    let held: Vec<_> = recs.iter().filter(|r| r.mode == Mode::Fault).collect();
    assert!(held.iter().all(|r| r.cmd == CmdMode::Hold));
    // the held setpoint does not move
    assert!(held.windows(2).all(|w| w[0].q_cmd == w[1].q_cmd));
    // it recovered and still converged
    assert_eq!(s.mode, Mode::Converged, "{s:?}");
}

#[test]
fn dropped_features_are_lost_within_the_bound_and_hold() {
    let (s, recs) = with_fault(FaultSpec::drop_features(2.0, 100), true);
    let f = first_fault(&recs);
    assert_eq!(f.fault, Some(Fault::LostFeatures));
    assert!(
        f.tick > 2000 && f.tick <= 2000 + 21,
        "fault at tick {}",
        f.tick
    );
    assert!(recs
        .iter()
        .filter(|r| r.mode == Mode::Fault)
        .all(|r| r.cmd == CmdMode::Hold));
    assert_eq!(s.mode, Mode::Converged, "{s:?}");
}

#[test]
fn nan_features_fault_at_once_and_hold_without_recovery() {
    let (s, recs) = with_fault(FaultSpec::nan_features(2.0, 50), false);
    let f = first_fault(&recs);
    assert_eq!(f.fault, Some(Fault::NanFeatures));
    assert!(f.tick >= 2000 && f.tick <= 2001, "fault at tick {}", f.tick);
    // no recovery: it stays in FAULT, holding, after the NaNs are gone
    assert_eq!(s.mode, Mode::Fault);
    let last = recs.last().unwrap();
    assert_eq!(last.cmd, CmdMode::Hold);
    assert!(last.tick > 2100);
}

/// The planner's own reference (a 3000-node roadmap, the planner's defaults otherwise).
fn planned(intrinsics_error: f64) -> (Scenario, model::Reference) {
    let mut sc = Scenario::resolve("thesis-visibility").unwrap();
    sc.estimated_intrinsics = sc.camera.intrinsics.scaled(intrinsics_error);
    sc.planner.nodes = 3000;
    sc.control.gain = GAIN;
    let map = planner::build(
        &sc.robot,
        &sc.scene,
        &planner::RoadmapParams::from_config(&sc.planner),
        None,
    )
    .expect("roadmap");
    let input = planner::inputs::scenario_query(&sc).expect("images");
    let plan = planner::inputs::scenario_planner(&sc, &map)
        .plan(&sc.name, &input)
        .expect("a plan");
    (sc, plan.reference)
}

/// With 45 % calibration error the planner finds no path on a 3000-node roadmap (goal not
/// connectable), so 45 % is covered by the joint-line reference above.
#[test]
fn the_planners_reference_is_tracked() {
    let (sc, r) = planned(0.0);
    let (s, _) = run(&sc, &r, |_| {}, vec![], 60_000);
    eprintln!("planned: {s:?} (reference {:.2} s)", r.duration_s);
    assert_eq!(s.mode, Mode::Converged, "{s:?}");
    assert!(s.max_tracking_error_px <= 2.0, "{s:?}");
    assert!(s.final_error_px <= 0.1, "{s:?}");
    assert!(s.min_fov_margin_px >= 0.0, "{s:?}");
}

/// A recoverable fault that never clears (the features gone for good, `recover` on) still ends
/// at the scenario's time-out: the fault becomes a latched `timeout`, so a daemon run with
/// `--exit-after-run` ends instead of holding for ever.
#[test]
fn a_fault_that_never_clears_times_out() {
    let mut sc = visibility(0.0);
    sc.control.max_duration_s = 3.0;
    let r = joint_line_reference(&sc, 0.0).unwrap();
    let (s, recs) = run(
        &sc,
        &r,
        |_| {},
        vec![FaultSpec::drop_features(1.0, 1_000_000)],
        5_000,
    );
    assert_eq!(s.mode, Mode::Fault, "{s:?}");
    let last = recs.last().unwrap();
    assert_eq!(last.fault, Some(Fault::Timeout));
    let first_timeout = recs
        .iter()
        .find(|r| r.fault == Some(Fault::Timeout))
        .unwrap();
    assert!(
        (first_timeout.t_s - 3.0).abs() < 0.01,
        "{}",
        first_timeout.t_s
    );
    // held from the first fault on
    assert!(recs
        .iter()
        .filter(|r| r.t_s > 1.1)
        .all(|r| r.cmd == CmdMode::Hold));
}
