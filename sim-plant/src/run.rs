//! The `vservo-plant` process: a [`Plant`] wired to iceoryx2 under one of the two clocks (see
//! the README, "Two clocks").

use crate::params::{FaultSpec, ParamsError, PlantParams};
use crate::plant::{Command, Outputs, Plant};
use crate::wire::{self, command_from_wire, Stamp, WireCommand};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::{Notifier, NotifierNotifyError};
use iceoryx2::port::{ReceiveError, SendError};
use ipc_schema::clock::{monotonic_ns, sleep_until_ns};
use ipc_schema::conn::{Pub, Sub, Svc};
use ipc_schema::notify::{NotifyState, SdNotify};
use ipc_schema::{
    service, CameraFeatures, CleanupReport, ClockMode, ControlError, ControlServer, Ipc, IpcError,
    JointCommand, JointState, PlantControl, PlantControlKind, PlantControlResponse, PlantCounters,
    PlantStatus, Prefix, TICK_NS,
};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

/// Realtime: ticks caught up at most after a stall; beyond, the clock base moves on.
const MAX_CATCH_UP_TICKS: u64 = 1000;

/// How the process runs.
#[derive(Debug, Clone)]
pub struct RunConfig {
    pub prefix: Prefix,
    pub clock: ClockMode,
    pub params: PlantParams,
    /// Lockstep: repeat an unanswered tick after this much wall time (ms).
    pub lockstep_repeat_ms: f64,
    /// Lockstep: poll for the command this long (us) before sleeping on the event.
    pub lockstep_spin_us: u64,
    /// Stop after this many ticks.
    pub max_ticks: Option<u64>,
    /// For the start-up log line.
    pub scenario_name: String,
}

/// Why the plant process stopped with an error.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The plant parameters are not valid.
    #[error("plant parameters: {0}")]
    Params(ParamsError),
    /// The iceoryx2 node cannot be created (or its stale resources cleaned).
    #[error("iceoryx2 node: {0}")]
    Node(IpcError),
    /// A port (publisher, subscriber, notifier, listener, control server) cannot be opened.
    #[error(transparent)]
    Port(#[from] IpcError),
    /// The plant control service failed to receive a request or send a response.
    #[error("plant control service: {0}")]
    Control(IpcError),
    /// A message (`status`, `features`, `joint state`) cannot be published.
    #[error("publish {what}: {error:?}")]
    Publish {
        what: &'static str,
        error: SendError,
    },
    /// The tick event cannot be notified.
    #[error("notify: {0:?}")]
    Notify(NotifierNotifyError),
    /// The command subscriber cannot receive.
    #[error("receive command: {0:?}")]
    Receive(ReceiveError),
}

/// What a run did.
#[derive(Debug, Clone)]
pub struct RunSummary {
    pub ticks: u64,
    pub counters: PlantCounters,
    pub cleanup: Option<CleanupReport>,
}

struct Ports {
    js: Pub<JointState>,
    feat: Pub<CameraFeatures>,
    status: Pub<PlantStatus>,
    cmd: Sub<JointCommand>,
    tick_out: Notifier<Svc>,
    tick_in: Listener<Svc>,
    control: ControlServer<PlantControl>,
}

/// The last messages sent, for lockstep repeats.
#[derive(Clone, Copy)]
struct Sent {
    js: JointState,
    feat: Option<CameraFeatures>,
    status: PlantStatus,
}

struct Process {
    ports: Ports,
    plant: Plant,
    clock: ClockMode,
    seed: u64,
    epoch_ns: u64,
    seq: u64,
    transport: PlantCounters,
    last_cmd_seq: Option<u64>,
    last: Option<Sent>,
    out: Outputs,
}

impl Process {
    fn stamp(&self) -> Stamp {
        Stamp {
            seq: self.seq,
            epoch_ns: self.epoch_ns,
        }
    }

    fn status(&self) -> PlantStatus {
        wire::plant_status(
            &self.out,
            self.stamp(),
            self.clock,
            self.seed,
            &self.transport,
        )
    }

