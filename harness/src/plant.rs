//! Plants the closed loop drives in lockstep, one 1 ms tick per command: the [`PlantModel`]
//! trait, the ideal plant [`IdealPlant`], and the stall wrappers [`Stall`] and [`DaemonStall`].
//! sim-plant's `Plant` through the wire messages is [`crate::SimPlant`].

use control::{
    CmdMode, Command, FeatState, FeatureFrame, Inputs, JointInput, PlantInput, MAX_FEATURES,
};
use model::{Scenario, Vec5};

/// A plant the closed loop can drive in lockstep, one 1 ms tick per command.
pub trait PlantModel {
    /// The inputs the controller sees at the current tick.
    fn observe(&mut self) -> Inputs;
    /// Applies a command and advances one tick.
    fn apply(&mut self, cmd: &Command);
    /// The true joint positions (for checks).
    fn q_true(&self) -> Vec5;
    /// The controller does not run this tick (a descheduled daemon): the plant keeps the last
    /// command ([`DaemonStall`]).
    fn controller_stalled(&self) -> bool {
        false
    }
}

/// A daemon descheduled for `len` ticks from tick `at`: no cycle runs, the plant keeps obeying
/// the last command, and the next cycle sees the whole gap as its `dt`.
pub struct DaemonStall<P> {
    pub plant: P,
    pub at: u64,
    pub len: u64,
    tick: u64,
}

impl<P> DaemonStall<P> {
    pub fn new(plant: P, at: u64, len: u64) -> DaemonStall<P> {
        DaemonStall {
            plant,
            at,
            len,
            tick: 0,
        }
    }
}

impl<P: PlantModel> PlantModel for DaemonStall<P> {
    fn observe(&mut self) -> Inputs {
        self.plant.observe()
    }

    fn apply(&mut self, c: &Command) {
        self.tick += 1;
        self.plant.apply(c)
    }

    fn q_true(&self) -> Vec5 {
        self.plant.q_true()
    }

    fn controller_stalled(&self) -> bool {
        self.tick >= self.at && self.tick < self.at + self.len
    }
}

/// A plant whose messages stop for `len` ticks from tick `at` (a stalled publisher, a
/// descheduled process): the controller sees the inputs of tick `at` again, with the clock going
/// on, while the plant goes on obeying the commands.
pub struct Stall<P> {
    pub plant: P,
    pub at: u64,
    pub len: u64,
    tick: u64,
    frozen: Option<Inputs>,
}

impl<P> Stall<P> {
    pub fn new(plant: P, at: u64, len: u64) -> Stall<P> {
        Stall {
            plant,
            at,
            len,
            tick: 0,
            frozen: None,
        }
    }
}

impl<P: PlantModel> PlantModel for Stall<P> {
    fn observe(&mut self) -> Inputs {
        let i = self.plant.observe();
        if self.tick >= self.at && self.tick < self.at + self.len {
            let f = *self.frozen.get_or_insert(i);
            Inputs {
                now_s: i.now_s,
                ..f
            }
        } else {
            i
        }
    }

    fn apply(&mut self, c: &Command) {
        self.tick += 1;
        self.plant.apply(c)
    }

    fn q_true(&self) -> Vec5 {
        self.plant.q_true()
    }
}

/// The ideal plant: the joints as second-order position servos with velocity feed-forward,
/// `qdd = wn^2 (q_cmd - q) + 2 zeta wn (qd_cmd - qd)` with speed and acceleration limits and
/// hard stops, integrated by semi-implicit Euler at 0.1 ms, and a noise-free camera at 1 kHz
/// without latency; no obstacles.
///
/// It is sim-plant's `Plant` servo exactly where the position error is small (the tracking runs
/// agree to 1e-9 rad, `tests/ideal_plant.rs`), and differs from `Plant` in exactly these ways,
/// each tested there:
/// - no braking-curve cap on the position correction: a large step overshoots as a saturated PD
///   (the plant's curve `sqrt(2 * 0.8 a_max |e|)` lands within about 0.1 %);
/// - a `Hold` servoes back to where the hold began (the plant brakes at 80 % of the
///   acceleration limit and stays where that stop ends);
/// - no encoder quantisation;
/// - the camera: no pixel noise, no latency, a 1 kHz frame rate, no occlusion; no collision
///   checks; instead, fault injection ([`IdealPlant::drop_features`], `nan_features`,
///   `freeze_camera`).
#[derive(Debug, Clone)]
pub struct IdealPlant {
    pub sc: Scenario,
    pub q: Vec5,
    pub qd: Vec5,
    pub tick: u64,
    /// Servo natural frequency (rad/s).
    pub wn: f64,
    /// Servo damping.
    pub zeta: f64,
    hold_q: Option<Vec5>,
    q_sp: Vec5,
    qd_sp: Vec5,
    /// Fault injection: features absent for ticks in this range.
    pub drop_features: Option<std::ops::Range<u64>>,
    /// Fault injection: NaN features for ticks in this range.
    pub nan_features: Option<std::ops::Range<u64>>,
    /// Fault injection: the camera frozen (old capture time) for ticks in this range.
    pub freeze_camera: Option<std::ops::Range<u64>>,
    frozen: Option<FeatureFrame>,
}

