//! The per-cycle log record and the other messages of the MCAP log, defined once here and read
//! by the tools (`vservo inspect / plot / export`) and served live by `vservo view`.
//!
//! Every message is JSON (`message_encoding = "json"`) with a JSON Schema (`schema encoding =
//! "jsonschema"`), so Foxglove and Lichtblick open the file as it is. Topics:
//!
//! | topic | schema | rate | payload |
//! |---|---|---|---|
//! | [`TOPIC_CYCLE`] | `vservo.Cycle` | every cycle | [`CycleRecord`] |
//! | [`TOPIC_POSE`] | `foxglove.PoseInFrame` | every [`POSE_EVERY`] cycles | [`PoseInFrame`] (camera in `base`) |
//! | [`TOPIC_EVENT`] | `vservo.Event` | on change | [`EventRecord`] |
//! | [`TOPIC_SCENE`] | `foxglove.SceneUpdate` | once per file, at the run's start | [`SceneUpdate`] (obstacles, target) |
//!
//! ## Time
//! - The record's `t_s` (and an event's `t_s`) is the **run clock**: seconds since the run's
//!   first cycle (CLOCK_MONOTONIC in realtime, `tick * 1 ms` in lockstep, minus the start).
//! - A message's `log_time` and `publish_time` are **UNIX time** (ns): the run's start
//!   (`RunInfo::start_unix_ns`, taken when the run started) plus `t_s` ([`log_time_ns`]).
//! - `PoseInFrame.timestamp` and the scene's timestamps are the message's `log_time` (UNIX),
//!   so Foxglove shows them on the log's time line.
//! - `sequence` is the cycle number (mod 2^32).
//!
//! ## Foxglove-ready (record version 3)
//! The schemas keep to what Foxglove's and Lichtblick's JSON Schema parser accepts
//! (`parseJsonSchema`): one `type` string per schema, `items` a single schema, no arrays of
//! arrays, every property typed. A value that is absent is an omitted key, never `null`; a
//! feature without a measurement is `{}`. So every field is reachable by a message path:
//! `/vservo/cycle.e_px[0].norm`, `/vservo/cycle.err_max_px`, `/vservo/cycle.q_rel[2]`,
//! `/vservo/cycle.twist[3]`. Version 2 logs (points as `[u, v]`, absent values `null`) read
//! into the same [`CycleRecord`]: the deserialisers take both shapes, and what version 2 did not
//! store (`e_px`, `q_rel`) reads as empty.
//!
//! The cycle record is kept lean, as it is most of the file and of `vservo inspect`'s work:
//! every number is written rounded to its field's resolution ([`RES_PX`], [`RES_PX_S`],
//! [`RES_ERR_PX`], [`RES_RAD`], [`RES_RAD_S`], [`RES_S`]; rounded again at serialisation, so a
//! record built by hand is as short), and absent values are left out.

use control::{CmdMode, Fault, FeatState, Inputs, LawUsed, Mode, Outputs};
use serde::{Deserialize, Serialize};

/// Most features a record holds: the controller's (`control::MAX_FEATURES`, equal to the wire's
/// `ipc_schema::MAX_FEATURES`), not a copy. The readers refuse a record with more `fs` letters
/// or more points in `s_px`, `s_star_px`, `s_star_dot_px_s` or `e_px` (the schema's `maxLength`
/// and `maxItems`), so no tool sizes its work by a damaged or hostile record.
pub use control::MAX_FEATURES;

/// Most bytes of a free text in a message: an event's `detail`, a pose's `frame_id` (the
/// schemas' `maxLength`). vservo writes under 700 (a guard's detail with two clearances printed
/// in full at f64::MAX); the readers refuse longer ones.
pub const MAX_TEXT_BYTES: usize = 1024;

/// Topic of [`CycleRecord`].
pub const TOPIC_CYCLE: &str = "/vservo/cycle";
/// Topic of the camera pose.
pub const TOPIC_POSE: &str = "/vservo/camera_pose";
/// Topic of [`EventRecord`].
pub const TOPIC_EVENT: &str = "/vservo/event";
/// Topic of the scene (obstacles and target, `foxglove.SceneUpdate`).
pub const TOPIC_SCENE: &str = "/vservo/scene";
/// The pose is written every this many cycles (100 Hz at 1 kHz).
pub const POSE_EVERY: u64 = 10;
/// Version of the record layout, in the file's metadata as `record_version`.
/// 2: numbers at the `RES_*` resolutions, `fault` and `timing` omitted when absent.
/// 3: Foxglove-ready (points `{u, v}`, a missing one `{}`, no `null`: absent values omitted),
/// `e_px` and `q_rel` stored, pose timestamps in UNIX time, the scene topic.
pub const RECORD_VERSION: u32 = 3;

/// The `log_time` (UNIX ns) of a message at run time `t_s`, in a run that started at UNIX time
/// `start_unix_ns`: the one conversion between the run clock and the log's time base.
pub fn log_time_ns(start_unix_ns: u64, t_s: f64) -> u64 {
    start_unix_ns.saturating_add((t_s.max(0.0) * 1e9).round() as u64)
}

/// Timing of one realtime cycle (absent in lockstep: the loop there follows the plant).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Timing {
    /// Wake-up minus the cycle's absolute deadline (ns); >= 0 in practice.
    pub late_ns: i64,
    /// Wake-up minus the previous wake-up (ns).
    pub period_ns: u64,
    /// Read + update + write of this cycle, up to the log hand-off (ns).
    pub compute_ns: u64,
    /// The loop woke more than one period late (a deadline miss).
    pub miss: bool,
}

