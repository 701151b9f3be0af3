//! Everything a [`crate::Plant`] is built from: the scenario's arm, camera, target and scene, its
//! `[plant]` section, and the run's options (seed, faults, overrides).

use ipc_schema::{FaultInjection, FaultKind, MAX_FEATURES};
use model::scene::{Obstacle, Scene};
use model::{Camera, Robot, Scenario, Vec5};
use nalgebra::{Point3, UnitQuaternion, Vector3};

/// Default servo natural frequency (Hz): `[plant] servo_bandwidth_hz`.
pub const DEFAULT_SERVO_BANDWIDTH_HZ: f64 = 20.0;
/// Default servo damping ratio: `[plant] servo_damping`.
pub const DEFAULT_SERVO_DAMPING: f64 = 1.0;
/// Default encoder resolution at the joint (counts per revolution, after the gears): 2^20,
/// i.e. 6.0 urad per count.
pub const DEFAULT_ENCODER_COUNTS_PER_REV: f64 = 1_048_576.0;
/// Default watchdog (ms).
pub const DEFAULT_WATCHDOG_MS: f64 = 20.0;
/// Largest integration substep of the servo model (s): 0.1 ms, ten per 1 ms tick.
pub const MAX_SUBSTEP_S: f64 = 1e-4;

/// The plant's parameters. Build it with [`PlantParams::from_scenario`], change what the run
/// overrides, and hand it to [`crate::Plant::new`].
#[derive(Debug, Clone)]
pub struct PlantParams {
    /// The arm: kinematics, limits (position limits are the hard stops), speed and acceleration
    /// limits.
    pub robot: Robot,
    /// Obstacles and floor, for collision and occlusion.
    pub scene: Scene,
    /// The true camera (intrinsics and image size).
    pub camera: Camera,
    /// Target corners in the base frame (at most [`MAX_FEATURES`]).
    pub target_corners_m: Vec<Point3<f64>>,
    /// Initial joint positions (rad); the arm starts at rest there.
    pub q_init: Vec5,
    /// Standard deviation of the Gaussian pixel noise (px); 0 = none.
    pub camera_noise_px: f64,
    /// Frames per second (1000 = the idealised camera, 15 = the A102fc).
    pub camera_rate_hz: f64,
    /// Frames of latency between exposure and delivery.
    pub camera_latency_frames: u32,
    /// Servo natural frequency `w_n / 2 pi` (Hz). For damping 1 the -3 dB bandwidth of the
    /// position loop is 0.64 of it.
    pub servo_bandwidth_hz: f64,
    /// Servo damping ratio.
    pub servo_damping: f64,
    /// Encoder counts per joint revolution; `<= 0` or infinite = no quantisation.
    pub encoder_counts_per_rev: f64,
    /// Seed of the ChaCha8 pixel-noise generator.
    pub seed: u64,
    /// Hold the arm after this long without a valid command (ms).
    pub watchdog_ms: f64,
    /// Faults scheduled from the start.
    pub faults: Vec<FaultSpec>,
}

/// Why parameters were refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ParamsError {
    #[error("the target has {0} corners; the plant handles 1 to {MAX_FEATURES}")]
    Corners(usize),
    #[error("{0} must be finite and positive")]
    NotPositive(&'static str),
    #[error("{0} must be finite and >= 0")]
    Negative(&'static str),
    #[error("q_init holds NaN or infinity")]
    QInit,
    #[error("fault: {0}")]
    Fault(String),
}

impl PlantParams {
    /// The parameters a scenario describes (true camera, `[plant]` section, no faults).
    pub fn from_scenario(s: &Scenario) -> PlantParams {
        PlantParams {
            robot: s.robot.clone(),
            scene: s.scene.clone(),
            camera: s.camera,
            target_corners_m: s.target_corners_m.clone(),
            q_init: s.q_init,
            camera_noise_px: s.camera_noise_px,
            camera_rate_hz: s.camera_rate_hz,
            camera_latency_frames: s.camera_latency_frames,
            servo_bandwidth_hz: s.plant.servo_bandwidth_hz,
            servo_damping: s.plant.servo_damping,
            encoder_counts_per_rev: s.plant.encoder_counts_per_rev,
            seed: s.plant.seed,
            watchdog_ms: s.plant.watchdog_ms,
            faults: Vec::new(),
        }
    }

    /// Checks every number.
    pub fn validate(&self) -> Result<(), ParamsError> {
        let n = self.target_corners_m.len();
        if n == 0 || n > MAX_FEATURES {
            return Err(ParamsError::Corners(n));
        }
        let pos = |v: f64, k| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(ParamsError::NotPositive(k))
            }
        };
        pos(self.camera_rate_hz, "camera_rate_hz")?;
        pos(self.servo_bandwidth_hz, "servo_bandwidth_hz")?;
        pos(self.servo_damping, "servo_damping")?;
        pos(self.watchdog_ms, "watchdog_ms")?;
        if !(self.camera_noise_px.is_finite() && self.camera_noise_px >= 0.0) {
            return Err(ParamsError::Negative("camera_noise_px"));
        }
        if self.encoder_counts_per_rev.is_nan() {
            return Err(ParamsError::Negative("encoder_counts_per_rev"));
        }
        if !self.q_init.iter().all(|x| x.is_finite()) {
            return Err(ParamsError::QInit);
        }
        for i in 0..5 {
            pos(self.robot.max_velocity[i], "robot max_velocity")?;
            pos(self.robot.max_acceleration[i], "robot max_acceleration")?;
        }
        for f in &self.faults {
            f.validate()?;
        }
        Ok(())
    }
}