impl IdealPlant {
    /// At the scenario's `q_init`, with the scenario's servo parameters.
    pub fn new(sc: &Scenario) -> IdealPlant {
        IdealPlant {
            sc: sc.clone(),
            q: sc.q_init,
            qd: Vec5::zeros(),
            tick: 0,
            wn: 2.0 * std::f64::consts::PI * sc.plant.servo_bandwidth_hz,
            zeta: sc.plant.servo_damping,
            hold_q: None,
            q_sp: sc.q_init,
            qd_sp: Vec5::zeros(),
            drop_features: None,
            nan_features: None,
            freeze_camera: None,
            frozen: None,
        }
    }

    fn in_range(r: &Option<std::ops::Range<u64>>, t: u64) -> bool {
        r.as_ref().is_some_and(|r| r.contains(&t))
    }

    /// The camera frame at the current configuration.
    pub fn frame(&self) -> FeatureFrame {
        let mut f = FeatureFrame {
            frame: self.tick,
            capture_s: self.tick as f64 * 1e-3,
            received_s: self.tick as f64 * 1e-3,
            n: self.sc.target_corners_m.len().min(MAX_FEATURES),
            ..FeatureFrame::default()
        };
        for (j, (px, depth)) in self
            .sc
            .true_image(&self.q)
            .iter()
            .enumerate()
            .take(MAX_FEATURES)
        {
            match px {
                Some(p) if *depth > 0.0 => {
                    f.px[j] = [p.x, p.y];
                    f.state[j] = if self.sc.camera.in_image(p, 0.0) {
                        FeatState::Visible
                    } else {
                        FeatState::Outside
                    };
                }
                _ => f.state[j] = FeatState::Behind,
            }
        }
        f
    }
}

impl PlantModel for IdealPlant {
    fn observe(&mut self) -> Inputs {
        let now = self.tick as f64 * 1e-3;
        let mut features = if Self::in_range(&self.drop_features, self.tick) {
            None
        } else {
            Some(self.frame())
        };
        if Self::in_range(&self.freeze_camera, self.tick) {
            if self.frozen.is_none() {
                self.frozen = features;
            }
            features = self.frozen;
        } else {
            self.frozen = None;
        }
        if Self::in_range(&self.nan_features, self.tick) {
            if let Some(f) = features.as_mut() {
                f.px[0] = [f64::NAN, f64::NAN];
            }
        }
        Inputs {
            now_s: now,
            joints: Some(JointInput {
                time_s: now,
                q: [self.q[0], self.q[1], self.q[2], self.q[3], self.q[4]],
                qdot: [self.qd[0], self.qd[1], self.qd[2], self.qd[3], self.qd[4]],
            }),
            features,
            plant: PlantInput {
                tick: self.tick,
                state: 2,
                ..PlantInput::default()
            },
        }
    }

    fn apply(&mut self, cmd: &Command) {
        match cmd.mode {
            CmdMode::Track => {
                self.hold_q = None;
                self.q_sp = Vec5::from_column_slice(&cmd.q);
                self.qd_sp = Vec5::from_column_slice(&cmd.qdot);
            }
            CmdMode::Hold => {
                let q = *self.hold_q.get_or_insert(self.q);
                self.q_sp = q;
                self.qd_sp = Vec5::zeros();
            }
        }
        let r = &self.sc.robot;
        let sub = 10;
        let h = 1e-3 / sub as f64;
        for _ in 0..sub {
            for i in 0..5 {
                let a = self.wn * self.wn * (self.q_sp[i] - self.q[i])
                    + 2.0 * self.zeta * self.wn * (self.qd_sp[i] - self.qd[i]);
                let a = a.clamp(-r.max_acceleration[i], r.max_acceleration[i]);
                self.qd[i] = (self.qd[i] + a * h).clamp(-r.max_velocity[i], r.max_velocity[i]);
                self.q[i] += self.qd[i] * h;
                if self.q[i] < r.lower[i] || self.q[i] > r.upper[i] {
                    self.q[i] = self.q[i].clamp(r.lower[i], r.upper[i]);
                    self.qd[i] = 0.0;
                }
            }
        }
        self.tick += 1;
    }

    fn q_true(&self) -> Vec5 {
        self.q
    }
}
