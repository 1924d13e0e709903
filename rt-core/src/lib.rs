//! # vca-rt-core: the hard-real-time controller
//!
//! Executes action chunks on the arms over CAN at the servo rate, through inference gaps, with
//! temporal ensembling and the safety limits of DESIGN.md. Builds and runs without libtorch; it
//! depends only on `vca-protocol` and `vca-hw-drivers`.
//!
//! This crate is being built (issue: rt-core); its messages — `Proprio`, `Action`,
//! `ActionChunk`, `RtStatus`, `OperatorCommand` — are settled in `vca-protocol`.
//!
//! Start reading at [`chunk`]: [`chunk::ChunkExecutor`] takes chunks (`on_chunk`, policy ticks)
//! and gives one target per servo tick (`target`), aggregated by an [`chunk::Aggregator`] (ACT's
//! temporal ensembling by default); [`safety::Limiter::enforce`] then bounds the command. Both are
//! pure and clock-free (ticks are integers passed in) and real-time safe after construction.

pub mod chunk;
pub mod safety;
