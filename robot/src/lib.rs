//! # vca-robot: the robot description
//!
//! What every process of VCA-rs agrees on about the robot: the shared `robot.toml` ([`config`]:
//! arms, joints and their drives, grippers, CAN buses, rates, the policy's action space,
//! watchdogs, cameras, which clicked class drives the policy ([`targets`]), [`settings`] of the safety checks and teleoperation, all checked at
//! start-up with the file and field named), the kinematics from its URDF ([`kinematics`]:
//! forward and inverse, on fixed-size types), the policy's [`proprio`] features, and the
//! [`action_bounds`] every action value must keep.
//!
//! rt-core, the simulator, the learned-policy evaluation and the launcher build on it; it links
//! no controller, no simulator and no libtorch.

pub mod action_bounds;
pub mod config;
pub mod kinematics;
pub mod proprio;
pub mod settings;
pub mod targets;
