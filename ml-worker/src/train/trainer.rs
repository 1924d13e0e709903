//! The training loop: L1 on the chunk (padding masked) + kl_weight x KL, AdamW with a separate
//! backbone learning rate, weight decay and gradient clipping; normalisation statistics from
//! the training split; validation loss; checkpoints and exact resume.
//!
//! Two networks train here on the same batches: VCA (and its vanilla baseline), saved as a
//! VCA checkpoint, and LeRobot's ACT (`act-lerobot`, [`Trainer::new_act`]): its training pass
//! as LeRobot's (dropout, the CVAE posterior of the padded chunk), `get_optim_params`' groups,
//! saved as a LeRobot policy folder (the statistics as its processors) that LeRobot and vca-ml
//! load. An `act-lerobot` run resumes as a VCA run does (no fine-tune of one yet).
//!
//! Reproducibility: the initial weights come from libtorch's generator seeded with `seed`; the
//! batch of step `s` is drawn by a `StdRng` seeded from (`seed`, `s`), and the CVAE noise of
//! step `s` from libtorch's generator reseeded from (`seed`, `s`). A run therefore depends on
//! nothing but the seed, the data and the thread count, and a resumed run (weights, AdamW
//! moments and step restored) continues exactly as the uninterrupted one.

use std::path::{Path, PathBuf};
use std::time::Instant;

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};
use tch::{Device, Kind, TchError, Tensor, nn};

use super::augment;
use super::dataset::{Dataset, DatasetError, Sample, check_sample};
use super::optim::AdamW;
use crate::device::DeviceRequest;
use crate::policy::act::ActConfig;
use crate::policy::act::checkpoint::{CheckpointError, processors, write_policy_dir};
use crate::policy::act::config::{ACTION, OBS_STATE};
use crate::policy::act::model::{
    Act, ActInputs, act_loss, kl_to_standard_normal, load_state_dict, masked_l1,
};
use crate::policy::vca::config::{VcaConfig, VcaConfigError};
use crate::policy::vca::model::{ModelInputs, Vca, trunk_prefixes};
use crate::policy::vca::normalize::{MeanStdAccumulator, NormStats};
use crate::policy::vca::policy::{
    CONFIG_FILE, STATS_FILE, VcaCheckpointError, VcaPolicy, WEIGHTS_FILE, check_stats, read_json,
    save_checkpoint, write_json,
};

/// The optimiser moments of a training checkpoint.
pub const OPTIMIZER_FILE: &str = "optimizer.safetensors";
/// The training state of a training checkpoint.
pub const TRAIN_STATE_FILE: &str = "train_state.json";
/// Samples (evenly spaced over the training split) the statistics are computed from.
pub const STATS_MAX_SAMPLES: usize = 4096;

/// Training settings (defaults: the paper's batch and learning rate, LeRobot's ACT weight
/// decay, backbone learning rate and clipping).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct TrainConfig {
    /// Optimiser steps in all (the paper: up to 200k).
    pub steps: usize,
    /// Samples per step (the paper: 128).
    pub batch_size: usize,
    /// AdamW learning rate of everything but the trunks (the paper: 1e-4).
    pub lr: f64,
    /// AdamW learning rate of the image and mask trunks (LeRobot's ACT: 1e-5).
    pub backbone_lr: f64,
    /// Decoupled weight decay (LeRobot's ACT: 1e-4).
    pub weight_decay: f64,
    /// Global gradient-norm clip (LeRobot: 10).
    pub grad_clip_norm: f64,
    /// The seed of everything random.
    pub seed: u64,
    /// Keep idle ticks; `None`: kept when the model has a mask encoder (VCA), removed otherwise
    /// (vanilla ACT), as the paper found best.
    pub keep_idle: Option<bool>,
    /// Fraction of the episodes (the last ones) held out for validation.
    pub val_fraction: f64,
    /// Validate every this many steps (and at the end).
    pub val_every: usize,
    /// At most this many validation samples (evenly spaced).
    pub val_max_samples: usize,
    /// Save a checkpoint every this many steps (and at the end) when a directory is given.
    pub checkpoint_every: usize,
    /// torchvision ResNet weights (safetensors, torchvision key names) for the image trunks.
    pub pretrained_image_backbone: Option<PathBuf>,
    /// torchvision ResNet weights for the mask trunks (conv1 summed over RGB to one channel).
    pub pretrained_mask_backbone: Option<PathBuf>,
    /// Weight of the handover head's loss (binary cross-entropy against the recorded
    /// `Action.handover` flags) beside the L1; used when the model has the head.
    #[serde(default = "default_handover_weight")]
    pub handover_weight: f64,
    /// Random shifts of every view by up to this many pixels in each direction (a masked
    /// view's mask with its image; [`super::augment`]); 0: none.
    pub shift_pixels: i64,
    /// Training samples from an episode's first non-idle tick (the prompt) on, this many,
    /// are the episode's *onset*: where the target decides the motion, which proprio alone
    /// cannot tell (see [`TrainConfig::onset_repeat`]).
    pub onset_ticks: usize,
    /// Extra draws of every onset sample (0: every sample equally likely). A few ticks an
    /// episode are where the policy must read the mask to start the right arm; afterwards
    /// the motion itself says where it goes, so without extra weight those ticks are a
    /// fraction of a percent of the batches.
    pub onset_repeat: usize,
    /// A cosine decay of both learning rates at the end of the run; `None`: constant rates.
    /// Annealing trades the noise of small batches for precision.
    #[serde(default)]
    pub lr_decay: Option<LrDecay>,
    /// The run trains on every this-many-th recorded sample (1: all), chosen by the data
    /// source before the trainer sees it ([`super::Strided`]; the pipeline applies it before
    /// its preload), kept here so that a resumed run reads the same samples. Onset samples are
    /// then counted in strided samples.
    #[serde(default = "default_sample_every")]
    pub sample_every: usize,
    /// The model checkpoint a fine-tune started from ([`Trainer::fine_tune`]); `None` for a
    /// run from initial weights (and then not written, so that older saved runs compare
    /// equal).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub init_from: Option<PathBuf>,
}

