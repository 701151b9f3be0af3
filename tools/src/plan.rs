//! `vservo plan` (issue 3; being written).

/// Arguments of `vservo plan`.
#[derive(clap::Args)]
pub struct Args {}

pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`vservo plan` is not implemented yet")
}
