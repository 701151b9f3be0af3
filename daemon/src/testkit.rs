//! Test support: an ideal plant, a test reference, and the in-process closed loop.
//!
//! - [`IdealPlant`]: the joints as second-order position servos with velocity feed-forward
//!   (`qdd = wn^2 (q_cmd - q) + 2 zeta wn (qd_cmd - qd)`, speed and acceleration limits, hard
//!   stops), a noise-free camera at 1 kHz without latency, no obstacles. It exists so the
//!   controller can be tested before and apart from `sim-plant`; its servo equals the plant's
//!   documented default model.
//! - [`joint_line_reference`]: a planned-like reference without the planner: the straight line in
//!   joint space from `q_init` to `q_goal`, time-scaled to the planner's speed limits with a
//!   smoothstep, its **true** images and depth ratios splined (C2, clamped ends). It checks every
//!   sample against the field of view.
//! - [`run_closed_loop`]: the lockstep loop `plant.observe -> controller.update -> plant.apply`.

#[cfg(feature = "sim")]
mod sim_plant;
#[cfg(feature = "sim")]
pub use sim_plant::SimPlant;

use crate::controller::{
    CmdMode, Command, Controller, FeatState, FeatureFrame, Inputs, JointInput, Mode, PlantInput,
    State, MAX_FEATURES,
};
use crate::record::CycleRecord;
use model::reference::{Sample, REFERENCE_VERSION};
use model::spline::{CubicSpline, EndCondition};
use model::{Reference, Scenario, Vec5};
use nalgebra::Point2;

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

/// The ideal plant (see the module docs).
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

/// The straight joint-space line from `q_init` to `q_goal` as a reference (see the module docs),
/// with the scenario's estimated intrinsics and d*. `Err` names the first sample whose image
/// Moves `q_goal` to the IK branch of the same camera pose nearest `q_init` (the branch the
/// planner picks), so a test reference does not cross the stretched-elbow singularity. The
/// desired image is unchanged.
pub fn goal_on_start_branch(sc: &mut Scenario) {
    sc.q_goal = sc
        .robot
        .ik_nearest(&sc.robot.fk(&sc.q_goal), &sc.q_init)
        .expect("the goal pose is reachable")
        .q;
}

/// leaves the field of view by `margin_px`.
pub fn joint_line_reference(sc: &Scenario, margin_px: f64) -> Result<Reference, String> {
    joint_path_reference(sc, &[sc.q_init, sc.q_goal], margin_px)
}

/// As [`joint_line_reference`], through the given joint-space via points (straight segments).
pub fn joint_path_reference(
    sc: &Scenario,
    via: &[Vec5],
    margin_px: f64,
) -> Result<Reference, String> {
    if via.len() < 2 {
        return Err("need at least two via points".into());
    }
    // Dense geometric samples along the polyline, by arc length in joint space.
    let seg_len: Vec<f64> = via.windows(2).map(|w| (w[1] - w[0]).norm()).collect();
    let total: f64 = seg_len.iter().sum();
    let m = 2000usize;
    let q_of = |s: f64| -> Vec5 {
        let mut d = s * total;
        for (i, l) in seg_len.iter().enumerate() {
            if d <= *l || i == seg_len.len() - 1 {
                let a = if *l > 0.0 {
                    (d / l).clamp(0.0, 1.0)
                } else {
                    0.0
                };
                return via[i] + (via[i + 1] - via[i]) * a;
            }
            d -= l;
        }
        via[via.len() - 1]
    };
    // Peak geometric rates |dp/ds|, |dtheta/ds|.
    let mut max_dp: f64 = 0.0;
    let mut max_dr: f64 = 0.0;
    for i in 0..m {
        let (s0, s1) = (i as f64 / m as f64, (i + 1) as f64 / m as f64);
        let (a, b) = (sc.robot.fk(&q_of(s0)), sc.robot.fk(&q_of(s1)));
        let (dp, dr) = model::se3::pose_residual(&a, &b);
        max_dp = max_dp.max(dp * m as f64);
        max_dr = max_dr.max(dr * m as f64);
    }
    // Smoothstep s(tau) = 3 tau^2 - 2 tau^3 has peak ds/dtau = 1.5.
    let vmax = sc.planner.max_speed_m_s;
    let wmax = sc.planner.max_rot_speed_deg_s.to_radians();
    let duration = (1.5 * (max_dp / vmax).max(max_dr / wmax)).max(0.5);
    let d_star_true = sc.true_d_star();
    let image = |q: &Vec5| -> Result<(Vec<[f64; 2]>, Vec<f64>), String> {
        let mut s = Vec::new();
        let mut rho = Vec::new();
        for (px, z) in sc.true_image(q) {
            let p = px.ok_or("a corner is behind the camera")?;
            if !sc.camera.in_image(&p, margin_px) {
                return Err(format!(
                    "a corner leaves the image at ({:.1}, {:.1})",
                    p.x, p.y
                ));
            }
            s.push([p.x, p.y]);
            rho.push(z / d_star_true);
        }
        Ok((s, rho))
    };
    let knot_dt = 0.02;
    let k = ((duration / knot_dt).ceil() as usize).max(2);
    let mut t = Vec::with_capacity(k + 1);
    let mut vals = Vec::with_capacity(k + 1);
    let mut samples = Vec::new();
    let smooth = |tau: f64| tau * tau * (3.0 - 2.0 * tau);
    for i in 0..=k {
        let ti = duration * i as f64 / k as f64;
        let q = q_of(smooth(ti / duration));
        let (s, rho) = image(&q).map_err(|e| format!("t = {ti:.3} s: {e}"))?;
        t.push(ti);
        let mut v: Vec<f64> = s.iter().flatten().copied().collect();
        v.extend(&rho);
        vals.push(v);
    }
    let spline =
        CubicSpline::interpolate(&t, &vals, EndCondition::Clamped).map_err(|e| e.to_string())?;
    let ns = (duration / 0.005).ceil() as usize;
    for i in 0..=ns {
        let ti = duration * i as f64 / ns as f64;
        let q = q_of(smooth(ti / duration));
        let (s, rho) = image(&q).map_err(|e| format!("t = {ti:.3} s: {e}"))?;
        samples.push(Sample {
            t_s: ti,
            q_rad: [q[0], q[1], q[2], q[3], q[4]],
            s_px: s,
            rho,
        });
    }
    let k_hat = sc.estimated_intrinsics;
    let (s0, _) = image(&sc.q_init)?;
    let (s1, rho1) = image(&sc.q_goal)?;
    let mut r = Reference {
        version: REFERENCE_VERSION,
        scenario: sc.name.clone(),
        estimated_intrinsics: [k_hat.fx, k_hat.fy, k_hat.cx, k_hat.cy],
        d_star_m: sc.estimated_d_star(),
        s_init_px: s0,
        s_desired_px: s1,
        rho_desired: rho1,
        regulation_only: false,
        duration_s: duration,
        segments: Vec::new(),
        samples,
        goal_blend_px: 0.0,
    };
    r.set_spline(&spline);
    r.validate().map_err(|e| e.to_string())?;
    Ok(r)
}

