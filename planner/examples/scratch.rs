use model::{Scenario, Vec5};
use rand::{Rng, SeedableRng};
fn main() {
    for name in ["thesis-visibility", "thesis-occlusion"] {
    let sc = Scenario::resolve(name).unwrap();
    let r = &sc.robot;
    for q in [sc.q_init, sc.q_goal] {
        let im = sc.true_image(&q);
        let m: Vec<f64> = im.iter().map(|(p,_)| sc.camera.border_margin(&p.unwrap())).collect();
        println!("{name} q {:?} margins {:?} depth {:?} clearance {:.3}", q.iter().map(|v| v.to_degrees().round()).collect::<Vec<_>>(), m, im.iter().map(|x| (x.1*1000.0).round()).collect::<Vec<_>>(), sc.scene.clearance(r,&q));
    }
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let (mut free, mut vis) = (0, 0);
    let n = 200000;
    for _ in 0..n {
        let q = Vec5::from_fn(|i,_| rng.gen_range(r.lower[i]..r.upper[i]));
        if sc.scene.collides(r, &q) { continue; }
        free += 1;
        let ok = sc.true_image(&q).iter().all(|(p, z)| *z > 0.0 && p.map_or(false, |p| sc.camera.in_image(&p, 10.0)));
        if ok { vis += 1; }
    }
    println!("{name}: free {:.3} visible {:.4} of free ({} of {})", free as f64 / n as f64, vis as f64 / free as f64, vis, free);
    }
}
