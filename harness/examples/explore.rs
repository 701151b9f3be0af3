//! Gain and kinematics study (dev tool): `cargo run -p daemon --example explore -- [options]`.

use control::controller::Projection;
use control::*;
use harness::*;
use model::scenario::{Interaction, Kinematics, Law};
use model::Scenario;

struct NoFf(SimPlant);
impl PlantModel for NoFf {
    fn observe(&mut self) -> Inputs {
        self.0.observe()
    }
    fn apply(&mut self, c: &control::controller::Command) {
        let mut c = *c;
        c.qdot = [0.0; 5];
        self.0.apply(&c)
    }
    fn q_true(&self) -> model::Vec5 {
        self.0.q_true()
    }
}

fn main() {
    let mut err = 0.0;
    let mut gain = 30.0;
    let mut kin = "strong".to_string();
    let mut scen = "thesis-visibility".to_string();
    let mut classical: Option<String> = None;
    let mut bw: Option<f64> = None;
    let mut cam: Option<f64> = None;
    let mut lat = 0u32;
    let mut noff = false;
    let mut dump = false;
    let mut small = false;
    let mut alt = true;
    let mut noise = 0.0;
    let mut ref_file: Option<String> = None;
    let mut mu: Option<f64> = None;
    let mut band: Option<f64> = None;
    let mut keep_err = false;
    let mut stall: Option<(u64, u64)> = None;
    let mut dstall: Option<(u64, u64)> = None;
    let args: Vec<String> = std::env::args().skip(1).collect();
    let mut i = 0;
    while i < args.len() {
        let v = args.get(i + 1).cloned().unwrap_or_default();
        match args[i].as_str() {
            "-e" => err = v.parse().unwrap(),
            "-g" => gain = v.parse().unwrap(),
            "-k" => kin = v,
            "-s" => scen = v,
            "-c" => classical = Some(v),
            "-b" => bw = Some(v.parse().unwrap()),
            "-r" => cam = Some(v.parse().unwrap()),
            "-l" => lat = v.parse().unwrap(),
            "-n" => noise = v.parse().unwrap(),
            "-f" => ref_file = Some(v),
            "--dstall" => {
                let (a, b) = v.split_once(',').unwrap();
                dstall = Some((a.parse().unwrap(), b.parse().unwrap()));
            }
            "--stall" => {
                let (a, b) = v.split_once(',').unwrap();
                stall = Some((a.parse().unwrap(), b.parse().unwrap()));
            }
            "--mu" => mu = Some(v.parse().unwrap()),
            "--band" => band = Some(v.parse().unwrap()),
            "--keep" => {
                keep_err = true;
                i -= 1
            }
            "--noff" => {
                noff = true;
                i -= 1
            }
            "--dump" => {
                dump = true;
                i -= 1
            }
            "--small" => {
                small = true;
                i -= 1
            }
            "--literal-goal" => {
                alt = false;
                i -= 1
            }
            o => panic!("unknown {o}"),
        }
        i += 2;
    }
    let mut sc = Scenario::resolve(&scen).unwrap();
    if !keep_err {
        sc.estimated_intrinsics = sc.camera.intrinsics.scaled(err);
    }
    sc.control.gain = gain;
    if let Some(b) = bw {
        sc.plant.servo_bandwidth_hz = b;
    }
    if let Some(r) = cam {
        sc.camera_rate_hz = r;
    }
    sc.camera_latency_frames = lat;
    sc.camera_noise_px = noise;
    sc.control.kinematics = match kin.as_str() {
        "rr" => Kinematics::ResolvedRate,
        "js" => Kinematics::JointSpace,
        _ => Kinematics::Strong,
    };
    if alt && ref_file.is_none() {
        goal_on_start_branch(&mut sc);
    }
    if small {
        sc.q_goal = sc.q_init + model::Vec5::new(2.0, 3.0, -3.0, 2.0, 5.0).map(f64::to_radians);
    }
    let r = if let Some(f) = &ref_file {
        model::Reference::from_json(&std::fs::read_to_string(f).unwrap()).unwrap()
    } else if let Some(c) = &classical {
        sc.control.law = Law::Classical;
        sc.control.interaction = match c.as_str() {
            "current" => Interaction::Current,
            "mean" => Interaction::Mean,
            _ => Interaction::Desired,
        };
        regulation_reference(&sc, &sc.q_goal.clone()).unwrap()
    } else {
        match joint_line_reference(&sc, 0.0) {
            Ok(r) => r,
            Err(e) => {
                println!("line: {e}");
                return;
            }
        }
    };
    let rr = daemon::reference::from_model(&r).unwrap();
    let mut cfg = ControllerConfig::from_scenario(&sc);
    if let Some(m) = mu {
        cfg.damping_px_per_rad = m;
    }
    if let Some(b) = band {
        cfg.damping_band_px_per_rad = b;
    }
    if kin == "se" {
        cfg.strong_projection = Projection::Euclidean;
    }
    let mut crobot = sc.robot.clone();
    if let Ok(f) = std::env::var("XACC") {
        let f: f64 = f.parse().unwrap();
        crobot.max_acceleration *= f;
    }
    let ctrl = Controller::new(cfg, crobot, rr);
    let t = std::time::Instant::now();
    let plant = SimPlant::new(&sc, vec![]);
    let (s, recs) = if let Some((at, len)) = dstall {
        let mut p = DaemonStall::new(plant, at, len);
        run_closed_loop(&ctrl, &mut p, 40000, Some(0.3))
    } else if let Some((at, len)) = stall {
        let mut p = Stall::new(plant, at, len);
        run_closed_loop(&ctrl, &mut p, 40000, Some(0.3))
    } else if noff {
        run_closed_loop(&ctrl, &mut NoFf(plant), 40000, Some(0.3))
    } else {
        let mut p = plant;
        run_closed_loop(&ctrl, &mut p, 40000, Some(0.3))
    };
    let last = recs.last().unwrap();
    println!("dur={:.2} mode={:?} fault={:?} track={:.4} max={:.3} final={:.5} fov={:.1} conv={:?} cycles={} ({:?})", r.duration_s, last.mode, last.fault, s.max_tracking_error_px, s.max_error_px, s.final_error_px, s.min_fov_margin_px, s.converged_at_s, s.cycles, t.elapsed());
    if dump {
        for r in recs
            .iter()
            .step_by(
                std::env::var("XSTEP")
                    .ok()
                    .and_then(|v| v.parse().ok())
                    .unwrap_or(250),
            )
            .filter(|r| {
                r.t_s
                    < std::env::var("XTMAX")
                        .ok()
                        .and_then(|v| v.parse().ok())
                        .unwrap_or(1e9)
            })
        {
            println!(
                "{:6} t={:.3} mode={:?} err={:?} q_cmd={:?} qd={:.3?} lim={} unreal={:.3?}",
                r.cycle,
                r.t_s,
                r.mode,
                r.err_max_px.map(|e| (e * 100.0).round() / 100.0),
                r.q_cmd.map(|v| (v.to_degrees() * 10.0).round() / 10.0),
                r.qdot_cmd,
                r.limited,
                r.twist_unrealised
            );
        }
    }
}
