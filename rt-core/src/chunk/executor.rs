//! The chunk executor: inbox + aggregator + interpolation to the servo rate + blend-in.
//!
//! Two clocks, both plain integers passed in by the caller (no clock is read here):
//! - the **policy tick** `p` (50 Hz by default): chunks are timed in it; [`ChunkExecutor::on_chunk`]
//!   takes the current one;
//! - the **servo tick** `s` (250 Hz by default), an integer multiple `n = substeps` of it:
//!   `p = s / n`. [`ChunkExecutor::target`] takes it and interpolates linearly between the
//!   aggregated actions of ticks `p` and `p + 1`: `a(p) + (a(p+1) - a(p)) * (s % n) / n`.
//!   Where no chunk covers `p + 1` (the stored plan ends at `p`), `a(p)` is held for the rest of
//!   the policy tick.
//!
//! When no stored chunk covers `p`, the executor is **starved**: `target` returns `None` and the
//! caller holds [`ChunkExecutor::held`] (the last target) through the limiter, which brakes the
//! joints smoothly under their acceleration limits. Chunks keep executing through inference gaps
//! as long as one covers the tick.
//!
//! **Blend-in**: when a newly accepted chunk (or the first target after starvation) puts the
//! target more than `blend_threshold` away from where the previous command was heading (the last
//! target extrapolated one servo tick; the held target after starvation), the offset is carried
//! and decays linearly to zero over `blend_in_ticks` servo ticks: the first target equals the
//! reference (no jump), after `blend_in_ticks` ticks the plan alone is followed. The safety
//! limiter bounds what remains.
//!
//! **Handover flag**: [`ChunkExecutor::handover`] is the [`ActionChunk::handover`] flag of the
//! chunk whose actions are being executed: the newest stored chunk that covers the current
//! policy tick (the one that took over last). A chunk's flag therefore holds until a newer chunk
//! without it takes over, and it is `false` while starved. The controller passes it to the
//! arm-distance check (smaller minimum for the wrists and tools only).
//!
//! **Real-time safety**: [`ChunkExecutor::new`] allocates the inbox's ring (once); every other
//! method is real-time safe: no allocation, no locks, bounded time (`on_chunk` `O(K * D)`,
//! `target` `O(S * D)` on the first servo tick of a policy tick or after a new chunk, `O(D)`
//! otherwise).

use vca_protocol::msg::{ActionChunk, RejectionCounters};

use crate::chunk::aggregator::Aggregator;
use crate::chunk::inbox::{Accepted, Inbox, InboxConfig, InboxCounters, Rejection};

/// Configuration of a [`ChunkExecutor`].
#[derive(Debug, Clone, PartialEq)]
pub struct ExecutorConfig<const D: usize> {
    /// What the inbox accepts.
    pub inbox: InboxConfig<D>,
    /// Servo ticks per policy tick (250 Hz / 50 Hz = 5), at least 1.
    pub substeps: u32,
    /// Length of the blend-in, servo ticks (0 disables it).
    pub blend_in_ticks: u32,
    /// Largest per-value jump (rad for joints, gripper units) taken without a blend-in.
    pub blend_threshold: f64,
}

impl<const D: usize> ExecutorConfig<D> {
    /// `substeps` servo ticks per policy tick, a 25-tick blend-in (100 ms at 250 Hz) above
    /// 0.02 rad.
    pub fn new(inbox: InboxConfig<D>, substeps: u32) -> Self {
        Self {
            inbox,
            substeps,
            blend_in_ticks: 25,
            blend_threshold: 0.02,
        }
    }
}

/// What the executor reports for `RtStatus`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ExecutorStatus {
    /// The last `target` call found no chunk covering its tick.
    pub starved: bool,
    /// Servo ticks spent starved, since start.
    pub starved_ticks: u64,
    /// Times the executor became starved, since start.
    pub starvations: u64,
    /// Latency of the last accepted chunk, policy ticks (arrival tick - `t_obs`).
    pub last_latency_ticks: Option<u64>,
    /// Chunks stored.
    pub stored: usize,
    /// Servo ticks of blend-in left.
    pub blend_left: u32,
}

