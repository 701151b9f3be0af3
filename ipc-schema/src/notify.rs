//! systemd's notify protocol (`sd_notify(3)`) for both vservo processes: READY, STATUS, WATCHDOG
//! and STOPPING, sent only when `NOTIFY_SOCKET` is set (a `Type=notify` unit). Process plumbing
//! shared by the daemon and the plant, not a message of the schema.

pub use sd_notify::NotifyState;

/// The notify state of one process.
#[derive(Debug)]
pub struct SdNotify {
    enabled: bool,
    watchdog_ns: Option<u64>,
    last_watchdog: u64,
    last_status: u64,
    warned: bool,
}

impl SdNotify {
    /// Reads `NOTIFY_SOCKET`, and `WATCHDOG_USEC` / `WATCHDOG_PID` as `sd_watchdog_enabled(3)`
    /// does (a `WATCHDOG_PID` that is not ours disables the watchdog).
    pub fn from_env() -> SdNotify {
        let enabled = std::env::var_os("NOTIFY_SOCKET").is_some();
        let usec = std::env::var("WATCHDOG_USEC")
            .ok()
            .and_then(|s| s.parse::<u64>().ok())
            .filter(|&u| u > 0);
        let pid_ok = std::env::var("WATCHDOG_PID")
            .ok()
            .is_none_or(|p| p.parse::<u32>().ok() == Some(std::process::id()));
        SdNotify {
            enabled,
            watchdog_ns: usec.filter(|_| enabled && pid_ok).map(|u| u * 1000),
            last_watchdog: 0,
            last_status: 0,
            warned: false,
        }
    }

    /// True when a service manager listens.
    pub fn enabled(&self) -> bool {
        self.enabled
    }

    /// Sends states; a failure is reported once on stderr, never fatal.
    pub fn send(&mut self, states: &[NotifyState]) {
        if !self.enabled {
            return;
        }
        if let Err(e) = sd_notify::notify(false, states) {
            if !self.warned {
                eprintln!("warning: sd_notify failed: {e}");
                self.warned = true;
            }
        }
    }

    /// Called every loop turn with CLOCK_MONOTONIC (ns): WATCHDOG at half the watchdog interval,
    /// STATUS (built only when due) once a second.
    pub fn tick(&mut self, now_ns: u64, status: impl FnOnce() -> String) {
        if !self.enabled {
            return;
        }
        if let Some(wd) = self.watchdog_ns {
            if now_ns >= self.last_watchdog + wd / 2 {
                self.send(&[NotifyState::Watchdog]);
                self.last_watchdog = now_ns;
            }
        }
        if now_ns >= self.last_status + 1_000_000_000 {
            let s = status();
            self.send(&[NotifyState::Status(&s)]);
            self.last_status = now_ns;
        }
    }
}
