//! `vservo demo [SCENARIO] [--lockstep] [--out DIR]`: the whole system with one command.
//!
//! 1. The reference: the roadmap is loaded from the cache (by its roadmap key) or built and
//!    cached, and the planner plans (a regulation-only reference for the classical law) — as
//!    `vservo eval` does.
//! 2. `vservo-plant` and `vservo-daemon` start as child processes on a prefix of their own
//!    (`vservo-demo-<pid>`), in realtime at 1 kHz (or in lockstep with `--lockstep`, faster than
//!    real time), their stderr going to `plant.log` and `daemon.log` in the run folder.
//! 3. The reference goes to the daemon through its control service (load reference, answered
//!    with an acknowledgement or an error), then a start request.
//! 4. The daemon ends the run itself (`--exit-after-run`: converged, or a lasting fault, or its
//!    time-out); the plant is then stopped with SIGTERM.
//! 5. The run folder `runs/<scenario>-<UTC time>/` (or `--out DIR`) gets `run.mcap`,
//!    `reference.json`, `scenario.toml`, `plots/`, `summary.json` (what `vservo inspect --json`
//!    prints) and the daemon's `daemon-stats.json`; the summary is printed.
//!
//! Supervision:
//! - SIGINT (Ctrl-C), SIGTERM and SIGHUP alike stop both children with SIGTERM (the daemon holds
//!   the arm and finishes its log), still write what exists (`run.mcap`, `summary.json`), and exit
//!   with 128 + the signal's number (130, 143, 129) and "interrupted by SIG...".
//! - The children are started with [`die_with_parent`] (SIGTERM when the demo dies, even by
//!   SIGKILL), so none is ever orphaned. A child that fails is reported with its exit status and
//!   the last lines of its log, and the other one is stopped: nothing is left running.
//! - The run folder is locked ([`LOCK_FILE`], `flock`): a second demo with the same `--out` is
//!   refused, naming the first's pid; the kernel drops the lock when the demo dies.
//! - The default folder's name is the scenario's name through
//!   [`folder_name`](crate::shared::folder::folder_name): never outside `runs/`.

use crate::shared::figures::plot;
use crate::shared::flags::CacheFlags;
use crate::shared::folder::folder_name;
use crate::shared::reference::prepare_reference;
use crate::shared::table::table;
use anyhow::Context;
use ipc_schema::supervise::{die_with_parent, read_note, FileLock};
use ipc_schema::{ControlClient, ControlError, ControllerState, DaemonControl, Ipc, Prefix};
use model::Scenario;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Arguments of `vservo demo`.
#[derive(clap::Args)]
pub struct Args {
    #[command(flatten)]
    iceoryx2: crate::shared::flags::Iceoryx2Flags,
    /// Scenario file or built-in name.
    #[arg(default_value = "thesis-visibility")]
    scenario: String,
    /// Lockstep: the daemon drives the plant tick by tick, faster than real time.
    #[arg(long)]
    lockstep: bool,
    /// The run folder (default: runs/<scenario>-<UTC time>).
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    #[command(flatten)]
    cache: CacheFlags,
    /// Skip the figures.
    #[arg(long)]
    no_plots: bool,
    /// Give up on the run after this many seconds of wall time (default: the scenario's
    /// `[control] max_duration_s` plus 30 s; in [0.001, 1e6]).
    #[arg(long, value_name = "S", value_parser = |v: &str| model::text::number_in(v, (0.001, 1e6)))]
    timeout_s: Option<f64>,
    /// Print the summary as JSON.
    #[arg(long)]
    json: bool,
}

/// The path of a sibling binary (`vservo-plant`, `vservo-daemon`): `$VSERVO_PLANT_BIN` /
/// `$VSERVO_DAEMON_BIN`, else next to this executable, else on `PATH`.
pub fn sibling(name: &str) -> PathBuf {
    let var = format!(
        "VSERVO_{}_BIN",
        name.trim_start_matches("vservo-").to_uppercase()
    );
    if let Some(p) = std::env::var_os(&var) {
        return PathBuf::from(p);
    }
    if let Some(dir) = std::env::current_exe()
        .ok()
        .and_then(|e| e.parent().map(Path::to_path_buf))
    {
        let p = dir.join(name);
        if p.is_file() {
            return p;
        }
    }
    PathBuf::from(name)
}

