//! Unit behaviour of the pure controller: measured dt, no bursts, limits, staleness, recovery, and
//! its reference.

use control::controller::{
    limited, CmdMode, Fault, FeatState, FeatureFrame, Inputs, JointInput, Mode,
};
use control::{Controller, ControllerConfig};
use harness::{joint_line_reference, regulation_reference};
use model::Scenario;

fn setup(gain: f64) -> (Scenario, Controller, model::Reference) {
    setup_with(|sc| sc.control.gain = gain)
}

/// thesis-visibility on its start's elbow branch, changed by `edit`, with a joint-line reference.
fn setup_with(edit: impl FnOnce(&mut Scenario)) -> (Scenario, Controller, model::Reference) {
    let mut sc = Scenario::resolve("thesis-visibility").unwrap();
    harness::goal_on_start_branch(&mut sc);
    edit(&mut sc);
    let r = joint_line_reference(&sc, 0.0).unwrap();
    let ctrl = Controller::new(
        ControllerConfig::from_scenario(&sc),
        sc.robot.clone(),
        control::RunReference::from_file(&r, 0).unwrap(),
    );
    (sc, ctrl, r)
}

/// Inputs at `now` with the joints at `q` and the features exactly on `s*(t_ref)`.
fn on_reference(ctrl: &Controller, now: f64, t_ref: f64, q: [f64; 5]) -> Inputs {
    let sp = ctrl.reference.spline.as_ref().unwrap();
    let v = sp.value(t_ref);
    let mut f = FeatureFrame {
        frame: (now * 1000.0) as u64,
        capture_s: now,
        received_s: now,
        n: 4,
        ..FeatureFrame::default()
    };
    for j in 0..4 {
        f.px[j] = [v[2 * j], v[2 * j + 1]];
        f.state[j] = FeatState::Visible;
    }
    Inputs {
        now_s: now,
        joints: Some(JointInput {
            time_s: now,
            q,
            qdot: [0.0; 5],
        }),
        features: Some(f),
        ..Inputs::default()
    }
}

fn step_norm(a: &[f64; 5], b: &[f64; 5]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).powi(2))
        .sum::<f64>()
        .sqrt()
}

#[test]
fn a_late_cycle_integrates_the_measured_dt_and_a_stall_never_bursts() {
    let (sc, ctrl, _) = setup(100.0);
    let q0: [f64; 5] = sc.q_init.into();
    let mut st = ctrl.start(q0);
    // run 2 s on the reference so the feed-forward is well under way
    let mut now = 0.0;
    let mut last = q0;
    let mut prev_step = 0.0;
    for _ in 0..2000 {
        now += 0.001;
        let o = ctrl.update(&on_reference(&ctrl, now, st.t_ref_s + 0.001, last), &mut st);
        prev_step = step_norm(&o.command.q, &last);
        last = o.command.q;
    }
    assert!(prev_step > 0.0);
    // a cycle 4 ms late: 5 ms pass; the step is 5 times a normal one
    now += 0.005;
    let o = ctrl.update(&on_reference(&ctrl, now, st.t_ref_s + 0.005, last), &mut st);
    let late_step = step_norm(&o.command.q, &last);
    assert!((o.dt_s - 0.005).abs() < 1e-9);
    let ratio = late_step / prev_step;
    assert!(
        (ratio - 5.0).abs() < 0.5,
        "late step / normal step = {ratio}"
    );
    assert_eq!(o.limited & limited::DT_CAPPED, 0);
    last = o.command.q;
    // a 1 s stall: dt is capped at max_dt (10 ms), no burst
    now += 1.0;
    let o = ctrl.update(&on_reference(&ctrl, now, st.t_ref_s + 1.0, last), &mut st);
    assert!(o.limited & limited::DT_CAPPED != 0);
    assert!((o.dt_s - ctrl.cfg.max_dt_s).abs() < 1e-12);
    assert!((o.dt_meas_s - 1.0).abs() < 1e-9);
    for (i, (q, l)) in o.command.q.iter().zip(&last).enumerate() {
        assert!((q - l).abs() <= sc.robot.max_velocity[i] * ctrl.cfg.max_dt_s + 1e-12);
    }
}

#[test]
fn no_command_exceeds_the_speed_or_position_limits() {
    // classical IBVS with an absurd gain from far away
    let mut sc = Scenario::resolve("thesis-visibility").unwrap();
    sc.control.law = model::scenario::Law::Classical;
    sc.control.gain = 1e4;
    let goal = sc.q_goal;
    let r = regulation_reference(&sc, &goal).unwrap();
    let ctrl = Controller::new(
        ControllerConfig::from_scenario(&sc),
        sc.robot.clone(),
        control::RunReference::from_file(&r, 0).unwrap(),
    );
    let mut plant = harness::IdealPlant::new(&sc);
    let (_, recs) = harness::run_closed_loop(&ctrl, &mut plant, 3000, Some(0.001));
    let mut limited_seen = false;
    for rec in &recs {
        for i in 0..5 {
            assert!(
                rec.qdot_cmd[i].abs() <= sc.robot.max_velocity[i] + 1e-9,
                "{rec:?}"
            );
            assert!(rec.q_cmd[i] >= sc.robot.lower[i] && rec.q_cmd[i] <= sc.robot.upper[i]);
        }
        limited_seen |= rec.limited & limited::VELOCITY != 0;
    }
    let modes: std::collections::BTreeSet<String> = recs
        .iter()
        .map(|r| format!("{:?}/{:?}/{}", r.mode, r.fault, r.limited))
        .collect();
    assert!(
        limited_seen,
        "the speed limit must have been reached: {modes:?}"
    );
}

