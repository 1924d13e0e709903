//! # The streaming SAM2-family tracker (EfficientTAM and SAM 2.1 on tch)
//!
//! The modules of EfficientTAM (efficient-track-anything 1.0) and SAM 2.1 (sam2 1.1.0: the
//! Hiera image encoder, [`hiera`]) reimplemented on tch with the official state-dict names, so that an official checkpoint converted by
//! `python/tools/convert-tracker-checkpoint` loads key for key, and the paper's streaming
//! tracker on top ([`stream::Tracker`]).
//!
//! Where to start reading: [`config`] (the model configurations), [`model`] (the network and
//! its per-frame steps), then [`stream`] (classes, prompts, resets and the bounded memory bank).
//! `docs/tracker.md` lists what was checked against the official code and where the streaming
//! semantics differ on purpose.

pub mod checkpoint;
pub mod clip;
pub mod config;
pub mod hiera;
pub mod image_encoder;
pub mod layers;
pub mod loss;
pub mod mask_decoder;
pub mod memory_attention;
pub mod memory_encoder;
pub mod model;
pub mod position;
pub mod prompt_encoder;
pub mod stream;

pub use config::{CrossAttention, HieraConfig, TrackerConfig};
pub use model::{EfficientTam, Sam2};
pub use stream::{FrameOutput, Tracker, TrackerError, TrackerPrompt};
