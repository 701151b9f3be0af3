//! `vservo view`: a lockstep daemon's run served live with the Foxglove WebSocket protocol, on
//! the log's topics with the log's schemas; the cycles that arrive are the log's records,
//! decimated on the run clock; the events are the log's; the scene comes with them; SIGINT
//! stops the viewer cleanly.

use crate::support::daemon::*;
use crate::support::view::{start_view, Client, SUBPROTOCOL};
use ipc_schema::Prefix;
use runlog::record::{
    CycleRecord, EventKind, EventRecord, SceneUpdate, CHANNELS, MESSAGE_ENCODING, SCHEMA_ENCODING,
    TOPIC_CYCLE, TOPIC_EVENT, TOPIC_SCENE,
};
use serde_json::Value;
use std::time::{Duration, Instant};
use tests::foxglove_schema::{check_message, check_schema};

/// Generous: the machine may be busy with other builds and tests.
const TIMEOUT: Duration = Duration::from_secs(120);

#[test]
fn a_lockstep_run_reaches_a_foxglove_client_on_the_logs_channels() {
    let dir = tmpdir("view-live");
    let prefix = Prefix::unique("vlive");
    let sc = scenario();
    let (rpath, _) = write_reference(&sc, &dir);

    // the viewer first: it waits for the daemon's services
    let (mut view, port) = start_view(&prefix, &["--rate-hz", "100"], &dir, TIMEOUT);
    // a client of the older protocol only (Lichtblick before 1.22.1) is refused with HTTP 400
    match Client::connect_offering(port, "foxglove.websocket.v1") {
        Err(tungstenite::Error::Http(r)) => assert_eq!(r.status(), 400),
        Err(e) => panic!("not an HTTP refusal: {e}"),
        Ok(c) => panic!("foxglove.websocket.v1 accepted ({:?})", c.protocol),
    }
    let mut client = Client::connect(port);
    assert_eq!(client.protocol, SUBPROTOCOL);

    // the log's channels, with the log's JSON schemas
    let topics: Vec<&str> = CHANNELS.iter().map(|c| c.0).collect();
    let channels = client.channels(&topics, TIMEOUT);
    for (topic, name, schema) in CHANNELS {
        let ch = channels
            .iter()
            .find(|c| c.topic == topic)
            .unwrap_or_else(|| panic!("{topic} is not advertised"));
        assert_eq!(ch.encoding, MESSAGE_ENCODING, "{topic}");
        assert_eq!(ch.schema_name, name, "{topic}");
        assert_eq!(ch.schema_encoding, SCHEMA_ENCODING, "{topic}");
        let got: Value = serde_json::from_str(&ch.schema).expect("a JSON schema");
        let want: Value = serde_json::from_str(schema).unwrap();
        assert_eq!(got, want, "{topic}: the log's schema");
        let e = check_schema(&got);
        assert!(e.is_empty(), "{topic}: {e:#?}");
    }
    let id = |topic: &str| channels.iter().find(|c| c.topic == topic).unwrap().id;
    client.subscribe(&[
        (1, id(TOPIC_CYCLE)),
        (2, id(TOPIC_SCENE)),
        (3, id(TOPIC_EVENT)),
    ]);

    // then the run
    let _plant = Proc::plant(&prefix, "lockstep", &[], &dir);
    let logs = dir.join("logs");
    let mut d = Proc::daemon(&prefix, "lockstep", &one_run(&rpath, "0.2", &logs), &dir);

    // frames until a cycle, the scene and the run's end event came and the daemon is done (the
    // scene is re-sent every second, so it comes even after the run)
    let schema = |topic: &str| -> Value {
        let c = CHANNELS.iter().find(|c| c.0 == topic).unwrap();
        serde_json::from_str(c.2).unwrap()
    };
    let schemas = [
        (1, schema(TOPIC_CYCLE)),
        (2, schema(TOPIC_SCENE)),
        (3, schema(TOPIC_EVENT)),
    ];
    let mut cycles: Vec<(u64, CycleRecord)> = Vec::new();
    let mut scene: Option<(u64, SceneUpdate)> = None;
    let mut events: Vec<EventRecord> = Vec::new();
    let ended = |ev: &[EventRecord]| ev.last().is_some_and(|e| e.event == EventKind::End);
    let mut status = None;
    let deadline = Instant::now() + TIMEOUT;
    while cycles.is_empty() || scene.is_none() || !ended(&events) || status.is_none() {
        if status.is_none() {
            status = d.child.try_wait().unwrap();
        }
        let Some(f) = client.frame(deadline.min(Instant::now() + Duration::from_millis(500)))
        else {
            assert!(
                Instant::now() < deadline,
                "in {TIMEOUT:?}: {} cycles, scene {}, events {events:?}, daemon {status:?}; \
                 viewer:\n{}\ndaemon:\n{}",
                cycles.len(),
                scene.is_some(),
                view.log_text(),
                d.log_text()
            );
            continue;
        };
        let msg: Value = serde_json::from_slice(&f.payload).expect("a JSON payload");
        let (_, sch) = schemas
            .iter()
            .find(|(s, _)| *s == f.subscription)
            .unwrap_or_else(|| panic!("a frame of subscription {}", f.subscription));
        let e = check_message(sch, &msg);
        assert!(e.is_empty(), "subscription {}: {e:#?}", f.subscription);
        match f.subscription {
            1 => {
                let r: CycleRecord = serde_json::from_value(msg).expect("a cycle record");
                cycles.push((f.log_time_ns, r));
            }
            2 => {
                scene = Some((f.log_time_ns, serde_json::from_value(msg).expect("a scene")));
            }
            _ => events.push(serde_json::from_value(msg).expect("an event record")),
        }
    }
    let status = status.unwrap();
    assert_eq!(status.code(), Some(0), "daemon log:\n{}", d.log_text());

    // what came is the log's: the records, their log times, every event from the first that
    // came (the subscription may reach the server after the run's first event), the scene
    let file = &mcap_files(&logs)[0];
    let log = runlog::reader::read_log(file, runlog::reader::Topics::ALL).unwrap();
    let start: u64 = log.metadata["start_unix_ns"].parse().unwrap();
    for (t, r) in &cycles {
        assert_eq!(r, &log.cycles[r.cycle as usize], "cycle {}", r.cycle);
        assert_eq!(*t, runlog::record::log_time_ns(start, r.t_s));
    }
    // at most one cycle per 10 ms of run time (--rate-hz 100), in order
    for w in cycles.windows(2) {
        let slot = |r: &CycleRecord| (r.t_s * 100.0 + 1e-6).floor() as i64;
        assert!(
            slot(&w[1].1) > slot(&w[0].1),
            "cycles {} and {} in one 10 ms slot",
            w[0].1.cycle,
            w[1].1.cycle
        );
    }
    assert!(
        log.events.ends_with(&events),
        "events {events:?}, the log's {:?}",
        log.events
    );
    let (scene_t, scene) = scene.unwrap();
    assert!(scene_t >= start, "the scene is stamped in the run");
    let buf = std::fs::read(file).unwrap();
    let logged: SceneUpdate = mcap::MessageStream::new(&buf)
        .unwrap()
        .map(Result::unwrap)
        .find(|m| m.channel.topic == TOPIC_SCENE)
        .map(|m| serde_json::from_slice(&m.data).unwrap())
        .expect("the log's scene");
    assert_eq!(scene, logged.stamped(scene_t), "the log's scene, restamped");

    // SIGINT: a clean exit
    view.signal(libc::SIGINT);
    let st = view.expect_exit(TIMEOUT);
    assert_eq!(st.code(), Some(0), "viewer:\n{}", view.log_text());
    let text = view.log_text();
    assert!(text.contains("vservo view: stopped;"), "{text}");
}
