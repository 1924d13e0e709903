//! Forward and inverse kinematics of one arm, and the paper's proprio features.
//!
//! [`ArmKinematics::from_config`] reads the arm's URDF chain once, at start-up, into fixed-size
//! nalgebra types; after that nothing here allocates, locks or loops without bound, so it runs
//! inside the servo tick (real-time safe: [`ArmKinematics::forward`], [`ArmKinematics::jacobian`],
//! [`ArmKinematics::inverse`], [`arm_features`], [`relative_features`]).
//!
//! Frames: every pose is in the robot frame, the URDF's root link (`world` in the example). The
//! 6-D rotation is the first two columns of the rotation matrix (Zhou et al. 2019), column-major
//! (r11 r21 r31 r12 r22 r32); [`rotation_from_6d`] recovers the matrix by Gram-Schmidt.

use nalgebra::{
    Isometry3, Matrix3, Matrix6, SMatrix, Translation3, UnitQuaternion, Vector3, Vector6,
};

use crate::config::{ArmConfig, RobotConfig};

/// Most joints an arm may have.
pub const MAX_JOINTS: usize = 7;

/// Why a URDF chain cannot be used.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum KinematicsError {
    /// No chain of joints leads from the root to the link.
    #[error("no URDF chain from the root to {0:?}")]
    NoChain(String),
    /// A joint type the solver does not handle (only revolute, continuous and fixed).
    #[error("URDF joint {0:?} is neither revolute, continuous nor fixed")]
    Unsupported(String),
    /// More moving joints than [`MAX_JOINTS`].
    #[error("{0} moving joints; at most {MAX_JOINTS} are supported")]
    TooManyJoints(usize),
    /// The joint's axis has zero length.
    #[error("URDF joint {0:?} has a zero axis")]
    ZeroAxis(String),
}

fn urdf_pose(p: &urdf_rs::Pose) -> Isometry3<f64> {
    let [x, y, z] = p.xyz.0;
    let [r, pi, ya] = p.rpy.0;
    Isometry3::from_parts(
        Translation3::new(x, y, z),
        UnitQuaternion::from_euler_angles(r, pi, ya),
    )
}

/// One moving joint: the fixed transform before it (parent link to joint frame, fixed joints
/// folded in) and its axis in the joint frame.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Joint {
    origin: Isometry3<f64>,
    axis: Vector3<f64>,
}

/// The kinematic chain of one arm, root to tool, with the joint limits of its config.
#[derive(Debug, Clone, PartialEq)]
pub struct ArmKinematics {
    joints: [Joint; MAX_JOINTS],
    n: usize,
    /// Fixed transform from the last moving joint to the tool frame.
    tool: Isometry3<f64>,
    lower: [f64; MAX_JOINTS],
    upper: [f64; MAX_JOINTS],
}

/// Settings of the damped-least-squares IK.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IkSettings {
    /// Iterations, at most (the time bound).
    pub max_iterations: u32,
    /// Initial damping λ (m-rad mixed units), adapted per iteration (Levenberg-Marquardt).
    pub damping: f64,
    /// Stop when the position error is below this, m.
    pub position_tolerance: f64,
    /// Stop when the rotation error is below this, rad.
    pub rotation_tolerance: f64,
    /// Largest joint step per iteration, rad.
    pub max_step: f64,
}

impl Default for IkSettings {
    fn default() -> Self {
        IkSettings {
            max_iterations: 100,
            damping: 0.05,
            position_tolerance: 1e-5,
            rotation_tolerance: 1e-4,
            max_step: 0.2,
        }
    }
}

/// Result of [`ArmKinematics::inverse`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IkSolution {
    /// Joint angles, rad (the first `n` entries), inside the joint limits.
    pub q: [f64; MAX_JOINTS],
    /// Iterations used.
    pub iterations: u32,
    /// Remaining position error, m.
    pub position_error: f64,
    /// Remaining rotation error, rad.
    pub rotation_error: f64,
    /// Both errors are within tolerance.
    pub converged: bool,
}

