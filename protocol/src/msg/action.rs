//! `vca_msgs/msg/ActionChunk` (policy output) and `vca_msgs/msg/Action` (what rt-core commanded).

use serde::{Deserialize, Serialize};

use crate::cdr::DecodeLimits;
use crate::error::{DecodeError, ValidationError};
use crate::message::{Message, MsgDef, check, wire_enum};
use crate::msg::Header;

wire_enum! {
    /// What the values of an action mean.
    pub enum ActionSpace {
        /// Per arm: joint positions (rad), then the gripper in [0, 1]. 7 per 6-DoF arm.
        #[default]
        JointPositions = 0,
        /// Per arm: end-effector position (m, robot frame), 6-D rotation (first two columns of
        /// the rotation matrix), gripper in [0, 1]. 10 per arm.
        EndEffectorPose = 1,
    }
}

impl ActionSpace {
    /// Values per arm for an arm with `joints` joints.
    pub fn dim_per_arm(self, joints: usize) -> usize {
        match self {
            ActionSpace::JointPositions => joints + 1,
            ActionSpace::EndEffectorPose => 10,
        }
    }
}

/// Largest chunk length accepted.
pub const MAX_CHUNK_LEN: u32 = 4096;
/// Largest action dimension accepted.
pub const MAX_ACTION_DIM: u32 = 256;

/// A chunk of `length` future actions predicted by the policy from the observation of tick
/// `t_obs`. Action `i` (row `i` of [`ActionChunk::actions`]) is meant for policy tick `t_obs + i`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ActionChunk {
    /// `stamp`: when the chunk was published; `frame_id`: `robot`.
    pub header: Header,
    /// Strictly increasing per worker process (restarts begin again at 0 with a new `model_id`
    /// or header stamp; rt-core tracks it per source).
    pub seq: u64,
    /// Policy tick of the [`crate::msg::Proprio`] the chunk was computed from.
    pub t_obs: u64,
    /// Rate of the actions inside the chunk, Hz, in (0, 1000].
    pub policy_rate_hz: f32,
    /// Number of actions K, `1..=MAX_CHUNK_LEN`.
    pub length: u32,
    /// Values per action D, `1..=MAX_ACTION_DIM`.
    pub dim: u32,
    /// What the values mean.
    pub action_space: ActionSpace,
    /// `length * dim` finite values, row-major: action `i` is `actions[i*dim .. (i+1)*dim]`.
    pub actions: Vec<f32>,
    /// Which model produced it (config name and checkpoint hash).
    pub model_id: String,
    /// Wall time of the forward pass, µs.
    pub inference_time_us: u32,
    /// The policy flags a **handover** between the arms while these actions run: rt-core then
    /// applies the smaller handover minimum distance to the pairs of capsules that involve a
    /// wrist or tool segment (every other limit still applies). The flag of the chunk whose
    /// actions are being executed (the newest stored one covering the tick) holds until a chunk
    /// without it takes over. Added in protocol version 2 (appended last, so the layout of the
    /// fields before it is unchanged); a policy that does not know of handovers sends `false`.
    pub handover: bool,
}

impl ActionChunk {
    /// Action `i` (for policy tick `t_obs + i`), if `i < length`.
    pub fn action(&self, i: usize) -> Option<&[f32]> {
        let d = self.dim as usize;
        self.actions.get(i * d..(i + 1) * d)
    }
}

impl Message for ActionChunk {
    const DEF: &'static MsgDef = &MsgDef {
        name: "vca_msgs/msg/ActionChunk",
        text: "# K future actions predicted from the observation of policy tick t_obs;\n\
               # action i is meant for tick t_obs + i.\n\
               uint8 SPACE_JOINT_POSITIONS=0\n\
               uint8 SPACE_END_EFFECTOR_POSE=1\n\
               std_msgs/Header header\n\
               # strictly increasing per worker\n\
               uint64 seq\n\
               uint64 t_obs\n\
               # Hz, (0, 1000]\n\
               float32 policy_rate_hz\n\
               # K, 1..4096\n\
               uint32 length\n\
               # D, 1..256\n\
               uint32 dim\n\
               uint8 action_space\n\
               # length * dim finite values, row-major\n\
               float32[] actions\n\
               string model_id\n\
               # forward pass wall time, microseconds\n\
               uint32 inference_time_us\n\
               # a handover between the arms is under way: the handover minimum distance\n\
               # applies to the wrists and tools (protocol version 2)\n\
               bool handover\n",
        deps: &[Header::DEF],
    };

    fn validate(&self) -> Result<(), ValidationError> {
        self.header.validate()?;
        check::positive(
            "ActionChunk.policy_rate_hz",
            f64::from(self.policy_rate_hz),
            1000.0,
        )?;
        check::range(
            "ActionChunk.length",
            f64::from(self.length),
            1.0,
            f64::from(MAX_CHUNK_LEN),
        )?;
        check::range(
            "ActionChunk.dim",
            f64::from(self.dim),
            1.0,
            f64::from(MAX_ACTION_DIM),
        )?;
        let expected = self.length as usize * self.dim as usize;
        check::len("ActionChunk.actions", expected, self.actions.len())?;
        check::finite32("ActionChunk.actions", &self.actions)
    }
}

