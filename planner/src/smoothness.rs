//! The smoothness figures of a reference (issue 14 item 3), from its own spline segments: the
//! mean image speed of the features `m(t) = (1/n) sum_j |d s_j / dt|` (px/s) on a 1 ms grid,
//! - the number of its local extrema (maxima and minima) whose prominence is at least 5 % of its
//!   peak (prominence as in topography: the height above the higher of the lowest points between
//!   it and the nearest higher point on either side, or the signal's end; minima likewise on
//!   `-m`);
//! - the largest max/min of `m` over any 0.25 s window that keeps away from the first and last
//!   0.5 s and from 0.25 s either side of each interior path node (where the path may slow
//!   down).
//!
//! The goal of the issue: at most `3 + 2 x (interior path nodes)` extrema and a window ratio of
//! at most 1.5.

use model::reference::ReferenceError;
use model::Reference;

/// Time step of the evaluation (s).
pub const STEP_S: f64 = 1e-3;
/// Smallest prominence counted, as a share of the peak.
pub const PROMINENCE_SHARE: f64 = 0.05;
/// Length of the window of the speed ratio (s).
pub const WINDOW_S: f64 = 0.25;
/// Time left out at each end (s).
pub const END_GUARD_S: f64 = 0.5;
/// Time left out either side of each interior path node (s).
pub const NODE_GUARD_S: f64 = 0.25;
/// The largest window ratio.
pub const MAX_WINDOW_RATIO: f64 = 1.5;

/// The figures of one reference (module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImageSpeedFigures {
    /// Peak of the mean image speed (px/s).
    pub peak_px_s: f64,
    /// Local extrema with a prominence of at least [`PROMINENCE_SHARE`] of the peak.
    pub extrema: usize,
    /// Largest max/min over the windows counted (1 when there is none; infinite when the speed
    /// stops inside one).
    pub window_ratio: f64,
    /// How many windows were counted.
    pub windows: usize,
    /// Start of the window of the largest ratio (s).
    pub worst_window_s: f64,
}

impl ImageSpeedFigures {
    /// The goal (module docs) for a path with `interior_nodes` interior path nodes: at
    /// most `3 + 2 x interior_nodes` extrema and a window ratio of at most [`MAX_WINDOW_RATIO`].
    pub fn meets_goal(&self, interior_nodes: usize) -> bool {
        self.extrema <= 3 + 2 * interior_nodes && self.window_ratio <= MAX_WINDOW_RATIO
    }
}

/// The mean image speed of `r`'s features on the 1 ms grid (px/s).
pub fn mean_image_speed(r: &Reference) -> Result<Vec<f64>, ReferenceError> {
    if r.regulation_only {
        return Ok(Vec::new());
    }
    let spline = r.spline()?;
    let n = r.n_features();
    let steps = (r.duration_s / STEP_S).ceil() as usize;
    let mut v = vec![0.0; 3 * n];
    let mut d = vec![0.0; 3 * n];
    Ok((0..=steps)
        .map(|i| {
            spline.eval_into((i as f64 * STEP_S).min(r.duration_s), &mut v, &mut d);
            (0..n).map(|j| d[2 * j].hypot(d[2 * j + 1])).sum::<f64>() / n as f64
        })
        .collect())
}

/// Prominence of the local maximum at `i` of `m` (module docs).
fn prominence(m: &[f64], i: usize) -> f64 {
    let base = |range: &mut dyn Iterator<Item = usize>| {
        let mut low = m[i];
        for k in range {
            if m[k] > m[i] {
                break;
            }
            low = low.min(m[k]);
        }
        low
    };
    let left = base(&mut (0..i).rev());
    let right = base(&mut (i + 1..m.len()));
    m[i] - left.max(right)
}

/// Local maxima of `m` (a plateau counts once, at its first point).
fn maxima(m: &[f64]) -> Vec<usize> {
    let mut out = Vec::new();
    let mut i = 1;
    while i + 1 < m.len() {
        if m[i] > m[i - 1] {
            let mut j = i;
            while j + 1 < m.len() && m[j + 1] == m[i] {
                j += 1;
            }
            if j + 1 < m.len() && m[j + 1] < m[i] {
                out.push(i);
            }
            i = j + 1;
        } else {
            i += 1;
        }
    }
    out
}

/// The smoothness figures of `r` (module docs); `nodes_s` are the times of its interior path
/// nodes.
pub fn image_speed_extrema(
    r: &Reference,
    nodes_s: &[f64],
) -> Result<ImageSpeedFigures, ReferenceError> {
    let m = mean_image_speed(r)?;
    let peak = m.iter().copied().fold(0.0, f64::max);
    let threshold = PROMINENCE_SHARE * peak;
    let neg: Vec<f64> = m.iter().map(|v| -v).collect();
    let extrema = maxima(&m)
        .into_iter()
        .filter(|&i| prominence(&m, i) >= threshold)
        .count()
        + maxima(&neg)
            .into_iter()
            .filter(|&i| prominence(&neg, i) >= threshold)
            .count();
    let width = (WINDOW_S / STEP_S).round() as usize;
    let free = |t: f64| {
        t >= END_GUARD_S
            && t <= r.duration_s - END_GUARD_S
            && nodes_s.iter().all(|n| (t - n).abs() > NODE_GUARD_S)
    };
    let mut window_ratio: f64 = 1.0;
    let mut worst_window_s = 0.0;
    let mut windows = 0;
    for start in 0..m.len().saturating_sub(width) {
        let (a, b) = (start as f64 * STEP_S, (start + width) as f64 * STEP_S);
        if !free(a) || !free(b) || nodes_s.iter().any(|n| *n > a && *n < b) {
            continue;
        }
        let w = &m[start..=start + width];
        let hi = w.iter().copied().fold(0.0, f64::max);
        let lo = w.iter().copied().fold(f64::INFINITY, f64::min);
        let ratio = if lo > 0.0 { hi / lo } else { f64::INFINITY };
        if ratio > window_ratio {
            window_ratio = ratio;
            worst_window_s = a;
        }
        windows += 1;
    }
    Ok(ImageSpeedFigures {
        peak_px_s: peak,
        extrema,
        window_ratio,
        windows,
        worst_window_s,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn prominence_counts_the_big_turns_and_not_the_ripples() {
        // rise, a dip to half, rise, fall; a 1 % ripple on top everywhere
        let m: Vec<f64> = (0..=4000)
            .map(|i| {
                let t = i as f64 / 1000.0;
                let base = if t < 1.0 {
                    t
                } else if t < 2.0 {
                    1.0 - 0.5 * (t - 1.0)
                } else if t < 3.0 {
                    0.5 + 0.5 * (t - 2.0)
                } else {
                    4.0 - t
                };
                base + 0.01 * (t * 200.0).sin()
            })
            .collect();
        let big: Vec<usize> = maxima(&m)
            .into_iter()
            .filter(|&i| prominence(&m, i) >= 0.05)
            .collect();
        let neg: Vec<f64> = m.iter().map(|v| -v).collect();
        let low: Vec<usize> = maxima(&neg)
            .into_iter()
            .filter(|&i| prominence(&neg, i) >= 0.05)
            .collect();
        assert_eq!(big.len(), 2, "{big:?}");
        assert_eq!(low.len(), 1, "{low:?}");
        assert!((low[0] as i64 - 2000).abs() < 30, "{low:?}");
        // every ripple is an extremum, without the prominence rule
        assert!(maxima(&m).len() > 30);
    }
}
