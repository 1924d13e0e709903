//! # vca-protocol: the contract between VCA-rs processes
//!
//! Every message that crosses a process boundary (zenoh topics, MCAP recordings) is defined
//! here, with its ROS 2 `.msg` text, its units and ranges, and its invariants.
//!
//! Where to start reading:
//! - [`msg`]: the message types. [`msg::ActionChunk`] and [`msg::Proprio`] carry the time model
//!   (`t_obs`); [`msg::RtStatus`], [`msg::OperatorCommand`] and [`msg::WorkerHealth`] settle the
//!   status and control fields every component fills.
//! - [`encode`] / [`decode`]: the checked codec (CDR little-endian with the 4-byte encapsulation
//!   header, exactly as ROS 2 encodes the same definitions; [`cdr`] has the layout). Decoding is
//!   bounded by [`DecodeLimits`] and never panics; every failure is a [`DecodeError`] with a
//!   [`RejectReason`] for counters.
//! - [`Message::DEF`]: the `.msg` text and type name (`vca_msgs/msg/ActionChunk`);
//!   [`MsgDef::ros2msg_schema`] gives the MCAP/Foxglove schema.
//! - [`version`]: the protocol version that travels beside every payload.
//! - [`Keys`]: the key expression of every topic; [`rle`]: the mask encoding; `jpeg` (feature
//!   `jpeg`): the one JPEG decoder.
//!
//! The zenoh layer is the sibling crate `vca-bus`, so this crate stays light enough for any
//! process (serde, thiserror, serde_bytes; zune-jpeg with the `jpeg` feature).

pub mod any;
pub mod cdr;
pub mod error;
#[cfg(feature = "jpeg")]
pub mod jpeg;
pub mod keys;
mod message;
pub mod msg;
pub mod rle;
pub mod sample;
pub mod version;

pub use any::{AnyMessage, CameraFrame};
pub use cdr::DecodeLimits;
pub use error::{DecodeError, EncodeError, RejectReason, ValidationError};
pub use keys::{InvalidName, Keys};
pub use message::{Message, MsgDef, decode, encode, encode_into};
pub use version::PROTOCOL_VERSION;
