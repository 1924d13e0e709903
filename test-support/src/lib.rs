//! Helpers the VCA-rs test suites share. No dependencies, so any crate can take it as a
//! dev-dependency.

use std::path::{Path, PathBuf};

/// The workspace root (the folder of the root `Cargo.toml`).
pub fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("test-support sits in the workspace root")
        .to_path_buf()
}

/// The Python that runs an oracle check (`what`, for messages): `VCA_PYTHON`, else the project
/// venv (`.venv/bin/python`, made by `scripts/setup-python`). `None` when `VCA_SKIP_PY_ORACLES=1`
/// asks to skip the Python oracles on purpose (e.g. on an arm controller without Python).
///
/// # Panics
/// When neither exists and skipping was not asked for: a missing oracle is a failure, not a pass.
pub fn oracle_python(what: &str) -> Option<PathBuf> {
    if std::env::var_os("VCA_SKIP_PY_ORACLES").is_some_and(|v| v == "1") {
        eprintln!("VCA_SKIP_PY_ORACLES=1: skipping {what}");
        return None;
    }
    let python = std::env::var_os("VCA_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| workspace_root().join(".venv/bin/python"));
    assert!(
        python.exists(),
        "no Python for {what} at {}: run scripts/setup-python, set VCA_PYTHON, or set \
         VCA_SKIP_PY_ORACLES=1 to skip it deliberately",
        python.display()
    );
    Some(python)
}

/// A script of `python/crosscheck/`.
pub fn crosscheck_script(name: &str) -> PathBuf {
    workspace_root().join("python/crosscheck").join(name)
}
