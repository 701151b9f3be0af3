//! `vservo-plant`: the simulated CRS A255 arm and camera, fed over iceoryx2.
// clap shows the doc comments verbatim: "[plant] seed" names a scenario key, not a link.
#![allow(rustdoc::broken_intra_doc_links, rustdoc::invalid_html_tags)]

use anyhow::Context;
use clap::{Parser, ValueEnum};
use ipc_schema::{ClockMode, Ipc, Prefix};
use model::scene::Obstacle;
use model::Scenario;
use nalgebra::{Point3, UnitQuaternion, Vector3};
use sim_plant::params::FaultSpec;
use sim_plant::run::{run, RunConfig};
use sim_plant::PlantParams;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Clock {
    /// The plant runs its own absolute-deadline 1 kHz loop and publishes its latest state.
    Realtime,
    /// The plant advances one 1 ms tick per command (the daemon drives; reproducible).
    Lockstep,
}

/// The vservo plant simulator: the 5-DOF arm as position servos with encoders, the camera with
/// noise, rate and latency, occlusion and collision, fed over iceoryx2 shared memory.
///
/// It publishes <prefix>/plant/{joint_state,features,status} every tick and takes joint commands
/// from <prefix>/daemon/command. See sim-plant/README.md ("Two clocks").
#[derive(Debug, Parser)]
#[command(name = "vservo-plant", version)]
struct Args {
    /// Scenario: a TOML file, or the name of a built-in scenario (thesis-visibility,
    /// thesis-occlusion).
    #[arg(long, default_value = "thesis-visibility", value_name = "FILE|NAME")]
    scenario: String,

    /// Prefix of every service name, so parallel runs never meet [env: VSERVO_PREFIX; default:
    /// vservo].
    #[arg(long)]
    prefix: Option<String>,

    /// Who drives time.
    #[arg(long, value_enum, default_value_t = Clock::Realtime)]
    clock: Clock,

    /// Seed of the pixel-noise generator (overrides [plant] seed).
    #[arg(long)]
    seed: Option<u64>,

    /// Standard deviation of the pixel noise in px (overrides [camera] noise_px). In [0, 100].
    #[arg(long, value_name = "PX", value_parser = |v: &str| model::text::number_in(v, model::scenario::NOISE_PX_RANGE))]
    noise_px: Option<f64>,

    /// Camera frame rate in Hz (overrides [camera] rate_hz; 15 is the real A102fc). In [0.1, 10000].
    #[arg(long, value_name = "HZ", value_parser = |v: &str| model::text::number_in(v, model::scenario::CAMERA_RATE_HZ_RANGE))]
    camera_rate_hz: Option<f64>,

