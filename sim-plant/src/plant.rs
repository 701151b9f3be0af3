//! The pure plant: `Plant::step(command, dt) -> Outputs`. No I/O, no clocks; time is the sum of
//! the `dt`s, kept in integer nanoseconds so lockstep runs are bit-for-bit reproducible.

use crate::params::{FaultSpec, ParamsError, PlantParams, MAX_SUBSTEP_S};
use ipc_schema::{
    injected, plant_flags, FaultCode, FaultKind, Feature, FeatureState, PlantCounters, PlantState,
    MAX_FEATURES,
};
use model::scene::{Body, Contact, Scene};
use model::{Camera, Robot, Vec5, N_JOINTS};
use nalgebra::Point3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use std::collections::VecDeque;

/// A command for one tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Command {
    /// Track the setpoint `q` (rad) with velocity feed-forward `qdot` (rad/s).
    Track { q: Vec5, qdot: Vec5 },
    /// Hold the position the arm has when the hold begins.
    Hold,
}

/// The noise-free geometry of one feature at capture, for tests and logs.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TrueFeature {
    /// Projection (px); 0 when behind the camera.
    pub u: f64,
    pub v: f64,
    /// Depth `Z` in the camera frame (m).
    pub depth: f64,
}

/// One camera frame as delivered.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Frame {
    /// Frame counter (0 = the frame of the arm at rest at start).
    pub frame: u64,
    /// Exposure time (ns of plant time).
    pub capture_ns: u64,
    /// Number of features.
    pub n: usize,
    /// The measurement as the camera reports it (wire format).
    pub features: [Feature; MAX_FEATURES],
    /// Noise-free projections and depths.
    pub truth: [TrueFeature; MAX_FEATURES],
}

impl Frame {
    /// The valid features.
    pub fn features(&self) -> &[Feature] {
        &self.features[..self.n]
    }
}

/// What the plant reports after a step (and after [`Plant::new`], for tick 0).
#[derive(Debug, Clone, PartialEq)]
pub struct Outputs {
    /// Ticks done (0 before the first step).
    pub tick: u64,
    /// Plant time (ns).
    pub time_ns: u64,
    /// Encoder readings (rad), quantised.
    pub q: Vec5,
    /// Encoder difference over the last step (rad/s).
    pub qdot: Vec5,
    /// The true joint positions (rad).
    pub q_true: Vec5,
    /// The true joint velocities (rad/s).
    pub qdot_true: Vec5,
    /// The latest delivered camera frame; `None` while features are dropped.
    pub frame: Option<Frame>,
    pub state: PlantState,
    /// Fault of the state (Watchdog, Collision), else of a command rejected this step, else None.
    pub fault: FaultCode,
    /// [`plant_flags`] bits.
    pub flags: u32,
    /// Bit i: joint i rests against a hard stop.
    pub at_stop: u32,
    /// The contact that stopped the arm (latched).
    pub contact: Option<Contact>,
    /// Why the command of this step was rejected.
    pub rejected: Option<FaultCode>,
    /// [`injected`] bits in force.
    pub active_faults: u32,
    /// Plant-side counters (transport counters are the process's to fill).
    pub counters: PlantCounters,
}

/// The simulated arm and camera.
#[derive(Debug, Clone)]
pub struct Plant {
    robot: Robot,
    scene: Scene,
    camera: Camera,
    corners: Vec<Point3<f64>>,
    noise_px: f64,
    period_ns: u64,
    latency_frames: u32,
    wn: f64,
    zeta: f64,
    encoder_res: Option<f64>,
    watchdog_ns: u64,
    rng: ChaCha8Rng,

    time_ns: u64,
    tick: u64,
    q: Vec5,
    qdot: Vec5,
    q_ref: Vec5,
    qdot_ref: Vec5,
    q_meas: Vec5,
    qdot_meas: Vec5,
    at_stop: u32,
    state: PlantState,
    since_valid_ns: u64,
    contact: Option<Contact>,
    rejected: Option<FaultCode>,
    pending_reject: Option<FaultCode>,
    counters: PlantCounters,

    next_frame: u64,
    in_flight: VecDeque<(u64, Frame)>,
    delivered: Frame,

    pending: Vec<FaultSpec>,
    frozen_until: Option<u64>,
    dropped_until: Option<u64>,
    nan_until: Option<u64>,
    box_added: bool,
}

