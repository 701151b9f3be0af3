//! The messages. Every one is `#[repr(C)]`, `Copy`, `ZeroCopySend` and carries a `type_name` that
//! ends in `/v{SCHEMA_VERSION}`, so iceoryx2 itself refuses to connect two builds that disagree.
//!
//! Enumerations travel as raw `u32` fields (an invalid discriminant read from shared memory would
//! be undefined behaviour for a Rust `enum`); each has a typed accessor that maps unknown values
//! to an `Invalid`/`Unknown` variant. Zero is never a valid state, so a zeroed message is never
//! mistaken for a good one.

use crate::{MAX_FEATURES, N_JOINTS, SCHEMA_VERSION};
use iceoryx2::prelude::ZeroCopySend;

u32_enum! {
    /// State of one image feature in [`CameraFeatures`].
    FeatureState {
        /// Seen by the camera: `u`, `v` are the (noisy) measurement.
        Visible = 1,
        /// Projects outside the image rectangle. `u`, `v` hold the noise-free projection, for logs
        /// only; a real camera would not see it.
        Outside = 2,
        /// Inside the image but hidden behind an obstacle. `u`, `v` hold the noise-free
        /// projection, for logs only.
        Occluded = 3,
        /// At or behind the image plane (no projection). `u = v = 0`.
        Behind = 4,
    } unknown Invalid
}

u32_enum! {
    /// What a [`JointCommand`] asks for.
    CommandMode {
        /// Track the setpoint `q` with velocity feed-forward `qdot`.
        Track = 1,
        /// Hold the position the arm had when the hold began; `q`, `qdot` are ignored.
        /// A valid command: it feeds the watchdog.
        Hold = 2,
        /// Lockstep only: advance one tick without a new setpoint (the previous one stays).
        /// Not a valid command for the watchdog: a controller that only ticks is a controller
        /// that has stopped commanding. Ignored in realtime.
        Tick = 3,
    } unknown Invalid
}

u32_enum! {
    /// Who drives time (see the sim-plant README, "Two clocks").
    ClockMode {
        /// The plant integrates on its own absolute-deadline 1 kHz loop.
        Realtime = 1,
        /// The plant advances exactly one 1 ms tick per command.
        Lockstep = 2,
    } unknown Unknown
}

u32_enum! {
    /// State of the plant in [`PlantStatus`].
    PlantState {
        /// No valid command yet (lockstep: still repeating tick 0).
        Waiting = 1,
        /// Tracking the daemon's setpoints.
        Tracking = 2,
        /// Holding because the daemon sent [`CommandMode::Hold`].
        Holding = 3,
        /// Holding because the watchdog expired (no valid command for `watchdog_ms`).
        WatchdogHold = 4,
        /// A link touched an obstacle: the arm stopped and ignores commands until reset.
        CollisionStop = 5,
    } unknown Unknown
}

u32_enum! {
    /// State of the daemon's controller in [`ControllerStatus`].
    ControllerState {
        /// No reference loaded.
        Idle = 1,
        /// A reference is loaded; not running.
        Ready = 2,
        /// Tracking the reference s*(t).
        Tracking = 3,
        /// The reference ended; regulating to the desired image.
        Regulating = 4,
        /// The error fell under the convergence threshold.
        Converged = 5,
        /// Stopped by request; the arm holds.
        Stopped = 6,
        /// A fault made it hold; see the fault code.
        Fault = 7,
    } unknown Unknown
}

