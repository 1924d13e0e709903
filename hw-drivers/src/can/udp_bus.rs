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
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{Receiver, Sender, channel};
use std::sync::{Arc, Mutex, PoisonError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use super::cannelloni::{self, HEADER_LEN, MAX_FRAME_LEN, PacketBuilder};
use super::clock::{Clock, MonotonicClock};
use super::error::CanError;
use super::frame::{BusState, CanFrame, ErrorFrame};
use super::hub_noise::{HubCorruption, HubNoise, Noise};
use super::ring::Ring;
use super::transport::{BusStateTracker, CanTransport, Received, TimestampSource};

/// Largest UDP payload (a receive buffer this big never truncates a datagram).
const MAX_DATAGRAM: usize = 65_536;

/// Counts sequence-number gaps of one packet source.
#[derive(Clone, Copy, Debug, Default)]
struct SeqTracker {
    last: Option<u8>,
}

impl SeqTracker {
    /// Records `seq`; returns how many packets were skipped (0 for in-order; a jump of 128 or
    /// more is taken as reordering or a restarted sender, not as loss).
    fn observe(&mut self, seq: u8) -> u64 {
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

/// Counters of a [`UdpHub`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct HubStats {
    /// Endpoints known (registered or static).
    pub peers: usize,
    /// Data packets received (with at least one frame).
    pub packets_in: u64,
    /// Packets relayed (one per destination).
    pub packets_out: u64,
    /// Packets discarded as malformed.
    pub malformed_packets: u64,
    /// Packets missing according to the senders' sequence numbers.
    pub lost_packets: u64,
    /// New endpoints refused because the peer table was full.
    pub refused_peers: u64,
    /// Relays that failed with an OS error.
    pub send_errors: u64,
    /// Frames the hub's noise dropped ([`UdpHub::bind_with_noise`]).
    pub noise_dropped: u64,
    /// Frames the hub's noise duplicated.
    pub noise_duplicated: u64,
    /// Packets the hub's noise delayed.
    pub noise_delayed: u64,
    /// Data frames dropped as CAN CRC errors (corrupted on the wire: [`HubCorruption`]).
    pub crc_errors: u64,
    /// Relayed datagrams damaged so that the receivers' parser rejects them ([`HubCorruption`];
    /// counted once per packet, whatever the number of receivers).
    pub damaged_datagrams: u64,
    /// Frames not relayed because the bus was off ([`UdpHub::set_bus_off`]).
    pub bus_off_dropped: u64,
    /// Whether the bus is off now.
    pub bus_off: bool,
}

/// A change the hub's thread applies between packets.
#[derive(Debug)]
enum Control {
    Noise(HubNoise),
    Corruption(HubCorruption),
    BusOff(bool),
}

/// One endpoint the hub relays to.
#[derive(Clone, Copy, Debug)]
struct Peer {
    addr: SocketAddr,
    /// Next sequence number the hub uses towards this peer.
    tx_seq: u8,
    /// Gap tracking of what this peer sends.
    rx_seq: SeqTracker,
}

/// Most endpoints one hub relays to.
pub const MAX_HUB_PEERS: usize = 64;

/// A relay that makes the UDP endpoints registered with it one bus (see the
/// [module docs](self)). Runs on its own thread; stops when dropped.
#[derive(Debug)]
pub struct UdpHub {
    addr: SocketAddr,
    control: Mutex<Sender<Control>>,
    stop: Arc<AtomicBool>,
    stats: Arc<Mutex<HubStats>>,
    thread: Option<JoinHandle<()>>,
}

impl UdpHub {
    /// Binds `addr` (port 0: any free port; see [`UdpHub::local_addr`]) and starts relaying.
    ///
    /// # Errors
    /// [`CanError::Io`] when binding fails.
    pub fn bind(addr: SocketAddr) -> Result<Self, CanError> {
        Self::bind_with_peers(addr, &[])
    }

    /// [`UdpHub::bind`] with peers known in advance (endpoints that never send first, like the
    /// `cannelloni` tool).
    ///
    /// # Errors
    /// As [`UdpHub::bind`], and [`CanError::InvalidConfig`] for more than [`MAX_HUB_PEERS`].
    pub fn bind_with_peers(addr: SocketAddr, peers: &[SocketAddr]) -> Result<Self, CanError> {
        Self::bind_with_noise(addr, peers, HubNoise::NONE)
    }

    /// [`UdpHub::bind_with_peers`] with CAN noise added to everything relayed (frame loss,
    /// duplication, delayed packets: see [`HubNoise`]), for soak and fault tests.
    ///
    /// # Errors
    /// As [`UdpHub::bind_with_peers`], and [`CanError::InvalidConfig`] for probabilities
    /// outside `[0, 1]`.
    pub fn bind_with_noise(
        addr: SocketAddr,
        peers: &[SocketAddr],
        noise: HubNoise,
    ) -> Result<Self, CanError> {
        noise.validate()?;
        if peers.len() > MAX_HUB_PEERS {
            return Err(CanError::InvalidConfig("too many static hub peers"));
        }
        let socket = UdpSocket::bind(addr).map_err(|e| CanError::io("binding the UDP hub", e))?;
        let addr = socket
            .local_addr()
            .map_err(|e| CanError::io("reading the hub address", e))?;
        socket
            .set_read_timeout(Some(Duration::from_millis(20)))
            .map_err(|e| CanError::io("setting the hub timeout", e))?;
        let stop = Arc::new(AtomicBool::new(false));
        let stats = Arc::new(Mutex::new(HubStats::default()));
        let (control, commands) = channel();
        let peers: Vec<Peer> = peers
            .iter()
            .map(|&addr| Peer {
                addr,
                tx_seq: 0,
                rx_seq: SeqTracker::default(),
            })
            .collect();
        let thread = {
            let (stop, stats) = (Arc::clone(&stop), Arc::clone(&stats));
            std::thread::Builder::new()
                .name("vca-can-udp-hub".into())
                .spawn(move || relay(&socket, peers, noise, &commands, &stop, &stats))
                .map_err(|e| CanError::io("spawning the hub thread", e))?
        };
        Ok(Self {
            addr,
            control: Mutex::new(control),
            stop,
            stats,
            thread: Some(thread),
        })
    }

    /// Replaces the noise from the next packet on (fault tests switch it on once the drives
    /// are started, so that the start-up's SDO transfers are not what they test).
    ///
    /// # Errors
    /// [`CanError::InvalidConfig`] for probabilities outside `[0, 1]`.
    pub fn set_noise(&self, noise: HubNoise) -> Result<(), CanError> {
        noise.validate()?;
        self.send_control(Control::Noise(noise));
        Ok(())
    }

    /// Replaces the corruption (CRC errors on the wire, damaged datagrams: see
    /// [`HubCorruption`]) from the next packet on.
    ///
    /// # Errors
    /// [`CanError::InvalidConfig`] for probabilities outside `[0, 1]`.
    pub fn set_corruption(&self, corruption: HubCorruption) -> Result<(), CanError> {
        corruption.validate()?;
        self.send_control(Control::Corruption(corruption));
        Ok(())
    }

    /// Takes the bus off (`true`): every endpoint is sent a bus-off error frame (its
    /// [`CanTransport::bus_state`] becomes [`BusState::BusOff`] and its sends fail), and nothing
    /// is relayed until the bus is back. `false`: the bus is back, every endpoint is sent a
    /// "restarted" error frame (bus state error active) and relaying resumes. Models a bus that
    /// is down for everyone on it (a short, a lost termination, a controller restart).
    pub fn set_bus_off(&self, off: bool) {
        self.send_control(Control::BusOff(off));
    }

    fn send_control(&self, c: Control) {
        // The thread ends only when the hub is dropped: a send error cannot happen before.
        let _ = self
            .control
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .send(c);
    }

    /// The address endpoints connect to.
    pub fn local_addr(&self) -> SocketAddr {
        self.addr
    }

    /// The counters so far.
    pub fn stats(&self) -> HubStats {
        *self.stats.lock().unwrap_or_else(PoisonError::into_inner)
    }
}

impl Drop for UdpHub {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Release);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// A packet the hub's noise holds back: relayed from `src` at `due`.
struct Delayed {
    due: Instant,
    src: SocketAddr,
    bytes: Vec<u8>,
}

/// The noise generator for `noise` and `corruption`, `None` when both are off.
fn noise_for(noise: HubNoise, corruption: HubCorruption) -> Option<Noise> {
    (!noise.is_none() || !corruption.is_none()).then(|| Noise::new(noise, corruption))
}

/// Sends one packet of `frames` from the hub itself to every peer.
fn broadcast(socket: &UdpSocket, peers: &mut [Peer], frames: &[CanFrame], local: &mut HubStats) {
    let mut pkt = [0u8; HEADER_LEN + 4 * MAX_FRAME_LEN];
    if let Ok(n) = cannelloni::encode_packet(0, frames, &mut pkt) {
        let none = peers.len();
        relay_to_others(socket, peers, none, &mut pkt[..n], local);
    }
}

/// The hub's loop: apply control changes, receive a packet, learn its sender, relay it to every
/// other peer with that peer's sequence number (after the noise, if any: dropped, duplicated
/// and CRC-failed frames, delayed packets relayed when due, damaged datagrams; nothing while
/// the bus is off).
fn relay(
    socket: &UdpSocket,
    mut peers: Vec<Peer>,
    noise_config: HubNoise,
    commands: &Receiver<Control>,
    stop: &AtomicBool,
    stats: &Mutex<HubStats>,
) {
    let (mut noise_config, mut corruption) = (noise_config, HubCorruption::NONE);
    let mut noise = noise_for(noise_config, corruption);
    peers.reserve_exact(MAX_HUB_PEERS.saturating_sub(peers.len()));
    let mut buf = vec![0u8; MAX_DATAGRAM];
    // Room for every frame of a full datagram twice (duplicates).
    let mut noisy = vec![0u8; 2 * MAX_DATAGRAM];
    let mut delayed: Vec<Delayed> = Vec::new();
    let mut local = HubStats {
        peers: peers.len(),
        ..HubStats::default()
    };
    while !stop.load(Ordering::Acquire) {
        while let Ok(c) = commands.try_recv() {
            let reconfigure = !matches!(c, Control::BusOff(_));
            match c {
                Control::Noise(n) => noise_config = n,
                Control::Corruption(c) => corruption = c,
                Control::BusOff(off) => {
                    if off != local.bus_off {
                        if off {
                            broadcast(
                                socket,
                                &mut peers,
                                &[ErrorFrame::BUS_OFF.to_frame()],
                                &mut local,
                            );
                            delayed.clear();
                        } else {
                            broadcast(
                                socket,
                                &mut peers,
                                &[ErrorFrame::RESTARTED.to_frame()],
                                &mut local,
                            );
                        }
                        local.bus_off = off;
                    }
                }
            }
            if reconfigure {
                noise = noise_for(noise_config, corruption);
            }
            publish(stats, local);
        }
        // Relay what is due, then wait at most until the next one is.
        if !delayed.is_empty() {
            let now = Instant::now();
            let mut i = 0;
            while i < delayed.len() {
                if delayed[i].due <= now {
                    let mut d = delayed.swap_remove(i);
                    if let Some(src) = peers.iter().position(|p| p.addr == d.src) {
                        relay_to_others(socket, &mut peers, src, &mut d.bytes, &mut local);
                    }
                } else {
                    i += 1;
                }
            }
            let next = delayed.iter().map(|d| d.due).min();
            let wait = next.map_or(Duration::from_millis(20), |due| {
                due.saturating_duration_since(Instant::now())
                    .clamp(Duration::from_micros(100), Duration::from_millis(20))
            });
            let _ = socket.set_read_timeout(Some(wait));
            publish(stats, local);
        } else if noise.is_some() {
            let _ = socket.set_read_timeout(Some(Duration::from_millis(20)));
        }
        let (n, from) = match socket.recv_from(&mut buf) {
            Ok(v) => v,
            Err(_) => continue, // timeout (to check `stop`), or ICMP noise from a dead peer
        };
        let Ok(packet) = cannelloni::decode_packet(&buf[..n]) else {
            local.malformed_packets += 1;
            publish(stats, local);
            continue;
        };
        let header = packet.header();
        let src = match peers.iter().position(|p| p.addr == from) {
            Some(i) => i,
            None if peers.len() < MAX_HUB_PEERS => {
                peers.push(Peer {
                    addr: from,
                    tx_seq: 0,
                    rx_seq: SeqTracker::default(),
                });
                local.peers = peers.len();
                peers.len() - 1
            }
            None => {
                local.refused_peers += 1;
                publish(stats, local);
                continue;
            }
        };
        if header.count > 0 {
            local.packets_in += 1;
            local.lost_packets += peers[src].rx_seq.observe(header.seq);
            if local.bus_off {
                local.bus_off_dropped += u64::from(header.count);
                publish(stats, local);
                continue;
            }
            match noise.as_mut() {
                None => relay_to_others(socket, &mut peers, src, &mut buf[..n], &mut local),
                Some(noise) => {
                    if let Ok((mut m, applied)) = noise.apply(&packet, &mut noisy) {
                        local.noise_dropped += applied.dropped;
                        local.noise_duplicated += applied.duplicated;
                        local.crc_errors += applied.crc_errors;
                        let has_frames = m > HEADER_LEN && noisy[3..5] != [0, 0];
                        if has_frames && noise.damage_next() {
                            local.damaged_datagrams += 1;
                            m = noise.damage(&mut noisy, m);
                        }
                        if applied.delay {
                            local.noise_delayed += 1;
                            delayed.push(Delayed {
                                due: Instant::now() + noise.delay(),
                                src: from,
                                bytes: noisy[..m].to_vec(),
                            });
                        } else if has_frames {
                            relay_to_others(socket, &mut peers, src, &mut noisy[..m], &mut local);
                        }
                    }
                }
            }
        }
        publish(stats, local);
    }
}

/// Sends `packet` to every peer but `src`, each with its own next sequence number.
fn relay_to_others(
    socket: &UdpSocket,
    peers: &mut [Peer],
    src: usize,
    packet: &mut [u8],
    local: &mut HubStats,
) {
    for (i, p) in peers.iter_mut().enumerate() {
        if i == src {
            continue;
        }
        packet[2] = p.tx_seq;
        match socket.send_to(packet, p.addr) {
            Ok(_) => {
                p.tx_seq = p.tx_seq.wrapping_add(1);
                local.packets_out += 1;
            }
            Err(_) => local.send_errors += 1,
        }
    }
}

fn publish(stats: &Mutex<HubStats>, local: HubStats) {
    *stats.lock().unwrap_or_else(PoisonError::into_inner) = local;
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
