//! The scenario file: the one description of a run, read by planner, plant, daemon and tools.
//!
//! TOML via serde. Every section but `[camera]`, `[target]` and `[task]` is optional; the README
//! documents every key and its default. Bad input is a [`ScenarioError`] naming the file, the line
//! where it is known, the key and what was expected; never a panic.

use crate::camera::{Camera, Intrinsics};
use crate::reference::{D_STAR_M_RANGE, FOCAL_PX_RANGE, PIXEL_RANGE};
use crate::robot::{camera_mount, DhRow, Robot};
use crate::scene::{Contact, Obstacle, Scene};
use crate::Vec5;
use nalgebra::{Point2, Point3, UnitQuaternion, Vector3};
use serde::Deserialize;
use std::fmt;
use std::path::Path;
use toml::Spanned;

/// The scenarios shipped with vservo, embedded in the binaries: `(name, TOML text)`.
pub const BUILTIN: &[(&str, &str)] = &[
    (
        "thesis-visibility",
        include_str!("../../scenarios/thesis-visibility.toml"),
    ),
    (
        "thesis-occlusion",
        include_str!("../../scenarios/thesis-occlusion.toml"),
    ),
];

/// The TOML text of a built-in scenario.
pub fn builtin(name: &str) -> Option<&'static str> {
    BUILTIN.iter().find(|(n, _)| *n == name).map(|(_, t)| *t)
}

/// A scenario error: `file:line: key: message`.
#[derive(Debug, Clone, PartialEq)]
pub struct ScenarioError {
    /// The file (or built-in name) read.
    pub file: String,
    /// 1-based line of the offending value, where known.
    pub line: Option<usize>,
    /// Dotted key, e.g. `task.q_init_deg`.
    pub key: String,
    /// What was wrong and what was expected.
    pub message: String,
}

impl fmt::Display for ScenarioError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.line {
            Some(l) => write!(f, "{}:{}: ", self.file, l)?,
            None => write!(f, "{}: ", self.file)?,
        }
        if self.key.is_empty() {
            write!(f, "{}", self.message)
        } else {
            write!(f, "{}: {}", self.key, self.message)
        }
    }
}

impl std::error::Error for ScenarioError {}

/// Why a configuration is not a valid task configuration ([`Scenario::check_configuration`]).
/// The loader reports it as the [`ScenarioError`] of `task.q_init_deg` or `task.q_goal_deg`.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum ConfigurationError {
    /// `q[joint]` (0-based) is outside `[lower, upper]`.
    #[error(
        "joint {} at {:.3} deg is outside its limits [{:.3}, {:.3}] deg",
        .joint + 1,
        .value_rad.to_degrees(),
        .lower_rad.to_degrees(),
        .upper_rad.to_degrees()
    )]
    OutsideLimits {
        joint: usize,
        value_rad: f64,
        lower_rad: f64,
        upper_rad: f64,
    },
    /// The arm touches an obstacle, the floor or itself (the first contact found).
    #[error("the arm collides there ({0:?})")]
    Collides(Contact),
    /// A target corner is behind the camera.
    #[error("target corner {corner} is behind the camera (depth {depth_m:.4} m)")]
    CornerBehind { corner: usize, depth_m: f64 },
    /// A target corner projects outside the image.
    #[error(
        "target corner {corner} is outside the image at ({:.1}, {:.1}) px (image {width_px}x{height_px})",
        .px.x,
        .px.y
    )]
    CornerOutsideImage {
        corner: usize,
        px: Point2<f64>,
        width_px: u32,
        height_px: u32,
    },
    /// The line of sight from the camera to a target corner crosses `obstacles[obstacle]`.
    #[error("target corner {corner} is hidden by obstacle {obstacle}")]
    CornerHidden { corner: usize, obstacle: usize },
}

/// Control law of the daemon.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Law {
    /// Trajectory tracking (Eq. 3.29) of the planned s*(t).
    Tracking,
    /// Classical IBVS (Eq. 2.24) to a constant s*.
    Classical,
}

/// Which interaction matrix the classical law inverts (Sec. 2.2.1).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Interaction {
    Desired,
    Current,
    Mean,
}

/// How a camera twist becomes a joint command.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Kinematics {
    /// Strong kinematic control (Eq. 2.32): integrate on SE(3), then IK.
    Strong,
    /// Resolved-rate control (Eq. 2.31): `qdot = J^+ twist`.
    ResolvedRate,
    /// Joint-space IBVS: `qdot = -k (L J)^+ e + (L J)^+ ds*/dt`.
    JointSpace,
}

/// How strong kinematic control maps the 6-D twist of the law onto the 5 twists the arm can
/// make (`[control] projection`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Projection {
    /// In the image: the twist `J (I J)^+ (-kappa e + ds*/dt)`, the realisable twist whose image
    /// motion is nearest the demanded one (least squares in pixels). The default.
    Image,
    /// In SE(3), literally: integrate `I^+ (...)` and let IK drop what the arm cannot do (the
    /// "closest reachable" pose of `Robot::ik_nearest`). Eq. 2.32 as printed; loses stability under
    /// calibration error on this arm (see the README).
    Euclidean,
}

/// Post-processing of the planned path.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Smoothing {
    None,
    Shortcut,
    Spline,
}

/// What a run must end with (`[expect] outcome`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Outcome {
    Converged,
    FeatureLost,
    JointLimit,
    Collision,
    /// The controller's execution guard stopped the arm before a predicted collision.
    WouldCollide,
    Timeout,
    NoPath,
}

/// The planner's parameters (`[planner]`), defaults from Table 4.2 and Sec. 4.2.1.
#[derive(Debug, Clone, PartialEq, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlannerConfig {
    pub nodes: usize,
    pub neighbors_build: usize,
    pub neighbors_query: usize,
    /// D: neighbour radius in the weighted C-space metric (rad).
    pub range: f64,
    pub joint_weights: [f64; 5],
    pub w_t: f64,
    pub w_r: f64,
    /// Re-sampling step in the workspace metric (Eq. 3.21); the thesis's 0.1 had no unit.
    pub zeta: f64,
    pub fov_margin_px: f64,
    pub smoothing: Smoothing,
    pub max_speed_m_s: f64,
    pub max_rot_speed_deg_s: f64,
    pub seed: u64,
    /// Check occlusion with the geometric verification of Sec. 3.4.2 (is a target feature inside
    /// an obstacle's projected hull?) instead of the separating-axis test of Sec. 3.4.1 (do the
    /// hulls overlap?); the SAT is the stricter of the two.
    pub geometric_verification: bool,
    /// Gap (px) by which the target's and every obstacle's predicted hulls must be apart along a
    /// separating axis (method 2: the obstacle hull grown by it); the thesis has none (Sec. 3.4).
    /// It absorbs the error of the predicted obstacle image under calibration error; query time
    /// only, so not in the roadmap key.
    pub occlusion_margin_px: f64,
    /// Distance every planned state keeps from each joint limit (deg; not in the thesis). Larger
    /// than the execution guard's `[control] joint_limit_margin_deg`, so the tracking error has
    /// room before the guard stops the arm.
    pub joint_limit_margin_deg: f64,
    /// Clearance every planned state, and every point between checked states, keeps from the
    /// obstacles, the floor and the arm itself (m; not in the thesis). Larger than the guard's
    /// `[control] min_clearance_m`.
    pub min_clearance_m: f64,
    /// Query-time view sampling (not in the thesis; the roadmap stays target-independent): at
    /// most this many valid configurations whose camera views the reconstructed target are added
    /// to a query's graph (0: never).
    pub view_samples: usize,
    /// Rounds of view sampling at most while no path is found, each drawing 3 times more samples
    /// than the last (the first draws `view_samples`).
    pub view_rounds: usize,
    /// The work a query may spend, in checked states (not in the thesis): no further goal branch
    /// or view-sampling round starts once its states reach this, and the query fails `no_path`
    /// saying so. A count, not a clock, so a scenario plans the same way on every machine. The
    /// fallback to the estimate alone (`[estimate] uncertainty_fallback`) spends what the pass
    /// over the set left.
    pub max_query_states: u64,
    /// Half-angle (deg) of the cone about the reconstructed target's normal, apex at its
    /// centroid, in which the view samples' cameras are drawn.
    pub view_cone_deg: f64,
    /// Range `[min, max]` (m) of the view samples' distance to the target's centroid.
    pub view_depth_m: [f64; 2],
    /// The query samples views before its first search when fewer than this share of the roadmap
    /// nodes near its ends see the target; otherwise only after a search on the roadmap failed.
    pub view_below_share: f64,
}