/// A regulation-only reference to the image at `q_goal` (classical IBVS).
pub fn regulation_reference(sc: &Scenario, q_goal: &Vec5) -> Result<Reference, String> {
    let d_true = {
        let mut s2 = sc.clone();
        s2.q_goal = *q_goal;
        s2.true_d_star()
    };
    let img = |q: &Vec5| -> Result<(Vec<[f64; 2]>, Vec<f64>), String> {
        let mut s = Vec::new();
        let mut rho = Vec::new();
        for (px, z) in sc.true_image(q) {
            let p = px.ok_or("a corner is behind the camera")?;
            s.push([p.x, p.y]);
            rho.push(z / d_true);
        }
        Ok((s, rho))
    };
    let (s0, _) = img(&sc.q_init)?;
    let (s1, rho1) = img(q_goal)?;
    let d_hat = d_true * (1.0 + sc.d_star_error);
    Ok(Reference::regulation_only(
        &sc.name,
        &sc.estimated_intrinsics,
        d_hat,
        s0,
        s1,
        rho1,
    ))
}

/// How a closed-loop run ended.
#[derive(Debug, Clone, PartialEq)]
pub struct RunSummary {
    /// Final mode.
    pub mode: Mode,
    /// Cycles run.
    pub cycles: u64,
    /// Largest tracking error while tracking (px).
    pub max_tracking_error_px: f64,
    /// Largest error overall (px).
    pub max_error_px: f64,
    /// Final error (px).
    pub final_error_px: f64,
    /// Smallest distance of a visible feature to the image border over the run (px).
    pub min_fov_margin_px: f64,
    /// Run time at convergence (s).
    pub converged_at_s: Option<f64>,
    /// Final true joints.
    pub q_final: Vec5,
}

/// Runs the lockstep loop until `Converged` has held for `settle` cycles, a latched fault, or
/// `max_cycles`. Returns the summary and, when `keep_records`, every cycle's record.
pub fn run_closed_loop<P: PlantModel>(
    ctrl: &Controller,
    plant: &mut P,
    max_cycles: u64,
    settle: u64,
    keep_records: bool,
) -> (RunSummary, Vec<CycleRecord>) {
    let first = plant.observe();
    let q0 = first.joints.map(|j| j.q).unwrap_or([0.0; 5]);
    let mut st: State = ctrl.start(q0);
    let mut recs = Vec::new();
    let mut sum = RunSummary {
        mode: st.mode,
        cycles: 0,
        max_tracking_error_px: 0.0,
        max_error_px: 0.0,
        final_error_px: f64::NAN,
        min_fov_margin_px: f64::INFINITY,
        converged_at_s: None,
        q_final: plant.q_true(),
    };
    let mut inp = first;
    let mut converged_for = 0;
    let mut last = crate::controller::Outputs::default().command;
    for cycle in 0..max_cycles {
        if cycle > 0 {
            if plant.controller_stalled() {
                plant.apply(&last);
                continue;
            }
            inp = plant.observe();
        }
        if let Some(f) = &inp.features {
            for j in 0..f.n {
                if f.state[j] == FeatState::Visible {
                    let p = Point2::new(f.px[j][0], f.px[j][1]);
                    sum.min_fov_margin_px = sum.min_fov_margin_px.min(ctrl.border_margin(&p));
                } else {
                    sum.min_fov_margin_px = sum.min_fov_margin_px.min(-1.0);
                }
            }
        }
        let out = ctrl.update(&inp, &mut st);
        if keep_records {
            recs.push(CycleRecord::new(cycle, &inp, &out, None));
        }
        if out.max_error_px.is_finite() {
            sum.final_error_px = out.max_error_px;
            sum.max_error_px = sum.max_error_px.max(out.max_error_px);
            if out.law == crate::controller::LawUsed::Tracking {
                sum.max_tracking_error_px = sum.max_tracking_error_px.max(out.max_error_px);
            }
        }
        plant.apply(&out.command);
        last = out.command;
        sum.cycles = cycle + 1;
        sum.mode = st.mode;
        if st.mode == Mode::Converged {
            converged_for += 1;
            if converged_for >= settle {
                break;
            }
        }
        if st.mode == Mode::Fault && !st.fault.is_some_and(|f| f.recoverable()) {
            break;
        }
    }
    sum.converged_at_s = st.converged_at_s;
    sum.q_final = plant.q_true();
    (sum, recs)
}
