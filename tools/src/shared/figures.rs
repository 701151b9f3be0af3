//! The figures of a run, as PNG and SVG, from the log alone (its cycle records, camera poses,
//! and the scenario and reference stored in it): `vservo plot`, and the figures `vservo demo` and
//! `vservo eval --out` write.
//!
//! - `tracking` (like the thesis's Fig. 4.9): the tracked image trajectories with the start
//!   (circles) and goal (crosses) shapes and the image border; the tracking error
//!   `|s_j - s*_j(t)|`; the error to the desired image `|s_j - s*_j(T)|`; the tracking error as a
//!   trajectory in the image plane; the joints normalised to their limits (+-1 = limit); the
//!   camera's linear and angular velocities; and the run's summary.
//! - `camera_path_3d` (Fig. 4.8.1): the camera centre along the run and along the plan, with the
//!   obstacles, the target and the robot base.
//! - `planned_image_trajectories` (Fig. 4.8.2, 4.13.3): `s*(t)` of the reference.
//! - `initial_desired_images` (Fig. 4.7, 4.12): the initial and desired images of the target,
//!   with the obstacles' edges as the true camera sees them.
//!
//! Text uses DejaVu Sans, built into the binary (`tools/assets`), so no font needs installing.
//! Long runs are decimated to at most [`MAX_POINTS`] points per curve.
//!
//! Values are clipped to what they can physically be before anything is drawn (a log of a
//! feature at 1e308 px made plotters loop forever): pixels to [`CLIP_PX`], run times to
//! [`CLIP_T_S`], joints to one whole range past either limit ([`CLIP_JOINT_RANGES`]), camera
//! speeds to [`CLIP_SPEED_M_S`] and [`CLIP_RATE_RAD_S`]; a value that is not finite is not
//! drawn. `vservo export` keeps the logged numbers.

use anyhow::Context;
use model::{Scenario, Vec5};
use nalgebra::Point3;
use plotters::coord::Shift;
use plotters::prelude::*;
use runlog::reader::{read_log, LogFile, Topics};
use runlog::CycleRecord;
use std::path::{Path, PathBuf};

/// Most points drawn per curve.
pub const MAX_POINTS: usize = 4000;

/// Pixels are drawn within the valid pixel coordinates of a reference (px): +-1e6 px, a ray
/// 89.94 deg off the optical axis at a focal length of 1000 px.
pub const CLIP_PX: (f64, f64) = model::reference::PIXEL_RANGE;
/// Run times are drawn within 0 .. the longest reference (s, 1e5 s; a run lasts at most the
/// scenario's `max_duration_s`, 3600 s at most).
pub const CLIP_T_S: (f64, f64) = (0.0, model::reference::MAX_DURATION_S);
/// Joints are drawn at most this many of their ranges past a limit (normalised to the limits,
/// +-3 where +-1 is the limit).
pub const CLIP_JOINT_RANGES: f64 = 1.0;
/// Camera linear speeds are drawn within +-1000 m/s: 100 times the fastest camera path a
/// scenario may plan (10 m/s, `model::scenario::MAX_SPEED_M_S_RANGE`); the arm moves the
/// camera at a few m/s.
pub const CLIP_SPEED_M_S: f64 = 100.0 * model::scenario::MAX_SPEED_M_S_RANGE.1;
/// Camera angular speeds are drawn within +-1000 rad/s: 20 times the sum of the A255's joint
/// speed limits (46 rad/s).
pub const CLIP_RATE_RAD_S: f64 = 1000.0;

/// `v` clamped to `lo..=hi` (NaN stays NaN: not drawn).
fn clip(v: f64, (lo, hi): (f64, f64)) -> f64 {
    if v.is_nan() {
        v
    } else {
        v.clamp(lo, hi)
    }
}

fn clip_pt(p: [f64; 2]) -> [f64; 2] {
    p.map(|v| clip(v, CLIP_PX))
}