/// One control cycle: what `vservo plot` and a Foxglove plot need. Points are `[u, v]` here and
/// `{u, v}` in the JSON (`{}` when absent); `None` fields are omitted from the JSON.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CycleRecord {
    /// Cycle number of the run (0 = first cycle after start).
    pub cycle: u64,
    /// Plant tick of the joint state used (lockstep: the tick this command answers).
    pub tick: u64,
    /// Run clock (s): time since the run started. The message's `log_time` is the run's start
    /// in UNIX time plus this ([`log_time_ns`]).
    #[serde(serialize_with = "ser::time")]
    pub t_s: f64,
    /// Reference time (s), on the reference's own time line: advances with the measured time
    /// (capped like the integration) while tracking, frozen while holding.
    #[serde(serialize_with = "ser::time")]
    pub t_ref_s: f64,
    /// Measured time since the previous cycle (s), on the run clock.
    #[serde(serialize_with = "ser::time")]
    pub dt_s: f64,
    /// Controller mode after this cycle.
    pub mode: Mode,
    /// Fault reason while in `fault` (omitted otherwise).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fault: Option<Fault>,
    /// Law that produced the command.
    pub law: LawUsed,
    /// Camera frame counter of the features used.
    pub frame: u64,
    /// Age of that frame (s): now minus its capture time, both on the run clock.
    #[serde(serialize_with = "ser::time")]
    pub age_s: f64,
    /// Feature states, one letter each: `v` visible, `o` outside, `c` occluded, `b` behind,
    /// `m` missing. At most [`MAX_FEATURES`] letters.
    #[serde(deserialize_with = "de::fs")]
    pub fs: String,
    /// Measured features (px), `None` (`{}`) when missing or not finite.
    #[serde(serialize_with = "ser::px_opt", deserialize_with = "de::s_px")]
    pub s_px: Vec<Option<[f64; 2]>>,
    /// `s*` at the frame's capture time (px).
    #[serde(serialize_with = "ser::px", deserialize_with = "de::s_star_px")]
    pub s_star_px: Vec<[f64; 2]>,
    /// `ds*/dt` (px/s).
    #[serde(serialize_with = "ser::px_s", deserialize_with = "de::s_star_dot_px_s")]
    pub s_star_dot_px_s: Vec<[f64; 2]>,
    /// The error `e_j = s_j - s*_j` (px, Eq. 2.17) per feature, as the controller computed it;
    /// `None` (`{}`) when the features were not usable. In the JSON each entry also carries
    /// `norm` = `|e_j|`. Empty in version 2 logs.
    #[serde(
        default,
        serialize_with = "ser::err_pts",
        deserialize_with = "de::e_px"
    )]
    pub e_px: Vec<Option<[f64; 2]>>,
    /// Tracking error `max_j |s_j - s*_j|` (px); `None` (omitted) when the features were not
    /// usable.
    #[serde(
        default,
        serialize_with = "ser::err",
        skip_serializing_if = "Option::is_none"
    )]
    pub err_max_px: Option<f64>,
    /// `||s - s*||` (px), over all features; `None` (omitted) as `err_max_px`.
    #[serde(
        default,
        serialize_with = "ser::err",
        skip_serializing_if = "Option::is_none"
    )]
    pub err_norm_px: Option<f64>,
    /// Commanded camera twist `[vx, vy, vz, wx, wy, wz]`, camera frame (m/s, rad/s).
    #[serde(serialize_with = "ser::rate6")]
    pub twist: [f64; 6],
    /// The part of `twist` the arm could not realise (camera frame).
    #[serde(serialize_with = "ser::rate6")]
    pub twist_unrealised: [f64; 6],
    /// Measured joints (rad), `None` (omitted) when missing or not finite.
    #[serde(
        default,
        serialize_with = "ser::joints_opt",
        skip_serializing_if = "Option::is_none"
    )]
    pub q: Option<[f64; 5]>,
    /// Measured joints relative to their limits: `2 (q - lower) / (upper - lower) - 1`, so -1 is
    /// the lower limit, +1 the upper, 0 midway; `None` (omitted) with `q`, and in version 2 logs.
    #[serde(
        default,
        serialize_with = "ser::rel_opt",
        skip_serializing_if = "Option::is_none"
    )]
    pub q_rel: Option<[f64; 5]>,
    /// Commanded joints (rad).
    #[serde(serialize_with = "ser::joints")]
    pub q_cmd: [f64; 5],
    /// Commanded joint velocities (rad/s).
    #[serde(serialize_with = "ser::rate5")]
    pub qdot_cmd: [f64; 5],
    /// The execution guard's certified clearance over the command's predicted motion (m);
    /// omitted when no command was checked (holding).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub clearance_m: Option<f64>,
    /// Command mode.
    pub cmd: CmdMode,
    /// `controller::limited` bits (speed, acceleration, dt cap, depth fallback).
    pub limited: u8,
    /// Raw plant state (`ipc_schema::PlantState`).
    pub plant_state: u32,
    /// Plant flags (`ipc_schema::plant_flags`: collision, at_stop, hold, ...).
    pub plant_flags: u32,
    /// Realtime loop timing; absent (omitted) in lockstep.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub timing: Option<Timing>,
}

/// Rounds to a multiple of `q` (a power of ten below 1) toward zero, so JSON prints few digits
/// and a logged speed or angle never passes a limit (containing 0) that the exact one met; a
/// value already on the grid stays (rounding twice gives the same number); `-0` is written `0`.
fn rnd(v: f64, q: f64) -> f64 {
    let p = 10f64.powi((-q.log10()).round() as i32);
    let x = v * p;
    if !x.is_finite() {
        // |v| beyond f64::MAX / p (or not finite): far coarser than q already; kept, where
        // `x / p` would write an overflow as null
        return v + 0.0;
    }
    let r = x.round();
    let k = if (x - r).abs() <= 4.0 * f64::EPSILON * x.abs() {
        r
    } else {
        x.trunc()
    };
    k / p + 0.0
}

fn rnd_n<const N: usize>(a: &[f64; N], q: f64) -> [f64; N] {
    a.map(|v| rnd(v, q))
}

fn finite<const N: usize>(a: &[f64; N], q: f64) -> Option<[f64; N]> {
    a.iter().all(|v| v.is_finite()).then(|| rnd_n(a, q))
}

fn fin(v: f64, q: f64) -> Option<f64> {
    v.is_finite().then(|| rnd(v, q))
}

/// Resolution of the logged pixels (px).
pub const RES_PX: f64 = 1e-4;
/// Resolution of the logged image speeds `ds*/dt` (px/s).
pub const RES_PX_S: f64 = 1e-3;
/// Resolution of logged times (s): 1 us (the loop's timing is in `timing`, in ns).
pub const RES_S: f64 = 1e-6;
/// Resolution of logged joint angles (rad): 1/60 of an encoder count of the A255 model.
pub const RES_RAD: f64 = 1e-7;
/// Resolution of logged joint speeds (rad/s) and twists (m/s, rad/s).
pub const RES_RAD_S: f64 = 1e-6;
/// Resolution of logged errors (px).
pub const RES_ERR_PX: f64 = 1e-5;
/// Resolution of clearances (m): 1 um.
pub const RES_M: f64 = 1e-6;
/// Clearances are logged up to this (m); a scene without obstacles reports the distance to the
/// floor or the arm itself, which no plot needs beyond a metre.
pub const CLEARANCE_CAP_M: f64 = 1.0;
/// Resolution of the joints relative to their limits (`q_rel`, dimensionless).
pub const RES_REL: f64 = 1e-6;

/// `serialize_with` functions: each field at its resolution, points as `{u, v}` objects.
mod ser {
    use super::*;
    use serde::ser::SerializeMap;
    use serde::Serializer;

    /// A point `{"u": .., "v": ..}` (with `"norm": |p|` when `norm`), `{}` when absent.
    struct Uv<'a>(Option<&'a [f64; 2]>, f64, bool);

    impl Serialize for Uv<'_> {
        fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
            let n = if self.0.is_some() {
                2 + usize::from(self.2)
            } else {
                0
            };
            let mut m = s.serialize_map(Some(n))?;
            if let Some(p) = self.0 {
                let (u, v) = (rnd(p[0], self.1), rnd(p[1], self.1));
                m.serialize_entry("u", &u)?;
                m.serialize_entry("v", &v)?;
                if self.2 {
                    m.serialize_entry("norm", &rnd(u.hypot(v), self.1))?;
                }
            }
            m.end()
        }
    }

    pub fn time<S: Serializer>(v: &f64, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_f64(rnd(*v, RES_S))
    }
    pub fn err<S: Serializer>(v: &Option<f64>, s: S) -> Result<S::Ok, S::Error> {
        v.map(|v| rnd(v, RES_ERR_PX)).serialize(s)
    }
    pub fn px<S: Serializer>(v: &[[f64; 2]], s: S) -> Result<S::Ok, S::Error> {
        s.collect_seq(v.iter().map(|p| Uv(Some(p), RES_PX, false)))
    }
    pub fn px_s<S: Serializer>(v: &[[f64; 2]], s: S) -> Result<S::Ok, S::Error> {
        s.collect_seq(v.iter().map(|p| Uv(Some(p), RES_PX_S, false)))
    }
    pub fn px_opt<S: Serializer>(v: &[Option<[f64; 2]>], s: S) -> Result<S::Ok, S::Error> {
        s.collect_seq(v.iter().map(|p| Uv(p.as_ref(), RES_PX, false)))
    }
    pub fn err_pts<S: Serializer>(v: &[Option<[f64; 2]>], s: S) -> Result<S::Ok, S::Error> {
        s.collect_seq(v.iter().map(|p| Uv(p.as_ref(), RES_ERR_PX, true)))
    }
    pub fn rate6<S: Serializer>(v: &[f64; 6], s: S) -> Result<S::Ok, S::Error> {
        rnd_n(v, RES_RAD_S).serialize(s)
    }
    pub fn rate5<S: Serializer>(v: &[f64; 5], s: S) -> Result<S::Ok, S::Error> {
        rnd_n(v, RES_RAD_S).serialize(s)
    }
    pub fn joints<S: Serializer>(v: &[f64; 5], s: S) -> Result<S::Ok, S::Error> {
        rnd_n(v, RES_RAD).serialize(s)
    }
    pub fn joints_opt<S: Serializer>(v: &Option<[f64; 5]>, s: S) -> Result<S::Ok, S::Error> {
        v.map(|v| rnd_n(&v, RES_RAD)).serialize(s)
    }
    pub fn rel_opt<S: Serializer>(v: &Option<[f64; 5]>, s: S) -> Result<S::Ok, S::Error> {
        v.map(|v| rnd_n(&v, RES_REL)).serialize(s)
    }
}

