//! A cross-process virtual CAN bus over UDP, in the cannelloni packet format.
//!
//! # Topology
//!
//! A [`UdpHub`] is a relay bound to one UDP port (say `127.0.0.1:20000`). Every
//! [`UdpEndpoint`] sends its frames to the hub, and the hub relays each packet to every other
//! endpoint it knows. The hub learns an endpoint from the first packet it sends
//! ([`UdpEndpoint::connect`] sends an empty registration packet at once); peers that never send
//! first, such as the `cannelloni` tool, are given to [`UdpHub::bind_with_peers`]. Because the
//! hub relays one packet at a time, all endpoints see all frames in the same order (the order the
//! hub received them). The hub rewrites each relayed packet's sequence number per destination, so
//! every receiver can count lost packets from gaps ([`UdpStats::lost_packets`]); the hub does the
//! same for what it receives ([`HubStats::lost_packets`]). The hub runs inside any process
//! (`UdpHub::bind`) or standalone: `cargo run -p vca-hw-drivers --bin vca-can-hub -- --listen
//! 127.0.0.1:20000 [--peer ADDR]...`.
//!
//! A hub was chosen over UDP multicast: multicast on `127.0.0.1` did work on the development
//! machine (`IP_MULTICAST_IF` = 127.0.0.1, `IP_MULTICAST_LOOP`, though `lo` has no `MULTICAST`
//! flag), but it depends on the host's routing and container setup, echoes every packet to its
//! sender, and the cannelloni tool speaks unicast only. Two endpoints can also skip the hub and
//! point at each other (a point-to-point bus, exactly like two cannelloni instances).
//!
//! There is no bit-rate model here: frames travel as fast as loopback UDP carries them (tens of
//! microseconds). Use the in-process [`VirtualBus`](super::VirtualBus) for bus-load studies.
//!
//! # Bridging to a real (or vcan) interface with cannelloni
//!
//! Where the kernel has CAN (`modprobe vcan; ip link add dev vcan0 type vcan; ip link set up
//! vcan0`, or a real `can0`), the cannelloni tool (<https://github.com/mguentner/cannelloni>)
//! bridges it to this bus. cannelloni binds local port `-l`, sends to `-R`:`-r`, and also
//! ignores empty packets, so make it a static peer of the hub:
//!
//! ```text
//! # hub on 20000 that also relays to cannelloni listening on 20001 (in Rust:
//! #   UdpHub::bind_with_peers("127.0.0.1:20000".parse()?, &["127.0.0.1:20001".parse()?]))
//! cannelloni -I vcan0 -R 127.0.0.1 -r 20000 -l 20001
//! ```
//!
//! Frames sent on `vcan0` (e.g. `cansend vcan0 123#DEADBEEF`) then reach every endpoint, and
//! frames sent by endpoints appear on `vcan0` (`candump vcan0`). For a point-to-point link
//! without a hub, connect one endpoint to cannelloni: `UdpEndpoint::connect(127.0.0.1:20000,
//! 127.0.0.1:20001)` with `cannelloni -I vcan0 -R 127.0.0.1 -r 20000 -l 20001`.
//! cannelloni buffers frames for up to its `-t` timeout (microseconds; 100,000 by default)
//! before sending a packet: give it a small value (e.g. `-t 1000`) for control traffic.
//!
//! # Real-time behaviour
//!
//! [`UdpEndpoint`] allocates its buffers when it connects; `send`, `recv` and `try_recv` do not
//! allocate afterwards. `send` is one `sendto`; `recv` is `recvfrom` plus, when the timeout or
//! blocking mode changes, one `setsockopt`/`fcntl`.

use std::io::{self, ErrorKind};
use std::net::{SocketAddr, UdpSocket};
use std::time::{Duration, Instant};

use super::cannelloni::{self, HEADER_LEN, MAX_FRAME_LEN, PacketBuilder};
use super::clock::{Clock, MonotonicClock};
use super::error::CanError;
use super::frame::{BusState, CanFrame};
use super::ring::Ring;
use super::transport::{BusStateTracker, CanTransport, Received, TimestampSource};

/// Largest UDP payload (a receive buffer this big never truncates a datagram).
pub(super) const MAX_DATAGRAM: usize = 65_536;

/// Counts sequence-number gaps of one packet source.
#[derive(Clone, Copy, Debug, Default)]
pub(super) struct SeqTracker {
    last: Option<u8>,
}

