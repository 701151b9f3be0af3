//! The MCAP writer and reader: completeness, truncation, size cap, drops.

use control::{Controller, ControllerConfig};
use harness::{joint_line_reference, run_closed_loop};
use model::Scenario;
use runlog::reader::{read_log, read_log_bytes, Topics};
use runlog::record::{records_hash, EventRecord, PoseInFrame, CYCLE_SCHEMA};
use runlog::writer::{LogConfig, LogWriter, RunInfo};
use runlog::CycleRecord;
use std::time::Duration;

/// A fresh temporary directory, `<tmp>/vservo-log-<tag>-<random suffix>`.
fn tmpdir(tag: &str) -> tempfile::TempDir {
    let d = tempfile::Builder::new()
        .prefix(&format!("vservo-log-{tag}-"))
        .tempdir()
        .expect("temp dir");
    d
}

/// Records of a real closed-loop run (2 s of thesis-visibility).
fn records(n: u64) -> (Scenario, model::Reference, Vec<CycleRecord>) {
    let mut sc = Scenario::resolve("thesis-visibility").unwrap();
    harness::goal_on_start_branch(&mut sc);
    sc.control.gain = 100.0;
    let r = joint_line_reference(&sc, 0.0).unwrap();
    let ctrl = Controller::new(
        ControllerConfig::from_scenario(&sc),
        sc.robot.clone(),
        control::RunReference::from_file(&r, 0).unwrap(),
    );
    let mut plant = harness::SimPlant::new(&sc, vec![]);
    let (_, recs) = run_closed_loop(&ctrl, &mut plant, n, Some(0.001));
    (sc, r, recs)
}

fn run_info(sc: &Scenario, r: &model::Reference) -> RunInfo {
    let mut md = std::collections::BTreeMap::new();
    md.insert("scenario".into(), sc.name.clone());
    md.insert("image_width_px".into(), sc.camera.width_px.to_string());
    RunInfo {
        run_id: "test-run".into(),
        scenario_toml: sc.text.clone(),
        reference_json: r.to_json().into(),
        metadata: md,
        start_unix_ns: 1_700_000_000_000_000_000,
        scene: Some(runlog::SceneUpdate::of_scenario(sc, 0)),
    }
}

#[test]
fn a_finished_file_is_complete_and_holds_every_record() {
    let (sc, r, recs) = records(3000);
    let dir = tmpdir("complete");
    let w = LogWriter::start(
        &LogConfig {
            dir: dir.path().to_path_buf(),
            ..LogConfig::default()
        },
        run_info(&sc, &r),
        true,
    )
    .unwrap();
    for rec in &recs {
        assert!(w.cycle(rec.clone()));
        if rec.cycle % 10 == 0 {
            let q = model::Vec5::from(rec.q.unwrap());
            w.pose(
                (rec.t_s * 1e9) as u64,
                PoseInFrame::from_isometry((rec.t_s * 1e9) as u64, &sc.robot.fk(&q)),
            );
        }
    }
    w.event(EventRecord {
        t_s: 0.0,
        cycle: 0,
        event: runlog::EventKind::Start,
        detail: String::new(),
    });
    let stats = w.finish().unwrap();
    assert_eq!(stats.cycles, 3000);
    assert_eq!(stats.dropped, 0);
    assert_eq!(stats.files.len(), 1);
    let c = read_log(&stats.files[0], Topics::ALL).unwrap();
    assert!(c.complete && c.truncated.is_none());
    assert_eq!(c.cycles.len(), 3000);
    assert_eq!(records_hash(&c.cycles), records_hash(&recs));
    assert_eq!(c.poses.len(), 300);
    assert_eq!(c.events.len(), 1);
    assert_eq!(
        c.metadata.get("scenario").map(String::as_str),
        Some("thesis-visibility")
    );
    assert_eq!(c.metadata.get("part").map(String::as_str), Some("0"));
    assert_eq!(
        c.attachments.get("scenario.toml").unwrap(),
        sc.text.as_bytes()
    );
    let back =
        model::Reference::from_json(std::str::from_utf8(&c.attachments["reference.json"]).unwrap())
            .unwrap();
    assert_eq!(back, r);
    // bytes per cycle: this file minus one with the same header and no messages
    let empty_dir = tmpdir("empty");
    let w = LogWriter::start(
        &LogConfig {
            dir: empty_dir.path().to_path_buf(),
            ..LogConfig::default()
        },
        run_info(&sc, &r),
        true,
    )
    .unwrap();
    let empty = w.finish().unwrap().file_bytes;
    let per_cycle = (stats.file_bytes - empty) as f64 / 3000.0;
    let json = stats.cycle_json_bytes as f64 / 3000.0;
    eprintln!("bytes per cycle: {per_cycle:.1} on disk (with a pose every 10th), {json:.1} of JSON; header {empty} bytes");
    assert!(per_cycle < json / 2.0, "zstd must compress");
}

