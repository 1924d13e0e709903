//! Safety applied to every command, whatever its source: rt-core is the last word.
//!
//! [`limiter`]: per-joint position (stopping-distance), velocity and acceleration limits with one
//! verb, [`Limiter::enforce`]. Real-time safe.
//! [`watchdog`]: deadline watchdogs on ns timestamps (drive feedback and heartbeat, ml-worker,
//! operator, chunk age). Real-time safe.
//! [`chain`]: the guard -> limiter -> guard chain every moving command goes through, one verb,
//! [`chain::enforce`], shared by the servo cycle and the lock-step simulation. Real-time safe.
//! [`arm_distance`]: the two arms as capsule chains kept a minimum clearance apart (handovers
//! closer), one verb, [`arm_distance::ArmDistanceGuard::enforce`]. Real-time safe.
//! [`workspace`]: a Cartesian box and the table plane for the tool and points along the arm,
//! one verb, [`workspace::WorkspaceLimiter::enforce`] (scale back or hold). Real-time safe.
//! Their settings come from the robot config's `[safety]` section (`vca_robot::settings`)
//! through `WorkspaceConfig::from_settings` and `ArmDistanceConfig::from_settings`.
//! [`contact`]: contact detection from the torque feedback (residual over a threshold for K
//! samples; expected torque a low-pass of the measured one, or a dynamics model's). Real-time
//! safe.

pub mod arm_distance;
pub mod chain;
pub mod contact;
pub mod limiter;
pub mod watchdog;
pub mod workspace;

pub use limiter::{JointLimits, Limiter, LimiterCounters, LimitsError};
