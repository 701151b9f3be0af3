//! The splined reference handed to the daemon, and its owned copy.
//!
//! ## Why a dynamic slice
//! A reference is a header plus `n_segments` cubic segments; a 20 s path sampled every 10 ms has
//! 2000 of them (about 1.9 MB). A fixed-capacity array would have to be sized for the longest path
//! anyone will plan, and every request would then carry (and copy) that worst case, while a short
//! regulation-only reference carries none. So the control service's request payload is a **dynamic
//! slice** `[ReferenceSegment]` (iceoryx2 `initial_max_slice_len` + `AllocationStrategy::
//! PowerOfTwo` on the client), with the [`ReferenceHeader`] in the request's user header
//! ([`crate::ControlRequest`]). One request carries one whole reference, so it is loaded
//! atomically and acknowledged in one response.
//!
//! ## Who owns it
//! The daemon copies the slice out of shared memory into an [`OwnedReference`] (a `Vec`) before it
//! answers, and validates it there. Nothing then depends on the sender (planner, `vservo plan
//! --publish`) staying alive: its shared memory may vanish the moment the response is sent.
//!
//! ## Segment layout
//! Segment `i` spans `[t0_s, t1_s]`; every channel is `A tau^3 + B tau^2 + C tau + D` with
//! `tau = t - t0_s` (Eq. 3.23-3.24, with the `D t` typo of the thesis fixed: NOTES.md), stored as
//! `[A, B, C, D]`. Channels: `s` = `[u_0, v_0, u_1, v_1, ...]` (px) of the first `n_features`
//! features, `rho` = depth ratios `Z_j / d*` (Psi), `q` = joint positions (rad, optional: flag
//! [`reference_flags::HAS_Q`]). Unused channels are zero.

use crate::msg::{read_text, write_text};
use crate::{MAX_FEATURES, N_JOINTS};
use iceoryx2::prelude::ZeroCopySend;

/// Number of image-coordinate channels (`2 * MAX_FEATURES`).
pub const MAX_S_CHANNELS: usize = 2 * MAX_FEATURES;

/// Bits of [`ReferenceHeader::flags`].
pub mod reference_flags {
    /// The segments carry the joint path `q(t)`.
    pub const HAS_Q: u32 = 1 << 0;
    /// No trajectory: regulate to `s_desired_px` (classical IBVS). `n_segments` may be 0.
    pub const REGULATION_ONLY: u32 = 1 << 1;
}

/// Header of a reference (the user header of a LoadReference request).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("vservo/ReferenceHeader/v2")]
pub struct ReferenceHeader {
    /// Content hash ([`OwnedReference::content_id`]); set by [`OwnedReference::new`].
    pub reference_id: u64,
    /// Number of features (1..=MAX_FEATURES).
    pub n_features: u32,
    /// Number of segments in the request's slice.
    pub n_segments: u32,
    /// [`reference_flags`] bits.
    pub flags: u32,
    /// Reserved, 0.
    pub reserved: u32,
    /// End time of the last segment (s); 0 for regulation only.
    pub duration_s: f64,
    /// Estimated intrinsics `[fx, fy, cx, cy]` (px) the plan was made with.
    pub intrinsics_px: [f64; 4],
    /// Estimated desired depth d* (m).
    pub d_star_m: f64,
    /// The initial image (px), `[u_0, v_0, ...]`.
    pub s_initial_px: [f64; MAX_S_CHANNELS],
    /// The measured desired image (px); the last sample of s*(t).
    pub s_desired_px: [f64; MAX_S_CHANNELS],
    /// Depth ratios at the desired pose.
    pub rho_desired: [f64; MAX_FEATURES],
    /// Scenario name, NUL-padded UTF-8.
    pub scenario: [u8; 64],
}

impl Default for ReferenceHeader {
    fn default() -> Self {
        ReferenceHeader {
            reference_id: 0,
            n_features: 0,
            n_segments: 0,
            flags: 0,
            reserved: 0,
            duration_s: 0.0,
            intrinsics_px: [0.0; 4],
            d_star_m: 0.0,
            s_initial_px: [0.0; MAX_S_CHANNELS],
            s_desired_px: [0.0; MAX_S_CHANNELS],
            rho_desired: [0.0; MAX_FEATURES],
            scenario: [0; 64],
        }
    }
}

impl ReferenceHeader {
    /// The scenario name.
    pub fn scenario_name(&self) -> String {
        read_text(&self.scenario)
    }
    /// Sets the scenario name (truncated to 64 bytes).
    pub fn set_scenario_name(&mut self, name: &str) {
        write_text(&mut self.scenario, name);
    }
}

