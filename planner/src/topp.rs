//! Time-optimal path parameterisation by reachability analysis (TOPP-RA: H. Pham and Q.-C. Pham,
//! "A new approach to time-optimal path parameterization based on reachability analysis",
//! IEEE T-RO 34(3), 2018). The thesis is silent on timing a path under joint limits.
//!
//! ## Convention
//! A path `q(s)` in `R^m` (m channels, the joints) is given on a grid `s_0 < .. < s_N` by its
//! derivatives `q'(s_i)` and `q''(s_i)`. With `x = sdot^2` and `u = sddot` (constant on each
//! grid interval, so `x_{i+1} = x_i + 2 (s_{i+1} - s_i) u_i`), each channel `j` must keep
//! - its speed: `|q_j' sdot| <= v_j`, i.e. `x_i <= v_j^2 / q_j'(s_i)^2`;
//! - its acceleration: `|q_j' u + q_j'' x| <= a_j`, at both ends of each interval: with
//!   `q'(s_i)`, `q''(s_i)`, `x_i` and with `q'(s_{i+1})`, `q''(s_{i+1})`, `x_{i+1}`, both
//!   under the interval's `u_i` (the paper's first-order interpolation scheme; collocation at the
//!   start alone let a joint whose `q_j'` crosses zero inside an interval reach 108 % of its
//!   limit on the dense check of the tests);
//!
//! and an optional cap `x_i <= x_max_i` (other speed limits, e.g. of the camera, converted to
//! `sdot^2`). The motion starts and ends at rest (`x_0 = x_N = 0`). `f64::INFINITY` is no limit.
//!
//! ## Method
//! For speed and acceleration bounds only, each step is closed-form: with `y = x_{i+1}`, each
//! end's acceleration bound of channel `j` on step `i` is `-r + k x <= y <= r + k x` (at `s_i`:
//! `r = 2 Delta_i a_j / |q_j'|`, `k = 1 - 2 Delta_i q_j'' / q_j'`; at `s_{i+1}` likewise with
//! `c = q_j' / (2 Delta_i) + q_j''`: `r = a_j / |c|`, `k = q_j' / (2 Delta_i c)`), or, when its
//! slope vanishes, a bound on `x` alone (`|q_j''| x <= a_j`). The backward pass computes the controllable sets `K_i = [0, h_i]`
//! (`K_N = {0}`): the `x` in `[0, x_max_i]` for which some `y` in `K_{i+1}` meets every channel,
//! the intersection of the half-lines `lower(x) <= upper(x)` over every pair of a lower and an
//! upper bound (rest, `x = 0`, is always controllable). The forward pass is greedy: from
//! `x_0 = 0`, each `x_{i+1}` is the largest `y` in `K_{i+1}` reachable from `x_i`; this is
//! time-optimal for the discretised problem (Pham & Pham, Theorem 1). The time of an interval is
//! `2 Delta_i / (sqrt(x_i) + sqrt(x_{i+1}))`.
//!
//! Errors, never panics: sizes, non-finite numbers, a grid that does not increase, a
//! non-positive limit, a grid of more than [`MAX_GRID`] points, a speed no limit bounds
//! ([`ToppError::Unbounded`]), or an interval the limits let the path not move through
//! ([`ToppError::Stalled`]). A single grid point (a path of zero length) is a profile of
//! duration 0.

/// Most grid points.
pub const MAX_GRID: usize = 2_000_000;
/// Most channels.
pub const MAX_CHANNELS: usize = 64;
/// A channel with `|q'| <= ZERO_SLOPE` bounds only `x` through its acceleration (`|q''| x <= a`).
const ZERO_SLOPE: f64 = 1e-9;

/// Why a path could not be parameterised.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ToppError {
    #[error("an empty grid: need at least one point")]
    Empty,
    #[error("a grid of {0} points: at most {MAX_GRID}")]
    TooLarge(usize),
    #[error("{0} channels: expected 1 to {MAX_CHANNELS}")]
    Channels(usize),
    #[error("{what} has {found} values, expected {expected}")]
    Size {
        what: &'static str,
        found: usize,
        expected: usize,
    },
    #[error("{what}[{index}] = {value} is not finite")]
    NotFinite {
        what: &'static str,
        index: usize,
        value: f64,
    },
    #[error("{what}[{index}] = {value}: a limit must be positive (infinity for none)")]
    BadLimit {
        what: &'static str,
        index: usize,
        value: f64,
    },
    #[error("the grid must increase strictly: s[{index}] = {value} after {prev}")]
    NotIncreasing { index: usize, value: f64, prev: f64 },
    #[error("no limit bounds the path speed at s[{index}] (q' = 0 there and no cap)")]
    Unbounded { index: usize },
    #[error("the limits allow no motion between s[{index}] and s[{}]", index + 1)]
    Stalled { index: usize },
}

