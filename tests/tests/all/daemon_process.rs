//! `vservo-daemon` as a process: SIGTERM and SIGKILL leave readable logs, SIGHUP re-reads the
//! reference, sd_notify reaches a NOTIFY_SOCKET (the unit files: deploy.rs). Every test uses its
//! own iceoryx2 prefix.

use crate::support::daemon::*;
use ipc_schema::{Ipc, Prefix};
use runlog::reader::{read_log, Topics};
use std::os::unix::net::UnixDatagram;
use std::time::{Duration, Instant};

fn realtime_daemon(prefix: &Prefix, dir: &std::path::Path, rpath: &std::path::Path) -> Proc {
    let args: Vec<String> = [
        "--reference",
        &rpath.display().to_string(),
        "--start",
        "--rt-priority",
        "0",
        "--no-mlock",
        "--log-flush-ms",
        "200",
        "--log-dir",
        &dir.join("logs").display().to_string(),
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    Proc::daemon(prefix, "realtime", &args, dir)
}

#[test]
fn sigterm_leaves_a_complete_log_with_one_message_per_cycle() {
    let dir = tmpdir("dterm");
    let prefix = Prefix::unique("dterm");
    let sc = scenario();
    let (rpath, _) = write_reference(&sc, &dir);
    let _plant = Proc::plant(&prefix, "realtime", &[], &dir);
    let mut d = realtime_daemon(&prefix, &dir, &rpath);
    wait_until(Duration::from_secs(20), "the log file", || {
        !mcap_files(&dir.join("logs")).is_empty()
    });
    std::thread::sleep(Duration::from_millis(1500));
    d.signal(libc::SIGTERM);
    let st = d.expect_exit(Duration::from_secs(10));
    assert_eq!(st.code(), Some(0), "{}", d.log_text());
    let files = mcap_files(&dir.join("logs"));
    assert_eq!(files.len(), 1);
    let bytes = std::fs::read(&files[0]).unwrap();
    // the mcap crate's own reader: a complete file with a summary
    let summary = mcap::Summary::read(&bytes)
        .unwrap()
        .expect("a summary: the file is complete");
    let log = read_log(&files[0], Topics::ALL).unwrap();
    assert!(log.complete && log.truncated.is_none());
    let n = log.cycles.len();
    assert!(n > 1000, "{n} cycles in 1.5 s");
    // one cycle message per cycle: numbered 0..n without gaps or repeats
    assert!(log
        .cycles
        .iter()
        .enumerate()
        .all(|(i, r)| r.cycle == i as u64));
    let stats = summary.stats.expect("statistics");
    let cycle_channel = summary
        .channels
        .values()
        .find(|c| c.topic == runlog::record::TOPIC_CYCLE)
        .unwrap()
        .id;
    assert_eq!(stats.channel_message_counts[&cycle_channel], n as u64);
    // realtime records carry their timing
    assert!(log.cycles.iter().all(|r| r.timing.is_some()));
    assert!(log.events.iter().any(|e| e.event == runlog::EventKind::End));
}

#[test]
fn sigkill_after_n_seconds_leaves_at_least_n_minus_1_seconds() {
    let n_s = 3.0;
    let dir = tmpdir("dkill");
    let prefix = Prefix::unique("dkill");
    let sc = scenario();
    let (rpath, _) = write_reference(&sc, &dir);
    let _plant = Proc::plant(&prefix, "realtime", &[], &dir);
    let mut d = realtime_daemon(&prefix, &dir, &rpath);
    wait_until(Duration::from_secs(20), "the log file", || {
        !mcap_files(&dir.join("logs")).is_empty()
    });
    std::thread::sleep(Duration::from_secs_f64(n_s));
    d.signal(libc::SIGKILL);
    let _ = d.expect_exit(Duration::from_secs(5));
    let files = mcap_files(&dir.join("logs"));
    let log = read_log(&files[0], Topics::ALL).unwrap();
    assert!(!log.complete);
    let last = log.cycles.last().expect("cycles").t_s;
    assert!(
        last >= n_s - 1.0,
        "only {last:.3} s readable after a SIGKILL at {n_s} s"
    );
    assert!(log.attachments.contains_key("reference.json"));
}

#[test]
fn sighup_rereads_the_reference_for_the_next_run() {
    let dir = tmpdir("dhup");
    let prefix = Prefix::unique("dhup");
    let sc = scenario();
    let (rpath, r1) = write_reference(&sc, &dir);
    let args: Vec<String> = [
        "--prefix",
        prefix.as_str(),
        "--clock",
        "lockstep",
        "--no-log",
        "--reference",
    ]
    .iter()
    .map(|s| s.to_string())
    .chain([rpath.display().to_string()])
    .collect();
    let mut d = Proc::spawn("vservo-daemon", &args, &[], &dir);
    let ipc = Ipc::builder(&prefix, "test-client")
        .cleanup_stale(false)
        .create()
        .unwrap();
    let mut client = ipc.client::<ipc_schema::DaemonControl>().unwrap();
    let t = Duration::from_secs(5);
    let id_of = |r: &model::Reference| daemon::reference::to_wire(r).unwrap().header.reference_id;
    let mut id = 0;
    wait_until(Duration::from_secs(20), "the daemon", || {
        client.status(t).map(|r| id = r.status.reference_id).is_ok()
    });
    assert_eq!(id, id_of(&r1));
    // another reference in the same file, then SIGHUP
    let mut r2 = r1.clone();
    r2.d_star_m *= 1.1;
    std::fs::write(&rpath, r2.to_json()).unwrap();
    d.signal(libc::SIGHUP);
    wait_until(Duration::from_secs(10), "the new reference", || {
        client
            .status(t)
            .map(|r| r.status.reference_id == id_of(&r2))
            .unwrap_or(false)
    });
    d.signal(libc::SIGTERM);
    assert_eq!(d.expect_exit(Duration::from_secs(10)).code(), Some(0));
}

#[test]
fn sd_notify_sends_ready_status_watchdog_and_stopping() {
    let prefix = Prefix::unique("dnotify");
    notify_round_trip(
        "vservo-daemon",
        &[
            "--prefix",
            prefix.as_str(),
            "--clock",
            "lockstep",
            "--no-log",
        ],
    );
}

/// The plant's unit is `Type=notify` too: it must speak the same protocol.
#[test]
fn plant_sd_notify_sends_ready_status_watchdog_and_stopping() {
    let prefix = Prefix::unique("pnotify");
    notify_round_trip(
        "vservo-plant",
        &["--prefix", prefix.as_str(), "--clock", "lockstep"],
    );
}

/// Starts `bin` with a NOTIFY_SOCKET this test owns and a 200 ms watchdog, waits for READY,
/// STATUS and WATCHDOG, stops it with SIGTERM and expects STOPPING and exit code 0.
fn notify_round_trip(bin: &str, args: &[&str]) {
    let dir = tmpdir(bin);
    let sock_path = dir.join("notify.sock");
    let sock = UnixDatagram::bind(&sock_path).unwrap();
    sock.set_read_timeout(Some(Duration::from_millis(100)))
        .unwrap();
    let args: Vec<String> = args.iter().map(|s| s.to_string()).collect();
    let mut d = Proc::spawn(
        bin,
        &args,
        &[
            ("NOTIFY_SOCKET", sock_path.display().to_string()),
            ("WATCHDOG_USEC", "200000".to_string()),
        ],
        &dir,
    );
    let mut got = Vec::new();
    let mut buf = [0u8; 4096];
    let start = Instant::now();
    let mut stopped = false;
    while start.elapsed() < Duration::from_secs(10) {
        if let Ok(n) = sock.recv(&mut buf) {
            got.push(String::from_utf8_lossy(&buf[..n]).to_string());
        }
        let all = got.join("\n");
        if !stopped
            && all.contains("READY=1")
            && all.contains("WATCHDOG=1")
            && all.contains("STATUS=")
            && start.elapsed() > Duration::from_millis(1200)
        {
            d.signal(libc::SIGTERM);
            stopped = true;
        }
        if all.contains("STOPPING=1") {
            break;
        }
    }
    let all = got.join("\n");
    assert!(all.contains("READY=1"), "{all}");
    assert!(all.contains("STATUS="), "{all}");
    assert!(all.matches("WATCHDOG=1").count() >= 3, "{all}");
    assert!(all.contains("STOPPING=1"), "{all}");
    assert_eq!(d.expect_exit(Duration::from_secs(10)).code(), Some(0));
}

/// `vservo plan --publish` hands the reference to a running daemon, which acknowledges it; with
/// no daemon on the prefix it is a clear error, not a hang.
#[test]
fn plan_publish_hands_the_reference_to_the_daemon() {
    let dir = tmpdir("dpublish");
    let prefix = Prefix::unique("dpublish");
    let args: Vec<String> = [
        "--prefix",
        prefix.as_str(),
        "--clock",
        "lockstep",
        "--no-log",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    let mut d = Proc::spawn("vservo-daemon", &args, &[], &dir);
    let out_ref = dir.join("reg.json");
    let plan = |prefix: &str, timeout: &str| {
        std::process::Command::new(bin("vservo"))
            .args([
                "plan",
                "--scenario",
                "thesis-visibility",
                "--regulation-only",
                "--out",
            ])
            .arg(&out_ref)
            .args([
                "--publish",
                "--prefix",
                prefix,
                "--publish-timeout-s",
                timeout,
            ])
            .output()
            .unwrap()
    };
    // the daemon may still be starting: retry until it answers
    let start = Instant::now();
    let out = loop {
        let out = plan(prefix.as_str(), "2");
        if out.status.success() || start.elapsed() > Duration::from_secs(20) {
            break out;
        }
    };
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(err.contains("acknowledged reference"), "{err}");
    d.signal(libc::SIGTERM);
    assert_eq!(d.expect_exit(Duration::from_secs(10)).code(), Some(0));
    // nobody listens on this prefix
    let lonely = Prefix::unique("dpublish-none");
    let out = plan(lonely.as_str(), "0.3");
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("no answer from a vservo-daemon"), "{err}");
}

/// `--iceoryx2-config` (issue 16): a plant and a daemon given one iceoryx2 config with a site
/// root path and resource prefix find each other there and run; a missing file and a bad
/// `VSERVO_MAX_SUBSCRIBERS` are refused with what is wrong.
#[test]
fn an_iceoryx2_config_file_is_honoured_and_bad_settings_are_refused() {
    let dir = tmpdir("iox2cfg");
    let root = dir.join("iox2-root");
    let cfg = dir.join("iceoryx2.toml");
    std::fs::write(
        &cfg,
        format!(
            "[global]\nroot-path = \"{}/\"\nprefix = \"site_\"\n",
            root.display()
        ),
    )
    .unwrap();
    let prefix = Prefix::unique("iox2cfg");
    let sc = scenario();
    let (rpath, _) = write_reference(&sc, &dir);
    let c = cfg.display().to_string();
    let _plant = Proc::plant(&prefix, "lockstep", &["--iceoryx2-config", &c], &dir);
    let mut args = one_run(&rpath, "0.2", &dir.join("logs"));
    args.extend(["--iceoryx2-config".to_string(), c.clone()]);
    let mut d = Proc::daemon(&prefix, "lockstep", &args, &dir);
    // the services live under the site root while the run goes on
    wait_until(
        Duration::from_secs(30),
        "services under the site root",
        || {
            std::fs::read_dir(root.join("services"))
                .map(|rd| {
                    rd.flatten()
                        .any(|e| e.file_name().to_string_lossy().starts_with("site_"))
                })
                .unwrap_or(false)
        },
    );
    let st = d.expect_exit(Duration::from_secs(120));
    assert_eq!(st.code(), Some(0), "{}", d.log_text());

    let o = std::process::Command::new(bin("vservo-daemon"))
        .args(["--iceoryx2-config", "/no/such/iceoryx2.toml"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains("iceoryx2 config /no/such/iceoryx2.toml: no such file"),
        "{err}"
    );

    // the subscriber limit: a plant run with VSERVO_MAX_SUBSCRIBERS=32 makes services that take
    // 20 subscribers (at the default 16, the 17th fails with
    // DoesNotSupportRequestedAmountOfSubscribers)
    let p32 = Prefix::unique("subs32");
    let wide = Proc::spawn(
        "vservo-plant",
        &[
            "--prefix".into(),
            p32.to_string(),
            "--clock".into(),
            "lockstep".into(),
        ],
        &[("VSERVO_MAX_SUBSCRIBERS", "32".into())],
        &dir,
    );
    // its ports exist once it has logged its start line
    wait_until(Duration::from_secs(30), "the plant's ports", || {
        wide.log_text().contains("vservo-plant: scenario")
    });
    let ipc = Ipc::builder(&p32, "subscribers").create().unwrap();
    let subs: Vec<_> = (0..20)
        .map(|i| {
            ipc.subscriber::<ipc_schema::JointState>()
                .unwrap_or_else(|e| panic!("subscriber {i}: {e}"))
        })
        .collect();
    assert_eq!(subs.len(), 20);

    let o = std::process::Command::new(bin("vservo-plant"))
        .args([
            "--prefix",
            &Prefix::unique("subs").to_string(),
            "--clock",
            "lockstep",
        ])
        .env("VSERVO_MAX_SUBSCRIBERS", "100000")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains("VSERVO_MAX_SUBSCRIBERS=\"100000\": expected a count in [1, 256]"),
        "{err}"
    );
}