/// The record with every drawn value clipped (module docs); joint limits `lower`, `upper`.
fn clipped(r: &CycleRecord, lower: &[f64; 5], upper: &[f64; 5]) -> CycleRecord {
    let mut r = r.clone();
    let opt = |p: &Option<[f64; 2]>| p.filter(finite).map(clip_pt);
    r.t_s = clip(r.t_s, CLIP_T_S);
    r.s_px = r.s_px.iter().map(opt).collect();
    r.e_px = r.e_px.iter().map(opt).collect();
    for a in [&mut r.s_star_px, &mut r.s_star_dot_px_s] {
        for p in a.iter_mut() {
            *p = clip_pt(*p);
        }
    }
    for (k, v) in r.twist.iter_mut().enumerate() {
        let lim = if k < 3 {
            CLIP_SPEED_M_S
        } else {
            CLIP_RATE_RAD_S
        };
        *v = clip(*v, (-lim, lim));
    }
    let joints = |q: &mut [f64; 5]| {
        for (i, v) in q.iter_mut().enumerate() {
            let span = CLIP_JOINT_RANGES * (upper[i] - lower[i]);
            *v = clip(*v, (lower[i] - span, upper[i] + span));
        }
    };
    if let Some(q) = r.q.as_mut() {
        joints(q);
    }
    joints(&mut r.q_cmd);
    r
}

static FONT: &[u8] = include_bytes!("../../assets/DejaVuSans.ttf");

/// Registers the built-in font once.
pub fn register_font() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        if plotters::style::register_font("sans-serif", FontStyle::Normal, FONT).is_err() {
            eprintln!("vservo plot: warning: the built-in font did not load; text may be missing");
        }
    });
}

trait Dr<T> {
    fn d(self) -> anyhow::Result<T>;
}

impl<T, E: std::fmt::Debug> Dr<T> for Result<T, E> {
    fn d(self) -> anyhow::Result<T> {
        self.map_err(|e| anyhow::anyhow!("drawing failed: {e:?}"))
    }
}

/// The colour of feature `j`.
fn fcol(j: usize) -> RGBColor {
    const C: [RGBColor; 8] = [
        RGBColor(31, 119, 180),
        RGBColor(214, 39, 40),
        RGBColor(44, 160, 44),
        RGBColor(148, 103, 189),
        RGBColor(255, 127, 14),
        RGBColor(23, 190, 207),
        RGBColor(140, 86, 75),
        RGBColor(227, 119, 194),
    ];
    C[j % C.len()]
}

/// What the figures are drawn from.
pub struct PlotData {
    pub name: String,
    pub width: f64,
    pub height: f64,
    pub n: usize,
    /// Decimated records.
    pub recs: Vec<CycleRecord>,
    pub scenario: Option<Scenario>,
    pub reference: Option<model::Reference>,
    pub lower: [f64; 5],
    pub upper: [f64; 5],
    /// The desired image (px).
    pub desired: Vec<[f64; 2]>,
    /// The initial image (px).
    pub initial: Vec<[f64; 2]>,
    pub summary_lines: Vec<String>,
}

fn decimate(v: &[CycleRecord]) -> Vec<CycleRecord> {
    let stride = v.len().div_ceil(MAX_POINTS).max(1);
    let mut out: Vec<CycleRecord> = v.iter().step_by(stride).cloned().collect();
    if let Some(l) = v.last() {
        if out.last().map(|x| x.cycle) != Some(l.cycle) {
            out.push(l.clone());
        }
    }
    out
}

impl PlotData {
    /// From a log read whole.
    pub fn from_log(log: &LogFile) -> anyhow::Result<PlotData> {
        if log.cycles.is_empty() {
            anyhow::bail!("the log holds no cycle records");
        }
        let scenario = log.scenario().ok();
        let reference = log.reference().ok();
        let ctx = runlog::summary::RunContext::from_log(log)?;
        // the reader refuses more features than a record holds; the figures never draw more
        let n = log
            .cycles
            .iter()
            .map(|r| r.fs.len())
            .max()
            .unwrap_or(0)
            .min(runlog::record::MAX_FEATURES);
        let first = clipped(&log.cycles[0], &ctx.lower_rad, &ctx.upper_rad);
        let last = clipped(
            &log.cycles[log.cycles.len() - 1],
            &ctx.lower_rad,
            &ctx.upper_rad,
        );
        let desired = match &reference {
            Some(r) if r.s_desired_px.len() == n => r.s_desired_px.clone(),
            _ => last.s_star_px.clone(),
        };
        let initial = match &reference {
            Some(r) if r.s_init_px.len() == n => r.s_init_px.clone(),
            _ => first
                .s_px
                .iter()
                .map(|p| p.unwrap_or([f64::NAN; 2]))
                .collect(),
        };
        let s = runlog::summary::summarise(&ctx, &log.cycles);
        let f = |v: Option<f64>, u: &str| v.map_or("-".into(), |x| format!("{x:.3} {u}"));
        let summary_lines = vec![
            format!("scenario: {}", s.scenario),
            format!("outcome: {}", s.outcome),
            format!("cycles: {} ({:.2} s)", s.cycles, s.duration_s),
            format!("max tracking error: {}", f(s.max_tracking_error_px, "px")),
            format!("final error: {}", f(s.final_error_px, "px")),
            format!("min FOV margin: {}", f(s.min_fov_margin_px, "px")),
            format!("joint limit margin: {}", f(s.joint_limit_margin_deg, "deg")),
            format!(
                "occluded / lost feature cycles: {} / {}",
                s.occluded_feature_cycles, s.lost_feature_cycles
            ),
            format!("collisions: {}", s.collisions),
            if log.truncated.is_some() {
                "log: TRUNCATED".into()
            } else {
                "log: complete".into()
            },
        ];
        Ok(PlotData {
            name: ctx.scenario.clone(),
            width: ctx.width_px,
            height: ctx.height_px,
            n,
            recs: decimate(&log.cycles)
                .iter()
                .map(|r| clipped(r, &ctx.lower_rad, &ctx.upper_rad))
                .collect(),
            scenario,
            reference,
            lower: ctx.lower_rad,
            upper: ctx.upper_rad,
            desired,
            initial,
            summary_lines,
        })
    }
}

