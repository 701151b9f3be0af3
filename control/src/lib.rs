//! # control
//!
//! The pure vservo controller: `Controller::update(&Inputs, &mut State) -> Outputs`, with no I/O,
//! no clock and no threads (the `update` of ros2_control's read → update → write).
//!
//! Owns: the controller's inputs and outputs, its modes and faults, the laws (tracking, Eq. 3.29;
//! classical, Eq. 2.24; terminal regulation), the kinematics (strong, Eq. 2.32; resolved rate,
//! Eq. 2.31; joint space), the limits and anti-windup, the execution guard ([`guard`]), the reference clock and its resume ramp,
//! and the reference a run tracks ([`RunReference`]).
//!
//! Must not: depend on IPC (iceoryx2, ipc-schema), on the log (mcap) or on processes; the
//! daemon's `wire` module adapts the messages to these types, and `runlog` records them.

pub mod controller;
pub mod guard;
pub mod kinematics;
mod law;
pub mod reference;
pub mod types;

pub use controller::{
    CmdMode, Command, Controller, ControllerConfig, Fault, FeatState, FeatureFrame, Inputs,
    JointInput, LawUsed, Mode, Outputs, PlantInput, State, MAX_FEATURES,
};
pub use guard::{Guard, Violation};
pub use reference::{RunReference, RunReferenceError};
