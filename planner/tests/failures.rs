//! Failed queries say why, with the right `FailureKind`: a goal that cannot be reached, a goal
//! that cannot be connected to the roadmap, and start and goal both on the roadmap with no
//! constrained path between them. Small roadmaps with the scenario's fixed seed.

use model::scene::Obstacle;
use model::{Scenario, Scene};
use nalgebra::{Point3, Vector3};
mod common;

use common::plan;
use planner::{FailureKind, PlanError};

/// The thesis-occlusion shelf, as the built-in scenario writes it.
const SHELF: &str = "center_m = [0.43, 0.0, 0.20]\nhalf_extents_m = [0.025, 0.025, 0.005]";

/// thesis-occlusion with `nodes` roadmap nodes (seed as in the scenario) and the shelf replaced.
fn occlusion_with(shelf: Option<&str>, nodes: usize) -> Scenario {
    let base = model::scenario::builtin("thesis-occlusion").expect("built-in");
    assert!(base.contains(SHELF), "the built-in scenario changed");
    let text = match shelf {
        Some(s) => base.replace(SHELF, s),
        None => base.to_string(),
    };
    let mut sc = Scenario::from_toml_str(&text, "failures").expect("valid scenario");
    sc.planner.nodes = nodes;
    // the refusals over the scenario's 1 % set, not the estimate's second pass (tested in
    // uncertainty.rs), which doubled this file's time
    sc.uncertainty_fallback = false;
    sc
}

/// The `(start, goal)` link counts of a NoPath message.
fn links(e: &PlanError) -> (usize, usize) {
    let num = |after: &str| -> usize {
        let rest = &e.message[e.message.find(after).expect("link count") + after.len()..];
        rest[..rest.find(' ').unwrap()].parse().expect("a number")
    };
    (num("q_init ("), num("q_goal ("))
}

/// A thin beam 2 cm wide and 75 cm long, 20 cm over the target along x (the base's direction).
/// The camera sees the target past either side of it, but crossing from one side (q_init,
/// y < 0) to the other (q_goal, y > 0) means looking past the beam from above, where it hides
/// the target, or going under it, where the arm cannot reach. Both ends connect to the roadmap,
/// and no path does: the roadmap is cut in two, not merely too small (exploring seeds 1-3 with
/// 3000 to 50000 nodes, every query on this scene failed, as NoPath wherever both ends
/// connected; without the beam the same roadmaps give the direct path).
const BEAM: &str = "center_m = [0.525, 0.0, 0.20]\nhalf_extents_m = [0.375, 0.01, 0.005]";

#[test]
fn beam_between_start_and_goal_is_no_path() {
    let nodes = 3000;
    // control: without any obstacle the same query on the same roadmap size succeeds
    let mut open = occlusion_with(None, nodes);
    open.scene = Scene::new(Vec::new(), open.scene.floor_z);
    assert!(plan(&open).is_ok(), "the query itself is feasible");

    let mut sc = occlusion_with(Some(BEAM), nodes);
    // the roadmap's cut is the point, not the uncertainty set: with thesis-occlusion's 1 % set the
    // beam's predicted image already leaves q_init unconnected (start_not_connectable)
    sc.intrinsics_uncertainty = 0.0;
    // the task is valid in the truth: both ends see the whole target past the beam
    sc.check_configuration(&sc.q_init).expect("q_init valid");
    sc.check_configuration(&sc.q_goal).expect("q_goal valid");
    let e = plan(&sc).expect_err("walled off");
    eprintln!("{e}");
    assert_eq!(e.kind, FailureKind::NoPath, "{e}");
    assert!(e.to_string().starts_with("no_path: "), "{e}");
    let (s, g) = links(&e);
    assert!(s > 0 && g > 0, "both ends are on the roadmap: {e}");
    // the reason names the beam (obstacle 0) as what hides the target on the way
    assert!(e.message.contains("obstacle 0 occludes the target"), "{e}");
    assert!(e.query_ms > 0.0);
    assert!(e.checked_states > 0, "{e:?}");
    assert!(!e.message.contains("max_query_states"), "{e}");

    // The same query with a quarter of that work as its budget stops early, says so, and spends
    // the same every time (a count, not a clock).
    sc.planner.max_query_states = (e.checked_states / 4).max(1000);
    let short = plan(&sc).expect_err("walled off");
    eprintln!("{short}");
    assert_eq!(short.kind, FailureKind::NoPath, "{short}");
    assert!(
        short.message.contains(&format!(
            "its budget ([planner] max_query_states = {})",
            sc.planner.max_query_states
        )),
        "{short}"
    );
    assert!(
        short.checked_states >= sc.planner.max_query_states,
        "{short:?}"
    );
    assert!(
        short.checked_states < e.checked_states,
        "{short:?} vs {e:?}"
    );
    let again = plan(&sc).expect_err("walled off");
    assert_eq!(again.checked_states, short.checked_states);
    assert_eq!(again.message, short.message);
}

