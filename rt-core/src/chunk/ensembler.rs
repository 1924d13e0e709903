//! ACT's temporal ensembling (Zhao et al. 2023; LeRobot's `ACTTemporalEnsembler`).
//!
//! At policy tick `t`, every stored chunk that covers `t` contributes its action for `t`
//! (action `t - t_obs`), weighted `w_k = exp(-m * k)` with `k = 0` for the **oldest** covering
//! chunk, `k = 1` the next, and so on; the target is `sum_k w_k a_k / sum_k w_k`. With `m > 0`
//! older chunks weigh more (ACT's choice, m = 0.01), `m = 0` is a plain mean, `m < 0` favours
//! new chunks.
//!
//! LeRobot computes the same thing online, one chunk per step, keeping running sums over a
//! `torch.cat`-grown buffer; here the chunks sit in the inbox's preallocated ring and the sum is
//! taken at each tick over the chunks covering it, so a late chunk (observed at `t_obs`,
//! arriving later) contributes exactly its actions for the ticks still ahead, with the weight its
//! age rank among the covering chunks gives it, and a gap (no chunk for some ticks) needs no
//! special case. The ensemble is bounded by the ring: at most `S` chunks (the ring capacity,
//! which the executor sets to the chunk length) contribute.
//!
//! **Real-time safety**: [`TemporalEnsembler::aggregate`](Aggregator::aggregate) is real-time
//! safe: no allocation, no locks, `O(S * D)`; the weights are a running product, no table.

use crate::chunk::aggregator::Aggregator;
use crate::chunk::inbox::Inbox;

/// ACT's default ensembling coefficient `m`.
pub const ACT_COEFF: f64 = 0.01;

/// Temporal ensembling with weights `exp(-coeff * k)`, `k = 0` the oldest covering chunk.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TemporalEnsembler {
    /// The coefficient `m` (1 / chunk rank), finite.
    coeff: f64,
    /// `exp(-coeff)`: the ratio of consecutive weights.
    ratio: f64,
}

impl Default for TemporalEnsembler {
    /// ACT's coefficient, 0.01.
    fn default() -> Self {
        Self::new(ACT_COEFF)
    }
}

impl TemporalEnsembler {
    /// An ensembler with coefficient `coeff`.
    ///
    /// # Panics
    /// If `coeff` is not finite (a configuration error).
    pub fn new(coeff: f64) -> Self {
        assert!(coeff.is_finite(), "ensembling coefficient must be finite");
        Self {
            coeff,
            ratio: (-coeff).exp(),
        }
    }

    /// The coefficient `m`.
    pub fn coeff(&self) -> f64 {
        self.coeff
    }
}

impl Aggregator for TemporalEnsembler {
    fn aggregate<const K: usize, const D: usize, const S: usize>(
        &self,
        inbox: &Inbox<K, D, S>,
        tick: u64,
        out: &mut [f64],
    ) -> bool {
        let dim = inbox.config().dim;
        let out = &mut out[..dim];
        out.fill(0.0);
        let mut weight = 1.0;
        let mut total = 0.0;
        for chunk in inbox.iter() {
            let Some(action) = chunk.action_for(tick) else {
                continue;
            };
            for (o, a) in out.iter_mut().zip(action) {
                *o += weight * f64::from(*a);
            }
            total += weight;
            weight *= self.ratio;
        }
        if total == 0.0 {
            return false;
        }
        for o in out.iter_mut() {
            *o /= total;
        }
        true
    }
}