/// One cubic segment of every channel (see the module docs for the layout).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("vservo/ReferenceSegment/v2")]
pub struct ReferenceSegment {
    /// Start time (s).
    pub t0_s: f64,
    /// End time (s).
    pub t1_s: f64,
    /// Image channels `[A, B, C, D]` (px).
    pub s: [[f64; 4]; MAX_S_CHANNELS],
    /// Depth-ratio channels.
    pub rho: [[f64; 4]; MAX_FEATURES],
    /// Joint channels (rad).
    pub q: [[f64; 4]; N_JOINTS],
}

impl Default for ReferenceSegment {
    fn default() -> Self {
        ReferenceSegment {
            t0_s: 0.0,
            t1_s: 0.0,
            s: [[0.0; 4]; MAX_S_CHANNELS],
            rho: [[0.0; 4]; MAX_FEATURES],
            q: [[0.0; 4]; N_JOINTS],
        }
    }
}

/// Most segments of one reference (`model::reference::MAX_SEGMENTS`, checked equal in the
/// daemon): about 94 MB in this form.
pub const MAX_SEGMENTS: usize = 100_000;

/// Why a reference was refused.
#[derive(Debug, Clone, PartialEq)]
pub enum ReferenceError {
    /// More than [`MAX_SEGMENTS`] segments.
    TooManySegments(usize),
    /// `n_features` is 0 or above [`MAX_FEATURES`].
    FeatureCount(u32),
    /// `n_segments` differs from the number of segments sent.
    SegmentCount { header: u32, actual: usize },
    /// No segments and not regulation-only.
    Empty,
    /// A NaN or infinity in the named field.
    NotFinite(&'static str),
    /// Segment `i` does not start where segment `i-1` ends, or is empty, or segment 0 does not
    /// start at 0.
    Timing(usize),
    /// d* or a focal length is not positive.
    Parameters,
    /// `reference_id` does not match the content (corrupted or built by hand).
    IdMismatch { header: u64, content: u64 },
}

impl std::fmt::Display for ReferenceError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ReferenceError::FeatureCount(n) => {
                write!(f, "n_features = {n}, must be 1..={MAX_FEATURES}")
            }
            ReferenceError::SegmentCount { header, actual } => {
                write!(f, "header says {header} segments, {actual} sent")
            }
            ReferenceError::TooManySegments(n) => {
                write!(f, "{n} segments, at most {MAX_SEGMENTS}")
            }
            ReferenceError::Empty => write!(f, "no segments and not regulation-only"),
            ReferenceError::NotFinite(what) => write!(f, "NaN or infinity in {what}"),
            ReferenceError::Timing(i) => write!(
                f,
                "segment {i}: times must start at 0, increase, and join the previous segment"
            ),
            ReferenceError::Parameters => {
                write!(f, "d* and the focal lengths must be positive")
            }
            ReferenceError::IdMismatch { header, content } => write!(
                f,
                "reference_id {header:#018x} does not match the content {content:#018x}"
            ),
        }
    }
}

impl std::error::Error for ReferenceError {}

/// A validated reference the daemon owns (copied out of shared memory).
#[derive(Debug, Clone, PartialEq)]
pub struct OwnedReference {
    pub header: ReferenceHeader,
    pub segments: Vec<ReferenceSegment>,
}

/// Tolerance on segment joints (s).
const JOIN_TOL_S: f64 = 1e-9;

impl OwnedReference {
    /// Builds a reference to send: sets `n_segments`, `duration_s` and `reference_id`, then
    /// validates.
    pub fn new(
        mut header: ReferenceHeader,
        segments: Vec<ReferenceSegment>,
    ) -> Result<OwnedReference, ReferenceError> {
        header.n_segments =
            u32::try_from(segments.len()).map_err(|_| ReferenceError::SegmentCount {
                header: u32::MAX,
                actual: segments.len(),
            })?;
        header.duration_s = segments.last().map_or(0.0, |s| s.t1_s);
        header.reference_id = Self::content_id(&header, &segments);
        let r = OwnedReference { header, segments };
        r.validate()?;
        Ok(r)
    }

    /// Copies a received reference out of shared memory and validates it (including the id).
    pub fn from_wire(
        header: &ReferenceHeader,
        segments: &[ReferenceSegment],
    ) -> Result<OwnedReference, ReferenceError> {
        // never copy more than a reference may hold
        if segments.len() > MAX_SEGMENTS {
            return Err(ReferenceError::TooManySegments(segments.len()));
        }
        let r = OwnedReference {
            header: *header,
            segments: segments.to_vec(),
        };
        r.validate()?;
        Ok(r)
    }

