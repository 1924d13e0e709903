//! The experiment harness of the paper's evaluation, in simulation: trials on the lock-step
//! clock ([`harness`]), results in the paper's categories as table, JSON and CSV ([`report`]),
//! the [`source::ChunkSource`] trait that puts the scripted expert or a learned policy in the
//! loop, the expert demonstrations recorded as MCAP episodes ([`collect`]), and the
//! command-line options `vca eval` and `vca-ml-eval` share ([`cli`]).
//!
//! Masks for learned policies are the simulator's ground-truth mask of the clicked instance
//! (the tracker in the loop is a later option); every report says so.

pub mod cli;
pub mod collect;
pub mod harness;
pub mod report;
pub mod source;

pub use harness::{Condition, EvalError, EvalPlan, PolicyLabel, TrialConfig, TrialResult};
pub use report::{ConditionReport, Report};
pub use source::{ChunkSource, Observation, SourceError, View};

/// What the reports say about masks.
pub const GROUND_TRUTH_MASKS: &str = "simulator ground truth of the clicked instance";
