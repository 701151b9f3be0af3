//! Roadmap construction (Algorithm 1, Sec. 3.5.1): uniform collision-free samples inside the
//! joint limits, the `k` nearest neighbours within `range` in the weighted C-space metric
//! (Eq. 3.16) from a kd-tree, and every edge checked once, here, by the local planner
//! ([`crate::local`]): the obstacles are static, so collision checking belongs in preprocessing.
//!
//! ## Determinism
//! Samples are drawn from one `ChaCha8Rng` stream seeded by `seed`, in batches whose size depends
//! only on how many nodes are still missing; the batches are collision-checked in parallel and the
//! first valid samples in stream order are kept. Neighbour lists, the sorted set of candidate
//! pairs and the edge checks are independent per item. The roadmap is therefore the same for a
//! given seed whatever the number of threads (tested).

use crate::local::{LocalPlanner, LocalStats, Margins};
use kiddo::immutable::float::kdtree::ImmutableKdTree;
use kiddo::SquaredEuclidean;
use model::scenario::PlannerConfig;
use model::{Robot, Scene, Vec5, N_JOINTS};
use nalgebra::Isometry3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use sha2::{Digest, Sha256};
use std::num::NonZero;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Instant;

/// Errors of roadmap construction.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlannerError {
    /// Bad parameters or a robot the planner cannot use, or an empty free space.
    #[error("roadmap build: {0}")]
    Build(String),
}

/// Draws after which a build with no free sample stops (the free space is empty).
const EMPTY_DRAWS: u64 = 1_000_000;

/// Version of the roadmap file format and of the construction (local planner constants
/// included). Part of the roadmap key.
pub const FORMAT_VERSION: u32 = 1;

/// What a roadmap is built from (the `[planner]` keys that matter for it).
#[derive(Debug, Clone, PartialEq)]
pub struct RoadmapParams {
    /// N: collision-free nodes.
    pub nodes: usize,
    /// k: neighbours examined per node.
    pub neighbors: usize,
    /// D: neighbour radius in the weighted C-space metric (rad).
    pub range: f64,
    /// Joint weights `w_i` of Eq. 3.16.
    pub joint_weights: [f64; N_JOINTS],
    /// Seed of the sampler.
    pub seed: u64,
    /// The margins every node and edge keeps ([`Margins`]).
    pub margins: Margins,
}

impl RoadmapParams {
    /// The roadmap parameters of a scenario's `[planner]` section.
    pub fn from_config(c: &PlannerConfig) -> Self {
        RoadmapParams {
            nodes: c.nodes,
            neighbors: c.neighbors_build,
            range: c.range,
            joint_weights: c.joint_weights,
            seed: c.seed,
            margins: Margins::from_config(c),
        }
    }

    fn validate(&self) -> Result<(), PlannerError> {
        if self.nodes == 0 || self.nodes > u32::MAX as usize / 2 {
            return Err(PlannerError::Build(format!(
                "nodes must be between 1 and {}, got {}",
                u32::MAX / 2,
                self.nodes
            )));
        }
        if self.neighbors == 0 {
            return Err(PlannerError::Build("neighbors must be at least 1".into()));
        }
        if !(self.range.is_finite() && self.range > 0.0) {
            return Err(PlannerError::Build(format!(
                "range must be a positive number, got {}",
                self.range
            )));
        }
        if self
            .joint_weights
            .iter()
            .any(|w| !(w.is_finite() && *w > 0.0))
        {
            return Err(PlannerError::Build("joint weights must be positive".into()));
        }
        let m = self.margins;
        let ok = |v: f64| v.is_finite() && v >= 0.0;
        if !(ok(m.joint_rad) && ok(m.clearance_m)) {
            return Err(PlannerError::Build(format!(
                "the margins must be numbers >= 0, got {} rad and {} m",
                m.joint_rad, m.clearance_m
            )));
        }
        Ok(())
    }
}

/// The roadmap key: SHA-256 of everything the roadmap depends on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct RoadmapKey(pub [u8; 32]);

impl RoadmapKey {
    /// Lower-case hex.
    pub fn hex(&self) -> String {
        self.0.iter().map(|b| format!("{b:02x}")).collect()
    }

