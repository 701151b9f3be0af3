//! Random scenes as a new user would make them, for `vservo eval --random`: a rectangular target
//! on the table, start and goal views far apart, an obstacle box across the straight path (the
//! occlusion kind), a camera and D-H lengths unlike the shipped ones.
//!
//! A scene is generated from `(seed, index)` alone, as scenario TOML, so a failing scene replays
//! from its file. The generator draws what a user would vary:
//! - the camera: image width 640-1600 px, aspect 0.72-0.78, `fx` 0.8-1.3 times the width, `fy`
//!   within 2 % of `fx`, the principal point within 3 % of the centre, a 6-12 mm lens (or, with
//!   [`CameraModel::Thesis`], the thesis's Basler A102fc);
//! - the arm: the A255's structure with the upper arm, forearm, shoulder height and flange
//!   offset each scaled by 0.85-1.15;
//! - the target: a 6-12 cm rectangle (the short side 0.6-1 times the long one) on the table
//!   (`z = 0`), 0.28-0.45 m from the base, within 50 deg of the base's x axis, at any yaw;
//! - the views: `q_init` and `q_goal` drawn inside the joint limits until the whole target is in
//!   the image 40 px inside its border, 0.12-0.6 m in front of the camera, with the two camera
//!   poses at least 70 deg and 15 cm apart;
//! - the occlusion kind: a box (half sides 1.5-4 cm, any yaw) centred 35-65 % of the way from the
//!   midpoint of the two camera centres to the target's centre.
//!
//! **Rejections.** A proposal is rejected only when it is geometrically invalid: the arm
//! collides (or self-collides) at `q_init` or `q_goal`, or is closer to a body there than the
//! execution guard's `min_clearance_m` (which would stop it at once), or closer than the planner
//! lets an end be (half its `min_clearance_m`, `END_MARGIN_FLOOR`) at `q_init` or at every IK
//! solution of the goal's pose on the start's side of the elbow, a corner is outside the image or a point
//! of the target (an 11 x 11 grid, so its middle too) is hidden at either end, the box stands in the floor, or no motion can keep the target in view: the
//! two views see it from opposite sides of the base (the waist near the target's bearing at one
//! end and near the opposite bearing at the other) and none of 20 000 collision-free
//! configurations with the waist at 90 deg to the bearing, on either side, has every corner in
//! the image and the target unoccluded. A 5-DOF arm's
//! optical axis stays in its arm plane, so such a scene has no answer under the visibility
//! constraint (`passable`). Also when the goal's camera pose has no IK solution inside the
//! limits that a path from the start can end on ([`Robot::keeps_side`], the planner's own rule):
//! the image-space controller follows the camera and keeps the side of its elbow, even from
//! inside the stretched band. Before the opposite-side rule, 25 of the 29 failing occlusion
//! scenes and 10 of the 11 failing visibility scenes of the tuning seed 1001 (5000 nodes) had
//! their ends on opposite sides. Planning and run outcomes never reject a scene. [`Generated::proposals`] counts the proposals a scene took.

use model::scenario::{ScenarioError, END_MARGIN_FLOOR};
use model::{Robot, Scenario, Vec5};
use nalgebra::{Point3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::f64::consts::{FRAC_PI_2, PI, TAU};
use std::fmt::Write;

/// What kind of scene.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SceneKind {
    /// No obstacle: the views alone make it hard.
    Visibility,
    /// A box across the straight path.
    Occlusion,
}

/// Which camera the scenes use.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CameraModel {
    /// A new camera per scene (module docs).
    Random,
    /// The thesis's Basler A102fc with an 8 mm lens.
    Thesis,
}

/// The settings of one generated scene.
#[derive(Debug, Clone, PartialEq)]
pub struct SceneSpec {
    pub kind: SceneKind,
    pub camera: CameraModel,
    /// Roadmap nodes of the scene's `[planner]`.
    pub nodes: usize,
}

/// A generated scene.
#[derive(Debug, Clone)]
pub struct Generated {
    /// The scenario TOML (without the row's estimate, noise and law: see [`with_row`]).
    pub toml: String,
    /// Proposals drawn until one was valid (1 = none rejected).
    pub proposals: u32,
}

