//! `vservo eval --random`: the random-scene benchmark is reproducible for a seed, its failing
//! scenes replay from their TOML files, and four shards merge to the unsharded table. A small
//! case (4 scenes of each kind at 5000 roadmap nodes, one row) with one shared roadmap cache.

use crate::support::tools::*;
use serde_json::Value;
use std::collections::BTreeMap;

fn lines(stdout: &str) -> Vec<Value> {
    stdout
        .lines()
        .filter(|l| l.starts_with('{'))
        .map(|l| serde_json::from_str(l).expect("a JSON line"))
        .collect()
}

/// A run line without its wall time, keyed by (kind, scene, row).
fn keyed(v: &[Value]) -> BTreeMap<String, Value> {
    v.iter()
        .map(|l| {
            let mut l = l.clone();
            // the clocks differ between runs; everything else, checked_states included, may not
            l.as_object_mut().unwrap().remove("wall_s");
            l.as_object_mut().unwrap().remove("plan_s");
            (format!("{} {} {}", l["kind"], l["scene"], l["row"]), l)
        })
        .collect()
}

#[test]
fn the_random_benchmark_is_reproducible_replays_its_failures_and_merges_its_shards() {
    let cache = root().join("target/test-cache/random");
    let cache = cache.to_str().unwrap();
    let dir = tmpdir("random");
    let fail_dir = dir.join("failing");
    let common = [
        "eval",
        "--random",
        "4",
        "--seed",
        "5",
        "--nodes",
        "5000",
        "--errors",
        "0.2",
        // planning with the estimate alone: what this test checks does not need the set, whose
        // failing queries (and their fallback) cost most of its time
        "--uncertainty",
        "0",
        "--cache-dir",
        cache,
    ];
    let mut args = common.to_vec();
    let fd = fail_dir.to_str().unwrap();
    args.extend(["--out", fd]);
    let all = vservo_ok(&args);
    let whole = lines(&all);
    assert_eq!(whole.len(), 8, "4 scenes of each kind, one row");
    let whole_file = dir.join("all.jsonl");
    std::fs::write(&whole_file, &all).unwrap();

    // four shards: the same runs, with the same results, and the same merged table
    let mut shard_files = Vec::new();
    let mut sharded = Vec::new();
    for i in 0..4 {
        let s = format!("{i}/4");
        let mut a = common.to_vec();
        a.extend(["--shard", &s]);
        let out = vservo_ok(&a);
        sharded.extend(lines(&out));
        let f = dir.join(format!("shard{i}.jsonl"));
        std::fs::write(&f, out).unwrap();
        shard_files.push(f);
    }
    assert_eq!(
        keyed(&whole),
        keyed(&sharded),
        "the same seed gives the same runs"
    );
    let whole_table = vservo_ok(&["eval", "--merge", whole_file.to_str().unwrap()]);
    let mut m = vec!["eval", "--merge"];
    m.extend(shard_files.iter().map(|f| f.to_str().unwrap()));
    assert_eq!(vservo_ok(&m), whole_table);
    assert!(whole_table.contains("| visibility |") && whole_table.contains("| occlusion |"));

    // every failing run wrote its scene; one of them replays to the same outcome
    let failing: Vec<&Value> = whole.iter().filter(|l| l["success"] == false).collect();
    let files: Vec<_> = std::fs::read_dir(&fail_dir)
        .map(|r| r.filter_map(|e| e.ok().map(|e| e.path())).collect())
        .unwrap_or_default();
    assert_eq!(files.len(), failing.len());
    if let Some(l) = failing.first() {
        let name = format!(
            "random-{}-5-{}-20.toml",
            l["kind"].as_str().unwrap(),
            l["scene"]
        );
        let f = fail_dir.join(name);
        let o = vservo(&["eval", f.to_str().unwrap(), "--json", "--cache-dir", cache]);
        assert!(
            !o.status.success(),
            "a failing scene fails its [expect] again"
        );
        let v: Value = serde_json::from_slice(&o.stdout).expect("eval --json");
        assert_eq!(v["results"][0]["outcome"], l["outcome"]);
    }
}

