//! Query-time view sampling (`[planner] view_samples`): samples whose camera views the
//! reconstructed target, added to a query's graph when the roadmap alone has no path.

mod common;

use common::{case, check_truth, roadmap, Truth};
use model::Scenario;
use planner::{inputs, FailureKind, Plan, RoadmapParams};

/// The reference is valid and holds against the ground truth at 1 kHz.
fn assert_valid(sc: &Scenario, plan: &Plan) -> Truth {
    plan.reference.validate().expect("valid reference");
    let t = check_truth(sc, &plan.reference);
    assert!(t.true_margin_px > 0.0, "{t:?}");
    assert!(t.min_clearance_m > 0.0, "{t:?}");
    assert_eq!(t.limit_ticks, 0, "{t:?}");
    assert_eq!(t.occluded_ticks, 0, "{t:?}");
    t
}

/// `../shared/cases/case-no-path-0.toml` (a random occlusion scene, exact calibration; the
/// uniform roadmap gives no_path up to 20 000 nodes) on 2000 nodes, as it is (the default 5 %
/// set): the path runs through view samples alone, within three rounds (100, 300, 900; whether
/// one round is enough depends on the sample stream). The corners of the set that predict the
/// goal occluded, which its measured image shows free, are ruled out
/// (`uncertainty.rs`, `corners_that_predict_a_measured_end_occluded_are_dropped`); before, no
/// edge could leave the goal.
#[test]
fn view_samples_turn_case_no_path_0_into_a_valid_plan() {
    let mut sc = case("case-no-path-0.toml");
    sc.planner.nodes = 2000;
    assert_eq!(
        sc.intrinsics_uncertainty,
        model::scenario::INTRINSICS_UNCERTAINTY
    );
    let map = roadmap(&sc);
    let input = inputs::scenario_query(&sc).expect("images");
    sc.planner.view_samples = 0;
    let e = inputs::scenario_planner(&sc, &map)
        .plan(&sc.name, &input)
        .expect_err("no path on the uniform roadmap");
    assert!(
        matches!(
            e.kind,
            FailureKind::NoPath | FailureKind::StartNotConnectable
        ),
        "{e}"
    );
    sc.planner.view_samples = model::scenario::VIEW_SAMPLES;
    sc.planner.view_rounds = 3;
    let plan = inputs::scenario_planner(&sc, &map)
        .plan(&sc.name, &input)
        .expect("a plan through view samples");
    eprintln!("{}", plan.report.search.view_summary());
    assert!(plan.report.search.view_samples_connected > 0);
    assert_valid(&sc, &plan);
}

/// Scene 23 of `vservo eval --random --seed 1001` (the tuning seed), visibility kind, on its
/// 2000-node roadmap: uniform sampling gives `no_path` (and did at 5000 nodes); with view samples
/// the plan holds against the ground truth.
#[test]
fn view_samples_plan_a_random_scene_the_uniform_roadmap_could_not() {
    let mut sc = case("random-visibility-1001-23.toml");
    let map = roadmap(&sc);
    let input = inputs::scenario_query(&sc).expect("images");

    assert_eq!(sc.planner.view_samples, model::scenario::VIEW_SAMPLES);
    sc.planner.view_samples = 0;
    // the roadmap stays target-independent: the view keys are not in its key
    assert_eq!(
        planner::RoadmapKey::compute(
            &sc.robot,
            &sc.scene,
            &RoadmapParams::from_config(&sc.planner)
        ),
        map.key
    );
    let e = inputs::scenario_planner(&sc, &map)
        .plan(&sc.name, &input)
        .expect_err("no path on the uniform roadmap");
    assert_eq!(e.kind, FailureKind::NoPath, "{e}");
    assert!(e.message.contains("0 view samples"), "{e}");

    sc.planner.view_samples = model::scenario::VIEW_SAMPLES;
    let plan = inputs::scenario_planner(&sc, &map)
        .plan(&sc.name, &input)
        .expect("a plan with view samples");
    let s = &plan.report.search;
    eprintln!("{}", s.view_summary());
    assert!(
        s.view_samples > 0 && s.view_samples_connected > 0 && s.view_edges > 0,
        "{s:?}"
    );
    assert!(s.candidate_nodes > 0 && s.visible_share() < 0.5, "{s:?}");
    assert_valid(&sc, &plan);

    // deterministic for the scenario's seed
    let again = inputs::scenario_planner(&sc, &map)
        .plan(&sc.name, &input)
        .expect("the same plan");
    assert_eq!(again.path, plan.path);
}