    /// The key of a roadmap for this robot (kinematics, limits, collision geometry, camera
    /// mount), this scene (obstacles, floor) and these parameters, with the format version and the
    /// local planner's constants.
    pub fn compute(robot: &Robot, scene: &Scene, params: &RoadmapParams) -> RoadmapKey {
        let mut h = Sha256::new();
        let mut f = |v: f64| h.update(v.to_le_bytes());
        // constants of the construction
        f(f64::from(FORMAT_VERSION));
        f(f64::from(crate::local::REVISION));
        f(crate::local::MAX_JOINT_STEP);
        f(crate::local::MIN_PATH_STEP);
        f(crate::local::END_TOLERANCE);
        f(crate::local::MIN_CHORD);
        // robot
        for row in &robot.dh {
            for v in [row.alpha, row.a, row.d, row.offset, row.sign] {
                f(v);
            }
        }
        for v in robot
            .lower
            .iter()
            .chain(robot.upper.iter())
            .chain(robot.max_velocity.iter())
            .chain(robot.max_acceleration.iter())
        {
            f(*v);
        }
        for v in robot.mount.translation.vector.iter() {
            f(*v);
        }
        for v in robot.mount.rotation.coords.iter() {
            f(*v);
        }
        f(robot.links.len() as f64);
        for l in &robot.links {
            f(l.from_frame as f64);
            f(l.to_frame as f64);
            f(l.radius);
        }
        f(robot.base_radius);
        for v in robot
            .camera_body
            .half_extents
            .iter()
            .chain(robot.camera_body.center.iter())
        {
            f(*v);
        }
        // scene
        f(scene.obstacles.len() as f64);
        for o in &scene.obstacles {
            for v in o
                .pose
                .translation
                .vector
                .iter()
                .chain(o.pose.rotation.coords.iter())
                .chain(o.half_extents.iter())
            {
                f(*v);
            }
        }
        match scene.floor_z {
            Some(z) => {
                f(1.0);
                f(z);
            }
            None => f(0.0),
        }
        // parameters
        f(params.nodes as f64);
        f(params.neighbors as f64);
        f(params.range);
        for w in params.joint_weights {
            f(w);
        }
        // margins: hashed only when set, so a roadmap without them keeps its key
        if params.margins != Margins::default() {
            f(params.margins.joint_rad);
            f(params.margins.clearance_m);
        }
        h.update(params.seed.to_le_bytes());
        RoadmapKey(h.finalize().into())
    }
}

/// Figures of one build.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct BuildStats {
    /// Sampling and node collision checks (s).
    pub sampling_s: f64,
    /// kd-tree and neighbour queries (s).
    pub knn_s: f64,
    /// Local paths and their collision checks (s).
    pub edges_s: f64,
    /// Samples drawn to get N collision-free nodes.
    pub samples_drawn: u64,
    /// Distinct candidate pairs from the neighbour lists.
    pub candidate_edges: u64,
    /// IK states computed along the candidate edges.
    pub ik_states: u64,
    /// Collision-checked states along the candidate edges (clearance queries).
    pub checked_states: u64,
    /// Threads used.
    pub threads: u64,
}

/// Stage of a build, for progress reports.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stage {
    Sampling,
    Neighbors,
    Edges,
}

/// A progress report: `done` of `total` in `stage`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Progress {
    pub stage: Stage,
    pub done: u64,
    pub total: u64,
}

/// A progress callback (called from worker threads).
pub type ProgressFn<'a> = &'a (dyn Fn(Progress) + Sync);

/// The roadmap `G = (V, E)`: nodes, undirected edges `(a, b)` with `a < b`, an adjacency list, the
/// camera pose of each node and a kd-tree for the query's neighbour search.
#[derive(Debug, Clone)]
pub struct Roadmap {
    pub params: RoadmapParams,
    pub key: RoadmapKey,
    pub nodes: Vec<Vec5>,
    /// Sorted, `a < b`.
    pub edges: Vec<[u32; 2]>,
    pub stats: BuildStats,
    /// Camera pose of each node (forward kinematics).
    pub poses: Vec<Isometry3<f64>>,
    adj_start: Vec<u32>,
    /// (neighbour, edge index)
    adj: Vec<(u32, u32)>,
    tree: ImmutableKdTree<f64, u32, N_JOINTS, 32>,
    scale: [f64; N_JOINTS],
}

impl Roadmap {
    /// Assembles a roadmap from its stored parts (the caller checked the key and the indices).
    pub(crate) fn from_parts(
        robot: &Robot,
        params: RoadmapParams,
        key: RoadmapKey,
        nodes: Vec<Vec5>,
        edges: Vec<[u32; 2]>,
        stats: BuildStats,
    ) -> Roadmap {
        let n = nodes.len();
        let mut deg = vec![0u32; n + 1];
        for e in &edges {
            deg[e[0] as usize] += 1;
            deg[e[1] as usize] += 1;
        }
        let mut adj_start = vec![0u32; n + 1];
        for i in 0..n {
            adj_start[i + 1] = adj_start[i] + deg[i];
        }
        let mut fill = adj_start.clone();
        let mut adj = vec![(0u32, 0u32); 2 * edges.len()];
        for (k, e) in edges.iter().enumerate() {
            for (a, b) in [(e[0], e[1]), (e[1], e[0])] {
                adj[fill[a as usize] as usize] = (b, k as u32);
                fill[a as usize] += 1;
            }
        }
        let scale = params.joint_weights.map(f64::sqrt);
        let pts: Vec<[f64; N_JOINTS]> = nodes.iter().map(|q| scaled(q, &scale)).collect();
        let tree = ImmutableKdTree::new_from_slice(&pts);
        let poses = nodes.par_iter().map(|q| robot.fk(q)).collect();
        Roadmap {
            params,
            key,
            nodes,
            edges,
            stats,
            poses,
            adj_start,
            adj,
            tree,
            scale,
        }
    }