/// `--view-samples 0,100`: a row per value on the same scenes, named by it; the roadmap-only row
/// adds no view sample, and the plans' table reports both.
#[test]
fn view_sample_rows_run_the_same_scenes_with_and_without_view_samples() {
    let cache = root().join("target/test-cache/random");
    let out = vservo_ok(&[
        "eval",
        "--random",
        "2",
        "--seed",
        "5",
        "--kind",
        "visibility",
        "--nodes",
        "2000",
        "--errors",
        "0",
        "--view-samples",
        "0,100",
        "--cache-dir",
        cache.to_str().unwrap(),
    ]);
    let v = lines(&out);
    assert_eq!(v.len(), 4, "2 scenes, 2 rows");
    for l in &v {
        let n = l["view_samples"].as_u64().expect("view_samples");
        assert!(
            l["row"]
                .as_str()
                .unwrap()
                .ends_with(&format!("view samples {n}")),
            "{l}"
        );
        if n == 0 {
            if let Some(p) = l.get("plan") {
                assert_eq!(p["view_samples"], 0, "{l}");
            }
        }
        // a planned row reports the query's work, found or not; a goal refused before the
        // search (`goal_unreachable`) checked no state
        let states = l["checked_states"].as_u64().expect("checked_states");
        assert!(states > 0 || l["reason"] == "goal_unreachable", "{l}");
        assert!(l["plan_s"].as_f64().expect("plan_s") > 0.0, "{l}");
        if let Some(p) = l.get("plan") {
            // the set's uncertainty, or 0 when the query fell back to the estimate alone
            let held = p["uncertainty_held"].as_f64().expect("uncertainty_held");
            assert!(
                held == 0.0 || Some(held) == l["intrinsics_uncertainty"].as_f64(),
                "{l}"
            );
            assert!(
                p["camera_path_m"].as_f64().unwrap()
                    >= p["straight_line_m"].as_f64().unwrap() - 1e-9
            );
        }
    }
    assert!(
        v.iter().any(|l| l["checked_states"].as_u64() > Some(0)),
        "some query searched"
    );
    let views_dir = tmpdir("random-views");
    let table = vservo_ok(&["eval", "--merge", &{
        let f = views_dir.join("v.jsonl");
        std::fs::write(&f, &out).unwrap();
        f.to_str().unwrap().to_string()
    }]);
    assert!(table.contains("view samples 0") && table.contains("view samples 100"));
    assert!(
        table.contains("| planned (with the estimate alone) |"),
        "{table}"
    );
}

/// `--calibration-probe-deg 0,3` at 20 % intrinsics error: a row per value on the same scenes;
/// the calibrated row reports its probes and the intrinsics it found, which are the true ones
/// (noise-free probes), and the other row reports no calibration.
#[test]
fn calibration_rows_report_the_intrinsics_their_probes_found() {
    let cache = root().join("target/test-cache/random");
    let out = vservo_ok(&[
        "eval",
        "--random",
        "2",
        "--seed",
        "5",
        "--kind",
        "visibility",
        "--nodes",
        "2000",
        "--errors",
        "0.2",
        "--calibration-probe-deg",
        "0,3",
        "--cache-dir",
        cache.to_str().unwrap(),
    ]);
    let v = lines(&out);
    assert_eq!(v.len(), 4, "2 scenes, 2 rows");
    for l in &v {
        let deg = l["calibration_probe_deg"]
            .as_f64()
            .expect("calibration_probe_deg");
        let row = l["row"].as_str().unwrap();
        if deg == 0.0 {
            assert!(l.get("calibration").is_none(), "{l}");
            assert!(!row.contains("calibrated"), "{l}");
            continue;
        }
        assert!(row.contains("calibrated (3 deg probes)"), "{l}");
        let c = &l["calibration"];
        assert!(c["probes"].as_u64().expect("probes") >= 2, "{l}");
        assert!(c["error_vs_true"].as_f64().expect("error") < 1e-6, "{l}");
        assert!(c["rms_px"].as_f64().expect("rms") < 1e-6, "{l}");
        assert_eq!(c["intrinsics_px"].as_array().map(Vec::len), Some(4), "{l}");
    }
}
