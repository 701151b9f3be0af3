//! The pure controller: `Controller::update(&Inputs, &mut State) -> Outputs`, no I/O (the
//! read / update / write split of ros2_control). The daemon reads the ports into [`Inputs`], calls
//! [`Controller::update`] and writes [`Outputs`] to the ports and the log; the closed-loop tests
//! call it the same way against the plant model.
//!
//! ## Laws
//! - **Tracking** (Eq. 3.29): `r_dot = -kappa I^+ e + I^+ ds*/dt` with `I = I(s*(t), Psi(t), C^,
//!   d*^)` of Eq. 3.25-3.27 and `e = s - s*` (Eq. 2.17). `s*(t)` is compared with the features at
//!   their capture time (`s*(t - age)`), so a camera latency does not show as an error; the
//!   feed-forward `ds*/dt` (Eq. 3.30) is taken at the current reference time.
//! - **Classical IBVS** (Eq. 2.24): `r_dot = -kappa I^+ e` to the constant desired image, with
//!   `I^+` from the desired (`I(s*, Z*^, C^)`), the current (`I(s, Z^, C^)`) or the mean
//!   (`1/2 (I^+(s, Z^) + I^+(s*, Z*^))`, the thesis's mean of the pseudo-inverses; ViSP averages the
//!   matrices instead) interaction matrix (Sec. 2.2.1). The current depths `Z^` are estimated every
//!   cycle from the homography between the desired and the current image with the estimated C^
//!   and d*^: `G = estimate(s*, s)`, `H = C^-1 G C`, decomposition, the candidate that keeps the
//!   points in front of both cameras and whose normal is nearest the desired plane's, then the
//!   scaled reconstruction of Sec. 3.2 (Eq. 3.3). When that fails the last good depths are kept.
//! - **Terminal regulation** (after `s*(t)` ends, `terminal_regulation = true`): joint-space
//!   IBVS `qdot = -k_t (I* J)^+ e` with `I*` at the desired image and `J` the 6x5 camera-frame
//!   Jacobian: it regulates what the 5-DOF arm can reach (NOTES.md) until every feature is within
//!   `converge_px`; the state is then `Converged` and the regulation goes on.
//!
//! ## Kinematics (how a camera twist becomes a joint command)
//! - **Strong** (default, Eq. 2.32): `T' = exp(dt [v_b; w_b]) T` with `T = FK(q_cmd)` and the base
//!   twist of Eq. 2.25 (corrected, NOTES.md), then `q = IK_nearest(T', q_cmd)`. Integration
//!   restarts each cycle from `FK(q_cmd)`, so the part of the twist the arm cannot realise never
//!   winds up; that part, `r_dot - log(T^-1 FK(q))/dt`, is reported as `twist_unrealised`.
//!   With the image projection, tracking inverts `I J` by damped least squares with a damping
//!   that is zero away from singularities ([`damped_pinv`], not in the thesis): under calibration
//!   error the planned `s*(t)` can need the true camera beyond the arm's reach (visibility-45: the
//!   stretched elbow from 3.7 s to 9.5 s), where the plain `(I J)^+` of Eq. 3.29 demands unbounded
//!   joint rates and the run diverged. Near the stretched elbow the step is taken in joint space,
//!   so IK never clamps the elbow exactly straight (a saddle no law leaves).
//! - **Resolved rate** (Eq. 2.31): `qdot = J^+ r_dot`, integrated in joint space.
//! - **Joint space**: `qdot = (I J)^+ (-kappa e + ds*/dt)`.
//!
//! ## Limits and faults
//! A command never leaves the joint position limits or exceeds the speed limits: the joint step is
//! scaled down uniformly to the speed and acceleration limits (direction kept), and a step that
//! would cross a position limit holds the arm and latches `JointLimit`. NaN/inf inputs, stale
//! and lost features make it hold (command `Hold`, `q_cmd := q_measured`) and enter `Fault` with
//! a reason; it resumes when the inputs are valid again if `recover` is set (the reference time
//! is frozen while it holds). Collision, joint-limit, IK and timeout faults latch.
//!
//! ## Time
//! `dt` is the measured time since the previous cycle, so a late cycle integrates the time that
//! really passed; it is capped at `max_dt_s` so a long stall never produces a burst. The reference
//! time advances by the integrated (capped) `dt` at the reference clock's rate (1 while tracking,
//! ramped up over [`RESUME_RAMP_S`] after a resume), so a stalled daemon delays the path instead
//! of leaving the arm behind it. Staleness: features are stale when `now - capture_time`
//! exceeds `max((stale_periods + latency_frames) * camera_period, stale_min_s)`; in lockstep the
//! clock is `tick * 1 ms`, so the same rule is a number of ticks.
//!
//! ## Stages of a cycle
//! [`Controller::update`] is a short pipeline of named stages, as ViSP's `vpServo` separates
//! `computeInteractionMatrix`, `computeError` and `computeControlLaw`:
//! 1. `advance_clock`: the measured and the integrated (capped) `dt`.
//! 2. `supervise`: a run not started or stopped holds; collision and time-out faults.
//! 3. `admit_inputs` (`check_inputs`, `resume`): input faults, the hold in a fault, the resume.
//! 4. `advance_reference_clock`, `reference_at`: the reference clock with its resume ramp, then
//!    `s*`, `Psi` at the features' capture time and `ds*/dt` now (Eq. 3.30).
//! 5. `compute_error`, `update_convergence`: `e = s - s*` (Eq. 2.17), its norm and largest
//!    feature error; convergence.
//! 6. `select_law`, `image_demand`: the law and its gain, the demand `-kappa e + ds*/dt`.
//! 7. `anti_windup`: where the step is integrated from.
//! 8. `compute_interaction_matrix`: `I` and `I^+` of the law (Eq. 3.25-3.27, Sec. 2.2.1, Eq. 3.3).
//! 9. `compute_control_law`: the kinematics, a [`JointStep`] (Eq. 2.32, Eq. 2.31, joint space).
//! 10. `limit_step`: speed and acceleration scaling, the position limits.
//!
//! A stage that ends the cycle without a command returns a `Halt` (hold, or enter a fault).
//! Stages 4-6 and 8 are in the crate-private `law` module, stage 9 and [`damped_pinv`] in
//! [`crate::kinematics`]; both add `impl Controller` blocks.

