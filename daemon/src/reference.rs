//! The reference a run tracks, as the controller holds it: one C2 cubic spline of
//! `[u_1, v_1, ..., u_n, v_n, rho_1, ..., rho_n]` (the layout of [`model::Reference`]), the
//! desired image and depth ratios, the estimated intrinsics and d* the plan was made with.
//!
//! It is built from either of the two forms a reference travels in:
//! - the JSON reference file ([`model::Reference`], `vservo-daemon --reference FILE`), or
//! - the shared-memory form of the control service ([`ipc_schema::OwnedReference`]).
//!
//! [`to_wire`] converts a file into the shared-memory form (what `vservo plan --publish` sends);
//! the two paths give the same [`RunReference::id`], the wire's content hash.

use ipc_schema::{reference_flags, OwnedReference, ReferenceHeader, ReferenceSegment};
use model::spline::{CubicSpline, Segment};
use model::Intrinsics;
use nalgebra::{Point3, Vector3};

/// A reference that cannot be run.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("reference: {0}")]
pub struct RunReferenceError(pub String);

fn rerr<T>(m: impl Into<String>) -> Result<T, RunReferenceError> {
    Err(RunReferenceError(m.into()))
}

/// The reference of a run (immutable while the run lasts).
#[derive(Debug, Clone)]
pub struct RunReference {
    /// Content hash of the wire form ([`OwnedReference::content_id`]).
    pub id: u64,
    /// Scenario the plan was made for.
    pub scenario: String,
    /// Number of features `n`.
    pub n: usize,
    /// Estimated intrinsics `C^` the plan was made with (used by the controller too).
    pub intrinsics: Intrinsics,
    /// Estimated desired depth `d*^` (m).
    pub d_star_m: f64,
    /// Initial image (px).
    pub s_init_px: Vec<[f64; 2]>,
    /// Measured desired image (px).
    pub s_desired_px: Vec<[f64; 2]>,
    /// Depth ratios at the desired pose `Z*_j / d*`.
    pub rho_desired: Vec<f64>,
    /// `s*(t) ++ Psi(t)`; `None` for regulation only.
    pub spline: Option<CubicSpline>,
    /// End of `s*(t)` (s); 0 for regulation only.
    pub duration_s: f64,
    /// Unit normal of the target plane in the desired camera frame, from the desired image and
    /// `rho_desired` (`M*_j = rho_j d* m*_j`); the hint that picks the homography decomposition
    /// when the current depths are estimated (classical IBVS, current/mean interaction).
    pub normal_desired: Vector3<f64>,
    /// The file form, when the reference came from a file or was converted to one.
    pub file: model::Reference,
    /// `file` as compact JSON, made once (the log attaches it to every file).
    pub json: std::sync::Arc<str>,
}

impl RunReference {
    /// From a reference file (validated here).
    pub fn from_model(r: &model::Reference) -> Result<RunReference, RunReferenceError> {
        r.validate().map_err(|e| RunReferenceError(e.to_string()))?;
        let wire = to_wire(r)?;
        let spline = if r.regulation_only {
            None
        } else {
            Some(r.spline().map_err(|e| RunReferenceError(e.to_string()))?)
        };
        Self::build(wire.header.reference_id, r.clone(), spline)
    }

    /// From the shared-memory form (already copied out and validated by ipc-schema).
    pub fn from_wire(w: &OwnedReference) -> Result<RunReference, RunReferenceError> {
        w.validate().map_err(|e| RunReferenceError(e.to_string()))?;
        let h = &w.header;
        let n = w.n_features();
        let px =
            |a: &[f64]| -> Vec<[f64; 2]> { (0..n).map(|j| [a[2 * j], a[2 * j + 1]]).collect() };
        let regulation_only = w.is_regulation_only();
        let spline = if regulation_only || w.segments.is_empty() {
            None
        } else {
            let segs = w
                .segments
                .iter()
                .map(|s| {
                    let mut a = Vec::with_capacity(3 * n);
                    let mut b = Vec::with_capacity(3 * n);
                    let mut c = Vec::with_capacity(3 * n);
                    let mut d = Vec::with_capacity(3 * n);
                    for ch in s.s[..2 * n].iter().chain(s.rho[..n].iter()) {
                        a.push(ch[0]);
                        b.push(ch[1]);
                        c.push(ch[2]);
                        d.push(ch[3]);
                    }
                    Segment {
                        t0: s.t0_s,
                        t1: s.t1_s,
                        a,
                        b,
                        c,
                        d,
                    }
                })
                .collect();
            Some(CubicSpline::from_segments(segs).map_err(|e| RunReferenceError(e.to_string()))?)
        };
        let [fx, fy, cx, cy] = h.intrinsics_px;
        let k = Intrinsics { fx, fy, cx, cy };
        let mut file = model::Reference::regulation_only(
            &h.scenario_name(),
            &k,
            h.d_star_m,
            px(&h.s_initial_px),
            px(&h.s_desired_px),
            h.rho_desired[..n].to_vec(),
        );
        if let Some(sp) = &spline {
            file.regulation_only = false;
            file.duration_s = h.duration_s;
            file.set_spline(sp);
        }
        Self::build(h.reference_id, file, spline)
    }