fn default_sample_every() -> usize {
    1
}

/// Both learning rates fall from their set values along a half cosine between two steps.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct LrDecay {
    /// The first decayed step (0-based).
    pub from: usize,
    /// The step at which the rates reach zero (a run's last step, for a run that ends there).
    pub to: usize,
}

impl std::fmt::Display for LrDecay {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "cosine decay from step {} to {}", self.from, self.to)
    }
}

/// The learning rates' multiplier for step `step` (0-based: the step about to be taken) of
/// `train`: 1 before the decay, then `(1 + cos(pi t)) / 2` with `t` the fraction of the
/// decay's steps done, 0 from its end on.
pub fn lr_factor(train: &TrainConfig, step: usize) -> f64 {
    train.lr_decay.map_or(1.0, |d| d.factor(step))
}

impl LrDecay {
    /// The multiplier of step `step` (0-based): 1 before `from`, then `(1 + cos(pi t)) / 2`
    /// with `t` the fraction of the decay's steps done, 0 from `to` on.
    pub fn factor(self, step: usize) -> f64 {
        if step < self.from {
            return 1.0;
        }
        let span = self.to.saturating_sub(self.from).max(1) as f64;
        let t = ((step - self.from) as f64 / span).min(1.0);
        0.5 * (1.0 + (std::f64::consts::PI * t).cos())
    }
}

/// The top-level keys of two JSON objects whose values differ, `ignore` aside (what a resumed
/// or fine-tuned run's saved settings do not share with the requested ones).
pub fn differing_keys(
    a: &serde_json::Value,
    b: &serde_json::Value,
    ignore: &[&str],
) -> Vec<String> {
    let (Some(a), Some(b)) = (a.as_object(), b.as_object()) else {
        return vec!["(not an object)".into()];
    };
    let mut keys: Vec<&String> = a.keys().chain(b.keys()).collect();
    keys.sort_unstable();
    keys.dedup();
    keys.into_iter()
        .filter(|k| !ignore.contains(&k.as_str()) && a.get(*k) != b.get(*k))
        .cloned()
        .collect()
}

/// Whether a run saved after `done` steps under `saved` may continue under `next`'s schedule:
/// every step already taken had the rate `next` gives it (a schedule may change only what is
/// still to come).
pub fn schedule_keeps_past(saved: &TrainConfig, next: &TrainConfig, done: usize) -> bool {
    let begun = |t: &TrainConfig| t.lr_decay.filter(|d| d.from < done);
    begun(saved) == begun(next)
}

/// `train`'s schedule in words.
fn describe_schedule(train: &TrainConfig) -> String {
    train
        .lr_decay
        .map_or_else(|| "constant".into(), |d| d.to_string())
}

fn default_handover_weight() -> f64 {
    1.0
}

impl Default for TrainConfig {
    fn default() -> Self {
        TrainConfig {
            steps: 200_000,
            batch_size: 128,
            lr: 1e-4,
            backbone_lr: 1e-5,
            weight_decay: 1e-4,
            grad_clip_norm: 10.0,
            seed: 0,
            keep_idle: None,
            val_fraction: 0.1,
            val_every: 1000,
            val_max_samples: 512,
            checkpoint_every: 10_000,
            pretrained_image_backbone: None,
            pretrained_mask_backbone: None,
            handover_weight: default_handover_weight(),
            shift_pixels: 0,
            onset_ticks: 0,
            onset_repeat: 0,
            lr_decay: None,
            sample_every: 1,
            init_from: None,
        }
    }
}

/// The losses of one step.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StepLosses {
    /// The step (1-based: after this many updates).
    pub step: usize,
    /// l1 + kl_weight x kl.
    pub loss: f64,
    /// Masked L1 on the normalised chunk.
    pub l1: f64,
    /// KL(q(z|x) || N(0, I)), summed over the latent, averaged over the batch.
    pub kl: f64,
    /// Global gradient norm before clipping.
    pub grad_norm: f64,
    /// The handover head's masked binary cross-entropy (0 without the head).
    #[serde(default)]
    pub handover: f64,
}

/// Wall time spent in each phase of the steps taken so far in this process (not saved with a
/// checkpoint), milliseconds summed over `steps`. On the CPU libtorch's kernels run when
/// called, so each phase's time is its own; on CUDA the kernels run asynchronously and the
/// time lands in the phase that next waits for the device (the loss values' read-back).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct StepPhases {
    /// Steps measured.
    pub steps: usize,
    /// Drawing the batch: samples read from the dataset and turned into normalised tensors.
    pub batch_ms: f64,
    /// The random shifts of the views.
    pub augment_ms: f64,
    /// The network's training forward and the losses.
    pub forward_ms: f64,
    /// Back-propagation.
    pub backward_ms: f64,
    /// Gradient clipping, the learning-rate schedule, AdamW and reading the losses back.
    pub optimizer_ms: f64,
}

impl std::ops::Add for StepPhases {
    type Output = StepPhases;

    /// The phases of two runs of steps together.
    fn add(self, o: StepPhases) -> StepPhases {
        StepPhases {
            steps: self.steps + o.steps,
            batch_ms: self.batch_ms + o.batch_ms,
            augment_ms: self.augment_ms + o.augment_ms,
            forward_ms: self.forward_ms + o.forward_ms,
            backward_ms: self.backward_ms + o.backward_ms,
            optimizer_ms: self.optimizer_ms + o.optimizer_ms,
        }
    }
}

impl StepPhases {
    /// Each phase's mean per step, ms, in step order: (name, ms).
    pub fn per_step(&self) -> [(&'static str, f64); 5] {
        let n = self.steps.max(1) as f64;
        [
            ("batch", self.batch_ms / n),
            ("augment", self.augment_ms / n),
            ("forward", self.forward_ms / n),
            ("backward", self.backward_ms / n),
            ("optimizer", self.optimizer_ms / n),
        ]
    }
}

/// What a training checkpoint adds to a model checkpoint.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainState {
    /// The settings.
    pub train: TrainConfig,
    /// Steps done.
    pub step: usize,
    /// Every step's losses.
    pub history: Vec<StepLosses>,
    /// (step, validation L1 at z = 0).
    pub val_history: Vec<(usize, f64)>,
}

