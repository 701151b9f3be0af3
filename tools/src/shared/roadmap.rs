//! The roadmap of a scenario for the subcommands: built (with a progress bar on a terminal), or
//! loaded from the cache folder by its roadmap key and built and saved there when missing.

use anyhow::Context;
use model::Scenario;
use planner::{Progress, Roadmap, RoadmapKey, RoadmapParams, Stage};
use std::io::IsTerminal;
use std::path::{Path, PathBuf};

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

/// The roadmap cache folder: `$VSERVO_CACHE_DIR`, else `$XDG_CACHE_HOME/vservo`, else
/// `~/.cache/vservo`, else `./.vservo-cache`; roadmaps live in its `roadmaps/`.
pub fn cache_dir(explicit: Option<&Path>) -> PathBuf {
    if let Some(p) = explicit {
        return p.to_path_buf();
    }
    if let Some(p) = std::env::var_os("VSERVO_CACHE_DIR") {
        return PathBuf::from(p);
    }
    if let Some(p) = std::env::var_os("XDG_CACHE_HOME") {
        return PathBuf::from(p).join("vservo");
    }
    if let Some(p) = std::env::var_os("HOME") {
        return PathBuf::from(p).join(".cache").join("vservo");
    }
    PathBuf::from(".vservo-cache")
}

/// The roadmap of `sc`: loaded from `<cache>/roadmaps/<key>.prm` when it is there and valid,
/// else built (with a progress bar on a terminal) and saved there. Returns the map and whether it
/// came from the cache.
pub fn cached_roadmap(sc: &Scenario, cache: &Path) -> anyhow::Result<(Roadmap, bool, PathBuf)> {
    let params = RoadmapParams::from_config(&sc.planner);
    let key = RoadmapKey::compute(&sc.robot, &sc.scene, &params).hex();
    let dir = cache.join("roadmaps");
    let path = dir.join(format!("{key}.prm"));
    if path.is_file() {
        match Roadmap::load(&path, &sc.robot, &sc.scene, &params) {
            Ok(m) => return Ok((m, true, path)),
            Err(e) => eprintln!(
                "vservo: the cached roadmap {} is unusable ({e}); rebuilding",
                path.display()
            ),
        }
    }
    if std::io::stderr().is_terminal() {
        eprintln!(
            "building the roadmap of {} ({} nodes, k = {}); cached as {}",
            sc.name,
            sc.planner.nodes,
            sc.planner.neighbors_build,
            path.display()
        );
    }
    let map = build_for(sc, None)?;
    std::fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
    if let Err(e) = map.save(&path) {
        eprintln!("vservo: warning: cannot cache the roadmap: {e}");
    }
    Ok((map, false, path))
}
