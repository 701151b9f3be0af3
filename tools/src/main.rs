//! `vservo`: the command-line front end of vservo. One module per subcommand, which imports only
//! from [`shared`] (the steps several take), never from another subcommand; the maths lives in
//! `model` and `planner`, the controller in `control`, the log in `runlog`, the
//! in-process loop in `harness`, the processes in `daemon` and `sim-plant`.

use clap::{Parser, Subcommand};

mod demo;
mod eval;
mod export;
mod inspect;
mod kin;
mod plan;
mod plot;
mod roadmap;
mod shared;
mod view;

#[derive(Parser)]
#[command(
    name = "vservo",
    version,
    about = "Robust visual servoing of a 5-DOF arm: PRM path planning, 1 kHz IBVS tracking, logs",
    long_about = "vservo plans a camera path with a probabilistic roadmap from an initial and a \
desired image of a planar target, and tracks the resulting image trajectory with IBVS.\n\n\
Scenarios are TOML files (see the README) or the names of built-in scenarios: \
thesis-visibility, thesis-occlusion."
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Forward and inverse kinematics of the camera, for checking a setup.
    Kin(kin::Args),
    /// Build a probabilistic roadmap for a scenario's robot and obstacles.
    Roadmap(roadmap::Args),
    /// Plan a reference (s*(t), Psi(t)) for a scenario.
    Plan(plan::Args),
    /// Summarise a run from its MCAP log alone (recomputed from the per-cycle records).
    Inspect(inspect::Args),
    /// Export a run's MCAP log as CSV files (cycles, poses, events) with its attachments.
    Export(export::Args),
    /// Draw a run's figures (PNG and SVG) from its MCAP log: tracking (Fig. 4.9), camera path,
    /// planned image trajectories, initial and desired images.
    Plot(plot::Args),
    /// Run scenarios in lockstep (in process) and check them against their [expect] tables.
    Eval(eval::Args),
    /// Plan, run vservo-plant and vservo-daemon, log, plot and summarise one scenario.
    Demo(demo::Args),
    /// Serve a running daemon's signals live to Foxglove (WebSocket, the log's topics and
    /// schemas).
    View(view::Args),
}

fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Kin(a) => kin::run(a),
        Command::Roadmap(a) => roadmap::run(a),
        Command::Plan(a) => plan::run(a),
        Command::Inspect(a) => inspect::run(a),
        Command::Export(a) => export::run(a),
        Command::Plot(a) => plot::run(a),
        Command::Eval(a) => eval::run(a),
        Command::Demo(a) => demo::run(a),
        Command::View(a) => view::run(a),
    };
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("vservo: error: {e:#}");
            // a demo stopped by a signal says so in its code (128 + the signal), as a shell does
            match e.downcast_ref::<demo::Interrupted>() {
                Some(i) => std::process::ExitCode::from((128 + i.signal) as u8),
                None => std::process::ExitCode::FAILURE,
            }
        }
    }
}
