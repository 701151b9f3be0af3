//! `vservo-daemon` under hangs, stops, signals and restarts (issue: hardening): the hang monitor
//! catches a spinning stage and survives a SIGSTOP, SIGTERM ends every state, only the loop
//! thread is realtime, and a restart mid-path is refused by the start check. Each test has its
//! own iceoryx2 prefix; the processes run in lockstep unless the test is about realtime.

use crate::support::daemon::*;
use ipc_schema::Prefix;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// The test scenario's file with `[control]` keys added.
fn scenario_file(dir: &Path, control: &str) -> PathBuf {
    let text = model::scenario::builtin("thesis-visibility").expect("built-in");
    assert!(text.contains("\n[control]\n"));
    let text = text.replace("\n[control]\n", &format!("\n[control]\n{control}\n"));
    let p = dir.join("scenario.toml");
    std::fs::write(&p, text).unwrap();
    p
}

fn strings(a: &[&str]) -> Vec<String> {
    a.iter().map(|s| s.to_string()).collect()
}

#[test]
fn a_spinning_stage_is_caught_and_the_daemon_holds_and_exits_3_naming_it() {
    let dir = tmpdir("hang");
    let prefix = Prefix::unique("hang");
    let sc = scenario();
    let (rpath, _) = write_reference(&sc, &dir);
    let scen = scenario_file(&dir, "hang_timeout_ms = 200");
    let _plant = Proc::plant(&prefix, "lockstep", &[], &dir);
    let mut args = one_run(&rpath, "0.2", &dir.join("logs"));
    args.extend(strings(&[
        "--scenario",
        &scen.display().to_string(),
        "--test-spin-in",
        "cycle",
    ]));
    let mut d = Proc::daemon(&prefix, "lockstep", &args, &dir);
    let st = d.expect_exit(Duration::from_secs(30));
    let log = d.log_text();
    assert_eq!(st.code(), Some(daemon::monitor::HANG_EXIT_CODE), "{log}");
    assert!(log.contains("--test-spin-in cycle: spinning"), "{log}");
    assert!(
        log.contains("hang: the loop's cycle stage has run") && log.contains("holding and exiting"),
        "{log}"
    );
    assert!(!log.contains("hold not sent"), "{log}");
}

#[test]
fn a_sigstop_of_100_ms_is_not_a_hang_and_the_run_converges() {
    let dir = tmpdir("sigstop");
    let prefix = Prefix::unique("sigstop");
    let sc = scenario();
    let (rpath, _) = write_reference(&sc, &dir);
    let _plant = Proc::plant(&prefix, "lockstep", &[], &dir);
    let mut d = Proc::daemon(
        &prefix,
        "lockstep",
        &one_run(&rpath, "0.2", &dir.join("logs")),
        &dir,
    );
    wait_until(Duration::from_secs(30), "the run", || {
        d.log_text().contains("started on reference")
    });
    // the stop is the stimulus, not a guess at a speed: the monitor sees up to 100 ms in
    // whatever stage the loop was stopped in, under the default timeout
    d.signal(libc::SIGSTOP);
    std::thread::sleep(Duration::from_millis(100));
    d.signal(libc::SIGCONT);
    let st = d.expect_exit(Duration::from_secs(120));
    let log = d.log_text();
    assert_eq!(st.code(), Some(0), "{log}");
    assert!(!log.contains("hang:"), "{log}");
}

