//! Short paths (issue 14 item 2): the shortcut (on by default) minimises the cruise time of the
//! path, keeps the planner's joint-limit and clearance margins, and brings the camera's travel
//! near the straight line. On a small roadmap (2000 nodes; plans.rs uses 3000, where the shortcut
//! finds no shorter path that is as smooth).

mod common;

use common::plan;
use model::scenario::Smoothing;
use model::Scenario;

fn scenario(name: &str, smoothing: Smoothing) -> Scenario {
    let mut sc = Scenario::resolve(name).expect("built-in scenario");
    sc.planner.nodes = 2000;
    sc.planner.smoothing = smoothing;
    sc
}

/// thesis-occlusion: the A* path as it is against the shortcut one, on the same roadmap.
#[test]
fn the_shortcut_path_is_shorter_and_keeps_the_margins() {
    let raw = plan(&scenario("thesis-occlusion", Smoothing::None)).expect("a plan");
    let sc = scenario("thesis-occlusion", Smoothing::Shortcut);
    assert_eq!(
        Scenario::resolve("thesis-occlusion")
            .unwrap()
            .planner
            .smoothing,
        Smoothing::Shortcut,
        "on by default"
    );
    let short = plan(&sc).expect("a plan");
    let (a, b) = (&raw.report, &short.report);
    eprintln!(
        "none: {:.2} s, {:.3} m / {:.1} deg; shortcut: {:.2} s, {:.3} m / {:.1} deg, {} waypoints; \
         straight line {:.3} m / {:.1} deg",
        a.duration_s,
        a.camera_path.length_m,
        a.camera_path.turn_rad.to_degrees(),
        b.duration_s,
        b.camera_path.length_m,
        b.camera_path.turn_rad.to_degrees(),
        b.waypoints,
        b.camera_path.straight_m,
        b.camera_path.straight_rad.to_degrees()
    );
    assert!(
        b.duration_s < a.duration_s,
        "{} s >= {} s",
        b.duration_s,
        a.duration_s
    );
    assert!(b.camera_path.length_m < a.camera_path.length_m);
    // measured: 4.86 s and 0.398 m against 5.28 s and 0.413 m unshortened, 0.259 m straight
    // (the box is in the way; before the wrist-aimed view samples, 0.350 m against 0.371 m)
    assert!(b.camera_path.length_m < 1.6 * b.camera_path.straight_m);
    assert!(b.min_joint_margin_deg >= sc.planner.joint_limit_margin_deg);
    assert!(b.min_clearance_m >= sc.planner.min_clearance_m);
}
