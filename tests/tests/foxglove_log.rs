//! A fresh lockstep log, as Foxglove and Lichtblick read it: every schema keeps to what their
//! JSON Schema parser accepts and every message conforms to its schema with no `null`
//! (`tests::foxglove_schema`); what users plot is stored (e = s - s*, its norm and max, the joints
//! relative to their limits); message times and pose timestamps are UNIX time.

mod daemon_support;

use daemon_support::*;
use ipc_schema::Prefix;
use serde_json::Value;
use std::collections::BTreeMap;
use std::time::Duration;
use tests::foxglove_schema::{check_message, check_schema};

#[test]
fn every_schema_and_message_of_a_fresh_lockstep_log_is_foxglove_ready() {
    let dir = tmpdir("foxglove-log");
    let prefix = Prefix::unique("fxlog");
    let sc = scenario();
    let (rpath, _) = write_reference(&sc, &dir);
    // NaN features for 30 ticks: a fault, missing points ({}) and no error, then the recovery
    let _plant = Proc::plant(
        &prefix,
        "lockstep",
        &["--nan-features-at", "0.5", "--nan-features-ticks", "30"],
        &dir,
    );
    let logs = dir.join("logs");
    let unix_before = runlog::writer::unix_ns();
    let mut d = Proc::spawn(
        "vservo-daemon",
        &[
            "--prefix".into(),
            prefix.to_string(),
            "--clock".into(),
            "lockstep".into(),
            "--reference".into(),
            rpath.display().to_string(),
            "--start".into(),
            "--exit-after-run".into(),
            "--settle-s".into(),
            "0.1".into(),
            "--log-dir".into(),
            logs.display().to_string(),
        ],
        &[],
        &dir,
    );
    let status = d.expect_exit(Duration::from_secs(120));
    assert!(
        matches!(status.code(), Some(0 | 2)),
        "daemon log:\n{}",
        d.log_text()
    );
    let unix_after = runlog::writer::unix_ns();
    let files = mcap_files(&logs);
    assert_eq!(files.len(), 1);
    let buf = std::fs::read(&files[0]).unwrap();
    let log = runlog::reader::read_log(&files[0], runlog::reader::Topics::ALL).unwrap();
    let start: u64 = log.metadata["start_unix_ns"].parse().unwrap();
    assert!(start >= unix_before && start <= unix_after, "{start}");

    // every schema once, every message against its schema
    let mut schemas: BTreeMap<String, Value> = BTreeMap::new();
    let mut per_topic: BTreeMap<String, usize> = BTreeMap::new();
    let mut errors = Vec::new();
    let mut poses = 0;
    for m in mcap::MessageStream::new(&buf).unwrap() {
        let m = m.unwrap();
        let ch = &m.channel;
        assert_eq!(ch.message_encoding, "json", "{}", ch.topic);
        let sch = ch.schema.as_ref().expect("every channel has a schema");
        assert_eq!(sch.encoding, "jsonschema", "{}", ch.topic);
        let schema = schemas.entry(sch.name.clone()).or_insert_with(|| {
            let v: Value = serde_json::from_slice(&sch.data).unwrap();
            let e = check_schema(&v);
            assert!(e.is_empty(), "schema {}: {e:#?}", sch.name);
            v
        });
        let msg: Value = serde_json::from_slice(&m.data).unwrap();
        for e in check_message(schema, &msg) {
            if errors.len() < 20 {
                errors.push(format!("{} at {}: {e}", ch.topic, m.log_time));
            }
        }
        *per_topic.entry(ch.topic.clone()).or_default() += 1;
        // the log's time base: UNIX time from the run's start (in lockstep the run clock runs
        // faster than the wall clock, so only the start is bounded by the test's clock); a pose
        // and the scene are stamped with their log time
        if ch.topic == "/vservo/cycle" {
            let t_s = msg["t_s"].as_f64().unwrap();
            assert_eq!(m.log_time, runlog::record::log_time_ns(start, t_s));
        }
        assert!(m.log_time >= start, "{} at {}", ch.topic, m.log_time);
        let stamp =
            |t: &Value| t["sec"].as_u64().unwrap() * 1_000_000_000 + t["nsec"].as_u64().unwrap();
        if ch.topic == "/vservo/camera_pose" {
            assert_eq!(stamp(&msg["timestamp"]), m.log_time);
            poses += 1;
        }
        if ch.topic == "/vservo/scene" {
            for e in msg["entities"].as_array().unwrap() {
                assert_eq!(stamp(&e["timestamp"]), m.log_time);
            }
        }
    }
    assert!(errors.is_empty(), "{errors:#?}");
    let names: Vec<&str> = schemas.keys().map(String::as_str).collect();
    assert_eq!(
        names,
        [
            "foxglove.PoseInFrame",
            "foxglove.SceneUpdate",
            "vservo.Cycle",
            "vservo.Event"
        ]
    );
    assert!(poses > 100, "{per_topic:?}");
    assert_eq!(per_topic["/vservo/scene"], 1);

    // what users plot is there, and means what it says
    assert_eq!(log.metadata["record_version"], "3");
    let (mut with_error, mut without) = (0, 0);
    for r in &log.cycles {
        assert_eq!(r.e_px.len(), r.s_star_px.len());
        match r.err_norm_px {
            Some(norm) => {
                with_error += 1;
                let mut sum2 = 0.0;
                let mut max: f64 = 0.0;
                for (j, e) in r.e_px.iter().enumerate() {
                    let e = e.expect("an error for every feature");
                    let (s, t) = (r.s_px[j].unwrap(), r.s_star_px[j]);
                    for k in 0..2 {
                        // e = s - s* within the logged resolutions
                        assert!((e[k] - (s[k] - t[k])).abs() < 3e-4, "cycle {}", r.cycle);
                    }
                    sum2 += e[0] * e[0] + e[1] * e[1];
                    max = max.max(e[0].hypot(e[1]));
                }
                assert!((sum2.sqrt() - norm).abs() < 1e-4, "cycle {}", r.cycle);
                assert!(
                    (max - r.err_max_px.unwrap()).abs() < 1e-4,
                    "cycle {}",
                    r.cycle
                );
            }
            None => {
                without += 1;
                assert!(r.e_px.iter().all(Option::is_none));
            }
        }
        let rel = r.q_rel.expect("joints in every cycle");
        let q = r.q.unwrap();
        for i in 0..5 {
            assert!((-1.0..=1.0).contains(&rel[i]), "{rel:?}");
            let want =
                2.0 * (q[i] - sc.robot.lower[i]) / (sc.robot.upper[i] - sc.robot.lower[i]) - 1.0;
            assert!((rel[i] - want).abs() < 2e-6, "{} {want}", rel[i]);
        }
    }
    assert!(with_error > 1000 && without > 0, "{with_error} {without}");
    assert!(log
        .events
        .iter()
        .any(|e| e.event == runlog::EventKind::Fault));
}
