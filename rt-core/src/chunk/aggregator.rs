//! How the stored chunks become one target per policy tick: the [`Aggregator`] trait, two of
//! its implementations, [`LatestOnly`] and [`RtcBlend`] (real-time-chunking-style prefix
//! freezing), and [`ChunkAggregator`], the one a robot config selects. ACT's temporal
//! ensembling, the default, is [`crate::chunk::TemporalEnsembler`].
//!
//! An aggregator is a pure function of the stored chunks and the policy tick (plus its own
//! parameters): it reads no clock and keeps no per-tick history, so a late chunk is aligned by
//! its `t_obs` alone and actions for ticks already passed are never replayed (they are simply
//! never asked for).
//!
//! **Real-time safety**: every `aggregate` is real-time safe: no allocation, no locks,
//! `O(S * D)` for `S` stored chunks of dimension `D`.

use crate::chunk::ensembler::TemporalEnsembler;
use crate::chunk::inbox::Inbox;

/// Produces the target for one policy tick from the stored chunks.
pub trait Aggregator {
    /// Writes the target for policy tick `tick` into `out[..dim]` (`dim` the inbox's action
    /// dimension; values in the action space's units, rad for joints, [0, 1] for grippers) and
    /// returns `true`; returns `false`, leaving `out` unspecified, when no stored chunk covers
    /// `tick`.
    ///
    /// # Panics
    /// If `out` is shorter than the inbox's dimension.
    fn aggregate<const K: usize, const D: usize, const S: usize>(
        &self,
        inbox: &Inbox<K, D, S>,
        tick: u64,
        out: &mut [f64],
    ) -> bool;
}

/// Executes the newest chunk that covers the tick: no blending between chunks (the executor's
/// blend-in and the limiter smooth the switch).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct LatestOnly;

impl Aggregator for LatestOnly {
    fn aggregate<const K: usize, const D: usize, const S: usize>(
        &self,
        inbox: &Inbox<K, D, S>,
        tick: u64,
        out: &mut [f64],
    ) -> bool {
        let dim = inbox.config().dim;
        match inbox.iter().rev().find_map(|c| c.action_for(tick)) {
            Some(action) => {
                for (o, a) in out[..dim].iter_mut().zip(action) {
                    *o = f64::from(*a);
                }
                true
            }
            None => false,
        }
    }
}

/// Real-time-chunking-style aggregation (after Black et al., arXiv 2506.07339), done at execution
/// time since the policy cannot be inpainted here.
///
/// Each newer chunk is laid over the plan of the chunks before it. For a chunk observed at
/// `t_obs`, at tick `t` with `r = t - t_obs`:
/// - `r < delay_ticks`: the chunk's action is **frozen** out: the previous plan's action is kept
///   (these are the actions that execute while the policy was still computing);
/// - `delay_ticks <= r < delay_ticks + horizon_ticks`: the two are blended with the chunk's
///   weight rising linearly, `w = (r - delay_ticks + 1) / (horizon_ticks + 1)`;
/// - later: the chunk's action alone.
///
/// Where no earlier chunk covers `t`, the chunk's own action is taken, frozen region or not.
/// With `delay_ticks = horizon_ticks = 0` this is [`LatestOnly`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RtcBlend {
    /// Known inference delay, policy ticks: the frozen prefix of each chunk.
    pub delay_ticks: u64,
    /// Length of the blend after the frozen prefix, policy ticks.
    pub horizon_ticks: u64,
}

impl RtcBlend {
    /// Weight of a chunk observed at `t_obs` at tick `t` (`t >= t_obs`), in [0, 1].
    pub fn weight(&self, t_obs: u64, t: u64) -> f64 {
        let r = t - t_obs;
        if r < self.delay_ticks {
            0.0
        } else if r < self.delay_ticks + self.horizon_ticks {
            (r - self.delay_ticks + 1) as f64 / (self.horizon_ticks + 1) as f64
        } else {
            1.0
        }
    }
}

impl Aggregator for RtcBlend {
    fn aggregate<const K: usize, const D: usize, const S: usize>(
        &self,
        inbox: &Inbox<K, D, S>,
        tick: u64,
        out: &mut [f64],
    ) -> bool {
        let dim = inbox.config().dim;
        let out = &mut out[..dim];
        let mut any = false;
        for chunk in inbox.iter() {
            let Some(action) = chunk.action_for(tick) else {
                continue;
            };
            let w = if any {
                self.weight(chunk.t_obs(), tick)
            } else {
                1.0
            };
            for (o, a) in out.iter_mut().zip(action) {
                *o = if any {
                    *o * (1.0 - w) + f64::from(*a) * w
                } else {
                    f64::from(*a)
                };
            }
            any = true;
        }
        any
    }
}

