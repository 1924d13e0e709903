//! # vca-recorder: episodes as MCAP files
//!
//! `vca-record` subscribes every topic of a robot (`vca/{robot}/**`) and writes one MCAP file per
//! episode, started, stopped and discarded by `OperatorCommand`s. Files open in Foxglove
//! (`ros2msg` schemas, `cdr` messages, masks also as mono8 images) and are read by the trainer
//! and by the Python `mcap` + `mcap-ros2-support` packages (the CI cross-check).
//!
//! - [`writer`]: the file layout ([`EpisodeWriter`]), chunking and crash safety;
//! - [`session`]: the state machine ([`Recorder`]), file names, the episode and idle metadata;
//! - [`mod@recover`]: reading a file cut short by a crash, up to its last complete chunk;
//! - [`dataset`]: the training dataset over a folder of episodes ([`dataset::Dataset`]);
//! - [`lerobot`]: LeRobot v3 datasets exported from and imported into episodes (`vca-dataset`).

pub mod dataset;
pub mod error;
pub mod lerobot;
pub mod recover;
pub mod session;
pub mod writer;

pub use error::RecordError;
pub use recover::{Recovered, RecoveredMessage, recover};
pub use session::{Event, Recorder, RecorderConfig};
pub use writer::{EpisodeWriter, WriterOptions};

/// SHA-256 of `bytes`, lowercase hex (the config hash of the episode metadata).
pub fn sha256_hex(bytes: &[u8]) -> String {
    use sha2::Digest;
    sha2::Sha256::digest(bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

/// Now, in ns since the epoch.
pub fn now_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| u64::try_from(d.as_nanos()).unwrap_or(u64::MAX))
        .unwrap_or(0)
}
