//! The kinematics of a cycle: how the law's image-space demand `-kappa e + ds*/dt` becomes a
//! joint step (see the [`crate::controller`] docs, "Kinematics"): strong kinematic control
//! (Eq. 2.32), resolved rate (Eq. 2.31), joint-space IBVS (also the terminal regulation), and the
//! damped least-squares inverse of the image-joint Jacobian `I J` they use in tracking.
//!
//! Every twist here is a camera-frame twist `[v; w]` (m/s, rad/s); `J` is the 6x5 camera-frame
//! Jacobian ([`model::Robot::jacobian_camera`]).

use crate::law::LawDemand;
use crate::types::{limited, Controller, Fault, LawUsed, Projection};
use model::camera::pinv;
use model::scenario::Kinematics;
use model::{se3, Twist, Vec5};
use nalgebra::{DMatrix, DVector};

/// One cycle's joint step, before the speed, acceleration and position limits
/// (`Controller::limit_step`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointStep {
    /// The joint position to step to from the integration start `q0` (rad).
    pub q: Vec5,
    /// The camera twist `[v; w]` the step makes, in the camera frame (m/s, rad/s): the twist
    /// integrated (strong; scaled to the speed limits), the law's twist (resolved rate) or
    /// `J qdot` (joint space).
    pub twist: Twist,
    /// The part of the law's twist `r_dot` the step does not realise, in the camera frame
    /// (m/s, rad/s): `r_dot - log(T^-1 FK(q))/dt` (strong), `r_dot - J qdot` (resolved rate),
    /// `I^+ demand - J qdot` (joint space).
    pub twist_unrealised: Twist,
    /// The first-order joint rates of the feed-forward `ds*/dt` alone (rad/s), through the same
    /// inverse as the step: the limits give it priority over the feedback
    /// (`Controller::limit_step`).
    pub qdot_feed_forward: Vec5,
}

