//! The tools bound their work by the input: a record over its schema's limits (more than
//! `runlog::record::MAX_FEATURES` features) is refused by `vservo inspect`, `export` and `plot`
//! with an error naming the topic, the log time, the field and the limit, and nothing big is
//! written; a log of absurd values (features at +-1e308) plots and finishes.

use crate::support::daemon::Proc;
use crate::support::tools::*;
use runlog::record::MAX_FEATURES;
use runlog::CycleRecord;
use std::path::{Path, PathBuf};
use std::time::Duration;

/// A lockstep log of `n` plain records of thesis-visibility, each changed by `f`.
fn log_of(dir: &Path, n: u64, f: impl Fn(&mut CycleRecord)) -> PathBuf {
    let sc = model::Scenario::resolve("thesis-visibility").unwrap();
    let recs: Vec<CycleRecord> = (0..n)
        .map(|c| {
            let mut r = plain_record(&sc, c);
            f(&mut r);
            r
        })
        .collect();
    write_log(
        dir,
        run_info(&sc, "{}", "lockstep"),
        &recs,
        &[],
        0,
        Duration::ZERO,
    )
}

/// Bytes of every file under `dir` (0 when it does not exist).
fn bytes_under(dir: &Path) -> u64 {
    let Ok(rd) = std::fs::read_dir(dir) else {
        return 0;
    };
    rd.flatten()
        .map(|e| {
            let m = e.metadata().unwrap();
            if m.is_dir() {
                bytes_under(&e.path())
            } else {
                m.len()
            }
        })
        .sum()
}

/// `vservo ARGS` run to its end (a safety bound of 10 minutes, far above the seconds it takes:
/// a hang fails the test instead of stalling the suite); returns (success, stderr).
fn run_to_end(args: &[&str], dir: &Path) -> (bool, String) {
    let args: Vec<String> = args.iter().map(|s| s.to_string()).collect();
    let mut p = Proc::spawn("vservo", &args, &[], dir);
    let st = p.expect_exit(Duration::from_secs(600));
    (st.success(), p.log_text())
}

#[test]
fn a_5_mb_fs_string_is_refused_by_export_inspect_and_plot_and_nothing_big_is_written() {
    let dir = tmpdir("bounds-fs");
    let fs_len = 5_000_000;
    // cycle 3 carries 5 MB of feature letters (the writer does not check what it is handed)
    let log = log_of(&dir.join("log"), 10, |r| {
        if r.cycle == 3 {
            r.fs = "v".repeat(fs_len);
        }
    });
    assert!(std::fs::metadata(&log).unwrap().len() < 1_000_000, "zstd");
    // the record's log time: the run's start (1.7e18 ns) plus 3 ms
    let want = [
        "/vservo/cycle",
        "1700000000.003000000 s",
        &format!("fs holds {fs_len} bytes, more than the {MAX_FEATURES} the log's schema allows"),
    ];
    let l = log.to_str().unwrap();
    for (tool, out) in [("export", "--csv"), ("plot", "--out"), ("inspect", "")] {
        let out_dir = dir.join(format!("{tool}-out"));
        let o = out_dir.to_str().unwrap();
        let args: Vec<&str> = if out.is_empty() {
            vec![tool, l]
        } else {
            vec![tool, l, out, o]
        };
        let (ok, err) = run_to_end(&args, &dir);
        assert!(!ok, "vservo {tool} accepted the record");
        for w in want {
            assert!(err.contains(w), "vservo {tool}: {w:?} not in:\n{err}");
        }
        assert!(
            err.contains(l),
            "vservo {tool} does not name the file:\n{err}"
        );
        let written = bytes_under(&out_dir);
        assert!(written < 100_000, "vservo {tool} wrote {written} bytes");
    }
    // one letter over the limit is refused too, and the limit itself exports one row per
    // record with MAX_FEATURES feature columns
    let over = log_of(&dir.join("over"), 5, |r| {
        r.fs = "v".repeat(MAX_FEATURES + 1)
    });
    let (ok, err) = run_to_end(
        &["inspect", over.to_str().unwrap(), "--json"],
        &dir.join("over"),
    );
    assert!(!ok && err.contains("fs holds 9 bytes"), "{err}");
    let at = log_of(&dir.join("at"), 5, |r| {
        r.fs = "v".repeat(MAX_FEATURES);
        r.s_px = vec![Some([1.0, 2.0]); MAX_FEATURES];
        r.s_star_px = vec![[1.0, 2.0]; MAX_FEATURES];
        r.s_star_dot_px_s = vec![[0.0, 0.0]; MAX_FEATURES];
        r.e_px = vec![None; MAX_FEATURES];
    });
    let text = export_cycles_csv(&at, &dir.join("at-csv"));
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), 1 + 5, "a header and one row per record");
    let header: Vec<&str> = lines[0].split(',').collect();
    let last = format!("u{}", MAX_FEATURES - 1);
    assert!(header.contains(&last.as_str()), "{}", lines[0]);
    assert!(!header.contains(&format!("u{MAX_FEATURES}").as_str()));
    assert!(lines[1..]
        .iter()
        .all(|l| l.split(',').count() == header.len()));
}

#[test]
fn a_log_of_features_at_1e308_plots_and_finishes() {
    let dir = tmpdir("bounds-huge");
    // cycles 100-199 log absurd but finite values: features, s*, errors, twists, joints
    let log = log_of(&dir.join("log"), 400, |r| {
        if (100..200).contains(&r.cycle) {
            let s = if r.cycle % 2 == 0 { 1e308 } else { -1e308 };
            r.s_px[0] = Some([s, -s]);
            r.s_px[1] = Some([f64::MAX, f64::MIN_POSITIVE]);
            r.s_star_px[2] = [-s, s];
            r.e_px[0] = Some([s, s]);
            r.err_max_px = Some(f64::MAX);
            r.twist = [s, -s, s, -s, s, -s];
            r.q = Some([s; 5]);
        }
    });
    let out = dir.join("plots");
    let (ok, err) = run_to_end(
        &[
            "plot",
            log.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ],
        &dir,
    );
    assert!(ok, "vservo plot failed:\n{err}");
    for name in [
        "tracking",
        "planned_image_trajectories",
        "initial_desired_images",
    ] {
        let png = out.join(format!("{name}.png"));
        image::open(&png).unwrap_or_else(|e| panic!("{}: {e}", png.display()));
        assert!(
            std::fs::metadata(out.join(format!("{name}.svg")))
                .unwrap()
                .len()
                > 0
        );
    }
    // export keeps the exact numbers
    let text = export_cycles_csv(&log, &dir.join("csv"));
    assert!(
        text.contains(&format!("{}", 1e308)),
        "1e308 not in cycles.csv"
    );
}
