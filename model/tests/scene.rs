//! Collision scene: contacts, clearance, floor, self collision and occlusion rays.

use model::robot::Robot;
use model::scene::{Body, Contact, Obstacle, Scene, OCCLUSION_EPSILON_M};
use model::Vec5;
use nalgebra::{Isometry3, Point3, Rotation3, UnitQuaternion, Vector3};
use parry3d_f64::query;
use parry3d_f64::shape::{Capsule, Cuboid, Shape};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn robot() -> Robot {
    Robot::crs_a255(0.008)
}

fn deg(v: [f64; 5]) -> Vec5 {
    Vec5::from_fn(|i, _| v[i].to_radians())
}

fn origin(f: &Isometry3<f64>) -> Point3<f64> {
    Point3::from(f.translation.vector)
}

fn random_q(robot: &Robot, rng: &mut ChaCha8Rng) -> Vec5 {
    Vec5::from_fn(|i, _| rng.gen_range(robot.lower[i]..=robot.upper[i]))
}

/// A box whose face (normal `n`, the box's local +z... -z side) lies `gap` beyond the surface of
/// the forearm capsule at its middle, at `q`: the face is perpendicular to `n` and the box
/// extends away from the forearm.
fn box_beside_forearm(robot: &Robot, q: &Vec5, gap: f64) -> Obstacle {
    let f = robot.link_frames(q);
    let (a, b) = (origin(&f[2]), origin(&f[3]));
    let r = robot.links[1].radius;
    let axis = (b - a).normalize();
    // z2 is the elbow axis: perpendicular to the forearm
    let n = f[2].rotation * Vector3::z();
    assert!(axis.dot(&n).abs() < 1e-12);
    let m = a + (b - a) * 0.5;
    let h = Vector3::new(0.02, 0.03, 0.01);
    // box axes: x along the forearm, z along n
    let rot = Rotation3::from_basis_unchecked(&[axis, n.cross(&axis), n]);
    let center = m + n * (r + gap + h.z);
    Obstacle::new(center, h, UnitQuaternion::from_rotation_matrix(&rot))
}

const Q_SIDE: [f64; 5] = [20.0, 40.0, -70.0, 10.0, 30.0];

#[test]
fn scene_capsule_touching_a_box_collides_one_mm_away_does_not() {
    let robot = robot();
    let q = deg(Q_SIDE);
    // 1 nm penetration: touching
    let scene = Scene::new(vec![box_beside_forearm(&robot, &q, -1e-9)], Some(0.0));
    assert_eq!(
        scene.first_contact(&robot, &q),
        Some(Contact::Obstacle {
            body: Body::Link(1),
            obstacle: 0
        })
    );
    assert!(scene.collides(&robot, &q));
    assert!(scene.clearance(&robot, &q) <= 0.0);
    // exactly touching: distance 0 up to rounding
    let scene = Scene::new(vec![box_beside_forearm(&robot, &q, 0.0)], Some(0.0));
    assert!(scene.clearance(&robot, &q).abs() < 1e-12);
    // 1 mm away
    let scene = Scene::new(vec![box_beside_forearm(&robot, &q, 1e-3)], Some(0.0));
    assert_eq!(scene.first_contact(&robot, &q), None);
    let c = scene.clearance(&robot, &q);
    assert!((c - 1e-3).abs() < 1e-9, "clearance {c}");
}

