//! Precision of `se3::exp_twist` (and `se3::log_body`) against a high-precision reference:
//! `data/exp_twist_ref.csv`, the 4x4 matrix exponential of the twist at 80 digits (mpmath),
//! written by `data/gen_exp_twist.py`; theta = |w| from 0 and 1e-12 to pi, |v| <= 1.

use model::se3;
use model::Twist;
use nalgebra::{Isometry3, Matrix3, Rotation3, UnitQuaternion, Vector3};

const REF: &str = include_str!("data/exp_twist_ref.csv");

/// Every entry of R and t within this of the reference (absolute).
const TOL: f64 = 1e-15;

struct Row {
    xi: Twist,
    r: Matrix3<f64>,
    t: Vector3<f64>,
}

fn rows() -> Vec<Row> {
    let rows: Vec<Row> = REF
        .lines()
        .filter(|l| !l.trim().is_empty() && !l.starts_with('#'))
        .map(|l| {
            let x: Vec<f64> = l.split(',').map(|s| s.trim().parse().unwrap()).collect();
            assert_eq!(x.len(), 18, "bad row: {l}");
            Row {
                xi: Twist::from_column_slice(&x[0..6]),
                r: Matrix3::from_row_slice(&x[6..15]),
                t: Vector3::new(x[15], x[16], x[17]),
            }
        })
        .collect();
    assert!(rows.len() > 100, "{} rows", rows.len());
    rows
}

fn theta(xi: &Twist) -> f64 {
    xi.fixed_rows::<3>(3).norm()
}

/// Max absolute entry error of R and t of `exp_twist` against the reference; prints the worst
/// rows.
#[test]
fn exp_twist_matches_high_precision_reference() {
    let mut worst_r = (0.0, 0.0);
    let mut worst_t = (0.0, 0.0);
    let mut failures = Vec::new();
    for row in rows() {
        let g: Isometry3<f64> = se3::exp_twist(&row.xi);
        let er = (g.rotation.to_rotation_matrix().matrix() - row.r).amax();
        let et = (g.translation.vector - row.t).amax();
        let th = theta(&row.xi);
        if er > worst_r.0 {
            worst_r = (er, th);
        }
        if et > worst_t.0 {
            worst_t = (et, th);
        }
        if er > TOL || et > TOL {
            failures.push(format!("theta {th:e}: |dR| {er:e}, |dt| {et:e}"));
        }
    }
    println!(
        "exp_twist max abs error: R {:e} (theta {:e}), t {:e} (theta {:e})",
        worst_r.0, worst_r.1, worst_t.0, worst_t.1
    );
    assert!(
        failures.is_empty(),
        "{} rows beyond {TOL:e}:\n{}",
        failures.len(),
        failures.join("\n")
    );
}

/// The issue's example: xi = [1, 0, 0, 0, 0, 1.1e-8] gives t_y = theta/2 - O(theta^3) = 5.5e-9.
#[test]
fn exp_twist_issue_example() {
    let xi = Twist::from_column_slice(&[1.0, 0.0, 0.0, 0.0, 0.0, 1.1e-8]);
    let t = se3::exp_twist(&xi).translation.vector;
    println!("t = {:?}", t.as_slice());
    assert!((t.y - 5.5e-9).abs() <= 1e-15, "t_y = {:e}", t.y);
    assert!((t.x - 1.0).abs() <= 1e-15, "t_x = {:e}", t.x);
    assert_eq!(t.z, 0.0);
}

/// `log_body` inverts `exp_twist` on the reference poses (theta < pi, where the log is unique).
#[test]
fn log_body_inverts_reference_poses() {
    let mut worst = (0.0, 0.0);
    for row in rows() {
        let th = theta(&row.xi);
        if th > 3.0 {
            continue; // near pi the axis is ill-conditioned in R
        }
        let g = Isometry3::from_parts(
            row.t.into(),
            UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(row.r)),
        );
        let back = se3::log_body(&Isometry3::identity(), &g);
        let e = (back - row.xi).amax();
        if e > worst.0 {
            worst = (e, th);
        }
    }
    println!(
        "log_body max abs error: {:e} (theta {:e})",
        worst.0, worst.1
    );
    assert!(
        worst.0 <= 4.0 * TOL,
        "log_body error {:e} at theta {:e}",
        worst.0,
        worst.1
    );
}
