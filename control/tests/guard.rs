//! The execution guard (`control::guard`) on a motion logged in a run it stopped.

use control::guard::{Guard, Motion, Violation, MAX_CLEARANCE_QUERIES};
use control::types::ACCEL_SHARE;
use model::scenario::Scenario;
use model::Vec5;
use std::path::Path;

/// `tests/data/random-visibility-20261223-7-noise.toml` (first line): the arm 0.5 s before a goal
/// 7.9 mm from the base, the shoulder closing at 36 deg/s. The motion is the run's cycle 13 048
/// (measured joints, their rate over the last cycle, the command the law would send). Its braking
/// box is not certified in 8 clearance queries, so the guard stopped the run; within
/// [`MAX_CLEARANCE_QUERIES`] it is, and the bound it certifies keeps the margin.
#[test]
fn a_braking_box_near_a_close_goal_is_certified_where_8_queries_stopped_the_run() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data/random-visibility-20261223-7-noise.toml");
    let sc = Scenario::load(&path).expect("scenario");
    let guard = Guard::new(
        sc.scene.obstacles.clone(),
        sc.scene.floor_z,
        sc.control.min_clearance_m,
        sc.control.joint_limit_margin_deg.to_radians(),
        sc.robot.max_acceleration * ACCEL_SHARE,
    );
    let q_prev = Vec5::new(-2.6471534, 0.5358626, -2.1841729, 0.2105987, -1.6246234);
    let q_meas = Vec5::new(-2.6472313, 0.5352394, -2.1838972, 0.2107306, -1.6246234);
    let q_cmd_prev = Vec5::new(-2.6472007, 0.5352739, -2.1838768, 0.2106543, -1.6245655);
    let qdot_cmd = Vec5::new(-0.075260, -0.635926, 0.267901, 0.139033, -0.011151);
    let motion = Motion {
        q_meas,
        qdot_meas: (q_meas - q_prev) / 0.001,
        q_cmd: q_cmd_prev + qdot_cmd * 0.001,
        qdot_cmd,
    };
    let margin = sc.control.min_clearance_m;
    // the bodies are clear of the margin at the box's centre: only the bound is in question
    let c = sc.scene.clearance(&sc.robot, &q_meas);
    assert!(c > margin, "{c}");
    match guard.clone().with_max_queries(8).check(&sc.robot, &motion) {
        Err(Violation::Collision { clearance_m, .. }) => {
            assert!(clearance_m < margin && clearance_m > 0.0, "{clearance_m}")
        }
        other => panic!("8 queries: {other:?}"),
    }
    const { assert!(MAX_CLEARANCE_QUERIES > 8) };
    let certified = guard.check(&sc.robot, &motion).expect("certified");
    assert!(
        certified >= margin && certified <= c,
        "{certified} (centre {c})"
    );
}
