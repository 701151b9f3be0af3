//! The `vservo-daemon` process: iceoryx2 ports, the realtime and lockstep loops, the control
//! service, signals, sd_notify and the log. `main.rs` only calls [`main`].

use anyhow::Context;
use clap::Parser;
use control::{Controller, ControllerConfig, Mode, RunReference};
use daemon::monitor::{self, Heartbeat, Stage, HANG_EXIT_CODE};
use daemon::rt::{self, LoopSummary, Ticker};
use daemon::wire::{self, Latch};
use ipc_schema::clock::monotonic_ns;
use ipc_schema::conn::Pub;
use ipc_schema::lockstep::{Commander, TickData};
use ipc_schema::{
    ControlError, ControlKind, ControlRequest, ControlResponse, ControlServer, ControllerState,
    ControllerStatus, CycleMessage, DaemonControl, EventMessage, Header, Ipc, JointCommand,
    OwnedReference, Prefix, ReferenceSegment, RunMessage,
};
use model::Scenario;
use runlog::writer::{unix_ns, LogConfig, LogStats, LogWriter, RunInfo};
use runlog::{EndReason, EventRecord, Timing};
use serde::Serialize;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

/// Who drives time.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Clock {
    /// The daemon's own 1 kHz loop on absolute deadlines.
    Realtime,
    /// One cycle per plant tick (the daemon answers each tick; reproducible).
    Lockstep,
}

/// The vservo control daemon: tracks the planned image trajectory at 1 kHz, drives the arm
/// through iceoryx2 and records every cycle in an MCAP log.
///
/// It subscribes to <prefix>/plant/{joint_state,features,status}, publishes
/// <prefix>/daemon/{command,status} and serves <prefix>/daemon/control (load a reference, start,
/// stop, status, clear a fault). SIGTERM/SIGINT hold the arm, finish the log and exit 0; SIGHUP
/// re-reads the scenario file and --reference for the next run.
#[derive(Debug, Clone, Parser)]
#[command(name = "vservo-daemon", version)]
pub struct Args {
    /// Scenario: a TOML file or a built-in name (robot, camera, [control] parameters).
    #[arg(long, default_value = "thesis-visibility", value_name = "FILE|NAME")]
    pub scenario: String,
    /// Prefix of every service name [env: VSERVO_PREFIX; default: vservo].
    #[arg(long)]
    pub prefix: Option<String>,
    /// Who drives time.
    #[arg(long, value_enum, default_value_t = Clock::Realtime)]
    pub clock: Clock,
    /// Load this reference file (JSON) at start (SIGHUP re-reads it).
    #[arg(long, value_name = "FILE")]
    pub reference: Option<PathBuf>,
    /// Start a run as soon as a reference is loaded and the plant's joint state arrived.
    #[arg(long)]
    pub start: bool,
    /// Exit when the run ends: converged for --settle-s (exit 0), or a fault that does not clear
    /// by itself held for --settle-s, or a timeout (exit 2).
    #[arg(long)]
    pub exit_after_run: bool,
    /// How long a run stays converged (or in a lasting fault) before --exit-after-run ends it. In [0, 3600].
    #[arg(long, value_name = "S", default_value_t = 0.5, value_parser = |v: &str| model::text::number_in(v, (0.0, 3600.0)))]
    pub settle_s: f64,
    /// Directory of the MCAP logs (one file per run, `<run_id>_NNN.mcap`).
    #[arg(long, value_name = "DIR", default_value = "vservo-logs")]
    pub log_dir: PathBuf,
    /// Do not log.
    #[arg(long)]
    pub no_log: bool,
    /// Size cap of one log file (MiB); a full file is finished and the run goes on in a new one. In [1, 1048576].
    #[arg(long, value_name = "MIB", default_value_t = 512, value_parser = clap::value_parser!(u64).range(1..=1 << 20))]
    pub log_max_mib: u64,
    /// Interval at which the log's chunk is finished and flushed (ms, in [10, 1000]).
    #[arg(long, value_name = "MS", default_value_t = 500, value_parser = clap::value_parser!(u64).range(10..=1000))]
    pub log_flush_ms: u64,
    /// Capacity of the channel to the log writer (records). In [16, 1048576].
    #[arg(long, value_name = "N", default_value_t = 8192, value_parser = |v: &str| model::text::count_in(v, (16, 1 << 20)))]
    pub log_capacity: usize,
    /// Run identifier (file-name stem of the log); default `<scenario>-<unix s>-<pid>-<run>`.
    #[arg(long, value_name = "ID")]
    pub run_id: Option<String>,
    /// SCHED_FIFO priority of the loop thread in realtime (0 = do not ask). In [0, 99].
    #[arg(long, value_name = "PRIO", default_value_t = 50, value_parser = clap::value_parser!(i32).range(0..=99))]
    pub rt_priority: i32,
    /// Pin the loop thread to this CPU. In [0, 1023].
    #[arg(long, value_name = "CPU", value_parser = |v: &str| model::text::count_in(v, (0, 1023)))]
    pub cpu: Option<usize>,
    /// Do not lock memory (mlockall).
    #[arg(long)]
    pub no_mlock: bool,
    /// Measure a bare 1 kHz absolute-deadline loop for this many seconds, print its lateness as
    /// JSON and exit (the machine's lateness, beside the daemon's). In [0.001, 3600].
    #[arg(long, value_name = "S", value_parser = |v: &str| model::text::number_in(v, (0.001, 3600.0)))]
    pub bench_loop: Option<f64>,
    /// Write the timing and log statistics as JSON to this file at exit.
    #[arg(long, value_name = "FILE")]
    pub stats_json: Option<PathBuf>,
    /// Exit after this many seconds (for benchmarks). In [0.001, 1e6].
    #[arg(long, value_name = "S", value_parser = |v: &str| model::text::number_in(v, (0.001, 1e6)))]
    pub duration_s: Option<f64>,
    /// Test hook: spin forever on entering this stage (the hang monitor's test).
    #[arg(long, value_enum, value_name = "STAGE", hide = true)]
    pub test_spin_in: Option<Stage>,
    /// iceoryx2 config file [env: VSERVO_ICEORYX2_CONFIG; default: iceoryx2's lookup,
    /// config/iceoryx2.toml, ~/.config/iceoryx2/iceoryx2.toml, /etc/iceoryx2/iceoryx2.toml].
    #[arg(long, value_name = "FILE")]
    pub iceoryx2_config: Option<PathBuf>,
}

