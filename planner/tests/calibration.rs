//! The intrinsics calibration of a scenario (`[estimate] calibration_probe_deg`): its probes,
//! what it recovers, and that planner and controller use what it found.

use model::scenario::{builtin, Scenario};
use model::Intrinsics;
use planner::inputs;

/// thesis-visibility with `[estimate]` and `[camera] noise_px` replaced.
fn thesis(error: f64, probe_deg: f64, noise_px: f64) -> Scenario {
    let text = builtin("thesis-visibility")
        .expect("embedded")
        .replace(
            "intrinsics_error = 0.0",
            &format!("intrinsics_error = {error}\ncalibration_probe_deg = {probe_deg}"),
        )
        .replace("noise_px = 0.0", &format!("noise_px = {noise_px}"));
    Scenario::from_toml_str(&text, "thesis-visibility").unwrap_or_else(|e| panic!("{e}"))
}

/// Largest relative difference of two intrinsics.
fn rel(a: &Intrinsics, b: &Intrinsics) -> f64 {
    [(a.fx, b.fx), (a.fy, b.fy), (a.cx, b.cx), (a.cy, b.cy)]
        .iter()
        .map(|(x, y)| (x / y - 1.0).abs())
        .fold(0.0, f64::max)
}

#[test]
fn without_probes_the_scenario_estimate_is_used_and_nothing_is_calibrated() {
    let sc = thesis(0.2, 0.0, 0.0);
    let est = inputs::scenario_estimate(&sc);
    assert_eq!(est.calibration, None);
    assert_eq!(est.probes, 0);
    assert_eq!(est.intrinsics, sc.estimated_intrinsics);
}

#[test]
fn probes_recover_intrinsics_twenty_percent_off_and_planner_and_controller_use_them() {
    let sc = thesis(0.2, 3.0, 0.0);
    let truth = sc.camera.intrinsics;
    assert!(rel(&sc.estimated_intrinsics, &truth) > 0.19);
    let (s_init, probes) = inputs::scenario_probes(&sc);
    assert_eq!(s_init.len(), 4);
    assert_eq!(
        probes.len(),
        10,
        "every probe of the open scene is reachable and sees the target"
    );
    let est = inputs::scenario_estimate(&sc);
    let c = est.calibration.expect("asked").expect("calibrates");
    assert!(rel(&est.intrinsics, &truth) < 1e-6, "{c:?}");
    assert!(
        c.prior_rms_px > 1.0,
        "the prior disagreed with the probes: {c:?}"
    );
    assert_eq!(est.probes, 10);
    let (input, once) = inputs::scenario_inputs(&sc).expect("images");
    assert_eq!(once, est, "the inputs carry the same estimate");
    assert_eq!(input.intrinsics, est.intrinsics);
    let r = model::Reference::regulation_only(
        "t",
        &sc.estimated_intrinsics,
        0.5,
        input.s_init.iter().map(|p| [p.x, p.y]).collect(),
        input.s_desired.iter().map(|p| [p.x, p.y]).collect(),
        vec![1.0; 4],
    );
    let k = inputs::controller_reference(&once, r).estimated_intrinsics;
    assert_eq!(
        k,
        [
            est.intrinsics.fx,
            est.intrinsics.fy,
            est.intrinsics.cx,
            est.intrinsics.cy
        ]
    );
}

#[test]
fn under_one_pixel_of_camera_noise_the_calibration_is_within_two_percent_and_seeded() {
    let sc = thesis(0.4, 3.0, 1.0);
    let a = inputs::scenario_estimate(&sc);
    let c = a.calibration.expect("asked").expect("calibrates");
    let e = rel(&a.intrinsics, &sc.camera.intrinsics);
    assert!(e < 0.02, "{e} {c:?}");
    assert!(c.rms_px > 0.0 && c.rms_px < 1.0, "{c:?}");
    assert_eq!(
        inputs::scenario_estimate(&sc),
        a,
        "the probe noise is seeded"
    );
}

#[test]
fn a_probe_past_the_joint_limit_margin_is_not_made_and_the_rest_still_calibrate() {
    // joint 5 at -1 deg with its upper limit at 3 deg: the +3 deg probe would come within 1 deg
    let text = builtin("thesis-visibility")
        .expect("embedded")
        .replace(
            "intrinsics_error = 0.0",
            "intrinsics_error = 0.2\ncalibration_probe_deg = 3",
        )
        .replacen(
            "[planner]",
            "[robot]\njoint_limits_deg = [[-175, 175], [-30, 120], [-150, 150], [-110, 110], [-180, 3]]\n\n[planner]",
            1,
        );
    let sc = Scenario::from_toml_str(&text, "limit.toml").unwrap_or_else(|e| panic!("{e}"));
    let (_, probes) = inputs::scenario_probes(&sc);
    assert_eq!(probes.len(), 9);
    assert!(
        probes.iter().all(|p| p.q[4] < sc.q_init[4] + 1e-3),
        "the +3 deg roll probe is dropped"
    );
    let est = inputs::scenario_estimate(&sc);
    assert!(rel(&est.intrinsics, &sc.camera.intrinsics) < 1e-6);
}

#[test]
fn the_start_occluded_regression_case_at_twenty_percent_error_is_calibrated_to_its_true_camera() {
    let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data/case-start-occluded-20.toml");
    let text = std::fs::read_to_string(&p).unwrap();
    let text = text.replacen("[estimate]", "[estimate]\ncalibration_probe_deg = 3", 1);
    let sc = Scenario::from_toml_str(&text, "s.toml").unwrap_or_else(|e| panic!("{e}"));
    assert!(rel(&sc.estimated_intrinsics, &sc.camera.intrinsics) > 0.16);
    let est = inputs::scenario_estimate(&sc);
    est.calibration.expect("asked").expect("calibrates");
    assert!(rel(&est.intrinsics, &sc.camera.intrinsics) < 1e-6);
}