    fn build(
        id: u64,
        file: model::Reference,
        spline: Option<CubicSpline>,
    ) -> Result<RunReference, RunReferenceError> {
        let n = file.n_features();
        if n < 4 {
            return rerr(format!(
                "{n} features: the controller needs at least 4 (homography, rank of L)"
            ));
        }
        if let Some(sp) = &spline {
            if sp.dim() != 3 * n {
                return rerr(format!(
                    "spline has {} components, expected {}",
                    sp.dim(),
                    3 * n
                ));
            }
            if sp.t_start().abs() > 1e-9 {
                return rerr("the spline must start at t = 0");
            }
        }
        if file.rho_desired.iter().any(|r| r.is_nan() || *r <= 0.0) {
            return rerr("rho_desired must be positive (points in front of the camera)");
        }
        let k = file.intrinsics();
        let pts: Vec<Point3<f64>> = file
            .s_desired_px
            .iter()
            .zip(&file.rho_desired)
            .map(|(p, r)| {
                let m = k.normalize(&nalgebra::Point2::new(p[0], p[1]));
                Point3::new(m.x, m.y, 1.0) * (r * file.d_star_m)
            })
            .collect();
        let normal_desired = plane_normal_towards_plane(&pts)
            .ok_or_else(|| RunReferenceError("the desired points are degenerate".into()))?;
        let duration_s = spline.as_ref().map_or(0.0, |s| s.t_end());
        Ok(RunReference {
            id,
            scenario: file.scenario.clone(),
            n,
            intrinsics: k,
            d_star_m: file.d_star_m,
            s_init_px: file.s_init_px.clone(),
            s_desired_px: file.s_desired_px.clone(),
            rho_desired: file.rho_desired.clone(),
            spline,
            duration_s,
            normal_desired,
            json: serde_json::to_string(&file)
                .map_err(|e| RunReferenceError(e.to_string()))?
                .into(),
            file,
        })
    }

    /// True when the reference holds only the desired image.
    pub fn regulation_only(&self) -> bool {
        self.spline.is_none()
    }
}

/// Unit normal of the best-fit plane through `pts` (camera frame), pointing from the camera
/// towards the plane (`n . M > 0`).
fn plane_normal_towards_plane(pts: &[Point3<f64>]) -> Option<Vector3<f64>> {
    let c = pts.iter().fold(Vector3::zeros(), |a, p| a + p.coords) / pts.len() as f64;
    let m = nalgebra::DMatrix::from_fn(pts.len(), 3, |i, j| pts[i].coords[j] - c[j]);
    let svd = m.svd(false, true);
    let vt = svd.v_t?;
    let (imin, _) = svd
        .singular_values
        .iter()
        .enumerate()
        .min_by(|a, b| a.1.total_cmp(b.1))?;
    let mut n = Vector3::new(vt[(imin, 0)], vt[(imin, 1)], vt[(imin, 2)]);
    if n.norm().is_nan() || n.norm() <= 0.0 {
        return None;
    }
    if n.dot(&c) < 0.0 {
        n = -n;
    }
    Some(n.normalize())
}

/// The shared-memory form of a reference file, as `vservo plan --publish` sends it.
///
/// The joint path is not sent (the daemon does not need it; `HAS_Q` is clear).
pub fn to_wire(r: &model::Reference) -> Result<OwnedReference, RunReferenceError> {
    let n = r.n_features();
    if n == 0 || n > ipc_schema::MAX_FEATURES {
        return rerr(format!(
            "{n} features, at most {}",
            ipc_schema::MAX_FEATURES
        ));
    }
    let mut h = ReferenceHeader {
        n_features: n as u32,
        intrinsics_px: r.estimated_intrinsics,
        d_star_m: r.d_star_m,
        ..ReferenceHeader::default()
    };
    h.set_scenario_name(&r.scenario);
    for j in 0..n {
        h.s_initial_px[2 * j] = r.s_init_px[j][0];
        h.s_initial_px[2 * j + 1] = r.s_init_px[j][1];
        h.s_desired_px[2 * j] = r.s_desired_px[j][0];
        h.s_desired_px[2 * j + 1] = r.s_desired_px[j][1];
        h.rho_desired[j] = r.rho_desired[j];
    }
    let mut segments = Vec::new();
    if r.regulation_only {
        h.flags |= reference_flags::REGULATION_ONLY;
    } else {
        for s in &r.segments {
            if s.a.len() != 3 * n || s.b.len() != 3 * n || s.c.len() != 3 * n || s.d.len() != 3 * n
            {
                return rerr("a segment has the wrong number of components");
            }
            let mut seg = ReferenceSegment {
                t0_s: s.t0,
                t1_s: s.t1,
                ..ReferenceSegment::default()
            };
            for i in 0..3 * n {
                let coeffs = [s.a[i], s.b[i], s.c[i], s.d[i]];
                if i < 2 * n {
                    seg.s[i] = coeffs;
                } else {
                    seg.rho[i - 2 * n] = coeffs;
                }
            }
            segments.push(seg);
        }
    }
    OwnedReference::new(h, segments).map_err(|e| RunReferenceError(e.to_string()))
}
