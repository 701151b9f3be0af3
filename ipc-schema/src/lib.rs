//! # ipc-schema
//!
//! The `#[repr(C)]` messages every vservo process shares over iceoryx2 shared memory, the service
//! names (all under one configurable prefix), the schema version, and a small helper that opens
//! nodes and services the one way every process must ([`Ipc`]).
//!
//! It must not depend on model maths, and does no I/O beyond iceoryx2, the monotonic clock and
//! the process plumbing of [`notify`] and [`supervise`] (lock files, a child's parent-death signal).
//!
//! ## Services (all under `<prefix>/`)
//! | service | pattern | payload | writer |
//! |---|---|---|---|
//! | `plant/joint_state` | pub-sub | [`JointState`] | plant, every tick |
//! | `plant/features` | pub-sub | [`CameraFeatures`] | plant, every tick (unless dropped) |
//! | `plant/status` | pub-sub | [`PlantStatus`] | plant, every tick |
//! | `plant/tick` | event | - | plant, after each tick's messages |
//! | `plant/control` | req-resp | [`PlantControlRequest`] -> [`PlantControlResponse`] | tools/tests -> plant |
//! | `daemon/command` | pub-sub | [`JointCommand`] | daemon |
//! | `daemon/status` | pub-sub | [`ControllerStatus`] | daemon |
//! | `daemon/tick` | event | - | daemon, after each command |
//! | `daemon/control` | req-resp | `[ReferenceSegment]` + [`ControlRequest`] header -> [`ControlResponse`] | tools -> daemon |
//! | `daemon/cycle` | pub-sub | [`CycleMessage`] | daemon, every cycle of a run |
//! | `daemon/event` | pub-sub | [`EventMessage`] | daemon, on each event of a run |
//! | `daemon/run` | pub-sub | [`RunMessage`] | daemon, when a run starts |
//!
//! The prefix comes from `--prefix` or the environment variable [`PREFIX_ENV`]
//! (`VSERVO_PREFIX`), default [`DEFAULT_PREFIX`]; parallel runs with different prefixes never
//! meet.
//!
//! ## Schema version
//! [`SCHEMA_VERSION`] is checked when a process connects, twice over: every service carries the
//! attribute `vservo.schema_version`, required on open, and every payload's iceoryx2 `type_name`
//! ends in `/v{SCHEMA_VERSION}` (iceoryx2 also compares size and alignment). A mismatch is
//! [`IpcError::SchemaMismatch`], naming the service and both versions, never garbage. Every
//! message also carries the version (`Header::schema_version`, `*Request::schema_version`) so a
//! log or a server can tell.
//!
//! ## Time
//! `Header::time_ns` is CLOCK_MONOTONIC in realtime (comparable across processes) and
//! `tick * 1 ms` in lockstep. [`clock`] reads and sleeps on that clock.

