//! The daemon's side of the lockstep protocol, for tests and benchmarks (and the reference the
//! daemon follows).
//!
//! ## Protocol (plant in `--clock lockstep`)
//! 1. The plant publishes tick `k`: [`PlantStatus`], then [`CameraFeatures`] (unless dropped),
//!    then [`JointState`], all with `header.tick = k`, then notifies `<prefix>/plant/tick`.
//! 2. The commander answers with exactly one [`JointCommand`] with `header.tick = k` (mode
//!    Track, Hold or Tick) and notifies `<prefix>/daemon/tick`.
//! 3. The plant applies it, advances one 1 ms tick and publishes tick `k + 1`.
//!
//! While no answer comes, the plant repeats tick `k` (same `seq`, same content) every
//! `--lockstep-repeat-ms` (default 20 ms of wall time): that is the start-up handshake (tick 0 is
//! repeated until the first command, whichever process started first) and it also recovers a
//! lost message. The commander must therefore ignore a tick it has already answered
//! ([`LockstepClient::wait_tick`] does). A command whose tick is not the plant's current tick is
//! counted as stale and ignored.
//!
//! A tick is complete when the commander has its status and, unless the joint state's flags say
//! [`ipc_schema::plant_flags::NO_FEATURES`], its features. Right after connecting, a subscriber
//! may miss part of a tick (it joined between the plant's sends); an incomplete tick is not
//! answered, and the plant's repeat completes it. A tick 0 after a later tick means the plant
//! restarted.

use crate::plant::Command;
use crate::wire::command_to_wire;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use ipc_schema::clock::monotonic_ns;
use ipc_schema::conn::{Pub, Sub, Svc};
use ipc_schema::{
    service, CameraFeatures, Ipc, IpcError, JointCommand, JointState, PlantStatus, Prefix,
};
use std::time::{Duration, Instant};

/// Everything the plant published for one tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TickData {
    pub state: JointState,
    /// `None` when the plant dropped the features of this tick.
    pub features: Option<CameraFeatures>,
    pub status: Option<PlantStatus>,
    /// CLOCK_MONOTONIC when the joint state was taken from the queue (ns).
    pub received_ns: u64,
}

/// A lockstep commander.
#[derive(Debug)]
pub struct LockstepClient {
    ipc: Ipc,
    js: Sub<JointState>,
    feat: Sub<CameraFeatures>,
    status: Sub<PlantStatus>,
    cmd: Pub<JointCommand>,
    notify: Notifier<Svc>,
    listen: Listener<Svc>,
    seq: u64,
    last_tick: Option<u64>,
    duplicates: u64,
    incomplete: u64,
    restarts: u64,
    spin: Duration,
    last_features: Option<CameraFeatures>,
    last_status: Option<PlantStatus>,
}

impl LockstepClient {
    /// Connects on `prefix` as `role` (no stale cleanup: the plant does it).
    pub fn connect(prefix: &Prefix, role: &str) -> Result<LockstepClient, IpcError> {
        let ipc = Ipc::builder(prefix, role).cleanup_stale(false).create()?;
        // the joint state, which completes a tick, subscribed last
        let status = ipc.subscriber()?;
        let feat = ipc.subscriber()?;
        let js = ipc.subscriber()?;
        Ok(LockstepClient {
            js,
            feat,
            status,
            cmd: ipc.publisher()?,
            notify: ipc.notifier(service::DAEMON_TICK)?,
            listen: ipc.listener(service::PLANT_TICK)?,
            ipc,
            seq: 0,
            last_tick: None,
            duplicates: 0,
            incomplete: 0,
            restarts: 0,
            spin: Duration::ZERO,
            last_features: None,
            last_status: None,
        })
    }

    /// The node.
    pub fn ipc(&self) -> &Ipc {
        &self.ipc
    }

    /// Repeated ticks seen and ignored so far.
    pub fn duplicates(&self) -> u64 {
        self.duplicates
    }

    /// Poll for the next tick this long before sleeping on the plant's event (default 0: spinning
    /// costs a core).
    pub fn set_spin(&mut self, spin: Duration) {
        self.spin = spin;
    }

    /// Incomplete ticks seen (and left for the repeat) so far.
    pub fn incomplete(&self) -> u64 {
        self.incomplete
    }

