//! The planner's inputs for a scenario, as the plant would measure them.
//!
//! This is the only place in the crate that reads `Scenario::target_corners_m` (through
//! [`Scenario::true_image`]): it renders the initial and desired images with the scenario's
//! **true** camera at `q_init` and `q_goal`, as the plant does. The query itself
//! ([`crate::query`]) receives only these pixels.

use crate::plan::QueryInput;
use crate::post::TimingOptions;
use crate::query::Planner;
use crate::roadmap::Roadmap;
use model::Scenario;
use nalgebra::Point2;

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

/// The query of a scenario: its images, `q_init`, the estimated intrinsics and `d^*`.
pub fn scenario_query(sc: &Scenario) -> Result<QueryInput, InputError> {
    let (s_init, s_desired) = scenario_images(sc)?;
    Ok(QueryInput {
        s_init,
        s_desired,
        q_init: sc.q_init,
        intrinsics: planning_intrinsics(sc),
        d_star: sc.estimated_d_star(),
        intrinsics_uncertainty: planning_uncertainty(sc),
        uncertainty_fallback: sc.uncertainty_fallback,
    })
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

/// The intrinsics the planner predicts images with: the estimate, or the true ones when the
/// scenario says `[estimate] plan_with_true_intrinsics = true`.
pub fn planning_intrinsics(sc: &Scenario) -> model::Intrinsics {
    if sc.plan_with_true_intrinsics {
        sc.camera.intrinsics
    } else {
        sc.estimated_intrinsics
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
/// with (the scenario's estimate), whatever the planner predicted with.
pub fn controller_reference(sc: &Scenario, mut r: model::Reference) -> model::Reference {
    let k = sc.estimated_intrinsics;
    r.estimated_intrinsics = [k.fx, k.fy, k.cx, k.cy];
    r
}
