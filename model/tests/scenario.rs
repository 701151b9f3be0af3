//! Scenario files: the shipped ones load, and every bad-input case returns its error (file, line,
//! key, what was expected), never a panic.

use model::scenario::{builtin, Law, Scenario, Smoothing};

const GOOD: &str = r#"
name = "unit"
[camera]
width_px = 1388
height_px = 1038
fx_px = 1240.0
fy_px = 1240.0
cx_px = 694.0
cy_px = 519.0
[target]
corners_m = [[0.330762, -0.056748, 0.0], [0.427355, -0.030866, 0.0], [0.409238, 0.036748, 0.0], [0.312645, 0.010866, 0.0]]
[task]
q_init_deg = [12.0, 10.0, 26.0, -54.0, -1.0]
q_goal_deg = [20.0, 80.0, 20.0, -82.0, -42.0]
"#;

fn err(text: &str) -> model::scenario::ScenarioError {
    Scenario::from_toml_str(text, "bad.toml").expect_err("must be rejected")
}

#[test]
fn shipped_scenarios_load() {
    for name in ["thesis-visibility", "thesis-occlusion"] {
        let text = builtin(name).expect("embedded");
        let s = Scenario::from_toml_str(text, name).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(s.name, name);
        assert!(s.true_d_star() > 0.1);
        let path = format!("{}/../scenarios/{name}.toml", env!("CARGO_MANIFEST_DIR"));
        let from_file = Scenario::load(std::path::Path::new(&path)).unwrap();
        assert_eq!(from_file.text, text, "embedded copy is the file");
    }
    let occ = Scenario::resolve("thesis-occlusion").unwrap();
    assert_eq!(occ.scene.obstacles.len(), 1);
}

#[test]
fn defaults_apply() {
    let s = Scenario::from_toml_str(GOOD, "good.toml").unwrap();
    assert_eq!(s.planner.nodes, 50_000);
    assert_eq!(s.planner.joint_weights, [1.0, 0.8, 0.8, 0.35, 0.2]);
    assert_eq!(s.planner.smoothing, Smoothing::Shortcut);
    assert_eq!(s.control.law, Law::Tracking);
    assert_eq!(s.control.gain, 50.0);
    assert_eq!(s.control.projection, model::scenario::Projection::Image);
    assert_eq!(s.camera_rate_hz, 1000.0);
    assert_eq!(s.scene.floor_z, Some(0.0));
    assert!((s.focal_length_m - 0.008).abs() < 1e-15);
    assert_eq!(s.estimated_intrinsics, s.camera.intrinsics);
    assert!((s.estimated_d_star() - s.true_d_star()).abs() < 1e-15);
}

#[test]
fn estimate_scales_all_intrinsics() {
    let t = GOOD.replace(
        "[target]",
        "[estimate]\nintrinsics_error = 0.45\nd_star_error = 0.2\n[target]",
    );
    let s = Scenario::from_toml_str(&t, "e.toml").unwrap();
    assert!((s.estimated_intrinsics.fx - 1240.0 * 1.45).abs() < 1e-9);
    assert!((s.estimated_intrinsics.cy - 519.0 * 1.45).abs() < 1e-9);
    assert!((s.estimated_d_star() / s.true_d_star() - 1.2).abs() < 1e-12);
}

#[test]
fn unknown_key_names_line_and_key() {
    let t = GOOD.replace("fy_px = 1240.0", "fy_px = 1240.0\nfocal_lenght_m = 0.008");
    let e = err(&t);
    assert_eq!(e.file, "bad.toml");
    assert_eq!(e.line, Some(8));
    assert!(e.message.contains("focal_lenght_m"), "{e}");
    assert!(e.to_string().starts_with("bad.toml:8:"), "{e}");
}

#[test]
fn wrong_array_length() {
    let e = err(&GOOD.replace("[12.0, 10.0, 26.0, -54.0, -1.0]", "[12.0, 10.0, 26.0]"));
    assert_eq!(e.key, "task.q_init_deg");
    assert!(e.message.contains("expected 5"), "{e}");
    assert_eq!(e.line, Some(13));
    let e = err(&GOOD.replace("[0.312645, 0.010866, 0.0]]", "[0.312645, 0.010866]]"));
    assert!(e.key.starts_with("target.corners_m"), "{e}");
    let e = err(&GOOD.replace(
        "[task]",
        "[robot]\njoint_limits_deg = [[-10.0, 10.0]]\n[task]",
    ));
    assert_eq!(e.key, "robot.joint_limits_deg");
    let e = err(&GOOD.replace(
        "[task]",
        "[robot]\ndh = [{ alpha_deg = 90.0, a_m = 0.0, d_m = 0.254 }]\n[task]",
    ));
    assert_eq!(e.key, "robot.dh");
}

