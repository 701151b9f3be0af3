//! Request-response messages: the daemon's control service (tools -> daemon) and the plant's
//! control service (fault injection, tools/tests -> plant).
//!
//! Daemon control: service `<prefix>/daemon/control`, request payload `[ReferenceSegment]`
//! (empty unless [`ControlKind::LoadReference`]), request user header [`ControlRequest`],
//! response [`ControlResponse`]. Plant control: service `<prefix>/plant/control`, request
//! [`PlantControlRequest`], response [`PlantControlResponse`].

use crate::msg::{read_text, write_text, ControllerStatus, PlantStatus};
use crate::reference::ReferenceHeader;
use crate::SCHEMA_VERSION;
use iceoryx2::prelude::ZeroCopySend;

u32_enum! {
    /// What a [`ControlRequest`] asks the daemon.
    ControlKind {
        /// Answer with the status only.
        Status = 1,
        /// Load the reference in the request (header + slice). Only between runs.
        LoadReference = 2,
        /// Start a run on the loaded reference.
        Start = 3,
        /// Stop the run; the arm holds.
        Stop = 4,
        /// Leave FAULT (when the inputs are valid again).
        ClearFault = 5,
    }
}

u32_enum! {
    /// Outcome of a request.
    ControlResult {
        /// Done.
        Ok = 1,
        /// Refused; see `error` and `message`.
        Error = 2,
    }
}

u32_enum! {
    /// Why a request was refused.
    ControlError {
        /// No error.
        None = 0,
        /// The request's `schema_version` differs from the server's.
        SchemaMismatch = 1,
        /// The reference failed validation (message says why).
        InvalidReference = 2,
        /// Not now (e.g. a reference cannot be replaced mid-run).
        Busy = 3,
        /// Start without a loaded reference.
        NoReference = 4,
        /// The server is in FAULT and cannot do this.
        InFault = 5,
        /// Unknown request kind.
        UnknownRequest = 6,
        /// Anything else.
        Internal = 7,
        /// Start refused: the measured image is not the reference's start image (or not all
        /// visible); the message gives the distance and the tolerance.
        NotAtStart = 8,
        /// Start refused for now: no joint state or no camera image from the plant yet; retry
        /// while the plant comes up (every other refusal is final).
        NotReady = 9,
    }
}

/// User header of a daemon control request.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("vservo/ControlRequest/v2")]
pub struct ControlRequest {
    /// [`SCHEMA_VERSION`] of the client.
    pub schema_version: u32,
    /// Raw [`ControlKind`].
    pub kind: u32,
    /// Client-chosen id, echoed in the response.
    pub request_id: u64,
    /// The reference header (LoadReference only).
    pub reference: ReferenceHeader,
}

impl ControlRequest {
    /// A request of this build's schema.
    pub fn new(kind: ControlKind, request_id: u64) -> ControlRequest {
        ControlRequest {
            schema_version: SCHEMA_VERSION,
            kind: kind.as_u32(),
            request_id,
            reference: ReferenceHeader::default(),
        }
    }
    /// The typed kind.
    pub fn kind(&self) -> ControlKind {
        ControlKind::from_u32(self.kind)
    }
}

u32_enum! {
    /// A fault the plant can inject.
    FaultKind {
        /// The camera stops producing frames: the last frame repeats with its old capture time.
        FreezeCamera = 1,
        /// No feature message is published.
        DropFeatures = 2,
        /// Visible features carry NaN coordinates.
        NanFeatures = 3,
        /// An obstacle box that the plan did not know appears in the scene.
        UnplannedBox = 4,
    }
}

/// One scheduled fault.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("vservo/FaultInjection/v2")]
pub struct FaultInjection {
    /// Raw [`FaultKind`].
    pub kind: u32,
    /// Reserved, 0.
    pub reserved: u32,
    /// Plant time at which it starts (s since the plant's tick 0); a time in the past means now.
    pub at_s: f64,
    /// Duration in plant ticks (freeze, drop, NaN); 0 = until the plant stops.
    pub ticks: u64,
    /// Box centre in the base frame (m) (UnplannedBox).
    pub box_center_m: [f64; 3],
    /// Box half extents (m).
    pub box_half_extents_m: [f64; 3],
    /// Box orientation, roll-pitch-yaw (rad).
    pub box_rpy_rad: [f64; 3],
}