/// A point of a record as JSON holds it: `{u, v}` or `{}` (version 3), `[u, v]` or `null`
/// (version 2). Keys other than `u` and `v` (the error's `norm`) are skipped.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct JsonPoint(pub Option<[f64; 2]>);

impl<'de> Deserialize<'de> for JsonPoint {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        use serde::de::{Error, IgnoredAny, MapAccess, SeqAccess, Visitor};
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = JsonPoint;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a point {u, v}, {}, [u, v] or null")
            }
            fn visit_unit<E: Error>(self) -> Result<JsonPoint, E> {
                Ok(JsonPoint(None))
            }
            fn visit_none<E: Error>(self) -> Result<JsonPoint, E> {
                Ok(JsonPoint(None))
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut a: A) -> Result<JsonPoint, A::Error> {
                let u: f64 = a
                    .next_element()?
                    .ok_or_else(|| A::Error::invalid_length(0, &self))?;
                let v: f64 = a
                    .next_element()?
                    .ok_or_else(|| A::Error::invalid_length(1, &self))?;
                if a.next_element::<IgnoredAny>()?.is_some() {
                    return Err(A::Error::invalid_length(3, &self));
                }
                Ok(JsonPoint(Some([u, v])))
            }
            fn visit_map<A: MapAccess<'de>>(self, mut a: A) -> Result<JsonPoint, A::Error> {
                let (mut u, mut v) = (None, None);
                while let Some(k) = a.next_key::<std::borrow::Cow<'de, str>>()? {
                    match &*k {
                        "u" => u = Some(a.next_value::<f64>()?),
                        "v" => v = Some(a.next_value::<f64>()?),
                        _ => {
                            a.next_value::<IgnoredAny>()?;
                        }
                    }
                }
                match (u, v) {
                    (Some(u), Some(v)) => Ok(JsonPoint(Some([u, v]))),
                    (None, None) => Ok(JsonPoint(None)),
                    _ => Err(A::Error::custom("a point with only one of u, v")),
                }
            }
        }
        d.deserialize_any(V)
    }
}

/// The error of a field over its schema's limit: `n` items (`unit`) where `limit` are allowed.
pub fn over_limit<E: serde::de::Error>(field: &str, n: usize, unit: &str, limit: usize) -> E {
    E::custom(format!(
        "{field} holds {n} {unit}, more than the {limit} the log's schema allows"
    ))
}

/// `deserialize_with` functions: points in either version's shape, and every array and text
/// bounded by its schema's limit ([`MAX_FEATURES`], [`MAX_TEXT_BYTES`]) while it is parsed: the
/// items past the limit are counted, never stored.
pub(crate) mod de {
    use super::{over_limit, JsonPoint, MAX_FEATURES, MAX_TEXT_BYTES};
    use serde::de::{Error, IgnoredAny, SeqAccess, Visitor};
    use serde::{Deserialize, Deserializer};

    /// An array of at most [`MAX_FEATURES`] `T`s (field `field`).
    pub fn bounded_seq<'de, D: Deserializer<'de>, T: Deserialize<'de>>(
        d: D,
        field: &'static str,
    ) -> Result<Vec<T>, D::Error> {
        struct V<T>(&'static str, std::marker::PhantomData<T>);
        impl<'de, T: Deserialize<'de>> Visitor<'de> for V<T> {
            type Value = Vec<T>;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                write!(f, "an array of at most {MAX_FEATURES} points")
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut a: A) -> Result<Vec<T>, A::Error> {
                let mut v = Vec::new();
                while let Some(x) = a.next_element::<T>()? {
                    v.push(x);
                    if v.len() == MAX_FEATURES {
                        let mut n = v.len();
                        while a.next_element::<IgnoredAny>()?.is_some() {
                            n += 1;
                        }
                        if n > MAX_FEATURES {
                            return Err(over_limit(self.0, n, "points", MAX_FEATURES));
                        }
                        break;
                    }
                }
                Ok(v)
            }
        }
        d.deserialize_seq(V(field, std::marker::PhantomData))
    }

    /// A text of at most `limit` bytes (field `field`).
    pub fn bounded_str<'de, D: Deserializer<'de>>(
        d: D,
        field: &'static str,
        limit: usize,
    ) -> Result<String, D::Error> {
        struct V(&'static str, usize);
        impl Visitor<'_> for V {
            type Value = String;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                write!(f, "a string of at most {} bytes", self.1)
            }
            fn visit_str<E: Error>(self, s: &str) -> Result<String, E> {
                if s.len() > self.1 {
                    return Err(over_limit(self.0, s.len(), "bytes", self.1));
                }
                Ok(s.to_owned())
            }
        }
        d.deserialize_str(V(field, limit))
    }

    fn opt_points<'de, D: Deserializer<'de>>(
        d: D,
        field: &'static str,
    ) -> Result<Vec<Option<[f64; 2]>>, D::Error> {
        Ok(bounded_seq::<D, JsonPoint>(d, field)?
            .into_iter()
            .map(|p| p.0)
            .collect())
    }

    fn points<'de, D: Deserializer<'de>>(
        d: D,
        field: &'static str,
    ) -> Result<Vec<[f64; 2]>, D::Error> {
        bounded_seq::<D, JsonPoint>(d, field)?
            .into_iter()
            .map(|p| p.0.ok_or_else(|| D::Error::custom("a point without u, v")))
            .collect()
    }

    pub fn fs<'de, D: Deserializer<'de>>(d: D) -> Result<String, D::Error> {
        bounded_str(d, "fs", MAX_FEATURES)
    }
    pub fn s_px<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<Option<[f64; 2]>>, D::Error> {
        opt_points(d, "s_px")
    }
    pub fn e_px<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<Option<[f64; 2]>>, D::Error> {
        opt_points(d, "e_px")
    }
    pub fn s_star_px<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<[f64; 2]>, D::Error> {
        points(d, "s_star_px")
    }
    pub fn s_star_dot_px_s<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<[f64; 2]>, D::Error> {
        points(d, "s_star_dot_px_s")
    }
    pub fn detail<'de, D: Deserializer<'de>>(d: D) -> Result<String, D::Error> {
        bounded_str(d, "detail", MAX_TEXT_BYTES)
    }
    pub fn frame_id<'de, D: Deserializer<'de>>(d: D) -> Result<String, D::Error> {
        bounded_str(d, "frame_id", MAX_TEXT_BYTES)
    }
}

