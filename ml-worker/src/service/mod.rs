//! The zenoh inference service `vca-ml`: the tracker serving masks for the operator's prompts
//! and the policy serving action chunks, each on its own thread, plus a 10 Hz health report.
//!
//! Modules, one job each: [`config`] (the `[ml]` section and what of the robot config the
//! worker checks), [`models`] (loading or random-initialising the networks, refusing mismatches),
//! [`frames`] (camera frames to RGB, the ring of recent frames), [`latency`] (p50/p99 windows),
//! [`stats`] (counters shared with the health report), [`precision`] (`[ml] precision` per
//! model and device), [`served`] (a VCA checkpoint or a LeRobot ACT directory, fitted to the
//! robot), [`fatal`] (model failures that end a task), [`tracker_task`], [`policy_task`] and [`health`].
//! Which prompted class drives the policy, and when a queued target is done, is the robot
//! crate's rule (`vca_robot::targets`), shared with the simulator's expert.

pub mod config;
pub mod fatal;
pub mod frames;
pub mod health;
pub mod latency;
pub mod models;
pub mod policy_task;
pub mod precision;
pub mod served;
pub mod stats;
pub mod tracker_task;
