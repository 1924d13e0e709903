//! Typed errors of the codec and of message validation.
//!
//! Every way a buffer from the network can be wrong has its own variant, so that a receiver can
//! count rejections by reason ([`RejectReason`]) instead of parsing strings. Decoding never panics.

use std::fmt;

/// Why a message was rejected, for counters (rt-core's `RejectionCounters`, the worker's health).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum RejectReason {
    /// The bytes are not a valid CDR encoding of the expected type.
    Malformed,
    /// The protocol version tag is missing or names a version this build does not speak.
    UnknownVersion,
    /// A numeric field that must be finite is NaN or infinite.
    NonFinite,
    /// Lengths or dimensions disagree with each other (e.g. `length * dim != actions.len()`).
    WrongDimension,
    /// A value lies outside its documented range.
    OutOfRange,
    /// The message is of another type than the topic carries.
    WrongType,
}

impl RejectReason {
    /// Every reason, in a fixed order (for tables and counters indexed by reason).
    pub const ALL: [RejectReason; 6] = [
        RejectReason::Malformed,
        RejectReason::UnknownVersion,
        RejectReason::NonFinite,
        RejectReason::WrongDimension,
        RejectReason::OutOfRange,
        RejectReason::WrongType,
    ];

    /// Short snake_case name, as used in logs and metric names.
    pub fn as_str(self) -> &'static str {
        match self {
            RejectReason::Malformed => "malformed",
            RejectReason::UnknownVersion => "unknown_version",
            RejectReason::NonFinite => "non_finite",
            RejectReason::WrongDimension => "wrong_dimension",
            RejectReason::OutOfRange => "out_of_range",
            RejectReason::WrongType => "wrong_type",
        }
    }
}

impl fmt::Display for RejectReason {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// A message whose fields are individually well-formed but violate the message's invariants.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ValidationError {
    /// A numeric field that must be finite is NaN or infinite.
    #[error("{field}[{index}] is not finite")]
    NonFinite {
        /// Field path, e.g. `ActionChunk.actions`.
        field: &'static str,
        /// Index inside the field (0 for scalars).
        index: usize,
    },
    /// Two lengths that must agree do not.
    #[error("{field}: expected {expected} elements, got {got}")]
    DimensionMismatch {
        /// Field path.
        field: &'static str,
        /// Length the other fields imply.
        expected: usize,
        /// Length found.
        got: usize,
    },
    /// A value outside its documented range.
    #[error("{field} = {value} is outside {}", Bounds { min: *.min, max: *.max, min_exclusive: *.min_exclusive })]
    OutOfRange {
        /// Field path.
        field: &'static str,
        /// Value found.
        value: f64,
        /// Smallest allowed value (excluded itself when `min_exclusive`).
        min: f64,
        /// Largest allowed value.
        max: f64,
        /// Whether `min` itself is outside (a rate that must be positive: `(0, max]`).
        min_exclusive: bool,
    },
    /// Any other broken invariant.
    #[error("{field}: {reason}")]
    Invalid {
        /// Field path.
        field: &'static str,
        /// What is wrong.
        reason: &'static str,
    },
}

/// `[min, max]` or `(min, max]`, as a range error prints it.
struct Bounds {
    min: f64,
    max: f64,
    min_exclusive: bool,
}

impl fmt::Display for Bounds {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let open = if self.min_exclusive { '(' } else { '[' };
        write!(f, "{open}{}, {}]", self.min, self.max)
    }
}

impl ValidationError {
    /// The counter this error belongs to.
    pub fn reason(&self) -> RejectReason {
        match self {
            ValidationError::NonFinite { .. } => RejectReason::NonFinite,
            ValidationError::DimensionMismatch { .. } => RejectReason::WrongDimension,
            ValidationError::OutOfRange { .. } => RejectReason::OutOfRange,
            ValidationError::Invalid { .. } => RejectReason::Malformed,
        }
    }
}