#[test]
fn schema_names_every_field_of_the_record() {
    let (_, _, mut recs) = records(2);
    // `fault` and `timing` are omitted when absent: give them values
    recs[1].fault = Some(control::controller::Fault::FeatureOutside);
    recs[1].timing = Some(runlog::record::Timing {
        late_ns: 1,
        period_ns: 2,
        compute_ns: 3,
        miss: false,
    });
    let v = serde_json::to_value(&recs[1]).unwrap();
    let schema: serde_json::Value = serde_json::from_str(CYCLE_SCHEMA).unwrap();
    let props = schema["properties"].as_object().unwrap();
    let keys: Vec<_> = v.as_object().unwrap().keys().cloned().collect();
    for k in &keys {
        assert!(props.contains_key(k), "field {k} missing in the schema");
    }
    assert_eq!(
        props.len(),
        keys.len(),
        "schema has fields the record lacks"
    );
    // round trip
    let back: CycleRecord = serde_json::from_value(v).unwrap();
    assert_eq!(back, recs[1]);
}

#[test]
fn a_file_cut_short_reads_up_to_the_last_flush() {
    let (sc, r, recs) = records(2000);
    let dir = tmpdir("cut");
    let cfg = LogConfig {
        dir: dir.path().to_path_buf(),
        flush_interval: Duration::from_millis(100),
        ..LogConfig::default()
    };
    let w = LogWriter::start(&cfg, run_info(&sc, &r), true).unwrap();
    for rec in &recs[..1000] {
        w.cycle(rec.clone());
    }
    std::thread::sleep(Duration::from_millis(400));
    // what a SIGKILL now would leave on disk
    let snapshot = std::fs::read(dir.path().join("test-run_000.mcap")).unwrap();
    for rec in &recs[1000..] {
        w.cycle(rec.clone());
    }
    let _ = w.finish().unwrap();
    let c = read_log_bytes(&snapshot, Topics::ALL).unwrap();
    assert!(!c.complete);
    assert_eq!(
        c.cycles.len(),
        1000,
        "every record older than a flush interval"
    );
    assert!(
        c.cycles[..] == recs[..1000],
        "records differ after the round trip"
    );
    assert!(c.attachments.contains_key("scenario.toml"));
}

#[test]
fn the_size_cap_starts_new_files() {
    let (sc, r, recs) = records(3000);
    let dir = tmpdir("cap");
    let cfg = LogConfig {
        dir: dir.path().to_path_buf(),
        flush_interval: Duration::from_millis(20),
        max_bytes: 30_000,
        ..LogConfig::default()
    };
    let w = LogWriter::start(&cfg, run_info(&sc, &r), true).unwrap();
    for chunk in recs.chunks(200) {
        for rec in chunk {
            w.cycle(rec.clone());
        }
        std::thread::sleep(Duration::from_millis(30));
    }
    let stats = w.finish().unwrap();
    assert!(stats.files.len() >= 2, "{:?}", stats.files);
    let mut all = Vec::new();
    for (i, f) in stats.files.iter().enumerate() {
        let c = read_log(f, Topics::ALL).unwrap();
        assert!(c.complete);
        assert_eq!(c.metadata["part"], i.to_string());
        assert!(c.attachments.contains_key("reference.json"));
        all.extend(c.cycles);
    }
    assert_eq!(records_hash(&all), records_hash(&recs));
}

#[test]
fn realtime_never_blocks_and_counts_drops() {
    let (sc, r, recs) = records(500);
    let dir = tmpdir("drop");
    let cfg = LogConfig {
        dir: dir.path().to_path_buf(),
        capacity: 16,
        ..LogConfig::default()
    };
    let w = LogWriter::start(&cfg, run_info(&sc, &r), false).unwrap();
    let mut sent = 0;
    for _ in 0..20 {
        for rec in &recs {
            if w.cycle(rec.clone()) {
                sent += 1;
            }
        }
    }
    let dropped = w.dropped();
    let stats = w.finish().unwrap();
    assert!(
        dropped > 0,
        "a 16-deep channel fed 10000 records at once must drop"
    );
    assert_eq!(stats.cycles, sent);
    assert_eq!(stats.cycles + stats.dropped, 10_000);
    let c = read_log(&stats.files[0], Topics::ALL).unwrap();
    assert!(c
        .events
        .iter()
        .any(|e| e.event == runlog::EventKind::LogDropped));
}

