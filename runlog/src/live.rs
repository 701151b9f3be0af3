//! The log's records on iceoryx2 and back: [`CycleRecord`] <-> [`CycleMessage`] (with the
//! cycle's camera pose), [`EventRecord`] <-> [`EventMessage`], and the [`RunMessage`] of a run.
//! The daemon publishes what its log writes; `vservo view` turns the messages back into the very
//! records, so its JSON and schemas are the log's.
//!
//! The controller's enumerations travel as codes (0 = none; unknown codes read as an error):
//! the one table of each is here.

use crate::record::{
    log_time_ns, CycleRecord, EventKind, EventRecord, FoxglovePose, FoxgloveQuaternion,
    FoxgloveTime, FoxgloveVector3, PoseInFrame, SceneUpdate, Timing, FRAME_BASE,
};
use control::{CmdMode, Fault, LawUsed, Mode};
use ipc_schema::live::{CycleMessage, EventMessage, ObstacleBox, RunMessage};
use ipc_schema::msg::{read_text, write_text};
use ipc_schema::{Header, MAX_FEATURES, MAX_OBSTACLES};

/// A message that does not make a record.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LiveError {
    /// An enumeration code this build does not know.
    #[error("{what} code {code} is unknown to this build")]
    UnknownCode { what: &'static str, code: u32 },
    /// More features than a message holds.
    #[error("{n} features, more than the {MAX_FEATURES} a message holds")]
    TooManyFeatures { n: usize },
}

macro_rules! codes {
    ($to:ident, $from:ident, $t:ty, $what:literal { $($v:path = $c:literal),+ $(,)? }) => {
        /// The code of a value (never 0).
        pub fn $to(v: $t) -> u32 {
            match v {
                $($v => $c,)+
            }
        }
        /// The value of a code.
        pub fn $from(c: u32) -> Result<$t, LiveError> {
            match c {
                $($c => Ok($v),)+
                _ => Err(LiveError::UnknownCode { what: $what, code: c }),
            }
        }
    };
}

codes!(mode_code, mode_of, Mode, "mode" {
    Mode::Ready = 1, Mode::Tracking = 2, Mode::Regulating = 3, Mode::Converged = 4,
    Mode::Fault = 5, Mode::Stopped = 6,
});
codes!(fault_code, fault_of, Fault, "fault" {
    Fault::NanFeatures = 1, Fault::StaleFeatures = 2, Fault::LostFeatures = 3,
    Fault::FeatureOutside = 4, Fault::FeatureOccluded = 5, Fault::NanJointState = 6,
    Fault::StaleJointState = 7, Fault::NoJointState = 8, Fault::JointLimit = 9,
    Fault::IkFailure = 10, Fault::Collision = 11, Fault::Timeout = 12, Fault::Internal = 13,
    Fault::WouldCollide = 14, Fault::WouldPassJointLimit = 15, Fault::Numerical = 16,
});
codes!(law_code, law_of, LawUsed, "law" {
    LawUsed::None = 1, LawUsed::Tracking = 2, LawUsed::Classical = 3, LawUsed::Terminal = 4,
});
codes!(cmd_code, cmd_of, CmdMode, "command mode" { CmdMode::Track = 1, CmdMode::Hold = 2 });
codes!(event_code, event_of, EventKind, "event" {
    EventKind::Start = 1, EventKind::Fault = 2, EventKind::Recovered = 3,
    EventKind::Converged = 4, EventKind::LogDropped = 5, EventKind::End = 6,
    EventKind::Unknown = 7,
});

fn nan2() -> [f64; 2] {
    [f64::NAN; 2]
}

fn opt2(p: &[f64; 2]) -> Option<[f64; 2]> {
    p.iter().all(|v| v.is_finite()).then_some(*p)
}

fn opt_n<const N: usize>(p: &[f64; N]) -> Option<[f64; N]> {
    p.iter().all(|v| v.is_finite()).then_some(*p)
}

fn opt(v: f64) -> Option<f64> {
    v.is_finite().then_some(v)
}

