//! The reference a run tracks, as the controller holds it: one C2 cubic spline of
//! `[u_1, v_1, ..., u_n, v_n, rho_1, ..., rho_n]` (the layout of [`model::Reference`]), the
//! desired image and depth ratios, the estimated intrinsics and d* the plan was made with.
//!
//! The reference travels as a JSON file ([`model::Reference`]) or in the shared-memory form of
//! the daemon's control service; the daemon's `reference` module converts both and supplies the
//! id (the wire form's content hash), so both paths give the same [`RunReference::id`].

use model::spline::CubicSpline;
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
    /// Content hash of the wire form (`ipc_schema::OwnedReference::content_id`).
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
    /// From a reference file (validated here), with its id (the wire form's content hash).
    pub fn from_file(r: &model::Reference, id: u64) -> Result<RunReference, RunReferenceError> {
        let spline = if r.regulation_only {
            None
        } else {
            Some(r.spline().map_err(|e| RunReferenceError(e.0))?)
        };
        Self::from_parts(id, r.clone(), spline)
    }

    /// From the file form and its spline (`None`: regulation only), validated
    /// ([`model::Reference::validate`]: every path, the file, the control service and SIGHUP,
    /// comes through here) and checked for what the controller needs: at least 4 features, a
    /// spline of `3 n` channels from t = 0, positive depth ratios, a non-degenerate desired
    /// plane.
    pub fn from_parts(
        id: u64,
        file: model::Reference,
        spline: Option<CubicSpline>,
    ) -> Result<RunReference, RunReferenceError> {
        file.validate().map_err(|e| RunReferenceError(e.0))?;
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
    let svd = model::linalg::svd(m, false, true).ok()?;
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