/// Entry point; returns the exit code.
pub fn main() -> i32 {
    let args = Args::parse();
    let _ = tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_env("VSERVO_LOG")
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .try_init();
    if let Err(e) = ipc_schema::conn::init_config(args.iceoryx2_config.as_deref()) {
        eprintln!("vservo-daemon: {e}");
        return 1;
    }
    if let Some(s) = args.bench_loop {
        let _ = rt_setup(&args);
        let sum = rt::bench_loop(1000.0, s);
        println!("{}", serde_json::to_string_pretty(&sum).unwrap_or_default());
        return 0;
    }
    match run(args) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("vservo-daemon: {e:#}");
            1
        }
    }
}

fn rt_setup(args: &Args) -> rt::RtReport {
    let prio = (args.rt_priority > 0).then_some(args.rt_priority);
    let r = rt::setup(prio, args.cpu, !args.no_mlock);
    for (what, res) in [
        ("mlockall", &r.mlockall),
        ("SCHED_FIFO", &r.sched_fifo),
        ("CPU affinity", &r.affinity),
    ] {
        match res {
            Ok(()) => tracing::info!("{what}: on"),
            Err(rt::RtError::NotAsked) => {}
            Err(e) => tracing::warn!("{what} not permitted ({e}); running without it"),
        }
    }
    r
}

/// The complete data of one plant tick (lockstep).
struct Ports {
    /// The plant's inputs and the command (the lockstep protocol lives in [`Commander`]).
    plant: Commander,
    ctl_status: Pub<ControllerStatus>,
    /// The run's signals (`daemon/cycle`, `daemon/event`, `daemon/run`).
    cycle_out: Pub<CycleMessage>,
    event_out: Pub<EventMessage>,
    run_out: Pub<RunMessage>,
    server: Option<ControlServer<DaemonControl>>,
}

/// The active run: the per-cycle step's state, and where its log goes.
struct Run {
    run: runlog::Run,
    log: Option<LogWriter>,
    id: String,
    /// The outputs of the latest cycle (the status reports its error).
    last: Option<control::Outputs>,
    /// The run's number since the daemon started (1 = first) and its start in UNIX time (the
    /// log's time base).
    number: u64,
    start_unix_ns: u64,
    /// Events published on `daemon/event`.
    events: u64,
}

impl Run {
    /// Logs an event and publishes it on `daemon/event` (never blocks).
    fn log_event(&mut self, out: &Pub<EventMessage>, tick: u64, e: EventRecord) {
        let m = runlog::live::event_message(&e, self.events, tick, self.number, self.start_unix_ns);
        self.events += 1;
        if let Err(err) = out.send_copy(m) {
            tracing::warn!("publish event: {err:?}");
        }
        if let Some(log) = &self.log {
            log.event(e);
        }
    }
}

/// Statistics written at exit.
#[derive(Debug, Clone, Serialize, Default)]
struct ExitStats {
    clock: Option<Clock>,
    cycles: u64,
    runs: u64,
    outcome: Option<String>,
    loop_timing: Option<LoopSummary>,
    log_files: Vec<PathBuf>,
    log_cycles: u64,
    log_file_bytes: u64,
    log_bytes_per_cycle: f64,
    log_dropped: u64,
    log_writer_cpu_s: f64,
    log_writer_cpu_percent: f64,
    run_wall_s: f64,
    /// The longest time measured in each compute stage of the loop (ms).
    stage_longest_ms: std::collections::BTreeMap<&'static str, f64>,
}

