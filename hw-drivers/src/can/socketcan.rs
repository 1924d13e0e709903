//! The SocketCAN backend (Linux; cargo feature `socketcan`, on by default).
//!
//! [`SocketCan`] opens a raw CAN socket (`CAN_RAW`, with CAN FD frames enabled) on a network
//! interface such as `can0` or `vcan0`, through the `socketcan` crate (pure Rust: it builds
//! without system libraries or root). What it configures:
//!
//! - **Error frames**: the error filter accepts every error class, so controller reports
//!   (bus-off, error passive, restarts, protocol errors) are delivered as error frames and drive
//!   [`CanTransport::bus_state`]. After bus-off, `send` fails with [`CanError::BusOff`] until the
//!   kernel reports the restart (configure automatic restart with
//!   `ip link set can0 type can restart-ms 100`, or restart by hand).
//! - **Timestamps**: `SO_TIMESTAMPNS` kernel receive timestamps. They are on the realtime
//!   clock; [`Received::timestamp_ns`] converts them to [`MonotonicClock`] time by subtracting
//!   the frame's age (realtime now minus the kernel stamp) from the monotonic now. The result is
//!   exact up to a realtime clock step between arrival and the read.
//! - **Loopback**: other sockets on the same host see our frames (kernel default); our own frames
//!   come back to us only with [`SocketCanConfig::receive_own`].
//!
//! # Setting up an interface
//!
//! ```text
//! ip link set can0 type can bitrate 1000000 restart-ms 100    # classic CAN, 1 Mbit/s
//! ip link set can0 up
//! # or, without hardware (needs the vcan module, absent on the development machines):
//! modprobe vcan && ip link add dev vcan0 type vcan && ip link set up vcan0
//! ```
//!
//! # Real-time behaviour
//!
//! `send` is one `write`; `recv`/`try_recv` one `recvmsg` (plus a `setsockopt`/`fcntl` when the
//! timeout or blocking mode changes). None of them allocates.

use std::io::{self, ErrorKind};
use std::time::{Duration, SystemTime};

use socketcan::frame::AsPtr;
use socketcan::{CanAnyFrame, CanFdSocket, EmbeddedFrame, Frame, Socket, SocketOptions};

use super::clock::{Clock, MonotonicClock, saturating_ns};
use super::error::CanError;
use super::frame::{BusState, CanFrame, FdFlags, FrameKind};
use super::transport::{BusStateTracker, CanTransport, Received, TimestampSource};

/// Options of a [`SocketCan`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SocketCanConfig {
    /// Receive our own frames back (`CAN_RAW_RECV_OWN_MSGS`).
    pub receive_own: bool,
    /// Request kernel receive timestamps (`SO_TIMESTAMPNS`).
    pub kernel_timestamps: bool,
}

impl Default for SocketCanConfig {
    /// Own frames off, kernel timestamps on.
    fn default() -> Self {
        Self {
            receive_own: false,
            kernel_timestamps: true,
        }
    }
}

/// Receive mode of the socket, cached to skip redundant syscalls.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum RecvMode {
    NonBlocking,
    Timeout(Duration),
}

/// A SocketCAN interface as a [`CanTransport`].
#[derive(Debug)]
pub struct SocketCan {
    socket: CanFdSocket,
    config: SocketCanConfig,
    mode: Option<RecvMode>,
    state: BusStateTracker,
    clock: MonotonicClock,
}

/// Maps an error of opening `name` to a typed error.
fn open_error(name: &str, e: io::Error) -> CanError {
    match e.raw_os_error() {
        Some(code) if code == libc_errno::ENODEV => CanError::InterfaceNotFound {
            name: name.to_owned(),
        },
        Some(code) if code == libc_errno::EAFNOSUPPORT || code == libc_errno::EPROTONOSUPPORT => {
            CanError::SocketCanUnsupported
        }
        _ => CanError::io("opening the SocketCAN interface", e),
    }
}

/// The Linux errno and flag values we use (stable ABI numbers; saves a direct libc dependency).
mod libc_errno {
    pub(super) const ENODEV: i32 = 19;
    pub(super) const ENOBUFS: i32 = 105;
    pub(super) const ENETDOWN: i32 = 100;
    pub(super) const EAFNOSUPPORT: i32 = 97;
    pub(super) const EPROTONOSUPPORT: i32 = 93;
    /// `send(2)` flag: do not block (Linux value).
    pub(super) const MSG_DONTWAIT: i32 = 0x40;
}

impl SocketCan {
    /// Opens interface `name` (e.g. `"can0"`) with [`SocketCanConfig::default`].
    ///
    /// # Errors
    /// [`CanError::InterfaceNotFound`], [`CanError::SocketCanUnsupported`] (kernel without CAN),
    /// or [`CanError::Io`].
    pub fn open(name: &str) -> Result<Self, CanError> {
        Self::open_with(name, SocketCanConfig::default())
    }

