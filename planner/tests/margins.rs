//! The planner's margins and the measured images at the ends of a query, on regression cases
//! from `../shared/cases/` (copied into `tests/data/`; each file's first line says how it failed).

use planner::checker::Checker;
use planner::local::{LocalPlanner, Margins};
use planner::query::goal_candidates;
use planner::view::{View, ViewFailure};
mod common;

use common::{case, plan};
use planner::inputs;

/// `case-joint-limit-0`: the plan passed the shoulder within 1.6 deg of its limit and the run
/// reached the stop. With the margins the reference keeps `[planner] joint_limit_margin_deg` and
/// `min_clearance_m` at every sample, or the query fails with a reason.
#[test]
fn case_joint_limit_0_keeps_the_planner_margins_or_fails_with_a_reason() {
    let sc = case("case-joint-limit-0.toml");
    match plan(&sc) {
        Ok(plan) => {
            let r = &plan.report;
            assert!(
                r.min_joint_margin_deg >= sc.planner.joint_limit_margin_deg - 1e-9,
                "{r:?}"
            );
            assert!(r.min_clearance_m > sc.planner.min_clearance_m, "{r:?}");
            for s in &plan.reference.samples {
                let q = model::Vec5::from(s.q_rad);
                let d = Margins::limit_distance(&sc.robot, &q).to_degrees();
                assert!(d >= sc.planner.joint_limit_margin_deg - 1e-9, "{d} deg");
            }
        }
        Err(e) => assert!(!e.to_string().is_empty(), "a failure says why"),
    }
}

/// `case-start-occluded-20`: at 20 % intrinsics error the box, projected with the estimate,
/// overlaps the target at q_init although the measured initial image shows every corner. The
/// measured image decides there.
#[test]
fn case_start_occluded_20_is_not_refused_for_a_predicted_occlusion_at_q_init() {
    let sc = case("case-start-occluded-20.toml");
    let input = inputs::scenario_query(&sc).expect("images");
    let size = (sc.camera.width_px, sc.camera.height_px);
    let goals = goal_candidates(&sc.robot, &sc.scene, size, &sc.planner, &input).expect("goals");
    let b_t_i = sc.robot.fk(&sc.q_init);
    let view = View::new(
        &goals[0].recon,
        &b_t_i,
        size,
        sc.planner.fov_margin_px,
        &sc.scene.obstacles,
        sc.planner.geometric_verification,
    );
    // the prediction alone refuses q_init ...
    assert!(matches!(
        view.check(&b_t_i).1,
        Err(ViewFailure::Occluded(0))
    ));
    // ... the measured image does not
    assert!(view.check_measured(&b_t_i).1.is_ok());
    let checker = Checker {
        lp: LocalPlanner::new(&sc.robot, &sc.scene),
        view,
        step_px: 5.0,
        measured: vec![sc.q_init],
        end_margins: Margins::default(),
    };
    let mut states = 0;
    assert!(checker.view_check(&[sc.q_init], &mut states).is_ok());
    // every goal candidate whose desired image shows every feature is free of a predicted
    // occlusion
    for g in &goals {
        assert!(
            !matches!(
                g.status,
                Err(planner::query::GoalFault::View(ViewFailure::Occluded(_)))
            ),
            "{:?}",
            g.status
        );
    }
}

/// `tests/data/goal-inside-margin-0.toml` (first line): the goal of the desired image is inside the
/// clearance margin (11.4 mm of 15 mm), and the only other goal candidate does not show the
/// desired image. An end keeps at least half of each margin ([`Margins::at_end`]), so the true
/// goal keeps its margins; with the margin doubled, it is under half of it and is refused for its
/// margin. The true goal has its elbow at +140 deg, and `q_init` at -6.7 deg, inside the stretched
/// band but on the other side, which the controller keeps ([`model::Robot::elbow_side`]): the goal
/// is refused for its branch, and no other candidate is traded for it (replayed before the side
/// was kept, the run planned across and ended in a joint-limit fault).
#[test]
fn a_goal_inside_the_margins_by_less_than_half_keeps_them_and_the_wrong_decomposition_is_not_traded_for_it(
) {
    use planner::query::GoalFault;
    let mut sc = case("goal-inside-margin-0.toml");
    let (goals, i) = common::goals(&sc);
    let true_goal = &goals[i];
    assert!(
        matches!(true_goal.status, Err(GoalFault::OtherBranch { .. })),
        "{:?}",
        true_goal.status
    );
    let margins = Margins::from_config(&sc.planner);
    assert!(margins.at_end(&sc.robot, &sc.scene, &true_goal.q).is_ok());
    let clearance = sc.scene.clearance(&sc.robot, &true_goal.q);
    assert!(
        clearance < sc.planner.min_clearance_m && clearance > 0.5 * sc.planner.min_clearance_m,
        "{clearance}"
    );
    assert!(goals.iter().any(|g| matches!(
        g.status,
        Err(GoalFault::NotTheDesiredImage { error_px, .. }) if error_px > sc.planner.fov_margin_px
    )));
    assert!(goals.iter().all(|g| g.status.is_err()), "{goals:?}");
    sc.planner.min_clearance_m *= 2.0;
    let doubled = Margins::from_config(&sc.planner);
    assert!(matches!(
        doubled.at_end(&sc.robot, &sc.scene, &true_goal.q),
        Err(planner::local::MarginFault::Clearance(_))
    ));
}

