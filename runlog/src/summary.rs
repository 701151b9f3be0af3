//! The summary of a run, recomputed from its per-cycle
//! records of the log alone (nothing is copied from a summary someone wrote).
//!
//! Definitions (all over the cycle records read):
//! - `duration_s`: `t_s` of the last record minus that of the first.
//! - `converged`: the last record's mode is `converged`; `converged_at_s` the start of that final
//!   converged stretch.
//! - `final_error_px`: `err_max_px` of the last record that has one; `final_error_mean_px` the
//!   mean `err_max_px` over the records of the run's last [`FINAL_WINDOW_S`] (under pixel noise
//!   the last sample is one draw of the noise); `max_tracking_error_px` the
//!   largest `err_max_px` of the records whose law is `tracking` (Eq. 3.29); `max_error_px` over
//!   all records.
//! - `min_fov_margin_px`: the smallest distance of a measured feature (visible, outside or
//!   occluded, with coordinates) to the image border; negative when one left the image.
//! - `occluded_feature_cycles`: cycles with at least one feature occluded;
//!   `lost_feature_cycles`: cycles with at least one feature outside the image, behind the
//!   camera or missing.
//! - `joint_limit_margin_deg`: the smallest distance of a measured joint to its limit.
//! - `collisions`: rising edges of the plant's collision flag.
//! - `period_jitter_us`: `|period - 1/rate|` of the realtime cycles (null in lockstep);
//!   `late_us`: wake-up minus deadline; `compute_us`: read + update + write.
//! - `dropped_log_records`: cycle numbers missing between the first and the last record read;
//!   `dropped_log_records_reported`: what the writer's `log_dropped` events said.
//! - `min_clearance_m`: the smallest clearance the controller's execution guard certified.
//! - `outcome`: `collision` if the arm collided; else `converged` if it converged; else
//!   `would_collide` or `joint_limit` when the execution guard stopped the run; else whichever
//!   came first of `feature_lost` (a feature outside / behind / missing, or a final occlusion
//!   fault) and `joint_limit` (a joint at its stop or a joint-limit / IK fault); else `timeout`.

//!
//! `vservo inspect` prints it; `vservo eval` computes it from the records of an in-process run.

use crate::reader::{
    meta, parse_message, process, read_bytes, scan, stored_scenario, Kind, LogFile, MessageError,
    ReadError,
};
use crate::record::{CycleRecord, EventKind, EventRecord, TOPIC_CYCLE, TOPIC_EVENT};
use crate::view::CycleView;
use control::{Fault, LawUsed, Mode};
use ipc_schema::plant_flags;
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::Path;

/// What the summary needs besides the records: from the log's metadata, else its scenario.
#[derive(Debug, Clone, PartialEq)]
pub struct RunContext {
    pub scenario: String,
    pub width_px: f64,
    pub height_px: f64,
    pub lower_rad: [f64; 5],
    pub upper_rad: [f64; 5],
    pub rate_hz: f64,
}

impl RunContext {
    /// From a scenario.
    pub fn from_scenario(sc: &model::Scenario) -> RunContext {
        let v = |x: &model::Vec5| [x[0], x[1], x[2], x[3], x[4]];
        RunContext {
            scenario: sc.name.clone(),
            width_px: f64::from(sc.camera.width_px),
            height_px: f64::from(sc.camera.height_px),
            lower_rad: v(&sc.robot.lower),
            upper_rad: v(&sc.robot.upper),
            rate_hz: sc.control.rate_hz,
        }
    }

    /// From a log file read whole.
    pub fn from_log(log: &LogFile) -> Result<RunContext, ReadError> {
        RunContext::from_parts(&log.attachments, &log.metadata)
    }

    /// From a log's attachments and metadata: the metadata record, with the stored scenario
    /// filling what it lacks.
    pub fn from_parts(
        att: &BTreeMap<String, Vec<u8>>,
        md: &BTreeMap<String, String>,
    ) -> Result<RunContext, ReadError> {
        let sc = stored_scenario(att, md).ok();
        let base = match &sc {
            Some(sc) => RunContext::from_scenario(sc),
            None => RunContext {
                scenario: String::new(),
                width_px: f64::NAN,
                height_px: f64::NAN,
                lower_rad: [f64::NAN; 5],
                upper_rad: [f64::NAN; 5],
                rate_hz: 1000.0,
            },
        };
        let c = RunContext {
            scenario: md.get("scenario").cloned().unwrap_or(base.scenario),
            width_px: meta(md, "image_width_px").unwrap_or(base.width_px),
            height_px: meta(md, "image_height_px").unwrap_or(base.height_px),
            lower_rad: meta(md, "joint_lower_rad").unwrap_or(base.lower_rad),
            upper_rad: meta(md, "joint_upper_rad").unwrap_or(base.upper_rad),
            rate_hz: meta(md, "rate_hz").unwrap_or(base.rate_hz),
        };
        if !c.width_px.is_finite() || !c.lower_rad[0].is_finite() {
            return Err(ReadError::NoRunContext);
        }
        Ok(c)
    }
}

