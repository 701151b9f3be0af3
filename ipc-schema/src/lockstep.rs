//! The commander's side of the plant's inputs: one implementation of the lockstep protocol, used
//! by the daemon, the tests and the benchmarks.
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
//! repeated until the first command, whichever process started first), and it recovers a lost
//! message. [`Commander::wait_tick`] therefore skips a tick it has already answered, and returns
//! again a tick it returned but did not answer (an idle daemon leaves the plant's time standing).
//! A command whose tick is not the plant's current tick is counted as stale by the plant.
//!
//! A tick is complete when the commander has its status and, unless the joint state's flags say
//! [`crate::plant_flags::NO_FEATURES`], its features. Right after connecting, a subscriber may
//! miss part of a tick (it joined between the plant's sends); an incomplete tick is not returned,
//! and the plant's repeat completes it. A tick 0 after a later answered tick means the plant
//! restarted.
//!
//! In realtime the same ports are read with [`Commander::latest`]. Every receive error is
//! returned, never dropped.

use crate::clock::monotonic_ns;
use crate::conn::{ice, Pub, Sub, Svc};
use crate::{
    plant_flags, service, CameraFeatures, Ipc, IpcError, JointCommand, JointState, PlantStatus,
    Topic,
};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use std::time::{Duration, Instant};

/// Everything the plant published for one tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TickData {
    pub state: JointState,
    /// `None` when the plant dropped the features of this tick.
    pub features: Option<CameraFeatures>,
    pub status: PlantStatus,
    /// CLOCK_MONOTONIC when the joint state was taken from the queue (ns).
    pub received_ns: u64,
}

/// The latest message of each plant topic (realtime).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Latest {
    pub state: Option<JointState>,
    pub features: Option<CameraFeatures>,
    pub status: Option<PlantStatus>,
}

/// Counters of what [`Commander::wait_tick`] skipped.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Skipped {
    /// Repeats of ticks already answered.
    pub duplicates: u64,
    /// Ticks seen without their status or features (left for the repeat).
    pub incomplete: u64,
    /// Plant restarts (tick 0 after a later answered tick).
    pub restarts: u64,
}

/// The commander's ports: the plant's three topics and its tick event in, the command and the
/// commander's tick event out.
#[derive(Debug)]
pub struct Commander {
    js: Sub<JointState>,
    feat: Sub<CameraFeatures>,
    status: Sub<PlantStatus>,
    cmd: Pub<JointCommand>,
    notify: Notifier<Svc>,
    listen: Listener<Svc>,
    seq: u64,
    last_answered: Option<u64>,
    last_features: Option<CameraFeatures>,
    last_status: Option<PlantStatus>,
    skipped: Skipped,
    spin: Duration,
    /// The node of a commander made by [`Commander::connect`].
    ipc: Option<Ipc>,
}

fn receive<T: Topic>(sub: &Sub<T>) -> Result<Option<T>, IpcError> {
    match sub.receive() {
        Ok(s) => Ok(s.map(|s| *s)),
        Err(e) => Err(ice("receive on", T::SERVICE, e)),
    }
}

impl Commander {
    /// Opens the commander's ports on `ipc`'s node.
    pub fn new(ipc: &Ipc) -> Result<Commander, IpcError> {
        // the joint state, which completes a tick, is subscribed last
        let status = ipc.subscriber()?;
        let feat = ipc.subscriber()?;
        let js = ipc.subscriber()?;
        Ok(Commander {
            js,
            feat,
            status,
            cmd: ipc.publisher()?,
            notify: ipc.notifier(service::DAEMON_TICK)?,
            listen: ipc.listener(service::PLANT_TICK)?,
            seq: 0,
            last_answered: None,
            last_features: None,
            last_status: None,
            skipped: Skipped::default(),
            spin: Duration::ZERO,
            ipc: None,
        })
    }