/// The aggregator a robot config selects (`[policy] aggregator`): one of the three, chosen at
/// start and dispatched per tick without allocation or indirection through a trait object.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ChunkAggregator {
    /// ACT's temporal ensembling.
    TemporalEnsembling(TemporalEnsembler),
    /// The newest covering chunk alone.
    Latest(LatestOnly),
    /// Real-time-chunking-style prefix freezing and blending.
    RtcBlend(RtcBlend),
}

impl Default for ChunkAggregator {
    fn default() -> Self {
        ChunkAggregator::TemporalEnsembling(TemporalEnsembler::default())
    }
}

impl From<TemporalEnsembler> for ChunkAggregator {
    fn from(a: TemporalEnsembler) -> Self {
        ChunkAggregator::TemporalEnsembling(a)
    }
}

impl From<LatestOnly> for ChunkAggregator {
    fn from(a: LatestOnly) -> Self {
        ChunkAggregator::Latest(a)
    }
}

impl From<RtcBlend> for ChunkAggregator {
    fn from(a: RtcBlend) -> Self {
        ChunkAggregator::RtcBlend(a)
    }
}

impl Aggregator for ChunkAggregator {
    fn aggregate<const K: usize, const D: usize, const S: usize>(
        &self,
        inbox: &Inbox<K, D, S>,
        tick: u64,
        out: &mut [f64],
    ) -> bool {
        match self {
            ChunkAggregator::TemporalEnsembling(a) => a.aggregate(inbox, tick, out),
            ChunkAggregator::Latest(a) => a.aggregate(inbox, tick, out),
            ChunkAggregator::RtcBlend(a) => a.aggregate(inbox, tick, out),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::chunk::inbox::InboxConfig;
    use vca_protocol::msg::{ActionChunk, ActionSpace};

    fn chunk(seq: u64, t_obs: u64, len: u32, value: f32) -> ActionChunk {
        ActionChunk {
            seq,
            t_obs,
            policy_rate_hz: 50.0,
            length: len,
            dim: 1,
            action_space: ActionSpace::JointPositions,
            actions: (0..len).map(|i| value + i as f32).collect(),
            ..ActionChunk::default()
        }
    }

    fn inbox() -> Inbox<16, 2, 4> {
        Inbox::new(InboxConfig::new(1, ActionSpace::JointPositions, 50.0))
    }

    #[test]
    fn latest_only_takes_the_newest_covering() {
        let mut inbox = inbox();
        inbox.accept(&chunk(0, 0, 16, 0.0), 0).unwrap();
        inbox.accept(&chunk(1, 2, 4, 100.0), 3).unwrap();
        let mut out = [0.0];
        assert!(LatestOnly.aggregate(&inbox, 3, &mut out));
        assert_eq!(out[0], 101.0);
        // The newest ends at tick 5; the older one covers tick 6.
        assert!(LatestOnly.aggregate(&inbox, 6, &mut out));
        assert_eq!(out[0], 6.0);
        assert!(!LatestOnly.aggregate(&inbox, 16, &mut out));
    }

    #[test]
    fn rtc_freezes_the_delay_then_blends() {
        let mut inbox = inbox();
        inbox.accept(&chunk(0, 0, 16, 0.0), 0).unwrap();
        inbox.accept(&chunk(1, 4, 12, 100.0), 6).unwrap();
        let rtc = RtcBlend {
            delay_ticks: 3,
            horizon_ticks: 3,
        };
        let mut out = [0.0];
        // r = 2 < delay: the previous plan (action 6 of the first chunk).
        assert!(rtc.aggregate(&inbox, 6, &mut out));
        assert_eq!(out[0], 6.0);
        // r = 3, 4, 5: weights 1/4, 2/4, 3/4.
        for (t, w) in [(7u64, 0.25), (8, 0.5), (9, 0.75)] {
            assert!(rtc.aggregate(&inbox, t, &mut out));
            let old = t as f64;
            let new = 100.0 + (t - 4) as f64;
            assert!(
                (out[0] - (old * (1.0 - w) + new * w)).abs() < 1e-12,
                "t {t}"
            );
        }
        // r = 6: the new chunk alone.
        assert!(rtc.aggregate(&inbox, 10, &mut out));
        assert_eq!(out[0], 106.0);
        // Zero delay and horizon is latest-only.
        let rtc0 = RtcBlend {
            delay_ticks: 0,
            horizon_ticks: 0,
        };
        let mut latest = [0.0];
        for t in 6..16 {
            assert!(rtc0.aggregate(&inbox, t, &mut out));
            assert!(LatestOnly.aggregate(&inbox, t, &mut latest));
            assert_eq!(out, latest);
        }
    }
}
