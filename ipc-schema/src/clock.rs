//! CLOCK_MONOTONIC: the run clock of realtime mode (see [`crate::Header`]).
//!
//! `iceoryx2::Node::wait` sleeps a *relative* time (2000 x 1 ms took 2.37 s here, NOTES.md), so a
//! periodic loop sleeps to absolute deadlines with [`sleep_until_ns`] instead.

/// CLOCK_MONOTONIC now (ns).
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: ts is a valid timespec; CLOCK_MONOTONIC always exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    (ts.tv_sec as u64) * 1_000_000_000 + ts.tv_nsec as u64
}

/// Sleeps until CLOCK_MONOTONIC reaches `deadline_ns` (`clock_nanosleep` with `TIMER_ABSTIME`),
/// resuming after signals. Returns at once for a deadline in the past.
pub fn sleep_until_ns(deadline_ns: u64) {
    let ts = libc::timespec {
        tv_sec: (deadline_ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (deadline_ns % 1_000_000_000) as libc::c_long,
    };
    loop {
        // SAFETY: ts is valid; a null remainder is allowed with TIMER_ABSTIME.
        let rc = unsafe {
            libc::clock_nanosleep(
                libc::CLOCK_MONOTONIC,
                libc::TIMER_ABSTIME,
                &ts,
                std::ptr::null_mut(),
            )
        };
        if rc != libc::EINTR {
            return;
        }
    }
}

/// Sleeps until `deadline_ns` or until `stop` turns true, checking it at least every
/// `slice_ns` (for loops that must react to a signal flag while they wait).
pub fn sleep_until_or(deadline_ns: u64, slice_ns: u64, stop: &std::sync::atomic::AtomicBool) {
    use std::sync::atomic::Ordering;
    loop {
        if stop.load(Ordering::Relaxed) {
            return;
        }
        let now = monotonic_ns();
        if now >= deadline_ns {
            return;
        }
        sleep_until_ns(deadline_ns.min(now + slice_ns.max(1)));
    }
}