/// A child process with its log file; SIGTERM, then SIGKILL, when dropped.
struct Proc {
    name: &'static str,
    child: Child,
    log: PathBuf,
    status: Option<ExitStatus>,
}

impl Proc {
    fn spawn(
        name: &'static str,
        bin: &Path,
        args: &[String],
        log: PathBuf,
    ) -> anyhow::Result<Proc> {
        let err = std::fs::File::create(&log)
            .with_context(|| format!("cannot create {}", log.display()))?;
        let mut cmd = Command::new(bin);
        // SIGTERM when the demo dies: the daemon holds the arm and finishes its log
        die_with_parent(&mut cmd, libc::SIGTERM);
        let child = cmd
            .args(args)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(err)
            .spawn()
            .with_context(|| {
                format!(
                    "cannot start {} (build it: cargo build --release --bins)",
                    bin.display()
                )
            })?;
        Ok(Proc {
            name,
            child,
            log,
            status: None,
        })
    }

    fn poll(&mut self) -> Option<ExitStatus> {
        if self.status.is_none() {
            self.status = self.child.try_wait().ok().flatten();
        }
        self.status
    }

    fn signal(&self, sig: i32) {
        if self.status.is_none() {
            // SAFETY: kill(2) on the pid of our own child, which has not been reaped yet.
            unsafe { libc::kill(self.child.id() as i32, sig) };
        }
    }

    /// SIGTERM, wait up to `grace`, then SIGKILL; returns the exit status.
    fn stop(&mut self, grace: Duration) -> Option<ExitStatus> {
        if let Some(s) = self.poll() {
            return Some(s);
        }
        self.signal(libc::SIGTERM);
        let t0 = Instant::now();
        while t0.elapsed() < grace {
            if let Some(s) = self.poll() {
                return Some(s);
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        eprintln!(
            "vservo demo: {} did not stop within {:?}; killing it",
            self.name, grace
        );
        let _ = self.child.kill();
        self.status = self.child.wait().ok();
        self.status
    }

    fn tail(&self, n: usize) -> String {
        let text = std::fs::read_to_string(&self.log).unwrap_or_default();
        let lines: Vec<&str> = text.lines().collect();
        lines[lines.len().saturating_sub(n)..].join("\n")
    }

    fn report(&self) -> String {
        format!(
            "{} exited with {}; last lines of {}:\n{}",
            self.name,
            self.status.map_or("no status".into(), |s| s.to_string()),
            self.log.display(),
            self.tail(15)
        )
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        self.stop(Duration::from_secs(5));
    }
}

/// UTC time as `YYYYMMDD-HHMMSS`.
fn utc_stamp() -> String {
    let s = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs()) as i64;
    let (days, rem) = (s.div_euclid(86_400), s.rem_euclid(86_400));
    // civil from days (H. Hinnant's algorithm)
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let y = yoe + era * 400;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = if m <= 2 { y + 1 } else { y };
    format!(
        "{y:04}{m:02}{d:02}-{:02}{:02}{:02}",
        rem / 3600,
        rem % 3600 / 60,
        rem % 60
    )
}

/// The lock file in the run folder: held (`flock`) while a demo writes there.
pub const LOCK_FILE: &str = ".vservo-demo.lock";

/// The demo was stopped by a signal (`signal`): the exit code is 128 + its number.
#[derive(Debug)]
pub struct Interrupted {
    pub signal: i32,
}

impl std::fmt::Display for Interrupted {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "interrupted by {}; the run folder holds what was logged",
            signal_name(self.signal)
        )
    }
}

impl std::error::Error for Interrupted {}