type Res = anyhow::Result<()>;

/// A labelled curve.
type Series = (String, RGBColor, Vec<(f64, f64)>);

fn finite(p: &[f64; 2]) -> bool {
    p[0].is_finite() && p[1].is_finite()
}

/// The range of the finite `vals` padded by 5 % (never empty, never narrower than 1e-9 of
/// its magnitude, never infinite).
fn range(vals: impl Iterator<Item = f64>) -> std::ops::Range<f64> {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in vals.filter(|v| v.is_finite()) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return 0.0..1.0;
    }
    let pad = ((hi - lo) * 0.05).max(1e-9 * lo.abs().max(hi.abs()).max(1.0));
    if !(hi - lo + 2.0 * pad).is_finite() {
        return 0.0..1.0; // wider than f64: not after clipping
    }
    (lo - pad)..(hi + pad)
}

/// An image-plane chart (v down) with the border drawn.
fn image_panel<'a, DB: DrawingBackend + 'a>(
    area: &'a DrawingArea<DB, Shift>,
    title: &str,
    w: f64,
    h: f64,
    extra: &[[f64; 2]],
) -> anyhow::Result<
    ChartContext<
        'a,
        DB,
        Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>,
    >,
> {
    // show the whole image, and whatever left it
    let xs = extra.iter().map(|p| p[0]).chain([0.0, w]);
    let ys = extra.iter().map(|p| p[1]).chain([0.0, h]);
    let xr = range(xs);
    let yr = range(ys);
    let mut c = ChartBuilder::on(area)
        .caption(title, ("sans-serif", 18))
        .margin(8)
        .x_label_area_size(32)
        .y_label_area_size(48)
        .build_cartesian_2d(xr, yr.end..yr.start)
        .d()?;
    c.configure_mesh()
        .x_desc("u (px)")
        .y_desc("v (px)")
        .light_line_style(WHITE)
        .draw()
        .d()?;
    c.draw_series(std::iter::once(PathElement::new(
        vec![(0.0, 0.0), (w, 0.0), (w, h), (0.0, h), (0.0, 0.0)],
        BLACK.stroke_width(2),
    )))
    .d()?;
    Ok(c)
}

fn draw_shape<'a, DB: DrawingBackend + 'a>(
    c: &mut ChartContext<
        'a,
        DB,
        Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>,
    >,
    pts: &[[f64; 2]],
    start: bool,
    label: &str,
) -> Res {
    let good: Vec<(f64, f64)> = pts
        .iter()
        .filter(|p| finite(p))
        .map(|p| (p[0], p[1]))
        .collect();
    if good.is_empty() {
        return Ok(());
    }
    let mut ring = good.clone();
    ring.push(good[0]);
    let col = if start { RGBColor(90, 90, 90) } else { BLACK };
    c.draw_series(std::iter::once(PathElement::new(ring, col.stroke_width(1))))
        .d()?
        .label(label)
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], col));
    for (j, p) in pts.iter().enumerate().filter(|(_, p)| finite(p)) {
        let st = fcol(j);
        if start {
            c.draw_series(std::iter::once(Circle::new(
                (p[0], p[1]),
                5,
                st.stroke_width(2),
            )))
            .d()?;
        } else {
            c.draw_series(std::iter::once(Cross::new(
                (p[0], p[1]),
                6,
                st.stroke_width(2),
            )))
            .d()?;
        }
    }
    Ok(())
}