impl SeqTracker {
    /// Records `seq`; returns how many packets were skipped (0 for in-order; a jump of 128 or
    /// more is taken as reordering or a restarted sender, not as loss).
    pub(super) fn observe(&mut self, seq: u8) -> u64 {
        let lost = match self.last {
            Some(prev) => {
                let gap = seq.wrapping_sub(prev.wrapping_add(1));
                if gap < 128 { u64::from(gap) } else { 0 }
            }
            None => 0,
        };
        self.last = Some(seq);
        lost
    }
}

/// Configuration of a [`UdpEndpoint`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct UdpEndpointConfig {
    /// Frames buffered between arrival and `recv` (>= 1). One datagram may carry many frames;
    /// frames that do not fit are dropped and counted in [`UdpStats::rx_overflows`].
    pub rx_capacity: usize,
    /// Also deliver this endpoint's own frames to itself (CAN loopback), at send time.
    pub receive_own: bool,
}

impl Default for UdpEndpointConfig {
    /// 1024 frames, no own frames.
    fn default() -> Self {
        Self {
            rx_capacity: 1024,
            receive_own: false,
        }
    }
}

/// Counters of a [`UdpEndpoint`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct UdpStats {
    /// Frames sent.
    pub sent_frames: u64,
    /// Data packets received from the remote.
    pub received_packets: u64,
    /// Frames received from the remote.
    pub received_frames: u64,
    /// Packets missing according to the remote's sequence numbers.
    pub lost_packets: u64,
    /// Packets discarded because they did not decode (or were not DATA).
    pub malformed_packets: u64,
    /// Packets discarded because they came from another address than the remote.
    pub foreign_packets: u64,
    /// Frames dropped because the receive buffer was full.
    pub rx_overflows: u64,
}

/// The socket's current receive mode, cached to skip redundant syscalls.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum RecvMode {
    NonBlocking,
    Timeout(Duration),
}

/// One node on a UDP bus: a socket talking to a [`UdpHub`] (or directly to one peer).
#[derive(Debug)]
pub struct UdpEndpoint {
    socket: UdpSocket,
    remote: SocketAddr,
    tx_seq: u8,
    rx_seq: SeqTracker,
    rx: Ring<Received>,
    buf: Box<[u8]>,
    mode: Option<RecvMode>,
    receive_own: bool,
    state: BusStateTracker,
    clock: MonotonicClock,
    stats: UdpStats,
}

impl UdpEndpoint {
    /// Binds `local` (port 0: any free port) and talks to `remote` (a hub, or a peer endpoint),
    /// registering with it by sending one empty packet.
    ///
    /// # Errors
    /// [`CanError::Io`] when binding or sending fails.
    pub fn connect(local: SocketAddr, remote: SocketAddr) -> Result<Self, CanError> {
        Self::connect_with(local, remote, UdpEndpointConfig::default())
    }

    /// [`UdpEndpoint::connect`] with a configuration.
    ///
    /// # Errors
    /// As [`UdpEndpoint::connect`], and [`CanError::InvalidConfig`] for a zero capacity.
    pub fn connect_with(
        local: SocketAddr,
        remote: SocketAddr,
        config: UdpEndpointConfig,
    ) -> Result<Self, CanError> {
        if config.rx_capacity == 0 {
            return Err(CanError::InvalidConfig("rx_capacity must be >= 1"));
        }
        let socket =
            UdpSocket::bind(local).map_err(|e| CanError::io("binding the UDP bus socket", e))?;
        let mut me = Self {
            socket,
            remote,
            tx_seq: 0,
            rx_seq: SeqTracker::default(),
            rx: Ring::filled(
                config.rx_capacity,
                Received {
                    frame: CanFrame::default(),
                    timestamp_ns: 0,
                    timestamp_source: TimestampSource::Software,
                },
            ),
            buf: vec![0u8; MAX_DATAGRAM].into_boxed_slice(),
            mode: None,
            receive_own: config.receive_own,
            state: BusStateTracker::default(),
            clock: MonotonicClock::new(),
            stats: UdpStats::default(),
        };
        me.register()?;
        Ok(me)
    }