    /// A commander on a node of its own, `role@prefix` (no stale cleanup: the plant does it),
    /// for tests, tools and benchmarks.
    pub fn connect(prefix: &crate::Prefix, role: &str) -> Result<Commander, IpcError> {
        let ipc = Ipc::builder(prefix, role).cleanup_stale(false).create()?;
        let mut c = Commander::new(&ipc)?;
        c.ipc = Some(ipc);
        Ok(c)
    }

    /// The node of a commander made by [`Commander::connect`].
    pub fn ipc(&self) -> Option<&Ipc> {
        self.ipc.as_ref()
    }

    /// Poll for the next tick this long before sleeping on the plant's event (default 0:
    /// spinning costs a core).
    pub fn set_spin(&mut self, spin: Duration) {
        self.spin = spin;
    }

    /// What was skipped so far.
    pub fn skipped(&self) -> Skipped {
        self.skipped
    }

    /// The `seq` the next command gets.
    pub fn next_seq(&self) -> u64 {
        self.seq
    }

    /// The last tick answered.
    pub fn last_answered(&self) -> Option<u64> {
        self.last_answered
    }

    /// Forgets the last answered tick and drops every message queued so far (after the plant
    /// was restarted on purpose, tick 0 is new again).
    pub fn reset(&mut self) -> Result<(), IpcError> {
        self.last_answered = None;
        while receive(&self.js)?.is_some() {}
        self.drain_side()?;
        self.last_features = None;
        self.last_status = None;
        Ok(())
    }

    fn drain_side(&mut self) -> Result<(), IpcError> {
        while let Some(f) = receive(&self.feat)? {
            self.last_features = Some(f);
        }
        while let Some(s) = receive(&self.status)? {
            self.last_status = Some(s);
        }
        Ok(())
    }

    /// Realtime: drains every subscriber, keeping the latest message of each.
    pub fn latest(&mut self) -> Result<Latest, IpcError> {
        let mut l = Latest::default();
        while let Some(s) = receive(&self.js)? {
            l.state = Some(s);
        }
        while let Some(s) = receive(&self.feat)? {
            l.features = Some(s);
        }
        while let Some(s) = receive(&self.status)? {
            l.status = Some(s);
        }
        Ok(l)
    }

    /// Lockstep: the next complete tick not answered yet, or `None` after `timeout`.
    pub fn wait_tick(&mut self, timeout: Duration) -> Result<Option<TickData>, IpcError> {
        let start = Instant::now();
        loop {
            // take pending events first, so an event that arrives after the check below wakes us
            let _ = self.listen.try_wait(|_| {});
            while let Some(js) = receive(&self.js)? {
                let received_ns = monotonic_ns();
                let tick = js.header.tick;
                let restart = tick == 0 && self.last_answered.is_some_and(|t| t > 0);
                if !(restart || self.last_answered.is_none_or(|t| tick > t)) {
                    self.skipped.duplicates += 1;
                    continue;
                }
                self.drain_side()?;
                let features = self.last_features.filter(|f| f.header.tick == tick);
                let status = self.last_status.filter(|f| f.header.tick == tick);
                let no_features = js.flags & plant_flags::NO_FEATURES != 0;
                let Some(status) = status.filter(|_| features.is_some() || no_features) else {
                    // joined between the plant's sends: wait for the repeat of this tick
                    self.skipped.incomplete += 1;
                    continue;
                };
                if restart {
                    self.skipped.restarts += 1;
                    self.last_answered = None;
                }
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

    /// Sends a command (its `seq` and `sent_ns` are set here). In lockstep, `notify` wakes the
    /// plant, and the command answers the tick in its header.
    pub fn send(&mut self, mut m: JointCommand, notify: bool) -> Result<(), IpcError> {
        m.header.seq = self.seq;
        m.header.sent_ns = monotonic_ns();
        self.seq += 1;
        self.cmd
            .send_copy(m)
            .map_err(|e| ice("send on", JointCommand::SERVICE, e))?;
        if notify {
            self.notify
                .notify()
                .map_err(|e| ice("notify", service::DAEMON_TICK, e))?;
            self.last_answered = Some(m.header.tick);
        }
        Ok(())
    }
}
