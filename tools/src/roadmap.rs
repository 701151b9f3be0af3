//! `vservo roadmap` (issue 3; being written).

/// Arguments of `vservo roadmap`.
#[derive(clap::Args)]
pub struct Args {}

pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`vservo roadmap` is not implemented yet")
}
