//! An in-process virtual CAN bus with a bit-rate model and fault injection.
//!
//! [`VirtualBus`] is one simulated bus; [`VirtualBus::attach`] gives a [`VirtualEndpoint`] (a
//! node), which implements [`CanTransport`]. The model:
//!
//! - **Fan-out and order.** Every frame an endpoint sends is delivered to every *other* attached
//!   endpoint (and to the sender too if it asked for `receive_own`, like SocketCAN's
//!   `CAN_RAW_RECV_OWN_MSGS`), and all endpoints see all frames in one global order: the order
//!   the frames left the wire.
//! - **Arbitration.** Each endpoint has a FIFO transmit queue (like one SocketCAN socket). When
//!   the wire is idle, the head frames of all queues that are ready compete and the lowest
//!   arbitration id wins (ties: the earlier `send`). So a node's frames never overtake each other,
//!   and SYNC (0x080) beats PDOs queued at the same instant.
//! - **Bit rate.** With a [`BitRate`] configured, a frame occupies the wire for its stuffed bit
//!   count ([`wire_bits`](super::frame::wire_bits)) at that rate and is delivered when its last
//!   bit is sent; frames therefore arrive no faster than the bit rate allows, and
//!   [`BusStats::load`] reports the fraction of time the wire was busy. Without one, frames take
//!   no time (pure logic tests).
//! - **Faults** ([`FaultConfig`], per bus, seeded and deterministic): drop (the frame occupies
//!   the wire but no receiver gets it; the sender's own echo still arrives, as a transmit
//!   confirmation would), duplication (the frame is sent twice back to back, as after an error
//!   in the last EOF bit), undetected bit corruption (one payload bit flipped, same for every
//!   receiver), a fixed extra delivery delay, and bus-off (forced, or after N frames): queued
//!   and in-flight frames are discarded, every endpoint receives a bus-off error frame and
//!   `send` fails with [`CanError::BusOff`] until [`VirtualBus::recover`].
//! - **Time** comes from an injectable [`Clock`]. With [`MonotonicClock`] a `recv` with timeout
//!   sleeps on a condition variable until the next modelled delivery; with [`ManualClock`](super::ManualClock) it
//!   advances simulated time instead, so tests run in microseconds and are exactly repeatable.
//!
//! # Real-time behaviour
//!
//! Buffers (each endpoint's receive ring and transmit queue) are allocated by `attach`;
//! `send`, `recv` and `try_recv` never allocate afterwards (`tests/no_alloc.rs` proves it). They
//! take the bus's mutex for the duration of the model update (bounded by the frames that
//! complete in that interval). The virtual bus is a simulation and test tool: on a real robot
//! the SocketCAN backend takes its place.

use std::sync::{Arc, Condvar, Mutex, MutexGuard, PoisonError};
use std::time::Duration;

use super::clock::{Clock, MonotonicClock, saturating_ns};
use super::error::CanError;
use super::frame::{BitRate, BusState, CanFrame, ErrorFrame, Stuffing, arbitration_key};
use super::ring::Ring;
use super::transport::{CanTransport, Received, TimestampSource};

/// Configuration of a [`VirtualBus`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VirtualBusConfig {
    /// Bit rate of the modelled wire; `None`: frames take no time.
    pub bitrate: Option<BitRate>,
    /// How stuff bits are counted for frame durations.
    pub stuffing: Stuffing,
    /// Whether CAN FD frames are accepted (otherwise `send` refuses them).
    pub fd_enabled: bool,
    /// Fault injection (none by default).
    pub faults: FaultConfig,
    /// Seed of the fault-injection random number generator.
    pub seed: u64,
}

impl Default for VirtualBusConfig {
    /// Classic CAN at 1 Mbit/s, exact stuffing, no faults, seed 0.
    fn default() -> Self {
        Self {
            bitrate: Some(BitRate::MBIT_1),
            stuffing: Stuffing::Exact,
            fd_enabled: false,
            faults: FaultConfig::NONE,
            seed: 0,
        }
    }
}

