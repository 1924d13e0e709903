//! The chunk inbox: checks an arriving [`ActionChunk`] and copies it into a preallocated ring of
//! chunk slots.
//!
//! rt-core is the last word on what it executes: the protocol layer validates chunks too, but the
//! inbox checks again (shape, dimension and action space, policy rate, finite values, value
//! bounds, sequence numbers per source, staleness and age) and rejects with a typed
//! [`Rejection`] and a counter, never a panic.
//!
//! Time is the policy tick (an integer, 50 Hz by default): action `i` of a chunk is meant for
//! tick `t_obs + i`. The inbox reads no clock; the caller passes the current policy tick.
//!
//! **Real-time safety**: [`Inbox::new`] allocates the ring (once). Every other method is
//! real-time safe: no allocation, no locks, no system calls, bounded time (`O(K * D)` for
//! [`Inbox::accept`], `O(S)` at most for the rest).

use vca_protocol::msg::{ActionChunk, ActionSpace, RejectionCounters};

/// How many chunk sources (worker processes, told apart by `model_id`) the inbox tracks
/// sequence numbers for. A source beyond this evicts the least recently accepted one.
pub const MAX_SOURCES: usize = 4;

/// What the inbox accepts: the robot's action layout and the staleness rule.
#[derive(Debug, Clone, PartialEq)]
pub struct InboxConfig<const D: usize> {
    /// The robot's action dimension (values per action), `1..=D`.
    pub dim: usize,
    /// The robot's action space; a chunk in another space is rejected.
    pub action_space: ActionSpace,
    /// The policy rate, Hz; a chunk at another rate (more than 0.1 % off) is rejected, since its
    /// action `i` would not be meant for tick `t_obs + i`.
    pub policy_rate_hz: f64,
    /// Largest accepted age on arrival, policy ticks: a chunk with `now - t_obs > max_age_ticks`
    /// is rejected as stale even if some of its actions are still ahead.
    pub max_age_ticks: u64,
    /// Per-dimension lower bound for action values (rad for joints, 0 for a gripper); a chunk with
    /// a value below it is rejected as out of range. `f32::NEG_INFINITY` disables the check.
    pub lower: [f32; D],
    /// Per-dimension upper bound for action values (rad, 1 for a gripper); as `lower`.
    pub upper: [f32; D],
    /// Take a chunk whose `seq` is not above its source's last one as a **restart** of that
    /// source (accepted, counted in [`InboxCounters::restarts`]) when its `t_obs` is strictly
    /// newer than the source's last accepted `t_obs`. A worker's `seq` and `t_obs` both increase
    /// within one run, so a replayed, duplicated or reordered chunk (never newer) is still
    /// rejected, while a worker restarted with the same `model_id` (its `seq` back at 0) is not
    /// locked out. With `false`, only [`Inbox::forget_sources`] lets it back in.
    pub accept_restarts: bool,
}

impl<const D: usize> InboxConfig<D> {
    /// A configuration for `dim` values per action in `action_space` at `policy_rate_hz`, with a
    /// maximum age of 50 ticks (1 s at 50 Hz), no value bounds, and restarts accepted.
    pub fn new(dim: usize, action_space: ActionSpace, policy_rate_hz: f64) -> Self {
        Self {
            dim,
            action_space,
            policy_rate_hz,
            max_age_ticks: 50,
            lower: [f32::NEG_INFINITY; D],
            upper: [f32::INFINITY; D],
            accept_restarts: true,
        }
    }
}

