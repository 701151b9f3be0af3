//! The run's signals, for live views: the daemon's per-cycle record ([`CycleMessage`] on
//! `daemon/cycle`), its events ([`EventMessage`] on `daemon/event`) and what a viewer needs to
//! know about the run ([`RunMessage`] on `daemon/run`: its start time, the joint limits, the
//! obstacles and the target).
//!
//! They carry the fields of the log's messages (`runlog::record`), which converts both ways;
//! fixed capacity ([`crate::MAX_FEATURES`] features, [`MAX_OBSTACLES`] obstacles,
//! [`EVENT_DETAIL_LEN`] bytes of detail). A value the log omits is NaN here (floats) or a `valid`
//! flag of 0. Enumerations of the controller travel as the codes `runlog` defines (0 = none).
//!
//! The daemon publishes them with the same publisher as every other topic (safe overflow: it
//! never blocks, and without a subscriber a sample costs one copy into shared memory).

use crate::msg::Header;
use crate::{MAX_FEATURES, N_JOINTS};
use iceoryx2::prelude::ZeroCopySend;

/// Obstacles a [`RunMessage`] carries (the first ones of the scenario; `n_obstacles_total`
/// tells how many there are).
pub const MAX_OBSTACLES: usize = 32;
/// Bytes of an event's detail text (UTF-8, NUL-padded, truncated on a char boundary).
pub const EVENT_DETAIL_LEN: usize = 160;
/// Bytes of the run id and the scenario name in a [`RunMessage`].
pub const RUN_TEXT_LEN: usize = 96;

/// One control cycle of the active run: service `<prefix>/daemon/cycle`, published by the daemon
/// after every cycle's command. The fields of `runlog::CycleRecord`, at the log's resolutions.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("vservo/CycleMessage/v2")]
pub struct CycleMessage {
    /// `seq`: the cycle number; `tick`: the plant tick; `time_ns`: the run clock (ns).
    pub header: Header,
    /// The message's time in the log: UNIX ns (the run's start plus `t_s`).
    pub log_time_ns: u64,
    /// The run's number since the daemon started (1 = the first run).
    pub run: u64,
    /// The camera frame counter of the features used.
    pub frame: u64,
    /// Run clock (s): time since the run started.
    pub t_s: f64,
    /// Reference time (s).
    pub t_ref_s: f64,
    /// Measured time since the previous cycle (s).
    pub dt_s: f64,
    /// Age of the frame (s).
    pub age_s: f64,
    /// Codes of the controller's mode, fault (0 none), law and command mode (`runlog::live`).
    pub mode: u32,
    pub fault: u32,
    pub law: u32,
    pub cmd: u32,
    /// `controller::limited` bits.
    pub limited: u32,
    /// Raw plant state and flags.
    pub plant_state: u32,
    pub plant_flags: u32,
    /// Number of features (<= [`MAX_FEATURES`]); the arrays beyond are 0.
    pub n: u32,
    /// Feature-state letters (`v`, `o`, `c`, `b`, `m`), as the record's `fs`.
    pub fs: [u8; MAX_FEATURES],
    /// Measured features (px); NaN when absent.
    pub s_px: [[f64; 2]; MAX_FEATURES],
    /// `s*` (px).
    pub s_star_px: [[f64; 2]; MAX_FEATURES],
    /// `ds*/dt` (px/s).
    pub s_star_dot_px_s: [[f64; 2]; MAX_FEATURES],
    /// `e = s - s*` (px); NaN when absent.
    pub e_px: [[f64; 2]; MAX_FEATURES],
    /// `max_j |e_j|` and `||e||` (px); NaN when absent.
    pub err_max_px: f64,
    pub err_norm_px: f64,
    /// Commanded camera twist and its unrealisable part (m/s, rad/s), camera frame.
    pub twist: [f64; 6],
    pub twist_unrealised: [f64; 6],
    /// Measured joints (rad) and relative to their limits (-1..1); NaN when absent.
    pub q: [f64; N_JOINTS],
    pub q_rel: [f64; N_JOINTS],
    /// Commanded joints (rad) and joint velocities (rad/s).
    pub q_cmd: [f64; N_JOINTS],
    pub qdot_cmd: [f64; N_JOINTS],
    /// The execution guard's certified clearance over the command's predicted motion (m); NaN
    /// when no command was checked (holding).
    pub clearance_m: f64,
    /// 1: `late_ns` .. `miss` hold the realtime timing; 0: none (lockstep).
    pub timing_valid: u32,
    /// 1: the loop woke more than one period late.
    pub miss: u32,
    pub late_ns: i64,
    pub period_ns: u64,
    pub compute_ns: u64,
    /// 1: the camera pose below is this cycle's (every `POSE_EVERY` cycles, with joints).
    pub pose_valid: u32,
    /// Reserved, 0.
    pub reserved: u32,
    /// Camera position (m) and orientation (quaternion x, y, z, w) in `base`.
    pub position: [f64; 3],
    pub orientation: [f64; 4],
}

