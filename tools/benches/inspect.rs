//! Speed of `vservo inspect` on a realistic log: `cargo bench -p tools --bench inspect`
//! (`VSERVO_INSPECT_N` cycles, default 1 000 000). The records are those of a real in-process
//! closed loop on thesis-visibility (the daemon's controller and test plant), repeated with
//! realtime timing added; the log is written by the daemon's `LogWriter`, then the release
//! `vservo inspect --json` is timed, process start included. Prints the figures.

use control::{Controller, ControllerConfig};
use harness::{goal_on_start_branch, joint_line_reference, run_closed_loop, IdealPlant};
use runlog::record::{CycleRecord, Timing};
use runlog::writer::{LogConfig, LogWriter, RunInfo};
use std::process::Command;
use std::time::{Duration, Instant};

fn main() {
    let n: u64 = std::env::var("VSERVO_INSPECT_N")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(1_000_000);
    let mut sc = model::Scenario::resolve("thesis-visibility").expect("embedded scenario");
    goal_on_start_branch(&mut sc);
    let r = joint_line_reference(&sc, 0.0).expect("reference");
    let ctrl = Controller::new(
        ControllerConfig::from_scenario(&sc),
        sc.robot.clone(),
        daemon::reference::from_model(&r).expect("run reference"),
    );
    let (_, base) = run_closed_loop(&ctrl, &mut IdealPlant::new(&sc), 20_000, Some(0.001));

    let dir = std::env::temp_dir().join(format!("vservo-bench-inspect-{}", std::process::id()));
    let cfg = LogConfig {
        dir: dir.clone(),
        flush_interval: Duration::from_millis(10),
        ..LogConfig::default()
    };
    let info = RunInfo::for_scenario(
        &sc,
        &sc.estimated_intrinsics,
        r.d_star_m,
        r.to_json().into(),
        "bench",
        "realtime",
    );
    let t0 = Instant::now();
    let w = LogWriter::start(&cfg, info, true).expect("start the log writer");
    let mut json_bytes = 0usize;
    for c in 0..n {
        let mut x: CycleRecord = base[(c as usize) % base.len()].clone();
        x.cycle = c;
        x.t_s = c as f64 * 1e-3;
        x.timing = Some(Timing {
            late_ns: 40_000 + (c as i64 * 7919) % 90_000,
            period_ns: 1_000_000 + (c * 104_729) % 60_000 - 30_000,
            compute_ns: 15_000 + (c * 31) % 9_000,
            miss: false,
        });
        if c < 1000 {
            json_bytes += serde_json::to_string(&x).expect("json").len();
        }
        assert!(w.cycle(x), "the writer took every record");
    }
    let stats = w.finish().expect("finish the log");
    let write_s = t0.elapsed().as_secs_f64();
    let path = &stats.files[0];
    let bytes = std::fs::metadata(path).expect("log").len();

    let exe = env!("CARGO_BIN_EXE_vservo");
    let mut best = f64::INFINITY;
    for _ in 0..3 {
        let t0 = Instant::now();
        let out = Command::new(exe)
            .args(["inspect", "--json"])
            .arg(path)
            .output()
            .expect("run vservo inspect");
        let s = t0.elapsed().as_secs_f64();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let j: serde_json::Value = serde_json::from_slice(&out.stdout).expect("JSON");
        assert_eq!(j["cycles"].as_u64(), Some(n));
        println!("inspect --json: {s:.3} s = {:.0} cycles/s", n as f64 / s);
        best = best.min(s);
    }
    println!(
        "{n} cycles: {:.1} B/cycle on disk, {:.0} B/cycle JSON, written in {write_s:.2} s; \
         inspect best of 3: {best:.3} s = {:.0} cycles/s (process start included)",
        bytes as f64 / n as f64,
        json_bytes as f64 / 1000.0_f64.min(n as f64),
        n as f64 / best
    );
    let _ = std::fs::remove_dir_all(&dir);
}