/// Why a chunk was rejected. Each maps onto one field of [`RejectionCounters`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Rejection {
    /// `actions.len() != length * dim`, or `length == 0` (counted as `malformed`).
    Malformed,
    /// The chunk is longer than the inbox's slot capacity `K` (counted as `malformed`).
    TooLong {
        /// The chunk's length.
        length: u32,
        /// The slot capacity.
        capacity: usize,
    },
    /// The chunk's policy rate is not the robot's (counted as `malformed`).
    WrongRate,
    /// `t_obs` lies after the current tick: no observation of that tick exists yet (counted as
    /// `malformed`).
    FromTheFuture {
        /// The chunk's `t_obs`.
        t_obs: u64,
        /// The current policy tick.
        now: u64,
    },
    /// The action dimension is not the robot's (counted as `wrong_dimension`).
    WrongDimension {
        /// The robot's dimension.
        expected: usize,
        /// The chunk's.
        got: u32,
    },
    /// The action space is not the robot's (counted as `wrong_dimension`).
    WrongActionSpace,
    /// A NaN or infinite value at flat index `index` of `actions` (counted as `non_finite`).
    NonFinite {
        /// Flat index into `actions`.
        index: usize,
    },
    /// A value outside the configured bounds at flat index `index` (counted as `out_of_range`).
    OutOfRange {
        /// Flat index into `actions`.
        index: usize,
    },
    /// The same `seq` as the last accepted chunk of this source, not observed later (counted as
    /// `duplicate`).
    Duplicate {
        /// The repeated sequence number.
        seq: u64,
    },
    /// A `seq` below the last accepted one of this source without a newer `t_obs` (else it is
    /// a restart, see [`InboxConfig::accept_restarts`]), or a `t_obs` before the newest stored
    /// chunk's (counted as `out_of_order`).
    OutOfOrder {
        /// The chunk's sequence number.
        seq: u64,
        /// The last accepted sequence number of this source.
        last: u64,
    },
    /// Every action's tick already passed: `t_obs + length - 1 < now` (counted as `stale`).
    Stale {
        /// The tick of the chunk's last action.
        last_tick: u64,
        /// The current policy tick.
        now: u64,
    },
    /// Older than the configured maximum age, ticks (counted as `stale`).
    TooOld {
        /// `now - t_obs`, ticks.
        age: u64,
        /// The configured maximum, ticks.
        max: u64,
    },
}

/// What an accepted chunk brought.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Accepted {
    /// The chunk's sequence number.
    pub seq: u64,
    /// Its observation tick.
    pub t_obs: u64,
    /// Latency on arrival, policy ticks: `arrival tick - t_obs`.
    pub latency_ticks: u64,
    /// The first tick whose action will execute: `max(t_obs, arrival tick)` (actions for ticks
    /// already passed are skipped, never replayed).
    pub first_tick: u64,
    /// The tick of its last action, `t_obs + length - 1`.
    pub last_tick: u64,
    /// The chunk restarted its source's sequence numbers (see [`InboxConfig::accept_restarts`]).
    pub restart: bool,
}

/// One preallocated chunk slot: up to `K` actions of up to `D` values, reset in place.
#[derive(Debug, Clone)]
pub struct StoredChunk<const K: usize, const D: usize> {
    /// Sequence number.
    seq: u64,
    /// Observation tick: action `i` is meant for tick `t_obs + i`.
    t_obs: u64,
    /// Policy tick on which the chunk arrived.
    arrival_tick: u64,
    /// Actions stored, `1..=K`.
    len: usize,
    /// Values per action (the first `dim` of each row are meaningful).
    dim: usize,
    /// The policy flagged a handover ([`ActionChunk::handover`]).
    handover: bool,
    /// Row `i` = action for tick `t_obs + i`.
    actions: [[f32; D]; K],
}

impl<const K: usize, const D: usize> StoredChunk<K, D> {
    const EMPTY: Self = Self {
        seq: 0,
        t_obs: 0,
        arrival_tick: 0,
        len: 0,
        dim: 0,
        handover: false,
        actions: [[0.0; D]; K],
    };

    /// Sequence number.
    pub fn seq(&self) -> u64 {
        self.seq
    }

    /// Observation tick.
    pub fn t_obs(&self) -> u64 {
        self.t_obs
    }

    /// Policy tick of arrival.
    pub fn arrival_tick(&self) -> u64 {
        self.arrival_tick
    }

    /// Number of actions.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether the policy flagged a handover for this chunk's actions
    /// ([`ActionChunk::handover`]).
    pub fn handover(&self) -> bool {
        self.handover
    }

    /// Always false for a stored chunk (a slot holds at least one action); for clippy's sake.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The tick of the last action, `t_obs + len - 1`.
    pub fn last_tick(&self) -> u64 {
        self.t_obs
            .saturating_add((self.len as u64).saturating_sub(1))
    }