impl VirtualBusConfig {
    fn validate(&self) -> Result<(), CanError> {
        if let Some(b) = self.bitrate {
            if b.nominal_bps == 0 || b.data_bps == 0 {
                return Err(CanError::InvalidConfig("bit rates must be > 0"));
            }
        }
        self.faults.validate()
    }
}

/// Faults injected into every frame on a bus. Probabilities are per transmitted frame, in
/// `[0, 1]`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FaultConfig {
    /// Probability that a frame is lost for all receivers.
    pub drop_probability: f64,
    /// Probability that a frame is transmitted twice in a row (the copy is not duplicated again).
    pub duplicate_probability: f64,
    /// Probability that one random payload bit is flipped (frames without payload are spared).
    pub corrupt_probability: f64,
    /// Extra delay between a frame leaving the wire and its delivery.
    pub delay: Duration,
    /// Go bus-off right after this many frames have been transmitted on the bus (counting from
    /// its creation); `None`: never by itself.
    pub bus_off_after_frames: Option<u64>,
}

impl FaultConfig {
    /// No faults.
    pub const NONE: Self = Self {
        drop_probability: 0.0,
        duplicate_probability: 0.0,
        corrupt_probability: 0.0,
        delay: Duration::ZERO,
        bus_off_after_frames: None,
    };

    fn validate(&self) -> Result<(), CanError> {
        let ok = |p: f64| (0.0..=1.0).contains(&p);
        if ok(self.drop_probability)
            && ok(self.duplicate_probability)
            && ok(self.corrupt_probability)
        {
            Ok(())
        } else {
            Err(CanError::InvalidConfig(
                "fault probabilities must be within [0, 1]",
            ))
        }
    }
}

impl Default for FaultConfig {
    fn default() -> Self {
        Self::NONE
    }
}

/// Configuration of one [`VirtualEndpoint`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct EndpointConfig {
    /// Frames the receive ring holds (>= 1); further deliveries are dropped and counted in
    /// [`BusStats::rx_overflows`] (like a socket receive buffer overflowing).
    pub rx_capacity: usize,
    /// Frames the transmit queue holds (>= 1); `send` beyond that fails with
    /// [`CanError::TxQueueFull`].
    pub tx_capacity: usize,
    /// Also deliver this endpoint's own frames to itself (CAN loopback).
    pub receive_own: bool,
}

impl Default for EndpointConfig {
    /// 1024 receive slots, 256 transmit slots, no own frames.
    fn default() -> Self {
        Self {
            rx_capacity: 1024,
            tx_capacity: 256,
            receive_own: false,
        }
    }
}

/// Counters of a bus since its creation or [`VirtualBus::reset_stats`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct BusStats {
    /// Frames accepted by `send`.
    pub queued: u64,
    /// Frames that completed on the wire (duplicates included).
    pub transmitted: u64,
    /// Frames lost by fault injection.
    pub dropped: u64,
    /// Frames transmitted a second time by fault injection.
    pub duplicated: u64,
    /// Frames delivered with a flipped bit.
    pub corrupted: u64,
    /// Frames discarded (queued or on the wire) when the bus went bus-off.
    pub aborted: u64,
    /// Deliveries lost because a receiver's ring was full.
    pub rx_overflows: u64,
    /// Time the wire was busy, ns (a frame being sent counts up to now).
    pub busy_ns: u64,
    /// Time covered by these counters, ns.
    pub elapsed_ns: u64,
}

impl BusStats {
    /// Measured bus load: busy time / elapsed time, in `[0, 1]` (0 when no time elapsed).
    pub fn load(&self) -> f64 {
        if self.elapsed_ns == 0 {
            0.0
        } else {
            self.busy_ns as f64 / self.elapsed_ns as f64
        }
    }
}

/// SplitMix64: tiny, fast, and its sequence is fixed forever (unlike a library's default RNG).
#[derive(Clone, Copy, Debug)]
struct SplitMix64(u64);

