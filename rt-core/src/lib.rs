//! # vca-rt-core: the hard-real-time controller
//!
//! Executes action chunks on the arms over CAN at the servo rate, through inference gaps, with
//! temporal ensembling and the safety limits of DESIGN.md. Builds and runs without libtorch; it
//! depends only on `vca-protocol` and `vca-hw-drivers`.
//!
//! This crate is being built (issue: rt-core); its messages — `Proprio`, `Action`,
//! `ActionChunk`, `RtStatus`, `OperatorCommand` — are settled in `vca-protocol`.