/// Executes action chunks: accepts them, aggregates the stored ones with `A` per policy tick and
/// interpolates to the servo rate. `K`: largest chunk length; `D`: largest action dimension;
/// `S`: chunk slots (set it to the chunk length for ACT's ensembling).
#[derive(Debug)]
pub struct ChunkExecutor<A, const K: usize, const D: usize, const S: usize> {
    /// Checks and stores chunks.
    inbox: Inbox<K, D, S>,
    /// Turns stored chunks into one action per policy tick.
    aggregator: A,
    /// Servo ticks per policy tick.
    substeps: u32,
    /// Blend-in length, servo ticks.
    blend_in_ticks: u32,
    /// Jump above which a blend-in starts.
    blend_threshold: f64,
    /// Policy tick `a0`/`a1` were computed for; `None` after a new chunk.
    cached_tick: Option<u64>,
    /// Aggregated action of the cached tick `p`.
    a0: [f64; D],
    /// Aggregated action of `p + 1`.
    a1: [f64; D],
    /// Whether a chunk covers `p`.
    have0: bool,
    /// Whether a chunk covers `p + 1`.
    have1: bool,
    /// The handover flag of the newest stored chunk covering `p`.
    handover: bool,
    /// Interpolated plan before the blend-in offset (scratch).
    raw: [f64; D],
    /// Last target returned (or held).
    command: [f64; D],
    /// The target before it (for extrapolation).
    prev_command: [f64; D],
    /// A chunk was accepted since the last target.
    pending_blend: bool,
    /// Offset decaying over the blend-in.
    blend_offset: [f64; D],
    /// Servo ticks of blend-in left.
    blend_left: u32,
    /// Status.
    status: ExecutorStatus,
}

impl<A: Aggregator, const K: usize, const D: usize, const S: usize> ChunkExecutor<A, K, D, S> {
    /// An executor holding `initial` (the current joint positions, `dim` values) until the first
    /// chunk. Allocates the ring (not real-time safe).
    ///
    /// # Panics
    /// On a configuration error: `substeps == 0`, a non-finite or negative threshold, `initial`
    /// not `dim` finite values, or the inbox's own checks.
    pub fn new(config: ExecutorConfig<D>, aggregator: A, initial: &[f64]) -> Self {
        assert!(config.substeps > 0, "ExecutorConfig.substeps must be >= 1");
        assert!(
            config.blend_threshold.is_finite() && config.blend_threshold >= 0.0,
            "ExecutorConfig.blend_threshold must be finite and >= 0"
        );
        let inbox = Inbox::new(config.inbox);
        let mut executor = Self {
            inbox,
            aggregator,
            substeps: config.substeps,
            blend_in_ticks: config.blend_in_ticks,
            blend_threshold: config.blend_threshold,
            cached_tick: None,
            a0: [0.0; D],
            a1: [0.0; D],
            have0: false,
            have1: false,
            handover: false,
            raw: [0.0; D],
            command: [0.0; D],
            prev_command: [0.0; D],
            pending_blend: false,
            blend_offset: [0.0; D],
            blend_left: 0,
            status: ExecutorStatus::default(),
        };
        executor.set_command(initial);
        executor
    }

    /// Sets the current command (e.g. after homing, or from drive feedback at enable) to `pos`
    /// (`dim` finite values) and cancels any blend-in; the next chunk blends in from it.
    ///
    /// # Panics
    /// If `pos` is not `dim` finite values.
    pub fn set_command(&mut self, pos: &[f64]) {
        let dim = self.dim();
        assert!(
            pos.len() == dim && pos.iter().all(|v| v.is_finite()),
            "command must be {dim} finite values"
        );
        self.command[..dim].copy_from_slice(pos);
        self.prev_command[..dim].copy_from_slice(pos);
        self.blend_left = 0;
        self.pending_blend = true;
    }

    /// The action dimension.
    pub fn dim(&self) -> usize {
        self.inbox.config().dim
    }

    /// Servo ticks per policy tick.
    pub fn substeps(&self) -> u32 {
        self.substeps
    }

    /// Offers a chunk at policy tick `now`. Accepted chunks take effect at the next `target`;
    /// rejected ones change nothing but a counter. Real-time safe, `O(K * D)`.
    pub fn on_chunk(&mut self, chunk: &ActionChunk, now: u64) -> Result<Accepted, Rejection> {
        let accepted = self.inbox.accept(chunk, now)?;
        self.cached_tick = None;
        self.pending_blend = true;
        self.status.last_latency_ticks = Some(accepted.latency_ticks);
        Ok(accepted)
    }

