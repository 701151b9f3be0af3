//! Interpolating cubic splines of vector samples on shared knots (thesis Sec. 3.7, Eq. 3.23/3.24).
//!
//! On segment `i`, `t_i <= t <= t_{i+1}`, every component is its own cubic in the local time
//! `x = t - t_i`:
//!
//! ```text
//! s(t) = A_i x^3 + B_i x^2 + C_i x + D_i        // Eq. 3.23 / 3.24, corrected
//! ```
//!
//! `A_i..D_i` are the diagonals of the thesis's diagonal coefficient matrices, stored as vectors.
//! The thesis prints `A t^3 + B t^2 + C t + D t`; the trailing `t` is a typo and the polynomial is
//! in `t - t_i` (NOTES.md).
//!
//! The spline interpolates the samples and is C2 at every interior knot. Two end conditions:
//! - [`EndCondition::NotAKnot`] (the thesis's choice): the third derivative is also continuous at
//!   the second and the second-to-last knot. With 2 samples it is the straight line, with 3 the
//!   parabola through them. It reproduces any cubic polynomial exactly.
//! - [`EndCondition::Clamped`]: zero first derivative at both ends. With 2 samples it is the
//!   smoothstep `p0 + (p1 - p0)(3 s^2 - 2 s^3)`.
//!
//! The solve is O(K) in time and memory: the second derivatives at the knots follow from a
//! tridiagonal system (for not-a-knot the first and last rows are eliminated into their
//! neighbours, which keeps it tridiagonal and diagonally dominant). The system depends only on the
//! knots, so it is factored once and solved for each dimension.
//!
//! Outside `[t_start, t_end]` the spline holds its end value and all derivatives are zero: the
//! reference is at rest before it starts and after it ends. (With not-a-knot the end velocity is
//! in general not zero, so the derivative jumps there; use [`EndCondition::Clamped`] for a
//! reference that starts and stops smoothly.)

use crate::error::ModelError;

/// Boundary condition at both ends of the spline.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum EndCondition {
    /// Third derivative continuous at the second and the second-to-last knot (thesis Sec. 3.7).
    #[default]
    NotAKnot,
    /// Zero first derivative at both ends.
    Clamped,
}

/// One cubic piece on `[t0, t1]`: component `j` is `a[j] x^3 + b[j] x^2 + c[j] x + d[j]` with
/// `x = t - t0` (Eq. 3.23/3.24, corrected). Also the stored form in the reference file.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Segment {
    /// Start time of the piece (s).
    pub t0: f64,
    /// End time of the piece (s), the next piece's `t0`.
    pub t1: f64,
    /// Cubic coefficients (per s^3).
    pub a: Vec<f64>,
    /// Quadratic coefficients (per s^2).
    pub b: Vec<f64>,
    /// Linear coefficients, the velocity at `t0` (per s).
    pub c: Vec<f64>,
    /// Constant coefficients, the value at `t0`.
    pub d: Vec<f64>,
}

/// A piecewise-cubic curve in `R^dim` over `[t_start, t_end]`, built by [`CubicSpline::interpolate`]
/// or rebuilt from stored coefficients by [`CubicSpline::from_segments`].
#[derive(Debug, Clone, PartialEq)]
pub struct CubicSpline {
    segments: Vec<Segment>,
    /// `segments[i].t0` for every i, then the last `t1`: contiguous for the binary search.
    knots: Vec<f64>,
    dim: usize,
}

fn err(msg: String) -> ModelError {
    ModelError::Spline(msg)
}

