//! `vservo plan`: plan a reference (s*(t), Psi(t)) for a scenario with the PRM planner, or write a
//! regulation-only reference for classical IBVS.

use crate::shared::flags::ScenarioFlags;
use crate::shared::reference::regulation_only;
use crate::shared::roadmap::build_for;
use anyhow::Context;
use planner::{inputs, Roadmap, RoadmapParams};
use std::path::PathBuf;
use std::time::Instant;

/// Arguments of `vservo plan`.
#[derive(clap::Args)]
pub struct Args {
    #[command(flatten)]
    iceoryx2: crate::shared::flags::Iceoryx2Flags,
    #[command(flatten)]
    flags: ScenarioFlags,
    /// Roadmap file built for this scenario (`vservo roadmap build`); without it one is built.
    #[arg(long)]
    roadmap: Option<PathBuf>,
    /// Where to write the reference (JSON).
    #[arg(long)]
    out: PathBuf,
    /// Write a reference holding only the desired image (classical IBVS).
    #[arg(long)]
    regulation_only: bool,
    /// Also hand the reference to the running vservo-daemon's control service (ack or error)
    #[arg(long)]
    publish: bool,
    /// iceoryx2 service-name prefix of the daemon (default: $VSERVO_PREFIX, else `vservo`).
    #[arg(long, requires = "publish")]
    prefix: Option<String>,
    /// How long to wait for the daemon's answer (s, in [0.001, 3600]).
    #[arg(long, value_name = "S", default_value_t = 5.0, requires = "publish", value_parser = |v: &str| model::text::number_in(v, (0.001, 3600.0)))]
    publish_timeout_s: f64,
}

/// Hands a reference to the daemon's control service and waits for its answer.
fn publish(r: &model::Reference, prefix: Option<&str>, timeout_s: f64) -> anyhow::Result<String> {
    let prefix = ipc_schema::Prefix::resolve(prefix)?;
    let wire = daemon::reference::to_wire(r).map_err(|e| anyhow::anyhow!("{e}"))?;
    let ipc = ipc_schema::Ipc::builder(&prefix, "vservo-plan")
        .cleanup_stale(false)
        .create()
        .context("iceoryx2 node")?;
    let mut client = ipc.client::<ipc_schema::DaemonControl>()?;
    let timeout = std::time::Duration::from_secs_f64(timeout_s.max(0.01));
    let resp = client.load_reference(&wire, timeout).with_context(|| {
        format!("no answer from a vservo-daemon on prefix `{prefix}` within {timeout_s} s")
    })?;
    if resp.is_ok() {
        Ok(format!(
            "published: the daemon on prefix `{prefix}` acknowledged reference {:016x}",
            resp.status.reference_id
        ))
    } else {
        anyhow::bail!(
            "the daemon on prefix `{prefix}` refused the reference: {} ({:?})",
            resp.message(),
            resp.error_code()
        )
    }
}

fn maybe_publish(args: &Args, r: &model::Reference) -> anyhow::Result<()> {
    if args.publish {
        let msg = publish(r, args.prefix.as_deref(), args.publish_timeout_s)?;
        eprintln!("{msg}");
    }
    Ok(())
}

fn write_reference(path: &PathBuf, r: &model::Reference) -> anyhow::Result<()> {
    std::fs::write(path, r.to_json())
        .with_context(|| format!("cannot write the reference to {}", path.display()))
}

