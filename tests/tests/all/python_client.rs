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
