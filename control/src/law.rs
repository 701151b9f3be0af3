//! The image side of a cycle (see the [`crate::controller`] docs, "Laws"): the reference clock
//! and the reference `s*(t)` at the features' capture time (Eq. 3.30), the error `e = s - s*`
//! (Eq. 2.17) and convergence, the choice of law (tracking, Eq. 3.29; classical, Eq. 2.24;
//! terminal regulation), the image-space demand `-kappa e + ds*/dt`, and the interaction matrix
//! `I` and its pseudo-inverse `I^+` the law maps it with (Eq. 3.25-3.27 at `s*(t)`; the desired,
//! current or mean matrix of Sec. 2.2.1, the current depths from the homography, Eq. 3.3).

use crate::types::{
    limited, Controller, FeatureFrame, LawUsed, Mode, Outputs, State, MAX_FEATURES, RESUME_RAMP_S,
};
use model::camera::{interaction_matrix, interaction_matrix_rho, pinv};
use model::homography;
use model::scenario::{Interaction, Law};
use model::Vec5;
use nalgebra::{DMatrix, DVector, Point2, Vector3};
use std::borrow::Cow;

/// The interaction matrix a law maps the image demand with, and its pseudo-inverse.
#[derive(Debug, Clone)]
pub(crate) struct InteractionMatrix<'a> {
    /// `I` (2n x 6; px/s per m/s and rad/s of the camera twist `[v; w]`); borrowed when it is
    /// the desired one.
    pub l: Cow<'a, DMatrix<f64>>,
    /// `I^+` (6 x 2n); the mean of the two pseudo-inverses for the mean interaction.
    pub l_pinv: Cow<'a, DMatrix<f64>>,
}

/// What the law asks of the kinematics this cycle.
#[derive(Debug, Clone)]
pub(crate) struct LawDemand<'a> {
    /// The law.
    pub law: LawUsed,
    /// Image-space velocity demand `-kappa e + ds*/dt` (px/s), `2n`.
    pub sdot: DVector<f64>,
    /// Its feed-forward `ds*/dt` alone (px/s), `2n`: zero for Eq. 2.24 and the terminal
    /// regulation.
    pub feed_forward: DVector<f64>,
    /// `I` and `I^+` of the law (`I*` for the terminal regulation).
    pub interaction: InteractionMatrix<'a>,
}

/// The image-space velocity demand of Eq. 3.29, `-kappa e + ds*/dt` (px/s), from the error and
/// the feed-forward (zero for Eq. 2.24 and the terminal regulation).
pub(crate) fn image_demand(e: &[f64], s_star_dot: &[f64], gain: f64) -> DVector<f64> {
    let e = DVector::from_column_slice(e);
    let sdot = DVector::from_column_slice(s_star_dot);
    &sdot - &e * gain
}

impl Controller {
    /// Advances the reference clock by the integrated `dt` at its rate, which ramps back to 1
    /// over [`RESUME_RAMP_S`] after a resume (not in the thesis); a resumed cycle does not
    /// advance it (its rate is set by [`Controller::reference_at`]). True while `s*(t)` is
    /// tracked; past its end the run switches to `Regulating`.
    pub(crate) fn advance_reference_clock(&self, st: &mut State, dt: f64, resumed: bool) -> bool {
        let rate = st.ref_rate;
        if st.mode == Mode::Tracking && !resumed {
            st.ref_rate = (st.ref_rate + dt / RESUME_RAMP_S).min(1.0);
            // the integrated (capped) dt: a stalled daemon delays the path instead of leaving
            // the arm behind it
            st.t_ref_s += dt * 0.5 * (rate + st.ref_rate);
        }
        let tracking = st.mode == Mode::Tracking && st.t_ref_s < self.reference.duration_s;
        if st.mode == Mode::Tracking && !tracking {
            st.mode = Mode::Regulating;
        }
        tracking
    }