impl CycleRecord {
    /// The record of a cycle, from the controller's inputs and outputs and the arm's joint
    /// limits (for `q_rel`). Numbers are rounded to the resolutions [`RES_PX`] (pixels),
    /// [`RES_PX_S`] (px/s), [`RES_ERR_PX`] (errors), [`RES_RAD`] (joints), [`RES_RAD_S`] (joint
    /// speeds, twists), [`RES_REL`] and [`RES_S`] (times), far below what the loop can resolve,
    /// so the JSON stays short and reads back as it was.
    pub fn new(
        cycle: u64,
        inp: &Inputs,
        out: &Outputs,
        robot: &model::Robot,
        timing: Option<Timing>,
    ) -> CycleRecord {
        let n = out.n;
        let f = inp.features.unwrap_or_default();
        let fs: String = (0..n)
            .map(|j| {
                if j < f.n {
                    f.state[j]
                } else {
                    FeatState::Missing
                }
                .letter()
            })
            .collect();
        let s_px = (0..n)
            .map(|j| {
                if j < f.n {
                    finite(&f.px[j], RES_PX)
                } else {
                    None
                }
            })
            .collect();
        let pair = |a: &[f64], j: usize, q| [rnd(a[2 * j], q), rnd(a[2 * j + 1], q)];
        let usable = out.error_norm_px.is_finite();
        let e_px = (0..n)
            .map(|j| {
                usable
                    .then(|| finite(&[out.e[2 * j], out.e[2 * j + 1]], RES_ERR_PX))
                    .flatten()
            })
            .collect();
        let q_meas = inp
            .joints
            .map(|j| j.q)
            .filter(|q| q.iter().all(|v| v.is_finite()));
        let q = q_meas.map(|q| rnd_n(&q, RES_RAD));
        let q_rel = q_meas.map(|q| {
            // -1 at the lower limit, +1 at the upper (limits are validated: lower < upper)
            std::array::from_fn(|i| {
                let (lo, hi) = (robot.lower[i], robot.upper[i]);
                rnd(2.0 * (q[i] - lo) / (hi - lo) - 1.0, RES_REL)
            })
        });
        CycleRecord {
            cycle,
            tick: inp.plant.tick,
            t_s: rnd(out.t_run_s, RES_S),
            t_ref_s: rnd(out.t_ref_s, RES_S),
            dt_s: rnd(out.dt_meas_s, RES_S),
            mode: out.mode,
            fault: out.fault,
            law: out.law,
            frame: f.frame,
            age_s: if inp.features.is_some() {
                rnd((inp.now_s - f.capture_s).max(0.0), RES_S)
            } else {
                0.0
            },
            fs,
            s_px,
            s_star_px: (0..n).map(|j| pair(&out.s_star, j, RES_PX)).collect(),
            s_star_dot_px_s: (0..n).map(|j| pair(&out.s_star_dot, j, RES_PX_S)).collect(),
            e_px,
            err_max_px: if usable {
                fin(out.max_error_px, RES_ERR_PX)
            } else {
                None
            },
            err_norm_px: if usable {
                fin(out.error_norm_px, RES_ERR_PX)
            } else {
                None
            },
            twist: rnd_n(&out.twist, RES_RAD_S),
            twist_unrealised: rnd_n(&out.twist_unrealised, RES_RAD_S),
            q,
            q_rel,
            q_cmd: rnd_n(&out.command.q, RES_RAD),
            qdot_cmd: rnd_n(&out.command.qdot, RES_RAD_S),
            clearance_m: fin(out.clearance_m.min(CLEARANCE_CAP_M), RES_M),
            cmd: out.command.mode,
            limited: out.limited,
            plant_state: inp.plant.state,
            plant_flags: inp.plant.flags,
            timing,
        }
    }

    /// The feature states.
    pub fn feature_states(&self) -> Vec<FeatState> {
        self.fs.chars().map(FeatState::from_letter).collect()
    }

    /// The JSON line of the record without its timing: the deterministic part, equal for the
    /// in-process loop and real processes in lockstep.
    pub fn deterministic_json(&self) -> String {
        let mut r = self.clone();
        r.timing = None;
        serde_json::to_string(&r).expect("a record serialises")
    }
}

/// SHA-256 (hex) over the deterministic JSON lines of `records`, one `\n` after each.
pub fn records_hash<'a>(records: impl IntoIterator<Item = &'a CycleRecord>) -> String {
    use sha2::{Digest, Sha256};
    let mut h = Sha256::new();
    for r in records {
        h.update(r.deterministic_json().as_bytes());
        h.update(b"\n");
    }
    h.finalize().iter().map(|b| format!("{b:02x}")).collect()
}

/// The one event vocabulary of the logs: the serde name of each variant is the word the
/// `event` field holds (`"start"`, `"fault"`, ...). Written by the per-cycle step
/// ([`crate::session::Run`]) and the log writer, read by every tool. A word this build does not
/// know reads as [`EventKind::Unknown`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EventKind {
    /// A run started; detail: the reference id.
    Start,
    /// A fault was entered, or its reason changed while holding; detail: the fault.
    Fault,
    /// A recoverable fault cleared; detail: the mode resumed.
    Recovered,
    /// Every feature came within `converge_px`; detail: the error.
    Converged,
    /// The log writer dropped records (realtime back-pressure); detail: the count so far.
    LogDropped,
    /// The run ended; detail: why, and the outcome.
    End,
    /// A word this build does not know (a newer writer).
    #[serde(other)]
    Unknown,
}

impl std::fmt::Display for EventKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&model::text::name(self))
    }
}

/// What happened (`vservo.Event`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EventRecord {
    /// Run clock (s): time since the run started, as the record's `t_s` (the message's
    /// `log_time` is [`log_time_ns`] of it).
    pub t_s: f64,
    /// Cycle number.
    pub cycle: u64,
    /// What happened.
    pub event: EventKind,
    /// Details (fault reason, counts, ...), at most [`MAX_TEXT_BYTES`].
    #[serde(deserialize_with = "de::detail")]
    pub detail: String,
}

/// `foxglove.Time`: UNIX time in the log (the messages' `log_time`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct FoxgloveTime {
    pub sec: u32,
    pub nsec: u32,
}

impl FoxgloveTime {
    /// From nanoseconds.
    pub fn from_ns(ns: u64) -> FoxgloveTime {
        FoxgloveTime {
            sec: (ns / 1_000_000_000) as u32,
            nsec: (ns % 1_000_000_000) as u32,
        }
    }
}

/// `foxglove.Vector3`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FoxgloveVector3 {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

/// `foxglove.Quaternion`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FoxgloveQuaternion {
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub w: f64,
}

/// `foxglove.Pose`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FoxglovePose {
    pub position: FoxgloveVector3,
    pub orientation: FoxgloveQuaternion,
}