u32_enum! {
    /// Why something faulted or was rejected. Shared by plant and controller.
    FaultCode {
        /// No fault.
        None = 0,
        /// No valid command for the watchdog time.
        Watchdog = 1,
        /// A link or the camera touched an obstacle or the floor.
        Collision = 2,
        /// A command held NaN or infinity.
        NanCommand = 3,
        /// A command lay outside the joint position or velocity limits.
        CommandOutsideLimits = 4,
        /// A command with an unknown mode.
        InvalidCommandMode = 5,
        /// Features held NaN or infinity.
        NanFeatures = 6,
        /// The features' capture time is too old.
        StaleFeatures = 7,
        /// No feature message, or fewer visible features than needed.
        LostFeatures = 8,
        /// A feature left the image.
        FeatureOutside = 9,
        /// A feature was occluded.
        FeatureOccluded = 10,
        /// The joint state held NaN or infinity.
        NanJointState = 11,
        /// The joint state is too old.
        StaleJointState = 12,
        /// A joint reached its limit.
        JointLimit = 13,
        /// The reference is invalid.
        InvalidReference = 14,
        /// Anything else (see the message or the log).
        Internal = 15,
        /// The daemon's execution guard refused a command that could collide (see the log).
        WouldCollide = 16,
        /// A numerical kernel of the law failed (an SVD met a non-finite number or did not
        /// converge); the command was not sent.
        Numerical = 17,
    } unknown Unknown
}

/// Bits of [`JointState::flags`] and [`PlantStatus::flags`].
pub mod plant_flags {
    /// No valid command received yet.
    pub const WAITING: u32 = 1 << 0;
    /// Holding by [`super::CommandMode::Hold`].
    pub const HOLDING: u32 = 1 << 1;
    /// Holding because the watchdog expired.
    pub const WATCHDOG_HOLD: u32 = 1 << 2;
    /// Stopped by a collision (latched).
    pub const COLLISION: u32 = 1 << 3;
    /// At least one joint rests against a hard stop (see `at_stop`).
    pub const AT_STOP: u32 = 1 << 4;
    /// The command of this tick was rejected (NaN, limits or mode).
    pub const COMMAND_REJECTED: u32 = 1 << 5;
    /// No [`super::CameraFeatures`] message was published for this tick (dropped by fault
    /// injection). Without this bit, a subscriber that lacks the features of a tick lost them
    /// (e.g. it connected between the plant's sends); in lockstep it should wait for the repeat.
    pub const NO_FEATURES: u32 = 1 << 6;
}

/// Bits of [`PlantStatus::active_faults`]: injected faults in force at this tick.
pub mod injected {
    /// The camera is frozen: the last frame repeats with its old capture time.
    pub const FREEZE_CAMERA: u32 = 1 << 0;
    /// Feature messages are dropped (not published).
    pub const DROP_FEATURES: u32 = 1 << 1;
    /// Visible features carry NaN.
    pub const NAN_FEATURES: u32 = 1 << 2;
    /// The unplanned box is in the scene.
    pub const UNPLANNED_BOX: u32 = 1 << 3;
}

/// Common header of every published message.
///
/// - `seq`: per-publisher sequence number, +1 per *new* message (a lockstep retransmission
///   repeats the message byte for byte, `seq` included).
/// - `tick`: the plant tick the message belongs to. Plant messages: the tick they describe.
///   [`JointCommand`]: the plant tick it answers (in lockstep it must equal the plant's current
///   tick, else it is counted as stale and ignored).
/// - `time_ns`: the time the message describes, on the run clock. Realtime: CLOCK_MONOTONIC (ns),
///   comparable across processes. Lockstep: virtual, `tick * 1_000_000` from the start.
/// - `sent_ns`: CLOCK_MONOTONIC when it was sent, for latency diagnostics only (never use it for
///   control: it is not reproducible).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend)]
#[type_name("vservo/Header/v2")]
pub struct Header {
    /// [`SCHEMA_VERSION`] of the sender.
    pub schema_version: u32,
    /// Reserved, 0.
    pub reserved: u32,
    /// Sequence number.
    pub seq: u64,
    /// Plant tick.
    pub tick: u64,
    /// Time the message describes (ns).
    pub time_ns: u64,
    /// CLOCK_MONOTONIC at send (ns).
    pub sent_ns: u64,
}

impl Header {
    /// A header of this build's schema version.
    pub fn new(seq: u64, tick: u64, time_ns: u64) -> Header {
        Header {
            schema_version: SCHEMA_VERSION,
            reserved: 0,
            seq,
            tick,
            time_ns,
            sent_ns: 0,
        }
    }

    /// True when the sender speaks this build's schema.
    pub fn is_current(&self) -> bool {
        self.schema_version == SCHEMA_VERSION
    }
}