    /// Camera latency in frames (overrides [camera] latency_frames). In [0, 1000].
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u32).range(0..=1000))]
    camera_latency_frames: Option<u32>,

    /// Shorthand for the real A102fc: --camera-rate-hz 15 --camera-latency-frames 1.
    #[arg(long, conflicts_with_all = ["camera_rate_hz", "camera_latency_frames"])]
    a102fc: bool,

    /// Encoder counts per joint revolution (overrides [plant] encoder_counts_per_rev; 0 = no
    /// quantisation; in [0, 2^32]).
    #[arg(long, value_name = "N", value_parser = |v: &str| model::text::number_in(v, model::scenario::ENCODER_COUNTS_RANGE))]
    encoder_counts: Option<f64>,

    /// Servo natural frequency in Hz (overrides [plant] servo_bandwidth_hz). In [0, 200].
    #[arg(long, value_name = "HZ", value_parser = |v: &str| model::text::number_in(v, model::scenario::SERVO_BANDWIDTH_HZ_RANGE))]
    servo_bandwidth_hz: Option<f64>,

    /// Servo damping ratio (overrides [plant] servo_damping). In [0, 100].
    #[arg(long, value_name = "ZETA", value_parser = |v: &str| model::text::number_in(v, model::scenario::SERVO_DAMPING_RANGE))]
    servo_damping: Option<f64>,

    /// Hold the arm after this long without a valid command, in ms (overrides [plant]
    /// watchdog_ms; counted in 1 ms ticks in lockstep). In [0, 60000].
    #[arg(long, value_name = "MS", value_parser = |v: &str| model::text::number_in(v, model::scenario::WATCHDOG_MS_RANGE))]
    watchdog_ms: Option<f64>,

    /// Fault: freeze the camera at this plant time (s); the last frame repeats with its old
    /// capture time. In [0, 1e6].
    #[arg(long, value_name = "S", value_parser = |v: &str| model::text::number_in(v, (0.0, 1e6)))]
    freeze_camera_at: Option<f64>,

    /// Duration of the camera freeze in ticks (0 = until the plant stops).
    #[arg(long, value_name = "N", default_value_t = 0)]
    freeze_camera_ticks: u64,

    /// Fault: publish no feature messages from this plant time (s). In [0, 1e6].
    #[arg(long, value_name = "S", value_parser = |v: &str| model::text::number_in(v, (0.0, 1e6)))]
    drop_features_at: Option<f64>,

    /// Number of ticks without feature messages (0 = until the plant stops).
    #[arg(long, value_name = "N", default_value_t = 100)]
    drop_features_ticks: u64,

    /// Fault: visible features carry NaN from this plant time (s). In [0, 1e6].
    #[arg(long, value_name = "S", value_parser = |v: &str| model::text::number_in(v, (0.0, 1e6)))]
    nan_features_at: Option<f64>,

    /// Number of ticks with NaN features (0 = until the plant stops).
    #[arg(long, value_name = "N", default_value_t = 100)]
    nan_features_ticks: u64,

    /// Fault: an unplanned box appears at this plant time (s); give it with --unplanned-box. In [0, 1e6].
    #[arg(long, value_name = "S", requires = "unplanned_box", value_parser = |v: &str| model::text::number_in(v, (0.0, 1e6)))]
    unplanned_box_at: Option<f64>,

    /// The unplanned box: "cx,cy,cz,hx,hy,hz[,roll,pitch,yaw]" in m (centre, half extents, base
    /// frame) and deg.
    #[arg(
        long,
        value_name = "CX,CY,CZ,HX,HY,HZ[,R,P,Y]",
        requires = "unplanned_box_at"
    )]
    unplanned_box: Option<String>,

    /// Lockstep: repeat an unanswered tick after this many ms of wall time (the start-up
    /// handshake and the recovery of a lost message). In [0.1, 60000].
    #[arg(long, value_name = "MS", default_value_t = 20.0, value_parser = |v: &str| model::text::number_in(v, (0.1, 60_000.0)))]
    lockstep_repeat_ms: f64,

    /// Lockstep: poll for the next command this many us before sleeping on the event (0 = never
    /// spin; spinning costs a core).
    #[arg(long, value_name = "US", default_value_t = 0)]
    lockstep_spin_us: u64,

    /// Stop after this many ticks (default: run until SIGTERM, SIGINT or SIGHUP).
    #[arg(long, value_name = "N")]
    max_ticks: Option<u64>,
    /// iceoryx2 config file [env: VSERVO_ICEORYX2_CONFIG; default: iceoryx2's lookup,
    /// config/iceoryx2.toml, ~/.config/iceoryx2/iceoryx2.toml, /etc/iceoryx2/iceoryx2.toml].
    #[arg(long, value_name = "FILE")]
    iceoryx2_config: Option<std::path::PathBuf>,
}