/// The message of a cycle of run number `run` that started at `start_unix_ns`, with its camera
/// pose if it has one.
pub fn cycle_message(
    r: &CycleRecord,
    pose: Option<&PoseInFrame>,
    run: u64,
    start_unix_ns: u64,
) -> Result<CycleMessage, LiveError> {
    let n = r.s_star_px.len().max(r.s_px.len()).max(r.fs.len());
    if n > MAX_FEATURES {
        return Err(LiveError::TooManyFeatures { n });
    }
    let t_ns = (r.t_s.max(0.0) * 1e9).round() as u64;
    let mut m = CycleMessage {
        header: Header::new(r.cycle, r.tick, t_ns),
        log_time_ns: log_time_ns(start_unix_ns, r.t_s),
        run,
        frame: r.frame,
        t_s: r.t_s,
        t_ref_s: r.t_ref_s,
        dt_s: r.dt_s,
        age_s: r.age_s,
        mode: mode_code(r.mode),
        fault: r.fault.map_or(0, fault_code),
        law: law_code(r.law),
        cmd: cmd_code(r.cmd),
        limited: u32::from(r.limited),
        plant_state: r.plant_state,
        plant_flags: r.plant_flags,
        n: n as u32,
        err_max_px: r.err_max_px.unwrap_or(f64::NAN),
        err_norm_px: r.err_norm_px.unwrap_or(f64::NAN),
        twist: r.twist,
        twist_unrealised: r.twist_unrealised,
        q: r.q.unwrap_or([f64::NAN; 5]),
        q_rel: r.q_rel.unwrap_or([f64::NAN; 5]),
        q_cmd: r.q_cmd,
        qdot_cmd: r.qdot_cmd,
        clearance_m: r.clearance_m.unwrap_or(f64::NAN),
        ..CycleMessage::default()
    };
    for (j, c) in r.fs.bytes().take(MAX_FEATURES).enumerate() {
        m.fs[j] = c;
    }
    for j in 0..n {
        m.s_px[j] = r.s_px.get(j).copied().flatten().unwrap_or_else(nan2);
        m.s_star_px[j] = r.s_star_px.get(j).copied().unwrap_or_else(nan2);
        m.s_star_dot_px_s[j] = r.s_star_dot_px_s.get(j).copied().unwrap_or_else(nan2);
        m.e_px[j] = r.e_px.get(j).copied().flatten().unwrap_or_else(nan2);
    }
    if let Some(t) = r.timing {
        m.timing_valid = 1;
        m.miss = u32::from(t.miss);
        m.late_ns = t.late_ns;
        m.period_ns = t.period_ns;
        m.compute_ns = t.compute_ns;
    }
    if let Some(p) = pose {
        let (x, q) = (&p.pose.position, &p.pose.orientation);
        m.pose_valid = 1;
        m.position = [x.x, x.y, x.z];
        m.orientation = [q.x, q.y, q.z, q.w];
    }
    Ok(m)
}

/// The record of a cycle message (the inverse of [`cycle_message`]), with the camera pose
/// stamped with the message's log time, if it has one.
pub fn cycle_record(m: &CycleMessage) -> Result<(CycleRecord, Option<PoseInFrame>), LiveError> {
    let n = m.n as usize;
    if n > MAX_FEATURES {
        return Err(LiveError::TooManyFeatures { n });
    }
    let fs: String = m.fs[..n].iter().map(|&c| char::from(c)).collect();
    // a version 3 record holds either no error at all or one per feature
    let e_px: Vec<Option<[f64; 2]>> = m.e_px[..n].iter().map(opt2).collect();
    let r = CycleRecord {
        cycle: m.header.seq,
        tick: m.header.tick,
        t_s: m.t_s,
        t_ref_s: m.t_ref_s,
        dt_s: m.dt_s,
        mode: mode_of(m.mode)?,
        fault: match m.fault {
            0 => None,
            c => Some(fault_of(c)?),
        },
        law: law_of(m.law)?,
        frame: m.frame,
        age_s: m.age_s,
        fs,
        s_px: m.s_px[..n].iter().map(opt2).collect(),
        s_star_px: m.s_star_px[..n].to_vec(),
        s_star_dot_px_s: m.s_star_dot_px_s[..n].to_vec(),
        e_px,
        err_max_px: opt(m.err_max_px),
        err_norm_px: opt(m.err_norm_px),
        twist: m.twist,
        twist_unrealised: m.twist_unrealised,
        q: opt_n(&m.q),
        q_rel: opt_n(&m.q_rel),
        q_cmd: m.q_cmd,
        qdot_cmd: m.qdot_cmd,
        clearance_m: opt(m.clearance_m),
        cmd: cmd_of(m.cmd)?,
        limited: u8::try_from(m.limited).unwrap_or(u8::MAX),
        plant_state: m.plant_state,
        plant_flags: m.plant_flags,
        timing: (m.timing_valid != 0).then_some(Timing {
            late_ns: m.late_ns,
            period_ns: m.period_ns,
            compute_ns: m.compute_ns,
            miss: m.miss != 0,
        }),
    };
    let pose = (m.pose_valid != 0).then(|| {
        let [x, y, z] = m.position;
        let [qx, qy, qz, qw] = m.orientation;
        PoseInFrame {
            timestamp: FoxgloveTime::from_ns(m.log_time_ns),
            frame_id: FRAME_BASE.to_string(),
            pose: FoxglovePose {
                position: FoxgloveVector3 { x, y, z },
                orientation: FoxgloveQuaternion {
                    x: qx,
                    y: qy,
                    z: qz,
                    w: qw,
                },
            },
        }
    });
    Ok((r, pose))
}

