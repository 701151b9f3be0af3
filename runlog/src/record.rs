//! The per-cycle log record and the other messages of the MCAP log, defined once here and read
//! by the tools (`vservo inspect / plot / export`).
//!
//! Every message is JSON (`message_encoding = "json"`) with a JSON Schema (`schema encoding =
//! "jsonschema"`), so Foxglove opens the file as it is. Topics:
//!
//! | topic | schema | rate | payload |
//! |---|---|---|---|
//! | [`TOPIC_CYCLE`] | `vservo.Cycle` | every cycle | [`CycleRecord`] |
//! | [`TOPIC_POSE`] | `foxglove.PoseInFrame` | every [`POSE_EVERY`] cycles | [`PoseInFrame`] (camera in `base`) |
//! | [`TOPIC_EVENT`] | `vservo.Event` | on change | [`EventRecord`] |
//!
//! Message `log_time` and `publish_time` are the run clock in ns (`t_s` of the record since the
//! run started); `sequence` is the cycle number (mod 2^32).
//!
//! Numbers that can be NaN or infinite in the inputs (measured features, measured joints, errors)
//! are `null` in JSON (`Option` here): JSON has no NaN.
//!
//! The cycle record is kept lean, as it is most of the file and of `vservo inspect`'s work:
//! every number is written rounded to its field's resolution ([`RES_PX`], [`RES_PX_S`],
//! [`RES_ERR_PX`], [`RES_RAD`], [`RES_RAD_S`], [`RES_S`]; rounded again at serialisation, so a
//! record built by hand is as short), and `fault` and `timing` are left out when absent (a
//! reader takes a missing one as `null`). About 810 B of JSON per cycle in lockstep (was
//! 880 B), 875 B with timing (was 990 B).

use control::{CmdMode, Fault, FeatState, Inputs, LawUsed, Mode, Outputs};
use serde::{Deserialize, Serialize};

/// Topic of [`CycleRecord`].
pub const TOPIC_CYCLE: &str = "/vservo/cycle";
/// Topic of the camera pose.
pub const TOPIC_POSE: &str = "/vservo/camera_pose";
/// Topic of [`EventRecord`].
pub const TOPIC_EVENT: &str = "/vservo/event";
/// The pose is written every this many cycles (100 Hz at 1 kHz).
pub const POSE_EVERY: u64 = 10;
/// Version of the record layout, in the file's metadata as `record_version`.
/// 2: numbers at the `RES_*` resolutions, `fault` and `timing` omitted when absent.
pub const RECORD_VERSION: u32 = 2;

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

/// One control cycle. The lean per-cycle record: everything `vservo plot` needs, nothing it can
/// derive (`e = s - s*` is not stored).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CycleRecord {
    /// Cycle number of the run (0 = first cycle after start).
    pub cycle: u64,
    /// Plant tick of the joint state used (lockstep: the tick this command answers).
    pub tick: u64,
    /// Time since the run started (s), run clock.
    #[serde(serialize_with = "ser::time")]
    pub t_s: f64,
    /// Reference time (s): advances with the measured time (capped like the integration) while
    /// tracking, frozen while holding.
    #[serde(serialize_with = "ser::time")]
    pub t_ref_s: f64,
    /// Measured time since the previous cycle (s).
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
    /// Age of that frame (s): now - capture time.
    #[serde(serialize_with = "ser::time")]
    pub age_s: f64,
    /// Feature states, one letter each: `v` visible, `o` outside, `c` occluded, `b` behind,
    /// `m` missing.
    pub fs: String,
    /// Measured features (px), `null` when not finite.
    #[serde(serialize_with = "ser::px_opt")]
    pub s_px: Vec<Option<[f64; 2]>>,
    /// `s*` at the frame's capture time (px).
    #[serde(serialize_with = "ser::px")]
    pub s_star_px: Vec<[f64; 2]>,
    /// `ds*/dt` (px/s).
    #[serde(serialize_with = "ser::px_s")]
    pub s_star_dot_px_s: Vec<[f64; 2]>,
    /// Tracking error `max_j |s_j - s*_j|` (px); `null` when the features were not usable.
    #[serde(serialize_with = "ser::err")]
    pub err_max_px: Option<f64>,
    /// `||s - s*||` (px).
    #[serde(serialize_with = "ser::err")]
    pub err_norm_px: Option<f64>,
    /// Commanded camera twist `[vx, vy, vz, wx, wy, wz]`, camera frame (m/s, rad/s).
    #[serde(serialize_with = "ser::rate6")]
    pub twist: [f64; 6],
    /// The part of `twist` the arm could not realise (camera frame).
    #[serde(serialize_with = "ser::rate6")]
    pub twist_unrealised: [f64; 6],
    /// Measured joints (rad), `null` when missing or not finite.
    #[serde(serialize_with = "ser::joints_opt")]
    pub q: Option<[f64; 5]>,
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

