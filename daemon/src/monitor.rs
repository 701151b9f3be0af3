//! The hang monitor: a stuck loop thread cannot see its own overrun, so another thread watches it.
//!
//! The loop marks the stage it is in on a [`Heartbeat`] (two atomic stores per stage, no lock):
//! a compute stage ([`Stage::Input`], [`Stage::Control`], ...) or [`Stage::Waiting`] (the
//! ticker's sleep, a lockstep wait for the plant's tick). The monitor thread, at normal
//! priority, polls it; when one compute stage has run longer than `[control] hang_timeout_ms` it
//! calls its handler once (the daemon's sends Hold, logs the stage and exits with
//! [`HANG_EXIT_CODE`]). Waiting for input never counts, however long: a stale plant is the
//! controller's fault to report, not a hang.
//!
//! Owns: the stage vocabulary, the overdue rule and the watching thread. Must not: touch the
//! loop's state (it only reads the heartbeat) or run at realtime priority.

use ipc_schema::clock::monotonic_ns;
use std::sync::atomic::{AtomicBool, AtomicU32, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;

/// Exit code of a process the monitor ended.
pub const HANG_EXIT_CODE: i32 = 3;

/// Where the loop thread is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
#[repr(u32)]
pub enum Stage {
    /// Sleeping to the next deadline, or waiting for the plant's tick (never overdue).
    Waiting = 0,
    /// Reading the plant's messages.
    Input = 1,
    /// Serving the control service (a reference load validates it here).
    Control = 2,
    /// Re-reading the scenario and the reference (SIGHUP).
    Reload = 3,
    /// Starting a run (the controller, the log).
    Start = 4,
    /// One control cycle: the law, the guard, the record.
    Cycle = 5,
    /// Publishing a hold or the status.
    Publish = 6,
}

impl Stage {
    const ALL: [Stage; 7] = [
        Stage::Waiting,
        Stage::Input,
        Stage::Control,
        Stage::Reload,
        Stage::Start,
        Stage::Cycle,
        Stage::Publish,
    ];

    fn from_u32(v: u32) -> Stage {
        Stage::ALL
            .get(v as usize)
            .copied()
            .unwrap_or(Stage::Waiting)
    }

    /// The stage's name in logs and statistics.
    pub fn name(self) -> &'static str {
        match self {
            Stage::Waiting => "waiting",
            Stage::Input => "input",
            Stage::Control => "control",
            Stage::Reload => "reload",
            Stage::Start => "start",
            Stage::Cycle => "cycle",
            Stage::Publish => "publish",
        }
    }
}

/// The loop thread's stage and since when (CLOCK_MONOTONIC ns), plus the longest time measured
/// in each stage and what a hold needs (the latest command sequence number and plant tick).
#[derive(Debug, Default)]
pub struct Heartbeat {
    stage: AtomicU32,
    since_ns: AtomicU64,
    longest_ns: [AtomicU64; Stage::ALL.len()],
    seq: AtomicU64,
    tick: AtomicU64,
}

impl Heartbeat {
    /// Enters `stage` now; the stage left is counted in [`Heartbeat::longest_ns`].
    pub fn enter(&self, stage: Stage) {
        let now = monotonic_ns();
        let prev = Stage::from_u32(self.stage.load(Ordering::Relaxed));
        let ran = now.saturating_sub(self.since_ns.load(Ordering::Relaxed));
        self.longest_ns[prev as usize].fetch_max(ran, Ordering::Relaxed);
        // `since` before `stage`: the monitor never pairs a new stage with an old start
        self.since_ns.store(now, Ordering::Release);
        self.stage.store(stage as u32, Ordering::Release);
    }

    /// Records the latest command's sequence number and plant tick (for the monitor's hold).
    pub fn note_command(&self, seq: u64, tick: u64) {
        self.seq.store(seq, Ordering::Relaxed);
        self.tick.store(tick, Ordering::Relaxed);
    }