use crate::guard::{Guard, Motion, Violation};
use crate::law::{image_demand, LawDemand};
use crate::reference::RunReference;
use model::camera::{interaction_matrix_rho, pinv};
use model::scenario::{ControlConfig, Law};
use model::scene::Obstacle;
use model::{Robot, Scenario, Twist, Vec5};
use nalgebra::{DMatrix, Point2};
use serde::{Deserialize, Serialize};

pub use crate::kinematics::{damped_pinv, JointStep, DAMPING_BAND_PX_PER_RAD, DAMPING_PX_PER_RAD};
pub use crate::law::{estimate_depths, ErrorAverage};

/// Largest number of features the controller handles (the wire's `ipc_schema::MAX_FEATURES`;
/// the daemon's wire adapter checks that they agree).
pub const MAX_FEATURES: usize = 8;

/// State of one feature as the controller sees it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FeatState {
    /// Measured.
    Visible,
    /// Outside the image.
    Outside,
    /// Hidden by an obstacle.
    Occluded,
    /// Behind the camera.
    Behind,
    /// Not in the message (or an unknown state).
    #[default]
    Missing,
}

impl FeatState {
    /// One letter for the log: `v`, `o`, `c`, `b`, `m`.
    pub fn letter(self) -> char {
        match self {
            FeatState::Visible => 'v',
            FeatState::Outside => 'o',
            FeatState::Occluded => 'c',
            FeatState::Behind => 'b',
            FeatState::Missing => 'm',
        }
    }

    /// Inverse of [`FeatState::letter`].
    pub fn from_letter(c: char) -> FeatState {
        match c {
            'v' => FeatState::Visible,
            'o' => FeatState::Outside,
            'c' => FeatState::Occluded,
            'b' => FeatState::Behind,
            _ => FeatState::Missing,
        }
    }
}

/// The latest camera frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FeatureFrame {
    /// Camera frame counter.
    pub frame: u64,
    /// Capture time on the run clock (s).
    pub capture_s: f64,
    /// When the daemon last received a feature message, on the run clock (s). Older than the
    /// staleness bound: the stream is lost (no messages); else an old `capture_s` means a
    /// frozen camera (stale).
    pub received_s: f64,
    /// Number of features in the message.
    pub n: usize,
    /// Pixels `[u, v]`.
    pub px: [[f64; 2]; MAX_FEATURES],
    /// States.
    pub state: [FeatState; MAX_FEATURES],
}

impl Default for FeatureFrame {
    fn default() -> Self {
        FeatureFrame {
            frame: 0,
            capture_s: 0.0,
            received_s: 0.0,
            n: 0,
            px: [[0.0; 2]; MAX_FEATURES],
            state: [FeatState::Missing; MAX_FEATURES],
        }
    }
}

/// The latest joint state.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct JointInput {
    /// Time the encoders were read, on the run clock (s).
    pub time_s: f64,
    /// Measured joint positions (rad).
    pub q: [f64; 5],
    /// Measured joint velocities (rad/s), from the encoders.
    pub qdot: [f64; 5],
}

/// What the plant reports besides encoders and features.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct PlantInput {
    /// A link touched an obstacle; the arm stopped.
    pub collision: bool,
    /// Bit i: joint i rests against a hard stop.
    pub at_stop: u32,
    /// Raw `ipc_schema::PlantState` (0 = unknown), for the log.
    pub state: u32,
    /// `ipc_schema::plant_flags` bits, for the log.
    pub flags: u32,
    /// Plant tick of the latest joint state (lockstep: the tick this cycle answers).
    pub tick: u64,
}

/// One cycle's inputs.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Inputs {
    /// Now on the run clock (s): CLOCK_MONOTONIC in realtime, `tick * 1 ms` in lockstep.
    pub now_s: f64,
    /// Latest joint state, if any arrived.
    pub joints: Option<JointInput>,
    /// Latest camera frame, if any arrived (a slow camera repeats its last frame).
    pub features: Option<FeatureFrame>,
    /// Plant status.
    pub plant: PlantInput,
}