    /// Opens interface `name` with `config`.
    ///
    /// # Errors
    /// As [`SocketCan::open`].
    pub fn open_with(name: &str, config: SocketCanConfig) -> Result<Self, CanError> {
        let socket = CanFdSocket::open(name).map_err(|e| open_error(name, e))?;
        let setup = |what: &'static str, r: io::Result<()>| r.map_err(|e| CanError::io(what, e));
        setup(
            "accepting error frames",
            socket.set_error_filter_accept_all(),
        )?;
        setup(
            "setting CAN_RAW_RECV_OWN_MSGS",
            socket.set_recv_own_msgs(config.receive_own),
        )?;
        if config.kernel_timestamps {
            setup("enabling SO_TIMESTAMPNS", socket.set_recv_timestamp(true))?;
        }
        Ok(Self {
            socket,
            config,
            mode: None,
            state: BusStateTracker::default(),
            clock: MonotonicClock::new(),
        })
    }

    fn set_mode(&mut self, mode: RecvMode) -> Result<(), CanError> {
        if self.mode == Some(mode) {
            return Ok(());
        }
        let was = self.mode;
        self.mode = None;
        let r = match mode {
            RecvMode::NonBlocking => self.socket.set_nonblocking(true),
            RecvMode::Timeout(t) => {
                let unblock = if was == Some(RecvMode::NonBlocking) || was.is_none() {
                    self.socket.set_nonblocking(false)
                } else {
                    Ok(())
                };
                unblock.and_then(|()| self.socket.set_read_timeout(t))
            }
        };
        r.map_err(|e| CanError::io("setting the socket timeout", e))?;
        self.mode = Some(mode);
        Ok(())
    }

    /// One read; `Ok(None)` when nothing came within the socket's current timeout.
    fn read_one(&mut self) -> Result<Option<Received>, CanError> {
        let result = if self.config.kernel_timestamps {
            self.socket
                .read_frame_with_timestamps()
                .map(|(f, ts)| (f, ts.socket))
        } else {
            self.socket.read_frame().map(|f| (f, None))
        };
        let (any, stamp) = match result {
            Ok(v) => v,
            Err(e)
                if matches!(
                    e.kind(),
                    ErrorKind::WouldBlock | ErrorKind::TimedOut | ErrorKind::Interrupted
                ) =>
            {
                return Ok(None);
            }
            Err(e) => return Err(CanError::io("receiving", e)),
        };
        let now = self.clock.now_ns();
        let frame = from_socketcan(&any)?;
        self.state.observe(&frame);
        let (timestamp_ns, timestamp_source) = match stamp {
            Some(t) => {
                let age = SystemTime::now()
                    .duration_since(t)
                    .unwrap_or(Duration::ZERO);
                (
                    now.saturating_sub(saturating_ns(age)),
                    TimestampSource::Kernel,
                )
            }
            None => (now, TimestampSource::Software),
        };
        Ok(Some(Received {
            frame,
            timestamp_ns,
            timestamp_source,
        }))
    }
}

/// Converts a frame read from the socket.
fn from_socketcan(any: &CanAnyFrame) -> Result<CanFrame, CanError> {
    let frame = match any {
        CanAnyFrame::Normal(f) => CanFrame::from_linux(f.id_word(), f.data(), 0, None),
        CanAnyFrame::Remote(f) => CanFrame::from_linux(
            f.id_word(),
            &[],
            u8::try_from(f.dlc()).unwrap_or(8).min(8),
            None,
        ),
        CanAnyFrame::Error(f) => {
            let mut data = [0u8; 8];
            let n = f.data().len().min(8);
            data[..n].copy_from_slice(&f.data()[..n]);
            CanFrame::from_linux(f.id_word(), &data, 0, None)
        }
        CanAnyFrame::Fd(f) => CanFrame::from_linux(
            f.id_word(),
            f.data(),
            0,
            Some(FdFlags::from_linux(f.flags().bits())),
        ),
    };
    Ok(frame?)
}

/// Converts a frame to send.
fn to_socketcan(frame: &CanFrame) -> CanAnyFrame {
    match frame.kind() {
        FrameKind::Fd(flags) => {
            let mut raw = socketcan::frame::canfd_frame_default();
            raw.can_id = frame.linux_can_id();
            raw.len = frame.data_len() as u8;
            raw.flags = flags.to_linux() | super::frame::CANFD_FDF;
            raw.data[..frame.data_len()].copy_from_slice(frame.data());
            CanAnyFrame::from(raw)
        }
        _ => {
            let mut raw = socketcan::frame::can_frame_default();
            raw.can_id = frame.linux_can_id();
            raw.can_dlc = frame.requested_len();
            raw.data[..frame.data_len()].copy_from_slice(frame.data());
            CanAnyFrame::from(raw)
        }
    }
}

