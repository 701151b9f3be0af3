//! A lazy route through a fixed set of states (Lazy PRM, Bohlin and Kavraki 2000; not in the
//! thesis).
//!
//! Each state is linked to its `k` nearest within `radius` (the weighted C-space metric,
//! Eq. 3.16) without any check. Dijkstra finds the shortest route from `start` to `goal` on those
//! links (cost: the same metric). Only the route's unchecked links are then checked, in parallel,
//! by the caller's motion validator `edge`. A link that fails is removed and the search runs
//! again, at most `max_rounds` times, or until `stop()` says the caller's budget is spent. Every
//! check is memoised, so a link is checked at most once.
//!
//! The module knows nothing of the constraints, the roadmap or the view sampler: the caller
//! gives valid states and the validator, and gets back the route's checked links in travel order.

use model::{se3, Vec5};
use rayon::prelude::*;
use std::cmp::Ordering;
use std::collections::{BinaryHeap, HashMap};

/// A checked link `(a, b, p)`: `p` the validator's answer for the motion from state `a` to `b`.
pub type Link<P> = (usize, usize, P);

/// What a [`RouteSearch::find`] call did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RouteStats {
    /// Dijkstra searches run.
    pub rounds: usize,
    /// Links handed to the validator.
    pub links_checked: usize,
    /// ... of which failed.
    pub links_failed: usize,
}

/// Dijkstra's open-set entry, least cost first.
#[derive(Debug, Clone, Copy)]
struct Open {
    cost: f64,
    node: usize,
}

impl PartialEq for Open {
    fn eq(&self, o: &Self) -> bool {
        self.cmp(o) == Ordering::Equal
    }
}
impl Eq for Open {}
impl PartialOrd for Open {
    fn partial_cmp(&self, o: &Self) -> Option<Ordering> {
        Some(self.cmp(o))
    }
}
impl Ord for Open {
    fn cmp(&self, o: &Self) -> Ordering {
        o.cost.total_cmp(&self.cost).then(o.node.cmp(&self.node))
    }
}

/// The route search's settings (module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RouteSearch {
    /// Weights of the C-space metric (Eq. 3.16).
    pub weights: Vec5,
    /// Links per state: its nearest ...
    pub k: usize,
    /// ... within this (weighted rad).
    pub radius: f64,
    /// Dijkstra searches at most.
    pub max_rounds: usize,
}

impl RouteSearch {
    /// The route from `states[ends.0]` to `states[ends.1]` (module docs) as its links `(a, b, p)`
    /// in travel order, `p` the validator's answer for the motion from `states[a]` to
    /// `states[b]`: the direction the link was checked in, which may be against travel. `None`
    /// when no route of checked links joins them within the rounds or the budget.
    pub fn find<P: Send>(
        &self,
        states: &[Vec5],
        ends: (usize, usize),
        edge: impl Fn(&Vec5, &Vec5) -> Option<P> + Sync,
        stop: impl Fn() -> bool,
        stats: &mut RouteStats,
    ) -> Option<Vec<Link<P>>> {
        let (w, k, radius, max_rounds) = (&self.weights, self.k, self.radius, self.max_rounds);
        let (start, goal) = ends;
        let n = states.len();
        if start >= n || goal >= n || start == goal {
            return None;
        }
        let adj = links(states, w, k, radius);
        let key = |a: usize, b: usize| (a.min(b), a.max(b));
        // the validator's answers: `None` for a link that failed
        let mut memo: HashMap<(usize, usize), Option<Link<P>>> = HashMap::new();
        for _ in 0..max_rounds {
            if stop() {
                return None;
            }
            stats.rounds += 1;
            let route = shortest(states, &adj, w, start, goal, |a, b| {
                !matches!(memo.get(&key(a, b)), Some(None))
            })?;
            let unchecked: Vec<(usize, usize)> = route
                .windows(2)
                .map(|p| (p[0], p[1]))
                .filter(|&(a, b)| !memo.contains_key(&key(a, b)))
                .collect();
            let answers: Vec<Option<P>> = unchecked
                .par_iter()
                .map(|&(a, b)| edge(&states[a], &states[b]))
                .collect();
            stats.links_checked += unchecked.len();
            let mut all_ok = true;
            for ((a, b), p) in unchecked.into_iter().zip(answers) {
                all_ok &= p.is_some();
                stats.links_failed += usize::from(p.is_none());
                memo.insert(key(a, b), p.map(|p| (a, b, p)));
            }
            if all_ok {
                return Some(
                    route
                        .windows(2)
                        .map(|p| {
                            memo.remove(&key(p[0], p[1]))
                                .flatten()
                                .expect("every link of the route was checked")
                        })
                        .collect(),
                );
            }
        }
        None
    }
}

/// Each state's links: its `k` nearest within `radius` and those it is among the `k` nearest of
/// ([`crate::roadmap::neighbor_pairs`], the roadmap's own candidate edges).
fn links(states: &[Vec5], w: &Vec5, k: usize, radius: f64) -> Vec<Vec<usize>> {
    let mut adj = vec![Vec::new(); states.len()];
    for [a, b] in crate::roadmap::neighbor_pairs(states, &(*w).into(), k, radius) {
        adj[a as usize].push(b as usize);
        adj[b as usize].push(a as usize);
    }
    adj
}

