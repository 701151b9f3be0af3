//! The elbow branch and the ends' margins: what the controller can follow, and where a path
//! may start and end.

mod common;

use common::case;
use model::scene::{Obstacle, Scene};
use model::{Branch, Robot, Vec5};
use nalgebra::{Point3, UnitQuaternion, Vector3};
use planner::local::{
    LocalFailure, LocalPlanner, LocalStats, MarginFault, Margins, END_MARGIN_FLOOR,
    END_MARGIN_KEEP, MAX_JOINT_STEP,
};
use planner::query::GoalFault;

fn deg(v: [f64; 5]) -> Vec5 {
    Vec5::from_fn(|i, _| v[i].to_radians())
}

/// A joint line on one elbow branch passes, in steps of at most `MAX_JOINT_STEP`; one from the
/// elbow up to the elbow down is refused, and so is the workspace line to a configuration on the
/// other elbow.
#[test]
fn a_local_path_onto_the_other_elbow_branch_is_refused() {
    let robot = Robot::crs_a255(0.008);
    let scene = Scene::new(vec![], None);
    let lp = LocalPlanner::new(&robot, &scene);
    let mut st = LocalStats::default();
    let a = deg([10.0, 30.0, 60.0, -40.0, 5.0]);
    let b = deg([30.0, 40.0, 80.0, -60.0, -20.0]);
    let line = lp.joint_line(&a, &b, &mut st).expect("one branch");
    assert_eq!((line[0], *line.last().unwrap()), (a, b));
    assert!(line
        .windows(2)
        .all(|w| (w[1] - w[0]).amax() <= MAX_JOINT_STEP + 1e-12));
    let down = deg([30.0, 40.0, -80.0, -60.0, -20.0]);
    assert_eq!(robot.branch(&down), Branch(-1));
    assert_eq!(
        lp.joint_line(&a, &down, &mut st).err(),
        Some(LocalFailure::Jump)
    );
    assert!(!lp.one_branch(&[a, down]));
    // the other elbow solution of a's own pose: the workspace line cannot reach it either
    let other = robot
        .ik_all(&robot.fk(&a), None)
        .expect("reachable")
        .into_iter()
        .map(|s| s.q)
        .find(|q| robot.branch(q) == Branch(-1) && (q[0] - a[0]).abs() < 1e-6)
        .expect("the elbow-down solution");
    assert!(lp.connect(&a, &other, &mut st).is_err());
}

/// Edges that each start at the stretched elbow (branch 0, which meets both) can chain from the
/// elbow up onto the elbow down; the query's branch (`path_branch`, the start's) refuses the
/// second edge and every node off it. thesis-occlusion's 50 000-node path went so from +16 deg
/// to -47.6 deg and back, and its smooth curve was rejected for it.
#[test]
fn a_chain_of_edges_through_the_stretched_elbow_keeps_the_path_branch() {
    let robot = Robot::crs_a255(0.008);
    let scene = Scene::new(vec![], None);
    let mut st = LocalStats::default();
    let up = deg([10.0, 30.0, 40.0, -40.0, 5.0]);
    let stretched = deg([15.0, 35.0, 2.0, -40.0, 0.0]);
    let down = deg([20.0, 40.0, -40.0, -40.0, -5.0]);
    assert_eq!(
        [up, stretched, down].map(|q| robot.branch(&q)),
        [Branch(1), Branch(0), Branch(-1)]
    );
    // each edge on its own first state's branch: both pass
    let lp = LocalPlanner::new(&robot, &scene);
    assert!(lp.joint_line(&up, &stretched, &mut st).is_ok());
    assert!(lp.joint_line(&stretched, &down, &mut st).is_ok());
    // the path from `up` to a goal beyond keeps `up`'s branch
    let branch = planner::local::path_branch(&robot, &up, &stretched);
    assert_eq!(branch, Some(Branch(1)));
    let lp = lp.with_branch(branch);
    assert!(lp.joint_line(&up, &stretched, &mut st).is_ok());
    assert!(lp.joint_line(&stretched, &down, &mut st).is_err());
    assert!(lp.on_branch(&stretched) && !lp.on_branch(&down));
    // a start inside the band keeps its side, which the controller keeps: at +2 deg, the path
    // may not leave the band below (a random scene's plan went from -13 to +77 deg, while the
    // arm kept to its side and met a joint limit)
    assert_eq!(robot.elbow_side(&stretched), Branch(1));
    assert_eq!(
        planner::local::path_branch(&robot, &stretched, &down),
        Some(Branch(1))
    );
    // an exactly stretched start takes the goal's branch; both exactly stretched, none
    let exact = deg([15.0, 35.0, 0.0, -40.0, 0.0]);
    assert_eq!(robot.elbow_side(&exact), Branch(0));
    assert_eq!(
        planner::local::path_branch(&robot, &exact, &down),
        Some(Branch(-1))
    );
    assert_eq!(planner::local::path_branch(&robot, &exact, &exact), None);
}

