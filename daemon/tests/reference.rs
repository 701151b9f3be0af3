//! The two travelling forms of a reference give the same run reference.

use daemon::reference::{from_model, from_wire, to_wire};
use model::Scenario;

fn reference() -> model::Reference {
    let mut sc = Scenario::resolve("thesis-visibility").unwrap();
    harness::goal_on_start_branch(&mut sc);
    harness::joint_line_reference(&sc, 0.0).unwrap()
}

#[test]
fn the_wire_form_runs_the_same_reference() {
    let r = reference();
    let a = from_model(&r).unwrap();
    let wire = to_wire(&r).unwrap();
    let b = from_wire(&wire).unwrap();
    assert_eq!(a.id, b.id);
    assert_eq!(a.id, wire.header.reference_id);
    let (sa, sb) = (a.spline.as_ref().unwrap(), b.spline.as_ref().unwrap());
    for i in 0..=100 {
        let t = r.duration_s * f64::from(i) / 100.0;
        assert_eq!(sa.value(t), sb.value(t));
        assert_eq!(sa.derivative(t), sb.derivative(t));
    }
    assert_eq!(a.s_desired_px, b.s_desired_px);
    assert_eq!(a.rho_desired, b.rho_desired);
    // a damaged wire reference is refused
    let mut bad = wire.clone();
    bad.segments[3].s[0][2] = f64::NAN;
    assert!(from_wire(&bad).is_err());
}