/// `serialize_with` functions: each field at its resolution.
mod ser {
    use super::*;
    use serde::Serializer;

    pub fn time<S: Serializer>(v: &f64, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_f64(rnd(*v, RES_S))
    }
    pub fn err<S: Serializer>(v: &Option<f64>, s: S) -> Result<S::Ok, S::Error> {
        v.map(|v| rnd(v, RES_ERR_PX)).serialize(s)
    }
    pub fn px<S: Serializer>(v: &[[f64; 2]], s: S) -> Result<S::Ok, S::Error> {
        s.collect_seq(v.iter().map(|p| rnd_n(p, RES_PX)))
    }
    pub fn px_s<S: Serializer>(v: &[[f64; 2]], s: S) -> Result<S::Ok, S::Error> {
        s.collect_seq(v.iter().map(|p| rnd_n(p, RES_PX_S)))
    }
    pub fn px_opt<S: Serializer>(v: &[Option<[f64; 2]>], s: S) -> Result<S::Ok, S::Error> {
        s.collect_seq(v.iter().map(|p| p.map(|p| rnd_n(&p, RES_PX))))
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
}

impl CycleRecord {
    /// The record of a cycle, from the controller's inputs and outputs. Numbers are rounded to
    /// the resolutions [`RES_PX`] (pixels), [`RES_PX_S`] (px/s), [`RES_ERR_PX`] (errors),
    /// [`RES_RAD`] (joints), [`RES_RAD_S`] (joint speeds, twists) and [`RES_S`] (times), far
    /// below what the loop can resolve, so the JSON stays short and reads back as it was.
    pub fn new(cycle: u64, inp: &Inputs, out: &Outputs, timing: Option<Timing>) -> CycleRecord {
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
            q: inp.joints.and_then(|j| finite(&j.q, RES_RAD)),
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
    /// Time since the run started (s).
    pub t_s: f64,
    /// Cycle number.
    pub cycle: u64,
    /// What happened.
    pub event: EventKind,
    /// Details (fault reason, counts, ...).
    pub detail: String,
}

/// `foxglove.Time`.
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
    pub timestamp: FoxgloveTime,
    pub frame_id: String,
    pub pose: FoxglovePose,
}

impl PoseInFrame {
    /// The pose `b_t_c` at run time `t_ns`.
    pub fn from_isometry(t_ns: u64, b_t_c: &nalgebra::Isometry3<f64>) -> PoseInFrame {
        let t = b_t_c.translation.vector;
        let q = b_t_c.rotation;
        PoseInFrame {
            timestamp: FoxgloveTime::from_ns(t_ns),
            frame_id: "base".to_string(),
            pose: FoxglovePose {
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
            },
        }
    }
}

/// JSON Schema of [`CycleRecord`] (schema name `vservo.Cycle`).
pub const CYCLE_SCHEMA: &str = r#"{
  "$schema": "https://json-schema.org/draft/2020-12/schema",
  "title": "vservo.Cycle",
  "description": "One 1 kHz control cycle of the vservo daemon",
  "type": "object",
  "properties": {
    "cycle": {"type": "integer", "description": "cycle number of the run"},
    "tick": {"type": "integer", "description": "plant tick of the joint state used"},
    "t_s": {"type": "number", "description": "time since the run started (s)"},
    "t_ref_s": {"type": "number", "description": "reference time (s)"},
    "dt_s": {"type": "number", "description": "measured time since the previous cycle (s)"},
    "mode": {"type": "string", "enum": ["ready", "tracking", "regulating", "converged", "fault", "stopped"]},
    "fault": {"type": ["string", "null"], "description": "fault reason; omitted when there is none"},
    "law": {"type": "string", "enum": ["none", "tracking", "classical", "terminal"]},
    "frame": {"type": "integer", "description": "camera frame counter"},
    "age_s": {"type": "number", "description": "age of the frame (s)"},
    "fs": {"type": "string", "description": "feature states: v visible, o outside, c occluded, b behind, m missing"},
    "s_px": {"type": "array", "items": {"type": ["array", "null"], "items": {"type": "number"}}, "description": "measured features (px)"},
    "s_star_px": {"type": "array", "items": {"type": "array", "items": {"type": "number"}}, "description": "s* (px)"},
    "s_star_dot_px_s": {"type": "array", "items": {"type": "array", "items": {"type": "number"}}, "description": "ds*/dt (px/s)"},
    "err_max_px": {"type": ["number", "null"], "description": "max per-feature error (px)"},
    "err_norm_px": {"type": ["number", "null"], "description": "||s - s*|| (px)"},
    "twist": {"type": "array", "items": {"type": "number"}, "description": "camera twist [v; w] (m/s, rad/s), camera frame"},
    "twist_unrealised": {"type": "array", "items": {"type": "number"}, "description": "unrealisable part of the twist"},
    "q": {"type": ["array", "null"], "items": {"type": "number"}, "description": "measured joints (rad)"},
    "q_cmd": {"type": "array", "items": {"type": "number"}, "description": "commanded joints (rad)"},
    "qdot_cmd": {"type": "array", "items": {"type": "number"}, "description": "commanded joint velocities (rad/s)"},
    "clearance_m": {"type": "number", "description": "execution guard's certified clearance over the command's predicted motion (m); omitted when holding"},
    "cmd": {"type": "string", "enum": ["track", "hold"]},
    "limited": {"type": "integer", "description": "bits: 1 speed, 2 acceleration, 4 dt capped, 8 depth fallback"},
    "plant_state": {"type": "integer"},
    "plant_flags": {"type": "integer"},
    "timing": {
      "type": ["object", "null"],
      "description": "realtime loop timing; omitted in lockstep",
      "properties": {
        "late_ns": {"type": "integer"},
        "period_ns": {"type": "integer"},
        "compute_ns": {"type": "integer"},
        "miss": {"type": "boolean"}
      }
    }
  }
}"#;

