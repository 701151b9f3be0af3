//! Realtime plumbing: SCHED_FIFO, mlockall and CPU affinity when permitted, per-cycle timing
//! statistics, and the bare-loop measurement that shows the machine's own lateness.

use ipc_schema::clock::{monotonic_ns, sleep_until_ns};
use serde::{Deserialize, Serialize};

/// What [`setup`] managed to do; each failure is a warning, never fatal.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RtReport {
    pub mlockall: Result<(), RtError>,
    pub sched_fifo: Result<(), RtError>,
    pub affinity: Result<(), RtError>,
}

/// Why one realtime setting is not in effect.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum RtError {
    /// The caller did not ask for it.
    #[error("not asked")]
    NotAsked,
    /// The system call failed with `errno` (e.g. `EPERM` without the capability).
    #[error("{}", std::io::Error::from_raw_os_error(*.errno))]
    Os { errno: i32 },
}

/// The error of the system call just made.
fn last_os_error() -> RtError {
    RtError::Os {
        errno: std::io::Error::last_os_error()
            .raw_os_error()
            .unwrap_or_default(),
    }
}

/// Locks memory, switches the calling thread to SCHED_FIFO at `priority` (if `Some`; threads it
/// starts afterwards do not inherit it) and pins it to `cpu` (if `Some`). Call it from the loop
/// thread.
pub fn setup(priority: Option<i32>, cpu: Option<usize>, lock_memory: bool) -> RtReport {
    let mut r = RtReport {
        mlockall: Err(RtError::NotAsked),
        sched_fifo: Err(RtError::NotAsked),
        affinity: Err(RtError::NotAsked),
    };
    if lock_memory {
        // SAFETY: plain syscall.
        let rc = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) };
        r.mlockall = if rc == 0 {
            Ok(())
        } else {
            Err(last_os_error())
        };
    }
    if let Some(p) = priority {
        let param = libc::sched_param { sched_priority: p };
        // SAFETY: valid param; 0 = the calling thread. SCHED_RESET_ON_FORK: threads it starts
        // later (the log writer) run at normal priority; only the loop thread is realtime.
        let rc = unsafe {
            libc::sched_setscheduler(0, libc::SCHED_FIFO | libc::SCHED_RESET_ON_FORK, &param)
        };
        r.sched_fifo = if rc == 0 {
            Ok(())
        } else {
            Err(last_os_error())
        };
    }
    if let Some(c) = cpu {
        // SAFETY: cpu_set_t is plain data; CPU_SET on a valid index.
        let rc = unsafe {
            let mut set: libc::cpu_set_t = std::mem::zeroed();
            libc::CPU_SET(c, &mut set);
            libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set)
        };
        r.affinity = if rc == 0 {
            Ok(())
        } else {
            Err(last_os_error())
        };
    }
    r
}

/// A histogram of durations in 1 us bins up to 100 ms (and one overflow bin), for percentiles
/// without allocation in the loop.
#[derive(Debug, Clone)]
pub struct Histogram {
    bins: Vec<u64>,
    count: u64,
    max_ns: u64,
    sum_ns: u128,
}

const BINS: usize = 100_000;

impl Default for Histogram {
    fn default() -> Self {
        Histogram {
            bins: vec![0; BINS + 1],
            count: 0,
            max_ns: 0,
            sum_ns: 0,
        }
    }
}

impl Histogram {
    /// Adds one duration (ns; negative values count as 0).
    pub fn add(&mut self, ns: i64) {
        let ns = ns.max(0) as u64;
        let b = ((ns / 1000) as usize).min(BINS);
        self.bins[b] += 1;
        self.count += 1;
        self.max_ns = self.max_ns.max(ns);
        self.sum_ns += u128::from(ns);
    }

    /// Number of samples.
    pub fn count(&self) -> u64 {
        self.count
    }

    /// The `p`-quantile (0..=1) in ns (resolution 1 us; the overflow bin reports the max).
    pub fn quantile_ns(&self, p: f64) -> u64 {
        if self.count == 0 {
            return 0;
        }
        let target = ((p * self.count as f64).ceil() as u64).clamp(1, self.count);
        let mut acc = 0;
        for (i, &n) in self.bins.iter().enumerate() {
            acc += n;
            if acc >= target {
                return if i == BINS {
                    self.max_ns
                } else {
                    (i as u64 * 1000 + 500).min(self.max_ns)
                };
            }
        }
        self.max_ns
    }

    /// Samples above `ns`.
    pub fn above_ns(&self, ns: u64) -> u64 {
        let b = ((ns / 1000) as usize).min(BINS);
        self.bins[b + 1..].iter().sum::<u64>()
    }

