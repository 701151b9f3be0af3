//! `vservo inspect` on logs written by the daemon's writer from hand-made records whose summary
//! is known, and on files cut short.

use crate::support::tools::*;
use control::controller::{Fault, LawUsed, Mode};
use ipc_schema::plant_flags;
use model::Scenario;
use runlog::record::{CycleRecord, EventRecord};
use serde_json::Value;
use std::time::Duration;

fn scenario() -> Scenario {
    Scenario::resolve("thesis-visibility").unwrap()
}

/// 1000 cycles with 10 dropped (500..510); every figure of the summary is set by hand.
fn known_records(sc: &Scenario) -> Vec<CycleRecord> {
    let mut v = Vec::new();
    for c in 0..1000u64 {
        if (500..510).contains(&c) {
            continue;
        }
        let mut r = plain_record(sc, c);
        if (100..120).contains(&c) {
            r.fs = "vvcv".into(); // 20 cycles with an occluded feature
        }
        if (200..205).contains(&c) {
            r.fs = "vvvo".into(); // 5 cycles with one outside, 5 px past the right border
            r.s_px[3] = Some([1393.0, 220.0]);
        }
        if c == 300 {
            r.err_max_px = Some(7.5); // the largest tracking error
        }
        if c == 600 {
            let q = r.q.as_mut().unwrap();
            q[1] = sc.robot.upper[1] - 2f64.to_radians(); // 2 deg from the shoulder's limit
        }
        if c >= 800 {
            r.law = LawUsed::Terminal;
            r.mode = Mode::Regulating;
            r.err_max_px = Some(if c == 800 { 9.0 } else { 0.5 }); // not a tracking error
        }
        if c >= 900 {
            r.mode = Mode::Converged;
            r.err_max_px = Some(0.02);
        }
        let t = r.timing.as_mut().unwrap();
        if [10, 20, 30, 40, 50].contains(&c) {
            t.period_ns = 1_300_000;
        }
        if c == 60 {
            t.period_ns = 2_000_000;
        }
        if c == 10 {
            t.compute_ns = 90_000;
        }
        if c == 333 {
            t.late_ns = 1_500_000;
            t.miss = true;
        }
        v.push(r);
    }
    v
}

fn inspect_json(path: &std::path::Path) -> Value {
    let out = vservo_ok(&["inspect", path.to_str().unwrap(), "--json"]);
    serde_json::from_str(&out).unwrap_or_else(|e| panic!("not JSON ({e}): {out}"))
}

fn f(v: &Value, k: &str) -> f64 {
    v[k].as_f64()
        .unwrap_or_else(|| panic!("{k} is not a number: {v}"))
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() < 1e-9
}