const FOREVER: u64 = u64::MAX;
/// Fraction of the acceleration limit the braking curve plans with.
const BRAKING_MARGIN: f64 = 0.8;

impl Plant {
    /// A plant at rest at `q_init` (encoder readings, frame 0 and status of tick 0 ready in
    /// [`Plant::outputs`]).
    pub fn new(p: PlantParams) -> Result<Plant, ParamsError> {
        p.validate()?;
        let period_ns = ((1e9 / p.camera_rate_hz).round() as u64).max(1);
        let encoder_res = (p.encoder_counts_per_rev.is_finite() && p.encoder_counts_per_rev > 0.0)
            .then(|| std::f64::consts::TAU / p.encoder_counts_per_rev);
        let mut plant = Plant {
            robot: p.robot,
            scene: p.scene,
            camera: p.camera,
            corners: p.target_corners_m,
            noise_px: p.camera_noise_px,
            period_ns,
            latency_frames: p.camera_latency_frames,
            wn: std::f64::consts::TAU * p.servo_bandwidth_hz,
            zeta: p.servo_damping,
            encoder_res,
            watchdog_ns: (p.watchdog_ms * 1e6).round() as u64,
            rng: ChaCha8Rng::seed_from_u64(p.seed),
            time_ns: 0,
            tick: 0,
            q: p.q_init,
            qdot: Vec5::zeros(),
            q_ref: p.q_init,
            qdot_ref: Vec5::zeros(),
            q_meas: Vec5::zeros(),
            qdot_meas: Vec5::zeros(),
            at_stop: 0,
            state: PlantState::Waiting,
            since_valid_ns: 0,
            contact: None,
            rejected: None,
            pending_reject: None,
            counters: PlantCounters::default(),
            next_frame: 1,
            in_flight: VecDeque::new(),
            delivered: Frame {
                frame: 0,
                capture_ns: 0,
                n: 0,
                features: [Feature::default(); MAX_FEATURES],
                truth: [TrueFeature::default(); MAX_FEATURES],
            },
            pending: p.faults,
            frozen_until: None,
            dropped_until: None,
            nan_until: None,
            box_added: false,
        };
        plant.q_meas = plant.quantise(&plant.q);
        if let Some(c) = plant.scene.first_contact(&plant.robot, &plant.q) {
            plant.stop_on(c);
        }
        plant.activate_faults();
        // The camera was streaming before t = 0 with the arm at rest: frame 0 (of q_init) is
        // there at once; the latency applies from frame 1 on.
        plant.delivered = plant.capture(0, 0);
        plant.counters.frames = 1;
        Ok(plant)
    }

    /// Schedules a fault (from a control request); a start time in the past means now.
    pub fn inject(&mut self, f: FaultSpec) -> Result<(), ParamsError> {
        f.validate()?;
        self.pending.push(f);
        Ok(())
    }

    /// Clears a latched collision stop; the arm then holds where it stopped.
    pub fn reset_collision(&mut self) {
        if self.state == PlantState::CollisionStop {
            self.contact = None;
            self.enter_hold(PlantState::Holding);
        }
    }

    /// Plant time (ns).
    pub fn time_ns(&self) -> u64 {
        self.time_ns
    }

    /// Ticks done.
    pub fn tick(&self) -> u64 {
        self.tick
    }

    /// The current state.
    pub fn state(&self) -> PlantState {
        self.state
    }

    /// The scene in force (with the unplanned box once it appeared).
    pub fn scene(&self) -> &Scene {
        &self.scene
    }

    /// The arm.
    pub fn robot(&self) -> &Robot {
        &self.robot
    }

