//! # runlog
//!
//! The record of a run, defined once: the per-cycle record and the other messages of the MCAP
//! log ([`record`]), the one event vocabulary ([`record::EventKind`]), the writer thread
//! ([`writer`]), the one reader ([`reader`], with its fast cycle parse [`fastview`] into a
//! [`view::CycleView`]), the summary `vservo inspect` prints ([`summary`]), and the one
//! per-cycle step that makes records from the controller ([`session`]), and the records as
//! iceoryx2 messages for live views ([`live`]).
//!
//! Must not: know about processes, IPC ports or clocks (the caller hands times in); hold
//! control-law code.

pub mod fastview;
pub mod live;
pub mod reader;
pub mod record;
pub mod session;
pub mod summary;
pub mod view;
pub mod writer;

pub use reader::{MessageError, ReadError};
pub use record::{CycleRecord, EventKind, EventRecord, PoseInFrame, SceneUpdate, Timing};
pub use session::{EndReason, Run, Step};