#[test]
fn a_known_log_gives_known_numbers() {
    let sc = scenario();
    let dir = tmpdir("inspect-known");
    let dropped = EventRecord {
        t_s: 0.51,
        cycle: 510,
        event: runlog::EventKind::LogDropped,
        detail: "10 records dropped so far (writer too slow)".into(),
    };
    let recs = known_records(&sc);
    let path = write_log(
        &dir,
        run_info(&sc, "{}", "realtime"),
        &recs,
        &[dropped],
        0,
        Duration::ZERO,
    );
    let j = inspect_json(&path);
    // the keys the issue asks for
    for k in [
        "scenario",
        "cycles",
        "duration_s",
        "converged",
        "final_error_px",
        "max_tracking_error_px",
        "min_fov_margin_px",
        "occluded_feature_cycles",
        "lost_feature_cycles",
        "joint_limit_margin_deg",
        "collisions",
        "deadline_misses",
        "period_jitter_us",
        "compute_us",
        "dropped_log_records",
    ] {
        assert!(j.get(k).is_some(), "missing key {k}: {j}");
    }
    assert_eq!(j["scenario"], "thesis-visibility");
    assert_eq!(j["cycles"], 990);
    assert!(close(f(&j, "duration_s"), 0.999));
    assert_eq!(j["converged"], true);
    assert_eq!(j["outcome"], "converged");
    assert!(close(f(&j, "converged_at_s"), 0.9));
    assert!(close(f(&j, "final_error_px"), 0.02));
    assert!(close(f(&j, "max_tracking_error_px"), 7.5));
    assert!(close(f(&j, "max_error_px"), 9.0));
    assert!(close(f(&j, "min_fov_margin_px"), -5.0));
    assert_eq!(j["occluded_feature_cycles"], 20);
    assert_eq!(j["lost_feature_cycles"], 5);
    assert!((f(&j, "joint_limit_margin_deg") - 2.0).abs() < 1e-6);
    assert_eq!(j["collisions"], 0);
    assert_eq!(j["deadline_misses"], 1);
    let p = &j["period_jitter_us"];
    assert!(close(f(p, "p50"), 0.0) && close(f(p, "p99"), 0.0), "{p}");
    assert!(
        close(f(p, "p999"), 1000.0) && close(f(p, "max"), 1000.0),
        "{p}"
    );
    let c = &j["compute_us"];
    assert!(
        close(f(c, "p50"), 20.0) && close(f(c, "p99"), 20.0) && close(f(c, "max"), 90.0),
        "{c}"
    );
    assert!(close(f(&j["late_us"], "max"), 1500.0));
    assert_eq!(j["dropped_log_records"], 10);
    assert_eq!(j["dropped_log_records_reported"], 10);
    assert_eq!(j["truncated"], false);
    assert_eq!(j["complete"], true);

    // the table a person reads says the same
    let t = vservo_ok(&["inspect", path.to_str().unwrap()]);
    assert!(t.contains("990 over 0.999 s"), "{t}");
    assert!(t.contains("converged"), "{t}");
    assert!(t.contains("7.500 px"), "{t}");
}

#[test]
fn the_outcome_names_the_first_failure() {
    let sc = scenario();
    let dir = tmpdir("inspect-outcome");
    // a collision at 0.7 s (two separate contacts) beats everything else
    let mut recs = known_records(&sc);
    for r in recs.iter_mut() {
        if (700..703).contains(&r.cycle) || (710..712).contains(&r.cycle) {
            r.plant_flags |= plant_flags::COLLISION;
        }
    }
    let p = write_log(
        &dir.join("a"),
        run_info(&sc, "{}", "lockstep"),
        &recs,
        &[],
        0,
        Duration::ZERO,
    );
    let j = inspect_json(&p);
    assert_eq!(j["collisions"], 2);
    assert_eq!(j["outcome"], "collision");
    // a feature leaves the image and the run ends in FAULT: feature_lost
    let mut recs = known_records(&sc);
    for r in recs.iter_mut().filter(|r| r.cycle >= 800) {
        r.mode = Mode::Fault;
        r.fault = Some(Fault::FeatureOutside);
        r.fs = "vvvo".into();
        r.err_max_px = None;
    }
    let p = write_log(
        &dir.join("b"),
        run_info(&sc, "{}", "lockstep"),
        &recs,
        &[],
        0,
        Duration::ZERO,
    );
    let j = inspect_json(&p);
    assert_eq!(j["outcome"], "feature_lost");
    assert_eq!(j["converged"], false);
    assert_eq!(j["fault_cycles"], 200);
    assert!(
        close(f(&j, "final_error_px"), 1.0),
        "the last usable error (cycle 799): {j}"
    );
    // a joint at its stop before any feature is lost: joint_limit
    let mut recs = known_records(&sc);
    for r in recs.iter_mut().filter(|r| r.cycle >= 150) {
        r.plant_flags |= plant_flags::AT_STOP;
        r.mode = Mode::Tracking;
    }
    let p = write_log(
        &dir.join("c"),
        run_info(&sc, "{}", "lockstep"),
        &recs,
        &[],
        0,
        Duration::ZERO,
    );
    let j = inspect_json(&p);
    assert_eq!(j["outcome"], "joint_limit");
}