impl SplitMix64 {
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// `true` with probability `p` (never draws when `p` is 0, so enabling one fault does not
    /// change another's sequence... as long as the enabled set stays the same).
    fn chance(&mut self, p: f64) -> bool {
        if p <= 0.0 {
            return false;
        }
        ((self.next_u64() >> 11) as f64) * (1.0 / (1u64 << 53) as f64) < p
    }

    /// Uniform in `0..n` (`n > 0`).
    fn below(&mut self, n: u64) -> u64 {
        ((u128::from(self.next_u64()) * u128::from(n)) >> 64) as u64
    }
}

/// A frame waiting in a transmit queue.
#[derive(Clone, Copy, Debug, Default)]
struct Pending {
    /// When it was queued (bus clock, ns); it cannot start before.
    submit_ns: u64,
    /// Global send order, breaks arbitration ties.
    seq: u64,
    /// Arbitration priority, lower wins.
    key: u32,
    /// Slot index of the sender.
    sender: usize,
    frame: CanFrame,
    /// This is the fault-injected second copy.
    is_duplicate: bool,
}

/// The frame on the wire.
#[derive(Clone, Copy, Debug)]
struct OnWire {
    tx: Pending,
    start_ns: u64,
    end_ns: u64,
}

/// A frame in a receive ring, visible once the clock reaches `at_ns`.
#[derive(Clone, Copy, Debug, Default)]
struct Delivery {
    at_ns: u64,
    frame: CanFrame,
}

/// One attached endpoint's buffers.
#[derive(Debug)]
struct Slot {
    rx: Ring<Delivery>,
    tx: Ring<Pending>,
    receive_own: bool,
    /// Latest `at_ns` pushed into `rx` (deliveries are kept in time order).
    last_at_ns: u64,
    state: BusState,
}

impl Slot {
    fn deliver(&mut self, at_ns: u64, frame: CanFrame, stats: &mut BusStats) {
        let at_ns = at_ns.max(self.last_at_ns);
        if self.rx.push(Delivery { at_ns, frame }).is_ok() {
            self.last_at_ns = at_ns;
        } else {
            stats.rx_overflows += 1;
        }
    }
}

/// Where the next frame to transmit comes from.
#[derive(Clone, Copy, Debug)]
enum Source {
    Retransmit,
    Slot(usize),
}

/// The mutable model, behind the bus mutex.
#[derive(Debug)]
struct Core {
    /// Endpoint buffers by endpoint index; `None` once detached.
    slots: Vec<Option<Slot>>,
    on_wire: Option<OnWire>,
    /// A fault-injected duplicate, sent before anything else.
    retransmit: Option<Pending>,
    /// When the wire became idle.
    bus_free_at_ns: u64,
    /// Latest clock reading used (the model never goes back in time).
    last_now_ns: u64,
    next_seq: u64,
    rng: SplitMix64,
    faults: FaultConfig,
    bus_off: bool,
    /// Frames transmitted since creation (for `bus_off_after_frames`; not reset by stats).
    lifetime_transmitted: u64,
    stats: BusStats,
    stats_since_ns: u64,
}

impl Core {
    fn now(&mut self, clock: &dyn Clock) -> u64 {
        let now = clock.now_ns().max(self.last_now_ns);
        self.last_now_ns = now;
        now
    }

    /// Runs the model up to `now`: completes frames whose last bit was sent, starts the next.
    fn advance(&mut self, now: u64, cfg: &VirtualBusConfig) {
        loop {
            if let Some(w) = self.on_wire {
                if w.end_ns > now {
                    return;
                }
                self.on_wire = None;
                self.bus_free_at_ns = w.end_ns;
                self.complete(w);
                continue;
            }
            if self.bus_off {
                return;
            }
            let Some((source, start)) = self.next_start() else {
                return;
            };
            if start > now {
                return;
            }
            let tx = match source {
                Source::Retransmit => self.retransmit.take(),
                Source::Slot(i) => self.slots[i].as_mut().and_then(|s| s.tx.pop()),
            };
            let Some(tx) = tx else { return };
            let duration = cfg
                .bitrate
                .map_or(0, |b| b.frame_duration_ns(&tx.frame, cfg.stuffing));
            self.on_wire = Some(OnWire {
                tx,
                start_ns: start,
                end_ns: start + duration,
            });
        }
    }

