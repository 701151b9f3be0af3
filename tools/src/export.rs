//! `vservo export LOG.mcap --csv DIR`: the log as CSV files a spreadsheet or pandas opens.
//!
//! Writes into DIR:
//! - `cycles.csv`: one row per cycle record, every field of `runlog::CycleRecord`
//!   flattened (`u0, v0, ...` for the features, at most `runlog::record::MAX_FEATURES` of them:
//!   the reader refuses a record with more; `e_u0, e_v0, ...` for the error, `q1..q5` for
//!   joints, ...); an empty cell is a value absent from the log (not finite, not measured, or
//!   not stored by the log's record version: `e_*` and `q_rel*` are new in version 3).
//! - `poses.csv`: the camera poses (`foxglove.PoseInFrame`, base frame).
//! - `events.csv`: the events.
//! - `metadata.json`, and the attachments as files (`scenario.toml`, `reference.json`).
//! - `summary.json`: what `vservo inspect --json` prints.
//!
//! Floats are written in Rust's shortest round-trip form, so a CSV value parses back to the
//! logged number exactly.

use anyhow::Context;
use model::text::name;
use runlog::reader::{read_log, Topics};
use runlog::CycleRecord;
use std::fmt::Write as _;
use std::io::Write;
use std::path::{Path, PathBuf};

/// Arguments of `vservo export`.
#[derive(clap::Args)]
pub struct Args {
    /// The MCAP log of a run.
    log: PathBuf,
    /// Write CSV files into this folder (created if missing).
    #[arg(long, value_name = "DIR")]
    csv: PathBuf,
}

fn opt(s: &mut String, v: Option<f64>) {
    if let Some(x) = v {
        let _ = write!(s, "{x}");
    }
}

fn csv_text(t: &str) -> String {
    if t.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", t.replace('"', "\"\""))
    } else {
        t.to_string()
    }
}

/// The header of `cycles.csv` for `n` features.
pub fn cycles_header(n: usize) -> String {
    let mut h = vec![
        "cycle", "tick", "t_s", "t_ref_s", "dt_s", "mode", "fault", "law", "frame", "age_s", "fs",
    ]
    .into_iter()
    .map(String::from)
    .collect::<Vec<_>>();
    for (pre, a, b) in [
        ("", "u", "v"),
        ("star_", "u", "v"),
        ("star_dot_", "u", "v"),
        ("e_", "u", "v"),
    ] {
        for j in 0..n {
            h.push(format!("{pre}{a}{j}"));
            h.push(format!("{pre}{b}{j}"));
        }
    }
    h.extend(["err_max_px", "err_norm_px"].map(String::from));
    for pre in ["twist_", "twist_unrealised_"] {
        for c in ["vx", "vy", "vz", "wx", "wy", "wz"] {
            h.push(format!("{pre}{c}"));
        }
    }
    for pre in ["q", "q_rel", "q_cmd", "qdot_cmd"] {
        for i in 1..=5 {
            h.push(format!("{pre}{i}"));
        }
    }
    h.extend(
        [
            "cmd",
            "limited",
            "plant_state",
            "plant_flags",
            "late_ns",
            "period_ns",
            "compute_ns",
            "miss",
        ]
        .map(String::from),
    );
    h.join(",")
}

/// One row of `cycles.csv` (`n` feature columns; missing ones empty).
pub fn cycles_row(r: &CycleRecord, n: usize, s: &mut String) {
    s.clear();
    let _ = write!(
        s,
        "{},{},{},{},{},{},{},{},{},{},{}",
        r.cycle,
        r.tick,
        r.t_s,
        r.t_ref_s,
        r.dt_s,
        name(&r.mode),
        r.fault.map(|f| name(&f)).unwrap_or_default(),
        name(&r.law),
        r.frame,
        r.age_s,
        r.fs
    );
    for j in 0..n {
        let p = r.s_px.get(j).copied().flatten();
        s.push(',');
        opt(s, p.map(|p| p[0]));
        s.push(',');
        opt(s, p.map(|p| p[1]));
    }
    for a in [&r.s_star_px, &r.s_star_dot_px_s] {
        for j in 0..n {
            let p = a.get(j);
            s.push(',');
            opt(s, p.map(|p| p[0]));
            s.push(',');
            opt(s, p.map(|p| p[1]));
        }
    }
    for j in 0..n {
        let p = r.e_px.get(j).copied().flatten();
        s.push(',');
        opt(s, p.map(|p| p[0]));
        s.push(',');
        opt(s, p.map(|p| p[1]));
    }
    for v in [r.err_max_px, r.err_norm_px] {
        s.push(',');
        opt(s, v);
    }
    for x in r.twist.iter().chain(&r.twist_unrealised) {
        let _ = write!(s, ",{x}");
    }
    for q in [r.q, r.q_rel] {
        for i in 0..5 {
            s.push(',');
            opt(s, q.map(|q| q[i]));
        }
    }
    for x in r.q_cmd.iter().chain(&r.qdot_cmd) {
        let _ = write!(s, ",{x}");
    }
    let _ = write!(
        s,
        ",{},{},{},{}",
        name(&r.cmd),
        r.limited,
        r.plant_state,
        r.plant_flags
    );
    match &r.timing {
        Some(t) => {
            let _ = write!(
                s,
                ",{},{},{},{}",
                t.late_ns,
                t.period_ns,
                t.compute_ns,
                u8::from(t.miss)
            );
        }
        None => s.push_str(",,,,"),
    }
    s.push('\n');
}

