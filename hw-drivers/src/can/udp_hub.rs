//! The [`UdpHub`]: the relay that makes the [`UdpEndpoint`](super::UdpEndpoint)s registered
//! with it one simulated CAN bus (the topology, and bridging to a real interface with
//! cannelloni, are in the [`udp_bus`](super::udp_bus) docs), with seeded noise
//! ([`HubNoise`], [`HubCorruption`]) and a bus-off switch for fault tests.
//!
//! A simulation of the wire, so it is a test double: behind the `sim` feature, out of the arm
//! computer's build, which talks to real buses (SocketCAN, or a cannelloni gateway through a
//! `UdpEndpoint`).

use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{Receiver, Sender, channel};
use std::sync::{Arc, Mutex, PoisonError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use super::cannelloni::{self, HEADER_LEN, MAX_FRAME_LEN};
use super::error::CanError;
use super::frame::{CanFrame, ErrorFrame};
use super::hub_noise::{HubCorruption, HubNoise, Noise};
use super::udp_bus::{MAX_DATAGRAM, SeqTracker};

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