/// The path on its grid: `s[i]`, and `dq`, `ddq` row-major (`dq[i * m + j]` is `q_j'(s_i)`).
#[derive(Debug, Clone, Copy)]
pub struct Path<'a> {
    pub s: &'a [f64],
    pub dq: &'a [f64],
    pub ddq: &'a [f64],
}

/// Limits per channel (`m` values each) and the optional cap on `sdot^2` per grid point.
#[derive(Debug, Clone, Copy)]
pub struct Limits<'a> {
    pub velocity: &'a [f64],
    pub acceleration: &'a [f64],
    pub x_max: Option<&'a [f64]>,
}

/// The time-optimal profile: per grid point `x = sdot^2` and the time, per interval `u = sddot`.
#[derive(Debug, Clone, PartialEq)]
pub struct Profile {
    pub s: Vec<f64>,
    pub x: Vec<f64>,
    pub u: Vec<f64>,
    pub t: Vec<f64>,
}

impl Profile {
    /// Total time (s).
    pub fn duration(&self) -> f64 {
        self.t.last().copied().unwrap_or(0.0)
    }

    fn interval_of(&self, s: f64) -> usize {
        self.s
            .partition_point(|v| *v <= s)
            .saturating_sub(1)
            .min(self.u.len().saturating_sub(1))
    }

    /// Time at which the path reaches `s` (clamped to the grid).
    pub fn time_at(&self, s: f64) -> f64 {
        if self.u.is_empty() || s <= self.s[0] {
            return 0.0;
        }
        if s >= *self.s.last().expect("non-empty") {
            return self.duration();
        }
        let i = self.interval_of(s);
        let ds = s - self.s[i];
        let x = (self.x[i] + 2.0 * self.u[i] * ds).max(0.0);
        let den = self.x[i].sqrt() + x.sqrt();
        if den > 0.0 {
            self.t[i] + (2.0 * ds / den).min(self.t[i + 1] - self.t[i])
        } else {
            self.t[i]
        }
    }

    /// `(s, sdot, sddot)` at time `t` (held at the ends).
    pub fn state_at(&self, t: f64) -> (f64, f64, f64) {
        if self.u.is_empty() || t <= 0.0 {
            return (self.s[0], 0.0, 0.0);
        }
        if t >= self.duration() {
            return (*self.s.last().expect("non-empty"), 0.0, 0.0);
        }
        let i = self
            .t
            .partition_point(|v| *v <= t)
            .saturating_sub(1)
            .min(self.u.len() - 1);
        let tau = t - self.t[i];
        let v0 = self.x[i].sqrt();
        let s = (self.s[i] + v0 * tau + 0.5 * self.u[i] * tau * tau).min(self.s[i + 1]);
        ((s), (v0 + self.u[i] * tau).max(0.0), self.u[i])
    }
}

/// Lower and upper bounds `y >= alpha + beta x`, `y <= gamma + delta x` of one step, and the
/// bound on `x` alone.
struct Step {
    lower: Vec<(f64, f64)>,
    upper: Vec<(f64, f64)>,
    x_max: f64,
}

fn step(path: &Path, limits: &Limits, m: usize, i: usize, x_max: f64) -> Step {
    let delta = path.s[i + 1] - path.s[i];
    let mut st = Step {
        lower: Vec::with_capacity(2 * m + 1),
        upper: Vec::with_capacity(2 * m + 1),
        x_max,
    };
    for j in 0..m {
        let acc = limits.acceleration[j];
        if !acc.is_finite() {
            continue;
        }
        // at s_i: |a (y - x) / (2 delta) + b x| <= acc
        let (a, b) = (path.dq[i * m + j], path.ddq[i * m + j]);
        if a.abs() <= ZERO_SLOPE {
            if b != 0.0 {
                st.x_max = st.x_max.min(acc / b.abs());
            }
        } else {
            let r = 2.0 * delta * acc / a.abs();
            let k = 1.0 - 2.0 * delta * b / a;
            st.lower.push((-r, k));
            st.upper.push((r, k));
        }
        // at s_{i+1}: |a' (y - x) / (2 delta) + b' y| <= acc, i.e. |c y - e x| <= acc
        let (a1, b1) = (path.dq[(i + 1) * m + j], path.ddq[(i + 1) * m + j]);
        let e = a1 / (2.0 * delta);
        let c = e + b1;
        if c.abs() <= ZERO_SLOPE / (2.0 * delta) {
            if e != 0.0 {
                st.x_max = st.x_max.min(acc / e.abs());
            }
        } else {
            let (r, k) = (acc / c.abs(), e / c);
            st.lower.push((-r, k));
            st.upper.push((r, k));
        }
    }
    st
}