/// `foxglove.PoseInFrame`: the camera pose (from the measured joints) in the frame `base`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PoseInFrame {
    /// In the log: the message's `log_time` (UNIX). The per-cycle step makes it on the run
    /// clock; the log writer and the live view restamp it ([`PoseInFrame::stamped`]).
    pub timestamp: FoxgloveTime,
    /// At most [`MAX_TEXT_BYTES`].
    #[serde(deserialize_with = "de::frame_id")]
    pub frame_id: String,
    pub pose: FoxglovePose,
}

impl FoxglovePose {
    /// The pose of an isometry.
    pub fn from_isometry(iso: &nalgebra::Isometry3<f64>) -> FoxglovePose {
        let t = iso.translation.vector;
        let q = iso.rotation;
        FoxglovePose {
            position: FoxgloveVector3 {
                x: t.x,
                y: t.y,
                z: t.z,
            },
            orientation: FoxgloveQuaternion {
                x: q.i,
                y: q.j,
                z: q.k,
                w: q.w,
            },
        }
    }
}

impl PoseInFrame {
    /// The pose `b_t_c` at time `t_ns`.
    pub fn from_isometry(t_ns: u64, b_t_c: &nalgebra::Isometry3<f64>) -> PoseInFrame {
        PoseInFrame {
            timestamp: FoxgloveTime::from_ns(t_ns),
            frame_id: FRAME_BASE.to_string(),
            pose: FoxglovePose::from_isometry(b_t_c),
        }
    }

    /// The same pose stamped with `t_ns` (the log time, UNIX ns).
    pub fn stamped(mut self, t_ns: u64) -> PoseInFrame {
        self.timestamp = FoxgloveTime::from_ns(t_ns);
        self
    }
}

/// The frame of the poses and the scene: the robot's base.
pub const FRAME_BASE: &str = "base";

/// `foxglove.Color` (0..1).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FoxgloveColor {
    pub r: f64,
    pub g: f64,
    pub b: f64,
    pub a: f64,
}

/// `foxglove.CubePrimitive`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CubePrimitive {
    /// Centre and orientation of the cube.
    pub pose: FoxglovePose,
    /// Edge lengths (m).
    pub size: FoxgloveVector3,
    pub color: FoxgloveColor,
}

/// `foxglove.LinePrimitive` (the fields written here; per-point colours and indices left out).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LinePrimitive {
    /// 0 line strip, 1 line loop, 2 line list.
    #[serde(rename = "type")]
    pub kind: u32,
    pub pose: FoxglovePose,
    /// Line width (m, or px when `scale_invariant`).
    pub thickness: f64,
    pub scale_invariant: bool,
    pub points: Vec<FoxgloveVector3>,
    pub color: FoxgloveColor,
}

/// `foxglove.Duration`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct FoxgloveDuration {
    pub sec: i32,
    pub nsec: u32,
}

/// `foxglove.SceneEntity` (the fields written here: cubes and lines).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SceneEntity {
    /// The message's `log_time` (UNIX).
    pub timestamp: FoxgloveTime,
    pub frame_id: String,
    pub id: String,
    /// 0: forever.
    pub lifetime: FoxgloveDuration,
    pub frame_locked: bool,
    pub cubes: Vec<CubePrimitive>,
    pub lines: Vec<LinePrimitive>,
}

/// `foxglove.SceneUpdate`: the run's static scene (obstacles, target), in `base`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SceneUpdate {
    pub entities: Vec<SceneEntity>,
}

impl SceneUpdate {
    /// The obstacle boxes (`obstacle_<i>`, translucent red) and the target polygon (`target`,
    /// green line loop) of a scenario, stamped `t_ns` (the log time, UNIX ns).
    pub fn of_scenario(sc: &model::Scenario, t_ns: u64) -> SceneUpdate {
        let boxes: Vec<([f64; 3], [f64; 4], [f64; 3])> = sc
            .scene
            .obstacles
            .iter()
            .map(|o| {
                let (t, q, h) = (o.pose.translation.vector, o.pose.rotation, o.half_extents);
                ([t.x, t.y, t.z], [q.i, q.j, q.k, q.w], [h.x, h.y, h.z])
            })
            .collect();
        let target: Vec<[f64; 3]> = sc
            .target_corners_m
            .iter()
            .map(|p| [p.x, p.y, p.z])
            .collect();
        SceneUpdate::new(t_ns, &boxes, &target)
    }

    /// The same scene with every entity stamped `t_ns` (the message's log time, UNIX ns): the
    /// log writer's scene at a file's start, the live view's re-sent scene.
    pub fn stamped(mut self, t_ns: u64) -> SceneUpdate {
        for e in &mut self.entities {
            e.timestamp = FoxgloveTime::from_ns(t_ns);
        }
        self
    }

    /// The scene of boxes `(centre, quaternion [x, y, z, w], half extents)` and a target polygon
    /// (corners), all in `base` (m), stamped `t_ns`: what [`SceneUpdate::of_scenario`] and the
    /// live view (from the `daemon/run` message) build.
    pub fn new(t_ns: u64, boxes: &[([f64; 3], [f64; 4], [f64; 3])], target: &[[f64; 3]]) -> Self {
        let v3 = |p: [f64; 3]| FoxgloveVector3 {
            x: p[0],
            y: p[1],
            z: p[2],
        };
        let identity = FoxglovePose {
            position: v3([0.0; 3]),
            orientation: FoxgloveQuaternion {
                x: 0.0,
                y: 0.0,
                z: 0.0,
                w: 1.0,
            },
        };
        let entity = |id: String, cubes, lines| SceneEntity {
            timestamp: FoxgloveTime::from_ns(t_ns),
            frame_id: FRAME_BASE.to_string(),
            id,
            lifetime: FoxgloveDuration { sec: 0, nsec: 0 },
            frame_locked: true,
            cubes,
            lines,
        };
        let mut entities: Vec<SceneEntity> = boxes
            .iter()
            .enumerate()
            .map(|(i, (c, q, h))| {
                let cube = CubePrimitive {
                    pose: FoxglovePose {
                        position: v3(*c),
                        orientation: FoxgloveQuaternion {
                            x: q[0],
                            y: q[1],
                            z: q[2],
                            w: q[3],
                        },
                    },
                    size: v3(h.map(|x| 2.0 * x)),
                    color: FoxgloveColor {
                        r: 0.85,
                        g: 0.25,
                        b: 0.2,
                        a: 0.5,
                    },
                };
                entity(format!("obstacle_{i}"), vec![cube], vec![])
            })
            .collect();
        if !target.is_empty() {
            let line = LinePrimitive {
                kind: 1,
                pose: identity,
                thickness: 0.004,
                scale_invariant: false,
                points: target.iter().copied().map(v3).collect(),
                color: FoxgloveColor {
                    r: 0.1,
                    g: 0.7,
                    b: 0.2,
                    a: 1.0,
                },
            };
            entities.push(entity("target".into(), vec![], vec![line]));
        }
        SceneUpdate { entities }
    }
}

