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

use std::path::PathBuf;

/// A built binary of the workspace (the lookup of the tests crate, [`tests::bin`]).
pub fn bin(name: &str) -> PathBuf {
    tests::bin(name)
}

/// A fresh temporary directory, `<tmp>/vservo-<tag>-<pid>-<ns>`.
pub fn tmpdir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!(
        "vservo-{tag}-{}-{}",
        std::process::id(),
        ipc_schema::clock::monotonic_ns()
    ));
    std::fs::create_dir_all(&d).expect("temp dir");
    d
}