    /// Publishes the current outputs as a new message set (status, features, joint state) and
    /// notifies.
    fn publish_new(&mut self) -> Result<(), RunError> {
        let st = self.stamp();
        let sent = Sent {
            js: wire::joint_state(&self.out, st),
            feat: wire::camera_features(&self.out, st),
            status: self.status(),
        };
        self.last = Some(sent);
        self.seq += 1;
        self.send(sent)
    }

    /// Sends the last message set again (lockstep repeat).
    fn republish(&mut self) -> Result<(), RunError> {
        if let Some(mut s) = self.last {
            self.transport.retransmits += 1;
            // the status carries the counters: refresh them, keep the header
            let header = s.status.header;
            s.status = self.status();
            s.status.header = header;
            self.send(s)?;
        }
        Ok(())
    }

    fn send(&self, mut s: Sent) -> Result<(), RunError> {
        let now = monotonic_ns();
        s.status.header.sent_ns = now;
        self.ports
            .status
            .send_copy(s.status)
            .map_err(|error| RunError::Publish {
                what: "status",
                error,
            })?;
        if let Some(mut f) = s.feat {
            f.header.sent_ns = now;
            self.ports
                .feat
                .send_copy(f)
                .map_err(|error| RunError::Publish {
                    what: "features",
                    error,
                })?;
        }
        s.js.header.sent_ns = monotonic_ns();
        self.ports
            .js
            .send_copy(s.js)
            .map_err(|error| RunError::Publish {
                what: "joint state",
                error,
            })?;
        self.ports.tick_out.notify().map_err(RunError::Notify)?;
        Ok(())
    }

    /// Bookkeeping of a received command's sequence number. False for a duplicate.
    fn track_seq(&mut self, c: &JointCommand) -> bool {
        self.transport.commands_received += 1;
        let s = c.header.seq;
        match self.last_cmd_seq {
            Some(l) if s == l => {
                self.transport.stale_commands += 1;
                return false;
            }
            Some(l) if s > l + 1 => self.transport.seq_gaps += s - l - 1,
            // s < l: the commander restarted; accept
            _ => {}
        }
        self.last_cmd_seq = Some(s);
        true
    }

    /// Steps the plant with a received message (or none).
    fn step_with(&mut self, c: Option<&JointCommand>) {
        let out = match c.map(command_from_wire) {
            Some(WireCommand::Apply(cmd)) => self.plant.step(Some(&cmd), 1e-3),
            Some(WireCommand::Invalid) => {
                self.plant.reject_invalid();
                self.plant.step(None, 1e-3)
            }
            Some(WireCommand::Tick) | None => self.plant.step(None, 1e-3),
        };
        self.out = out;
    }

    /// Answers plant control requests.
    fn serve_control(&mut self) -> Result<(), RunError> {
        let status = self.status();
        let plant = &mut self.plant;
        let mut changed = false;
        self.ports
            .control
            .poll(status, |(), req| match req.kind() {
                PlantControlKind::Status => {
                    PlantControlResponse::new(0, ControlError::None, status, "status")
                }
                PlantControlKind::InjectFault => match FaultSpec::from_wire(&req.fault) {
                    Ok(f) => {
                        let msg = format!("{:?} scheduled at {} s", f.kind, f.at_s);
                        tracing::info!("fault injection: {msg}");
                        match plant.inject(f) {
                            Ok(()) => {
                                PlantControlResponse::new(0, ControlError::None, status, &msg)
                            }
                            Err(e) => PlantControlResponse::new(
                                0,
                                ControlError::Internal,
                                status,
                                &e.to_string(),
                            ),
                        }
                    }
                    Err(e) => {
                        PlantControlResponse::new(0, ControlError::Internal, status, &e.to_string())
                    }
                },
                PlantControlKind::ResetCollision => {
                    plant.reset_collision();
                    changed = true;
                    PlantControlResponse::new(0, ControlError::None, status, "collision reset")
                }
                PlantControlKind::Unknown => PlantControlResponse::new(
                    0,
                    ControlError::UnknownRequest,
                    status,
                    "unknown request",
                ),
            })
            .map_err(RunError::Control)?;
        if changed {
            self.out = self.plant.outputs();
        }
        Ok(())
    }
}

