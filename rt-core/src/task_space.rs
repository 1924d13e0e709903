//! End-effector action space: actions of 10 values per arm (tool position in the robot frame,
//! m; the 6-D rotation, the first two columns of the tool's rotation matrix; the gripper
//! opening in `[0, 1]`) turned into joint targets by the bounded Levenberg-Marquardt IK of
//! [`ArmKinematics::inverse`], seeded with the current command (so consecutive ticks converge
//! in a few iterations and the solution stays on the current branch), and back
//! ([`TaskSpace::to_actions`], the forward kinematics, for the executor's blend-in reference).
//!
//! The rotation is recovered from its 6-D representation by Gram-Schmidt
//! ([`rotation_from_6d`]); a degenerate one (parallel or zero columns), a non-finite value or an
//! IK that does not converge within its iteration bound keeps the best angles found inside the
//! joint limits (the limiter downstream bounds the motion) and is counted.
//!
//! **Real-time safety**: [`TaskSpace::to_joints`] and [`TaskSpace::to_actions`] are real-time
//! safe: no allocation, no locks, deterministic time (at most
//! [`IkSettings::max_iterations`] iterations per arm).

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

use crate::capacity::{DIM_CAPACITY, MAX_ARMS, MAX_AXES};
use crate::cartesian::{ArmAxes, CartesianError};
use vca_robot::kinematics::{ArmKinematics, IkSettings, arm_features, rotation_from_6d};

/// Values per arm in the end-effector action space.
pub const EE_DIM: usize = 10;

/// What [`TaskSpace`] did, since start.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct TaskSpaceCounters {
    /// Arm targets solved.
    pub solved: u64,
    /// IK runs that ended at the iteration bound without reaching the tolerances.
    pub not_converged: u64,
    /// Targets with a degenerate 6-D rotation or a non-finite value (the arm kept its command).
    pub invalid: u64,
}

/// End-effector actions to joint targets and back (see the module doc).
#[derive(Debug, Clone)]
pub struct TaskSpace {
    arms: [Option<(ArmKinematics, ArmAxes)>; MAX_ARMS],
    count: usize,
    ik: IkSettings,
    counters: TaskSpaceCounters,
}

impl TaskSpace {
    /// For `arms` (kinematics in the robot frame, where their axes are), solving with `ik`.
    /// The servo path wants few iterations: see [`TaskSpace::servo_ik`].
    pub fn new(arms: &[(ArmKinematics, ArmAxes)], ik: IkSettings) -> Result<Self, CartesianError> {
        if arms.len() > MAX_ARMS || arms.len() * EE_DIM > DIM_CAPACITY {
            return Err(CartesianError::Layout(format!(
                "{} arms, at most {MAX_ARMS}",
                arms.len()
            )));
        }
        let mut t = Self {
            arms: [None, None],
            count: arms.len(),
            ik,
            counters: TaskSpaceCounters::default(),
        };
        for (i, (kin, axes)) in arms.iter().enumerate() {
            if axes.joints != kin.joints() || axes.first + axes.joints >= MAX_AXES {
                return Err(CartesianError::Layout(format!(
                    "arm {i}: {} joints from axis {}",
                    axes.joints, axes.first
                )));
            }
            t.arms[i] = Some((kin.clone(), *axes));
        }
        Ok(t)
    }

    /// IK settings for one servo tick: at most 8 iterations (seeded with the previous command,
    /// a tick's motion converges in one or two), 0.1 mm and 1 mrad.
    pub fn servo_ik() -> IkSettings {
        IkSettings {
            max_iterations: 8,
            position_tolerance: 1e-4,
            rotation_tolerance: 1e-3,
            ..IkSettings::default()
        }
    }

    /// Action values of all arms.
    pub fn dim(&self) -> usize {
        self.count * EE_DIM
    }

    /// Counters.
    pub fn counters(&self) -> &TaskSpaceCounters {
        &self.counters
    }

