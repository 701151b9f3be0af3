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

/// The initial and desired images of a scenario: the true camera at `q_init` and `q_goal`.
pub fn scenario_images(sc: &Scenario) -> Result<(Image, Image), String> {
    let render = |q, what| -> Result<Vec<Point2<f64>>, String> {
        sc.true_image(q)
            .into_iter()
            .enumerate()
            .map(|(j, (p, z))| {
                p.ok_or_else(|| {
                    format!("target corner {j} is behind the camera in the {what} image (depth {z:.3} m)")
                })
            })
            .collect()
    };
    Ok((
        render(&sc.q_init, "initial")?,
        render(&sc.q_goal, "desired")?,
    ))
}

/// The query of a scenario: its images, `q_init`, the estimated intrinsics and `d^*`.
pub fn scenario_query(sc: &Scenario) -> Result<QueryInput, String> {
    let (s_init, s_desired) = scenario_images(sc)?;
    Ok(QueryInput {
        s_init,
        s_desired,
        q_init: sc.q_init,
        intrinsics: planning_intrinsics(sc),
        d_star: sc.estimated_d_star(),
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

/// Makes a planned reference the controller's: it carries the intrinsics the controller servoes
/// with (the scenario's estimate), whatever the planner predicted with.
pub fn controller_reference(sc: &Scenario, mut r: model::Reference) -> model::Reference {
    let k = sc.estimated_intrinsics;
    r.estimated_intrinsics = [k.fx, k.fy, k.cx, k.cy];
    r
}
