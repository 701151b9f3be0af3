//! Homography estimation, decomposition, disambiguation and transfer on a stated random set.
//!
//! The random set (`random_case`, seeded ChaCha8):
//! - a planar target of 4-8 points: 4 perturbed corners of a square of half-size 0.05-0.15 m
//!   plus 0-4 points uniform inside it (so the points are spread over the plane);
//! - two cameras (desired `*`, initial `i`) at 0.3-1.2 m from the target, within 55 deg of its
//!   normal, aimed near its centre, with a random roll about the optical axis;
//! - kept only when: every point is in front of both cameras and inside both 1388 x 1038 images
//!   (10 px margin), the angle between the plane normal and each optical axis is < 60 deg (no
//!   grazing planes), and `|it_* / d*| >= 0.05` (no near-pure rotations).
//!
//! Intrinsics fx = fy = 1240 px, (cx, cy) = (694, 519): the A102fc with an 8 mm lens (NOTES.md).

use model::homography::{
    closest_normal, decompose, estimate, euclidean, transfer, visible_candidates, Candidate,
    Reconstruction,
};
use model::Intrinsics;
use nalgebra::{
    Isometry3, Matrix3, Point2, Point3, Rotation3, Translation3, UnitQuaternion, Vector3,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

const WIDTH: f64 = 1388.0;
const HEIGHT: f64 = 1038.0;

fn k() -> Intrinsics {
    Intrinsics {
        fx: 1240.0,
        fy: 1240.0,
        cx: 694.0,
        cy: 519.0,
    }
}

struct Case {
    /// Truth: `M_i = i_t_star * M_*`.
    i_t_star: Isometry3<f64>,
    /// Unit plane normal in the desired frame, `n* . M_* = d*`.
    n_star: Vector3<f64>,
    d_star: f64,
    p_star: Vec<Point2<f64>>,
    p_i: Vec<Point2<f64>>,
    /// Depths of the points in the desired frame.
    z_star: Vec<f64>,
    /// The points in the initial frame.
    m_i_true: Vec<Point3<f64>>,
}

/// Camera pose in the world (`w_t_c`) at `eye`, optical axis towards `aim`, rolled by `roll`.
fn look_at(eye: &Point3<f64>, aim: &Point3<f64>, roll: f64) -> Isometry3<f64> {
    let z = (aim - eye).normalize();
    let up = if z.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    let x = up.cross(&z).normalize();
    let y = z.cross(&x);
    let r = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x, y, z]))
        * Rotation3::from_axis_angle(&Vector3::z_axis(), roll);
    Isometry3::from_parts(
        Translation3::from(eye.coords),
        UnitQuaternion::from_rotation_matrix(&r),
    )
}

fn project(m: &Point3<f64>) -> Point2<f64> {
    k().project(m)
}

fn inside(p: &Point2<f64>) -> bool {
    p.x > 10.0 && p.x < WIDTH - 10.0 && p.y > 10.0 && p.y < HEIGHT - 10.0
}

fn random_camera(rng: &mut ChaCha8Rng, half: f64) -> Isometry3<f64> {
    let polar = rng.gen_range(0.0..55f64.to_radians());
    let azim = rng.gen_range(-std::f64::consts::PI..std::f64::consts::PI);
    let dist = rng.gen_range(0.3..1.2);
    let dir = Vector3::new(
        polar.sin() * azim.cos(),
        polar.sin() * azim.sin(),
        polar.cos(),
    );
    let eye = Point3::from(dir * dist);
    let aim = Point3::new(
        rng.gen_range(-0.3..0.3) * half,
        rng.gen_range(-0.3..0.3) * half,
        0.0,
    );
    look_at(
        &eye,
        &aim,
        rng.gen_range(-std::f64::consts::PI..std::f64::consts::PI),
    )
}

