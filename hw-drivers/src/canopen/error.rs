//! Typed errors of the CANopen master. Each names the node (and the object) it concerns.

use super::NodeId;
use super::cia402::State;
use super::emcy::Emcy;
use super::scale::ScaleError;
use super::sdo::SdoError;
use crate::can::CanError;

/// The master's configuration is invalid.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ConfigError {
    /// Node ids are 1..=127.
    #[error("CANopen node id {0} is outside 1..=127")]
    InvalidNodeId(u8),
    /// A bus master needs at least one axis (and at most 32, the width of the report masks).
    #[error("a bus master needs 1..=32 axes, got {0}")]
    AxisCount(usize),
    /// Two axes with the same node id.
    #[error("{0} is configured twice")]
    DuplicateNode(NodeId),
    /// The master's heartbeat node id is also an axis.
    #[error("the master's heartbeat id {0} is also an axis")]
    MasterIdIsAxis(NodeId),
    /// The servo period cannot be expressed (0, or not a whole number of microseconds
    /// representable in 0x60C2).
    #[error(
        "servo period of {0} ns cannot be configured (whole microseconds, 0x60C2-representable)"
    )]
    ServoPeriod(u64),
    /// Heartbeat producer time in ms must fit u16 and the consumer timeout must exceed it.
    #[error(
        "heartbeat: producer {producer_ms} ms, consumer timeout {timeout_ms} ms (must be 1..=65535 and timeout > producer)"
    )]
    Heartbeat {
        /// Drive heartbeat period, ms.
        producer_ms: u32,
        /// Consumer timeout, ms.
        timeout_ms: u64,
    },
    /// The configured traffic would load the bus above the ceiling.
    #[error(
        "bus load {load:.3} with this PDO mapping, bit rate and servo rate exceeds the ceiling {ceiling:.3}"
    )]
    BusOverload {
        /// Computed load, fraction.
        load: f64,
        /// Configured ceiling, fraction.
        ceiling: f64,
    },
}

/// Start-up failed. Every variant names the node; SDO errors also the object.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum StartupError {
    /// An SDO transfer of the configuration failed (abort, timeout).
    #[error(transparent)]
    Sdo(#[from] SdoError),
    /// The node is not a CiA 402 drive (0x1000 low word is not 402).
    #[error("{node}: device type {device_type:#010x} is not a CiA 402 drive")]
    NotCia402 {
        /// The node.
        node: NodeId,
        /// What 0x1000 read.
        device_type: u32,
    },
    /// The drive did not switch to cyclic synchronous position (0x6061 after writing 0x6060).
    #[error("{node}: modes of operation display (0x6061) reads {mode}, not CSP (8)")]
    ModeNotAccepted {
        /// The node.
        node: NodeId,
        /// What 0x6061 read.
        mode: i8,
    },
    /// The drive did not reach operation enabled in time.
    #[error("{node}: not operation enabled after {timeout_ms} ms (state: {state:?})")]
    EnableTimeout {
        /// The node.
        node: NodeId,
        /// Last state seen.
        state: Option<State>,
        /// The timeout, ms.
        timeout_ms: u64,
    },
    /// The drive is in fault (and fault reset at start-up is off).
    #[error("{node}: drive fault during start-up (last emergency: {emcy:?})")]
    Fault {
        /// The node.
        node: NodeId,
        /// The last EMCY the node sent.
        emcy: Option<Emcy>,
    },
    /// The node's heartbeat stopped.
    #[error("{node}: heartbeat lost during start-up")]
    DriveLost {
        /// The node.
        node: NodeId,
    },
    /// The bus is off.
    #[error("CAN bus-off during start-up")]
    BusOff,
    /// The overall start-up deadline passed.
    #[error("start-up not finished after {0} ms")]
    Timeout(u64),
    /// The transport failed.
    #[error("CAN transport: {0}")]
    Transport(#[source] CanError),
}

impl From<CanError> for StartupError {
    fn from(e: CanError) -> Self {
        match e {
            CanError::BusOff => Self::BusOff,
            e => Self::Transport(e),
        }
    }
}

/// The cyclic exchange failed. Constructing one never allocates (except the I/O variant of the
/// transport error).
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum CyclicError {
    /// The cyclic path needs a started master ([`MasterPhase::Operational`](super::MasterPhase)).
    #[error("the bus master is not operational")]
    NotOperational,
    /// One target per axis is required.
    #[error("{got} targets for {expected} axes")]
    TargetCount {
        /// Axes.
        expected: usize,
        /// Targets given.
        got: usize,
    },
    /// There is no axis with this index.
    #[error("no axis {0}")]
    NoSuchAxis(usize),
    /// A target cannot be converted (NaN, out of range); nothing was sent.
    #[error("axis {axis} ({node}): target rejected: {source}")]
    Target {
        /// Axis index.
        axis: usize,
        /// Its node.
        node: NodeId,
        /// Why.
        #[source]
        source: ScaleError,
    },
    /// The bus is off: nothing is sent; the drives' own watchdogs take over.
    #[error("CAN bus-off")]
    BusOff,
    /// The transport failed.
    #[error("CAN transport: {0}")]
    Transport(#[source] CanError),
}

impl From<CanError> for CyclicError {
    fn from(e: CanError) -> Self {
        match e {
            CanError::BusOff => Self::BusOff,
            e => Self::Transport(e),
        }
    }
}
