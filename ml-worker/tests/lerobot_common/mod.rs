//! Shared by the LeRobot tests: LeRobot 0.4.4 itself (the oracle venv of
//! python/crosscheck/setup-lerobot-venv, which this runs) and the folders
//! python/crosscheck/lerobot_act.py makes with it, once per version of the script and Python.
//!
//! Without the project venv the tests fail, unless `VCA_SKIP_PY_ORACLES=1` says to skip the
//! Python oracles on purpose.

#![allow(dead_code)]

use std::hash::{DefaultHasher, Hash, Hasher};
use std::path::{Path, PathBuf};
use std::process::Command;

pub(crate) fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .to_path_buf()
}

/// The oracle script.
pub(crate) fn script() -> PathBuf {
    workspace_root().join("python/crosscheck/lerobot_act.py")
}

/// The LeRobot venv's python, or `None` when skipping was asked for.
pub(crate) fn lerobot_python() -> Option<PathBuf> {
    vca_test_support::oracle_venv_python("setup-lerobot-venv", "the LeRobot oracle")
}

/// The folder `lerobot_act.py <mode> DIR` makes, made once per version of the script and
/// Python (nextest runs each test in its own process, so the folder lives in cargo's target
/// tmpdir, keyed by a hash of both and the mode, and `flock` lets one process make it while
/// the others wait).
pub(crate) fn made_by_lerobot(mode: &str) -> Option<PathBuf> {
    let python = lerobot_python()?;
    let script = script();
    let mut hasher = DefaultHasher::new();
    std::fs::read(&script).unwrap().hash(&mut hasher);
    python.hash(&mut hasher);
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR"))
        .join(format!("lerobot-act-{mode}-{:016x}", hasher.finish()));
    let make = r#"[ -f "$1/done" ] || { rm -rf "$1" && "$2" "$3" "$4" "$1" && touch "$1/done"; }"#;
    let out = Command::new("flock")
        .arg(dir.with_extension("lock"))
        .args(["sh", "-c", make, "sh"])
        .arg(&dir)
        .arg(&python)
        .arg(&script)
        .arg(mode)
        .env("OMP_NUM_THREADS", "2")
        .output()
        .expect("run flock (util-linux)");
    assert!(
        out.status.success(),
        "lerobot_act.py {mode} failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    Some(dir)
}