impl ArmKinematics {
    /// The chain of `arm` in `config`'s URDF, from the root link to `arm.tip_link`, with the
    /// position limits of `arm`'s joints.
    pub fn from_config(config: &RobotConfig, arm: &ArmConfig) -> Result<Self, KinematicsError> {
        let urdf = &config.urdf;
        let mut chain = Vec::new();
        let mut link = arm.tip_link.as_str();
        while let Some(j) = urdf.joints.iter().find(|j| j.child.link == link) {
            chain.push(j);
            link = &j.parent.link;
        }
        if chain.is_empty() {
            return Err(KinematicsError::NoChain(arm.tip_link.clone()));
        }
        chain.reverse();
        let ident = Joint {
            origin: Isometry3::identity(),
            axis: Vector3::z(),
        };
        let mut joints = [ident; MAX_JOINTS];
        let mut n = 0;
        let mut pending = Isometry3::identity();
        for j in chain {
            let origin = pending * urdf_pose(&j.origin);
            match j.joint_type {
                urdf_rs::JointType::Fixed => pending = origin,
                urdf_rs::JointType::Revolute | urdf_rs::JointType::Continuous => {
                    if n == MAX_JOINTS {
                        return Err(KinematicsError::TooManyJoints(n + 1));
                    }
                    let [x, y, z] = j.axis.xyz.0;
                    let axis = Vector3::new(x, y, z);
                    if axis.norm() < 1e-12 {
                        return Err(KinematicsError::ZeroAxis(j.name.clone()));
                    }
                    joints[n] = Joint {
                        origin,
                        axis: axis.normalize(),
                    };
                    n += 1;
                    pending = Isometry3::identity();
                }
                _ => return Err(KinematicsError::Unsupported(j.name.clone())),
            }
        }
        let mut lower = [f64::NEG_INFINITY; MAX_JOINTS];
        let mut upper = [f64::INFINITY; MAX_JOINTS];
        for (i, jc) in arm.joint.iter().take(n).enumerate() {
            lower[i] = jc.position_min;
            upper[i] = jc.position_max;
        }
        Ok(ArmKinematics {
            joints,
            n,
            tool: pending,
            lower,
            upper,
        })
    }

    /// Number of moving joints.
    pub fn joints(&self) -> usize {
        self.n
    }

    /// Pose of the tool frame in the robot frame for joint angles `q` (rad; `q.len() >= n`).
    pub fn forward(&self, q: &[f64]) -> Isometry3<f64> {
        let mut t = Isometry3::identity();
        for (j, &qi) in self.joints[..self.n].iter().zip(q) {
            t = t * j.origin * UnitQuaternion::from_scaled_axis(j.axis * qi);
        }
        t * self.tool
    }

    /// The origins of the `n` joints at `q` (rad), base to wrist, then the tool point, in the
    /// robot frame (m), written to `out[..n + 1]`; returns `n + 1`. One pass over the chain
    /// (`O(n)`). Real-time safe.
    pub fn joint_origins(&self, q: &[f64], out: &mut [Vector3<f64>; MAX_JOINTS + 1]) -> usize {
        let mut t = Isometry3::identity();
        for (i, (j, &qi)) in self.joints[..self.n].iter().zip(q).enumerate() {
            t *= j.origin;
            out[i] = t.translation.vector;
            t *= UnitQuaternion::from_scaled_axis(j.axis * qi);
        }
        out[self.n] = (t * self.tool).translation.vector;
        self.n + 1
    }

    /// The geometric Jacobian at `q`: rows linear velocity (m/s) then angular velocity (rad/s)
    /// of the tool frame in the robot frame, one column per joint (columns past `n` are zero).
    pub fn jacobian(&self, q: &[f64]) -> SMatrix<f64, 6, MAX_JOINTS> {
        let mut axes = [Vector3::zeros(); MAX_JOINTS];
        let mut origins = [Vector3::zeros(); MAX_JOINTS];
        let mut t = Isometry3::identity();
        for (i, (j, &qi)) in self.joints[..self.n].iter().zip(q).enumerate() {
            t *= j.origin;
            axes[i] = t.rotation * j.axis;
            origins[i] = t.translation.vector;
            t *= UnitQuaternion::from_scaled_axis(j.axis * qi);
        }
        let tip = (t * self.tool).translation.vector;
        let mut jac = SMatrix::<f64, 6, MAX_JOINTS>::zeros();
        for i in 0..self.n {
            let lin = axes[i].cross(&(tip - origins[i]));
            jac.fixed_view_mut::<3, 1>(0, i).copy_from(&lin);
            jac.fixed_view_mut::<3, 1>(3, i).copy_from(&axes[i]);
        }
        jac
    }