fn random_case(rng: &mut ChaCha8Rng) -> Case {
    loop {
        // Target on the world plane z = 0.
        let half = rng.gen_range(0.05..0.15);
        let n_extra = rng.gen_range(0..=4);
        let mut pts_w = Vec::new();
        for (sx, sy) in [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)] {
            pts_w.push(Point3::new(
                half * (sx + rng.gen_range(-0.3..0.3)),
                half * (sy + rng.gen_range(-0.3..0.3)),
                0.0,
            ));
        }
        for _ in 0..n_extra {
            pts_w.push(Point3::new(
                rng.gen_range(-half..half),
                rng.gen_range(-half..half),
                0.0,
            ));
        }
        let w_t_star = random_camera(rng, half);
        let w_t_i = random_camera(rng, half);
        let s_t_w = w_t_star.inverse();
        let i_t_w = w_t_i.inverse();
        let m_star: Vec<_> = pts_w.iter().map(|p| s_t_w * p).collect();
        let m_i: Vec<_> = pts_w.iter().map(|p| i_t_w * p).collect();
        if m_star.iter().chain(&m_i).any(|m| m.z < 0.05) {
            continue;
        }
        // Plane normal in the desired frame, oriented so that d* > 0.
        let mut n_star = s_t_w.rotation * Vector3::z();
        let mut d_star = n_star.dot(&m_star[0].coords);
        if d_star < 0.0 {
            n_star = -n_star;
            d_star = -d_star;
        }
        let i_t_star = i_t_w * w_t_star;
        let n_i = i_t_star.rotation * n_star;
        // No grazing planes: the normal within 60 deg of each optical axis.
        let cos60 = 60f64.to_radians().cos();
        if n_star.z.abs() < cos60 || n_i.z.abs() < cos60 {
            continue;
        }
        // No near-pure rotations.
        if i_t_star.translation.vector.norm() / d_star < 0.05 {
            continue;
        }
        let p_star: Vec<_> = m_star.iter().map(project).collect();
        let p_i: Vec<_> = m_i.iter().map(project).collect();
        if !p_star.iter().chain(&p_i).all(inside) {
            continue;
        }
        return Case {
            i_t_star,
            n_star,
            d_star,
            z_star: m_star.iter().map(|m| m.z).collect(),
            p_star,
            p_i,
            m_i_true: m_i,
        };
    }
}

fn normalized(p: &[Point2<f64>], k: &Intrinsics) -> Vec<Vector3<f64>> {
    p.iter()
        .map(|p| {
            let m = k.normalize(p);
            Vector3::new(m.x, m.y, 1.0)
        })
        .collect()
}

/// Rotation angle (rad), accurate near 0 (`Rotation3::angle` uses `acos` of the trace, which
/// loses half the digits there).
fn angle(r: &Rotation3<f64>) -> f64 {
    let q = UnitQuaternion::from_rotation_matrix(r);
    2.0 * q.imag().norm().atan2(q.w.abs())
}

/// (rotation error in rad, `|t/d - t/d_true|`, normal error in rad) of a candidate.
fn errors(c: &Candidate, case: &Case) -> (f64, f64, f64) {
    let r_true = case.i_t_star.rotation.to_rotation_matrix();
    let rot = angle(&(c.r.inverse() * r_true));
    let t = (c.t_over_d - case.i_t_star.translation.vector / case.d_star).norm();
    let n = c.n.cross(&case.n_star).norm().atan2(c.n.dot(&case.n_star));
    (rot, t, n)
}

fn best<'a>(cands: &'a [Candidate], case: &Case) -> Option<(&'a Candidate, (f64, f64, f64))> {
    cands
        .iter()
        .map(|c| (c, errors(c, case)))
        .min_by(|a, b| (a.1 .0 + a.1 .1).total_cmp(&(b.1 .0 + b.1 .1)))
}

fn candidates(p_star: &[Point2<f64>], p_i: &[Point2<f64>]) -> Vec<Candidate> {
    let g = estimate(p_star, p_i).expect("well-conditioned case");
    decompose(&euclidean(&g, &k()))
}

fn percentile(v: &mut [f64], q: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    let i = ((v.len() - 1) as f64 * q).round() as usize;
    v[i]
}