impl CanTransport for SocketCan {
    /// One `send(MSG_DONTWAIT)` of a `can_frame` or `canfd_frame`. Real-time: no allocation; never blocks
    /// (a full kernel queue is [`CanError::TxQueueFull`] with capacity 0, "unknown").
    fn send(&mut self, frame: &CanFrame) -> Result<(), CanError> {
        if frame.is_error_frame() {
            return Err(CanError::ErrorFrameNotSendable);
        }
        if self.state.state() == BusState::BusOff {
            return Err(CanError::BusOff);
        }
        let raw = to_socketcan(frame);
        // MSG_DONTWAIT: a full queue is reported, not waited out, and the receive mode of the
        // socket stays as it is.
        match self
            .socket
            .as_raw_socket()
            .send_with_flags(raw.as_bytes(), libc_errno::MSG_DONTWAIT)
        {
            Ok(n) if n == raw.as_bytes().len() => Ok(()),
            Ok(_) => Err(CanError::io(
                "sending",
                io::Error::from(ErrorKind::WriteZero),
            )),
            Err(e) => Err(match e.raw_os_error() {
                Some(libc_errno::ENOBUFS) => CanError::TxQueueFull { capacity: 0 },
                Some(libc_errno::ENETDOWN) => CanError::BusOff,
                _ if e.kind() == ErrorKind::WouldBlock => CanError::TxQueueFull { capacity: 0 },
                _ => CanError::io("sending", e),
            }),
        }
    }

    /// `recvmsg` with `SO_RCVTIMEO` until a frame arrives or `timeout` passes. Real-time: no
    /// allocation.
    fn recv(&mut self, timeout: Duration) -> Result<Option<Received>, CanError> {
        if timeout.is_zero() {
            return self.try_recv();
        }
        let deadline = std::time::Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(std::time::Instant::now());
            if left.is_zero() {
                return Ok(None);
            }
            // 100 us steps, as in the UDP bus: a loop with a constant timeout keeps the cached
            // socket timeout and skips the setsockopt.
            let q = left.as_nanos() / 100_000 * 100_000;
            let t = if q == 0 {
                left
            } else {
                Duration::from_nanos(q.min(u128::from(u64::MAX)) as u64)
            };
            self.set_mode(RecvMode::Timeout(t))?;
            if let Some(r) = self.read_one()? {
                return Ok(Some(r));
            }
        }
    }

    /// One non-blocking `recvmsg`. Real-time: no allocation.
    fn try_recv(&mut self) -> Result<Option<Received>, CanError> {
        self.set_mode(RecvMode::NonBlocking)?;
        self.read_one()
    }

    /// From the error frames received (bus-off, error passive/warning, restarted).
    fn bus_state(&self) -> BusState {
        self.state.state()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::can::{CanId, ErrorFrame};

    #[test]
    fn nonexistent_interface_is_a_typed_error() {
        match SocketCan::open("vcanx-nonexist") {
            Err(CanError::InterfaceNotFound { name }) => assert_eq!(name, "vcanx-nonexist"),
            other => panic!("expected InterfaceNotFound, got {other:?}"),
        }
    }

    #[test]
    fn non_can_interface_is_a_typed_error() {
        // `lo` exists everywhere but is no CAN interface: the kernel refuses either the AF_CAN
        // socket (no CAN support, as on the development machines) or the bind (ENODEV).
        match SocketCan::open("lo") {
            Err(
                CanError::SocketCanUnsupported
                | CanError::InterfaceNotFound { .. }
                | CanError::Io { .. },
            ) => {}
            other => panic!("expected a typed error, got {other:?}"),
        }
    }

    #[test]
    fn frames_convert_both_ways() {
        let frames = [
            CanFrame::standard(0x181, &[1, 2, 3]).unwrap(),
            CanFrame::new(CanId::extended(0x1234_5678).unwrap(), &[9; 8]).unwrap(),
            CanFrame::new_remote(CanId::standard(0x701).unwrap(), 1).unwrap(),
            CanFrame::new_fd(
                CanId::standard(0x10).unwrap(),
                &[7; 24],
                FdFlags {
                    brs: true,
                    esi: true,
                },
            )
            .unwrap(),
            ErrorFrame::BUS_OFF.to_frame(),
        ];
        for f in frames {
            assert_eq!(from_socketcan(&to_socketcan(&f)).unwrap(), f);
        }
    }
}
