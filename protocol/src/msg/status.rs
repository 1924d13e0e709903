//! `vca_msgs/msg/RtStatus`: rt-core's state, counters and loop health, published a few times a
//! second. The fields are settled here once; rt-core fills them.

use serde::{Deserialize, Serialize};

use crate::error::ValidationError;
use crate::message::{Message, MsgDef, check, wire_enum};
use crate::msg::Header;

wire_enum! {
    /// rt-core's lifecycle state. The states mean hardware conditions (as in ros2_control):
    /// `Init` no communication, `Disabled` feedback read but no commands accepted, the others
    /// powered and commanded. `Idle`, `Executing` and `Starved` are told apart by what the chunks
    /// do, not by prompts (rt-core never sees prompts).
    pub enum RtState {
        /// Starting: configuring the buses and drives.
        #[default]
        Init = 0,
        /// Drives communicating, power stage off; commands other than enable are ignored.
        Disabled = 1,
        /// Bringing the drives to CiA 402 "operation enabled".
        Enabling = 2,
        /// Enabled, holding: no chunk commands motion (commanded speed below the threshold).
        Idle = 3,
        /// Chunks command motion.
        Executing = 4,
        /// The chunks ran out while commanding motion: holding smoothly, waiting for a chunk.
        Starved = 5,
        /// Moving to the home pose (explicit command or start-up).
        Homing = 6,
        /// A drive or bus fault; all axes quick-stopped; cleared only by a clear-fault command.
        Fault = 7,
        /// Latched e-stop (quick stop issued); cleared only by a clear-fault command.
        EStop = 8,
    }
}

wire_enum! {
    /// What latched the software e-stop.
    pub enum EStopSource {
        /// No e-stop latched.
        #[default]
        None = 0,
        /// An operator's e-stop command (console button or space bar).
        Operator = 1,
        /// A drive reported a fault or left operation enabled unexpectedly.
        DriveFault = 2,
        /// Drive feedback stopped arriving (feedback watchdog).
        FeedbackLost = 3,
        /// A CAN bus went bus-off.
        BusOff = 4,
        /// Contact detected from the torque feedback.
        Contact = 5,
        /// A safety limit (workspace, table, arm-to-arm distance) could not be kept.
        SafetyLimit = 6,
        /// rt-core itself (servo overrun storm, internal error).
        Internal = 7,
    }
}

/// Chunks rejected, by reason (each counter monotonic since start).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct RejectionCounters {
    /// Undecodable bytes (or a payload of another message type).
    pub malformed: u64,
    /// Missing or unknown protocol version.
    pub unknown_version: u64,
    /// NaN or infinite values.
    pub non_finite: u64,
    /// Action dimension or space not the robot's.
    pub wrong_dimension: u64,
    /// Every action's tick already passed on arrival.
    pub stale: u64,
    /// Sequence number not above the last accepted one.
    pub out_of_order: u64,
    /// Same sequence number as an accepted chunk.
    pub duplicate: u64,
    /// Values outside the joint or gripper ranges.
    pub out_of_range: u64,
}

impl RejectionCounters {
    /// Definition of `vca_msgs/msg/RejectionCounters`.
    pub const DEF: &'static MsgDef = &MsgDef {
        name: "vca_msgs/msg/RejectionCounters",
        text: "# chunks rejected, by reason, since start\n\
               uint64 malformed\n\
               uint64 unknown_version\n\
               uint64 non_finite\n\
               uint64 wrong_dimension\n\
               uint64 stale\n\
               uint64 out_of_order\n\
               uint64 duplicate\n\
               uint64 out_of_range\n",
        deps: &[],
    };

    /// Every counter with its snake_case name, in declaration order (for reports).
    pub fn by_reason(&self) -> [(&'static str, u64); 8] {
        [
            ("malformed", self.malformed),
            ("unknown_version", self.unknown_version),
            ("non_finite", self.non_finite),
            ("wrong_dimension", self.wrong_dimension),
            ("stale", self.stale),
            ("out_of_order", self.out_of_order),
            ("duplicate", self.duplicate),
            ("out_of_range", self.out_of_range),
        ]
    }

    /// Sum of all counters.
    pub fn total(&self) -> u64 {
        self.malformed
            + self.unknown_version
            + self.non_finite
            + self.wrong_dimension
            + self.stale
            + self.out_of_order
            + self.duplicate
            + self.out_of_range
    }
}

