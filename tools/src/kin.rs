//! `vservo kin fk|ik`: the camera pose of a joint configuration and the configuration of a camera
//! pose, for engineers checking a setup (and for tests).

use anyhow::{bail, Context, Result};
use clap::Subcommand;
use model::{Robot, Scenario, Vec5};
use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};

/// Arguments of `vservo kin`.
#[derive(clap::Args)]
pub struct Args {
    #[command(subcommand)]
    command: KinCommand,
}

#[derive(Subcommand)]
enum KinCommand {
    /// Camera pose in the base frame for joint angles in degrees.
    Fk {
        /// The five joint angles (deg), in vservo's convention (see the README).
        #[arg(
            long = "deg",
            num_args = 5,
            value_name = "Q",
            allow_negative_numbers = true,
            required = true
        )]
        q_deg: Vec<f64>,
        /// Scenario file or built-in name whose robot to use (default: the built-in crs-a255
        /// with an 8 mm lens).
        #[arg(long)]
        scenario: Option<String>,
        /// Print JSON: {"position_m":[x,y,z],"quaternion_wxyz":[w,x,y,z],"rotation":[[..],[..],[..]]}.
        #[arg(long)]
        json: bool,
    },
    /// Joint angles that put the camera at a pose (the closest reachable one, with its residual).
    Ik {
        /// Camera centre in the base frame (m).
        #[arg(
            long = "position-m",
            num_args = 3,
            value_name = "X",
            allow_negative_numbers = true,
            required = true
        )]
        position_m: Vec<f64>,
        /// Camera orientation as a unit quaternion w x y z (normalised if it is not).
        #[arg(
            long = "quaternion-wxyz",
            num_args = 4,
            value_name = "W",
            allow_negative_numbers = true,
            required = true
        )]
        quaternion_wxyz: Vec<f64>,
        /// Seed configuration (deg): the branch nearest it is returned (default: all zeros).
        #[arg(
            long = "seed-deg",
            num_args = 5,
            value_name = "Q",
            allow_negative_numbers = true
        )]
        seed_deg: Option<Vec<f64>>,
        /// Scenario file or built-in name whose robot to use.
        #[arg(long)]
        scenario: Option<String>,
        /// Print JSON: {"q_deg":[..],"residual_m":..,"residual_rad":..}.
        #[arg(long)]
        json: bool,
    },
}

fn robot(scenario: &Option<String>) -> Result<Robot> {
    Ok(match scenario {
        Some(s) => Scenario::resolve(s).map_err(anyhow::Error::msg)?.robot,
        None => Robot::crs_a255(0.008),
    })
}

fn finite(name: &str, v: &[f64]) -> Result<()> {
    if let Some(x) = v.iter().find(|x| !x.is_finite()) {
        bail!("{name}: expected finite numbers, found {x}");
    }
    Ok(())
}

fn deg5(v: &[f64]) -> Vec5 {
    Vec5::from_fn(|i, _| v[i].to_radians())
}

pub fn run(args: Args) -> Result<()> {
    match args.command {
        KinCommand::Fk {
            q_deg,
            scenario,
            json,
        } => {
            finite("--deg", &q_deg)?;
            let r = robot(&scenario)?;
            let q = deg5(&q_deg);
            let t = r.fk(&q);
            let p = t.translation.vector;
            let qu = t.rotation.quaternion();
            let m = t.rotation.to_rotation_matrix().into_inner();
            let rows: Vec<[f64; 3]> = (0..3).map(|i| [m[(i, 0)], m[(i, 1)], m[(i, 2)]]).collect();
            if json {
                println!(
                    "{}",
                    serde_json::json!({
                        "position_m": [p.x, p.y, p.z],
                        "quaternion_wxyz": [qu.w, qu.i, qu.j, qu.k],
                        "rotation": rows,
                    })
                );
            } else {
                if !r.within_limits(&q) {
                    eprintln!("warning: the configuration is outside the joint limits");
                }
                println!(
                    "camera centre (m):     {:>10.6} {:>10.6} {:>10.6}",
                    p.x, p.y, p.z
                );
                println!(
                    "quaternion (w x y z):  {:>10.6} {:>10.6} {:>10.6} {:>10.6}",
                    qu.w, qu.i, qu.j, qu.k
                );
                let z = t.rotation * nalgebra::Vector3::z();
                println!(
                    "optical axis (base):   {:>10.6} {:>10.6} {:>10.6}",
                    z.x, z.y, z.z
                );
                println!("rotation bR_c:");
                for row in rows {
                    println!("  {:>10.6} {:>10.6} {:>10.6}", row[0], row[1], row[2]);
                }
            }
        }
        KinCommand::Ik {
            position_m,
            quaternion_wxyz,
            seed_deg,
            scenario,
            json,
        } => {
            finite("--position-m", &position_m)?;
            finite("--quaternion-wxyz", &quaternion_wxyz)?;
            let qn = Quaternion::new(
                quaternion_wxyz[0],
                quaternion_wxyz[1],
                quaternion_wxyz[2],
                quaternion_wxyz[3],
            );
            if qn.norm() < 1e-9 {
                bail!("--quaternion-wxyz: the quaternion is zero; expected a rotation");
            }
            let r = robot(&scenario)?;
            let seed = match &seed_deg {
                Some(s) => {
                    finite("--seed-deg", s)?;
                    deg5(s)
                }
                None => Vec5::zeros(),
            };
            let pose = Isometry3::from_parts(
                Translation3::new(position_m[0], position_m[1], position_m[2]),
                UnitQuaternion::from_quaternion(qn),
            );
            let sol = r
                .ik_nearest(&pose, &seed)
                .context("inverse kinematics failed")?;
            let q_deg: Vec<f64> = sol.q.iter().map(|v| v.to_degrees()).collect();
            if json {
                println!(
                    "{}",
                    serde_json::json!({
                        "q_deg": q_deg,
                        "residual_m": sol.residual_m,
                        "residual_rad": sol.residual_rad,
                    })
                );
            } else {
                println!(
                    "q (deg):        {}",
                    q_deg
                        .iter()
                        .map(|v| format!("{v:>9.4}"))
                        .collect::<String>()
                );
                println!(
                    "residual:       {:.3e} m, {:.3e} rad",
                    sol.residual_m, sol.residual_rad
                );
                if sol.residual_m > 1e-9 || sol.residual_rad > 1e-9 {
                    println!(
                        "note: the pose is not reachable by this 5-DOF arm; this is the closest \
                         one (same camera centre, optical axis turned into the arm's plane)"
                    );
                }
            }
        }
    }
    Ok(())
}