/// An end inside the clearance margin by less than half keeps 90 % of its own clearance on its
/// paths; one under half is refused.
#[test]
fn an_end_inside_the_margins_keeps_most_of_its_own_distance_and_under_half_is_refused() {
    let robot = Robot::crs_a255(0.008);
    let q = deg([0.0, 30.0, 60.0, -40.0, 0.0]);
    // a box above the camera's side, a few centimetres off
    let p = robot.fk(&q).translation.vector;
    let scene = Scene::new(
        vec![Obstacle::new(
            Point3::from(p + Vector3::new(0.0, 0.0, 0.08)),
            Vector3::new(0.02, 0.02, 0.02),
            UnitQuaternion::identity(),
        )],
        None,
    );
    let c = scene.clearance(&robot, &q);
    assert!(c > 0.0 && c < 0.1, "{c}");
    let margins = |clearance_m: f64| Margins {
        joint_rad: 2f64.to_radians(),
        clearance_m,
    };
    let outside = margins(0.5 * c);
    assert_eq!(outside.at_end(&robot, &scene, &q), Ok(outside));
    let inside = margins(1.5 * c).at_end(&robot, &scene, &q).expect("kept");
    assert!((inside.clearance_m - END_MARGIN_KEEP * c).abs() < 1e-12);
    assert_eq!(inside.joint_rad, 2f64.to_radians());
    assert!(matches!(
        margins(c / END_MARGIN_FLOOR * 1.01).at_end(&robot, &scene, &q),
        Err(MarginFault::Clearance(_))
    ));
}

/// `tests/data/goal-other-elbow-0.toml` (first line): the desired pose is reachable inside the
/// limits only on the other elbow branch, so every goal candidate is refused for its branch and
/// the query says so.
#[test]
fn a_goal_only_on_the_other_elbow_branch_is_refused_naming_the_branches() {
    let sc = case("goal-other-elbow-0.toml");
    let (goals, i) = common::goals(&sc);
    let true_goal = &goals[i];
    assert!(
        matches!(true_goal.status, Err(GoalFault::OtherBranch { .. })),
        "{:?}",
        true_goal.status
    );
    let e = common::plan(&sc).expect_err("no goal on the start's branch");
    assert_eq!(e.kind, planner::FailureKind::GoalUnreachable, "{e}");
    assert!(e.message.contains("q_init elbow down"), "{e}");
}

/// Between two poses near the stretched elbow the workspace line can leave the arm's reach; the
/// IK then follows the reach's edge with the elbow stretched, which the controller cannot track
/// (the camera cannot move along the upper arm there). The query's local planner
/// (`reach_only`) refuses such a line, and its edge falls back on the joint line
/// (`Checker::connect`); the roadmap's, without it, keeps the line as before.
#[test]
fn a_workspace_line_out_of_reach_is_refused_by_the_query_and_the_edge_takes_the_joint_line() {
    use rand::{Rng, SeedableRng};
    let robot = Robot::crs_a255(0.008);
    let scene = Scene::new(vec![], None);
    let build = LocalPlanner::new(&robot, &scene);
    let query = LocalPlanner::new(&robot, &scene).reach_only();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let mut found = 0;
    for _ in 0..2000 {
        let q = |rng: &mut rand_chacha::ChaCha8Rng| {
            deg([
                rng.gen_range(-60.0..60.0),
                rng.gen_range(0.0..90.0),
                rng.gen_range(16.0..30.0),
                rng.gen_range(-90.0..0.0),
                rng.gen_range(-90.0..90.0),
            ])
        };
        let (a, b) = (q(&mut rng), q(&mut rng));
        let mut st = LocalStats::default();
        let Ok(line) = build.ik_path(&a, &b, &mut st) else {
            continue;
        };
        if query.ik_path(&a, &b, &mut st) != Err(LocalFailure::OutOfReach) {
            continue;
        }
        found += 1;
        // the line the roadmap keeps stretches the elbow on the way
        assert!(line
            .iter()
            .any(|q| robot.dh[2].theta(q[2]).sin().abs() < 1e-6));
        // the joint line, the query's fallback (`Checker::connect`), keeps the elbow bent
        let poly = query.joint_line(&a, &b, &mut st).expect("the joint line");
        assert!(poly
            .iter()
            .all(|q| robot.dh[2].theta(q[2]).sin() > 16f64.to_radians().sin() - 1e-9));
    }
    assert!(found >= 3, "{found} lines out of reach among 2000");
}
