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
//! [`crate::kinematics`]; both add `impl Controller` blocks. The data they share (inputs,
//! outputs, configuration, state) is in [`crate::types`], which imports none of the stages, so
//! the modules form no cycle.

use crate::guard::{Guard, Motion, Violation};
use crate::law::{image_demand, LawDemand};
use crate::reference::RunReference;
use model::camera::{interaction_matrix_rho, pinv};
use model::scenario::Law;
use model::{Robot, Twist, Vec5};
use nalgebra::Point2;

pub use crate::kinematics::{damped_pinv, JointStep, DAMPING_BAND_PX_PER_RAD, DAMPING_PX_PER_RAD};
pub use crate::law::estimate_depths;

pub use crate::types::*;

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
    /// May a run start on these inputs? A tracking run (not classical, not regulation-only)
    /// starts only if every feature of the reference is visible and within
    /// `[control] start_tolerance_px` of the reference's start image `s*(0)`: a reference
    /// planned from another pose (a daemon restarted mid-path, a stale file) would be tracked
    /// from the wrong place. Not in the thesis. Returns the largest distance (px), `None` when
    /// nothing is checked.
    pub fn check_start(&self, inp: &Inputs) -> Result<Option<f64>, StartRefusal> {
        let Some(sp) = self.reference.spline.as_ref() else {
            return Ok(None);
        };
        if self.cfg.control.law == Law::Classical {
            return Ok(None);
        }
        let n = self.reference.n;
        let f = inp.features.as_ref().ok_or(StartRefusal::NoImage)?;
        let s0 = sp.value(0.0);
        let mut worst = 0.0f64;
        for j in 0..n {
            if j >= f.n || f.state[j] != FeatState::Visible {
                return Err(StartRefusal::NotVisible { feature: j });
            }
            let d = (f.px[j][0] - s0[2 * j]).hypot(f.px[j][1] - s0[2 * j + 1]);
            if !d.is_finite() {
                return Err(StartRefusal::NotVisible { feature: j });
            }
            let tolerance_px = self.cfg.control.start_tolerance_px;
            if d > tolerance_px {
                return Err(StartRefusal::FarFromStart {
                    feature: j,
                    distance_px: d,
                    tolerance_px,
                });
            }
            worst = worst.max(d);
        }
        Ok(Some(worst))
    }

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
            qdot_ff: Vec5::zeros(),
            e_filtered: None,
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
        st.qdot_ff = Vec5::zeros();
        st.e_filtered = None;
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
        let e = self.filter_error(st, &out.e, dt);
        let sdot = image_demand(&e[..n2], &out.s_star_dot[..n2], gain);
        // zero unless tracking: `reference_at` sets ds*/dt only while s*(t) runs
        let feed_forward = nalgebra::DVector::from_column_slice(&out.s_star_dot[..n2]);
        let q0 = self.anti_windup(&m.q_meas, st);
        let s_star = &out.s_star[..n2];
        let interaction =
            self.compute_interaction_matrix(law, s_star, &rho, m.frame, st, &mut out.limited);
        let demand = LawDemand {
            law,
            sdot,
            feed_forward,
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
        if let Err(f) = self.limit_step(&q0, &step, st, dt, &mut out) {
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
        st.qdot_ff = Vec5::zeros();
        st.e_filtered = None;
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
        step: &JointStep,
        st: &mut State,
        dt: f64,
        out: &mut Outputs,
    ) -> Result<(), Fault> {
        let r = &self.robot;
        if dt <= 0.0 {
            return Ok(()); // nothing to integrate: repeat the last command
        }
        let mut qdot = (step.q - q0) / dt;
        let mut ff = step.qdot_feed_forward;
        if qdot.iter().chain(ff.iter()).any(|v| !v.is_finite()) {
            // a failed SVD gives a NaN pseudo-inverse (`model::linalg`), and so a NaN rate
            return Err(Fault::Numerical);
        }
        // Speed (never exceeded): scale uniformly, the feed-forward's share with it.
        let to_speed = |qdot: &mut Vec5, ff: &mut Vec5, flags: &mut u8| {
            let sv = qdot.component_div(&r.max_velocity).amax();
            if sv > 1.0 {
                *qdot /= sv;
                *ff /= sv;
                *flags |= limited::VELOCITY;
            }
        };
        to_speed(&mut qdot, &mut ff, &mut out.limited);
        // Acceleration: limit the change of the commanded velocity, the feed-forward's first.
        let budget = r.max_acceleration * (self.cfg.accel_share * dt);
        let d_ff = ff - st.qdot_ff;
        let d_fb = (qdot - ff) - (st.qdot_cmd - st.qdot_ff);
        if let Some(share) = feedback_share(&d_ff, &d_fb, &budget) {
            qdot = st.qdot_cmd + d_ff + d_fb * share;
            ff = st.qdot_ff + d_ff;
            if share < 1.0 {
                out.limited |= limited::ACCELERATION;
            }
        } else {
            // the feed-forward alone needs more than the budget: scale the whole change
            let sa = (d_ff + d_fb).component_div(&budget).amax();
            qdot = st.qdot_cmd + (d_ff + d_fb) / sa;
            ff = st.qdot_ff + d_ff / sa;
            out.limited |= limited::ACCELERATION;
        }
        // Speed again: the feed-forward's change with a share of the feedback's may pass it.
        to_speed(&mut qdot, &mut ff, &mut out.limited);
        let q = q0 + qdot * dt;
        if !r.within_limits(&q) {
            return Err(Fault::JointLimit);
        }
        st.q_cmd = q;
        st.qdot_cmd = qdot;
        st.qdot_ff = ff;
        Ok(())
    }
}

