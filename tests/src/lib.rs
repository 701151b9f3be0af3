//! Shared by the end-to-end tests in `tests/`: where the workspace's binaries are.
//!
//! A separate tests crate gets no `CARGO_BIN_EXE_*` for other packages' binaries, so `.ci/run`
//! builds them first (`cargo build --workspace --bins`) and the tests find them here.

pub mod foxglove_schema;
pub mod fuzz;

use std::path::PathBuf;

/// A built binary of the workspace: `$VSERVO_<NAME>_BIN` if set (e.g. `VSERVO_PLANT_BIN` for
/// `vservo-plant`), else next to the running test's profile directory, else
/// `$CARGO_TARGET_DIR` or `<workspace>/target`, `debug` then `release`.
pub fn bin(name: &str) -> PathBuf {
    let var = format!(
        "VSERVO_{}_BIN",
        name.trim_start_matches("vservo-").to_uppercase()
    );
    if let Ok(p) = std::env::var(var) {
        return PathBuf::from(p);
    }
    let exe = std::env::current_exe().expect("test exe");
    // <target>/<profile>/deps/<test> -> <target>/<profile>
    let profile_dir = exe.parent().and_then(|d| d.parent()).map(PathBuf::from);
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    let target = std::env::var("CARGO_TARGET_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|_| root.join("target"));
    profile_dir
        .into_iter()
        .chain([target.join("debug"), target.join("release")])
        .map(|d| d.join(name))
        .find(|c| c.is_file())
        .unwrap_or_else(|| {
            panic!("{name} is not built: run `cargo build --workspace --bins` first")
        })
}
