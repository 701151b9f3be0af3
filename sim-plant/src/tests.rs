//! In-process tests of the pure plant.

use crate::params::FaultSpec;
use crate::plant::{Command, Outputs, Plant};
use crate::PlantParams;
use ipc_schema::{plant_flags, FaultCode, FeatureState, PlantState};
use model::scene::{Contact, Obstacle, Scene};
use model::{Scenario, Vec5};
use nalgebra::{Point3, UnitQuaternion, Vector3};

const DT: f64 = 1e-3;

fn visibility() -> Scenario {
    Scenario::resolve("thesis-visibility").expect("built-in scenario")
}

/// The visibility scenario without floor or obstacles, no quantisation: a bare servo test bed.
fn bare() -> PlantParams {
    let mut p = PlantParams::from_scenario(&visibility());
    p.scene = Scene::new(vec![], None);
    p.encoder_counts_per_rev = 0.0;
    p
}

fn track(q: Vec5, qdot: Vec5) -> Command {
    Command::Track { q, qdot }
}

fn hold_still(p: &mut Plant, q: Vec5, ticks: usize) -> Outputs {
    let mut o = p.outputs();
    for _ in 0..ticks {
        o = p.step(Some(&track(q, Vec5::zeros())), DT);
    }
    o
}

#[test]
fn tick_zero_is_at_rest_with_frame_zero() {
    let sc = visibility();
    let p = Plant::new(PlantParams::from_scenario(&sc)).unwrap();
    let o = p.outputs();
    assert_eq!(o.tick, 0);
    assert_eq!(o.time_ns, 0);
    assert_eq!(o.state, PlantState::Waiting);
    assert_ne!(o.flags & plant_flags::WAITING, 0);
    assert!((o.q - sc.q_init).amax() <= std::f64::consts::PI / 1_048_576.0 + 1e-15);
    let f = o.frame.expect("frame 0");
    assert_eq!((f.frame, f.capture_ns, f.n), (0, 0, 4));
    for (j, (px, _)) in sc.true_image(&sc.q_init).iter().enumerate() {
        let px = px.unwrap();
        assert_eq!(f.features[j].state(), FeatureState::Visible);
        assert!((f.features[j].u - px.x).abs() < 1e-9 && (f.features[j].v - px.y).abs() < 1e-9);
    }
}

#[test]
fn small_step_follows_the_critically_damped_response() {
    let p0 = bare();
    let wn = std::f64::consts::TAU * p0.servo_bandwidth_hz;
    let mut p = Plant::new(p0.clone()).unwrap();
    let step = 1e-3; // small enough to stay clear of the acceleration limit
    let mut q = p0.q_init;
    q[3] += step;
    let mut max = f64::MIN;
    for k in 1..=300 {
        let o = p.step(Some(&track(q, Vec5::zeros())), DT);
        let y = (o.q_true[3] - p0.q_init[3]) / step;
        max = max.max(y);
        let t = k as f64 * DT;
        // y(t) = 1 - (1 + wn t) exp(-wn t) (zeta = 1)
        let want = 1.0 - (1.0 + wn * t) * (-wn * t).exp();
        assert!((y - want).abs() < 0.01, "t = {t}: {y} vs {want}");
        // the other joints do not move
        assert!((o.q_true[0] - p0.q_init[0]).abs() < 1e-15);
    }
    assert!(max < 1.0 + 1e-3, "overshoot {max}");
}

#[test]
fn velocity_feed_forward_removes_the_ramp_lag() {
    let run = |ff: bool| {
        let p0 = bare();
        let mut p = Plant::new(p0.clone()).unwrap();
        let v = 0.2;
        let mut err = 0.0;
        for k in 1..=600 {
            let t = k as f64 * DT;
            let mut q = p0.q_init;
            q[0] += v * t;
            let mut qd = Vec5::zeros();
            if ff {
                qd[0] = v;
            }
            let o = p.step(Some(&track(q, qd)), DT);
            if k > 400 {
                err = f64::max(err, (q[0] - o.q_true[0]).abs());
            }
        }
        err
    };
    let (with, without) = (run(true), run(false));
    // without feed-forward the lag is 2 zeta v / wn = 3.2 mrad; with it, the zero-order hold's
    // one tick (0.2 mrad)
    assert!(without > 2.5e-3, "{without}");
    assert!(with < 0.3e-3, "{with}");
}

