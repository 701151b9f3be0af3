//! `vservo roadmap build`: build a probabilistic roadmap for a scenario's robot and obstacles
//! (Algorithm 1) and write it to a file.

use crate::shared::flags::ScenarioFlags;
use crate::shared::roadmap::build_for;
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
    #[command(flatten)]
    flags: ScenarioFlags,
    /// Where to write the roadmap file.
    #[arg(long)]
    out: PathBuf,
    /// Worker threads (default: all cores; in [1, 1024]).
    #[arg(long, value_parser = |v: &str| model::text::count_in(v, (1, 1024)))]
    threads: Option<usize>,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let Command::Build(a) = args.command;
    let sc = a.flags.resolve()?;
    let t0 = Instant::now();
    let map = build_for(&sc, a.threads)?;
    let build_s = t0.elapsed().as_secs_f64();
    map.save(&a.out)?;
    let s = &map.stats;
    let (components, largest) = map.components();
    let edges = map.edges.len();
    if a.flags.json {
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
