//! `vservo eval`: the shipped scenarios against their `[expect]` tables (in lockstep, in
//! process), and a failing expectation makes it exit non-zero.

use crate::support::tools::*;
use serde_json::Value;

/// Scenarios whose `[expect]` states the thesis's result but which do not reach it yet, with
/// what happens instead (measured). Remove an entry when its scenario passes.
const KNOWN_GAPS: &[(&str, &str)] = &[];

#[test]
fn the_shipped_scenarios_meet_their_expectations() {
    let o = vservo(&["eval", "scenarios", "--json"]);
    let j: Value = serde_json::from_slice(&o.stdout).unwrap_or_else(|e| {
        panic!(
            "not JSON ({e}):\n{}\n{}",
            String::from_utf8_lossy(&o.stdout),
            String::from_utf8_lossy(&o.stderr)
        )
    });
    let results = j["results"].as_array().unwrap();
    assert!(results.len() >= 14, "{} scenarios", results.len());
    let mut unexpected = Vec::new();
    for r in results {
        let name = r["scenario"].as_str().unwrap();
        let passed = r["passed"].as_bool().unwrap();
        let known = KNOWN_GAPS.iter().any(|(n, _)| *n == name);
        if !passed && !known {
            unexpected.push(format!("{name}: {}", r["failures"]));
        }
        if passed && known {
            eprintln!("{name} passes now: remove it from KNOWN_GAPS");
        }
    }
    assert!(unexpected.is_empty(), "failed: {unexpected:#?}");
    // the thesis's central claims hold either way
    let get = |n: &str| results.iter().find(|r| r["scenario"] == n).unwrap();
    assert_eq!(get("classical-visibility")["outcome"], "feature_lost");
    assert_eq!(get("classical-small")["outcome"], "converged");
    assert_eq!(get("thesis-visibility")["outcome"], "converged");
    assert_eq!(
        get("thesis-occlusion")["summary"]["occluded_feature_cycles"],
        0
    );
    // the exit status says whether everything passed
    let all_pass = results.iter().all(|r| r["passed"].as_bool().unwrap());
    assert_eq!(o.status.success(), all_pass);
}

#[test]
fn a_failed_expectation_exits_non_zero() {
    let dir = tmpdir("eval-fail");
    let text = std::fs::read_to_string(root().join("scenarios/classical-small.toml")).unwrap();
    let wrong = text.replace("outcome = \"converged\"", "outcome = \"feature_lost\"");
    assert_ne!(wrong, text);
    let f = dir.join("wrong.toml");
    std::fs::write(&f, wrong).unwrap();
    let o = vservo(&["eval", f.to_str().unwrap()]);
    assert!(!o.status.success());
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        out.contains("FAIL: outcome converged, expected feature_lost"),
        "{out}"
    );
    assert!(out.contains("0 passed, 1 failed"), "{out}");
    // and the same scenario as shipped passes, writing its log and figures with --out
    let out_dir = dir.join("out");
    vservo_ok(&[
        "eval",
        "scenarios/classical-small.toml",
        "--out",
        out_dir.to_str().unwrap(),
    ]);
    let run = out_dir.join("classical-small");
    for f in [
        "run.mcap",
        "reference.json",
        "summary.json",
        "plots/tracking.png",
    ] {
        assert!(run.join(f).is_file(), "{f} missing");
    }
    let j: Value = serde_json::from_str(&vservo_ok(&[
        "inspect",
        run.join("run.mcap").to_str().unwrap(),
        "--json",
    ]))
    .unwrap();
    assert_eq!(j["outcome"], "converged");
    assert_eq!(j["complete"], true);
}

#[test]
fn stalls_are_survived_and_only_the_outcome_is_checked() {
    let o = vservo(&[
        "eval",
        "scenarios/thesis-visibility.toml",
        "--stall",
        "plant:0.273:22",
        "--stall",
        "daemon:1.0:28",
        "--json",
    ]);
    let j: Value = serde_json::from_slice(&o.stdout).unwrap_or_else(|e| {
        panic!(
            "not JSON ({e}):\n{}\n{}",
            String::from_utf8_lossy(&o.stdout),
            String::from_utf8_lossy(&o.stderr)
        )
    });
    let results = j["results"].as_array().unwrap();
    assert_eq!(results.len(), 2, "one run per stall");
    let kinds: Vec<&str> = results
        .iter()
        .map(|r| r["stall"]["kind"].as_str().unwrap())
        .collect();
    assert_eq!(kinds, ["plant", "daemon"]);
    for r in results {
        assert_eq!(r["outcome"], "converged", "{r}");
        assert!(r["passed"].as_bool().unwrap(), "{r}");
    }
    // the plant stall faulted the run on the stale joint state and it resumed
    assert!(results[0]["summary"]["fault_cycles"].as_u64().unwrap() > 0);
    assert!(o.status.success());
}

#[test]
fn a_malformed_stall_is_refused_with_the_expected_form() {
    for bad in ["daemon:x:28", "arm:1:28", "daemon:1", "plant:1:-5"] {
        let o = vservo(&["eval", "thesis-visibility", "--stall", bad]);
        assert_eq!(o.status.code(), Some(2), "{bad}");
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains("expected KIND:AT_S:LEN_MS"), "{bad}: {err}");
    }
}