    /// Advances the plant by `dt` seconds (rounded to whole ns; 1e-3 in lockstep) under `cmd`,
    /// the command received for this tick (`None`: no new command, the previous setpoint stays).
    ///
    /// Order: validate and apply the command, run the watchdog, integrate the servos (substeps
    /// of at most 0.1 ms), stop on a collision, start due faults, run the camera, read the
    /// encoders.
    pub fn step(&mut self, cmd: Option<&Command>, dt: f64) -> Outputs {
        let dt_ns = if dt.is_finite() && dt > 0.0 {
            ((dt * 1e9).round() as u64).max(1)
        } else {
            1
        };
        self.rejected = self.pending_reject.take();
        // watchdog: time since the last valid command (a command of this tick resets it)
        self.since_valid_ns = self.since_valid_ns.saturating_add(dt_ns);
        if let Some(c) = cmd {
            self.apply(c);
        }
        if matches!(self.state, PlantState::Tracking | PlantState::Holding)
            && self.since_valid_ns > self.watchdog_ns
        {
            self.counters.watchdog_trips += 1;
            self.enter_hold(PlantState::WatchdogHold);
        }
        // servos
        let q_prev = self.q;
        if self.state != PlantState::CollisionStop {
            self.integrate(dt_ns as f64 * 1e-9);
            if let Some(c) = self.scene.first_contact(&self.robot, &self.q) {
                // the arm stops on contact, at its last free position
                self.q = q_prev;
                self.stop_on(c);
            }
        }
        self.time_ns += dt_ns;
        self.tick += 1;
        self.counters.ticks = self.tick;
        self.activate_faults();
        self.run_camera();
        // encoders
        let qm = self.quantise(&self.q);
        self.qdot_meas = (qm - self.q_meas) / (dt_ns as f64 * 1e-9);
        self.q_meas = qm;
        self.outputs()
    }

    /// The outputs of the current tick (what the last [`Plant::step`] returned, or tick 0).
    pub fn outputs(&self) -> Outputs {
        let t = self.time_ns;
        let dropped = self.dropped_until.is_some_and(|u| t < u);
        let nan = self.nan_until.is_some_and(|u| t < u);
        let frozen = self.frozen_until.is_some_and(|u| t < u);
        let frame = (!dropped).then(|| {
            let mut f = self.delivered;
            if nan {
                for x in f.features[..f.n].iter_mut() {
                    if x.state() == FeatureState::Visible {
                        x.u = f64::NAN;
                        x.v = f64::NAN;
                    }
                }
            }
            f
        });
        let mut active = 0;
        if frozen {
            active |= injected::FREEZE_CAMERA;
        }
        if dropped {
            active |= injected::DROP_FEATURES;
        }
        if nan {
            active |= injected::NAN_FEATURES;
        }
        if self.box_added {
            active |= injected::UNPLANNED_BOX;
        }
        let mut flags = match self.state {
            PlantState::Waiting => plant_flags::WAITING,
            PlantState::Holding => plant_flags::HOLDING,
            PlantState::WatchdogHold => plant_flags::WATCHDOG_HOLD,
            PlantState::CollisionStop => plant_flags::COLLISION,
            _ => 0,
        };
        if self.at_stop != 0 {
            flags |= plant_flags::AT_STOP;
        }
        if self.rejected.is_some() {
            flags |= plant_flags::COMMAND_REJECTED;
        }
        if dropped {
            flags |= plant_flags::NO_FEATURES;
        }
        let fault = match self.state {
            PlantState::WatchdogHold => FaultCode::Watchdog,
            PlantState::CollisionStop => FaultCode::Collision,
            _ => self.rejected.unwrap_or(FaultCode::None),
        };
        Outputs {
            tick: self.tick,
            time_ns: t,
            q: self.q_meas,
            qdot: self.qdot_meas,
            q_true: self.q,
            qdot_true: self.qdot,
            frame,
            state: self.state,
            fault,
            flags,
            at_stop: self.at_stop,
            contact: self.contact,
            rejected: self.rejected,
            active_faults: active,
            counters: self.counters,
        }
    }

    /// Counts a command rejected before it reached the plant (unknown mode, wrong schema); the
    /// next [`Plant::step`] reports it. Step with `None` for that tick.
    pub fn reject_invalid(&mut self) {
        self.counters.rejected_invalid += 1;
        self.pending_reject = Some(FaultCode::InvalidCommandMode);
    }

    fn apply(&mut self, c: &Command) {
        match c {
            Command::Track { q, qdot } => {
                if !(q.iter().chain(qdot.iter()).all(|x| x.is_finite())) {
                    self.counters.rejected_nan += 1;
                    self.rejected = Some(FaultCode::NanCommand);
                    return;
                }
                const TOL: f64 = 1e-9;
                let inside = (0..N_JOINTS).all(|i| {
                    q[i] >= self.robot.lower[i] - TOL
                        && q[i] <= self.robot.upper[i] + TOL
                        && qdot[i].abs() <= self.robot.max_velocity[i] * (1.0 + TOL)
                });
                if !inside {
                    self.counters.rejected_limits += 1;
                    self.rejected = Some(FaultCode::CommandOutsideLimits);
                    return;
                }
                self.counters.commands_applied += 1;
                self.since_valid_ns = 0;
                if self.state != PlantState::CollisionStop {
                    self.q_ref = *q;
                    self.qdot_ref = *qdot;
                    self.state = PlantState::Tracking;
                }
            }
            Command::Hold => {
                self.counters.commands_applied += 1;
                self.since_valid_ns = 0;
                if !matches!(self.state, PlantState::Holding | PlantState::CollisionStop) {
                    self.enter_hold(PlantState::Holding);
                }
            }
        }
    }

