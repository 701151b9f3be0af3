//! The reference file's caps and ranges (issue: hardening): the validator accepts each cap and
//! refuses the next value above it, and a spline piece may not leave its channel's range.

use model::reference::{Sample, MAX_SAMPLES, MAX_SEGMENTS};
use model::spline::Segment;
use model::{Intrinsics, Reference};

/// One feature at rest at (320, 240), depth ratio 1, for `segments` pieces of 10 ms.
fn resting(segments: usize) -> Reference {
    let k = Intrinsics {
        fx: 800.0,
        fy: 800.0,
        cx: 320.0,
        cy: 240.0,
    };
    let mut r = Reference::regulation_only(
        "cap",
        &k,
        0.5,
        vec![[320.0, 240.0]],
        vec![[320.0, 240.0]],
        vec![1.0],
    );
    r.regulation_only = false;
    r.segments = (0..segments)
        .map(|i| Segment {
            t0: i as f64 * 0.01,
            t1: (i + 1) as f64 * 0.01,
            a: vec![0.0; 3],
            b: vec![0.0; 3],
            c: vec![0.0; 3],
            d: vec![320.0, 240.0, 1.0],
        })
        .collect();
    r.duration_s = segments as f64 * 0.01;
    r
}

#[test]
fn the_segment_cap_is_accepted_and_one_more_is_refused() {
    let mut r = resting(MAX_SEGMENTS);
    r.validate().expect("at the cap");
    r = resting(MAX_SEGMENTS + 1);
    let e = r.validate().expect_err("above the cap").to_string();
    assert!(e.contains("segments: at most 100000, found 100001"), "{e}");
}

#[test]
fn the_sample_cap_is_accepted_and_one_more_is_refused() {
    let mut r = resting(10);
    let sample = |i: usize| Sample {
        t_s: i as f64 * 0.001,
        q_rad: [0.0; 5],
        s_px: vec![[320.0, 240.0]],
        rho: vec![1.0],
    };
    r.samples = (0..MAX_SAMPLES).map(sample).collect();
    r.validate().expect("at the cap");
    r.samples.push(sample(MAX_SAMPLES));
    let e = r.validate().expect_err("above the cap").to_string();
    assert!(e.contains("samples: at most 400000, found 400001"), "{e}");
}

#[test]
fn a_spline_piece_that_leaves_the_pixel_or_depth_range_is_refused() {
    let mut r = resting(3);
    r.validate().expect("at rest");
    // a cubic coefficient of 1e300 px/s^3 (it tracked on, or hung the SVD, before)
    r.segments[1].a[0] = 1e300;
    let e = r.validate().expect_err("a huge cubic term").to_string();
    assert!(
        e.contains("segment 1, channel 0: the pixel polynomial"),
        "{e}"
    );
    // 1e6 px/s over 10 ms stays inside (1e4 px), 1e9 px/s does not
    let mut r = resting(3);
    r.segments[0].c[1] = 1e6;
    r.validate().expect("a fast but possible piece");
    r.segments[0].c[1] = 1e9;
    assert!(r.validate().is_err());
    let mut r = resting(3);
    r.segments[2].b[2] = 1e12;
    let e = r.validate().expect_err("a depth ratio of 1e8").to_string();
    assert!(e.contains("depth ratio"), "{e}");
}
