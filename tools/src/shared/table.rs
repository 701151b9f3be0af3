//! The human table of a run's summary: what `vservo inspect` and `vservo demo` print.

use model::text::name;
use runlog::summary::{FileSummary, Pct};

fn opt(v: Option<f64>, digits: usize, unit: &str) -> String {
    match v {
        Some(x) => format!("{x:.digits$} {unit}").trim_end().to_string(),
        None => "-".into(),
    }
}

/// The human table.
pub fn table(f: &FileSummary) -> String {
    let s = &f.summary;
    let mut rows: Vec<(String, String)> = Vec::new();
    let mut row = |k: &str, v: String| rows.push((k.to_string(), v));
    row("file", f.file.clone());
    row("scenario", s.scenario.clone());
    if let Some(id) = &f.run_id {
        row("run", id.clone());
    }
    if let Some(c) = &f.clock {
        row("clock", c.clone());
    }
    let state = if f.truncated {
        format!(
            "TRUNCATED ({})",
            f.truncated_reason.clone().unwrap_or_default()
        )
    } else {
        "complete".into()
    };
    row("file state", state);
    row("cycles", format!("{} over {:.3} s", s.cycles, s.duration_s));
    row("outcome", s.outcome.clone());
    row(
        "final mode",
        match (s.final_mode, s.final_fault) {
            (Some(m), Some(fl)) => format!("{} ({})", name(&m), name(&fl)),
            (Some(m), None) => name(&m),
            _ => "-".into(),
        },
    );
    row("converged at", opt(s.converged_at_s, 3, "s"));
    row("final error", opt(s.final_error_px, 4, "px"));
    row(
        "final error, last 0.5 s",
        opt(s.final_error_mean_px, 4, "px (mean)"),
    );
    row(
        "min guard clearance",
        opt(s.min_clearance_m.map(|c| c * 1e3), 1, "mm"),
    );
    row("max tracking error", opt(s.max_tracking_error_px, 3, "px"));
    row("max error", opt(s.max_error_px, 3, "px"));
    row("min FOV margin", opt(s.min_fov_margin_px, 1, "px"));
    row(
        "occluded feature cycles",
        s.occluded_feature_cycles.to_string(),
    );
    row("lost feature cycles", s.lost_feature_cycles.to_string());
    row("fault cycles", s.fault_cycles.to_string());
    row(
        "joint limit margin",
        opt(s.joint_limit_margin_deg, 2, "deg"),
    );
    row("cycles at a joint stop", s.at_stop_cycles.to_string());
    row("collisions", s.collisions.to_string());
    row(
        "max unrealised twist",
        format!("{:.3e}", s.max_unrealised_twist),
    );
    row("deadline misses", s.deadline_misses.to_string());
    let p4 = |p: &Option<Pct>| match p {
        Some(p) => format!(
            "p50 {:.1}  p99 {:.1}  p99.9 {:.1}  max {:.1} us",
            p.p50, p.p99, p.p999, p.max
        ),
        None => "- (lockstep)".into(),
    };
    row("period jitter", p4(&s.period_jitter_us));
    row("lateness", p4(&s.late_us));
    row(
        "compute",
        match &s.compute_us {
            Some(p) => format!("p50 {:.1}  p99 {:.1}  max {:.1} us", p.p50, p.p99, p.max),
            None => "- (lockstep)".into(),
        },
    );
    row(
        "dropped log records",
        format!(
            "{} (writer reported {})",
            s.dropped_log_records, f.dropped_log_records_reported
        ),
    );
    row(
        "file size",
        match f.bytes_per_cycle {
            Some(b) => format!(
                "{} bytes, {:.1} bytes/cycle, {} chunks",
                f.file_bytes, b, f.chunks
            ),
            None => format!("{} bytes", f.file_bytes),
        },
    );
    let w = rows.iter().map(|(k, _)| k.len()).max().unwrap_or(0);
    let mut out = String::new();
    for (k, v) in rows {
        out.push_str(&format!("{k:<w$}  {v}\n"));
    }
    if !f.events.is_empty() {
        out.push_str("events:\n");
        let n = f.events.len();
        for e in f.events.iter().take(20) {
            out.push_str(&format!("  {e}\n"));
        }
        if n > 20 {
            out.push_str(&format!("  ... {} more\n", n - 20));
        }
    }
    out
}
