//! # vca-bus: the typed zenoh layer
//!
//! Every VCA-rs process joins the robot's zenoh session through this crate. Start with
//! [`BusConfig::load`] (the `[robot]` and `[zenoh]` sections of the shared `robot.toml`), then
//! [`Bus::open`], then [`Bus::publisher`] / [`Bus::subscriber`] with a topic from [`topics`]
//! (which fixes each topic's message type and QoS, see [`topic`]).
//!
//! On the wire each sample is the message's CDR encoding (`vca-protocol`), with zenoh encoding
//! `application/cdr;<type name>` and an attachment carrying the protocol version and type name
//! ([`vca_protocol::version`]). Receivers check both before decoding; rejected messages are
//! counted by reason and returned as typed errors, never passed on.
//!
//! [`security`]: TLS, mutual TLS and access control by certificate common name
//! (`[zenoh.tls]`, `[zenoh.access]`; docs/security.md).
//!
//! [`ping`] measures the round trip between two processes (`vca-ping`).

pub mod config;
pub mod error;
pub mod logging;
pub mod ping;
pub mod security;
mod session;
pub mod topic;

pub use config::{BusConfig, Mode, ZenohSection};
pub use error::{BusError, ConfigError};
pub use security::{AccessSection, Identity, TlsSection};
pub use session::{
    Bus, CameraSubscriber, Publisher, Received, RejectCounts, Subscriber, log_rejected,
};
pub use topic::{Qos, Queue, Topic, topics};