/// Largest `x` in `[0, x_max]` with some `y` in `[0, hi]` meeting every bound (0 if only rest).
fn controllable(st: &Step, hi: f64) -> f64 {
    let mut top = st.x_max;
    let lower = st.lower.iter().copied().chain([(0.0, 0.0)]);
    for (alpha, beta) in lower {
        for &(gamma, d) in st.upper.iter().chain([&(hi, 0.0)]) {
            // alpha + beta x <= gamma + d x
            let c = beta - d;
            if c > 0.0 {
                top = top.min((gamma - alpha) / c);
            }
        }
    }
    top.max(0.0)
}

fn x_bound(path: &Path, limits: &Limits, m: usize, i: usize) -> f64 {
    let mut x = limits.x_max.map_or(f64::INFINITY, |c| c[i]);
    for j in 0..m {
        let a = path.dq[i * m + j].abs();
        if a > ZERO_SLOPE {
            x = x.min((limits.velocity[j] / a).powi(2));
        }
    }
    x
}

fn validate(path: &Path, limits: &Limits) -> Result<usize, ToppError> {
    let n = path.s.len();
    if n == 0 {
        return Err(ToppError::Empty);
    }
    if n > MAX_GRID {
        return Err(ToppError::TooLarge(n));
    }
    let m = limits.velocity.len();
    if !(1..=MAX_CHANNELS).contains(&m) {
        return Err(ToppError::Channels(m));
    }
    let sizes = [
        ("acceleration", limits.acceleration.len(), m),
        ("dq", path.dq.len(), n * m),
        ("ddq", path.ddq.len(), n * m),
        ("x_max", limits.x_max.map_or(n, <[f64]>::len), n),
    ];
    for (what, found, expected) in sizes {
        if found != expected {
            return Err(ToppError::Size {
                what,
                found,
                expected,
            });
        }
    }
    let finite: [(&'static str, &[f64]); 3] = [("s", path.s), ("dq", path.dq), ("ddq", path.ddq)];
    for (what, v) in finite {
        if let Some((index, value)) = v.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(ToppError::NotFinite {
                what,
                index,
                value: *value,
            });
        }
    }
    let limited: [(&'static str, &[f64]); 3] = [
        ("velocity", limits.velocity),
        ("acceleration", limits.acceleration),
        ("x_max", limits.x_max.unwrap_or(&[])),
    ];
    for (what, v) in limited {
        if let Some((index, value)) = v.iter().enumerate().find(|(_, v)| !(**v > 0.0)) {
            return Err(ToppError::BadLimit {
                what,
                index,
                value: *value,
            });
        }
    }
    if let Some(index) = (1..n).find(|&i| !(path.s[i] > path.s[i - 1])) {
        return Err(ToppError::NotIncreasing {
            index,
            value: path.s[index],
            prev: path.s[index - 1],
        });
    }
    Ok(m)
}

/// The time-optimal profile of `path` under `limits` (module docs).
pub fn parameterize(path: &Path, limits: &Limits) -> Result<Profile, ToppError> {
    let m = validate(path, limits)?;
    let n = path.s.len();
    if n == 1 {
        return Ok(Profile {
            s: path.s.to_vec(),
            x: vec![0.0],
            u: Vec::new(),
            t: vec![0.0],
        });
    }
    let steps: Vec<Step> = (0..n - 1)
        .map(|i| step(path, limits, m, i, x_bound(path, limits, m, i)))
        .collect();
    // backward: K_i = [0, h_i]
    let mut h = vec![0.0; n];
    for i in (0..n - 1).rev() {
        h[i] = controllable(&steps[i], h[i + 1]);
    }
    // forward: the largest reachable controllable y
    let mut x = vec![0.0; n];
    for i in 0..n - 1 {
        let st = &steps[i];
        let mut y = h[i + 1];
        for &(gamma, d) in &st.upper {
            y = y.min(gamma + d * x[i]);
        }
        x[i + 1] = y.max(0.0);
        if !x[i + 1].is_finite() {
            return Err(ToppError::Unbounded { index: i + 1 });
        }
    }
    let mut u = Vec::with_capacity(n - 1);
    let mut t = vec![0.0; n];
    for i in 0..n - 1 {
        let delta = path.s[i + 1] - path.s[i];
        u.push((x[i + 1] - x[i]) / (2.0 * delta));
        let den = x[i].sqrt() + x[i + 1].sqrt();
        if !(den > 0.0) {
            return Err(ToppError::Stalled { index: i });
        }
        t[i + 1] = t[i] + 2.0 * delta / den;
    }
    Ok(Profile {
        s: path.s.to_vec(),
        x,
        u,
        t,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Does step `i` from `xa` to `xb` meet the discretised constraints (module docs) within
    /// `tol` (relative)?
    fn step_ok(path: &Path, limits: &Limits, i: usize, xa: f64, xb: f64, tol: f64) -> bool {
        let m = limits.velocity.len();
        let u = (xb - xa) / (2.0 * (path.s[i + 1] - path.s[i]));
        let cap = limits.x_max.map_or(f64::INFINITY, |c| c[i]);
        let within = |v: f64, lim: f64| v.abs() <= lim * (1.0 + tol) + 1e-12;
        within(xa, cap)
            && (0..m).all(|j| {
                let (a, b) = (path.dq[i * m + j], path.ddq[i * m + j]);
                let (a1, b1) = (path.dq[(i + 1) * m + j], path.ddq[(i + 1) * m + j]);
                within(a * xa.sqrt(), limits.velocity[j])
                    && within(a * u + b * xa, limits.acceleration[j])
                    && within(a1 * u + b1 * xb, limits.acceleration[j])
            })
    }

    fn feasible(path: &Path, limits: &Limits, x: &[f64], tol: f64) -> bool {
        let n = path.s.len();
        x[0] == 0.0
            && x[n - 1] == 0.0
            && (0..n - 1).all(|i| step_ok(path, limits, i, x[i], x[i + 1], tol))
    }

    /// Brute force: the fastest sequence of `x` on `levels` equal steps up to `top`, by dynamic
    /// programming over every pair of levels.
    fn brute_force(path: &Path, limits: &Limits, top: f64, levels: usize) -> f64 {
        let n = path.s.len();
        let lv: Vec<f64> = (0..=levels)
            .map(|k| top * k as f64 / levels as f64)
            .collect();
        let mut best = vec![f64::INFINITY; lv.len()];
        best[0] = 0.0;
        for i in 0..n - 1 {
            let delta = path.s[i + 1] - path.s[i];
            let mut next = vec![f64::INFINITY; lv.len()];
            for (a_idx, &xa) in lv.iter().enumerate() {
                if !best[a_idx].is_finite() {
                    continue;
                }
                for (b_idx, &xb) in lv.iter().enumerate() {
                    if i == n - 2 && b_idx != 0 {
                        continue;
                    }
                    let ok = step_ok(path, limits, i, xa, xb, 0.0);
                    let den = xa.sqrt() + xb.sqrt();
                    if ok && den > 0.0 {
                        let c = best[a_idx] + 2.0 * delta / den;
                        if c < next[b_idx] {
                            next[b_idx] = c;
                        }
                    }
                }
            }
            best = next;
        }
        best[0]
    }

    /// A smooth curve in `m` joints: `q_j(s) = c_j sin(w_j s + p_j) + l_j s`.
    fn curve(m: usize, n: usize, length: f64, seed: u64) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
        let mut r = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        let mut rnd = || {
            r = r
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (r >> 11) as f64 / (1u64 << 53) as f64
        };
        let coef: Vec<[f64; 4]> = (0..m)
            .map(|_| [0.5 * rnd(), 1.0 + 3.0 * rnd(), 6.0 * rnd(), rnd() - 0.5])
            .collect();
        let s: Vec<f64> = (0..n).map(|i| length * i as f64 / (n - 1) as f64).collect();
        let mut dq = Vec::new();
        let mut ddq = Vec::new();
        for &si in &s {
            for [c, w, p, l] in &coef {
                dq.push(c * w * (w * si + p).cos() + l);
                ddq.push(-c * w * w * (w * si + p).sin());
            }
        }
        (s, dq, ddq)
    }

    #[test]
    fn the_profile_is_as_fast_as_a_brute_force_search_on_small_grids() {
        for (seed, m, n) in [
            (1, 1, 4),
            (2, 1, 6),
            (3, 2, 5),
            (4, 2, 6),
            (5, 2, 6),
            (6, 1, 5),
        ] {
            let (s, dq, ddq) = curve(m, n, 1.0, seed);
            let path = Path {
                s: &s,
                dq: &dq,
                ddq: &ddq,
            };
            let v = vec![1.0; m];
            let a = vec![2.0; m];
            let cap: Vec<f64> = (0..n).map(|i| 0.6 + 0.1 * i as f64).collect();
            let limits = Limits {
                velocity: &v,
                acceleration: &a,
                x_max: Some(&cap),
            };
            let p = parameterize(&path, &limits).unwrap();
            assert!(feasible(&path, &limits, &p.x, 1e-9), "{seed}: {:?}", p.x);
            let top = p.x.iter().fold(0.0f64, |a, b| a.max(*b)) * 1.5 + 1e-3;
            let brute = brute_force(&path, &limits, top, 1500);
            eprintln!(
                "seed {seed}: topp {} s, brute force {brute} s",
                p.duration()
            );
            // optimal: no feasible level sequence is faster, and the finest one comes close
            assert!(
                p.duration() <= brute + 1e-9,
                "{seed}: {} > {brute}",
                p.duration()
            );
            assert!(
                brute <= p.duration() * 1.02,
                "{seed}: {brute} vs {}",
                p.duration()
            );
        }
    }

    /// The profile under speed and acceleration limits alone.
    fn solve(s: &[f64], dq: &[f64], ddq: &[f64], v: &[f64], a: &[f64]) -> Profile {
        let limits = Limits {
            velocity: v,
            acceleration: a,
            x_max: None,
        };
        parameterize(&Path { s, dq, ddq }, &limits).unwrap()
    }

    fn straight_line(length: f64, d: &[f64], n: usize) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
        let s: Vec<f64> = (0..n).map(|i| length * i as f64 / (n - 1) as f64).collect();
        let dq: Vec<f64> = s.iter().flat_map(|_| d.iter().copied()).collect();
        (s, dq.clone(), vec![0.0; dq.len()])
    }

    #[test]
    fn a_straight_line_takes_the_bang_bang_time() {
        // d = (0.5, -2): sdot <= min(v_j / |d_j|), sddot <= min(a_j / |d_j|)
        let d = [0.5, -2.0];
        let (v, a) = ([1.0, 3.0], [4.0, 2.0]);
        let (vs, as_) = (2.0f64.min(1.5), 8.0f64.min(1.0));
        for length in [0.3, 1.0, 4.0] {
            let (s, dq, ddq) = straight_line(length, &d, 2001);
            let p = solve(&s, &dq, &ddq, &v, &a);
            let exact = if length >= vs * vs / as_ {
                length / vs + vs / as_
            } else {
                2.0 * (length / as_).sqrt()
            };
            eprintln!("length {length}: {} s, bang-bang {exact} s", p.duration());
            assert!(
                (p.duration() - exact).abs() <= 2e-3 * exact,
                "{}",
                p.duration()
            );
            // a trapezoid at a lower acceleration is slower
            let slow = if length >= vs * vs / (0.9 * as_) {
                length / vs + vs / (0.9 * as_)
            } else {
                2.0 * (length / (0.9 * as_)).sqrt()
            };
            assert!(p.duration() < slow);
        }
    }

    #[test]
    fn a_curve_stays_within_its_limits_on_a_dense_check() {
        // q(s) = (0.4 sin(3 s), 0.3 cos(2 s) + 0.5 s): sampled every 0.1 ms by the profile
        let q = |s: f64| [0.4 * (3.0 * s).sin(), 0.3 * (2.0 * s).cos() + 0.5 * s];
        let n = 3001;
        let length = 2.0;
        let s: Vec<f64> = (0..n).map(|i| length * i as f64 / (n - 1) as f64).collect();
        let mut dq = Vec::new();
        let mut ddq = Vec::new();
        for &si in &s {
            dq.extend([1.2 * (3.0 * si).cos(), -0.6 * (2.0 * si).sin() + 0.5]);
            ddq.extend([-3.6 * (3.0 * si).sin(), -1.2 * (2.0 * si).cos()]);
        }
        let (v, a) = ([0.8, 0.5], [3.0, 1.0]);
        let p = solve(&s, &dq, &ddq, &v, &a);
        let dt = 1e-4;
        let steps = (p.duration() / dt).ceil() as usize;
        let qs: Vec<[f64; 2]> = (0..=steps)
            .map(|k| q(p.state_at(k as f64 * dt).0))
            .collect();
        let (mut worst_v, mut worst_a) = (0.0f64, 0.0f64);
        for k in 1..steps {
            for j in 0..2 {
                let vel = (qs[k + 1][j] - qs[k - 1][j]) / (2.0 * dt);
                let acc = (qs[k + 1][j] - 2.0 * qs[k][j] + qs[k - 1][j]) / (dt * dt);
                worst_v = worst_v.max(vel.abs() / v[j]);
                worst_a = worst_a.max(acc.abs() / a[j]);
            }
        }
        eprintln!(
            "{} s: peak speed {worst_v:.4}, peak acceleration {worst_a:.4} of the limits",
            p.duration()
        );
        assert!(worst_v <= 1.005, "{worst_v}");
        assert!(worst_a <= 1.005, "{worst_a}");
        // it uses them: some joint reaches 95 % of a limit
        assert!(worst_v.max(worst_a) > 0.95);
        // at rest at both ends
        assert_eq!(p.state_at(0.0).1, 0.0);
        assert_eq!(p.x[n - 1], 0.0);
        assert!(p.state_at(p.duration() - 1e-6).1 < 1e-3);
        assert_eq!(p.state_at(p.duration()).0, length);
    }

    #[test]
    fn degenerate_paths_are_errors_or_trivial_not_panics() {
        let v = [1.0];
        let a = [1.0];
        let limits = Limits {
            velocity: &v,
            acceleration: &a,
            x_max: None,
        };
        // zero length: one point, duration 0
        let p = parameterize(
            &Path {
                s: &[0.5],
                dq: &[0.0],
                ddq: &[0.0],
            },
            &limits,
        )
        .unwrap();
        assert_eq!(p.duration(), 0.0);
        assert_eq!(p.state_at(1.0), (0.5, 0.0, 0.0));
        let path = |s: &'static [f64], dq: &'static [f64]| Path {
            s,
            dq,
            ddq: &[0.0, 0.0, 0.0][..dq.len()],
        };
        assert_eq!(
            parameterize(&path(&[], &[]), &limits).unwrap_err(),
            ToppError::Empty
        );
        // q' = 0 at an interior point: bounded by its neighbours, moves through
        let p = parameterize(&path(&[0.0, 1.0, 2.0], &[1.0, 0.0, 1.0]), &limits).unwrap();
        assert!(p.duration().is_finite() && p.duration() > 0.0);
        // nothing moves anywhere and no cap: unbounded speed
        assert_eq!(
            parameterize(&path(&[0.0, 1.0, 2.0], &[0.0, 0.0, 0.0]), &limits).unwrap_err(),
            ToppError::Unbounded { index: 1 }
        );
        assert!(matches!(
            parameterize(&path(&[0.0, 0.0, 2.0], &[1.0, 1.0, 1.0]), &limits),
            Err(ToppError::NotIncreasing { index: 1, .. })
        ));
        assert!(matches!(
            parameterize(&path(&[0.0, f64::NAN, 2.0], &[1.0, 1.0, 1.0]), &limits),
            Err(ToppError::NotFinite { what: "s", .. })
        ));
        assert!(matches!(
            parameterize(&path(&[0.0, 1.0], &[1.0, 1.0, 1.0]), &limits),
            Err(ToppError::Size { what: "dq", .. })
        ));
        let zero = [0.0];
        let bad = Limits {
            acceleration: &zero,
            ..limits
        };
        assert!(matches!(
            parameterize(&path(&[0.0, 1.0], &[1.0, 1.0]), &bad),
            Err(ToppError::BadLimit {
                what: "acceleration",
                ..
            })
        ));
        // a speed cap of zero inside the path: it cannot move
        let cap = [1.0, 0.0, 1.0];
        let capped = Limits {
            x_max: Some(&cap),
            ..limits
        };
        assert!(matches!(
            parameterize(&path(&[0.0, 1.0, 2.0], &[1.0, 1.0, 1.0]), &capped),
            Err(ToppError::BadLimit { what: "x_max", .. })
        ));
    }
}
