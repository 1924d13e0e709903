//! [`Supervision`]: the safety and lifecycle parts of the servo cycle (state machine,
//! watchdogs, contact detection, homing, Cartesian checks, gripper force limits), built at
//! start-up from the config by [`crate::assemble::supervision`].

use crate::capacity::MAX_AXES;
use crate::cartesian::CartesianGuard;
use crate::lifecycle::Lifecycle;
use crate::safety::contact::ContactDetector;
use crate::safety::watchdog::SafetyWatchdogs;

/// The safety and lifecycle parts of the controller's cycle, built at start-up.
#[derive(Debug, Clone)]
pub struct Supervision {
    /// The state machine (starts in `Init`; the drives must be enabled by an operator command).
    pub lifecycle: Lifecycle,
    /// Drive feedback and heartbeats, ml-worker and operator watchdogs.
    pub watchdogs: SafetyWatchdogs<MAX_AXES>,
    /// Contact detection on the torque feedback.
    pub contact: ContactDetector<MAX_AXES>,
    /// Home pose, per axis (arm by arm: joints, then the gripper).
    pub home: [f64; MAX_AXES],
    /// Homing is done when every axis's command and measured position are within this of the
    /// home pose (rad; grippers: opening)...
    pub home_tolerance: f64,
    /// ...and every axis moves slower than this (rad/s).
    pub rest_speed: f64,
    /// Workspace, table and arm-distance checks.
    pub cartesian: CartesianGuard,
    /// Per axis: the gripper force limit, per mille of rated torque (0: not a gripper, no
    /// limit). At the limit the gripper is not closed further.
    pub gripper_force_permille: [f64; MAX_AXES],
}