    /// The frame that wins the next arbitration and when it starts (not before `now` matters:
    /// the caller compares).
    fn next_start(&self) -> Option<(Source, u64)> {
        if let Some(r) = self.retransmit {
            return Some((Source::Retransmit, self.bus_free_at_ns.max(r.submit_ns)));
        }
        let heads = || {
            self.slots
                .iter()
                .enumerate()
                .filter_map(|(i, s)| s.as_ref().and_then(|s| s.tx.peek()).map(|p| (i, p)))
        };
        let earliest = heads().map(|(_, p)| p.submit_ns).min()?;
        let start = self.bus_free_at_ns.max(earliest);
        let (winner, _) = heads()
            .filter(|(_, p)| p.submit_ns <= start)
            .min_by_key(|(_, p)| (p.key, p.seq))?;
        Some((Source::Slot(winner), start))
    }

    /// The frame `w` finished on the wire: apply faults, fan out.
    fn complete(&mut self, w: OnWire) {
        self.stats.transmitted += 1;
        // Only the part inside the current stats window counts.
        self.stats.busy_ns += w.end_ns - w.start_ns.max(self.stats_since_ns).min(w.end_ns);
        self.lifetime_transmitted += 1;
        let f = self.faults;
        let original = w.tx.frame;
        let dropped = self.rng.chance(f.drop_probability);
        let mut frame = original;
        if !dropped && frame.data_len() > 0 && self.rng.chance(f.corrupt_probability) {
            let bit = self.rng.below(8 * frame.data_len() as u64) as usize;
            frame.flip_payload_bit(bit);
            self.stats.corrupted += 1;
        }
        if dropped {
            self.stats.dropped += 1;
        }
        let at_ns = w.end_ns + saturating_ns(f.delay);
        for (i, slot) in self.slots.iter_mut().enumerate() {
            let Some(slot) = slot else { continue };
            if i == w.tx.sender {
                // The echo confirms the transmission: once, even for a duplicated frame.
                if slot.receive_own && !w.tx.is_duplicate {
                    slot.deliver(at_ns, original, &mut self.stats);
                }
            } else if !dropped {
                slot.deliver(at_ns, frame, &mut self.stats);
            }
        }
        if !w.tx.is_duplicate && self.rng.chance(f.duplicate_probability) {
            self.stats.duplicated += 1;
            self.retransmit = Some(Pending {
                submit_ns: w.end_ns,
                is_duplicate: true,
                ..w.tx
            });
        }
        if f.bus_off_after_frames == Some(self.lifetime_transmitted) {
            self.enter_bus_off(w.end_ns);
        }
    }

    fn enter_bus_off(&mut self, at_ns: u64) {
        if self.bus_off {
            return;
        }
        self.bus_off = true;
        self.stats.aborted += u64::from(self.on_wire.take().is_some());
        self.stats.aborted += u64::from(self.retransmit.take().is_some());
        let frame = ErrorFrame::BUS_OFF.to_frame();
        for slot in self.slots.iter_mut().flatten() {
            self.stats.aborted += slot.tx.len() as u64;
            slot.tx.clear();
            slot.state = BusState::BusOff;
            slot.deliver(at_ns, frame, &mut self.stats);
        }
    }

    fn inject(&mut self, at_ns: u64, error: ErrorFrame) {
        let frame = error.to_frame();
        let state = error.implied_state();
        for slot in self.slots.iter_mut().flatten() {
            if let Some(s) = state {
                slot.state = s;
            }
            slot.deliver(at_ns, frame, &mut self.stats);
        }
    }

