//! The occlusion and visibility model (Sec. 3.4) on hand-made geometry.

use model::homography::{Candidate, Reconstruction};
use model::scene::Obstacle;
use model::Intrinsics;
use nalgebra::{Isometry3, Point2, Point3, Rotation3, UnitQuaternion, Vector3};
use planner::view::{View, ViewFailure};

fn k() -> Intrinsics {
    Intrinsics {
        fx: 1000.0,
        fy: 1000.0,
        cx: 500.0,
        cy: 400.0,
    }
}

/// A 20 x 20 cm square target 0.5 m in front of the initial camera (the base frame here), seen
/// head-on; the desired camera is the initial one moved 5 cm sideways.
fn view(obstacles: &[Obstacle], gv: bool) -> View {
    let pts = [(-0.1, -0.1), (0.1, -0.1), (0.1, 0.1), (-0.1, 0.1)];
    let p_i: Vec<Point2<f64>> = pts
        .iter()
        .map(|(x, y)| k().denormalize(&Point2::new(x / 0.5, y / 0.5)))
        .collect();
    let cand = Candidate {
        r: Rotation3::identity(),
        t_over_d: Vector3::new(0.1, 0.0, 0.0),
        n: Vector3::z(),
    };
    let recon = Reconstruction::new(&cand, 0.5, &k(), &p_i).unwrap();
    View::new(
        &recon,
        &Isometry3::identity(),
        (1000, 800),
        10.0,
        obstacles,
        gv,
    )
}

fn boxed(c: [f64; 3], h: [f64; 3]) -> Obstacle {
    Obstacle::new(
        Point3::new(c[0], c[1], c[2]),
        Vector3::new(h[0], h[1], h[2]),
        UnitQuaternion::identity(),
    )
}

fn check(v: &View, pose: &Isometry3<f64>) -> Result<(), ViewFailure> {
    v.check(pose).1
}

#[test]
fn reconstruction_puts_the_target_where_it_is() {
    let v = view(&[], false);
    let p = v.predict(&Isometry3::identity());
    assert!((p.px[0] - Point2::new(300.0, 200.0)).norm() < 1e-9);
    assert!((p.rho[0] - 1.0).abs() < 1e-12);
    assert_eq!(check(&v, &Isometry3::identity()), Ok(()));
    // turned away: out of view; behind the plane: behind
    let turned = Isometry3::rotation(Vector3::new(0.0, 0.6, 0.0));
    assert_eq!(check(&v, &turned), Err(ViewFailure::OutOfView));
    let far = Isometry3::translation(0.0, 0.0, 0.8);
    assert_eq!(check(&v, &far), Err(ViewFailure::Behind));
}

#[test]
fn box_between_camera_and_target_occludes() {
    let v = view(&[boxed([0.0, 0.0, 0.25], [0.02, 0.02, 0.02])], false);
    assert_eq!(
        check(&v, &Isometry3::identity()),
        Err(ViewFailure::Occluded(0))
    );
    // beside the line of sight
    let v = view(&[boxed([0.3, 0.0, 0.25], [0.02, 0.02, 0.02])], false);
    assert_eq!(check(&v, &Isometry3::identity()), Ok(()));
}

#[test]
fn vertices_behind_the_camera_do_not_hide_an_occluder() {
    // a pole along the optical axis from 0.3 m behind the camera to 0.2 m in front of it, off to
    // the side at the back: naive projection of its back vertices (Z < 0) mirrors them to the
    // other side of the image. Only its front part, clipped at the near plane, counts: it covers
    // the target's centre.
    let mut pole = boxed([0.0, 0.0, -0.05], [0.01, 0.01, 0.25]);
    pole.pose = Isometry3::from_parts(
        nalgebra::Translation3::new(0.0, 0.0, -0.05),
        UnitQuaternion::from_axis_angle(&Vector3::y_axis(), 0.05),
    );
    let v = view(&[pole], false);
    assert_eq!(
        check(&v, &Isometry3::identity()),
        Err(ViewFailure::Occluded(0))
    );
    // and a box wholly behind the camera never occludes
    let v = view(&[boxed([0.0, 0.0, -0.3], [0.2, 0.2, 0.1])], false);
    assert_eq!(check(&v, &Isometry3::identity()), Ok(()));
}

#[test]
fn box_behind_the_target_plane_does_not_occlude() {
    let v = view(&[boxed([0.0, 0.0, 0.7], [0.5, 0.5, 0.1])], false);
    assert_eq!(check(&v, &Isometry3::identity()), Ok(()));
    // straddling the plane: its front part hides the target
    let v = view(&[boxed([0.0, 0.0, 0.5], [0.03, 0.03, 0.1])], false);
    assert_eq!(
        check(&v, &Isometry3::identity()),
        Err(ViewFailure::Occluded(0))
    );
}

#[test]
fn geometric_verification_checks_the_features_only() {
    // a small box in front of the target's centre: it overlaps the target's hull (method 1) but
    // hides no corner (method 2)
    let obs = [boxed([0.0, 0.0, 0.3], [0.02, 0.02, 0.01])];
    assert_eq!(
        check(&view(&obs, false), &Isometry3::identity()),
        Err(ViewFailure::Occluded(0))
    );
    assert_eq!(check(&view(&obs, true), &Isometry3::identity()), Ok(()));
    // one in front of a corner: both methods
    let obs = [boxed([0.06, 0.06, 0.3], [0.02, 0.02, 0.01])];
    assert_eq!(
        check(&view(&obs, false), &Isometry3::identity()),
        Err(ViewFailure::Occluded(0))
    );
    assert_eq!(
        check(&view(&obs, true), &Isometry3::identity()),
        Err(ViewFailure::Occluded(0))
    );
}

/// The step rule's points (`View::obstacle_px`): a box at half the target's depth moves twice
/// as far in the image as the target's features when the camera slides sideways, which is why
/// the step between checked states bounds the box's vertices too (`planner::checker`). Vertices
/// behind the camera are not imaged and do not set the step.
#[test]
fn a_box_at_half_the_target_s_depth_moves_twice_as_far_in_the_image() {
    use planner::checker::max_motion;
    // beside the line of sight, so no state is occluded
    let v = view(&[boxed([0.25, 0.0, 0.25], [0.01, 0.01, 0.01])], false);
    let (a, b) = (
        Isometry3::identity(),
        Isometry3::translation(0.01, 0.0, 0.0),
    );
    let features = max_motion(&v.predict(&a).px, &v.predict(&b).px);
    assert!((features - 1000.0 * 0.01 / 0.5).abs() < 1e-9, "{features}");
    let (oa, ob) = (v.obstacle_px(&a), v.obstacle_px(&b));
    assert_eq!(oa.len(), 8);
    let box_motion = max_motion(&oa, &ob);
    // the box's vertices lie at 0.24-0.26 m: each moves 10 mm * 1000 px / Z
    assert!(
        (box_motion - 1000.0 * 0.01 / 0.24).abs() < 1e-9,
        "{box_motion} px against the features' {features} px"
    );
    assert!(
        box_motion > 2.0 * features * 0.99,
        "{box_motion} vs {features}"
    );

    // a box behind the camera has no image and leaves the step to the features
    let v = view(&[boxed([0.0, 0.0, -0.3], [0.01, 0.01, 0.01])], false);
    assert!(v.obstacle_px(&a).iter().all(|p| p.x.is_nan()));
    assert_eq!(max_motion(&v.obstacle_px(&a), &v.obstacle_px(&b)), 0.0);
}
