//! Training VCA (and its vanilla baseline): a [`dataset::Dataset`] of plain samples, the
//! [`trainer::Trainer`] (L1 + KL, AdamW with a backbone learning rate, clipping, validation,
//! checkpoints and exact resume), [`augment`] (random shifts of the views), [`optim`] (AdamW) and [`synthetic`] (the mask-ambiguity task
//! for tests and the learning check) and [`episodes`] (the recorded MCAP episodes of
//! vca-record). The `vca-train` binary drives it.

pub mod augment;
pub mod dataset;
pub mod episodes;
pub mod optim;
pub mod synthetic;
pub mod tracker;
pub mod trainer;

pub use dataset::{Dataset, DatasetError, Sample, SampleMeta, Strided, VecDataset};
pub use episodes::{EpisodeDataset, EpisodeError, EpisodeOptions};
pub use trainer::{
    LrDecay, StepLosses, StepPhases, TrainConfig, TrainError, TrainState, Trainer, act_layout,
    differing_keys, lr_factor, schedule_keeps_past,
};