#[test]
fn homography_noiseless_one_candidate_is_exact() {
    let mut rng = ChaCha8Rng::seed_from_u64(20240501);
    let mut worst = (0.0f64, 0.0f64, 0.0f64);
    for _ in 0..1000 {
        let case = random_case(&mut rng);
        // Eq. 3.1: alpha_j > 0 with the sign estimate() returns.
        let g = estimate(&case.p_star, &case.p_i).unwrap();
        for (ps, pi) in case.p_star.iter().zip(&case.p_i) {
            let (q, alpha) = transfer(&g, ps);
            assert!(alpha > 0.0 && (q - pi).norm() < 1e-8);
        }
        let cands = candidates(&case.p_star, &case.p_i);
        assert_eq!(cands.len(), 4, "4 candidates in general");
        let (_, e) = best(&cands, &case).unwrap();
        worst = (worst.0.max(e.0), worst.1.max(e.1), worst.2.max(e.2));
    }
    eprintln!(
        "noiseless worst: rotation {:.2e} rad, t/d {:.2e}, normal {:.2e} rad",
        worst.0, worst.1, worst.2
    );
    assert!(
        worst.0 < 1e-9 && worst.1 < 1e-9 && worst.2 < 1e-9,
        "{worst:?}"
    );
}

#[test]
fn homography_visibility_keeps_truth_and_at_most_two() {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let (mut one, mut two) = (0, 0);
    let (mut hint_z_ok, mut hint_noisy_ok) = (0, 0);
    let n_cases = 1000;
    for _ in 0..n_cases {
        let case = random_case(&mut rng);
        let cands = candidates(&case.p_star, &case.p_i);
        let vis = visible_candidates(
            &cands,
            &normalized(&case.p_star, &k()),
            &normalized(&case.p_i, &k()),
        );
        assert!(!vis.is_empty() && vis.len() <= 2, "{} visible", vis.len());
        let (_, e) = best(&vis, &case).unwrap();
        assert!(
            e.0 < 1e-9 && e.1 < 1e-9,
            "the true candidate was filtered out"
        );
        match vis.len() {
            1 => one += 1,
            _ => two += 1,
        }
        // The choice by a normal hint: the exact normal always picks the truth ...
        let chosen = closest_normal(&vis, &case.n_star).unwrap();
        let e = errors(&chosen, &case);
        assert!(e.0 < 1e-9 && e.1 < 1e-9);
        // ... the fronto-parallel guess +z and a 20 deg-off guess only sometimes.
        let z = closest_normal(&vis, &Vector3::z()).unwrap();
        if errors(&z, &case).0 < 1e-6 {
            hint_z_ok += 1;
        }
        let axis = Vector3::new(rng.gen_range(-1.0..1.0), rng.gen_range(-1.0..1.0), 0.0)
            .cross(&case.n_star)
            .normalize();
        let off =
            Rotation3::from_axis_angle(&nalgebra::Unit::new_normalize(axis), 20f64.to_radians())
                * case.n_star;
        if errors(&closest_normal(&vis, &off).unwrap(), &case).0 < 1e-6 {
            hint_noisy_ok += 1;
        }
    }
    eprintln!(
        "visible: 1 candidate in {one}, 2 in {two} of {n_cases}; hint +z picks the truth in \
         {hint_z_ok}, a 20 deg-off hint in {hint_noisy_ok}"
    );
    assert!(two > 0, "the random set never exercises the ambiguity");
}

/// The smaller side of the bounding box of the points (px).
fn extent(p: &[Point2<f64>]) -> f64 {
    let span = |f: fn(&Point2<f64>) -> f64| {
        let v = p.iter().map(f);
        v.clone().fold(f64::MIN, f64::max) - v.fold(f64::MAX, f64::min)
    };
    span(|q| q.x).min(span(|q| q.y))
}