    /// Joint angles that put the tool frame at `target`, by damped least squares from `seed`,
    /// within the joint limits, in at most `settings.max_iterations` iterations (deterministic
    /// time). Returns the best angles found even when not converged (check `converged`).
    pub fn inverse(
        &self,
        target: &Isometry3<f64>,
        seed: &[f64],
        settings: &IkSettings,
    ) -> IkSolution {
        let mut q = [0.0; MAX_JOINTS];
        for (i, s) in seed.iter().take(self.n).enumerate() {
            q[i] = s.clamp(self.lower[i], self.upper[i]);
        }
        // Levenberg-Marquardt damping: a step that lowers the error is kept and the damping
        // relaxed; one that does not is discarded and the damping raised. Near singularities
        // this keeps the steps small; elsewhere it converges like Gauss-Newton.
        let mut lambda = settings.damping;
        let mut iterations = 0;
        let (mut pe, mut re) = pose_error(&self.forward(&q), target);
        let mut err = pe.norm_squared() + re.norm_squared();
        while iterations < settings.max_iterations {
            if pe.norm() < settings.position_tolerance && re.norm() < settings.rotation_tolerance {
                break;
            }
            iterations += 1;
            let jac = self.jacobian(&q);
            let e = Vector6::new(pe.x, pe.y, pe.z, re.x, re.y, re.z);
            let jjt: Matrix6<f64> = jac * jac.transpose() + Matrix6::identity() * (lambda * lambda);
            let Some(chol) = jjt.cholesky() else { break };
            let dq = jac.transpose() * chol.solve(&e);
            let scale = {
                let m = dq.amax();
                if m > settings.max_step {
                    settings.max_step / m
                } else {
                    1.0
                }
            };
            let mut candidate = q;
            for i in 0..self.n {
                candidate[i] = (q[i] + dq[i] * scale).clamp(self.lower[i], self.upper[i]);
            }
            let (cpe, cre) = pose_error(&self.forward(&candidate), target);
            let cerr = cpe.norm_squared() + cre.norm_squared();
            if cerr < err {
                (q, pe, re, err) = (candidate, cpe, cre, cerr);
                lambda = (lambda * 0.5).max(1e-6);
            } else {
                lambda = (lambda * 4.0).min(10.0);
            }
        }
        let (p, r) = (pe.norm(), re.norm());
        IkSolution {
            q,
            iterations,
            position_error: p,
            rotation_error: r,
            converged: p < settings.position_tolerance && r < settings.rotation_tolerance,
        }
    }
}

/// Position error (target - current, m) and rotation error (axis-angle of target * current⁻¹,
/// rad), both in the robot frame.
fn pose_error(current: &Isometry3<f64>, target: &Isometry3<f64>) -> (Vector3<f64>, Vector3<f64>) {
    let dp = target.translation.vector - current.translation.vector;
    let dr = (target.rotation * current.rotation.inverse()).scaled_axis();
    (dp, dr)
}

/// The 6-D rotation of `r`: its first two columns, column-major.
pub fn rotation_6d(r: &Matrix3<f64>) -> [f64; 6] {
    [
        r[(0, 0)],
        r[(1, 0)],
        r[(2, 0)],
        r[(0, 1)],
        r[(1, 1)],
        r[(2, 1)],
    ]
}

/// The rotation matrix of a 6-D rotation, by Gram-Schmidt: column 1 is the first vector
/// normalised, column 2 the second made orthogonal to it and normalised, column 3 their cross
/// product. `None` when the two vectors are (nearly) parallel or zero.
pub fn rotation_from_6d(v: &[f64; 6]) -> Option<Matrix3<f64>> {
    let a = Vector3::new(v[0], v[1], v[2]);
    let b = Vector3::new(v[3], v[4], v[5]);
    let c1 = a.try_normalize(1e-9)?;
    let c2 = (b - c1 * c1.dot(&b)).try_normalize(1e-9)?;
    let c3 = c1.cross(&c2);
    Some(Matrix3::from_columns(&[c1, c2, c3]))
}

/// The paper's 10-D per-arm proprio: tool position (m), 6-D rotation, gripper in [0, 1].
pub fn arm_features(tool: &Isometry3<f64>, gripper: f64) -> [f64; 10] {
    let p = tool.translation.vector;
    let r = rotation_6d(tool.rotation.to_rotation_matrix().matrix());
    [p.x, p.y, p.z, r[0], r[1], r[2], r[3], r[4], r[5], gripper]
}

