//! # daemon
//!
//! The 1 kHz vservo control daemon as a library: the pure controller ([`controller`]), the
//! reference it runs ([`reference`]), the per-cycle log record ([`record`]) and its MCAP writer
//! and reader ([`log`]). The `vservo-daemon` binary wires them to iceoryx2.

pub mod app;
pub mod controller;
pub mod log;
pub mod record;
pub mod reference;
pub mod rt;
pub mod testkit;
pub mod wire;

pub use controller::{Controller, ControllerConfig, Inputs, Outputs, State};
pub use record::CycleRecord;
pub use reference::RunReference;
