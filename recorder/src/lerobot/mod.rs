//! # LeRobot v3 interchange: export episodes to a LeRobot dataset, import one back
//!
//! LeRobot 0.4.4's on-disk format (`codebase_version` `v3.0`), as this module writes it:
//!
//! ```text
//! meta/info.json                          version, fps, features (dtype, shape, names), paths
//! meta/stats.json                         min, max, mean, std, count per feature
//! meta/tasks.parquet                      task_index, the task string as the pandas index
//! meta/episodes/chunk-000/file-000.parquet  one row per episode: episode_index, tasks, length,
//!                                         data/chunk_index, data/file_index,
//!                                         dataset_from_index, dataset_to_index, and per
//!                                         video feature videos/<key>/{chunk_index,
//!                                         file_index, from_timestamp, to_timestamp}
//! data/chunk-XXX/file-XXX.parquet         one row per frame (below); a file holds whole
//!                                         episodes and is closed past data_files_size_in_mb
//! videos/<key>/chunk-XXX/file-XXX.mp4     a camera's frames, whole episodes one after
//!                                         another (video features only)
//! ```
//!
//! A frame (one policy timestep of a [`crate::dataset::Dataset`] sample) has:
//! `observation.state` (the `Proprio` state, float32), `action` (the commanded `Action` of
//! that tick, float32), `observation.images.<camera>` (RGB), `observation.mask.<view>`
//! (the mask of one class as a grey PNG image feature, 0 background and 255 object), and
//! LeRobot's `timestamp` (`frame_index / fps`, s), `frame_index`, `episode_index`, `index` and
//! `task_index`. Cameras are video features by default ([`ImageStorage`]: mp4 files as LeRobot
//! writes them, [`video`], through FFmpeg with the `video` feature, `mp4`) or PNG image
//! features in the parquet files (lossless, so a round trip is bit-exact). Masks are always
//! PNG: a mask must come back exactly.
//!
//! - [`export()`]: a folder of MCAP episodes to a LeRobot dataset;
//! - [`import()`]: a LeRobot v3 dataset (images stored as image features) to MCAP episodes the
//!   dataset reader and the trainer read;
//! - [`info`]: `meta/info.json`, checked field by field; [`table`]: the parquet tables;
//!   [`image`]: PNG and JPEG frames; [`stats`]: `meta/stats.json`.

pub mod error;
pub mod export;
pub mod image;
pub mod import;
pub mod info;
#[cfg(feature = "video")]
pub mod mp4;
pub mod stats;
pub mod table;
pub mod video;

pub use error::LeRobotError;
pub use export::{ExportOptions, ExportSummary, ImageStorage, export};
pub use import::{ImportOptions, ImportSummary, import};
pub use info::{Dtype, Feature, Info};
pub use video::{VideoCodec, VideoOptions};

/// The format version written and accepted.
pub const CODEBASE_VERSION: &str = "v3.0";
/// `meta/info.json`.
pub const INFO_PATH: &str = "meta/info.json";
/// `meta/stats.json`.
pub const STATS_PATH: &str = "meta/stats.json";
/// `meta/tasks.parquet`.
pub const TASKS_PATH: &str = "meta/tasks.parquet";
/// The folder of the episodes tables.
pub const EPISODES_DIR: &str = "meta/episodes";
/// The folder of the data tables.
pub const DATA_DIR: &str = "data";
/// Template of a data file (LeRobot's `DEFAULT_DATA_PATH`).
pub const DEFAULT_DATA_PATH: &str = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet";
/// Template of an episodes file (LeRobot's `DEFAULT_EPISODES_PATH`).
pub const DEFAULT_EPISODES_PATH: &str =
    "meta/episodes/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet";
/// Template of a video file (LeRobot's `DEFAULT_VIDEO_PATH`).
pub const DEFAULT_VIDEO_PATH: &str =
    "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4";
/// A video file is closed once it passes this many MB (LeRobot's default).
pub const DEFAULT_VIDEO_FILE_SIZE_IN_MB: u64 = 200;
/// Files per chunk folder (LeRobot's `DEFAULT_CHUNK_SIZE`).
pub const DEFAULT_CHUNKS_SIZE: u64 = 1000;
/// A data file is closed once it passes this many MB (LeRobot's default).
pub const DEFAULT_DATA_FILE_SIZE_IN_MB: u64 = 100;

/// The state feature.
pub const STATE: &str = "observation.state";
/// The action feature.
pub const ACTION: &str = "action";
/// Prefix of the camera image features (`observation.images.head`).
pub const IMAGES_PREFIX: &str = "observation.images.";
/// Prefix of the mask image features (`observation.mask.head`).
pub const MASK_PREFIX: &str = "observation.mask.";
