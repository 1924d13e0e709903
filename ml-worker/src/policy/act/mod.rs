//! ACT (Action Chunking with Transformers) as LeRobot 0.4 implements it, on tch.
//!
//! Read top-down as LeRobot's `modeling_act.py`: [`checkpoint`] (a LeRobot policy directory and
//! its processors: normalise, run, unnormalise), [`model`] (the network), [`transformer`]
//! (encoder/decoder layers, positional embeddings), [`backbone`] (ResNet with frozen batch norm),
//! [`config`] (LeRobot's `ACTConfig`).

pub mod backbone;
pub mod checkpoint;
pub mod config;
pub mod model;
pub mod transformer;

pub use backbone::InferenceOptions;
pub use checkpoint::{CheckpointError, LerobotAct};
pub use config::ActConfig;
pub use model::{Act, ActInputs, StateDictError};