fn parse_box(s: &str) -> anyhow::Result<Obstacle> {
    let v: Vec<f64> = s
        .split(',')
        .map(|x| x.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .with_context(|| format!("--unplanned-box {s:?}: expected numbers"))?;
    if v.len() != 6 && v.len() != 9 {
        anyhow::bail!(
            "--unplanned-box {s:?}: expected 6 or 9 numbers, got {}",
            v.len()
        );
    }
    let rpy = if v.len() == 9 {
        [v[6].to_radians(), v[7].to_radians(), v[8].to_radians()]
    } else {
        [0.0; 3]
    };
    Ok(Obstacle::new(
        Point3::new(v[0], v[1], v[2]),
        Vector3::new(v[3], v[4], v[5]),
        UnitQuaternion::from_euler_angles(rpy[0], rpy[1], rpy[2]),
    ))
}

fn params(a: &Args, sc: &Scenario) -> anyhow::Result<PlantParams> {
    let mut p = PlantParams::from_scenario(sc);
    if let Some(s) = a.seed {
        p.seed = s;
    }
    if let Some(x) = a.noise_px {
        p.camera_noise_px = x;
    }
    if a.a102fc {
        p.camera_rate_hz = 15.0;
        p.camera_latency_frames = 1;
    }
    if let Some(x) = a.camera_rate_hz {
        p.camera_rate_hz = x;
    }
    if let Some(x) = a.camera_latency_frames {
        p.camera_latency_frames = x;
    }
    if let Some(x) = a.encoder_counts {
        p.encoder_counts_per_rev = x;
    }
    if let Some(x) = a.servo_bandwidth_hz {
        p.servo_bandwidth_hz = x;
    }
    if let Some(x) = a.servo_damping {
        p.servo_damping = x;
    }
    if let Some(x) = a.watchdog_ms {
        p.watchdog_ms = x;
    }
    if let Some(t) = a.freeze_camera_at {
        p.faults
            .push(FaultSpec::freeze_camera(t, a.freeze_camera_ticks));
    }
    if let Some(t) = a.drop_features_at {
        p.faults
            .push(FaultSpec::drop_features(t, a.drop_features_ticks));
    }
    if let Some(t) = a.nan_features_at {
        p.faults
            .push(FaultSpec::nan_features(t, a.nan_features_ticks));
    }
    if let (Some(t), Some(b)) = (a.unplanned_box_at, &a.unplanned_box) {
        p.faults.push(FaultSpec::unplanned_box(t, parse_box(b)?));
    }
    p.validate().context("plant parameters")?;
    Ok(p)
}

fn main() {
    let args = Args::parse();
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .with_target(false)
        .init();
    if let Err(e) = real_main(args) {
        eprintln!("vservo-plant: error: {e:#}");
        std::process::exit(1);
    }
}

fn real_main(args: Args) -> anyhow::Result<()> {
    ipc_schema::conn::init_config(args.iceoryx2_config.as_deref())?;
    Ipc::init_logging();
    let prefix = Prefix::resolve(args.prefix.as_deref())?;
    let sc = Scenario::resolve(&args.scenario).map_err(|e| anyhow::anyhow!("{e}"))?;
    let params = params(&args, &sc)?;
    let stop = Arc::new(AtomicBool::new(false));
    // SIGHUP stops the plant like SIGTERM: it has nothing to re-read (its parameters come from
    // the command line and the scenario at start), and a hang-up must not kill it uncleanly
    for sig in [
        signal_hook::consts::SIGTERM,
        signal_hook::consts::SIGINT,
        signal_hook::consts::SIGHUP,
    ] {
        signal_hook::flag::register(sig, stop.clone()).context("signal handler")?;
    }
    let cfg = RunConfig {
        prefix,
        clock: match args.clock {
            Clock::Realtime => ClockMode::Realtime,
            Clock::Lockstep => ClockMode::Lockstep,
        },
        params,
        lockstep_repeat_ms: args.lockstep_repeat_ms,
        lockstep_spin_us: args.lockstep_spin_us,
        max_ticks: args.max_ticks,
        scenario_name: sc.name.clone(),
    };
    run(cfg, &stop)?;
    Ok(())
}
