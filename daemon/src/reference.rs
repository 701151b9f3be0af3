//! The two forms a reference travels in, converted to the controller's [`RunReference`]:
//! - the JSON reference file ([`model::Reference`], `vservo-daemon --reference FILE`), by
//!   [`from_model`];
//! - the shared-memory form of the control service ([`ipc_schema::OwnedReference`]), by
//!   [`from_wire`].
//!
//! [`to_wire`] converts a file into the shared-memory form (what `vservo plan --publish` sends);
//! the two paths give the same [`RunReference::id`], the wire's content hash.

use control::reference::{RunReference, RunReferenceError};
use ipc_schema::{reference_flags, OwnedReference, ReferenceHeader, ReferenceSegment};
use model::spline::{CubicSpline, Segment};
use model::Intrinsics;

const _: () = assert!(ipc_schema::reference::MAX_SEGMENTS == model::reference::MAX_SEGMENTS);

fn rerr<T>(m: impl Into<String>) -> Result<T, RunReferenceError> {
    Err(RunReferenceError(m.into()))
}

/// From a reference file (validated once, by [`RunReference::from_file`]), with the id of its
/// wire form.
pub fn from_model(r: &model::Reference) -> Result<RunReference, RunReferenceError> {
    let mut run = RunReference::from_file(r, 0)?;
    run.id = to_wire(r)?.header.reference_id;
    Ok(run)
}

/// From the shared-memory form (already copied out and validated by ipc-schema).
pub fn from_wire(w: &OwnedReference) -> Result<RunReference, RunReferenceError> {
    w.validate().map_err(|e| RunReferenceError(e.to_string()))?;
    let h = &w.header;
    let n = w.n_features();
    let px = |a: &[f64]| -> Vec<[f64; 2]> { (0..n).map(|j| [a[2 * j], a[2 * j + 1]]).collect() };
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
    RunReference::from_parts(h.reference_id, file, spline)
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