#[test]
fn a_large_step_respects_speed_and_acceleration_limits() {
    let p0 = bare();
    let mut p = Plant::new(p0.clone()).unwrap();
    let mut q = p0.q_init;
    q[0] -= 3.0;
    q[4] -= 1.5;
    let vmax = p0.robot.max_velocity;
    let amax = p0.robot.max_acceleration;
    let mut prev = Vec5::zeros();
    let mut peak = Vec5::zeros();
    let mut peak_acc = 0.0_f64;
    let mut over = 0.0_f64;
    for _ in 0..3000 {
        let o = p.step(Some(&track(q, Vec5::zeros())), DT);
        for i in 0..5 {
            assert!(o.qdot_true[i].abs() <= vmax[i] + 1e-12);
            assert!(((o.qdot_true[i] - prev[i]) / DT).abs() <= amax[i] * (1.0 + 1e-9) + 1e-9);
            peak[i] = peak[i].max(o.qdot_true[i].abs());
        }
        peak_acc = peak_acc.max(((o.qdot_true[0] - prev[0]) / DT).abs());
        // the braking curve: (almost) no overshoot past the (lower) targets
        over = over.max(q[0] - o.q_true[0]).max(q[4] - o.q_true[4]);
        prev = o.qdot_true;
    }
    // the limits were reached (the test bites) and the arm arrived
    assert!(peak[0] > 0.999 * vmax[0], "{}", peak[0]);
    assert!(peak_acc > 0.99 * amax[0], "{peak_acc}");
    // the velocity loop trails the braking curve a little: well under 0.2 % of the 1.5 rad move,
    // where a saturated PD would overshoot by tenths of a radian
    assert!(over < 3e-3, "overshoot {over}");
    let e = (p.outputs().q_true - q).amax();
    assert!(e < 1e-4, "{e}");
}

#[test]
fn hard_stops_hold_the_joint_at_its_limit() {
    let p0 = bare();
    let upper = p0.robot.upper[3];
    let mut p = Plant::new(p0.clone()).unwrap();
    let mut q = p0.q_init;
    q[3] = upper;
    let mut qd = Vec5::zeros();
    qd[3] = p0.robot.max_velocity[3]; // valid, and it drives the servo into the stop
    let mut hit = false;
    for _ in 0..2000 {
        let o = p.step(Some(&track(q, qd)), DT);
        assert!(o.q_true[3] <= upper);
        if o.at_stop & (1 << 3) != 0 {
            hit = true;
            assert_ne!(o.flags & plant_flags::AT_STOP, 0);
            assert!(o.qdot_true[3] <= 0.0);
        }
    }
    assert!(hit, "the joint never reached its stop");
}

#[test]
fn encoders_are_quantised() {
    let mut p0 = bare();
    p0.encoder_counts_per_rev = 4096.0;
    let r = std::f64::consts::TAU / 4096.0;
    let mut p = Plant::new(p0.clone()).unwrap();
    let mut q = p0.q_init;
    q[1] += 0.05;
    let mut distinct = std::collections::BTreeSet::new();
    for _ in 0..300 {
        let o = p.step(Some(&track(q, Vec5::zeros())), DT);
        for i in 0..5 {
            let counts = o.q[i] / r;
            assert!((counts - counts.round()).abs() < 1e-6);
            assert!((o.q[i] - o.q_true[i]).abs() <= r / 2.0 + 1e-12);
        }
        // the velocity is the encoder difference
        distinct.insert((o.qdot[1] * DT / r).round() as i64);
    }
    assert!(distinct.len() > 1);
}

#[test]
fn ideal_camera_sees_the_pose_of_each_tick() {
    let sc = visibility();
    let mut p = Plant::new(bare()).unwrap();
    let mut q = sc.q_init;
    q[0] += 0.02;
    for k in 1..=50u64 {
        let o = p.step(Some(&track(q, Vec5::zeros())), DT);
        let f = o.frame.unwrap();
        assert_eq!(f.frame, k);
        assert_eq!(f.capture_ns, o.time_ns);
        let img = sc.true_image(&o.q_true);
        for (j, (px, _)) in img.iter().enumerate() {
            let px = px.unwrap();
            assert!((f.features[j].u - px.x).abs() < 1e-9, "tick {k}");
            assert!((f.features[j].v - px.y).abs() < 1e-9);
        }
    }
}

