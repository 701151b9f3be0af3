//! The goal's tool roll is unwrapped: of two 2 pi aliases inside the limits (the same camera
//! pose), the one nearer `q_init` is tried first.

mod common;

use model::Scenario;

/// thesis-visibility with the tool roll's limits widened to +-270 deg, the goal's roll at 120
/// deg (its alias -240 deg is inside the limits) and the start's at -150 deg: the goal candidate
/// that shows the desired image first is the one at -240 deg, 90 deg from the start, not 270.
#[test]
fn of_two_roll_aliases_the_goal_nearer_the_start_comes_first() {
    let text = model::scenario::builtin("thesis-visibility").expect("built in");
    let mut sc = Scenario::from_toml_str(text, "thesis-visibility").expect("loads");
    sc.robot.lower[4] = (-270f64).to_radians();
    sc.robot.upper[4] = 270f64.to_radians();
    sc.q_goal[4] = 120f64.to_radians();
    sc.q_init[4] = (-150f64).to_radians();
    let (goals, i) = common::goals(&sc);
    let roll_deg = goals[i].q[4].to_degrees();
    assert!(
        (roll_deg + 240.0).abs() < 1.0,
        "first goal's roll {roll_deg:.2} deg"
    );
    let alias = goals
        .iter()
        .find(|g| (g.q[4].to_degrees() - 120.0).abs() < 1.0)
        .expect("the alias at 120 deg is a candidate too");
    assert!((alias.image_error_px - goals[i].image_error_px).abs() < 1e-6);
}
