//! Safety applied to every command, whatever its source: rt-core is the last word.
//!
//! [`limiter`]: per-joint position (stopping-distance), velocity and acceleration limits with one
//! verb, [`Limiter::enforce`]. Real-time safe.

pub mod limiter;

pub use limiter::{JointLimits, Limiter, LimiterCounters, LimitsError};
