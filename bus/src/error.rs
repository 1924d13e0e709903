//! Errors of the bus layer.

use std::path::PathBuf;

use vca_protocol::{DecodeError, EncodeError};

/// A config file that cannot be used. Every variant names the file; `Invalid` names the field.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file cannot be read.
    #[error("cannot read config {}: {source}", path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The file is not valid TOML or misses a required key (the message has line and column).
    #[error("config {file}: {message}")]
    Parse {
        /// The file.
        file: String,
        /// The TOML parser's message.
        message: String,
    },
    /// A field has a value that cannot work.
    #[error("config {file}: field `{field}`: {message}")]
    Invalid {
        /// The file.
        file: String,
        /// Dotted path of the field, e.g. `zenoh.connect`.
        field: &'static str,
        /// What is wrong.
        message: String,
    },
}

/// An operation on the bus that failed.
#[derive(Debug, thiserror::Error)]
pub enum BusError {
    /// The configuration is unusable.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// zenoh refused (opening the session, declaring a publisher, sending).
    #[error("zenoh: {0}")]
    Zenoh(#[source] Box<dyn std::error::Error + Send + Sync>),
    /// A message this process tried to send is invalid; nothing was sent.
    #[error(transparent)]
    Encode(#[from] EncodeError),
    /// A received message was rejected (and counted); the subscriber stays usable.
    #[error("rejected message on {key}: {error}")]
    Rejected {
        /// Key expression it arrived on.
        key: String,
        /// Why it was rejected.
        error: DecodeError,
    },
    /// A camera or robot name that cannot be part of a key expression.
    #[error(transparent)]
    InvalidName(#[from] vca_protocol::InvalidName),
    /// The subscriber's session was closed.
    #[error("the subscription is closed")]
    Closed,
}

impl BusError {
    pub(crate) fn zenoh(e: zenoh::Error) -> BusError {
        BusError::Zenoh(e)
    }
}
