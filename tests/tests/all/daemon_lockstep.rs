//! `vservo-daemon` and `vservo-plant` as real processes in lockstep over iceoryx2: the records
//! equal the in-process loop's, faults injected through the plant hold the arm, and the control
//! service answers. Every test uses its own prefix.

use crate::support::daemon::*;
use control::controller::{CmdMode, Fault, Mode};
use control::{Controller, ControllerConfig};
use harness::run_closed_loop;
use ipc_schema::{ControlError, ControllerState, Ipc, Prefix};
use runlog::reader::{read_log, LogFile, Topics};
use runlog::record::records_hash;
use std::time::Duration;

const WAIT: Duration = Duration::from_secs(120);

#[test]
fn lockstep_processes_give_the_records_of_the_in_process_loop() {
    let dir = tmpdir("lockstep-hash");
    let prefix = Prefix::unique("dhash");
    let sc = scenario();
    let (rpath, reference) = write_reference(&sc, &dir);
    let _plant = Proc::plant(&prefix, "lockstep", &[], &dir);
    let logs = dir.join("logs");
    let mut d = Proc::daemon(&prefix, "lockstep", &one_run(&rpath, "0.2", &logs), &dir);
    let status = d.expect_exit(WAIT);
    assert_eq!(status.code(), Some(0), "daemon log:\n{}", d.log_text());
    let files = mcap_files(&logs);
    assert_eq!(files.len(), 1);
    let log = read_log(&files[0], Topics::ALL).unwrap();
    assert!(log.complete);
    let n = log.cycles.len() as u64;
    assert!(n > 8000, "{n} cycles");
    assert_eq!(log.cycles.last().unwrap().mode, Mode::Converged);

    // the in-process loop: same scenario (the daemon's), same reference, the same plant type
    let ctrl = Controller::new(
        ControllerConfig::from_scenario(&model::Scenario::resolve("thesis-visibility").unwrap()),
        sc.robot.clone(),
        daemon::reference::from_model(&reference).unwrap(),
    );
    let mut plant = harness::SimPlant::new(&sc, vec![]);
    let (_, recs) = run_closed_loop(&ctrl, &mut plant, n, None);
    assert_eq!(recs.len() as u64, n);
    let first_diff = recs
        .iter()
        .zip(&log.cycles)
        .position(|(a, b)| a.deterministic_json() != b.deterministic_json());
    assert_eq!(first_diff, None, "records differ from cycle {first_diff:?}");
    assert_eq!(records_hash(&recs), records_hash(&log.cycles));
}

/// A scenario file like thesis-visibility, without recovery, so a fault ends the run.
fn no_recover_scenario(dir: &std::path::Path) -> std::path::PathBuf {
    let text = model::scenario::builtin("thesis-visibility")
        .unwrap()
        .replace("law = \"tracking\"", "law = \"tracking\"\nrecover = false");
    let p = dir.join("no-recover.toml");
    std::fs::write(&p, text).unwrap();
    p
}

fn fault_run(plant_args: &[&str], tag: &str) -> LogFile {
    let dir = tmpdir(tag);
    let prefix = Prefix::unique(tag);
    let sc = scenario();
    let (rpath, _) = write_reference(&sc, &dir);
    let scen = no_recover_scenario(&dir);
    let _plant = Proc::plant(&prefix, "lockstep", plant_args, &dir);
    let logs = dir.join("logs");
    let mut args = vec!["--scenario".into(), scen.display().to_string()];
    args.extend(one_run(&rpath, "0.1", &logs));
    let mut d = Proc::daemon(&prefix, "lockstep", &args, &dir);
    let status = d.expect_exit(WAIT);
    assert_eq!(
        status.code(),
        Some(2),
        "a fault ends the run with 2; log:\n{}",
        d.log_text()
    );
    read_log(&mcap_files(&logs)[0], Topics::ALL).unwrap()
}

fn check_fault(log: &LogFile, want: Fault, max_ticks_after_1s: u64) {
    let f = log
        .cycles
        .iter()
        .find(|r| r.mode == Mode::Fault)
        .expect("a fault");
    assert_eq!(f.fault, Some(want));
    assert!(
        f.tick >= 1000 && f.tick <= 1000 + max_ticks_after_1s,
        "{want:?} at tick {}",
        f.tick
    );
    let held: Vec<_> = log
        .cycles
        .iter()
        .filter(|r| r.mode == Mode::Fault)
        .collect();
    assert!(held.len() > 50);
    assert!(held.iter().all(|r| r.cmd == CmdMode::Hold));
    // the arm stays where it was when the fault came (within the servo's settling)
    let q0 = held[0].q.unwrap();
    let q1 = held.last().unwrap().q.unwrap();
    let moved = q0
        .iter()
        .zip(&q1)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    assert!(moved < 0.01, "moved {moved} rad while holding");
    assert!(log
        .events
        .iter()
        .any(|e| e.event == runlog::EventKind::Fault));
}