/// Joint encoders: service `<prefix>/plant/joint_state`, published by the plant every tick.
/// In lockstep it is the last message of a tick: a subscriber that holds `JointState` of tick k
/// already has the [`PlantStatus`] and (unless dropped) the [`CameraFeatures`] of tick k.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("vservo/JointState/v2")]
pub struct JointState {
    pub header: Header,
    /// Measured joint positions (rad), quantised by the encoders.
    pub q: [f64; N_JOINTS],
    /// Joint velocities (rad/s), the difference of successive encoder readings over the tick.
    pub qdot: [f64; N_JOINTS],
    /// [`plant_flags`] bits.
    pub flags: u32,
    /// Bit i set: joint i rests against a hard stop.
    pub at_stop: u32,
}

/// One image feature (a target corner).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("vservo/Feature/v2")]
pub struct Feature {
    /// Pixel column (px, right).
    pub u: f64,
    /// Pixel row (px, down).
    pub v: f64,
    /// Raw [`FeatureState`].
    pub state: u32,
    /// Reserved, 0.
    pub reserved: u32,
}

impl Feature {
    /// The typed state.
    pub fn state(&self) -> FeatureState {
        FeatureState::from_u32(self.state)
    }

    /// True when visible with finite coordinates.
    pub fn is_usable(&self) -> bool {
        self.state() == FeatureState::Visible && self.u.is_finite() && self.v.is_finite()
    }
}

/// Camera features: service `<prefix>/plant/features`, published by the plant every tick with the
/// latest *delivered* camera frame (a slow camera repeats a frame over many ticks: same `frame`,
/// same `capture_ns`). Not published while features are dropped by fault injection.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("vservo/CameraFeatures/v2")]
pub struct CameraFeatures {
    pub header: Header,
    /// Camera frame counter (0 = the first frame).
    pub frame: u64,
    /// When the image was exposed, on the run clock (ns). Latency = `header.time_ns - capture_ns`.
    pub capture_ns: u64,
    /// Number of valid entries in `features` (<= [`MAX_FEATURES`]).
    pub n: u32,
    /// Reserved, 0.
    pub reserved: u32,
    /// The features, in the scenario's corner order.
    pub features: [Feature; MAX_FEATURES],
}

impl CameraFeatures {
    /// The valid entries.
    pub fn valid(&self) -> &[Feature] {
        &self.features[..(self.n as usize).min(MAX_FEATURES)]
    }
}

/// Joint command: service `<prefix>/daemon/command`, published by the daemon.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("vservo/JointCommand/v2")]
pub struct JointCommand {
    /// `seq`: the daemon's command counter. `tick`: the plant tick this command answers.
    pub header: Header,
    /// Raw [`CommandMode`].
    pub mode: u32,
    /// Reserved, 0.
    pub reserved: u32,
    /// Setpoint (rad). Must be finite and inside the joint limits, or the plant rejects it.
    pub q: [f64; N_JOINTS],
    /// Velocity feed-forward (rad/s). Must be finite and inside the speed limits.
    pub qdot: [f64; N_JOINTS],
}

impl JointCommand {
    /// The typed mode.
    pub fn mode(&self) -> CommandMode {
        CommandMode::from_u32(self.mode)
    }
}

/// Plant counters (monotonic since the plant started).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend)]
#[type_name("vservo/PlantCounters/v2")]
pub struct PlantCounters {
    /// Ticks simulated.
    pub ticks: u64,
    /// Command messages received.
    pub commands_received: u64,
    /// Commands applied (Track and Hold that passed validation).
    pub commands_applied: u64,
    /// Commands rejected for NaN or infinity.
    pub rejected_nan: u64,
    /// Commands rejected for being outside the position or velocity limits.
    pub rejected_limits: u64,
    /// Commands rejected for an unknown mode or schema version.
    pub rejected_invalid: u64,
    /// Commands ignored as stale (lockstep: wrong tick; realtime: old `seq`).
    pub stale_commands: u64,
    /// Jumps in the command `seq` (commands lost between daemon and plant).
    pub seq_gaps: u64,
    /// Times the watchdog expired.
    pub watchdog_trips: u64,
    /// Collisions (each latched stop counts once).
    pub collisions: u64,
    /// Camera frames captured.
    pub frames: u64,
    /// Realtime: loop wake-ups later than one tick.
    pub late_ticks: u64,
    /// Lockstep: retransmissions of an unanswered tick.
    pub retransmits: u64,
}