    /// Joint targets (rad; grippers: opening) for `actions` (`10` per arm), seeded with
    /// `seed` (the current command), written to `out` (axes of no arm copied from `seed`).
    /// Returns `false` when some arm's target was invalid (that arm keeps `seed`).
    /// Real-time safe.
    pub fn to_joints(
        &mut self,
        actions: &[f64],
        seed: &[f64; MAX_AXES],
        out: &mut [f64; MAX_AXES],
    ) -> bool {
        *out = *seed;
        let mut ok = true;
        for (k, arm) in self.arms.iter().enumerate() {
            let Some((kin, axes)) = arm else { continue };
            let Some(a) = actions.get(k * EE_DIM..(k + 1) * EE_DIM) else {
                self.counters.invalid += 1;
                ok = false;
                continue;
            };
            let rot6 = [a[3], a[4], a[5], a[6], a[7], a[8]];
            let rotation = if a.iter().all(|v| v.is_finite()) {
                rotation_from_6d(&rot6)
            } else {
                None
            };
            let Some(r) = rotation else {
                self.counters.invalid += 1;
                ok = false;
                continue;
            };
            let target = Isometry3::from_parts(
                Translation3::from(Vector3::new(a[0], a[1], a[2])),
                UnitQuaternion::from_matrix(&r),
            );
            let q0 = &seed[axes.first..axes.first + axes.joints];
            let sol = kin.inverse(&target, q0, &self.ik);
            self.counters.solved += 1;
            if !sol.converged {
                self.counters.not_converged += 1;
            }
            out[axes.first..axes.first + axes.joints].copy_from_slice(&sol.q[..axes.joints]);
            out[axes.first + axes.joints] = a[9];
        }
        ok
    }

    /// The end-effector actions of joint angles `q` (forward kinematics), written to
    /// `out[..dim()]`; returns `dim()`. Real-time safe.
    pub fn to_actions(&self, q: &[f64; MAX_AXES], out: &mut [f64; DIM_CAPACITY]) -> usize {
        for (k, arm) in self.arms.iter().enumerate() {
            let Some((kin, axes)) = arm else { continue };
            let tool = kin.forward(&q[axes.first..axes.first + axes.joints]);
            let f = arm_features(&tool, q[axes.first + axes.joints]);
            out[k * EE_DIM..(k + 1) * EE_DIM].copy_from_slice(&f);
        }
        self.dim()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use vca_robot::config::RobotConfig;

    #[test]
    fn actions_of_a_pose_come_back_as_joints_that_reach_it() {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/robot.toml");
        let cfg = RobotConfig::load(&path).unwrap();
        let arms: Vec<(ArmKinematics, ArmAxes)> = cfg
            .arms
            .iter()
            .enumerate()
            .map(|(i, a)| {
                let axes = ArmAxes {
                    first: i * 7,
                    joints: 6,
                };
                (ArmKinematics::from_config(&cfg, a).unwrap(), axes)
            })
            .collect();
        let mut ts = TaskSpace::new(&arms, IkSettings::default()).unwrap();
        assert_eq!(ts.dim(), 20);
        let mut seed = [0.0; MAX_AXES];
        for (s, q) in seed
            .iter_mut()
            .zip(cfg.arms.iter().flat_map(|a| a.home.iter()))
        {
            *s = *q;
        }
        let mut target = seed;
        for (i, t) in target.iter_mut().enumerate().take(14) {
            *t += if i % 7 == 6 { -0.4 } else { 0.05 };
        }
        let mut a = [0.0; DIM_CAPACITY];
        assert_eq!(ts.to_actions(&target, &mut a), 20);
        let mut q = [0.0; MAX_AXES];
        assert!(ts.to_joints(&a[..20], &seed, &mut q));
        let mut back = [0.0; DIM_CAPACITY];
        ts.to_actions(&q, &mut back);
        for k in 0..20 {
            assert!(
                (back[k] - a[k]).abs() < 1e-4,
                "value {k}: {} vs {}",
                back[k],
                a[k]
            );
        }
        assert!((q[6] - target[6]).abs() < 1e-12, "gripper passed through");
        // A degenerate rotation keeps the seed and is counted.
        let mut bad = a;
        for v in &mut bad[3..9] {
            *v = 0.0;
        }
        assert!(!ts.to_joints(&bad[..20], &seed, &mut q));
        assert_eq!(q[..7], seed[..7]);
        assert_eq!(ts.counters().invalid, 1);
    }
}
