//! `vca_msgs/msg/Proprio`: the robot state the policy sees, one per policy tick.

use serde::{Deserialize, Serialize};

use crate::error::ValidationError;
use crate::message::{Message, MsgDef, check};
use crate::msg::Header;

/// Values per arm in [`Proprio::state`]: position (3), 6-D rotation (6), gripper (1).
pub const ARM_STATE_DIM: usize = 10;
/// Values of the relative pose of arm 1 in arm 0's end-effector frame: translation (3), 6-D rotation (6).
pub const RELATIVE_POSE_DIM: usize = 9;

/// Longest [`Proprio::state`] of another robot's layout (`num_arms` 0).
pub const MAX_OTHER_STATE_DIM: usize = 1024;

/// Length of [`Proprio::state`] for `num_arms` arms in VCA's layout: 10 for one arm, 29 for
/// two (0 arms, another robot's layout, has no fixed length: see [`Proprio::num_arms`]).
pub fn state_dim(num_arms: u8) -> usize {
    ARM_STATE_DIM * usize::from(num_arms) + if num_arms == 2 { RELATIVE_POSE_DIM } else { 0 }
}

/// Proprioception at one policy tick, published by rt-core at the policy rate.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Proprio {
    /// `stamp`: when the drive feedback was read; `frame_id`: `robot`.
    pub header: Header,
    /// Policy tick of this observation. A chunk computed from it carries the same `t_obs`.
    pub t_obs: u64,
    /// Number of arms of VCA's state layout, 1 or 2; or 0: `state` is another robot's state
    /// in that robot's own layout (e.g. a LeRobot dataset's `observation.state` of joint
    /// positions), 1 to [`MAX_OTHER_STATE_DIM`] values, taken as they are (version 6). rt-core
    /// always publishes 1 or 2.
    pub num_arms: u8,
    /// Policy state ([`state_dim`] values): per arm the end-effector position in the robot frame
    /// (m), the first two columns of its rotation matrix (Zhou et al. 2019; column-major:
    /// r11 r21 r31 r12 r22 r32), and the gripper opening in [0, 1]; then, for two arms, the pose
    /// of arm 1's end effector in arm 0's end-effector frame (translation m, 6-D rotation).
    /// With `num_arms` 0, another robot's state (finite, any meaning).
    pub state: Vec<f32>,
    /// Measured joint positions, arm by arm, each arm's joints (rad) then its gripper ([0, 1]).
    pub joint_positions: Vec<f64>,
    /// Measured joint velocities in the same order (rad/s; gripper 1/s); empty if not measured.
    pub joint_velocities: Vec<f64>,
}

impl Message for Proprio {
    const DEF: &'static MsgDef = &MsgDef {
        name: "vca_msgs/msg/Proprio",
        text: "# Proprioception at one policy tick, published by rt-core at the policy rate.\n\
               std_msgs/Header header\n\
               # Policy tick of this observation; a chunk computed from it carries the same t_obs.\n\
               uint64 t_obs\n\
               # 1 or 2; 0: state is another robot's, in its own layout (1 to 1024 values)\n\
               uint8 num_arms\n\
               # Per arm: ee position (m, robot frame), first two rotation columns (r11 r21 r31 r12 r22 r32),\n\
               # gripper [0,1]; for two arms then arm 1's ee pose in arm 0's ee frame (m, 6-D rotation). 10 or 29 values.\n\
               float32[] state\n\
               # rad per joint, then the gripper [0,1], arm by arm\n\
               float64[] joint_positions\n\
               # rad/s, same order; empty if not measured\n\
               float64[] joint_velocities\n",
        deps: &[Header::DEF],
    };

    fn validate(&self) -> Result<(), ValidationError> {
        self.header.validate()?;
        check::range("Proprio.num_arms", f64::from(self.num_arms), 0.0, 2.0)?;
        if self.num_arms == 0 {
            check::range(
                "Proprio.state.len()",
                self.state.len() as f64,
                1.0,
                MAX_OTHER_STATE_DIM as f64,
            )?;
        } else {
            check::len("Proprio.state", state_dim(self.num_arms), self.state.len())?;
        }
        check::finite32("Proprio.state", &self.state)?;
        for arm in 0..usize::from(self.num_arms) {
            let gripper = self.state[arm * ARM_STATE_DIM + ARM_STATE_DIM - 1];
            check::range("Proprio.state[gripper]", f64::from(gripper), 0.0, 1.0)?;
        }
        check::finite64("Proprio.joint_positions", &self.joint_positions)?;
        if !self.joint_velocities.is_empty() {
            check::len(
                "Proprio.joint_velocities",
                self.joint_positions.len(),
                self.joint_velocities.len(),
            )?;
            check::finite64("Proprio.joint_velocities", &self.joint_velocities)?;
        }
        Ok(())
    }
}