/// An event of the active run: service `<prefix>/daemon/event`, published when it happens.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("vservo/EventMessage/v2")]
pub struct EventMessage {
    /// `seq`: the daemon's event counter; `tick`: the plant tick; `time_ns`: the run clock (ns).
    pub header: Header,
    /// The message's time in the log: UNIX ns.
    pub log_time_ns: u64,
    /// The run's number since the daemon started.
    pub run: u64,
    /// The cycle it happened in.
    pub cycle: u64,
    /// Run clock (s).
    pub t_s: f64,
    /// Code of `runlog::EventKind` (`runlog::live`).
    pub kind: u32,
    /// Reserved, 0.
    pub reserved: u32,
    /// The detail text ([`crate::msg::write_text`]).
    pub detail: [u8; EVENT_DETAIL_LEN],
}

impl Default for EventMessage {
    fn default() -> Self {
        EventMessage {
            header: Header::default(),
            log_time_ns: 0,
            run: 0,
            cycle: 0,
            t_s: 0.0,
            kind: 0,
            reserved: 0,
            detail: [0; EVENT_DETAIL_LEN],
        }
    }
}

/// An oriented box of the scene, in `base`.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("vservo/ObstacleBox/v2")]
pub struct ObstacleBox {
    /// Centre (m).
    pub center: [f64; 3],
    /// Orientation (quaternion x, y, z, w).
    pub orientation: [f64; 4],
    /// Half extents along the box's axes (m).
    pub half_extents: [f64; 3],
}

/// The active run: service `<prefix>/daemon/run`, published when a run starts (a late
/// subscriber gets it from the service's history while the daemon lives: the daemon updates the
/// publisher's connections every 100 ms, which delivers it).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("vservo/RunMessage/v2")]
pub struct RunMessage {
    /// `seq`: the run's number since the daemon started (1 = the first run).
    pub header: Header,
    /// UNIX time of the run's start (ns): the log's time base.
    pub start_unix_ns: u64,
    /// `reference_id` of the run's reference.
    pub reference_id: u64,
    /// The controller's rate (Hz).
    pub rate_hz: f64,
    /// Joint limits (rad).
    pub joint_lower_rad: [f64; N_JOINTS],
    pub joint_upper_rad: [f64; N_JOINTS],
    /// Number of valid entries of `obstacles`, and how many the scenario has.
    pub n_obstacles: u32,
    pub n_obstacles_total: u32,
    pub obstacles: [ObstacleBox; MAX_OBSTACLES],
    /// Number of valid target corners.
    pub n_target: u32,
    /// Reserved, 0.
    pub reserved: u32,
    /// Target corners in `base` (m).
    pub target_m: [[f64; 3]; MAX_FEATURES],
    /// The run id (the log's file-name stem) and the scenario's name (NUL-padded UTF-8).
    pub run_id: [u8; RUN_TEXT_LEN],
    pub scenario: [u8; RUN_TEXT_LEN],
}

impl Default for RunMessage {
    fn default() -> Self {
        RunMessage {
            header: Header::default(),
            start_unix_ns: 0,
            reference_id: 0,
            rate_hz: 0.0,
            joint_lower_rad: [0.0; N_JOINTS],
            joint_upper_rad: [0.0; N_JOINTS],
            n_obstacles: 0,
            n_obstacles_total: 0,
            obstacles: [ObstacleBox::default(); MAX_OBSTACLES],
            n_target: 0,
            reserved: 0,
            target_m: [[0.0; 3]; MAX_FEATURES],
            run_id: [0; RUN_TEXT_LEN],
            scenario: [0; RUN_TEXT_LEN],
        }
    }
}