/// Four thin plates 6 cm in front of the camera at q_goal, framing its view of the target with a
/// few millimetres to spare: the target is seen from q_goal, but the camera cannot move more than
/// those few millimetres sideways without the frame hiding part of it, so no local path leaves
/// q_goal for a roadmap node, while q_init (on the other side of the target) connects as before.
fn goal_framed(sc: &Scenario, gap_m: f64) -> Vec<Obstacle> {
    let b_t_c = sc.robot.fk(&sc.q_goal);
    let depth = 0.06;
    let at = |p: &Point3<f64>| {
        let c = b_t_c.inverse() * p;
        (c.x * depth / c.z, c.y * depth / c.z)
    };
    let pts: Vec<(f64, f64)> = sc.target_corners_m.iter().map(at).collect();
    let (x0, x1) = pts
        .iter()
        .fold((f64::MAX, f64::MIN), |(a, b), p| (a.min(p.0), b.max(p.0)));
    let (y0, y1) = pts
        .iter()
        .fold((f64::MAX, f64::MIN), |(a, b), p| (a.min(p.1), b.max(p.1)));
    let (x0, x1, y0, y1) = (x0 - gap_m, x1 + gap_m, y0 - gap_m, y1 + gap_m);
    let w = 0.02;
    // (x range, y range) of each plate in the camera frame, 2 mm thick along the optical axis
    let plates = [
        ((x0 - w, x0), (y0 - w, y1 + w)),
        ((x1, x1 + w), (y0 - w, y1 + w)),
        ((x0, x1), (y0 - w, y0)),
        ((x0, x1), (y1, y1 + w)),
    ];
    plates
        .iter()
        .map(|&((xa, xb), (ya, yb))| {
            let c = b_t_c * Point3::new(0.5 * (xa + xb), 0.5 * (ya + yb), depth);
            Obstacle::new(
                c,
                Vector3::new(0.5 * (xb - xa), 0.5 * (yb - ya), 0.001),
                b_t_c.rotation,
            )
        })
        .collect()
}

#[test]
fn framed_goal_is_not_connectable() {
    // control: without the frame the task plans on this roadmap size and seed
    assert!(plan(&occlusion_with(None, 3000)).is_ok());
    let mut sc = occlusion_with(None, 3000);
    let mut obstacles = sc.scene.obstacles.clone();
    obstacles.extend(goal_framed(&sc, 0.003));
    sc.scene = Scene::new(obstacles, sc.scene.floor_z);
    sc.check_configuration(&sc.q_init).expect("q_init valid");
    sc.check_configuration(&sc.q_goal)
        .expect("q_goal valid: the frame leaves the view free");
    let e = plan(&sc).expect_err("walled off");
    eprintln!("{e}");
    // the roadmap alone gives the goal no link; the pass with view samples (reported) links it
    // to samples inside the frame, from which no path leads out
    assert!(
        matches!(
            e.kind,
            FailureKind::GoalNotConnectable | FailureKind::NoPath
        ),
        "{e}"
    );
    // the frame (obstacles 1-4) hides the target on every way out: the reason names it, or (the
    // `no_path` form, which lists the roadmap nodes next to the search) says no link leaves the
    // goal
    assert!(
        (1..=4).any(|i| e
            .message
            .contains(&format!("obstacle {i} occludes the target")))
            || e.message.contains("q_goal (0 links)"),
        "{e}"
    );
}

#[test]
fn goal_inside_an_obstacle_is_unreachable() {
    // a box around the camera at q_goal: the images are those of the task, but the arm cannot
    // take the pose they ask for
    let mut sc = occlusion_with(None, 200);
    let eye = Point3::from(sc.robot.fk(&sc.q_goal).translation.vector);
    let mut obstacles = sc.scene.obstacles.clone();
    obstacles.push(Obstacle::new(
        eye,
        Vector3::new(0.01, 0.01, 0.01),
        nalgebra::UnitQuaternion::identity(),
    ));
    sc.scene = Scene::new(obstacles, sc.scene.floor_z);
    assert!(sc.scene.collides(&sc.robot, &sc.q_goal));
    assert!(!sc.scene.collides(&sc.robot, &sc.q_init));
    let e = plan(&sc).expect_err("unreachable");
    eprintln!("{e}");
    assert_eq!(e.kind, FailureKind::GoalUnreachable, "{e}");
    assert!(e.message.contains("collides"), "{e}");
}

/// With `plan_with_true_intrinsics` the planner predicts with the true camera and the reference
/// still hands the controller the estimated intrinsics.
#[test]
fn plan_with_true_intrinsics_keeps_the_estimate_for_the_controller() {
    let text = model::scenario::builtin("thesis-visibility")
        .unwrap()
        .replace(
            "intrinsics_error = 0.0",
            "intrinsics_error = 0.4\nplan_with_true_intrinsics = true",
        );
    let sc = model::Scenario::from_toml_str(&text, "t.toml").unwrap();
    let (input, estimate) = planner::inputs::scenario_inputs(&sc).unwrap();
    assert_eq!(input.intrinsics, sc.camera.intrinsics);
    let r = model::Reference::regulation_only(
        &sc.name,
        &sc.camera.intrinsics,
        0.5,
        vec![[1.0, 2.0]],
        vec![[3.0, 4.0]],
        vec![1.0],
    );
    let r = planner::inputs::controller_reference(&estimate, r);
    let k = sc.estimated_intrinsics;
    assert_eq!(r.estimated_intrinsics, [k.fx, k.fy, k.cx, k.cy]);
}