/// A scheduled fault (see [`FaultKind`]).
#[derive(Debug, Clone, PartialEq)]
pub struct FaultSpec {
    pub kind: FaultKind,
    /// Plant time at which it starts (s).
    pub at_s: f64,
    /// Duration in ticks; 0 = until the plant stops. Unused for [`FaultKind::UnplannedBox`].
    pub ticks: u64,
    /// The box of [`FaultKind::UnplannedBox`].
    pub obstacle: Option<Obstacle>,
}

impl FaultSpec {
    /// Freeze the camera at `at_s` for `ticks` (0 = for good).
    pub fn freeze_camera(at_s: f64, ticks: u64) -> FaultSpec {
        FaultSpec {
            kind: FaultKind::FreezeCamera,
            at_s,
            ticks,
            obstacle: None,
        }
    }
    /// Publish no features from `at_s` for `ticks`.
    pub fn drop_features(at_s: f64, ticks: u64) -> FaultSpec {
        FaultSpec {
            kind: FaultKind::DropFeatures,
            at_s,
            ticks,
            obstacle: None,
        }
    }
    /// NaN in every visible feature from `at_s` for `ticks`.
    pub fn nan_features(at_s: f64, ticks: u64) -> FaultSpec {
        FaultSpec {
            kind: FaultKind::NanFeatures,
            at_s,
            ticks,
            obstacle: None,
        }
    }
    /// An unplanned box appears at `at_s`.
    pub fn unplanned_box(at_s: f64, obstacle: Obstacle) -> FaultSpec {
        FaultSpec {
            kind: FaultKind::UnplannedBox,
            at_s,
            ticks: 0,
            obstacle: Some(obstacle),
        }
    }

    /// The fault a control request asks for.
    pub fn from_wire(f: &FaultInjection) -> Result<FaultSpec, ParamsError> {
        let kind = f.kind();
        let obstacle = if kind == FaultKind::UnplannedBox {
            let [r, p, y] = f.box_rpy_rad;
            Some(Obstacle::new(
                Point3::from(f.box_center_m),
                Vector3::from(f.box_half_extents_m),
                UnitQuaternion::from_euler_angles(r, p, y),
            ))
        } else {
            None
        };
        let s = FaultSpec {
            kind,
            at_s: f.at_s,
            ticks: f.ticks,
            obstacle,
        };
        s.validate()?;
        Ok(s)
    }

    /// Checks the kind, the time and the box.
    pub fn validate(&self) -> Result<(), ParamsError> {
        if self.kind == FaultKind::Unknown {
            return Err(ParamsError::Fault("unknown fault kind".into()));
        }
        if !self.at_s.is_finite() {
            return Err(ParamsError::Fault("at_s must be finite".into()));
        }
        if self.kind == FaultKind::UnplannedBox {
            let ok = self.obstacle.is_some_and(|o| {
                o.half_extents.iter().all(|h| h.is_finite() && *h > 0.0)
                    && o.pose.translation.vector.iter().all(|c| c.is_finite())
                    && o.pose.rotation.coords.iter().all(|c| c.is_finite())
            });
            if !ok {
                return Err(ParamsError::Fault(
                    "the unplanned box needs a finite centre and positive half extents".into(),
                ));
            }
        }
        Ok(())
    }
}
