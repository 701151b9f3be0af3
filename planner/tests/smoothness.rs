//! Smooth references (issue 14 item 3): the mean image speed of the features, from the
//! reference's own spline, has few extrema and no fast swings away from the ends and the path
//! nodes; the sampled joint path keeps the joints within the planned share of their limits. On
//! small roadmaps, as in plans.rs.

mod common;

use common::plan;
use model::{Scenario, N_JOINTS};
use planner::smoothness::image_speed_extrema;
use planner::TimingOptions;

fn scenario(name: &str) -> Scenario {
    let mut sc = Scenario::resolve(name).expect("built-in scenario");
    sc.planner.nodes = 3000;
    sc
}

fn assert_smooth(name: &str) {
    let sc = scenario(name);
    let p = plan(&sc).expect("a plan");
    let r = &p.reference;
    let nodes = &p.report.waypoint_times_s;
    let f = image_speed_extrema(r, nodes).unwrap();
    eprintln!(
        "{name}: {:.2} s, {} interior waypoints at {nodes:.2?} s ({}), {f:?}",
        r.duration_s,
        nodes.len(),
        p.report.smoothing
    );
    assert_eq!(nodes.len() + 2, p.report.waypoints);
    assert!(f.extrema <= 3 + 2 * nodes.len(), "{f:?}");
    assert!(f.window_ratio <= 1.5, "{f:?}");
    assert!(f.windows > 0, "{f:?}");
    // the samples' joint speeds and finite-difference accelerations within the planned share
    let share = TimingOptions::default().accel_share;
    let s = &r.samples;
    let vel: Vec<[f64; N_JOINTS]> = s
        .windows(2)
        .map(|w| std::array::from_fn(|j| (w[1].q_rad[j] - w[0].q_rad[j]) / (w[1].t_s - w[0].t_s)))
        .collect();
    let (mut speed, mut acc) = (0.0f64, 0.0f64);
    for j in 0..N_JOINTS {
        for v in &vel {
            speed = speed.max(v[j].abs() / sc.robot.max_velocity[j]);
        }
        for i in 1..vel.len() {
            let dt = 0.5 * (s[i + 1].t_s - s[i - 1].t_s);
            acc = acc.max((vel[i][j] - vel[i - 1][j]).abs() / dt / sc.robot.max_acceleration[j]);
        }
    }
    eprintln!("{name}: peak joint speed {speed:.3}, acceleration {acc:.3} of the limits");
    assert!(speed <= 1.0, "{speed}");
    assert!(acc <= share * 1.05, "{acc}");
}

#[test]
fn the_visibility_reference_is_smooth() {
    assert_smooth("thesis-visibility");
}

#[test]
fn the_occlusion_reference_is_smooth() {
    assert_smooth("thesis-occlusion");
}