#[test]
fn homography_noise_half_pixel_error_bound() {
    // 0.5 px Gaussian noise on every coordinate of both images. The candidate compared is the
    // visible one closest to the true normal (the choice is tested apart above; the best of all
    // four candidates gives the same figures to within 1 %).
    //
    // Measured with this seed over 1000 cases: rotation error median 1.14 deg, p95 5.26 deg,
    // max 16.1 deg; |t/d error| median 0.024, p95 0.117, max 0.59. Cases whose target spans at
    // least 300 px (bounding-box side) in both images: rotation p95 2.2 deg, |t/d error| p95
    // 0.044. The asserts below carry a small margin over these figures.
    let mut rng = ChaCha8Rng::seed_from_u64(99);
    let noise = Normal::new(0.0, 0.5).unwrap();
    let n_cases = 1000;
    let (mut rot, mut t) = (Vec::new(), Vec::new());
    let (mut rot_big, mut t_big) = (Vec::new(), Vec::new());
    let mut lost = 0;
    for _ in 0..n_cases {
        let case = random_case(&mut rng);
        let mut add = |p: &Point2<f64>| {
            Point2::new(p.x + noise.sample(&mut rng), p.y + noise.sample(&mut rng))
        };
        let p_star: Vec<_> = case.p_star.iter().map(&mut add).collect();
        let p_i: Vec<_> = case.p_i.iter().map(&mut add).collect();
        let cands = candidates(&p_star, &p_i);
        let vis = visible_candidates(&cands, &normalized(&p_star, &k()), &normalized(&p_i, &k()));
        let Some(c) = closest_normal(&vis, &case.n_star) else {
            lost += 1;
            continue;
        };
        let e = errors(&c, &case);
        rot.push(e.0.to_degrees());
        t.push(e.1);
        if extent(&case.p_star).min(extent(&case.p_i)) >= 300.0 {
            rot_big.push(e.0.to_degrees());
            t_big.push(e.1);
        }
    }
    let (r50, t50) = (percentile(&mut rot, 0.5), percentile(&mut t, 0.5));
    let (r95, t95) = (percentile(&mut rot, 0.95), percentile(&mut t, 0.95));
    let (rmax, tmax) = (percentile(&mut rot, 1.0), percentile(&mut t, 1.0));
    let (rb95, tb95) = (percentile(&mut rot_big, 0.95), percentile(&mut t_big, 0.95));
    eprintln!(
        "0.5 px noise, {n_cases} cases, {lost} with no visible candidate: rotation median \
         {r50:.3} p95 {r95:.3} max {rmax:.3} deg; |t/d err| median {t50:.4} p95 {t95:.4} max \
         {tmax:.4}; extent >= 300 px ({} cases): rotation p95 {rb95:.3} deg, t/d p95 {tb95:.4}",
        rot_big.len()
    );
    assert_eq!(lost, 0, "noise emptied the visible set");
    assert!(r95 < 6.0 && t95 < 0.13, "p95: {r95} deg, {t95}");
    assert!(rmax < 20.0 && tmax < 0.7, "max: {rmax} deg, {tmax}");
    assert!(rot_big.len() > 300);
    assert!(
        rb95 < 2.5 && tb95 < 0.05,
        "extent >= 300 px p95: {rb95} deg, {tb95}"
    );
    // Noise must show: the errors are not accidentally zero.
    assert!(r50 > 0.1 && t50 > 0.005);
}