    /// Whether the chunk has an action for policy tick `tick`.
    pub fn covers(&self, tick: u64) -> bool {
        self.len > 0 && tick >= self.t_obs && tick <= self.last_tick()
    }

    /// The action meant for policy tick `tick` (`dim` values), if the chunk covers it.
    pub fn action_for(&self, tick: u64) -> Option<&[f32]> {
        if self.covers(tick) {
            Some(&self.actions[(tick - self.t_obs) as usize][..self.dim])
        } else {
            None
        }
    }
}

/// Last accepted sequence number of one source.
#[derive(Debug, Clone, Copy, Default)]
struct Source {
    /// FNV-1a hash of the source's `model_id`.
    key: u64,
    /// Last accepted `seq`.
    last_seq: u64,
    /// `t_obs` of the last accepted chunk.
    last_t_obs: u64,
    /// Value of `Inbox::accepted` when this source last had a chunk accepted (for eviction).
    last_used: u64,
    /// Entry in use.
    used: bool,
}

/// Counters of rejected chunks (by reason) and accepted ones.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct InboxCounters {
    /// Accepted chunks.
    pub accepted: u64,
    /// Chunks evicted from a full ring while they still covered ticks ahead.
    pub evicted_live: u64,
    /// Accepted chunks that restarted their source's sequence numbers.
    pub restarts: u64,
    /// Rejections, by reason, as published in `RtStatus`.
    pub rejected: RejectionCounters,
}

/// Checks arriving chunks and keeps the accepted ones in a ring of `S` preallocated slots of `K`
/// actions of up to `D` values, oldest first.
///
/// Invariants: the stored chunks are in arrival order, which is also non-decreasing `t_obs`
/// order (a chunk observed before the newest stored one is rejected as out of order); at most
/// `S` are stored, a new one overwriting the oldest when full.
#[derive(Debug)]
pub struct Inbox<const K: usize, const D: usize, const S: usize> {
    /// What is accepted.
    config: InboxConfig<D>,
    /// `S` slots, allocated once in `new`.
    slots: Box<[StoredChunk<K, D>]>,
    /// Index of the oldest stored chunk.
    tail: usize,
    /// Number of stored chunks, `0..=S`.
    count: usize,
    /// Sequence numbers per source.
    sources: [Source; MAX_SOURCES],
    /// Counters.
    counters: InboxCounters,
}

impl<const K: usize, const D: usize, const S: usize> Inbox<K, D, S> {
    /// An empty inbox. Allocates the `S * K * D` ring (not real-time safe).
    ///
    /// # Panics
    /// If `K`, `D` or `S` is 0, or `config.dim` is not in `1..=D`, or the policy rate is not
    /// finite and positive: these are configuration errors, caught at start-up.
    pub fn new(config: InboxConfig<D>) -> Self {
        assert!(K > 0 && D > 0 && S > 0, "Inbox capacities must be positive");
        assert!(
            (1..=D).contains(&config.dim),
            "InboxConfig.dim {} not in 1..={D}",
            config.dim
        );
        assert!(
            config.policy_rate_hz.is_finite() && config.policy_rate_hz > 0.0,
            "InboxConfig.policy_rate_hz must be finite and positive"
        );
        Self {
            config,
            slots: vec![StoredChunk::EMPTY; S].into_boxed_slice(),
            tail: 0,
            count: 0,
            sources: [Source::default(); MAX_SOURCES],
            counters: InboxCounters::default(),
        }
    }

    /// The configuration.
    pub fn config(&self) -> &InboxConfig<D> {
        &self.config
    }

    /// Checks `chunk` against the current policy tick `now` and, if it passes, stores it
    /// (overwriting the oldest stored chunk when the ring is full). A rejected chunk changes
    /// nothing but its counter. Real-time safe, `O(length * dim)`.
    pub fn accept(&mut self, chunk: &ActionChunk, now: u64) -> Result<Accepted, Rejection> {
        let result = self.check(chunk, now);
        match result {
            Ok((source, restart)) => Ok(self.store(chunk, now, source, restart)),
            Err(rejection) => {
                self.count_rejection(rejection);
                Err(rejection)
            }
        }
    }