/// Why training cannot go on.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    /// The dataset failed or a sample does not fit.
    #[error(transparent)]
    Dataset(#[from] DatasetError),
    /// Reading or writing a checkpoint failed.
    #[error(transparent)]
    Checkpoint(#[from] VcaCheckpointError),
    /// The model config is invalid.
    #[error(transparent)]
    Config(#[from] VcaConfigError),
    /// No samples to train on after filtering.
    #[error("nothing to train on: {0}")]
    Empty(String),
    /// A pretrained weights file does not fit.
    #[error("pretrained weights {path}: {message}")]
    Pretrained {
        /// The file.
        path: PathBuf,
        /// Why.
        message: String,
    },
    /// The optimiser state does not fit.
    #[error("optimizer state: {0}")]
    Optimizer(String),
    /// libtorch failed.
    #[error("libtorch: {0}")]
    Torch(#[from] TchError),
    /// Writing a LeRobot policy folder failed, or its configuration does not fit.
    #[error(transparent)]
    Lerobot(#[from] CheckpointError),
    /// What this run's network does not do.
    #[error("{0}")]
    Unsupported(String),
    /// A fine-tune's model config differs from its checkpoint's (other than the device).
    #[error("fine-tuning {path}: the model config differs from the checkpoint's ({what})")]
    FineTuneConfig {
        /// The checkpoint.
        path: PathBuf,
        /// Which fields.
        what: String,
    },
    /// A resumed run's learning-rate schedule would change steps already taken.
    #[error(
        "the learning-rate schedule of the saved run ({saved}) already shaped its {step} steps: \
         continuing it as {next} would change them"
    )]
    Schedule {
        /// Steps the saved run took.
        step: usize,
        /// The saved schedule, in words.
        saved: String,
        /// The requested one, in words.
        next: String,
    },
}

/// A batch as tensors.
struct Batch {
    inputs: ModelInputs,
    actions: Tensor,
    /// (B, K) 0/1: the recorded handover flag of every action.
    handover: Tensor,
    is_pad: Tensor,
}

/// The network a run trains.
#[derive(Debug)]
enum Net {
    /// VCA or its vanilla baseline, saved as a VCA checkpoint.
    Vca(Box<Vca>),
    /// LeRobot's ACT, saved as a LeRobot policy folder.
    Act(Box<ActNet>),
}

/// LeRobot's ACT and its configuration.
#[derive(Debug)]
struct ActNet {
    act: Act,
    config: ActConfig,
}

/// The trainer: model, optimiser, statistics, split and history.
#[derive(Debug)]
pub struct Trainer {
    /// The data's layout (cameras, sizes, proprio, actions, chunk) and, for VCA, the model.
    config: VcaConfig,
    train: TrainConfig,
    device: Device,
    vs: nn::VarStore,
    net: Net,
    opt: AdamW,
    stats: NormStats,
    train_idx: Vec<usize>,
    /// What batches are drawn from: `train_idx` with the onset samples repeated.
    draw_idx: Vec<usize>,
    val_idx: Vec<usize>,
    state: TrainState,
    phases: StepPhases,
}

impl Trainer {
    /// A new run: split, statistics, seeded initial weights (and pretrained trunks).
    pub fn new(
        config: VcaConfig,
        train: TrainConfig,
        data: &dyn Dataset,
    ) -> Result<Self, TrainError> {
        config.validate()?;
        let (train_idx, val_idx) = split(&config, &train, data)?;
        let stats = compute_stats(&config, data, &train_idx)?;
        let mut t = Self::build(config, None, train, stats, train_idx, val_idx, data)?;
        if let Some(p) = t.train.pretrained_image_backbone.clone() {
            load_pretrained(&t.vs, &trunk_prefixes(&t.config).0, &p, false)?;
        }
        if let Some(p) = t.train.pretrained_mask_backbone.clone() {
            load_pretrained(&t.vs, &trunk_prefixes(&t.config).1, &p, true)?;
        }
        t.opt = optimizer(&t.vs, &t.net, &t.config, &t.train);
        Ok(t)
    }

    /// A new run of LeRobot's ACT with `act`'s architecture and features (cameras
    /// `observation.images.<camera>` of (3, H, W), `observation.state`, `action`) on `device`
    /// (`auto`, `cpu`, `cuda`, `cuda:N`), on `data` laid out as those features say
    /// ([`act_layout`]); `pretrained_image_backbone` loads into its ResNet. Its checkpoints are
    /// LeRobot policy folders ([`Trainer::save`]).
    pub fn new_act(
        act: ActConfig,
        device: &str,
        train: TrainConfig,
        data: &dyn Dataset,
    ) -> Result<Self, TrainError> {
        act.validate().map_err(CheckpointError::from)?;
        let config = VcaConfig {
            device: device.to_owned(),
            ..act_layout(&act)?
        };
        if train.pretrained_mask_backbone.is_some() {
            return Err(TrainError::Unsupported(
                "act-lerobot has no mask encoder: no mask backbone to load".into(),
            ));
        }
        let (train_idx, val_idx) = split(&config, &train, data)?;
        let stats = compute_stats(&config, data, &train_idx)?;
        let mut t = Self::build(config, Some(act), train, stats, train_idx, val_idx, data)?;
        if let Some(p) = t.train.pretrained_image_backbone.clone() {
            load_pretrained(&t.vs, &["model.backbone.".to_owned()], &p, false)?;
        }
        t.opt = optimizer(&t.vs, &t.net, &t.config, &t.train);
        Ok(t)
    }

    fn build(
        config: VcaConfig,
        act: Option<ActConfig>,
        train: TrainConfig,
        stats: NormStats,
        train_idx: Vec<usize>,
        val_idx: Vec<usize>,
        data: &dyn Dataset,
    ) -> Result<Self, TrainError> {
        let draw_idx = onset_draws(data, &train_idx, &train)?;
        let device = config
            .device
            .parse::<DeviceRequest>()
            .and_then(DeviceRequest::resolve)
            .map_err(VcaCheckpointError::from)?;
        tch::manual_seed(train.seed as i64);
        let vs = nn::VarStore::new(device);
        let net = match act {
            None => Net::Vca(Box::new(Vca::new(&vs.root(), &config))),
            Some(config) => Net::Act(Box::new(ActNet {
                act: Act::new(&(vs.root() / "model"), &config),
                config,
            })),
        };
        let opt = optimizer(&vs, &net, &config, &train);
        Ok(Trainer {
            state: TrainState {
                train: train.clone(),
                step: 0,
                history: Vec::new(),
                val_history: Vec::new(),
            },
            config,
            train,
            device,
            vs,
            net,
            opt,
            stats,
            train_idx,
            draw_idx,
            val_idx,
            phases: StepPhases::default(),
        })
    }

    /// A new run (step 0, `train`'s schedule, a fresh optimiser) from the weights of the model
    /// checkpoint in `from` (a vca-train or pipeline output) and with its normalisation
    /// statistics, so that the weights see their inputs as they were trained to: a finished
    /// run trains on under a new schedule (more steps, a restarted rate), or on other data.
    /// `config` must be the checkpoint's `config.json` but for the device. The split is
    /// `train`'s (the same seed and fraction on the same data keep the checkpoint's
    /// validation episodes out of training). `train.init_from` records `from`.
    pub fn fine_tune(
        from: &Path,
        config: VcaConfig,
        mut train: TrainConfig,
        data: &dyn Dataset,
    ) -> Result<Self, TrainError> {
        config.validate()?;
        // Through VcaConfig, so that a field an older config.json lacks takes its default.
        let saved: VcaConfig = read_json(&from.join(CONFIG_FILE))?;
        let as_json = |c: &VcaConfig| serde_json::to_value(c).expect("a VcaConfig serialises");
        let differ = differing_keys(&as_json(&saved), &as_json(&config), &["device"]);
        if !differ.is_empty() {
            return Err(TrainError::FineTuneConfig {
                path: from.to_owned(),
                what: differ.join(", "),
            });
        }
        let stats: NormStats = read_json(&from.join(STATS_FILE))?;
        check_stats(&config, &stats)?;
        train.init_from = Some(from.to_owned());
        let (train_idx, val_idx) = split(&config, &train, data)?;
        let t = Self::build(config, None, train, stats, train_idx, val_idx, data)?;
        load_state_dict(&t.vs, Tensor::read_safetensors(from.join(WEIGHTS_FILE))?)
            .map_err(VcaCheckpointError::from)?;
        Ok(t)
    }

    /// Continues the run saved in `dir` (by [`Trainer::save`]); `next` may change what is still
    /// to come (the total step count, the learning-rate decay) of the saved settings. A change
    /// that would alter the rate of a step already taken ([`schedule_keeps_past`]) is refused.
    pub fn resume(
        dir: &Path,
        data: &dyn Dataset,
        next: impl FnOnce(&mut TrainConfig),
    ) -> Result<Self, TrainError> {
        let (config, act) = Self::saved_layout(dir)?;
        let stats: NormStats = read_json(&dir.join(STATS_FILE))?;
        check_stats(&config, &stats)?;
        let mut state: TrainState = read_json(&dir.join(TRAIN_STATE_FILE))?;
        let saved = state.train.clone();
        next(&mut state.train);
        if !schedule_keeps_past(&saved, &state.train, state.step) {
            return Err(TrainError::Schedule {
                step: state.step,
                saved: describe_schedule(&saved),
                next: describe_schedule(&state.train),
            });
        }
        let (train_idx, val_idx) = split(&config, &state.train, data)?;
        let mut t = Self::build(
            config,
            act,
            state.train.clone(),
            stats,
            train_idx,
            val_idx,
            data,
        )?;
        load_state_dict(&t.vs, Tensor::read_safetensors(dir.join(WEIGHTS_FILE))?)
            .map_err(VcaCheckpointError::from)?;
        t.opt
            .load_state(
                Tensor::read_safetensors(dir.join(OPTIMIZER_FILE))?,
                state.step as i64,
            )
            .map_err(TrainError::Optimizer)?;
        t.state = state;
        Ok(t)
    }

    /// The data layout of the run saved in `dir` and, for an `act-lerobot` run (a LeRobot
    /// policy folder), its ACT configuration: what [`Trainer::resume`] continues and what the
    /// run's dataset must be opened for.
    pub fn saved_layout(dir: &Path) -> Result<(VcaConfig, Option<ActConfig>), TrainError> {
        if dir
            .join(crate::policy::act::checkpoint::PREPROCESSOR_FILE)
            .exists()
        {
            let act =
                ActConfig::from_json_file(&dir.join(CONFIG_FILE)).map_err(CheckpointError::from)?;
            return Ok((act_layout(&act)?, Some(act)));
        }
        let config: VcaConfig = read_json(&dir.join(CONFIG_FILE))?;
        config.validate()?;
        Ok((config, None))
    }

    /// Writes a training checkpoint: the model checkpoint (VCA's, or for `act-lerobot` a
    /// LeRobot policy folder and, for a resume, the statistics as `stats.json` too) plus
    /// `optimizer.safetensors` and `train_state.json`.
    pub fn save(&self, dir: &Path) -> Result<(), TrainError> {
        match &self.net {
            Net::Vca(_) => save_checkpoint(dir, &self.config, &self.vs, &self.stats)?,
            Net::Act(net) => {
                let config = &net.config;
                let (pre, post) =
                    processors(config, lerobot_stats(config, &self.stats), Device::Cpu)?;
                write_policy_dir(dir, config, &self.vs, [&pre, &post], &Default::default())?;
                write_json(&dir.join(STATS_FILE), &self.stats)?;
            }
        }
        let state = self.opt.state();
        let named: Vec<(&str, Tensor)> = state
            .iter()
            .map(|(k, t)| (k.as_str(), t.to_device(Device::Cpu)))
            .collect();
        Tensor::write_safetensors(&named, dir.join(OPTIMIZER_FILE))?;
        write_json(&dir.join(TRAIN_STATE_FILE), &self.state)?;
        Ok(())
    }

    /// The model config.
    pub fn config(&self) -> &VcaConfig {
        &self.config
    }

    /// The statistics (from the training split).
    pub fn stats(&self) -> &NormStats {
        &self.stats
    }

    /// Steps done, history and validation history.
    pub fn state(&self) -> &TrainState {
        &self.state
    }

    /// Training and validation sample indices.
    pub fn split(&self) -> (&[usize], &[usize]) {
        (&self.train_idx, &self.val_idx)
    }

    /// The optimiser (its groups show the learning rates).
    pub fn optimizer(&self) -> &AdamW {
        &self.opt
    }

    /// The trained VCA policy, for inference (an `act-lerobot` run is a LeRobot policy:
    /// [`Trainer::save`] it and load the folder).
    pub fn into_policy(self) -> Result<VcaPolicy, TrainError> {
        match self.net {
            Net::Vca(model) => Ok(VcaPolicy::from_parts(
                self.config,
                self.vs,
                *model,
                self.stats,
            )),
            Net::Act(_) => Err(TrainError::Unsupported(
                "an act-lerobot run is a LeRobot policy: save it and load the folder".into(),
            )),
        }
    }

    fn batch(&self, data: &dyn Dataset, idx: &[usize]) -> Result<Batch, TrainError> {
        let samples: Vec<Sample> = idx
            .iter()
            .map(|&i| {
                let s = data.get(i)?;
                check_sample(&self.config, i, &s)?;
                Ok(s)
            })
            .collect::<Result<_, DatasetError>>()?;
        let d = self.device;
        let images = (0..self.config.cameras.len())
            .map(|v| {
                let imgs: Vec<_> = samples.iter().map(|s| &s.images[v]).collect();
                self.stats.images(v, &imgs, d)
            })
            .collect();
        let masks = (0..self.config.masked_cameras().count())
            .map(|j| {
                let ms: Vec<_> = samples.iter().map(|s| &s.masks[j]).collect();
                NormStats::masks(&ms, d)
            })
            .collect();
        let proprio: Vec<&[f32]> = samples.iter().map(|s| s.proprio.as_slice()).collect();
        let actions: Vec<&[f32]> = samples.iter().map(|s| s.actions.as_slice()).collect();
        let pad: Vec<bool> = samples
            .iter()
            .flat_map(|s| s.action_is_pad.iter().copied())
            .collect();
        let handover: Vec<f32> = samples
            .iter()
            .flat_map(|s| s.action_handover.iter().map(|&h| f32::from(u8::from(h))))
            .collect();
        Ok(Batch {
            inputs: ModelInputs {
                images,
                masks,
                proprio: self.stats.proprio(&proprio, d),
            },
            actions: self.stats.actions(&actions, self.config.chunk_size, d),
            handover: Tensor::from_slice(&handover)
                .view([samples.len() as i64, self.config.chunk_size])
                .to_device(d),
            is_pad: Tensor::from_slice(&pad)
                .view([samples.len() as i64, self.config.chunk_size])
                .to_device(d),
        })
    }

    /// The network's inputs for samples `idx` of `data`, exactly as a training batch builds
    /// them (images and proprio normalised with the trainer's statistics, binary masks), for
    /// comparing with what inference feeds the network ([`VcaPolicy::inputs`]).
    pub fn inputs(&self, data: &dyn Dataset, idx: &[usize]) -> Result<ModelInputs, TrainError> {
        Ok(self.batch(data, idx)?.inputs)
    }

    /// Masked L1 between `pred` and the batch's actions (ACT's term), (scalar).
    fn l1(pred: &Tensor, b: &Batch) -> Tensor {
        masked_l1(pred, &b.actions, &b.is_pad)
    }

    /// Where the steps taken so far in this process spent their time.
    pub fn phases(&self) -> StepPhases {
        self.phases
    }

    /// One optimiser step on a seeded random batch.
    pub fn step(&mut self, data: &dyn Dataset) -> Result<StepLosses, TrainError> {
        let mut clock = Instant::now();
        let mut lap = |into: &mut f64| {
            let now = Instant::now();
            *into += (now - clock).as_secs_f64() * 1e3;
            clock = now;
        };
        let mut phases = self.phases;
        let s = self.state.step as u64;
        let mix = self.train.seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ s;
        let mut rng = StdRng::seed_from_u64(mix);
        let idx: Vec<usize> = (0..self.train.batch_size)
            .map(|_| self.draw_idx[rng.random_range(0..self.draw_idx.len())])
            .collect();
        let mut b = self.batch(data, &idx)?;
        lap(&mut phases.batch_ms);
        let masked_views: Vec<usize> = (self.config.cameras.iter().enumerate())
            .filter(|(_, c)| c.masked)
            .map(|(v, _)| v)
            .collect();
        augment::random_shift(
            &mut b.inputs,
            &masked_views,
            self.train.shift_pixels,
            &mut rng,
        );
        lap(&mut phases.augment_ms);
        tch::manual_seed((mix >> 1) as i64);
        let (l1, kl, base, handover_logits) = match &self.net {
            Net::Vca(model) => {
                let out = model.forward_train(&b.inputs.as_inputs(), &b.actions, &b.is_pad);
                let l1 = Self::l1(&out.actions, &b);
                let kl = kl_to_standard_normal(&out.mu, &out.log_sigma_x2);
                let base = &l1 + &kl * self.config.kl_weight;
                (l1, kl, base, out.handover_logits)
            }
            Net::Act(net) => {
                let (act, config) = (&net.act, &net.config);
                let noise = Tensor::randn(
                    [idx.len() as i64, config.latent_dim],
                    (Kind::Float, self.device),
                );
                let inputs = act_inputs(&b.inputs);
                let out = act.forward_train(&inputs, &b.actions, &b.is_pad, &noise, true);
                let terms = act_loss(&out, &b.actions, &b.is_pad, config.kl_weight);
                let kl = Tensor::from(terms.kld as f32);
                (Self::l1(&out.actions, &b), kl, terms.loss, None)
            }
        };
        let handover = handover_logits.as_ref().map(|logits| {
            let real = b.is_pad.logical_not().to_kind(Kind::Float);
            let bce = logits.binary_cross_entropy_with_logits::<Tensor>(
                &b.handover,
                None,
                None,
                tch::Reduction::None,
            );
            (bce * &real).sum(Kind::Float) / real.sum(Kind::Float).clamp_min(1.0)
        });
        let loss = match &handover {
            Some(h) => base + h * self.train.handover_weight,
            None => base,
        };
        lap(&mut phases.forward_ms);
        self.opt.zero_grad();
        loss.backward();
        lap(&mut phases.backward_ms);
        let grad_norm = self.opt.clip_grad_norm(self.train.grad_clip_norm);
        let factor = lr_factor(&self.train, self.state.step);
        for (i, base) in group_lrs(&self.train).into_iter().enumerate() {
            self.opt.set_lr(i, base * factor);
        }
        self.opt.step();
        self.state.step += 1;
        let losses = StepLosses {
            step: self.state.step,
            loss: loss.double_value(&[]),
            l1: l1.double_value(&[]),
            kl: kl.double_value(&[]),
            grad_norm,
            handover: handover.map_or(0.0, |h| h.double_value(&[])),
        };
        lap(&mut phases.optimizer_ms);
        phases.steps += 1;
        self.phases = phases;
        self.state.history.push(losses);
        Ok(losses)
    }

    /// Validation L1 at z = 0 (the inference latent) over up to `val_max_samples` held-out
    /// samples; `None` without a validation split.
    pub fn validate(&self, data: &dyn Dataset) -> Result<Option<f64>, TrainError> {
        if self.val_idx.is_empty() {
            return Ok(None);
        }
        let _guard = tch::no_grad_guard();
        let idx = evenly_spaced(&self.val_idx, self.train.val_max_samples);
        let (mut sum, mut n) = (0.0, 0usize);
        for chunk in idx.chunks(self.train.batch_size.max(1)) {
            let b = self.batch(data, chunk)?;
            let pred = match &self.net {
                Net::Vca(model) => model.forward(&b.inputs.as_inputs(), None),
                Net::Act(net) => net.act.forward(&act_inputs(&b.inputs)),
            };
            sum += Self::l1(&pred, &b).double_value(&[]) * chunk.len() as f64;
            n += chunk.len();
        }
        Ok(Some(sum / n as f64))
    }

    /// Trains to `steps`, validating every `val_every` steps and at the end, saving to
    /// `checkpoint_dir` every `checkpoint_every` steps and at the end; `progress` draws a bar
    /// with the loss and the ETA on stderr.
    pub fn run(
        &mut self,
        data: &dyn Dataset,
        checkpoint_dir: Option<&Path>,
        progress: bool,
    ) -> Result<&TrainState, TrainError> {
        let total = self.train.steps;
        let bar = ProgressBar::new(total as u64);
        if progress {
            bar.set_style(
                ProgressStyle::with_template(
                    "{elapsed_precise} [{bar:30}] {pos}/{len} {msg} ETA {eta}",
                )
                .unwrap_or_else(|_| ProgressStyle::default_bar())
                .progress_chars("=> "),
            );
        } else {
            bar.set_draw_target(ProgressDrawTarget::hidden());
        }
        bar.set_position(self.state.step as u64);
        let mut last_val = None;
        while self.state.step < total {
            let l = self.step(data)?;
            let step = self.state.step;
            if step % self.train.val_every.max(1) == 0 || step == total {
                last_val = self.validate(data)?;
                if let Some(v) = last_val {
                    self.state.val_history.push((step, v));
                    tracing::info!(step, loss = l.loss, val_l1 = v, "validation");
                }
            }
            bar.set_message(match last_val {
                Some(v) => format!(
                    "loss {:.4} l1 {:.4} kl {:.3} val {v:.4}",
                    l.loss, l.l1, l.kl
                ),
                None => format!("loss {:.4} l1 {:.4} kl {:.3}", l.loss, l.l1, l.kl),
            });
            bar.inc(1);
            if let Some(dir) = checkpoint_dir
                && (step % self.train.checkpoint_every.max(1) == 0 || step == total)
            {
                self.save(dir)?;
            }
        }
        bar.finish();
        Ok(&self.state)
    }
}

/// (train, validation) sample indices: idle ticks filtered per `keep_idle`, split by episode
/// (the last `val_fraction` of the episodes, at least one when there are two or more).
fn split(
    config: &VcaConfig,
    train: &TrainConfig,
    data: &dyn Dataset,
) -> Result<(Vec<usize>, Vec<usize>), TrainError> {
    let keep_idle = train.keep_idle.unwrap_or_else(|| config.has_masks());
    let mut metas = Vec::with_capacity(data.len());
    for i in 0..data.len() {
        let m = data.meta(i)?;
        if keep_idle || !m.idle {
            metas.push((i, m.episode));
        }
    }
    let mut episodes: Vec<usize> = metas.iter().map(|&(_, e)| e).collect();
    episodes.sort_unstable();
    episodes.dedup();
    let n_val = if train.val_fraction > 0.0 && episodes.len() >= 2 {
        ((episodes.len() as f64 * train.val_fraction).round() as usize).clamp(1, episodes.len() - 1)
    } else {
        0
    };
    let first_val = episodes
        .get(episodes.len() - n_val)
        .copied()
        .unwrap_or(usize::MAX);
    let (val, tr): (Vec<_>, Vec<_>) = metas
        .iter()
        .partition(|&&(_, e)| e >= first_val && n_val > 0);
    let tr: Vec<usize> = tr.into_iter().map(|&(i, _)| i).collect();
    if tr.is_empty() {
        return Err(TrainError::Empty(format!(
            "{} samples, none left for training (keep_idle {keep_idle})",
            data.len()
        )));
    }
    Ok((tr, val.into_iter().map(|&(i, _)| i).collect()))
}

/// `train_idx` followed by [`TrainConfig::onset_repeat`] more copies of each episode's first
/// [`TrainConfig::onset_ticks`] samples from its first non-idle one (samples are in tick order
/// within an episode).
fn onset_draws(
    data: &dyn Dataset,
    train_idx: &[usize],
    train: &TrainConfig,
) -> Result<Vec<usize>, TrainError> {
    let mut draws = train_idx.to_vec();
    if train.onset_repeat == 0 || train.onset_ticks == 0 {
        return Ok(draws);
    }
    let mut onset = Vec::new();
    let mut episode = None;
    let mut taken = 0;
    for &i in train_idx {
        let m = data.meta(i)?;
        if episode != Some(m.episode) {
            episode = Some(m.episode);
            taken = 0;
        }
        if !m.idle && taken < train.onset_ticks {
            onset.push(i);
            taken += 1;
        }
    }
    for _ in 0..train.onset_repeat {
        draws.extend_from_slice(&onset);
    }
    Ok(draws)
}

/// At most `max` of `idx`, evenly spaced.
fn evenly_spaced(idx: &[usize], max: usize) -> Vec<usize> {
    if idx.len() <= max || max == 0 {
        return idx.to_vec();
    }
    (0..max).map(|k| idx[k * idx.len() / max]).collect()
}

/// Statistics of up to [`STATS_MAX_SAMPLES`] training samples: image channels per camera,
/// proprio, and the actions that are not padding.
fn compute_stats(
    config: &VcaConfig,
    data: &dyn Dataset,
    idx: &[usize],
) -> Result<NormStats, TrainError> {
    let mut images = vec![MeanStdAccumulator::new(3); config.cameras.len()];
    let mut proprio = MeanStdAccumulator::new(config.proprio_dim as usize);
    let mut action = MeanStdAccumulator::new(config.action_dim as usize);
    for i in evenly_spaced(idx, STATS_MAX_SAMPLES) {
        let s = data.get(i)?;
        check_sample(config, i, &s)?;
        for (acc, img) in images.iter_mut().zip(&s.images) {
            acc.add_image(img);
        }
        proprio.add(&s.proprio);
        for (row, pad) in s
            .actions
            .chunks(config.action_dim as usize)
            .zip(&s.action_is_pad)
        {
            if !pad {
                action.add(row);
            }
        }
    }
    Ok(NormStats {
        images: images.iter().map(MeanStdAccumulator::finish).collect(),
        proprio: proprio.finish(),
        action: action.finish(),
    })
}

/// AdamW over the trainable variables: the trunks (ACT's backbone) at `backbone_lr`, the rest
/// at `lr`, both with `weight_decay`.
fn optimizer(vs: &nn::VarStore, net: &Net, config: &VcaConfig, train: &TrainConfig) -> AdamW {
    let [rest_lr, backbone_lr] = group_lrs(train);
    if let Net::Act(_) = net {
        let [rest, backbone] = Act::optim_groups(vs);
        return AdamW::new(vec![
            (rest, rest_lr, train.weight_decay),
            (backbone, backbone_lr, train.weight_decay),
        ]);
    }
    let (img, mask) = trunk_prefixes(config);
    let (mut backbone, mut rest) = (Vec::new(), Vec::new());
    for (name, t) in vs.variables() {
        if !t.requires_grad() {
            continue;
        }
        if img
            .iter()
            .chain(&mask)
            .any(|p| name.starts_with(p.as_str()))
        {
            backbone.push((name, t));
        } else {
            rest.push((name, t));
        }
    }
    AdamW::new(vec![
        (rest, rest_lr, train.weight_decay),
        (backbone, backbone_lr, train.weight_decay),
    ])
}

/// ACT's inputs from a batch's (the proprio is `observation.state`; no masks).
fn act_inputs(inputs: &ModelInputs) -> ActInputs<'_> {
    ActInputs {
        state: Some(&inputs.proprio),
        env_state: None,
        images: inputs.images.iter().collect(),
    }
}

/// The data layout of an ACT run ([`Trainer::new_act`]; what its dataset reads): one unmasked
/// view per image feature
/// (`observation.images.<camera>`, (3, H, W)), the state and action sizes and the chunk of
/// `act`; the rest is vca-nomask-small's (unused by ACT).
pub fn act_layout(act: &ActConfig) -> Result<VcaConfig, TrainError> {
    let bad = |m: String| TrainError::Unsupported(format!("act-lerobot: {m}"));
    let cameras = act
        .image_features()
        .map(
            |(key, f)| match (key.strip_prefix("observation.images."), f.shape.as_slice()) {
                (Some(name), [3, h, w]) => Ok(crate::policy::vca::config::CameraConfig {
                    name: name.to_owned(),
                    height: *h,
                    width: *w,
                    masked: false,
                }),
                _ => Err(bad(format!(
                    "image feature {key} {:?} is not observation.images.<camera> of (3, H, W)",
                    f.shape
                ))),
            },
        )
        .collect::<Result<Vec<_>, _>>()?;
    let proprio_dim = act.state_dim().ok_or_else(|| {
        bad(format!(
            "no {OBS_STATE} feature: the trainer feeds it the recorded proprio"
        ))
    })?;
    let layout = VcaConfig {
        name: "act-lerobot".into(),
        cameras,
        proprio_dim,
        action_dim: act.action_dim(),
        chunk_size: act.chunk_size as i64,
        kl_weight: act.kl_weight,
        handover_head: false,
        ..VcaConfig::named("vca-nomask-small")?
    };
    layout.validate()?;
    Ok(layout)
}

/// The statistics as LeRobot's processors store them: `observation.images.<camera>.{mean,std}`
/// (3, 1, 1), `observation.state.{mean,std}`, `action.{mean,std}`.
fn lerobot_stats(act: &ActConfig, stats: &NormStats) -> Vec<(String, Tensor)> {
    let t = |v: &[f32]| Tensor::from_slice(v);
    let mut out = Vec::new();
    for ((key, _), s) in act.image_features().zip(&stats.images) {
        out.push((format!("{key}.mean"), t(&s.mean).view([3, 1, 1])));
        out.push((format!("{key}.std"), t(&s.std).view([3, 1, 1])));
    }
    for (key, s) in [(OBS_STATE, &stats.proprio), (ACTION, &stats.action)] {
        out.push((format!("{key}.mean"), t(&s.mean)));
        out.push((format!("{key}.std"), t(&s.std)));
    }
    out
}

/// The optimiser groups' set learning rates, in their order: everything but the trunks, then
/// the trunks.
fn group_lrs(train: &TrainConfig) -> [f64; 2] {
    [train.lr, train.backbone_lr]
}

/// Copies torchvision ResNet weights (`conv1.weight`, `bn1.running_mean`, `layer1.0...`; `fc.*`
/// and `num_batches_tracked` ignored) from `path` into every trunk under `prefixes`. For mask
/// trunks the RGB `conv1` kernel is summed over its input channels into the single one.
pub fn load_pretrained(
    vs: &nn::VarStore,
    prefixes: &[String],
    path: &Path,
    mask: bool,
) -> Result<(), TrainError> {
    let err = |message: String| TrainError::Pretrained {
        path: path.to_path_buf(),
        message,
    };
    let file: std::collections::HashMap<String, Tensor> = Tensor::read_safetensors(path)
        .map_err(|e| err(e.to_string()))?
        .into_iter()
        .collect();
    let _guard = tch::no_grad_guard();
    for (name, mut var) in vs.variables() {
        let Some(tail) = prefixes.iter().find_map(|p| name.strip_prefix(p.as_str())) else {
            continue;
        };
        let src = file
            .get(tail)
            .ok_or_else(|| err(format!("no {tail} (for {name})")))?;
        let src = if mask && tail == "conv1.weight" && src.size().get(1) == Some(&3) {
            src.sum_dim_intlist(1, true, Kind::Float)
        } else {
            src.to_kind(Kind::Float)
        };
        if src.size() != var.size() {
            return Err(err(format!(
                "{tail}: shape {:?}, {name} is {:?}",
                src.size(),
                var.size()
            )));
        }
        var.copy_(&src.to_device(var.device()));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::train::dataset::{DatasetError, SampleMeta};

    #[test]
    fn the_cosine_factor_is_one_before_the_decay_half_midway_and_zero_at_its_end() {
        let train = TrainConfig {
            steps: 110,
            lr_decay: Some(LrDecay { from: 10, to: 110 }),
            ..TrainConfig::default()
        };
        assert_eq!(lr_factor(&train, 0), 1.0);
        assert_eq!(lr_factor(&train, 9), 1.0);
        assert_eq!(lr_factor(&train, 10), 1.0);
        assert!((lr_factor(&train, 60) - 0.5).abs() < 1e-12);
        assert!(lr_factor(&train, 109) < 1e-3);
        assert_eq!(lr_factor(&train, 110), 0.0);
        assert_eq!(lr_factor(&train, 500), 0.0);
        let constant = TrainConfig::default();
        assert_eq!(lr_factor(&constant, 10_000), 1.0);
        // Setting or moving a decay that has not begun keeps the past; one that has, not.
        assert!(schedule_keeps_past(&constant, &train, 10));
        assert!(!schedule_keeps_past(&constant, &train, 11));
        assert!(!schedule_keeps_past(&train, &constant, 11));
    }

    /// Episodes of (idle ticks, active ticks), only their metadata.
    struct Metas(Vec<SampleMeta>);

    impl Metas {
        fn new(episodes: &[(usize, usize)]) -> Self {
            let mut m = Vec::new();
            for (e, &(idle, active)) in episodes.iter().enumerate() {
                for t in 0..idle + active {
                    m.push(SampleMeta {
                        episode: e,
                        idle: t < idle,
                    });
                }
            }
            Metas(m)
        }
    }

    impl Dataset for Metas {
        fn len(&self) -> usize {
            self.0.len()
        }
        fn get(&self, index: usize) -> Result<Sample, DatasetError> {
            Err(DatasetError::Read {
                index,
                message: "metadata only".into(),
            })
        }
        fn meta(&self, index: usize) -> Result<SampleMeta, DatasetError> {
            Ok(self.0[index])
        }
    }

    #[test]
    fn onset_draws_repeat_the_ticks_from_the_prompt_on() {
        // Episode 0: 3 idle then 5 active (indices 3..8); episode 1: none idle, 2 active
        // (8, 9); episode 2: 4 idle then 6 active (14..20).
        let data = Metas::new(&[(3, 5), (0, 2), (4, 6)]);
        let all: Vec<usize> = (0..data.len()).collect();
        let train = TrainConfig {
            onset_ticks: 3,
            onset_repeat: 2,
            ..TrainConfig::default()
        };
        let draws = onset_draws(&data, &all, &train).unwrap();
        let onset = [3, 4, 5, 8, 9, 14, 15, 16];
        let mut want = all.clone();
        want.extend(onset);
        want.extend(onset);
        assert_eq!(draws, want);
        // Off by default, and a split without an episode's start repeats what it holds.
        assert_eq!(
            onset_draws(&data, &all, &TrainConfig::default()).unwrap(),
            all
        );
        let part = [5, 6, 7, 15, 16];
        let draws = onset_draws(&data, &part, &train).unwrap();
        assert_eq!(&draws[5..], [5, 6, 7, 15, 16, 5, 6, 7, 15, 16]);
    }
}