fn legend<'a, DB: DrawingBackend + 'a, CT: CoordTranslate>(
    c: &mut ChartContext<'a, DB, CT>,
) -> Res {
    c.configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 13))
        .draw()
        .d()
}

/// A time chart with `series` (label, colour, points).
fn time_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    title: &str,
    ydesc: &str,
    series: &[Series],
    hlines: &[f64],
) -> Res {
    let t = range(series.iter().flat_map(|s| s.2.iter().map(|p| p.0)));
    let y = range(
        series
            .iter()
            .flat_map(|s| s.2.iter().map(|p| p.1))
            .chain(hlines.iter().copied()),
    );
    let mut c = ChartBuilder::on(area)
        .caption(title, ("sans-serif", 18))
        .margin(8)
        .x_label_area_size(32)
        .y_label_area_size(56)
        .build_cartesian_2d(t.clone(), y)
        .d()?;
    c.configure_mesh()
        .x_desc("t (s)")
        .y_desc(ydesc)
        .light_line_style(RGBColor(235, 235, 235))
        .draw()
        .d()?;
    for h in hlines {
        c.draw_series(DashedLineSeries::new(
            vec![(t.start, *h), (t.end, *h)],
            6,
            4,
            BLACK.stroke_width(1),
        ))
        .d()?;
    }
    for (label, col, pts) in series {
        let col = *col;
        c.draw_series(LineSeries::new(pts.iter().copied(), col.stroke_width(2)))
            .d()?
            .label(label.as_str())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], col.stroke_width(2)));
    }
    if series.len() > 1 {
        legend(&mut c)?;
    }
    Ok(())
}

/// Per-feature curves of `f(record, j)` over time (finite values only).
fn per_feature(d: &PlotData, f: impl Fn(&CycleRecord, usize) -> Option<f64>) -> Vec<Series> {
    (0..d.n)
        .map(|j| {
            let pts = d
                .recs
                .iter()
                .filter_map(|r| f(r, j).filter(|v| v.is_finite()).map(|v| (r.t_s, v)))
                .collect();
            (format!("feature {}", j + 1), fcol(j), pts)
        })
        .collect()
}

/// The record's s* is meaningful: a law ran (holding records carry no reference).
fn has_ref(r: &CycleRecord) -> bool {
    r.law != control::LawUsed::None
}

fn err_to(r: &CycleRecord, j: usize, target: Option<&[f64; 2]>) -> Option<f64> {
    let s = r.s_px.get(j).copied().flatten()?;
    let t = target?;
    Some(((s[0] - t[0]).powi(2) + (s[1] - t[1]).powi(2)).sqrt())
}

