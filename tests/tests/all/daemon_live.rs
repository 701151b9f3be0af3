//! The run's signals on iceoryx2: what a lockstep daemon publishes on `daemon/cycle`,
//! `daemon/event` and `daemon/run` is what its log holds.

use crate::support::daemon::*;
use ipc_schema::{CycleMessage, EventMessage, Ipc, Prefix, RunMessage};
use std::time::{Duration, Instant};

#[test]
fn the_cycles_and_events_on_iceoryx2_are_the_logs_records() {
    let dir = tmpdir("daemon-live");
    let prefix = Prefix::unique("dlive");
    let sc = scenario();
    let (rpath, _) = write_reference(&sc, &dir);
    // subscribe before the daemon starts: the events of the run's start are queued for us
    let ipc = Ipc::builder(&prefix, "test-live").create().unwrap();
    let cycles = ipc.subscriber::<CycleMessage>().unwrap();
    let events = ipc.subscriber::<EventMessage>().unwrap();
    let runs = ipc.subscriber::<RunMessage>().unwrap();
    let _plant = Proc::plant(&prefix, "lockstep", &[], &dir);
    let logs = dir.join("logs");
    let mut args = one_run(&rpath, "0.2", &logs);
    args.extend(["--run-id".into(), "live-run".into()]);
    let mut d = Proc::daemon(&prefix, "lockstep", &args, &dir);
    // what arrives while the run goes (a subscriber that falls behind loses the oldest samples:
    // the daemon never waits for it)
    let mut got_cycles = Vec::new();
    let mut got_events = Vec::new();
    let mut got_run = None;
    let start = Instant::now();
    let status = loop {
        while let Some(s) = cycles.receive().unwrap() {
            got_cycles.push(*s);
        }
        while let Some(s) = events.receive().unwrap() {
            got_events.push(runlog::live::event_record(&s));
        }
        while let Some(s) = runs.receive().unwrap() {
            got_run = Some(*s);
        }
        if let Some(st) = d.child.try_wait().unwrap() {
            break st;
        }
        assert!(
            start.elapsed() < Duration::from_secs(120),
            "the daemon did not exit"
        );
        std::thread::sleep(Duration::from_micros(200));
    };
    assert_eq!(status.code(), Some(0), "daemon log:\n{}", d.log_text());
    while let Some(s) = events.receive().unwrap() {
        got_events.push(runlog::live::event_record(&s));
    }
    let log = runlog::reader::read_log(&mcap_files(&logs)[0], runlog::reader::Topics::ALL).unwrap();

    // the run message: its start is the log's time base
    let run = got_run.expect("a run message");
    assert_eq!(run.header.seq, 1);
    assert_eq!(run.start_unix_ns.to_string(), log.metadata["start_unix_ns"]);
    assert_eq!(ipc_schema::msg::read_text(&run.run_id), "live-run");
    assert_eq!(run.obstacles().len(), sc.scene.obstacles.len());
    assert_eq!(run.target().len(), sc.target_corners_m.len());

    // every cycle message that arrived is the log's record of that cycle, with its log time
    assert!(
        got_cycles.len() > 100,
        "{} cycle messages",
        got_cycles.len()
    );
    let mut poses = 0;
    for m in &got_cycles {
        let (r, pose) = runlog::live::cycle_record(m).unwrap();
        let want = &log.cycles[r.cycle as usize];
        assert_eq!(&r, want, "cycle {}", r.cycle);
        assert_eq!(
            m.log_time_ns,
            runlog::record::log_time_ns(run.start_unix_ns, want.t_s)
        );
        if let Some(p) = pose {
            poses += 1;
            let (t, logged) = log
                .poses
                .iter()
                .find(|(t, _)| *t == m.log_time_ns)
                .expect("the pose is in the log");
            assert_eq!(*t, m.log_time_ns);
            assert_eq!(&p, logged);
        }
    }
    assert!(poses > 0);
    // the events are the log's, in order
    assert_eq!(got_events, log.events);
}