/// Why the controller holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Fault {
    /// A feature coordinate is NaN or infinite.
    NanFeatures,
    /// The latest frame is older than the staleness bound.
    StaleFeatures,
    /// No frame yet, a feature is missing or behind the camera, or the count is wrong.
    LostFeatures,
    /// A feature left the image.
    FeatureOutside,
    /// A feature is occluded.
    FeatureOccluded,
    /// A joint reading is NaN or infinite.
    NanJointState,
    /// The joint state is older than the bound.
    StaleJointState,
    /// No joint state yet.
    NoJointState,
    /// The command would cross a joint position limit (latched).
    JointLimit,
    /// Inverse kinematics found no continuous branch inside the limits (latched).
    IkFailure,
    /// The plant reported a collision (latched).
    Collision,
    /// `max_duration_s` passed without convergence (latched).
    Timeout,
    /// The execution guard refused a command: its motion, braking included, could come closer
    /// than `min_clearance_m` to an obstacle, the floor or another body (latched; the reason is
    /// in [`Outputs::guard`]).
    WouldCollide,
    /// The execution guard refused a command: its motion, braking included, goes deeper into the
    /// `joint_limit_margin_deg` band next to a joint limit (latched).
    WouldPassJointLimit,
    /// A numerical failure (non-finite command) (latched).
    Internal,
}

impl Fault {
    /// True for input faults the controller may recover from by itself.
    pub fn recoverable(self) -> bool {
        matches!(
            self,
            Fault::NanFeatures
                | Fault::StaleFeatures
                | Fault::LostFeatures
                | Fault::FeatureOutside
                | Fault::FeatureOccluded
                | Fault::NanJointState
                | Fault::StaleJointState
                | Fault::NoJointState
        )
    }
}

/// Mode of a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Mode {
    /// Not started.
    Ready,
    /// Tracking `s*(t)`.
    Tracking,
    /// Regulating to the desired image (classical law, or after `s*(t)` ended).
    Regulating,
    /// Every feature within `converge_px`; still regulating.
    Converged,
    /// Holding because of a fault.
    Fault,
    /// Stopped by request; holding.
    Stopped,
}

/// Which law produced this cycle's command.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LawUsed {
    /// No law (holding).
    None,
    /// Eq. 3.29.
    Tracking,
    /// Eq. 2.24.
    Classical,
    /// Joint-space IBVS to the desired image.
    Terminal,
}

/// What the command asks the plant.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CmdMode {
    /// Track `q` with feed-forward `qdot`.
    Track,
    /// Hold where the arm is.
    Hold,
}

/// The joint command.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Command {
    pub mode: CmdMode,
    /// Setpoint (rad), inside the limits.
    pub q: [f64; 5],
    /// Feed-forward velocity (rad/s), inside the speed limits.
    pub qdot: [f64; 5],
}

/// Bits of [`Outputs::limited`].
pub mod limited {
    /// The step was scaled to the speed limits.
    pub const VELOCITY: u8 = 1 << 0;
    /// The step was scaled to the acceleration limits.
    pub const ACCELERATION: u8 = 1 << 1;
    /// `dt` was capped at `max_dt_s`.
    pub const DT_CAPPED: u8 = 1 << 2;
    /// The current depths could not be estimated; the last good ones were used.
    pub const DEPTH_FALLBACK: u8 = 1 << 3;
}

/// One cycle's outputs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Outputs {
    pub command: Command,
    pub mode: Mode,
    pub fault: Option<Fault>,
    /// The law of this cycle.
    pub law: LawUsed,
    /// Measured time since the previous cycle (s).
    pub dt_meas_s: f64,
    /// Time integrated (s): `min(dt_meas, max_dt)`.
    pub dt_s: f64,
    /// Time since the run started (s).
    pub t_run_s: f64,
    /// Reference time (s).
    pub t_ref_s: f64,
    /// Age of the frame used (s).
    pub feature_age_s: f64,
    /// Number of features `n`.
    pub n: usize,
    /// `s*` at the frame's capture time (px), `[u_0, v_0, ...]`.
    pub s_star: [f64; 2 * MAX_FEATURES],
    /// `ds*/dt` (px/s).
    pub s_star_dot: [f64; 2 * MAX_FEATURES],
    /// `e = s - s*` (px).
    pub e: [f64; 2 * MAX_FEATURES],
    /// `||e||` (px).
    pub error_norm_px: f64,
    /// Largest per-feature error `max_j |s_j - s*_j|` (px): the tracking error.
    pub max_error_px: f64,
    /// Commanded camera twist `[v; w]` in the camera frame (m/s, rad/s).
    pub twist: [f64; 6],
    /// The part of `twist` the arm cannot realise (camera frame).
    pub twist_unrealised: [f64; 6],
    /// [`limited`] bits.
    pub limited: u8,
    /// True on the cycle the error first fell under `converge_px`.
    pub converged_now: bool,
    /// True on the cycle a fault was entered.
    pub fault_now: bool,
    /// The execution guard's certified clearance over this command's predicted motion (m;
    /// NaN when no command was checked).
    pub clearance_m: f64,
    /// Why the guard refused this cycle's command.
    pub guard: Option<Violation>,
}

impl Default for Outputs {
    fn default() -> Self {
        Outputs {
            command: Command {
                mode: CmdMode::Hold,
                q: [0.0; 5],
                qdot: [0.0; 5],
            },
            mode: Mode::Ready,
            fault: None,
            law: LawUsed::None,
            dt_meas_s: 0.0,
            dt_s: 0.0,
            t_run_s: 0.0,
            t_ref_s: 0.0,
            feature_age_s: 0.0,
            n: 0,
            s_star: [0.0; 2 * MAX_FEATURES],
            s_star_dot: [0.0; 2 * MAX_FEATURES],
            e: [0.0; 2 * MAX_FEATURES],
            error_norm_px: f64::NAN,
            max_error_px: f64::NAN,
            twist: [0.0; 6],
            twist_unrealised: [0.0; 6],
            limited: 0,
            converged_now: false,
            fault_now: false,
            clearance_m: f64::NAN,
            guard: None,
        }
    }
}