    /// The target for servo tick `servo_tick` (`dim` values, rad / gripper units), or `None` when
    /// starved (no stored chunk covers its policy tick): then hold [`Self::held`]. Call once per
    /// servo tick with increasing ticks (the blend-in counts calls). Real-time safe.
    pub fn target(&mut self, servo_tick: u64) -> Option<&[f64]> {
        let dim = self.dim();
        let n = u64::from(self.substeps);
        let (p, phase) = (servo_tick / n, servo_tick % n);
        if self.cached_tick != Some(p) {
            self.have0 = self.aggregator.aggregate(&self.inbox, p, &mut self.a0);
            self.have1 = self.have0
                && self
                    .aggregator
                    .aggregate(&self.inbox, p.saturating_add(1), &mut self.a1);
            self.handover = self
                .inbox
                .iter()
                .rev()
                .find(|c| c.covers(p))
                .is_some_and(|c| c.handover());
            self.cached_tick = Some(p);
        }
        if !self.have0 {
            self.handover = false;
            if !self.status.starved {
                self.status.starved = true;
                self.status.starvations += 1;
            }
            self.status.starved_ticks += 1;
            // Holding: the reference for the next blend-in is the held target, at rest.
            self.prev_command = self.command;
            return None;
        }
        let frac = phase as f64 / n as f64;
        for j in 0..dim {
            self.raw[j] = if self.have1 {
                self.a0[j] + (self.a1[j] - self.a0[j]) * frac
            } else {
                self.a0[j]
            };
        }
        let was_starved = std::mem::replace(&mut self.status.starved, false);
        if self.pending_blend || was_starved {
            self.pending_blend = false;
            let mut jump: f64 = 0.0;
            for j in 0..dim {
                let reference = 2.0 * self.command[j] - self.prev_command[j];
                self.blend_offset[j] = reference - self.raw[j];
                jump = jump.max(self.blend_offset[j].abs());
            }
            if self.blend_in_ticks > 0 && (jump > self.blend_threshold || self.blend_left > 0) {
                self.blend_left = self.blend_in_ticks;
            }
        }
        self.prev_command = self.command;
        if self.blend_left > 0 {
            let k = f64::from(self.blend_left) / f64::from(self.blend_in_ticks);
            for j in 0..dim {
                self.command[j] = self.raw[j] + self.blend_offset[j] * k;
            }
            self.blend_left -= 1;
        } else {
            self.command[..dim].copy_from_slice(&self.raw[..dim]);
        }
        self.status.blend_left = self.blend_left;
        Some(&self.command[..dim])
    }

    /// The handover flag of the chunk being executed at the last [`Self::target`] call (see the
    /// module doc): `false` before any target, while starved and after [`Self::clear`].
    /// Real-time safe.
    pub fn handover(&self) -> bool {
        self.handover
    }

    /// The last target (what to hold while starved), `dim` values.
    pub fn held(&self) -> &[f64] {
        &self.command[..self.dim()]
    }

    /// The plan without blend-in for policy tick `tick`: what the aggregator makes of the stored
    /// chunks, written into `out[..dim]`; `false` when no chunk covers `tick`. Real-time safe.
    pub fn plan(&self, tick: u64, out: &mut [f64]) -> bool {
        self.aggregator.aggregate(&self.inbox, tick, out)
    }

    /// Whether the last `target` call was starved.
    pub fn is_starved(&self) -> bool {
        self.status.starved
    }

    /// Status for `RtStatus`.
    pub fn status(&self) -> ExecutorStatus {
        ExecutorStatus {
            stored: self.inbox.len(),
            ..self.status
        }
    }

    /// Age of the newest stored chunk at policy tick `now`, ticks (`now - t_obs`).
    pub fn chunk_age(&self, now: u64) -> Option<u64> {
        self.inbox.newest().map(|c| now.saturating_sub(c.t_obs()))
    }

    /// Accepted / rejected counters.
    pub fn counters(&self) -> &InboxCounters {
        self.inbox.counters()
    }

    /// The rejection counters in `RtStatus`'s shape.
    pub fn rejections(&self) -> RejectionCounters {
        self.inbox.rejections()
    }

    /// The inbox (stored chunks, oldest first).
    pub fn inbox(&self) -> &Inbox<K, D, S> {
        &self.inbox
    }

    /// Drops every stored chunk (e-stop, reset); the executor starves and holds.
    pub fn clear(&mut self) {
        self.inbox.clear();
        self.cached_tick = None;
        self.blend_left = 0;
        self.handover = false;
    }
}