    /// All checks; on success the index of the chunk's source entry and whether the chunk
    /// restarts that source.
    fn check(&self, chunk: &ActionChunk, now: u64) -> Result<(usize, bool), Rejection> {
        let cfg = &self.config;
        let (length, dim) = (chunk.length as usize, chunk.dim as usize);
        if chunk.length == 0 || chunk.actions.len() != length.saturating_mul(dim) {
            return Err(Rejection::Malformed);
        }
        if dim != cfg.dim {
            return Err(Rejection::WrongDimension {
                expected: cfg.dim,
                got: chunk.dim,
            });
        }
        if chunk.action_space != cfg.action_space {
            return Err(Rejection::WrongActionSpace);
        }
        if length > K {
            return Err(Rejection::TooLong {
                length: chunk.length,
                capacity: K,
            });
        }
        let rate = f64::from(chunk.policy_rate_hz);
        let rate_ok = (rate - cfg.policy_rate_hz).abs() <= 1e-3 * cfg.policy_rate_hz;
        if !rate_ok {
            return Err(Rejection::WrongRate);
        }
        if chunk.t_obs > now {
            return Err(Rejection::FromTheFuture {
                t_obs: chunk.t_obs,
                now,
            });
        }
        // Sequence numbers per source, then order against what is stored.
        let key = fnv1a(chunk.model_id.as_bytes());
        let source = self.source_slot(key);
        let entry = &self.sources[source];
        let mut restart = false;
        if entry.used && entry.key == key && chunk.seq <= entry.last_seq {
            if cfg.accept_restarts && chunk.t_obs > entry.last_t_obs {
                restart = true;
            } else if chunk.seq == entry.last_seq {
                return Err(Rejection::Duplicate { seq: chunk.seq });
            } else {
                return Err(Rejection::OutOfOrder {
                    seq: chunk.seq,
                    last: entry.last_seq,
                });
            }
        }
        if let Some(newest) = self.newest() {
            if chunk.t_obs < newest.t_obs {
                return Err(Rejection::OutOfOrder {
                    seq: chunk.seq,
                    last: newest.seq,
                });
            }
        }
        // No overflow: `t_obs <= now`, and a tick near `u64::MAX` saturates.
        let last_tick = chunk.t_obs.saturating_add(u64::from(chunk.length) - 1);
        if last_tick < now {
            return Err(Rejection::Stale { last_tick, now });
        }
        let age = now - chunk.t_obs;
        if age > cfg.max_age_ticks {
            return Err(Rejection::TooOld {
                age,
                max: cfg.max_age_ticks,
            });
        }
        // Values: finite first (a NaN compares false with every bound), then bounds.
        if let Some(index) = chunk.actions.iter().position(|v| !v.is_finite()) {
            return Err(Rejection::NonFinite { index });
        }
        for (row, values) in chunk.actions.chunks_exact(dim).enumerate() {
            let bounds = cfg.lower.iter().zip(&cfg.upper);
            for (j, (v, (lo, hi))) in values.iter().zip(bounds).enumerate() {
                if v < lo || v > hi {
                    return Err(Rejection::OutOfRange {
                        index: row * dim + j,
                    });
                }
            }
        }
        Ok((source, restart))
    }

    /// The entry of source `key`, or the one to (re)use for it: a free one, else the least
    /// recently used.
    fn source_slot(&self, key: u64) -> usize {
        if let Some(i) = self.sources.iter().position(|s| s.used && s.key == key) {
            return i;
        }
        if let Some(i) = self.sources.iter().position(|s| !s.used) {
            return i;
        }
        let mut oldest = 0;
        for (i, s) in self.sources.iter().enumerate() {
            if s.last_used < self.sources[oldest].last_used {
                oldest = i;
            }
        }
        oldest
    }

