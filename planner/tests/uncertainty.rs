//! Planning over the intrinsics uncertainty set (`[estimate] intrinsics_uncertainty`,
//! `planner::uncertainty`): the planner checks the set's 16 corners; a planned path must pass
//! every other member of the set too, which the corners alone do not prove.

use model::camera::IntrinsicsBox;
use model::Vec5;
use planner::uncertainty::Hypothesis;
use planner::view::View;
mod common;

use common::{case, plan};
use planner::inputs;
use rand::{Rng, SeedableRng};

/// The states of a path the test checks: its vertices and 3 points inside every segment.
fn dense(path: &[Vec5]) -> Vec<Vec5> {
    let mut out = vec![path[0]];
    for w in path.windows(2) {
        for i in 1..=4 {
            out.push(w[0] + (w[1] - w[0]) * (f64::from(i) / 4.0));
        }
    }
    out
}

/// thesis-occlusion planned over an uncertainty it tolerates (README: it plans at 1 %, not at
/// 2 %): every state of the path passes the view constraints under 1000 random members of the
/// set and its 16 corners, each re-doing the reconstruction under its intrinsics.
#[test]
fn a_path_planned_over_the_set_passes_under_1000_samples_of_it_and_its_corners() {
    let sc = model::Scenario::resolve("thesis-occlusion").expect("scenario");
    assert_eq!(
        sc.intrinsics_uncertainty, 0.01,
        "thesis-occlusion states 1 %"
    );
    let input = inputs::scenario_query(&sc).expect("images");
    let plan = plan(&sc).expect("thesis-occlusion plans at 1 %");
    assert_eq!(plan.report.search.hypotheses, 16, "{:?}", plan.report);
    // it holds over the set, so the report warns of nothing
    assert_eq!(plan.report.uncertainty_held, 0.01);
    assert_eq!(
        planner::PlanReport::fallback_warning(0.01, plan.report.uncertainty_held),
        None
    );

    let set = IntrinsicsBox {
        estimate: input.intrinsics,
        relative: sc.intrinsics_uncertainty,
    };
    let u = set.relative;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let mut members = set.corners();
    members.extend((0..1000).map(|_| set.at(std::array::from_fn(|_| rng.gen_range(-u..=u)))));

    let b_t_i = sc.robot.fk(&input.q_init);
    let states = dense(&plan.path);
    let ends = [plan.path[0], *plan.path.last().unwrap()];
    let mut checked = 0usize;
    for k in &members {
        let Some(h) = Hypothesis::new(*k, &plan.reconstruction, &input.s_init, &input.s_desired)
        else {
            continue; // no decomposition under k: k cannot have taken the measured images
        };
        let view = View::new(
            &plan.reconstruction,
            &b_t_i,
            (sc.camera.width_px, sc.camera.height_px),
            sc.planner.fov_margin_px,
            &sc.scene.obstacles,
            sc.planner.geometric_verification,
        )
        .with_occlusion_margin(sc.planner.occlusion_margin_px)
        .with_hypotheses(vec![h]);
        for q in &states {
            let pose = sc.robot.fk(q);
            let res = if ends.contains(q) {
                view.check_measured(&pose).1
            } else {
                view.check(&pose).1
            };
            assert_eq!(
                res,
                Ok(()),
                "intrinsics {k:?} reject the planned state {q:?}"
            );
            checked += 1;
        }
    }
    assert!(checked >= 1000 * states.len(), "{checked} checks");
}

/// The first goal candidate that passes its checks.
fn first_valid_goal(
    sc: &model::Scenario,
    input: &planner::QueryInput,
) -> planner::query::GoalCandidate {
    let size = (sc.camera.width_px, sc.camera.height_px);
    planner::query::goal_candidates(&sc.robot, &sc.scene, size, &sc.planner, input)
        .expect("goals")
        .into_iter()
        .find(|g| g.status.is_ok())
        .expect("a valid goal")
}

