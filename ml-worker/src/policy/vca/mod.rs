//! VCA: the paper's mask-conditioned ACT ("VCA Architecture Details"), on tch.
//!
//! Read in this order: [`config`] (the serialisable configuration and the named ones),
//! [`model`] (tokens and transformer), [`encoder`] (per-view image trunks),
//! [`mask_encoder`] (the 1-channel ResNet-18 mask encoder), [`normalize`] (statistics and
//! tensor conversion), [`observation`] and [`policy`] (the inference API and the checkpoint
//! format).

pub mod config;
pub mod encoder;
pub mod mask_encoder;
pub mod model;
pub mod normalize;
pub mod observation;
pub mod policy;

pub use config::{CameraConfig, EncoderKind, Precision, ProprioEncoder, VcaConfig, VcaConfigError};
pub use model::{ModelInputs, Vca, VcaInputs};
pub use normalize::{MeanStd, NormStats};
pub use observation::{Image, Mask, Observation, PredictError, PredictedChunk};
pub use policy::{VcaCheckpointError, VcaPolicy, save_checkpoint};