/// Default `[planner] view_samples`, chosen by measurement (README).
pub const VIEW_SAMPLES: usize = 100;
/// Default `[planner] view_rounds`, chosen by measurement (README).
pub const VIEW_ROUNDS: usize = 3;
/// Largest `[planner] view_rounds`.
pub const MAX_VIEW_ROUNDS: usize = 10;
/// Default `[planner] max_query_states`, chosen by measurement (README).
pub const MAX_QUERY_STATES: u64 = 10_000_000;
/// Range of `[planner] max_query_states`.
pub const QUERY_STATES_RANGE: (u64, u64) = (1_000, 10_000_000_000);
/// Default `[planner] view_cone_deg` (deg), chosen by measurement (README).
pub const VIEW_CONE_DEG: f64 = 85.0;
/// Default `[planner] view_depth_m` (m), chosen by measurement (README).
pub const VIEW_DEPTH_M: [f64; 2] = [0.1, 0.8];
/// Default `[planner] view_below_share`, chosen by measurement (README).
pub const VIEW_BELOW_SHARE: f64 = 0.0;
/// Largest `[planner] view_samples`.
pub const MAX_VIEW_SAMPLES: usize = 10_000;

/// Default `[planner] joint_limit_margin_deg` (deg), chosen by measurement (README).
pub const PLANNER_JOINT_LIMIT_MARGIN_DEG: f64 = 2.0;
/// Default `[planner] min_clearance_m` (m), chosen by measurement (README).
pub const PLANNER_MIN_CLEARANCE_M: f64 = 0.015;
/// An end of a query (`q_init`, a goal) inside the `[planner]` margins must keep at least this
/// share of each (the planner's `Margins::at_end`); the random-scene generator asks the same of
/// its ends.
pub const END_MARGIN_FLOOR: f64 = 0.5;

impl Default for PlannerConfig {
    fn default() -> Self {
        PlannerConfig {
            nodes: 50_000,
            neighbors_build: 30,
            neighbors_query: 20,
            range: 1.0,
            joint_weights: [1.0, 0.8, 0.8, 0.35, 0.2],
            w_t: 0.7,
            w_r: 0.3,
            zeta: 0.01,
            fov_margin_px: 10.0,
            smoothing: Smoothing::Shortcut,
            max_speed_m_s: 0.10,
            max_rot_speed_deg_s: 30.0,
            seed: 1,
            geometric_verification: false,
            occlusion_margin_px: OCCLUSION_MARGIN_PX,
            joint_limit_margin_deg: PLANNER_JOINT_LIMIT_MARGIN_DEG,
            min_clearance_m: PLANNER_MIN_CLEARANCE_M,
            view_samples: VIEW_SAMPLES,
            view_rounds: VIEW_ROUNDS,
            max_query_states: MAX_QUERY_STATES,
            view_cone_deg: VIEW_CONE_DEG,
            view_depth_m: VIEW_DEPTH_M,
            view_below_share: VIEW_BELOW_SHARE,
        }
    }
}

/// Default `occlusion_margin_px` (chosen by measurement, README).
pub const OCCLUSION_MARGIN_PX: f64 = 0.0;

/// The controller's parameters (`[control]`).
#[derive(Debug, Clone, PartialEq, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControlConfig {
    pub law: Law,
    pub interaction: Interaction,
    /// kappa of Eq. 3.29 (1/s; the thesis states none). The tracking error under calibration
    /// error falls as 1/kappa. The default 50 is the largest measured gain at which every
    /// shipped tracking scenario survived stalls of the plant's messages and of the daemon
    /// (22-200 ms, lockstep): at 100, 5 of 126 such runs lost the target; at 30 and 50, none.
    /// The 1 ms sampling with one tick of delay makes the loop unstable near kappa = 900. A
    /// 15 frames/s camera with a frame of latency needs kappa <= 15 (see daemon/README.md).
    pub gain: f64,
    pub kinematics: Kinematics,
    /// Twist projection of strong kinematic control.
    pub projection: Projection,
    pub rate_hz: f64,
    pub max_duration_s: f64,
    /// Regulate to the measured desired image once the reference ends (joint-space IBVS).
    pub terminal_regulation: bool,
    /// Gain of the terminal regulation (1/s).
    pub terminal_gain: f64,
    /// Converged when every feature is within this many pixels of the desired image.
    pub converge_px: f64,
    /// Recover from FAULT when the inputs are valid again.
    pub recover: bool,
    /// Convergence under pixel noise: the per-feature error is also averaged over new camera
    /// frames with this time constant (s), and the run counts as converged once that average
    /// stays within `converge_px` plus three standard errors of the average for
    /// `converge_hold_s`. The raw rule (every feature within `converge_px` on one cycle) still
    /// holds, so noise-free runs converge as before.
    pub converge_window_s: f64,
    /// How long the averaged error must stay under its threshold (s).
    pub converge_hold_s: f64,
    /// The execution guard's clearance margin (m): a command whose predicted motion, braking
    /// included, could bring any body closer than this to an obstacle, the floor or another body
    /// is not sent; the arm brakes and the run faults (`would_collide`). 0 checks contact only.
    pub min_clearance_m: f64,
    /// The execution guard's joint-limit margin (deg): a command whose predicted motion, braking
    /// included, goes deeper than this into the band next to a joint limit is not sent
    /// (`would_pass_joint_limit`).
    pub joint_limit_margin_deg: f64,
    /// The daemon's hang monitor (ms): when one compute stage of the loop (not a wait for input)
    /// has run longer than this, it sends Hold and exits the process (code 3), naming the stage.
    pub hang_timeout_ms: f64,
    /// A run starts only if every measured feature is within this distance (px) of the
    /// reference's start image `s*(0)` (tracking law; regulation-only runs start anywhere).
    pub start_tolerance_px: f64,
    /// Time constant (s) of the first-order low-pass on the error the laws act on (0: none;
    /// [`ERROR_FILTER_S`]). The log keeps the raw error.
    pub error_filter_s: f64,
}

/// Default `[control] error_filter_s` (s): at 5 ms the shipped 1 px noise scenarios track
/// within half the unfiltered error and the noise-free ones within 0.02 px of it (README,
/// pixel noise); a fifth of the default gain's 20 ms time constant.
pub const ERROR_FILTER_S: f64 = 0.005;
/// Valid `[control] error_filter_s` (s).
pub const ERROR_FILTER_S_RANGE: (f64, f64) = (0.0, 1.0);

