//! # vca-sim-scene: the simulated tabletop of VCA-rs
//!
//! A table with the two arms of the robot config (posed from joint positions through the URDF
//! chain and vca-robot's kinematics), the paper's tasks on it, cameras rendered on the CPU with
//! ground-truth instance masks, kinematic grasping, and the scripted expert that stands in for
//! the learned policy. Pure library code, no I/O, except the binary `vca-sim-scene` which puts
//! it on the bus. Builds without libtorch.
//!
//! # Where to start reading
//!
//! - [`scene`]: [`Scene`] (state, grasp rules in [`scene::grasp`], events) and its objects.
//! - [`render`]: the rasteriser (RGB, z-buffer and instance ids in one pass) and cameras.
//! - [`arm`]: an arm's links and gripper from the URDF chain.
//! - [`task`]: block sorting and ring placement, variants, judging into the paper's categories.
//! - [`expert`]: the scripted expert (mask in, ActionChunks out).
//! - [`lockstep`]: scene + expert + rt-core's chunk executor on simulated time, for tests,
//!   benchmarks and evaluation.
//! - [`eval`]: the experiment harness (trials, the paper's tables, JSON/CSV), the
//!   [`eval::ChunkSource`] trait for learned policies, and recorded expert episodes.
//! - [`service`]: what the `vca-sim-scene` process does per message; `src/bin/vca-sim-scene.rs`
//!   puts it on zenoh.

pub mod arm;
pub mod command_stats;
pub mod eval;
pub mod expert;
pub mod lockstep;
pub mod perturb;
pub mod render;
pub mod scene;
pub mod service;
pub mod task;

pub use render::{Frame, PinholeCamera};
pub use scene::{Scene, SceneEvent};
pub use task::{Outcome, TaskKind, TaskSpec, Variant};