/// The message of an event of run number `run` that started at `start_unix_ns`; `seq` is the
/// daemon's event counter, `tick` the plant tick.
pub fn event_message(
    e: &EventRecord,
    seq: u64,
    tick: u64,
    run: u64,
    start_unix_ns: u64,
) -> EventMessage {
    let mut m = EventMessage {
        header: Header::new(seq, tick, (e.t_s.max(0.0) * 1e9).round() as u64),
        log_time_ns: log_time_ns(start_unix_ns, e.t_s),
        run,
        cycle: e.cycle,
        t_s: e.t_s,
        kind: event_code(e.event),
        ..EventMessage::default()
    };
    write_text(&mut m.detail, &e.detail);
    m
}

/// The record of an event message (an unknown kind reads as [`EventKind::Unknown`]).
pub fn event_record(m: &EventMessage) -> EventRecord {
    EventRecord {
        t_s: m.t_s,
        cycle: m.cycle,
        event: event_of(m.kind).unwrap_or(EventKind::Unknown),
        detail: read_text(&m.detail),
    }
}

/// The run message of run number `run` (its id `run_id`, started at `start_unix_ns` on the
/// reference `reference_id`) in scenario `sc`.
pub fn run_message(
    sc: &model::Scenario,
    run: u64,
    run_id: &str,
    reference_id: u64,
    start_unix_ns: u64,
) -> RunMessage {
    let v5 = |v: &model::Vec5| [v[0], v[1], v[2], v[3], v[4]];
    let mut m = RunMessage {
        header: Header::new(run, 0, 0),
        start_unix_ns,
        reference_id,
        rate_hz: sc.control.rate_hz,
        joint_lower_rad: v5(&sc.robot.lower),
        joint_upper_rad: v5(&sc.robot.upper),
        n_obstacles_total: u32::try_from(sc.scene.obstacles.len()).unwrap_or(u32::MAX),
        ..RunMessage::default()
    };
    for (dst, o) in m.obstacles.iter_mut().zip(&sc.scene.obstacles) {
        let (t, q, h) = (o.pose.translation.vector, o.pose.rotation, o.half_extents);
        *dst = ObstacleBox {
            center: [t.x, t.y, t.z],
            orientation: [q.i, q.j, q.k, q.w],
            half_extents: [h.x, h.y, h.z],
        };
        m.n_obstacles += 1;
    }
    for (dst, p) in m.target_m.iter_mut().zip(&sc.target_corners_m) {
        *dst = [p.x, p.y, p.z];
        m.n_target += 1;
    }
    write_text(&mut m.run_id, run_id);
    write_text(&mut m.scenario, &sc.name);
    m
}