/// JSON Schema of [`CycleRecord`] (schema name `vservo.Cycle`, record version 3). Absent values
/// are omitted keys (never `null`); only the keys in `required` are always there.
pub const CYCLE_SCHEMA: &str = r#"{
  "$schema": "https://json-schema.org/draft/2020-12/schema",
  "title": "vservo.Cycle",
  "description": "One control cycle of the vservo daemon (record version 3). Absent values are omitted keys, never null; a feature without a value is {}. Message log_time = the run's start (UNIX) + t_s.",
  "type": "object",
  "properties": {
    "cycle": {"type": "integer", "minimum": 0, "description": "cycle number of the run (0 = first)"},
    "tick": {"type": "integer", "minimum": 0, "description": "plant tick of the joint state used"},
    "t_s": {"type": "number", "description": "run clock (s): time since the run started; log_time is the run's start in UNIX time plus t_s"},
    "t_ref_s": {"type": "number", "description": "reference time (s) on the reference's time line"},
    "dt_s": {"type": "number", "description": "measured time since the previous cycle (s)"},
    "mode": {"type": "string", "enum": ["ready", "tracking", "regulating", "converged", "fault", "stopped"]},
    "fault": {"type": "string", "description": "fault reason; omitted when there is none"},
    "law": {"type": "string", "enum": ["none", "tracking", "classical", "terminal"]},
    "frame": {"type": "integer", "minimum": 0, "description": "camera frame counter"},
    "age_s": {"type": "number", "description": "age of the frame (s)"},
    "fs": {"type": "string", "maxLength": 8, "description": "feature states, one letter per feature: v visible, o outside, c occluded, b behind, m missing"},
    "s_px": {
      "type": "array",
      "maxItems": 8,
      "description": "measured features (px); {} when missing or not finite",
      "items": {"type": "object", "properties": {"u": {"type": "number"}, "v": {"type": "number"}}}
    },
    "s_star_px": {
      "type": "array",
      "maxItems": 8,
      "description": "s* at the frame's capture time (px)",
      "items": {"type": "object", "properties": {"u": {"type": "number"}, "v": {"type": "number"}}, "required": ["u", "v"]}
    },
    "s_star_dot_px_s": {
      "type": "array",
      "maxItems": 8,
      "description": "ds*/dt (px/s)",
      "items": {"type": "object", "properties": {"u": {"type": "number"}, "v": {"type": "number"}}, "required": ["u", "v"]}
    },
    "e_px": {
      "type": "array",
      "maxItems": 8,
      "description": "e = s - s* per feature (px) and its norm |e_j|; {} when the features were not usable",
      "items": {"type": "object", "properties": {"u": {"type": "number"}, "v": {"type": "number"}, "norm": {"type": "number", "minimum": 0}}}
    },
    "err_max_px": {"type": "number", "minimum": 0, "description": "tracking error max_j |e_j| (px); omitted when the features were not usable"},
    "err_norm_px": {"type": "number", "minimum": 0, "description": "||s - s*|| over all features (px); omitted as err_max_px"},
    "twist": {"type": "array", "items": {"type": "number"}, "minItems": 6, "maxItems": 6, "description": "commanded camera twist [vx, vy, vz, wx, wy, wz] (m/s, rad/s), camera frame"},
    "twist_unrealised": {"type": "array", "items": {"type": "number"}, "minItems": 6, "maxItems": 6, "description": "the part of the twist the arm cannot realise, camera frame"},
    "q": {"type": "array", "items": {"type": "number"}, "minItems": 5, "maxItems": 5, "description": "measured joints (rad); omitted when missing"},
    "q_rel": {"type": "array", "items": {"type": "number"}, "minItems": 5, "maxItems": 5, "description": "measured joints relative to their limits: -1 lower, +1 upper; omitted with q"},
    "q_cmd": {"type": "array", "items": {"type": "number"}, "minItems": 5, "maxItems": 5, "description": "commanded joints (rad)"},
    "qdot_cmd": {"type": "array", "items": {"type": "number"}, "minItems": 5, "maxItems": 5, "description": "commanded joint velocities (rad/s)"},
    "clearance_m": {"type": "number", "minimum": 0, "description": "the execution guard's certified clearance over the command's predicted motion (m), capped at 1 m; omitted when no command was checked (holding)"},
    "cmd": {"type": "string", "enum": ["track", "hold"]},
    "limited": {"type": "integer", "minimum": 0, "description": "bits: 1 speed, 2 acceleration, 4 dt capped, 8 depth fallback"},
    "plant_state": {"type": "integer", "minimum": 0},
    "plant_flags": {"type": "integer", "minimum": 0},
    "timing": {
      "type": "object",
      "description": "realtime loop timing; omitted in lockstep",
      "properties": {
        "late_ns": {"type": "integer"},
        "period_ns": {"type": "integer", "minimum": 0},
        "compute_ns": {"type": "integer", "minimum": 0},
        "miss": {"type": "boolean"}
      },
      "required": ["late_ns", "period_ns", "compute_ns", "miss"]
    }
  },
  "required": ["cycle", "tick", "t_s", "t_ref_s", "dt_s", "mode", "law", "frame", "age_s", "fs", "s_px", "s_star_px", "s_star_dot_px_s", "e_px", "twist", "twist_unrealised", "q_cmd", "qdot_cmd", "cmd", "limited", "plant_state", "plant_flags"]
}"#;

/// JSON Schema of [`EventRecord`] (schema name `vservo.Event`).
pub const EVENT_SCHEMA: &str = r#"{
  "$schema": "https://json-schema.org/draft/2020-12/schema",
  "title": "vservo.Event",
  "type": "object",
  "properties": {
    "t_s": {"type": "number", "description": "run clock (s)"},
    "cycle": {"type": "integer", "minimum": 0},
    "event": {"type": "string", "description": "start, fault, recovered, converged, log_dropped, end"},
    "detail": {"type": "string", "maxLength": 1024}
  },
  "required": ["t_s", "cycle", "event", "detail"]
}"#;

/// JSON Schema of `foxglove.PoseInFrame` (as in the Foxglove SDK's jsonschema set).
pub const POSE_IN_FRAME_SCHEMA: &str = r#"{
  "title": "foxglove.PoseInFrame",
  "description": "A timestamped pose for an object or reference frame in 3D space",
  "$comment": "Generated by hand after https://github.com/foxglove/foxglove-sdk schemas/jsonschema/PoseInFrame.json",
  "type": "object",
  "properties": {
    "timestamp": {
      "type": "object",
      "title": "time",
      "properties": {
        "sec": {"type": "integer", "minimum": 0},
        "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999}
      },
      "description": "Timestamp of pose"
    },
    "frame_id": {"type": "string", "maxLength": 1024, "description": "Frame of reference for pose position and orientation"},
    "pose": {
      "title": "foxglove.Pose",
      "type": "object",
      "properties": {
        "position": {
          "title": "foxglove.Vector3",
          "type": "object",
          "properties": {
            "x": {"type": "number"},
            "y": {"type": "number"},
            "z": {"type": "number"}
          }
        },
        "orientation": {
          "title": "foxglove.Quaternion",
          "type": "object",
          "properties": {
            "x": {"type": "number"},
            "y": {"type": "number"},
            "z": {"type": "number"},
            "w": {"type": "number"}
          }
        }
      },
      "description": "Pose in 3D space"
    }
  }
}"#;