    /// Copies an accepted chunk into the slot after the newest.
    fn store(&mut self, chunk: &ActionChunk, now: u64, source: usize, restart: bool) -> Accepted {
        let index = if self.count == S {
            // Full: overwrite the oldest.
            let oldest = self.tail;
            if self.slots[oldest].last_tick() >= now {
                self.counters.evicted_live += 1;
            }
            self.tail = (self.tail + 1) % S;
            oldest
        } else {
            self.count += 1;
            (self.tail + self.count - 1) % S
        };
        let dim = chunk.dim as usize;
        let slot = &mut self.slots[index];
        slot.seq = chunk.seq;
        slot.t_obs = chunk.t_obs;
        slot.arrival_tick = now;
        slot.len = chunk.length as usize;
        slot.dim = dim;
        slot.handover = chunk.handover;
        for (row, values) in slot.actions.iter_mut().zip(chunk.actions.chunks_exact(dim)) {
            row[..dim].copy_from_slice(values);
        }
        self.counters.accepted += 1;
        if restart {
            self.counters.restarts += 1;
        }
        self.sources[source] = Source {
            key: fnv1a(chunk.model_id.as_bytes()),
            last_seq: chunk.seq,
            last_t_obs: chunk.t_obs,
            last_used: self.counters.accepted,
            used: true,
        };
        Accepted {
            seq: chunk.seq,
            t_obs: chunk.t_obs,
            latency_ticks: now - chunk.t_obs,
            first_tick: now.max(chunk.t_obs),
            last_tick: slot.last_tick(),
            restart,
        }
    }

    fn count_rejection(&mut self, rejection: Rejection) {
        let c = &mut self.counters.rejected;
        match rejection {
            Rejection::Malformed
            | Rejection::TooLong { .. }
            | Rejection::WrongRate
            | Rejection::FromTheFuture { .. } => c.malformed += 1,
            Rejection::WrongDimension { .. } | Rejection::WrongActionSpace => {
                c.wrong_dimension += 1;
            }
            Rejection::NonFinite { .. } => c.non_finite += 1,
            Rejection::OutOfRange { .. } => c.out_of_range += 1,
            Rejection::Duplicate { .. } => c.duplicate += 1,
            Rejection::OutOfOrder { .. } => c.out_of_order += 1,
            Rejection::Stale { .. } | Rejection::TooOld { .. } => c.stale += 1,
        }
    }

    /// Forgets every source's sequence numbers (after a worker restart the operator or the
    /// heartbeat watchdog confirmed), keeping the stored chunks.
    pub fn forget_sources(&mut self) {
        self.sources = [Source::default(); MAX_SOURCES];
    }

    /// Drops every stored chunk (e.g. on e-stop or reset), keeping sequence numbers and counters.
    pub fn clear(&mut self) {
        self.tail = 0;
        self.count = 0;
    }

    /// Counters of accepted and rejected chunks.
    pub fn counters(&self) -> &InboxCounters {
        &self.counters
    }

    /// The rejection counters in `RtStatus`'s shape.
    pub fn rejections(&self) -> RejectionCounters {
        self.counters.rejected
    }

    /// Number of stored chunks, `0..=S`.
    pub fn len(&self) -> usize {
        self.count
    }

    /// Whether no chunk is stored.
    pub fn is_empty(&self) -> bool {
        self.count == 0
    }

    /// The newest stored chunk.
    pub fn newest(&self) -> Option<&StoredChunk<K, D>> {
        if self.count == 0 {
            None
        } else {
            Some(&self.slots[(self.tail + self.count - 1) % S])
        }
    }

    /// The stored chunks, oldest first.
    pub fn iter(&self) -> impl DoubleEndedIterator<Item = &StoredChunk<K, D>> + '_ {
        // The ring as two contiguous runs (no division per element).
        let end = self.tail + self.count;
        let (first, second) = if end <= S {
            (&self.slots[self.tail..end], &self.slots[..0])
        } else {
            (&self.slots[self.tail..], &self.slots[..end - S])
        };
        first.iter().chain(second)
    }

    /// Whether any stored chunk has an action for policy tick `tick`.
    pub fn covers(&self, tick: u64) -> bool {
        self.iter().any(|c| c.covers(tick))
    }
}

