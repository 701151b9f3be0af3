//! End-to-end tests of `vservo kin`: golden values through the real binary, JSON shape, and a
//! clear error for bad input.

use std::path::PathBuf;
use std::process::Command;

fn vservo() -> PathBuf {
    crate::support::bin("vservo")
}

fn run_json(args: &[&str]) -> serde_json::Value {
    let out = Command::new(vservo()).args(args).output().expect("runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("JSON on stdout")
}

fn f(v: &serde_json::Value) -> Vec<f64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

#[test]
fn fk_golden_q_zero() {
    let v = run_json(&["kin", "fk", "--deg", "0", "0", "0", "0", "0", "--json"]);
    let p = f(&v["position_m"]);
    assert!((p[0] - 0.508).abs() < 1e-9 && p[1].abs() < 1e-9 && (p[2] - 0.117_776).abs() < 1e-9);
    let rot = v["rotation"].as_array().unwrap();
    // optical axis (third column) along base -z
    let z: Vec<f64> = rot.iter().map(|row| row[2].as_f64().unwrap()).collect();
    assert!((z[2] + 1.0).abs() < 1e-9, "{z:?}");
    assert_eq!(f(&v["quaternion_wxyz"]).len(), 4);
}

#[test]
fn ik_inverts_fk_through_the_cli() {
    let q = ["15", "40", "-60", "-25", "30"];
    let mut args = vec![
        "kin",
        "fk",
        "--json",
        "--scenario",
        "thesis-visibility",
        "--deg",
    ];
    args.extend(q);
    let fk = run_json(&args);
    let p: Vec<String> = f(&fk["position_m"]).iter().map(|x| x.to_string()).collect();
    let qu: Vec<String> = f(&fk["quaternion_wxyz"])
        .iter()
        .map(|x| x.to_string())
        .collect();
    let mut args: Vec<&str> = vec!["kin", "ik", "--json", "--position-m"];
    args.extend(p.iter().map(String::as_str));
    args.push("--quaternion-wxyz");
    args.extend(qu.iter().map(String::as_str));
    args.extend(["--seed-deg", "10", "35", "-55", "-20", "25"]);
    let ik = run_json(&args);
    let got = f(&ik["q_deg"]);
    for (g, w) in got.iter().zip(q) {
        assert!((g - w.parse::<f64>().unwrap()).abs() < 1e-6, "{got:?}");
    }
    assert!(ik["residual_m"].as_f64().unwrap() < 1e-9);
    assert!(ik["residual_rad"].as_f64().unwrap() < 1e-9);
}

#[test]
fn bad_input_is_a_clear_error() {
    let out = Command::new(vservo())
        .args(["kin", "fk", "--deg", "0", "0", "0"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let out = Command::new(vservo())
        .args([
            "kin",
            "fk",
            "--deg",
            "0",
            "0",
            "0",
            "0",
            "0",
            "--scenario",
            "/no/such.toml",
        ])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("/no/such.toml") && err.contains("no such file"),
        "{err}"
    );
    let out = Command::new(vservo())
        .args([
            "kin",
            "ik",
            "--position-m",
            "0.4",
            "0",
            "0.3",
            "--quaternion-wxyz",
            "0",
            "0",
            "0",
            "0",
        ])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("quaternion is zero"));
}
