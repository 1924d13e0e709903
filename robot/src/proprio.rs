//! The policy's proprio features: what vca-rt publishes as `Proprio.state` and what the
//! lock-step simulation feeds a policy, from one function, so that training on recordings and
//! evaluation in simulation see the same numbers for the same joint positions.
//!
//! Layout, per arm in config order: tool position (m, robot frame), the tool's 6-D rotation
//! (first two columns of its rotation matrix), the gripper opening in [0, 1]; then, for two
//! arms, arm 1's tool in arm 0's tool frame (translation m, 6-D rotation). 29 values for two
//! 6-joint arms with grippers.

use crate::kinematics::{ArmKinematics, arm_features, relative_features};

/// Per-arm features (tool position, 6-D rotation, gripper).
pub const ARM_FEATURES: usize = 10;
/// Relative-pose features between two arms (translation, 6-D rotation).
pub const RELATIVE_FEATURES: usize = 9;

/// Number of features for `arms` arms: 10 per arm, plus 9 for exactly two.
pub const fn feature_count(arms: usize) -> usize {
    ARM_FEATURES * arms + if arms == 2 { RELATIVE_FEATURES } else { 0 }
}

/// The proprio features of the joint positions `q` (rad; each arm's joints then its gripper,
/// arm by arm as `kinematics`), as `f32`. The gripper is clamped to [0, 1].
///
/// # Panics
/// If `q` is shorter than the arms' joints and grippers (a caller's layout error).
pub fn features(kinematics: &[ArmKinematics], q: &[f64]) -> Vec<f32> {
    let mut state = Vec::with_capacity(feature_count(kinematics.len()));
    let mut tools = Vec::with_capacity(kinematics.len());
    let mut first = 0;
    for kin in kinematics {
        let n = kin.joints();
        let tool = kin.forward(&q[first..first + n]);
        let gripper = q[first + n].clamp(0.0, 1.0);
        state.extend(arm_features(&tool, gripper).iter().map(|&v| v as f32));
        tools.push(tool);
        first += n + 1;
    }
    if let [t0, t1] = tools[..] {
        state.extend(relative_features(&t0, &t1).iter().map(|&v| v as f32));
    }
    state
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::RobotConfig;
    use std::path::Path;

    #[test]
    fn two_arms_give_29_features_with_the_grippers_clamped() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/sim.toml");
        let cfg = RobotConfig::load(&path).unwrap();
        let kin: Vec<ArmKinematics> = cfg
            .arms
            .iter()
            .map(|a| ArmKinematics::from_config(&cfg, a).unwrap())
            .collect();
        let mut q: Vec<f64> = cfg.arms.iter().flat_map(|a| a.home.clone()).collect();
        let g = kin[0].joints();
        q[g] = 1.5;
        let f = features(&kin, &q);
        assert_eq!(f.len(), feature_count(2));
        assert_eq!(f.len(), 29);
        assert_eq!(f[ARM_FEATURES - 1], 1.0, "gripper clamped to 1");
        // The second arm's tool position is its own forward kinematics.
        let n1 = kin[1].joints();
        let t1 = kin[1].forward(&q[g + 1..g + 1 + n1]).translation.vector;
        assert_eq!(f[ARM_FEATURES], t1.x as f32);
        // Relative translation: arm 1's tool in arm 0's tool frame.
        let t0 = kin[0].forward(&q[..g]);
        let rel = (t0.inverse() * kin[1].forward(&q[g + 1..g + 1 + n1]))
            .translation
            .vector;
        assert_eq!(f[2 * ARM_FEATURES], rel.x as f32);
    }
}