pub use model::scenario::Projection;

/// Default share of each joint's acceleration limit that the commanded velocity may change by
/// (not in the thesis). The plant's servo clips at the full limit; it needs headroom to follow a
/// command that already changes at that limit. Commanding the full limit, the two clippings in
/// series lag and the loop oscillates with a growing amplitude once a disturbance saturates it:
/// measured in lockstep on thesis-visibility at gain 100/s, a 22-200 ms stall of the plant's
/// messages at 0.27 s or 1 s lost the target at shares 1.0 and 3.0, and converged (0.5-10.7 px
/// at most) at 0.5 and 0.8.
pub const ACCEL_SHARE: f64 = 0.8;

/// Default largest gap (rad) between the command the controller integrates from and the measured
/// joints (not in the thesis; anti-windup). In a realtime demo the gap was 0.11 mrad at p50 and
/// 0.29 mrad at p99, so 2 mrad binds only when the plant could not follow. Without it a 28 ms
/// stall of the daemon (the plant keeping the last command) left the setpoint 57-70 mrad ahead of
/// the arm and the run oscillated at the acceleration limit: in lockstep at gain 100/s a 28-50 ms
/// stall at 0.27, 1, 3 or 5 s lost the target; with it every one converged (at most 24 px off
/// on the way; 10 px at gain 30/s).
pub const WINDUP_RAD: f64 = 0.002;

/// Time (s) over which the reference clock ramps back to full rate after a resume from a fault
/// (not in the thesis), from the rate the arm's measured motion gives
/// (`Controller::resume_rate`); the planner starts every path with a ramp of the same length
/// (`planner::post::TimingOptions::min_ramp_s`). Before, a resume restarted the command from rest
/// under a reference at full speed: a 22 ms stall of the plant's messages on thesis-visibility
/// (a hold of 2 ms, the arm still moving) set the elbow braking and re-accelerating at its limit,
/// and the run lost the target (measured in lockstep at gain 100/s, and once in a realtime demo).
pub const RESUME_RAMP_S: f64 = 0.5;

/// The controller's parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct ControllerConfig {
    /// Law, interaction, gains, kinematics, convergence, recovery, duration (the scenario's
    /// `[control]`).
    pub control: ControlConfig,
    /// Camera period (s) (`1 / camera.rate_hz`).
    pub camera_period_s: f64,
    /// Camera latency (frames).
    pub camera_latency_frames: u32,
    /// Features are stale after `(stale_periods + latency) * camera_period` ...
    pub stale_periods: f64,
    /// ... and at least this long (s).
    pub stale_min_s: f64,
    /// The joint state is stale after this long (s).
    pub joint_stale_s: f64,
    /// Cap on the integrated `dt` (s).
    pub max_dt_s: f64,
    /// Relative singular-value threshold of the pseudo-inverses (ViSP's 1e-6).
    pub pinv_threshold: f64,
    /// Largest joint step (rad) an IK answer may take from `q_cmd`; a larger one means the
    /// nearest branch left the limits and IK jumped to another.
    pub ik_jump_rad: f64,
    /// Image size (px), for the visibility check of measured features.
    pub image_size_px: [f64; 2],
    /// Twist projection of strong kinematic control.
    pub strong_projection: Projection,
    /// Damping `mu` (px/rad) of the damped least-squares inverse of the image-joint Jacobian
    /// `I J` ([`damped_pinv`]) in tracking (image projection and joint-space kinematics): motions
    /// the arm can hardly make (the stretched elbow) are not demanded.
    pub damping_px_per_rad: f64,
    /// Variable damping: only while the smallest singular value of `I J` is under this (px/rad);
    /// 0 = constant damping ([`damped_pinv`]).
    pub damping_band_px_per_rad: f64,
    /// The same damping for terminal regulation (px/rad); 0 (default) = the plain pseudo-inverse.
    pub terminal_damping_px_per_rad: f64,
    /// Share of each joint's acceleration limit the commands use ([`ACCEL_SHARE`]).
    pub accel_share: f64,
    /// Largest gap between the integrated command and the measured joints (rad, [`WINDUP_RAD`]).
    pub windup_rad: f64,
    /// The collision scene the execution guard checks commands against (the scenario's
    /// obstacles and floor; [`crate::guard`]).
    pub obstacles: Vec<Obstacle>,
    /// Floor height (m), or `None`.
    pub floor_z: Option<f64>,
    /// Run the execution guard (default). Only the update benchmark turns it off, to measure
    /// its cost; no scenario key reaches it.
    pub guard_enabled: bool,
}

