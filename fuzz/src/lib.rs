//! Shared parts of the VCA-rs fuzz targets: the robot config the rt-core targets run against,
//! and the chunk-stream harness of `chunk_executor` (decoding fuzz input into chunks and servo
//! ticks, and the limit checks on every command).
//!
//! Everything panics on a violated invariant: that is how libFuzzer learns of a bug.

pub mod executor;

use std::path::PathBuf;
use std::sync::OnceLock;

use vca_robot::config::RobotConfig;

/// The repository's `config/` folder.
pub fn config_dir() -> PathBuf {
    PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../config"))
}

/// `config/sim.toml` (the simulated pair: 14 axes, the demo's limits), loaded once.
pub fn sim_config() -> &'static RobotConfig {
    static CFG: OnceLock<RobotConfig> = OnceLock::new();
    CFG.get_or_init(|| {
        RobotConfig::load(&config_dir().join("sim.toml")).expect("config/sim.toml loads")
    })
}
