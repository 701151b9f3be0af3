use model::{Scenario, Vec5};
use rand::{Rng, SeedableRng};
use std::time::Instant;
fn main() {
    let sc = Scenario::resolve("thesis-occlusion").unwrap();
    let r = &sc.robot;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let qs: Vec<Vec5> = (0..20000).map(|_| Vec5::from_fn(|i,_| rng.gen_range(r.lower[i]..r.upper[i]))).collect();
    let poses: Vec<_> = qs.iter().map(|q| r.fk(q)).collect();
    let t = Instant::now();
    let mut n = 0; for (q,p) in qs.iter().zip(&poses) { if r.ik_nearest(p, q).is_ok() { n+=1; } }
    println!("ik_nearest {:.2} us ({n})", t.elapsed().as_secs_f64()*1e6/qs.len() as f64);
    let t = Instant::now();
    let mut free = 0; for q in &qs { if !sc.scene.collides(r, q) { free+=1; } }
    println!("collides {:.2} us free {free}", t.elapsed().as_secs_f64()*1e6/qs.len() as f64);
    let t = Instant::now();
    let mut s = 0.0; for q in &qs { s += sc.scene.clearance(r, q).max(-1.0); }
    println!("clearance {:.2} us {s}", t.elapsed().as_secs_f64()*1e6/qs.len() as f64);
    let t = Instant::now();
    let mut s = 0.0; for q in &qs { s += r.link_frames(q)[5].translation.x; }
    println!("link_frames {:.3} us {s}", t.elapsed().as_secs_f64()*1e6/qs.len() as f64);
    let t = Instant::now();
    let mut s = 0.0; for q in &qs { s += r.fk(q).translation.x; }
    println!("fk {:.3} us {s}", t.elapsed().as_secs_f64()*1e6/qs.len() as f64);
}
