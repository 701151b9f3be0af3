//! End-to-end tests of `vservo-plant`: the real binary in one process, this test playing the
//! daemon's role in another, over iceoryx2. Every test uses its own prefix.
//!
//! The binary must be built first (`cargo build -p sim-plant`, or the whole workspace); it is
//! looked up next to this test's own profile directory, then in `target/{debug,release}`, or
//! taken from `$VSERVO_PLANT_BIN`.

use crate::support::daemon::Proc;
use crate::support::tmpdir;
use ipc_schema::lockstep::{Commander, TickData};
use ipc_schema::{
    cleanup_stale, plant_flags, CommandMode, FaultCode, FeatureState, Header, JointCommand,
    PlantState, Prefix,
};
use model::{Scenario, Vec5};
use sim_plant::wire::answer;
use sim_plant::Command;
use std::time::{Duration, Instant};

const WAIT: Duration = Duration::from_secs(10);

fn scenario() -> Scenario {
    Scenario::resolve("thesis-visibility").unwrap()
}

fn track(q: Vec5, qdot: Vec5) -> Command {
    Command::Track { q, qdot }
}

fn next(c: &mut Commander, plant: &Proc) -> TickData {
    match c.wait_tick(WAIT).expect("ipc") {
        Some(t) => t,
        None => panic!(
            "no tick from the plant within {WAIT:?}; its log:\n{}",
            plant.log_text()
        ),
    }
}

/// A smooth, valid trajectory around q_init.
fn wiggle(q0: &Vec5, k: u64) -> (Vec5, Vec5) {
    let t = k as f64 * 1e-3;
    let w = 2.0;
    let mut q = *q0;
    let mut qd = Vec5::zeros();
    q[0] += 0.05 * (w * t).sin();
    qd[0] = 0.05 * w * (w * t).cos();
    q[4] += 0.1 * (w * t).sin();
    qd[4] = 0.1 * w * (w * t).cos();
    (q, qd)
}

#[test]
fn plant_lockstep_10000_cycles_without_loss_or_reordering() {
    let sc = scenario();
    let p = Prefix::unique("plant-10k");
    let plant_dir = tmpdir("plant");
    let plant = Proc::plant(&p, "lockstep", &[], &plant_dir);
    let mut c = Commander::connect(&p, "commander").unwrap();
    const N: u64 = 10_000;
    for k in 0..N {
        let t = next(&mut c, &plant);
        assert_eq!(t.state.header.tick, k, "reordered or lost joint state");
        assert_eq!(t.state.header.seq, k);
        assert!(t.state.header.is_current());
        let f = t.features.expect("features of this tick");
        assert_eq!((f.header.tick, f.header.seq), (k, k));
        assert_eq!(f.frame, k, "the 1 kHz camera delivers one frame per tick");
        let s = t.status;
        assert_eq!(s.header.tick, k);
        assert_eq!(s.counters.commands_received, k);
        let (q, qd) = wiggle(&sc.q_init, k + 1);
        answer(&mut c, k, Some(&track(q, qd))).unwrap();
    }
    let t = next(&mut c, &plant);
    assert_eq!(t.state.header.tick, N);
    let s = t.status;
    assert_eq!(s.state(), PlantState::Tracking);
    assert_eq!(s.counters.commands_received, N);
    assert_eq!(s.counters.commands_applied, N);
    assert_eq!(s.counters.seq_gaps, 0, "commands lost");
    assert_eq!(s.counters.stale_commands, 0);
    assert_eq!(s.counters.rejected_nan + s.counters.rejected_limits, 0);
    // the arm followed the wiggle
    let (q, _) = wiggle(&sc.q_init, N);
    assert!((Vec5::from(t.state.q) - q).amax() < 0.01);
}