/// JSON Schema of [`SceneUpdate`] (schema name `foxglove.SceneUpdate`: the fields written here,
/// named and typed as Foxglove's `SceneUpdate`).
pub const SCENE_UPDATE_SCHEMA: &str = r#"{
  "title": "foxglove.SceneUpdate",
  "description": "The run's static scene: obstacle boxes and the target polygon, in base (m)",
  "type": "object",
  "properties": {
    "entities": {
      "type": "array",
      "items": {
        "title": "foxglove.SceneEntity",
        "type": "object",
        "properties": {
          "timestamp": {"type": "object", "title": "time", "properties": {"sec": {"type": "integer", "minimum": 0}, "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999}}},
          "frame_id": {"type": "string"},
          "id": {"type": "string"},
          "lifetime": {"type": "object", "title": "duration", "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999}}, "description": "0: forever"},
          "frame_locked": {"type": "boolean"},
          "cubes": {
            "type": "array",
            "items": {
              "title": "foxglove.CubePrimitive",
              "type": "object",
              "properties": {
                "pose": {"title": "foxglove.Pose", "type": "object", "properties": {
                  "position": {"title": "foxglove.Vector3", "type": "object", "properties": {"x": {"type": "number"}, "y": {"type": "number"}, "z": {"type": "number"}}},
                  "orientation": {"title": "foxglove.Quaternion", "type": "object", "properties": {"x": {"type": "number"}, "y": {"type": "number"}, "z": {"type": "number"}, "w": {"type": "number"}}}
                }},
                "size": {"title": "foxglove.Vector3", "type": "object", "properties": {"x": {"type": "number"}, "y": {"type": "number"}, "z": {"type": "number"}}},
                "color": {"title": "foxglove.Color", "type": "object", "properties": {"r": {"type": "number"}, "g": {"type": "number"}, "b": {"type": "number"}, "a": {"type": "number"}}}
              }
            }
          },
          "lines": {
            "type": "array",
            "items": {
              "title": "foxglove.LinePrimitive",
              "type": "object",
              "properties": {
                "type": {"type": "integer", "minimum": 0, "maximum": 2, "description": "0 LINE_STRIP, 1 LINE_LOOP, 2 LINE_LIST"},
                "pose": {"title": "foxglove.Pose", "type": "object", "properties": {
                  "position": {"title": "foxglove.Vector3", "type": "object", "properties": {"x": {"type": "number"}, "y": {"type": "number"}, "z": {"type": "number"}}},
                  "orientation": {"title": "foxglove.Quaternion", "type": "object", "properties": {"x": {"type": "number"}, "y": {"type": "number"}, "z": {"type": "number"}, "w": {"type": "number"}}}
                }},
                "thickness": {"type": "number", "minimum": 0},
                "scale_invariant": {"type": "boolean"},
                "points": {"type": "array", "items": {"title": "foxglove.Point3", "type": "object", "properties": {"x": {"type": "number"}, "y": {"type": "number"}, "z": {"type": "number"}}}},
                "color": {"title": "foxglove.Color", "type": "object", "properties": {"r": {"type": "number"}, "g": {"type": "number"}, "b": {"type": "number"}, "a": {"type": "number"}}}
              }
            }
          }
        }
      }
    }
  }
}"#;

/// The message encoding of every channel (MCAP `message_encoding`, Foxglove `encoding`).
pub const MESSAGE_ENCODING: &str = "json";
/// The encoding of every schema of [`CHANNELS`].
pub const SCHEMA_ENCODING: &str = "jsonschema";

/// The schemas of the log, `(topic, schema name, JSON Schema)`: what the writer and the live
/// view (`vservo view`) declare, with [`MESSAGE_ENCODING`] and [`SCHEMA_ENCODING`].
pub const CHANNELS: [(&str, &str, &str); 4] = [
    (TOPIC_CYCLE, "vservo.Cycle", CYCLE_SCHEMA),
    (TOPIC_POSE, "foxglove.PoseInFrame", POSE_IN_FRAME_SCHEMA),
    (TOPIC_EVENT, "vservo.Event", EVENT_SCHEMA),
    (TOPIC_SCENE, "foxglove.SceneUpdate", SCENE_UPDATE_SCHEMA),
];

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rounding_is_toward_zero_and_idempotent() {
        assert_eq!(rnd(1.23456789, 1e-4), 1.2345);
        assert_eq!(rnd(-1.23456789, 1e-4), -1.2345);
        assert_eq!(rnd(0.0030000000000000005, 1e-6), 0.003);
        assert!(rnd(-1e-9, 1e-7).is_sign_positive());
        // values whose scaling overflows stay as they are (not infinite, so not written null)
        assert_eq!(rnd(1e308, 1e-4), 1e308);
        assert_eq!(rnd(-f64::MAX, 1e-7), -f64::MAX);
        // a limit is never passed, a grid value stays
        let lim = 3.67_f64;
        assert!(rnd(lim, 1e-6) <= lim);
        for v in [0.1, -0.7, 2.5e-7, 123.4567, -3.0543261] {
            let r = rnd(v, 1e-7);
            assert_eq!(rnd(r, 1e-7), r, "{v}");
            assert!(r.abs() <= v.abs() && (v - r).abs() < 1e-7, "{v} {r}");
        }
    }

    fn record() -> CycleRecord {
        let q = [0.123456789123, -1.0, 0.0, 1e-9, 2.0];
        CycleRecord {
            cycle: 1,
            tick: 1,
            t_s: 0.0010000000000000002,
            t_ref_s: 0.001,
            dt_s: 0.001,
            mode: Mode::Tracking,
            fault: None,
            law: LawUsed::Tracking,
            frame: 1,
            age_s: 0.0,
            fs: "vm".into(),
            s_px: vec![Some([1.234567, 2.0]), None],
            s_star_px: vec![[1.234567, 2.0], [3.0, 4.0]],
            s_star_dot_px_s: vec![[1.234567, 2.0], [0.0, 0.0]],
            e_px: vec![Some([3.0, -4.0]), None],
            err_max_px: Some(1.234567),
            err_norm_px: None,
            twist: [0.1234567; 6],
            twist_unrealised: [0.0; 6],
            q: Some(q),
            q_rel: Some([0.5, -1.0, 1.0, 0.0, 0.25]),
            q_cmd: q,
            qdot_cmd: q,
            clearance_m: None,
            cmd: CmdMode::Track,
            limited: 0,
            plant_state: 0,
            plant_flags: 0,
            timing: None,
        }
    }

    #[test]
    fn serialisation_rounds_each_field_and_writes_no_null() {
        let r = record();
        let j = serde_json::to_string(&r).unwrap();
        assert!(j.contains("\"t_s\":0.001,"), "{j}");
        assert!(j.contains("\"s_px\":[{\"u\":1.2345,\"v\":2.0},{}]"), "{j}");
        assert!(
            j.contains("\"s_star_dot_px_s\":[{\"u\":1.234,\"v\":2.0},{\"u\":0.0,\"v\":0.0}]"),
            "{j}"
        );
        assert!(
            j.contains("\"e_px\":[{\"u\":3.0,\"v\":-4.0,\"norm\":5.0},{}]"),
            "{j}"
        );
        assert!(j.contains("\"err_max_px\":1.23456,"), "{j}");
        assert!(j.contains("\"q\":[0.1234567,-1.0,0.0,0.0,2.0]"), "{j}");
        assert!(
            j.contains("\"qdot_cmd\":[0.123456,-1.0,0.0,0.0,2.0]"),
            "{j}"
        );
        assert!(!j.contains("fault") && !j.contains("timing"), "{j}");
        assert!(!j.contains("err_norm_px") && !j.contains("null"), "{j}");
        let back: CycleRecord = serde_json::from_str(&j).unwrap();
        assert_eq!(back.fault, None);
        assert_eq!(back.timing, None);
        assert_eq!(back.err_norm_px, None);
        assert_eq!(back.s_px, vec![Some([1.2345, 2.0]), None]);
        assert_eq!(back.e_px, vec![Some([3.0, -4.0]), None]);
        assert_eq!(back.q_cmd[0], 0.1234567);
        // without joints: q and q_rel are left out
        let mut r = record();
        r.q = None;
        r.q_rel = None;
        let j = serde_json::to_string(&r).unwrap();
        assert!(
            !j.contains("\"q\"") && !j.contains("q_rel") && !j.contains("null"),
            "{j}"
        );
        let back: CycleRecord = serde_json::from_str(&j).unwrap();
        assert_eq!(serde_json::to_string(&back).unwrap(), j);
        assert_eq!((back.q, back.q_rel), (None, None));
    }

    /// A version 2 line (points as `[u, v]`, absent values `null`, no `e_px` or `q_rel`) reads
    /// into the same record.
    #[test]
    fn a_version_2_record_reads() {
        let v2 = r#"{"cycle":7,"tick":8,"t_s":0.007,"t_ref_s":0.006,"dt_s":0.001,"mode":"fault","fault":"lost_features","law":"none","frame":2,"age_s":0.001,"fs":"vm","s_px":[[1.5,2.25],null],"s_star_px":[[0.0,1.0],[2.0,3.0]],"s_star_dot_px_s":[[0.0,0.0],[1.0,-1.0]],"err_max_px":null,"err_norm_px":null,"twist":[0.0,0.0,0.0,0.0,0.0,0.0],"twist_unrealised":[0.0,0.0,0.0,0.0,0.0,0.0],"q":null,"q_cmd":[0.1,0.2,0.3,0.4,0.5],"qdot_cmd":[0.0,0.0,0.0,0.0,0.0],"cmd":"hold","limited":0,"plant_state":3,"plant_flags":0,"timing":{"late_ns":5,"period_ns":1000000,"compute_ns":40000,"miss":false}}"#;
        let r: CycleRecord = serde_json::from_str(v2).unwrap();
        assert_eq!(r.s_px, vec![Some([1.5, 2.25]), None]);
        assert_eq!(r.s_star_px, vec![[0.0, 1.0], [2.0, 3.0]]);
        assert_eq!(r.s_star_dot_px_s[1], [1.0, -1.0]);
        assert!(r.e_px.is_empty() && r.q_rel.is_none() && r.q.is_none());
        assert_eq!((r.err_max_px, r.err_norm_px), (None, None));
        assert_eq!(r.fault, Some(Fault::LostFeatures));
        assert_eq!(r.timing.map(|t| t.compute_ns), Some(40_000));
        // a point with one coordinate is refused, not guessed
        let bad = v2.replace("[[1.5,2.25],null]", "[{\"u\":1.5},{}]");
        assert!(serde_json::from_str::<CycleRecord>(&bad).is_err());
    }

    #[test]
    fn the_record_has_the_joints_relative_to_their_limits() {
        use control::{FeatureFrame, JointInput, PlantInput};
        let robot = model::Robot::crs_a255(0.008);
        let mut q = [0.0; 5];
        q[0] = robot.lower[0];
        q[1] = robot.upper[1];
        q[2] = 0.5 * (robot.lower[2] + robot.upper[2]);
        let inp = Inputs {
            now_s: 0.0,
            joints: Some(JointInput {
                q,
                ..JointInput::default()
            }),
            features: Some(FeatureFrame::default()),
            plant: PlantInput::default(),
        };
        let r = CycleRecord::new(0, &inp, &Outputs::default(), &robot, None);
        let rel = r.q_rel.unwrap();
        assert_eq!(rel[0], -1.0);
        assert_eq!(rel[1], 1.0);
        assert!(rel[2].abs() < 1e-6, "{rel:?}");
        // no usable error: e_px and the errors are absent
        assert!(r.e_px.iter().all(Option::is_none));
        assert_eq!(r.err_max_px, None);
    }

    /// The schemas state the limits the readers enforce: one source, `MAX_FEATURES` and
    /// `MAX_TEXT_BYTES`.
    #[test]
    fn the_schemas_state_the_readers_limits() {
        let cycle: serde_json::Value = serde_json::from_str(CYCLE_SCHEMA).unwrap();
        let p = &cycle["properties"];
        assert_eq!(p["fs"]["maxLength"], MAX_FEATURES);
        for k in ["s_px", "s_star_px", "s_star_dot_px_s", "e_px"] {
            assert_eq!(p[k]["maxItems"], MAX_FEATURES, "{k}");
        }
        let event: serde_json::Value = serde_json::from_str(EVENT_SCHEMA).unwrap();
        assert_eq!(event["properties"]["detail"]["maxLength"], MAX_TEXT_BYTES);
        let pose: serde_json::Value = serde_json::from_str(POSE_IN_FRAME_SCHEMA).unwrap();
        assert_eq!(pose["properties"]["frame_id"]["maxLength"], MAX_TEXT_BYTES);
    }

    /// A record at the limits reads; one past them is refused, naming the field, the count and
    /// the limit.
    #[test]
    fn a_record_over_its_schemas_limits_is_refused_naming_the_field() {
        let mut r = record();
        r.fs = "v".repeat(MAX_FEATURES);
        r.s_px = vec![Some([1.0, 2.0]); MAX_FEATURES];
        r.s_star_px = vec![[1.0, 2.0]; MAX_FEATURES];
        r.s_star_dot_px_s = vec![[0.0, 0.0]; MAX_FEATURES];
        r.e_px = vec![None; MAX_FEATURES];
        let at = serde_json::to_string(&r).unwrap();
        let back: CycleRecord = serde_json::from_str(&at).unwrap();
        assert_eq!(serde_json::to_string(&back).unwrap(), at);
        type Grow = fn(&mut CycleRecord);
        let cases: [(&str, Grow, &str); 5] = [
            (
                "fs",
                |r| r.fs.push('v'),
                "fs holds 9 bytes, more than the 8",
            ),
            (
                "s_px",
                |r| r.s_px.push(None),
                "s_px holds 9 points, more than the 8",
            ),
            (
                "s_star_px",
                |r| r.s_star_px.push([0.0; 2]),
                "s_star_px holds 9 points",
            ),
            (
                "s_star_dot_px_s",
                |r| r.s_star_dot_px_s.push([0.0; 2]),
                "s_star_dot_px_s holds 9 points",
            ),
            ("e_px", |r| r.e_px.push(None), "e_px holds 9 points"),
        ];
        for (field, grow, want) in cases {
            let mut big = r.clone();
            grow(&mut big);
            let j = serde_json::to_string(&big).unwrap();
            let e = serde_json::from_str::<CycleRecord>(&j)
                .unwrap_err()
                .to_string();
            assert!(e.contains(want), "{field}: {e}");
        }
        let ev = |detail: String| {
            serde_json::to_string(&EventRecord {
                t_s: 0.0,
                cycle: 0,
                event: EventKind::Start,
                detail,
            })
            .unwrap()
        };
        assert!(serde_json::from_str::<EventRecord>(&ev("x".repeat(MAX_TEXT_BYTES))).is_ok());
        let e = serde_json::from_str::<EventRecord>(&ev("x".repeat(MAX_TEXT_BYTES + 1)))
            .unwrap_err()
            .to_string();
        assert!(e.contains("detail holds 1025 bytes"), "{e}");
        let pose = PoseInFrame::from_isometry(0, &nalgebra::Isometry3::identity());
        let mut long = pose.clone();
        long.frame_id = "f".repeat(MAX_TEXT_BYTES + 1);
        let e = serde_json::from_str::<PoseInFrame>(&serde_json::to_string(&long).unwrap())
            .unwrap_err()
            .to_string();
        assert!(e.contains("frame_id holds 1025 bytes"), "{e}");
    }
}