impl CubicSpline {
    /// Interpolates `samples[i]` at times `t[i]` with the given end condition.
    ///
    /// Requires at least 2 samples, as many knots as samples, finite and strictly increasing
    /// knots, and finite samples of one common non-zero dimension; otherwise returns
    /// [`ModelError::Spline`] naming the offending index and value.
    pub fn interpolate(
        t: &[f64],
        samples: &[Vec<f64>],
        end: EndCondition,
    ) -> Result<Self, ModelError> {
        let k = t.len();
        if samples.len() != k {
            return Err(err(format!(
                "{k} knots but {} samples; need one knot per sample",
                samples.len()
            )));
        }
        if k < 2 {
            return Err(err(format!("need at least 2 samples, got {k}")));
        }
        if let Some((i, ti)) = t.iter().enumerate().find(|(_, ti)| !ti.is_finite()) {
            return Err(err(format!("knot t[{i}] = {ti} is not finite")));
        }
        if let Some(i) = (1..k).find(|&i| t[i] <= t[i - 1]) {
            return Err(err(format!(
                "knots must be strictly increasing: t[{i}] = {} is not greater than t[{}] = {}",
                t[i],
                i - 1,
                t[i - 1]
            )));
        }
        let dim = samples[0].len();
        if dim == 0 {
            return Err(err("samples have dimension 0".into()));
        }
        for (i, s) in samples.iter().enumerate() {
            if s.len() != dim {
                return Err(err(format!(
                    "sample {i} has dimension {} but sample 0 has {dim}",
                    s.len()
                )));
            }
            if let Some((j, v)) = s.iter().enumerate().find(|(_, v)| !v.is_finite()) {
                return Err(err(format!("sample {i} component {j} = {v} is not finite")));
            }
        }
        let h: Vec<f64> = t.windows(2).map(|w| w[1] - w[0]).collect();
        if let Some((i, hi)) = h.iter().enumerate().find(|(_, hi)| !hi.is_finite()) {
            return Err(err(format!(
                "knot interval t[{}] - t[{i}] = {hi} overflows",
                i + 1
            )));
        }

        let moments = Moments::new(&h, end);
        let mut segments: Vec<Segment> = t
            .windows(2)
            .map(|w| Segment {
                t0: w[0],
                t1: w[1],
                a: vec![0.0; dim],
                b: vec![0.0; dim],
                c: vec![0.0; dim],
                d: vec![0.0; dim],
            })
            .collect();
        let mut y = vec![0.0; k];
        let mut delta = vec![0.0; k - 1];
        let mut m = vec![0.0; k];
        for j in 0..dim {
            for (yi, s) in y.iter_mut().zip(samples) {
                *yi = s[j];
            }
            for ((di, w), hi) in delta.iter_mut().zip(y.windows(2)).zip(&h) {
                *di = (w[1] - w[0]) / hi;
            }
            moments.solve(&h, &delta, &mut m);
            // Segment coefficients from the knot values y and second derivatives M.
            for (i, seg) in segments.iter_mut().enumerate() {
                let (hi, mi, mn) = (h[i], m[i], m[i + 1]);
                seg.a[j] = (mn - mi) / (6.0 * hi);
                seg.b[j] = 0.5 * mi;
                seg.c[j] = delta[i] - hi * (2.0 * mi + mn) / 6.0;
                seg.d[j] = y[i];
            }
        }
        if let Some(i) = segments.iter().position(|s| !coefficients_finite(s)) {
            return Err(err(format!(
                "coefficients of segment {i} on [{}, {}] are not finite (knots too close for the \
                 data's scale)",
                segments[i].t0, segments[i].t1
            )));
        }
        Ok(Self::from_valid(segments, dim))
    }

    /// Rebuilds a spline from stored segments (IPC, files).
    ///
    /// Checks that there is at least one segment, that every segment has finite `t0 < t1` and
    /// `t1` equal (exactly) to the next `t0`, and that all coefficient vectors are finite and of
    /// one common non-zero dimension. It does not check value continuity between segments.
    pub fn from_segments(segments: Vec<Segment>) -> Result<Self, ModelError> {
        let Some(first) = segments.first() else {
            return Err(err("no segments".into()));
        };
        let dim = first.a.len();
        if dim == 0 {
            return Err(err("segment 0 has dimension 0".into()));
        }
        for (i, s) in segments.iter().enumerate() {
            if !(s.t0.is_finite() && s.t1.is_finite() && s.t0 < s.t1) {
                return Err(err(format!(
                    "segment {i} has t0 = {}, t1 = {}; need finite t0 < t1",
                    s.t0, s.t1
                )));
            }
            for (name, v) in [("a", &s.a), ("b", &s.b), ("c", &s.c), ("d", &s.d)] {
                if v.len() != dim {
                    return Err(err(format!(
                        "segment {i} coefficient {name} has dimension {} but segment 0 has {dim}",
                        v.len()
                    )));
                }
                if let Some((j, x)) = v.iter().enumerate().find(|(_, x)| !x.is_finite()) {
                    return Err(err(format!(
                        "segment {i} coefficient {name}[{j}] = {x} is not finite"
                    )));
                }
            }
            if i > 0 && segments[i - 1].t1 != s.t0 {
                return Err(err(format!(
                    "segment {} ends at t1 = {} but segment {i} starts at t0 = {}",
                    i - 1,
                    segments[i - 1].t1,
                    s.t0
                )));
            }
        }
        Ok(Self::from_valid(segments, dim))
    }

    fn from_valid(segments: Vec<Segment>, dim: usize) -> Self {
        let mut knots: Vec<f64> = segments.iter().map(|s| s.t0).collect();
        knots.push(segments[segments.len() - 1].t1);
        Self {
            segments,
            knots,
            dim,
        }
    }

    /// Dimension of the values.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// First knot (s).
    pub fn t_start(&self) -> f64 {
        self.knots[0]
    }

    /// Last knot (s).
    pub fn t_end(&self) -> f64 {
        self.knots[self.knots.len() - 1]
    }

    /// The pieces, in time order.
    pub fn segments(&self) -> &[Segment] {
        &self.segments
    }

    /// The knots `t_0 < ... < t_{K-1}` (K = number of segments + 1).
    pub fn knots(&self) -> &[f64] {
        &self.knots
    }

    /// Index of the segment that evaluates `t` (binary search, O(log K)): the `i` with
    /// `t_i <= t < t_{i+1}`; the last segment for `t >= t_end`, the first for `t < t_start`
    /// and for NaN.
    pub fn segment_index(&self, t: f64) -> usize {
        self.knots
            .partition_point(|&k| k <= t)
            .saturating_sub(1)
            .min(self.segments.len() - 1)
    }

    /// [`segment_index`](Self::segment_index) starting from a guess: O(1) when `t` lies in segment
    /// `hint` or the next one (a control loop stepping forward in time), else a binary search.
    pub fn segment_index_from(&self, t: f64, hint: usize) -> usize {
        let n = self.segments.len();
        let in_seg =
            |i: usize| (i == 0 || self.knots[i] <= t) && (i == n - 1 || t < self.knots[i + 1]);
        if hint < n && in_seg(hint) {
            hint
        } else if hint + 1 < n && in_seg(hint + 1) {
            hint + 1
        } else {
            self.segment_index(t)
        }
    }