    /// The earliest future instant at which endpoint `idx` may have something to receive.
    fn next_event_ns(&self, idx: usize) -> Option<u64> {
        let rx = self.slots[idx]
            .as_ref()
            .and_then(|s| s.rx.peek())
            .map(|d| d.at_ns);
        let wire = self.on_wire.map(|w| w.end_ns);
        let start = if self.on_wire.is_none() && !self.bus_off {
            self.next_start().map(|(_, t)| t)
        } else {
            None
        };
        [rx, wire, start].into_iter().flatten().min()
    }

    fn pop_ready(&mut self, idx: usize, now: u64) -> Result<Option<Received>, CanError> {
        let slot = self.slots[idx].as_mut().ok_or(CanError::Closed)?;
        match slot.rx.peek() {
            Some(d) if d.at_ns <= now => {
                let d = slot.rx.pop().ok_or(CanError::Closed)?;
                Ok(Some(Received {
                    frame: d.frame,
                    timestamp_ns: d.at_ns,
                    timestamp_source: TimestampSource::Modelled,
                }))
            }
            _ => Ok(None),
        }
    }

    fn stats(&self, now: u64) -> BusStats {
        let mut s = self.stats;
        if let Some(w) = self.on_wire {
            s.busy_ns += now.saturating_sub(w.start_ns.max(self.stats_since_ns));
        }
        s.elapsed_ns = now - self.stats_since_ns;
        s
    }
}

/// Shared by the bus handle and its endpoints.
#[derive(Debug)]
struct Inner {
    config: VirtualBusConfig,
    clock: Arc<dyn Clock>,
    core: Mutex<Core>,
    /// Signalled whenever something is queued or injected.
    changed: Condvar,
}

impl Inner {
    fn lock(&self) -> MutexGuard<'_, Core> {
        self.core.lock().unwrap_or_else(PoisonError::into_inner)
    }

    /// Locks and brings the model up to date; returns the guard and the current time.
    fn lock_now(&self) -> (MutexGuard<'_, Core>, u64) {
        let mut core = self.lock();
        let now = core.now(&*self.clock);
        core.advance(now, &self.config);
        (core, now)
    }
}

/// An in-process virtual CAN bus (see the [module docs](self)). Cheap to clone: clones are
/// handles to the same bus.
#[derive(Clone, Debug)]
pub struct VirtualBus {
    inner: Arc<Inner>,
}

impl VirtualBus {
    /// A bus on the real monotonic clock.
    ///
    /// # Errors
    /// [`CanError::InvalidConfig`] for a zero bit rate or a probability outside `[0, 1]`.
    pub fn new(config: VirtualBusConfig) -> Result<Self, CanError> {
        Self::with_clock(config, Arc::new(MonotonicClock::new()))
    }

    /// A bus on `clock` (typically a shared [`ManualClock`](super::ManualClock) in tests).
    ///
    /// # Errors
    /// As [`VirtualBus::new`].
    pub fn with_clock(config: VirtualBusConfig, clock: Arc<dyn Clock>) -> Result<Self, CanError> {
        config.validate()?;
        let now = clock.now_ns();
        let core = Core {
            slots: Vec::new(),
            on_wire: None,
            retransmit: None,
            bus_free_at_ns: now,
            last_now_ns: now,
            next_seq: 0,
            rng: SplitMix64(config.seed),
            faults: config.faults,
            bus_off: false,
            lifetime_transmitted: 0,
            stats: BusStats::default(),
            stats_since_ns: now,
        };
        Ok(Self {
            inner: Arc::new(Inner {
                config,
                clock,
                core: Mutex::new(core),
                changed: Condvar::new(),
            }),
        })
    }

    /// Attaches an endpoint with [`EndpointConfig::default`].
    pub fn attach(&self) -> VirtualEndpoint {
        self.attach_with(EndpointConfig::default())
            .unwrap_or_else(|_| unreachable!("the default endpoint config is valid"))
    }