#[test]
fn a_truncated_log_is_read_to_its_last_chunk_and_flagged() {
    let sc = scenario();
    let dir = tmpdir("inspect-trunc");
    let recs: Vec<CycleRecord> = (0..3000).map(|c| plain_record(&sc, c)).collect();
    // 10 ms flushes, a pause every 500 records: several chunks
    let path = write_log(
        &dir,
        run_info(&sc, "{}", "realtime"),
        &recs,
        &[],
        500,
        Duration::from_millis(25),
    );
    let full = std::fs::read(&path).unwrap();
    let whole = runlog::reader::read_log(&path, runlog::reader::Topics::ALL).unwrap();
    assert_eq!(whole.cycles.len(), 3000);
    let j = inspect_json(&path);
    assert_eq!(j["cycles"], 3000);
    assert!(j["chunks"].as_u64().unwrap() >= 4, "{j}");

    // cut in the middle, as a SIGKILL leaves it
    let cut = dir.join("cut.mcap");
    std::fs::write(&cut, &full[..full.len() / 2]).unwrap();
    let o = vservo(&["inspect", cut.to_str().unwrap(), "--json"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let j: Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(j["truncated"], true);
    assert_eq!(j["complete"], false);
    let n = j["cycles"].as_u64().unwrap();
    assert!(n > 0 && n < 3000, "{n}");
    // a prefix of the run, nothing missing inside it
    assert_eq!(j["dropped_log_records"], 0);
    assert!(close(f(&j, "duration_s"), (n - 1) as f64 * 1e-3));
    assert!(String::from_utf8_lossy(&o.stderr).contains("truncated"));

    // only the footer missing: every cycle, still flagged
    let cut2 = dir.join("cut2.mcap");
    std::fs::write(&cut2, &full[..full.len() - 12]).unwrap();
    let j = inspect_json(&cut2);
    assert_eq!(j["truncated"], true);
    assert_eq!(j["cycles"], 3000);

    // the table says it too
    let t = vservo_ok(&["inspect", cut.to_str().unwrap()]);
    assert!(t.contains("TRUNCATED"), "{t}");

    // not an MCAP file at all: an error, not a panic
    let junk = dir.join("junk.mcap");
    std::fs::write(&junk, b"hello").unwrap();
    let o = vservo(&["inspect", junk.to_str().unwrap()]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("not an MCAP"));
}

#[test]
fn export_writes_every_record_as_csv() {
    let sc = scenario();
    let dir = tmpdir("export");
    let recs = known_records(&sc);
    let path = write_log(
        &dir,
        run_info(&sc, "{\"x\":1}", "realtime"),
        &recs,
        &[],
        0,
        Duration::ZERO,
    );
    let out = dir.join("csv");
    let text = export_cycles_csv(&path, &out);
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), 1 + recs.len());
    let header: Vec<&str> = lines[0].split(',').collect();
    let col = |name: &str| {
        header
            .iter()
            .position(|h| *h == name)
            .unwrap_or_else(|| panic!("no column {name}"))
    };
    // every row has every column
    assert!(lines.iter().all(|l| l.split(',').count() == header.len()));
    // the row of cycle 300 holds its numbers, at the record's resolutions
    let i = recs.iter().position(|r| r.cycle == 300).unwrap();
    let row: Vec<&str> = lines[1 + i].split(',').collect();
    assert_eq!(row[col("cycle")], "300");
    assert_eq!(row[col("err_max_px")].parse::<f64>().unwrap(), 7.5);
    assert_eq!(row[col("mode")], "tracking");
    let u1 = row[col("u1")].parse::<f64>().unwrap();
    assert!((u1 - recs[i].s_px[1].unwrap()[0]).abs() < runlog::record::RES_PX);
    let q2 = row[col("q2")].parse::<f64>().unwrap();
    assert!(
        (q2 - recs[i].q.unwrap()[1]).abs() < runlog::record::RES_RAD,
        "{q2}"
    );
    // an outside feature still has its coordinates; the fs column says it is outside
    let k = recs.iter().position(|r| r.cycle == 202).unwrap();
    let row: Vec<&str> = lines[1 + k].split(',').collect();
    assert_eq!(row[col("fs")], "vvvo");
    assert_eq!(row[col("u3")], "1393");
    // the attachments and the summary are there
    assert_eq!(
        std::fs::read_to_string(out.join("reference.json")).unwrap(),
        "{\"x\":1}"
    );
    assert!(std::fs::read_to_string(out.join("scenario.toml"))
        .unwrap()
        .contains("thesis-visibility"));
    let s: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(s["cycles"], 990);
}