/// The daemon in one state; SIGTERM; how long until it exited (the test allows 5 s).
fn sigterm_time(state: &str) -> Duration {
    let dir = tmpdir(&format!("term-{state}"));
    let prefix = Prefix::unique("term");
    let sc = scenario();
    let (rpath, _) = write_reference(&sc, &dir);
    let r = rpath.display().to_string();
    let logs = dir.join("logs").display().to_string();
    let (clock, plant, args, wait_for): (&str, bool, Vec<&str>, &str) = match state {
        "idle, no plant" => ("lockstep", false, vec![], "vservo-daemon on prefix"),
        "ready, lockstep, no plant" => ("lockstep", false, vec!["--reference", &r], "on prefix"),
        "tracking, lockstep" => (
            "lockstep",
            true,
            vec!["--reference", &r, "--start", "--log-dir", &logs],
            "started on reference",
        ),
        "tracking, realtime" => (
            "realtime",
            true,
            vec![
                "--reference",
                &r,
                "--start",
                "--rt-priority",
                "0",
                "--no-mlock",
                "--log-dir",
                &logs,
            ],
            "started on reference",
        ),
        "spinning in start" => (
            "lockstep",
            true,
            vec!["--reference", &r, "--start", "--test-spin-in", "start"],
            "--test-spin-in start: spinning",
        ),
        other => panic!("{other}"),
    };
    let _plant = plant.then(|| Proc::plant(&prefix, clock, &[], &dir));
    let mut d = Proc::daemon(&prefix, clock, &strings(&args), &dir);
    wait_until(Duration::from_secs(30), state, || {
        d.log_text().contains(wait_for)
    });
    let t0 = Instant::now();
    d.signal(libc::SIGTERM);
    let st = d.expect_exit(Duration::from_secs(5));
    let took = t0.elapsed();
    let log = d.log_text();
    eprintln!("SIGTERM while {state}: exited {st} after {took:?}");
    if state == "spinning in start" {
        // the stuck loop cannot read the flag: the monitor ends it
        assert_eq!(st.code(), Some(daemon::monitor::HANG_EXIT_CODE), "{log}");
    } else {
        assert_eq!(st.code(), Some(0), "{state}: {log}");
        // a clean exit leaves no dead node behind (the monitor's included)
        let report = ipc_schema::conn::cleanup_stale(&prefix).expect("cleanup");
        assert_eq!(report.dead, 0, "{state}: {report:?}");
    }
    took
}

#[test]
fn sigterm_stops_the_daemon_in_every_state_within_5_s() {
    for state in [
        "idle, no plant",
        "ready, lockstep, no plant",
        "tracking, lockstep",
        "tracking, realtime",
        "spinning in start",
    ] {
        let took = sigterm_time(state);
        assert!(took < Duration::from_secs(5), "{state}: {took:?}");
    }
}

/// The scheduling policy of every thread of `pid`, by thread name (`/proc/PID/task/*/stat`,
/// field 41).
fn thread_policies(pid: i32) -> Vec<(String, u32)> {
    let mut v = Vec::new();
    for e in std::fs::read_dir(format!("/proc/{pid}/task"))
        .unwrap()
        .flatten()
    {
        let comm = std::fs::read_to_string(e.path().join("comm")).unwrap_or_default();
        let Ok(stat) = std::fs::read_to_string(e.path().join("stat")) else {
            continue;
        };
        let Some((_, rest)) = stat.rsplit_once(')') else {
            continue;
        };
        // fields after the comm start at field 3 (state); policy is field 41
        let policy = rest
            .split_whitespace()
            .nth(41 - 3)
            .and_then(|p| p.parse().ok());
        if let Some(p) = policy {
            v.push((comm.trim().to_string(), p));
        }
    }
    v
}

#[test]
fn only_the_loop_thread_runs_sched_fifo_not_the_log_writer_or_the_monitor() {
    let dir = tmpdir("fifo");
    let prefix = Prefix::unique("fifo");
    let sc = scenario();
    let (rpath, _) = write_reference(&sc, &dir);
    let _plant = Proc::plant(&prefix, "realtime", &[], &dir);
    let args = strings(&[
        "--reference",
        &rpath.display().to_string(),
        "--start",
        "--rt-priority",
        "10",
        "--no-mlock",
        "--log-dir",
        &dir.join("logs").display().to_string(),
    ]);
    let d = Proc::daemon(&prefix, "realtime", &args, &dir);
    wait_until(Duration::from_secs(30), "the run and its log", || {
        d.log_text().contains("started on reference") && !mcap_files(&dir.join("logs")).is_empty()
    });
    let log = d.log_text();
    if log.contains("SCHED_FIFO not permitted") {
        eprintln!("SCHED_FIFO not permitted here: only the policy of the other threads is checked");
    }
    let threads = thread_policies(d.pid());
    eprintln!("threads: {threads:?}");
    let fifo: Vec<&String> = threads
        .iter()
        .filter(|(_, p)| *p == libc::SCHED_FIFO as u32)
        .map(|(n, _)| n)
        .collect();
    assert!(
        fifo.len() <= 1,
        "more than one realtime thread: {threads:?}"
    );
    assert!(
        threads.iter().any(|(n, _)| n == "hang-monitor"),
        "{threads:?}"
    );
    for (n, p) in &threads {
        if n == "hang-monitor" || n.contains("log") {
            assert_ne!(*p, libc::SCHED_FIFO as u32, "{n} is realtime: {threads:?}");
        }
    }
    if log.contains("SCHED_FIFO: on") {
        assert_eq!(fifo.len(), 1, "the loop thread: {threads:?}");
    }
}

