//! The planner's inputs for a scenario, as the plant would measure them.
//!
//! This is the only place in the crate that reads `Scenario::target_corners_m` (through
//! [`Scenario::true_image`]): it renders the initial and desired images with the scenario's
//! **true** camera at `q_init` and `q_goal`, as the plant does. The query itself
//! ([`crate::query`]) receives only these pixels.

use crate::calibrate::{self, Calibration, CalibrationError, Probe};
use crate::local::{LocalPlanner, LocalStats, Margins};
use crate::plan::QueryInput;
use crate::post::TimingOptions;
use crate::query::Planner;
use crate::roadmap::Roadmap;
use model::{Intrinsics, Scenario};
use nalgebra::{Point2, Point3};
use rand::SeedableRng;
use rand_distr::{Distribution, StandardNormal};

/// Camera frames averaged into each probe image: 0.1 s at the scenarios' 1 kHz, so the pixel
/// noise of a probe is the camera's over 10.
pub const PROBE_FRAMES: u32 = 100;

/// The pixels of the target's corners.
pub type Image = Vec<Point2<f64>>;

/// One of the two images of a scenario.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ScenarioImage {
    /// At `q_init`.
    Initial,
    /// At `q_goal`.
    Desired,
}

impl std::fmt::Display for ScenarioImage {
    /// `initial`, `desired`.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            ScenarioImage::Initial => "initial",
            ScenarioImage::Desired => "desired",
        })
    }
}

/// Why a scenario's images cannot be rendered.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum InputError {
    /// Target corner `corner` is behind the true camera in the `image` image.
    #[error(
        "target corner {corner} is behind the camera in the {image} image (depth {depth_m:.3} m)"
    )]
    CornerBehind {
        corner: usize,
        image: ScenarioImage,
        depth_m: f64,
    },
}

/// The initial and desired images of a scenario: the true camera at `q_init` and `q_goal`.
pub fn scenario_images(sc: &Scenario) -> Result<(Image, Image), InputError> {
    let render = |q, image| -> Result<Image, InputError> {
        sc.true_image(q)
            .into_iter()
            .enumerate()
            .map(|(j, (p, z))| {
                p.ok_or(InputError::CornerBehind {
                    corner: j,
                    image,
                    depth_m: z,
                })
            })
            .collect()
    };
    Ok((
        render(&sc.q_init, ScenarioImage::Initial)?,
        render(&sc.q_goal, ScenarioImage::Desired)?,
    ))
}

/// The intrinsics planner and controller believe, and how they were found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimate {
    /// The calibration's when it succeeded, else the scenario's `[estimate]`.
    pub intrinsics: Intrinsics,
    /// `None` when the scenario asks for no calibration; the failure when the probes could not
    /// calibrate (the scenario's estimate is then used).
    pub calibration: Option<Result<Calibration, CalibrationError>>,
    /// The probes the calibration used ([`scenario_probes`]); 0 without one.
    pub probes: usize,
}

/// The probes of a scenario's calibration ([`calibrate::probe_configurations`]): each probe
/// configuration that the arm reaches from `q_init` on the joint line under the planner's end
/// margins and the exact collision check, and where the true camera sees every corner inside the
/// image, unoccluded. Each image is the true one plus the camera's noise averaged over [`PROBE_FRAMES`]
/// frames (seeded by `[plant] seed`), as is the initial image returned with them.
pub fn scenario_probes(sc: &Scenario) -> (Image, Vec<Probe>) {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(sc.plant.seed ^ 0xca1b_0000);
    let sigma = sc.camera_noise_px / f64::from(PROBE_FRAMES).sqrt();
    let mut seen = |q: &model::Vec5| -> Option<Image> {
        let eye = Point3::from(sc.robot.fk(q).translation.vector);
        sc.true_image(q)
            .into_iter()
            .zip(&sc.target_corners_m)
            .map(|((p, _), corner)| {
                let p = p.filter(|p| sc.camera.border_margin(p) > 0.0)?;
                if sc.scene.occluder(&eye, corner).is_some() {
                    return None;
                }
                let (a, b): (f64, f64) = (
                    StandardNormal.sample(&mut rng),
                    StandardNormal.sample(&mut rng),
                );
                Some(Point2::new(p.x + sigma * a, p.y + sigma * b))
            })
            .collect()
    };
    let Some(s_init) = seen(&sc.q_init) else {
        return (Vec::new(), Vec::new());
    };
    let Ok(margins) = Margins::from_config(&sc.planner).at_end(&sc.robot, &sc.scene, &sc.q_init)
    else {
        return (s_init, Vec::new());
    };
    let lp = LocalPlanner::new(&sc.robot, &sc.scene).with_margins(margins);
    let probes = calibrate::probe_configurations(&sc.q_init, sc.calibration_probe_rad)
        .into_iter()
        .filter(|q| {
            lp.joint_line(&sc.q_init, q, &mut LocalStats::default())
                .is_ok()
        })
        .filter_map(|q| {
            Some(Probe {
                q,
                image: seen(&q)?,
            })
        })
        .collect();
    (s_init, probes)
}