#[test]
fn wrong_type_or_value() {
    let e = err(&GOOD.replace("fx_px = 1240.0", "fx_px = \"big\""));
    assert!(e.line.is_some(), "{e}");
    // a value of the wrong type names its key, from the line and its table
    assert_eq!(e.key, "camera.fx_px", "{e}");
    let e = err(&GOOD.replace("fx_px = 1240.0", "fx_px = -1240.0"));
    assert_eq!(e.key, "camera.fx_px");
    let e = err(&GOOD.replace("[task]", "[control]\nlaw = \"pid\"\n[task]"));
    assert!(e.message.contains("pid"), "{e}");
}

#[test]
fn non_coplanar_target() {
    let e = err(&GOOD.replace("[0.409238, 0.036748, 0.0]", "[0.409238, 0.036748, 0.01]"));
    assert_eq!(e.key, "target.corners_m");
    assert!(e.message.contains("not coplanar"), "{e}");
}

#[test]
fn configuration_outside_limits() {
    let e = err(&GOOD.replace(
        "[12.0, 10.0, 26.0, -54.0, -1.0]",
        "[12.0, 10.0, 26.0, -154.0, -1.0]",
    ));
    assert_eq!(e.key, "task.q_init_deg");
    assert!(
        e.message.contains("joint 4") && e.message.contains("outside its limits"),
        "{e}"
    );
}

#[test]
fn corner_not_in_image() {
    // the camera looks elsewhere at this goal
    let e = err(&GOOD.replace(
        "[20.0, 80.0, 20.0, -82.0, -42.0]",
        "[60.0, 80.0, 20.0, -82.0, -42.0]",
    ));
    assert_eq!(e.key, "task.q_goal_deg");
    assert!(
        e.message.contains("outside the image") || e.message.contains("behind"),
        "{e}"
    );
}

#[test]
fn arm_colliding_at_task_configuration() {
    // a box around the camera at q_init
    let t = GOOD.replace(
        "[task]",
        "[[obstacles]]\ncenter_m = [0.40, 0.086, 0.30]\nhalf_extents_m = [0.05, 0.05, 0.05]\n[task]",
    );
    let e = err(&t);
    assert_eq!(e.key, "task.q_init_deg");
    assert!(e.message.contains("collides"), "{e}");
}

#[test]
fn unsupported_robot_structure() {
    let t = GOOD.replace(
        "[task]",
        "[robot]\ndh = [{ alpha_deg = 90.0, a_m = 0.0, d_m = 0.254 }, { alpha_deg = 0.0, a_m = 0.254, d_m = 0.0 }, { alpha_deg = 0.0, a_m = 0.254, d_m = 0.0 }, { alpha_deg = 0.0, a_m = 0.0, d_m = 0.0 }, { alpha_deg = 0.0, a_m = 0.0, d_m = 0.0508 }]\n[task]",
    );
    let e = err(&t);
    assert!(e.message.contains("alpha_deg"), "{e}");
}

#[test]
fn missing_file_and_unknown_builtin() {
    let e = Scenario::resolve("no-such-scenario").unwrap_err();
    assert!(e.message.contains("built-ins"), "{e}");
    let e = Scenario::load(std::path::Path::new("/nonexistent/x.toml")).unwrap_err();
    assert!(e.message.contains("cannot read"), "{e}");
}

#[test]
fn robot_override_applies() {
    let t = GOOD.replace(
        "[task]",
        "[robot]\njoint_limits_deg = [[-170.0, 170.0], [-30.0, 120.0], [-150.0, 150.0], [-110.0, 110.0], [-170.0, 170.0]]\nmax_velocity_deg_s = [100.0, 100.0, 100.0, 300.0, 600.0]\n[task]",
    );
    let s = Scenario::from_toml_str(&t, "r.toml").unwrap();
    assert!((s.robot.upper[4] - 170f64.to_radians()).abs() < 1e-12);
    assert!((s.robot.max_velocity[0] - 100f64.to_radians()).abs() < 1e-12);
}

#[test]
fn corner_hidden_at_task_configuration() {
    // a plate between the camera at q_init (0.404, 0.086, 0.318) and the target
    let t = GOOD.replace(
        "[task]",
        "[[obstacles]]\ncenter_m = [0.38, 0.02, 0.12]\nhalf_extents_m = [0.08, 0.08, 0.005]\n[task]",
    );
    let e = err(&t);
    assert_eq!(e.key, "task.q_init_deg");
    assert!(e.message.contains("hidden by obstacle 0"), "{e}");
}