    /// A summary.
    pub fn summary(&self) -> Quantiles {
        Quantiles {
            count: self.count,
            mean_us: if self.count > 0 {
                self.sum_ns as f64 / self.count as f64 / 1e3
            } else {
                0.0
            },
            p50_us: self.quantile_ns(0.5) as f64 / 1e3,
            p99_us: self.quantile_ns(0.99) as f64 / 1e3,
            p999_us: self.quantile_ns(0.999) as f64 / 1e3,
            max_us: self.max_ns as f64 / 1e3,
        }
    }
}

/// Percentiles of a histogram (us).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Quantiles {
    pub count: u64,
    pub mean_us: f64,
    pub p50_us: f64,
    pub p99_us: f64,
    pub p999_us: f64,
    pub max_us: f64,
}

/// Timing of a periodic loop.
#[derive(Debug, Clone, Default)]
pub struct LoopStats {
    /// Wake-up minus the deadline.
    pub lateness: Histogram,
    /// |period - nominal| (jitter).
    pub jitter: Histogram,
    /// Work per cycle.
    pub compute: Histogram,
    /// Wake-ups later than one period (deadline misses).
    pub misses: u64,
    /// Deadlines skipped (not caught up) after misses.
    pub skipped: u64,
}

/// A JSON-ready summary of [`LoopStats`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LoopSummary {
    pub period_us: f64,
    pub lateness: Quantiles,
    pub jitter: Quantiles,
    pub compute: Quantiles,
    pub misses: u64,
    pub skipped: u64,
    /// Cycles more than 1 ms late.
    pub late_over_1ms: u64,
}

impl LoopStats {
    /// The summary for a loop of `period_ns`.
    pub fn summary(&self, period_ns: u64) -> LoopSummary {
        LoopSummary {
            period_us: period_ns as f64 / 1e3,
            lateness: self.lateness.summary(),
            jitter: self.jitter.summary(),
            compute: self.compute.summary(),
            misses: self.misses,
            skipped: self.skipped,
            late_over_1ms: self.lateness.above_ns(1_000_000),
        }
    }
}

/// An absolute-deadline periodic timer that never bursts: after a late wake-up it skips the
/// deadlines already past instead of running them back to back.
#[derive(Debug, Clone)]
pub struct Ticker {
    pub period_ns: u64,
    next_ns: u64,
    last_wake_ns: Option<u64>,
    pub stats: LoopStats,
}

/// One wake-up of a [`Ticker`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Wake {
    /// CLOCK_MONOTONIC at wake-up (ns).
    pub now_ns: u64,
    /// The deadline it woke for (ns).
    pub deadline_ns: u64,
    /// `now - deadline` (ns).
    pub late_ns: i64,
    /// Since the previous wake-up (ns).
    pub period_ns: u64,
    /// Woke more than one period late.
    pub miss: bool,
}

impl Ticker {
    /// A ticker whose first deadline is one period from now.
    pub fn new(period_ns: u64) -> Ticker {
        Ticker {
            period_ns,
            next_ns: monotonic_ns() + period_ns,
            last_wake_ns: None,
            stats: LoopStats::default(),
        }
    }

    /// Sleeps to the next deadline (`clock_nanosleep`, `TIMER_ABSTIME`).
    pub fn wait(&mut self) -> Wake {
        sleep_until_ns(self.next_ns);
        let now = monotonic_ns();
        let deadline = self.next_ns;
        let late = now as i64 - deadline as i64;
        let period = self.last_wake_ns.map_or(self.period_ns, |w| now - w);
        self.last_wake_ns = Some(now);
        let miss = late > self.period_ns as i64;
        self.stats.lateness.add(late);
        self.stats
            .jitter
            .add((period as i64 - self.period_ns as i64).abs());
        if miss {
            self.stats.misses += 1;
        }
        // next deadline: the first one after now (skip, never catch up)
        self.next_ns += self.period_ns;
        if self.next_ns <= now {
            let behind = (now - self.next_ns) / self.period_ns + 1;
            self.stats.skipped += behind;
            self.next_ns += behind * self.period_ns;
        }
        Wake {
            now_ns: now,
            deadline_ns: deadline,
            late_ns: late,
            period_ns: period,
            miss,
        }
    }

    /// Records the work of the cycle that woke at `wake` (ns).
    pub fn done(&mut self, wake: &Wake) -> u64 {
        let c = monotonic_ns().saturating_sub(wake.now_ns);
        self.stats.compute.add(c as i64);
        c
    }
}

/// The bare loop: the same ticker with no work, for `seconds`; the machine's own lateness.
pub fn bench_loop(rate_hz: f64, seconds: f64) -> LoopSummary {
    let period = (1e9 / rate_hz).round() as u64;
    let mut t = Ticker::new(period);
    let n = (seconds * rate_hz).round() as u64;
    for _ in 0..n {
        let w = t.wait();
        t.done(&w);
    }
    t.stats.summary(period)
}