/// Why no scene could be made.
#[derive(Debug, thiserror::Error)]
pub enum GenerateError {
    #[error("no valid scene in {0} proposals")]
    Exhausted(u32),
    #[error("the generated scenario does not load: {0}")]
    Scenario(#[from] ScenarioError),
}

/// Proposals tried per scene before giving up.
pub const MAX_PROPOSALS: u32 = 200;
/// Joint samples tried per view.
const MAX_VIEW_DRAWS: u32 = 200_000;

/// Generates scene `index` of the benchmark with `seed` (module docs).
pub fn generate(spec: &SceneSpec, seed: u64, index: u64) -> Result<Generated, GenerateError> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ index.wrapping_mul(0x9E37_79B9_7F4A_7C15));
    for proposals in 1..=MAX_PROPOSALS {
        if let Some(toml) = propose(spec, seed, index, &mut rng) {
            match row_scenario(&toml, &Row::EXACT) {
                // the planner's end floor last, so a proposal it rejects draws what it did before
                Ok(sc) if valid(&sc) && passable(&sc, &mut rng) && ends_plannable(&sc) => {
                    return Ok(Generated { toml, proposals })
                }
                Ok(_) => {}
                // the loader's own geometric checks (a colliding start or goal) reject it
                Err(e) if e.key.starts_with("task.") => {}
                Err(e) => return Err(e.into()),
            }
        }
    }
    Err(GenerateError::Exhausted(MAX_PROPOSALS))
}

/// One row of the benchmark's table: what varies between runs of the same generated scene.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Row {
    /// `[estimate] intrinsics_error`.
    pub intrinsics_error: f64,
    /// `[camera] noise_px`.
    pub noise_px: f64,
    /// `[estimate] plan_with_true_intrinsics`.
    pub plan_with_true_intrinsics: bool,
    /// `[estimate] intrinsics_uncertainty`.
    pub intrinsics_uncertainty: f64,
    /// `[planner] view_samples` (0: the roadmap alone, no query-time view sampling).
    pub view_samples: usize,
    /// Classical IBVS (Eq. 2.24) instead of the tracking law.
    pub classical: bool,
    /// `[estimate] calibration_probe_deg` (0: no calibration).
    pub calibration_probe_deg: f64,
}

impl Row {
    /// `[control] law`: `classical` or `tracking`.
    pub fn law(&self) -> &'static str {
        if self.classical {
            "classical"
        } else {
            "tracking"
        }
    }

    /// Exact calibration, no noise, the tracking law, the default uncertainty.
    pub const EXACT: Row = Row {
        intrinsics_error: 0.0,
        noise_px: 0.0,
        plan_with_true_intrinsics: false,
        intrinsics_uncertainty: model::scenario::INTRINSICS_UNCERTAINTY,
        view_samples: model::scenario::VIEW_SAMPLES,
        classical: false,
        calibration_probe_deg: 0.0,
    };
}

/// The scene's TOML for one row of the table.
pub fn with_row(toml: &str, row: &Row) -> String {
    toml.replace("@NOISE@", &format!("{}", row.noise_px))
        .replace("@ERROR@", &format!("{}", row.intrinsics_error))
        .replace("@PLANTRUE@", &format!("{}", row.plan_with_true_intrinsics))
        .replace("@UNCERTAINTY@", &format!("{}", row.intrinsics_uncertainty))
        .replace("@VIEWSAMPLES@", &format!("{}", row.view_samples))
        .replace("@LAW@", row.law())
        .replace("@PROBE@", &format!("{}", row.calibration_probe_deg))
}

struct Cam {
    w: u32,
    h: u32,
    fx: f64,
    fy: f64,
    cx: f64,
    cy: f64,
    focal_m: f64,
}

impl Cam {
    /// Pixel of a camera-frame point, or `None` behind or out of `[0.12, 0.6]` m.
    fn project(&self, p: &Point3<f64>) -> Option<(f64, f64)> {
        (p.z > 0.12 && p.z < 0.6)
            .then(|| (self.fx * p.x / p.z + self.cx, self.fy * p.y / p.z + self.cy))
    }
}