/// Dijkstra from `start` to `goal` over the links that `open(a, b)` allows; the route's states.
fn shortest(
    states: &[Vec5],
    adj: &[Vec<usize>],
    w: &Vec5,
    start: usize,
    goal: usize,
    open: impl Fn(usize, usize) -> bool,
) -> Option<Vec<usize>> {
    let n = states.len();
    let mut dist = vec![f64::INFINITY; n];
    let mut prev = vec![usize::MAX; n];
    let mut heap = BinaryHeap::new();
    dist[start] = 0.0;
    heap.push(Open {
        cost: 0.0,
        node: start,
    });
    while let Some(Open { cost, node }) = heap.pop() {
        if node == goal {
            let mut route = vec![goal];
            while let Some(&p) = route
                .last()
                .map(|&x| &prev[x])
                .filter(|&&p| p != usize::MAX)
            {
                route.push(p);
            }
            route.reverse();
            return Some(route);
        }
        if cost > dist[node] {
            continue;
        }
        for &y in &adj[node] {
            if !open(node, y) {
                continue;
            }
            let c = cost + se3::cspace_distance(&states[node], &states[y], w);
            if c < dist[y] {
                dist[y] = c;
                prev[y] = node;
                heap.push(Open { cost: c, node: y });
            }
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::{AtomicUsize, Ordering as AtomicOrdering};

    /// States on a 21 x 21 grid in the first two joints (the others 0), step 0.05.
    fn grid() -> Vec<Vec5> {
        (0..21 * 21)
            .map(|i| {
                Vec5::new(
                    (i % 21) as f64 * 0.05,
                    (i / 21) as f64 * 0.05,
                    0.0,
                    0.0,
                    0.0,
                )
            })
            .collect()
    }

    /// Index of the grid state at `(x, y)` (grid steps).
    fn at(x: usize, y: usize) -> usize {
        y * 21 + x
    }

    /// The grid's neighbours and diagonals, at most `max_rounds` searches.
    fn search(max_rounds: usize) -> RouteSearch {
        RouteSearch {
            weights: Vec5::repeat(1.0),
            k: 8,
            radius: 0.08,
            max_rounds,
        }
    }

    /// A motion crosses the wall `q0 = 0.525`, below `q1 = top`.
    fn through_wall(a: &Vec5, b: &Vec5, top: f64) -> bool {
        let (lo, hi) = (a[0].min(b[0]), a[0].max(b[0]));
        lo < 0.525 && hi > 0.525 && a[1].min(b[1]) < top - 1e-9
    }

    #[test]
    fn the_route_goes_round_a_wall_and_checks_only_the_links_it_tries() {
        let states = grid();
        let calls = AtomicUsize::new(0);
        let mut stats = RouteStats::default();
        let edge = |a: &Vec5, b: &Vec5| {
            calls.fetch_add(1, AtomicOrdering::Relaxed);
            (!through_wall(a, b, 0.8)).then_some((*a, *b))
        };
        let route = search(1000)
            .find(&states, (at(0, 0), at(20, 0)), edge, || false, &mut stats)
            .expect("a route round the wall");
        // it joins the ends link by link, each link as it was checked
        let mut x = at(0, 0);
        for (a, b, (pa, pb)) in &route {
            assert_eq!((states[*a], states[*b]), (*pa, *pb));
            assert!(!through_wall(pa, pb, 0.8));
            assert!(*a == x || *b == x, "the links follow each other");
            x = if *a == x { *b } else { *a };
        }
        assert_eq!(x, at(20, 0));
        // it climbed over the wall's top
        assert!(route.iter().any(|(a, _, _)| states[*a][1] >= 0.8 - 1e-9));
        // lazily: fewer links checked than there are states (the graph has about 4 per state)
        let checked = calls.load(AtomicOrdering::Relaxed);
        assert_eq!(checked, stats.links_checked);
        assert!(
            stats.links_failed > 0 && checked < states.len(),
            "{stats:?}"
        );
    }

    #[test]
    fn no_route_is_found_through_a_closed_wall_within_the_rounds_or_the_budget() {
        let states = grid();
        let closed = |a: &Vec5, b: &Vec5| (!through_wall(a, b, f64::INFINITY)).then_some(());
        let ends = (at(0, 0), at(20, 0));
        let mut stats = RouteStats::default();
        assert!(search(5)
            .find(&states, ends, closed, || false, &mut stats)
            .is_none());
        assert_eq!(stats.rounds, 5);
        // a spent budget stops it before any search
        let mut stats = RouteStats::default();
        assert!(search(5)
            .find(&states, ends, closed, || true, &mut stats)
            .is_none());
        assert_eq!(stats, RouteStats::default());
        // an end outside the states
        let out = (0, states.len());
        assert!(search(5)
            .find(&states, out, closed, || false, &mut stats)
            .is_none());
        // with the wall open, 5 rounds are enough: the cap, not the graph, stopped the search
        let open = |_: &Vec5, _: &Vec5| Some(());
        let r = search(5).find(&states, ends, open, || false, &mut stats);
        assert_eq!(r.map(|l| l.len()), Some(20));
    }
}