/// Health of one drive (joint or gripper).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct JointHealth {
    /// Joint name from the robot config.
    pub name: String,
    /// Index of the bus in [`RtStatus::buses`].
    pub bus: u8,
    /// CANopen node id, 1..=127.
    pub node_id: u8,
    /// CiA 402 "operation enabled".
    pub enabled: bool,
    /// CiA 402 fault bit set.
    pub fault: bool,
    /// Last CiA 402 statusword (0x6041).
    pub statusword: u16,
    /// Last error code (0x603F or the EMCY code), 0 when none.
    pub fault_code: u16,
    /// Measured position, rad (gripper: [0, 1]).
    pub position: f32,
    /// Commanded minus measured position, rad (gripper: [0, 1] units).
    pub following_error: f32,
    /// Measured torque, per mille of rated torque (0x6077).
    pub torque_permille: f32,
    /// Age of the newest feedback from this drive, ms.
    pub feedback_age_ms: f32,
}

impl JointHealth {
    /// Definition of `vca_msgs/msg/JointHealth`.
    pub const DEF: &'static MsgDef = &MsgDef {
        name: "vca_msgs/msg/JointHealth",
        text: "string name\n\
               # index into RtStatus.buses\n\
               uint8 bus\n\
               uint8 node_id\n\
               # CiA 402 operation enabled\n\
               bool enabled\n\
               bool fault\n\
               uint16 statusword\n\
               # 0x603F or EMCY code, 0 when none\n\
               uint16 fault_code\n\
               # rad (gripper [0,1])\n\
               float32 position\n\
               # commanded - measured\n\
               float32 following_error\n\
               # per mille of rated torque\n\
               float32 torque_permille\n\
               float32 feedback_age_ms\n",
        deps: &[],
    };
}

/// Servo loop timing over a recent window.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct LoopStats {
    /// Configured period, µs.
    pub period_target_us: f32,
    /// Median measured period, µs.
    pub period_p50_us: f32,
    /// 99th percentile measured period, µs.
    pub period_p99_us: f32,
    /// Largest measured period, µs.
    pub period_max_us: f32,
    /// Cycles that missed their deadline since start.
    pub overruns: u64,
    /// Cycles the window covers.
    pub window: u32,
}

impl LoopStats {
    /// Definition of `vca_msgs/msg/LoopStats`.
    pub const DEF: &'static MsgDef = &MsgDef {
        name: "vca_msgs/msg/LoopStats",
        text: "# servo loop timing over a recent window, microseconds\n\
               float32 period_target_us\n\
               float32 period_p50_us\n\
               float32 period_p99_us\n\
               float32 period_max_us\n\
               # deadline misses since start\n\
               uint64 overruns\n\
               uint32 window\n",
        deps: &[],
    };
}

/// Load and errors of one CAN bus.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct BusLoad {
    /// Bus name from the robot config (interface, e.g. `can0`).
    pub name: String,
    /// Load the PDO mapping implies at the servo rate, % of the bit rate.
    pub configured_load_percent: f32,
    /// Load measured from the frames seen, % of the bit rate.
    pub measured_load_percent: f32,
    /// Frames sent since start.
    pub tx_frames: u64,
    /// Frames received since start.
    pub rx_frames: u64,
    /// Error frames since start.
    pub error_frames: u64,
    /// The controller is bus-off.
    pub bus_off: bool,
}

impl BusLoad {
    /// Definition of `vca_msgs/msg/BusLoad`.
    pub const DEF: &'static MsgDef = &MsgDef {
        name: "vca_msgs/msg/BusLoad",
        text: "string name\n\
               # percent of the bit rate\n\
               float32 configured_load_percent\n\
               float32 measured_load_percent\n\
               uint64 tx_frames\n\
               uint64 rx_frames\n\
               uint64 error_frames\n\
               bool bus_off\n",
        deps: &[],
    };
}

