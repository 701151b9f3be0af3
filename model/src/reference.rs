//! The splined reference the planner hands to the controller (Sec. 3.7): s*(t), ds*/dt and the
//! depth ratios Psi(t), plus dense joint-space samples for checks and plots.
//!
//! The type lives in `model` so that the planner writes it and the daemon and tools read it
//! without linking the planner. The JSON form is the reference file documented in the README.
//!
//! Layout of the spline: one C2 cubic spline of dimension `3n` for `n` features, components
//! `[u_1, v_1, ..., u_n, v_n, rho_1, ..., rho_n]` (pixels, then depth ratios `Z_j / d*`).
//! `q(t)` between two dense samples is linear in joint space; samples are at most 10 ms apart.

use crate::camera::Intrinsics;
use crate::spline::{CubicSpline, Segment};
use serde::{Deserialize, Serialize};

/// Version of the reference file format.
pub const REFERENCE_VERSION: u32 = 1;

/// A dense sample of the planned motion.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Sample {
    pub t_s: f64,
    pub q_rad: [f64; 5],
    pub s_px: Vec<[f64; 2]>,
    pub rho: Vec<f64>,
}

/// Valid `d_star_m` (m).
pub const D_STAR_M_RANGE: (f64, f64) = (1e-4, 100.0);
/// Valid estimated focal lengths (px).
pub const FOCAL_PX_RANGE: (f64, f64) = (1.0, 1e6);
/// Valid pixel coordinates, principal point included (px).
pub const PIXEL_RANGE: (f64, f64) = (-1e6, 1e6);
/// Valid depth ratios `Z / d*`.
pub const RHO_RANGE: (f64, f64) = (1e-4, 1e4);
/// Longest reference (s): the longest run (`[control] max_duration_s` is at most 3600 s).
pub const MAX_DURATION_S: f64 = 3600.0;
/// Most spline segments (100 000: 1000 s at the planner's 10 ms; about 77 MB for 8 features).
pub const MAX_SEGMENTS: usize = 100_000;
/// Most dense samples (400 000: `MAX_DURATION_S` at 10 ms and more).
pub const MAX_SAMPLES: usize = 400_000;
/// Largest reference file (bytes, 512 MiB): [`Reference::from_json`] refuses longer text
/// before parsing it.
pub const MAX_FILE_BYTES: usize = 512 << 20;

/// The reference file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Reference {
    pub version: u32,
    pub scenario: String,
    /// Estimated intrinsics `[fx, fy, cx, cy]` (px) the plan was made with.
    pub estimated_intrinsics: [f64; 4],
    /// Estimated desired depth d* (m).
    pub d_star_m: f64,
    /// The initial image (px).
    pub s_init_px: Vec<[f64; 2]>,
    /// The measured desired image (px): the last point of s*(t).
    pub s_desired_px: Vec<[f64; 2]>,
    /// Depth ratios at the desired pose, `Z*_j / d*`.
    pub rho_desired: Vec<f64>,
    /// True when the file holds only the desired image (classical IBVS runs).
    pub regulation_only: bool,
    /// Duration of s*(t) (s); 0 for regulation only.
    pub duration_s: f64,
    /// Spline segments of `[u, v]*n ++ rho*n`; empty for regulation only.
    pub segments: Vec<Segment>,
    /// Dense samples, at most 10 ms apart; empty for regulation only.
    pub samples: Vec<Sample>,
    /// Largest pixel gap blended in at the end of the path because the arm cannot reach the
    /// decomposed goal exactly (px).
    pub goal_blend_px: f64,
}

/// A reference file that does not make sense.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("reference: {0}")]
pub struct ReferenceError(pub String);

impl Reference {
    /// Number of features `n`.
    pub fn n_features(&self) -> usize {
        self.s_desired_px.len()
    }