fn create(dir: &Path, name: &str) -> anyhow::Result<std::io::BufWriter<std::fs::File>> {
    let p = dir.join(name);
    Ok(std::io::BufWriter::with_capacity(
        1 << 20,
        std::fs::File::create(&p).with_context(|| format!("cannot create {}", p.display()))?,
    ))
}

/// Exports `log` into `dir`; returns the files written.
pub fn export(log_path: &Path, dir: &Path) -> anyhow::Result<Vec<PathBuf>> {
    let log = read_log(log_path, Topics::ALL)?;
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let mut files = Vec::new();
    let n = log
        .cycles
        .iter()
        .map(|r| r.fs.len().max(r.s_px.len()))
        .max()
        .unwrap_or(0)
        .min(runlog::record::MAX_FEATURES);
    {
        let mut w = create(dir, "cycles.csv")?;
        writeln!(w, "{}", cycles_header(n))?;
        let mut s = String::with_capacity(2048);
        for r in &log.cycles {
            cycles_row(r, n, &mut s);
            w.write_all(s.as_bytes())?;
        }
        w.flush()?;
        files.push(dir.join("cycles.csv"));
    }
    {
        let mut w = create(dir, "poses.csv")?;
        writeln!(w, "log_time_ns,stamp_s,frame_id,x_m,y_m,z_m,qx,qy,qz,qw")?;
        for (t, p) in &log.poses {
            let (a, o) = (&p.pose.position, &p.pose.orientation);
            let stamp = f64::from(p.timestamp.sec) + f64::from(p.timestamp.nsec) * 1e-9;
            writeln!(
                w,
                "{t},{stamp},{},{},{},{},{},{},{},{}",
                csv_text(&p.frame_id),
                a.x,
                a.y,
                a.z,
                o.x,
                o.y,
                o.z,
                o.w
            )?;
        }
        w.flush()?;
        files.push(dir.join("poses.csv"));
    }
    {
        let mut w = create(dir, "events.csv")?;
        writeln!(w, "t_s,cycle,event,detail")?;
        for e in &log.events {
            writeln!(
                w,
                "{},{},{},{}",
                e.t_s,
                e.cycle,
                csv_text(&name(&e.event)),
                csv_text(&e.detail)
            )?;
        }
        w.flush()?;
        files.push(dir.join("events.csv"));
    }
    let md = serde_json::to_string_pretty(&log.metadata)?;
    std::fs::write(dir.join("metadata.json"), md)?;
    files.push(dir.join("metadata.json"));
    for (name, data) in &log.attachments {
        // attachment names are plain file names in vservo logs; keep only the last component
        let Some(base) = Path::new(name).file_name() else {
            continue;
        };
        let p = dir.join(base);
        std::fs::write(&p, data).with_context(|| format!("cannot write {}", p.display()))?;
        files.push(p);
    }
    let summary = runlog::summary::summarise_path(log_path)?;
    std::fs::write(
        dir.join("summary.json"),
        serde_json::to_string_pretty(&summary)?,
    )?;
    files.push(dir.join("summary.json"));
    if let Some(t) = &log.truncated {
        eprintln!(
            "vservo export: warning: {} is truncated ({t}); exported what was readable",
            log_path.display()
        );
    }
    Ok(files)
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let files = export(&args.log, &args.csv)?;
    for f in files {
        println!("{}", f.display());
    }
    Ok(())
}
