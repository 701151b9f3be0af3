//! # sim-plant
//!
//! The vservo plant simulator: the CRS A255 arm with its camera, imperfections included, behind
//! a pure step function, and the `vservo-plant` process that feeds it over iceoryx2.
//!
//! - [`Plant`] (pure: no I/O, no clocks): build it from a scenario ([`PlantParams::from_scenario`],
//!   then change what the run overrides), call [`Plant::step`] with the tick's command, read the
//!   [`Outputs`]. The daemon's in-process closed-loop tests use this same type.
//! - [`run`]: the process around it (realtime and lockstep clocks, IPC, signals, fault
//!   injection service). `vservo-plant` is a thin `main` over it.
//! - [`wire::answer`]: a [`Command`] answers a lockstep tick on
//!   [`ipc_schema::lockstep::Commander`], the daemon's side of the protocol (tests, benchmarks).
//!
//! ## The model
//! - **Servos**: per joint `qdd = wn^2 (q_ref - q) + 2 zeta wn (qdot_ref - qdot)` with
//!   `wn = 2 pi servo_bandwidth_hz` (default 20 Hz, natural frequency) and `zeta = servo_damping`
//!   (default 1), velocity feed-forward `qdot_ref` from the command (so a ramp is tracked without
//!   lag), `|qdd| <= max_acceleration`, `|qdot| <= max_velocity` (the A255 figures of NOTES.md,
//!   from the robot description), and hard stops at the joint limits (velocity into the stop is
//!   zeroed). On errors above `1.6 a_max (2 zeta / wn)^2` (3.5 mrad on the base joints) the
//!   position loop's speed demand follows the braking curve `sqrt(1.6 a_max |e|)`, so a large step
//!   arrives instead of riding a saturated PD's limit cycle; below it the servo is exactly the
//!   linear second-order system. The setpoint is held between commands (zero-order hold).
//!   Semi-implicit Euler in substeps of at most 0.1 ms. A hold brakes at the acceleration limit
//!   and stays where that stop ends.
//! - **Encoders**: `round(q / r) r` with `r = 2 pi / encoder_counts_per_rev` (default 2^20 counts
//!   per joint revolution, 6.0 urad); the velocity is the difference of two readings over the
//!   tick.
//! - **Camera**: the true intrinsics and image size; frame `k` is exposed at the first tick at or
//!   after `k / rate_hz` with the pose of that tick, and delivered `latency_frames` periods after
//!   its nominal time (default 1000 Hz, no latency; `rate_hz = 15`, `latency_frames = 1` is the
//!   A102fc). Frame 0, of the arm at rest at `q_init`, is there from tick 0 (the camera was
//!   already streaming). Gaussian pixel noise of `noise_px` from a ChaCha8 RNG seeded with
//!   `[plant] seed` (two draws per feature per frame, always). Per feature: Behind (not in front
//!   of the camera), Outside (the true projection leaves `[0, w] x [0, h]`), Occluded
//!   (`Scene::occluder` on the segment from the camera centre to the corner), else Visible.
//! - **Collision**: `Scene::first_contact` after each tick; on contact the arm stops at its last
//!   free position, the contact is reported and latched ([`ipc_schema::PlantState::CollisionStop`]),
//!   and commands are ignored until a ResetCollision request.
//! - **Watchdog**: more than `watchdog_ms` (default 20) without a valid command (Track or Hold):
//!   the arm holds the position it had and reports [`ipc_schema::PlantState::WatchdogHold`];
//!   the next valid command resumes tracking. In lockstep time only advances by ticks, so the
//!   watchdog counts ticks (20 ticks of [`ipc_schema::CommandMode::Tick`]).
//! - **Rejection**: a command with NaN or infinity, outside the position limits or above the
//!   speed limits is rejected, counted and never applied (the previous setpoint stays).
//! - **Fault injection** ([`FaultSpec`], flags or the plant control service): freeze the camera,
//!   drop features for N ticks, NaN features for N ticks, an unplanned box at time T.

pub mod params;
pub mod plant;
pub mod run;
pub mod wire;

pub use params::{FaultSpec, ParamsError, PlantParams};
pub use plant::{Command, Frame, Outputs, Plant, TrueFeature};

#[cfg(test)]
mod tests;
