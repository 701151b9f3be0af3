//! The Python client (`clients/python`, `mcap` pinned in its requirements.txt) on logs the real
//! processes write: the README's example reads a log cut by a SIGKILL up to its last flush.

use crate::support::daemon::*;
use crate::support::python::{python, script};
use ipc_schema::Prefix;
use runlog::reader::{read_log, Topics};
use std::time::Duration;

#[test]
fn read_cut_log_py_reads_a_sigkill_cut_log_up_to_its_last_flush() {
    let Some(py) = python("read_cut_log_py_reads_a_sigkill_cut_log_up_to_its_last_flush") else {
        return;
    };
    let dir = tmpdir("pycut");
    let prefix = Prefix::unique("pycut");
    let sc = scenario();
    let (rpath, _) = write_reference(&sc, &dir);
    let logs = dir.join("logs");
    let _plant = Proc::plant(&prefix, "realtime", &[], &dir);
    let args: Vec<String> = [
        "--reference",
        rpath.to_str().unwrap(),
        "--start",
        "--rt-priority",
        "0",
        "--no-mlock",
        "--log-flush-ms",
        "100",
        "--log-dir",
        logs.to_str().unwrap(),
    ]
    .map(String::from)
    .to_vec();
    let mut d = Proc::daemon(&prefix, "realtime", &args, &dir);
    // SIGKILL once two flushes are on disk, mid-run (the run lasts about 9 s)
    wait_until(Duration::from_secs(60), "two flushed chunks", || {
        mcap_files(&logs)
            .first()
            .and_then(|f| read_log(f, Topics::ALL).ok())
            .is_some_and(|l| l.cycles.last().is_some_and(|r| r.t_s >= 0.2))
    });
    d.signal(libc::SIGKILL);
    let _ = d.expect_exit(Duration::from_secs(10));
    let files = mcap_files(&logs);
    let rust = read_log(&files[0], Topics::ALL).unwrap();
    assert!(!rust.complete, "the SIGKILL left a complete log");
    let last = rust.cycles.last().expect("cycles before the cut");
    let o = std::process::Command::new(&py)
        .arg(script("read_cut_log.py"))
        .arg(&files[0])
        .output()
        .expect("run python");
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "read_cut_log.py failed:\n{stderr}");
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).expect("one JSON line");
    // every message up to the last flush, as vservo's own reader reads it
    let topic = |t: &str| j["topics"][t].as_u64().unwrap_or(0) as usize;
    assert!(j["messages"].as_u64().unwrap() > 0, "{j}");
    assert_eq!(topic(runlog::record::TOPIC_CYCLE), rust.cycles.len(), "{j}");
    assert_eq!(topic(runlog::record::TOPIC_POSE), rust.poses.len(), "{j}");
    assert_eq!(topic(runlog::record::TOPIC_EVENT), rust.events.len(), "{j}");
    assert_eq!(j["last_cycle"]["cycle"], last.cycle, "{j}");
    // then the exception at the cut, caught
    let cut = j["cut"]
        .as_str()
        .unwrap_or_else(|| panic!("no cut reported: {j}"));
    assert!(
        cut.starts_with("RecordLengthLimitExceeded") || cut.starts_with("EndOfFile"),
        "{cut}"
    );
    assert!(stderr.contains("cut short"), "{stderr}");
}

/// `clients/python/examples/<name>` run by `py` with `args`, stdout piped, stderr to a file in
/// `dir`; SIGKILLed if the test dies.
fn example(
    py: &std::path::Path,
    name: &str,
    args: &[&str],
    dir: &std::path::Path,
) -> std::process::Child {
    let err = std::fs::File::create(dir.join(format!("{name}.stderr"))).expect("stderr file");
    let mut cmd = std::process::Command::new(py);
    cmd.arg(script("examples").join(name))
        .args(args)
        .stdout(std::process::Stdio::piped())
        .stderr(err);
    ipc_schema::supervise::die_with_parent(&mut cmd, libc::SIGKILL);
    cmd.spawn().unwrap_or_else(|e| panic!("spawn {name}: {e}"))
}

/// Every JSON line `child` printed, after it exited (panics with its stderr on a failure).
fn json_lines(
    child: std::process::Child,
    name: &str,
    dir: &std::path::Path,
) -> Vec<serde_json::Value> {
    let o = child.wait_with_output().expect("wait for python");
    let stderr = std::fs::read_to_string(dir.join(format!("{name}.stderr"))).unwrap_or_default();
    assert!(
        o.status.success(),
        "{name} failed ({}):\n{stderr}",
        o.status
    );
    String::from_utf8_lossy(&o.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("{name}: {l:?}: {e}")))
        .collect()
}