/// The acceleration limits' share of the feedback (not in the thesis): the largest `s` in
/// `[0, 1]` with `|d_ff_i + s d_fb_i| <= budget_i` on every joint, or `None` when the
/// feed-forward's change `d_ff` alone passes the budget. The planned `ds*/dt` fits the limits
/// (planned at half of them), so under pixel noise the feedback's noise-driven demand gets what
/// is left instead of starving the feed-forward; scaling the whole change uniformly made
/// thesis-occlusion at 1 px of noise lag its reference by 15 px.
fn feedback_share(d_ff: &Vec5, d_fb: &Vec5, budget: &Vec5) -> Option<f64> {
    let mut share: f64 = 1.0;
    for i in 0..5 {
        if d_ff[i].abs() > budget[i] {
            return None;
        }
        // the side `d_fb` pushes to: room up to `budget - d_ff` above, `budget + d_ff` below
        let toward = if d_fb[i] >= 0.0 {
            budget[i] - d_ff[i]
        } else {
            budget[i] + d_ff[i]
        };
        if d_fb[i].abs() > toward {
            share = share.min(toward / d_fb[i].abs());
        }
    }
    Some(share)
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_feed_forward_passes_whole_and_the_feedback_takes_what_the_budget_leaves() {
        let budget = Vec5::repeat(1.0);
        let d_ff = Vec5::new(0.5, -0.5, 0.0, 0.0, 0.0);
        // joint 0 has 0.5 of room above, joint 1 1.5 below it: the feedback fits at a quarter
        let d_fb = Vec5::new(2.0, -1.0, 0.0, 0.0, 0.0);
        let share = feedback_share(&d_ff, &d_fb, &budget).unwrap();
        assert!((share - 0.25).abs() < 1e-12, "{share}");
        let change = d_ff + d_fb * share;
        assert!(change
            .iter()
            .zip(&budget)
            .all(|(c, b)| c.abs() <= b + 1e-12));
        // a change inside the budget passes whole
        assert_eq!(feedback_share(&d_ff, &(d_fb * 0.1), &budget), Some(1.0));
    }

    #[test]
    fn a_feed_forward_change_beyond_the_budget_has_no_feedback_share() {
        let budget = Vec5::repeat(1.0);
        let d_ff = Vec5::new(0.0, 0.0, 1.5, 0.0, 0.0);
        assert_eq!(feedback_share(&d_ff, &Vec5::zeros(), &budget), None);
    }
}