impl ControllerConfig {
    /// The parameters of a scenario.
    pub fn from_scenario(sc: &Scenario) -> ControllerConfig {
        ControllerConfig {
            control: sc.control.clone(),
            camera_period_s: 1.0 / sc.camera_rate_hz,
            camera_latency_frames: sc.camera_latency_frames,
            stale_periods: 3.0,
            stale_min_s: 0.020,
            joint_stale_s: 0.020,
            max_dt_s: 0.010,
            pinv_threshold: 1e-6,
            ik_jump_rad: 0.2,
            image_size_px: [
                f64::from(sc.camera.width_px),
                f64::from(sc.camera.height_px),
            ],
            strong_projection: sc.control.projection,
            damping_px_per_rad: DAMPING_PX_PER_RAD,
            damping_band_px_per_rad: DAMPING_BAND_PX_PER_RAD,
            terminal_damping_px_per_rad: 0.0,
            accel_share: ACCEL_SHARE,
            windup_rad: WINDUP_RAD,
            obstacles: sc.scene.obstacles.clone(),
            floor_z: sc.scene.floor_z,
            guard_enabled: true,
        }
    }

    /// The staleness bound of the features (s).
    pub fn feature_stale_s(&self) -> f64 {
        ((self.stale_periods + f64::from(self.camera_latency_frames)) * self.camera_period_s)
            .max(self.stale_min_s)
    }

    /// The nominal control period (s).
    pub fn period_s(&self) -> f64 {
        1.0 / self.control.rate_hz
    }
}

/// Mutable state of a run.
#[derive(Debug, Clone, PartialEq)]
pub struct State {
    pub mode: Mode,
    pub fault: Option<Fault>,
    /// The mode to resume after a recoverable fault.
    pub resume_mode: Mode,
    /// Last commanded position (rad).
    pub q_cmd: Vec5,
    /// Last commanded velocity (rad/s).
    pub qdot_cmd: Vec5,
    /// Run clock of the previous cycle (s).
    pub last_now_s: Option<f64>,
    /// Time since start (s).
    pub t_run_s: f64,
    /// Reference time (s).
    pub t_ref_s: f64,
    /// Rate of the reference clock, `d t_ref / dt` in [0, 1]: 1 while tracking, ramped up from 0
    /// over [`RESUME_RAMP_S`] after a resume, so the arm, held at rest, is not asked for the
    /// planned speed at once.
    pub ref_rate: f64,
    /// Spline cursor.
    pub cursor: usize,
    /// Last good estimate of the current depths (m), classical law.
    pub depths: Vec<f64>,
    /// Run time at convergence (s).
    pub converged_at_s: Option<f64>,
    /// Cycles run.
    pub cycles: u64,
    /// Faults entered.
    pub faults: u64,
    /// Cycles with stale features.
    pub stale_features: u64,
    /// Cycles with lost features (missing, outside, occluded, behind).
    pub lost_features: u64,
    /// Cycles with NaN inputs.
    pub nan_inputs: u64,
    /// Largest tracking error so far (px), over cycles with valid features.
    pub max_error_px: f64,
    /// A request to leave a latched fault, honoured when the inputs are valid.
    pub clear_requested: bool,
    /// The averaged error of the convergence rule under noise.
    pub error_avg: ErrorAverage,
}

/// The controller of one run: configuration, arm model and reference (all immutable).
#[derive(Debug, Clone)]
pub struct Controller {
    pub cfg: ControllerConfig,
    pub robot: Robot,
    pub reference: RunReference,
    /// `I(s*, Z*^, C^)` at the desired image (Eq. 3.25 with `Psi = rho*`).
    pub(crate) l_desired: DMatrix<f64>,
    /// Its pseudo-inverse.
    pub(crate) l_desired_pinv: DMatrix<f64>,
    /// The execution guard.
    pub guard: Guard,
}

fn v5(a: &[f64; 5]) -> Vec5 {
    Vec5::from_column_slice(a)
}

fn a5(v: &Vec5) -> [f64; 5] {
    [v[0], v[1], v[2], v[3], v[4]]
}

fn a6(v: &Twist) -> [f64; 6] {
    [v[0], v[1], v[2], v[3], v[4], v[5]]
}

impl Controller {
    /// A controller for one reference.
    pub fn new(cfg: ControllerConfig, robot: Robot, reference: RunReference) -> Controller {
        let px: Vec<Point2<f64>> = reference
            .s_desired_px
            .iter()
            .map(|p| Point2::new(p[0], p[1]))
            .collect();
        let l_desired = interaction_matrix_rho(
            &reference.intrinsics,
            &px,
            &reference.rho_desired,
            reference.d_star_m,
        );
        let l_desired_pinv = pinv(&l_desired, cfg.pinv_threshold);
        let guard = Guard::new(
            cfg.obstacles.clone(),
            cfg.floor_z,
            cfg.control.min_clearance_m,
            cfg.control.joint_limit_margin_deg.to_radians(),
            robot.max_acceleration * cfg.accel_share,
        );
        Controller {
            cfg,
            robot,
            reference,
            l_desired,
            l_desired_pinv,
            guard,
        }
    }

    /// Distance (px) of a pixel inside the image border (negative outside).
    pub fn border_margin(&self, p: &Point2<f64>) -> f64 {
        let [w, h] = self.cfg.image_size_px;
        model::camera::border_margin(p, w, h)
    }

    /// A new run starting from the measured joints `q_meas`.
    pub fn start(&self, q_meas: [f64; 5]) -> State {
        let first = if self.cfg.control.law == Law::Classical || self.reference.regulation_only() {
            Mode::Regulating
        } else {
            Mode::Tracking
        };
        let d = self.reference.d_star_m;
        State {
            mode: first,
            fault: None,
            resume_mode: first,
            q_cmd: v5(&q_meas),
            qdot_cmd: Vec5::zeros(),
            last_now_s: None,
            t_run_s: 0.0,
            t_ref_s: 0.0,
            ref_rate: 1.0,
            cursor: 0,
            depths: self.reference.rho_desired.iter().map(|r| r * d).collect(),
            converged_at_s: None,
            cycles: 0,
            faults: 0,
            stale_features: 0,
            lost_features: 0,
            nan_inputs: 0,
            max_error_px: 0.0,
            clear_requested: false,
            error_avg: ErrorAverage::default(),
        }
    }