/// The nominal hypothesis gives back the planned camera: the pose that shows the planned image
/// under the estimate is the planned pose.
#[test]
fn the_estimate_as_a_hypothesis_sees_what_the_nominal_view_sees() {
    let sc = model::Scenario::resolve("thesis-occlusion").expect("scenario");
    let input = inputs::scenario_query(&sc).expect("images");
    let size = (sc.camera.width_px, sc.camera.height_px);
    let goal = first_valid_goal(&sc, &input);
    let h = Hypothesis::new(
        input.intrinsics,
        &goal.recon,
        &input.s_init,
        &input.s_desired,
    )
    .expect("the estimate explains its own images");
    let b_t_i = sc.robot.fk(&input.q_init);
    let nominal = View::new(&goal.recon, &b_t_i, size, 0.0, &sc.scene.obstacles, false);
    let with = nominal.clone().with_hypotheses(vec![h]);
    for i in 0..=20 {
        let q = input.q_init + (goal.q - input.q_init) * (f64::from(i) / 20.0);
        let pose = sc.robot.fk(&q);
        assert_eq!(nominal.check(&pose).1, with.check(&pose).1, "at {q:?}");
    }
}

/// The set's corners are its 16 sign patterns around the estimate, and `u = 0` is the estimate
/// alone.
#[test]
fn the_set_has_16_corners_and_none_without_uncertainty() {
    let k = model::Intrinsics {
        fx: 700.0,
        fy: 720.0,
        cx: 400.0,
        cy: 300.0,
    };
    let set = IntrinsicsBox {
        estimate: k,
        relative: 0.1,
    };
    let c = set.corners();
    assert_eq!(c.len(), 16);
    assert!(c
        .iter()
        .all(|x| (x.fx - 630.0).abs() < 1e-9 || (x.fx - 770.0).abs() < 1e-9));
    assert!(c.iter().any(|x| (x.cy - 270.0).abs() < 1e-9));
    assert!(IntrinsicsBox {
        estimate: k,
        relative: 0.0
    }
    .corners()
    .is_empty());
}

/// `case-no-path-0` (exact calibration) over the default set (5 %): some corners predict the box
/// over the target at the goal, where the desired image shows it free. The measured images rule
/// them out (`View::drop_contradicted`); the corners left see both ends free, and the estimate
/// itself is never dropped.
#[test]
fn corners_that_predict_a_measured_end_occluded_are_dropped() {
    let sc = case("case-no-path-0.toml");
    assert_eq!(
        sc.intrinsics_uncertainty,
        model::scenario::INTRINSICS_UNCERTAINTY
    );
    let input = inputs::scenario_query(&sc).expect("images");
    let size = (sc.camera.width_px, sc.camera.height_px);
    let goal = first_valid_goal(&sc, &input);
    let set = IntrinsicsBox {
        estimate: input.intrinsics,
        relative: sc.intrinsics_uncertainty,
    };
    let (corners, none) = Hypothesis::corners(&set, &goal.recon, &input.s_init, &input.s_desired);
    assert_eq!(corners.len() + none, 16);
    let b_t_i = sc.robot.fk(&input.q_init);
    let ends = [b_t_i, sc.robot.fk(&goal.q)];
    let view = |hs: Vec<Hypothesis>| {
        View::new(&goal.recon, &b_t_i, size, 0.0, &sc.scene.obstacles, false).with_hypotheses(hs)
    };
    let mut all = view(corners.clone());
    let dropped = all.drop_contradicted(&ends);
    assert!(
        dropped > 0,
        "no corner of {} predicts an end occluded",
        corners.len()
    );
    assert_eq!(all.hypotheses(), corners.len() - dropped);
    // each corner alone: dropped exactly when it predicts an end occluded
    let predicts_occluded = corners
        .iter()
        .filter(|h| {
            let one = view(vec![(*h).clone()]);
            ends.iter()
                .any(|p| matches!(one.check(p).1, Err(planner::view::ViewFailure::Occluded(_))))
        })
        .count();
    assert_eq!(predicts_occluded, dropped);
    // the estimate alone has nothing to drop
    assert_eq!(view(vec![]).drop_contradicted(&ends), 0);
}