    /// The latest command's `(seq, tick)`.
    pub fn last_command(&self) -> (u64, u64) {
        (
            self.seq.load(Ordering::Relaxed),
            self.tick.load(Ordering::Relaxed),
        )
    }

    /// The compute stage that has run longer than `timeout_ns` at `now_ns`, with how long.
    pub fn overdue(&self, now_ns: u64, timeout_ns: u64) -> Option<(Stage, u64)> {
        let stage = Stage::from_u32(self.stage.load(Ordering::Acquire));
        let ran = now_ns.saturating_sub(self.since_ns.load(Ordering::Acquire));
        (stage != Stage::Waiting && ran > timeout_ns).then_some((stage, ran))
    }

    /// The longest time measured in each compute stage (ms), for the exit statistics.
    pub fn longest_ms(&self) -> std::collections::BTreeMap<&'static str, f64> {
        Stage::ALL[1..]
            .iter()
            .map(|s| {
                let ns = self.longest_ns[*s as usize].load(Ordering::Relaxed);
                (s.name(), ns as f64 * 1e-6)
            })
            .collect()
    }
}

/// Starts the monitor thread. `prepare` runs first in that thread (open what the handler needs,
/// such as a hold publisher: iceoryx2 ports stay in the thread that made them) and returns the
/// handler, called once with the overdue stage and its run time (ns). `stop` ends the thread.
pub fn spawn<P, H>(
    heartbeat: Arc<Heartbeat>,
    timeout: Duration,
    stop: Arc<AtomicBool>,
    prepare: P,
) -> std::io::Result<std::thread::JoinHandle<()>>
where
    P: FnOnce() -> H + Send + 'static,
    H: FnOnce(Stage, u64),
{
    let timeout_ns = timeout.as_nanos().min(u128::from(u64::MAX)) as u64;
    // a tenth of the timeout, between 1 and 50 ms: a hang is seen within 10 % of the timeout
    let poll = (timeout / 10).clamp(Duration::from_millis(1), Duration::from_millis(50));
    std::thread::Builder::new()
        .name("hang-monitor".into())
        .spawn(move || {
            let handler = prepare();
            while !stop.load(Ordering::Relaxed) {
                std::thread::sleep(poll);
                if let Some((stage, ran)) = heartbeat.overdue(monotonic_ns(), timeout_ns) {
                    handler(stage, ran);
                    return;
                }
            }
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_a_compute_stage_past_the_timeout_is_overdue() {
        let hb = Heartbeat::default();
        hb.enter(Stage::Waiting);
        let t0 = monotonic_ns();
        assert_eq!(hb.overdue(t0 + 10_000_000_000, 1_000_000), None, "waiting");
        hb.enter(Stage::Cycle);
        let t1 = monotonic_ns();
        assert_eq!(hb.overdue(t1, 1_000_000_000), None);
        let (stage, ran) = hb
            .overdue(t1 + 2_000_000_000, 1_000_000_000)
            .expect("overdue");
        assert_eq!(stage, Stage::Cycle);
        assert!(ran >= 2_000_000_000);
        hb.enter(Stage::Waiting);
        assert_eq!(hb.overdue(t1 + 2_000_000_000, 1_000_000_000), None);
        assert!(hb.longest_ms()["cycle"] >= 0.0);
    }

    #[test]
    fn the_monitor_calls_its_handler_once_for_a_stuck_stage() {
        let hb = Arc::new(Heartbeat::default());
        hb.enter(Stage::Start);
        let (tx, rx) = std::sync::mpsc::channel();
        let stop = Arc::new(AtomicBool::new(false));
        let h = spawn(hb, Duration::from_millis(20), stop, move || {
            move |stage, ran| {
                let _ = tx.send((stage, ran));
            }
        })
        .unwrap();
        let (stage, ran) = rx.recv().expect("the handler ran");
        assert_eq!(stage, Stage::Start);
        assert!(ran > 20_000_000);
        h.join().unwrap();
    }
}