/// Fig. 4.9: eight panels.
pub fn draw_tracking<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, d: &PlotData) -> Res {
    root.fill(&WHITE).d()?;
    let root = root
        .titled(
            &format!("{}: tracking (Fig. 4.9)", d.name),
            ("sans-serif", 24),
        )
        .d()?;
    let p = root.split_evenly((4, 2));
    // 1. tracked image trajectories
    {
        let all: Vec<[f64; 2]> = d
            .recs
            .iter()
            .flat_map(|r| r.s_px.iter().flatten().copied())
            .chain(d.initial.iter().copied())
            .chain(d.desired.iter().copied())
            .filter(finite)
            .collect();
        let mut c = image_panel(
            &p[0],
            "image trajectories: measured s, planned s* (dashed)",
            d.width,
            d.height,
            &all,
        )?;
        for j in 0..d.n {
            let col = fcol(j);
            let star: Vec<(f64, f64)> = d
                .recs
                .iter()
                .filter(|r| has_ref(r))
                .filter_map(|r| r.s_star_px.get(j))
                .map(|p| (p[0], p[1]))
                .collect();
            c.draw_series(DashedLineSeries::new(
                star,
                5,
                4,
                col.mix(0.6).stroke_width(1),
            ))
            .d()?;
            // break the measured curve where the feature was not measured
            let mut seg: Vec<(f64, f64)> = Vec::new();
            let mut segs = Vec::new();
            for r in &d.recs {
                match r.s_px.get(j).copied().flatten() {
                    Some(p) => seg.push((p[0], p[1])),
                    None => {
                        if !seg.is_empty() {
                            segs.push(std::mem::take(&mut seg));
                        }
                    }
                }
            }
            segs.push(seg);
            let mut first = true;
            for s in segs.into_iter().filter(|s| !s.is_empty()) {
                let a = c.draw_series(LineSeries::new(s, col.stroke_width(2))).d()?;
                if first {
                    a.label(format!("feature {}", j + 1)).legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 16, y)], col.stroke_width(2))
                    });
                    first = false;
                }
            }
        }
        draw_shape(&mut c, &d.initial, true, "start")?;
        draw_shape(&mut c, &d.desired, false, "goal")?;
        legend(&mut c)?;
    }
    // 2. tracking error
    time_panel(
        &p[1],
        "tracking error |s - s*(t)|",
        "px",
        &per_feature(d, |r, j| {
            err_to(r, j, r.s_star_px.get(j).filter(|_| has_ref(r)))
        }),
        &[],
    )?;
    // 3. error to the desired image
    time_panel(
        &p[2],
        "error to the desired image |s - s*(T)|",
        "px",
        &per_feature(d, |r, j| err_to(r, j, d.desired.get(j))),
        &[],
    )?;
    // 4. tracking error as a trajectory in the image plane
    {
        let pts: Vec<Vec<(f64, f64)>> = (0..d.n)
            .map(|j| {
                d.recs
                    .iter()
                    .filter(|r| has_ref(r))
                    .filter_map(|r| {
                        let s = r.s_px.get(j).copied().flatten()?;
                        let t = r.s_star_px.get(j)?;
                        Some((s[0] - t[0], s[1] - t[1]))
                    })
                    .collect()
            })
            .collect();
        let lim = pts
            .iter()
            .flatten()
            .map(|p| p.0.abs().max(p.1.abs()))
            .filter(|v| v.is_finite())
            .fold(1e-3, f64::max)
            * 1.1;
        let mut c = ChartBuilder::on(&p[3])
            .caption("tracking error in the image (e_u, e_v)", ("sans-serif", 18))
            .margin(8)
            .x_label_area_size(32)
            .y_label_area_size(56)
            .build_cartesian_2d(-lim..lim, lim..-lim)
            .d()?;
        c.configure_mesh()
            .x_desc("e_u (px)")
            .y_desc("e_v (px)")
            .light_line_style(RGBColor(235, 235, 235))
            .draw()
            .d()?;
        for (j, s) in pts.into_iter().enumerate() {
            if let Some(last) = s.last().copied() {
                c.draw_series(LineSeries::new(s, fcol(j).stroke_width(1)))
                    .d()?;
                c.draw_series(std::iter::once(Cross::new(
                    last,
                    5,
                    fcol(j).stroke_width(2),
                )))
                .d()?;
            }
        }
    }
    // 5. normalised joints
    {
        let series: Vec<Series> = (0..5)
            .map(|i| {
                let (l, u) = (d.lower[i], d.upper[i]);
                let pts = d
                    .recs
                    .iter()
                    .map(|r| {
                        let q = r.q.map_or(r.q_cmd[i], |q| q[i]);
                        (r.t_s, (2.0 * q - (u + l)) / (u - l))
                    })
                    .collect();
                (format!("q{}", i + 1), fcol(i), pts)
            })
            .collect();
        time_panel(
            &p[4],
            "joints normalised to their limits (+-1 = limit)",
            "",
            &series,
            &[-1.0, 1.0],
        )?;
    }
    // 6, 7. camera velocities
    let comp = |k: usize, scale: f64| -> Vec<(f64, f64)> {
        d.recs.iter().map(|r| (r.t_s, r.twist[k] * scale)).collect()
    };
    time_panel(
        &p[5],
        "camera linear velocity (camera frame)",
        "mm/s",
        &[
            ("v_x".into(), fcol(0), comp(0, 1e3)),
            ("v_y".into(), fcol(1), comp(1, 1e3)),
            ("v_z".into(), fcol(2), comp(2, 1e3)),
        ],
        &[],
    )?;
    let dps = 180.0 / std::f64::consts::PI;
    time_panel(
        &p[6],
        "camera angular velocity (camera frame)",
        "deg/s",
        &[
            ("w_x".into(), fcol(0), comp(3, dps)),
            ("w_y".into(), fcol(1), comp(4, dps)),
            ("w_z".into(), fcol(2), comp(5, dps)),
        ],
        &[],
    )?;
    // 8. summary
    {
        let a = &p[7];
        let style = TextStyle::from(("sans-serif", 18).into_font()).color(&BLACK);
        for (i, l) in d.summary_lines.iter().enumerate() {
            a.draw_text(l, &style, (30, 30 + 26 * i as i32)).d()?;
        }
    }
    root.present().d()?;
    Ok(())
}