/// rt-core's status.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct RtStatus {
    /// `stamp`: when the status was assembled; `frame_id`: `robot`.
    pub header: Header,
    /// Lifecycle state.
    pub state: RtState,
    /// Servo ticks since start.
    pub servo_tick: u64,
    /// Current policy tick (the `t_obs` of the newest Proprio).
    pub policy_tick: u64,
    /// Policy ticks between the newest accepted chunk's `t_obs` and its arrival; -1 before the
    /// first chunk.
    pub chunk_latency_ticks: i64,
    /// Age of the newest accepted chunk, ms; -1 before the first chunk.
    pub chunk_age_ms: f32,
    /// Chunks accepted since start.
    pub chunks_accepted: u64,
    /// Transitions into starvation since start.
    pub starvation_events: u64,
    /// Chunks rejected, by reason.
    pub rejected: RejectionCounters,
    /// Commands the safety limiter changed since start.
    pub limit_interventions: u64,
    /// One entry per drive, arm by arm, joints then gripper.
    pub joints: Vec<JointHealth>,
    /// Servo loop timing.
    pub loop_stats: LoopStats,
    /// One entry per CAN bus.
    pub buses: Vec<BusLoad>,
    /// What latched the e-stop ([`EStopSource::None`] unless `state` is [`RtState::EStop`]).
    pub estop_source: EStopSource,
    /// Human-readable detail of the e-stop or fault, empty when none.
    pub estop_reason: String,
    /// The operator's console heartbeat is fresh.
    pub operator_present: bool,
    /// The ml-worker heartbeat is fresh.
    pub worker_alive: bool,
    /// Commands not executed since start because they would leave the Cartesian workspace or go
    /// below the table (held or scaled back).
    pub workspace_holds: u64,
    /// Commands not executed since start because they would bring the arms closer than the
    /// minimum distance (held).
    pub arm_distance_holds: u64,
    /// rt-core follows the teleoperation master arm instead of the policy's chunks.
    pub teleop: bool,
}

impl Message for RtStatus {
    const DEF: &'static MsgDef = &MsgDef {
        name: "vca_msgs/msg/RtStatus",
        text: "# rt-core's state, counters and loop health.\n\
               uint8 STATE_INIT=0\n\
               uint8 STATE_DISABLED=1\n\
               uint8 STATE_ENABLING=2\n\
               uint8 STATE_IDLE=3\n\
               uint8 STATE_EXECUTING=4\n\
               uint8 STATE_STARVED=5\n\
               uint8 STATE_HOMING=6\n\
               uint8 STATE_FAULT=7\n\
               uint8 STATE_ESTOP=8\n\
               uint8 ESTOP_NONE=0\n\
               uint8 ESTOP_OPERATOR=1\n\
               uint8 ESTOP_DRIVE_FAULT=2\n\
               uint8 ESTOP_FEEDBACK_LOST=3\n\
               uint8 ESTOP_BUS_OFF=4\n\
               uint8 ESTOP_CONTACT=5\n\
               uint8 ESTOP_SAFETY_LIMIT=6\n\
               uint8 ESTOP_INTERNAL=7\n\
               std_msgs/Header header\n\
               uint8 state\n\
               uint64 servo_tick\n\
               uint64 policy_tick\n\
               # -1 before the first chunk\n\
               int64 chunk_latency_ticks\n\
               float32 chunk_age_ms\n\
               uint64 chunks_accepted\n\
               uint64 starvation_events\n\
               vca_msgs/RejectionCounters rejected\n\
               uint64 limit_interventions\n\
               vca_msgs/JointHealth[] joints\n\
               vca_msgs/LoopStats loop_stats\n\
               vca_msgs/BusLoad[] buses\n\
               uint8 estop_source\n\
               string estop_reason\n\
               bool operator_present\n\
               bool worker_alive\n\
               uint64 workspace_holds\n\
               uint64 arm_distance_holds\n\
               bool teleop\n",
        deps: &[
            Header::DEF,
            RejectionCounters::DEF,
            JointHealth::DEF,
            LoopStats::DEF,
            BusLoad::DEF,
        ],
    };

    fn validate(&self) -> Result<(), ValidationError> {
        self.header.validate()?;
        check::finite32("RtStatus.chunk_age_ms", &[self.chunk_age_ms])?;
        for j in &self.joints {
            check::finite32(
                "RtStatus.joints",
                &[
                    j.position,
                    j.following_error,
                    j.torque_permille,
                    j.feedback_age_ms,
                ],
            )?;
            if usize::from(j.bus) >= self.buses.len() {
                return Err(ValidationError::Invalid {
                    field: "RtStatus.joints.bus",
                    reason: "index past the end of buses",
                });
            }
        }
        let l = &self.loop_stats;
        check::finite32(
            "RtStatus.loop_stats",
            &[
                l.period_target_us,
                l.period_p50_us,
                l.period_p99_us,
                l.period_max_us,
            ],
        )?;
        for b in &self.buses {
            check::finite32(
                "RtStatus.buses",
                &[b.configured_load_percent, b.measured_load_percent],
            )?;
        }
        Ok(())
    }
}
