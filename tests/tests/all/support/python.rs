//! The Python of the client tests (`clients/python`): `$VSERVO_PYTHON`, which `.ci/run` exports
//! (the venv `clients/python/venv.sh target/venv` makes), else `<workspace>/target/venv/bin/python`.
//! Without either, a test fails under CI (`CI=true`) and is skipped, saying why, elsewhere.

use super::tools::root;
use std::path::PathBuf;

/// A client script: `clients/python/<name>`.
pub fn script(name: &str) -> PathBuf {
    root().join("clients/python").join(name)
}

/// The venv's Python for `test`, or `None` (skip) outside CI when there is none.
pub fn python(test: &str) -> Option<PathBuf> {
    if let Some(p) = std::env::var_os("VSERVO_PYTHON") {
        let p = PathBuf::from(p);
        assert!(p.is_file(), "VSERVO_PYTHON={} is not a file", p.display());
        return Some(p);
    }
    let venv = root().join("target/venv/bin/python");
    if venv.is_file() {
        return Some(venv);
    }
    let why = "no Python venv: VSERVO_PYTHON is unset and target/venv/bin/python is missing \
               (make it with clients/python/venv.sh target/venv, as .ci/run does)";
    assert!(
        std::env::var("CI").map_or(true, |v| v != "true"),
        "{test}: {why}; CI=true requires it"
    );
    eprintln!("{test}: skipped: {why}");
    None
}