impl Default for ControlConfig {
    fn default() -> Self {
        ControlConfig {
            law: Law::Tracking,
            interaction: Interaction::Desired,
            gain: 50.0,
            kinematics: Kinematics::Strong,
            projection: Projection::Image,
            rate_hz: 1000.0,
            max_duration_s: 30.0,
            terminal_regulation: true,
            terminal_gain: 5.0,
            converge_px: 0.05,
            recover: true,
            converge_window_s: CONVERGE_WINDOW_S,
            converge_hold_s: CONVERGE_HOLD_S,
            min_clearance_m: GUARD_MIN_CLEARANCE_M,
            joint_limit_margin_deg: GUARD_JOINT_LIMIT_MARGIN_DEG,
            hang_timeout_ms: HANG_TIMEOUT_MS,
            start_tolerance_px: START_TOLERANCE_PX,
            error_filter_s: ERROR_FILTER_S,
        }
    }
}

/// Default `[control] converge_window_s` (s).
pub const CONVERGE_WINDOW_S: f64 = 0.1;
/// Default `[control] converge_hold_s` (s).
pub const CONVERGE_HOLD_S: f64 = 0.2;
/// Default `[control] min_clearance_m` (m), chosen by measurement (README).
pub const GUARD_MIN_CLEARANCE_M: f64 = 0.005;
/// Default `[control] joint_limit_margin_deg` (deg), chosen by measurement (README).
pub const GUARD_JOINT_LIMIT_MARGIN_DEG: f64 = 0.5;

/// Default `[control] hang_timeout_ms` (ms), chosen by measurement (daemon/README.md).
pub const HANG_TIMEOUT_MS: f64 = 1000.0;
/// Valid `[control] hang_timeout_ms` (ms).
pub const HANG_TIMEOUT_MS_RANGE: (f64, f64) = (50.0, 600_000.0);
/// Default `[control] start_tolerance_px` (px), chosen by measurement (daemon/README.md).
pub const START_TOLERANCE_PX: f64 = 10.0;
/// Valid `[control] start_tolerance_px` (px).
pub const START_TOLERANCE_PX_RANGE: (f64, f64) = (0.0, 10_000.0);

/// Valid coordinates of the target, the obstacles and the floor (m): a table-top cell.
pub const WORKSPACE_M_RANGE: (f64, f64) = (-100.0, 100.0);
/// Valid angles of the file (deg): D-H angles, joint limits, obstacle orientations.
pub const ANGLE_DEG_RANGE: (f64, f64) = (-720.0, 720.0);
/// Largest image side (px).
pub const MAX_IMAGE_PX: f64 = 100_000.0;
/// Most `[[obstacles]]`.
pub const MAX_OBSTACLES: usize = 1000;
/// Valid `[camera] rate_hz` (frames/s).
pub const CAMERA_RATE_HZ_RANGE: (f64, f64) = (0.1, 10_000.0);
/// Valid `[camera] noise_px` (px).
pub const NOISE_PX_RANGE: (f64, f64) = (0.0, 100.0);
/// Valid `[camera] latency_frames`.
pub const LATENCY_FRAMES_RANGE: (f64, f64) = (0.0, 1000.0);
/// Valid `[plant] servo_bandwidth_hz` (Hz; the 1 ms plant step resolves it).
pub const SERVO_BANDWIDTH_HZ_RANGE: (f64, f64) = (0.0, 200.0);
/// Valid `[plant] servo_damping`.
pub const SERVO_DAMPING_RANGE: (f64, f64) = (0.0, 100.0);
/// Valid encoder counts per revolution (the plant's `--encoder-counts` also takes 0: no
/// quantisation).
pub const ENCODER_COUNTS_RANGE: (f64, f64) = (0.0, 4_294_967_296.0);
/// Valid `[plant] watchdog_ms` (ms).
pub const WATCHDOG_MS_RANGE: (f64, f64) = (0.0, 60_000.0);

/// The plant simulator's parameters (`[plant]`).
#[derive(Debug, Clone, PartialEq, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlantConfig {
    /// Natural frequency of each joint's second-order position servo (Hz).
    pub servo_bandwidth_hz: f64,
    /// Damping ratio of the servo.
    pub servo_damping: f64,
    /// Encoder counts per joint revolution (after the gears).
    pub encoder_counts_per_rev: f64,
    /// Seed of the pixel-noise RNG.
    pub seed: u64,
    /// Hold the arm when no valid command came for this long (ms).
    pub watchdog_ms: f64,
}

impl Default for PlantConfig {
    fn default() -> Self {
        PlantConfig {
            servo_bandwidth_hz: 20.0,
            servo_damping: 1.0,
            encoder_counts_per_rev: 1_048_576.0,
            seed: 1,
            watchdog_ms: 20.0,
        }
    }
}

/// `[expect]`: what `vservo eval` checks. Bounds not given are not checked.
#[derive(Debug, Clone, PartialEq, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct Expect {
    pub outcome: Outcome,
    pub max_tracking_error_px: Option<f64>,
    pub final_error_px: Option<f64>,
    /// Bound on the mean error over the run's last 0.5 s (px): under pixel noise the last
    /// sample is one draw of the noise.
    pub final_error_mean_px: Option<f64>,
    pub min_fov_margin_px: Option<f64>,
    pub occluded_feature_cycles: Option<u64>,
    /// What the thesis reports for this case (free text, e.g. "Fig. 4.9: under 10 px"); only
    /// printed beside the result by `vservo eval`.
    #[serde(default)]
    pub thesis: Option<String>,
}

/// A loaded, validated scenario. Angles are in radians and lengths in metres here.
#[derive(Debug, Clone)]
pub struct Scenario {
    pub name: String,
    /// The file or built-in name it was read from.
    pub origin: String,
    /// The TOML text, kept so logs can carry the scenario.
    pub text: String,
    pub robot: Robot,
    /// The true camera (as the plant renders it).
    pub camera: Camera,
    /// Lens focal length lambda (m), used in the mount `5T_c` (Eq. 4.1).
    pub focal_length_m: f64,
    pub camera_noise_px: f64,
    pub camera_rate_hz: f64,
    pub camera_latency_frames: u32,
    /// The intrinsics planner and controller believe.
    pub estimated_intrinsics: Intrinsics,
    /// Relative error of the desired depth d* believed by planner and controller.
    pub d_star_error: f64,
    /// Explicit estimated d* (m), overriding `d_star_error`.
    pub d_star_override_m: Option<f64>,
    /// The planner plans with the true intrinsics while the controller servoes with the estimated
    /// ones: the thesis's robustness runs (Fig. 4.10, 4.11, 4.17) track a path planned at the true
    /// calibration with an erroneous one.
    pub plan_with_true_intrinsics: bool,
    /// Relative uncertainty of the estimated intrinsics the planner plans over
    /// ([`crate::camera::IntrinsicsBox`]): along the path a state must pass the view constraints
    /// for every intrinsics of the set. `[estimate] intrinsics_uncertainty`, in `[0, 0.5]`.
    pub intrinsics_uncertainty: f64,
    /// When no path holds over the whole uncertainty set, the planner plans with the estimate
    /// alone and its report says so (`[estimate] uncertainty_fallback`, default true).
    pub uncertainty_fallback: bool,
    /// Joint step (rad) of the probe motions that calibrate the intrinsics before planning
    /// (`[estimate] calibration_probe_deg`, in `[0, 10]` deg; 0, the default, calibrates
    /// nothing and planner and controller use `estimated_intrinsics`). Not in the thesis.
    pub calibration_probe_rad: f64,
    /// Target corners in the base frame; only the plant and the checks read them.
    pub target_corners_m: Vec<Point3<f64>>,
    pub scene: Scene,
    pub q_init: Vec5,
    pub q_goal: Vec5,
    pub planner: PlannerConfig,
    pub control: ControlConfig,
    pub plant: PlantConfig,
    pub expect: Option<Expect>,
}