fn propose(spec: &SceneSpec, seed: u64, index: u64, rng: &mut ChaCha8Rng) -> Option<String> {
    let cam = match spec.camera {
        CameraModel::Thesis => Cam {
            w: 1388,
            h: 1038,
            fx: 1240.0,
            fy: 1240.0,
            cx: 694.0,
            cy: 519.0,
            focal_m: 0.008,
        },
        CameraModel::Random => {
            let w: u32 = rng.gen_range(640..=1600);
            let h = (f64::from(w) * rng.gen_range(0.72..0.78)).round() as u32;
            let fx = f64::from(w) * rng.gen_range(0.8..1.3);
            Cam {
                w,
                h,
                fx,
                fy: fx * rng.gen_range(0.98..1.02),
                cx: f64::from(w) * (0.5 + rng.gen_range(-0.03..0.03)),
                cy: f64::from(h) * (0.5 + rng.gen_range(-0.03..0.03)),
                focal_m: rng.gen_range(0.006..0.012),
            }
        }
    };
    let mut robot = Robot::crs_a255(cam.focal_m);
    let s = |rng: &mut ChaCha8Rng| rng.gen_range(0.85..1.15);
    robot.dh[0].d *= s(rng);
    robot.dh[1].a *= s(rng);
    robot.dh[2].a *= s(rng);
    robot.dh[4].d *= s(rng);

    // the target
    let long = rng.gen_range(0.06..0.12);
    let short = long * rng.gen_range(0.6..1.0);
    let r = rng.gen_range(0.28..0.45);
    let bearing = rng.gen_range(-50f64..50.0).to_radians();
    let yaw = rng.gen_range(0.0..std::f64::consts::PI);
    let centre = Vector3::new(r * bearing.cos(), r * bearing.sin(), 0.0);
    let rot = UnitQuaternion::from_euler_angles(0.0, 0.0, yaw);
    let corners: Vec<Point3<f64>> = [(1.0, 1.0), (-1.0, 1.0), (-1.0, -1.0), (1.0, -1.0)]
        .iter()
        .map(|(a, b)| {
            Point3::from(centre + rot * Vector3::new(a * long / 2.0, b * short / 2.0, 0.0))
        })
        .collect();

    // the views
    let sees = |q: &Vec5| -> bool {
        let c_t_b = robot.fk(q).inverse();
        corners.iter().all(|p| {
            cam.project(&(c_t_b * p)).is_some_and(|(u, v)| {
                u >= 40.0
                    && u <= f64::from(cam.w) - 40.0
                    && v >= 40.0
                    && v <= f64::from(cam.h) - 40.0
            })
        })
    };
    let draw = |rng: &mut ChaCha8Rng| -> Option<Vec5> {
        (0..MAX_VIEW_DRAWS).find_map(|_| {
            let q = Vec5::from_fn(|i, _| {
                let m = 5f64.to_radians();
                rng.gen_range(robot.lower[i] + m..robot.upper[i] - m)
            });
            sees(&q).then_some(q)
        })
    };
    let q_init = draw(rng)?;
    let t_init = robot.fk(&q_init);
    let q_goal = (0..50).find_map(|_| {
        let q = draw(rng)?;
        let t = robot.fk(&q);
        let far = (t.translation.vector - t_init.translation.vector).norm() >= 0.15
            && t.rotation.angle_to(&t_init.rotation) >= 70f64.to_radians();
        far.then_some(q)
    })?;

    // The goal's camera pose on a branch that meets the start's, inside the limits: a necessary
    // condition of `goal_configurations` (the generator's rule before stop 29), checked before the
    // box is drawn. The full rule comes last (`ends_plannable`), so every scene that keeps it
    // draws as before.
    let branch = robot.branch(&q_init);
    let meets = robot
        .ik_all(&robot.fk(&q_goal), None)
        .is_ok_and(|sols| sols.iter().any(|s| robot.branch(&s.q).meets(&branch)));
    if !meets {
        return None;
    }

    // the box
    let mut obstacle = String::new();
    if spec.kind == SceneKind::Occlusion {
        let t_goal = robot.fk(&q_goal);
        let mid = (t_init.translation.vector + t_goal.translation.vector) * 0.5;
        let lam = rng.gen_range(0.35..0.65);
        let c = mid + (centre - mid) * lam;
        let h: [f64; 3] = std::array::from_fn(|_| rng.gen_range(0.015..0.04));
        let yaw_deg = rng.gen_range(0.0..180.0);
        if c.z - h[2] < 0.01 {
            return None;
        }
        writeln!(
            obstacle,
            "\n[[obstacles]]\ncenter_m = [{:.6}, {:.6}, {:.6}]\nhalf_extents_m = [{:.4}, {:.4}, {:.4}]\nrpy_deg = [0.0, 0.0, {yaw_deg:.3}]",
            c.x, c.y, c.z, h[0], h[1], h[2]
        )
        .ok()?;
    }

    let deg = |q: &Vec5| {
        q.iter()
            .map(|v| format!("{:.6}", v.to_degrees()))
            .collect::<Vec<_>>()
            .join(", ")
    };
    let dh = robot
        .dh
        .iter()
        .map(|r| {
            format!(
                "  {{ alpha_deg = {:.6}, a_m = {:.6}, d_m = {:.6}, offset_deg = 0.0, sign = 1 }}",
                r.alpha.to_degrees(),
                r.a,
                r.d
            )
        })
        .collect::<Vec<_>>()
        .join(",\n");
    let limits = (0..5)
        .map(|i| {
            format!(
                "[{:.1}, {:.1}]",
                robot.lower[i].to_degrees(),
                robot.upper[i].to_degrees()
            )
        })
        .collect::<Vec<_>>()
        .join(", ");
    let corners_txt = corners
        .iter()
        .map(|p| format!("[{:.6}, {:.6}, 0.0]", p.x, p.y))
        .collect::<Vec<_>>()
        .join(", ");
    let kind = match spec.kind {
        SceneKind::Visibility => "visibility",
        SceneKind::Occlusion => "occlusion",
    };
    Some(format!(
        r#"name = "random-{kind}-{seed}-{index}"
description = "vservo eval --random: {kind} scene {index} of seed {seed}"

[robot]
dh = [
{dh}
]
joint_limits_deg = [{limits}]

[camera]
width_px = {w}
height_px = {h}
fx_px = {fx:.3}
fy_px = {fy:.3}
cx_px = {cx:.3}
cy_px = {cy:.3}
focal_length_m = {focal:.5}
noise_px = @NOISE@

[estimate]
intrinsics_error = @ERROR@
plan_with_true_intrinsics = @PLANTRUE@
intrinsics_uncertainty = @UNCERTAINTY@
calibration_probe_deg = @PROBE@

[target]
corners_m = [{corners_txt}]

[task]
q_init_deg = [{qi}]
q_goal_deg = [{qg}]
{obstacle}
[planner]
nodes = {nodes}
view_samples = @VIEWSAMPLES@

[control]
law = "@LAW@"
max_duration_s = 40.0
"#,
        w = cam.w,
        h = cam.h,
        fx = cam.fx,
        fy = cam.fy,
        cx = cam.cx,
        cy = cam.cy,
        focal = cam.focal_m,
        qi = deg(&q_init),
        qg = deg(&q_goal),
        nodes = spec.nodes,
    ))
}