/// Camera centre of FK(q).
fn centre(sc: &Scenario, q: &[f64; 5]) -> Point3<f64> {
    let p = sc.robot.fk(&Vec5::from_column_slice(q));
    Point3::from(p.translation.vector)
}

const BOX_EDGES: [(usize, usize); 12] = [
    (0, 1),
    (1, 3),
    (3, 2),
    (2, 0),
    (4, 5),
    (5, 7),
    (7, 6),
    (6, 4),
    (0, 4),
    (1, 5),
    (2, 6),
    (3, 7),
];

/// The edges of a box from its 8 vertices, whatever their order: the 12 pairs that differ in
/// one local axis (found by distance to the box's half extents).
fn box_edges(v: &[Point3<f64>; 8]) -> Vec<(usize, usize)> {
    // vertices(): the model's order; check it is the binary-corner order, else connect by
    // the shortest three neighbours of each vertex
    let mut e = Vec::new();
    for i in 0..8 {
        let mut d: Vec<(f64, usize)> = (0..8)
            .filter(|j| *j != i)
            .map(|j| ((v[i] - v[j]).norm(), j))
            .collect();
        d.sort_by(|a, b| a.0.total_cmp(&b.0));
        for (_, j) in d.into_iter().take(3) {
            let p = (i.min(j), i.max(j));
            if !e.contains(&p) {
                e.push(p);
            }
        }
    }
    if e.len() == 12 {
        e
    } else {
        BOX_EDGES.to_vec()
    }
}

/// Fig. 4.8.1: the camera path in 3-D.
pub fn draw_path_3d<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, d: &PlotData) -> Res {
    root.fill(&WHITE).d()?;
    let Some(sc) = &d.scenario else {
        anyhow::bail!("the log holds no scenario");
    };
    let run: Vec<Point3<f64>> = d
        .recs
        .iter()
        .map(|r| centre(sc, &r.q.unwrap_or(r.q_cmd)))
        .collect();
    let plan: Vec<Point3<f64>> = d
        .reference
        .as_ref()
        .map(|r| r.samples.iter().map(|s| centre(sc, &s.q_rad)).collect())
        .unwrap_or_default();
    let boxes: Vec<[Point3<f64>; 8]> = sc.scene.obstacles.iter().map(|o| o.vertices()).collect();
    let target = &sc.target_corners_m;
    let all: Vec<Point3<f64>> = run
        .iter()
        .chain(&plan)
        .chain(boxes.iter().flatten())
        .chain(target)
        .copied()
        .chain([Point3::origin()])
        .collect();
    let rx = range(all.iter().map(|p| p.x));
    let ry = range(all.iter().map(|p| p.y));
    let rz = range(all.iter().map(|p| p.z).chain([0.0]));
    // equal scale on the three axes
    let half = [
        (rx.end - rx.start),
        (ry.end - ry.start),
        (rz.end - rz.start),
    ]
    .into_iter()
    .fold(0.0, f64::max)
        / 2.0;
    let mid = |r: &std::ops::Range<f64>| (r.start + r.end) / 2.0;
    let (mx, my, mz) = (mid(&rx), mid(&ry), mid(&rz));
    let root = root
        .titled(
            &format!("{}: camera path (Fig. 4.8.1)", d.name),
            ("sans-serif", 24),
        )
        .d()?;
    let mut c = ChartBuilder::on(&root)
        .margin(20)
        .build_cartesian_3d(
            (mx - half)..(mx + half),
            (mz - half).max(rz.start.min(0.0))..(mz + half),
            (my - half)..(my + half),
        )
        .d()?;
    c.with_projection(|mut pb| {
        pb.yaw = 0.7;
        pb.pitch = 0.35;
        pb.scale = 0.85;
        pb.into_matrix()
    });
    c.configure_axes()
        .light_grid_style(RGBColor(230, 230, 230))
        .max_light_lines(4)
        .label_style(("sans-serif", 13))
        .draw()
        .d()?;
    // plotters' y is up: plot (x, z, y) of the base frame
    let m = |p: &Point3<f64>| (p.x, p.z, p.y);
    for b in &boxes {
        for (i, j) in box_edges(b) {
            c.draw_series(LineSeries::new(
                [m(&b[i]), m(&b[j])],
                RGBColor(120, 120, 120).stroke_width(2),
            ))
            .d()?;
        }
    }
    if !target.is_empty() {
        let mut ring: Vec<(f64, f64, f64)> = target.iter().map(m).collect();
        ring.push(ring[0]);
        c.draw_series(LineSeries::new(ring, BLACK.stroke_width(3)))
            .d()?
            .label("target")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], BLACK.stroke_width(3)));
    }
    if !plan.is_empty() {
        c.draw_series(LineSeries::new(plan.iter().map(m), fcol(0).stroke_width(2)))
            .d()?
            .label("planned")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], fcol(0).stroke_width(2)));
    }
    c.draw_series(LineSeries::new(run.iter().map(m), fcol(1).stroke_width(2)))
        .d()?
        .label("executed")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], fcol(1).stroke_width(2)));
    if let (Some(a), Some(b)) = (run.first(), run.last()) {
        c.draw_series([Circle::new(m(a), 6, fcol(2).filled())])
            .d()?
            .label("start")
            .legend(|(x, y)| Circle::new((x + 8, y), 5, fcol(2).filled()));
        c.draw_series([Cross::new(m(b), 7, fcol(3).stroke_width(3))])
            .d()?
            .label("end")
            .legend(|(x, y)| Cross::new((x + 8, y), 5, fcol(3).stroke_width(2)));
    }
    c.draw_series([TriangleMarker::new(m(&Point3::origin()), 8, BLACK.filled())])
        .d()?
        .label("robot base")
        .legend(|(x, y)| TriangleMarker::new((x + 8, y), 5, BLACK.filled()));
    legend(&mut c)?;
    root.present().d()?;
    Ok(())
}