#[test]
fn scene_camera_body_hitting_a_box() {
    let robot = robot();
    let q = Vec5::zeros();
    let lens_z = robot.fk(&q).translation.z;
    let h = Vector3::new(0.05, 0.05, 0.01);
    let under = |top: f64| {
        Scene::new(
            vec![Obstacle::new(
                Point3::new(0.508, 0.0, top - h.z),
                h,
                UnitQuaternion::identity(),
            )],
            Some(0.0),
        )
    };
    let s = under(lens_z + 1e-3);
    assert_eq!(
        s.first_contact(&robot, &q),
        Some(Contact::Obstacle {
            body: Body::Camera,
            obstacle: 0
        })
    );
    assert!(s.clearance(&robot, &q) <= 0.0);
    let s = under(lens_z - 1e-3);
    assert_eq!(s.first_contact(&robot, &q), None);
    assert!((s.clearance(&robot, &q) - 1e-3).abs() < 1e-9);

    // a box beside the camera, turned 30 deg about z: face-to-face with the camera's side
    // after the camera rolls by the same angle (q5 turns the box about the optical axis)
    let q = deg([0.0, 0.0, 0.0, 0.0, 30.0]);
    let f5 = robot.link_frames(&q)[5];
    let cb = robot.camera_body;
    let cam_center = f5 * Point3::from(cb.center);
    let side = f5.rotation * Vector3::x();
    let gap = 0.004;
    let hb = Vector3::new(0.01, 0.02, 0.02);
    let obstacle = Obstacle::new(
        cam_center + side * (cb.half_extents.x + gap + hb.x),
        hb,
        f5.rotation,
    );
    let s = Scene::new(vec![obstacle], None);
    assert!((s.clearance(&robot, &q) - gap).abs() < 1e-9);
    // roll the camera by 45 deg more: its corner swings into the box
    let q2 = deg([0.0, 0.0, 0.0, 0.0, 75.0]);
    assert_eq!(
        s.first_contact(&robot, &q2),
        Some(Contact::Obstacle {
            body: Body::Camera,
            obstacle: 0
        })
    );
}

#[test]
fn scene_floor_catches_the_arm_but_never_the_base() {
    let robot = robot();
    let floor = Scene::new(vec![], Some(0.0));
    // shoulder at its lowest, forearm pointing down: wrist at z = 0.127 - 0.22 < 0
    let q = deg([0.0, -30.0, -90.0, 0.0, 0.0]);
    let wrist = origin(&robot.link_frames(&q)[3]);
    assert!(wrist.z < -0.05, "{wrist}");
    assert_eq!(
        floor.first_contact(&robot, &q),
        Some(Contact::Floor {
            body: Body::Link(1)
        })
    );
    assert!(floor.clearance(&robot, &q) <= 0.0);
    // the base column capsule reaches z = -base_radius at every q and is never in contact
    let q0 = Vec5::zeros();
    for fz in [0.0, 0.05, 0.1] {
        let s = Scene::new(vec![], Some(fz));
        assert_eq!(s.first_contact(&robot, &q0), None, "floor at {fz}");
    }
    // a floor above the lens (0.1178 m) catches the camera box
    let s = Scene::new(vec![], Some(0.15));
    assert_eq!(
        s.first_contact(&robot, &q0),
        Some(Contact::Floor { body: Body::Camera })
    );
    // and the floor distance is the camera's lowest vertex over the floor
    let lens_z = robot.fk(&q0).translation.z;
    let s = Scene::new(vec![], Some(0.1));
    assert!((s.clearance(&robot, &q0) - (lens_z - 0.1)).abs() < 1e-12);
}

#[test]
fn scene_built_in_robot_at_ordinary_poses_is_free() {
    let robot = robot();
    let s = Scene::new(vec![], Some(0.0));
    let q0 = Vec5::zeros();
    let cam = robot.fk(&q0).translation.vector;
    assert!((cam - Vector3::new(0.508, 0.0, 0.117_776)).norm() < 1e-12);
    assert_eq!(s.first_contact(&robot, &q0), None);
    // at q = 0 the closest pair is the camera's lens face over the floor
    assert!((s.clearance(&robot, &q0) - 0.117_776).abs() < 1e-9);
    for q in [
        [0.0, 90.0, 0.0, 0.0, 0.0],
        [0.0, 90.0, -90.0, 0.0, 0.0],
        [45.0, 60.0, -100.0, -50.0, 20.0],
        [-120.0, 30.0, -60.0, 30.0, -90.0],
        [170.0, 100.0, -140.0, 60.0, 180.0],
        [0.0, 45.0, 90.0, 45.0, 0.0],
    ] {
        let q = deg(q);
        assert_eq!(s.first_contact(&robot, &q), None, "q = {q:?}");
        assert!(s.clearance(&robot, &q) > 0.0);
    }
}