    /// The estimated intrinsics as a type.
    pub fn intrinsics(&self) -> Intrinsics {
        let [fx, fy, cx, cy] = self.estimated_intrinsics;
        Intrinsics { fx, fy, cx, cy }
    }

    /// A regulation-only reference (constant s* = the desired image).
    pub fn regulation_only(
        scenario: &str,
        k: &Intrinsics,
        d_star_m: f64,
        s_init_px: Vec<[f64; 2]>,
        s_desired_px: Vec<[f64; 2]>,
        rho_desired: Vec<f64>,
    ) -> Reference {
        Reference {
            version: REFERENCE_VERSION,
            scenario: scenario.to_string(),
            estimated_intrinsics: [k.fx, k.fy, k.cx, k.cy],
            d_star_m,
            s_init_px,
            s_desired_px,
            rho_desired,
            regulation_only: true,
            duration_s: 0.0,
            segments: Vec::new(),
            samples: Vec::new(),
            goal_blend_px: 0.0,
        }
    }

    /// Checks the file's consistency: version, sizes, finite numbers in their ranges
    /// ([`D_STAR_M_RANGE`], [`FOCAL_PX_RANGE`], [`PIXEL_RANGE`], [`RHO_RANGE`],
    /// [`MAX_DURATION_S`]), at most [`MAX_SEGMENTS`] segments and [`MAX_SAMPLES`] samples, a
    /// spline that rebuilds and whose every piece stays inside its channel's range (pixels, then
    /// depth ratios) over its whole interval.
    pub fn validate(&self) -> Result<(), ReferenceError> {
        let err = |m: String| Err(ReferenceError(m));
        if self.version != REFERENCE_VERSION {
            return err(format!(
                "version {} is not the supported version {REFERENCE_VERSION}",
                self.version
            ));
        }
        let n = self.n_features();
        if !(1..=8).contains(&n) {
            return err(format!("expected 1 to 8 features, found {n}"));
        }
        for (key, len, cap) in [
            ("segments", self.segments.len(), MAX_SEGMENTS),
            ("samples", self.samples.len(), MAX_SAMPLES),
        ] {
            if len > cap {
                return err(format!("{key}: at most {cap}, found {len}"));
            }
        }
        if self.s_init_px.len() != n || self.rho_desired.len() != n {
            return err("s_init_px, s_desired_px and rho_desired differ in length".into());
        }
        let scalars = [self.d_star_m, self.duration_s, self.goal_blend_px];
        let mut all = self
            .estimated_intrinsics
            .iter()
            .chain(self.s_init_px.iter().flatten())
            .chain(self.s_desired_px.iter().flatten())
            .chain(self.rho_desired.iter())
            .chain(scalars.iter());
        if let Some(v) = all.find(|v| !v.is_finite()) {
            return err(format!("non-finite number {v}"));
        }
        // ranges: what a camera and a table-top arm can produce, far inside where the maths
        // overflows (a d_star_m of 1e-308 hung the SVD; pixels of 1e300 tracked on)
        let range = |key: &str, v: f64, (lo, hi): (f64, f64)| -> Result<(), ReferenceError> {
            if (lo..=hi).contains(&v) {
                Ok(())
            } else {
                Err(ReferenceError(format!(
                    "{key} must be in [{lo}, {hi}], found {}",
                    crate::text::number(v)
                )))
            }
        };
        range("d_star_m", self.d_star_m, D_STAR_M_RANGE)?;
        let [fx, fy, cx, cy] = self.estimated_intrinsics;
        range("estimated_intrinsics fx", fx, FOCAL_PX_RANGE)?;
        range("estimated_intrinsics fy", fy, FOCAL_PX_RANGE)?;
        range("estimated_intrinsics cx", cx, PIXEL_RANGE)?;
        range("estimated_intrinsics cy", cy, PIXEL_RANGE)?;
        for (key, px) in [
            ("s_init_px", &self.s_init_px),
            ("s_desired_px", &self.s_desired_px),
        ] {
            for v in px.iter().flatten() {
                range(key, *v, PIXEL_RANGE)?;
            }
        }
        for v in &self.rho_desired {
            range("rho_desired", *v, RHO_RANGE)?;
        }
        range("duration_s", self.duration_s, (0.0, MAX_DURATION_S))?;
        range("goal_blend_px", self.goal_blend_px, (0.0, PIXEL_RANGE.1))?;
        if self.regulation_only {
            return Ok(());
        }
        let spline = self.spline()?;
        if spline.dim() != 3 * n {
            return err(format!(
                "spline has {} components, expected 3n = {}",
                spline.dim(),
                3 * n
            ));
        }
        // every piece bounded over its interval: |d| + |c| tau + |b| tau^2 + |a| tau^3 (a huge
        // coefficient tracked on before, or hung the law's SVD)
        for (i, sg) in self.segments.iter().enumerate() {
            let tau = sg.t1 - sg.t0;
            for k in 0..3 * n {
                let bound = sg.d[k].abs()
                    + tau * (sg.c[k].abs() + tau * (sg.b[k].abs() + tau * sg.a[k].abs()));
                let (key, cap) = if k < 2 * n {
                    ("pixel", PIXEL_RANGE.1)
                } else {
                    ("depth ratio", RHO_RANGE.1)
                };
                if !(bound <= cap) {
                    return err(format!(
                        "segment {i}, channel {k}: the {key} polynomial reaches {bound:e} over \
                         [{}, {}] s, beyond the range {cap:e}",
                        sg.t0, sg.t1
                    ));
                }
            }
        }
        for (i, s) in self.samples.iter().enumerate() {
            if s.s_px.len() != n || s.rho.len() != n {
                return err(format!("sample {i} has the wrong number of features"));
            }
            if !s.t_s.is_finite() || s.q_rad.iter().any(|v| !v.is_finite()) {
                return err(format!("sample {i} has a non-finite number"));
            }
        }
        if self
            .samples
            .windows(2)
            .any(|w| !(w[1].t_s > w[0].t_s) || w[1].t_s - w[0].t_s > 0.010 + 1e-9)
        {
            return err("samples must be increasing in time and at most 10 ms apart".into());
        }
        Ok(())
    }