/// `case-occluded-40`: planned with the 40 % wrong estimate alone, the path passed behind the box
/// and the run was occluded for 38 704 cycles. Planned over a set that holds the true intrinsics
/// (`u = 0.3`: the truth is at `delta = 1 / 1.4 - 1 = -0.286`), the query is refused with a reason
/// instead.
#[test]
fn case_occluded_40_planned_over_a_set_holding_the_truth_is_refused_not_run_occluded() {
    let mut sc = case("case-occluded-40.toml");
    sc.intrinsics_uncertainty = 0.3;
    // the set's own verdict (the fallback would plan with the estimate alone, which runs occluded)
    sc.uncertainty_fallback = false;
    let truth = sc.camera.intrinsics;
    let k = sc.estimated_intrinsics;
    for (t, e) in [
        (truth.fx, k.fx),
        (truth.fy, k.fy),
        (truth.cx, k.cx),
        (truth.cy, k.cy),
    ] {
        assert!(
            (t / e - 1.0).abs() <= sc.intrinsics_uncertainty,
            "{t} vs {e}"
        );
    }
    let err =
        plan(&sc).expect_err("no path keeps the target unoccluded for every intrinsics of the set");
    assert!(
        matches!(
            err.kind,
            planner::FailureKind::StartNotConnectable
                | planner::FailureKind::GoalNotConnectable
                | planner::FailureKind::NoPath
        ),
        "{err}"
    );
    // the constraint that closes the way is named (since the measured ends rule out some corners,
    // the image margin rather than the occlusion)
    let msg = err.to_string();
    assert!(
        msg.contains("occludes the target") || msg.contains("leaves the image margin"),
        "{err}"
    );
}

/// `case-occluded-40` leaves no path over a set that holds its truth (`u = 0.3`, the test above).
/// With `uncertainty_fallback` the query plans with the estimate alone: the same path as at
/// `u = 0`, reported as holding over no uncertainty, with the warning a user sees. Without it the
/// query is refused, after the route graph, its last resort.
#[test]
fn a_query_whose_set_leaves_no_path_falls_back_to_the_estimate_and_says_so() {
    let mut sc = case("case-occluded-40.toml");
    sc.intrinsics_uncertainty = 0.3;
    let map = common::roadmap(&sc);
    let plan_with = |sc: &model::Scenario| {
        let input = inputs::scenario_query(sc).expect("images");
        inputs::scenario_planner(sc, &map).plan(&sc.name, &input)
    };

    sc.uncertainty_fallback = false;
    let Err(refused) = plan_with(&sc) else {
        panic!("a path over the 30 % set");
    };
    assert_ne!(
        refused.kind,
        planner::FailureKind::InvalidInput,
        "{refused}"
    );

    sc.uncertainty_fallback = true;
    let fell_back = plan_with(&sc).expect("the estimate alone plans");
    assert_eq!(fell_back.report.uncertainty_held, 0.0);
    assert_eq!(fell_back.report.search.hypotheses, 0, "the estimate alone");
    let warning = planner::PlanReport::fallback_warning(0.3, fell_back.report.uncertainty_held)
        .expect("a warning");
    assert!(warning.contains("30 %"), "{warning}");
    // without a fallback the set's pass is the last, so it tried the route graph too
    assert!(refused.message.contains("route graph"), "{refused}");

    // the two passes' work together: the set's pass, then the estimate's plan (the same as at
    // u = 0)
    let mut at_zero = sc.clone();
    at_zero.intrinsics_uncertainty = 0.0;
    let nominal = plan_with(&at_zero).expect("plans at u = 0");
    let set_pass = fell_back
        .report
        .search
        .checked_states
        .checked_sub(nominal.report.search.checked_states)
        .expect("the fallback's work includes the estimate's");
    assert!(set_pass > 0);

    // The passes share one budget: a set's pass that spent it all is not followed by the
    // fallback, and the refusal names the budget.
    let mut tight = sc.clone();
    tight.planner.max_query_states = set_pass.max(1000);
    let Err(spent) = plan_with(&tight) else {
        panic!("no budget left for the fallback");
    };
    assert!(spent.message.contains("max_query_states"), "{spent}");
    assert!(
        !spent.message.contains("with the estimate alone"),
        "{spent}"
    );

    assert_eq!(fell_back.path, nominal.path);
    assert_eq!(nominal.report.uncertainty_held, 0.0);
    assert_eq!(
        planner::PlanReport::fallback_warning(0.0, nominal.report.uncertainty_held),
        None
    );
}