/// JSON Schema of [`EventRecord`] (schema name `vservo.Event`).
pub const EVENT_SCHEMA: &str = r#"{
  "$schema": "https://json-schema.org/draft/2020-12/schema",
  "title": "vservo.Event",
  "type": "object",
  "properties": {
    "t_s": {"type": "number"},
    "cycle": {"type": "integer"},
    "event": {"type": "string"},
    "detail": {"type": "string"}
  }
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
    "frame_id": {"type": "string", "description": "Frame of reference for pose position and orientation"},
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rounding_is_toward_zero_and_idempotent() {
        assert_eq!(rnd(1.23456789, 1e-4), 1.2345);
        assert_eq!(rnd(-1.23456789, 1e-4), -1.2345);
        assert_eq!(rnd(0.0030000000000000005, 1e-6), 0.003);
        assert!(rnd(-1e-9, 1e-7).is_sign_positive());
        // a limit is never passed, a grid value stays
        let lim = 3.67_f64;
        assert!(rnd(lim, 1e-6) <= lim);
        for v in [0.1, -0.7, 2.5e-7, 123.4567, -3.0543261] {
            let r = rnd(v, 1e-7);
            assert_eq!(rnd(r, 1e-7), r, "{v}");
            assert!(r.abs() <= v.abs() && (v - r).abs() < 1e-7, "{v} {r}");
        }
    }

    #[test]
    fn serialisation_rounds_each_field() {
        let q = [0.123456789123, -1.0, 0.0, 1e-9, 2.0];
        let r = CycleRecord {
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
            fs: "v".into(),
            s_px: vec![Some([1.234567, 2.0])],
            s_star_px: vec![[1.234567, 2.0]],
            s_star_dot_px_s: vec![[1.234567, 2.0]],
            err_max_px: Some(1.234567),
            err_norm_px: None,
            twist: [0.1234567; 6],
            twist_unrealised: [0.0; 6],
            q: Some(q),
            q_cmd: q,
            qdot_cmd: q,
            clearance_m: None,
            cmd: CmdMode::Track,
            limited: 0,
            plant_state: 0,
            plant_flags: 0,
            timing: None,
        };
        let j = serde_json::to_string(&r).unwrap();
        assert!(j.contains("\"t_s\":0.001,"), "{j}");
        assert!(j.contains("\"s_px\":[[1.2345,2.0]]"), "{j}");
        assert!(j.contains("\"s_star_dot_px_s\":[[1.234,2.0]]"), "{j}");
        assert!(j.contains("\"err_max_px\":1.23456,"), "{j}");
        assert!(j.contains("\"q\":[0.1234567,-1.0,0.0,0.0,2.0]"), "{j}");
        assert!(
            j.contains("\"qdot_cmd\":[0.123456,-1.0,0.0,0.0,2.0]"),
            "{j}"
        );
        assert!(!j.contains("fault") && !j.contains("timing"), "{j}");
        let back: CycleRecord = serde_json::from_str(&j).unwrap();
        assert_eq!(back.fault, None);
        assert_eq!(back.timing, None);
        assert_eq!(back.q_cmd[0], 0.1234567);
    }
}