#[test]
fn scene_self_collision_pairs() {
    let robot = robot();
    let s = Scene::new(vec![], None);
    let cases = [
        // upright upper arm, forearm folded back down beside it, the wrist pitched so the camera
        // points back at the upper arm
        (
            [0.0, 90.0, 150.0, -110.0, 0.0],
            Contact::SelfCollision {
                a: Body::Camera,
                b: Body::Link(0),
            },
        ),
        // forearm folded down in front of the column, the camera turned back into it
        (
            [-22.0, 42.0, -148.0, -12.0, -175.0],
            Contact::SelfCollision {
                a: Body::Camera,
                b: Body::Base,
            },
        ),
        // shoulder lowered, elbow folded back under: the forearm reaches the column
        (
            [-31.0, -5.0, -129.0, -109.0, 96.0],
            Contact::SelfCollision {
                a: Body::Link(1),
                b: Body::Base,
            },
        ),
    ];
    for (q, want) in cases {
        let q = deg(q);
        assert_eq!(s.first_contact(&robot, &q), Some(want), "q = {q:?}");
        assert!(s.clearance(&robot, &q) <= 0.0);
    }
    // the same folded pose with the wrist pitched the other way is free
    assert_eq!(
        s.first_contact(&robot, &deg([0.0, 90.0, 150.0, 110.0, 0.0])),
        None
    );
}

/// Reference clearance over the documented pair list with no pruning: parry's generic
/// `query::distance` (segment cores of the capsules minus their radii: parry's GJK on rounded
/// capsules stops ~1e-7 m early) and the floor from the 8 box vertices.
fn reference_clearance(scene: &Scene, robot: &Robot, q: &Vec5) -> f64 {
    let f = robot.link_frames(q);
    let id = Isometry3::identity();
    let base = Capsule::new(origin(&f[0]), origin(&f[1]), robot.base_radius);
    let links: Vec<Capsule> = robot
        .links
        .iter()
        .map(|l| Capsule::new(origin(&f[l.from_frame]), origin(&f[l.to_frame]), l.radius))
        .collect();
    let cb = robot.camera_body;
    let cam_pose = f[5] * nalgebra::Translation3::from(cb.center);
    let cam = Cuboid::new(cb.half_extents);
    let cam_obstacle = Obstacle {
        pose: cam_pose,
        half_extents: cb.half_extents,
    };
    let dist = |p1: &Isometry3<f64>, s1: &dyn Shape, p2: &Isometry3<f64>, s2: &dyn Shape| {
        query::distance(p1, s1, p2, s2).unwrap()
    };
    // capsule against a posed shape
    let cap =
        |c: &Capsule, p2: &Isometry3<f64>, s2: &dyn Shape| dist(&id, &c.segment, p2, s2) - c.radius;
    let mut best = f64::INFINITY;
    if let Some(fz) = scene.floor_z {
        for c in &links {
            best = best.min(c.segment.a.z.min(c.segment.b.z) - c.radius - fz);
        }
        let minz = cam_obstacle
            .vertices()
            .iter()
            .map(|v| v.z)
            .fold(f64::INFINITY, f64::min);
        best = best.min(minz - fz);
    }
    best = best.min(cap(&base, &cam_pose, &cam));
    for (i, l) in robot.links.iter().enumerate() {
        if l.to_frame <= 2 {
            best = best.min(cap(&links[i], &cam_pose, &cam));
        }
        if l.from_frame >= 2 {
            best = best.min(cap(&links[i], &id, &base.segment) - base.radius);
        }
    }
    for o in &scene.obstacles {
        let bx = Cuboid::new(o.half_extents);
        best = best.min(cap(&base, &o.pose, &bx));
        for c in &links {
            best = best.min(cap(c, &o.pose, &bx));
        }
        best = best.min(dist(&o.pose, &bx, &cam_pose, &cam));
    }
    best
}

