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
//! time advances by the measured time. Staleness: features are stale when `now - capture_time`
//! exceeds `max((stale_periods + latency_frames) * camera_period, stale_min_s)`; in lockstep the
//! clock is `tick * 1 ms`, so the same rule is a number of ticks.

use crate::reference::RunReference;
use model::camera::{interaction_matrix, interaction_matrix_rho, pinv};
use model::homography;
use model::scenario::{ControlConfig, Interaction, Kinematics, Law};
use model::{se3, Robot, Scenario, Twist, Vec5};
use nalgebra::{DMatrix, DVector, Point2, Vector3};
use serde::{Deserialize, Serialize};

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
        }
    }
}

pub use model::scenario::Projection;

/// Default damping `mu` of [`damped_pinv`] (px/rad), reached at a singularity; equal to the band,
/// so the filter is `s / band^2` under the band (see [`damped_pinv`]). Measured with `vservo eval`
/// over gains 30-150/s: 15 px/rad passes every tracking scenario (visibility-45 at 3.7-4.6 px);
/// 10-12 px/rad lets visibility-45 at 100-150/s wander to 18-39 px near the stretched elbow, and
/// 20 px/rad doubles the tracking error of the calibrated runs (0.21 px on thesis-visibility).
pub const DAMPING_PX_PER_RAD: f64 = 15.0;

/// Default band of the variable damping (px/rad), see [`damped_pinv`]: the damping acts only
/// while the smallest singular value of `I J` is under it. Along the calibrated paths the
/// smallest singular value is 5-15 px/rad, so the damping trims only the weakest direction there.
pub const DAMPING_BAND_PX_PER_RAD: f64 = 15.0;

/// Damped least-squares inverse `M^T (M M^T + mu^2 I)^-1 = sum_i s_i / (s_i^2 + mu^2) v_i u_i^T`
/// (not in the thesis, which inverts `I` with Eq. 2.24's `I^+`). Under calibration error the
/// planned `s*(t)` is not exactly what the true camera sees along any arm motion; on
/// visibility-45 following it needs the camera beyond the arm's reach for seconds, where `I J`
/// loses rank (stretched elbow, `q3 = 0`) and the plain pseudo-inverse of Eq. 3.29 asks for
/// unbounded joint rates. Damped, the arm stays stretched and the error stays at the few pixels
/// of the unreachable part.
///
/// With `band > 0` the damping is variable (Chiaverini): `mu^2 (1 - (s_min / band)^2)` while the
/// smallest singular value `s_min` is under `band`, none above, so away from singularities it is
/// the plain pseudo-inverse. With `mu = band` (the defaults) the gain of the weakest direction is
/// `s / band^2` under the band and `1 / s` above: continuous, never above `1 / band`, and with a
/// slope of at most `1 / band^2`. A damping larger than the band makes the gain climb steeply just
/// under it (slope `(2 mu^2 - band^2) / band^4` at the band); measured: with `mu = 20`,
/// `band = 6` the joint-rate demand of occlusion-spline-40 jumped as `s_min` crossed 6 px/rad,
/// saturated the elbow's acceleration at 0.22 s and lost the target at 1.3 s.
pub fn damped_pinv(m: &DMatrix<f64>, mu: f64, band: f64) -> DMatrix<f64> {
    let svd = m.clone().svd(true, true);
    let (Some(u), Some(vt)) = (svd.u, svd.v_t) else {
        return DMatrix::zeros(m.ncols(), m.nrows());
    };
    let smax = svd.singular_values.max();
    let smin = svd.singular_values.min();
    let mu = if band > 0.0 {
        mu * (1.0 - (smin / band).powi(2)).max(0.0).sqrt()
    } else {
        mu
    };
    let mut s_inv = DMatrix::zeros(vt.nrows(), u.ncols());
    for (i, &s) in svd.singular_values.iter().enumerate() {
        if s > 1e-12 * smax && s > 0.0 {
            s_inv[(i, i)] = s / (s * s + mu * mu);
        }
    }
    vt.transpose() * s_inv * u.transpose()
}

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