impl FaultInjection {
    /// The typed kind.
    pub fn kind(&self) -> FaultKind {
        FaultKind::from_u32(self.kind)
    }
}

u32_enum! {
    /// What a [`PlantControlRequest`] asks the plant.
    PlantControlKind {
        /// Answer with the status only.
        Status = 1,
        /// Schedule the fault in the request.
        InjectFault = 2,
        /// Clear a latched collision stop (the arm then holds where it stopped).
        ResetCollision = 3,
    }
}

/// Request to the plant's control service.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("vservo/PlantControlRequest/v2")]
pub struct PlantControlRequest {
    /// [`SCHEMA_VERSION`] of the client.
    pub schema_version: u32,
    /// Raw [`PlantControlKind`].
    pub kind: u32,
    /// Client-chosen id, echoed in the response.
    pub request_id: u64,
    /// The fault (InjectFault only).
    pub fault: FaultInjection,
}

impl PlantControlRequest {
    /// A request of this build's schema.
    pub fn new(kind: PlantControlKind, request_id: u64) -> PlantControlRequest {
        PlantControlRequest {
            schema_version: SCHEMA_VERSION,
            kind: kind.as_u32(),
            request_id,
            fault: FaultInjection::default(),
        }
    }
    /// The typed kind.
    pub fn kind(&self) -> PlantControlKind {
        PlantControlKind::from_u32(self.kind)
    }
}

/// The answer of a control service, the same layout for both: the outcome, a message, and the
/// server's status `S` after the request ([`ControlResponse`] carries the daemon's
/// [`ControllerStatus`], [`PlantControlResponse`] the plant's [`PlantStatus`]).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Response<S> {
    /// [`SCHEMA_VERSION`] of the server.
    pub schema_version: u32,
    /// Raw [`ControlResult`].
    pub result: u32,
    /// Raw [`ControlError`].
    pub error: u32,
    /// Reserved, 0.
    pub reserved: u32,
    /// The request's id.
    pub request_id: u64,
    /// A human-readable explanation, NUL-padded UTF-8.
    pub message: [u8; 128],
    /// The server's status after the request.
    pub status: S,
}

/// Response of the daemon's control service.
pub type ControlResponse = Response<ControllerStatus>;
/// Response of the plant's control service.
pub type PlantControlResponse = Response<PlantStatus>;

// SAFETY: `Response` is `#[repr(C)]` of plain integers, a byte array and a `ZeroCopySend`
// status; the names are the wire's (what `#[derive(ZeroCopySend)]` with `type_name` would write).
unsafe impl ZeroCopySend for Response<ControllerStatus> {
    unsafe fn type_name() -> &'static str {
        "vservo/ControlResponse/v2"
    }
}
// SAFETY: as above.
unsafe impl ZeroCopySend for Response<PlantStatus> {
    unsafe fn type_name() -> &'static str {
        "vservo/PlantControlResponse/v2"
    }
}

impl<S: Default> Default for Response<S> {
    fn default() -> Self {
        Response {
            schema_version: SCHEMA_VERSION,
            result: 0,
            error: 0,
            reserved: 0,
            request_id: 0,
            message: [0; 128],
            status: S::default(),
        }
    }
}

impl<S: Default> Response<S> {
    /// An acknowledgement ([`ControlError::None`]) or a refusal.
    pub fn new(request_id: u64, error: ControlError, status: S, message: &str) -> Response<S> {
        let result = if error == ControlError::None {
            ControlResult::Ok
        } else {
            ControlResult::Error
        };
        let mut r = Response {
            result: result.as_u32(),
            error: error.as_u32(),
            request_id,
            status,
            ..Response::default()
        };
        write_text(&mut r.message, message);
        r
    }
    /// An acknowledgement.
    pub fn ok(request_id: u64, status: S, message: &str) -> Response<S> {
        Response::new(request_id, ControlError::None, status, message)
    }
    /// A refusal.
    pub fn error(request_id: u64, error: ControlError, status: S, message: &str) -> Response<S> {
        Response::new(request_id, error, status, message)
    }
}

impl<S> Response<S> {
    /// True for an acknowledgement.
    pub fn is_ok(&self) -> bool {
        ControlResult::from_u32(self.result) == ControlResult::Ok
    }
    /// The typed error.
    pub fn error_code(&self) -> ControlError {
        ControlError::from_u32(self.error)
    }
    /// The message text.
    pub fn message(&self) -> String {
        read_text(&self.message)
    }
}