#[test]
fn staleness_follows_the_camera_period() {
    let (sc, ctrl, _) = setup(30.0);
    let q0: [f64; 5] = sc.q_init.into();
    // 1 kHz camera: stale after max(3 ms, 20 ms) = 20 ms
    let mut st = ctrl.start(q0);
    let mut inp = on_reference(&ctrl, 1.0, 0.0, q0);
    inp.features.as_mut().unwrap().capture_s = 1.0 - 0.019;
    let o = ctrl.update(&inp, &mut st);
    assert_ne!(o.mode, Mode::Fault);
    inp.now_s = 1.001;
    inp.joints.as_mut().unwrap().time_s = 1.001;
    inp.features.as_mut().unwrap().capture_s = 1.001 - 0.021;
    let o = ctrl.update(&inp, &mut st);
    assert_eq!((o.mode, o.fault), (Mode::Fault, Some(Fault::StaleFeatures)));
    assert_eq!(o.command.mode, CmdMode::Hold);
    // a 15 frames/s camera: 3 periods = 200 ms
    let mut sc15 = sc.clone();
    sc15.camera_rate_hz = 15.0;
    let ctrl15 = Controller::new(
        ControllerConfig::from_scenario(&sc15),
        sc15.robot.clone(),
        ctrl.reference.clone(),
    );
    let mut st = ctrl15.start(q0);
    let mut inp = on_reference(&ctrl15, 1.0, 0.0, q0);
    inp.features.as_mut().unwrap().capture_s = 1.0 - 0.150;
    assert_ne!(ctrl15.update(&inp, &mut st).mode, Mode::Fault);
    inp.now_s = 1.001;
    inp.joints.as_mut().unwrap().time_s = 1.001;
    inp.features.as_mut().unwrap().capture_s = 1.001 - 0.201;
    assert_eq!(
        ctrl15.update(&inp, &mut st).fault,
        Some(Fault::StaleFeatures)
    );
}

#[test]
fn nan_joints_fault_and_the_run_resumes_when_valid() {
    let (sc, ctrl, _) = setup(30.0);
    let q0: [f64; 5] = sc.q_init.into();
    let mut st = ctrl.start(q0);
    let mut inp = on_reference(&ctrl, 0.001, 0.001, q0);
    assert_eq!(ctrl.update(&inp, &mut st).mode, Mode::Tracking);
    inp.now_s = 0.002;
    inp.joints = Some(JointInput {
        time_s: 0.002,
        q: [f64::NAN; 5],
        qdot: [0.0; 5],
    });
    let o = ctrl.update(&inp, &mut st);
    assert_eq!((o.mode, o.fault), (Mode::Fault, Some(Fault::NanJointState)));
    assert_eq!(o.command.mode, CmdMode::Hold);
    assert!(o.command.q.iter().all(|v| v.is_finite()));
    let t_ref = st.t_ref_s;
    let inp = on_reference(&ctrl, 0.003, t_ref, q0);
    let o = ctrl.update(&inp, &mut st);
    assert_eq!(o.mode, Mode::Tracking, "recovered");
    assert_eq!(o.command.mode, CmdMode::Track);
    assert!(o.fault.is_none());
}

#[test]
fn a_failed_svd_faults_as_numerical_and_sends_no_command() {
    // a reference past its validation (d* = 1e-308: the depths 1/Z overflow, so the interaction
    // matrix holds infinities); this hung nalgebra's uncapped SVD before
    let (sc, mut ctrl, _) = setup(30.0);
    ctrl.reference.d_star_m = 1e-308;
    let q0: [f64; 5] = sc.q_init.into();
    let mut st = ctrl.start(q0);
    let inp = on_reference(&ctrl, 0.001, 0.001, q0);
    let o = ctrl.update(&inp, &mut st);
    assert_eq!((o.mode, o.fault), (Mode::Fault, Some(Fault::Numerical)));
    assert_eq!(o.command.mode, CmdMode::Hold);
    assert!(o.command.q.iter().all(|v| v.is_finite()));
}

/// The command after 500 cycles on the reference and one more whose frame puts feature 0
/// `spike` px off in u, with `[control] error_filter_s = tau`.
fn command_after_a_spike(tau: f64, spike: f64) -> [f64; 5] {
    let (sc, ctrl, _) = setup_with(|sc| sc.control.error_filter_s = tau);
    let mut q: [f64; 5] = sc.q_init.into();
    let mut st = ctrl.start(q);
    let mut now = 0.0;
    for k in 0..=500 {
        now += 0.001;
        let mut inp = on_reference(&ctrl, now, st.t_ref_s + 0.001, q);
        if k == 500 {
            inp.features.as_mut().unwrap().px[0][0] += spike;
        }
        let o = ctrl.update(&inp, &mut st);
        assert_eq!(o.mode, Mode::Tracking, "cycle {k}");
        q = o.command.q;
    }
    q
}

#[test]
fn the_law_acts_on_the_error_low_passed_by_error_filter_s() {
    // A one-frame error moves the command by a sixth as much through a 5 ms filter at 1 ms
    // cycles (dt / (tau + dt)) as unfiltered; the spike is small enough for no limit to act.
    let spike = 1e-3;
    let moved = |tau: f64| {
        step_norm(
            &command_after_a_spike(tau, spike),
            &command_after_a_spike(tau, 0.0),
        )
    };
    let (raw, filtered) = (moved(0.0), moved(0.005));
    assert!(raw > 0.0, "the spike must move the command");
    let ratio = filtered / raw;
    assert!(
        (ratio - 1.0 / 6.0).abs() < 0.01,
        "filtered / raw = {ratio} ({filtered:e} / {raw:e}), expected 1/6"
    );
}
