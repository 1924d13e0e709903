//! The range of every action value the robot accepts, from the robot config: one rule for
//! rt-core's chunk inbox (which rejects a chunk with a value outside it), the lock-step
//! simulation (which uses that inbox) and the ml-worker (which keeps its predictions inside
//! it), so that what the evaluation runs is what the deployed controller would accept.
//!
//! Joint positions: each joint's `[position_min, position_max]`, rad; end-effector poses: the
//! tool position inside the `[safety]` workspace box (m) and the 6-D rotation's components in
//! [-1, 1]; grippers: the normalised opening in [0, 1].

use vca_protocol::msg::ActionSpace;

use crate::config::RobotConfig;

/// Per-value lower and upper bounds of one action (arm by arm, in the config's action space).
#[derive(Debug, Clone, PartialEq)]
pub struct ActionBounds {
    /// Lowest value of each action component.
    pub lower: Vec<f64>,
    /// Highest value of each action component (`>= lower`).
    pub upper: Vec<f64>,
}

impl ActionBounds {
    /// The bounds of `cfg`'s action space ([`RobotConfig::action_dim`] values).
    pub fn from_config(cfg: &RobotConfig) -> Self {
        let mut lower = Vec::with_capacity(cfg.action_dim());
        let mut upper = Vec::with_capacity(cfg.action_dim());
        for arm in &cfg.arms {
            if cfg.policy.action_space == ActionSpace::EndEffectorPose {
                lower.extend(cfg.safety.workspace_min);
                upper.extend(cfg.safety.workspace_max);
                lower.extend([-1.0; 6]);
                upper.extend([1.0; 6]);
            } else {
                for j in &arm.joint {
                    lower.push(j.position_min);
                    upper.push(j.position_max);
                }
            }
            lower.push(0.0);
            upper.push(1.0);
        }
        ActionBounds { lower, upper }
    }

    /// Values per action.
    pub fn dim(&self) -> usize {
        self.lower.len()
    }

    /// Clamps every action of `actions` (rows of [`Self::dim`] values; a trailing partial row
    /// is clamped as far as it goes) into the bounds; returns how many values were moved. NaN
    /// is left as it is (the receiver rejects it as non-finite, never executes it).
    pub fn clamp(&self, actions: &mut [f32]) -> usize {
        let mut moved = 0;
        for row in actions.chunks_mut(self.dim().max(1)) {
            for ((v, &lo), &hi) in row.iter_mut().zip(&self.lower).zip(&self.upper) {
                let c = v.clamp(lo as f32, hi as f32);
                if c != *v && !v.is_nan() {
                    *v = c;
                    moved += 1;
                }
            }
        }
        moved
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    fn sim() -> RobotConfig {
        RobotConfig::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/sim.toml"))
            .unwrap()
    }

    #[test]
    fn joint_ranges_then_the_gripper_per_arm() {
        let cfg = sim();
        let b = ActionBounds::from_config(&cfg);
        assert_eq!(b.dim(), cfg.action_dim());
        let j = &cfg.arms[0].joint;
        assert_eq!(b.lower[0], j[0].position_min);
        assert_eq!(b.upper[j.len() - 1], j[j.len() - 1].position_max);
        assert_eq!((b.lower[j.len()], b.upper[j.len()]), (0.0, 1.0));
        assert_eq!((b.lower[b.dim() - 1], b.upper[b.dim() - 1]), (0.0, 1.0));
    }

    #[test]
    fn clamp_moves_only_values_outside_and_counts_them() {
        let cfg = sim();
        let b = ActionBounds::from_config(&cfg);
        let g = cfg.arms[0].joint.len();
        let mut rows: Vec<f32> = cfg
            .arms
            .iter()
            .flat_map(|a| a.home.iter().map(|&q| q as f32))
            .collect();
        rows.extend(rows.clone());
        let home = rows.clone();
        rows[g] = 1.05;
        rows[b.dim() + g] = -0.01;
        rows[1] = f32::NAN;
        assert_eq!(b.clamp(&mut rows), 2);
        assert_eq!(rows[g], 1.0);
        assert_eq!(rows[b.dim() + g], 0.0);
        assert!(rows[1].is_nan(), "NaN is the receiver's to reject");
        for (i, (&r, &h)) in rows.iter().zip(&home).enumerate() {
            if i != g && i != b.dim() + g && i != 1 {
                assert_eq!(r, h);
            }
        }
    }
}