/// Fig. 4.8.2 / 4.13.3: the planned image trajectories.
pub fn draw_planned<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, d: &PlotData) -> Res {
    root.fill(&WHITE).d()?;
    let root = root
        .titled(
            &format!("{}: planned image trajectories (Fig. 4.8.2)", d.name),
            ("sans-serif", 24),
        )
        .d()?;
    let samples = d
        .reference
        .as_ref()
        .map(|r| r.samples.as_slice())
        .unwrap_or_default();
    let all: Vec<[f64; 2]> = samples
        .iter()
        .flat_map(|s| s.s_px.iter().copied())
        .chain(d.initial.iter().copied())
        .chain(d.desired.iter().copied())
        .filter(finite)
        .collect();
    let title = if samples.is_empty() {
        "regulation only: no planned trajectory (start and goal)"
    } else {
        "s*(t) of the reference"
    };
    let mut c = image_panel(&root, title, d.width, d.height, &all)?;
    for j in 0..d.n {
        let col = fcol(j);
        let pts: Vec<(f64, f64)> = samples
            .iter()
            .filter_map(|s| s.s_px.get(j))
            .map(|p| (p[0], p[1]))
            .collect();
        if !pts.is_empty() {
            c.draw_series(LineSeries::new(pts, col.stroke_width(2)))
                .d()?
                .label(format!("feature {}", j + 1))
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 16, y)], col.stroke_width(2))
                });
        }
    }
    draw_shape(&mut c, &d.initial, true, "start")?;
    draw_shape(&mut c, &d.desired, false, "goal")?;
    legend(&mut c)?;
    root.present().d()?;
    Ok(())
}

/// The obstacles' edges as the true camera at `q` sees them (segments with both ends in front).
fn obstacle_edges_in_image(sc: &Scenario, q: &Vec5) -> Vec<((f64, f64), (f64, f64))> {
    let c_t_b = sc.robot.fk(q).inverse();
    let mut out = Vec::new();
    for o in &sc.scene.obstacles {
        let v = o.vertices();
        let px: Vec<Option<(f64, f64)>> = v
            .iter()
            .map(|p| sc.camera.project(&(c_t_b * p)).map(|(x, _)| (x.x, x.y)))
            .collect();
        for (i, j) in box_edges(&v) {
            if let (Some(a), Some(b)) = (px[i], px[j]) {
                out.push((a, b));
            }
        }
    }
    out
}

