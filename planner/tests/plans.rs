//! Planned references checked against the ground truth (true camera, true scene) at 1 kHz, on
//! small roadmaps so the suite stays fast.

mod common;

use common::{check_truth, plan, Truth};
use model::scenario::Smoothing;
use model::{se3, Scenario, Vec5};
use planner::query::regulation_only_reference;
use planner::{inputs, FailureKind, Plan, RoadmapParams};

const NODES: usize = 3000;

fn scenario(name: &str) -> Scenario {
    let mut sc = Scenario::resolve(name).expect("built-in scenario");
    sc.planner.nodes = NODES;
    sc
}

/// Every ground-truth property of the issue; returns the measurements for the report.
fn assert_truth(sc: &Scenario, plan: &Plan, max_gap_px: f64) -> Truth {
    let r = &plan.reference;
    r.validate().expect("valid reference");
    let t = check_truth(sc, r);
    eprintln!("{}: {:?}\n{:?}", sc.name, plan.report, t);
    let m = sc.planner.fov_margin_px;
    // s*(t) inside the image by the margin, between samples too (a quarter-pixel allowance for
    // the curvature of the image motion between two checked states and the spline's overshoot)
    assert!(t.spline_margin_px >= m - 0.25, "{t:?}");
    assert!((plan.report.min_fov_margin_px - t.spline_margin_px).abs() < 1e-3);
    // the true features at q(t) inside the image, no collision, no limit, no occlusion
    assert!(t.true_margin_px > 0.0, "{t:?}");
    assert!(t.min_clearance_m > 0.0, "{t:?}");
    assert_eq!(t.limit_ticks, 0);
    assert_eq!(t.occluded_ticks, 0);
    assert!(t.max_gap_px <= max_gap_px, "{t:?}");
    // samples: at most 10 ms, 2 px and 1 deg apart; the last one is the measured desired image
    for w in r.samples.windows(2) {
        assert!(w[1].t_s - w[0].t_s <= 0.010 + 1e-12);
        for (a, b) in w[0].s_px.iter().zip(&w[1].s_px) {
            assert!(((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt() <= 2.0 + 1e-6);
        }
        for j in 0..5 {
            assert!((w[1].q_rad[j] - w[0].q_rad[j]).abs() <= 1f64.to_radians() + 1e-9);
        }
    }
    let last = r.samples.last().expect("samples");
    assert_eq!(last.s_px, r.s_desired_px);
    assert_eq!(r.samples[0].s_px, r.s_init_px);
    // clamped: at rest at both ends
    let s = r.spline().expect("spline");
    for tt in [s.t_start(), s.t_end() - 1e-12] {
        assert!(
            s.derivative(tt).iter().all(|v| v.abs() < 1e-6),
            "{:?}",
            s.derivative(tt)
        );
    }
    // it moves at the configured speed somewhere (no crawl)
    let vmax = r
        .samples
        .windows(2)
        .map(|w| {
            let qa = Vec5::from_fn(|j, _| w[0].q_rad[j]);
            let qb = Vec5::from_fn(|j, _| w[1].q_rad[j]);
            let (dp, da) = se3::pose_residual(&sc.robot.fk(&qa), &sc.robot.fk(&qb));
            let dt = w[1].t_s - w[0].t_s;
            (dp / dt / sc.planner.max_speed_m_s)
                .max(da / dt / sc.planner.max_rot_speed_deg_s.to_radians())
        })
        .fold(0.0, f64::max);
    assert!(
        vmax > 0.9 && vmax < 1.0 + 1e-6,
        "peak speed {vmax} of the limit"
    );
    t
}

#[test]
fn visibility_plan_holds_against_ground_truth() {
    let sc = scenario("thesis-visibility");
    let p = plan(&sc).expect("a plan");
    assert_truth(&sc, &p, 0.5);
}

#[test]
fn occlusion_plan_goes_around_the_shelf() {
    let sc = scenario("thesis-occlusion");
    // the scenario is a real test: the direct workspace line is occluded in the truth
    let (ta, tb) = (sc.robot.fk(&sc.q_init), sc.robot.fk(&sc.q_goal));
    let mut q = sc.q_init;
    let mut occluded = 0;
    for i in 0..=50 {
        let pose = se3::interpolate(&ta, &tb, f64::from(i) / 50.0);
        q = sc.robot.ik_nearest(&pose, &q).expect("ik").q;
        let eye = nalgebra::Point3::from(sc.robot.fk(&q).translation.vector);
        if sc
            .target_corners_m
            .iter()
            .any(|c| sc.scene.occluder(&eye, c).is_some())
        {
            occluded += 1;
        }
    }
    assert!(occluded > 10, "{occluded}");
    let p = plan(&sc).expect("a plan");
    assert!(p.report.path_nodes > 2, "goes through the roadmap");
    assert_truth(&sc, &p, 0.5);
}

#[test]
fn spline_smoothing_is_checked_against_ground_truth() {
    let mut sc = scenario("thesis-occlusion");
    sc.planner.smoothing = Smoothing::Spline;
    let p = plan(&sc).expect("a plan");
    assert!(p.report.smoothing.starts_with("spline") || p.report.smoothing.contains("rejected"));
    assert_truth(&sc, &p, 0.5);
}

#[test]
fn gap_to_truth_grows_with_the_intrinsics_error() {
    let mut gaps = Vec::new();
    for e in [0.0, 0.1] {
        let mut sc = scenario("thesis-visibility");
        sc.estimated_intrinsics = sc.camera.intrinsics.scaled(e);
        let p = plan(&sc).expect("a plan");
        let t = check_truth(&sc, &p.reference);
        eprintln!(
            "intrinsics error {e}: gap {:.3} px, blend {:.3} px",
            t.max_gap_px, p.report.goal_blend_px
        );
        // the last sample is the measured image whatever the error
        assert_eq!(
            p.reference.samples.last().unwrap().s_px,
            p.reference.s_desired_px
        );
        gaps.push(t.max_gap_px);
    }
    assert!(gaps[0] < 0.1, "{gaps:?}");
    assert!(gaps[1] > 5.0 * gaps[0].max(0.01), "{gaps:?}");
}

#[test]
fn walled_off_goal_says_why() {
    // a long beam over the target: the target is seen from either side under its edges, but the
    // camera cannot cross from one side to the other without the beam hiding it
    let text = model::scenario::builtin("thesis-occlusion")
        .unwrap()
        .replace(
            "center_m = [0.43, 0.0, 0.20]\nhalf_extents_m = [0.025, 0.025, 0.005]",
            "center_m = [0.525, 0.0, 0.20]\nhalf_extents_m = [0.375, 0.05, 0.005]",
        );
    assert!(text.contains("[0.375, 0.05, 0.005]"));
    let mut sc = Scenario::from_toml_str(&text, "walled-off").expect("valid scenario");
    sc.planner.nodes = NODES;
    let e = plan(&sc).expect_err("no plan");
    eprintln!("{e}");
    assert!(
        matches!(
            e.kind,
            FailureKind::NoPath
                | FailureKind::StartNotConnectable
                | FailureKind::GoalNotConnectable
        ),
        "{e}"
    );
    assert!(
        e.message.contains("occludes") || e.message.contains("no path"),
        "{e}"
    );
}

#[test]
fn regulation_only_reference_holds_the_desired_image() {
    let sc = scenario("thesis-visibility");
    let input = inputs::scenario_query(&sc).unwrap();
    let r = regulation_only_reference(
        &sc.robot,
        &sc.scene,
        (sc.camera.width_px, sc.camera.height_px),
        &sc.planner,
        &sc.name,
        &input,
    )
    .unwrap();
    r.validate().unwrap();
    assert!(r.regulation_only && r.samples.is_empty() && r.segments.is_empty());
    // rho* = Z*/d*: with the true d*, the true depths over d*
    let d = sc.estimated_d_star();
    for ((_, z), rho) in sc.true_image(&sc.q_goal).iter().zip(&r.rho_desired) {
        assert!((z / d - rho).abs() < 1e-6, "{z} {d} {rho}");
    }
}

#[test]
fn bad_input_is_an_error_not_a_panic() {
    let sc = scenario("thesis-visibility");
    let map = planner::build(
        &sc.robot,
        &sc.scene,
        &RoadmapParams {
            nodes: 200,
            ..RoadmapParams::from_config(&sc.planner)
        },
        None,
    )
    .unwrap();
    let mut sc2 = sc.clone();
    sc2.planner.nodes = 200;
    let p = inputs::scenario_planner(&sc2, &map);
    let good = inputs::scenario_query(&sc).unwrap();
    let mut bad = good.clone();
    bad.s_desired.truncate(3);
    assert_eq!(
        p.plan("x", &bad).unwrap_err().kind,
        FailureKind::InvalidInput
    );
    let mut bad = good.clone();
    bad.d_star = -1.0;
    assert_eq!(
        p.plan("x", &bad).unwrap_err().kind,
        FailureKind::InvalidInput
    );
    let mut bad = good.clone();
    bad.s_init[0].x = f64::NAN;
    assert_eq!(
        p.plan("x", &bad).unwrap_err().kind,
        FailureKind::InvalidInput
    );
    let mut bad = good;
    bad.q_init[1] = 3.0;
    assert_eq!(
        p.plan("x", &bad).unwrap_err().kind,
        FailureKind::StartInvalid
    );
}

/// `random-occlusion-1001-11` (tuning seed, exact calibration): the box stands nearer the camera
/// than the target, so its image moves faster than the features. With the step rule on the
/// features alone, the scene planned a path that passed every checked state and still hid a
/// corner between two of them: 28 occluded ticks in this ground-truth check, and the run was
/// occluded at 3.79 s while tracking within 0.003 px. The step now bounds the motion of the box's
/// vertices too: the scene's only gap is refused, and no plan of it is occluded. Its view samples
/// find no path (3 rounds, up to 900 samples); the route graph does (`query` module docs,
/// item 4), and that plan holds against the ground truth.
#[test]
fn a_box_nearer_than_the_target_cannot_hide_a_corner_between_two_checked_states() {
    let sc = common::case("random-occlusion-1001-11.toml");
    let p = plan(&sc).expect("a plan through the route graph");
    let s = &p.report.search;
    assert!(s.route_found && s.route_states > 0, "{s:?}");
    let truth = check_truth(&sc, &p.reference);
    assert_eq!(truth.occluded_ticks, 0, "{truth:?}");
    assert_eq!(truth.limit_ticks, 0, "{truth:?}");
    assert!(
        truth.min_clearance_m > 0.0 && truth.true_margin_px > 0.0,
        "{truth:?}"
    );
}