    /// Plant restarts seen (a tick 0 after a later tick).
    pub fn restarts(&self) -> u64 {
        self.restarts
    }

    /// Forgets the last tick and drops every message queued so far (after the plant was
    /// restarted, tick 0 is new again).
    pub fn reset(&mut self) -> Result<(), IpcError> {
        self.last_tick = None;
        while self
            .js
            .receive()
            .map_err(|e| IpcError::Iceoryx {
                what: "receive joint state",
                service: String::new(),
                detail: format!("{e:?}"),
            })?
            .is_some()
        {}
        self.drain_side()?;
        self.last_features = None;
        self.last_status = None;
        Ok(())
    }

    fn drain_side(&mut self) -> Result<(), IpcError> {
        let err = |what: &'static str, e: &dyn std::fmt::Debug| IpcError::Iceoryx {
            what,
            service: String::new(),
            detail: format!("{e:?}"),
        };
        while let Some(s) = self
            .feat
            .receive()
            .map_err(|e| err("receive features", &e))?
        {
            self.last_features = Some(*s);
        }
        while let Some(s) = self
            .status
            .receive()
            .map_err(|e| err("receive status", &e))?
        {
            self.last_status = Some(*s);
        }
        Ok(())
    }

    /// Waits for the next tick not answered yet (repeats are counted and skipped). `None` after
    /// `timeout`.
    pub fn wait_tick(&mut self, timeout: Duration) -> Result<Option<TickData>, IpcError> {
        let start = Instant::now();
        loop {
            // take pending events first, so an event that arrives after the check below wakes us
            let _ = self.listen.try_wait(|_| {});
            while let Some(s) = self.js.receive().map_err(|e| IpcError::Iceoryx {
                what: "receive joint state",
                service: String::new(),
                detail: format!("{e:?}"),
            })? {
                let received_ns = monotonic_ns();
                let js = *s;
                drop(s);
                let tick = js.header.tick;
                let restart = tick == 0 && self.last_tick.is_some_and(|t| t > 0);
                let new = restart || self.last_tick.is_none_or(|t| tick > t);
                if !new {
                    self.duplicates += 1;
                    continue;
                }
                self.drain_side()?;
                let features = self.last_features.filter(|f| f.header.tick == tick);
                let status = self.last_status.filter(|f| f.header.tick == tick);
                let no_features = js.flags & ipc_schema::plant_flags::NO_FEATURES != 0;
                if status.is_none() || (features.is_none() && !no_features) {
                    // joined between the plant's sends: wait for the repeat of this tick
                    self.incomplete += 1;
                    continue;
                }
                if restart {
                    self.restarts += 1;
                }
                self.last_tick = Some(tick);
                return Ok(Some(TickData {
                    state: js,
                    features,
                    status,
                    received_ns,
                }));
            }
            let left = timeout.saturating_sub(start.elapsed());
            if left.is_zero() {
                return Ok(None);
            }
            if !self.spin.is_zero() {
                let until = Instant::now() + self.spin;
                let mut ready = false;
                while Instant::now() < until {
                    if self.js.has_samples().unwrap_or(false) {
                        ready = true;
                        break;
                    }
                    std::hint::spin_loop();
                }
                if ready {
                    continue;
                }
            }
            let _ = self
                .listen
                .timed_wait(|_| {}, left.min(Duration::from_millis(5)));
        }
    }

    /// Answers `tick` with `cmd` (`None` = a Tick command) and notifies the plant.
    pub fn send(&mut self, tick: u64, cmd: Option<&Command>) -> Result<(), IpcError> {
        let m = command_to_wire(self.seq, tick, tick * ipc_schema::TICK_NS, cmd);
        self.send_raw(m)
    }

    /// Sends a command message as given (its `seq` is replaced by the next one).
    pub fn send_raw(&mut self, mut m: JointCommand) -> Result<(), IpcError> {
        m.header.seq = self.seq;
        m.header.sent_ns = monotonic_ns();
        self.seq += 1;
        self.cmd.send_copy(m).map_err(|e| IpcError::Iceoryx {
            what: "send a command",
            service: String::new(),
            detail: format!("{e:?}"),
        })?;
        self.notify.notify().map_err(|e| IpcError::Iceoryx {
            what: "notify",
            service: String::new(),
            detail: format!("{e:?}"),
        })?;
        Ok(())
    }
}
