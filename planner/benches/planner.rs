//! `cargo bench -p planner`: roadmap build times on thesis-occlusion (N = 5000, 10000, 50000,
//! k = 30) split into sampling, kNN and edge checking, with edges and checked states; query
//! times over random feasible queries on the largest map; peak memory.
//!
//! Environment: `VSERVO_BENCH_NODES` (comma-separated, default `5000,10000,50000`),
//! `VSERVO_BENCH_QUERIES` (default 100), `VSERVO_BENCH_SCENARIO` (default `thesis-occlusion`).

use model::{Scenario, Vec5};
use nalgebra::Point3;
use planner::{inputs, QueryInput, RoadmapParams};
use rand::{Rng, SeedableRng};
use std::time::Instant;

fn peak_rss_mb() -> f64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmHWM:"))
                .and_then(|l| l.split_whitespace().nth(1)?.parse::<f64>().ok())
        })
        .map_or(f64::NAN, |kb| kb / 1024.0)
}

fn percentile(v: &mut [f64], p: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let i = ((p / 100.0) * (v.len() - 1) as f64).round() as usize;
    v[i]
}

/// A configuration from which the true camera sees the whole target, inside the margin and
/// unoccluded, with the arm free.
fn random_view(sc: &Scenario, rng: &mut impl Rng) -> Vec5 {
    loop {
        let q = Vec5::from_fn(|i, _| rng.gen_range(sc.robot.lower[i]..sc.robot.upper[i]));
        if sc.scene.collides(&sc.robot, &q) {
            continue;
        }
        let eye = Point3::from(sc.robot.fk(&q).translation.vector);
        let ok = sc.true_image(&q).iter().all(|(p, z)| {
            *z > 0.0 && p.is_some_and(|p| sc.camera.in_image(&p, sc.planner.fov_margin_px + 1.0))
        }) && sc
            .target_corners_m
            .iter()
            .all(|c| sc.scene.occluder(&eye, c).is_none());
        if ok {
            return q;
        }
    }
}

fn main() {
    let nodes: Vec<usize> = std::env::var("VSERVO_BENCH_NODES")
        .unwrap_or_else(|_| "5000,10000,50000".into())
        .split(',')
        .filter_map(|s| s.trim().parse().ok())
        .collect();
    let queries: usize = std::env::var("VSERVO_BENCH_QUERIES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(100);
    let name = std::env::var("VSERVO_BENCH_SCENARIO").unwrap_or_else(|_| "thesis-occlusion".into());
    let base = Scenario::resolve(&name).expect("scenario");
    println!(
        "planner bench on {name}, k = {}, {} threads",
        base.planner.neighbors_build,
        rayon::current_num_threads()
    );
    println!(
        "{:>7} {:>8} {:>8} {:>8} {:>8} {:>9} {:>9} {:>10} {:>7} {:>8} {:>8}",
        "N",
        "total_s",
        "sample_s",
        "knn_s",
        "edges_s",
        "cand",
        "edges",
        "checked",
        "chk/e",
        "ik/e",
        "rss_MB"
    );
    let mut last = None;
    for &n in &nodes {
        let mut sc = base.clone();
        sc.planner.nodes = n;
        let t = Instant::now();
        let map = planner::build(
            &sc.robot,
            &sc.scene,
            &RoadmapParams::from_config(&sc.planner),
            None,
        )
        .expect("build");
        let total = t.elapsed().as_secs_f64();
        let s = &map.stats;
        println!(
            "{:>7} {:>8.2} {:>8.3} {:>8.3} {:>8.2} {:>9} {:>9} {:>10} {:>7.2} {:>8.2} {:>8.0}",
            n,
            total,
            s.sampling_s,
            s.knn_s,
            s.edges_s,
            s.candidate_edges,
            map.edges.len(),
            s.checked_states,
            s.checked_states as f64 / s.candidate_edges.max(1) as f64,
            s.ik_states as f64 / s.candidate_edges.max(1) as f64,
            peak_rss_mb()
        );
        last = Some((sc, map));
    }
    let Some((sc, map)) = last else { return };
    if queries == 0 {
        return;
    }

    // the scenario's own query
    let input = inputs::scenario_query(&sc).expect("images");
    let planner = inputs::scenario_planner(&sc, &map);
    match planner.plan(&sc.name, &input) {
        Ok(p) => println!(
            "scenario query: {:.1} ms (post {:.1} ms), {} path nodes, {:.2} s",
            p.report.query_ms, p.report.post_ms, p.report.path_nodes, p.report.duration_s
        ),
        Err(e) => println!("scenario query: {e}"),
    }

    // random feasible queries: both images fully visible and unoccluded in the truth
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2024);
    let (mut q_ms, mut post_ms, mut fail_ms) = (Vec::new(), Vec::new(), Vec::new());
    let mut kinds = std::collections::BTreeMap::new();
    let mut tried = 0;
    while q_ms.len() < queries && tried < 20 * queries {
        tried += 1;
        let qa = random_view(&sc, &mut rng);
        let qb = random_view(&sc, &mut rng);
        let mut s2 = sc.clone();
        s2.q_init = qa;
        s2.q_goal = qb;
        let (s_init, s_desired) = inputs::scenario_images(&s2).expect("visible");
        let input = QueryInput {
            s_init,
            s_desired,
            q_init: qa,
            intrinsics: sc.estimated_intrinsics,
            d_star: s2.estimated_d_star(),
            intrinsics_uncertainty: planner::inputs::planning_uncertainty(&sc),
            uncertainty_fallback: sc.uncertainty_fallback,
        };
        match planner.plan(&sc.name, &input) {
            Ok(p) => {
                q_ms.push(p.report.query_ms);
                post_ms.push(p.report.post_ms);
            }
            Err(e) => {
                fail_ms.push(e.query_ms);
                *kinds.entry(e.kind.code()).or_insert(0) += 1;
            }
        }
    }
    println!(
        "random queries on N = {}: {} found of {} tried; query p50 {:.1} ms, p95 {:.1} ms; \
         post-processing p50 {:.1} ms, p95 {:.1} ms; failed queries p50 {:.1} ms, p95 {:.1} ms \
         ({kinds:?})",
        map.len(),
        q_ms.len(),
        tried,
        percentile(&mut q_ms.clone(), 50.0),
        percentile(&mut q_ms, 95.0),
        percentile(&mut post_ms.clone(), 50.0),
        percentile(&mut post_ms, 95.0),
        percentile(&mut fail_ms.clone(), 50.0),
        percentile(&mut fail_ms, 95.0),
    );
    println!("peak memory (VmHWM): {:.0} MB", peak_rss_mb());
}