/// The scene of a run message, stamped with the run's start (the log's scene message).
pub fn run_scene(m: &RunMessage) -> SceneUpdate {
    let boxes: Vec<_> = m
        .obstacles()
        .iter()
        .take(MAX_OBSTACLES)
        .map(|b| (b.center, b.orientation, b.half_extents))
        .collect();
    SceneUpdate::new(m.start_unix_ns, &boxes, m.target())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn record() -> CycleRecord {
        CycleRecord {
            cycle: 17,
            tick: 18,
            t_s: 0.017,
            t_ref_s: 0.016,
            dt_s: 0.001,
            mode: Mode::Fault,
            fault: Some(Fault::FeatureOutside),
            law: LawUsed::Terminal,
            frame: 3,
            age_s: 0.002,
            fs: "vocb".into(),
            s_px: vec![
                Some([1.5, 2.25]),
                Some([-3.0, 4.0]),
                None,
                Some([7.0, 8.125]),
            ],
            s_star_px: vec![[0.0, 1.0]; 4],
            s_star_dot_px_s: vec![[2.0, 3.0]; 4],
            e_px: vec![
                Some([1.5, 1.25]),
                Some([-3.0, 3.0]),
                None,
                Some([7.0, 7.125]),
            ],
            err_max_px: Some(0.123_45),
            err_norm_px: None,
            twist: [1.0, 2.0, 3.0, 4.0, 5.0, 6.0],
            twist_unrealised: [0.1, 0.0, -0.2, 0.0, 0.0, 1e-6],
            q: Some([0.1, 0.2, 0.3, 0.4, 0.5]),
            q_rel: Some([0.0, 0.1, -0.2, 0.3, 1.0]),
            q_cmd: [0.5; 5],
            qdot_cmd: [-0.25; 5],
            clearance_m: Some(0.042),
            cmd: CmdMode::Hold,
            limited: 3,
            plant_state: 5,
            plant_flags: 8,
            timing: Some(Timing {
                late_ns: -5,
                period_ns: 1_000_123,
                compute_ns: 45_000,
                miss: true,
            }),
        }
    }

    #[test]
    fn a_record_survives_the_message_and_gives_the_same_json() {
        let r = record();
        let pose = PoseInFrame::from_isometry(
            17_000_000,
            &nalgebra::Isometry3::translation(0.5, 0.0, 0.1),
        );
        let m = cycle_message(&r, Some(&pose), 1, 1_700_000_000_000_000_000).unwrap();
        assert_eq!(m.log_time_ns, 1_700_000_000_017_000_000);
        let (back, p) = cycle_record(&m).unwrap();
        assert_eq!(back, r);
        assert_eq!(
            serde_json::to_string(&back).unwrap(),
            serde_json::to_string(&r).unwrap()
        );
        let p = p.unwrap();
        assert_eq!(p.pose, pose.pose);
        assert_eq!(p.timestamp.sec, 1_700_000_000);
        assert_eq!(p.timestamp.nsec, 17_000_000);
        // lockstep (no timing), no joints, no error, no pose
        let mut r = record();
        r.timing = None;
        r.q = None;
        r.q_rel = None;
        r.err_max_px = None;
        r.e_px = vec![None; 4];
        r.fault = None;
        let (back, p) = cycle_record(&cycle_message(&r, None, 1, 0).unwrap()).unwrap();
        assert_eq!(back, r);
        assert!(p.is_none());
    }

    #[test]
    fn codes_round_trip_and_unknown_codes_are_errors() {
        for m in [
            Mode::Ready,
            Mode::Tracking,
            Mode::Regulating,
            Mode::Converged,
            Mode::Fault,
            Mode::Stopped,
        ] {
            assert_eq!(mode_of(mode_code(m)), Ok(m));
        }
        for k in [
            EventKind::Start,
            EventKind::Fault,
            EventKind::Recovered,
            EventKind::Converged,
            EventKind::LogDropped,
            EventKind::End,
        ] {
            assert_eq!(event_of(event_code(k)), Ok(k));
        }
        assert!(matches!(
            mode_of(0),
            Err(LiveError::UnknownCode { what: "mode", .. })
        ));
        let mut m = cycle_message(&record(), None, 1, 0).unwrap();
        m.law = 99;
        assert!(cycle_record(&m).is_err());
        m.law = 1;
        m.n = 200;
        assert_eq!(
            cycle_record(&m).unwrap_err(),
            LiveError::TooManyFeatures { n: 200 }
        );
    }

    #[test]
    fn an_event_and_the_scene_survive_their_messages() {
        let e = EventRecord {
            t_s: 1.5,
            cycle: 1500,
            event: EventKind::Converged,
            detail: "error 0.4000 px".into(),
        };
        let m = event_message(&e, 3, 1501, 1, 10);
        assert_eq!(m.log_time_ns, 1_500_000_010);
        assert_eq!(event_record(&m), e);
        let sc = model::Scenario::resolve("thesis-occlusion").unwrap();
        let rm = run_message(&sc, 2, "run-2", 7, 42);
        assert_eq!(rm.obstacles().len(), sc.scene.obstacles.len());
        assert_eq!(read_text(&rm.run_id), "run-2");
        assert_eq!(run_scene(&rm), SceneUpdate::of_scenario(&sc, 42));
    }
}