/// Why a buffer could not be decoded into a message.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DecodeError {
    /// Fewer than the 4 bytes of the CDR encapsulation header.
    #[error("buffer of {0} bytes is too short for the 4-byte CDR encapsulation header")]
    MissingHeader(usize),
    /// The encapsulation header names a representation other than plain little-endian CDR.
    #[error("unsupported CDR encapsulation {0:#06x} (expected CDR_LE, 0x0001)")]
    UnsupportedEncapsulation(u16),
    /// The buffer ends inside a field.
    #[error("truncated: {needed} bytes needed at payload offset {offset}, {available} left")]
    Truncated {
        /// Payload offset (after the encapsulation header) of the read.
        offset: usize,
        /// Bytes the read needed.
        needed: usize,
        /// Bytes left in the buffer.
        available: usize,
    },
    /// A sequence or string length field larger than the configured maximum
    /// ([`crate::DecodeLimits`]) or than the bytes that follow it.
    #[error("length {len} at payload offset {offset} exceeds the limit of {max}")]
    LengthTooLarge {
        /// Payload offset of the length field.
        offset: usize,
        /// Length read.
        len: u64,
        /// Largest length allowed there.
        max: u64,
    },
    /// A CDR string without its terminating NUL.
    #[error("string at payload offset {offset} is not NUL-terminated")]
    StringNotTerminated {
        /// Payload offset of the string's length field.
        offset: usize,
    },
    /// A CDR string that is not UTF-8.
    #[error("string at payload offset {offset} is not valid UTF-8")]
    InvalidUtf8 {
        /// Payload offset of the string's length field.
        offset: usize,
    },
    /// Bytes left over after the message (beyond up to 3 bytes of alignment padding).
    #[error("{0} trailing bytes after the message")]
    TrailingBytes(usize),
    /// A field value the type does not allow (e.g. an unknown enumeration value).
    #[error("invalid value: {0}")]
    InvalidValue(String),
    /// The type uses a serde construct CDR has no encoding for (a bug in a message definition).
    #[error("the CDR codec has no encoding for {0}")]
    Unsupported(&'static str),
    /// The decoded message violates its invariants.
    #[error("invalid message: {0}")]
    Invalid(#[from] ValidationError),
    /// The version tag names a protocol version this build does not speak.
    #[error("protocol version {got} is not supported (this build speaks {supported})")]
    UnknownVersion {
        /// Version found in the tag.
        got: u16,
        /// Version this build speaks.
        supported: u16,
    },
    /// The version tag is absent or malformed.
    #[error("missing or malformed protocol version tag")]
    MissingVersion,
    /// The payload is of another message type than expected.
    #[error("message of type {got:?} where {expected} was expected")]
    WrongType {
        /// Type name the sender declared.
        got: String,
        /// Type name expected.
        expected: &'static str,
    },
}

impl DecodeError {
    /// The counter this error belongs to.
    pub fn reason(&self) -> RejectReason {
        match self {
            DecodeError::Invalid(v) => v.reason(),
            DecodeError::UnknownVersion { .. } | DecodeError::MissingVersion => {
                RejectReason::UnknownVersion
            }
            DecodeError::WrongType { .. } => RejectReason::WrongType,
            _ => RejectReason::Malformed,
        }
    }
}

impl serde::de::Error for DecodeError {
    fn custom<T: fmt::Display>(msg: T) -> Self {
        DecodeError::InvalidValue(msg.to_string())
    }
}

/// Why a message could not be encoded.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EncodeError {
    /// The message violates its invariants; it is never put on the wire.
    #[error("refusing to encode an invalid message: {0}")]
    Invalid(#[from] ValidationError),
    /// A sequence or string longer than CDR's 32-bit length field.
    #[error("length {0} does not fit CDR's 32-bit length field")]
    TooLong(usize),
    /// The type uses a serde construct CDR has no encoding for (a bug in a message definition).
    #[error("the CDR codec has no encoding for {0}")]
    Unsupported(&'static str),
    /// A custom error raised by a `Serialize` implementation.
    #[error("{0}")]
    Custom(String),
}

impl serde::ser::Error for EncodeError {
    fn custom<T: fmt::Display>(msg: T) -> Self {
        EncodeError::Custom(msg.to_string())
    }
}