    /// The spline s*(t) ++ Psi(t).
    pub fn spline(&self) -> Result<CubicSpline, ReferenceError> {
        CubicSpline::from_segments(self.segments.clone()).map_err(|e| ReferenceError(e.to_string()))
    }

    /// Stores a spline's segments.
    pub fn set_spline(&mut self, spline: &CubicSpline) {
        self.segments = spline.segments().to_vec();
    }

    /// Joint configuration at `t`, linear between the dense samples (held outside them).
    pub fn q_at(&self, t: f64) -> Option<[f64; 5]> {
        let first = self.samples.first()?;
        let last = self.samples.last()?;
        if t <= first.t_s {
            return Some(first.q_rad);
        }
        if t >= last.t_s {
            return Some(last.q_rad);
        }
        let i = self.samples.partition_point(|s| s.t_s <= t);
        let (a, b) = (&self.samples[i - 1], &self.samples[i]);
        let s = (t - a.t_s) / (b.t_s - a.t_s);
        Some(std::array::from_fn(|j| {
            a.q_rad[j] + s * (b.q_rad[j] - a.q_rad[j])
        }))
    }

    /// Parses and validates JSON.
    pub fn from_json(text: &str) -> Result<Reference, ReferenceError> {
        if text.len() > MAX_FILE_BYTES {
            return Err(ReferenceError(format!(
                "{} bytes: a reference file holds at most {MAX_FILE_BYTES}",
                text.len()
            )));
        }
        let r: Reference =
            serde_json::from_str(text).map_err(|e| ReferenceError(format!("JSON: {e}")))?;
        r.validate()?;
        Ok(r)
    }

    /// Pretty JSON.
    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).expect("a reference serialises")
    }
}
