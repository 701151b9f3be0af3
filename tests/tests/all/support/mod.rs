//! Shared by every end-to-end test: the workspace's binaries, temporary directories, and the
//! helpers of the daemon tests ([`daemon`]: processes, the test reference, the in-process loop),
//! of the tools tests ([`tools`]: running `vservo`, logs written with the daemon's own writer),
//! of the live view's ([`view`]: `vservo view` and a Foxglove WebSocket client) and of the
//! Python client's ([`python`]: the venv's interpreter).

#![allow(dead_code)]

pub mod daemon;
pub mod python;
pub mod tools;
pub mod view;

use std::ffi::OsStr;
use std::ops::Deref;
use std::path::{Path, PathBuf};

/// A built binary of the workspace (the lookup of the tests crate, [`tests::bin`]).
pub fn bin(name: &str) -> PathBuf {
    tests::bin(name)
}

/// A temporary directory, removed when dropped, kept (and named on stderr) if the test fails.
pub struct TmpDir(Option<tempfile::TempDir>);

/// A fresh temporary directory, `<tmp>/vservo-<tag>-<random suffix>`: keep the guard alive as long as
/// anything (a child process, a later read) uses the directory. Mode 755, not tempfile's 700:
/// the access tests run a binary in it as another user.
pub fn tmpdir(tag: &str) -> TmpDir {
    use std::os::unix::fs::PermissionsExt;
    let d = tempfile::Builder::new()
        .prefix(&format!("vservo-{tag}-"))
        .permissions(std::fs::Permissions::from_mode(0o755))
        .tempdir()
        .expect("temp dir");
    TmpDir(Some(d))
}

impl TmpDir {
    pub fn path(&self) -> &Path {
        self.0.as_ref().expect("a live temp dir").path()
    }
}

impl Deref for TmpDir {
    type Target = Path;
    fn deref(&self) -> &Path {
        self.path()
    }
}

impl AsRef<Path> for TmpDir {
    fn as_ref(&self) -> &Path {
        self.path()
    }
}

impl AsRef<OsStr> for TmpDir {
    fn as_ref(&self) -> &OsStr {
        self.path().as_os_str()
    }
}

impl Drop for TmpDir {
    fn drop(&mut self) {
        if let Some(d) = self.0.take() {
            if std::thread::panicking() {
                eprintln!("kept {} of the failed test", d.keep().display());
            }
        }
    }
}