pub fn run(args: Args) -> anyhow::Result<()> {
    args.iceoryx2.init()?;
    let sc = args.flags.resolve()?;
    let (input, estimate) = inputs::scenario_inputs(&sc)?;
    if let Some(c) = crate::shared::reference::CalibrationSummary::of(&sc, &estimate) {
        let [fx, fy, cx, cy] = c.intrinsics_px;
        match (&c.failure, c.rms_px) {
            (Some(why), _) => eprintln!(
                "calibration failed ({} probes): {why}; planning with the [estimate] intrinsics",
                c.probes
            ),
            (None, rms) => eprintln!(
                "calibration: {} probes give fx {fx:.2}, fy {fy:.2}, cx {cx:.2}, cy {cy:.2} px \
                 (RMS {:.3} px)",
                c.probes,
                rms.unwrap_or(f64::NAN)
            ),
        }
    }

    if args.regulation_only {
        let r = regulation_only(&sc, &input, &estimate)?;
        write_reference(&args.out, &r)?;
        maybe_publish(&args, &r)?;
        if args.flags.json {
            println!(
                "{}",
                serde_json::json!({
                    "found": true, "reason": null, "regulation_only": true, "samples": 0,
                    "duration_s": 0.0, "out": args.out.display().to_string(),
                })
            );
        } else {
            println!("regulation-only reference -> {}", args.out.display());
        }
        return Ok(());
    }

    let t0 = Instant::now();
    let map = match &args.roadmap {
        Some(p) => Roadmap::load(
            p,
            &sc.robot,
            &sc.scene,
            &RoadmapParams::from_config(&sc.planner),
        )
        .with_context(|| format!("roadmap {}", p.display()))?,
        None => build_for(&sc, None)?,
    };
    let roadmap_s = t0.elapsed().as_secs_f64();
    let planner = inputs::scenario_planner(&sc, &map);
    match planner.plan(&sc.name, &input) {
        Ok(mut plan) => {
            plan.reference = inputs::controller_reference(&estimate, plan.reference);
            write_reference(&args.out, &plan.reference)?;
            maybe_publish(&args, &plan.reference)?;
            let r = &plan.report;
            let asked = input.intrinsics_uncertainty;
            if let Some(w) = planner::PlanReport::fallback_warning(asked, r.uncertainty_held) {
                eprintln!("{w}");
            }
            if args.flags.json {
                println!(
                    "{}",
                    serde_json::json!({
                        "found": true,
                        "reason": null,
                        "roadmap_nodes": r.roadmap_nodes,
                        "roadmap_edges": map.edges.len(),
                        "roadmap_s": roadmap_s,
                        "path_nodes": r.path_nodes,
                        "waypoints": r.waypoints,
                        "samples": r.samples,
                        "duration_s": r.duration_s,
                        "min_fov_margin_px": r.min_fov_margin_px,
                        "min_joint_margin_deg": r.min_joint_margin_deg,
                        "min_clearance_m": r.min_clearance_m,
                        "query_ms": r.query_ms,
                        "post_ms": r.post_ms,
                        "goal_blend_px": r.goal_blend_px,
                        "goal_residual_m": r.goal_residual_m,
                        "goal_residual_deg": r.goal_residual_rad.to_degrees(),
                        "goal_image_error_px": r.goal_image_error_px,
                        "q_goal_deg": r.q_goal.iter().map(|v| v.to_degrees()).collect::<Vec<_>>(),
                        "smoothing": r.smoothing,
                        "path_cost": r.path_cost,
                        "camera_path_m": r.camera_path.length_m,
                        "camera_turn_deg": r.camera_path.turn_rad.to_degrees(),
                        "straight_line_m": r.camera_path.straight_m,
                        "straight_line_deg": r.camera_path.straight_rad.to_degrees(),
                        "expanded": r.search.expanded,
                        "edges_checked": r.search.edges_checked,
                        "edges_failed": r.search.edges_failed,
                        "checked_states": r.search.checked_states,
                        "start_links": r.search.start_links,
                        "goal_links": r.search.goal_links,
                        "candidate_nodes": r.search.candidate_nodes,
                        "candidate_nodes_visible": r.search.candidate_nodes_visible,
                        "view_draws": r.search.view_draws,
                        "view_samples": r.search.view_samples,
                        "view_samples_connected": r.search.view_samples_connected,
                        "view_edges": r.search.view_edges,
                        "route_states": r.search.route_states,
                        "route_found": r.search.route_found,
                        "uncertainty_held": r.uncertainty_held,
                        "out": args.out.display().to_string(),
                    })
                );
            } else {
                println!(
                    "planned: {} path nodes -> {} waypoints ({}), {} samples over {:.2} s, min FOV \
                     margin {:.1} px, min joint margin {:.2} deg, min clearance {:.1} mm, goal \
                     blend {:.2} px, camera path {:.3} m / {:.1} deg (straight line {:.3} m / \
                     {:.1} deg), query {:.1} ms -> {}",
                    r.path_nodes,
                    r.waypoints,
                    r.smoothing,
                    r.samples,
                    r.duration_s,
                    r.min_fov_margin_px,
                    r.min_joint_margin_deg,
                    r.min_clearance_m * 1e3,
                    r.goal_blend_px,
                    r.camera_path.length_m,
                    r.camera_path.turn_rad.to_degrees(),
                    r.camera_path.straight_m,
                    r.camera_path.straight_rad.to_degrees(),
                    r.query_ms,
                    args.out.display()
                );
            }
            Ok(())
        }
        Err(e) => {
            if args.flags.json {
                println!(
                    "{}",
                    serde_json::json!({
                        "found": false,
                        "reason": e.to_string(),
                        "reason_code": e.kind.code(),
                        "roadmap_nodes": map.len(),
                        "roadmap_edges": map.edges.len(),
                        "path_nodes": 0,
                        "samples": 0,
                        "duration_s": 0.0,
                        "min_fov_margin_px": null,
                        "query_ms": e.query_ms,
                        "checked_states": e.checked_states,
                    })
                );
            }
            Err(anyhow::anyhow!("no plan: {e}"))
        }
    }
}
