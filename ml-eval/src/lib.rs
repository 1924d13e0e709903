//! # vca-ml-eval: the learned policies in the simulated experiment harness
//!
//! The one crate that joins the policies on libtorch (`vca-ml-worker`) with the lock-step
//! simulation (`vca-sim-scene`), so that the worker links neither the simulator nor rt-core.
//! [`source::PolicySource`] puts a
//! VCA or vanilla ACT checkpoint behind vca-sim-scene's [`ChunkSource`] (the frames the
//! lock-step simulation renders at the model's resolution, the ground-truth mask of the
//! clicked instance, vca-robot's proprio features), [`configs`] the small CPU configurations
//! for simulated episodes, and [`pipeline`] the whole learning pipeline (expert episodes as
//! MCAP, training of both policies, evaluation, the paper's tables; resumable), [`curve`] and
//! [`plot`] its learning curves (CSV and PNG), [`memorise`] the memorisation check of the data
//! path, [`aggregators`] the chunk aggregators under inference latency, [`recipe`] the named
//! pipeline recipes, [`tracker_clips`] and [`tracker_run`] the tracker trained on simulated
//! video, [`tracker_masks`] the trained tracker as a policy's mask source in the loop,
//! [`tracker_quality`] its masks' quality against the ground truth. `vca-ml-eval` drives them.
//!
//! [`ChunkSource`]: vca_sim_scene::eval::ChunkSource

pub mod aggregators;
pub mod configs;
pub mod curve;
pub mod memorise;
pub mod pipeline;
pub mod plot;
pub mod recipe;
pub mod source;
pub mod trace;
pub mod tracker_clips;
pub mod tracker_masks;
pub mod tracker_quality;
pub mod tracker_run;

pub use source::PolicySource;