    /// The reference of this cycle (Eq. 3.30), into `out.s_star` and `out.s_star_dot`: while
    /// tracking, `s*` and `Psi` at the features' capture time `t_ref - age * rate` (`age` =
    /// `out.feature_age_s`) and `ds*/dt` at the current reference time, times the reference
    /// clock's rate; on a resumed cycle that rate restarts at [`Controller::resume_rate`] of the
    /// measured joints `q_meas`. Else the desired image and `rho*`, at rest. Returns the depth
    /// ratios `Psi` (`rho*`).
    pub(crate) fn reference_at(
        &self,
        st: &mut State,
        tracking: bool,
        resumed: bool,
        q_meas: &Vec5,
        out: &mut Outputs,
    ) -> [f64; MAX_FEATURES] {
        let n = self.reference.n;
        let mut rho = [0.0; MAX_FEATURES];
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
                (st.t_ref_s - out.feature_age_s * st.ref_rate).max(0.0),
                &mut st.cursor,
                &mut val[..3 * n],
                &mut [],
            );
            let mut c2 = st.cursor;
            sp.eval_into_cached(st.t_ref_s, &mut c2, &mut [], &mut dval[..3 * n]);
            out.s_star[..2 * n].copy_from_slice(&val[..2 * n]);
            if resumed {
                st.ref_rate = self.resume_rate(q_meas, &st.qdot_cmd, &val[..3 * n], &dval[..2 * n]);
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
        rho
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

    /// The error `e = s - s*` (Eq. 2.17) of the measured features against `out.s_star`, into
    /// `out.e`, with its norm and the largest per-feature error (returned too).
    pub(crate) fn compute_error(&self, frame: &FeatureFrame, out: &mut Outputs) -> f64 {
        let mut max_err: f64 = 0.0;
        let mut norm2 = 0.0;
        for j in 0..self.reference.n {
            let du = frame.px[j][0] - out.s_star[2 * j];
            let dv = frame.px[j][1] - out.s_star[2 * j + 1];
            out.e[2 * j] = du;
            out.e[2 * j + 1] = dv;
            max_err = max_err.max((du * du + dv * dv).sqrt());
            norm2 += du * du + dv * dv;
        }
        out.error_norm_px = norm2.sqrt();
        out.max_error_px = max_err;
        max_err
    }

    /// The error the law acts on: `e` low-passed with the time constant `[control]
    /// error_filter_s` (first order, `dt` the integrated step; not in the thesis, whose camera
    /// ran at 30 frames/s). At 1000 frames/s each frame's pixel noise reaches the joints at
    /// `kappa / s_min(I J)` rad/s per pixel, so the commanded rate is white noise that rides
    /// the acceleration limits: thesis-occlusion at 1 px of noise tracked within 13.5 px
    /// unfiltered and 6.6 px at 5 ms. The logged `e` stays the raw one; a run's first cycle and
    /// a resume start the filter at the measured error.
    pub(crate) fn filter_error(
        &self,
        st: &mut State,
        e: &[f64; 2 * MAX_FEATURES],
        dt: f64,
    ) -> [f64; 2 * MAX_FEATURES] {
        let tau = self.cfg.control.error_filter_s;
        let mut f = st.e_filtered.unwrap_or(*e);
        let a = if tau > 0.0 { dt / (tau + dt) } else { 1.0 };
        for (fi, ei) in f.iter_mut().zip(e) {
            *fi += a * (ei - *fi);
        }
        st.e_filtered = Some(f);
        f
    }

    /// Records the largest error of the run and the convergence. A regulating run converges
    /// (`Converged`, and goes on regulating) when its largest per-feature error `max_err` (px) is
    /// under `converge_px` on one cycle, or, under pixel noise, when the averaged error
    /// ([`ErrorAverage`]) has stayed under `converge_px` plus three standard errors of the
    /// average for `converge_hold_s`. True on the cycle it converges.
    pub(crate) fn update_convergence(
        &self,
        st: &mut State,
        frame: &FeatureFrame,
        e: &[f64],
        max_err: f64,
    ) -> bool {
        st.max_error_px = st.max_error_px.max(max_err);
        let c = &self.cfg.control;
        let (avg, extra) = st.error_avg.update(frame, e, c.converge_window_s);
        let held = st
            .error_avg
            .held(avg <= c.converge_px + extra, st.t_run_s, c.converge_hold_s);
        if matches!(st.mode, Mode::Regulating) && (max_err < c.converge_px || held) {
            st.mode = Mode::Converged;
            st.converged_at_s = Some(st.t_run_s);
            true
        } else {
            false
        }
    }

    /// The law of this cycle and its gain (1/s): tracking (Eq. 3.29) while `s*(t)` runs; after
    /// its end the terminal regulation if configured, the classical law (Eq. 2.24) for a
    /// classical run or a regulation-only reference, else Eq. 3.29 with a constant `s*`.
    pub(crate) fn select_law(&self, tracking: bool) -> (LawUsed, f64) {
        let cfg = &self.cfg;
        let terminal = !tracking
            && cfg.control.law == Law::Tracking
            && cfg.control.terminal_regulation
            && !self.reference.regulation_only();
        if tracking {
            (LawUsed::Tracking, cfg.control.gain)
        } else if terminal {
            (LawUsed::Terminal, cfg.control.terminal_gain)
        } else if cfg.control.law == Law::Classical || self.reference.regulation_only() {
            (LawUsed::Classical, cfg.control.gain)
        } else {
            // Tracking law past the end without terminal regulation: Eq. 3.29 with constant s*.
            (LawUsed::Tracking, cfg.control.gain)
        }
    }

    /// The interaction matrix of the law and its pseudo-inverse: `I(s*(t), Psi(t), C^, d*^)` of
    /// Eq. 3.25-3.27 at `s_star`, `rho` for tracking; for the classical law (Eq. 2.24) the desired `I*`, the
    /// current `I(s, Z^, C^)` with the homography depths (Eq. 3.3) or the mean of Sec. 2.2.1,
    /// as configured; `I*` for the terminal regulation. Sets
    /// [`limited::DEPTH_FALLBACK`] in `flags` when the current depths could not be
    /// estimated and the last good ones were used.
    pub(crate) fn compute_interaction_matrix(
        &self,
        law: LawUsed,
        s_star: &[f64],
        rho: &[f64],
        frame: &FeatureFrame,
        st: &mut State,
        flags: &mut u8,
    ) -> InteractionMatrix<'_> {
        let cfg = &self.cfg;
        let n = self.reference.n;
        let owned = |l, lp| InteractionMatrix {
            l: Cow::Owned(l),
            l_pinv: Cow::Owned(lp),
        };
        let desired = || InteractionMatrix {
            l: Cow::Borrowed(&self.l_desired),
            l_pinv: Cow::Borrowed(&self.l_desired_pinv),
        };
        match law {
            LawUsed::Terminal => desired(),
            LawUsed::Tracking => {
                let l = self.interaction_at(&s_star[..2 * n], &rho[..n]);
                let lp = pinv(&l, cfg.pinv_threshold);
                owned(l, lp)
            }
            _ => match cfg.control.interaction {
                Interaction::Desired => desired(),
                Interaction::Current | Interaction::Mean => {
                    let (l, ok) = self.current_interaction(frame, st);
                    if !ok {
                        *flags |= limited::DEPTH_FALLBACK;
                    }
                    let lp = pinv(&l, cfg.pinv_threshold);
                    if cfg.control.interaction == Interaction::Current {
                        owned(l, lp)
                    } else {
                        // Sec. 2.2.1: the mean of the two pseudo-inverses.
                        let lm = (&l + &self.l_desired) * 0.5;
                        owned(lm, (&lp + &self.l_desired_pinv) * 0.5)
                    }
                }
            },
        }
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
    let (vis, _) = homography::visible_decompositions(k, &star, current_px).ok()?;
    let best = homography::closest_normal(&vis, normal_desired)?;
    let rec = homography::Reconstruction::new(&best, d_star_m, k, current_px).ok()?;
    let z: Vec<f64> = rec.points_initial().iter().map(|p| p.z).collect();
    if z.iter().all(|z| z.is_finite() && *z > 0.0) {
        Some(z)
    } else {
        None
    }
}