/// Mangled files (characters deleted, numbers turned to NaN/inf/huge) are errors or valid
/// scenarios, never panics.
#[test]
fn mangled_input_never_panics() {
    let bytes: Vec<char> = GOOD.chars().collect();
    let mut state = 0x2545_f491_4f6c_dd1du64;
    let mut next = || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        state
    };
    for _ in 0..2000 {
        let mut s: Vec<char> = bytes.clone();
        for _ in 0..(1 + next() % 3) {
            let i = (next() as usize) % s.len();
            s.remove(i);
        }
        let text: String = s.into_iter().collect();
        let _ = Scenario::from_toml_str(&text, "mangled.toml");
    }
    for bad in ["nan", "inf", "-inf", "1e308", "0.0", "-0.0"] {
        for key in [
            "fx_px = 1240.0",
            "cy_px = 519.0",
            "12.0, 10.0",
            "[0.409238, 0.036748, 0.0]",
        ] {
            let text = match key {
                "12.0, 10.0" => GOOD.replace(key, &format!("{bad}, 10.0")),
                "[0.409238, 0.036748, 0.0]" => {
                    GOOD.replace(key, &format!("[0.409238, {bad}, 0.0]"))
                }
                _ => GOOD.replace(key, &format!("{} = {bad}", key.split(' ').next().unwrap())),
            };
            let _ = Scenario::from_toml_str(&text, "numbers.toml");
        }
    }
}

#[test]
fn plan_with_true_intrinsics_is_read() {
    let s = Scenario::from_toml_str(GOOD, "g.toml").unwrap();
    assert!(!s.plan_with_true_intrinsics);
    let t = GOOD.replace(
        "[target]",
        "[estimate]\nintrinsics_error = 0.4\nplan_with_true_intrinsics = true\n[target]",
    );
    let s = Scenario::from_toml_str(&t, "e.toml").unwrap();
    assert!(s.plan_with_true_intrinsics);
    assert!((s.estimated_intrinsics.fx - 1240.0 * 1.4).abs() < 1e-9);
}

#[test]
fn calibration_is_off_by_default_and_its_probe_step_is_read_in_degrees_within_its_range() {
    let s = Scenario::from_toml_str(GOOD, "g.toml").unwrap();
    assert_eq!(s.calibration_probe_rad, 0.0);
    let with = |v: &str| {
        GOOD.replace(
            "[target]",
            &format!("[estimate]\ncalibration_probe_deg = {v}\n[target]"),
        )
    };
    let s = Scenario::from_toml_str(&with("3"), "c.toml").unwrap();
    assert!((s.calibration_probe_rad - 3f64.to_radians()).abs() < 1e-15);
    for bad in ["10.5", "-1", "nan"] {
        let e = err(&with(bad)).to_string();
        assert!(
            e.contains("estimate.calibration_probe_deg") && e.contains("[0, 10]"),
            "{bad}: {e}"
        );
    }
}

#[test]
fn uncertainty_fallback_is_on_by_default_and_read_as_a_bool() {
    let s = Scenario::from_toml_str(GOOD, "g.toml").unwrap();
    assert!(s.uncertainty_fallback);
    let with = |v: &str| {
        GOOD.replace(
            "[target]",
            &format!("[estimate]\nuncertainty_fallback = {v}\n[target]"),
        )
    };
    let s = Scenario::from_toml_str(&with("false"), "f.toml").unwrap();
    assert!(!s.uncertainty_fallback);
    let e = err(&with("\"no\""));
    assert!(
        e.key.contains("uncertainty_fallback") || e.message.contains("uncertainty_fallback"),
        "{e}"
    );
    assert!(e.line.is_some(), "{e}");
}