    /// Stops the run: the arm holds from the next cycle on.
    pub fn stop(&self, st: &mut State) {
        st.mode = Mode::Stopped;
    }

    /// Leaves a latched fault (by request): the run resumes with the mode it had, from the
    /// measured position, if the inputs are valid at the next cycle.
    pub fn clear_fault(&self, st: &mut State) {
        if st.mode == Mode::Fault {
            st.clear_requested = true;
        }
    }

    /// Checks the inputs; `Ok((q_meas, frame))` or the fault they show.
    fn check_inputs<'a>(
        &self,
        inp: &'a Inputs,
        st: &mut State,
    ) -> Result<(Vec5, &'a FeatureFrame), Fault> {
        let j = inp.joints.ok_or(Fault::NoJointState)?;
        if j.q.iter().any(|v| !v.is_finite()) || !j.time_s.is_finite() {
            st.nan_inputs += 1;
            return Err(Fault::NanJointState);
        }
        if inp.now_s - j.time_s > self.cfg.joint_stale_s + 1e-6 {
            return Err(Fault::StaleJointState);
        }
        let q = v5(&j.q);
        let Some(f) = inp.features.as_ref() else {
            st.lost_features += 1;
            return Err(Fault::LostFeatures);
        };
        // 1 us of tolerance: run-clock seconds are differences of large floats.
        let bound = self.cfg.feature_stale_s() + 1e-6;
        if inp.now_s - f.received_s > bound {
            st.lost_features += 1;
            return Err(Fault::LostFeatures);
        }
        if inp.now_s - f.capture_s > bound || !f.capture_s.is_finite() {
            st.stale_features += 1;
            return Err(Fault::StaleFeatures);
        }
        let n = self.reference.n;
        if f.n != n {
            st.lost_features += 1;
            return Err(Fault::LostFeatures);
        }
        let [w, h] = self.cfg.image_size_px;
        for j in 0..n {
            let fault = match f.state[j] {
                FeatState::Visible => {
                    let [u, v] = f.px[j];
                    if !(u.is_finite() && v.is_finite()) {
                        st.nan_inputs += 1;
                        return Err(Fault::NanFeatures);
                    }
                    if !(u >= 0.0 && u <= w && v >= 0.0 && v <= h) {
                        Some(Fault::FeatureOutside)
                    } else {
                        None
                    }
                }
                FeatState::Outside => Some(Fault::FeatureOutside),
                FeatState::Occluded => Some(Fault::FeatureOccluded),
                FeatState::Behind | FeatState::Missing => Some(Fault::LostFeatures),
            };
            if let Some(fl) = fault {
                st.lost_features += 1;
                return Err(fl);
            }
        }
        Ok((q, f))
    }

    fn hold(&self, st: &mut State, q_meas: Option<Vec5>, out: &mut Outputs) {
        if let Some(q) = q_meas {
            // Clamp so a later resume never starts outside the limits.
            st.q_cmd = Vec5::from_fn(|i, _| q[i].clamp(self.robot.lower[i], self.robot.upper[i]));
        }
        st.qdot_cmd = Vec5::zeros();
        out.command = Command {
            mode: CmdMode::Hold,
            q: a5(&st.q_cmd),
            qdot: [0.0; 5],
        };
        out.law = LawUsed::None;
    }

    fn enter_fault(&self, st: &mut State, f: Fault, q_meas: Option<Vec5>, out: &mut Outputs) {
        if st.mode != Mode::Fault {
            st.resume_mode = st.mode;
            st.faults += 1;
            out.fault_now = true;
        }
        st.mode = Mode::Fault;
        st.fault = Some(f);
        self.hold(st, q_meas, out);
    }

    /// One control cycle. Pure: the result depends only on `inp`, `st` and `self`. The stages
    /// are listed in the module docs.
    pub fn update(&self, inp: &Inputs, st: &mut State) -> Outputs {
        let n2 = 2 * self.reference.n;
        let mut out = Outputs {
            n: self.reference.n,
            ..Outputs::default()
        };
        st.cycles += 1;
        let (dt_meas, dt) = self.advance_clock(inp, st, &mut out);

        // Supervision: start and stop, latched faults, the inputs, hold and resume.
        if let Err(h) = self.supervise(inp, st, dt_meas) {
            return self.halt(h, st, out);
        }
        let m = match self.admit_inputs(inp, st) {
            Ok(m) => m,
            Err(h) => return self.halt(h, st, out),
        };

        // The reference at the features' capture time (Eq. 3.30) and the error (Eq. 2.17).
        out.feature_age_s = (inp.now_s - m.frame.capture_s).max(0.0);
        let tracking = self.advance_reference_clock(st, dt, m.resumed);
        let rho = self.reference_at(st, tracking, m.resumed, &m.q_meas, &mut out);
        let max_err = self.compute_error(m.frame, &mut out);
        out.converged_now = self.update_convergence(st, m.frame, &out.e[..n2], max_err);

        // The law (Eq. 3.29, Eq. 2.24 or terminal): the image-space demand and its interaction.
        let (law, gain) = self.select_law(tracking);
        out.law = law;
        let sdot = image_demand(&out.e[..n2], &out.s_star_dot[..n2], gain);
        let q0 = self.anti_windup(&m.q_meas, st);
        let s_star = &out.s_star[..n2];
        let interaction =
            self.compute_interaction_matrix(law, s_star, &rho, m.frame, st, &mut out.limited);
        let demand = LawDemand {
            law,
            sdot,
            interaction,
        };

        // The kinematics (Eq. 2.32, Eq. 2.31 or joint space), then the limits.
        let step = self.compute_control_law(&demand, &q0, &st.qdot_cmd, dt, &mut out.limited);
        let step = match step {
            Ok(step) => step,
            Err(f) => return self.halt(Halt::Fault(f, Some(m.q_meas)), st, out),
        };
        out.twist = a6(&step.twist);
        out.twist_unrealised = a6(&step.twist_unrealised);
        // Limits: speed and acceleration by uniform scaling, position by fault.
        if let Err(f) = self.limit_step(&q0, &step.q, st, dt, &mut out) {
            return self.halt(Halt::Fault(f, Some(m.q_meas)), st, out);
        }
        // The execution guard: the command's motion, braking included, against the scene.
        if let Err(f) = self.guard_step(inp, &m.q_meas, st, &mut out) {
            return self.halt(Halt::Fault(f, Some(m.q_meas)), st, out);
        }
        out.command = Command {
            mode: CmdMode::Track,
            q: a5(&st.q_cmd),
            qdot: a5(&st.qdot_cmd),
        };
        self.finish(st, &mut out);
        out
    }

    /// The clock: the measured time since the previous cycle (the nominal period on the first)
    /// and the integrated `dt`, capped at `max_dt_s` so a stall never bursts
    /// ([`limited::DT_CAPPED`]). Returns `(dt_meas, dt)` (s).
    fn advance_clock(&self, inp: &Inputs, st: &mut State, out: &mut Outputs) -> (f64, f64) {
        let cfg = &self.cfg;
        let dt_meas = match st.last_now_s {
            Some(t) => (inp.now_s - t).max(0.0),
            None => cfg.period_s(),
        };
        st.last_now_s = Some(inp.now_s);
        let dt = dt_meas.min(cfg.max_dt_s);
        if dt_meas > cfg.max_dt_s {
            out.limited |= limited::DT_CAPPED;
        }
        out.dt_meas_s = dt_meas;
        out.dt_s = dt;
        (dt_meas, dt)
    }

    /// The run's supervision before the inputs are read: a run not started or stopped holds;
    /// else the run clock advances by `dt_meas`, and a collision or the time-out latches a fault.
    fn supervise(&self, inp: &Inputs, st: &mut State, dt_meas: f64) -> Result<(), Halt> {
        if matches!(st.mode, Mode::Ready | Mode::Stopped) {
            return Err(Halt::Hold);
        }
        st.t_run_s += dt_meas;

        if inp.plant.collision {
            return Err(Halt::Fault(Fault::Collision, measured_joints(inp)));
        }

        // The time-out also ends a recoverable fault that never clears (a target lost for good).
        let timed_out = st.t_run_s > self.cfg.control.max_duration_s;
        if timed_out && st.mode != Mode::Converged && st.fault != Some(Fault::Timeout) {
            return Err(Halt::Fault(Fault::Timeout, measured_joints(inp)));
        }
        Ok(())
    }

    /// Checks the inputs ([`Controller::check_inputs`]). In a fault, holds until they are valid
    /// and the fault may be left (recoverable and `recover` set, or a clear requested), then
    /// resumes ([`Controller::resume`]); a recoverable fault follows what the inputs show. Out
    /// of a fault, invalid inputs enter one.
    fn admit_inputs<'a>(&self, inp: &'a Inputs, st: &mut State) -> Result<Measured<'a>, Halt> {
        let checked = self.check_inputs(inp, st);
        let mut resumed = false;
        if st.mode == Mode::Fault {
            let f = st.fault.unwrap_or(Fault::Internal);
            let may_resume = (f.recoverable() && self.cfg.control.recover) || st.clear_requested;
            match &checked {
                Ok(_) if may_resume => {
                    self.resume(inp, st);
                    resumed = true;
                }
                Ok(_) => return Err(Halt::Hold),
                Err(e) => {
                    if f.recoverable() {
                        st.fault = Some(*e);
                    }
                    return Err(Halt::Hold);
                }
            }
        }
        match checked {
            Ok((q_meas, frame)) => Ok(Measured {
                q_meas,
                frame,
                resumed,
            }),
            Err(f) => Err(Halt::Fault(f, measured_joints(inp))),
        }
    }

    /// Leaves a fault for the mode it interrupted.
    fn resume(&self, inp: &Inputs, st: &mut State) {
        st.mode = st.resume_mode;
        st.fault = None;
        st.clear_requested = false;
        // Restart the integration from where the arm is and how it moves (a short
        // hold leaves it moving); the reference clock restarts in `reference_at`.
        if let Some(q) = measured_joints(inp) {
            st.q_cmd = q;
        }
        let r = &self.robot.max_velocity;
        st.qdot_cmd = inp
            .joints
            .map(|j| v5(&j.qdot))
            .filter(|v| v.iter().all(|x| x.is_finite()))
            .map_or_else(Vec5::zeros, |v| {
                Vec5::from_fn(|i, _| v[i].clamp(-r[i], r[i]))
            });
    }

    /// Ends a cycle without a command: holds, or enters the fault (holding at the measured
    /// joints when they are known).
    fn halt(&self, h: Halt, st: &mut State, mut out: Outputs) -> Outputs {
        match h {
            Halt::Hold => self.hold(st, None, &mut out),
            Halt::Fault(f, q_meas) => self.enter_fault(st, f, q_meas, &mut out),
        }
        self.finish(st, &mut out);
        out
    }

    /// The run's state in the outputs.
    fn finish(&self, st: &State, out: &mut Outputs) {
        out.mode = st.mode;
        out.fault = st.fault;
        out.t_run_s = st.t_run_s;
        out.t_ref_s = st.t_ref_s;
    }

    /// Anti-windup (not in the thesis): integrate from the command, but never more than
    /// `windup_rad` from the measured joints, so a plant that could not follow (its own
    /// limits, a stalled daemon) is not left behind an ever further setpoint. Returns the
    /// integration start `q0`, also stored as `q_cmd`.
    fn anti_windup(&self, q_meas: &Vec5, st: &mut State) -> Vec5 {
        let w = self.cfg.windup_rad;
        let q0 = Vec5::from_fn(|i, _| q_meas[i] + (st.q_cmd[i] - q_meas[i]).clamp(-w, w));
        st.q_cmd = q0;
        q0
    }
    /// The execution guard ([`crate::guard`]) on the command `limit_step` stored in `st`: its
    /// certified clearance goes to `out.clearance_m`; a violation to `out.guard` and a fault.
    fn guard_step(
        &self,
        inp: &Inputs,
        q_meas: &Vec5,
        st: &State,
        out: &mut Outputs,
    ) -> Result<(), Fault> {
        if !self.cfg.guard_enabled {
            return Ok(());
        }
        let qdot_meas = inp
            .joints
            .map(|j| v5(&j.qdot))
            .filter(|v| v.iter().all(|x| x.is_finite()))
            .unwrap_or(st.qdot_cmd);
        let motion = Motion {
            q_meas: *q_meas,
            qdot_meas,
            q_cmd: st.q_cmd,
            qdot_cmd: st.qdot_cmd,
        };
        match self.guard.check(&self.robot, &motion) {
            Ok(c) => {
                out.clearance_m = c;
                Ok(())
            }
            Err(v) => {
                out.guard = Some(v);
                Err(match v {
                    Violation::Collision { .. } => Fault::WouldCollide,
                    Violation::JointLimit { .. } => Fault::WouldPassJointLimit,
                })
            }
        }
    }

    /// Applies the speed and acceleration limits to the step `q0 -> q_new` and stores the result
    /// in `st` (`q_cmd`, `qdot_cmd`).
    fn limit_step(
        &self,
        q0: &Vec5,
        q_new: &Vec5,
        st: &mut State,
        dt: f64,
        out: &mut Outputs,
    ) -> Result<(), Fault> {
        let r = &self.robot;
        if dt <= 0.0 {
            return Ok(()); // nothing to integrate: repeat the last command
        }
        let mut qdot = (q_new - q0) / dt;
        if qdot.iter().any(|v| !v.is_finite()) {
            return Err(Fault::Internal);
        }
        // Speed (never exceeded): scale uniformly.
        let sv = (0..5)
            .map(|i| qdot[i].abs() / r.max_velocity[i])
            .fold(0.0, f64::max);
        if sv > 1.0 {
            qdot /= sv;
            out.limited |= limited::VELOCITY;
        }
        // Acceleration: limit the change of the commanded velocity, uniformly.
        let dq = qdot - st.qdot_cmd;
        let sa = (0..5)
            .map(|i| dq[i].abs() / (self.cfg.accel_share * r.max_acceleration[i] * dt))
            .fold(0.0, f64::max);
        if sa > 1.0 {
            qdot = st.qdot_cmd + dq / sa;
            out.limited |= limited::ACCELERATION;
            // The blend of two in-limit speeds stays in limit; re-check for safety.
            let sv = (0..5)
                .map(|i| qdot[i].abs() / r.max_velocity[i])
                .fold(0.0, f64::max);
            if sv > 1.0 {
                qdot /= sv;
            }
        }
        let q = q0 + qdot * dt;
        if !r.within_limits(&q) {
            return Err(Fault::JointLimit);
        }
        st.q_cmd = q;
        st.qdot_cmd = qdot;
        Ok(())
    }
}

/// Why a cycle ends without a command.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Halt {
    /// Hold the command (not started, stopped, or waiting in a fault).
    Hold,
    /// Enter (or stay in) the fault, holding at the measured joints when they are known.
    Fault(Fault, Option<Vec5>),
}

/// The inputs a cycle runs on, once admitted.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Measured<'a> {
    /// Measured joints (rad).
    q_meas: Vec5,
    /// The camera frame.
    frame: &'a FeatureFrame,
    /// The cycle resumes from a fault.
    resumed: bool,
}

/// The measured joints, when the reading is finite.
fn measured_joints(inp: &Inputs) -> Option<Vec5> {
    inp.joints
        .filter(|j| j.q.iter().all(|v| v.is_finite()))
        .map(|j| v5(&j.q))
}