/// The 9-D relative pose: arm 1's tool in arm 0's tool frame (translation m, 6-D rotation).
pub fn relative_features(tool0: &Isometry3<f64>, tool1: &Isometry3<f64>) -> [f64; 9] {
    let rel = tool0.inverse() * tool1;
    let p = rel.translation.vector;
    let r = rotation_6d(rel.rotation.to_rotation_matrix().matrix());
    [p.x, p.y, p.z, r[0], r[1], r[2], r[3], r[4], r[5]]
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    fn arms() -> (RobotConfig, ArmKinematics, ArmKinematics) {
        let cfg =
            RobotConfig::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/robot.toml"))
                .unwrap();
        let l = ArmKinematics::from_config(&cfg, &cfg.arms[0]).unwrap();
        let r = ArmKinematics::from_config(&cfg, &cfg.arms[1]).unwrap();
        (cfg, l, r)
    }

    #[test]
    fn ur5_zero_pose_matches_its_dh_parameters() {
        let (_, left, right) = arms();
        assert_eq!(left.joints(), 6);
        // Identical arms, bases 0.7 m apart in y: the same angles put the tools 0.7 m apart.
        let q = [0.3, -1.1, 1.4, -0.2, 0.5, 0.7];
        let tl = left.forward(&q);
        let tr = right.forward(&q);
        let d = tl.translation.vector - tr.translation.vector;
        assert!((d - Vector3::new(0.0, 0.7, 0.0)).norm() < 1e-12, "{d}");
        // The UR5 zero pose: arm stretched along +x (a2 + a3 = 0.81725 m), the shoulder, elbow
        // and tool offsets along +y (0.13585 - 0.1197 + 0.093 + 0.0823 = 0.19145 m), the wrist
        // 2 offset down (d1 - d5 = 0.089159 - 0.09465 m).
        let reach = left.forward(&[0.0; 6]).translation.vector - Vector3::new(0.0, 0.35, 0.0);
        assert!(
            (reach - Vector3::new(0.81725, 0.19145, 0.089159 - 0.09465)).norm() < 1e-9,
            "{reach}"
        );
    }

    #[test]
    fn jacobian_matches_finite_differences() {
        let (_, left, _) = arms();
        let q = [0.2, -0.9, 1.1, -0.4, 0.8, -0.3];
        let jac = left.jacobian(&q);
        let h = 1e-6;
        for i in 0..6 {
            let mut qp = q;
            qp[i] += h;
            let (a, b) = (left.forward(&q), left.forward(&qp));
            let v = (b.translation.vector - a.translation.vector) / h;
            let w = (b.rotation * a.rotation.inverse()).scaled_axis() / h;
            for k in 0..3 {
                assert!((jac[(k, i)] - v[k]).abs() < 1e-5, "lin {i} {k}");
                assert!((jac[(k + 3, i)] - w[k]).abs() < 1e-5, "ang {i} {k}");
            }
        }
    }

    #[test]
    fn ik_recovers_reachable_poses_within_limits() {
        let (_, left, _) = arms();
        let goals = [
            [0.3, -1.1, 1.4, -0.2, 0.5, 0.7],
            [-0.8, -1.9, 2.0, -1.7, -1.5, 0.1],
            [1.2, -0.6, 0.9, 0.4, 1.0, -2.0],
        ];
        for goal in goals {
            let target = left.forward(&goal);
            let seed: Vec<f64> = goal.iter().map(|g| g + 0.15).collect();
            let s = left.inverse(&target, &seed, &IkSettings::default());
            assert!(s.converged, "{s:?}");
            let reached = left.forward(&s.q);
            assert!((reached.translation.vector - target.translation.vector).norm() < 1e-4);
            assert!(s.iterations <= 100);
        }
        // Unreachable: 3 m away. Bounded time, not converged, limits kept.
        let far = Isometry3::translation(3.0, 0.35, 0.5);
        let s = left.inverse(&far, &[0.0; 6], &IkSettings::default());
        assert!(!s.converged);
        assert_eq!(s.iterations, 100);
        assert!(s.q.iter().take(6).zip(&left.lower).all(|(q, lo)| q >= lo));
    }

    #[test]
    fn six_d_rotation_round_trips_and_rejects_degenerate_input() {
        let r = UnitQuaternion::from_euler_angles(0.3, -0.7, 1.9).to_rotation_matrix();
        let v = rotation_6d(r.matrix());
        let back = rotation_from_6d(&v).unwrap();
        assert!((back - r.matrix()).norm() < 1e-12);
        // Noisy, unnormalised input still gives a rotation.
        let noisy = [
            v[0] * 2.0,
            v[1] * 2.0,
            v[2] * 2.0 + 0.01,
            v[3],
            v[4] + 0.02,
            v[5],
        ];
        let m = rotation_from_6d(&noisy).unwrap();
        assert!((m.transpose() * m - Matrix3::identity()).norm() < 1e-12);
        assert!((m.determinant() - 1.0).abs() < 1e-12);
        assert!(rotation_from_6d(&[1.0, 0.0, 0.0, 2.0, 0.0, 0.0]).is_none());
        assert!(rotation_from_6d(&[0.0; 6]).is_none());
    }

    #[test]
    fn relative_pose_of_identical_poses_is_identity() {
        let (_, left, _) = arms();
        let t = left.forward(&[0.1, -1.0, 1.2, 0.0, 0.4, 0.0]);
        let rel = relative_features(&t, &t);
        let expect = [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0];
        for (a, b) in rel.iter().zip(expect) {
            assert!((a - b).abs() < 1e-12);
        }
        let f = arm_features(&t, 0.25);
        assert_eq!(f[9], 0.25);
        assert_eq!(f[0], t.translation.vector.x);
    }
}