#[test]
fn homography_pure_rotation() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    for _ in 0..200 {
        let r = Rotation3::from_scaled_axis(Vector3::new(
            rng.gen_range(-0.3..0.3),
            rng.gen_range(-0.3..0.3),
            rng.gen_range(-0.6..0.6),
        ));
        // Any scene (not even planar): M_i = R M_*.
        let m_star: Vec<_> = (0..6)
            .map(|_| {
                let z = rng.gen_range(0.3..2.0);
                Point3::new(
                    rng.gen_range(-0.25..0.25) * z,
                    rng.gen_range(-0.2..0.2) * z,
                    z,
                )
            })
            .collect();
        let p_star: Vec<_> = m_star.iter().map(project).collect();
        let p_i: Vec<_> = m_star.iter().map(|m| project(&(r * m))).collect();
        let g = estimate(&p_star, &p_i).unwrap();
        let cands = decompose(&euclidean(&g, &k()));
        assert_eq!(cands.len(), 1);
        let c = cands[0];
        assert!(c.is_rotation_only());
        assert_eq!(c.t_over_d, Vector3::zeros());
        assert_eq!(c.n, Vector3::z());
        assert!(angle(&(c.r.inverse() * r)) < 1e-9);
        let vis = visible_candidates(&cands, &normalized(&p_star, &k()), &normalized(&p_i, &k()));
        assert_eq!(vis.len(), 1);
    }
    // A translation of |t/d| = 1e-4 is inside the 1e-3 tolerance: still one rotation candidate.
    let r = Rotation3::from_euler_angles(0.1, -0.2, 0.3);
    let h = r.matrix() + Vector3::new(1e-4, 0.0, 0.0) * Vector3::z().transpose();
    let c = decompose(&h);
    assert_eq!(c.len(), 1);
    assert!(angle(&(c[0].r.inverse() * r)) < 2e-4);
    // ... and |t/d| = 0.05 is not.
    let h = r.matrix() + Vector3::new(0.05, 0.0, 0.0) * Vector3::z().transpose();
    assert_eq!(decompose(&h).len(), 4);
}

#[test]
fn homography_reconstruction_and_transfer() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    for _ in 0..300 {
        let case = random_case(&mut rng);
        let cands = candidates(&case.p_star, &case.p_i);
        let (c, _) = best(&cands, &case).unwrap();
        let rec = Reconstruction::new(c, case.d_star, &k(), &case.p_i).unwrap();

        // Frame i: the points and the plane are the true ones.
        for (m, m_true) in rec.points_initial().iter().zip(&case.m_i_true) {
            assert!((m - m_true).norm() < 1e-9);
        }
        let (n_i, d_i) = rec.plane_initial();
        let n_i_true = case.i_t_star.rotation * case.n_star;
        assert!((n_i - n_i_true).norm() < 1e-9);
        assert!((d_i - n_i_true.dot(&case.m_i_true[0].coords)).abs() < 1e-9);
        // Eq. 3.2: d_i / d* = det(H) of the normalised homography.
        let h = model::homography::normalize(&euclidean(
            &estimate(&case.p_star, &case.p_i).unwrap(),
            &k(),
        ))
        .unwrap();
        assert!((d_i / case.d_star - h.determinant()).abs() < 1e-9);

        // iT*: the true pose (d* true).
        let i_t_star = rec.desired_pose_in_initial();
        assert!((i_t_star.translation.vector - case.i_t_star.translation.vector).norm() < 1e-9);
        assert!(
            angle(&(i_t_star.rotation.inverse() * case.i_t_star.rotation).to_rotation_matrix())
                < 1e-9
        );

        // Identity: the initial image and its depth ratios.
        for ((p, rho), (p_i, m)) in rec
            .image_at(&Isometry3::identity())
            .iter()
            .zip(case.p_i.iter().zip(&case.m_i_true))
        {
            assert!((p - p_i).norm() < 1e-9, "{p} vs {p_i}");
            assert!((rho - m.z / case.d_star).abs() < 1e-9);
        }
        for (rho, m) in rec.depth_ratios_initial().iter().zip(&case.m_i_true) {
            assert!((rho - m.z / case.d_star).abs() < 1e-9);
        }

        // kT_i = iT*^-1: the desired image and rho = Z* / d*.
        let s_t_i = i_t_star.inverse();
        for ((p, rho), (p_s, z)) in rec
            .image_at(&s_t_i)
            .iter()
            .zip(case.p_star.iter().zip(&case.z_star))
        {
            assert!((p - p_s).norm() < 1e-7, "{p} vs {p_s}");
            assert!((rho - z / case.d_star).abs() < 1e-9);
        }

        // Literal Eq. 3.5 + 3.6 against image_at, and Eq. 3.3 (corrected) against its rho, at a
        // random pose near the desired one.
        let k_t_s = Isometry3::from_parts(
            Translation3::new(
                rng.gen_range(-0.05..0.05),
                rng.gen_range(-0.05..0.05),
                rng.gen_range(-0.05..0.05),
            ),
            UnitQuaternion::from_scaled_axis(Vector3::new(
                rng.gen_range(-0.1..0.1),
                rng.gen_range(-0.1..0.1),
                rng.gen_range(-0.1..0.1),
            )),
        );
        let k_t_i = k_t_s * s_t_i;
        let g_k = rec.homography_at(&k_t_i);
        let img = rec.image_at(&k_t_i);
        let mut m_k = Vec::new();
        for ((p_k, rho), (p_i, m_i)) in img.iter().zip(case.p_i.iter().zip(&case.m_i_true)) {
            assert!(*rho > 0.0);
            let (q, alpha) = transfer(&g_k, p_i);
            assert!((q - p_k).norm() < 1e-7, "Eq. 3.6 {q} vs image_at {p_k}");
            // alpha_k = Z_k / Z_i.
            assert!((alpha - rho * case.d_star / m_i.z).abs() < 1e-9);
            let m = k().normalize(&q);
            m_k.push(Vector3::new(m.x, m.y, 1.0));
        }
        for (r3, (_, rho)) in rec.depth_ratios_at(&k_t_i, &m_k).iter().zip(&img) {
            assert!((r3 - rho).abs() < 1e-9, "Eq. 3.3 {r3} vs {rho}");
        }
        let (n_k, d_k) = rec.plane_at(&k_t_i);
        for (m, (_, rho)) in m_k.iter().zip(&img) {
            assert!((d_k / case.d_star / n_k.dot(m) - rho).abs() < 1e-9);
        }
    }
}