    /// Holds: brakes at the acceleration limit and stays where that stop ends,
    /// `q + qdot |qdot| / (2 a_max)` (inside the limits).
    fn enter_hold(&mut self, state: PlantState) {
        for i in 0..N_JOINTS {
            let v = self.qdot[i];
            let stop =
                self.q[i] + v * v.abs() / (2.0 * BRAKING_MARGIN * self.robot.max_acceleration[i]);
            self.q_ref[i] = stop.clamp(self.robot.lower[i], self.robot.upper[i]);
        }
        self.qdot_ref = Vec5::zeros();
        self.state = state;
    }

    fn stop_on(&mut self, c: Contact) {
        self.qdot = Vec5::zeros();
        self.q_ref = self.q;
        self.qdot_ref = Vec5::zeros();
        if self.state != PlantState::CollisionStop {
            self.counters.collisions += 1;
        }
        self.state = PlantState::CollisionStop;
        self.contact = Some(c);
    }

    /// Second-order position servo per joint with velocity feed-forward, acceleration and speed
    /// limits, and hard stops at the joint limits; semi-implicit Euler.
    ///
    /// Written as its cascade form: a position loop of gain `wn / (2 zeta)` giving the velocity
    /// demand `v_d = qdot_ref + wn / (2 zeta) e` and a velocity loop `qdd = 2 zeta wn (v_d -
    /// qdot)`, which is exactly `qdd = wn^2 e + 2 zeta wn (qdot_ref - qdot)`. The position loop's
    /// correction is capped by the braking curve `sqrt(2 * 0.8 a_max |e|)` (the speed from which
    /// the joint can still stop within `e`) and `v_d` by the speed limit: for small errors (below
    /// `1.6 a_max (2 zeta / wn)^2`, 3.5 mrad for the base joints) the servo is the linear
    /// second-order system; a large step is reached with an overshoot of about 0.1 % (the velocity
    /// loop trails the curve) instead of the limit cycle a saturated PD would ride.
    fn integrate(&mut self, dt: f64) {
        let n = (dt / MAX_SUBSTEP_S).ceil().max(1.0) as usize;
        let h = dt / n as f64;
        let kp = self.wn / (2.0 * self.zeta);
        let kv = 2.0 * self.zeta * self.wn;
        self.at_stop = 0;
        for _ in 0..n {
            for i in 0..N_JOINTS {
                let amax = self.robot.max_acceleration[i];
                let vmax = self.robot.max_velocity[i];
                let e = self.q_ref[i] - self.q[i];
                let cap = (2.0 * BRAKING_MARGIN * amax * e.abs()).sqrt();
                let v_d = (self.qdot_ref[i] + (kp * e).clamp(-cap, cap)).clamp(-vmax, vmax);
                let a = (kv * (v_d - self.qdot[i])).clamp(-amax, amax);
                let mut v = (self.qdot[i] + a * h).clamp(-vmax, vmax);
                let mut x = self.q[i] + v * h;
                let (lo, hi) = (self.robot.lower[i], self.robot.upper[i]);
                if x <= lo {
                    x = lo;
                    v = v.max(0.0);
                } else if x >= hi {
                    x = hi;
                    v = v.min(0.0);
                }
                self.q[i] = x;
                self.qdot[i] = v;
            }
        }
        for i in 0..N_JOINTS {
            if self.q[i] <= self.robot.lower[i] || self.q[i] >= self.robot.upper[i] {
                self.at_stop |= 1 << i;
            }
        }
    }

    fn quantise(&self, q: &Vec5) -> Vec5 {
        match self.encoder_res {
            Some(r) => q.map(|x| (x / r).round() * r),
            None => *q,
        }
    }

