//! Graph search on the roadmap plus the two query nodes: A* (Algorithm 4, written as textbook A*
//! with lazy edge evaluation) and an eager Dijkstra used as its reference in the tests.
//!
//! ## Costs and heuristic
//! An edge costs the workspace distance of its end poses, Eq. 3.17 with the geodesic angle in
//! place of Eq. 3.19 ([`model::se3::workspace_distance`]): `w_t |dt| + w_r 2 acos|Qa . Qb|`. This
//! is a metric on SE(3) (a weighted sum of two metrics), so the heuristic
//! `h(x) = D_W(x, q_goal)` is consistent (`h(x) <= d(x, y) + h(y)`) and therefore admissible.
//! The thesis's `1 - |Qa . Qb|` is not a metric (NOTES.md) and would make `h` overestimate.
//!
//! ## Lazy evaluation of PRMCONSTRAINT
//! The printed Algorithm 4 checks PRMCONSTRAINT before inserting a node into the open set and
//! never sets `g` or the back-pointer on insertion. Here every open-set entry carries its `g` and
//! back-pointer (node and edge), an entry is pushed for every relaxation of an edge to a node not
//! yet closed, and the edge's constraint is evaluated when the entry is popped (the caller
//! memoises it). A popped entry whose edge fails is dropped; the node stays open for its other
//! entries. With a consistent heuristic the first valid pop of a node has its optimal `g` over
//! the valid edges, so the result is the optimal path of the constrained graph, as with eager
//! checks (the test compares with [`SearchGraph::dijkstra`], which checks every edge it relaxes).
//! Only edges on the way to expanded nodes are ever checked.

use crate::roadmap::Roadmap;
use model::se3::workspace_distance;
use nalgebra::Isometry3;
use std::cmp::Ordering;
use std::collections::{BinaryHeap, HashMap};

/// How a step of the found path was made.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Step {
    /// The search's start.
    Begin,
    /// Along roadmap edge `roadmap.edges[i]`.
    Roadmap(u32),
    /// From the start to roadmap node `start_links[i]`.
    Start(usize),
    /// From roadmap node `goal_links[i]` to the goal.
    Goal(usize),
    /// Straight from the start to the goal.
    Direct,
    /// Along the query's view edge `i` ([`SearchGraph::with_view_nodes`]).
    View(usize),
}

/// A found path: node indices (`roadmap.len()` is the start, `roadmap.len() + 1` the goal,
/// `roadmap.len() + 2 + i` the query's view node `i`), the step into each node, the cost and how
/// many nodes were expanded.
#[derive(Debug, Clone, PartialEq)]
pub struct SearchResult {
    pub cost: f64,
    pub nodes: Vec<usize>,
    pub steps: Vec<Step>,
    pub expanded: usize,
}

/// The roadmap with the start and goal attached.
#[derive(Debug, Clone)]
pub struct SearchGraph<'a> {
    pub roadmap: &'a Roadmap,
    pub start_pose: Isometry3<f64>,
    pub goal_pose: Isometry3<f64>,
    /// Roadmap nodes connected to the start (already checked), with the edge cost.
    pub start_links: Vec<(u32, f64)>,
    /// Roadmap nodes connected to the goal (already checked), with the edge cost.
    pub goal_links: Vec<(u32, f64)>,
    /// Cost of the direct start-goal edge, when it passed its checks.
    pub direct: Option<f64>,
    pub w_t: f64,
    pub w_r: f64,
    goal_of: HashMap<u32, usize>,
    /// Camera poses of the query's view nodes ([`Self::with_view_nodes`]).
    view_poses: Vec<Isometry3<f64>>,
    /// The view edges at each node: (other end, cost, view edge index).
    view_adj: HashMap<usize, Vec<(usize, f64, usize)>>,
}

#[derive(Debug, Clone, Copy)]
struct Entry {
    f: f64,
    g: f64,
    node: usize,
    parent: usize,
    step: Step,
}