fn signal_name(sig: i32) -> &'static str {
    match sig {
        libc::SIGHUP => "SIGHUP",
        libc::SIGINT => "SIGINT",
        libc::SIGTERM => "SIGTERM",
        _ => "a signal",
    }
}

/// The signal that asked the demo to stop, if one did.
fn stopped_by(stop: &AtomicUsize) -> Option<i32> {
    match stop.load(Ordering::Relaxed) {
        0 => None,
        s => Some(s as i32),
    }
}

/// Locks the run folder `dir`, or says which demo holds it.
fn lock_folder(dir: &Path) -> anyhow::Result<FileLock> {
    let path = dir.join(LOCK_FILE);
    let lock =
        FileLock::try_take(&path).with_context(|| format!("cannot lock {}", path.display()))?;
    let Some(lock) = lock else {
        let note = read_note(&path);
        anyhow::bail!(
            "the run folder {} is in use by another vservo demo ({}); choose another --out",
            dir.display(),
            if note.is_empty() {
                "pid unknown"
            } else {
                note.as_str()
            }
        );
    };
    lock.write_note(&format!("pid {}", std::process::id()))
        .with_context(|| format!("cannot write {}", path.display()))?;
    Ok(lock)
}

/// Sends the reference and the start request, retrying while the daemon comes up.
fn hand_over(
    client: &mut ControlClient<DaemonControl>,
    wire: &ipc_schema::OwnedReference,
    deadline: Instant,
    stop: &AtomicUsize,
    procs: &mut [&mut Proc],
) -> anyhow::Result<String> {
    let t = Duration::from_millis(500);
    let check = |procs: &mut [&mut Proc]| -> anyhow::Result<()> {
        for p in procs.iter_mut() {
            if p.poll().is_some() {
                anyhow::bail!("{}", p.report());
            }
        }
        if let Some(signal) = stopped_by(stop) {
            return Err(Interrupted { signal }.into());
        }
        if Instant::now() > deadline {
            anyhow::bail!("the daemon did not answer its control service in time");
        }
        Ok(())
    };
    loop {
        check(procs)?;
        match client.load_reference(wire, t) {
            Ok(r) if r.is_ok() => break,
            Ok(r) => anyhow::bail!("the daemon refused the reference: {}", r.message()),
            Err(_) => std::thread::sleep(Duration::from_millis(50)),
        }
    }
    loop {
        check(procs)?;
        match client.start(t) {
            Ok(r) if r.is_ok() => return Ok(r.message()),
            // no joint state or image yet: the plant is still coming up
            Ok(r) if r.error_code() == ControlError::NotReady => {
                std::thread::sleep(Duration::from_millis(50))
            }
            Ok(r) => anyhow::bail!("the daemon refused to start: {}", r.message()),
            Err(_) => std::thread::sleep(Duration::from_millis(50)),
        }
    }
}

