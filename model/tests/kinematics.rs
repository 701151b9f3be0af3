//! Robot kinematics, camera model and SE(3) tools: golden values and consistency checks.

use model::camera::{interaction_matrix, interaction_matrix_rho, pinv};
use model::se3;
use model::{Camera, Intrinsics, Robot, Twist, Vec5};
use nalgebra::{DMatrix, Isometry3, Point2, Point3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn deg(v: [f64; 5]) -> Vec5 {
    Vec5::from_fn(|i, _| v[i].to_radians())
}

fn assert_vec(a: &Vector3<f64>, b: &Vector3<f64>, tol: f64) {
    assert!((a - b).norm() < tol, "{a:?} != {b:?}");
}

/// Literal Table 2.1 with Eq. 4.1 (lambda = 8 mm, zero offsets).
#[test]
fn golden_q_zero_camera_looks_down() {
    let r = Robot::crs_a255(0.008);
    let t = r.fk(&Vec5::zeros());
    assert_vec(
        &t.translation.vector,
        &Vector3::new(0.508, 0.0, 0.117_776),
        1e-12,
    );
    assert_vec(
        &(t.rotation * Vector3::z()),
        &Vector3::new(0.0, 0.0, -1.0),
        1e-12,
    );
    // the +90 deg turn of Eq. 4.1: image x along base -y, image y along base -x
    assert_vec(
        &(t.rotation * Vector3::x()),
        &Vector3::new(0.0, -1.0, 0.0),
        1e-12,
    );
    assert_vec(
        &(t.rotation * Vector3::y()),
        &Vector3::new(-1.0, 0.0, 0.0),
        1e-12,
    );
}

/// Worked by hand: waist at 90 deg turns the q = 0 pose about base z.
#[test]
fn golden_waist_quarter_turn() {
    let r = Robot::crs_a255(0.008);
    let t = r.fk(&deg([90.0, 0.0, 0.0, 0.0, 0.0]));
    assert_vec(
        &t.translation.vector,
        &Vector3::new(0.0, 0.508, 0.117_776),
        1e-12,
    );
    assert_vec(
        &(t.rotation * Vector3::z()),
        &Vector3::new(0.0, 0.0, -1.0),
        1e-12,
    );
    assert_vec(
        &(t.rotation * Vector3::x()),
        &Vector3::new(1.0, 0.0, 0.0),
        1e-12,
    );
}

/// Worked by hand: shoulder at 90 deg stands the arm upright, the camera looks along base +x
/// from 0.0508 + 0.085424 m in front of the wrist at (0, 0, 0.762).
#[test]
fn golden_arm_upright_looks_forward() {
    let r = Robot::crs_a255(0.008);
    let t = r.fk(&deg([0.0, 90.0, 0.0, 0.0, 0.0]));
    assert_vec(
        &t.translation.vector,
        &Vector3::new(0.136_224, 0.0, 0.762),
        1e-12,
    );
    assert_vec(
        &(t.rotation * Vector3::z()),
        &Vector3::new(1.0, 0.0, 0.0),
        1e-12,
    );
    // and the elbow bent down by 90 deg looks back at the base from the elbow's foot
    let t = r.fk(&deg([0.0, 0.0, -90.0, 0.0, 0.0]));
    assert_vec(
        &t.translation.vector,
        &Vector3::new(0.254 - 0.136_224, 0.0, 0.0),
        1e-12,
    );
    assert_vec(
        &(t.rotation * Vector3::z()),
        &Vector3::new(-1.0, 0.0, 0.0),
        1e-12,
    );
}

fn random_q(r: &Robot, rng: &mut ChaCha8Rng) -> Vec5 {
    Vec5::from_fn(|i, _| rng.gen_range(r.lower[i]..=r.upper[i]))
}

#[test]
fn fk_rotations_are_proper() {
    let r = Robot::crs_a255(0.008);
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    for _ in 0..1000 {
        let q = random_q(&r, &mut rng);
        for f in r.link_frames(&q).iter().chain([r.fk(&q)].iter()) {
            let m = f.rotation.to_rotation_matrix().into_inner();
            assert!((m.transpose() * m - nalgebra::Matrix3::identity()).norm() < 1e-12);
            assert!((m.determinant() - 1.0).abs() < 1e-12);
        }
    }
}

/// For 10 000 random q inside the limits, IK seeded far from q returns q among its branches and
/// FK(IK(FK(q))) = FK(q) within 1e-9.
#[test]
fn ik_round_trip_all_branches() {
    let r = Robot::crs_a255(0.008);
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let mut checked = 0;
    for _ in 0..10_000 {
        let q = random_q(&r, &mut rng);
        let pose = r.fk(&q);
        // a seed far from q: the opposite corner of the joint box
        let seed = Vec5::from_fn(|i, _| {
            if q[i] > 0.5 * (r.lower[i] + r.upper[i]) {
                r.lower[i]
            } else {
                r.upper[i]
            }
        });
        let sols = r.ik_all(&pose, Some(q[0])).expect("reachable");
        assert!(
            sols.iter().any(|s| (s.q - q).norm() < 1e-7),
            "q = {q:?} not among {sols:?}"
        );
        for s in &sols {
            assert!(r.within_limits(&s.q));
            let (dp, da) = se3::pose_residual(&r.fk(&s.q), &pose);
            assert!(
                dp < 1e-9 && da < 1e-9,
                "branch {s:?} misses by {dp} m {da} rad"
            );
            assert!(s.residual_m < 1e-9 && s.residual_rad < 1e-9);
        }
        let near = r.ik_nearest(&pose, &seed).expect("some branch");
        let (dp, da) = se3::pose_residual(&r.fk(&near.q), &pose);
        assert!(dp < 1e-9 && da < 1e-9);
        // seeded at q itself, the nearest branch is q
        let same = r.ik_nearest(&pose, &q).unwrap();
        assert!((same.q - q).norm() < 1e-7);
        checked += 1;
    }
    assert_eq!(checked, 10_000);
}

/// An unreachable pose: IK keeps the camera centre, turns the optical axis into the arm's plane by
/// the smallest angle, and reports that angle as the residual.
#[test]
fn ik_closest_reachable_pose() {
    let r = Robot::crs_a255(0.008);
    let q = deg([10.0, 60.0, -70.0, -20.0, 30.0]);
    let pose = r.fk(&q);
    let tilt = 0.1; // rad, about the camera's own x axis (not generally realisable)
    let axis = pose.rotation * Vector3::x_axis();
    let bad = Isometry3::from_parts(
        pose.translation,
        nalgebra::UnitQuaternion::from_axis_angle(&axis, tilt) * pose.rotation,
    );
    let s = r.ik_nearest(&bad, &q).unwrap();
    assert!(s.residual_m < 1e-9, "centre kept: {}", s.residual_m);
    assert!(
        s.residual_rad > 1e-4 && s.residual_rad <= tilt + 1e-9,
        "{}",
        s.residual_rad
    );
    // the reached optical axis is the projection of the requested one on the arm's plane
    let reached = r.fk(&s.q);
    let phi = reached.translation.y.atan2(reached.translation.x);
    let n = Vector3::new(phi.sin(), -phi.cos(), 0.0);
    let z_req = bad.rotation * Vector3::z();
    let z_proj = (z_req - n * z_req.dot(&n)).normalize();
    assert_vec(&(reached.rotation * Vector3::z()), &z_proj, 1e-9);
}

#[test]
fn ik_out_of_limits_is_an_error() {
    let mut r = Robot::crs_a255(0.008);
    let pose = r.fk(&deg([0.0, 100.0, 0.0, 0.0, 0.0]));
    r.upper[1] = 80f64.to_radians();
    // the other elbow branch may still reach it; forbid both shoulder ranges
    r.lower[1] = 70f64.to_radians();
    assert!(r.ik_nearest(&pose, &Vec5::zeros()).is_err());
}

/// The Jacobian against central finite differences of FK (1e-6).
#[test]
fn jacobian_matches_finite_differences() {
    let r = Robot::crs_a255(0.008);
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    for _ in 0..200 {
        let q = random_q(&r, &mut rng);
        let jb = r.jacobian_base(&q);
        let jc = r.jacobian_camera(&q);
        let t0 = r.fk(&q);
        let h = 1e-6;
        for i in 0..5 {
            let mut qp = q;
            let mut qm = q;
            qp[i] += h;
            qm[i] -= h;
            let (tp, tm) = (r.fk(&qp), r.fk(&qm));
            let v = (tp.translation.vector - tm.translation.vector) / (2.0 * h);
            let w = (tp.rotation * tm.rotation.inverse()).scaled_axis() / (2.0 * h);
            assert!((jb.fixed_view::<3, 1>(0, i) - v).norm() < 1e-6, "v col {i}");
            assert!((jb.fixed_view::<3, 1>(3, i) - w).norm() < 1e-6, "w col {i}");
            // camera frame: the same, rotated into the camera frame
            let r_t = t0.rotation.inverse();
            assert!((jc.fixed_view::<3, 1>(0, i) - r_t * v).norm() < 1e-6);
            assert!((jc.fixed_view::<3, 1>(3, i) - r_t * w).norm() < 1e-6);
        }
    }
}

/// Eq. 2.25 corrected: a pure rotation about the optical centre leaves the camera centre fixed
/// (the printed `-R [t]x` would move it), and the base twist integrates like the camera twist.
#[test]
fn pure_rotation_keeps_camera_centre() {
    let r = Robot::crs_a255(0.008);
    let pose = r.fk(&deg([20.0, 50.0, -60.0, -30.0, 15.0]));
    let xi_c = Twist::new(0.0, 0.0, 0.0, 0.3, -0.2, 0.5);
    let xi_b = se3::twist_camera_to_base(&pose, &xi_c);
    let after = se3::integrate_spatial(&pose, &xi_b, 0.1);
    assert_vec(&after.translation.vector, &pose.translation.vector, 1e-12);
    let body = se3::integrate_body(&pose, &xi_c, 0.1);
    assert!((after.to_homogeneous() - body.to_homogeneous()).norm() < 1e-12);
    // a general twist as well
    let xi_c = Twist::new(0.05, -0.02, 0.1, 0.3, -0.2, 0.5);
    let a = se3::integrate_spatial(&pose, &se3::twist_camera_to_base(&pose, &xi_c), 0.2);
    let b = se3::integrate_body(&pose, &xi_c, 0.2);
    assert!((a.to_homogeneous() - b.to_homogeneous()).norm() < 1e-12);
    // log is the inverse of exp
    let back = se3::log_body(&pose, &b);
    assert!((back - xi_c * 0.2).norm() < 1e-10);
}

fn camera() -> Camera {
    Camera {
        intrinsics: Intrinsics {
            fx: 1240.0,
            fy: 1240.0,
            cx: 694.0,
            cy: 519.0,
        },
        width_px: 1388,
        height_px: 1038,
    }
}

/// The interaction matrix against finite differences of the projection under a small twist.
#[test]
fn interaction_matrix_matches_projection() {
    let cam = camera();
    let pts = [
        Point3::new(0.05, -0.03, 0.4),
        Point3::new(-0.04, 0.02, 0.5),
        Point3::new(0.01, 0.06, 0.35),
        Point3::new(-0.07, -0.05, 0.45),
    ];
    let project = |t: &Isometry3<f64>| -> Vec<Point2<f64>> {
        // t is the new camera pose in the old camera frame
        pts.iter()
            .map(|p| cam.project(&(t.inverse() * p)).unwrap().0)
            .collect()
    };
    let px: Vec<Point2<f64>> = project(&Isometry3::identity());
    let z: Vec<f64> = pts.iter().map(|p| p.z).collect();
    let l = interaction_matrix(&cam.intrinsics, &px, &z);
    let h = 1e-6;
    for c in 0..6 {
        let mut xi = Twist::zeros();
        xi[c] = h;
        let plus = project(&se3::exp_twist(&xi));
        let minus = project(&se3::exp_twist(&(-xi)));
        for j in 0..pts.len() {
            let du = (plus[j].x - minus[j].x) / (2.0 * h);
            let dv = (plus[j].y - minus[j].y) / (2.0 * h);
            assert!(
                (l[(2 * j, c)] - du).abs() < 1e-4 * (1.0 + du.abs()),
                "u {j} {c}"
            );
            assert!(
                (l[(2 * j + 1, c)] - dv).abs() < 1e-4 * (1.0 + dv.abs()),
                "v {j} {c}"
            );
        }
    }
    // the depth-ratio form (Eq. 3.25-3.27) is the same matrix with Z = rho d*
    let d_star = 0.42;
    let rho: Vec<f64> = z.iter().map(|z| z / d_star).collect();
    let l2 = interaction_matrix_rho(&cam.intrinsics, &px, &rho, d_star);
    assert!((l - l2).norm() < 1e-9);
}

#[test]
fn pseudo_inverse_properties() {
    let m = DMatrix::from_fn(8, 6, |i, j| {
        ((i * 7 + j * 3) % 5) as f64 + 0.1 * (i as f64) - (j as f64)
    });
    let p = pinv(&m, 1e-6);
    assert!((&m * &p * &m - &m).norm() < 1e-9);
    assert!((&p * &m * &p - &p).norm() < 1e-9);
    // a rank-deficient matrix: the threshold drops the null direction instead of blowing up
    let mut r = m.clone();
    let c0 = r.column(0).into_owned();
    r.set_column(5, &c0);
    let pr = pinv(&r, 1e-6);
    assert!(pr.norm() < 1e3, "{}", pr.norm());
    assert!((&r * &pr * &r - &r).norm() < 1e-8);
}

#[test]
fn workspace_metric_and_slerp() {
    let a = Isometry3::new(Vector3::new(0.1, 0.2, 0.3), Vector3::new(0.0, 0.0, 0.0));
    let b = Isometry3::new(Vector3::new(0.4, 0.2, 0.7), Vector3::new(0.0, 0.0, 1.2));
    // Eq. 3.17 with the geodesic angle
    let d = se3::workspace_distance(&a, &b, 0.7, 0.3);
    assert!((d - (0.7 * 0.5 + 0.3 * 1.2)).abs() < 1e-12);
    // Eq. 3.19 is not a metric: f(180) > 2 f(90)
    let q0 = nalgebra::UnitQuaternion::identity();
    let q90 = nalgebra::UnitQuaternion::from_euler_angles(0.0, 0.0, std::f64::consts::FRAC_PI_2);
    let q180 = nalgebra::UnitQuaternion::from_euler_angles(0.0, 0.0, std::f64::consts::PI);
    assert!(
        se3::rotation_distance_thesis(&q0, &q180) > 2.0 * se3::rotation_distance_thesis(&q0, &q90)
    );
    // the geodesic angle is additive along a great circle
    let g = |x, y| se3::geodesic_angle(x, y);
    assert!((g(&q0, &q180) - (g(&q0, &q90) + g(&q90, &q180))).abs() < 1e-12);
    // Algorithm 2: evenly spaced, ends exact
    let path = se3::discretize(&a, &b, 8);
    assert_eq!(path.len(), 9);
    assert!((path[0].to_homogeneous() - a.to_homogeneous()).norm() < 1e-12);
    assert!((path[8].to_homogeneous() - b.to_homogeneous()).norm() < 1e-12);
    for w in path.windows(2) {
        let step = se3::workspace_distance(&w[0], &w[1], 0.7, 0.3);
        assert!((step - d / 8.0).abs() < 1e-9);
    }
    // SLERP takes the shorter arc
    let qa = nalgebra::UnitQuaternion::from_euler_angles(0.0, 0.0, 3.0);
    let qb = nalgebra::UnitQuaternion::from_euler_angles(0.0, 0.0, -3.0);
    let mid = se3::slerp(&qa, &qb, 0.5);
    assert!((g(&mid, &q180)).abs() < 1e-9);
}

/// The fast D-H transform equals the matrix printed in Eq. 2.7 (corrected).
#[test]
fn dh_transform_is_eq_2_7() {
    let r = Robot::crs_a255(0.008);
    for row in r.dh.iter() {
        for q in [-2.0, -0.3, 0.0, 0.7, 2.9] {
            let t = row.transform(q);
            let m = t.rotation.to_rotation_matrix().into_inner();
            assert!((m - row.matrix(q)).norm() < 1e-12);
        }
    }
}

/// The elbow branch (`Robot::branch`): the sign of the elbow's sine, the stretched elbow (within
/// 15 deg) on both; the two IK elbow solutions of one pose are on different branches.
#[test]
fn the_two_elbow_solutions_of_a_pose_are_on_different_branches_and_meet_only_stretched() {
    use model::Branch;
    let r = Robot::crs_a255(0.008);
    let up = deg([10.0, 30.0, 60.0, -40.0, 5.0]);
    assert_eq!(r.branch(&up), Branch(1));
    assert_eq!(r.branch(&deg([10.0, 30.0, -60.0, -40.0, 5.0])), Branch(-1));
    assert_eq!(r.branch(&deg([10.0, 30.0, 10.0, -40.0, 5.0])), Branch(0));
    let sols = r.ik_all(&r.fk(&up), None).expect("reachable");
    let branches: Vec<Branch> = sols.iter().map(|s| r.branch(&s.q)).collect();
    assert!(
        branches.contains(&Branch(1)) && branches.contains(&Branch(-1)),
        "{branches:?}"
    );
    assert!(Branch(1).meets(&Branch(0)) && Branch(0).meets(&Branch(-1)));
    assert!(!Branch(1).meets(&Branch(-1)));
    assert_eq!(Branch(-1).to_string(), "elbow down");
}

/// `Robot::keeps_side`: a start inside the stretched band keeps its own side, so it reaches a goal
/// in the band on the other side but not one beyond it (random scenes started at -13 deg and
/// were given goals at +82 deg that the planner refused).
#[test]
fn a_start_inside_the_stretched_band_keeps_its_side_of_the_elbow() {
    let r = Robot::crs_a255(0.008);
    let start = deg([-8.3, 36.8, -13.1, -41.2, 95.6]);
    assert!(!r.keeps_side(&start, &deg([1.3, 39.2, 82.0, -90.3, -169.9])));
    assert!(r.keeps_side(&start, &deg([1.3, 39.2, 9.0, -90.3, -169.9])));
    assert!(r.keeps_side(&start, &deg([1.3, 39.2, -82.0, -90.3, -169.9])));
    // thesis-occlusion: a start at +16 deg converges to a goal at -9 deg
    let up = deg([0.0, 40.0, 16.0, -40.0, 0.0]);
    assert!(r.keeps_side(&up, &deg([0.0, 40.0, -9.0, -40.0, 0.0])));
    assert!(!r.keeps_side(&up, &deg([0.0, 40.0, -45.0, -40.0, 0.0])));
}

/// `Robot::faces`: the waist toward a point's bearing faces it, turned by more than 90 deg it
/// does not.
#[test]
fn the_arm_faces_a_point_within_90_deg_of_its_waist_direction() {
    let r = Robot::crs_a255(0.008);
    let p = Point3::new(0.3, 0.1, 0.0); // bearing 18.4 deg
    assert!(r.faces(&deg([18.0, 30.0, 40.0, -40.0, 0.0]), &p));
    assert!(r.faces(&deg([100.0, 30.0, 40.0, -40.0, 0.0]), &p));
    assert!(!r.faces(&deg([115.0, 30.0, 40.0, -40.0, 0.0]), &p));
    assert!(!r.faces(&deg([-170.0, 30.0, 40.0, -40.0, 0.0]), &p));
}