/// Elbow angle (rad) under which strong control steps in joint space rather than through IK
/// (see `Controller::strong`).
const ELBOW_MARGIN_RAD: f64 = 0.05;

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
}

/// The controller of one run: configuration, arm model and reference (all immutable).
#[derive(Debug, Clone)]
pub struct Controller {
    pub cfg: ControllerConfig,
    pub robot: Robot,
    pub reference: RunReference,
    /// `I(s*, Z*^, C^)` at the desired image (Eq. 3.25 with `Psi = rho*`).
    l_desired: DMatrix<f64>,
    /// Its pseudo-inverse.
    l_desired_pinv: DMatrix<f64>,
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
        Controller {
            cfg,
            robot,
            reference,
            l_desired,
            l_desired_pinv,
        }
    }

    /// Distance (px) of a pixel inside the image border (negative outside).
    pub fn border_margin(&self, p: &Point2<f64>) -> f64 {
        let [w, h] = self.cfg.image_size_px;
        p.x.min(w - p.x).min(p.y).min(h - p.y)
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
    fn check_inputs(&self, inp: &Inputs, st: &mut State) -> Result<(Vec5, FeatureFrame), Fault> {
        let j = inp.joints.ok_or(Fault::NoJointState)?;
        if j.q.iter().any(|v| !v.is_finite()) || !j.time_s.is_finite() {
            st.nan_inputs += 1;
            return Err(Fault::NanJointState);
        }
        if inp.now_s - j.time_s > self.cfg.joint_stale_s + 1e-6 {
            return Err(Fault::StaleJointState);
        }
        let q = v5(&j.q);
        let Some(f) = inp.features else {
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

    /// One control cycle. Pure: the result depends only on `inp`, `st` and `self`.
    pub fn update(&self, inp: &Inputs, st: &mut State) -> Outputs {
        let cfg = &self.cfg;
        let n = self.reference.n;
        let mut out = Outputs {
            n,
            ..Outputs::default()
        };
        st.cycles += 1;

        // Time: measured dt, capped so a stall never bursts.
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
        let q_meas_opt = inp
            .joints
            .filter(|j| j.q.iter().all(|v| v.is_finite()))
            .map(|j| v5(&j.q));

        let finish = |st: &State, mut out: Outputs| {
            out.mode = st.mode;
            out.fault = st.fault;
            out.t_run_s = st.t_run_s;
            out.t_ref_s = st.t_ref_s;
            out
        };

        if matches!(st.mode, Mode::Ready | Mode::Stopped) {
            self.hold(st, None, &mut out);
            return finish(st, out);
        }
        st.t_run_s += dt_meas;

        if inp.plant.collision {
            self.enter_fault(st, Fault::Collision, q_meas_opt, &mut out);
            return finish(st, out);
        }

        // The time-out also ends a recoverable fault that never clears (a target lost for good).
        let timed_out = st.t_run_s > cfg.control.max_duration_s;
        if timed_out && st.mode != Mode::Converged && st.fault != Some(Fault::Timeout) {
            self.enter_fault(st, Fault::Timeout, q_meas_opt, &mut out);
            return finish(st, out);
        }

        let checked = self.check_inputs(inp, st);
        let mut resumed = false;
        if st.mode == Mode::Fault {
            let f = st.fault.unwrap_or(Fault::Internal);
            let may_resume = (f.recoverable() && cfg.control.recover) || st.clear_requested;
            match &checked {
                Ok(_) if may_resume => {
                    st.mode = st.resume_mode;
                    st.fault = None;
                    st.clear_requested = false;
                    // Restart the integration from where the arm is and how it moves (a short
                    // hold leaves it moving); the reference clock restarts below.
                    if let Some(q) = q_meas_opt {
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
                    resumed = true;
                }
                Ok(_) => {
                    self.hold(st, None, &mut out);
                    return finish(st, out);
                }
                Err(e) => {
                    if f.recoverable() {
                        st.fault = Some(*e);
                    }
                    self.hold(st, None, &mut out);
                    return finish(st, out);
                }
            }
        }
        let (q_meas, frame) = match checked {
            Ok(x) => x,
            Err(f) => {
                self.enter_fault(st, f, q_meas_opt, &mut out);
                return finish(st, out);
            }
        };

        // Reference.
        let age = (inp.now_s - frame.capture_s).max(0.0);
        out.feature_age_s = age;
        let rate = st.ref_rate;
        if st.mode == Mode::Tracking && !resumed {
            st.ref_rate = (st.ref_rate + dt / RESUME_RAMP_S).min(1.0);
            // the integrated (capped) dt: a stalled daemon delays the path instead of leaving
            // the arm behind it
            st.t_ref_s += dt * 0.5 * (rate + st.ref_rate);
        }
        let mut rho = [0.0; MAX_FEATURES];
        let tracking = st.mode == Mode::Tracking && st.t_ref_s < self.reference.duration_s;
        if st.mode == Mode::Tracking && !tracking {
            st.mode = Mode::Regulating;
        }
        if tracking {
            let sp = self
                .reference
                .spline
                .as_ref()
                .expect("tracking has a spline");
            let mut val = [0.0; 3 * MAX_FEATURES];
            let mut dval = [0.0; 3 * MAX_FEATURES];
            // s*, Psi at the capture time; ds*/dt now (Eq. 3.30).
            sp.eval_into_cached(
                (st.t_ref_s - age * st.ref_rate).max(0.0),
                &mut st.cursor,
                &mut val[..3 * n],
                &mut [],
            );
            let mut c2 = st.cursor;
            sp.eval_into_cached(st.t_ref_s, &mut c2, &mut [], &mut dval[..3 * n]);
            out.s_star[..2 * n].copy_from_slice(&val[..2 * n]);
            if resumed {
                st.ref_rate =
                    self.resume_rate(&q_meas, &st.qdot_cmd, &val[..3 * n], &dval[..2 * n]);
            }
            // d s*(t_ref(t)) / dt = ds*/dt_ref * rate (the reference clock's rate after a resume)
            for (o, d) in out.s_star_dot[..2 * n].iter_mut().zip(&dval[..2 * n]) {
                *o = d * st.ref_rate;
            }
            rho[..n].copy_from_slice(&val[2 * n..3 * n]);
        } else {
            for j in 0..n {
                out.s_star[2 * j] = self.reference.s_desired_px[j][0];
                out.s_star[2 * j + 1] = self.reference.s_desired_px[j][1];
            }
            rho[..n].copy_from_slice(&self.reference.rho_desired);
        }

        // Error (Eq. 2.17).
        let mut max_err: f64 = 0.0;
        let mut norm2 = 0.0;
        for j in 0..n {
            let du = frame.px[j][0] - out.s_star[2 * j];
            let dv = frame.px[j][1] - out.s_star[2 * j + 1];
            out.e[2 * j] = du;
            out.e[2 * j + 1] = dv;
            max_err = max_err.max((du * du + dv * dv).sqrt());
            norm2 += du * du + dv * dv;
        }
        out.error_norm_px = norm2.sqrt();
        out.max_error_px = max_err;
        st.max_error_px = st.max_error_px.max(max_err);

        if matches!(st.mode, Mode::Regulating) && max_err < cfg.control.converge_px {
            st.mode = Mode::Converged;
            st.converged_at_s = Some(st.t_run_s);
            out.converged_now = true;
        }

        let e = DVector::from_column_slice(&out.e[..2 * n]);
        let sdot = DVector::from_column_slice(&out.s_star_dot[..2 * n]);
        let terminal = !tracking
            && cfg.control.law == Law::Tracking
            && cfg.control.terminal_regulation
            && !self.reference.regulation_only();
        let (law, gain) = if tracking {
            (LawUsed::Tracking, cfg.control.gain)
        } else if terminal {
            (LawUsed::Terminal, cfg.control.terminal_gain)
        } else if cfg.control.law == Law::Classical || self.reference.regulation_only() {
            (LawUsed::Classical, cfg.control.gain)
        } else {
            // Tracking law past the end without terminal regulation: Eq. 3.29 with constant s*.
            (LawUsed::Tracking, cfg.control.gain)
        };
        out.law = law;
        // Image-space velocity demand (px/s): -kappa e + ds*/dt.
        let demand = &sdot - &e * gain;

        // Anti-windup (not in the thesis): integrate from the command, but never more than
        // `windup_rad` from the measured joints, so a plant that could not follow (its own
        // limits, a stalled daemon) is not left behind an ever further setpoint.
        let w = cfg.windup_rad;
        let q0 = Vec5::from_fn(|i, _| q_meas[i] + (st.q_cmd[i] - q_meas[i]).clamp(-w, w));
        st.q_cmd = q0;
        let step = match (law, cfg.control.kinematics) {
            (LawUsed::Terminal, _) => self.joint_space(
                &q0,
                &self.l_desired,
                &demand,
                dt,
                cfg.terminal_damping_px_per_rad,
            ),
            (_, kin) => {
                // The interaction matrix and its pseudo-inverse.
                let (l_mat, l_pinv) = match law {
                    LawUsed::Tracking => {
                        let l = self.interaction_at(&out.s_star[..2 * n], &rho[..n]);
                        let lp = pinv(&l, cfg.pinv_threshold);
                        (l, lp)
                    }
                    _ => match cfg.control.interaction {
                        Interaction::Desired => {
                            (self.l_desired.clone(), self.l_desired_pinv.clone())
                        }
                        Interaction::Current | Interaction::Mean => {
                            let (l, ok) = self.current_interaction(&frame, st);
                            if !ok {
                                out.limited |= limited::DEPTH_FALLBACK;
                            }
                            let lp = pinv(&l, cfg.pinv_threshold);
                            if cfg.control.interaction == Interaction::Current {
                                (l, lp)
                            } else {
                                // Sec. 2.2.1: the mean of the two pseudo-inverses.
                                let lm = (&l + &self.l_desired) * 0.5;
                                (lm, (&lp + &self.l_desired_pinv) * 0.5)
                            }
                        }
                    },
                };
                match kin {
                    Kinematics::JointSpace => {
                        let mu = if law == LawUsed::Tracking {
                            cfg.damping_px_per_rad
                        } else {
                            0.0
                        };
                        self.joint_space(&q0, &l_mat, &demand, dt, mu)
                    }
                    Kinematics::Strong | Kinematics::ResolvedRate => {
                        // Eq. 3.29 / 2.24: r_dot = I^+ (-kappa e + ds*/dt).
                        let tw = &l_pinv * &demand;
                        let wanted = Twist::from_column_slice(tw.as_slice());
                        if kin == Kinematics::Strong {
                            let j = self.robot.jacobian_camera(&q0);
                            let jd = DMatrix::from_column_slice(6, 5, j.as_slice());
                            // The joint rates of the twist (first order): exact for the image
                            // projection, J^+ of the twist for the literal one.
                            let qd = match cfg.strong_projection {
                                Projection::Euclidean => {
                                    pinv(&jd, cfg.pinv_threshold)
                                        * DVector::from_column_slice(wanted.as_slice())
                                }
                                // The realisable twist that best makes the demanded image
                                // motion: J (I J)^+ (-kappa e + ds*/dt).
                                // Eq. 3.29 with a damped (I J)^+: the planned s*(t) under a
                                // calibration error may need the camera beyond reach (the
                                // stretched elbow), see `damped_pinv`. Classical IBVS (Eq. 2.24)
                                // keeps the thesis's plain pseudo-inverse.
                                Projection::Image if law == LawUsed::Tracking => {
                                    damped_pinv(
                                        &(&l_mat * &jd),
                                        cfg.damping_px_per_rad,
                                        cfg.damping_band_px_per_rad,
                                    ) * &demand
                                }
                                Projection::Image => {
                                    pinv(&(&l_mat * &jd), cfg.pinv_threshold) * &demand
                                }
                            };
                            let qd = Vec5::from_column_slice(qd.as_slice());
                            let mut twist = match cfg.strong_projection {
                                Projection::Euclidean => wanted,
                                Projection::Image => j * qd,
                            };
                            // Scale the twist to the speed limits before integrating, so IK
                            // never has to jump (the step is limited again after IK).
                            let sv = (0..5)
                                .map(|i| qd[i].abs() / self.robot.max_velocity[i])
                                .fold(0.0, f64::max);
                            if sv > 1.0 {
                                twist /= sv;
                                out.limited |= limited::VELOCITY;
                            }
                            let qd_step = qd / sv.max(1.0); // the joint rates of `twist`
                            let first_order =
                                (cfg.strong_projection == Projection::Image).then_some(qd_step);
                            self.strong(&q0, &st.qdot_cmd, &twist, dt, first_order).map(
                                |(q, _, _)| {
                                    let realised = if dt > 0.0 {
                                        se3::log_body(&self.robot.fk(&q0), &self.robot.fk(&q)) / dt
                                    } else {
                                        Twist::zeros()
                                    };
                                    (q, twist, wanted - realised)
                                },
                            )
                        } else {
                            self.resolved_rate(&q0, &wanted, dt)
                        }
                    }
                }
            }
        };
        let (q_new, twist, unreal) = match step {
            Ok(x) => x,
            Err(f) => {
                self.enter_fault(st, f, Some(q_meas), &mut out);
                return finish(st, out);
            }
        };
        out.twist = a6(&twist);
        out.twist_unrealised = a6(&unreal);

        // Limits: speed and acceleration by uniform scaling, position by fault.
        match self.limit_step(&q0, &q_new, st, dt, &mut out) {
            Ok(()) => {}
            Err(f) => {
                self.enter_fault(st, f, Some(q_meas), &mut out);
                return finish(st, out);
            }
        }
        out.command = Command {
            mode: CmdMode::Track,
            q: a5(&st.q_cmd),
            qdot: a5(&st.qdot_cmd),
        };
        finish(st, out)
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

    /// Strong kinematic control (Eq. 2.32): integrate on SE(3) from `FK(q0)`, then IK.
    fn strong(
        &self,
        q0: &Vec5,
        qdot0: &Vec5,
        twist: &Twist,
        dt: f64,
        qd: Option<Vec5>,
    ) -> Result<(Vec5, Twist, Twist), Fault> {
        let t0 = self.robot.fk(q0);
        let tb = se3::twist_camera_to_base(&t0, twist); // Eq. 2.25, corrected
        let target = se3::integrate_spatial(&t0, &tb, dt);
        // The branch: the nearest IK answer to the predicted position on the elbow branch of q0.
        // A switch of elbow branch is only possible through the stretched-elbow singularity,
        // where both branches meet and the nearest answer flips back and forth with every
        // perturbation; staying on the branch keeps the command continuous (the arm stays
        // stretched and the rest is reported as unrealised). Both branches give the same camera
        // poses, so the image task is unaffected.
        let seed = q0 + qdot0 * dt;
        let elbow = |q: &Vec5| self.robot.dh[2].theta(q[2]);
        let e0 = elbow(q0);
        let sols = self
            .robot
            .ik_all(&target, Some(self.robot.dh[0].theta(q0[0])))
            .map_err(|_| Fault::IkFailure)?;
        let ik = sols
            .iter()
            .filter(|s| e0.abs() < 1e-9 || elbow(&s.q) * e0 >= 0.0)
            .min_by(|a, b| {
                (a.q - seed)
                    .norm_squared()
                    .total_cmp(&(b.q - seed).norm_squared())
            })
            .ok_or(Fault::IkFailure)?;
        let mut ik_q = ik.q;
        // At the reach boundary the SE(3) step of a twist tangent to it lands just outside, and IK
        // clamps the elbow to exactly stretched, a saddle where the image no longer depends on
        // the elbow to first order and no law can fold it back. Near it (|theta3| < 0.05 rad and
        // closing), take the first-order joint step of the realisable twist instead (Eq. 2.31),
        // which the damped inverse only lets approach the singularity asymptotically.
        if let Some(qd) = qd {
            let e1 = elbow(&ik_q);
            let q1 = q0 + qd * dt;
            if e1.abs() < ELBOW_MARGIN_RAD && e1.abs() < e0.abs() && self.robot.within_limits(&q1) {
                ik_q = q1;
            }
        }
        let jump = (ik_q - q0).amax();
        if jump.is_nan() || jump > self.cfg.ik_jump_rad {
            // The nearest branch left the limits; IK jumped to another one.
            return Err(Fault::IkFailure);
        }
        let realised = if dt > 0.0 {
            se3::log_body(&t0, &self.robot.fk(&ik_q)) / dt
        } else {
            Twist::zeros()
        };
        Ok((ik_q, *twist, twist - realised))
    }

    /// Resolved-rate control (Eq. 2.31): `qdot = J^+ r_dot`.
    fn resolved_rate(
        &self,
        q0: &Vec5,
        twist: &Twist,
        dt: f64,
    ) -> Result<(Vec5, Twist, Twist), Fault> {
        let j = self.robot.jacobian_camera(q0);
        let jd = DMatrix::from_column_slice(6, 5, j.as_slice());
        let jp = pinv(&jd, self.cfg.pinv_threshold);
        let qd = &jp * DVector::from_column_slice(twist.as_slice());
        let qdot = Vec5::from_column_slice(qd.as_slice());
        let realised = j * qdot;
        Ok((q0 + qdot * dt, *twist, twist - realised))
    }

    /// `I(s*, Psi, C^, d*^)` of Eq. 3.25-3.27 at the planned features `s_star` (`[u1, v1, ..]`,
    /// px) with the depth ratios `rho`.
    fn interaction_at(&self, s_star: &[f64], rho: &[f64]) -> DMatrix<f64> {
        let px: Vec<Point2<f64>> = s_star
            .chunks_exact(2)
            .map(|p| Point2::new(p[0], p[1]))
            .collect();
        interaction_matrix_rho(
            &self.reference.intrinsics,
            &px,
            rho,
            self.reference.d_star_m,
        )
    }

    /// The rate at which the reference clock restarts after a fault (not in the thesis): the
    /// share of the planned image velocity `ds*/dt_ref` that the arm's measured motion makes,
    /// `<I J qdot, ds*/dt_ref> / |ds*/dt_ref|^2` in [0, 1], with `I` of Eq. 3.25 at `s*`, `Psi`
    /// (`star` = `[s*, Psi]`). An arm held to rest restarts the reference from rest; after a hold
    /// of a few ms, still moving, it goes on at nearly full rate. The rate then ramps to 1 over
    /// [`RESUME_RAMP_S`].
    fn resume_rate(&self, q: &Vec5, qdot: &Vec5, star: &[f64], sdot_ref: &[f64]) -> f64 {
        let n = self.reference.n;
        let norm2: f64 = sdot_ref.iter().map(|v| v * v).sum();
        if norm2 < 1e-12 {
            return 1.0; // the reference is at rest here
        }
        let l = self.interaction_at(&star[..2 * n], &star[2 * n..3 * n]);
        let j = self.robot.jacobian_camera(q);
        let jd = DMatrix::from_column_slice(6, 5, j.as_slice());
        let sdot_arm = l * jd * DVector::from_column_slice(qdot.as_slice());
        let dot: f64 = sdot_arm.iter().zip(sdot_ref).map(|(a, b)| a * b).sum();
        (dot / norm2).clamp(0.0, 1.0)
    }

    /// Joint-space IBVS: `qdot = (I J)^+ demand`.
    fn joint_space(
        &self,
        q0: &Vec5,
        l: &DMatrix<f64>,
        demand: &DVector<f64>,
        dt: f64,
        mu: f64,
    ) -> Result<(Vec5, Twist, Twist), Fault> {
        let j = self.robot.jacobian_camera(q0);
        let jd = DMatrix::from_column_slice(6, 5, j.as_slice());
        let lj = l * &jd;
        let qd = if mu > 0.0 {
            damped_pinv(&lj, mu, self.cfg.damping_band_px_per_rad)
        } else {
            pinv(&lj, self.cfg.pinv_threshold)
        } * demand;
        let qdot = Vec5::from_column_slice(qd.as_slice());
        let twist = j * qdot;
        let wanted = pinv(l, self.cfg.pinv_threshold) * demand;
        let wanted = Twist::from_column_slice(wanted.as_slice());
        Ok((q0 + qdot * dt, twist, wanted - twist))
    }

    /// `I(s, Z^, C^)` at the measured features with the depths estimated from the homography
    /// between the desired and the current image (Eq. 3.3). `false` when the estimate failed and
    /// the last good depths were used.
    fn current_interaction(&self, f: &FeatureFrame, st: &mut State) -> (DMatrix<f64>, bool) {
        let n = self.reference.n;
        let k = &self.reference.intrinsics;
        let cur: Vec<Point2<f64>> = (0..n)
            .map(|j| Point2::new(f.px[j][0], f.px[j][1]))
            .collect();
        let ok = match estimate_depths(
            k,
            &self.reference.s_desired_px,
            &cur,
            self.reference.d_star_m,
            &self.reference.normal_desired,
        ) {
            Some(z) => {
                st.depths = z;
                true
            }
            None => false,
        };
        (interaction_matrix(k, &cur, &st.depths), ok)
    }
}

/// Depths (m) of the current features, from the homography between the desired image `s*`
/// and the current image `s` (both px) with the estimated intrinsics and d* (Sec. 3.2, Eq. 3.3):
/// `G = estimate(s*, s)`, `H = C^-1 G C`, the decomposition candidates that keep every point in
/// front of both cameras, the one whose normal is nearest `normal_desired`, and the scaled
/// reconstruction in the current frame. `None` when any step fails or a depth is not positive.
pub fn estimate_depths(
    k: &model::Intrinsics,
    s_desired_px: &[[f64; 2]],
    current_px: &[Point2<f64>],
    d_star_m: f64,
    normal_desired: &Vector3<f64>,
) -> Option<Vec<f64>> {
    let star: Vec<Point2<f64>> = s_desired_px
        .iter()
        .map(|p| Point2::new(p[0], p[1]))
        .collect();
    let g = homography::estimate(&star, current_px).ok()?;
    let h = homography::euclidean(&g, k);
    let cands = homography::decompose(&h);
    let hom = |p: &Point2<f64>| {
        let m = k.normalize(p);
        Vector3::new(m.x, m.y, 1.0)
    };
    let m_star: Vec<Vector3<f64>> = star.iter().map(hom).collect();
    let m_cur: Vec<Vector3<f64>> = current_px.iter().map(hom).collect();
    let vis = homography::visible_candidates(&cands, &m_star, &m_cur);
    let best = homography::closest_normal(&vis, normal_desired)?;
    let rec = homography::Reconstruction::new(&best, d_star_m, k, current_px).ok()?;
    let z: Vec<f64> = rec.points_initial().iter().map(|p| p.z).collect();
    if z.iter().all(|z| z.is_finite() && *z > 0.0) {
        Some(z)
    } else {
        None
    }
}