/// Runs the plant until `stop` turns true or `max_ticks` ticks are done.
pub fn run(cfg: RunConfig, stop: &AtomicBool) -> Result<RunSummary, RunError> {
    let seed = cfg.params.seed;
    let plant = Plant::new(cfg.params.clone()).map_err(RunError::Params)?;
    // one plant per prefix: a live one is named and this one refused
    let ipc = Ipc::builder(&cfg.prefix, "vservo-plant")
        .exclusive()
        .create()
        .map_err(RunError::Node)?;
    let cleanup = ipc.cleanup_report();
    if let Some(r) = cleanup {
        if r.dead > 0 {
            tracing::info!(
                "cleaned stale iceoryx2 resources of {} dead node(s) on prefix {} ({} already \
                 clean, {} failed)",
                r.cleaned,
                cfg.prefix,
                r.already,
                r.failed
            );
        }
    }
    let ports = Ports {
        js: ipc.publisher()?,
        feat: ipc.publisher()?,
        status: ipc.publisher()?,
        cmd: ipc.subscriber()?,
        tick_out: ipc.notifier(service::PLANT_TICK)?,
        tick_in: ipc.listener(service::DAEMON_TICK)?,
        control: ipc.server::<PlantControl>()?,
    };
    tracing::info!(
        "vservo-plant: scenario {}, prefix {}, clock {}, seed {}, camera {} Hz latency {} frame(s), \
         noise {} px",
        cfg.scenario_name,
        cfg.prefix,
        cfg.clock.name().to_lowercase(),
        seed,
        cfg.params.camera_rate_hz,
        cfg.params.camera_latency_frames,
        cfg.params.camera_noise_px
    );
    let out = plant.outputs();
    let mut p = Process {
        ports,
        plant,
        clock: cfg.clock,
        seed,
        epoch_ns: 0,
        seq: 0,
        transport: PlantCounters::default(),
        last_cmd_seq: None,
        last: None,
        out,
    };
    let mut notify = SdNotify::from_env();
    notify.send(&[NotifyState::Ready, NotifyState::Status("ready")]);
    match cfg.clock {
        ClockMode::Lockstep => lockstep(&mut p, &cfg, stop, &mut notify)?,
        _ => realtime(&mut p, &cfg, stop, &mut notify)?,
    }
    notify.send(&[NotifyState::Stopping]);
    let counters = p.status().counters;
    tracing::info!(
        "vservo-plant: stopped after {} ticks ({} commands, {} rejected, {} stale, {} lost, {} \
         watchdog trips, {} collisions)",
        p.plant.tick(),
        counters.commands_received,
        counters.rejected_nan + counters.rejected_limits + counters.rejected_invalid,
        counters.stale_commands,
        counters.seq_gaps,
        counters.watchdog_trips,
        counters.collisions
    );
    drop(p);
    drop(ipc);
    Ok(RunSummary {
        ticks: counters.ticks,
        counters,
        cleanup,
    })
}

fn done(p: &Process, cfg: &RunConfig, stop: &AtomicBool) -> bool {
    stop.load(Ordering::Relaxed) || cfg.max_ticks.is_some_and(|m| p.plant.tick() >= m)
}