pub use crate::types::{DAMPING_BAND_PX_PER_RAD, DAMPING_PX_PER_RAD};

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
    // a failed SVD (non-finite input, no convergence) gives NaN: the command check faults
    let Ok(svd) = model::linalg::svd(m.clone(), true, true) else {
        return model::linalg::nan_matrix(m.ncols(), m.nrows());
    };
    let (Some(u), Some(vt)) = (svd.u, svd.v_t) else {
        return model::linalg::nan_matrix(m.ncols(), m.nrows());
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

/// Elbow angle (rad) under which strong control steps in joint space rather than through IK
/// (see `Controller::strong`).
const ELBOW_MARGIN_RAD: f64 = 0.05;

impl Controller {
    /// The kinematics (Eq. 2.32, Eq. 2.31 or joint space): the joint step from `q0` (the
    /// anti-windup start, moving at `qdot0`, the last command) over `dt` that makes the law's
    /// demand `d`. The terminal regulation is joint-space IBVS with `I*` whatever the
    /// configured kinematics. Sets [`limited::VELOCITY`] in `flags` when
    /// strong control scales its twist to the speed limits.
    pub(crate) fn compute_control_law(
        &self,
        d: &LawDemand<'_>,
        q0: &Vec5,
        qdot0: &Vec5,
        dt: f64,
        flags: &mut u8,
    ) -> Result<JointStep, Fault> {
        let cfg = &self.cfg;
        match (d.law, cfg.control.kinematics) {
            (LawUsed::Terminal, _) => self.joint_space(q0, d, dt, cfg.terminal_damping_px_per_rad),
            (law, Kinematics::JointSpace) => {
                let mu = if law == LawUsed::Tracking {
                    cfg.damping_px_per_rad
                } else {
                    0.0
                };
                self.joint_space(q0, d, dt, mu)
            }
            (_, kin) => {
                // Eq. 3.29 / 2.24: r_dot = I^+ (-kappa e + ds*/dt).
                let tw = &*d.interaction.l_pinv * &d.sdot;
                finite(tw.as_slice())?;
                let wanted = Twist::from_column_slice(tw.as_slice());
                if kin == Kinematics::Strong {
                    self.strong_control(d, q0, qdot0, &wanted, dt, flags)
                } else {
                    let ff = &*d.interaction.l_pinv * &d.feed_forward;
                    self.resolved_rate(q0, &wanted, &Twist::from_column_slice(ff.as_slice()), dt)
                }
            }
        }
    }

    /// Strong kinematic control (Eq. 2.32) of the law's twist `wanted` (`I^+ demand`): the twist
    /// to integrate (`wanted` itself with the Euclidean projection, the realisable `J (I J)^+
    /// demand` with the image one) and its first-order joint rates, scaled to the speed limits,
    /// then [`Controller::strong`].
    fn strong_control(
        &self,
        d: &LawDemand<'_>,
        q0: &Vec5,
        qdot0: &Vec5,
        wanted: &Twist,
        dt: f64,
        flags: &mut u8,
    ) -> Result<JointStep, Fault> {
        let cfg = &self.cfg;
        let j = self.robot.jacobian_camera(q0);
        let jd = DMatrix::from_column_slice(6, 5, j.as_slice());
        // The joint rates of the twist (first order): exact for the image
        // projection, J^+ of the twist for the literal one.
        // The joint rates of image-space velocities (px/s).
        let inverse = match cfg.strong_projection {
            Projection::Euclidean => pinv(&jd, cfg.pinv_threshold) * &*d.interaction.l_pinv,
            // The realisable twist that best makes the demanded image
            // motion: J (I J)^+ (-kappa e + ds*/dt).
            // Eq. 3.29 with a damped (I J)^+: the planned s*(t) under a
            // calibration error may need the camera beyond reach (the
            // stretched elbow), see `damped_pinv`. Classical IBVS (Eq. 2.24)
            // keeps the thesis's plain pseudo-inverse.
            Projection::Image if d.law == LawUsed::Tracking => damped_pinv(
                &(&*d.interaction.l * &jd),
                cfg.damping_px_per_rad,
                cfg.damping_band_px_per_rad,
            ),
            Projection::Image => pinv(&(&*d.interaction.l * &jd), cfg.pinv_threshold),
        };
        let qd = &inverse * &d.sdot;
        let qd_ff = &inverse * &d.feed_forward;
        finite(qd.as_slice())?;
        finite(qd_ff.as_slice())?;
        let qd = Vec5::from_column_slice(qd.as_slice());
        let mut twist = match cfg.strong_projection {
            Projection::Euclidean => *wanted,
            Projection::Image => j * qd,
        };
        // Scale the twist to the speed limits before integrating, so IK
        // never has to jump (the step is limited again after IK).
        let sv = qd.component_div(&self.robot.max_velocity).amax();
        if sv > 1.0 {
            twist /= sv;
            *flags |= limited::VELOCITY;
        }
        let qd_step = qd / sv.max(1.0); // the joint rates of `twist`
        let first_order = (cfg.strong_projection == Projection::Image).then_some(qd_step);
        let mut step = self.strong(q0, qdot0, &twist, wanted, dt, first_order)?;
        step.qdot_feed_forward = Vec5::from_column_slice(qd_ff.as_slice()) / sv.max(1.0);
        Ok(step)
    }

    /// Strong kinematic control (Eq. 2.32): integrate `twist` on SE(3) from `FK(q0)`, then IK.
    /// The unrealised twist is reported against the law's twist `wanted`; `qd`, the first-order
    /// joint rates of `twist`, enables the joint-space step near the stretched elbow.
    fn strong(
        &self,
        q0: &Vec5,
        qdot0: &Vec5,
        twist: &Twist,
        wanted: &Twist,
        dt: f64,
        qd: Option<Vec5>,
    ) -> Result<JointStep, Fault> {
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
        Ok(JointStep {
            q: ik_q,
            twist: *twist,
            twist_unrealised: wanted - realised,
            qdot_feed_forward: Vec5::zeros(),
        })
    }

    /// Resolved-rate control (Eq. 2.31): `qdot = J^+ r_dot`.
    /// `ff` is the feed-forward's part of `twist`.
    fn resolved_rate(
        &self,
        q0: &Vec5,
        twist: &Twist,
        ff: &Twist,
        dt: f64,
    ) -> Result<JointStep, Fault> {
        let j = self.robot.jacobian_camera(q0);
        let jd = DMatrix::from_column_slice(6, 5, j.as_slice());
        let jp = pinv(&jd, self.cfg.pinv_threshold);
        let qd = &jp * DVector::from_column_slice(twist.as_slice());
        let qd_ff = &jp * DVector::from_column_slice(ff.as_slice());
        let qdot = Vec5::from_column_slice(qd.as_slice());
        let realised = j * qdot;
        Ok(JointStep {
            q: q0 + qdot * dt,
            twist: *twist,
            twist_unrealised: twist - realised,
            qdot_feed_forward: Vec5::from_column_slice(qd_ff.as_slice()),
        })
    }

    /// Joint-space IBVS: `qdot = (I J)^+ demand`, damped ([`damped_pinv`]) when `mu > 0`.
    fn joint_space(
        &self,
        q0: &Vec5,
        d: &LawDemand<'_>,
        dt: f64,
        mu: f64,
    ) -> Result<JointStep, Fault> {
        let l = &*d.interaction.l;
        let j = self.robot.jacobian_camera(q0);
        let jd = DMatrix::from_column_slice(6, 5, j.as_slice());
        let lj = l * &jd;
        let inverse = if mu > 0.0 {
            damped_pinv(&lj, mu, self.cfg.damping_band_px_per_rad)
        } else {
            pinv(&lj, self.cfg.pinv_threshold)
        };
        let qd = &inverse * &d.sdot;
        let qd_ff = &inverse * &d.feed_forward;
        let qdot = Vec5::from_column_slice(qd.as_slice());
        let twist = j * qdot;
        let wanted = pinv(l, self.cfg.pinv_threshold) * &d.sdot;
        let wanted = Twist::from_column_slice(wanted.as_slice());
        Ok(JointStep {
            q: q0 + qdot * dt,
            twist,
            twist_unrealised: wanted - twist,
            qdot_feed_forward: Vec5::from_column_slice(qd_ff.as_slice()),
        })
    }
}

/// A stage's output must be finite: a failed SVD gives a NaN pseudo-inverse
/// ([`model::linalg::nan_matrix`]), and so a NaN twist or rate, which IK must not see.
fn finite(v: &[f64]) -> Result<(), Fault> {
    if v.iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(Fault::Numerical)
    }
}