    /// The value at `t`; the end value outside `[t_start, t_end]`. NaN `t` gives NaN.
    pub fn value(&self, t: f64) -> Vec<f64> {
        let mut v = vec![0.0; self.dim];
        self.eval_at(self.segment_index(t), t, &mut v, &mut [], &mut []);
        v
    }

    /// The first derivative at `t`; zero outside `[t_start, t_end]`. At the knots themselves the
    /// right-hand piece is used (the spline is C2, so both sides agree up to rounding).
    pub fn derivative(&self, t: f64) -> Vec<f64> {
        let mut d = vec![0.0; self.dim];
        self.eval_at(self.segment_index(t), t, &mut [], &mut d, &mut []);
        d
    }

    /// The second derivative at `t`; zero outside `[t_start, t_end]`.
    pub fn second_derivative(&self, t: f64) -> Vec<f64> {
        let mut dd = vec![0.0; self.dim];
        self.eval_at(self.segment_index(t), t, &mut [], &mut [], &mut dd);
        dd
    }

    /// Value and first derivative at `t` without allocating (for the control loop).
    ///
    /// Writes the first `min(dim, len)` entries of each slice and leaves any further entries
    /// untouched; pass an empty `derivative` to skip it. Same conventions as
    /// [`value`](Self::value) and [`derivative`](Self::derivative).
    pub fn eval_into(&self, t: f64, value: &mut [f64], derivative: &mut [f64]) {
        self.eval_at(self.segment_index(t), t, value, derivative, &mut []);
    }

    /// [`eval_into`](Self::eval_into) with a cached segment index: `cursor` is read as a hint
    /// and updated to the segment used (start it at 0). O(1) per call when time moves forward.
    pub fn eval_into_cached(
        &self,
        t: f64,
        cursor: &mut usize,
        value: &mut [f64],
        derivative: &mut [f64],
    ) {
        *cursor = self.segment_index_from(t, *cursor);
        self.eval_at(*cursor, t, value, derivative, &mut []);
    }

    /// Evaluates segment `i` at `t` (held / zero-derivative outside the spline's range).
    fn eval_at(&self, i: usize, t: f64, v: &mut [f64], d1: &mut [f64], d2: &mut [f64]) {
        let seg = &self.segments[i];
        let outside = t < self.t_start() || t > self.t_end();
        // Before the start: the value at t0 of the first piece (x = 0); after the end: the value
        // at t1 of the last piece.
        let x = if t < self.t_start() {
            0.0
        } else if t > self.t_end() {
            seg.t1 - seg.t0
        } else {
            t - seg.t0
        };
        for (j, out) in v.iter_mut().take(self.dim).enumerate() {
            *out = ((seg.a[j] * x + seg.b[j]) * x + seg.c[j]) * x + seg.d[j];
        }
        for (j, out) in d1.iter_mut().take(self.dim).enumerate() {
            *out = if outside {
                0.0
            } else {
                (3.0 * seg.a[j] * x + 2.0 * seg.b[j]) * x + seg.c[j]
            };
        }
        for (j, out) in d2.iter_mut().take(self.dim).enumerate() {
            *out = if outside {
                0.0
            } else {
                6.0 * seg.a[j] * x + 2.0 * seg.b[j]
            };
        }
    }
}

fn coefficients_finite(s: &Segment) -> bool {
    [&s.a, &s.b, &s.c, &s.d]
        .iter()
        .all(|v| v.iter().all(|x| x.is_finite()))
}

/// The factored system for the second derivatives `M_0..M_{K-1}` at the knots. It depends only on
/// the knot intervals `h_i = t_{i+1} - t_i`.
///
/// Interior rows (continuity of the first derivative at knot i, 1 <= i <= K-2):
/// `h_{i-1} M_{i-1} + 2 (h_{i-1} + h_i) M_i + h_i M_{i+1} = 6 (delta_i - delta_{i-1})`,
/// `delta_i = (y_{i+1} - y_i) / h_i`.
enum Moments {
    /// Not-a-knot, K = 2: the straight line, M = 0.
    Line,
    /// Not-a-knot, K = 3: the parabola through the three points, M constant.
    Parabola,
    /// Clamped, K >= 2: the full K x K system with the end rows
    /// `2 h_0 M_0 + h_0 M_1 = 6 delta_0` and `h_{n-1} M_{n-1} + 2 h_{n-1} M_n = -6 delta_{n-1}`.
    Clamped(Tridiag),
    /// Not-a-knot, K >= 4: the (K-2) x (K-2) system in M_1..M_{K-2}, with
    /// `M_0 = ((h_0 + h_1) M_1 - h_0 M_2) / h_1` substituted into row 1 (and its mirror into row
    /// K-2), each then multiplied by `h_1` (resp. `h_{K-3}`).
    NotAKnot(Tridiag),
}

