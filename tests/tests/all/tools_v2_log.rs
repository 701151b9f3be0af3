//! `vservo inspect`, `export` and `plot` still read a version 2 log (`runlog/tests/fixtures/
//! record-v2.mcap`, written by the version 2 writer: points `[u, v]`, absent values `null`).

use crate::support::tools::*;
use serde_json::Value;

fn fixture() -> String {
    root()
        .join("runlog/tests/fixtures/record-v2.mcap")
        .display()
        .to_string()
}

#[test]
fn inspect_export_and_plot_read_a_version_2_log() {
    let log = fixture();
    let s: Value = serde_json::from_str(&vservo_ok(&["inspect", &log, "--json"])).unwrap();
    assert_eq!(s["cycles"], 250);
    assert_eq!(s["fault_cycles"], 10);
    assert_eq!(s["lost_feature_cycles"], 10);
    assert_eq!(s["complete"], true);
    assert!(s["period_jitter_us"]["max"].as_f64().is_some());

    let dir = tmpdir("v2");
    let csv = dir.join("csv");
    vservo_ok(&["export", &log, "--csv", csv.to_str().unwrap()]);
    let text = std::fs::read_to_string(csv.join("cycles.csv")).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), 251);
    let header: Vec<&str> = lines[0].split(',').collect();
    let col = |n: &str| header.iter().position(|h| *h == n).unwrap();
    let row: Vec<&str> = lines[1 + 205].split(',').collect();
    // the lost feature and the missing joints are empty cells; version 2 stored no e or q_rel
    assert_eq!(row[col("u1")], "");
    assert_eq!(row[col("q1")], "");
    assert_eq!(row[col("e_u0")], "");
    assert_eq!(row[col("q_rel1")], "");
    assert!(!row[col("u0")].is_empty());
    let row: Vec<&str> = lines[1].split(',').collect();
    assert!(row[col("err_max_px")].parse::<f64>().is_ok());

    let plots = dir.join("plots");
    vservo_ok(&["plot", &log, "--out", plots.to_str().unwrap()]);
    for name in ["tracking", "camera_path_3d"] {
        let png = plots.join(format!("{name}.png"));
        assert!(image::open(&png).is_ok(), "{}", png.display());
    }
}