/// A version 2 log (written by the version 2 writer before the record became Foxglove-ready:
/// points `[u, v]`, absent values `null`, no `e_px` or `q_rel`; 250 cycles of a closed-loop run
/// with a lost feature, missing joints, a fault and realtime timing) still reads and summarises.
#[test]
fn a_version_2_log_still_reads_and_summarises() {
    let path =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/record-v2.mcap");
    let log = read_log(&path, Topics::ALL).unwrap();
    assert!(log.complete);
    assert_eq!(log.metadata["record_version"], "2");
    assert_eq!(log.cycles.len(), 250);
    let r = &log.cycles[205];
    assert_eq!(r.s_px[1], None);
    assert!(r.s_px[0].is_some() && r.q.is_none() && r.err_max_px.is_none());
    assert_eq!(r.fault, Some(control::controller::Fault::LostFeatures));
    assert!(log
        .cycles
        .iter()
        .all(|r| r.e_px.is_empty() && r.q_rel.is_none()));
    assert!(log.cycles[0].err_max_px.is_some() && log.cycles[0].timing.is_some());
    assert_eq!(log.poses.len(), 25);
    assert_eq!(log.events.len(), 3);
    // the summary's fast parse and serde agree on the version 2 records
    let s = runlog::summary::summarise_path(&path).unwrap();
    let ctx = runlog::summary::RunContext::from_log(&log).unwrap();
    assert_eq!(s.summary, runlog::summary::summarise(&ctx, &log.cycles));
    assert_eq!(s.summary.cycles, 250);
    assert_eq!(s.summary.fault_cycles, 10);
    assert_eq!(s.summary.lost_feature_cycles, 10);
    assert!(s.summary.period_jitter_us.is_some());
}

#[test]
fn a_version_3_file_carries_the_scene_and_poses_in_unix_time() {
    let (sc, r, recs) = records(100);
    let dir = tmpdir("v3");
    let info = run_info(&sc, &r);
    let t0 = info.start_unix_ns;
    let w = LogWriter::start(
        &LogConfig {
            dir: dir.path().to_path_buf(),
            ..LogConfig::default()
        },
        info,
        true,
    )
    .unwrap();
    let q = model::Vec5::from(recs[50].q.unwrap());
    // the pose is handed over on the run clock, written in the log's time base
    w.pose(
        50_000_000,
        PoseInFrame::from_isometry(50_000_000, &sc.robot.fk(&q)),
    );
    let stats = w.finish().unwrap();
    let log = read_log(&stats.files[0], Topics::ALL).unwrap();
    assert_eq!(log.metadata["record_version"], "3");
    let (t, p) = &log.poses[0];
    assert_eq!(*t, t0 + 50_000_000);
    assert_eq!(
        u64::from(p.timestamp.sec) * 1_000_000_000 + u64::from(p.timestamp.nsec),
        *t
    );
    let buf = std::fs::read(&stats.files[0]).unwrap();
    let scene: Vec<_> = mcap::MessageStream::new(&buf)
        .unwrap()
        .map(Result::unwrap)
        .filter(|m| m.channel.topic == runlog::record::TOPIC_SCENE)
        .collect();
    assert_eq!(scene.len(), 1);
    assert_eq!(scene[0].log_time, t0);
    let s: runlog::SceneUpdate = serde_json::from_slice(&scene[0].data).unwrap();
    assert_eq!(s.entities.len(), sc.scene.obstacles.len() + 1);
    assert_eq!(s.entities.last().unwrap().lines[0].points.len(), 4);
    assert_eq!(
        u64::from(s.entities[0].timestamp.sec) * 1_000_000_000
            + u64::from(s.entities[0].timestamp.nsec),
        t0
    );
}

/// What cannot be read is a typed error whose message names the file and what failed.
#[test]
fn read_errors_name_the_file_and_what_failed() {
    use runlog::ReadError;
    let dir = tmpdir("errors");
    let missing = dir.path().join("missing.mcap");
    let e = read_log(&missing, Topics::ALL).unwrap_err();
    assert!(matches!(e, ReadError::Io { .. }), "{e:?}");
    assert!(
        e.to_string()
            .starts_with(&format!("cannot read {}: ", missing.display())),
        "{e}"
    );

    let junk = dir.path().join("junk.mcap");
    std::fs::write(&junk, b"hello").unwrap();
    let want = format!(
        "{}: not an MCAP file (no MCAP magic at the start)",
        junk.display()
    );
    let e = read_log(&junk, Topics::ALL).unwrap_err();
    assert!(matches!(e.kind(), ReadError::NotMcap), "{e:?}");
    assert_eq!(e.to_string(), want);
    let e = runlog::summary::summarise_path(&junk).unwrap_err();
    assert_eq!(e.to_string(), want);
    assert!(matches!(
        read_log_bytes(b"hello", Topics::ALL),
        Err(ReadError::NotMcap)
    ));

    let empty = runlog::reader::LogFile::default();
    let e = empty.scenario().unwrap_err();
    assert_eq!(e.to_string(), "the log holds no scenario.toml attachment");
    let e = empty.reference().unwrap_err();
    assert_eq!(e.to_string(), "the log holds no reference.json attachment");
    let e = runlog::summary::RunContext::from_log(&empty).unwrap_err();
    assert!(matches!(e, ReadError::NoRunContext), "{e:?}");
}
