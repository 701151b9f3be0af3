//! One owner per prefix and per run folder, and supervision (issue 15, items 4 and 5): a second
//! daemon or plant on a live prefix is refused, a SIGKILLed one does not block a restart, a run
//! folder in use is refused, a scenario's name cannot write outside `runs/`, SIGHUP stops `demo`
//! and the plant cleanly, and a killed `demo` leaves no child behind.
//!
//! The demos here run a scenario that cannot end by itself within the test (classical-small with
//! gain 0.001 and `max_duration_s` = 3600, realtime), so "the run is still going when the signal
//! arrives" holds by construction, not by timing.

use crate::support::daemon::{pid_alive, wait_until, Proc};
use crate::support::tmpdir;
use crate::support::tools::root;
use ipc_schema::{cleanup_stale, live_owner, DaemonControl, Ipc, PlantControl, Prefix};
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::time::Duration;

const WAIT: Duration = Duration::from_secs(30);

/// The process of `role` in lockstep on `prefix` (it waits for its peer, so it runs until
/// stopped).
fn start(role: &str, prefix: &Prefix, dir: &Path) -> Proc {
    let mut args: Vec<String> = ["--prefix", prefix.as_str(), "--clock", "lockstep"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    if role == "vservo-daemon" {
        args.push("--no-log".into());
    }
    Proc::spawn(role, &args, &[], dir)
}

/// Waits until `pid` holds the node of `role` on `prefix`.
fn wait_owner(prefix: &Prefix, role: &str, p: &Proc) {
    wait_until(
        WAIT,
        &format!("{role} (pid {}) to own {prefix}", p.pid()),
        || {
            live_owner(prefix, role)
                .unwrap()
                .is_some_and(|o| o.pid == p.pid())
        },
    );
}

#[test]
fn a_second_daemon_or_plant_on_a_live_prefix_is_refused_naming_the_first() {
    for role in ["vservo-daemon", "vservo-plant"] {
        let dir = tmpdir("owner");
        let prefix = Prefix::unique("owner");
        let mut first = start(role, &prefix, &dir);
        wait_owner(&prefix, role, &first);
        let mut second = start(role, &prefix, &dir);
        let st = second.expect_exit(WAIT);
        let log = second.log_text();
        assert_eq!(st.code(), Some(1), "{role}: {log}");
        assert!(
            log.contains(&format!("another {role} is running on prefix {prefix}"))
                && log.contains(&format!("pid {}", first.pid()))
                && log.contains(&format!("\"{role}@{prefix}\"")),
            "{role}: the refusal must name the running process: {log}"
        );
        // the first is untouched and still the owner
        assert!(first.child.try_wait().unwrap().is_none(), "{role} died");
        assert_eq!(
            live_owner(&prefix, role).unwrap().map(|o| o.pid),
            Some(first.pid())
        );
        first.signal(libc::SIGTERM);
        assert_eq!(first.expect_exit(WAIT).code(), Some(0), "{role}");
    }
}

/// Waits until the process of `role` on `prefix` answers its control service (fully up).
fn wait_up(prefix: &Prefix, role: &str) {
    let ipc = Ipc::builder(prefix, "test-client")
        .cleanup_stale(false)
        .create()
        .unwrap();
    let t = Duration::from_millis(500);
    wait_until(
        WAIT,
        &format!("{role} to answer its control service"),
        || {
            if role == "vservo-daemon" {
                ipc.client::<DaemonControl>()
                    .is_ok_and(|mut c| c.status(t).is_ok())
            } else {
                ipc.client::<PlantControl>()
                    .is_ok_and(|mut c| c.status(t).is_ok())
            }
        },
    );
}

#[test]
fn a_sigkilled_daemon_or_plant_does_not_block_a_new_one() {
    // killed while it creates its services (just after its node exists), and once fully up
    for up in [false, true] {
        for role in ["vservo-daemon", "vservo-plant"] {
            let dir = tmpdir("stale");
            let prefix = Prefix::unique("stale");
            let mut dead = start(role, &prefix, &dir);
            wait_owner(&prefix, role, &dead);
            if up {
                wait_up(&prefix, role);
            }
            dead.signal(libc::SIGKILL);
            assert!(!dead.expect_exit(WAIT).success());
            // its node is left behind, dead; the next one cleans it and starts
            let mut next = start(role, &prefix, &dir);
            wait_owner(&prefix, role, &next);
            wait_up(&prefix, role);
            next.signal(libc::SIGTERM);
            let st = next.expect_exit(WAIT);
            assert_eq!(st.code(), Some(0), "{role}: {}", next.log_text());
            // and the role is free again
            assert!(live_owner(&prefix, role).unwrap().is_none(), "{role}");
        }
    }
}

#[test]
fn sighup_stops_the_plant_cleanly() {
    let dir = tmpdir("plant-hup");
    let prefix = Prefix::unique("plant-hup");
    let mut plant = start("vservo-plant", &prefix, &dir);
    wait_owner(&prefix, "vservo-plant", &plant);
    plant.signal(libc::SIGHUP);
    let st = plant.expect_exit(WAIT);
    assert_eq!(st.code(), Some(0), "{st:?}: {}", plant.log_text());
    assert!(plant.log_text().contains("stopped after"));
    assert_eq!(cleanup_stale(&prefix).unwrap().dead, 0);
}

/// classical-small named `name`, with gain 0.001 and one hour of run: it runs until stopped.
fn endless_scenario(dir: &Path, name: &str) -> PathBuf {
    scenario_copy(dir, name, true)
}

/// classical-small under another `name`; `endless`: gain 0.001 and `max_duration_s` = 3600.
fn scenario_copy(dir: &Path, name: &str, endless: bool) -> PathBuf {
    let text = std::fs::read_to_string(root().join("scenarios/classical-small.toml")).unwrap();
    let mut text = text.replace(
        "name = \"classical-small\"",
        &format!("name = {}", toml_string(name)),
    );
    assert!(text.contains(&toml_string(name)));
    if endless {
        assert!(text.contains("gain = 1.0\n"));
        text = text.replace("gain = 1.0\n", "gain = 0.001\nmax_duration_s = 3600.0\n");
    }
    let p = dir.join("scenario.toml");
    std::fs::write(&p, text).unwrap();
    p
}

fn toml_string(s: &str) -> String {
    serde_json::to_string(s).unwrap()
}

/// `vservo demo SCENARIO EXTRA...` in `cwd`, its stderr in a log file in `dir`.
fn demo(scenario: &Path, extra: &[&str], cwd: &Path, dir: &Path) -> Proc {
    let mut args = vec![
        "demo".to_string(),
        scenario.display().to_string(),
        "--no-plots".into(),
    ];
    args.extend(extra.iter().map(|s| s.to_string()));
    Proc::spawn_in("vservo", &args, cwd, dir)
}

/// The pids the demo printed for its plant and daemon.
fn children(d: &Proc) -> (i32, i32) {
    let mut pids = None;
    wait_until(WAIT, "the demo's child pids", || {
        let log = d.log_text();
        let num = |key: &str| -> Option<i32> {
            let rest = &log[log.find(key)? + key.len()..];
            rest.split(|c: char| !c.is_ascii_digit())
                .next()?
                .parse()
                .ok()
        };
        pids = num("vservo-plant pid ").zip(num("vservo-daemon pid "));
        pids.is_some()
    });
    pids.unwrap()
}

/// Waits until the demo's daemon has accepted the start ("daemon: ..." on its stderr).
fn wait_started(d: &Proc) {
    wait_until(WAIT, "the demo's run to start", || {
        d.log_text().lines().any(|l| l.starts_with("daemon: "))
    });
}

fn summary(out: &Path) -> Value {
    let text = std::fs::read_to_string(out.join("summary.json"))
        .unwrap_or_else(|e| panic!("{}/summary.json: {e}", out.display()));
    serde_json::from_str(&text).unwrap()
}

#[test]
fn sighup_to_demo_stops_its_children_and_writes_the_summary() {
    let dir = tmpdir("demo-hup");
    let out = dir.join("run");
    let sc = endless_scenario(&dir, "endless");
    let mut d = demo(&sc, &["--out", out.to_str().unwrap()], &root(), &dir);
    let (plant, daemon) = children(&d);
    wait_started(&d);
    d.signal(libc::SIGHUP);
    let st = d.expect_exit(WAIT);
    let log = d.log_text();
    // 128 + SIGHUP, and it says so: the demo was not killed by the signal
    assert_eq!(st.code(), Some(129), "{st:?}: {log}");
    assert!(log.contains("interrupted by SIGHUP"), "{log}");
    for (name, pid) in [("plant", plant), ("daemon", daemon)] {
        assert!(!pid_alive(pid), "the {name} (pid {pid}) is still running");
    }
    let s = summary(&out);
    assert!(s["cycles"].as_u64().unwrap() > 0, "{s}");
    assert_eq!(s["complete"], true, "the daemon finished its log: {s}");
    assert!(out.join("run.mcap").is_file());
}

#[test]
fn a_sigkilled_demo_leaves_no_orphaned_child() {
    let dir = tmpdir("demo-kill");
    let sc = endless_scenario(&dir, "endless");
    let out = dir.join("run");
    let mut d = demo(&sc, &["--out", out.to_str().unwrap()], &root(), &dir);
    let (plant, daemon) = children(&d);
    assert!(pid_alive(plant) && pid_alive(daemon));
    d.signal(libc::SIGKILL);
    d.expect_exit(WAIT);
    // PR_SET_PDEATHSIG: the kernel sends them SIGTERM; they stop on it
    wait_until(WAIT, "the demo's children to exit", || {
        !pid_alive(plant) && !pid_alive(daemon)
    });
}

#[test]
fn a_second_demo_on_the_same_out_folder_is_refused_and_the_first_log_is_intact() {
    let dir = tmpdir("demo-twice");
    let out = dir.join("run");
    let sc = endless_scenario(&dir, "endless");
    let args = ["--out", out.to_str().unwrap()];
    let mut first = demo(&sc, &args, &root(), &dir);
    wait_started(&first);
    let mut second = demo(&sc, &args, &root(), &dir);
    let st = second.expect_exit(WAIT);
    let log = second.log_text();
    assert_eq!(st.code(), Some(1), "{log}");
    assert!(
        log.contains("is in use by another vservo demo")
            && log.contains(&format!("pid {}", first.pid())),
        "the refusal must name the first demo: {log}"
    );
    assert!(first.child.try_wait().unwrap().is_none(), "the first died");
    first.signal(libc::SIGINT);
    assert_eq!(first.expect_exit(WAIT).code(), Some(130));
    // one log, whole: consecutive cycles, complete, and no second part
    let s = summary(&out);
    assert_eq!(s["complete"], true, "{s}");
    let log = runlog::reader::read_log(&out.join("run.mcap"), runlog::reader::Topics::ALL).unwrap();
    assert_eq!(log.cycles.len() as u64, s["cycles"].as_u64().unwrap());
    assert!(log.cycles.windows(2).all(|w| w[1].cycle == w[0].cycle + 1));
    assert!(!out.join("log").exists(), "a second log part was written");
}

#[test]
fn a_scenario_named_dot_dot_x_writes_nothing_outside_the_runs_folder() {
    // the demo runs in sandbox/cwd; "runs/../../x-<time>" would be sandbox/x-<time>
    let sandbox = tmpdir("demo-name");
    let cwd = sandbox.join("cwd");
    std::fs::create_dir_all(&cwd).unwrap();
    let files = tmpdir("demo-name-files");
    let sc = scenario_copy(&files, "../../x", false);
    let mut d = demo(&sc, &["--lockstep"], &cwd, &files);
    let st = d.expect_exit(Duration::from_secs(300));
    assert!(st.success(), "{st:?}: {}", d.log_text());
    let names = |p: &Path| -> Vec<String> {
        let mut v: Vec<String> = std::fs::read_dir(p)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().to_string())
            .collect();
        v.sort();
        v
    };
    assert_eq!(
        names(&sandbox),
        ["cwd"],
        "written outside the working folder"
    );
    assert_eq!(names(&cwd), ["runs"]);
    let runs = names(&cwd.join("runs"));
    assert_eq!(runs.len(), 1, "{runs:?}");
    assert!(runs[0].starts_with("___.._x-"), "{runs:?}");
    assert_eq!(
        summary(&cwd.join("runs").join(&runs[0]))["outcome"],
        "converged"
    );
}
