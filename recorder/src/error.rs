//! The recorder's errors.

use std::path::{Path, PathBuf};

use vca_protocol::{EncodeError, ValidationError};

/// What can go wrong while recording or reading back an episode.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// A file or directory operation failed.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file or directory.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The MCAP library failed to write or read.
    #[error("{}: MCAP: {source}", path.display())]
    Mcap {
        /// The MCAP file.
        path: PathBuf,
        /// The cause.
        source: mcap::McapError,
    },
    /// A message type this build has no schema for.
    #[error("no schema for message type {0:?}")]
    UnknownType(String),
    /// A mask's run lengths do not decode to its frame.
    #[error("mask does not decode: {0}")]
    Mask(ValidationError),
    /// Stop asked for while no episode is open.
    #[error("no episode is open")]
    NoEpisode,
    /// A derived message (a mask image) failed to encode.
    #[error("derived message does not encode: {0}")]
    Encode(EncodeError),
}

impl RecordError {
    /// Whether writing or creating a file failed (disk full, a file-size limit, an I/O error),
    /// as opposed to a message that cannot be recorded or a misuse.
    pub fn is_storage(&self) -> bool {
        matches!(self, RecordError::Io { .. } | RecordError::Mcap { .. })
    }

    /// The file or folder of a storage error (empty for the others).
    pub fn path(&self) -> &Path {
        match self {
            RecordError::Io { path, .. } | RecordError::Mcap { path, .. } => path,
            _ => Path::new(""),
        }
    }

    pub(crate) fn io(path: &Path, source: std::io::Error) -> RecordError {
        RecordError::Io {
            path: path.to_owned(),
            source,
        }
    }

    pub(crate) fn mcap(path: &Path, source: mcap::McapError) -> RecordError {
        RecordError::Mcap {
            path: path.to_owned(),
            source,
        }
    }
}