fn cluttered_scene() -> Scene {
    let rpy = |r: f64, p: f64, y: f64| {
        UnitQuaternion::from_euler_angles(r.to_radians(), p.to_radians(), y.to_radians())
    };
    Scene::new(
        vec![
            Obstacle::new(
                Point3::new(0.35, 0.2, 0.1),
                Vector3::new(0.05, 0.08, 0.1),
                rpy(0.0, 0.0, 30.0),
            ),
            Obstacle::new(
                Point3::new(-0.2, -0.35, 0.3),
                Vector3::new(0.1, 0.02, 0.15),
                rpy(20.0, -10.0, 45.0),
            ),
            // a 2 mm plate
            Obstacle::new(
                Point3::new(0.3, -0.25, 0.35),
                Vector3::new(0.15, 0.1, 0.001),
                rpy(0.0, 35.0, 0.0),
            ),
            Obstacle::new(
                Point3::new(0.0, 0.45, 0.5),
                Vector3::new(0.2, 0.05, 0.05),
                rpy(5.0, 5.0, 5.0),
            ),
        ],
        Some(0.0),
    )
}

#[test]
fn scene_clearance_positive_exactly_when_free_and_matches_reference() {
    let robot = robot();
    let scene = cluttered_scene();
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let (mut free, mut hit, mut near) = (0, 0, 0);
    for _ in 0..3000 {
        let q = random_q(&robot, &mut rng);
        let c = scene.clearance(&robot, &q);
        let collides = scene.collides(&robot, &q);
        assert_eq!(c > 0.0, !collides, "q = {q:?}, clearance {c}");
        let reference = reference_clearance(&scene, &robot, &q);
        if collides {
            hit += 1;
            // the reference of a penetrating GJK pair is 0, of a closed-form pair negative
            assert!(reference <= 1e-9, "q = {q:?}: {reference}");
        } else {
            free += 1;
            // never above the truth; parry's capsule GJK stops at ~1e-8 relative
            assert!(c <= reference + 1e-12, "q = {q:?}: {c} > {reference}");
            assert!(
                (c - reference).abs() < 1e-7,
                "q = {q:?}: {c} vs {reference}"
            );
            if c < 0.02 {
                near += 1;
            }
        }
    }
    assert!(free > 300 && hit > 300, "free {free}, hit {hit}");
    assert!(near > 30, "near {near}");
}

#[test]
fn scene_clearance_equals_hand_computed_edge_distance() {
    let robot = robot();
    let q = Vec5::zeros();
    // a box turned 45 deg about x under the forearm (z = 0.254, r = 0.035): its top edge is
    // parallel to the forearm, at zc + h sqrt(2)
    let h = 0.03;
    let gap = 0.01;
    let zc = 0.254 - 0.035 - gap - h * std::f64::consts::SQRT_2;
    let o = Obstacle::new(
        Point3::new(0.38, 0.0, zc),
        Vector3::new(0.05, h, h),
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::FRAC_PI_4),
    );
    let s = Scene::new(vec![o], Some(0.0));
    let c = s.clearance(&robot, &q);
    assert!((c - gap).abs() < 1e-9, "clearance {c}");
    // the vertices agree: the two top ones sit on the edge
    let top = o.vertices().iter().map(|v| v.z).fold(f64::MIN, f64::max);
    assert!((top - (zc + h * std::f64::consts::SQRT_2)).abs() < 1e-12);
}

