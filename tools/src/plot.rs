//! `vservo plot LOG.mcap --out DIR`: the figures of a run, as PNG and SVG, from the log alone
//! (drawn by [`crate::shared::figures`], whose docs list them).

use crate::shared::figures::plot;
use std::path::PathBuf;

/// Arguments of `vservo plot`.
#[derive(clap::Args)]
pub struct Args {
    /// The MCAP log of a run.
    log: PathBuf,
    /// Folder for the figures (created if missing).
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    for f in plot(&args.log, &args.out)? {
        println!("{}", f.display());
    }
    Ok(())
}