/// Fig. 4.7 / 4.12: the initial and desired images.
pub fn draw_images<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, d: &PlotData) -> Res {
    root.fill(&WHITE).d()?;
    let root = root
        .titled(
            &format!("{}: initial and desired images (Fig. 4.7)", d.name),
            ("sans-serif", 24),
        )
        .d()?;
    let halves = root.split_evenly((1, 2));
    let qs = d.scenario.as_ref().map(|s| (s.q_init, s.q_goal));
    for (k, (title, pts)) in [("initial image", &d.initial), ("desired image", &d.desired)]
        .into_iter()
        .enumerate()
    {
        let mut c = image_panel(&halves[k], title, d.width, d.height, &[])?;
        if let (Some(sc), Some((qi, qg))) = (&d.scenario, qs) {
            let q = if k == 0 { qi } else { qg };
            let edges = obstacle_edges_in_image(sc, &q);
            if !edges.is_empty() {
                let mut first = true;
                for (a, b) in edges {
                    let s = c
                        .draw_series(LineSeries::new(
                            [a, b],
                            RGBColor(120, 120, 120).stroke_width(2),
                        ))
                        .d()?;
                    if first {
                        s.label("obstacle").legend(|(x, y)| {
                            PathElement::new(
                                vec![(x, y), (x + 16, y)],
                                RGBColor(120, 120, 120).stroke_width(2),
                            )
                        });
                        first = false;
                    }
                }
            }
        }
        let good: Vec<(f64, f64)> = pts
            .iter()
            .filter(|p| finite(p))
            .map(|p| (p[0], p[1]))
            .collect();
        if good.len() >= 3 {
            c.draw_series(std::iter::once(Polygon::new(
                good.clone(),
                RGBColor(40, 40, 40).mix(0.8),
            )))
            .d()?
            .label("target")
            .legend(|(x, y)| {
                Rectangle::new([(x, y - 5), (x + 16, y + 5)], RGBColor(40, 40, 40).filled())
            });
        }
        for (j, p) in good.iter().enumerate() {
            c.draw_series([Circle::new(*p, 6, fcol(j).filled())]).d()?;
            c.draw_series([Text::new(
                format!("{}", j + 1),
                (p.0 + 12.0 * d.width / 1000.0, p.1),
                ("sans-serif", 15),
            )])
            .d()?;
        }
        legend(&mut c)?;
    }
    root.present().d()?;
    Ok(())
}

/// Draws `name.png` and `name.svg` in `dir` with the generic drawing function `f`.
macro_rules! both {
    ($dir:expr, $name:expr, $size:expr, $d:expr, $f:ident, $out:expr) => {{
        let p = $dir.join(format!("{}.png", $name));
        {
            let root = BitMapBackend::new(&p, $size).into_drawing_area();
            $f(&root, $d).with_context(|| format!("{}", p.display()))?;
        }
        $out.push(p);
        let s = $dir.join(format!("{}.svg", $name));
        {
            let root = SVGBackend::new(&s, $size).into_drawing_area();
            $f(&root, $d).with_context(|| format!("{}", s.display()))?;
        }
        $out.push(s);
    }};
}

/// Draws every figure of `d` into `dir`; returns the files. A figure that needs what the log
/// lacks (no scenario) is skipped with a warning.
pub fn plot_data(d: &PlotData, dir: &Path) -> anyhow::Result<Vec<PathBuf>> {
    register_font();
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let mut out = Vec::new();
    both!(dir, "tracking", (1600, 1800), d, draw_tracking, out);
    both!(
        dir,
        "planned_image_trajectories",
        (1000, 800),
        d,
        draw_planned,
        out
    );
    both!(
        dir,
        "initial_desired_images",
        (1600, 700),
        d,
        draw_images,
        out
    );
    if d.scenario.is_some() {
        both!(dir, "camera_path_3d", (1100, 1000), d, draw_path_3d, out);
    } else {
        eprintln!("vservo plot: warning: the log holds no scenario; no camera path figure");
    }
    Ok(out)
}

/// Reads `log` and draws its figures into `dir`.
pub fn plot(log: &Path, dir: &Path) -> anyhow::Result<Vec<PathBuf>> {
    let log = read_log(
        log,
        Topics {
            cycles: true,
            poses: false,
            events: false,
        },
    )?;
    if let Some(t) = &log.truncated {
        eprintln!(
            "vservo plot: warning: {} is truncated ({t}); plotting what was readable",
            log.path.display()
        );
    }
    let d = PlotData::from_log(&log)?;
    plot_data(&d, dir)
}