/// Plant status: service `<prefix>/plant/status`, published by the plant every tick (before the
/// joint state).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("vservo/PlantStatus/v2")]
pub struct PlantStatus {
    pub header: Header,
    /// Raw [`PlantState`].
    pub state: u32,
    /// Raw [`FaultCode`] of the current state (Watchdog, Collision) or of the last rejected
    /// command.
    pub fault: u32,
    /// Raw [`ClockMode`].
    pub clock: u32,
    /// [`plant_flags`] bits.
    pub flags: u32,
    /// [`injected`] bits.
    pub active_faults: u32,
    /// Body of the latched collision: index of the robot's link capsules, 100 = base column,
    /// 101 = camera; -1 = none.
    pub contact_link: i32,
    /// What it touched: obstacle index, -2 = the floor, -3 = the arm itself; -1 = none.
    pub contact_obstacle: i32,
    /// Reserved, 0.
    pub reserved: u32,
    /// The plant's RNG seed.
    pub seed: u64,
    pub counters: PlantCounters,
}

impl PlantStatus {
    /// The typed state.
    pub fn state(&self) -> PlantState {
        PlantState::from_u32(self.state)
    }
    /// The typed fault.
    pub fn fault(&self) -> FaultCode {
        FaultCode::from_u32(self.fault)
    }
    /// The typed clock.
    pub fn clock(&self) -> ClockMode {
        ClockMode::from_u32(self.clock)
    }
}

/// Controller status: service `<prefix>/daemon/status`, published by the daemon (every cycle or
/// at a lower rate, the daemon's choice) and returned in every [`crate::ControlResponse`].
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("vservo/ControllerStatus/v2")]
pub struct ControllerStatus {
    pub header: Header,
    /// Raw [`ControllerState`].
    pub state: u32,
    /// Raw [`FaultCode`].
    pub fault: u32,
    /// `reference_id` of the loaded reference (0 none).
    pub reference_id: u64,
    /// Runs started since the daemon started.
    pub runs: u64,
    /// Control cycles run.
    pub cycles: u64,
    /// Cycles that started later than their deadline by more than one period.
    pub deadline_misses: u64,
    /// Faults entered.
    pub faults: u64,
    /// Cycles with stale features.
    pub stale_features: u64,
    /// Cycles with lost features.
    pub lost_features: u64,
    /// Cycles with NaN or infinite inputs.
    pub nan_inputs: u64,
    /// Log records dropped (realtime only).
    pub log_dropped: u64,
    /// Time along the reference (s).
    pub t_ref_s: f64,
    /// Current image error norm (px).
    pub error_norm_px: f64,
    /// Compute time of the last cycle (ns).
    pub last_compute_ns: u64,
    /// Largest lateness of a cycle start so far (ns).
    pub max_lateness_ns: u64,
}

impl ControllerStatus {
    /// The typed state.
    pub fn state(&self) -> ControllerState {
        ControllerState::from_u32(self.state)
    }
    /// The typed fault.
    pub fn fault(&self) -> FaultCode {
        FaultCode::from_u32(self.fault)
    }
}

/// A fixed-size, NUL-padded UTF-8 text field (truncated on a char boundary).
pub fn write_text<const N: usize>(dst: &mut [u8; N], text: &str) {
    *dst = [0; N];
    let mut end = text.len().min(N);
    while !text.is_char_boundary(end) {
        end -= 1;
    }
    dst[..end].copy_from_slice(&text.as_bytes()[..end]);
}

/// The text of a field written by [`write_text`] (invalid UTF-8 is replaced).
pub fn read_text<const N: usize>(src: &[u8; N]) -> String {
    let end = src.iter().position(|&b| b == 0).unwrap_or(N);
    String::from_utf8_lossy(&src[..end]).into_owned()
}