// ---------------------------------------------------------------------------------------------
// Raw TOML layout

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Raw {
    name: String,
    #[serde(default)]
    description: Option<String>,
    #[serde(default)]
    robot: Option<RawRobot>,
    camera: RawCamera,
    #[serde(default)]
    estimate: Option<RawEstimate>,
    target: RawTarget,
    #[serde(default)]
    obstacles: Vec<Spanned<RawObstacle>>,
    #[serde(default)]
    scene: Option<RawScene>,
    task: RawTask,
    #[serde(default)]
    planner: Option<PlannerConfig>,
    #[serde(default)]
    control: Option<ControlConfig>,
    #[serde(default)]
    plant: Option<PlantConfig>,
    #[serde(default)]
    expect: Option<Expect>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawDh {
    alpha_deg: f64,
    a_m: f64,
    d_m: f64,
    #[serde(default)]
    offset_deg: f64,
    #[serde(default = "one")]
    sign: i32,
}

fn one() -> i32 {
    1
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawRobot {
    #[serde(default)]
    dh: Option<Spanned<Vec<RawDh>>>,
    #[serde(default)]
    joint_limits_deg: Option<Spanned<Vec<Vec<f64>>>>,
    #[serde(default)]
    max_velocity_deg_s: Option<Spanned<Vec<f64>>>,
    #[serde(default)]
    max_acceleration_deg_s2: Option<Spanned<Vec<f64>>>,
    /// Radii of the upper arm, forearm and hand capsules and of the base column.
    #[serde(default)]
    link_radii_m: Option<Spanned<Vec<f64>>>,
    #[serde(default)]
    base_radius_m: Option<f64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawCamera {
    width_px: u32,
    height_px: u32,
    fx_px: f64,
    fy_px: f64,
    cx_px: f64,
    cy_px: f64,
    #[serde(default = "default_focal")]
    focal_length_m: f64,
    #[serde(default)]
    noise_px: f64,
    #[serde(default = "default_rate")]
    rate_hz: f64,
    #[serde(default)]
    latency_frames: u32,
}

fn default_focal() -> f64 {
    0.008
}
fn default_rate() -> f64 {
    1000.0
}
fn default_uncertainty() -> f64 {
    INTRINSICS_UNCERTAINTY
}

fn default_uncertainty_fallback() -> bool {
    UNCERTAINTY_FALLBACK
}

/// Largest `[planner] nodes`.
pub const MAX_NODES: usize = 1_000_000;
/// Largest `[planner] neighbors_build` and `neighbors_query`.
pub const MAX_NEIGHBORS: usize = 1000;
/// Valid `[planner] zeta` (the re-sampling step of Eq. 3.21).
pub const ZETA_RANGE: (f64, f64) = (1e-4, 1.0);
/// Valid `[planner] max_speed_m_s`.
pub const MAX_SPEED_M_S_RANGE: (f64, f64) = (1e-3, 10.0);
/// Valid `[planner] max_rot_speed_deg_s`.
pub const MAX_ROT_SPEED_DEG_S_RANGE: (f64, f64) = (0.1, 3600.0);
/// Valid `[control] rate_hz`.
pub const CONTROL_RATE_HZ_RANGE: (f64, f64) = (1.0, 10_000.0);
/// Valid `[control] max_duration_s`.
pub const MAX_DURATION_S_RANGE: (f64, f64) = (0.001, 3600.0);
/// Valid joint speed (deg/s) and acceleration (deg/s^2) limits, each joint.
pub const JOINT_SPEED_DEG_S_RANGE: (f64, f64) = (0.1, 3600.0);
pub const JOINT_ACCEL_DEG_S2_RANGE: (f64, f64) = (0.1, 100_000.0);

/// Default `[estimate] intrinsics_uncertainty` (chosen by measurement, README).
pub const INTRINSICS_UNCERTAINTY: f64 = 0.05;
/// Largest `[estimate] intrinsics_uncertainty`.
pub const MAX_INTRINSICS_UNCERTAINTY: f64 = 0.5;
/// Valid `[estimate] calibration_probe_deg` (0 = no calibration).
pub const CALIBRATION_PROBE_DEG_RANGE: (f64, f64) = (0.0, 10.0);
/// Default `[estimate] uncertainty_fallback` (chosen by measurement, README).
pub const UNCERTAINTY_FALLBACK: bool = true;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawEstimate {
    #[serde(default)]
    intrinsics_error: f64,
    #[serde(default)]
    d_star_error: f64,
    #[serde(default)]
    d_star_m: Option<f64>,
    #[serde(default)]
    plan_with_true_intrinsics: bool,
    #[serde(default = "default_uncertainty")]
    intrinsics_uncertainty: f64,
    #[serde(default = "default_uncertainty_fallback")]
    uncertainty_fallback: bool,
    #[serde(default)]
    calibration_probe_deg: f64,
    #[serde(default)]
    fx_px: Option<f64>,
    #[serde(default)]
    fy_px: Option<f64>,
    #[serde(default)]
    cx_px: Option<f64>,
    #[serde(default)]
    cy_px: Option<f64>,
}

impl Default for RawEstimate {
    fn default() -> Self {
        RawEstimate {
            intrinsics_error: 0.0,
            d_star_error: 0.0,
            d_star_m: None,
            plan_with_true_intrinsics: false,
            intrinsics_uncertainty: INTRINSICS_UNCERTAINTY,
            uncertainty_fallback: UNCERTAINTY_FALLBACK,
            calibration_probe_deg: 0.0,
            fx_px: None,
            fy_px: None,
            cx_px: None,
            cy_px: None,
        }
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawTarget {
    corners_m: Spanned<Vec<Vec<f64>>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawObstacle {
    center_m: Vec<f64>,
    half_extents_m: Vec<f64>,
    #[serde(default)]
    rpy_deg: Option<Vec<f64>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawScene {
    /// Height of the floor (m); `none` = no floor (use `floor = false`).
    #[serde(default)]
    floor_z_m: Option<f64>,
    #[serde(default = "yes")]
    floor: bool,
}

fn yes() -> bool {
    true
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawTask {
    q_init_deg: Spanned<Vec<f64>>,
    q_goal_deg: Spanned<Vec<f64>>,
}

// ---------------------------------------------------------------------------------------------

struct Ctx<'a> {
    file: &'a str,
    text: &'a str,
}

impl Ctx<'_> {
    fn line_of(&self, offset: usize) -> usize {
        self.text[..offset.min(self.text.len())]
            .bytes()
            .filter(|&b| b == b'\n')
            .count()
            + 1
    }

    /// The dotted key whose value holds `offset` (`table.key`), from the line's `key =` and the
    /// nearest table header above it; empty when that line has no key (inside a multi-line value).
    fn key_at(&self, offset: usize) -> String {
        let before = &self.text[..offset.min(self.text.len())];
        let line_start = before.rfind('\n').map_or(0, |i| i + 1);
        let Some((key, _)) = before[line_start..].split_once('=') else {
            return String::new();
        };
        let key = key.trim().trim_matches('"');
        let table = before[..line_start].lines().rev().find_map(|l| {
            let l = l.trim();
            l.starts_with('[')
                .then(|| l.trim_matches(|c| c == '[' || c == ']').trim().to_string())
        });
        match table {
            Some(t) if !t.is_empty() => format!("{t}.{key}"),
            _ => key.to_string(),
        }
    }

    fn err(
        &self,
        span: Option<std::ops::Range<usize>>,
        key: &str,
        msg: impl fmt::Display,
    ) -> ScenarioError {
        ScenarioError {
            file: self.file.to_string(),
            line: span.map(|s| self.line_of(s.start)),
            key: key.to_string(),
            message: msg.to_string(),
        }
    }
}

fn vec5<T>(ctx: &Ctx, v: &Spanned<Vec<T>>, key: &str) -> Result<[T; 5], ScenarioError>
where
    T: Copy,
{
    let inner = v.get_ref();
    if inner.len() != 5 {
        return Err(ctx.err(
            Some(v.span()),
            key,
            format!("expected 5 values (one per joint), found {}", inner.len()),
        ));
    }
    Ok([inner[0], inner[1], inner[2], inner[3], inner[4]])
}

fn finite(
    ctx: &Ctx,
    span: Option<std::ops::Range<usize>>,
    key: &str,
    vals: &[f64],
) -> Result<(), ScenarioError> {
    if let Some(v) = vals.iter().find(|v| !v.is_finite()) {
        return Err(ctx.err(span, key, format!("expected finite numbers, found {v}")));
    }
    Ok(())
}

/// Every number of `vals` finite and in `[lo, hi]`; the error names the key, the value and the
/// range (extreme values in exponent form).
fn within(
    ctx: &Ctx,
    span: Option<std::ops::Range<usize>>,
    key: &str,
    vals: &[f64],
    (lo, hi): (f64, f64),
) -> Result<(), ScenarioError> {
    if let Some(v) = vals
        .iter()
        .find(|v| !(v.is_finite() && (lo..=hi).contains(*v)))
    {
        let found = crate::text::number(*v);
        return Err(ctx.err(
            span,
            key,
            format!("expected numbers in [{lo}, {hi}], found {found}"),
        ));
    }
    Ok(())
}

/// Checks that the count `v` of `key` lies in `[lo, hi]`.
fn count_within<T: PartialOrd + Copy + std::fmt::Display>(
    ctx: &Ctx,
    key: &str,
    v: T,
    (lo, hi): (T, T),
) -> Result<(), ScenarioError> {
    if !(lo..=hi).contains(&v) {
        return Err(ctx.err(
            None,
            key,
            format!("expected an integer in [{lo}, {hi}], found {v}"),
        ));
    }
    Ok(())
}

fn positive(ctx: &Ctx, key: &str, v: f64) -> Result<(), ScenarioError> {
    if !(v.is_finite() && v > 0.0) {
        return Err(ctx.err(None, key, format!("expected a positive number, found {v}")));
    }
    Ok(())
}

impl Scenario {
    /// Reads and validates a scenario file.
    pub fn load(path: &Path) -> Result<Scenario, ScenarioError> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| ScenarioError {
            file: file.clone(),
            line: None,
            key: String::new(),
            message: format!("cannot read the scenario file: {e}"),
        })?;
        Scenario::from_toml_str(&text, &file)
    }

    /// A path to a file, or the name of a built-in scenario.
    pub fn resolve(name_or_path: &str) -> Result<Scenario, ScenarioError> {
        let path = Path::new(name_or_path);
        if path.exists() {
            return Scenario::load(path);
        }
        match builtin(name_or_path) {
            Some(text) => Scenario::from_toml_str(text, &format!("<builtin {name_or_path}>")),
            None => Err(ScenarioError {
                file: name_or_path.to_string(),
                line: None,
                key: String::new(),
                message: format!(
                    "no such file, and no built-in scenario of that name (built-ins: {})",
                    BUILTIN
                        .iter()
                        .map(|(n, _)| *n)
                        .collect::<Vec<_>>()
                        .join(", ")
                ),
            }),
        }
    }

    /// Parses and validates a scenario from TOML text; `origin` names it in errors.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Scenario, ScenarioError> {
        let ctx = Ctx { file: origin, text };
        let raw: Raw = toml::from_str(text).map_err(|e| {
            let line = e.span().map(|s| ctx.line_of(s.start));
            ScenarioError {
                file: origin.to_string(),
                line,
                key: e.span().map_or_else(String::new, |s| ctx.key_at(s.start)),
                message: e.message().to_string(),
            }
        })?;
        let _ = &raw.description;

        // [camera]
        let c = &raw.camera;
        for (k, v) in [
            ("camera.fx_px", c.fx_px),
            ("camera.fy_px", c.fy_px),
            ("camera.cx_px", c.cx_px),
            ("camera.cy_px", c.cy_px),
            ("camera.focal_length_m", c.focal_length_m),
            ("camera.rate_hz", c.rate_hz),
        ] {
            positive(&ctx, k, v)?;
        }
        if c.width_px == 0 || c.height_px == 0 {
            return Err(ctx.err(None, "camera.width_px", "expected a non-zero image size"));
        }
        if !(c.noise_px.is_finite() && c.noise_px >= 0.0) {
            return Err(ctx.err(
                None,
                "camera.noise_px",
                "expected a standard deviation >= 0",
            ));
        }
        let camera = Camera {
            intrinsics: Intrinsics {
                fx: c.fx_px,
                fy: c.fy_px,
                cx: c.cx_px,
                cy: c.cy_px,
            },
            width_px: c.width_px,
            height_px: c.height_px,
        };

        // [robot]
        let mut robot = Robot::crs_a255(c.focal_length_m);
        if let Some(r) = &raw.robot {
            apply_robot(&ctx, r, &mut robot, c.focal_length_m)?;
        }
        robot
            .check_structure()
            .map_err(|e| ctx.err(None, "robot", e.to_string()))?;

        // [estimate]
        let est = raw.estimate.unwrap_or_default();
        if !(est.intrinsics_error.is_finite() && est.intrinsics_error > -1.0) {
            return Err(ctx.err(
                None,
                "estimate.intrinsics_error",
                "expected a relative error > -1",
            ));
        }
        if !(est.d_star_error.is_finite() && est.d_star_error > -1.0) {
            return Err(ctx.err(
                None,
                "estimate.d_star_error",
                "expected a relative error > -1",
            ));
        }
        let mut k_hat = camera.intrinsics.scaled(est.intrinsics_error);
        for (key, v, slot) in [
            ("estimate.fx_px", est.fx_px, &mut k_hat.fx),
            ("estimate.fy_px", est.fy_px, &mut k_hat.fy),
            ("estimate.cx_px", est.cx_px, &mut k_hat.cx),
            ("estimate.cy_px", est.cy_px, &mut k_hat.cy),
        ] {
            if let Some(v) = v {
                positive(&ctx, key, v)?;
                *slot = v;
            }
        }
        if let Some(d) = est.d_star_m {
            positive(&ctx, "estimate.d_star_m", d)?;
        }
        let u = est.intrinsics_uncertainty;
        if !(u.is_finite() && (0.0..=MAX_INTRINSICS_UNCERTAINTY).contains(&u)) {
            return Err(ctx.err(
                None,
                "estimate.intrinsics_uncertainty",
                format!("expected a relative uncertainty in [0, {MAX_INTRINSICS_UNCERTAINTY}], found {u}"),
            ));
        }

        // [target]
        let corners_sp = &raw.target.corners_m;
        let corners_raw = corners_sp.get_ref();
        if corners_raw.len() < 4 || corners_raw.len() > 8 {
            return Err(ctx.err(
                Some(corners_sp.span()),
                "target.corners_m",
                format!("expected 4 to 8 corners, found {}", corners_raw.len()),
            ));
        }
        let mut corners = Vec::new();
        for (i, p) in corners_raw.iter().enumerate() {
            if p.len() != 3 {
                return Err(ctx.err(
                    Some(corners_sp.span()),
                    &format!("target.corners_m[{i}]"),
                    format!("expected [x, y, z] (3 numbers), found {} numbers", p.len()),
                ));
            }
            finite(
                &ctx,
                Some(corners_sp.span()),
                &format!("target.corners_m[{i}]"),
                p,
            )?;
            corners.push(Point3::new(p[0], p[1], p[2]));
        }
        check_coplanar(&ctx, Some(corners_sp.span()), &corners)?;

        // [[obstacles]]
        let mut obstacles = Vec::new();
        for (i, ob) in raw.obstacles.iter().enumerate() {
            let key = format!("obstacles[{i}]");
            let o = ob.get_ref();
            let sp = Some(ob.span());
            if o.center_m.len() != 3 {
                return Err(ctx.err(sp, &format!("{key}.center_m"), "expected [x, y, z]"));
            }
            if o.half_extents_m.len() != 3 {
                return Err(ctx.err(
                    sp,
                    &format!("{key}.half_extents_m"),
                    "expected [hx, hy, hz]",
                ));
            }
            finite(&ctx, sp.clone(), &format!("{key}.center_m"), &o.center_m)?;
            if o.half_extents_m
                .iter()
                .any(|h| !(h.is_finite() && *h > 0.0))
            {
                return Err(ctx.err(
                    sp,
                    &format!("{key}.half_extents_m"),
                    "expected positive half extents",
                ));
            }
            let rpy = o.rpy_deg.clone().unwrap_or_else(|| vec![0.0; 3]);
            if rpy.len() != 3 {
                return Err(ctx.err(sp, &format!("{key}.rpy_deg"), "expected [roll, pitch, yaw]"));
            }
            finite(&ctx, sp.clone(), &format!("{key}.rpy_deg"), &rpy)?;
            obstacles.push(Obstacle::new(
                Point3::new(o.center_m[0], o.center_m[1], o.center_m[2]),
                Vector3::new(
                    o.half_extents_m[0],
                    o.half_extents_m[1],
                    o.half_extents_m[2],
                ),
                UnitQuaternion::from_euler_angles(
                    rpy[0].to_radians(),
                    rpy[1].to_radians(),
                    rpy[2].to_radians(),
                ),
            ));
        }
        let floor_z = match &raw.scene {
            None => Some(0.0),
            Some(s) if !s.floor => None,
            Some(s) => Some(s.floor_z_m.unwrap_or(0.0)),
        };
        let scene = Scene::new(obstacles, floor_z);

        // [task]
        let q_init = deg5(&ctx, &raw.task.q_init_deg, "task.q_init_deg")?;
        let q_goal = deg5(&ctx, &raw.task.q_goal_deg, "task.q_goal_deg")?;

        // ranges: what a camera, a table-top cell and its estimate can be, far inside where the
        // maths overflows (positivity and finiteness were checked above)
        let k = &k_hat;
        for (key, v, r) in [
            ("camera.fx_px", c.fx_px, FOCAL_PX_RANGE),
            ("camera.fy_px", c.fy_px, FOCAL_PX_RANGE),
            ("camera.cx_px", c.cx_px, PIXEL_RANGE),
            ("camera.cy_px", c.cy_px, PIXEL_RANGE),
            ("camera.focal_length_m", c.focal_length_m, (1e-4, 1.0)),
            ("camera.rate_hz", c.rate_hz, CAMERA_RATE_HZ_RANGE),
            ("camera.noise_px", c.noise_px, NOISE_PX_RANGE),
            (
                "camera.width_px",
                f64::from(c.width_px),
                (1.0, MAX_IMAGE_PX),
            ),
            (
                "camera.height_px",
                f64::from(c.height_px),
                (1.0, MAX_IMAGE_PX),
            ),
            (
                "camera.latency_frames",
                f64::from(c.latency_frames),
                LATENCY_FRAMES_RANGE,
            ),
            (
                "estimate.intrinsics_error",
                est.intrinsics_error,
                (-0.99, 10.0),
            ),
            ("estimate.d_star_error", est.d_star_error, (-0.99, 10.0)),
            (
                "estimate.calibration_probe_deg",
                est.calibration_probe_deg,
                CALIBRATION_PROBE_DEG_RANGE,
            ),
            ("estimate.fx_px", k.fx, FOCAL_PX_RANGE),
            ("estimate.fy_px", k.fy, FOCAL_PX_RANGE),
            ("estimate.cx_px", k.cx, PIXEL_RANGE),
            ("estimate.cy_px", k.cy, PIXEL_RANGE),
            (
                "estimate.d_star_m",
                est.d_star_m.unwrap_or(1.0),
                D_STAR_M_RANGE,
            ),
        ] {
            within(&ctx, None, key, &[v], r)?;
        }
        within(
            &ctx,
            Some(corners_sp.span()),
            "target.corners_m",
            &corners_raw.concat(),
            WORKSPACE_M_RANGE,
        )?;
        if raw.obstacles.len() > MAX_OBSTACLES {
            return Err(ctx.err(
                None,
                "obstacles",
                format!(
                    "expected at most {MAX_OBSTACLES} obstacles, found {}",
                    raw.obstacles.len()
                ),
            ));
        }
        for (i, ob) in raw.obstacles.iter().enumerate() {
            let (o, sp) = (ob.get_ref(), Some(ob.span()));
            let rpy = o.rpy_deg.clone().unwrap_or_default();
            for (key, vals, r) in [
                ("center_m", &o.center_m, WORKSPACE_M_RANGE),
                (
                    "half_extents_m",
                    &o.half_extents_m,
                    (1e-6, WORKSPACE_M_RANGE.1),
                ),
                ("rpy_deg", &rpy, ANGLE_DEG_RANGE),
            ] {
                within(&ctx, sp.clone(), &format!("obstacles[{i}].{key}"), vals, r)?;
            }
        }
        if let Some(z) = raw.scene.as_ref().and_then(|s| s.floor_z_m) {
            within(&ctx, None, "scene.floor_z_m", &[z], WORKSPACE_M_RANGE)?;
        }

        let planner = raw.planner.unwrap_or_default();
        let control = raw.control.unwrap_or_default();
        let plant = raw.plant.unwrap_or_default();
        validate_params(&ctx, &planner, &control, &plant)?;

        let sc = Scenario {
            name: raw.name,
            origin: origin.to_string(),
            text: text.to_string(),
            robot,
            camera,
            focal_length_m: c.focal_length_m,
            camera_noise_px: c.noise_px,
            camera_rate_hz: c.rate_hz,
            camera_latency_frames: c.latency_frames,
            estimated_intrinsics: k_hat,
            d_star_error: est.d_star_error,
            d_star_override_m: est.d_star_m,
            plan_with_true_intrinsics: est.plan_with_true_intrinsics,
            intrinsics_uncertainty: est.intrinsics_uncertainty,
            uncertainty_fallback: est.uncertainty_fallback,
            calibration_probe_rad: est.calibration_probe_deg.to_radians(),
            target_corners_m: corners,
            scene,
            q_init,
            q_goal,
            planner,
            control,
            plant,
            expect: raw.expect,
        };
        for (key, q, sp) in [
            ("task.q_init_deg", &sc.q_init, raw.task.q_init_deg.span()),
            ("task.q_goal_deg", &sc.q_goal, raw.task.q_goal_deg.span()),
        ] {
            sc.check_configuration(q)
                .map_err(|e| ctx.err(Some(sp), key, e))?;
        }
        Ok(sc)
    }

    /// Checks a task configuration: inside the limits, collision-free, and every target corner in
    /// front of the camera, inside the image and not hidden by an obstacle. The error says what
    /// failed first, in that order.
    pub fn check_configuration(&self, q: &Vec5) -> Result<(), ConfigurationError> {
        for i in 0..5 {
            if !(q[i] >= self.robot.lower[i] && q[i] <= self.robot.upper[i]) {
                return Err(ConfigurationError::OutsideLimits {
                    joint: i,
                    value_rad: q[i],
                    lower_rad: self.robot.lower[i],
                    upper_rad: self.robot.upper[i],
                });
            }
        }
        if let Some(c) = self.scene.first_contact(&self.robot, q) {
            return Err(ConfigurationError::Collides(c));
        }
        for (j, (px, depth)) in self.true_image(q).iter().enumerate() {
            match px {
                None => {
                    return Err(ConfigurationError::CornerBehind {
                        corner: j,
                        depth_m: *depth,
                    })
                }
                Some(p) if !self.camera.in_image(p, 0.0) => {
                    return Err(ConfigurationError::CornerOutsideImage {
                        corner: j,
                        px: *p,
                        width_px: self.camera.width_px,
                        height_px: self.camera.height_px,
                    })
                }
                _ => {}
            }
        }
        let eye = Point3::from(self.robot.fk(q).translation.vector);
        for (j, corner) in self.target_corners_m.iter().enumerate() {
            if let Some(o) = self.scene.occluder(&eye, corner) {
                return Err(ConfigurationError::CornerHidden {
                    corner: j,
                    obstacle: o,
                });
            }
        }
        Ok(())
    }

    /// The true image of the target corners at `q` (pixel, or `None` behind the camera; depth).
    pub fn true_image(&self, q: &Vec5) -> Vec<(Option<nalgebra::Point2<f64>>, f64)> {
        let c_t_b = self.robot.fk(q).inverse();
        self.target_corners_m
            .iter()
            .map(|p| {
                let pc = c_t_b * p;
                (self.camera.project(&pc).map(|(px, _)| px), pc.z)
            })
            .collect()
    }

    /// The true desired depth d*: distance of the target plane to the camera centre at `q_goal`.
    pub fn true_d_star(&self) -> f64 {
        let c_t_b = self.robot.fk(&self.q_goal).inverse();
        let pts: Vec<Point3<f64>> = self.target_corners_m.iter().map(|p| c_t_b * p).collect();
        let n = plane_normal(&pts);
        n.dot(&pts[0].coords).abs()
    }

    /// The d* planner and controller believe.
    pub fn estimated_d_star(&self) -> f64 {
        self.d_star_override_m
            .unwrap_or_else(|| self.true_d_star() * (1.0 + self.d_star_error))
    }
}

fn deg5(ctx: &Ctx, v: &Spanned<Vec<f64>>, key: &str) -> Result<Vec5, ScenarioError> {
    let a = vec5(ctx, v, key)?;
    finite(ctx, Some(v.span()), key, &a)?;
    Ok(Vec5::from_fn(|i, _| a[i].to_radians()))
}

fn apply_robot(
    ctx: &Ctx,
    r: &RawRobot,
    robot: &mut Robot,
    focal: f64,
) -> Result<(), ScenarioError> {
    if let Some(dh) = &r.dh {
        let rows = dh.get_ref();
        if rows.len() != 5 {
            return Err(ctx.err(
                Some(dh.span()),
                "robot.dh",
                format!("expected 5 rows, found {}", rows.len()),
            ));
        }
        for (i, row) in rows.iter().enumerate() {
            let key = format!("robot.dh[{i}]");
            let sp = Some(dh.span());
            within(
                ctx,
                sp.clone(),
                &key,
                &[row.alpha_deg, row.offset_deg],
                ANGLE_DEG_RANGE,
            )?;
            within(ctx, sp, &key, &[row.a_m, row.d_m], (-10.0, 10.0))?;
            if row.sign != 1 && row.sign != -1 {
                return Err(ctx.err(
                    Some(dh.span()),
                    &format!("robot.dh[{i}].sign"),
                    format!("expected 1 or -1, found {}", row.sign),
                ));
            }
            robot.dh[i] = DhRow {
                alpha: row.alpha_deg.to_radians(),
                a: row.a_m,
                d: row.d_m,
                offset: row.offset_deg.to_radians(),
                sign: f64::from(row.sign),
            };
        }
    }
    if let Some(lim) = &r.joint_limits_deg {
        let rows = lim.get_ref();
        if rows.len() != 5 {
            return Err(ctx.err(
                Some(lim.span()),
                "robot.joint_limits_deg",
                format!("expected 5 [lower, upper] pairs, found {}", rows.len()),
            ));
        }
        for (i, p) in rows.iter().enumerate() {
            let key = format!("robot.joint_limits_deg[{i}]");
            if p.len() != 2 {
                return Err(ctx.err(
                    Some(lim.span()),
                    &key,
                    format!("expected [lower, upper], found {} numbers", p.len()),
                ));
            }
            within(ctx, Some(lim.span()), &key, p, ANGLE_DEG_RANGE)?;
            if p[0] >= p[1] {
                return Err(ctx.err(
                    Some(lim.span()),
                    &key,
                    format!("expected lower < upper, found [{}, {}]", p[0], p[1]),
                ));
            }
            if p[1] - p[0] > 720.0 {
                return Err(ctx.err(
                    Some(lim.span()),
                    &key,
                    "expected a range of at most 720 deg",
                ));
            }
            robot.lower[i] = p[0].to_radians();
            robot.upper[i] = p[1].to_radians();
        }
    }
    for (sp, key, slot, (lo, hi)) in [
        (
            &r.max_velocity_deg_s,
            "robot.max_velocity_deg_s",
            &mut robot.max_velocity,
            JOINT_SPEED_DEG_S_RANGE,
        ),
        (
            &r.max_acceleration_deg_s2,
            "robot.max_acceleration_deg_s2",
            &mut robot.max_acceleration,
            JOINT_ACCEL_DEG_S2_RANGE,
        ),
    ] {
        if let Some(v) = sp {
            let a = vec5(ctx, v, key)?;
            if let Some(x) = a
                .iter()
                .find(|x| !(x.is_finite() && (lo..=hi).contains(*x)))
            {
                return Err(ctx.err(
                    Some(v.span()),
                    key,
                    format!("expected 5 numbers in [{lo}, {hi}], found {x}"),
                ));
            }
            *slot = Vec5::from_fn(|i, _| a[i].to_radians());
        }
    }
    if let Some(radii) = &r.link_radii_m {
        let v = radii.get_ref();
        if v.len() != robot.links.len() {
            return Err(ctx.err(
                Some(radii.span()),
                "robot.link_radii_m",
                format!(
                    "expected {} radii (upper arm, forearm, hand), found {}",
                    robot.links.len(),
                    v.len()
                ),
            ));
        }
        within(ctx, Some(radii.span()), "robot.link_radii_m", v, (0.0, 1.0))?;
        for (l, &rad) in robot.links.iter_mut().zip(v) {
            if !(rad.is_finite() && rad > 0.0) {
                return Err(ctx.err(
                    Some(radii.span()),
                    "robot.link_radii_m",
                    "expected positive radii",
                ));
            }
            l.radius = rad;
        }
    }
    if let Some(b) = r.base_radius_m {
        positive(ctx, "robot.base_radius_m", b)?;
        within(ctx, None, "robot.base_radius_m", &[b], (0.0, 1.0))?;
        robot.base_radius = b;
    }
    robot.mount = camera_mount(focal);
    Ok(())
}

fn validate_params(
    ctx: &Ctx,
    p: &PlannerConfig,
    c: &ControlConfig,
    pl: &PlantConfig,
) -> Result<(), ScenarioError> {
    for (k, v, hi) in [
        ("planner.nodes", p.nodes, MAX_NODES),
        ("planner.neighbors_build", p.neighbors_build, MAX_NEIGHBORS),
        ("planner.neighbors_query", p.neighbors_query, MAX_NEIGHBORS),
    ] {
        count_within(ctx, k, v, (1, hi))?;
    }
    // caps on what sizes the work: the samples of a path grow as 1 / zeta and as
    // 1 / speed, the cycles as rate_hz x max_duration_s, and the period 1 / rate_hz must be > 0
    for (k, v, (lo, hi)) in [
        ("planner.zeta", p.zeta, ZETA_RANGE),
        (
            "planner.max_speed_m_s",
            p.max_speed_m_s,
            MAX_SPEED_M_S_RANGE,
        ),
        (
            "planner.max_rot_speed_deg_s",
            p.max_rot_speed_deg_s,
            MAX_ROT_SPEED_DEG_S_RANGE,
        ),
        ("control.rate_hz", c.rate_hz, CONTROL_RATE_HZ_RANGE),
        (
            "control.max_duration_s",
            c.max_duration_s,
            MAX_DURATION_S_RANGE,
        ),
        (
            "control.hang_timeout_ms",
            c.hang_timeout_ms,
            HANG_TIMEOUT_MS_RANGE,
        ),
        (
            "control.start_tolerance_px",
            c.start_tolerance_px,
            START_TOLERANCE_PX_RANGE,
        ),
        (
            "control.error_filter_s",
            c.error_filter_s,
            ERROR_FILTER_S_RANGE,
        ),
    ] {
        within(ctx, None, k, &[v], (lo, hi))?;
    }
    for (k, v, r) in [
        ("planner.range", p.range, (0.0, 100.0)),
        ("planner.w_t", p.w_t, (0.0, 1e3)),
        ("planner.w_r", p.w_r, (0.0, 1e3)),
        ("planner.fov_margin_px", p.fov_margin_px, (0.0, 1e4)),
        (
            "planner.occlusion_margin_px",
            p.occlusion_margin_px,
            (0.0, 1e4),
        ),
        ("control.gain", c.gain, (0.0, 1e4)),
        ("control.terminal_gain", c.terminal_gain, (0.0, 1e4)),
        ("control.converge_px", c.converge_px, (0.0, 1e4)),
        (
            "plant.servo_bandwidth_hz",
            pl.servo_bandwidth_hz,
            SERVO_BANDWIDTH_HZ_RANGE,
        ),
        ("plant.servo_damping", pl.servo_damping, SERVO_DAMPING_RANGE),
        (
            "plant.encoder_counts_per_rev",
            pl.encoder_counts_per_rev,
            (1.0, ENCODER_COUNTS_RANGE.1),
        ),
        ("plant.watchdog_ms", pl.watchdog_ms, WATCHDOG_MS_RANGE),
    ] {
        within(ctx, None, k, &[v], r)?;
    }
    within(
        ctx,
        None,
        "planner.joint_weights",
        &p.joint_weights,
        (0.0, 1e3),
    )?;
    for (k, v) in [
        ("planner.range", p.range),
        ("control.gain", c.gain),
        ("control.terminal_gain", c.terminal_gain),
        ("control.converge_px", c.converge_px),
        ("plant.servo_bandwidth_hz", pl.servo_bandwidth_hz),
        ("plant.servo_damping", pl.servo_damping),
        ("plant.encoder_counts_per_rev", pl.encoder_counts_per_rev),
        ("plant.watchdog_ms", pl.watchdog_ms),
    ] {
        positive(ctx, k, v)?;
    }
    if p.joint_weights.iter().any(|w| !(w.is_finite() && *w > 0.0)) {
        return Err(ctx.err(None, "planner.joint_weights", "expected 5 positive weights"));
    }
    for (k, v) in [
        ("planner.w_t", p.w_t),
        ("planner.w_r", p.w_r),
        ("planner.fov_margin_px", p.fov_margin_px),
        ("planner.occlusion_margin_px", p.occlusion_margin_px),
    ] {
        if !(v.is_finite() && v >= 0.0) {
            return Err(ctx.err(None, k, format!("expected a number >= 0, found {v}")));
        }
    }
    for (k, v, lo, hi) in [
        ("planner.min_clearance_m", p.min_clearance_m, 0.0, 0.2),
        (
            "planner.joint_limit_margin_deg",
            p.joint_limit_margin_deg,
            0.0,
            20.0,
        ),
        ("control.min_clearance_m", c.min_clearance_m, 0.0, 0.2),
        (
            "control.joint_limit_margin_deg",
            c.joint_limit_margin_deg,
            0.0,
            20.0,
        ),
        ("control.converge_window_s", c.converge_window_s, 0.0, 10.0),
        ("control.converge_hold_s", c.converge_hold_s, 0.0, 10.0),
        ("planner.view_cone_deg", p.view_cone_deg, 0.0, 90.0),
        ("planner.view_below_share", p.view_below_share, 0.0, 1.0),
    ] {
        within(ctx, None, k, &[v], (lo, hi))?;
    }
    count_within(
        ctx,
        "planner.view_samples",
        p.view_samples,
        (0, MAX_VIEW_SAMPLES),
    )?;
    count_within(
        ctx,
        "planner.view_rounds",
        p.view_rounds,
        (1, MAX_VIEW_ROUNDS),
    )?;
    count_within(
        ctx,
        "planner.max_query_states",
        p.max_query_states,
        QUERY_STATES_RANGE,
    )?;
    within(
        ctx,
        None,
        "planner.view_depth_m",
        &p.view_depth_m,
        (1e-3, 10.0),
    )?;
    if !(p.view_depth_m[0] <= p.view_depth_m[1]) {
        return Err(ctx.err(
            None,
            "planner.view_depth_m",
            format!(
                "expected [min, max] with min <= max, found [{}, {}]",
                p.view_depth_m[0], p.view_depth_m[1]
            ),
        ));
    }
    Ok(())
}

/// Unit normal of the best-fit plane through `pts` (by SVD of the centred points).
fn plane_normal(pts: &[Point3<f64>]) -> Vector3<f64> {
    let n = pts.len() as f64;
    let c = pts.iter().fold(Vector3::zeros(), |a, p| a + p.coords) / n;
    let m = nalgebra::DMatrix::from_fn(pts.len(), 3, |i, j| pts[i].coords[j] - c[j]);
    let Ok(svd) = crate::linalg::svd(m, false, true) else {
        return Vector3::repeat(f64::NAN);
    };
    let Some(vt) = svd.v_t else {
        return Vector3::repeat(f64::NAN);
    };
    // smallest singular value is last for a 3-column matrix with >= 3 rows
    let (imin, _) = svd
        .singular_values
        .iter()
        .enumerate()
        .min_by(|a, b| a.1.total_cmp(b.1))
        .expect("3 singular values");
    Vector3::new(vt[(imin, 0)], vt[(imin, 1)], vt[(imin, 2)])
}

/// Coplanarity within 0.1 mm, and a non-degenerate (non-collinear) set: the corners of
/// `target.corners_m` (at `span`).
fn check_coplanar(
    ctx: &Ctx,
    span: Option<std::ops::Range<usize>>,
    pts: &[Point3<f64>],
) -> Result<(), ScenarioError> {
    let key = "target.corners_m";
    let c = pts.iter().fold(Vector3::zeros(), |a, p| a + p.coords) / pts.len() as f64;
    let spread = pts
        .iter()
        .map(|p| (p.coords - c).norm())
        .fold(0.0, f64::max);
    if spread < 1e-3 {
        return Err(ctx.err(
            span,
            key,
            "the corners are (nearly) one point; expected a planar target",
        ));
    }
    let n = plane_normal(pts);
    let dev = pts
        .iter()
        .map(|p| n.dot(&(p.coords - c)).abs())
        .fold(0.0, f64::max);
    if dev > 1e-4 {
        return Err(ctx.err(
            span,
            key,
            format!(
                "the corners are not coplanar: a corner lies {:.2} mm off their best-fit plane (at most 0.1 mm)",
                dev * 1e3
            ),
        ));
    }
    // collinear: second singular direction must have extent
    let u = (pts[1].coords - pts[0].coords).normalize();
    let off = pts
        .iter()
        .map(|p| (p.coords - pts[0].coords - u * u.dot(&(p.coords - pts[0].coords))).norm())
        .fold(0.0, f64::max);
    if off < 1e-3 {
        return Err(ctx.err(
            span,
            key,
            "the corners are collinear; expected a planar target with area",
        ));
    }
    Ok(())
}