impl Moments {
    fn new(h: &[f64], end: EndCondition) -> Self {
        let k = h.len() + 1;
        let n = k - 1; // index of the last knot
        match end {
            EndCondition::NotAKnot if k == 2 => Moments::Line,
            EndCondition::NotAKnot if k == 3 => Moments::Parabola,
            EndCondition::NotAKnot => {
                let m = k - 2;
                let mut sub = vec![0.0; m];
                let mut diag = vec![0.0; m];
                let mut sup = vec![0.0; m];
                for r in 0..m {
                    let i = r + 1; // unknown M_i
                    sub[r] = h[i - 1];
                    diag[r] = 2.0 * (h[i - 1] + h[i]);
                    sup[r] = h[i];
                }
                let (h0, h1) = (h[0], h[1]);
                diag[0] = (h0 + h1) * (h0 + 2.0 * h1);
                sup[0] = (h1 - h0) * (h1 + h0);
                let (hp, hl) = (h[n - 2], h[n - 1]);
                sub[m - 1] = (hp - hl) * (hp + hl);
                diag[m - 1] = (hp + hl) * (2.0 * hp + hl);
                Moments::NotAKnot(Tridiag::factor(sub, &diag, &sup))
            }
            EndCondition::Clamped => {
                let mut sub = vec![0.0; k];
                let mut diag = vec![0.0; k];
                let mut sup = vec![0.0; k];
                diag[0] = 2.0 * h[0];
                sup[0] = h[0];
                for i in 1..n {
                    sub[i] = h[i - 1];
                    diag[i] = 2.0 * (h[i - 1] + h[i]);
                    sup[i] = h[i];
                }
                sub[n] = h[n - 1];
                diag[n] = 2.0 * h[n - 1];
                Moments::Clamped(Tridiag::factor(sub, &diag, &sup))
            }
        }
    }

    /// Second derivatives `m` (length K) for divided differences `delta` (length K-1).
    fn solve(&self, h: &[f64], delta: &[f64], m: &mut [f64]) {
        let n = m.len() - 1;
        match self {
            Moments::Line => m.fill(0.0),
            Moments::Parabola => m.fill(2.0 * (delta[1] - delta[0]) / (h[0] + h[1])),
            Moments::Clamped(tri) => {
                m[0] = 6.0 * delta[0];
                for i in 1..n {
                    m[i] = 6.0 * (delta[i] - delta[i - 1]);
                }
                m[n] = -6.0 * delta[n - 1];
                tri.solve(m);
            }
            Moments::NotAKnot(tri) => {
                for i in 1..n {
                    m[i] = 6.0 * (delta[i] - delta[i - 1]);
                }
                m[1] *= h[1];
                m[n - 1] *= h[n - 2];
                tri.solve(&mut m[1..n]);
                m[0] = ((h[0] + h[1]) * m[1] - h[0] * m[2]) / h[1];
                m[n] = ((h[n - 2] + h[n - 1]) * m[n - 1] - h[n - 1] * m[n - 2]) / h[n - 2];
            }
        }
    }
}

/// LU factorisation of a tridiagonal matrix for the Thomas algorithm. Every system built here is
/// strictly diagonally dominant by rows, so no pivoting is needed.
struct Tridiag {
    /// Sub-diagonal, `sub[0]` unused.
    sub: Vec<f64>,
    /// Modified super-diagonal `c'_i`.
    cp: Vec<f64>,
    /// Reciprocals of the pivots.
    inv: Vec<f64>,
}

impl Tridiag {
    /// `sub[0]` and `sup[len - 1]` are ignored.
    fn factor(sub: Vec<f64>, diag: &[f64], sup: &[f64]) -> Self {
        let m = diag.len();
        let mut cp = vec![0.0; m];
        let mut inv = vec![0.0; m];
        inv[0] = 1.0 / diag[0];
        cp[0] = sup[0] * inv[0];
        for i in 1..m {
            inv[i] = 1.0 / (diag[i] - sub[i] * cp[i - 1]);
            cp[i] = sup[i] * inv[i];
        }
        Self { sub, cp, inv }
    }

