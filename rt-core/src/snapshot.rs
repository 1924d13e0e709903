//! [`ServoSnapshot`]: the servo thread's state at one policy tick, as it hands it to the bus
//! side (which builds Proprio, Action, JointState and RtStatus from it). Plain data, `Copy`, so
//! that handing it over allocates nothing.

use vca_protocol::msg::{EStopSource, RejectionCounters, RtState};

use crate::capacity::{MAX_AXES, MAX_BUSES};
use crate::lifecycle::ServoSource;

/// What the servo thread hands the bus side at every policy tick. Units: rad and rad/s
/// (grippers: opening `[0, 1]`), ns; arrays are valid for the first `axes` / `buses` entries.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ServoSnapshot {
    /// Servo tick.
    pub servo_tick: u64,
    /// Policy tick (`servo_tick / substeps`): the `t_obs` of the Proprio built from this.
    pub policy_tick: u64,
    /// Monotonic wake time of the tick, ns.
    pub now_ns: u64,
    /// Axes used (arm by arm: joints, then the gripper).
    pub axes: usize,
    /// Measured positions, rad (grippers: [0, 1]).
    pub position: [f64; MAX_AXES],
    /// Measured velocities, rad/s.
    pub velocity: [f64; MAX_AXES],
    /// Commands sent this tick, rad (grippers: [0, 1]).
    pub command: [f64; MAX_AXES],
    /// Last CiA 402 statusword of each axis.
    pub statusword: [u16; MAX_AXES],
    /// Each axis is in "operation enabled".
    pub enabled: [bool; MAX_AXES],
    /// Each axis reports a fault.
    pub fault: [bool; MAX_AXES],
    /// Measured torque, per mille of rated.
    pub torque_permille: [i16; MAX_AXES],
    /// Age of each axis's newest position feedback, ns.
    pub feedback_age_ns: [u64; MAX_AXES],
    /// Buses used.
    pub buses: usize,
    /// Per bus: cycles, feedback frames expected, received, lost (since start).
    pub bus_feedback: [[u64; 4]; MAX_BUSES],
    /// Per bus: the controller is bus-off.
    pub bus_off: [bool; MAX_BUSES],
    /// State.
    pub state: RtState,
    /// What latched the e-stop, if anything.
    pub estop: EStopSource,
    /// The operator's console was heard from within its watchdog timeout.
    pub operator_present: bool,
    /// The ml-worker was heard from within its watchdog timeout.
    pub worker_alive: bool,
    /// Where the servo command came from this tick.
    pub source: ServoSource,
    /// Operator commands the lifecycle refused so far.
    pub commands_refused: u64,
    /// Chunks rejected so far, by reason.
    pub rejected: RejectionCounters,
    /// Chunks accepted so far.
    pub chunks_accepted: u64,
    /// Latency of the newest accepted chunk, policy ticks.
    pub chunk_latency_ticks: Option<u64>,
    /// Age of the newest accepted chunk, policy ticks.
    pub chunk_age_ticks: Option<u64>,
    /// Transitions into starvation so far.
    pub starvation_events: u64,
    /// Commands the limiter changed so far.
    pub limit_interventions: u64,
    /// Feedback frames expected and received so far, all buses.
    pub feedback_expected: u64,
    /// Feedback frames received so far.
    pub feedback_received: u64,
    /// Ticks whose command was scaled back or held for the workspace or the table, so far.
    pub workspace_holds: u64,
    /// Ticks whose command was held for the minimum distance between the arms, so far.
    pub arm_distance_holds: u64,
    /// Ticks the arm-distance check ran with the handover minimum (a chunk flagged a
    /// handover), so far.
    pub handover_ticks: u64,
    /// Whether it ran with the handover minimum at this tick (what the commanded `Action`
    /// records as `handover`).
    pub handover: bool,
    /// Ticks a gripper was kept from closing further at its force limit, so far.
    pub gripper_force_holds: u64,
    /// Following the teleoperation source instead of chunks.
    pub teleop: bool,
    /// Per bus: the CANopen start-up is being re-run (recovery of a lost drive).
    pub restarting: [bool; MAX_BUSES],
}