wire_enum! {
    /// Who produced a commanded action.
    pub enum ActionSource {
        /// rt-core executing (ensembled) policy chunks.
        #[default]
        Policy = 0,
        /// Teleoperation: the master arms' targets.
        Teleop = 1,
        /// Holding position (starved, operator absent, disabled).
        Hold = 2,
        /// Moving to the home pose on an explicit command or at start-up.
        Home = 3,
        /// The simulation's scripted expert.
        Scripted = 4,
    }
}

/// The targets rt-core actually sent to the drives at one policy tick: what training learns.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Action {
    /// `stamp`: when the targets were sent; `frame_id`: `robot`.
    pub header: Header,
    /// Policy tick the targets belong to.
    pub t_obs: u64,
    /// What `values` mean (joint targets unless the recording runs in end-effector space).
    pub action_space: ActionSpace,
    /// Who produced them.
    pub source: ActionSource,
    /// Finite values, layout as in [`ActionSpace`].
    pub values: Vec<f32>,
    /// Whether the arm-distance check ran with the handover minimum at this tick: the
    /// executed chunk was flagged as a handover ([`ActionChunk::handover`]). The label a policy
    /// learns its own handover flag from. Added in protocol version 3 (appended last).
    pub handover: bool,
}

impl Message for Action {
    const DEF: &'static MsgDef = &MsgDef {
        name: "vca_msgs/msg/Action",
        text: "# The targets rt-core sent to the drives at one policy tick.\n\
               uint8 SPACE_JOINT_POSITIONS=0\n\
               uint8 SPACE_END_EFFECTOR_POSE=1\n\
               uint8 SOURCE_POLICY=0\n\
               uint8 SOURCE_TELEOP=1\n\
               uint8 SOURCE_HOLD=2\n\
               uint8 SOURCE_HOME=3\n\
               uint8 SOURCE_SCRIPTED=4\n\
               std_msgs/Header header\n\
               uint64 t_obs\n\
               uint8 action_space\n\
               uint8 source\n\
               # per arm: joints (rad) then gripper [0,1]; or ee position (m), 6-D rotation, gripper\n\
               float32[] values\n\
               # the handover minimum distance applied at this tick (protocol version 3)\n\
               bool handover\n",
        deps: &[Header::DEF],
    };

    fn validate(&self) -> Result<(), ValidationError> {
        self.header.validate()?;
        if self.values.is_empty() {
            return Err(ValidationError::Invalid {
                field: "Action.values",
                reason: "empty",
            });
        }
        check::finite32("Action.values", &self.values)
    }
}

/// An `Action` as protocol version 2 wrote it (no `handover`).
#[derive(Deserialize)]
struct ActionV2 {
    header: Header,
    t_obs: u64,
    action_space: ActionSpace,
    source: ActionSource,
    values: Vec<f32>,
}

impl Action {
    /// Decodes and validates an `Action` recorded with protocol version 2 (before
    /// `handover`): `handover` is `false`. For reading old recordings; the bus speaks only the
    /// current version.
    pub fn decode_v2(bytes: &[u8], limits: DecodeLimits) -> Result<Action, DecodeError> {
        let v2: ActionV2 = crate::cdr::from_slice(bytes, limits)?;
        let a = Action {
            header: v2.header,
            t_obs: v2.t_obs,
            action_space: v2.action_space,
            source: v2.source,
            values: v2.values,
            handover: false,
        };
        a.validate().map_err(DecodeError::Invalid)?;
        Ok(a)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::msg::Time;

    fn chunk(policy_rate_hz: f32) -> ActionChunk {
        ActionChunk {
            header: Header::new(Time::from_nanos(1), "robot"),
            seq: 1,
            t_obs: 0,
            policy_rate_hz,
            length: 1,
            dim: 1,
            action_space: ActionSpace::JointPositions,
            actions: vec![0.0],
            model_id: String::new(),
            inference_time_us: 0,
            handover: false,
        }
    }

    #[test]
    fn a_rate_outside_its_range_is_reported_with_readable_bounds() {
        assert!(chunk(50.0).validate().is_ok());
        let zero = chunk(0.0).validate().unwrap_err();
        assert_eq!(
            zero.to_string(),
            "ActionChunk.policy_rate_hz = 0 is outside (0, 1000]"
        );
        assert_eq!(zero.reason(), crate::RejectReason::OutOfRange);
        let fast = chunk(2000.0).validate().unwrap_err();
        assert_eq!(
            fast.to_string(),
            "ActionChunk.policy_rate_hz = 2000 is outside (0, 1000]"
        );
    }

    #[test]
    fn a_version_2_action_reads_back_without_its_handover_flag() {
        let a = Action {
            header: Header::new(Time::from_nanos(5), "robot"),
            t_obs: 7,
            action_space: ActionSpace::JointPositions,
            source: ActionSource::Scripted,
            values: vec![0.5, -0.25],
            handover: true,
        };
        let v3 = crate::encode(&a).unwrap();
        // Version 2 wrote the same bytes without the trailing flag.
        let v2 = &v3[..v3.len() - 1];
        assert!(crate::decode::<Action>(v2, DecodeLimits::DEFAULT).is_err());
        let old = Action::decode_v2(v2, DecodeLimits::DEFAULT).unwrap();
        assert_eq!(
            old,
            Action {
                handover: false,
                ..a.clone()
            }
        );
        assert_eq!(
            crate::decode::<Action>(&v3, DecodeLimits::DEFAULT).unwrap(),
            a
        );
    }
}
