//! `vservo inspect LOG.mcap [--json]`: the summary of a run, recomputed from the per-cycle
//! records of the log alone (`runlog::summary`, whose docs define every figure).

use crate::shared::table::table;
use runlog::summary::summarise_path;
use std::path::PathBuf;
use std::time::Instant;

/// Arguments of `vservo inspect`.
#[derive(clap::Args)]
pub struct Args {
    /// The MCAP log of a run (`run.mcap` of `vservo demo`, or a `vservo-daemon` log).
    log: PathBuf,
    /// Print the summary as JSON.
    #[arg(long)]
    json: bool,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let t0 = Instant::now();
    let f = summarise_path(&args.log)?;
    let dt = t0.elapsed().as_secs_f64();
    if args.json {
        println!("{}", serde_json::to_string_pretty(&f)?);
    } else {
        print!("{}", table(&f));
        println!(
            "(read and summarised in {:.3} s: {:.0} cycles/s)",
            dt,
            f.summary.cycles as f64 / dt.max(1e-9)
        );
    }
    if f.truncated {
        eprintln!(
            "vservo inspect: warning: {} is truncated; read to its last readable chunk",
            args.log.display()
        );
    }
    Ok(())
}