    fn activate_faults(&mut self) {
        let t = self.time_ns;
        let mut i = 0;
        while i < self.pending.len() {
            let at = (self.pending[i].at_s.max(0.0) * 1e9).round() as u64;
            if at > t {
                i += 1;
                continue;
            }
            let f = self.pending.swap_remove(i);
            // counted from this tick: `ticks` messages are affected
            let until = if f.ticks == 0 {
                FOREVER
            } else {
                t.saturating_add(f.ticks.saturating_mul(self.tick_ns()))
            };
            match f.kind {
                FaultKind::FreezeCamera => self.frozen_until = Some(until),
                FaultKind::DropFeatures => self.dropped_until = Some(until),
                FaultKind::NanFeatures => self.nan_until = Some(until),
                FaultKind::UnplannedBox => {
                    if let Some(o) = f.obstacle {
                        let mut obs = self.scene.obstacles.clone();
                        obs.push(o);
                        self.scene = Scene::new(obs, self.scene.floor_z);
                        self.box_added = true;
                    }
                }
                FaultKind::Unknown => {}
            }
        }
    }

    /// Nominal tick for fault durations (1 ms).
    fn tick_ns(&self) -> u64 {
        ipc_schema::TICK_NS
    }

    fn run_camera(&mut self) {
        let t = self.time_ns;
        let frozen = self.frozen_until.is_some_and(|u| t < u);
        if frozen {
            return;
        }
        // capture: at most one frame per tick, the latest one due
        let due = self.next_frame.saturating_mul(self.period_ns);
        if t >= due {
            let k = t / self.period_ns;
            let frame = self.capture(self.next_frame, t);
            let deliver_at = (k + u64::from(self.latency_frames)) * self.period_ns;
            self.in_flight.push_back((deliver_at, frame));
            self.next_frame += 1;
            // skip frames that fell between two ticks (camera faster than the tick)
            self.next_frame = self.next_frame.max(k + 1);
            self.counters.frames += 1;
        }
        while let Some((at, _)) = self.in_flight.front() {
            if *at > t {
                break;
            }
            let (_, f) = self.in_flight.pop_front().expect("front exists");
            self.delivered = f;
        }
    }

    /// Renders the target at the current pose.
    fn capture(&mut self, frame: u64, capture_ns: u64) -> Frame {
        let b_t_c = self.robot.fk(&self.q);
        let c_t_b = b_t_c.inverse();
        let eye = Point3::from(b_t_c.translation.vector);
        let mut out = Frame {
            frame,
            capture_ns,
            n: self.corners.len(),
            features: [Feature::default(); MAX_FEATURES],
            truth: [TrueFeature::default(); MAX_FEATURES],
        };
        for (j, corner) in self.corners.iter().enumerate() {
            // two draws per feature and frame, whatever its state, so the noise of one feature
            // does not depend on what happened to the others
            let (nu, nv) = if self.noise_px > 0.0 {
                let a: f64 = StandardNormal.sample(&mut self.rng);
                let b: f64 = StandardNormal.sample(&mut self.rng);
                (a * self.noise_px, b * self.noise_px)
            } else {
                (0.0, 0.0)
            };
            let pc = c_t_b * corner;
            out.truth[j].depth = pc.z;
            let f = &mut out.features[j];
            match self.camera.project(&pc) {
                None => f.state = FeatureState::Behind.as_u32(),
                Some((px, _)) => {
                    out.truth[j].u = px.x;
                    out.truth[j].v = px.y;
                    if !self.camera.in_image(&px, 0.0) {
                        f.state = FeatureState::Outside.as_u32();
                        (f.u, f.v) = (px.x, px.y);
                    } else if self.scene.occluder(&eye, corner).is_some() {
                        f.state = FeatureState::Occluded.as_u32();
                        (f.u, f.v) = (px.x, px.y);
                    } else {
                        f.state = FeatureState::Visible.as_u32();
                        (f.u, f.v) = (px.x + nu, px.y + nv);
                    }
                }
            }
        }
        out
    }
}

/// Wire codes of a contact: `(link, obstacle)` for [`ipc_schema::PlantStatus`]: link = index of
/// `robot.links`, 100 the base column, 101 the camera; obstacle = index, -2 the floor, -3 the
/// arm itself; -1 = none.
pub fn contact_codes(c: Option<&Contact>) -> (i32, i32) {
    let body = |b: &Body| match b {
        Body::Link(i) => *i as i32,
        Body::Base => 100,
        Body::Camera => 101,
    };
    match c {
        None => (-1, -1),
        Some(Contact::Obstacle { body: b, obstacle }) => (body(b), *obstacle as i32),
        Some(Contact::Floor { body: b }) => (body(b), -2),
        Some(Contact::SelfCollision { a, .. }) => (body(a), -3),
    }
}