impl RunMessage {
    /// The valid obstacles.
    pub fn obstacles(&self) -> &[ObstacleBox] {
        &self.obstacles[..(self.n_obstacles as usize).min(MAX_OBSTACLES)]
    }
    /// The valid target corners.
    pub fn target(&self) -> &[[f64; 3]] {
        &self.target_m[..(self.n_target as usize).min(MAX_FEATURES)]
    }
}

impl crate::Topic for CycleMessage {
    const SERVICE: &'static str = crate::service::CYCLE;
}
impl crate::Topic for EventMessage {
    const SERVICE: &'static str = crate::service::EVENT;
}
impl crate::Topic for RunMessage {
    const SERVICE: &'static str = crate::service::RUN;
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Ipc, Prefix, SCHEMA_VERSION};
    use std::mem::size_of;

    #[test]
    fn the_live_messages_carry_the_schema_version_and_have_no_hidden_padding() {
        // SAFETY: only reads the static names.
        let names = unsafe {
            [
                <CycleMessage as ZeroCopySend>::type_name(),
                <EventMessage as ZeroCopySend>::type_name(),
                <ObstacleBox as ZeroCopySend>::type_name(),
                <RunMessage as ZeroCopySend>::type_name(),
            ]
        };
        for n in names {
            assert!(n.ends_with(&format!("/v{SCHEMA_VERSION}")), "{n}");
        }
        let f = MAX_FEATURES;
        assert_eq!(
            size_of::<CycleMessage>(),
            40 + 24 + 32 + 32 + f + 4 * 16 * f + 16 + 96 + 4 * 40 + 8 + 8 + 24 + 8 + 56
        );
        assert_eq!(
            size_of::<EventMessage>(),
            40 + 24 + 8 + 8 + EVENT_DETAIL_LEN
        );
        assert_eq!(size_of::<ObstacleBox>(), 80);
        assert_eq!(
            size_of::<RunMessage>(),
            40 + 24 + 80 + 8 + 80 * MAX_OBSTACLES + 8 + 24 * f + 2 * RUN_TEXT_LEN
        );
    }

    #[test]
    fn a_cycle_published_without_a_subscriber_reaches_a_late_one_from_the_history() {
        Ipc::init_logging();
        let prefix = Prefix::unique("ipc-live");
        let ipc = Ipc::builder(&prefix, "writer").create().unwrap();
        let publisher = ipc.publisher::<CycleMessage>().unwrap();
        let run = ipc.publisher::<RunMessage>().unwrap();
        // nobody listens: publishing does not block and does not fail
        for c in 0..100u64 {
            let mut m = CycleMessage::default();
            m.header.seq = c;
            publisher.send_copy(m).unwrap();
        }
        let mut r = RunMessage::default();
        r.header.seq = 1;
        run.send_copy(r).unwrap();
        let reader = Ipc::builder(&prefix, "reader")
            .cleanup_stale(false)
            .create()
            .unwrap();
        let sub = reader.subscriber::<CycleMessage>().unwrap();
        let rsub = reader.subscriber::<RunMessage>().unwrap();
        // the history reaches a new subscriber on the publisher's next connection update (every
        // send does one; a publisher that sends rarely must call it)
        use iceoryx2::port::update_connections::UpdateConnections;
        publisher.update_connections().unwrap();
        run.update_connections().unwrap();
        assert_eq!(sub.receive().unwrap().map(|s| s.header.seq), Some(99));
        assert_eq!(rsub.receive().unwrap().map(|s| s.header.seq), Some(1));
        // a reader that falls behind loses the oldest samples, never blocks the writer
        for c in 100..200u64 {
            let mut m = CycleMessage::default();
            m.header.seq = c;
            publisher.send_copy(m).unwrap();
        }
        let mut got = Vec::new();
        while let Some(s) = sub.receive().unwrap() {
            got.push(s.header.seq);
        }
        assert_eq!(got.last(), Some(&199));
        assert!(
            got.len() <= crate::conn::qos::SUBSCRIBER_BUFFER,
            "{}",
            got.len()
        );
    }
}