    /// Sends an empty packet to the remote, so that a hub (re)learns this endpoint's address.
    /// Done by `connect`; call again if the hub restarted.
    ///
    /// # Errors
    /// [`CanError::Io`].
    pub fn register(&mut self) -> Result<(), CanError> {
        let mut pkt = [0u8; HEADER_LEN];
        let n = PacketBuilder::new(&mut pkt, self.tx_seq)
            .map(PacketBuilder::finish)
            .map_err(|_| CanError::InvalidConfig("header buffer"))?;
        self.socket
            .send_to(&pkt[..n], self.remote)
            .map_err(|e| CanError::io("registering with the UDP hub", e))?;
        Ok(())
    }

    /// Talks to `remote` from now on (and registers with it): lets two endpoints that learned
    /// each other's addresses form a point-to-point bus without a hub.
    ///
    /// # Errors
    /// [`CanError::Io`].
    pub fn set_remote(&mut self, remote: SocketAddr) -> Result<(), CanError> {
        self.remote = remote;
        self.rx_seq = SeqTracker::default();
        self.register()
    }

    /// The address this endpoint sends to (a hub or a peer).
    pub fn remote(&self) -> SocketAddr {
        self.remote
    }

    /// The local address (to give to a peer or a hub's static peer list).
    ///
    /// # Errors
    /// [`CanError::Io`].
    pub fn local_addr(&self) -> Result<SocketAddr, CanError> {
        self.socket
            .local_addr()
            .map_err(|e| CanError::io("reading the local address", e))
    }

    /// The counters so far.
    pub fn stats(&self) -> UdpStats {
        self.stats
    }

    /// Sends up to as many of `frames` as fit in one datagram of at most `max_packet` bytes
    /// (cannelloni's default is [`cannelloni::DEFAULT_MAX_PACKET`]); returns how many were sent.
    /// Cuts per-frame overhead for bursts; uses a stack buffer, no allocation.
    ///
    /// # Errors
    /// As [`CanTransport::send`].
    pub fn send_batch(
        &mut self,
        frames: &[CanFrame],
        max_packet: usize,
    ) -> Result<usize, CanError> {
        if self.state.state() == BusState::BusOff {
            return Err(CanError::BusOff);
        }
        let mut pkt = [0u8; cannelloni::DEFAULT_MAX_PACKET];
        let limit = max_packet.clamp(HEADER_LEN + MAX_FRAME_LEN, pkt.len());
        let mut b = PacketBuilder::new(&mut pkt[..limit], self.tx_seq)
            .map_err(|_| CanError::InvalidConfig("packet buffer"))?;
        for f in frames {
            if b.push(f).is_err() {
                break;
            }
        }
        let count = usize::from(b.count());
        if count == 0 {
            return Ok(0);
        }
        let n = b.finish();
        self.socket
            .send_to(&pkt[..n], self.remote)
            .map_err(|e| CanError::io("sending", e))?;
        self.tx_seq = self.tx_seq.wrapping_add(1);
        self.stats.sent_frames += count as u64;
        if self.receive_own {
            let now = self.clock.now_ns();
            for f in &frames[..count] {
                self.push_rx(*f, now);
            }
        }
        Ok(count)
    }

    fn push_rx(&mut self, frame: CanFrame, timestamp_ns: u64) {
        let r = Received {
            frame,
            timestamp_ns,
            timestamp_source: TimestampSource::Software,
        };
        if self.rx.push(r).is_err() {
            self.stats.rx_overflows += 1;
        }
    }

    fn set_mode(&mut self, mode: RecvMode) -> Result<(), CanError> {
        if self.mode == Some(mode) {
            return Ok(());
        }
        let r = match mode {
            RecvMode::NonBlocking => self.socket.set_nonblocking(true),
            RecvMode::Timeout(t) => {
                if self.mode == Some(RecvMode::NonBlocking) || self.mode.is_none() {
                    self.socket
                        .set_nonblocking(false)
                        .and_then(|()| self.socket.set_read_timeout(Some(t)))
                } else {
                    self.socket.set_read_timeout(Some(t))
                }
            }
        };
        // On failure the socket's mode is unknown: force a full reset next time.
        self.mode = None;
        r.map_err(|e| CanError::io("setting the socket timeout", e))?;
        self.mode = Some(mode);
        Ok(())
    }