#[test]
fn homography_eq_3_4_relative_pose() {
    // Eq. 3.4 corrected (NOTES.md): kR_i = bR_k^T bR_i, kt_i = bR_k^T (bt_i - bt_k), i.e.
    // k_t_i = b_t_k^-1 b_t_i. The printed kR_i = bR_k^T bR_i^T disagrees.
    let b_t_i = Isometry3::new(Vector3::new(0.5, 0.1, 0.3), Vector3::new(0.3, -0.5, 1.0));
    let b_t_k = Isometry3::new(Vector3::new(0.4, -0.2, 0.35), Vector3::new(-0.2, 0.7, 0.1));
    let k_t_i = b_t_k.inverse() * b_t_i;
    let (rk, ri) = (
        b_t_k.rotation.to_rotation_matrix(),
        b_t_i.rotation.to_rotation_matrix(),
    );
    let r = rk.inverse() * ri;
    let t = rk.inverse() * (b_t_i.translation.vector - b_t_k.translation.vector);
    assert!((k_t_i.rotation.to_rotation_matrix().matrix() - r.matrix()).norm() < 1e-12);
    assert!((k_t_i.translation.vector - t).norm() < 1e-12);
    let printed = rk.inverse() * ri.inverse();
    assert!((printed.matrix() - r.matrix()).norm() > 0.1);
}

#[test]
fn homography_both_visible_candidates_reproduce_the_desired_image() {
    // Every exact decomposition gives the same H, so each visible candidate predicts the
    // measured desired image at its own desired pose: the images alone cannot choose.
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let mut checked = 0;
    for _ in 0..100 {
        let case = random_case(&mut rng);
        let cands = candidates(&case.p_star, &case.p_i);
        let vis = visible_candidates(
            &cands,
            &normalized(&case.p_star, &k()),
            &normalized(&case.p_i, &k()),
        );
        for c in &vis {
            let rec = Reconstruction::new(c, case.d_star, &k(), &case.p_i).unwrap();
            let img = rec.image_at(&rec.desired_pose_in_initial().inverse());
            for ((p, _), q) in img.iter().zip(&case.p_star) {
                assert!((p - q).norm() < 1e-6);
            }
            checked += 1;
        }
    }
    assert!(checked > 100);
}
