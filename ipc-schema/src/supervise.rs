//! Process plumbing shared by every vservo process that owns something or starts children:
//!
//! - [`FileLock`]: an exclusive `flock(2)` lock on a file, held for as long as the value lives.
//!   The kernel drops it when the process dies, however it dies, so a crash never leaves a stale
//!   lock. [`crate::IpcBuilder::exclusive`] serialises its start check with one, `vservo demo`
//!   holds one in its run folder.
//! - [`die_with_parent`]: a child started with it gets a signal when its parent dies
//!   (`PR_SET_PDEATHSIG`), so a killed supervisor leaves no orphan.

use std::fs::{File, OpenOptions};
use std::io::{self, Write};
use std::os::unix::io::AsRawFd;
use std::path::{Path, PathBuf};
use std::process::Command;

/// An exclusive `flock(2)` lock on a file; released when dropped or when the process dies.
///
/// The lock file itself stays (removing a lock file while others may be opening it would let
/// two holders in); only the lock matters, not the file's existence.
#[derive(Debug)]
pub struct FileLock {
    file: File,
    path: PathBuf,
}

/// Opens (creating if needed) a lock file, read-write when allowed, else read-only: `flock`
/// works on either, and a lock file another user created may not be writable.
fn open_lock_file(path: &Path) -> io::Result<File> {
    match OpenOptions::new().read(true).write(true).open(path) {
        Ok(f) => Ok(f),
        Err(e) if e.kind() == io::ErrorKind::NotFound => OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(path),
        Err(e) if e.kind() == io::ErrorKind::PermissionDenied => File::open(path),
        Err(e) => Err(e),
    }
}

impl FileLock {
    /// Takes the lock if it is free (`LOCK_EX | LOCK_NB`, retried on EINTR).
    fn take(path: &Path) -> io::Result<Option<FileLock>> {
        let file = open_lock_file(path)?;
        loop {
            // SAFETY: flock(2) on a descriptor this function owns.
            if unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) } == 0 {
                return Ok(Some(FileLock {
                    file,
                    path: path.to_path_buf(),
                }));
            }
            let e = io::Error::last_os_error();
            match e.raw_os_error() {
                Some(libc::EINTR) => continue,
                Some(libc::EWOULDBLOCK) => return Ok(None),
                _ => return Err(e),
            }
        }
    }

    /// Takes the lock on `path` (created if missing), waiting at most `timeout` while another
    /// process holds it (polled every 5 ms); `Ok(None)` when it was still held then. A holder
    /// that is stuck never blocks the caller for longer.
    pub fn wait_at_most(path: &Path, timeout: std::time::Duration) -> io::Result<Option<FileLock>> {
        let until = std::time::Instant::now() + timeout;
        loop {
            if let Some(l) = FileLock::take(path)? {
                return Ok(Some(l));
            }
            if std::time::Instant::now() >= until {
                return Ok(None);
            }
            std::thread::sleep(std::time::Duration::from_millis(5));
        }
    }

    /// Takes the lock on `path` (created if missing) if it is free; `Ok(None)` when another
    /// process (or another open of the file in this one) holds it.
    pub fn try_take(path: &Path) -> io::Result<Option<FileLock>> {
        FileLock::take(path)
    }

    /// Replaces the lock file's text with `note` (who holds it), for [`read_note`].
    pub fn write_note(&self, note: &str) -> io::Result<()> {
        let mut f = &self.file;
        self.file.set_len(0)?;
        std::io::Seek::seek(&mut f, io::SeekFrom::Start(0))?;
        f.write_all(note.as_bytes())?;
        f.flush()
    }

    /// The lock file.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

/// The note a lock's holder wrote with [`FileLock::write_note`] (trimmed; empty when none or
/// unreadable).
pub fn read_note(path: &Path) -> String {
    std::fs::read_to_string(path)
        .map(|s| s.trim().to_string())
        .unwrap_or_default()
}

/// Makes the child `cmd` spawns receive `signal` when its parent dies, so it is never orphaned.
///
/// In the child, between `fork` and `exec`: `prctl(PR_SET_PDEATHSIG, signal)`, then a check that
/// the parent is still the one that forked (if it died before the `prctl`, the signal would never
/// come, so the child exits instead of running). Notes (prctl(2)):
/// - "parent" is the *thread* that spawned the child: spawn from a thread that outlives it (the
///   main thread, or the thread that also waits for it);
/// - the setting is cleared when the child execs a set-user-ID or file-capability binary.
pub fn die_with_parent(cmd: &mut Command, signal: i32) -> &mut Command {
    use std::os::unix::process::CommandExt;
    // SAFETY: getpid(2) has no preconditions.
    let parent = unsafe { libc::getpid() };
    // SAFETY: the closure only makes async-signal-safe calls (prctl, getppid) and allocates
    // nothing.
    unsafe {
        cmd.pre_exec(move || {
            #[cfg(target_os = "linux")]
            if libc::prctl(libc::PR_SET_PDEATHSIG, signal as libc::c_ulong, 0, 0, 0) != 0 {
                return Err(io::Error::last_os_error());
            }
            if libc::getppid() != parent {
                // the parent died before the prctl: do not run at all (ESRCH: no allocation
                // between fork and exec)
                return Err(io::Error::from_raw_os_error(libc::ESRCH));
            }
            Ok(())
        })
    }
}