struct App {
    args: Args,
    scenario: Scenario,
    staged_scenario: Option<Scenario>,
    ipc: Ipc,
    ports: Ports,
    latch: Latch,
    reference: Option<RunReference>,
    staged_reference: Option<RunReference>,
    run: Option<Run>,
    idle: ControllerState,
    runs: u64,
    cycles: u64,
    status_seq: u64,
    epoch_ns: u64,
    /// The last receive error of the plant's inputs was logged at (monotonic ns).
    input_error_logged_ns: Option<u64>,
    deadline_misses: u64,
    max_late_ns: u64,
    last_compute_ns: u64,
    notify: ipc_schema::notify::SdNotify,
    exit: Option<i32>,
    stats: ExitStats,
    run_start_mono: u64,
    /// When `daemon/run`'s publisher next updates its connections (CLOCK_MONOTONIC ns).
    next_connect_ns: u64,
    /// The loop's stage, watched by the hang monitor.
    hb: Arc<Heartbeat>,
}

/// Reads and validates a reference file (`--reference` and SIGHUP); a file longer than
/// `model::reference::MAX_FILE_BYTES` is refused before it is read.
fn load_reference_file(path: &PathBuf) -> anyhow::Result<RunReference> {
    use std::io::Read;
    let cap = model::reference::MAX_FILE_BYTES;
    let mut text = String::new();
    std::fs::File::open(path)
        .and_then(|f| f.take(cap as u64 + 1).read_to_string(&mut text))
        .with_context(|| format!("cannot read the reference {}", path.display()))?;
    if text.len() > cap {
        anyhow::bail!(
            "{}: longer than {cap} bytes, the largest reference file",
            path.display()
        );
    }
    let r = model::Reference::from_json(&text).with_context(|| path.display().to_string())?;
    daemon::reference::from_model(&r).with_context(|| path.display().to_string())
}