/// FNV-1a, 64 bit: a stable, allocation-free key for a source's `model_id`.
fn fnv1a(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in bytes {
        h ^= u64::from(*b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    h
}

#[cfg(test)]
mod tests {
    use super::*;

    fn chunk(seq: u64, t_obs: u64, len: u32, value: f32) -> ActionChunk {
        ActionChunk {
            seq,
            t_obs,
            policy_rate_hz: 50.0,
            length: len,
            dim: 2,
            action_space: ActionSpace::JointPositions,
            actions: vec![value; len as usize * 2],
            model_id: "m".into(),
            ..ActionChunk::default()
        }
    }

    fn inbox() -> Inbox<8, 4, 3> {
        Inbox::new(InboxConfig::new(2, ActionSpace::JointPositions, 50.0))
    }

    #[test]
    fn ring_keeps_the_newest_oldest_first() {
        let mut inbox = inbox();
        for s in 0..5 {
            inbox.accept(&chunk(s, s, 8, s as f32), s).unwrap();
        }
        let seqs: Vec<u64> = inbox.iter().map(StoredChunk::seq).collect();
        assert_eq!(seqs, [2, 3, 4]);
        assert_eq!(inbox.counters().evicted_live, 2);
        assert_eq!(
            inbox.newest().unwrap().action_for(6),
            Some(&[4.0f32, 4.0][..])
        );
        assert_eq!(inbox.newest().unwrap().action_for(12), None);
    }

    #[test]
    fn latency_and_first_tick() {
        let mut inbox = inbox();
        let a = inbox.accept(&chunk(1, 10, 8, 0.0), 16).unwrap();
        assert_eq!(a.latency_ticks, 6);
        assert_eq!(a.first_tick, 16);
        assert_eq!(a.last_tick, 17);
    }

    #[test]
    fn sources_are_tracked_apart() {
        let mut inbox = inbox();
        inbox.accept(&chunk(5, 0, 8, 0.0), 0).unwrap();
        let mut other = chunk(0, 1, 8, 0.0);
        other.model_id = "restarted".into();
        inbox.accept(&other, 1).unwrap();
        assert_eq!(
            inbox.accept(&other, 1),
            Err(Rejection::Duplicate { seq: 0 })
        );
        assert_eq!(
            inbox.accept(&chunk(4, 0, 8, 0.0), 1),
            Err(Rejection::OutOfOrder { seq: 4, last: 5 })
        );
        inbox.forget_sources();
        inbox.accept(&chunk(4, 1, 8, 0.0), 1).unwrap();
    }

    #[test]
    fn a_restarted_source_is_not_locked_out() {
        let mut inbox = inbox();
        inbox.accept(&chunk(7, 10, 8, 0.0), 10).unwrap();
        // Same seq or lower, not newer: a duplicate / reordered chunk.
        assert_eq!(
            inbox.accept(&chunk(7, 10, 8, 0.0), 11),
            Err(Rejection::Duplicate { seq: 7 })
        );
        assert_eq!(
            inbox.accept(&chunk(3, 9, 8, 0.0), 11),
            Err(Rejection::OutOfOrder { seq: 3, last: 7 })
        );
        // seq back at 0 with a newer observation: the worker restarted.
        let a = inbox.accept(&chunk(0, 12, 8, 0.0), 12).unwrap();
        assert!(a.restart);
        assert_eq!(inbox.counters().restarts, 1);
        inbox.accept(&chunk(1, 13, 8, 0.0), 13).unwrap();
        // Without restarts, only forget_sources lets it back in.
        let mut cfg = InboxConfig::new(2, ActionSpace::JointPositions, 50.0);
        cfg.accept_restarts = false;
        let mut strict: Inbox<8, 4, 3> = Inbox::new(cfg);
        strict.accept(&chunk(7, 10, 8, 0.0), 10).unwrap();
        assert_eq!(
            strict.accept(&chunk(0, 12, 8, 0.0), 12),
            Err(Rejection::OutOfOrder { seq: 0, last: 7 })
        );
    }

    #[test]
    fn bounds_reject_out_of_range() {
        let mut cfg = InboxConfig::new(2, ActionSpace::JointPositions, 50.0);
        cfg.lower[1] = 0.0;
        cfg.upper[1] = 1.0;
        let mut inbox: Inbox<8, 4, 3> = Inbox::new(cfg);
        let mut c = chunk(1, 0, 2, 0.5);
        c.actions[3] = 1.5;
        assert_eq!(inbox.accept(&c, 0), Err(Rejection::OutOfRange { index: 3 }));
        assert_eq!(inbox.rejections().out_of_range, 1);
        c.actions[3] = 1.0;
        inbox.accept(&c, 0).unwrap();
    }
}