#[test]
fn the_python_examples_subscribe_and_load_and_start_a_run_against_a_lockstep_plant_and_daemon() {
    let test = "the_python_examples_subscribe_and_load_and_start_a_run_against_a_lockstep_plant_and_daemon";
    let Some(py) = python(test) else {
        return;
    };
    let dir = tmpdir("pykit");
    let prefix = Prefix::unique("pykit");
    let p = prefix.to_string();
    let sc = scenario();
    let (rpath, r) = write_reference(&sc, &dir);
    let logs = dir.join("logs");
    // the subscriber starts first: it creates the plant's topics, with vservo's attribute and
    // QoS, and the plant must still start on them
    let mut sub = example(
        &py,
        "subscribe.py",
        &[
            "--prefix",
            &p,
            "--ticks",
            "3000",
            "--every",
            "500",
            "--timeout-s",
            "300",
        ],
        &dir,
    );
    let mut first = String::new();
    std::io::BufRead::read_line(
        &mut std::io::BufReader::new(sub.stdout.as_mut().unwrap()),
        &mut first,
    )
    .unwrap();
    assert_eq!(
        first.trim(),
        r#"{"ready": true}"#,
        "subscribe.py did not open its topics"
    );
    let mut plant = Proc::plant(&prefix, "lockstep", &[], &dir);
    let daemon_args: Vec<String> = ["--rt-priority", "0", "--no-mlock", "--log-dir"]
        .map(String::from)
        .into_iter()
        .chain([logs.display().to_string()])
        .collect();
    let mut d = Proc::daemon(&prefix, "lockstep", &daemon_args, &dir);
    let load = example(
        &py,
        "load_and_start.py",
        &[
            "--prefix",
            &p,
            "--reference",
            rpath.to_str().unwrap(),
            "--timeout-s",
            "300",
        ],
        &dir,
    );
    let lines = json_lines(load, "load_and_start.py", &dir);
    // the Python FNV-1a id is Rust's, and the daemon accepted it
    let id = daemon::reference::to_wire(&r).unwrap().header.reference_id;
    assert_eq!(lines[0]["reference_id"].as_u64(), Some(id), "{lines:?}");
    assert_eq!(lines[1]["request"], "load_reference", "{lines:?}");
    assert_eq!(lines[1]["ok"], true, "{lines:?}");
    assert_eq!(lines[1]["state"], "Ready", "{lines:?}");
    assert_eq!(lines[1]["reference_id"].as_u64(), Some(id), "{lines:?}");
    assert_eq!(lines[2]["state"], "Tracking", "{lines:?}");
    let last = lines.last().unwrap();
    assert_eq!(last["state"], "Converged", "{lines:?}");
    assert_eq!(last["runs"], 1, "{lines:?}");
    let summary = json_lines(sub, "subscribe.py", &dir).pop().unwrap();
    d.signal(libc::SIGTERM);
    assert!(
        d.expect_exit(Duration::from_secs(20)).success(),
        "{}",
        d.log_text()
    );
    plant.signal(libc::SIGTERM);
    let _ = plant.expect_exit(Duration::from_secs(20));
    // ticks advanced (a lone lockstep plant only repeats tick 0)
    assert!(
        summary["joint_state"]["distinct_ticks"].as_u64() >= Some(3000),
        "{summary}"
    );
    for topic in ["joint_state", "features"] {
        assert!(
            summary[topic]["distinct_ticks"].as_u64() > Some(1),
            "{summary}"
        );
        assert!(
            summary[topic]["last_tick"].as_u64() >= Some(2999),
            "{summary}"
        );
    }
    // what Python decoded is what the daemon logged for the same plant tick
    let log = read_log(&mcap_files(&logs)[0], Topics::ALL).unwrap();
    let mut compared = 0;
    for (tick, k) in summary["kept"].as_object().unwrap() {
        let tick: u64 = tick.parse().unwrap();
        let Some(c) = log.cycles.iter().find(|c| c.tick == tick) else {
            continue;
        };
        let (Some(q), Some(qpy)) = (c.q, k["q"].as_array()) else {
            continue;
        };
        for (i, x) in qpy.iter().enumerate() {
            let x = x.as_f64().unwrap();
            assert!(
                (x - q[i]).abs() <= runlog::record::RES_RAD,
                "tick {tick} q{i}: {x} vs {}",
                q[i]
            );
        }
        if let Some(spy) = k["s_px"].as_array() {
            for (j, uv) in spy.iter().enumerate() {
                let Some(s) = c.s_px[j] else { continue };
                for a in 0..2 {
                    let x = uv[a].as_f64().unwrap();
                    assert!(
                        (x - s[a]).abs() <= runlog::record::RES_PX,
                        "tick {tick} s{j}: {x} vs {}",
                        s[a]
                    );
                }
            }
        }
        compared += 1;
    }
    assert!(
        compared >= 3,
        "only {compared} ticks compared with the log: {summary}"
    );
}
