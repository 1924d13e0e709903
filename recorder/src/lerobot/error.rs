//! Errors of the LeRobot interchange: each names the file and, where one is at fault, the field.

use std::path::PathBuf;

use crate::dataset::DatasetError;
use crate::error::RecordError;

/// What can go wrong exporting to or importing from a LeRobot v3 dataset.
#[derive(Debug, thiserror::Error)]
pub enum LeRobotError {
    /// A file or folder could not be read or written.
    #[error("{file}: {source}")]
    Io {
        /// The file or folder.
        file: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// A field of a metadata file (`meta/info.json`, a parquet column) is missing, has the wrong
    /// type or a value this reader does not support.
    #[error("{file}: field `{field}`: {message}")]
    Field {
        /// The file.
        file: PathBuf,
        /// The field, as a path (`features.observation.state.shape`, `codebase_version`).
        field: String,
        /// What is wrong with it.
        message: String,
    },
    /// A parquet file could not be written or read.
    #[error("{file}: parquet: {message}")]
    Parquet {
        /// The file.
        file: PathBuf,
        /// The library's complaint.
        message: String,
    },
    /// A stored image (PNG or JPEG) could not be encoded or decoded.
    #[error("{file}: {field} of frame {frame}: {message}")]
    Image {
        /// The parquet file holding the image.
        file: PathBuf,
        /// The image feature.
        field: String,
        /// The frame's global `index`.
        frame: u64,
        /// What went wrong.
        message: String,
    },
    /// A video file could not be written or read (FFmpeg's complaint, or a frame that does not
    /// fit the video).
    #[error("{file}: video: {message}")]
    Video {
        /// The mp4 file.
        file: PathBuf,
        /// What went wrong.
        message: String,
    },
    /// The episodes to export cannot be read or do not fit one dataset.
    #[error(transparent)]
    Dataset(#[from] DatasetError),
    /// An imported episode could not be written.
    #[error(transparent)]
    Record(#[from] RecordError),
    /// Nothing to do (no sample to export, no episode to import), or an inconsistency between
    /// episodes (image sizes, dimensions).
    #[error("{0}")]
    Invalid(String),
}

impl LeRobotError {
    /// An I/O error on `file`.
    pub fn io(file: impl Into<PathBuf>, source: std::io::Error) -> LeRobotError {
        LeRobotError::Io {
            file: file.into(),
            source,
        }
    }

    /// A problem with `field` of `file`.
    pub fn field(
        file: impl Into<PathBuf>,
        field: impl Into<String>,
        message: impl Into<String>,
    ) -> LeRobotError {
        LeRobotError::Field {
            file: file.into(),
            field: field.into(),
            message: message.into(),
        }
    }

    /// A parquet error on `file`.
    pub fn parquet(file: impl Into<PathBuf>, e: impl std::fmt::Display) -> LeRobotError {
        LeRobotError::Parquet {
            file: file.into(),
            message: e.to_string(),
        }
    }
}
