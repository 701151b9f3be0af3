//! The controller's data: its inputs ([`Inputs`]) and outputs ([`Outputs`], [`Command`]), its
//! modes and faults, its configuration ([`ControllerConfig`]), its state between cycles
//! ([`State`]) and the [`Controller`] itself. The stages that work on them are in
//! [`crate::controller`] (the cycle, `update`), `law` (the image side), [`crate::kinematics`]
//! and [`crate::guard`]; this module depends on none of them but the guard's type.

use crate::guard::{Guard, Violation};
use crate::reference::RunReference;
use model::scenario::ControlConfig;
use model::scene::Obstacle;
use model::{Robot, Scenario, Vec5};
use nalgebra::DMatrix;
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
    /// The execution guard refused a command: its motion, braking included, could come closer
    /// than `min_clearance_m` to an obstacle, the floor or another body (latched; the reason is
    /// in [`Outputs::guard`]).
    WouldCollide,
    /// The execution guard refused a command: its motion, braking included, goes deeper into the
    /// `joint_limit_margin_deg` band next to a joint limit (latched).
    WouldPassJointLimit,
    /// A numerical kernel failed (latched): an SVD met a non-finite number or did not converge
    /// within `model::linalg::MAX_SVD_ITERATIONS`, and the command came out non-finite.
    Numerical,
    /// Anything else (latched; not produced by the law today).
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

/// Why a run may not start ([`crate::Controller::check_start`]).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum StartRefusal {
    /// No camera frame has arrived.
    #[error("no camera image yet")]
    NoImage,
    /// A feature of the reference is missing, occluded, outside or non-finite.
    #[error("feature {feature} is not visible")]
    NotVisible { feature: usize },
    /// The measured image is not where the reference starts.
    #[error(
        "feature {feature} is {distance_px:.1} px from the reference's start image s*(0), more \
         than start_tolerance_px = {tolerance_px}: plan again from the current pose and load \
         the new reference"
    )]
    FarFromStart {
        feature: usize,
        distance_px: f64,
        tolerance_px: f64,
    },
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
    /// The feed-forward's share of `qdot_cmd` (rad/s): the joint rates of `ds*/dt` alone
    /// ([`crate::kinematics::JointStep::qdot_feed_forward`]), as the limits left it.
    pub qdot_ff: Vec5,
    /// The error the law acts on, low-passed ([`crate::Controller`]'s `filter_error`); `None`
    /// until the first cycle of a run or after a hold.
    pub e_filtered: Option<[f64; 2 * MAX_FEATURES]>,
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

/// Default damping `mu` of [`crate::kinematics::damped_pinv`] (px/rad), reached at a singularity; equal to the band,
/// so the filter is `s / band^2` under the band (see [`crate::kinematics::damped_pinv`]). Measured with `vservo eval`
/// over gains 30-150/s: 15 px/rad passes every tracking scenario (visibility-45 at 3.7-4.6 px);
/// 10-12 px/rad lets visibility-45 at 100-150/s wander to 18-39 px near the stretched elbow, and
/// 20 px/rad doubles the tracking error of the calibrated runs (0.21 px on thesis-visibility).
pub const DAMPING_PX_PER_RAD: f64 = 15.0;

/// Default band of the variable damping (px/rad), see [`crate::kinematics::damped_pinv`]: the damping acts only
/// while the smallest singular value of `I J` is under it. Along the calibrated paths the
/// smallest singular value is 5-15 px/rad, so the damping trims only the weakest direction there.
pub const DAMPING_BAND_PX_PER_RAD: f64 = 15.0;

/// The per-feature error averaged over new camera frames (an exponential moving average with
/// time constant `converge_window_s`), and the spread of the raw error about it: convergence
/// detection under pixel noise (not in the thesis; with 0.5 px of noise the raw error never stays
/// under `converge_px` = 0.05 px). The noise is measured from the second difference of the raw
/// error over consecutive frames, `var(e_k - 2 e_(k-1) + e_(k-2)) = 6 sigma^2` for white noise,
/// which a smooth motion hardly changes; so the threshold grows with the measured noise and
/// stays `converge_px` without it.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ErrorAverage {
    /// Averaged error `[u_0, v_0, ...]` (px).
    pub e: [f64; 2 * MAX_FEATURES],
    /// Estimated noise variance of one coordinate (px^2), averaged 4x slower than the error.
    pub var: f64,
    /// The raw errors of the two previous frames.
    pub prev: [[f64; 2 * MAX_FEATURES]; 2],
    /// Frames averaged (saturates).
    pub frames: u32,
    /// Weight of the latest frame in the average, `min(1, frame period / window)`.
    pub weight: f64,
    /// The last frame averaged, with its capture time (s).
    pub frame: Option<(u64, f64)>,
    /// Since when (run time, s) the averaged error has been under its threshold.
    pub under_since_s: Option<f64>,
}

impl ErrorAverage {
    /// Averages in a new frame's error `e` (a repeated frame is not averaged twice). Returns the
    /// largest per-feature norm of the average (px) and `3 sqrt(2)` standard errors of it (px).
    pub fn update(&mut self, frame: &FeatureFrame, e: &[f64], window_s: f64) -> (f64, f64) {
        let n2 = e.len().min(2 * MAX_FEATURES);
        if self.frame.map(|(f, _)| f) != Some(frame.frame) {
            let a = match self.frame {
                Some((_, cap)) if window_s > 0.0 => {
                    ((frame.capture_s - cap) / window_s).clamp(0.0, 1.0)
                }
                _ => 1.0,
            };
            if self.frames >= 2 {
                let [p1, p2] = &self.prev;
                let d2 = (0..n2)
                    .map(|k| (e[k] - 2.0 * p1[k] + p2[k]).powi(2))
                    .sum::<f64>();
                let v = d2 / (6.0 * n2.max(1) as f64);
                let b = if self.frames == 2 { 1.0 } else { 0.25 * a };
                self.var += b * (v - self.var);
            }
            for (avg, x) in self.e.iter_mut().zip(&e[..n2]) {
                *avg += a * (x - *avg);
            }
            self.prev[1] = self.prev[0];
            self.prev[0][..n2].copy_from_slice(&e[..n2]);
            self.frames = self.frames.saturating_add(1);
            self.weight = a;
            self.frame = Some((frame.frame, frame.capture_s));
        }
        // stationary EMA of weight a: var(avg) = sigma^2 a / (2 - a)
        let se = (self.var * self.weight / (2.0 - self.weight).max(1.0)).sqrt();
        let worst = (0..n2 / 2)
            .map(|j| self.e[2 * j].hypot(self.e[2 * j + 1]))
            .fold(0.0, f64::max);
        (worst, 3.0 * std::f64::consts::SQRT_2 * se)
    }

    /// Whether the average has been within its limit (`ok` this cycle) for `hold_s` at run time
    /// `t_s` (s).
    pub fn held(&mut self, ok: bool, t_s: f64, hold_s: f64) -> bool {
        if !ok {
            self.under_since_s = None;
            return false;
        }
        let t0 = *self.under_since_s.get_or_insert(t_s);
        t_s - t0 >= hold_s
    }
}
