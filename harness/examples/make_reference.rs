//! Writes the test reference of a scenario (joint line to the goal branch nearest q_init) as
//! JSON: `cargo run -p daemon --example make_reference -- SCENARIO OUT.json [intrinsics_error]`.
fn main() {
    let a: Vec<String> = std::env::args().collect();
    let mut sc = model::Scenario::resolve(&a[1]).expect("scenario");
    if let Some(e) = a.get(3) {
        sc.estimated_intrinsics = sc.camera.intrinsics.scaled(e.parse().unwrap());
    }
    harness::goal_on_start_branch(&mut sc);
    let r = harness::joint_line_reference(&sc, 0.0).expect("reference");
    std::fs::write(&a[2], r.to_json()).unwrap();
    eprintln!("{} s", r.duration_s);
}