#[test]
fn scene_vertices_follow_the_documented_order() {
    let o = Obstacle::new(
        Point3::new(1.0, 2.0, 3.0),
        Vector3::new(0.1, 0.2, 0.3),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::FRAC_PI_2),
    );
    let v = o.vertices();
    // k = 0: (-hx, -hy, -hz) turned 90 deg about z -> (hy, -hx, -hz)
    assert!((v[0] - Point3::new(1.2, 1.9, 2.7)).norm() < 1e-12);
    // k = 7: (+hx, +hy, +hz) -> (-hy, hx, hz)
    assert!((v[7] - Point3::new(0.8, 2.1, 3.3)).norm() < 1e-12);
    // k = 1: x sign flipped relative to k = 0
    assert!((v[1] - Point3::new(1.2, 2.1, 2.7)).norm() < 1e-12);
}

#[test]
fn scene_occlusion_rays() {
    let eye = Point3::new(0.5, 0.0, 0.6);
    let table = Obstacle::new(
        Point3::new(0.5, 0.0, 0.05),
        Vector3::new(0.2, 0.2, 0.05),
        UnitQuaternion::identity(),
    );
    let blocker = Obstacle::new(
        Point3::new(0.5, 0.0, 0.35),
        Vector3::new(0.03, 0.03, 0.03),
        UnitQuaternion::identity(),
    );
    let behind = Obstacle::new(
        Point3::new(0.5, 0.0, -0.3),
        Vector3::new(0.1, 0.1, 0.1),
        UnitQuaternion::identity(),
    );
    // a corner lying on the table's top face, seen from above and at a slant
    let corner = Point3::new(0.55, 0.02, 0.1);
    let s = Scene::new(vec![table, behind], None);
    assert_eq!(s.occluder(&eye, &corner), None);
    assert_eq!(s.occluder(&Point3::new(1.5, 0.3, 0.15), &corner), None);
    // a corner on the table's edge seen from the side
    let edge = Point3::new(0.7, 0.0, 0.1);
    assert_eq!(s.occluder(&Point3::new(1.0, 0.0, 0.1), &edge), None);
    // the same corner seen through the table from below the other side is occluded
    assert_eq!(s.occluder(&Point3::new(0.0, 0.0, 0.02), &edge), Some(0));
    // a box in between
    let s = Scene::new(vec![table, behind, blocker], None);
    let on_axis = Point3::new(0.5, 0.0, 0.1);
    assert_eq!(s.occluder(&eye, &on_axis), Some(2));
    // a box wholly behind the corner (beyond it along the ray) does not occlude
    let floating = Point3::new(0.5, 0.0, 0.25);
    let s2 = Scene::new(vec![behind, blocker], None);
    assert_eq!(s2.occluder(&eye, &Point3::new(0.6, 0.1, 0.5)), None);
    assert_eq!(s2.occluder(&eye, &floating), Some(1));
    // the nearest of two occluders is reported
    let near = Obstacle::new(
        Point3::new(0.5, 0.0, 0.5),
        Vector3::new(0.02, 0.02, 0.02),
        UnitQuaternion::identity(),
    );
    let s3 = Scene::new(vec![blocker, near], None);
    assert_eq!(s3.occluder(&eye, &on_axis), Some(1));
    // a corner buried less than the epsilon inside a box (its top face `depth` above the
    // corner) is not occluded by it; one buried deeper is
    let just = |depth: f64| {
        Obstacle::new(
            Point3::new(0.5, 0.0, 0.2 + depth - 0.01),
            Vector3::new(0.01, 0.01, 0.01),
            UnitQuaternion::identity(),
        )
    };
    let target = Point3::new(0.5, 0.0, 0.2);
    let s4 = Scene::new(vec![just(0.5 * OCCLUSION_EPSILON_M)], None);
    assert_eq!(s4.occluder(&eye, &target), None);
    let s5 = Scene::new(vec![just(2.0 * OCCLUSION_EPSILON_M)], None);
    assert_eq!(s5.occluder(&eye, &target), Some(0));
}

#[test]
fn scene_check_robot_rejects_bad_link_frames() {
    let mut r = robot();
    assert!(Scene::check_robot(&r).is_ok());
    r.links[0].to_frame = 6;
    assert!(Scene::check_robot(&r).is_err());
    // the queries skip it instead of panicking
    let s = Scene::new(vec![], Some(0.0));
    assert_eq!(s.first_contact(&r, &Vec5::zeros()), None);
    let mut r = robot();
    r.base_radius = -0.1;
    assert!(Scene::check_robot(&r).is_err());
}

