//! # harness
//!
//! The in-process closed loop of vservo, for the tests, the examples and `vservo eval`:
//!
//! - [`closed_loop`]: `plant.observe → runlog::Run::step → plant.apply`, the daemon's own
//!   per-cycle step, so it emits exactly the daemon's records and events;
//! - [`SimPlant`]: sim-plant's `Plant` seen through the wire messages the processes exchange
//!   (`sim_plant::wire` out, the daemon's `wire::Latch` in);
//! - [`IdealPlant`]: a noise-free plant with the same servo, for controller tests (how it differs
//!   from `Plant` is stated on it and tested);
//! - [`Stall`] and [`DaemonStall`]: a plant whose messages stop, a descheduled daemon;
//! - test references without the planner ([`reference`]).
//!
//! Must not: be linked into `vservo-daemon` (only `vservo` and the tests link it); hold control
//! law or log format code.

pub mod closed_loop;
pub mod plant;
pub mod random_scene;
pub mod reference;
mod sim_plant;

pub use closed_loop::{closed_loop, run_closed_loop, LoopOptions, Observer, Records, RunSummary};
pub use plant::{DaemonStall, IdealPlant, PlantModel, Stall};
pub use reference::{
    goal_on_start_branch, joint_line_reference, joint_path_reference, regulation_reference,
    ImageFault, TestReferenceError,
};
pub use sim_plant::SimPlant;
