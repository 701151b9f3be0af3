//! [`CycleView`]: the fields of a cycle record that the summary reads, without allocating.
//! Parsed from the JSON by serde or, faster, by [`crate::fastview::parse`].

use crate::record::{over_limit, CycleRecord, JsonPoint, Timing, MAX_FEATURES};
use control::{Fault, LawUsed, Mode};
use serde::de::{Deserializer, Visitor};
use serde::Deserialize;

/// Most features a record can carry: the schema's [`MAX_FEATURES`] (a record with more is
/// refused by the reader).
pub const MAX_N: usize = MAX_FEATURES;

/// The feature-state letters of a record (`CycleRecord::fs`), without allocating.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Letters {
    pub n: usize,
    pub c: [u8; MAX_N],
}

impl<'de> Deserialize<'de> for Letters {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl Visitor<'_> for V {
            type Value = Letters;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a string of feature-state letters")
            }
            fn visit_str<E: serde::de::Error>(self, s: &str) -> Result<Letters, E> {
                if s.len() > MAX_N {
                    return Err(over_limit("fs", s.len(), "bytes", MAX_N));
                }
                Ok(Letters::of(s))
            }
        }
        d.deserialize_str(V)
    }
}

impl Letters {
    /// The letters of `s` (the first [`MAX_N`]).
    pub fn of(s: &str) -> Letters {
        let mut l = Letters::default();
        for (i, b) in s.bytes().take(MAX_N).enumerate() {
            l.c[i] = b;
            l.n = i + 1;
        }
        l
    }
}

/// The measured features of a record (`CycleRecord::s_px`), without allocating.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Points {
    pub n: usize,
    pub p: [Option<[f64; 2]>; MAX_N],
}

impl<'de> Deserialize<'de> for Points {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        // the record's own bounded parse: more than MAX_N points is an error naming s_px
        let v = crate::record::de::bounded_seq::<D, JsonPoint>(d, "s_px")?;
        let mut p = Points::default();
        for x in v {
            p.p[p.n] = x.0;
            p.n += 1;
        }
        Ok(p)
    }
}

/// The fields of a [`CycleRecord`] the summary reads: a projection of that type (same field
/// names and field types from `daemon`), parsed straight from the JSON with the other fields
/// skipped unparsed, which makes `inspect` several times faster. A test checks that it equals
/// the projection of the full record, so a change in the record breaks the test, not the tool.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
pub struct CycleView {
    // absent values are omitted keys (record version 3) or null (version 2): both read as None
    pub cycle: u64,
    pub t_s: f64,
    pub mode: Mode,
    pub fault: Option<Fault>,
    pub law: LawUsed,
    pub fs: Letters,
    pub s_px: Points,
    pub err_max_px: Option<f64>,
    pub twist_unrealised: [f64; 6],
    pub q: Option<[f64; 5]>,
    pub plant_flags: u32,
    pub clearance_m: Option<f64>,
    pub timing: Option<Timing>,
}

impl From<&CycleRecord> for CycleView {
    fn from(r: &CycleRecord) -> CycleView {
        let mut s_px = Points::default();
        for x in r.s_px.iter().take(MAX_N) {
            s_px.p[s_px.n] = *x;
            s_px.n += 1;
        }
        CycleView {
            cycle: r.cycle,
            t_s: r.t_s,
            mode: r.mode,
            fault: r.fault,
            law: r.law,
            fs: Letters::of(&r.fs),
            s_px,
            err_max_px: r.err_max_px,
            twist_unrealised: r.twist_unrealised,
            q: r.q,
            plant_flags: r.plant_flags,
            clearance_m: r.clearance_m,
            timing: r.timing,
        }
    }
}
