//! Command-line flags more than one subcommand takes.

use super::roadmap::cache_dir;
use model::Scenario;
use std::path::PathBuf;

/// The flags `vservo roadmap build` and `vservo plan` share: the scenario, its roadmap overrides
/// and the JSON switch.
#[derive(clap::Args, Debug, Clone, Default)]
pub struct ScenarioFlags {
    /// Scenario file or built-in name.
    #[arg(long)]
    pub scenario: String,
    /// Number of roadmap nodes N, 1 to 1000000 (default: the scenario's `[planner] nodes`).
    #[arg(long)]
    pub nodes: Option<usize>,
    /// Neighbours k per roadmap node, 1 to 1000 (default: `[planner] neighbors_build`).
    #[arg(long)]
    pub neighbors: Option<usize>,
    /// Sampler seed (default: `[planner] seed`).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Print a JSON summary on stdout.
    #[arg(long)]
    pub json: bool,
}

impl ScenarioFlags {
    /// The scenario with the roadmap overrides applied to its planner section.
    pub fn resolve(&self) -> anyhow::Result<Scenario> {
        let mut sc = Scenario::resolve(&self.scenario)?;
        self.apply(&mut sc)?;
        Ok(sc)
    }

    /// Applies the roadmap overrides to a scenario's planner section.
    fn apply(&self, sc: &mut Scenario) -> anyhow::Result<()> {
        use model::scenario::{MAX_NEIGHBORS, MAX_NODES};
        if let Some(n) = self.nodes {
            anyhow::ensure!(
                (1..=MAX_NODES).contains(&n),
                "--nodes {n}: expected an integer in [1, {MAX_NODES}]"
            );
            sc.planner.nodes = n;
        }
        if let Some(k) = self.neighbors {
            anyhow::ensure!(
                (1..=MAX_NEIGHBORS).contains(&k),
                "--neighbors {k}: expected an integer in [1, {MAX_NEIGHBORS}]"
            );
            sc.planner.neighbors_build = k;
        }
        if let Some(s) = self.seed {
            sc.planner.seed = s;
        }
        Ok(())
    }
}

/// The roadmap cache folder of `vservo eval` and `vservo demo`.
#[derive(clap::Args, Debug, Clone, Default)]
pub struct CacheFlags {
    /// Roadmap cache folder [env: VSERVO_CACHE_DIR; default: $XDG_CACHE_HOME/vservo or
    /// ~/.cache/vservo].
    #[arg(long, value_name = "DIR")]
    pub cache_dir: Option<PathBuf>,
}

impl CacheFlags {
    /// The cache folder these flags name ([`cache_dir`](super::roadmap::cache_dir)).
    pub fn dir(&self) -> PathBuf {
        cache_dir(self.cache_dir.as_deref())
    }
}

/// `--iceoryx2-config`, for the subcommands that talk iceoryx2 (`plan --publish`, `demo` and the
/// processes it starts, `view`).
#[derive(clap::Args, Debug, Clone, Default)]
pub struct Iceoryx2Flags {
    /// iceoryx2 config file [env: VSERVO_ICEORYX2_CONFIG; default: iceoryx2's lookup,
    /// config/iceoryx2.toml, ~/.config/iceoryx2/iceoryx2.toml, /etc/iceoryx2/iceoryx2.toml].
    #[arg(long, value_name = "FILE")]
    pub iceoryx2_config: Option<PathBuf>,
}

impl Iceoryx2Flags {
    /// Chooses the process's iceoryx2 config (`ipc_schema::conn::init_config`); first thing in
    /// the subcommand.
    pub fn init(&self) -> anyhow::Result<()> {
        ipc_schema::conn::init_config(self.iceoryx2_config.as_deref())?;
        Ok(())
    }
}