/// Hash of everything the plant published over `n` lockstep cycles (send times excluded).
fn lockstep_run_hash(seed: u64, n: u64) -> u64 {
    use std::hash::{Hash, Hasher};
    let sc = scenario();
    let p = Prefix::unique("plant-repro");
    let seed_s = seed.to_string();
    let plant_dir = tmpdir("plant");
    let plant = Proc::plant(
        &p,
        "lockstep",
        &[
            "--seed",
            &seed_s,
            "--noise-px",
            "0.5",
            "--encoder-counts",
            "4096",
        ],
        &plant_dir,
    );
    let mut c = Commander::connect(&p, "commander").unwrap();
    let mut h = std::collections::hash_map::DefaultHasher::new();
    let hdr = |h: &mut std::collections::hash_map::DefaultHasher, x: &Header| {
        (x.seq, x.tick, x.time_ns).hash(h);
    };
    for k in 0..n {
        let t = next(&mut c, &plant);
        assert_eq!(t.state.header.tick, k);
        hdr(&mut h, &t.state.header);
        for v in t.state.q.iter().chain(t.state.qdot.iter()) {
            v.to_bits().hash(&mut h);
        }
        (t.state.flags, t.state.at_stop).hash(&mut h);
        let f = t.features.unwrap();
        hdr(&mut h, &f.header);
        (f.frame, f.capture_ns, f.n).hash(&mut h);
        for x in f.valid() {
            (x.u.to_bits(), x.v.to_bits(), x.state).hash(&mut h);
        }
        let (q, qd) = wiggle(&sc.q_init, k + 1);
        answer(&mut c, k, Some(&track(q, qd))).unwrap();
    }
    drop(plant);
    h.finish()
}

#[test]
fn plant_lockstep_is_reproducible_for_a_seed_with_noise_and_quantisation() {
    let a = lockstep_run_hash(11, 2000);
    let b = lockstep_run_hash(11, 2000);
    let c = lockstep_run_hash(12, 2000);
    assert_eq!(a, b, "same seed, different runs");
    assert_ne!(a, c, "another seed must give other noise");
}

#[test]
fn plant_lockstep_starts_whichever_process_comes_first() {
    let sc = scenario();
    // the commander first
    let p = Prefix::unique("plant-order-a");
    let mut c = Commander::connect(&p, "commander").unwrap();
    let plant_dir = tmpdir("plant");
    let plant = Proc::plant(&p, "lockstep", &[], &plant_dir);
    for k in 0..100 {
        let t = next(&mut c, &plant);
        assert_eq!(t.state.header.tick, k);
        answer(&mut c, k, Some(&track(sc.q_init, Vec5::zeros()))).unwrap();
    }
    drop(plant);
    // the plant first: it repeats tick 0 until the commander answers
    let p = Prefix::unique("plant-order-b");
    let plant = Proc::plant(&p, "lockstep", &[], &plant_dir);
    std::thread::sleep(Duration::from_millis(300));
    let mut c = Commander::connect(&p, "commander").unwrap();
    for k in 0..100 {
        let t = next(&mut c, &plant);
        assert_eq!(t.state.header.tick, k);
        answer(&mut c, k, Some(&track(sc.q_init, Vec5::zeros()))).unwrap();
    }
    let t = next(&mut c, &plant);
    assert_eq!(t.state.header.tick, 100);
    assert_eq!(t.status.counters.stale_commands, 0);
}

#[test]
fn plant_watchdog_holds_the_arm_when_commands_stop_lockstep() {
    let sc = scenario();
    let p = Prefix::unique("plant-wd-ls");
    let plant_dir = tmpdir("plant");
    let plant = Proc::plant(&p, "lockstep", &["--watchdog-ms", "20"], &plant_dir);
    let mut c = Commander::connect(&p, "commander").unwrap();
    let mut qd = Vec5::zeros();
    qd[4] = 0.5;
    for k in 0..10u64 {
        next(&mut c, &plant);
        let mut q = sc.q_init;
        q[4] += 0.5 * (k + 1) as f64 * 1e-3;
        answer(&mut c, k, Some(&track(q, qd))).unwrap();
    }
    // from here on only Tick commands: time passes, nobody commands
    let mut held_at = None;
    for k in 10..200u64 {
        let t = next(&mut c, &plant);
        let s = t.status;
        if k <= 30 {
            assert_eq!(s.state(), PlantState::Tracking, "tick {k}");
        } else {
            assert_eq!(s.state(), PlantState::WatchdogHold, "tick {k}");
            assert_eq!(s.fault(), FaultCode::Watchdog);
            assert_ne!(t.state.flags & plant_flags::WATCHDOG_HOLD, 0);
            held_at.get_or_insert(k);
        }
        answer(&mut c, k, None).unwrap();
    }
    assert_eq!(held_at, Some(31));
    let t = next(&mut c, &plant);
    assert_eq!(t.status.counters.watchdog_trips, 1);
    // at rest
    assert!(t.state.qdot.iter().all(|v| v.abs() < 1e-9));
}