#[test]
fn slow_camera_has_rate_and_latency() {
    let sc = visibility();
    let mut p0 = bare();
    p0.camera_rate_hz = 15.0;
    p0.camera_latency_frames = 1;
    let period = (1e9_f64 / 15.0).round() as u64;
    let mut p = Plant::new(p0).unwrap();
    let mut q = sc.q_init;
    q[0] += 0.3;
    let mut frames = std::collections::BTreeMap::new();
    for _ in 0..1000 {
        let o = p.step(Some(&track(q, Vec5::zeros())), DT);
        let f = o.frame.unwrap();
        frames.entry(f.frame).or_insert((o.time_ns, f.capture_ns));
        if f.frame > 0 {
            let age = o.time_ns - f.capture_ns;
            // delivered one period after exposure, replaced one period later
            assert!(age + TICK >= period && age < 2 * period + TICK, "age {age}");
        }
    }
    // ~15 frames in the second; frame k exposed near k periods, delivered near k+1
    assert!((13..=15).contains(&(frames.len() - 1)), "{}", frames.len());
    for (k, (delivered, capture)) in frames.iter().skip(1) {
        assert!(capture.abs_diff(k * period) <= TICK);
        assert!(delivered.abs_diff((k + 1) * period) <= TICK);
    }
}

const TICK: u64 = 1_000_000;

fn run_noisy(seed: u64, ticks: usize) -> Vec<Outputs> {
    let sc = visibility();
    let mut p0 = PlantParams::from_scenario(&sc);
    p0.camera_noise_px = 0.5;
    p0.encoder_counts_per_rev = 8192.0;
    p0.seed = seed;
    let mut p = Plant::new(p0).unwrap();
    let mut q = sc.q_init;
    (0..ticks)
        .map(|k| {
            q[4] = sc.q_init[4] + 0.3 * (k as f64 * DT).sin();
            p.step(Some(&track(q, Vec5::zeros())), DT)
        })
        .collect()
}

#[test]
fn pixel_noise_is_gaussian_and_seeded() {
    let a = run_noisy(7, 2000);
    let (mut s, mut s2, mut n) = (0.0, 0.0, 0.0);
    for o in &a {
        let f = o.frame.unwrap();
        for j in 0..4 {
            for e in [
                f.features[j].u - f.truth[j].u,
                f.features[j].v - f.truth[j].v,
            ] {
                s += e;
                s2 += e * e;
                n += 1.0;
            }
        }
    }
    let mean = s / n;
    let std = (s2 / n - mean * mean).sqrt();
    assert!(mean.abs() < 0.03, "{mean}");
    assert!((std - 0.5).abs() < 0.03, "{std}");
    // bit-for-bit reproducible with one seed, different with another
    assert_eq!(a, run_noisy(7, 2000));
    assert_ne!(a, run_noisy(8, 2000));
}

#[test]
fn occluded_outside_and_behind_are_flagged() {
    let sc = visibility();
    let mut p0 = PlantParams::from_scenario(&sc);
    let eye = Point3::from(sc.robot.fk(&sc.q_init).translation.vector);
    let c0 = sc.target_corners_m[0];
    let mid = Point3::from((eye.coords + c0.coords) / 2.0);
    p0.scene = Scene::new(
        vec![Obstacle::new(
            mid,
            Vector3::new(0.005, 0.005, 0.005),
            UnitQuaternion::identity(),
        )],
        Some(0.0),
    );
    // a corner far to the side (outside the image) and one above the camera (behind it)
    p0.target_corners_m.push(Point3::new(0.37, 1.5, 0.0));
    p0.target_corners_m
        .push(Point3::new(eye.x, eye.y, eye.z + 0.5));
    let p = Plant::new(p0).unwrap();
    let f = p.outputs().frame.unwrap();
    let states: Vec<FeatureState> = f.features().iter().map(|x| x.state()).collect();
    assert_eq!(
        states,
        vec![
            FeatureState::Occluded,
            FeatureState::Visible,
            FeatureState::Visible,
            FeatureState::Visible,
            FeatureState::Outside,
            FeatureState::Behind,
        ]
    );
    assert!(!f.features[0].is_usable() && f.features[1].is_usable());
    assert_eq!(
        p.state(),
        PlantState::Waiting,
        "the small box must not touch the arm"
    );
}