/// Joint samples tried at each waist angle across ([`passable`]).
const CROSSING_DRAWS: u32 = 20_000;

/// False when the views see the target from opposite sides of the base and no configuration
/// with the waist across sees it unoccluded (module docs, [`Robot::faces`]). A motion from one
/// side to the other turns the waist through `beta +- 90 deg` (`beta` the target's bearing),
/// where the target stands its whole distance from the base beside the arm plane.
/// `CROSSING_DRAWS` collision-free configurations at each of the two angles (inside the limits)
/// are tried, with every corner inside the image and the target's grid in view.
fn passable(sc: &Scenario, rng: &mut ChaCha8Rng) -> bool {
    let robot = &sc.robot;
    let n = sc.target_corners_m.len() as f64;
    let centre = Point3::from(
        sc.target_corners_m
            .iter()
            .map(|p| p.coords)
            .sum::<Vector3<f64>>()
            / n,
    );
    if robot.faces(&sc.q_init, &centre) == robot.faces(&sc.q_goal, &centre) {
        return true;
    }
    let seen = |q: &Vec5| !sc.scene.collides(robot, q) && sees_whole(sc, q);
    let dh = robot.dh[0];
    let bearing = centre.y.atan2(centre.x);
    [FRAC_PI_2, -FRAC_PI_2].iter().any(|turn| {
        // the joint reading whose waist angle is beta + turn, in (-pi, pi]
        let q1 = ((bearing + turn - dh.offset) / dh.sign + PI).rem_euclid(TAU) - PI;
        (robot.lower[0]..=robot.upper[0]).contains(&q1)
            && (0..CROSSING_DRAWS).any(|_| {
                let mut q = Vec5::from_fn(|i, _| rng.gen_range(robot.lower[i]..robot.upper[i]));
                q[0] = q1;
                seen(&q)
            })
    })
}

/// The geometric validity of a scene (module docs), on the loaded scenario.
fn valid(sc: &Scenario) -> bool {
    // the execution guard would stop the arm at once (`[control]` defaults)
    let guard = sc.control.min_clearance_m;
    [sc.q_init, sc.q_goal]
        .iter()
        .all(|q| sc.scene.clearance(&sc.robot, q) > guard && sees_whole(sc, q))
}

/// The planner accepts the ends: `q_init` keeps its end floor ([`end_clearance_floor`]), and so
/// does one of the goal's configurations on the start's side of the elbow
/// ([`goal_configurations`]).
fn ends_plannable(sc: &Scenario) -> bool {
    let clear = |q: &Vec5| sc.scene.clearance(&sc.robot, q) > end_clearance_floor(sc);
    clear(&sc.q_init) && goal_configurations(&sc.robot, &sc.q_init, &sc.q_goal).any(|q| clear(&q))
}