/// Every capped size and rate accepts its cap and refuses the next value above it, naming the key,
/// the value and the range (nothing is built at the cap: only loaded).
#[test]
fn sizes_and_rates_accept_their_caps_and_refuse_the_next_value_above() {
    use model::scenario as s;
    let above = |x: f64| {
        if x == 0.0 {
            f64::MIN_POSITIVE
        } else {
            x * (1.0 + 1e-12)
        }
    };
    let below = |x: f64| x * (1.0 - 1e-12);
    let int = |table: &str, key: &str, hi: usize| {
        let at = format!("{GOOD}\n[{table}]\n{key} = {hi}\n");
        Scenario::from_toml_str(&at, "cap.toml").unwrap_or_else(|e| panic!("{key} = {hi}: {e}"));
        let e = err(&format!("{GOOD}\n[{table}]\n{key} = {}\n", hi + 1)).to_string();
        assert!(e.contains(&format!("{table}.{key}")), "{e}");
        assert!(
            e.contains(&format!("[1, {hi}]")) && e.contains(&format!("{}", hi + 1)),
            "{e}"
        );
        let e = err(&format!("{GOOD}\n[{table}]\n{key} = 0\n")).to_string();
        assert!(e.contains(&format!("{table}.{key}")), "{e}");
    };
    int("planner", "nodes", s::MAX_NODES);
    int("planner", "neighbors_build", s::MAX_NEIGHBORS);
    int("planner", "neighbors_query", s::MAX_NEIGHBORS);
    let float = |table: &str, key: &str, (lo, hi): (f64, f64)| {
        for ok in [lo, hi] {
            let at = format!("{GOOD}\n[{table}]\n{key} = {ok:e}\n");
            Scenario::from_toml_str(&at, "cap.toml")
                .unwrap_or_else(|e| panic!("{key} = {ok}: {e}"));
        }
        for bad in [below(lo), above(hi), 1e300, 1e-300] {
            let e = err(&format!("{GOOD}\n[{table}]\n{key} = {bad:e}\n")).to_string();
            assert!(e.contains(&format!("{table}.{key}")), "{key} = {bad}: {e}");
            assert!(e.contains(&format!("[{lo}, {hi}]")), "{e}");
        }
    };
    float("planner", "zeta", s::ZETA_RANGE);
    float("planner", "max_speed_m_s", s::MAX_SPEED_M_S_RANGE);
    float(
        "planner",
        "max_rot_speed_deg_s",
        s::MAX_ROT_SPEED_DEG_S_RANGE,
    );
    float("control", "rate_hz", s::CONTROL_RATE_HZ_RANGE);
    float("control", "max_duration_s", s::MAX_DURATION_S_RANGE);
    float("control", "hang_timeout_ms", s::HANG_TIMEOUT_MS_RANGE);
    // ranges from 0, where a tiny value is valid
    let from_zero = |key: &str, (_, hi): (f64, f64)| {
        for ok in [0.0, 1e-300, hi] {
            let at = format!("{GOOD}\n[control]\n{key} = {ok:e}\n");
            Scenario::from_toml_str(&at, "cap.toml").unwrap_or_else(|e| panic!("{ok}: {e}"));
        }
        for bad in [-1e-9, above(hi), f64::INFINITY] {
            let e = err(&format!("{GOOD}\n[control]\n{key} = {bad:e}\n")).to_string();
            assert!(e.contains(&format!("control.{key}")), "{e}");
        }
    };
    from_zero("start_tolerance_px", s::START_TOLERANCE_PX_RANGE);
    from_zero("error_filter_s", s::ERROR_FILTER_S_RANGE);
    let joints = |key: &str, (lo, hi): (f64, f64)| {
        let row =
            |v: f64| format!("{GOOD}\n[robot]\n{key} = [{v:e}, 100.0, 100.0, 100.0, 100.0]\n");
        for ok in [lo, hi] {
            Scenario::from_toml_str(&row(ok), "cap.toml")
                .unwrap_or_else(|e| panic!("{key} = {ok}: {e}"));
        }
        for bad in [below(lo), above(hi), 1e-300] {
            let e = err(&row(bad)).to_string();
            assert!(e.contains(&format!("robot.{key}")), "{e}");
            assert!(e.contains(&format!("[{lo}, {hi}]")), "{e}");
        }
    };
    joints("max_velocity_deg_s", s::JOINT_SPEED_DEG_S_RANGE);
    joints("max_acceleration_deg_s2", s::JOINT_ACCEL_DEG_S2_RANGE);
}

/// The view samples' depth range must be `[min, max]` with `min <= max`, and their count is capped.
#[test]
fn a_reversed_view_depth_range_and_out_of_range_view_samples_rounds_or_state_budget_are_refused_with_their_keys(
) {
    let e = err(&format!("{GOOD}\n[planner]\nview_depth_m = [0.5, 0.2]\n")).to_string();
    assert!(
        e.contains("planner.view_depth_m") && e.contains("min <= max"),
        "{e}"
    );
    let e = err(&format!("{GOOD}\n[planner]\nview_samples = 10001\n")).to_string();
    assert!(
        e.contains("planner.view_samples") && e.contains("[0, 10000]"),
        "{e}"
    );
    let e = err(&format!("{GOOD}\n[planner]\nview_rounds = 0\n")).to_string();
    assert!(
        e.contains("planner.view_rounds") && e.contains("[1, 10]"),
        "{e}"
    );
    let e = err(&format!("{GOOD}\n[planner]\nmax_query_states = 999\n")).to_string();
    assert!(
        e.contains("planner.max_query_states") && e.contains("[1000, 10000000000]"),
        "{e}"
    );
    let e = err(&format!("{GOOD}\n[planner]\nmax_query_states = -5\n")).to_string();
    assert!(e.contains("planner.max_query_states"), "{e}");
}