#[test]
fn a_collision_stops_the_arm_and_is_latched() {
    let sc = visibility();
    let mut p0 = PlantParams::from_scenario(&sc);
    let mut q_b = sc.q_init;
    q_b[0] += 0.3;
    let cam_b = sc.robot.fk(&q_b).translation.vector;
    p0.scene = Scene::new(
        vec![Obstacle::new(
            Point3::from(cam_b),
            Vector3::new(0.025, 0.025, 0.025),
            UnitQuaternion::identity(),
        )],
        Some(0.0),
    );
    let mut p = Plant::new(p0).unwrap();
    assert_eq!(p.state(), PlantState::Waiting);
    let mut stopped_at = None;
    for k in 1..=2000 {
        let s = (k as f64 / 1000.0).min(1.0);
        let q = sc.q_init + (q_b - sc.q_init) * s;
        let o = p.step(Some(&track(q, Vec5::zeros())), DT);
        if o.state == PlantState::CollisionStop {
            let q_stop = *stopped_at.get_or_insert(o.q_true);
            assert_eq!(o.q_true, q_stop, "the arm must not move after the stop");
            assert_eq!(o.qdot_true, Vec5::zeros());
            assert_eq!(o.fault, FaultCode::Collision);
            assert!(matches!(
                o.contact,
                Some(Contact::Obstacle { obstacle: 0, .. })
            ));
            assert_ne!(o.flags & plant_flags::COLLISION, 0);
        }
    }
    let q_stop = stopped_at.expect("the arm never hit the box");
    assert!(
        !p.scene().collides(p.robot(), &q_stop),
        "stopped at its last free position"
    );
    assert_eq!(p.outputs().counters.collisions, 1);
    // a reset leaves it holding where it stopped
    p.reset_collision();
    assert_eq!(p.state(), PlantState::Holding);
}

#[test]
fn the_watchdog_holds_the_arm_when_commands_stop() {
    let sc = visibility();
    let mut p = Plant::new(bare()).unwrap();
    let mut q = sc.q_init;
    let v = 0.5;
    let mut qd = Vec5::zeros();
    qd[0] = v;
    for k in 1..=100 {
        q[0] = sc.q_init[0] + v * k as f64 * DT;
        p.step(Some(&track(q, qd)), DT);
    }
    // 20 ticks without a command are still within the 20 ms watchdog; the 21st is not
    for _ in 0..20 {
        assert_eq!(p.step(None, DT).state, PlantState::Tracking);
    }
    let o = p.step(None, DT);
    assert_eq!(o.state, PlantState::WatchdogHold);
    assert_eq!(o.fault, FaultCode::Watchdog);
    assert_eq!(o.counters.watchdog_trips, 1);
    let q_trip = o.q_true;
    let v_trip = o.qdot_true[0];
    let mut o = o;
    let mut seen_max = 0.0_f64;
    for _ in 0..1000 {
        o = p.step(None, DT);
        seen_max = seen_max.max(o.q_true[0]);
    }
    // it brakes to a stop and stays there, short of the stale setpoint ramping on
    let braking = v_trip * v_trip / (2.0 * 0.8 * p.robot().max_acceleration[0]);
    assert!(v_trip > 0.4);
    assert!(o.qdot_true.amax() < 1e-9);
    assert!(
        (o.q_true[0] - (q_trip[0] + braking)).abs() < 1e-3,
        "{:?}",
        o.q_true - q_trip
    );
    assert!(
        seen_max <= q_trip[0] + braking + 1e-3,
        "no overshoot past the stop"
    );
    assert!((o.q_true - q_trip).rows(1, 4).amax() < 1e-6);
    // a valid command resumes tracking
    let o = p.step(Some(&track(sc.q_init, Vec5::zeros())), DT);
    assert_eq!(o.state, PlantState::Tracking);
}

