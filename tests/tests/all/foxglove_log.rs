//! A fresh lockstep log, as Foxglove and Lichtblick read it: every schema keeps to what their
//! JSON Schema parser accepts and every message conforms to its schema with no `null`
//! (`tests::foxglove_schema`); what users plot is stored (e = s - s*, its norm and max, the joints
//! relative to their limits); message times and pose timestamps are UNIX time.

use crate::support::daemon::*;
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
    let mut d = Proc::daemon(&prefix, "lockstep", &one_run(&rpath, "0.1", &logs), &dir);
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

/// The property schema a message path (`.a[0].b`, after the topic) leads to, if every step
/// exists in `schema`.
fn resolve<'a>(schema: &'a Value, path: &str) -> Option<&'a Value> {
    let mut s = schema;
    for part in path.split('.').skip(1) {
        let (name, idx) = match part.find('[') {
            Some(i) => (&part[..i], Some(&part[i..])),
            None => (part, None),
        };
        s = s.get("properties")?.get(name)?;
        if let Some(idx) = idx {
            if !(idx.starts_with('[')
                && idx.ends_with(']')
                && idx[1..idx.len() - 1].parse::<usize>().is_ok())
            {
                return None;
            }
            if s.get("type")? != "array" {
                return None;
            }
            s = s.get("items")?;
        }
    }
    Some(s)
}

/// Every message path of the shipped Foxglove layout names a plottable field of the log's schemas.
#[test]
fn the_shipped_layout_plots_fields_the_log_has() {
    let text = std::fs::read_to_string(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../deploy/foxglove-layout.json"),
    )
    .unwrap();
    let layout: Value = serde_json::from_str(&text).unwrap();
    let schemas: BTreeMap<&str, Value> = runlog::record::CHANNELS
        .iter()
        .map(|(topic, _, s)| (*topic, serde_json::from_str(s).unwrap()))
        .collect();
    let mut n = 0;
    for (id, panel) in layout["configById"].as_object().unwrap() {
        let paths = panel["paths"].as_array().cloned().unwrap_or_default();
        for p in paths {
            let v = p["value"].as_str().unwrap();
            if v.parse::<f64>().is_ok() {
                continue; // a reference line
            }
            let topic = v.split('.').next().unwrap();
            let schema = schemas
                .get(topic)
                .unwrap_or_else(|| panic!("{id}: unknown topic in {v}"));
            let field =
                resolve(schema, v).unwrap_or_else(|| panic!("{id}: {v} is not in the schema"));
            let t = field["type"].as_str().unwrap();
            let want: &[&str] = if id.starts_with("Plot!") {
                &["number", "integer"]
            } else {
                &["string", "number", "integer"]
            };
            assert!(want.contains(&t), "{id}: {v} is a {t}");
            n += 1;
        }
        if let Some(topics) = panel["topics"].as_object() {
            for t in topics.keys() {
                assert!(schemas.contains_key(t.as_str()), "{id}: unknown topic {t}");
            }
        }
        if let Some(t) = panel["topicPath"].as_str() {
            assert!(schemas.contains_key(t), "{id}: unknown topic {t}");
        }
    }
    assert!(n >= 20, "{n} paths");
}