/// Every number of the file has a range (issue: hardening): 1e300, finite, is refused in each
/// table with the key and the range named, where it once overflowed the maths or the memory.
#[test]
fn every_number_has_a_range_and_1e300_is_refused_with_its_key() {
    let set = |table: &str, key: &str, value: &str| -> String {
        let line = format!("{key} = {value}\n");
        match table {
            "camera" => match GOOD.find(&format!("\n{key} = ")) {
                Some(_) => GOOD
                    .lines()
                    .map(|l| {
                        if l.starts_with(&format!("{key} = ")) {
                            line.trim_end().to_string()
                        } else {
                            l.to_string()
                        }
                    })
                    .collect::<Vec<_>>()
                    .join("\n"),
                None => GOOD.replace("[camera]\n", &format!("[camera]\n{line}")),
            },
            _ => format!("{GOOD}\n[{table}]\n{line}"),
        }
    };
    for (table, key, value) in [
        ("camera", "fx_px", "1e300"),
        ("camera", "cx_px", "1e300"),
        ("camera", "noise_px", "1e300"),
        ("camera", "rate_hz", "1e300"),
        ("camera", "focal_length_m", "1e300"),
        ("camera", "latency_frames", "100000"),
        ("estimate", "intrinsics_error", "1e300"),
        ("estimate", "d_star_error", "1e300"),
        ("estimate", "calibration_probe_deg", "1e300"),
        ("estimate", "fx_px", "1e300"),
        ("estimate", "d_star_m", "1e-300"),
        ("scene", "floor_z_m", "1e300"),
        ("robot", "base_radius_m", "1e300"),
        ("robot", "link_radii_m", "[1e300, 0.03, 0.03]"),
        (
            "robot",
            "joint_limits_deg",
            "[[-1e300, 10.0], [0.0, 10.0], [0.0, 10.0], [0.0, 10.0], [0.0, 10.0]]",
        ),
        ("planner", "range", "1e300"),
        ("planner", "w_t", "1e300"),
        ("planner", "fov_margin_px", "1e300"),
        ("planner", "joint_weights", "[1e300, 1.0, 1.0, 1.0, 1.0]"),
        ("planner", "view_cone_deg", "1e300"),
        ("planner", "view_depth_m", "[0.1, 1e300]"),
        ("planner", "view_below_share", "1e300"),
        ("control", "gain", "1e300"),
        ("control", "terminal_gain", "1e300"),
        ("control", "converge_px", "1e300"),
        ("plant", "servo_bandwidth_hz", "1e300"),
        ("plant", "servo_damping", "1e300"),
        ("plant", "encoder_counts_per_rev", "1e300"),
        ("plant", "watchdog_ms", "1e300"),
    ] {
        let e = err(&set(table, key, value)).to_string();
        assert!(
            e.contains(&format!("{table}.{key}")),
            "{table}.{key} = {value}: {e}"
        );
        assert!(
            e.contains("expected numbers in ["),
            "{table}.{key} = {value}: {e}"
        );
    }
    let box_at = |field: &str| {
        let mut o = vec![
            "center_m = [0.5, 0.0, 0.1]",
            "half_extents_m = [0.05, 0.05, 0.05]",
        ];
        o.push(field);
        format!("{GOOD}\n[[obstacles]]\n{}\n", o.join("\n"))
            .replace("center_m = [0.5, 0.0, 0.1]\ncenter_m", "center_m")
    };
    let e = err(&box_at("rpy_deg = [1e300, 0.0, 0.0]")).to_string();
    assert!(
        e.contains("obstacles[0].rpy_deg") && e.contains("[-720, 720]"),
        "{e}"
    );
    let many = (0..=model::scenario::MAX_OBSTACLES)
        .map(|i| format!("[[obstacles]]\ncenter_m = [{}, 5.0, 0.1]\nhalf_extents_m = [0.001, 0.001, 0.001]\n", i as f64 * 0.01))
        .collect::<String>();
    let e = err(&format!("{GOOD}\n{many}")).to_string();
    assert!(e.contains("at most 1000 obstacles, found 1001"), "{e}");
}