    /// Attaches an endpoint (allocates its buffers; not for the cyclic path). It receives frames
    /// that complete on the wire from now on.
    ///
    /// # Errors
    /// [`CanError::InvalidConfig`] for a zero capacity.
    pub fn attach_with(&self, config: EndpointConfig) -> Result<VirtualEndpoint, CanError> {
        if config.rx_capacity == 0 || config.tx_capacity == 0 {
            return Err(CanError::InvalidConfig("endpoint capacities must be >= 1"));
        }
        let (mut core, _) = self.inner.lock_now();
        let state = if core.bus_off {
            BusState::BusOff
        } else {
            BusState::ErrorActive
        };
        let slot = Slot {
            rx: Ring::new(config.rx_capacity),
            tx: Ring::new(config.tx_capacity),
            receive_own: config.receive_own,
            last_at_ns: 0,
            state,
        };
        let index = match core.slots.iter().position(Option::is_none) {
            Some(i) => {
                core.slots[i] = Some(slot);
                i
            }
            None => {
                core.slots.push(Some(slot));
                core.slots.len() - 1
            }
        };
        Ok(VirtualEndpoint {
            inner: Arc::clone(&self.inner),
            index,
        })
    }

    /// The bus configuration.
    pub fn config(&self) -> &VirtualBusConfig {
        &self.inner.config
    }

    /// The bus clock.
    pub fn clock(&self) -> &Arc<dyn Clock> {
        &self.inner.clock
    }

    /// Counters and measured load, brought up to the current time.
    pub fn stats(&self) -> BusStats {
        let (core, now) = self.inner.lock_now();
        core.stats(now)
    }

    /// Restarts the counters (and the load measurement window) now.
    pub fn reset_stats(&self) {
        let (mut core, now) = self.inner.lock_now();
        core.stats = BusStats::default();
        // A frame on the wire now counts only from now on (see `Core::stats`, `Core::complete`).
        core.stats_since_ns = now;
    }

    /// Replaces the fault configuration (takes effect for frames completing from now on).
    ///
    /// # Errors
    /// [`CanError::InvalidConfig`] for a probability outside `[0, 1]`.
    pub fn set_faults(&self, faults: FaultConfig) -> Result<(), CanError> {
        faults.validate()?;
        let (mut core, _) = self.inner.lock_now();
        core.faults = faults;
        Ok(())
    }

    /// Forces the bus off now: queued and in-flight frames are discarded, every endpoint
    /// receives a bus-off error frame, `send` fails with [`CanError::BusOff`].
    pub fn force_bus_off(&self) {
        let (mut core, now) = self.inner.lock_now();
        core.enter_bus_off(now);
        drop(core);
        self.inner.changed.notify_all();
    }

    /// Ends a bus-off: every endpoint receives a "restarted" error frame; sending works again.
    /// No effect if the bus is not off.
    pub fn recover(&self) {
        let (mut core, now) = self.inner.lock_now();
        if !core.bus_off {
            return;
        }
        core.bus_off = false;
        core.bus_free_at_ns = core.bus_free_at_ns.max(now);
        core.inject(now, ErrorFrame::RESTARTED);
        drop(core);
        self.inner.changed.notify_all();
    }

    /// `true` while the bus is off.
    pub fn is_bus_off(&self) -> bool {
        self.inner.lock_now().0.bus_off
    }

    /// Delivers an error frame to every endpoint now (e.g. an error-passive warning); their
    /// [`CanTransport::bus_state`] follows what it implies. A bus-off report here is only a
    /// report: use [`VirtualBus::force_bus_off`] to stop traffic.
    pub fn inject_error(&self, error: ErrorFrame) {
        let (mut core, now) = self.inner.lock_now();
        core.inject(now, error);
        drop(core);
        self.inner.changed.notify_all();
    }

    /// `true` when no frame is queued or on the wire.
    pub fn is_idle(&self) -> bool {
        let (core, _) = self.inner.lock_now();
        core.on_wire.is_none()
            && core.retransmit.is_none()
            && core.slots.iter().flatten().all(|s| s.tx.len() == 0)
    }
}