/// Percentiles (us).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Pct {
    pub p50: f64,
    pub p99: f64,
    pub p999: f64,
    pub max: f64,
}

/// Percentiles of compute time (us).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Pct3 {
    pub p50: f64,
    pub p99: f64,
    pub max: f64,
}

/// The summary of a run (see the module docs for every definition).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Summary {
    pub scenario: String,
    pub cycles: u64,
    pub duration_s: f64,
    pub outcome: String,
    pub converged: bool,
    pub converged_at_s: Option<f64>,
    pub final_mode: Option<Mode>,
    pub final_fault: Option<Fault>,
    pub final_error_px: Option<f64>,
    /// Mean `err_max_px` over the last [`FINAL_WINDOW_S`] (px).
    pub final_error_mean_px: Option<f64>,
    pub max_tracking_error_px: Option<f64>,
    pub max_error_px: Option<f64>,
    pub min_fov_margin_px: Option<f64>,
    pub occluded_feature_cycles: u64,
    pub lost_feature_cycles: u64,
    pub fault_cycles: u64,
    pub joint_limit_margin_deg: Option<f64>,
    /// Smallest certified clearance of the execution guard over the run (m).
    pub min_clearance_m: Option<f64>,
    pub at_stop_cycles: u64,
    pub collisions: u64,
    pub max_unrealised_twist: f64,
    pub deadline_misses: u64,
    pub period_jitter_us: Option<Pct>,
    pub late_us: Option<Pct>,
    pub compute_us: Option<Pct3>,
    pub dropped_log_records: u64,
}

/// [`Summary`] plus what only a file has.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FileSummary {
    #[serde(flatten)]
    pub summary: Summary,
    pub file: String,
    pub run_id: Option<String>,
    pub clock: Option<String>,
    pub file_bytes: u64,
    pub bytes_per_cycle: Option<f64>,
    pub chunks: usize,
    pub complete: bool,
    pub truncated: bool,
    pub truncated_reason: Option<String>,
    pub dropped_log_records_reported: u64,
    pub events: Vec<String>,
}