#[test]
fn scene_non_finite_q_is_a_contact() {
    let robot = robot();
    let s = Scene::new(vec![], Some(0.0));
    let q = Vec5::new(0.0, f64::NAN, 0.0, 0.0, 0.0);
    assert!(s.collides(&robot, &q));
    assert!(s.clearance(&robot, &q) <= 0.0);
    let s = Scene::new(vec![], None);
    assert!(s.collides(&robot, &q));
}

/// Timing (not an assertion): `cargo test -p model --release --test scene -- --ignored --nocapture`.
#[test]
#[ignore]
fn scene_timing() {
    let robot = robot();
    let one = Scene::new(
        vec![Obstacle::new(
            Point3::new(0.35, 0.0, 0.2),
            Vector3::new(0.1, 0.1, 0.1),
            UnitQuaternion::identity(),
        )],
        Some(0.0),
    );
    let many = cluttered_scene();
    let none = Scene::new(vec![], Some(0.0));
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let qs: Vec<Vec5> = (0..100_000).map(|_| random_q(&robot, &mut rng)).collect();
    let time = |name: &str, f: &dyn Fn(&Vec5) -> f64| {
        // the machine is shared: best of 7 rounds
        let mut ns = f64::INFINITY;
        let mut acc = 0.0;
        for _ in 0..7 {
            let t = std::time::Instant::now();
            acc = 0.0;
            for q in &qs {
                acc += f(q);
            }
            ns = ns.min(t.elapsed().as_nanos() as f64 / qs.len() as f64);
        }
        println!("{name}: {ns:.0} ns/call ({acc:.3})");
    };
    time("link_frames", &|q| robot.link_frames(q)[5].translation.z);
    time("collides, floor only", &|q| {
        none.collides(&robot, q) as u8 as f64
    });
    time("clearance, floor only", &|q| none.clearance(&robot, q));
    time("collides, 1 box + floor", &|q| {
        one.collides(&robot, q) as u8 as f64
    });
    time("clearance, 1 box + floor", &|q| one.clearance(&robot, q));
    time("collides, 4 boxes + floor", &|q| {
        many.collides(&robot, q) as u8 as f64
    });
    time("clearance, 4 boxes + floor", &|q| many.clearance(&robot, q));
    let eye = Point3::new(0.5, 0.0, 0.6);
    time("occluder, 4 boxes", &|q| {
        many.occluder(&eye, &Point3::new(q[0] * 0.1, q[1] * 0.1, 0.0))
            .map_or(0.0, |i| i as f64)
    });
}

/// The base column does not move, so a box 2 mm beside it limits no configuration's clearance
/// (every planned state would otherwise be inside a 15 mm margin), while a box into it collides.
#[test]
fn a_box_beside_the_static_base_counts_only_when_it_touches() {
    let r = robot();
    let q = deg([0.0, 60.0, 30.0, -60.0, 0.0]);
    let free = Scene::new(vec![], None).clearance(&r, &q);
    let beside = |gap: f64| {
        Obstacle::new(
            Point3::new(-(r.base_radius + gap + 0.02), 0.0, 0.05),
            Vector3::new(0.02, 0.02, 0.02),
            UnitQuaternion::identity(),
        )
    };
    let near = Scene::new(vec![beside(0.002)], None);
    assert!(!near.collides(&r, &q));
    assert!(
        near.clearance(&r, &q) > 0.015,
        "{} (free {free})",
        near.clearance(&r, &q)
    );
    let into = Scene::new(vec![beside(-0.005)], None);
    assert!(into.collides(&r, &q));
    assert!(matches!(
        into.first_contact(&r, &q),
        Some(Contact::Obstacle {
            body: Body::Base,
            obstacle: 0
        })
    ));
}
