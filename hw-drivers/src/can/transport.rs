//! The [`CanTransport`] trait every CAN backend implements, and what it delivers.
//!
//! # Real-time contract
//!
//! The cyclic path of rt-core calls [`CanTransport::send`], [`CanTransport::try_recv`] and
//! [`CanTransport::recv`] every servo tick. Implementations must therefore not allocate in those
//! methods once the transport is open (buffers are sized at construction), and must not block
//! beyond the caller's timeout. Each implementation documents what else those methods do (a
//! syscall, a short mutex) so the caller can judge its worst case.
//!
//! # Errors and bus state
//!
//! Error frames from the controller are *delivered*, like data frames, as [`Received`] values
//! whose frame [`is_error_frame`](CanFrame::is_error_frame) (decode them with
//! [`Received::error`]). Each transport also tracks the controller's [`BusState`]: after a
//! bus-off error frame it reports [`BusState::BusOff`] and `send` fails with
//! [`CanError::BusOff`] until a restart is reported. `recv` itself never fails because of bus
//! state: a bus-off controller simply receives nothing more.

use std::time::Duration;

use super::error::CanError;
use super::frame::{BusState, CanFrame, ErrorFrame};

/// Where a [`Received::timestamp_ns`] comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum TimestampSource {
    /// A modelled bus: the simulated instant the frame's last bit left the wire (plus any
    /// injected delay), on the bus's [`Clock`](super::Clock).
    Modelled,
    /// The kernel's receive timestamp (`SO_TIMESTAMPNS`), converted to the monotonic clock.
    Kernel,
    /// Read from the monotonic clock when the transport took the frame off its socket.
    Software,
}

/// A received frame and when it arrived.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Received {
    /// The frame (possibly an error frame).
    pub frame: CanFrame,
    /// Arrival time, nanoseconds on the transport's clock (for real transports
    /// [`MonotonicClock`](super::MonotonicClock): `CLOCK_MONOTONIC` since the process-wide
    /// origin).
    pub timestamp_ns: u64,
    /// What the timestamp measures.
    pub timestamp_source: TimestampSource,
}

impl Received {
    /// The decoded error report when this is an error frame.
    pub fn error(&self) -> Option<ErrorFrame> {
        self.frame.error()
    }
}

/// A CAN interface: send frames, receive frames with timestamps, learn the bus state.
///
/// One value is one node's view of one bus (a socket, a virtual-bus endpoint). It is `&mut self`
/// throughout: a transport is owned by the thread that drives it; open several for several
/// threads.
pub trait CanTransport {
    /// Queues `frame` for transmission and returns without waiting for it to be on the wire.
    ///
    /// Real-time: must not allocate; must not block (a full queue is
    /// [`CanError::TxQueueFull`], not a wait).
    ///
    /// # Errors
    /// [`CanError::BusOff`] while bus-off, [`CanError::TxQueueFull`],
    /// [`CanError::FdNotEnabled`], [`CanError::ErrorFrameNotSendable`], or an I/O error.
    fn send(&mut self, frame: &CanFrame) -> Result<(), CanError>;

    /// Waits up to `timeout` for the next frame; `Ok(None)` when none arrived in time.
    /// A zero timeout is [`CanTransport::try_recv`].
    ///
    /// Real-time: must not allocate; returns no later than `timeout` (plus scheduling latency).
    ///
    /// # Errors
    /// I/O errors, [`CanError::Closed`].
    fn recv(&mut self, timeout: Duration) -> Result<Option<Received>, CanError>;

    /// The next frame if one is ready now, without blocking.
    ///
    /// Real-time: must not allocate or block.
    ///
    /// # Errors
    /// As [`CanTransport::recv`].
    fn try_recv(&mut self) -> Result<Option<Received>, CanError>;

    /// The controller's fault-confinement state as last reported.
    ///
    /// Real-time: must not allocate or block for long.
    fn bus_state(&self) -> BusState;
}

impl<T: CanTransport + ?Sized> CanTransport for &mut T {
    fn send(&mut self, frame: &CanFrame) -> Result<(), CanError> {
        (**self).send(frame)
    }
    fn recv(&mut self, timeout: Duration) -> Result<Option<Received>, CanError> {
        (**self).recv(timeout)
    }
    fn try_recv(&mut self) -> Result<Option<Received>, CanError> {
        (**self).try_recv()
    }
    fn bus_state(&self) -> BusState {
        (**self).bus_state()
    }
}

impl<T: CanTransport + ?Sized> CanTransport for Box<T> {
    fn send(&mut self, frame: &CanFrame) -> Result<(), CanError> {
        (**self).send(frame)
    }
    fn recv(&mut self, timeout: Duration) -> Result<Option<Received>, CanError> {
        (**self).recv(timeout)
    }
    fn try_recv(&mut self) -> Result<Option<Received>, CanError> {
        (**self).try_recv()
    }
    fn bus_state(&self) -> BusState {
        (**self).bus_state()
    }
}

/// Tracks [`BusState`] from delivered error frames (used by the socket-based transports).
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct BusStateTracker {
    state: BusState,
}

impl BusStateTracker {
    /// Updates the state from a received frame (no effect for non-error frames).
    pub(crate) fn observe(&mut self, frame: &CanFrame) {
        if let Some(state) = frame.error().and_then(|e| e.implied_state()) {
            self.state = state;
        }
    }

    pub(crate) fn state(&self) -> BusState {
        self.state
    }
}