#[cfg(test)]
fn pct_sorted(v: &[f64], p: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    // nearest rank
    let k = ((p * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1;
    v[k]
}

/// Nearest-rank percentiles `ps` (ascending) of `v` without sorting it: one selection each,
/// every selection on the part above the previous one (O(n) overall).
fn select_pcts(v: &mut [f64], ps: &[f64]) -> Vec<f64> {
    let n = v.len();
    let mut out = Vec::with_capacity(ps.len());
    let mut lo = 0;
    for p in ps {
        let k = ((p * n as f64).ceil() as usize).clamp(1, n) - 1;
        let k = k.max(lo);
        let (_, x, _) = v[lo..].select_nth_unstable_by(k - lo, f64::total_cmp);
        out.push(*x);
        lo = k;
    }
    out
}

fn pct4(mut v: Vec<f64>) -> Option<Pct> {
    if v.is_empty() {
        return None;
    }
    let p = select_pcts(&mut v, &[0.5, 0.99, 0.999, 1.0]);
    Some(Pct {
        p50: p[0],
        p99: p[1],
        p999: p[2],
        max: p[3],
    })
}

fn fmin(a: Option<f64>, b: f64) -> Option<f64> {
    Some(a.map_or(b, |a| a.min(b)))
}

fn fmax(a: Option<f64>, b: f64) -> Option<f64> {
    Some(a.map_or(b, |a| a.max(b)))
}

/// Builds a [`Summary`] one record at a time (records in cycle order).
pub struct Summariser {
    ctx: RunContext,
    s: Summary,
    first: Option<(u64, f64)>,
    last: Option<(u64, f64)>,
    nominal_ns: f64,
    jitter: Vec<f64>,
    late: Vec<f64>,
    compute: Vec<f64>,
    first_lost: Option<u64>,
    first_limit: Option<u64>,
    collided: bool,
    conv_since: Option<f64>,
    margin_rad: f64,
    /// `(t_s, err_max_px)` of the records of the last [`FINAL_WINDOW_S`].
    tail: std::collections::VecDeque<(f64, f64)>,
}

/// The window of `final_error_mean_px` (s).
pub const FINAL_WINDOW_S: f64 = 0.5;

impl Summariser {
    pub fn new(ctx: &RunContext) -> Summariser {
        Summariser {
            ctx: ctx.clone(),
            s: Summary {
                scenario: ctx.scenario.clone(),
                cycles: 0,
                duration_s: 0.0,
                outcome: String::new(),
                converged: false,
                converged_at_s: None,
                final_mode: None,
                final_fault: None,
                final_error_px: None,
                final_error_mean_px: None,
                max_tracking_error_px: None,
                max_error_px: None,
                min_fov_margin_px: None,
                occluded_feature_cycles: 0,
                lost_feature_cycles: 0,
                fault_cycles: 0,
                joint_limit_margin_deg: None,
                min_clearance_m: None,
                at_stop_cycles: 0,
                collisions: 0,
                max_unrealised_twist: 0.0,
                deadline_misses: 0,
                period_jitter_us: None,
                late_us: None,
                compute_us: None,
                dropped_log_records: 0,
            },
            first: None,
            last: None,
            nominal_ns: 1e9 / ctx.rate_hz,
            jitter: Vec::new(),
            late: Vec::new(),
            compute: Vec::new(),
            first_lost: None,
            first_limit: None,
            collided: false,
            conv_since: None,
            margin_rad: f64::INFINITY,
            tail: std::collections::VecDeque::new(),
        }
    }

    pub fn push(&mut self, r: &CycleView) {
        let s = &mut self.s;
        let ctx = &self.ctx;
        s.cycles += 1;
        self.first.get_or_insert((r.cycle, r.t_s));
        self.last = Some((r.cycle, r.t_s));
        s.final_mode = Some(r.mode);
        s.final_fault = r.fault;
        // features
        let mut lost = false;
        let mut occluded = false;
        for j in 0..r.fs.n {
            let c = r.fs.c[j];
            match c {
                b'v' | b'o' | b'c' => {
                    if let Some([u, v]) = r.s_px.p.get(j).copied().flatten() {
                        let m = model::camera::border_margin(
                            &nalgebra::Point2::new(u, v),
                            ctx.width_px,
                            ctx.height_px,
                        );
                        s.min_fov_margin_px = fmin(s.min_fov_margin_px, m);
                    }
                    lost |= c == b'o';
                    occluded |= c == b'c';
                }
                _ => lost = true,
            }
        }
        if lost {
            s.lost_feature_cycles += 1;
            self.first_lost.get_or_insert(r.cycle);
        }
        if occluded {
            s.occluded_feature_cycles += 1;
        }
        // errors
        if let Some(e) = r.err_max_px {
            s.final_error_px = Some(e);
            self.tail.push_back((r.t_s, e));
            while self
                .tail
                .front()
                .is_some_and(|&(t, _)| t < r.t_s - FINAL_WINDOW_S)
            {
                self.tail.pop_front();
            }
            s.max_error_px = fmax(s.max_error_px, e);
            if r.law == LawUsed::Tracking {
                s.max_tracking_error_px = fmax(s.max_tracking_error_px, e);
            }
        }
        if let Some(c) = r.clearance_m {
            s.min_clearance_m = Some(s.min_clearance_m.map_or(c, |m: f64| m.min(c)));
        }
        let tu = r.twist_unrealised.iter().map(|x| x * x).sum::<f64>().sqrt();
        s.max_unrealised_twist = s.max_unrealised_twist.max(tu);
        // joints
        if let Some(q) = r.q {
            for (i, qi) in q.iter().enumerate() {
                self.margin_rad = self
                    .margin_rad
                    .min(qi - ctx.lower_rad[i])
                    .min(ctx.upper_rad[i] - qi);
            }
        }
        if r.plant_flags & plant_flags::AT_STOP != 0 {
            s.at_stop_cycles += 1;
            self.first_limit.get_or_insert(r.cycle);
        }
        let c = r.plant_flags & plant_flags::COLLISION != 0;
        if c && !self.collided {
            s.collisions += 1;
        }
        self.collided = c;
        // mode
        if r.mode == Mode::Fault {
            s.fault_cycles += 1;
            match r.fault {
                Some(Fault::JointLimit) | Some(Fault::IkFailure) => {
                    self.first_limit.get_or_insert(r.cycle);
                }
                Some(Fault::FeatureOutside) | Some(Fault::LostFeatures) => {
                    self.first_lost.get_or_insert(r.cycle);
                }
                _ => {}
            }
        }
        if r.mode == Mode::Converged {
            self.conv_since.get_or_insert(r.t_s);
        } else {
            self.conv_since = None;
        }
        // timing
        if let Some(t) = &r.timing {
            if t.miss {
                s.deadline_misses += 1;
            }
            // the first cycle's period is measured from the start, not a period
            if r.cycle > 0 {
                self.jitter
                    .push((t.period_ns as f64 - self.nominal_ns).abs() / 1e3);
            }
            self.late.push(t.late_ns as f64 / 1e3);
            self.compute.push(t.compute_ns as f64 / 1e3);
        }
    }

    pub fn finish(self) -> Summary {
        let mut s = self.s;
        if let (Some(a), Some(b)) = (self.first, self.last) {
            s.duration_s = b.1 - a.1;
            s.dropped_log_records = (b.0.saturating_sub(a.0) + 1).saturating_sub(s.cycles);
        }
        if self.margin_rad.is_finite() {
            s.joint_limit_margin_deg = Some(self.margin_rad.to_degrees());
        }
        if !self.tail.is_empty() {
            let sum: f64 = self.tail.iter().map(|&(_, e)| e).sum();
            s.final_error_mean_px = Some(sum / self.tail.len() as f64);
        }
        s.converged = s.final_mode == Some(Mode::Converged);
        s.converged_at_s = if s.converged { self.conv_since } else { None };
        let mut first_lost = self.first_lost;
        if s.final_fault == Some(Fault::FeatureOccluded) && s.final_mode == Some(Mode::Fault) {
            first_lost.get_or_insert(self.last.map_or(0, |l| l.0));
        }
        s.outcome = if s.collisions > 0 {
            "collision"
        } else if s.converged {
            "converged"
        } else if s.final_fault == Some(Fault::WouldCollide) {
            "would_collide"
        } else if s.final_fault == Some(Fault::WouldPassJointLimit) {
            "joint_limit"
        } else {
            match (first_lost, self.first_limit) {
                (Some(a), Some(b)) if b < a => "joint_limit",
                (Some(_), _) => "feature_lost",
                (None, Some(_)) => "joint_limit",
                (None, None) => "timeout",
            }
        }
        .to_string();
        s.period_jitter_us = pct4(self.jitter);
        s.late_us = pct4(self.late);
        if !self.compute.is_empty() {
            let mut v = self.compute;
            let p = select_pcts(&mut v, &[0.5, 0.99, 1.0]);
            s.compute_us = Some(Pct3 {
                p50: p[0],
                p99: p[1],
                max: p[2],
            });
        }
        s
    }
}

/// The summary of `records` (in cycle order).
pub fn summarise(ctx: &RunContext, records: &[CycleRecord]) -> Summary {
    let mut acc = Summariser::new(ctx);
    for r in records {
        acc.push(&CycleView::from(r));
    }
    acc.finish()
}

/// The number a `log_dropped` event's detail starts with.
fn dropped_reported(events: &[EventRecord]) -> u64 {
    events
        .iter()
        .filter(|e| e.event == EventKind::LogDropped)
        .filter_map(|e| e.detail.split_whitespace().next()?.parse::<u64>().ok())
        .max()
        .unwrap_or(0)
}

#[derive(Default)]
struct Part {
    views: Vec<CycleView>,
    events: Vec<EventRecord>,
}

/// Reads and summarises a log file: the records are parsed as [`CycleView`]s and folded in
/// file order, never all held in memory.
pub fn summarise_path(path: &Path) -> Result<FileSummary, ReadError> {
    let buf = read_bytes(path)?;
    let mut sc = scan(&buf).map_err(|e| e.in_file(path))?;
    let ctx = RunContext::from_parts(&sc.attachments, &sc.metadata).map_err(|e| e.in_file(path))?;
    let mut acc = Summariser::new(&ctx);
    let mut events = Vec::new();
    let parse = |p: &mut Part, k: Kind, t: u64, data: &[u8]| -> Result<(), MessageError> {
        match k {
            Kind::Cycle => p.views.push(match crate::fastview::parse(data) {
                Some(v) => v,
                None => parse_message(TOPIC_CYCLE, t, data)?,
            }),
            Kind::Event => p.events.push(parse_message(TOPIC_EVENT, t, data)?),
            _ => {}
        }
        Ok(())
    };
    process(&mut sc, parse, |p: Part| {
        for v in &p.views {
            acc.push(v);
        }
        events.extend(p.events);
    })
    .map_err(|e| ReadError::from(e).in_file(path))?;
    let summary = acc.finish();
    let n = summary.cycles;
    Ok(FileSummary {
        summary,
        file: path.display().to_string(),
        run_id: sc.metadata.get("run_id").cloned(),
        clock: sc.metadata.get("clock").cloned(),
        file_bytes: sc.bytes,
        bytes_per_cycle: (n > 0).then(|| sc.bytes as f64 / n as f64),
        chunks: sc.chunks(),
        complete: sc.complete && sc.truncated.is_none(),
        truncated: sc.truncated.is_some(),
        truncated_reason: sc.truncated.clone(),
        dropped_log_records_reported: dropped_reported(&events),
        events: events
            .iter()
            .map(|e| {
                if e.detail.is_empty() {
                    format!("{:.3} s {}", e.t_s, e.event)
                } else {
                    format!("{:.3} s {}: {}", e.t_s, e.event, e.detail)
                }
            })
            .collect(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::record::Timing;
    use control::CmdMode;

    fn record() -> CycleRecord {
        CycleRecord {
            cycle: 17,
            tick: 18,
            t_s: 0.017,
            t_ref_s: 0.016,
            dt_s: 0.001_000_3,
            mode: Mode::Fault,
            fault: Some(Fault::FeatureOutside),
            law: LawUsed::Terminal,
            frame: 3,
            age_s: 0.002,
            fs: "vocbm".into(),
            s_px: vec![
                Some([1.5, 2.25]),
                Some([-3.0, 4.0]),
                None,
                Some([7.0, 8.125]),
                None,
            ],
            s_star_px: vec![[0.0, 1.0]; 5],
            s_star_dot_px_s: vec![[2.0, 3.0]; 5],
            e_px: vec![Some([1.5, 1.25]), None, None, Some([7.0, 7.125]), None],
            err_max_px: Some(0.123_45),
            err_norm_px: None,
            twist: [1.0, 2.0, 3.0, 4.0, 5.0, 6.0],
            twist_unrealised: [0.1, 0.0, -0.2, 0.0, 0.0, 1e-6],
            q: Some([0.1, 0.2, 0.3, 0.4, 0.5]),
            q_rel: Some([0.0, 0.1, -0.2, 0.3, 1.0]),
            q_cmd: [0.0; 5],
            qdot_cmd: [0.0; 5],
            clearance_m: None,
            cmd: CmdMode::Hold,
            limited: 3,
            plant_state: 5,
            plant_flags: 8,
            timing: Some(Timing {
                late_ns: -5,
                period_ns: 1_000_123,
                compute_ns: 45_000,
                miss: true,
            }),
        }
    }

    /// The projection parsed from the record's JSON equals the projection of the record: the
    /// field names and types of `CycleView` follow `CycleRecord`.
    #[test]
    fn the_view_parsed_from_json_equals_the_view_of_the_record() {
        let mut r = record();
        let j = serde_json::to_string(&r).unwrap();
        let v: CycleView = serde_json::from_str(&j).unwrap();
        assert_eq!(v, CycleView::from(&r));
        r.q = None;
        r.timing = None;
        r.fault = None;
        r.err_max_px = None;
        let j = serde_json::to_string(&r).unwrap();
        let v: CycleView = serde_json::from_str(&j).unwrap();
        assert_eq!(v, CycleView::from(&r));
    }

    /// The fast parse equals serde's on every shape of record, and gives up (None) rather than
    /// guess on what it does not know.
    #[test]
    fn the_fast_parse_equals_serde() {
        let mut r = record();
        let check = |r: &CycleRecord| {
            let j = serde_json::to_string(r).unwrap();
            let serde: CycleView = serde_json::from_str(&j).unwrap();
            assert_eq!(crate::fastview::parse(j.as_bytes()), Some(serde), "{j}");
            // pretty-printed (whitespace everywhere) too
            let jp = serde_json::to_string_pretty(r).unwrap();
            assert_eq!(crate::fastview::parse(jp.as_bytes()), Some(serde), "{jp}");
        };
        check(&r);
        r.q = None;
        r.timing = None;
        r.fault = None;
        r.err_max_px = None;
        r.s_px = vec![];
        r.fs = String::new();
        check(&r);
        let n = crate::record::MAX_FEATURES;
        r.s_px = vec![None; n];
        r.e_px = vec![None; n];
        r.fs = "v".repeat(n);
        r.t_s = 1e-300;
        r.twist_unrealised = [-1.5e-7, 3.0, 0.0, -0.0, 1e300, 2.5];
        check(&r);
        // over the schema's limit: the fast parse gives up, serde names the field
        for (field, big) in [
            ("fs", {
                let mut b = r.clone();
                b.fs.push('v');
                b
            }),
            ("s_px", {
                let mut b = r.clone();
                b.s_px.push(None);
                b
            }),
        ] {
            let j = serde_json::to_string(&big).unwrap();
            assert_eq!(crate::fastview::parse(j.as_bytes()), None, "{field}");
            let e = serde_json::from_str::<CycleView>(&j)
                .unwrap_err()
                .to_string();
            assert!(e.starts_with(&format!("{field} holds 9 ")), "{e}");
        }
        // a version 2 line (points [u, v], absent values null) parses as serde parses it
        let v2 = r#"{"cycle":7,"tick":8,"t_s":0.007,"t_ref_s":0.006,"dt_s":0.001,"mode":"fault","fault":null,"law":"none","frame":2,"age_s":0.001,"fs":"vm","s_px":[[1.5,2.25],null],"s_star_px":[[0.0,1.0],[2.0,3.0]],"s_star_dot_px_s":[[0.0,0.0],[1.0,-1.0]],"err_max_px":null,"err_norm_px":null,"twist":[0.0,0.0,0.0,0.0,0.0,0.0],"twist_unrealised":[0.0,0.0,0.0,0.0,0.0,0.5],"q":null,"q_cmd":[0.1,0.2,0.3,0.4,0.5],"qdot_cmd":[0.0,0.0,0.0,0.0,0.0],"cmd":"hold","limited":0,"plant_state":3,"plant_flags":0,"timing":null}"#;
        let serde: CycleView = serde_json::from_str(v2).unwrap();
        assert_eq!(crate::fastview::parse(v2.as_bytes()), Some(serde));
        assert_eq!(serde.s_px.p[..2], [Some([1.5, 2.25]), None]);
        assert_eq!(
            (serde.q, serde.err_max_px, serde.timing),
            (None, None, None)
        );
        // unknown shapes: None, never a wrong value
        assert_eq!(crate::fastview::parse(b"{}"), None);
        assert_eq!(crate::fastview::parse(b"{\"cycle\":\"x\"}"), None);
        let j = serde_json::to_string(&record())
            .unwrap()
            .replace("\"mode\":\"fault\"", "\"mode\":\"flying\"");
        assert_eq!(crate::fastview::parse(j.as_bytes()), None);
        let j = serde_json::to_string(&record())
            .unwrap()
            .replace("\"q\":[", "\"q\":[[");
        assert_eq!(crate::fastview::parse(j.as_bytes()), None);
        let j = serde_json::to_string(&record())
            .unwrap()
            .replace("{\"u\":1.5,\"v\":2.25}", "{\"u\":1.5}");
        assert_eq!(crate::fastview::parse(j.as_bytes()), None);
    }

    #[test]
    fn percentiles_are_nearest_rank() {
        let v: Vec<f64> = (1..=1000).map(f64::from).collect();
        assert_eq!(pct_sorted(&v, 0.5), 500.0);
        assert_eq!(pct_sorted(&v, 0.99), 990.0);
        assert_eq!(pct_sorted(&v, 0.999), 999.0);
        assert_eq!(pct_sorted(&v, 1.0), 1000.0);
        // the selection gives the same as the sort, on shuffled data with repeats
        let mut w: Vec<f64> = (0..5000u64).map(|i| ((i * 7919) % 1013) as f64).collect();
        let mut sorted = w.clone();
        sorted.sort_by(f64::total_cmp);
        let ps = [0.5, 0.99, 0.999, 1.0];
        let got = select_pcts(&mut w, &ps);
        for (p, g) in ps.iter().zip(got) {
            assert_eq!(g, pct_sorted(&sorted, *p), "p = {p}");
        }
    }
}