/// The daemon drives: one tick per command of the current tick; repeats while waiting.
fn lockstep(
    p: &mut Process,
    cfg: &RunConfig,
    stop: &AtomicBool,
    notify: &mut SdNotify,
) -> Result<(), RunError> {
    p.epoch_ns = 0;
    p.publish_new()?;
    let repeat_ns = (cfg.lockstep_repeat_ms.max(0.1) * 1e6) as u64;
    let mut last_pub = monotonic_ns();
    while !done(p, cfg, stop) {
        p.serve_control()?;
        notify.tick(monotonic_ns(), || {
            format!("lockstep, tick {}", p.plant.tick())
        });
        // events first, so one that comes after the queue check below still wakes the wait
        let _ = p.ports.tick_in.try_wait(|_| {});
        let mut taken: Option<JointCommand> = None;
        while let Some(s) = p.ports.cmd.receive().map_err(RunError::Receive)? {
            let c = *s;
            drop(s);
            if !p.track_seq(&c) {
                continue;
            }
            if taken.is_none() && c.header.tick == p.plant.tick() {
                taken = Some(c);
            } else {
                p.transport.stale_commands += 1;
            }
        }
        if let Some(c) = taken {
            p.step_with(Some(&c));
            p.publish_new()?;
            last_pub = monotonic_ns();
            continue;
        }
        let now = monotonic_ns();
        if now >= last_pub + repeat_ns {
            p.republish()?;
            last_pub = now;
        }
        // wait for the commander
        if cfg.lockstep_spin_us > 0 {
            let end = monotonic_ns() + cfg.lockstep_spin_us * 1000;
            while monotonic_ns() < end {
                if p.ports.cmd.has_samples().unwrap_or(false) {
                    break;
                }
                std::hint::spin_loop();
            }
            if p.ports.cmd.has_samples().unwrap_or(false) {
                continue;
            }
        }
        let left = (last_pub + repeat_ns).saturating_sub(monotonic_ns());
        let wait = Duration::from_nanos(left.clamp(10_000, 5_000_000));
        let _ = p.ports.tick_in.timed_wait(|_| {}, wait);
    }
    Ok(())
}

/// The plant's own absolute-deadline 1 kHz loop; publishes its latest state each tick.
fn realtime(
    p: &mut Process,
    cfg: &RunConfig,
    stop: &AtomicBool,
    notify: &mut SdNotify,
) -> Result<(), RunError> {
    p.epoch_ns = monotonic_ns();
    p.publish_new()?;
    while !done(p, cfg, stop) {
        let deadline = p.epoch_ns + (p.plant.tick() + 1) * TICK_NS;
        // wake at least every 50 ms to see the stop flag (a tick is 1 ms, so in practice always
        // at the deadline)
        sleep_until_ns(deadline.min(monotonic_ns() + 50_000_000));
        let now = monotonic_ns();
        if now < deadline {
            continue;
        }
        let mut due = (now - p.epoch_ns) / TICK_NS - p.plant.tick();
        if due > 1 {
            p.transport.late_ticks += 1;
        }
        if due > MAX_CATCH_UP_TICKS {
            // a stall of seconds: move the clock base instead of simulating all of it
            p.epoch_ns += (due - MAX_CATCH_UP_TICKS) * TICK_NS;
            due = MAX_CATCH_UP_TICKS;
        }
        // the newest command received since the last tick
        let mut newest: Option<JointCommand> = None;
        while let Some(s) = p.ports.cmd.receive().map_err(RunError::Receive)? {
            let c = *s;
            drop(s);
            // a command superseded within one tick is neither applied nor lost
            if p.track_seq(&c) {
                newest = Some(c);
            }
        }
        let _ = p.ports.tick_in.try_wait(|_| {});
        for i in 0..due {
            if i == 0 {
                p.step_with(newest.as_ref());
            } else {
                p.step_with(None);
            }
            if cfg.max_ticks.is_some_and(|m| p.plant.tick() >= m) {
                break;
            }
        }
        p.publish_new()?;
        p.serve_control()?;
        notify.tick(now, || format!("realtime, tick {}", p.plant.tick()));
    }
    Ok(())
}

/// Convenience for tests: a command that tracks `q` with no feed-forward.
pub fn track(q: model::Vec5) -> Command {
    Command::Track {
        q,
        qdot: model::Vec5::zeros(),
    }
}
