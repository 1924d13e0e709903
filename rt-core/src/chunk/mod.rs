//! Executing action chunks: [`inbox`] checks and stores them, an [`Aggregator`] turns the stored
//! chunks into one target per policy tick ([`TemporalEnsembler`], ACT's default; [`LatestOnly`];
//! [`RtcBlend`]), and the [`ChunkExecutor`] interpolates to the servo rate, blends new chunks in
//! and reports starvation.
//!
//! Everything here is pure and clock-free: ticks are integers passed in by the servo loop. After
//! construction every method is real-time safe (no allocation, no locks); each module's doc says
//! so method by method.

pub mod aggregator;
pub mod ensembler;
pub mod executor;
pub mod inbox;

pub use aggregator::{Aggregator, ChunkAggregator, LatestOnly, RtcBlend};
pub use ensembler::{ACT_COEFF, TemporalEnsembler};
pub use executor::{ChunkExecutor, ExecutorConfig, ExecutorStatus};
pub use inbox::{Accepted, Inbox, InboxConfig, InboxCounters, MAX_SOURCES, Rejection, StoredChunk};

use crate::capacity::{CHUNK_CAPACITY, DIM_CAPACITY, SLOTS};

/// The executor at rt-core's capacities, as the servo cycle and the lock-step simulation run it
/// (with the config's aggregator).
pub type Executor = ChunkExecutor<ChunkAggregator, CHUNK_CAPACITY, DIM_CAPACITY, SLOTS>;
