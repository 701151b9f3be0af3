//! Controller update time over a closed-loop run (dev tool):
//! `cargo run --release -p harness --example bench_update` (p50 and p99 with the guard on and off).

use control::{Controller, ControllerConfig};
use harness::{joint_line_reference, regulation_reference, PlantModel};
use model::scenario::{Interaction, Kinematics, Law};
use model::Scenario;
use std::time::Instant;

fn bench(name: &str, sc: &Scenario, r: &model::Reference) {
    for guard in [true, false] {
        let mut cfg = ControllerConfig::from_scenario(sc);
        cfg.guard_enabled = guard;
        let label = format!("{name}, guard {}", if guard { "on" } else { "off" });
        bench_one(&label, cfg, sc, r);
    }
}

fn bench_one(name: &str, cfg: ControllerConfig, sc: &Scenario, r: &model::Reference) {
    let ctrl = Controller::new(
        cfg,
        sc.robot.clone(),
        daemon::reference::from_model(r).unwrap(),
    );
    let mut plant = harness::SimPlant::new(sc, vec![]);
    let mut inp = plant.observe();
    let mut st = ctrl.start(inp.joints.unwrap().q);
    let mut t = Vec::with_capacity(10_000);
    for _ in 0..10_000 {
        let t0 = Instant::now();
        let out = ctrl.update(&inp, &mut st);
        t.push(t0.elapsed().as_nanos() as u64);
        plant.apply(&out.command);
        inp = plant.observe();
    }
    t.sort_unstable();
    let q = |p: f64| t[((p * t.len() as f64) as usize).min(t.len() - 1)] as f64 / 1e3;
    println!(
        "{name:52} p50 {:6.1} us  p99 {:6.1} us  max {:7.1} us  (final mode {:?})",
        q(0.5),
        q(0.99),
        *t.last().unwrap() as f64 / 1e3,
        st.mode
    );
}

fn main() {
    let mut sc = Scenario::resolve("thesis-visibility").unwrap();
    harness::goal_on_start_branch(&mut sc);
    sc.control.gain = 100.0;
    let r = joint_line_reference(&sc, 0.0).unwrap();
    for kin in [
        Kinematics::Strong,
        Kinematics::ResolvedRate,
        Kinematics::JointSpace,
    ] {
        let mut s = sc.clone();
        s.control.kinematics = kin;
        bench(&format!("tracking + terminal, {kin:?}"), &s, &r);
    }
    // a scene with an obstacle for the guard to measure against
    let mut s = sc.clone();
    s.scene = model::Scene::new(
        vec![model::scene::Obstacle::new(
            nalgebra::Point3::new(0.30, 0.25, 0.10),
            nalgebra::Vector3::new(0.05, 0.05, 0.10),
            nalgebra::UnitQuaternion::identity(),
        )],
        s.scene.floor_z,
    );
    bench("tracking + terminal, Strong, one obstacle", &s, &r);
    let mut s = sc.clone();
    s.control.law = Law::Classical;
    s.control.interaction = Interaction::Mean;
    s.control.gain = 1.0;
    let goal = s.q_goal;
    let rr = regulation_reference(&s, &goal).unwrap();
    bench("classical, mean (homography depths), Strong", &s, &rr);
}
