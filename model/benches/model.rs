//! `cargo bench -p model`: ns per call of FK, IK, the Jacobian, and the interaction matrix with
//! its pseudo-inverse for 4 points. A plain harness (no criterion): each case runs for about
//! 0.5 s after a warm-up and prints the median of 5 batches.

use model::camera::{interaction_matrix, pinv};
use model::{Robot, Vec5};
use nalgebra::Point2;
use std::hint::black_box;
use std::time::{Duration, Instant};

fn bench<F: FnMut()>(name: &str, mut f: F) {
    // warm-up and batch sizing
    let mut n = 1u64;
    loop {
        let t = Instant::now();
        for _ in 0..n {
            f();
        }
        if t.elapsed() > Duration::from_millis(20) {
            break;
        }
        n *= 2;
    }
    let mut per_call: Vec<f64> = (0..5)
        .map(|_| {
            let t = Instant::now();
            for _ in 0..n {
                f();
            }
            t.elapsed().as_nanos() as f64 / n as f64
        })
        .collect();
    per_call.sort_by(f64::total_cmp);
    println!(
        "{name:<40} {:>10.1} ns/call  ({n} calls per batch)",
        per_call[2]
    );
}

fn main() {
    let r = Robot::crs_a255(0.008);
    let qs: Vec<Vec5> = (0..64)
        .map(|i| {
            let s = i as f64 / 64.0;
            Vec5::new(0.3 * s - 0.1, 0.2 + s, -0.5 - s, -0.4 + 0.3 * s, 0.7 * s)
        })
        .collect();
    let poses: Vec<_> = qs.iter().map(|q| r.fk(q)).collect();
    let mut i = 0usize;
    bench("fk (camera pose)", || {
        i = (i + 1) & 63;
        black_box(r.fk(black_box(&qs[i])));
    });
    bench("jacobian_camera (6x5)", || {
        i = (i + 1) & 63;
        black_box(r.jacobian_camera(black_box(&qs[i])));
    });
    bench("ik_all (every branch in the limits)", || {
        i = (i + 1) & 63;
        black_box(r.ik_all(black_box(&poses[i]), None).unwrap());
    });
    bench("ik_nearest (branch nearest a seed)", || {
        i = (i + 1) & 63;
        black_box(r.ik_nearest(black_box(&poses[i]), &qs[i]).unwrap());
    });
    let k = model::Intrinsics {
        fx: 1240.0,
        fy: 1240.0,
        cx: 694.0,
        cy: 519.0,
    };
    let px = [
        Point2::new(500.0, 400.0),
        Point2::new(800.0, 420.0),
        Point2::new(790.0, 650.0),
        Point2::new(510.0, 640.0),
    ];
    let z = [0.4, 0.42, 0.45, 0.43];
    bench("interaction matrix + pinv (4 points)", || {
        let l = interaction_matrix(&k, black_box(&px), black_box(&z));
        black_box(pinv(&l, 1e-6));
    });
}