#[test]
fn nan_and_out_of_limit_commands_are_rejected_never_applied() {
    let sc = visibility();
    let p0 = bare();
    let mut p = Plant::new(p0.clone()).unwrap();
    let mut bad = sc.q_init;
    bad[2] = f64::NAN;
    let o = p.step(Some(&track(bad, Vec5::zeros())), DT);
    assert_eq!(o.rejected, Some(FaultCode::NanCommand));
    assert_eq!(o.fault, FaultCode::NanCommand);
    assert_ne!(o.flags & plant_flags::COMMAND_REJECTED, 0);
    assert_eq!(o.counters.rejected_nan, 1);
    assert_eq!(o.state, PlantState::Waiting);
    let mut qd = Vec5::zeros();
    qd[1] = f64::INFINITY;
    assert_eq!(
        p.step(Some(&track(sc.q_init, qd)), DT).rejected,
        Some(FaultCode::NanCommand)
    );
    let mut out = sc.q_init;
    out[1] = p0.robot.upper[1] + 0.01;
    let o = p.step(Some(&track(out, Vec5::zeros())), DT);
    assert_eq!(o.rejected, Some(FaultCode::CommandOutsideLimits));
    let mut fast = Vec5::zeros();
    fast[0] = p0.robot.max_velocity[0] * 1.01;
    let o = p.step(Some(&track(sc.q_init, fast)), DT);
    assert_eq!(o.rejected, Some(FaultCode::CommandOutsideLimits));
    assert_eq!(o.counters.rejected_limits, 2);
    assert_eq!(o.counters.commands_applied, 0);
    // nothing was applied: the arm never moved
    assert_eq!(o.q_true, sc.q_init);
    // an accepted command clears the flag
    let o = p.step(Some(&track(sc.q_init, Vec5::zeros())), DT);
    assert_eq!((o.rejected, o.state), (None, PlantState::Tracking));
    // rejected commands do not feed the watchdog
    for _ in 0..25 {
        p.step(Some(&track(bad, Vec5::zeros())), DT);
    }
    assert_eq!(p.state(), PlantState::WatchdogHold);
}

#[test]
fn hold_keeps_the_position_where_it_began() {
    let sc = visibility();
    let mut p = Plant::new(bare()).unwrap();
    let mut q = sc.q_init;
    q[0] += 0.01;
    let o = hold_still(&mut p, q, 200);
    let at = o.q_true;
    assert!(o.qdot_true.amax() < 1e-6);
    let mut o = o;
    for _ in 0..200 {
        o = p.step(Some(&Command::Hold), DT);
    }
    assert_eq!(o.state, PlantState::Holding);
    assert!((o.q_true - at).amax() < 1e-6);
}

#[test]
fn injected_faults_act_for_their_ticks() {
    let sc = visibility();
    let mut p0 = PlantParams::from_scenario(&sc);
    p0.faults = vec![
        FaultSpec::drop_features(0.050, 10),
        FaultSpec::nan_features(0.080, 5),
        FaultSpec::freeze_camera(0.100, 50),
    ];
    let mut p = Plant::new(p0).unwrap();
    let eye = Point3::from(sc.robot.fk(&sc.q_init).translation.vector);
    let mid = Point3::from((eye.coords + sc.target_corners_m[2].coords) / 2.0);
    p.inject(FaultSpec::unplanned_box(
        0.2,
        Obstacle::new(
            mid,
            Vector3::new(0.004, 0.004, 0.004),
            UnitQuaternion::identity(),
        ),
    ))
    .unwrap();
    let mut dropped = vec![];
    let mut nan = vec![];
    let mut frozen_frames = std::collections::BTreeSet::new();
    for _ in 0..300 {
        let o = p.step(Some(&track(sc.q_init, Vec5::zeros())), DT);
        match o.frame {
            None => dropped.push(o.tick),
            Some(f) => {
                if f.features[0].u.is_nan() {
                    assert!(!f.features[0].is_usable());
                    nan.push(o.tick);
                }
                if (100..150).contains(&o.tick) {
                    frozen_frames.insert((f.frame, f.capture_ns));
                }
                if o.tick == 199 {
                    assert_eq!(f.features[2].state(), FeatureState::Visible);
                }
                if o.tick == 200 {
                    assert_eq!(f.features[2].state(), FeatureState::Occluded);
                    assert_eq!(f.features[1].state(), FeatureState::Visible);
                }
            }
        }
    }
    assert_eq!(dropped, (50..60).collect::<Vec<_>>());
    assert_eq!(nan, (80..85).collect::<Vec<_>>());
    // one frame (the one of tick 99) repeats through the freeze
    assert_eq!(frozen_frames.len(), 1);
    assert_eq!(frozen_frames.iter().next().unwrap().1, 99 * TICK);
    assert_eq!(p.scene().obstacles.len(), 1);
}