    /// Number of nodes.
    pub fn len(&self) -> usize {
        self.nodes.len()
    }

    /// True without nodes (never, for a built roadmap).
    pub fn is_empty(&self) -> bool {
        self.nodes.is_empty()
    }

    /// `(neighbour, edge index)` of every edge at node `i`.
    pub fn neighbors(&self, i: usize) -> &[(u32, u32)] {
        &self.adj[self.adj_start[i] as usize..self.adj_start[i + 1] as usize]
    }

    /// Up to `k` nodes within `range` (weighted C-space metric, Eq. 3.16) of `q`, nearest first,
    /// with their distances.
    pub fn nearest(&self, q: &Vec5, k: usize, range: f64) -> Vec<(usize, f64)> {
        let Some(k) = NonZero::new(k) else {
            return Vec::new();
        };
        if self.nodes.is_empty() {
            return Vec::new();
        }
        self.tree
            .nearest_n_within::<SquaredEuclidean>(&scaled(q, &self.scale), range * range, k, true)
            .into_iter()
            .map(|nn| (nn.item as usize, nn.distance.sqrt()))
            .collect()
    }

    /// Number of connected components and the size of the largest (for reports).
    pub fn components(&self) -> (usize, usize) {
        let n = self.nodes.len();
        let mut comp = vec![u32::MAX; n];
        let (mut count, mut largest) = (0, 0);
        let mut stack = Vec::new();
        for s in 0..n {
            if comp[s] != u32::MAX {
                continue;
            }
            let mut size = 0;
            comp[s] = count as u32;
            stack.push(s);
            while let Some(x) = stack.pop() {
                size += 1;
                for &(y, _) in self.neighbors(x) {
                    if comp[y as usize] == u32::MAX {
                        comp[y as usize] = count as u32;
                        stack.push(y as usize);
                    }
                }
            }
            count += 1;
            largest = largest.max(size);
        }
        (count, largest)
    }
}

fn scaled(q: &Vec5, scale: &[f64; N_JOINTS]) -> [f64; N_JOINTS] {
    std::array::from_fn(|i| q[i] * scale[i])
}

/// Every pair `[a, b]` (`a < b`, sorted, once) of `nodes` where `b` is among the `k` nearest of
/// `a` within `range`, or `a` among those of `b` (the weighted C-space metric, Eq. 3.16, from a
/// kd-tree on coordinates scaled by `sqrt(w_i)`): the roadmap's candidate edges (Algorithm 1,
/// lines 9-10), and the route graph's links (`route.rs`).
pub(crate) fn neighbor_pairs(
    nodes: &[Vec5],
    weights: &[f64; N_JOINTS],
    k: usize,
    range: f64,
) -> Vec<[u32; 2]> {
    let Some(k1) = NonZero::new(k + 1) else {
        return Vec::new();
    };
    let scale = weights.map(f64::sqrt);
    let pts: Vec<[f64; N_JOINTS]> = nodes.iter().map(|q| scaled(q, &scale)).collect();
    let tree: ImmutableKdTree<f64, u32, N_JOINTS, 32> = ImmutableKdTree::new_from_slice(&pts);
    let r2 = range * range;
    let mut pairs: Vec<[u32; 2]> = pts
        .par_iter()
        .enumerate()
        .with_min_len(256)
        .flat_map_iter(|(i, p)| {
            tree.nearest_n_within::<SquaredEuclidean>(p, r2, k1, true)
                .into_iter()
                .filter(move |nn| nn.item as usize != i)
                .take(k)
                .map(move |nn| {
                    let (a, b) = (i as u32, nn.item);
                    [a.min(b), a.max(b)]
                })
        })
        .collect();
    pairs.par_sort_unstable();
    pairs.dedup();
    pairs
}