/// The least clearance (m) the planner lets an end have (`[planner] min_clearance_m` times
/// [`END_MARGIN_FLOOR`], `Margins::at_end`).
fn end_clearance_floor(sc: &Scenario) -> f64 {
    END_MARGIN_FLOOR * sc.planner.min_clearance_m
}

/// The configurations the planner may end a path from `q_init` at: every IK solution of the
/// goal's camera pose inside the limits on the start's side of the elbow ([`Robot::keeps_side`]).
fn goal_configurations<'a>(
    robot: &'a Robot,
    q_init: &'a Vec5,
    q_goal: &Vec5,
) -> impl Iterator<Item = Vec5> + 'a {
    robot
        .ik_all(&robot.fk(q_goal), None)
        .unwrap_or_default()
        .into_iter()
        .map(|s| s.q)
        .filter(|q| robot.keeps_side(q_init, q))
}

/// At `q` every corner is inside the image (true camera) and no point of the target's grid
/// ([`target_grid`]) is hidden by an obstacle.
fn sees_whole(sc: &Scenario, q: &Vec5) -> bool {
    let (w, h) = (
        f64::from(sc.camera.width_px),
        f64::from(sc.camera.height_px),
    );
    let eye = Point3::from(sc.robot.fk(q).translation.vector);
    sc.true_image(q)
        .iter()
        .all(|(p, _)| p.is_some_and(|p| p.x >= 0.0 && p.x <= w && p.y >= 0.0 && p.y <= h))
        && target_grid(&sc.target_corners_m).all(|p| sc.scene.occluder(&eye, &p).is_none())
}

/// Points of the target rectangle on an 11 x 11 grid, its corners and edges included: the
/// planner's occlusion test (Sec. 3.4.1) asks the whole target's image to be clear of the
/// obstacles', so a box in front of its middle that leaves the corners in view occludes it.
fn target_grid(c: &[Point3<f64>]) -> impl Iterator<Item = Point3<f64>> + '_ {
    const N: usize = 10;
    (0..=N * N + 2 * N).map(move |k| {
        let (a, b) = (
            (k / (N + 1)) as f64 / N as f64,
            (k % (N + 1)) as f64 / N as f64,
        );
        let lerp = |p: &Point3<f64>, q: &Point3<f64>, t: f64| p + (q - p) * t;
        lerp(&lerp(&c[0], &c[1], a), &lerp(&c[3], &c[2], a), b)
    })
}

/// [`with_row`] then load.
pub fn row_scenario(toml: &str, row: &Row) -> Result<Scenario, ScenarioError> {
    Scenario::from_toml_str(&with_row(toml, row), "<random>")
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every generated scene keeps the rules of the module docs: both ends outside the guard's
    /// clearance and the planner's end floor, the whole target grid unoccluded, the goal reachable
    /// on the start's side of the elbow, and an opposite-side pair passable.
    #[test]
    fn generated_scenes_keep_the_generator_s_rules() {
        for kind in [SceneKind::Visibility, SceneKind::Occlusion] {
            let spec = SceneSpec {
                kind,
                camera: CameraModel::Random,
                nodes: 100,
            };
            for index in 0..3 {
                let g = generate(&spec, 7, index).expect("a scene");
                let sc = row_scenario(&g.toml, &Row::EXACT).expect("loads");
                assert!(ends_plannable(&sc));
                for q in [sc.q_init, sc.q_goal] {
                    assert!(
                        sc.scene.clearance(&sc.robot, &q) > model::scenario::GUARD_MIN_CLEARANCE_M
                    );
                    let eye = Point3::from(sc.robot.fk(&q).translation.vector);
                    assert!(target_grid(&sc.target_corners_m)
                        .all(|p| sc.scene.occluder(&eye, &p).is_none()));
                }
                let mut rng = ChaCha8Rng::seed_from_u64(index);
                assert!(passable(&sc, &mut rng));
            }
        }
    }

    /// The grid covers the rectangle: 121 points, its corners among them.
    #[test]
    fn the_target_grid_has_121_points_with_the_corners() {
        let c = [
            Point3::new(0.0, 0.0, 0.0),
            Point3::new(1.0, 0.0, 0.0),
            Point3::new(1.0, 1.0, 0.0),
            Point3::new(0.0, 1.0, 0.0),
        ];
        let g: Vec<Point3<f64>> = target_grid(&c).collect();
        assert_eq!(g.len(), 121);
        for p in &c {
            assert!(g.iter().any(|q| (q - p).norm() < 1e-12), "{p}");
        }
        assert!(g
            .iter()
            .any(|q| (q - Point3::new(0.5, 0.5, 0.0)).norm() < 1e-12));
    }
}