pub fn run(args: Args) -> anyhow::Result<()> {
    args.iceoryx2.init()?;
    // which signal asked to stop (0: none); SIGHUP too, so a closed terminal stops the run
    // cleanly instead of killing the demo and orphaning its children
    let stop = Arc::new(AtomicUsize::new(0));
    for sig in [
        signal_hook::consts::SIGINT,
        signal_hook::consts::SIGTERM,
        signal_hook::consts::SIGHUP,
    ] {
        signal_hook::flag::register_usize(sig, stop.clone(), sig as usize)
            .context("cannot install the signal handlers")?;
    }
    let sc = Scenario::resolve(&args.scenario).map_err(|e| anyhow::anyhow!("{e}"))?;
    let dir = args.out.clone().unwrap_or_else(|| {
        PathBuf::from("runs").join(format!("{}-{}", folder_name(&sc.name), utc_stamp()))
    });
    std::fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
    // held until the demo returns (or dies): a second demo on this folder is refused
    let _lock = lock_folder(&dir)?;
    let tty = std::io::stderr().is_terminal();
    let say = |m: &str| {
        if !args.json {
            eprintln!("{m}");
        }
    };
    say(&format!("vservo demo: {} -> {}", sc.name, dir.display()));

    // 1. the reference
    let cache = args.cache.dir();
    let (reference, info) = prepare_reference(&sc, &cache)?;
    let Some(reference) = reference else {
        anyhow::bail!("no plan: {}", info.failure.unwrap_or_default());
    };
    say(&format!(
        "reference: {} ({:.2} s of s*(t), {} samples; {}), made in {:.2} s",
        info.kind,
        reference.duration_s,
        reference.samples.len(),
        match info.roadmap_reused {
            Some(true) => "cached roadmap",
            Some(false) => "roadmap built and cached",
            None => "no roadmap",
        },
        info.plan_s
    ));
    if let Some(w) = info.fallback_warning(planner::inputs::planning_uncertainty(&sc)) {
        say(&w);
    }
    std::fs::write(dir.join("reference.json"), reference.to_json())?;
    std::fs::write(dir.join("scenario.toml"), &sc.text)?;
    let wire = daemon::reference::to_wire(&reference).map_err(|e| anyhow::anyhow!("{e}"))?;
    if let Some(signal) = stopped_by(&stop) {
        return Err(Interrupted { signal }.into());
    }

    // 2. the processes
    let prefix = format!("vservo-demo-{}", std::process::id());
    let clock = if args.lockstep {
        "lockstep"
    } else {
        "realtime"
    };
    let scenario_file = dir.join("scenario.toml").display().to_string();
    let common = |extra: &[&str]| -> Vec<String> {
        let mut v: Vec<String> = [
            "--scenario",
            &scenario_file,
            "--prefix",
            &prefix,
            "--clock",
            clock,
        ]
        .iter()
        .map(|s| s.to_string())
        .collect();
        v.extend(extra.iter().map(|s| s.to_string()));
        v
    };
    let log_dir = dir.join("log");
    let stats = dir.join("daemon-stats.json");
    let mut plant = Proc::spawn(
        "vservo-plant",
        &sibling("vservo-plant"),
        &common(&[]),
        dir.join("plant.log"),
    )?;
    let mut daemon = Proc::spawn(
        "vservo-daemon",
        &sibling("vservo-daemon"),
        &common(&[
            "--exit-after-run",
            "--run-id",
            "run",
            "--log-dir",
            &log_dir.display().to_string(),
            "--stats-json",
            &stats.display().to_string(),
        ]),
        dir.join("daemon.log"),
    )?;
    say(&format!(
        "vservo demo: vservo-plant pid {}, vservo-daemon pid {}, prefix {prefix}",
        plant.child.id(),
        daemon.child.id()
    ));

    // 3. the hand-over
    let prefix_p = Prefix::new(&prefix).map_err(|e| anyhow::anyhow!("{e}"))?;
    let ipc = Ipc::builder(&prefix_p, "vservo-demo")
        .cleanup_stale(false)
        .create()
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let deadline = Instant::now() + Duration::from_secs(30);
    let mut client = loop {
        match ipc.client::<DaemonControl>() {
            Ok(c) => break c,
            Err(e) => {
                if Instant::now() > deadline
                    || stopped_by(&stop).is_some()
                    || daemon.poll().is_some()
                {
                    let why = if daemon.poll().is_some() {
                        daemon.report()
                    } else {
                        e.to_string()
                    };
                    plant.stop(Duration::from_secs(5));
                    anyhow::bail!("cannot reach the daemon's control service: {why}");
                }
                std::thread::sleep(Duration::from_millis(50));
            }
        }
    };
    let started = hand_over(
        &mut client,
        &wire,
        deadline,
        &stop,
        &mut [&mut daemon, &mut plant],
    );
    let started = match started {
        Ok(m) => m,
        Err(e) => {
            daemon.stop(Duration::from_secs(5));
            plant.stop(Duration::from_secs(5));
            return Err(e.context("the hand-over to the daemon failed"));
        }
    };
    say(&format!("daemon: {started} ({clock})"));

    // 4. wait for the end of the run
    let limit = Duration::from_secs_f64(args.timeout_s.unwrap_or(sc.control.max_duration_s + 30.0));
    let t0 = Instant::now();
    let bar = (tty && !args.json).then(|| {
        let b = indicatif::ProgressBar::new_spinner();
        b.set_style(
            indicatif::ProgressStyle::with_template("{spinner} {elapsed} {msg}")
                .unwrap_or_else(|_| indicatif::ProgressStyle::default_spinner()),
        );
        b
    });
    let mut last_poll = Instant::now();
    let mut interrupted = None;
    let mut failure: Option<String> = None;
    loop {
        if let Some(s) = daemon.poll() {
            if s.code() != Some(0) && s.code() != Some(2) {
                failure = Some(daemon.report());
            }
            break;
        }
        if plant.poll().is_some() {
            failure = Some(plant.report());
            break;
        }
        if let Some(signal) = stopped_by(&stop) {
            interrupted = Some(signal);
            break;
        }
        if t0.elapsed() > limit {
            failure = Some(format!("the run did not end within {limit:?}; stopped"));
            break;
        }
        if let Some(b) = &bar {
            if last_poll.elapsed() > Duration::from_millis(200) {
                last_poll = Instant::now();
                if let Ok(r) = client.status(Duration::from_millis(100)) {
                    let st = r.status;
                    b.set_message(format!(
                        "{:?}  t_ref {:.2} s  |e| {:.2} px  cycles {}",
                        ControllerState::from_u32(st.state),
                        st.t_ref_s,
                        st.error_norm_px,
                        st.cycles
                    ));
                }
            }
            b.tick();
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    if let Some(b) = bar {
        b.finish_and_clear();
    }
    drop(client);
    let d_status = daemon.stop(Duration::from_secs(10));
    let p_status = plant.stop(Duration::from_secs(5));
    drop(ipc);

    // 5. the run folder
    let mut parts: Vec<PathBuf> = std::fs::read_dir(&log_dir)
        .map(|r| r.filter_map(|e| e.ok().map(|e| e.path())).collect())
        .unwrap_or_default();
    parts.retain(|p| p.extension().is_some_and(|x| x == "mcap"));
    parts.sort();
    let mcap = dir.join("run.mcap");
    match parts.first() {
        Some(first) => {
            std::fs::rename(first, &mcap)
                .with_context(|| format!("cannot move {}", first.display()))?;
            if parts.len() > 1 {
                say(&format!(
                    "note: the log has {} parts in {}",
                    parts.len(),
                    log_dir.display()
                ));
            } else {
                let _ = std::fs::remove_dir(&log_dir);
            }
        }
        None => {
            let why = failure.unwrap_or_else(|| "the daemon wrote no log".into());
            anyhow::bail!("{why}\n{}", daemon.report());
        }
    }
    let summary = runlog::summary::summarise_path(&mcap)?;
    std::fs::write(
        dir.join("summary.json"),
        serde_json::to_string_pretty(&summary)?,
    )?;
    if !args.no_plots {
        match plot(&mcap, &dir.join("plots")) {
            Ok(_) => {}
            Err(e) => eprintln!("vservo demo: warning: the figures failed: {e:#}"),
        }
    }
    if args.json {
        println!("{}", serde_json::to_string_pretty(&summary)?);
    } else {
        print!("{}", table(&summary));
        println!("run folder: {}", dir.display());
    }
    let _ = (d_status, p_status);
    if let Some(signal) = interrupted {
        return Err(Interrupted { signal }.into());
    }
    if let Some(f) = failure {
        anyhow::bail!("{f}");
    }
    // The exit status says whether the run ended as expected: the scenario's [expect] outcome,
    // or `converged` when it has none.
    let want = sc
        .expect
        .as_ref()
        .map_or("converged".to_string(), |e| model::text::name(&e.outcome));
    if summary.summary.outcome != want {
        anyhow::bail!(
            "the run ended {}, expected {want} (the run folder holds its log)",
            summary.summary.outcome
        );
    }
    Ok(())
}
