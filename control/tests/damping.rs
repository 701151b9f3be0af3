//! The damped least-squares inverse of strong control's image projection
//! (`control::controller::damped_pinv`).

use control::controller::{damped_pinv, DAMPING_BAND_PX_PER_RAD, DAMPING_PX_PER_RAD};
use model::camera::pinv;
use nalgebra::DMatrix;

fn near(a: &DMatrix<f64>, b: &DMatrix<f64>, tol: f64) -> bool {
    (a - b).amax() <= tol * b.amax().max(1.0)
}

#[test]
fn away_from_singularities_it_is_the_pseudo_inverse() {
    // an 8x5 image-joint Jacobian whose smallest singular value is above the band
    let m = DMatrix::from_fn(8, 5, |i, j| {
        ((i * 5 + j) as f64 * 0.7).sin() * 300.0 + if i == j { 900.0 } else { 0.0 }
    });
    let s_min = m.clone().singular_values().min();
    assert!(s_min > DAMPING_BAND_PX_PER_RAD, "{s_min}");
    let d = damped_pinv(&m, DAMPING_PX_PER_RAD, DAMPING_BAND_PX_PER_RAD);
    assert!(near(&d, &pinv(&m, 1e-6), 1e-12));
    // constant damping (band 0) is not
    let c = damped_pinv(&m, DAMPING_PX_PER_RAD, 0.0);
    assert!(!near(&c, &pinv(&m, 1e-6), 1e-9));
}

#[test]
fn near_a_singularity_the_joint_rates_stay_bounded() {
    // a joint that hardly moves the image (the stretched elbow): sigma = 1e-3 px/rad
    let m = DMatrix::from_row_slice(2, 2, &[4000.0, 0.0, 0.0, 1e-3]);
    let demand = nalgebra::DVector::from_column_slice(&[40.0, 10.0]);
    let plain = pinv(&m, 1e-9) * &demand;
    assert!(plain[1] > 1e3, "the plain inverse asks {} rad/s", plain[1]);
    let d = damped_pinv(&m, DAMPING_PX_PER_RAD, DAMPING_BAND_PX_PER_RAD) * &demand;
    assert!(d[1].abs() < 1e-3, "{}", d[1]);
    // the well-conditioned direction is untouched (to the damping's second order)
    assert!((d[0] - 0.01).abs() < 1e-4, "{}", d[0]);
    // the damping grows smoothly as the smallest singular value falls through the band
    let rate = |s: f64| {
        let m = DMatrix::from_row_slice(2, 2, &[4000.0, 0.0, 0.0, s]);
        (damped_pinv(&m, DAMPING_PX_PER_RAD, DAMPING_BAND_PX_PER_RAD) * &demand)[1]
    };
    let mut prev = 0.0;
    for k in 1..=80 {
        let s = 0.1 * f64::from(k);
        let r = rate(s);
        assert!(r.is_finite() && r <= 10.0 / s + 1e-12);
        assert!((r - prev).abs() < 0.5, "jump at sigma {s}: {prev} -> {r}");
        prev = r;
    }
}

/// The gain `s / (s^2 + mu_eff^2)` the defaults give the weakest direction, as the smallest
/// singular value `s` sweeps through the band: never above `1 / band`, and with a slope of at
/// most `1 / band^2`. A steeper gain makes the joint-rate demand jump as `s` crosses the band
/// (occlusion-spline-40 lost the target that way with `mu = 20`, `band = 6`).
#[test]
fn the_weakest_direction_gain_rises_gently_through_the_band() {
    let gain = |mu: f64, band: f64, s: f64| {
        let m = DMatrix::from_row_slice(2, 2, &[4000.0, 0.0, 0.0, s]);
        damped_pinv(&m, mu, band)[(1, 1)]
    };
    let band = DAMPING_BAND_PX_PER_RAD;
    let ds = band / 1000.0;
    let max_slope = |mu: f64, band_: f64| {
        (1..2000)
            .map(|k| (gain(mu, band_, (k + 1) as f64 * ds) - gain(mu, band_, k as f64 * ds)) / ds)
            .fold(0.0, f64::max)
    };
    for k in 1..2000 {
        let g = gain(DAMPING_PX_PER_RAD, band, k as f64 * ds);
        assert!(
            g <= 1.0 / band + 1e-12,
            "gain {g} at sigma {}",
            k as f64 * ds
        );
    }
    let slope = max_slope(DAMPING_PX_PER_RAD, band);
    assert!(slope <= 1.0 / (band * band) * (1.0 + 1e-6), "slope {slope}");
    // the old defaults (mu 20, band 6) were 21 times steeper at the band
    let old = max_slope(20.0, 6.0);
    assert!(old > 15.0 / 36.0, "slope {old}");
}