#[test]
fn a_restarted_daemon_refuses_to_start_the_same_reference_from_mid_path() {
    let dir = tmpdir("restart");
    let prefix = Prefix::unique("restart");
    let sc = scenario();
    let (rpath, reference) = write_reference(&sc, &dir);
    let _plant = Proc::plant(&prefix, "lockstep", &[], &dir);
    let logs = dir.join("logs");
    let mut first = Proc::daemon(
        &prefix,
        "lockstep",
        &strings(&[
            "--reference",
            &rpath.display().to_string(),
            "--start",
            "--log-dir",
            &logs.display().to_string(),
            "--log-flush-ms",
            "10",
        ]),
        &dir,
    );
    // mid-path: a third of the reference's time on the plant's clock (lockstep: the log's run
    // time is the plant's)
    let mid = reference.duration_s / 3.0;
    wait_until(Duration::from_secs(60), "mid-path", || {
        mcap_files(&logs).first().is_some_and(|f| {
            runlog::reader::read_log(f, runlog::reader::Topics::ALL)
                .ok()
                .and_then(|l| l.cycles.last().map(|c| c.t_s))
                .is_some_and(|t| t > mid)
        })
    });
    first.signal(libc::SIGKILL);
    let _ = first.expect_exit(Duration::from_secs(5));
    let mut second = Proc::daemon(
        &prefix,
        "lockstep",
        &strings(&[
            "--reference",
            &rpath.display().to_string(),
            "--start",
            "--no-log",
        ]),
        &dir,
    );
    let st = second.expect_exit(Duration::from_secs(30));
    let log = second.log_text();
    assert_eq!(st.code(), Some(1), "{log}");
    assert!(
        log.contains("the start check refused: feature")
            && log.contains(
                "px from the reference's start image s*(0), more than start_tolerance_px = 10"
            ),
        "{log}"
    );
}

#[test]
fn out_of_range_flags_of_the_daemon_and_the_plant_are_refused_with_the_range() {
    for (bin_name, args) in [
        ("vservo-daemon", vec!["--log-capacity", "1000000000000"]),
        ("vservo-daemon", vec!["--settle-s", "nan"]),
        ("vservo-daemon", vec!["--log-max-mib", "0"]),
        ("vservo-daemon", vec!["--log-flush-ms", "5000"]),
        ("vservo-daemon", vec!["--cpu", "5000"]),
        ("vservo-daemon", vec!["--duration-s=-1"]),
        ("vservo-daemon", vec!["--bench-loop", "1e300"]),
        ("vservo-daemon", vec!["--rt-priority", "1000"]),
        ("vservo-plant", vec!["--servo-bandwidth-hz", "1e300"]),
        ("vservo-plant", vec!["--noise-px=-1"]),
        ("vservo-plant", vec!["--watchdog-ms", "inf"]),
        ("vservo-plant", vec!["--camera-rate-hz", "0"]),
        ("vservo-plant", vec!["--lockstep-repeat-ms", "0"]),
        ("vservo-plant", vec!["--camera-latency-frames", "5000"]),
    ] {
        let o = std::process::Command::new(bin(bin_name))
            .args(&args)
            .output()
            .expect("run");
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{bin_name} {args:?}: {err}");
        assert!(
            err.contains(&format!("for '{}", args[0].split('=').next().unwrap()))
                && (err.contains("is outside [") || err.contains("is not in ")),
            "{bin_name} {args:?}: {err}"
        );
    }
}
