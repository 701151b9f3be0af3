//! References without the planner, for tests: the straight joint-space line (or a polyline)
//! with its true images splined ([`joint_line_reference`], [`joint_path_reference`]), and a
//! regulation-only reference ([`regulation_reference`]).

use model::reference::{ReferenceError, Sample, REFERENCE_VERSION};
use model::spline::{CubicSpline, EndCondition};
use model::{ModelError, Reference, Scenario, Vec5};
use nalgebra::Point2;

/// Why the true image at a configuration cannot be a reference's.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum ImageFault {
    /// Target corner `corner` is behind the camera (depth `depth_m`).
    #[error("a corner is behind the camera")]
    CornerBehind { corner: usize, depth_m: f64 },
    /// Target corner `corner` projects to `px`, outside the image shrunk by the margin.
    #[error("a corner leaves the image at ({:.1}, {:.1})", .px.x, .px.y)]
    CornerLeaves { corner: usize, px: Point2<f64> },
}

/// Why a test reference cannot be made.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TestReferenceError {
    /// A polyline needs a start and an end.
    #[error("need at least two via points, got {found}")]
    TooFewVias { found: usize },
    /// The image at the reference's sample at `t_s` (s).
    #[error("t = {t_s:.3} s: {fault}")]
    Sample { t_s: f64, fault: ImageFault },
    /// The image at the start or the goal.
    #[error("{0}")]
    Image(ImageFault),
    /// The spline through the images.
    #[error("{0}")]
    Spline(ModelError),
    /// The reference made is not consistent.
    #[error("{0}")]
    Reference(ReferenceError),
}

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

/// The straight joint-space line from `q_init` to `q_goal` as a reference, time-scaled to the
/// planner's speed limits with a smoothstep, its **true** images and depth ratios splined (C2,
/// clamped ends), with the scenario's estimated intrinsics and d*. `Err` names the first sample
/// whose image leaves the field of view by `margin_px`.
pub fn joint_line_reference(
    sc: &Scenario,
    margin_px: f64,
) -> Result<Reference, TestReferenceError> {
    joint_path_reference(sc, &[sc.q_init, sc.q_goal], margin_px)
}

/// As [`joint_line_reference`], through the given joint-space via points (straight segments).
pub fn joint_path_reference(
    sc: &Scenario,
    via: &[Vec5],
    margin_px: f64,
) -> Result<Reference, TestReferenceError> {
    if via.len() < 2 {
        return Err(TestReferenceError::TooFewVias { found: via.len() });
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
    let image = |q: &Vec5| -> Result<(Vec<[f64; 2]>, Vec<f64>), ImageFault> {
        let mut s = Vec::new();
        let mut rho = Vec::new();
        for (j, (px, z)) in sc.true_image(q).into_iter().enumerate() {
            let p = px.ok_or(ImageFault::CornerBehind {
                corner: j,
                depth_m: z,
            })?;
            if !sc.camera.in_image(&p, margin_px) {
                return Err(ImageFault::CornerLeaves { corner: j, px: p });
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
        let (s, rho) = image(&q).map_err(|fault| TestReferenceError::Sample { t_s: ti, fault })?;
        t.push(ti);
        let mut v: Vec<f64> = s.iter().flatten().copied().collect();
        v.extend(&rho);
        vals.push(v);
    }
    let spline = CubicSpline::interpolate(&t, &vals, EndCondition::Clamped)
        .map_err(TestReferenceError::Spline)?;
    let ns = (duration / 0.005).ceil() as usize;
    for i in 0..=ns {
        let ti = duration * i as f64 / ns as f64;
        let q = q_of(smooth(ti / duration));
        let (s, rho) = image(&q).map_err(|fault| TestReferenceError::Sample { t_s: ti, fault })?;
        samples.push(Sample {
            t_s: ti,
            q_rad: [q[0], q[1], q[2], q[3], q[4]],
            s_px: s,
            rho,
        });
    }
    let k_hat = sc.estimated_intrinsics;
    let (s0, _) = image(&sc.q_init).map_err(TestReferenceError::Image)?;
    let (s1, rho1) = image(&sc.q_goal).map_err(TestReferenceError::Image)?;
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
    r.validate().map_err(TestReferenceError::Reference)?;
    Ok(r)
}

/// A regulation-only reference to the image at `q_goal` (classical IBVS).
pub fn regulation_reference(sc: &Scenario, q_goal: &Vec5) -> Result<Reference, TestReferenceError> {
    let d_true = {
        let mut s2 = sc.clone();
        s2.q_goal = *q_goal;
        s2.true_d_star()
    };
    let img = |q: &Vec5| -> Result<(Vec<[f64; 2]>, Vec<f64>), TestReferenceError> {
        let mut s = Vec::new();
        let mut rho = Vec::new();
        for (j, (px, z)) in sc.true_image(q).into_iter().enumerate() {
            let p = px.ok_or(TestReferenceError::Image(ImageFault::CornerBehind {
                corner: j,
                depth_m: z,
            }))?;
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