#[test]
fn plant_faults_lead_to_fault_within_the_staleness_bound_and_hold() {
    // stale: the camera freezes at 1 s (last frame repeats with its capture time)
    let log = fault_run(
        &["--freeze-camera-at", "1.0", "--freeze-camera-ticks", "0"],
        "dstale",
    );
    check_fault(&log, Fault::StaleFeatures, 22);
    // lost: no feature messages from 1 s
    let log = fault_run(
        &["--drop-features-at", "1.0", "--drop-features-ticks", "0"],
        "dlost",
    );
    check_fault(&log, Fault::LostFeatures, 22);
    // NaN features from 1 s
    let log = fault_run(
        &["--nan-features-at", "1.0", "--nan-features-ticks", "0"],
        "dnan",
    );
    check_fault(&log, Fault::NanFeatures, 1);
}

#[test]
fn the_control_service_loads_starts_refuses_and_stops() {
    let dir = tmpdir("dcontrol");
    let prefix = Prefix::unique("dcontrol");
    let sc = scenario();
    let (_, reference) = write_reference(&sc, &dir);
    let _plant = Proc::plant(&prefix, "lockstep", &[], &dir);
    let logs = ["--log-dir".into(), dir.join("logs").display().to_string()];
    let mut d = Proc::daemon(&prefix, "lockstep", &logs, &dir);
    let ipc = Ipc::builder(&prefix, "test-client")
        .cleanup_stale(false)
        .create()
        .unwrap();
    let mut client = ipc.client::<ipc_schema::DaemonControl>().unwrap();
    let t = Duration::from_secs(5);
    // the daemon may still be starting: retry the first request
    let mut st = None;
    for _ in 0..100 {
        if let Ok(r) = client.status(t) {
            st = Some(r);
            break;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    let st = st.expect("the daemon answers");
    assert!(st.is_ok());
    assert_eq!(st.status.state(), ControllerState::Idle);
    // start without a reference
    let r = client.start(t).unwrap();
    assert_eq!(r.error_code(), ControlError::NoReference);
    // a corrupted reference is refused
    let wire = daemon::reference::to_wire(&reference).unwrap();
    let mut bad = wire.clone();
    bad.header.d_star_m = -1.0;
    let r = client.load_reference(&bad, t).unwrap();
    assert!(!r.is_ok());
    assert_eq!(
        r.error_code(),
        ControlError::InvalidReference,
        "{}",
        r.message()
    );
    // the good one is acknowledged
    let r = client.load_reference(&wire, t).unwrap();
    assert!(r.is_ok(), "{}", r.message());
    assert_eq!(r.status.reference_id, wire.header.reference_id);
    assert_eq!(r.status.state(), ControllerState::Ready);
    // until the daemon has the plant's first joint state and image, a start is NotReady
    let mut r = client.start(t).unwrap();
    for _ in 0..400 {
        if r.error_code() != ControlError::NotReady {
            break;
        }
        std::thread::sleep(Duration::from_millis(25));
        r = client.start(t).unwrap();
    }
    assert!(r.is_ok(), "{}", r.message());
    // mid-run a new reference is refused
    wait_until(Duration::from_secs(20), "tracking", || {
        client
            .status(t)
            .map(|r| r.status.cycles > 100)
            .unwrap_or(false)
    });
    // the status carries the latest cycle's error norm (it always read 0.0 before)
    let e = client.status(t).unwrap().status.error_norm_px;
    assert!(e.is_finite() && e > 0.0 && e < 10.0, "error_norm_px {e}");
    let r = client.load_reference(&wire, t).unwrap();
    assert_eq!(r.error_code(), ControlError::Busy);
    let r = client.stop(t).unwrap();
    assert!(r.is_ok());
    let r = client.status(t).unwrap();
    assert_eq!(r.status.state(), ControllerState::Stopped);
    assert_eq!(r.status.runs, 1);
    // between runs a reference loads again
    let r = client.load_reference(&wire, t).unwrap();
    assert!(r.is_ok(), "{}", r.message());
    d.signal(libc::SIGTERM);
    assert_eq!(d.expect_exit(Duration::from_secs(10)).code(), Some(0));
    let files = mcap_files(&dir.join("logs"));
    assert_eq!(files.len(), 1);
    let log = read_log(&files[0], Topics::ALL).unwrap();
    assert!(log.complete);
    assert!(log
        .events
        .iter()
        .any(|e| e.event == runlog::EventKind::End && e.detail.starts_with("stop")));
}