/// `tests/data/random-visibility-20261223-20.toml` (first line): both homography decompositions
/// reproduce both images, and their goals' images tie within `GOAL_TIE_PX`, so the query would
/// try the other solution first (it is nearer `q_init`). That solution puts the target metres
/// under the table, where the camera could not see it; it is refused for that, and every goal
/// left to try is the true one. Without a floor nothing tells them apart.
#[test]
fn a_decomposition_that_puts_the_target_under_the_floor_is_refused_and_only_the_true_goal_is_tried()
{
    use planner::query::{GoalCandidate, GoalFault, GOAL_TIE_PX};
    let mut sc = case("random-visibility-20261223-20.toml");
    let goal_pose = sc.robot.fk(&sc.q_goal);
    let is_true_goal = |g: &GoalCandidate| {
        (sc.robot.fk(&g.q).translation.vector - goal_pose.translation.vector).norm() < 1e-3
    };
    // the goals the query tries: valid, and within the tie of the best image
    let tried = |goals: &[GoalCandidate]| -> Vec<GoalCandidate> {
        let best = goals
            .iter()
            .find(|g| g.status.is_ok())
            .expect("a valid goal");
        goals
            .iter()
            .filter(|g| g.status.is_ok() && g.image_error_px <= best.image_error_px + GOAL_TIE_PX)
            .cloned()
            .collect()
    };
    let (goals, _) = common::goals(&sc);
    let tries = tried(&goals);
    assert!(tries.iter().all(is_true_goal), "{tries:?}");
    assert!(
        tries.iter().all(|g| g.target_below_floor_m < 1e-6),
        "{tries:?}"
    );
    let refused: Vec<_> = goals
        .iter()
        .filter(|g| matches!(g.status, Err(GoalFault::TargetBelowFloor { .. })))
        .collect();
    assert!(!refused.is_empty(), "{goals:?}");
    for g in &refused {
        assert!(g.target_below_floor_m > 1.0, "{}", g.target_below_floor_m);
        assert!(g.image_error_px <= tries[0].image_error_px + GOAL_TIE_PX);
        assert!(!is_true_goal(g), "another goal: {:?}", g.q);
        assert!(g
            .status
            .as_ref()
            .unwrap_err()
            .to_string()
            .contains("below the floor"));
    }
    sc.scene = model::Scene::new(sc.scene.obstacles.clone(), None);
    let (goals, _) = common::goals(&sc);
    let tries = tried(&goals);
    assert!(tries.iter().any(|g| !is_true_goal(g)), "{tries:?}");
    assert!(goals.iter().all(|g| g.target_below_floor_m == 0.0));
}

/// `tests/data/random-visibility-20261223-23-40.toml` (first line): at 40 % intrinsics error every
/// reconstruction is off, and the only valid goal candidate puts the target a metre under the
/// floor. An invalid candidate nearer the floor does not outrank it: the floor only decides
/// between valid goals.
#[test]
fn the_floor_does_not_refuse_the_only_valid_goal_for_an_invalid_one_nearer_the_floor() {
    let goals = common::candidates(&case("random-visibility-20261223-23-40.toml"));
    let valid: Vec<_> = goals.iter().filter(|g| g.status.is_ok()).collect();
    assert_eq!(valid.len(), 1, "{goals:?}");
    let lowest = goals
        .iter()
        .map(|g| g.target_below_floor_m)
        .fold(f64::INFINITY, f64::min);
    assert!(
        valid[0].target_below_floor_m > lowest + planner::query::FLOOR_TOLERANCE_M,
        "{goals:?}"
    );
}