#[test]
fn invalid_parameters_are_errors() {
    let mut p0 = bare();
    p0.camera_rate_hz = 0.0;
    assert!(Plant::new(p0).is_err());
    let mut p0 = bare();
    p0.target_corners_m.clear();
    assert!(Plant::new(p0).is_err());
    let mut p0 = bare();
    p0.faults.push(FaultSpec::unplanned_box(
        0.0,
        Obstacle::new(
            Point3::origin(),
            Vector3::zeros(),
            UnitQuaternion::identity(),
        ),
    ));
    assert!(Plant::new(p0).is_err());
}

#[test]
fn wire_round_trip_and_lockstep_messages() {
    use crate::wire::{command_from_wire, command_to_wire, lockstep_messages, WireCommand};
    let sc = visibility();
    let mut q = sc.q_init;
    q[1] += 0.01;
    let c = track(q, Vec5::repeat(0.1));
    let m = command_to_wire(5, 7, 7_000_000, Some(&c));
    assert_eq!(m.header.seq, 5);
    assert_eq!(command_from_wire(&m), WireCommand::Apply(c));
    assert_eq!(
        command_from_wire(&command_to_wire(0, 0, 0, None)),
        WireCommand::Tick
    );
    let mut old = m;
    old.header.schema_version += 1;
    assert_eq!(command_from_wire(&old), WireCommand::Invalid);
    old = m;
    old.mode = 42;
    assert_eq!(command_from_wire(&old), WireCommand::Invalid);

    let mut p0 = PlantParams::from_scenario(&sc);
    p0.faults.push(FaultSpec::drop_features(0.002, 1));
    let mut p = Plant::new(p0).unwrap();
    p.step(Some(&c), DT);
    let o = p.step(Some(&c), DT);
    let (st, f, js) = lockstep_messages(&o, 1);
    assert_eq!(
        (js.header.seq, js.header.tick, js.header.time_ns),
        (2, 2, 2_000_000)
    );
    assert_eq!(st.header.tick, 2);
    assert!(f.is_none());
    assert_ne!(js.flags & plant_flags::NO_FEATURES, 0);
    assert_eq!(Vec5::from(js.q), o.q);
    let o = p.step(Some(&c), DT);
    let (_, f, js) = lockstep_messages(&o, 1);
    let f = f.unwrap();
    assert_eq!((f.frame, f.capture_ns, f.n), (3, 3_000_000, 4));
    assert_eq!(js.flags & plant_flags::NO_FEATURES, 0);
}

/// Invalid parameters stop the process before it touches iceoryx2, with a typed error that
/// names them.
#[test]
fn run_refuses_invalid_parameters() {
    use crate::run::{run, RunConfig, RunError};
    let mut params = PlantParams::from_scenario(&visibility());
    params.camera_noise_px = -1.0;
    let cfg = RunConfig {
        prefix: ipc_schema::Prefix::new("vservo-test-invalid-params").unwrap(),
        clock: ipc_schema::ClockMode::Lockstep,
        params,
        lockstep_repeat_ms: 5.0,
        lockstep_spin_us: 0,
        max_ticks: Some(1),
        scenario_name: "thesis-visibility".into(),
    };
    let e = run(cfg, &std::sync::atomic::AtomicBool::new(false)).unwrap_err();
    assert!(
        matches!(
            e,
            RunError::Params(crate::ParamsError::Negative("camera_noise_px"))
        ),
        "{e:?}"
    );
    assert_eq!(
        e.to_string(),
        "plant parameters: camera_noise_px must be finite and >= 0"
    );
}
