use model::Scenario;
use planner::{inputs, RoadmapParams};
use std::time::Instant;

fn run(label: &str, obstacles: &str, nodes: usize, seed: Option<u64>) {
    run_q(label, obstacles, nodes, seed, None)
}
fn run_q(label: &str, obstacles: &str, nodes: usize, seed: Option<u64>, task: Option<(&str, &str)>) {
    let mut text = model::scenario::builtin("thesis-occlusion").unwrap().to_string();
    if let Some((a, b)) = task {
        text = text.replace("[-14.0, 14.0, 16.0, -37.0, 158.0]", a).replace("[19.0, 36.0, -9.0, -36.0, 136.0]", b);
    }
    let text = text.replace(
        "[[obstacles]]           # the shelf: 5 x 5 x 1 cm\ncenter_m = [0.43, 0.0, 0.20]\nhalf_extents_m = [0.025, 0.025, 0.005]\nrpy_deg = [0.0, 0.0, 0.0]\n",
        obstacles,
    );
    assert!(!text.contains("the shelf: 5 x 5"));
    let mut sc = Scenario::from_toml_str(&text, label).expect("valid scenario");
    sc.planner.nodes = nodes;
    if let Some(s) = seed { sc.planner.seed = s; }
    let t = Instant::now();
    let map = planner::build(&sc.robot, &sc.scene, &RoadmapParams::from_config(&sc.planner), None).unwrap();
    let tb = t.elapsed().as_secs_f64();
    let input = inputs::scenario_query(&sc).unwrap();
    let t = Instant::now();
    let r = inputs::scenario_planner(&sc, &map).plan(&sc.name, &input);
    let tq = t.elapsed().as_secs_f64();
    match r {
        Ok(p) => eprintln!("{label}: OK path_nodes {} build {tb:.2}s query {tq:.2}s comps {:?}", p.report.path_nodes, map.components()),
        Err(e) => eprintln!("{label}: {e}\n   build {tb:.2}s query {tq:.2}s comps {:?}", map.components()),
    }
}

fn obs(c: [f64; 3], h: [f64; 3]) -> String {
    format!("[[obstacles]]\ncenter_m = [{}, {}, {}]\nhalf_extents_m = [{}, {}, {}]\nrpy_deg = [0.0, 0.0, 0.0]\n", c[0], c[1], c[2], h[0], h[1], h[2])
}


fn look_q(sc: &Scenario, eye: [f64; 3]) -> Option<(model::Vec5, f64, f64)> {
    use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
    let e = Point3::new(eye[0], eye[1], eye[2]);
    let t = Point3::new(0.42, 0.0, 0.0);
    let mut best: Option<(model::Vec5, f64, f64)> = None;
    for k in 0..36 {
        let a = f64::from(k) * 10f64.to_radians();
        let up = Vector3::new(a.cos(), a.sin(), 0.0);
        let r = UnitQuaternion::face_towards(&(t - e), &up);
        let pose = Isometry3::from_parts(Translation3::from(e.coords), r);
        if let Ok(s) = sc.robot.ik_nearest(&pose, &sc.q_init) {
            if sc.check_configuration(&s.q).is_err() { continue; }
            let m = sc.true_image(&s.q).iter().map(|(p, _)| sc.camera.border_margin(&p.unwrap())).fold(f64::INFINITY, f64::min);
            if best.as_ref().is_none_or(|b| s.residual_m < b.1) {
                best = Some((s.q, s.residual_m, m));
            }
        }
    }
    best
}

fn deg(q: &model::Vec5) -> String {
    format!("[{:.2}, {:.2}, {:.2}, {:.2}, {:.2}]", q[0].to_degrees(), q[1].to_degrees(), q[2].to_degrees(), q[3].to_degrees(), q[4].to_degrees())
}

#[test]
fn look() {
    let sc = Scenario::resolve("thesis-occlusion").unwrap();
    for y in [0.1, 0.15, 0.2, 0.25] {
        for z in [0.3, 0.35, 0.4] {
            for s in [-1.0, 1.0] {
                let r = look_q(&sc, [0.42, s * y, z]);
                match r { Some((q, res, m)) => eprintln!("y {} z {z}: {} res {res:.4} margin {m:.0}", s*y, deg(&q)), None => eprintln!("y {y} z {z}: none") }
            }
        }
    }
}

#[test]
fn explore() {
    for (n, seed) in [(3000, 1), (10000, 1), (10000, 2), (30000, 1), (30000, 2), (50000, 1), (50000, 3)] {
        run(&format!("none n{n} s{seed}"), "", n, Some(seed));
        run(&format!("beam n{n} s{seed}"), &obs([0.525, 0.0, 0.2], [0.375, 0.01, 0.005]), n, Some(seed));
        run(&format!("longbeam n{n} s{seed}"), &obs([0.55, 0.0, 0.2], [0.45, 0.01, 0.005]), n, Some(seed));
    }
}
