//! `vservo roadmap build`: build a probabilistic roadmap for a scenario's robot and obstacles
//! (Algorithm 1) and write it to a file.

use anyhow::Context;
use model::Scenario;
use planner::{Progress, Roadmap, RoadmapParams, Stage};
use std::io::IsTerminal;
use std::path::PathBuf;
use std::time::Instant;

/// Arguments of `vservo roadmap`.
#[derive(clap::Args)]
pub struct Args {
    #[command(subcommand)]
    command: Command,
}

#[derive(clap::Subcommand)]
enum Command {
    /// Build a roadmap: uniform collision-free samples, k nearest neighbours, every edge checked.
    Build(BuildArgs),
}

/// Arguments of `vservo roadmap build`.
#[derive(clap::Args)]
pub struct BuildArgs {
    /// Scenario file or built-in name.
    #[arg(long)]
    scenario: String,
    /// Where to write the roadmap file.
    #[arg(long)]
    out: PathBuf,
    /// Number of nodes N (default: the scenario's `[planner] nodes`).
    #[arg(long)]
    nodes: Option<usize>,
    /// Neighbours k per node (default: `[planner] neighbors_build`).
    #[arg(long)]
    neighbors: Option<usize>,
    /// Sampler seed (default: `[planner] seed`).
    #[arg(long)]
    seed: Option<u64>,
    /// Worker threads (default: all cores).
    #[arg(long)]
    threads: Option<usize>,
    /// Print a JSON summary on stdout.
    #[arg(long)]
    json: bool,
}

/// Applies the command-line overrides to a scenario's planner section.
pub fn apply_overrides(
    sc: &mut Scenario,
    nodes: Option<usize>,
    neighbors: Option<usize>,
    seed: Option<u64>,
) -> anyhow::Result<()> {
    if let Some(n) = nodes {
        anyhow::ensure!(n > 0, "--nodes must be at least 1");
        sc.planner.nodes = n;
    }
    if let Some(k) = neighbors {
        anyhow::ensure!(k > 0, "--neighbors must be at least 1");
        sc.planner.neighbors_build = k;
    }
    if let Some(s) = seed {
        sc.planner.seed = s;
    }
    Ok(())
}

/// A progress bar on stderr when it is a terminal, nothing otherwise.
pub fn progress_reporter() -> Option<impl Fn(Progress) + Sync> {
    if !std::io::stderr().is_terminal() {
        return None;
    }
    let bar = indicatif::ProgressBar::new(1);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{prefix:>10} [{elapsed_precise}] {wide_bar} {pos}/{len} ({eta})",
        )
        .expect("valid template"),
    );
    Some(move |p: Progress| {
        let prefix = match p.stage {
            Stage::Sampling => "sampling",
            Stage::Neighbors => "neighbours",
            Stage::Edges => "edges",
        };
        bar.set_prefix(prefix);
        bar.set_length(p.total);
        bar.set_position(p.done);
        if p.stage == Stage::Edges && p.done == p.total {
            bar.finish_and_clear();
        }
    })
}

/// Builds the roadmap of a scenario (with a progress bar on a terminal).
pub fn build_for(sc: &Scenario, threads: Option<usize>) -> anyhow::Result<Roadmap> {
    let params = RoadmapParams::from_config(&sc.planner);
    let progress = progress_reporter();
    let run = || {
        planner::build(
            &sc.robot,
            &sc.scene,
            &params,
            progress.as_ref().map(|p| p as &(dyn Fn(Progress) + Sync)),
        )
    };
    let map = match threads {
        Some(t) => rayon::ThreadPoolBuilder::new()
            .num_threads(t)
            .build()
            .context("cannot start the worker threads")?
            .install(run),
        None => run(),
    };
    Ok(map?)
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let Command::Build(a) = args.command;
    let mut sc = Scenario::resolve(&a.scenario)?;
    apply_overrides(&mut sc, a.nodes, a.neighbors, a.seed)?;
    let t0 = Instant::now();
    let map = build_for(&sc, a.threads)?;
    let build_s = t0.elapsed().as_secs_f64();
    map.save(&a.out)?;
    let s = &map.stats;
    let (components, largest) = map.components();
    let edges = map.edges.len();
    if a.json {
        let v = serde_json::json!({
            "nodes": map.len(),
            "edges": edges,
            "build_s": build_s,
            "sampling_s": s.sampling_s,
            "knn_s": s.knn_s,
            "edge_check_s": s.edges_s,
            "samples_drawn": s.samples_drawn,
            "candidate_edges": s.candidate_edges,
            "checked_states": s.checked_states,
            "checked_states_per_edge": s.checked_states as f64 / (s.candidate_edges.max(1)) as f64,
            "ik_states": s.ik_states,
            "ik_states_per_edge": s.ik_states as f64 / (s.candidate_edges.max(1)) as f64,
            "threads": s.threads,
            "components": components,
            "largest_component": largest,
            "key": map.key.hex(),
            "out": a.out.display().to_string(),
        });
        println!("{v}");
    } else {
        println!(
            "roadmap: {} nodes, {} edges of {} candidates ({} components, largest {}) in {:.2} s \
             (sampling {:.2} s, kNN {:.2} s, edges {:.2} s; {:.1} checked states per edge) -> {}",
            map.len(),
            edges,
            s.candidate_edges,
            components,
            largest,
            build_s,
            s.sampling_s,
            s.knn_s,
            s.edges_s,
            s.checked_states as f64 / (s.candidate_edges.max(1)) as f64,
            a.out.display()
        );
    }
    Ok(())
}
