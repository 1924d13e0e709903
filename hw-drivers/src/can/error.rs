//! Typed errors of the CAN layer: [`FrameError`] for invalid frames, [`CanError`] for transports.

use std::io;

/// A frame could not be built because an argument is out of range.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum FrameError {
    /// A standard id must fit 11 bits.
    #[error("standard CAN id {0:#x} does not fit 11 bits (max 0x7FF)")]
    StandardIdOutOfRange(u32),
    /// An extended id must fit 29 bits.
    #[error("extended CAN id {0:#x} does not fit 29 bits (max 0x1FFFFFFF)")]
    ExtendedIdOutOfRange(u32),
    /// A classic frame carries at most 8 bytes.
    #[error("classic CAN frame payload of {0} bytes exceeds 8")]
    ClassicDataTooLong(usize),
    /// CAN FD lengths are 0..=8, 12, 16, 20, 24, 32, 48 or 64 bytes.
    #[error(
        "CAN FD payload of {0} bytes is not a valid FD length (0..=8, 12, 16, 20, 24, 32, 48, 64)"
    )]
    InvalidFdLength(usize),
    /// A remote frame requests at most 8 bytes.
    #[error("remote frame DLC {0} exceeds 8")]
    RemoteDlcTooLarge(u8),
    /// A remote frame carries no payload.
    #[error("remote frame with {0} payload bytes (must be empty)")]
    RemoteWithData(usize),
    /// Error class bits must fit 29 bits.
    #[error("error class {0:#x} does not fit 29 bits")]
    ErrorClassOutOfRange(u32),
    /// CAN FD has no remote frames.
    #[error("CAN FD frames cannot be remote frames")]
    FdRemote,
    /// Error frames carry exactly 8 detail bytes.
    #[error("error frame with {0} payload bytes (must be 8)")]
    ErrorFrameLength(usize),
}

/// An error from a [`CanTransport`](super::CanTransport) or a bus.
///
/// Constructing one never allocates except [`CanError::InterfaceNotFound`] and
/// [`CanError::Io`] (which can carry an OS error message), both of which only occur outside the
/// cyclic path (opening, or a broken socket).
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum CanError {
    /// The controller (or the whole virtual bus) is bus-off: nothing can be sent until it is
    /// restarted. Receivers learn it from a bus-off error frame too.
    #[error("CAN bus-off: the controller takes no part in bus traffic until restarted")]
    BusOff,
    /// The frame is invalid for this transport.
    #[error("invalid CAN frame: {0}")]
    InvalidFrame(#[from] FrameError),
    /// The transmit queue is full (the bus is overloaded or stalled); the frame was not queued.
    #[error("CAN transmit queue full ({capacity} frames)")]
    TxQueueFull {
        /// Queue capacity, frames.
        capacity: usize,
    },
    /// Error frames are produced by controllers, not sent by applications (use the bus's fault
    /// injection to produce them on a virtual bus).
    #[error("error frames cannot be sent on this transport")]
    ErrorFrameNotSendable,
    /// A CAN FD frame on a transport or bus configured for classic CAN only.
    #[error("CAN FD frame on a classic-only transport")]
    FdNotEnabled,
    /// The network interface does not exist, or is not a CAN interface (the kernel answers
    /// both with `ENODEV`).
    #[error("CAN interface {name:?} not found (or not a CAN interface)")]
    InterfaceNotFound {
        /// The interface name asked for.
        name: String,
    },
    /// The kernel refuses CAN sockets (no `CONFIG_CAN`/`can-raw` module).
    #[error("this kernel has no SocketCAN support (AF_CAN sockets refused)")]
    SocketCanUnsupported,
    /// An invalid configuration value.
    #[error("invalid CAN configuration: {0}")]
    InvalidConfig(&'static str),
    /// The peer (bus, hub or endpoint) is gone.
    #[error("CAN transport closed")]
    Closed,
    /// An operating-system error.
    #[error("CAN I/O error while {context}: {source}")]
    Io {
        /// What the transport was doing, e.g. `"sending"`.
        context: &'static str,
        /// The OS error.
        #[source]
        source: io::Error,
    },
}

impl CanError {
    /// An [`CanError::Io`] with a context.
    pub fn io(context: &'static str, source: io::Error) -> Self {
        Self::Io { context, source }
    }
}
