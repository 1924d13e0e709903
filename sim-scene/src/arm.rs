//! One arm of the scene: its URDF chain posed from joint positions (links drawn as bars between
//! successive joint origins) and its two-finger gripper.
//!
//! The tool pose is rt-core's [`ArmKinematics::forward`]; the intermediate link frames come
//! from the same URDF chain (rt-core exposes only the tool), and a test checks that the chain's
//! last frame is rt-core's tool pose.

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use vca_robot::config::{ArmConfig, RobotConfig};
use vca_robot::kinematics::{ArmKinematics, KinematicsError};

use crate::render::{DrawList, Paint};

/// Depth of the gripper's palm along the tool z axis, m.
pub const PALM_DEPTH: f64 = 0.03;
/// Length of each finger beyond the palm, m.
pub const FINGER_LENGTH: f64 = 0.07;
/// The tool centre point (between the fingertips' pads) along the tool z axis, m.
pub const TCP_OFFSET: f64 = 0.08;
/// Gap between the fingers' inner faces at opening 1, m (at opening 0 they touch).
pub const MAX_GAP: f64 = 0.10;
/// Finger thickness across the gap, m.
const FINGER_THICKNESS: f64 = 0.012;
/// Finger width (along the tool x axis), m.
const FINGER_WIDTH: f64 = 0.022;
/// Half width of the drawn links, m.
const LINK_RADIUS: f64 = 0.035;

/// Why an arm cannot be modelled.
#[derive(Debug, thiserror::Error)]
pub enum ArmError {
    /// vca-robot's kinematics refused the chain.
    #[error(transparent)]
    Kinematics(#[from] KinematicsError),
    /// The config has no arm of this index.
    #[error("the config has no arm {0}")]
    NoArm(usize),
}

#[derive(Debug, Clone)]
struct ChainJoint {
    origin: Isometry3<f64>,
    /// Unit axis for a moving joint, `None` for a fixed one.
    axis: Option<Vector3<f64>>,
}

/// The scene's model of one arm.
#[derive(Debug, Clone)]
pub struct ArmModel {
    /// The arm's name in the config.
    pub name: String,
    /// vca-robot's kinematics of the arm (FK, IK).
    pub kinematics: ArmKinematics,
    /// Home pose: joint angles (rad) then gripper opening [0, 1].
    pub home: Vec<f64>,
    chain: Vec<ChainJoint>,
}

fn urdf_pose(p: &urdf_rs::Pose) -> Isometry3<f64> {
    let [x, y, z] = p.xyz.0;
    let [r, pi, ya] = p.rpy.0;
    Isometry3::from_parts(
        Translation3::new(x, y, z),
        UnitQuaternion::from_euler_angles(r, pi, ya),
    )
}

impl ArmModel {
    /// Arm `index` of `config`.
    pub fn from_config(config: &RobotConfig, index: usize) -> Result<Self, ArmError> {
        let arm: &ArmConfig = config.arms.get(index).ok_or(ArmError::NoArm(index))?;
        let kinematics = ArmKinematics::from_config(config, arm)?;
        let mut chain = Vec::new();
        let mut link = arm.tip_link.as_str();
        while let Some(j) = config.urdf.joints.iter().find(|j| j.child.link == link) {
            let [x, y, z] = j.axis.xyz.0;
            let axis = match j.joint_type {
                urdf_rs::JointType::Fixed => None,
                _ => Vector3::new(x, y, z).try_normalize(1e-12),
            };
            chain.push(ChainJoint {
                origin: urdf_pose(&j.origin),
                axis,
            });
            link = &j.parent.link;
        }
        chain.reverse();
        Ok(ArmModel {
            name: arm.name.clone(),
            kinematics,
            home: arm.home.clone(),
            chain,
        })
    }

    /// Moving joints.
    pub fn joints(&self) -> usize {
        self.kinematics.joints()
    }

    /// Frames of every joint of the chain (root side first) after its motion, and last the
    /// tool frame, for joint angles `q` (rad).
    pub fn frames(&self, q: &[f64]) -> Vec<Isometry3<f64>> {
        let mut t = Isometry3::identity();
        let mut out = Vec::with_capacity(self.chain.len() + 1);
        out.push(t);
        let mut i = 0;
        for j in &self.chain {
            t *= j.origin;
            if let Some(axis) = j.axis {
                let qi = q.get(i).copied().unwrap_or(0.0);
                t *= UnitQuaternion::from_scaled_axis(axis * qi);
                i += 1;
            }
            out.push(t);
        }
        out
    }

    /// The tool frame (rt-core's forward kinematics), world frame.
    pub fn tool(&self, q: &[f64]) -> Isometry3<f64> {
        self.kinematics.forward(q)
    }

    /// The tool centre point frame: the tool frame moved [`TCP_OFFSET`] along its z axis.
    pub fn tcp(&self, q: &[f64]) -> Isometry3<f64> {
        self.tool(q) * Isometry3::translation(0.0, 0.0, TCP_OFFSET)
    }

    /// Draws the arm at joint angles `q` with the fingers `gap` apart (m), links with `id`.
    pub fn draw(&self, q: &[f64], gap: f64, list: &mut DrawList, id: u16) {
        let frames = self.frames(q);
        let link = Paint::Flat([150, 156, 166]);
        let joint = Paint::Flat([70, 110, 160]);
        let base = frames[1].translation.vector;
        list.annulus(
            &Isometry3::translation(base.x, base.y, 0.04),
            0.0,
            0.07,
            0.08,
            12,
            joint,
            id,
        );
        for w in frames[1..].windows(2) {
            let (a, b) = (
                Point3::from(w[0].translation.vector),
                Point3::from(w[1].translation.vector),
            );
            list.bar(a, b, LINK_RADIUS, link, id);
        }
        let tool = self.tool(q);
        list.cuboid(
            &(tool * Isometry3::translation(0.0, 0.0, PALM_DEPTH / 2.0)),
            Vector3::new(0.03, MAX_GAP / 2.0 + FINGER_THICKNESS, PALM_DEPTH / 2.0),
            joint,
            id,
        );
        let finger = Paint::Flat([40, 40, 44]);
        let gap = gap.clamp(0.0, MAX_GAP);
        for side in [-1.0, 1.0] {
            let y = side * (gap / 2.0 + FINGER_THICKNESS / 2.0);
            let pose = tool * Isometry3::translation(0.0, y, PALM_DEPTH + FINGER_LENGTH / 2.0);
            list.cuboid(
                &pose,
                Vector3::new(
                    FINGER_WIDTH / 2.0,
                    FINGER_THICKNESS / 2.0,
                    FINGER_LENGTH / 2.0,
                ),
                finger,
                id,
            );
        }
    }
}
