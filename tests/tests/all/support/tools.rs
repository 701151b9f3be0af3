//! Shared by the `tools_*` tests: finding the binaries, temporary folders, and logs written with
//! the daemon's own writer (`runlog::writer::LogWriter`) from hand-made records.

#![allow(dead_code)]

pub use super::{bin, tmpdir};

use control::controller::{CmdMode, LawUsed, Mode};
use model::Scenario;
use runlog::record::{CycleRecord, EventRecord, Timing};
use runlog::writer::{LogConfig, LogWriter, RunInfo};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Output;
use std::time::Duration;

/// The workspace root.
pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// Runs `vservo ARGS` and returns its output.
pub fn vservo(args: &[&str]) -> Output {
    std::process::Command::new(bin("vservo"))
        .args(args)
        .current_dir(root())
        .output()
        .expect("run vservo")
}

/// stdout of a successful `vservo ARGS`; panics with stderr otherwise.
pub fn vservo_ok(args: &[&str]) -> String {
    let o = vservo(args);
    assert!(
        o.status.success(),
        "vservo {args:?} failed ({}):\nstdout:\n{}\nstderr:\n{}",
        o.status,
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8(o.stdout).expect("utf-8")
}

/// `vservo export LOG --csv DIR` (it must succeed); returns `DIR/cycles.csv`'s text.
pub fn export_cycles_csv(log: &Path, dir: &Path) -> String {
    vservo_ok(&[
        "export",
        log.to_str().unwrap(),
        "--csv",
        dir.to_str().unwrap(),
    ]);
    std::fs::read_to_string(dir.join("cycles.csv")).expect("cycles.csv")
}

/// The run metadata the daemon writes (the keys the tools read).
pub fn run_info(sc: &Scenario, reference_json: &str, clock: &str) -> RunInfo {
    let v = |x: &model::Vec5| serde_json::to_string(&x.as_slice()).unwrap();
    let mut md = BTreeMap::new();
    md.insert("scenario".into(), sc.name.clone());
    md.insert("image_width_px".into(), sc.camera.width_px.to_string());
    md.insert("image_height_px".into(), sc.camera.height_px.to_string());
    md.insert("joint_lower_rad".into(), v(&sc.robot.lower));
    md.insert("joint_upper_rad".into(), v(&sc.robot.upper));
    md.insert("rate_hz".into(), "1000".into());
    md.insert("clock".into(), clock.into());
    RunInfo {
        run_id: "known".into(),
        scenario_toml: sc.text.clone(),
        reference_json: reference_json.into(),
        metadata: md,
        start_unix_ns: 1_700_000_000_000_000_000,
        scene: None,
    }
}

/// A plain record at cycle `c`: 4 visible features at fixed places, q in the middle of the
/// limits, tracking with a 1 px error, on time.
pub fn plain_record(sc: &Scenario, c: u64) -> CycleRecord {
    let mid: Vec<f64> = (0..5)
        .map(|i| 0.5 * (sc.robot.lower[i] + sc.robot.upper[i]))
        .collect();
    let s = vec![
        [300.0, 200.0],
        [340.0, 200.0],
        [340.0, 240.0],
        [300.0, 240.0],
    ];
    CycleRecord {
        cycle: c,
        tick: c,
        t_s: c as f64 * 1e-3,
        t_ref_s: c as f64 * 1e-3,
        dt_s: 1e-3,
        mode: Mode::Tracking,
        fault: None,
        law: LawUsed::Tracking,
        frame: c,
        age_s: 0.0,
        fs: "vvvv".into(),
        s_px: s.iter().map(|p| Some(*p)).collect(),
        s_star_px: s.clone(),
        s_star_dot_px_s: vec![[0.0, 0.0]; 4],
        e_px: vec![None; 4],
        err_max_px: Some(1.0),
        err_norm_px: Some(2.0),
        twist: [0.0; 6],
        twist_unrealised: [0.0; 6],
        q: Some([mid[0], mid[1], mid[2], mid[3], mid[4]]),
        q_rel: Some([0.0; 5]),
        q_cmd: [mid[0], mid[1], mid[2], mid[3], mid[4]],
        qdot_cmd: [0.0; 5],
        clearance_m: None,
        cmd: CmdMode::Track,
        limited: 0,
        plant_state: 2,
        plant_flags: 0,
        timing: Some(Timing {
            late_ns: 50_000,
            period_ns: 1_000_000,
            compute_ns: 20_000,
            miss: false,
        }),
    }
}

/// Writes `records` with the daemon's writer (lockstep: blocking, nothing dropped), pausing
/// `pause` after every `every` records so the writer finishes several chunks. Returns the file.
pub fn write_log(
    dir: &Path,
    info: RunInfo,
    records: &[CycleRecord],
    events: &[EventRecord],
    every: usize,
    pause: Duration,
) -> PathBuf {
    let cfg = LogConfig {
        dir: dir.to_path_buf(),
        flush_interval: Duration::from_millis(10),
        ..LogConfig::default()
    };
    let w = LogWriter::start(&cfg, info, true).expect("start the writer");
    for e in events {
        assert!(w.event(e.clone()));
    }
    for (i, r) in records.iter().enumerate() {
        assert!(w.cycle(r.clone()));
        if every > 0 && (i + 1) % every == 0 {
            std::thread::sleep(pause);
        }
    }
    let stats = w.finish().expect("finish the log");
    assert_eq!(stats.files.len(), 1);
    stats.files[0].clone()
}

/// Records of a real in-process closed loop (the daemon's controller and test plant) on
/// thesis-visibility with the test reference (`harness::joint_line_reference`), and that
/// reference. `max_cycles` bounds the run.
pub fn closed_loop_records(max_cycles: u64) -> (Scenario, model::Reference, Vec<CycleRecord>) {
    use control::{Controller, ControllerConfig};
    use harness::{joint_line_reference, run_closed_loop, IdealPlant};
    let mut sc = Scenario::resolve("thesis-visibility").unwrap();
    harness::goal_on_start_branch(&mut sc);
    sc.control.gain = 100.0;
    let r = joint_line_reference(&sc, 0.0).unwrap();
    let ctrl = Controller::new(
        ControllerConfig::from_scenario(&sc),
        sc.robot.clone(),
        daemon::reference::from_model(&r).unwrap(),
    );
    let mut plant = IdealPlant::new(&sc);
    let (_, recs) = run_closed_loop(&ctrl, &mut plant, max_cycles, Some(0.2));
    (sc, r, recs)
}