/// The intrinsics of a scenario ([`Estimate`]): calibrated from its probes when `[estimate]
/// calibration_probe_deg` > 0, else its `[estimate]`.
pub fn scenario_estimate(sc: &Scenario) -> Estimate {
    let prior = sc.estimated_intrinsics;
    if !(sc.calibration_probe_rad > 0.0) {
        return Estimate {
            intrinsics: prior,
            calibration: None,
            probes: 0,
        };
    }
    let (s_init, probes) = scenario_probes(sc);
    let c = calibrate::calibrate(&sc.robot, &sc.q_init, &s_init, &probes, &prior);
    Estimate {
        intrinsics: c.as_ref().map_or(prior, |c| c.intrinsics),
        calibration: Some(c),
        probes: probes.len(),
    }
}

/// The inputs of a scenario, each computed once: the query (its images, `q_init`, the
/// intrinsics it plans with and `d^*`) and the [`Estimate`] the controller servoes with
/// ([`controller_reference`]).
pub fn scenario_inputs(sc: &Scenario) -> Result<(QueryInput, Estimate), InputError> {
    let (s_init, s_desired) = scenario_images(sc)?;
    let estimate = scenario_estimate(sc);
    let query = QueryInput {
        s_init,
        s_desired,
        q_init: sc.q_init,
        intrinsics: planning_intrinsics(sc, &estimate),
        d_star: sc.estimated_d_star(),
        intrinsics_uncertainty: planning_uncertainty(sc),
        uncertainty_fallback: sc.uncertainty_fallback,
    };
    Ok((query, estimate))
}

/// The query of a scenario alone ([`scenario_inputs`]).
pub fn scenario_query(sc: &Scenario) -> Result<QueryInput, InputError> {
    scenario_inputs(sc).map(|(query, _)| query)
}

/// A planner for a scenario with a roadmap built or loaded for it.
pub fn scenario_planner<'a>(sc: &'a Scenario, roadmap: &'a Roadmap) -> Planner<'a> {
    Planner {
        robot: &sc.robot,
        scene: &sc.scene,
        roadmap,
        config: &sc.planner,
        image_size: (sc.camera.width_px, sc.camera.height_px),
        timing: TimingOptions::default(),
    }
}

/// The intrinsics the planner predicts images with: the estimate's, or the true ones when the
/// scenario says `[estimate] plan_with_true_intrinsics = true`.
fn planning_intrinsics(sc: &Scenario, estimate: &Estimate) -> model::Intrinsics {
    if sc.plan_with_true_intrinsics {
        sc.camera.intrinsics
    } else {
        estimate.intrinsics
    }
}

/// The intrinsics uncertainty the planner plans over: the scenario's, or none when it plans with
/// the true intrinsics (they are exact by construction).
pub fn planning_uncertainty(sc: &Scenario) -> f64 {
    if sc.plan_with_true_intrinsics {
        0.0
    } else {
        sc.intrinsics_uncertainty
    }
}

/// Makes a planned reference the controller's: it carries the intrinsics the controller servoes
/// with (the estimate, [`scenario_inputs`]), whatever the planner predicted with.
pub fn controller_reference(estimate: &Estimate, mut r: model::Reference) -> model::Reference {
    let k = estimate.intrinsics;
    r.estimated_intrinsics = [k.fx, k.fy, k.cx, k.cy];
    r
}