    /// Number of features.
    pub fn n_features(&self) -> usize {
        self.header.n_features as usize
    }

    /// Duration (s).
    pub fn duration_s(&self) -> f64 {
        self.header.duration_s
    }

    /// True for a regulation-only reference.
    pub fn is_regulation_only(&self) -> bool {
        self.header.flags & reference_flags::REGULATION_ONLY != 0
    }

    /// The 64-bit FNV-1a hash of every field but `reference_id` (floats by their bits).
    pub fn content_id(header: &ReferenceHeader, segments: &[ReferenceSegment]) -> u64 {
        let mut h = Fnv::new();
        h.u64(u64::from(header.n_features));
        h.u64(u64::from(header.n_segments));
        h.u64(u64::from(header.flags));
        h.f64(header.duration_s);
        header.intrinsics_px.iter().for_each(|&x| h.f64(x));
        h.f64(header.d_star_m);
        header.s_initial_px.iter().for_each(|&x| h.f64(x));
        header.s_desired_px.iter().for_each(|&x| h.f64(x));
        header.rho_desired.iter().for_each(|&x| h.f64(x));
        h.bytes(&header.scenario);
        for s in segments {
            h.f64(s.t0_s);
            h.f64(s.t1_s);
            for c in s.s.iter().chain(s.rho.iter()).chain(s.q.iter()) {
                c.iter().for_each(|&x| h.f64(x));
            }
        }
        h.finish()
    }

    /// Checks counts, finiteness, timing, parameters and the id.
    pub fn validate(&self) -> Result<(), ReferenceError> {
        let h = &self.header;
        if h.n_features == 0 || h.n_features as usize > MAX_FEATURES {
            return Err(ReferenceError::FeatureCount(h.n_features));
        }
        if self.segments.len() > MAX_SEGMENTS {
            return Err(ReferenceError::TooManySegments(self.segments.len()));
        }
        if h.n_segments as usize != self.segments.len() {
            return Err(ReferenceError::SegmentCount {
                header: h.n_segments,
                actual: self.segments.len(),
            });
        }
        if self.segments.is_empty() && !self.is_regulation_only() {
            return Err(ReferenceError::Empty);
        }
        let finite = |xs: &[f64]| xs.iter().all(|x| x.is_finite());
        if !finite(&[h.duration_s, h.d_star_m]) || !finite(&h.intrinsics_px) {
            return Err(ReferenceError::NotFinite("header parameters"));
        }
        if !finite(&h.s_initial_px) || !finite(&h.s_desired_px) || !finite(&h.rho_desired) {
            return Err(ReferenceError::NotFinite("header images"));
        }
        if !(h.d_star_m > 0.0 && h.intrinsics_px[0] > 0.0 && h.intrinsics_px[1] > 0.0) {
            return Err(ReferenceError::Parameters);
        }
        let mut t_prev = 0.0;
        for (i, s) in self.segments.iter().enumerate() {
            if !finite(&[s.t0_s, s.t1_s]) {
                return Err(ReferenceError::NotFinite("segment times"));
            }
            if (s.t0_s - t_prev).abs() > JOIN_TOL_S || s.t1_s <= s.t0_s {
                return Err(ReferenceError::Timing(i));
            }
            t_prev = s.t1_s;
            let coeffs_finite =
                s.s.iter()
                    .chain(s.rho.iter())
                    .chain(s.q.iter())
                    .all(|c| finite(c));
            if !coeffs_finite {
                return Err(ReferenceError::NotFinite("segment coefficients"));
            }
        }
        if (h.duration_s - t_prev).abs() > JOIN_TOL_S {
            return Err(ReferenceError::Timing(self.segments.len()));
        }
        let content = Self::content_id(h, &self.segments);
        if content != h.reference_id {
            return Err(ReferenceError::IdMismatch {
                header: h.reference_id,
                content,
            });
        }
        Ok(())
    }
}

/// 64-bit FNV-1a.
struct Fnv(u64);

impl Fnv {
    fn new() -> Fnv {
        Fnv(0xcbf2_9ce4_8422_2325)
    }
    fn bytes(&mut self, b: &[u8]) {
        for &x in b {
            self.0 ^= u64::from(x);
            self.0 = self.0.wrapping_mul(0x0100_0000_01b3);
        }
    }
    fn u64(&mut self, v: u64) {
        self.bytes(&v.to_le_bytes());
    }
    fn f64(&mut self, v: f64) {
        self.u64(v.to_bits());
    }
    fn finish(&self) -> u64 {
        self.0
    }
}