impl PartialEq for Entry {
    fn eq(&self, o: &Self) -> bool {
        self.cmp(o) == Ordering::Equal
    }
}
impl Eq for Entry {}
impl PartialOrd for Entry {
    fn partial_cmp(&self, o: &Self) -> Option<Ordering> {
        Some(self.cmp(o))
    }
}
impl Ord for Entry {
    /// Max-heap order: lowest `f` first, then highest `g`, then lowest node and parent (a total,
    /// deterministic order).
    fn cmp(&self, o: &Self) -> Ordering {
        o.f.total_cmp(&self.f)
            .then(self.g.total_cmp(&o.g))
            .then(o.node.cmp(&self.node))
            .then(o.parent.cmp(&self.parent))
    }
}

const NONE: usize = usize::MAX;

impl<'a> SearchGraph<'a> {
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        roadmap: &'a Roadmap,
        start_pose: Isometry3<f64>,
        goal_pose: Isometry3<f64>,
        start_links: Vec<(u32, f64)>,
        goal_links: Vec<(u32, f64)>,
        direct: Option<f64>,
        w_t: f64,
        w_r: f64,
    ) -> Self {
        let goal_of = goal_links
            .iter()
            .enumerate()
            .map(|(i, (n, _))| (*n, i))
            .collect();
        SearchGraph {
            roadmap,
            start_pose,
            goal_pose,
            start_links,
            goal_links,
            direct,
            w_t,
            w_r,
            goal_of,
            view_poses: Vec::new(),
            view_adj: HashMap::new(),
        }
    }

    /// The same graph with the query's view nodes (node `roadmap.len() + 2 + i` at camera pose
    /// `poses[i]`) and their edges `(a, b, cost)` between any two nodes of the graph, already
    /// checked (like the start's and goal's links): `Step::View(i)` is edge `i`.
    pub fn with_view_nodes(
        mut self,
        poses: Vec<Isometry3<f64>>,
        edges: &[(usize, usize, f64)],
    ) -> Self {
        self.view_poses = poses;
        self.view_adj.clear();
        for (i, &(a, b, c)) in edges.iter().enumerate() {
            self.view_adj.entry(a).or_default().push((b, c, i));
            self.view_adj.entry(b).or_default().push((a, c, i));
        }
        self
    }

    /// Number of nodes: the roadmap's, the start, the goal and the view nodes.
    pub fn len(&self) -> usize {
        self.roadmap.len() + 2 + self.view_poses.len()
    }

    /// Never: the start and the goal are always there.
    pub fn is_empty(&self) -> bool {
        false
    }

    /// Index of the start node.
    pub fn start(&self) -> usize {
        self.roadmap.len()
    }

    /// Index of the goal node.
    pub fn goal(&self) -> usize {
        self.roadmap.len() + 1
    }

    fn pose(&self, x: usize) -> &Isometry3<f64> {
        let n = self.roadmap.len();
        if x < n {
            &self.roadmap.poses[x]
        } else if x == n {
            &self.start_pose
        } else if x == n + 1 {
            &self.goal_pose
        } else {
            &self.view_poses[x - n - 2]
        }
    }

    /// The edge cost `D_W` (module docs).
    pub fn distance(&self, a: usize, b: usize) -> f64 {
        workspace_distance(self.pose(a), self.pose(b), self.w_t, self.w_r)
    }

    fn heuristic(&self, x: usize) -> f64 {
        workspace_distance(self.pose(x), &self.goal_pose, self.w_t, self.w_r)
    }

    /// Calls `f(y, cost, step)` for every edge at `x` (the start's and goal's edges included).
    fn edges(&self, x: usize, mut f: impl FnMut(usize, f64, Step)) {
        let n = self.roadmap.len();
        if x == n {
            for (i, (y, c)) in self.start_links.iter().enumerate() {
                f(*y as usize, *c, Step::Start(i));
            }
            if let Some(c) = self.direct {
                f(n + 1, c, Step::Direct);
            }
        } else if x < n {
            for &(y, e) in self.roadmap.neighbors(x) {
                f(y as usize, self.distance(x, y as usize), Step::Roadmap(e));
            }
            if let Some(&i) = self.goal_of.get(&(x as u32)) {
                f(n + 1, self.goal_links[i].1, Step::Goal(i));
            }
        }
        if let Some(list) = self.view_adj.get(&x) {
            for &(y, c, i) in list {
                f(y, c, Step::View(i));
            }
        }
        // the goal's own edges are never needed: the search stops there
    }

    fn unwind(&self, parent: &[(usize, Step)], cost: f64, expanded: usize) -> SearchResult {
        let mut nodes = vec![self.goal()];
        let mut steps = vec![parent[self.goal()].1];
        let mut x = self.goal();
        while parent[x].0 != NONE {
            x = parent[x].0;
            nodes.push(x);
            steps.push(parent[x].1);
        }
        nodes.reverse();
        steps.reverse();
        SearchResult {
            cost,
            nodes,
            steps,
            expanded,
        }
    }

    /// FINDPATH (Algorithm 4) as textbook A* with lazy, caller-memoised edge checks (module
    /// docs). `edge_ok(e)` is PRMCONSTRAINT on roadmap edge `e`; the start's and goal's edges were
    /// checked when they were made.
    pub fn astar(&self, edge_ok: &mut dyn FnMut(u32) -> bool) -> Option<SearchResult> {
        self.astar_filtered(&mut |_| true, edge_ok)
    }

    /// [`Self::astar`] with a node filter: a roadmap node for which `node_ok` is false is never
    /// entered (every edge into it would fail PRMCONSTRAINT at its last state anyway); the filter
    /// is called when a node is first reached and should be memoised by the caller. The start's,
    /// the goal's and the view nodes' edges were checked when they were made.
    pub fn astar_filtered(
        &self,
        node_ok: &mut dyn FnMut(usize) -> bool,
        edge_ok: &mut dyn FnMut(u32) -> bool,
    ) -> Option<SearchResult> {
        let total = self.len();
        let mut closed = vec![false; total];
        let mut parent = vec![(NONE, Step::Begin); total];
        let mut open = BinaryHeap::new();
        let s = self.start();
        open.push(Entry {
            f: self.heuristic(s),
            g: 0.0,
            node: s,
            parent: NONE,
            step: Step::Begin,
        });
        let mut expanded = 0;
        while let Some(e) = open.pop() {
            if closed[e.node] {
                continue;
            }
            if let Step::Roadmap(id) = e.step {
                if !edge_ok(id) {
                    continue;
                }
            }
            closed[e.node] = true;
            parent[e.node] = (e.parent, e.step);
            expanded += 1;
            if e.node == self.goal() {
                return Some(self.unwind(&parent, e.g, expanded));
            }
            let n = self.roadmap.len();
            self.edges(e.node, |y, c, step| {
                if !closed[y] && (y >= n || node_ok(y)) {
                    let g = e.g + c;
                    open.push(Entry {
                        f: g + self.heuristic(y),
                        g,
                        node: y,
                        parent: e.node,
                        step,
                    });
                }
            });
        }
        None
    }

    /// Dijkstra's algorithm with eager edge checks: every roadmap edge it relaxes is checked
    /// first. The reference for [`Self::astar`].
    pub fn dijkstra(&self, edge_ok: &mut dyn FnMut(u32) -> bool) -> Option<SearchResult> {
        let total = self.len();
        let mut dist = vec![f64::INFINITY; total];
        let mut done = vec![false; total];
        let mut parent = vec![(NONE, Step::Begin); total];
        let mut open = BinaryHeap::new();
        let s = self.start();
        dist[s] = 0.0;
        open.push(Entry {
            f: 0.0,
            g: 0.0,
            node: s,
            parent: NONE,
            step: Step::Begin,
        });
        let mut expanded = 0;
        while let Some(e) = open.pop() {
            if done[e.node] || e.g > dist[e.node] {
                continue;
            }
            done[e.node] = true;
            expanded += 1;
            if e.node == self.goal() {
                return Some(self.unwind(&parent, e.g, expanded));
            }
            let mut relax = Vec::new();
            self.edges(e.node, |y, c, step| relax.push((y, c, step)));
            for (y, c, step) in relax {
                if done[y] {
                    continue;
                }
                if let Step::Roadmap(id) = step {
                    if !edge_ok(id) {
                        continue;
                    }
                }
                let g = e.g + c;
                if g < dist[y] {
                    dist[y] = g;
                    parent[y] = (e.node, step);
                    open.push(Entry {
                        f: g,
                        g,
                        node: y,
                        parent: e.node,
                        step,
                    });
                }
            }
        }
        None
    }
}
