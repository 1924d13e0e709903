//! `vca_msgs/msg/OperatorCommand`: what the operator's console (or a script) asks of the system.

use serde::{Deserialize, Serialize};

use crate::error::ValidationError;
use crate::message::{Message, MsgDef, check, wire_enum};
use crate::msg::Header;

wire_enum! {
    /// The command.
    pub enum CommandKind {
        /// "I am here": the operator-presence watchdog's input, a few times a second.
        #[default]
        Heartbeat = 0,
        /// Bring the drives to operation enabled and hold.
        Enable = 1,
        /// Hold, then switch the power stages off.
        Disable = 2,
        /// Move to the configured home pose.
        Home = 3,
        /// Quick stop and latch the e-stop.
        EStop = 4,
        /// Reset drive faults and release a latched e-stop whose cause is gone.
        ClearFault = 5,
        /// Select the class whose mask drives the policy ([`OperatorCommand::class_id`]).
        SelectClass = 6,
        /// Start recording an episode named [`OperatorCommand::task_name`].
        StartEpisode = 7,
        /// Stop recording with [`OperatorCommand::outcome`] (and failure category).
        StopEpisode = 8,
        /// Stop recording and delete the episode.
        DiscardEpisode = 9,
        /// rt-core follows the policy's action chunks (the default).
        FollowPolicy = 10,
        /// rt-core follows the teleoperation master arm (data collection), under the same limits.
        FollowTeleop = 11,
        /// Under teleoperation: the operator is handing an object from one arm to the other
        /// (a held console key or a pedal). Until [`CommandKind::HandoverEnd`], rt-core runs
        /// the arm-distance check with the handover minimum for the wrists and tools and records
        /// `Action.handover`, the label a policy's handover head learns. Ignored while
        /// following the policy, whose chunks carry their own flag (protocol version 4).
        HandoverBegin = 12,
        /// Under teleoperation: the handover is over; the normal minimum applies again.
        HandoverEnd = 13,
    }
}

wire_enum! {
    /// How an episode ended.
    pub enum EpisodeOutcome {
        /// Not an episode stop.
        #[default]
        None = 0,
        /// The task succeeded.
        Success = 1,
        /// The task failed ([`OperatorCommand::failure_category`] says how).
        Failure = 2,
        /// Stopped before the task could end.
        Aborted = 3,
    }
}

wire_enum! {
    /// Why an episode failed: the paper's failure categories.
    pub enum FailureCategory {
        /// Not a failure.
        #[default]
        None = 0,
        /// Poor grasp: the object slipped or was never held.
        PoorGrasp = 1,
        /// The handover between the arms failed.
        Handover = 2,
        /// The robot took another object than the one selected.
        WrongTarget = 3,
        /// The object was not placed correctly (wrong bin, missed the rod).
        Placement = 4,
        /// Anything else (see the note).
        Other = 5,
    }
}

/// An operator command.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct OperatorCommand {
    /// `stamp`: when the operator issued it; `frame_id`: the console's name.
    pub header: Header,
    /// Increasing per console.
    pub seq: u64,
    /// Which console sent it (several may be open).
    pub operator_id: String,
    /// The command.
    pub command: CommandKind,
    /// Class for [`CommandKind::SelectClass`], 0 otherwise.
    pub class_id: u8,
    /// Task name for [`CommandKind::StartEpisode`] (non-empty there), empty otherwise.
    pub task_name: String,
    /// Outcome for [`CommandKind::StopEpisode`].
    pub outcome: EpisodeOutcome,
    /// Failure category when `outcome` is [`EpisodeOutcome::Failure`].
    pub failure_category: FailureCategory,
    /// Free text recorded with the episode.
    pub note: String,
}

impl Message for OperatorCommand {
    const DEF: &'static MsgDef = &MsgDef {
        name: "vca_msgs/msg/OperatorCommand",
        text: "# A command from the operator's console.\n\
               uint8 CMD_HEARTBEAT=0\n\
               uint8 CMD_ENABLE=1\n\
               uint8 CMD_DISABLE=2\n\
               uint8 CMD_HOME=3\n\
               uint8 CMD_ESTOP=4\n\
               uint8 CMD_CLEAR_FAULT=5\n\
               uint8 CMD_SELECT_CLASS=6\n\
               uint8 CMD_START_EPISODE=7\n\
               uint8 CMD_STOP_EPISODE=8\n\
               uint8 CMD_DISCARD_EPISODE=9\n\
               uint8 CMD_FOLLOW_POLICY=10\n\
               uint8 CMD_FOLLOW_TELEOP=11\n\
               uint8 CMD_HANDOVER_BEGIN=12\n\
               uint8 CMD_HANDOVER_END=13\n\
               uint8 OUTCOME_NONE=0\n\
               uint8 OUTCOME_SUCCESS=1\n\
               uint8 OUTCOME_FAILURE=2\n\
               uint8 OUTCOME_ABORTED=3\n\
               uint8 FAILURE_NONE=0\n\
               uint8 FAILURE_POOR_GRASP=1\n\
               uint8 FAILURE_HANDOVER=2\n\
               uint8 FAILURE_WRONG_TARGET=3\n\
               uint8 FAILURE_PLACEMENT=4\n\
               uint8 FAILURE_OTHER=5\n\
               std_msgs/Header header\n\
               uint64 seq\n\
               string operator_id\n\
               uint8 command\n\
               # CMD_SELECT_CLASS\n\
               uint8 class_id\n\
               # CMD_START_EPISODE\n\
               string task_name\n\
               # CMD_STOP_EPISODE\n\
               uint8 outcome\n\
               uint8 failure_category\n\
               string note\n",
        deps: &[Header::DEF],
    };

    fn validate(&self) -> Result<(), ValidationError> {
        self.header.validate()?;
        match self.command {
            CommandKind::SelectClass => check::range(
                "OperatorCommand.class_id",
                f64::from(self.class_id),
                0.0,
                f64::from(crate::msg::MAX_CLASSES - 1),
            ),
            CommandKind::StartEpisode if self.task_name.trim().is_empty() => {
                Err(ValidationError::Invalid {
                    field: "OperatorCommand.task_name",
                    reason: "start episode needs a task name",
                })
            }
            CommandKind::StopEpisode
                if (self.outcome == EpisodeOutcome::Failure)
                    != (self.failure_category != FailureCategory::None) =>
            {
                Err(ValidationError::Invalid {
                    field: "OperatorCommand.failure_category",
                    reason: "set exactly when the outcome is a failure",
                })
            }
            _ => Ok(()),
        }
    }
}