/// CONSTRUCTROADMAP (Algorithm 1) in parallel on the current rayon pool. `progress`, when given,
/// is called from the worker threads now and then.
pub fn build(
    robot: &Robot,
    scene: &Scene,
    params: &RoadmapParams,
    progress: Option<ProgressFn>,
) -> Result<Roadmap, PlannerError> {
    params.validate()?;
    robot
        .check_structure()
        .map_err(|e| PlannerError::Build(e.to_string()))?;
    Scene::check_robot(robot).map_err(|e| PlannerError::Build(e.to_string()))?;
    let report = |stage, done, total| {
        if let Some(p) = progress {
            p(Progress { stage, done, total });
        }
    };
    let n = params.nodes;
    let mut stats = BuildStats {
        threads: rayon::current_num_threads() as u64,
        ..BuildStats::default()
    };

    // 1. sampling (lines 1-8)
    let t0 = Instant::now();
    let mut rng = ChaCha8Rng::seed_from_u64(params.seed);
    // nodes keep the joint-limit margin (the range stays valid: the margin is checked below)
    let margins = params.margins;
    let lo = robot.lower.add_scalar(margins.joint_rad);
    let hi = robot.upper.add_scalar(-margins.joint_rad);
    if (0..N_JOINTS).any(|i| !(lo[i] < hi[i])) {
        return Err(PlannerError::Build(format!(
            "the joint-limit margin {:.2} deg leaves no range for some joint",
            margins.joint_rad.to_degrees()
        )));
    }
    let mut nodes: Vec<Vec5> = Vec::with_capacity(n);
    let max_draws = 1000 * n as u64 + 100_000;
    while nodes.len() < n {
        let missing = n - nodes.len();
        let batch = (missing + missing / 4 + 256).min(1 << 16);
        let cand: Vec<Vec5> = (0..batch)
            .map(|_| Vec5::from_fn(|i, _| rng.gen_range(lo[i]..=hi[i])))
            .collect();
        let free: Vec<bool> = cand
            .par_iter()
            .with_min_len(256)
            .map(|q| {
                if margins.clearance_m > 0.0 {
                    scene.clearance(robot, q) > margins.clearance_m
                } else {
                    !scene.collides(robot, q)
                }
            })
            .collect();
        for (q, ok) in cand.into_iter().zip(free) {
            if nodes.len() == n {
                break;
            }
            stats.samples_drawn += 1;
            if ok {
                nodes.push(q);
            }
        }
        report(Stage::Sampling, nodes.len() as u64, n as u64);
        // no free sample at all in the first million draws: the free space is empty, and
        // drawing on to the cap would only take minutes
        if stats.samples_drawn > max_draws
            || (nodes.is_empty() && stats.samples_drawn >= EMPTY_DRAWS)
        {
            return Err(PlannerError::Build(format!(
                "only {} collision-free samples in {} draws: the free space is (nearly) empty",
                nodes.len(),
                stats.samples_drawn
            )));
        }
    }
    stats.sampling_s = t0.elapsed().as_secs_f64();

    // 2. neighbours (lines 9-10)
    let t1 = Instant::now();
    let pairs = neighbor_pairs(
        &nodes,
        &params.joint_weights,
        params.neighbors,
        params.range,
    );
    stats.candidate_edges = pairs.len() as u64;
    stats.knn_s = t1.elapsed().as_secs_f64();
    report(Stage::Neighbors, n as u64, n as u64);

    // 3. edges (lines 11-13): every candidate checked by the local planner
    let t2 = Instant::now();
    let lp = LocalPlanner::new(robot, scene).with_margins(params.margins);
    let done = AtomicU64::new(0);
    let total = pairs.len() as u64;
    let results: Vec<(bool, LocalStats)> = pairs
        .par_iter()
        .with_min_len(64)
        .map(|e| {
            let mut st = LocalStats::default();
            let ok = lp
                .connect(&nodes[e[0] as usize], &nodes[e[1] as usize], &mut st)
                .is_ok();
            let d = done.fetch_add(1, Ordering::Relaxed) + 1;
            if d.is_multiple_of(8192) || d == total {
                report(Stage::Edges, d, total);
            }
            (ok, st)
        })
        .collect();
    let mut edges = Vec::with_capacity(pairs.len());
    let mut ls = LocalStats::default();
    for (e, (ok, st)) in pairs.iter().zip(&results) {
        ls += *st;
        if *ok {
            edges.push(*e);
        }
    }
    stats.ik_states = ls.ik_states;
    stats.checked_states = ls.checked_states;
    stats.edges_s = t2.elapsed().as_secs_f64();
    drop(results);
    drop(pairs);

    let key = RoadmapKey::compute(robot, scene, params);
    Ok(Roadmap::from_parts(
        robot,
        params.clone(),
        key,
        nodes,
        edges,
        stats,
    ))
}