/// Why a reference cannot be loaded.
#[derive(Debug, thiserror::Error)]
pub enum LoadError {
    /// The segments in shared memory do not form a valid reference.
    #[error(transparent)]
    Wire(#[from] ipc_schema::ReferenceError),
    /// The reference does not convert to the controller's form.
    #[error(transparent)]
    Reference(#[from] control::reference::RunReferenceError),
    /// The reference's feature count differs from the scenario's target.
    #[error("the reference has {reference} features, the scenario's target {scenario} corners")]
    Features { reference: usize, scenario: usize },
    /// The reference names another scenario.
    #[error("the reference is for scenario \"{reference}\", the daemon runs \"{scenario}\"")]
    Scenario { reference: String, scenario: String },
}

/// Why a run cannot start; [`StartError::code`] is the control service's error code.
#[derive(Debug, thiserror::Error)]
pub enum StartError {
    #[error("a run is active")]
    Busy,
    #[error("no reference loaded")]
    NoReference,
    #[error("no joint state from the plant yet")]
    NoJointState,
    #[error("the joint state holds NaN")]
    JointStateNotFinite,
    #[error("the start check refused: {0}")]
    Refused(#[from] control::controller::StartRefusal),
    #[error("cannot open the log in {dir}: {source}")]
    Log {
        dir: PathBuf,
        source: std::io::Error,
    },
}

impl StartError {
    /// The control service's code for it.
    pub fn code(&self) -> ControlError {
        match self {
            StartError::Busy => ControlError::Busy,
            StartError::NoReference => ControlError::NoReference,
            StartError::NoJointState
            | StartError::Refused(control::controller::StartRefusal::NoImage) => {
                ControlError::NotReady
            }
            StartError::Refused(_) => ControlError::NotAtStart,
            _ => ControlError::Internal,
        }
    }
}

fn check_reference(sc: &Scenario, r: &RunReference) -> Result<(), LoadError> {
    if r.n != sc.target_corners_m.len() {
        return Err(LoadError::Features {
            reference: r.n,
            scenario: sc.target_corners_m.len(),
        });
    }
    if !r.scenario.is_empty() && r.scenario != sc.name {
        return Err(LoadError::Scenario {
            reference: r.scenario.clone(),
            scenario: sc.name.clone(),
        });
    }
    Ok(())
}

/// Starts the hang monitor ([`daemon::monitor`]): when one compute stage of the loop runs longer
/// than `[control] hang_timeout_ms`, it sends Hold on its own publisher of `daemon/command`, logs
/// the stage and exits the process with [`HANG_EXIT_CODE`] (the stuck thread cannot be stopped;
/// the exit ends it).
fn start_monitor(
    sc: &Scenario,
    prefix: &Prefix,
    hb: Arc<Heartbeat>,
    stop: Arc<AtomicBool>,
) -> anyhow::Result<std::thread::JoinHandle<()>> {
    let timeout_ms = sc.control.hang_timeout_ms;
    let timeout = Duration::from_secs_f64(timeout_ms * 1e-3);
    let prefix = prefix.clone();
    let watched = hb.clone();
    monitor::spawn(hb, timeout, stop, move || {
        // opened now, in this thread (iceoryx2 ports stay in the thread that made them)
        let hold = Ipc::builder(&prefix, "vservo-daemon-monitor")
            .cleanup_stale(false)
            .create()
            .and_then(|ipc| Ok((ipc.publisher::<JointCommand>()?, ipc)));
        if let Err(e) = &hold {
            tracing::warn!("hang monitor: no hold publisher ({e}); a hang only exits");
        }
        move |stage: Stage, ran_ns: u64| {
            tracing::error!(
                "hang: the loop's {} stage has run {:.0} ms, longer than hang_timeout_ms = \
                 {timeout_ms}; holding and exiting",
                stage.name(),
                ran_ns as f64 * 1e-6
            );
            if let Ok((cmd, _ipc)) = &hold {
                let (seq, tick) = watched.last_command();
                let m = wire::hold_to_wire(seq + 1, tick, monotonic_ns());
                if let Err(e) = cmd.send_copy(m) {
                    tracing::error!("hang monitor: hold not sent: {e:?}");
                }
            }
            std::process::exit(HANG_EXIT_CODE);
        }
    })
    .context("cannot start the hang monitor thread")
}

fn run(args: Args) -> anyhow::Result<i32> {
    let term = Arc::new(AtomicBool::new(false));
    let hup = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGTERM, signal_hook::consts::SIGINT] {
        signal_hook::flag::register(sig, term.clone())?;
    }
    signal_hook::flag::register(signal_hook::consts::SIGHUP, hup.clone())?;

    let scenario = Scenario::resolve(&args.scenario).map_err(|e| anyhow::anyhow!("{e}"))?;
    let prefix = Prefix::resolve(args.prefix.as_deref())?;
    Ipc::init_logging();
    // one daemon per prefix: a live one is named and this one refused (IpcBuilder::exclusive)
    let ipc = Ipc::builder(&prefix, "vservo-daemon")
        .exclusive()
        .create()?;
    let ports = Ports {
        plant: Commander::new(&ipc)?,
        ctl_status: ipc.publisher()?,
        cycle_out: ipc.publisher()?,
        event_out: ipc.publisher()?,
        run_out: ipc.publisher()?,
        server: Some(ipc.server::<DaemonControl>()?),
    };
    let hb = Arc::new(Heartbeat::default());
    let monitor_stop = Arc::new(AtomicBool::new(false));
    let reference = match &args.reference {
        Some(p) => {
            let r = load_reference_file(p)?;
            check_reference(&scenario, &r).map_err(|e| anyhow::anyhow!("{}: {e}", p.display()))?;
            Some(r)
        }
        None => None,
    };
    let idle = if reference.is_some() {
        ControllerState::Ready
    } else {
        ControllerState::Idle
    };
    let mut app = App {
        args: args.clone(),
        scenario,
        staged_scenario: None,
        ipc,
        ports,
        latch: Latch::default(),
        reference,
        staged_reference: None,
        run: None,
        idle,
        runs: 0,
        cycles: 0,
        status_seq: 0,
        epoch_ns: 0,
        input_error_logged_ns: None,
        deadline_misses: 0,
        max_late_ns: 0,
        last_compute_ns: 0,
        notify: ipc_schema::notify::SdNotify::from_env(),
        exit: None,
        stats: ExitStats {
            clock: Some(args.clock),
            ..ExitStats::default()
        },
        run_start_mono: 0,
        next_connect_ns: 0,
        hb,
    };
    tracing::info!(
        "vservo-daemon on prefix {} ({}), scenario {}",
        app.ipc.prefix(),
        model::text::name(&args.clock),
        app.scenario.name
    );
    let until = args.duration_s.map(|s| monotonic_ns() + (s * 1e9) as u64);
    app.notify.send(&[
        ipc_schema::notify::NotifyState::Ready,
        ipc_schema::notify::NotifyState::Status("ready"),
    ]);
    let monitor = start_monitor(&app.scenario, &prefix, app.hb.clone(), monitor_stop.clone())?;
    let result = match args.clock {
        Clock::Realtime => app.realtime(&term, &hup, until),
        Clock::Lockstep => app.lockstep(&term, &hup, until),
    };
    // the loop has returned: what follows (finishing the log) is not the loop's to time
    app.hb.enter(Stage::Waiting);
    monitor_stop.store(true, Ordering::Relaxed);
    // joined, so its iceoryx2 node is dropped (removed) before the process exits
    if monitor.join().is_err() {
        tracing::warn!("the hang monitor thread panicked");
    }
    app.stats.stage_longest_ms = app.hb.longest_ms();
    app.notify
        .send(&[ipc_schema::notify::NotifyState::Stopping]);
    // Hold the arm and finish the log, whatever happened.
    app.end_run(EndReason::Exit);
    app.publish_hold();
    app.publish_status();
    if let Some(p) = &app.args.stats_json {
        let text = serde_json::to_string_pretty(&app.stats).unwrap_or_default();
        if let Err(e) = std::fs::write(p, text) {
            tracing::warn!("cannot write {}: {e}", p.display());
        }
    }
    tracing::info!(
        "exit: {} cycles, {} runs, log {} records, {:.1} B/cycle, {} dropped",
        app.stats.cycles,
        app.stats.runs,
        app.stats.log_cycles,
        app.stats.log_bytes_per_cycle,
        app.stats.log_dropped
    );
    result?;
    Ok(app.exit.unwrap_or(0))
}

impl App {
    fn mode(&self) -> ControllerState {
        match &self.run {
            Some(r) => wire::controller_state(r.run.st.mode),
            None => self.idle,
        }
    }

    fn status_msg(&self) -> ControllerStatus {
        let mut s = ControllerStatus {
            header: Header::new(
                self.status_seq,
                self.latch.joints.map_or(0, |j| j.header.tick),
                monotonic_ns(),
            ),
            reference_id: self.reference.as_ref().map_or(0, |r| r.id),
            runs: self.runs,
            cycles: self.cycles,
            deadline_misses: self.deadline_misses,
            log_dropped: self
                .run
                .as_ref()
                .and_then(|r| r.log.as_ref())
                .map_or(0, |l| l.dropped()),
            last_compute_ns: self.last_compute_ns,
            max_lateness_ns: self.max_late_ns,
            ..ControllerStatus::default()
        };
        match &self.run {
            Some(r) => wire::fill_status(&mut s, r.run.st.mode, Some(&r.run.st), r.last.as_ref()),
            None => s.state = self.idle.as_u32(),
        }
        if let Some(r) = &self.run {
            s.reference_id = r.run.ctrl.reference.id;
        }
        s
    }

    fn publish_status(&mut self) {
        let s = self.status_msg();
        self.status_seq += 1;
        if let Err(e) = self.ports.ctl_status.send_copy(s) {
            tracing::warn!("publish status: {e:?}");
        }
    }

    fn publish_cmd(&mut self, m: JointCommand) {
        self.hb.note_command(m.header.seq, m.header.tick);
        let lockstep = self.args.clock == Clock::Lockstep;
        if let Err(e) = self.ports.plant.send(m, lockstep) {
            tracing::warn!("publish command: {e}");
        }
    }

    fn publish_hold(&mut self) {
        self.enter(Stage::Publish);
        let tick = self.latch.joints.map_or(0, |j| j.header.tick);
        let m = wire::hold_to_wire(self.ports.plant.next_seq(), tick, monotonic_ns());
        self.publish_cmd(m);
    }

    /// Logs a receive error of the plant's inputs, at most once a second (the loop goes on: a
    /// missing input is caught by the latch's staleness checks).
    fn input_error(&mut self, e: ipc_schema::IpcError) {
        let now = monotonic_ns();
        if self
            .input_error_logged_ns
            .is_none_or(|t| now.saturating_sub(t) >= 1_000_000_000)
        {
            tracing::warn!("plant inputs: {e}");
            self.input_error_logged_ns = Some(now);
        }
    }

    /// Marks the loop's stage for the hang monitor (and spins there if `--test-spin-in` says so).
    fn enter(&self, stage: Stage) {
        self.hb.enter(stage);
        if self.args.test_spin_in == Some(stage) {
            tracing::warn!("--test-spin-in {}: spinning", stage.name());
            loop {
                std::hint::spin_loop();
            }
        }
    }

    /// Realtime: drains every subscriber, keeping the latest of each.
    fn drain(&mut self, now_ns: u64) {
        self.enter(Stage::Input);
        let l = match self.ports.plant.latest() {
            Ok(l) => l,
            Err(e) => {
                self.input_error(e);
                return;
            }
        };
        self.latch.update(
            now_ns,
            l.state.as_ref(),
            l.features.as_ref(),
            l.status.as_ref(),
        );
    }

    /// Lockstep: the next complete tick not answered yet, or `None` after `timeout`.
    fn wait_tick(&mut self, timeout: Duration) -> Option<TickData> {
        let answered = self.ports.plant.last_answered();
        let restarts = self.ports.plant.skipped().restarts;
        self.enter(Stage::Waiting);
        let waited = self.ports.plant.wait_tick(timeout);
        self.enter(Stage::Input);
        match waited {
            Ok(t) => {
                if self.ports.plant.skipped().restarts > restarts {
                    tracing::warn!("the plant restarted (tick 0 after tick {answered:?})");
                }
                t
            }
            Err(e) => {
                self.input_error(e);
                // never spin on a persistent error: wait out the timeout
                std::thread::sleep(timeout);
                None
            }
        }
    }

    fn serve_control(&mut self) {
        self.enter(Stage::Control);
        let Some(server) = self.ports.server.take() else {
            return;
        };
        let status = self.status_msg();
        let res = server.poll(status, |req, segs| self.handle(req, segs));
        self.ports.server = Some(server);
        if let Err(e) = res {
            tracing::warn!("control service: {e}");
        }
    }

    fn reply_ok(&self, req: &ControlRequest, msg: &str) -> ControlResponse {
        ControlResponse::ok(req.request_id, self.status_msg(), msg)
    }

    fn reply_err(&self, req: &ControlRequest, e: ControlError, msg: &str) -> ControlResponse {
        ControlResponse::error(req.request_id, e, self.status_msg(), msg)
    }

    fn handle(&mut self, req: &ControlRequest, segs: &[ReferenceSegment]) -> ControlResponse {
        match req.kind() {
            ControlKind::Status => self.reply_ok(req, "status"),
            ControlKind::LoadReference => {
                if self.run.is_some() {
                    return self.reply_err(
                        req,
                        ControlError::Busy,
                        "a run is active: a new reference replaces the old one only between runs",
                    );
                }
                let r = (|| -> Result<RunReference, LoadError> {
                    let w = OwnedReference::from_wire(&req.reference, segs)?;
                    let r = daemon::reference::from_wire(&w)?;
                    check_reference(&self.scenario, &r)?;
                    Ok(r)
                })();
                match r {
                    Ok(r) => {
                        let msg = format!(
                            "reference {:#018x} loaded: {} features, {:.2} s",
                            r.id, r.n, r.duration_s
                        );
                        tracing::info!("{msg}");
                        self.reference = Some(r);
                        self.idle = ControllerState::Ready;
                        self.reply_ok(req, &msg)
                    }
                    Err(e) => self.reply_err(req, ControlError::InvalidReference, &e.to_string()),
                }
            }
            ControlKind::Start => match self.start_run() {
                Ok(id) => self.reply_ok(req, &format!("run {id} started")),
                Err(e) => self.reply_err(req, e.code(), &e.to_string()),
            },
            ControlKind::Stop => {
                if self.run.is_some() {
                    self.end_run(EndReason::Stop);
                    self.idle = ControllerState::Stopped;
                    self.reply_ok(req, "stopped; the arm holds")
                } else {
                    self.reply_ok(req, "no run to stop")
                }
            }
            ControlKind::ClearFault => match &mut self.run {
                Some(r) if r.run.st.mode == Mode::Fault => {
                    r.run.ctrl.clear_fault(&mut r.run.st);
                    self.reply_ok(
                        req,
                        "fault cleared; the run resumes when the inputs are valid",
                    )
                }
                _ => self.reply_err(req, ControlError::InFault, "not in FAULT"),
            },
            ControlKind::Unknown => {
                self.reply_err(req, ControlError::UnknownRequest, "unknown request kind")
            }
        }
    }

    fn start_run(&mut self) -> Result<String, StartError> {
        self.enter(Stage::Start);
        if self.run.is_some() {
            return Err(StartError::Busy);
        }
        if let Some(sc) = self.staged_scenario.take() {
            self.scenario = sc;
        }
        if let Some(r) = self.staged_reference.take() {
            self.reference = Some(r);
        }
        let Some(reference) = self.reference.clone() else {
            return Err(StartError::NoReference);
        };
        let Some(js) = self.latch.joints else {
            return Err(StartError::NoJointState);
        };
        if js.q.iter().any(|v| !v.is_finite()) {
            return Err(StartError::JointStateNotFinite);
        }
        let sc = &self.scenario;
        let cfg = ControllerConfig::from_scenario(sc);
        let ctrl = Controller::new(cfg, sc.robot.clone(), reference.clone());
        // the check reads only the image (pixels and states), not the clocks
        let inp = self.latch.inputs(self.epoch_ns, self.epoch_ns);
        if let Some(d) = ctrl.check_start(&inp)? {
            tracing::info!("start image within {d:.2} px of s*(0)");
        }
        let (run, start) = runlog::Run::start(ctrl, js.q, self.args.settle_s);
        self.runs += 1;
        let id = self.args.run_id.clone().map_or_else(
            || {
                format!(
                    "{}-{}-{}-{}",
                    sc.name,
                    unix_ns() / 1_000_000_000,
                    std::process::id(),
                    self.runs
                )
            },
            |id| {
                if self.runs > 1 {
                    format!("{id}-{}", self.runs)
                } else {
                    id
                }
            },
        );
        let info = self.run_info(&id, &reference);
        let start_unix_ns = info.start_unix_ns;
        let run_msg = runlog::live::run_message(sc, self.runs, &id, reference.id, start_unix_ns);
        let log = if self.args.no_log {
            None
        } else {
            let cfg = LogConfig {
                dir: self.args.log_dir.clone(),
                max_bytes: self.args.log_max_mib * 1024 * 1024,
                flush_interval: Duration::from_millis(self.args.log_flush_ms),
                capacity: self.args.log_capacity,
                zstd_level: 3,
            };
            match LogWriter::start(&cfg, info, self.args.clock == Clock::Lockstep) {
                Ok(w) => Some(w),
                Err(source) => {
                    return Err(StartError::Log {
                        dir: cfg.dir.clone(),
                        source,
                    })
                }
            }
        };
        tracing::info!("run {id} started on reference {:#018x}", reference.id);
        self.run_start_mono = monotonic_ns();
        if let Err(e) = self.ports.run_out.send_copy(run_msg) {
            tracing::warn!("publish run: {e:?}");
        }
        let mut run = Run {
            run,
            log,
            id: id.clone(),
            last: None,
            number: self.runs,
            start_unix_ns,
            events: 0,
        };
        run.log_event(&self.ports.event_out, js.header.tick, start);
        self.run = Some(run);
        Ok(id)
    }

    fn run_info(&self, id: &str, r: &RunReference) -> RunInfo {
        let clock = model::text::name(&self.args.clock);
        let mut info = RunInfo::for_scenario(
            &self.scenario,
            &r.intrinsics,
            r.d_star_m,
            r.json.clone(),
            id,
            &clock,
        );
        let md = &mut info.metadata;
        md.insert("reference_id".into(), format!("{:#018x}", r.id));
        md.insert("reference_duration_s".into(), r.duration_s.to_string());
        md.insert("prefix".into(), self.ipc.prefix().to_string());
        md.insert(
            "daemon_version".into(),
            env!("CARGO_PKG_VERSION").to_string(),
        );
        info
    }

    fn end_run(&mut self, why: EndReason) {
        let Some(mut run) = self.run.take() else {
            return;
        };
        let t = run.run.st.t_run_s;
        let outcome = run.run.outcome();
        let end = run.run.end_event(why);
        let tick = self.latch.joints.map_or(0, |j| j.header.tick);
        run.log_event(&self.ports.event_out, tick, end);
        tracing::info!(
            "run {} ended ({}): {outcome} after {t:.3} s",
            run.id,
            model::text::name(&why)
        );
        self.stats.outcome = Some(outcome);
        self.stats.run_wall_s += (monotonic_ns() - self.run_start_mono) as f64 * 1e-9;
        if let Some(log) = run.log.take() {
            match log.finish() {
                Ok(s) => self.add_log_stats(&s),
                Err(e) => tracing::error!("log: {e}"),
            }
        }
        if let Some(sc) = self.staged_scenario.take() {
            self.scenario = sc;
        }
        if let Some(r) = self.staged_reference.take() {
            self.reference = Some(r);
        }
        self.idle = if self.reference.is_some() {
            ControllerState::Ready
        } else {
            ControllerState::Idle
        };
    }

    fn add_log_stats(&mut self, s: &LogStats) {
        let st = &mut self.stats;
        st.log_files.extend(s.files.iter().cloned());
        st.log_cycles += s.cycles;
        st.log_file_bytes += s.file_bytes;
        st.log_dropped += s.dropped;
        st.log_writer_cpu_s += s.cpu_ns as f64 * 1e-9;
        if st.log_cycles > 0 {
            st.log_bytes_per_cycle = st.log_file_bytes as f64 / st.log_cycles as f64;
        }
        if st.run_wall_s > 0.0 {
            st.log_writer_cpu_percent = 100.0 * st.log_writer_cpu_s / st.run_wall_s;
        }
    }

    fn reload(&mut self) {
        self.enter(Stage::Reload);
        tracing::info!("SIGHUP: re-reading the configuration for the next run");
        match Scenario::resolve(&self.args.scenario) {
            Ok(sc) => {
                if self.run.is_some() {
                    self.staged_scenario = Some(sc);
                } else {
                    self.scenario = sc;
                }
            }
            Err(e) => tracing::error!("SIGHUP: scenario: {e}; keeping the old one"),
        }
        if let Some(p) = self.args.reference.clone() {
            match load_reference_file(&p).and_then(|r| {
                check_reference(&self.scenario, &r)?;
                Ok(r)
            }) {
                Ok(r) => {
                    if self.run.is_some() {
                        self.staged_reference = Some(r);
                    } else {
                        self.reference = Some(r);
                        self.idle = ControllerState::Ready;
                    }
                }
                Err(e) => tracing::error!("SIGHUP: reference: {e:#}; keeping the old one"),
            }
        }
    }

    /// The housekeeping of every loop turn: control requests, SIGHUP, autostart, sd_notify.
    fn housekeeping(&mut self, hup: &AtomicBool) {
        self.serve_control();
        let now = monotonic_ns();
        if now >= self.next_connect_ns {
            // a viewer that subscribed since gets the run message from the history
            use iceoryx2::port::update_connections::UpdateConnections;
            if let Err(e) = self.ports.run_out.update_connections() {
                tracing::warn!("daemon/run: {e:?}");
            }
            self.next_connect_ns = now + 100_000_000;
        }
        if hup.swap(false, Ordering::Relaxed) {
            self.reload();
        }
        if self.args.start
            && self.runs == 0
            && self.run.is_none()
            && self.reference.is_some()
            && self.latch.joints.is_some()
            && self.latch.features.is_some()
        {
            if let Err(e) = self.start_run() {
                tracing::error!("cannot start: {e}");
                self.exit = Some(1);
            }
        }
        let now = monotonic_ns();
        let mode = self.mode();
        let misses = self.deadline_misses;
        let cycles = self.cycles;
        let err = self
            .run
            .as_ref()
            .map(|r| r.run.st.max_error_px)
            .unwrap_or(f64::NAN);
        self.notify.tick(now, || {
            format!(
                "{} cycles={cycles} misses={misses} max_err={err:.3}px",
                mode.name()
            )
        });
    }

    /// One control cycle of the active run (read, step, write); `now_ns` on the run clock.
    fn cycle(&mut self, now_ns: u64, tick: u64, wake: Option<&rt::Wake>) {
        self.enter(Stage::Cycle);
        self.cycles += 1;
        let epoch = self.epoch_ns;
        let Some(run) = self.run.as_mut() else {
            return;
        };
        let inp = self.latch.inputs(now_ns, epoch);
        let step = run.run.step(&inp, || {
            wake.map(|w| Timing {
                late_ns: w.late_ns,
                period_ns: w.period_ns,
                compute_ns: monotonic_ns().saturating_sub(w.now_ns),
                miss: w.miss,
            })
        });
        let m = wire::command_to_wire(self.ports.plant.next_seq(), tick, now_ns, &step.out.command);
        run.last = Some(step.out);
        let cycle = step.record.cycle;
        for e in step.events {
            run.log_event(&self.ports.event_out, tick, e);
        }
        // the cycle on daemon/cycle (safe overflow: never blocks, a missing subscriber only
        // costs the copy into shared memory)
        let pose = step.pose.as_ref().map(|(_, p)| p);
        match runlog::live::cycle_message(&step.record, pose, run.number, run.start_unix_ns) {
            Ok(c) => {
                if let Err(e) = self.ports.cycle_out.send_copy(c) {
                    tracing::warn!("publish cycle: {e:?}");
                }
            }
            Err(e) => tracing::warn!("publish cycle: {e}"),
        }
        if let Some(log) = &run.log {
            log.cycle(step.record);
            if let Some((t_ns, p)) = step.pose {
                log.pose(t_ns, p);
            }
        }
        let end = step.ended.filter(|_| self.args.exit_after_run);
        self.publish_cmd(m);
        if cycle.is_multiple_of(10) {
            self.publish_status();
        }
        if let Some(why) = end {
            self.end_run(why);
            self.exit = Some(if why == EndReason::Converged { 0 } else { 2 });
        }
    }

    fn realtime(
        &mut self,
        term: &AtomicBool,
        hup: &AtomicBool,
        until: Option<u64>,
    ) -> anyhow::Result<()> {
        let report = rt_setup(&self.args);
        let _ = report;
        let rate = self.scenario.control.rate_hz;
        let mut ticker = Ticker::new((1e9 / rate).round() as u64);
        self.epoch_ns = monotonic_ns();
        while !term.load(Ordering::Relaxed) && self.exit.is_none() {
            self.enter(Stage::Waiting);
            let w = ticker.wait();
            if w.miss {
                self.deadline_misses += 1;
            }
            self.max_late_ns = self.max_late_ns.max(w.late_ns.max(0) as u64);
            self.drain(w.now_ns);
            self.housekeeping(hup);
            if self.run.is_some() {
                let tick = self.latch.joints.map_or(0, |j| j.header.tick);
                self.cycle(w.now_ns, tick, Some(&w));
            } else {
                self.publish_hold();
                if self.cycles.is_multiple_of(10) {
                    self.publish_status();
                }
                self.cycles += 1;
            }
            self.last_compute_ns = ticker.done(&w);
            if until.is_some_and(|u| w.now_ns >= u) {
                break;
            }
        }
        self.stats.cycles = self.cycles;
        self.stats.runs = self.runs;
        self.stats.loop_timing = Some(ticker.stats.summary(ticker.period_ns));
        Ok(())
    }

    fn lockstep(
        &mut self,
        term: &AtomicBool,
        hup: &AtomicBool,
        until: Option<u64>,
    ) -> anyhow::Result<()> {
        self.epoch_ns = 0;
        let mut last_status = 0;
        while !term.load(Ordering::Relaxed) && self.exit.is_none() {
            self.housekeeping(hup);
            if until.is_some_and(|u| monotonic_ns() >= u) {
                break;
            }
            let Some(t) = self.wait_tick(Duration::from_millis(5)) else {
                continue;
            };
            let now_ns = t.state.header.time_ns;
            let tick = t.state.header.tick;
            self.latch
                .update(now_ns, Some(&t.state), t.features.as_ref(), Some(&t.status));
            if self.run.is_none() {
                // autostart needs the joint state: try now, on this very tick
                self.housekeeping(hup);
            }
            if self.run.is_some() {
                // the command answers the tick (the commander marks it answered)
                self.cycle(now_ns, tick, None);
            } else {
                // idle: leave the tick unanswered (plant time stands still)
                let now = monotonic_ns();
                if now > last_status + 100_000_000 {
                    self.publish_status();
                    last_status = now;
                }
            }
        }
        self.stats.cycles = self.cycles;
        self.stats.runs = self.runs;
        Ok(())
    }
}