/// One node on a [`VirtualBus`]; detaches when dropped.
#[derive(Debug)]
pub struct VirtualEndpoint {
    inner: Arc<Inner>,
    /// Index of this endpoint's slot.
    index: usize,
}

impl VirtualEndpoint {
    /// A small number identifying this endpoint on its bus (slots of dropped endpoints are
    /// reused).
    pub fn index(&self) -> usize {
        self.index
    }

    /// Frames delivered to this endpoint and not yet received (including ones still "in
    /// flight" because of an injected delay).
    pub fn queued_rx(&self) -> usize {
        let (core, _) = self.inner.lock_now();
        core.slots[self.index].as_ref().map_or(0, |s| s.rx.len())
    }
}

impl Drop for VirtualEndpoint {
    fn drop(&mut self) {
        let mut core = self.inner.lock();
        core.slots[self.index] = None;
    }
}

impl CanTransport for VirtualEndpoint {
    /// Queues the frame in this endpoint's FIFO transmit queue. Real-time: no allocation; takes
    /// the bus mutex briefly.
    fn send(&mut self, frame: &CanFrame) -> Result<(), CanError> {
        if frame.is_error_frame() {
            return Err(CanError::ErrorFrameNotSendable);
        }
        if frame.is_fd() && !self.inner.config.fd_enabled {
            return Err(CanError::FdNotEnabled);
        }
        let (mut core, now) = self.inner.lock_now();
        if core.bus_off {
            return Err(CanError::BusOff);
        }
        let seq = core.next_seq;
        let pending = Pending {
            submit_ns: now,
            seq,
            key: arbitration_key(frame),
            sender: self.index,
            frame: *frame,
            is_duplicate: false,
        };
        let slot = core.slots[self.index].as_mut().ok_or(CanError::Closed)?;
        let capacity = slot.tx.capacity();
        slot.tx
            .push(pending)
            .map_err(|_| CanError::TxQueueFull { capacity })?;
        core.next_seq += 1;
        core.stats.queued += 1;
        core.advance(now, &self.inner.config);
        drop(core);
        self.inner.changed.notify_all();
        Ok(())
    }

    /// Waits for the next delivery. On a real clock it sleeps on a condition variable until the
    /// next modelled delivery or the deadline; on a [`ManualClock`](super::ManualClock) it advances simulated time
    /// to the earlier of the two instead of sleeping. Real-time: no allocation.
    fn recv(&mut self, timeout: Duration) -> Result<Option<Received>, CanError> {
        let inner = &*self.inner;
        let (mut core, start) = inner.lock_now();
        let deadline = start.saturating_add(saturating_ns(timeout));
        loop {
            let now = core.now(&*inner.clock);
            core.advance(now, &inner.config);
            if let Some(r) = core.pop_ready(self.index, now)? {
                return Ok(Some(r));
            }
            if now >= deadline {
                return Ok(None);
            }
            let wake = core
                .next_event_ns(self.index)
                .map_or(deadline, |t| t.min(deadline));
            if let Some(manual) = inner.clock.as_manual() {
                manual.advance_to(wake.max(now + 1));
            } else {
                let wait = Duration::from_nanos(wake.saturating_sub(now).max(1));
                core = inner
                    .changed
                    .wait_timeout(core, wait)
                    .unwrap_or_else(PoisonError::into_inner)
                    .0;
            }
        }
    }

    /// The next delivery whose time has come. Real-time: no allocation, no waiting (takes the
    /// bus mutex briefly).
    fn try_recv(&mut self) -> Result<Option<Received>, CanError> {
        let (mut core, now) = self.inner.lock_now();
        core.pop_ready(self.index, now)
    }

