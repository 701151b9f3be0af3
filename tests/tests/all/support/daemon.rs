//! Shared by the `daemon_*` end-to-end tests: binaries, processes, temporary directories, the
//! test reference, and the in-process loop the processes are compared with.

#![allow(dead_code)]

pub use super::{bin, tmpdir};

use ipc_schema::Prefix;
use model::Scenario;
use std::path::{Path, PathBuf};
use std::process::{Child, Stdio};
use std::time::{Duration, Instant};

/// A child process, killed (by its pid) when dropped, and SIGKILLed by the kernel if the test
/// process dies first (`ipc_schema::supervise::die_with_parent`): no test leaves an orphan.
pub struct Proc {
    pub child: Child,
    pub log: PathBuf,
    pub name: String,
}

impl Proc {
    pub fn spawn(bin_name: &str, args: &[String], envs: &[(&str, String)], dir: &Path) -> Proc {
        Proc::spawn_with(bin_name, args, envs, dir, Stdio::null(), None)
    }

    /// As [`Proc::spawn`], with stdout piped (`child.stdout`).
    pub fn spawn_piped(bin_name: &str, args: &[String], dir: &Path) -> Proc {
        Proc::spawn_with(bin_name, args, &[], dir, Stdio::piped(), None)
    }

    /// As [`Proc::spawn`], in the working directory `cwd`.
    pub fn spawn_in(bin_name: &str, args: &[String], cwd: &Path, dir: &Path) -> Proc {
        Proc::spawn_with(bin_name, args, &[], dir, Stdio::null(), Some(cwd))
    }

    fn spawn_with(
        bin_name: &str,
        args: &[String],
        envs: &[(&str, String)],
        dir: &Path,
        stdout: Stdio,
        cwd: Option<&Path>,
    ) -> Proc {
        let log = dir.join(format!(
            "{bin_name}-{}.log",
            ipc_schema::clock::monotonic_ns()
        ));
        let err = std::fs::File::create(&log).expect("log file");
        let mut cmd = std::process::Command::new(bin(bin_name));
        cmd.args(args).stdout(stdout).stderr(err);
        ipc_schema::supervise::die_with_parent(&mut cmd, libc::SIGKILL);
        if let Some(d) = cwd {
            cmd.current_dir(d);
        }
        for (k, v) in envs {
            cmd.env(k, v);
        }
        let child = cmd
            .spawn()
            .unwrap_or_else(|e| panic!("spawn {bin_name}: {e}"));
        Proc {
            child,
            log,
            name: bin_name.to_string(),
        }
    }

    /// The plant on `prefix` with extra arguments.
    pub fn plant(prefix: &Prefix, clock: &str, extra: &[&str], dir: &Path) -> Proc {
        let mut a: Vec<String> = vec![
            "--prefix".into(),
            prefix.to_string(),
            "--clock".into(),
            clock.into(),
        ];
        a.extend(extra.iter().map(|s| s.to_string()));
        Proc::spawn("vservo-plant", &a, &[], dir)
    }

    /// `vservo-daemon --prefix P --clock CLOCK EXTRA...`.
    pub fn daemon(prefix: &Prefix, clock: &str, extra: &[String], dir: &Path) -> Proc {
        let mut a: Vec<String> = vec![
            "--prefix".into(),
            prefix.to_string(),
            "--clock".into(),
            clock.into(),
        ];
        a.extend(extra.iter().cloned());
        Proc::spawn("vservo-daemon", &a, &[], dir)
    }

    pub fn log_text(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }

    /// Its pid.
    pub fn pid(&self) -> i32 {
        self.child.id() as i32
    }

    pub fn signal(&self, sig: i32) {
        // SAFETY: kill(2) on our own child's pid.
        unsafe { libc::kill(self.child.id() as i32, sig) };
    }

    pub fn wait_exit(&mut self, timeout: Duration) -> Option<std::process::ExitStatus> {
        let start = Instant::now();
        while start.elapsed() < timeout {
            if let Some(s) = self.child.try_wait().expect("try_wait") {
                return Some(s);
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        None
    }

    /// Waits for the exit or panics with the log.
    pub fn expect_exit(&mut self, timeout: Duration) -> std::process::ExitStatus {
        match self.wait_exit(timeout) {
            Some(s) => s,
            None => panic!(
                "{} did not exit in {timeout:?}; log:\n{}",
                self.name,
                self.log_text()
            ),
        }
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        if self.child.try_wait().ok().flatten().is_none() {
            self.signal(libc::SIGKILL);
            let _ = self.child.wait();
        }
    }
}

/// thesis-visibility with the goal on the elbow branch of q_init (the test reference's goal).
pub fn scenario() -> Scenario {
    let mut sc = Scenario::resolve("thesis-visibility").expect("scenario");
    harness::goal_on_start_branch(&mut sc);
    sc
}

/// Writes the test reference (`harness::joint_line_reference`) into `dir`.
pub fn write_reference(sc: &Scenario, dir: &Path) -> (PathBuf, model::Reference) {
    let r = harness::joint_line_reference(sc, 0.0).expect("reference");
    let p = dir.join("reference.json");
    std::fs::write(&p, r.to_json()).expect("write reference");
    // what the daemon will read
    let back = model::Reference::from_json(&std::fs::read_to_string(&p).unwrap()).unwrap();
    (p, back)
}

/// The only `.mcap` files in `dir`, sorted.
pub fn mcap_files(dir: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .map(|rd| {
            rd.filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| p.extension().is_some_and(|x| x == "mcap"))
                .collect()
        })
        .unwrap_or_default();
    v.sort();
    v
}

/// Whether process `pid` exists and is not a zombie (a dead child of a parent that has not
/// reaped it, e.g. of PID 1 in a container, counts as gone).
pub fn pid_alive(pid: i32) -> bool {
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        // "pid (comm) S ...": the state follows the last ')'
        Ok(stat) => stat
            .rsplit_once(')')
            .and_then(|(_, rest)| rest.trim_start().chars().next())
            .is_some_and(|state| state != 'Z' && state != 'X'),
        Err(_) => false,
    }
}

/// Waits until `f` is true (panics after `timeout`).
pub fn wait_until(timeout: Duration, what: &str, mut f: impl FnMut() -> bool) {
    let start = Instant::now();
    while !f() {
        assert!(start.elapsed() < timeout, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// The daemon flags of one run that starts at once and ends the process: the reference, the
/// settle time (s) and the log directory.
pub fn one_run(reference: &Path, settle_s: &str, logs: &Path) -> Vec<String> {
    [
        "--reference",
        &reference.display().to_string(),
        "--start",
        "--exit-after-run",
        "--settle-s",
        settle_s,
        "--log-dir",
        &logs.display().to_string(),
    ]
    .iter()
    .map(|s| s.to_string())
    .collect()
}