/// A wire enum: `#[repr(u32)]`, `from_u32` that maps every value it does not know to the
/// `unknown` variant (default name `Unknown`, = `u32::MAX`), `as_u32` and `name`. One macro for
/// every enum of the crate.
macro_rules! u32_enum {
    ($(#[$m:meta])* $name:ident { $($(#[$vm:meta])* $var:ident = $val:expr),+ $(,)? }) => {
        u32_enum! { $(#[$m])* $name { $($(#[$vm])* $var = $val),+ } unknown Unknown }
    };
    ($(#[$m:meta])* $name:ident { $($(#[$vm:meta])* $var:ident = $val:expr),+ $(,)? } unknown $unk:ident) => {
        $(#[$m])*
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
        #[repr(u32)]
        pub enum $name {
            $($(#[$vm])* $var = $val,)+
            /// A value this build does not know (never sent by it).
            $unk = u32::MAX,
        }
        impl $name {
            /// The typed value of a raw field; unknown values map to the `Unknown`/`Invalid` variant.
            pub fn from_u32(v: u32) -> Self {
                match v {
                    $($val => $name::$var,)+
                    _ => $name::$unk,
                }
            }
            /// The raw value sent on the wire.
            pub fn as_u32(self) -> u32 {
                self as u32
            }
            /// A short lower-case name for logs.
            pub fn name(self) -> &'static str {
                match self {
                    $($name::$var => stringify!($var),)+
                    $name::$unk => stringify!($unk),
                }
            }
        }
    };
}

pub mod access;
pub mod clock;
pub mod conn;
pub mod control;
pub mod live;
pub mod lockstep;
pub mod msg;
pub mod notify;
pub mod reference;
pub mod request_response;
pub mod supervise;

pub use conn::{
    cleanup_all_stale, cleanup_stale, live_owner, CleanupReport, Ipc, IpcBuilder, IpcError, Owner,
};
pub use control::{
    ControlError, ControlKind, ControlRequest, ControlResponse, ControlResult, FaultInjection,
    FaultKind, PlantControlKind, PlantControlRequest, PlantControlResponse, Response,
};
pub use live::{CycleMessage, EventMessage, ObstacleBox, RunMessage, MAX_OBSTACLES};
pub use msg::{
    injected, plant_flags, CameraFeatures, ClockMode, CommandMode, ControllerState,
    ControllerStatus, FaultCode, Feature, FeatureState, Header, JointCommand, JointState,
    PlantCounters, PlantState, PlantStatus,
};
pub use reference::{
    reference_flags, OwnedReference, ReferenceError, ReferenceHeader, ReferenceSegment,
    MAX_S_CHANNELS,
};
pub use request_response::{
    ControlClient, ControlServer, ControlService, DaemonControl, PlantControl,
};

/// Version of the message layouts. Bump it (and every `type_name` suffix) on any change.
/// 2: the run's signals (`daemon/cycle`, `daemon/event`, `daemon/run`).
pub const SCHEMA_VERSION: u32 = 2;
/// Joints of the arm.
pub const N_JOINTS: usize = 5;
/// Largest number of image features a message carries.
pub const MAX_FEATURES: usize = 8;
/// The lockstep tick (ns).
pub const TICK_NS: u64 = 1_000_000;

/// Environment variable that sets the prefix when `--prefix` is absent.
pub const PREFIX_ENV: &str = "VSERVO_PREFIX";
/// The prefix when neither `--prefix` nor [`PREFIX_ENV`] is given.
pub const DEFAULT_PREFIX: &str = "vservo";
/// Service attribute that carries the schema version.
pub const SCHEMA_ATTRIBUTE: &str = "vservo.schema_version";

/// Service name suffixes (appended to `<prefix>/`).
pub mod service {
    pub const JOINT_STATE: &str = "plant/joint_state";
    pub const FEATURES: &str = "plant/features";
    pub const PLANT_STATUS: &str = "plant/status";
    pub const PLANT_TICK: &str = "plant/tick";
    pub const PLANT_CONTROL: &str = "plant/control";
    pub const COMMAND: &str = "daemon/command";
    pub const CONTROLLER_STATUS: &str = "daemon/status";
    pub const DAEMON_TICK: &str = "daemon/tick";
    pub const DAEMON_CONTROL: &str = "daemon/control";
    pub const CYCLE: &str = "daemon/cycle";
    pub const EVENT: &str = "daemon/event";
    pub const RUN: &str = "daemon/run";
}

/// A validated service-name prefix.
///
/// Allowed: 1 to 96 characters of `A-Z a-z 0-9 _ - .` and `/` (not first, not last, not
/// doubled).
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct Prefix(String);

impl Prefix {
    /// Validates a prefix.
    pub fn new(s: &str) -> Result<Prefix, IpcError> {
        let bad = |why: &'static str| Err(IpcError::Prefix(s.to_string(), why));
        if s.is_empty() || s.len() > 96 {
            return bad("must be 1 to 96 characters");
        }
        if !s
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '.' | '/'))
        {
            return bad("only A-Z a-z 0-9 _ - . / are allowed");
        }
        if s.starts_with('/') || s.ends_with('/') || s.contains("//") {
            return bad("'/' may not start, end or repeat");
        }
        Ok(Prefix(s.to_string()))
    }

    /// `--prefix` if given, else `$VSERVO_PREFIX` if set and not empty, else `vservo`.
    pub fn resolve(cli: Option<&str>) -> Result<Prefix, IpcError> {
        if let Some(p) = cli {
            return Prefix::new(p);
        }
        match std::env::var(PREFIX_ENV) {
            Ok(p) if !p.is_empty() => Prefix::new(&p),
            _ => Prefix::new(DEFAULT_PREFIX),
        }
    }

    /// A prefix no other run uses: `<tag>-<pid>-<counter>-<nanoseconds>`, for tests.
    pub fn unique(tag: &str) -> Prefix {
        use std::sync::atomic::{AtomicU64, Ordering};
        static COUNTER: AtomicU64 = AtomicU64::new(0);
        let n = COUNTER.fetch_add(1, Ordering::Relaxed);
        let t = clock::monotonic_ns() % 1_000_000_000_000;
        let tag: String = tag
            .chars()
            .filter(|c| c.is_ascii_alphanumeric() || *c == '-' || *c == '_')
            .take(40)
            .collect();
        let tag = if tag.is_empty() { "t".to_string() } else { tag };
        Prefix(format!("{tag}-{}-{n}-{t}", std::process::id()))
    }

    /// The prefix text.
    pub fn as_str(&self) -> &str {
        &self.0
    }

    /// `<prefix>/<suffix>`.
    pub fn service(&self, suffix: &str) -> String {
        format!("{}/{}", self.0, suffix)
    }
}

impl std::fmt::Display for Prefix {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

/// A publish-subscribe payload and the service it travels on.
pub trait Topic:
    std::fmt::Debug + Copy + Default + iceoryx2::prelude::ZeroCopySend + 'static
{
    /// Service name suffix (see [`service`]).
    const SERVICE: &'static str;
}

impl Topic for JointState {
    const SERVICE: &'static str = service::JOINT_STATE;
}
impl Topic for CameraFeatures {
    const SERVICE: &'static str = service::FEATURES;
}
impl Topic for PlantStatus {
    const SERVICE: &'static str = service::PLANT_STATUS;
}
impl Topic for JointCommand {
    const SERVICE: &'static str = service::COMMAND;
}
impl Topic for ControllerStatus {
    const SERVICE: &'static str = service::CONTROLLER_STATUS;
}

#[cfg(test)]
mod tests;