    /// `BusOff` while the bus is off; otherwise what the last injected error frame implied
    /// (`ErrorActive` by default).
    fn bus_state(&self) -> BusState {
        let (core, _) = self.inner.lock_now();
        core.slots[self.index]
            .as_ref()
            .map_or(BusState::BusOff, |s| s.state)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::can::ManualClock;

    fn manual_bus(config: VirtualBusConfig) -> (VirtualBus, Arc<ManualClock>) {
        let clock = Arc::new(ManualClock::new(0));
        let bus = VirtualBus::with_clock(config, clock.clone()).unwrap();
        (bus, clock)
    }

    fn frame(id: u16, data: &[u8]) -> CanFrame {
        CanFrame::standard(id, data).unwrap()
    }

    #[test]
    fn arbitration_prefers_low_ids_across_nodes_but_keeps_node_fifo() {
        let (bus, _clock) = manual_bus(VirtualBusConfig::default());
        let mut a = bus.attach();
        let mut b = bus.attach();
        let mut rx = bus.attach();
        // `a` occupies the wire first; meanwhile `a` queues 0x700 then 0x100, `b` queues 0x080.
        a.send(&frame(0x600, &[0])).unwrap();
        a.send(&frame(0x700, &[1])).unwrap();
        a.send(&frame(0x100, &[2])).unwrap();
        b.send(&frame(0x080, &[3])).unwrap();
        let mut ids = Vec::new();
        while let Some(r) = rx.recv(Duration::from_millis(10)).unwrap() {
            ids.push(r.frame.id().as_raw());
        }
        // 0x080 (b's head) beats 0x700 (a's head); a's 0x100 must wait behind a's 0x700.
        assert_eq!(ids, [0x600, 0x080, 0x700, 0x100]);
    }

    #[test]
    fn rejects_what_a_classic_bus_cannot_carry() {
        let (bus, _clock) = manual_bus(VirtualBusConfig::default());
        let mut a = bus.attach();
        let fd = CanFrame::new_fd(
            crate::can::CanId::standard(1).unwrap(),
            &[0; 12],
            Default::default(),
        )
        .unwrap();
        assert!(matches!(a.send(&fd), Err(CanError::FdNotEnabled)));
        assert!(matches!(
            a.send(&ErrorFrame::BUS_OFF.to_frame()),
            Err(CanError::ErrorFrameNotSendable)
        ));
        let bad = FaultConfig {
            drop_probability: 1.5,
            ..FaultConfig::NONE
        };
        assert!(matches!(
            bus.set_faults(bad),
            Err(CanError::InvalidConfig(_))
        ));
    }

    #[test]
    fn tx_queue_full_is_reported() {
        let (bus, _clock) = manual_bus(VirtualBusConfig::default());
        let mut a = bus
            .attach_with(EndpointConfig {
                tx_capacity: 2,
                ..Default::default()
            })
            .unwrap();
        a.send(&frame(1, &[])).unwrap(); // goes on the wire at once
        a.send(&frame(2, &[])).unwrap();
        a.send(&frame(3, &[])).unwrap();
        assert!(matches!(
            a.send(&frame(4, &[])),
            Err(CanError::TxQueueFull { capacity: 2 })
        ));
    }

    #[test]
    fn rx_overflow_is_counted() {
        let (bus, clock) = manual_bus(VirtualBusConfig {
            bitrate: None,
            ..Default::default()
        });
        let mut a = bus.attach();
        let _slow = bus
            .attach_with(EndpointConfig {
                rx_capacity: 3,
                ..Default::default()
            })
            .unwrap();
        for i in 0..5 {
            a.send(&frame(i, &[])).unwrap();
        }
        clock.advance(Duration::from_millis(1));
        assert_eq!(bus.stats().rx_overflows, 2);
    }

    #[test]
    fn detached_endpoints_receive_nothing_and_slots_are_reused() {
        let (bus, _clock) = manual_bus(VirtualBusConfig::default());
        let mut a = bus.attach();
        let b = bus.attach();
        let b_index = b.index();
        drop(b);
        a.send(&frame(1, &[])).unwrap();
        let c = bus.attach();
        assert_eq!(c.index(), b_index);
        assert_eq!(c.queued_rx(), 0);
    }
}