    /// Reads one datagram and queues its frames. `Ok(false)`: nothing arrived in time.
    fn read_datagram(&mut self) -> Result<bool, CanError> {
        let (n, from) = match self.socket.recv_from(&mut self.buf) {
            Ok(v) => v,
            Err(e) if is_timeout(&e) || e.kind() == ErrorKind::Interrupted => return Ok(false),
            // ICMP port unreachable from an earlier send (the hub is not up yet).
            Err(e) if e.kind() == ErrorKind::ConnectionRefused => return Ok(false),
            Err(e) => return Err(CanError::io("receiving", e)),
        };
        let now = self.clock.now_ns();
        if from != self.remote {
            self.stats.foreign_packets += 1;
            return Ok(true);
        }
        let Ok(packet) = cannelloni::decode_packet(&self.buf[..n]) else {
            self.stats.malformed_packets += 1;
            return Ok(true);
        };
        let header = packet.header();
        if header.count == 0 {
            return Ok(true);
        }
        self.stats.received_packets += 1;
        self.stats.lost_packets += self.rx_seq.observe(header.seq);
        for frame in packet.frames() {
            self.stats.received_frames += 1;
            self.state.observe(&frame);
            let r = Received {
                frame,
                timestamp_ns: now,
                timestamp_source: TimestampSource::Software,
            };
            if self.rx.push(r).is_err() {
                self.stats.rx_overflows += 1;
            }
        }
        Ok(true)
    }
}

fn is_timeout(e: &io::Error) -> bool {
    matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut)
}

impl CanTransport for UdpEndpoint {
    /// One datagram per frame (see [`UdpEndpoint::send_batch`] for bursts). Error frames are
    /// allowed here, so a simulated controller can report bus-off to the other processes.
    /// Fails with [`CanError::BusOff`] after a bus-off error frame was received, until a
    /// restart is. Real-time: one `sendto`, no allocation.
    fn send(&mut self, frame: &CanFrame) -> Result<(), CanError> {
        if self.state.state() == BusState::BusOff {
            return Err(CanError::BusOff);
        }
        let mut pkt = [0u8; HEADER_LEN + MAX_FRAME_LEN];
        let n = cannelloni::encode_packet(self.tx_seq, std::slice::from_ref(frame), &mut pkt)
            .map_err(|_| CanError::InvalidConfig("frame buffer"))?;
        self.socket
            .send_to(&pkt[..n], self.remote)
            .map_err(|e| CanError::io("sending", e))?;
        self.tx_seq = self.tx_seq.wrapping_add(1);
        self.stats.sent_frames += 1;
        if self.receive_own {
            let now = self.clock.now_ns();
            self.push_rx(*frame, now);
        }
        Ok(())
    }

    /// Blocks in `recvfrom` with a socket timeout until a frame arrives or `timeout` passes.
    /// Malformed or foreign packets are counted and skipped. Real-time: no allocation.
    fn recv(&mut self, timeout: Duration) -> Result<Option<Received>, CanError> {
        if let Some(r) = self.rx.pop() {
            return Ok(Some(r));
        }
        if timeout.is_zero() {
            return self.try_recv();
        }
        let deadline = Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Ok(None);
            }
            // Quantise the socket timeout down to 100 us steps, so that a loop calling `recv`
            // with the same timeout finds it unchanged and skips the setsockopt. Waking up to
            // 100 us early only costs one more turn of this loop.
            const STEP_NS: u128 = 100_000;
            let q = left.as_nanos() / STEP_NS * STEP_NS;
            let t = if q == 0 {
                left
            } else {
                Duration::from_nanos(q.min(u128::from(u64::MAX)) as u64)
            };
            self.set_mode(RecvMode::Timeout(t))?;
            self.read_datagram()?;
            if let Some(r) = self.rx.pop() {
                return Ok(Some(r));
            }
        }
    }

    /// Drains datagrams already waiting on the socket, without blocking. Real-time: no
    /// allocation.
    fn try_recv(&mut self) -> Result<Option<Received>, CanError> {
        loop {
            if let Some(r) = self.rx.pop() {
                return Ok(Some(r));
            }
            self.set_mode(RecvMode::NonBlocking)?;
            if !self.read_datagram()? {
                return Ok(None);
            }
        }
    }

    /// From error frames received: bus-off after a bus-off report, active again after a
    /// restart report.
    fn bus_state(&self) -> BusState {
        self.state.state()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seq_tracker_counts_gaps() {
        let mut t = SeqTracker::default();
        assert_eq!(t.observe(250), 0);
        assert_eq!(t.observe(251), 0);
        assert_eq!(t.observe(254), 2);
        assert_eq!(t.observe(1), 2); // 255 and 0 missing, across the wrap
        assert_eq!(t.observe(0), 0); // reordered: not loss
    }
}