#[test]
fn plant_watchdog_holds_the_arm_when_commands_stop_realtime() {
    use ipc_schema::{Ipc, JointState, PlantStatus};
    let sc = scenario();
    let p = Prefix::unique("plant-wd-rt");
    let plant_dir = tmpdir("plant");
    let plant = Proc::plant(&p, "realtime", &[], &plant_dir);
    let ipc = Ipc::builder(&p, "commander")
        .cleanup_stale(false)
        .create()
        .unwrap();
    let js = ipc.subscriber::<JointState>().unwrap();
    let st = ipc.subscriber::<PlantStatus>().unwrap();
    let cmd = ipc.publisher::<JointCommand>().unwrap();
    let latest_status = |timeout: Duration| {
        let start = Instant::now();
        let mut last = None;
        while start.elapsed() < timeout {
            while let Some(s) = st.receive().unwrap() {
                last = Some(*s);
            }
            if last.is_some() {
                return last;
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        last
    };
    // command for a while (at the plant's rate, roughly)
    let start = Instant::now();
    let mut seq = 0;
    let mut tracking = false;
    while start.elapsed() < WAIT && !tracking {
        while let Some(s) = js.receive().unwrap() {
            let mut m = JointCommand {
                header: Header::new(seq, s.header.tick, s.header.time_ns),
                mode: CommandMode::Track.as_u32(),
                ..JointCommand::default()
            };
            m.q.copy_from_slice(sc.q_init.as_slice());
            cmd.send_copy(m).unwrap();
            seq += 1;
        }
        if let Some(s) = latest_status(Duration::from_millis(5)) {
            tracking = s.state() == PlantState::Tracking && seq > 50;
        }
    }
    assert!(
        tracking,
        "the plant never tracked; log:\n{}",
        plant.log_text()
    );
    // stop commanding: the plant must hold by itself
    let start = Instant::now();
    let mut held = None;
    while start.elapsed() < WAIT {
        if let Some(s) = latest_status(Duration::from_millis(50)) {
            if s.state() == PlantState::WatchdogHold {
                held = Some(s);
                break;
            }
        }
    }
    let s = held.expect("no watchdog hold after the commands stopped");
    assert_eq!(s.fault(), FaultCode::Watchdog);
    assert!(s.counters.watchdog_trips >= 1);
}

#[test]
fn plant_reports_occluded_and_outside_features() {
    let sc = scenario();
    let eye = sc.robot.fk(&sc.q_init).translation.vector;
    let mid = (eye + sc.target_corners_m[0].coords) / 2.0;
    let bx = format!("{},{},{},0.005,0.005,0.005", mid.x, mid.y, mid.z);
    let p = Prefix::unique("plant-flags");
    let plant_dir = tmpdir("plant");
    let plant = Proc::plant(
        &p,
        "lockstep",
        &["--unplanned-box-at", "0", "--unplanned-box", &bx],
        &plant_dir,
    );
    let mut c = Commander::connect(&p, "commander").unwrap();
    let t = next(&mut c, &plant);
    let f = t.features.unwrap();
    let states: Vec<_> = f.valid().iter().map(|x| x.state()).collect();
    assert_eq!(
        states,
        [
            FeatureState::Occluded,
            FeatureState::Visible,
            FeatureState::Visible,
            FeatureState::Visible
        ]
    );
    // turn the waist until the target leaves the image
    let mut qd = Vec5::zeros();
    qd[0] = 1.0;
    let mut outside_at = None;
    for k in 0..1500u64 {
        let mut q = sc.q_init;
        q[0] += 1.0 * (k + 1) as f64 * 1e-3;
        answer(&mut c, k, Some(&track(q, qd))).unwrap();
        let t = next(&mut c, &plant);
        let f = t.features.unwrap();
        if f.valid().iter().any(|x| x.state() == FeatureState::Outside) {
            assert!(f
                .valid()
                .iter()
                .filter(|x| x.state() == FeatureState::Outside)
                .all(|x| x.u < 0.0 || x.u > 1388.0 || x.v < 0.0 || x.v > 1038.0));
            outside_at = Some(k);
            break;
        }
    }
    assert!(outside_at.is_some(), "no feature ever left the image");
}

#[test]
fn plant_rejects_nan_out_of_limit_and_invalid_commands() {
    let sc = scenario();
    let p = Prefix::unique("plant-reject");
    let plant_dir = tmpdir("plant");
    let plant = Proc::plant(&p, "lockstep", &[], &plant_dir);
    let mut c = Commander::connect(&p, "commander").unwrap();
    let t0 = next(&mut c, &plant);
    let q0 = t0.state.q;
    let mut nan = sc.q_init;
    nan[1] = f64::NAN;
    answer(&mut c, 0, Some(&track(nan, Vec5::zeros()))).unwrap();
    let t = next(&mut c, &plant);
    let s = t.status;
    assert_eq!(s.counters.rejected_nan, 1);
    assert_eq!(s.fault(), FaultCode::NanCommand);
    assert_ne!(t.state.flags & plant_flags::COMMAND_REJECTED, 0);
    assert_eq!(t.state.q, q0, "a rejected command must not move the arm");
    let mut far = sc.q_init;
    far[2] = sc.robot.upper[2] + 0.2;
    answer(&mut c, 1, Some(&track(far, Vec5::zeros()))).unwrap();
    let t = next(&mut c, &plant);
    let s = t.status;
    assert_eq!(s.counters.rejected_limits, 1);
    assert_eq!(s.fault(), FaultCode::CommandOutsideLimits);
    assert_eq!(t.state.q, q0);
    // an unknown mode
    let mut m = JointCommand {
        header: Header::new(0, 2, 2_000_000),
        mode: 99,
        ..JointCommand::default()
    };
    m.q.copy_from_slice(sc.q_init.as_slice());
    c.send(m, true).unwrap();
    let t = next(&mut c, &plant);
    let s = t.status;
    assert_eq!(s.counters.rejected_invalid, 1);
    assert_eq!(s.counters.commands_applied, 0);
    assert_eq!(s.state(), PlantState::Waiting);
    // a valid one is applied
    answer(&mut c, 3, Some(&track(sc.q_init, Vec5::zeros()))).unwrap();
    let t = next(&mut c, &plant);
    let s = t.status;
    assert_eq!(s.counters.commands_applied, 1);
    assert_eq!(s.state(), PlantState::Tracking);
    assert_eq!(t.state.flags & plant_flags::COMMAND_REJECTED, 0);
}

#[test]
fn plant_killed_with_sigkill_restarts_on_the_same_prefix() {
    let sc = scenario();
    let p = Prefix::unique("plant-kill");
    let plant_dir = tmpdir("plant");
    let mut plant = Proc::plant(&p, "lockstep", &[], &plant_dir);
    let mut c = Commander::connect(&p, "commander").unwrap();
    for k in 0..50 {
        next(&mut c, &plant);
        answer(&mut c, k, Some(&track(sc.q_init, Vec5::zeros()))).unwrap();
    }
    plant.signal(libc::SIGKILL);
    let st = plant.wait_exit(WAIT).expect("the plant did not die");
    assert!(!st.success());
    // a new plant on the same prefix: it cleans the dead one's resources and works
    let plant2 = Proc::plant(&p, "lockstep", &[], &plant_dir);
    c.reset().unwrap();
    for k in 0..50 {
        let t = next(&mut c, &plant2);
        assert_eq!(t.state.header.tick, k);
        answer(&mut c, k, Some(&track(sc.q_init, Vec5::zeros()))).unwrap();
    }
    // Who removes the dead node's resources is a race: the new plant's start-up cleanup (it then
    // logs "dead node"), or iceoryx2's own dead-node handling in the ports this test keeps open.
    // Either way nothing of the dead plant may be left, and the new one must work (above).
    let _ = plant2.log_text();
    let r = cleanup_stale(&p).unwrap();
    assert_eq!(r.dead, 0, "dead nodes left behind: {r:?}");
}

#[test]
fn plant_sigterm_exits_cleanly() {
    let p = Prefix::unique("plant-term");
    let plant_dir = tmpdir("plant");
    let mut plant = Proc::plant(&p, "realtime", &[], &plant_dir);
    let mut c = Commander::connect(&p, "listener").unwrap();
    next(&mut c, &plant);
    plant.signal(libc::SIGTERM);
    let st = plant.wait_exit(WAIT).expect("no exit after SIGTERM");
    assert!(st.success(), "{st:?}; log:\n{}", plant.log_text());
    assert!(plant.log_text().contains("stopped after"));
    assert_eq!(cleanup_stale(&p).unwrap().dead, 0);
    // SIGINT too
    let p = Prefix::unique("plant-int");
    let mut plant = Proc::plant(&p, "lockstep", &[], &plant_dir);
    let mut c = Commander::connect(&p, "listener").unwrap();
    next(&mut c, &plant);
    plant.signal(libc::SIGINT);
    let st = plant.wait_exit(WAIT).expect("no exit after SIGINT");
    assert!(st.success(), "{st:?}");
}

#[test]
fn plant_help_documents_every_flag() {
    let out = std::process::Command::new(crate::support::bin("vservo-plant"))
        .arg("--help")
        .output()
        .unwrap();
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    let mut flags = 0;
    for (i, l) in lines.iter().enumerate() {
        let t = l.trim_start();
        if t.starts_with("--") || (t.starts_with('-') && t.contains(", --")) {
            flags += 1;
            let doc = lines.get(i + 1).map_or("", |n| n.trim());
            assert!(!doc.is_empty(), "undocumented flag: {t}");
        }
    }
    assert!(flags >= 20, "{flags} flags");
    for f in [
        "--scenario",
        "--prefix",
        "--clock",
        "--seed",
        "--freeze-camera-at",
        "--drop-features-at",
        "--nan-features-at",
        "--unplanned-box-at",
    ] {
        assert!(text.contains(f), "{f} missing");
    }
}

#[test]
fn plant_faults_from_flags_and_from_the_control_service() {
    use ipc_schema::{FaultInjection, FaultKind, Ipc};
    let sc = scenario();
    let p = Prefix::unique("plant-faults");
    let plant_dir = tmpdir("plant");
    let plant = Proc::plant(
        &p,
        "lockstep",
        &["--drop-features-at", "0.010", "--drop-features-ticks", "3"],
        &plant_dir,
    );
    let mut c = Commander::connect(&p, "commander").unwrap();
    next(&mut c, &plant);
    // schedule NaN features for ticks 20..22 through the plant's control service
    let tool = Ipc::builder(&p, "tool")
        .cleanup_stale(false)
        .create()
        .unwrap();
    let mut ctl = tool.client::<ipc_schema::PlantControl>().unwrap();
    let resp = ctl
        .inject(
            FaultInjection {
                kind: FaultKind::NanFeatures.as_u32(),
                at_s: 0.020,
                ticks: 3,
                ..FaultInjection::default()
            },
            WAIT,
        )
        .unwrap();
    assert!(resp.is_ok(), "{}", resp.message());
    let bad = ctl
        .inject(
            FaultInjection {
                kind: 77,
                ..FaultInjection::default()
            },
            WAIT,
        )
        .unwrap();
    assert!(!bad.is_ok());
    let mut dropped = vec![];
    let mut nan = vec![];
    for k in 0..40u64 {
        answer(&mut c, k, Some(&track(sc.q_init, Vec5::zeros()))).unwrap();
        let t = next(&mut c, &plant);
        assert_eq!(t.state.header.tick, k + 1);
        match t.features {
            None => {
                assert_ne!(t.state.flags & plant_flags::NO_FEATURES, 0);
                dropped.push(k + 1);
            }
            Some(f) => {
                if f.valid().iter().any(|x| x.u.is_nan()) {
                    nan.push(k + 1);
                }
            }
        }
    }
    assert_eq!(dropped, [10, 11, 12]);
    assert_eq!(nan, [20, 21, 22]);
    let st = ctl.status(WAIT).unwrap();
    assert!(st.is_ok());
    assert_eq!(st.status.counters.ticks, 40);
}
