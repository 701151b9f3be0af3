//! End-to-end tests of `vservo roadmap build` and `vservo plan` through the real binary: the JSON
//! summaries, a reference the model accepts, corrupt and mismatched roadmap files refused with a
//! clear message, a walled-off scenario reported as such, and the help texts.

use model::{Reference, Scenario};
use std::path::PathBuf;
use std::process::{Command, Output};
use std::sync::atomic::{AtomicUsize, Ordering};

/// Small roadmaps keep the suite quick (thesis-occlusion plans on 3000 nodes with its seed).
const NODES: &str = "3000";

fn vservo() -> PathBuf {
    crate::support::bin("vservo")
}

/// A temporary file path, unique to this process and call, removed when dropped.
struct Tmp(PathBuf);

impl Tmp {
    fn new(name: &str) -> Tmp {
        static N: AtomicUsize = AtomicUsize::new(0);
        let n = N.fetch_add(1, Ordering::Relaxed);
        Tmp(std::env::temp_dir().join(format!(
            "vservo-planner-cli-{}-{n}-{name}",
            std::process::id()
        )))
    }
    fn s(&self) -> &str {
        self.0.to_str().expect("UTF-8 temp path")
    }
}

impl Drop for Tmp {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.0);
    }
}

fn run(args: &[&str]) -> Output {
    Command::new(vservo())
        .args(args)
        .output()
        .expect("vservo runs")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn json(o: &Output) -> serde_json::Value {
    serde_json::from_slice(&o.stdout).unwrap_or_else(|e| {
        panic!(
            "JSON on stdout ({e}): {:?}; stderr: {}",
            String::from_utf8_lossy(&o.stdout),
            stderr(o)
        )
    })
}

/// A failure the user can read: exit code 1 (not a panic's 101), no panic message, and stderr
/// naming `what` (the file) and every one of `says`.
fn assert_clear_error(o: &Output, what: &str, says: &[&str]) -> String {
    let err = stderr(o);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    assert!(err.contains(what), "does not name {what}: {err}");
    for s in says {
        assert!(err.contains(s), "does not say {s:?}: {err}");
    }
    err
}

/// `vservo roadmap build --scenario <scenario> --nodes 3000 --json <extra>` into a new file.
fn build_map(scenario: &str, extra: &[&str]) -> (Tmp, serde_json::Value) {
    let map = Tmp::new("map.rmap");
    let mut args = vec![
        "roadmap",
        "build",
        "--scenario",
        scenario,
        "--nodes",
        NODES,
        "--out",
        map.s(),
        "--json",
    ];
    args.extend(extra);
    let o = run(&args);
    assert!(o.status.success(), "{}", stderr(&o));
    let v = json(&o);
    (map, v)
}

fn num(v: &serde_json::Value, key: &str) -> f64 {
    v[key]
        .as_f64()
        .unwrap_or_else(|| panic!("{key} is not a number in {v}"))
}

#[test]
fn roadmap_build_then_plan_writes_a_valid_reference() {
    let (map, b) = build_map("thesis-occlusion", &[]);
    assert_eq!(b["nodes"].as_u64(), Some(3000), "{b}");
    assert!(b["edges"].as_u64().is_some_and(|e| e > 3000), "{b}");
    for k in ["build_s", "sampling_s", "knn_s", "edge_check_s"] {
        let t = num(&b, k);
        assert!(t.is_finite() && t >= 0.0, "{k}: {b}");
    }
    assert!(num(&b, "build_s") > 0.0);
    assert!(std::fs::metadata(&map.0).unwrap().len() > 3000 * 40);

    let out = Tmp::new("ref.json");
    let o = run(&[
        "plan",
        "--scenario",
        "thesis-occlusion",
        "--roadmap",
        map.s(),
        "--nodes",
        NODES,
        "--out",
        out.s(),
        "--json",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let p = json(&o);
    assert_eq!(p["found"], serde_json::Value::Bool(true), "{p}");
    assert!(p["reason"].is_null(), "{p}");
    assert_eq!(p["roadmap_nodes"].as_u64(), Some(3000), "{p}");
    assert_eq!(
        p["roadmap_edges"], b["edges"],
        "the loaded map is the built one"
    );
    // the shelf is in the way: the path goes through the roadmap
    assert!(p["path_nodes"].as_u64().is_some_and(|n| n > 2), "{p}");
    for k in ["samples", "duration_s", "min_fov_margin_px", "query_ms"] {
        assert!(num(&p, k) > 0.0, "{k}: {p}");
    }

    let text = std::fs::read_to_string(&out.0).expect("reference written");
    let r = Reference::from_json(&text).expect("the model reads the reference");
    r.validate().expect("a valid reference");
    assert_eq!(r.scenario, "thesis-occlusion");
    assert!(!r.regulation_only);
    assert_eq!(p["samples"].as_u64(), Some(r.samples.len() as u64));
    assert!((num(&p, "duration_s") - r.duration_s).abs() < 1e-9);
    assert_eq!(r.samples.last().unwrap().s_px, r.s_desired_px);
    assert_eq!(r.samples[0].s_px, r.s_init_px);
    let margin = Scenario::resolve("thesis-occlusion")
        .unwrap()
        .planner
        .fov_margin_px;
    assert!(num(&p, "min_fov_margin_px") >= margin - 0.25, "{p}");
}

#[test]
fn corrupt_roadmap_files_are_clear_errors() {
    let (map, _) = build_map("thesis-occlusion", &[]);
    let good = std::fs::read(&map.0).unwrap();
    let mid = good.len() / 2;
    let mut flipped = good.clone();
    flipped[mid] ^= 0x01;
    let mut bad_magic = good.clone();
    bad_magic[0] ^= 0xff;
    let mut longer = good.clone();
    longer.extend_from_slice(b"trailing junk");
    let cases: [(&str, Vec<u8>, &[&str]); 6] = [
        ("flipped", flipped, &["corrupt", "checksum"]),
        ("truncated", good[..mid].to_vec(), &["truncated"]),
        (
            "last-byte-cut",
            good[..good.len() - 1].to_vec(),
            &["truncated"],
        ),
        ("magic", bad_magic, &["not a vservo roadmap file"]),
        ("empty", Vec::new(), &["not a vservo roadmap file"]),
        ("longer", longer, &["corrupt", "checksum"]),
    ];
    for (name, bytes, says) in cases {
        let f = Tmp::new(&format!("{name}.rmap"));
        std::fs::write(&f.0, bytes).unwrap();
        let out = Tmp::new("ref.json");
        let o = run(&[
            "plan",
            "--scenario",
            "thesis-occlusion",
            "--roadmap",
            f.s(),
            "--nodes",
            NODES,
            "--out",
            out.s(),
            "--json",
        ]);
        let err = assert_clear_error(&o, f.s(), says);
        eprintln!("{name}: {err}");
        assert!(!out.0.exists(), "{name}: no reference from a corrupt map");
    }
    // a file that is not there
    let missing = Tmp::new("missing.rmap");
    let out = Tmp::new("ref.json");
    let o = run(&[
        "plan",
        "--scenario",
        "thesis-occlusion",
        "--roadmap",
        missing.s(),
        "--out",
        out.s(),
    ]);
    assert_clear_error(&o, missing.s(), &["cannot read"]);
    assert!(!out.0.exists());
}

#[test]
fn roadmap_for_another_scenario_or_parameters_is_refused() {
    let (map, b) = build_map("thesis-occlusion", &[]);
    let (map_k, _) = build_map("thesis-occlusion", &["--neighbors", "10"]);
    assert!(b["key"].as_str().is_some_and(|k| k.len() == 64), "{b}");
    let mismatch = "built for another robot, scene or parameters";
    let cases: [(&str, &Tmp, Vec<&str>); 5] = [
        // another scene (no shelf) and camera
        (
            "other scenario",
            &map,
            vec!["--scenario", "thesis-visibility", "--nodes", NODES],
        ),
        (
            "other seed",
            &map,
            vec![
                "--scenario",
                "thesis-occlusion",
                "--nodes",
                NODES,
                "--seed",
                "7",
            ],
        ),
        // without --nodes the scenario asks for its own N (50000)
        ("other N", &map, vec!["--scenario", "thesis-occlusion"]),
        (
            "other k",
            &map,
            vec![
                "--scenario",
                "thesis-occlusion",
                "--nodes",
                NODES,
                "--neighbors",
                "10",
            ],
        ),
        (
            "other k (file)",
            &map_k,
            vec!["--scenario", "thesis-occlusion", "--nodes", NODES],
        ),
    ];
    for (name, file, extra) in cases {
        let out = Tmp::new("ref.json");
        let mut args = vec!["plan", "--roadmap", file.s(), "--out", out.s(), "--json"];
        args.extend(extra);
        let o = run(&args);
        let err = assert_clear_error(&o, file.s(), &[mismatch, "vservo roadmap build"]);
        eprintln!("{name}: {err}");
        assert!(!out.0.exists(), "{name}: no plan on the wrong map");
    }
    // control: the same scenario with the same parameters loads it
    let out = Tmp::new("ref.json");
    let o = run(&[
        "plan",
        "--scenario",
        "thesis-occlusion",
        "--nodes",
        NODES,
        "--roadmap",
        map.s(),
        "--out",
        out.s(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(out.0.exists());
}

/// thesis-occlusion with a thin beam 20 cm over the target along x (planner/tests/failures.rs):
/// both ends connect to the roadmap, and no path keeps the target in view between them.
#[test]
fn walled_off_scenario_reports_no_path() {
    let shelf = "center_m = [0.43, 0.0, 0.20]\nhalf_extents_m = [0.025, 0.025, 0.005]";
    let beam = "center_m = [0.525, 0.0, 0.20]\nhalf_extents_m = [0.375, 0.01, 0.005]";
    let base = model::scenario::builtin("thesis-occlusion").unwrap();
    assert!(base.contains(shelf), "the built-in scenario changed");
    let file = Tmp::new("walled-off.toml");
    // the roadmap's cut is the point, not the uncertainty set: with thesis-occlusion's 1 % set
    // the beam's predicted image already leaves q_init unconnected (start_not_connectable)
    let u = "intrinsics_uncertainty = 0.01";
    assert!(base.contains(u), "the built-in scenario changed");
    let text = base
        .replace(shelf, beam)
        .replace(u, "intrinsics_uncertainty = 0.0");
    std::fs::write(&file.0, text).unwrap();
    let out = Tmp::new("ref.json");
    let o = run(&[
        "plan",
        "--scenario",
        file.s(),
        "--nodes",
        NODES,
        "--out",
        out.s(),
        "--json",
    ]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    let p = json(&o);
    assert_eq!(p["found"], serde_json::Value::Bool(false), "{p}");
    assert_eq!(p["reason_code"], "no_path", "{p}");
    let reason = p["reason"].as_str().expect("reason");
    assert!(reason.starts_with("no_path: "), "{reason}");
    assert!(
        reason.contains("obstacle 0 occludes the target"),
        "{reason}"
    );
    assert_eq!(p["roadmap_nodes"].as_u64(), Some(3000), "{p}");
    for k in ["path_nodes", "samples", "duration_s", "query_ms"] {
        assert!(!p[k].is_null(), "{k}: {p}");
    }
    // the work the refusal cost, the count `[planner] max_query_states` bounds
    assert!(p["checked_states"].as_u64().is_some_and(|n| n > 0), "{p}");
    assert!(stderr(&o).contains("no plan: no_path"), "{}", stderr(&o));
    assert!(!out.0.exists(), "no reference without a plan");
}

#[test]
fn regulation_only_reference_through_the_cli() {
    let out = Tmp::new("reg.json");
    let o = run(&[
        "plan",
        "--scenario",
        "thesis-visibility",
        "--regulation-only",
        "--out",
        out.s(),
        "--json",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let p = json(&o);
    assert_eq!(p["found"], serde_json::Value::Bool(true), "{p}");
    let r = Reference::from_json(&std::fs::read_to_string(&out.0).unwrap()).unwrap();
    r.validate().unwrap();
    assert!(r.regulation_only && r.samples.is_empty());
    assert_eq!(r.s_desired_px.len(), 4);
}

/// The `--flag` names of a clap help text's options, each with its description.
fn help_flags(args: &[&str]) -> Vec<(String, String)> {
    let o = run(args);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = String::from_utf8(o.stdout).unwrap();
    text.lines()
        .map(str::trim_start)
        .filter(|l| l.starts_with("--") || l.starts_with("-h, --"))
        .map(|l| {
            let l = l.trim_start_matches("-h, ");
            let (flag, rest) = l.split_once(' ').unwrap_or((l, ""));
            let desc = rest.trim_start();
            let desc = if desc.starts_with('<') {
                desc.split_once('>').map_or("", |(_, d)| d).trim()
            } else {
                desc
            };
            (flag.to_string(), desc.to_string())
        })
        .collect()
}

#[test]
fn help_mentions_every_flag() {
    let expect: [(&[&str], &[&str]); 2] = [
        (
            &["roadmap", "build", "--help"],
            &[
                "--scenario",
                "--out",
                "--nodes",
                "--neighbors",
                "--seed",
                "--threads",
                "--json",
            ],
        ),
        (
            &["plan", "--help"],
            &[
                "--scenario",
                "--roadmap",
                "--out",
                "--json",
                "--regulation-only",
                "--nodes",
                "--neighbors",
                "--seed",
                "--publish",
                "--prefix",
                "--publish-timeout-s",
                "--iceoryx2-config",
            ],
        ),
    ];
    for (args, flags) in expect {
        let listed = help_flags(args);
        for f in flags {
            let d = listed
                .iter()
                .find(|(l, _)| l == f)
                .unwrap_or_else(|| panic!("{args:?} does not list {f}: {listed:?}"));
            assert!(!d.1.is_empty(), "{args:?}: {f} has no description");
        }
        // and nothing undocumented beyond them and --help
        for (l, d) in &listed {
            assert!(
                l == "--help" || flags.contains(&l.as_str()),
                "{args:?}: {l} ({d}) is not in this test's list"
            );
        }
    }
    // `vservo roadmap --help` offers `build`
    let o = run(&["roadmap", "--help"]);
    assert!(o.status.success());
    assert!(String::from_utf8_lossy(&o.stdout).contains("build"));
}

#[test]
fn roadmap_build_refuses_bad_arguments() {
    let out = Tmp::new("map.rmap");
    let o = run(&[
        "roadmap",
        "build",
        "--scenario",
        "thesis-occlusion",
        "--nodes",
        "0",
        "--out",
        out.s(),
    ]);
    assert_clear_error(&o, "--nodes", &[]);
    assert!(!out.0.exists());
    let o = run(&[
        "roadmap",
        "build",
        "--scenario",
        "/no/such/scenario.toml",
        "--out",
        out.s(),
    ]);
    assert_clear_error(&o, "/no/such/scenario.toml", &[]);
    // an unwritable output path names the file
    let o = run(&[
        "roadmap",
        "build",
        "--scenario",
        "thesis-occlusion",
        "--nodes",
        "50",
        "--out",
        "/no/such/dir/map.rmap",
    ]);
    assert_clear_error(&o, "/no/such/dir/map.rmap", &["cannot write"]);
}

/// `--nodes` and `--neighbors` past their caps (`i64::MAX` panicked the planner with "capacity
/// overflow") are refused before anything is built, with the flag, the value and the range.
#[test]
fn roadmap_sizes_past_their_caps_are_refused_with_the_range() {
    for (flag, value, range) in [
        ("--nodes", "1000001", "[1, 1000000]"),
        ("--nodes", "9223372036854775807", "[1, 1000000]"),
        ("--neighbors", "1001", "[1, 1000]"),
        ("--neighbors", "9223372036854775807", "[1, 1000]"),
    ] {
        let out = Tmp::new("capped.json");
        let o = run(&[
            "plan",
            "--scenario",
            "thesis-visibility",
            flag,
            value,
            "--out",
            out.s(),
        ]);
        assert_clear_error(&o, flag, &[value, range]);
        assert!(!out.0.exists(), "{flag} {value}: nothing written");
    }
}

/// The number flags of the other subcommands are refused outside their ranges, with the flag, the
/// value and the range, before anything runs (issue: hardening).
#[test]
fn number_flags_of_every_subcommand_are_refused_outside_their_ranges() {
    let cases: [(&[&str], &str, &str, &str); 7] = [
        (
            &["eval", "--random", "1", "--view-samples", "0,10001"],
            "--view-samples",
            "10001",
            "[0, 10000]",
        ),
        (
            &["demo", "--timeout-s", "inf"],
            "--timeout-s",
            "inf",
            "[0.001, 1000000]",
        ),
        (&["eval", "--random", "0"], "--random", "0", "1..=100000"),
        (
            &["eval", "--settle-s", "1e9", "scenarios"],
            "--settle-s",
            "1e9",
            "[0, 3600]",
        ),
        (
            &[
                "plan",
                "--publish",
                "--publish-timeout-s",
                "nan",
                "--out",
                "/nonexistent/x.json",
            ],
            "--publish-timeout-s",
            "nan",
            "[0.001, 3600]",
        ),
        (
            &[
                "roadmap",
                "build",
                "--threads",
                "0",
                "--out",
                "/nonexistent/x",
            ],
            "--threads",
            "0",
            "[1, 1024]",
        ),
        (
            &["view", "--rate-hz", "0"],
            "--rate-hz",
            "0",
            "[0.001, 10000]",
        ),
    ];
    for (args, flag, value, range) in cases {
        let o = run(args);
        let err = stderr(&o);
        // clap's usage error: exit 2, the flag, the value and the range
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        for s in [flag, value, range] {
            assert!(err.contains(s), "{args:?} does not say {s:?}: {err}");
        }
    }
}