    /// Solves in place: `x` holds the right-hand side on entry and the solution on return.
    fn solve(&self, x: &mut [f64]) {
        let m = x.len();
        x[0] *= self.inv[0];
        for i in 1..m {
            x[i] = (x[i] - self.sub[i] * x[i - 1]) * self.inv[i];
        }
        for i in (0..m - 1).rev() {
            x[i] -= self.cp[i] * x[i + 1];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    const ENDS: [EndCondition; 2] = [EndCondition::NotAKnot, EndCondition::Clamped];

    /// Uneven knots starting at `t0` and random samples of dimension `dim`.
    fn random_data(k: usize, dim: usize, seed: u64) -> (Vec<f64>, Vec<Vec<f64>>) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut t = vec![rng.gen_range(-2.0..2.0)];
        for _ in 1..k {
            let last = t[t.len() - 1];
            t.push(last + rng.gen_range(0.05..1.5));
        }
        let y = (0..k)
            .map(|_| (0..dim).map(|_| rng.gen_range(-100.0..100.0)).collect())
            .collect();
        (t, y)
    }

    fn close(a: f64, b: f64, tol: f64) -> bool {
        (a - b).abs() <= tol
    }

    /// Left piece at its end and right piece at its start for knot `i` (1 <= i <= K-2):
    /// (value, first, second, third derivative) of component `j`.
    fn both_sides(s: &CubicSpline, i: usize, j: usize) -> ([f64; 4], [f64; 4]) {
        let l = &s.segments()[i - 1];
        let r = &s.segments()[i];
        let x = l.t1 - l.t0;
        let left = [
            ((l.a[j] * x + l.b[j]) * x + l.c[j]) * x + l.d[j],
            (3.0 * l.a[j] * x + 2.0 * l.b[j]) * x + l.c[j],
            6.0 * l.a[j] * x + 2.0 * l.b[j],
            6.0 * l.a[j],
        ];
        let right = [r.d[j], r.c[j], 2.0 * r.b[j], 6.0 * r.a[j]];
        (left, right)
    }

    /// Largest |value| of derivative order `o` over both sides of all interior knots.
    fn scale(s: &CubicSpline, o: usize) -> f64 {
        let k = s.knots().len();
        let mut m: f64 = 1e-300;
        for i in 1..k - 1 {
            for j in 0..s.dim() {
                let (l, r) = both_sides(s, i, j);
                m = m.max(l[o].abs()).max(r[o].abs());
            }
        }
        m
    }

    #[test]
    fn spline_exact_at_samples() {
        for end in ENDS {
            for (k, seed) in [(2, 1), (3, 2), (4, 3), (5, 4), (17, 5), (200, 6)] {
                let (t, y) = random_data(k, 3, seed);
                let s = CubicSpline::interpolate(&t, &y, end).unwrap();
                assert_eq!(s.dim(), 3);
                assert_eq!(s.segments().len(), k - 1);
                assert_eq!(s.t_start(), t[0]);
                assert_eq!(s.t_end(), t[k - 1]);
                for (ti, yi) in t.iter().zip(&y) {
                    let v = s.value(*ti);
                    for (a, b) in v.iter().zip(yi) {
                        assert!(
                            close(*a, *b, 1e-9 * b.abs().max(1.0)),
                            "{end:?} K={k}: {a} vs {b}"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn spline_c2_at_interior_knots() {
        for end in ENDS {
            for (k, seed) in [(4, 10), (5, 11), (50, 12)] {
                let (t, y) = random_data(k, 2, seed);
                let s = CubicSpline::interpolate(&t, &y, end).unwrap();
                let sc = [scale(&s, 0), scale(&s, 1), scale(&s, 2)];
                for (i, &ti) in t.iter().enumerate().take(k - 1).skip(1) {
                    for j in 0..2 {
                        let (l, r) = both_sides(&s, i, j);
                        for o in 0..3 {
                            assert!(
                                close(l[o], r[o], 1e-9 * sc[o]),
                                "{end:?} K={k} knot {i} order {o}: {} vs {}",
                                l[o],
                                r[o]
                            );
                        }
                        // The public evaluators agree with the pieces at the knot.
                        let v = s.value(ti)[j];
                        let d = s.derivative(ti)[j];
                        let dd = s.second_derivative(ti)[j];
                        assert!(close(v, l[0], 1e-9 * sc[0]));
                        assert!(close(d, l[1], 1e-9 * sc[1]));
                        assert!(close(dd, l[2], 1e-9 * sc[2]));
                    }
                }
            }
        }
    }

    #[test]
    fn spline_not_a_knot_third_derivative_continuous() {
        for (k, seed) in [(4, 20), (5, 21), (6, 22), (30, 23)] {
            let (t, y) = random_data(k, 2, seed);
            let s = CubicSpline::interpolate(&t, &y, EndCondition::NotAKnot).unwrap();
            let sc = scale(&s, 3);
            for i in [1, k - 2] {
                for j in 0..2 {
                    let (l, r) = both_sides(&s, i, j);
                    assert!(
                        close(l[3], r[3], 1e-9 * sc),
                        "K={k} knot {i}: {} vs {}",
                        l[3],
                        r[3]
                    );
                }
            }
            // The check discriminates: the clamped spline through the same data breaks it.
            let c = CubicSpline::interpolate(&t, &y, EndCondition::Clamped).unwrap();
            let (l, r) = both_sides(&c, 1, 0);
            assert!(!close(l[3], r[3], 1e-6 * scale(&c, 3)));
        }
    }

    /// Two arbitrary cubics, one per component.
    fn cubic(t: f64) -> [f64; 2] {
        [
            0.7 * t * t * t - 2.0 * t * t + 3.0 * t - 5.0,
            -1.3 * t * t * t + 0.4 * t * t - 0.1 * t + 2.5,
        ]
    }
    fn cubic_d(t: f64) -> [f64; 2] {
        [2.1 * t * t - 4.0 * t + 3.0, -3.9 * t * t + 0.8 * t - 0.1]
    }
    fn cubic_dd(t: f64) -> [f64; 2] {
        [4.2 * t - 4.0, -7.8 * t + 0.8]
    }

    #[test]
    fn spline_not_a_knot_reproduces_cubic() {
        for (k, seed) in [(4, 30), (5, 31), (9, 32), (40, 33)] {
            let (t, _) = random_data(k, 1, seed);
            let y: Vec<Vec<f64>> = t.iter().map(|&ti| cubic(ti).to_vec()).collect();
            let s = CubicSpline::interpolate(&t, &y, EndCondition::NotAKnot).unwrap();
            let (t0, t1) = (t[0], t[k - 1]);
            for q in 0..=500 {
                let tq = t0 + (t1 - t0) * q as f64 / 500.0;
                let (v, d, dd) = (s.value(tq), s.derivative(tq), s.second_derivative(tq));
                let (ev, ed, edd) = (cubic(tq), cubic_d(tq), cubic_dd(tq));
                for j in 0..2 {
                    let tol = 1e-9 * (1.0 + tq.abs()).powi(3) * 10.0;
                    assert!(
                        close(v[j], ev[j], tol),
                        "K={k} t={tq}: {} vs {}",
                        v[j],
                        ev[j]
                    );
                    assert!(
                        close(d[j], ed[j], tol),
                        "K={k} t={tq}: {} vs {}",
                        d[j],
                        ed[j]
                    );
                    assert!(
                        close(dd[j], edd[j], tol),
                        "K={k} t={tq}: {} vs {}",
                        dd[j],
                        edd[j]
                    );
                }
            }
        }
    }

    fn smoothstep(t: f64, t0: f64, t1: f64, p0: f64, p1: f64) -> (f64, f64) {
        let len = t1 - t0;
        let s = (t - t0) / len;
        (
            p0 + (p1 - p0) * (3.0 * s * s - 2.0 * s * s * s),
            (p1 - p0) * (6.0 * s - 6.0 * s * s) / len,
        )
    }

    #[test]
    fn spline_clamped_reproduces_smoothstep_and_rests_at_ends() {
        let (t0, t1) = (0.5, 3.2);
        let (p, q) = ([1.0, -4.0, 10.0], [3.0, 2.0, 10.0]);
        for (k, seed) in [(2, 40), (3, 41), (6, 42), (25, 43)] {
            // Uneven knots on [t0, t1].
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let mut t: Vec<f64> = (0..k - 2).map(|_| rng.gen_range(t0..t1)).collect();
            t.push(t0);
            t.push(t1);
            t.sort_by(f64::total_cmp);
            let y: Vec<Vec<f64>> = t
                .iter()
                .map(|&ti| {
                    (0..3)
                        .map(|j| smoothstep(ti, t0, t1, p[j], q[j]).0)
                        .collect()
                })
                .collect();
            let s = CubicSpline::interpolate(&t, &y, EndCondition::Clamped).unwrap();
            for j in 0..3 {
                assert!(close(s.derivative(t0)[j], 0.0, 1e-12), "K={k}");
                assert!(close(s.derivative(t1)[j], 0.0, 1e-9), "K={k}");
                assert!(close(s.segments()[0].c[j], 0.0, 1e-12));
            }
            for n in 0..=300 {
                let tq = t0 + (t1 - t0) * n as f64 / 300.0;
                let (v, d) = (s.value(tq), s.derivative(tq));
                for j in 0..3 {
                    let (ev, ed) = smoothstep(tq, t0, t1, p[j], q[j]);
                    assert!(close(v[j], ev, 1e-9), "K={k} t={tq}: {} vs {ev}", v[j]);
                    assert!(close(d[j], ed, 1e-9), "K={k} t={tq}: {} vs {ed}", d[j]);
                }
            }
        }
    }

    #[test]
    fn spline_clamped_zero_end_velocity_on_random_data() {
        let (t, y) = random_data(12, 4, 50);
        let s = CubicSpline::interpolate(&t, &y, EndCondition::Clamped).unwrap();
        let sc = scale(&s, 1);
        for j in 0..4 {
            assert!(close(s.derivative(t[0])[j], 0.0, 1e-12 * sc));
            assert!(close(s.derivative(t[11])[j], 0.0, 1e-9 * sc));
        }
        // ... which not-a-knot does not do on the same data.
        let n = CubicSpline::interpolate(&t, &y, EndCondition::NotAKnot).unwrap();
        assert!(n.derivative(t[0]).iter().any(|d| d.abs() > 1e-3 * sc));
    }

    #[test]
    fn spline_two_samples_not_a_knot_is_line() {
        let t = [1.0, 3.0];
        let y = vec![vec![2.0, -1.0], vec![6.0, -1.0]];
        let s = CubicSpline::interpolate(&t, &y, EndCondition::NotAKnot).unwrap();
        let seg = &s.segments()[0];
        assert_eq!(seg.a, vec![0.0, 0.0]);
        assert_eq!(seg.b, vec![0.0, 0.0]);
        assert_eq!(seg.c, vec![2.0, 0.0]);
        assert_eq!(seg.d, vec![2.0, -1.0]);
        assert_eq!(s.value(2.5), vec![5.0, -1.0]);
        assert_eq!(s.derivative(2.5), vec![2.0, 0.0]);
    }

    #[test]
    fn spline_three_samples_not_a_knot_is_parabola() {
        // y = 2 t^2 - 3 t + 1 through uneven knots.
        let p = |t: f64| 2.0 * t * t - 3.0 * t + 1.0;
        let t = [-1.0, 0.2, 2.0];
        let y: Vec<Vec<f64>> = t.iter().map(|&ti| vec![p(ti)]).collect();
        let s = CubicSpline::interpolate(&t, &y, EndCondition::NotAKnot).unwrap();
        for seg in s.segments() {
            assert!(close(seg.a[0], 0.0, 1e-12));
            assert!(close(seg.b[0], 2.0, 1e-12));
        }
        for n in 0..=100 {
            let tq = -1.0 + 3.0 * n as f64 / 100.0;
            assert!(close(s.value(tq)[0], p(tq), 1e-12));
            assert!(close(s.derivative(tq)[0], 4.0 * tq - 3.0, 1e-12));
        }
    }

    #[test]
    fn spline_holds_end_values_outside_range() {
        let (t, y) = random_data(7, 3, 60);
        for end in ENDS {
            let s = CubicSpline::interpolate(&t, &y, end).unwrap();
            for tq in [t[0] - 1e-9, t[0] - 5.0, f64::NEG_INFINITY] {
                assert_eq!(s.value(tq), y[0]);
                assert_eq!(s.derivative(tq), vec![0.0; 3]);
                assert_eq!(s.second_derivative(tq), vec![0.0; 3]);
            }
            for tq in [t[6] + 1e-9, t[6] + 5.0, f64::INFINITY] {
                let v = s.value(tq);
                for (a, b) in v.iter().zip(&y[6]) {
                    assert!(close(*a, *b, 1e-9 * b.abs().max(1.0)));
                }
                assert_eq!(v, s.value(t[6]));
                assert_eq!(s.derivative(tq), vec![0.0; 3]);
                assert_eq!(s.second_derivative(tq), vec![0.0; 3]);
            }
            assert!(s.value(f64::NAN).iter().all(|v| v.is_nan()));
        }
    }

    #[test]
    fn spline_segment_index() {
        let t = [0.0, 1.0, 2.5, 4.0];
        let y: Vec<Vec<f64>> = t.iter().map(|&ti| vec![ti]).collect();
        let s = CubicSpline::interpolate(&t, &y, EndCondition::Clamped).unwrap();
        let cases = [
            (-1.0, 0),
            (0.0, 0),
            (0.999, 0),
            (1.0, 1),
            (2.4, 1),
            (2.5, 2),
            (4.0, 2),
            (9.0, 2),
            (f64::NAN, 0),
        ];
        for (tq, i) in cases {
            assert_eq!(s.segment_index(tq), i, "t = {tq}");
            for hint in 0..5 {
                assert_eq!(s.segment_index_from(tq, hint), i, "t = {tq}, hint {hint}");
            }
        }
    }

    #[test]
    fn spline_eval_into_matches_value_and_derivative() {
        let (t, y) = random_data(40, 3, 70);
        let s = CubicSpline::interpolate(&t, &y, EndCondition::NotAKnot).unwrap();
        let (mut v, mut d) = ([0.0; 3], [0.0; 3]);
        let (mut vc, mut dc) = ([0.0; 3], [0.0; 3]);
        let mut cursor = 0;
        let (a, b) = (t[0] - 1.0, t[39] + 1.0);
        for n in 0..=2000 {
            let tq = a + (b - a) * n as f64 / 2000.0;
            s.eval_into(tq, &mut v, &mut d);
            s.eval_into_cached(tq, &mut cursor, &mut vc, &mut dc);
            assert_eq!(v.to_vec(), s.value(tq));
            assert_eq!(d.to_vec(), s.derivative(tq));
            assert_eq!((v, d), (vc, dc));
            assert_eq!(cursor, s.segment_index(tq));
        }
        // Short slices: only the first entries are written; an empty one is skipped.
        let mut v1 = [7.0];
        s.eval_into(t[3], &mut v1, &mut []);
        assert_eq!(v1[0], s.value(t[3])[0]);
        let mut v5 = [7.0; 5];
        s.eval_into(t[3], &mut v5, &mut []);
        assert_eq!(&v5[3..], &[7.0, 7.0]);
    }

    #[test]
    fn spline_from_segments_round_trip() {
        for end in ENDS {
            let (t, y) = random_data(30, 4, 80);
            let s = CubicSpline::interpolate(&t, &y, end).unwrap();
            let r = CubicSpline::from_segments(s.segments().to_vec()).unwrap();
            assert_eq!(r, s);
            assert_eq!(r.dim(), 4);
            assert_eq!(r.knots(), &t[..]);
            assert_eq!(r.value(t[7] + 0.01), s.value(t[7] + 0.01));
        }
    }

    fn spline_err(r: Result<CubicSpline, ModelError>) -> String {
        match r {
            Err(ModelError::Spline(m)) => m,
            other => panic!("expected a spline error, got {other:?}"),
        }
    }

    #[test]
    fn spline_interpolate_rejects_bad_input() {
        let e = EndCondition::NotAKnot;
        let y3 = vec![vec![0.0, 1.0]; 3];
        let m = spline_err(CubicSpline::interpolate(&[0.0, 1.0, 1.0], &y3, e));
        assert!(m.contains("t[2] = 1") && m.contains("t[1] = 1"), "{m}");
        let m = spline_err(CubicSpline::interpolate(&[0.0, 2.0, 1.0], &y3, e));
        assert!(
            m.contains("strictly increasing") && m.contains("t[2]"),
            "{m}"
        );
        let m = spline_err(CubicSpline::interpolate(&[0.0, f64::NAN, 1.0], &y3, e));
        assert!(m.contains("t[1] = NaN"), "{m}");
        let m = spline_err(CubicSpline::interpolate(&[0.0, 1.0, f64::INFINITY], &y3, e));
        assert!(m.contains("t[2] = inf"), "{m}");
        let bad = vec![vec![0.0, 1.0], vec![0.0, f64::NAN], vec![0.0, 1.0]];
        let m = spline_err(CubicSpline::interpolate(&[0.0, 1.0, 2.0], &bad, e));
        assert!(m.contains("sample 1 component 1 = NaN"), "{m}");
        let bad = vec![vec![0.0, 1.0], vec![0.0, 1.0], vec![0.0]];
        let m = spline_err(CubicSpline::interpolate(&[0.0, 1.0, 2.0], &bad, e));
        assert!(m.contains("sample 2 has dimension 1"), "{m}");
        let m = spline_err(CubicSpline::interpolate(&[0.0], &[vec![1.0]], e));
        assert!(m.contains("at least 2"), "{m}");
        let m = spline_err(CubicSpline::interpolate(&[], &[], EndCondition::Clamped));
        assert!(m.contains("at least 2"), "{m}");
        let m = spline_err(CubicSpline::interpolate(&[0.0, 1.0], &y3, e));
        assert!(m.contains("2 knots but 3 samples"), "{m}");
        let m = spline_err(CubicSpline::interpolate(&[0.0, 1.0], &[vec![], vec![]], e));
        assert!(m.contains("dimension 0"), "{m}");
        let m = spline_err(CubicSpline::interpolate(&[-1e308, 1e308], &y3[..2], e));
        assert!(m.contains("overflows"), "{m}");
        // Knots one subnormal apart: the coefficients overflow and are reported, not returned.
        let m = spline_err(CubicSpline::interpolate(
            &[0.0, 1e-320, 2e-320],
            &[vec![0.0], vec![1e10], vec![0.0]],
            EndCondition::Clamped,
        ));
        assert!(m.contains("not finite"), "{m}");
    }

    #[test]
    fn spline_from_segments_rejects_bad_input() {
        let (t, y) = random_data(5, 2, 90);
        let good = CubicSpline::interpolate(&t, &y, EndCondition::Clamped)
            .unwrap()
            .segments()
            .to_vec();
        let m = spline_err(CubicSpline::from_segments(vec![]));
        assert!(m.contains("no segments"), "{m}");
        let mut s = good.clone();
        s[2].t0 += 1e-12;
        let m = spline_err(CubicSpline::from_segments(s));
        assert!(
            m.contains("segment 1 ends") && m.contains("segment 2 starts"),
            "{m}"
        );
        let mut s = good.clone();
        s[3].c.push(0.0);
        let m = spline_err(CubicSpline::from_segments(s));
        assert!(m.contains("segment 3 coefficient c has dimension 3"), "{m}");
        let mut s = good.clone();
        s[1].b[1] = f64::NAN;
        let m = spline_err(CubicSpline::from_segments(s));
        assert!(m.contains("segment 1 coefficient b[1] = NaN"), "{m}");
        let mut s = good.clone();
        s[0].t1 = s[0].t0;
        s[1].t0 = s[0].t0;
        let m = spline_err(CubicSpline::from_segments(s));
        assert!(m.contains("segment 0") && m.contains("t0 < t1"), "{m}");
        let s = vec![Segment {
            t0: 0.0,
            t1: 1.0,
            a: vec![],
            b: vec![],
            c: vec![],
            d: vec![],
        }];
        let m = spline_err(CubicSpline::from_segments(s));
        assert!(m.contains("dimension 0"), "{m}");
        assert!(CubicSpline::from_segments(good).is_ok());
    }

    #[test]
    fn spline_large_k() {
        // 100 000 samples of a smooth curve on uneven knots; exact at every sample.
        let k = 100_000;
        let mut rng = ChaCha8Rng::seed_from_u64(100);
        let mut t: Vec<f64> = Vec::with_capacity(k);
        let mut ti: f64 = 0.0;
        for _ in 0..k {
            t.push(ti);
            ti += rng.gen_range(0.0005..0.0015);
        }
        let y: Vec<Vec<f64>> = t
            .iter()
            .map(|&ti| vec![ti.sin() * 300.0 + 600.0, (0.3 * ti).cos()])
            .collect();
        for end in ENDS {
            let s = CubicSpline::interpolate(&t, &y, end).unwrap();
            assert_eq!(s.segments().len(), k - 1);
            let mut cursor = 0;
            let (mut v, mut d) = ([0.0; 2], [0.0; 2]);
            for (i, (ti, yi)) in t.iter().zip(&y).enumerate() {
                s.eval_into_cached(*ti, &mut cursor, &mut v, &mut d);
                assert_eq!(cursor, i.min(k - 2));
                assert!(close(v[0], yi[0], 1e-9 * 900.0), "{end:?} sample {i}");
                assert!(close(v[1], yi[1], 1e-9), "{end:?} sample {i}");
                // Away from the clamped ends the derivative is the curve's.
                if (100..k - 100).contains(&i) {
                    assert!(close(d[0], 300.0 * ti.cos(), 1e-6), "{end:?} sample {i}");
                    assert!(
                        close(d[1], -0.3 * (0.3 * ti).sin(), 1e-6),
                        "{end:?} sample {i}"
                    );
                }
            }
        }
    }
}
