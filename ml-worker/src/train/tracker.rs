//! Training the streaming tracker on clips: frames of one camera with the ground-truth mask of
//! one object in each and a click on that object in the first frame. Each step runs the clip
//! loop with gradients ([`crate::tracker::clip::track_clip`]: the first frame prompted, the
//! others tracked from the memory bank), SAM 2's training loss ([`crate::tracker::loss`]) and
//! AdamW with clipping; checkpoints hold the weights under the official state-dict names
//! (`model.safetensors`, which the tracker loads as it loads converted official weights) and
//! the network's configuration (`tracker.json`), and resume exactly (optimiser state and
//! step). Validation runs the streaming [`Tracker`] itself, the inference path.
//!
//! Frames and masks are brought to the model's `S x S` input as the stream brings frames
//! ([`EfficientTam::preprocess`]; masks nearest-neighbour), and the click is scaled the same
//! way, so a clip of any frame size trains what the stream sees.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use tch::{Device, Kind, TchError, Tensor, nn};

use super::optim::AdamW;
use super::trainer::LrDecay;
use crate::tracker::checkpoint::{CheckpointError, load_safetensors};
use crate::tracker::clip::track_clip;
use crate::tracker::loss::{LossWeights, clip_loss, mask_iou};
use crate::tracker::model::ConfigError;
use crate::tracker::prompt_encoder::label;
use crate::tracker::{EfficientTam, Tracker, TrackerConfig, TrackerError, TrackerPrompt};

/// The weights, official state-dict names.
pub const WEIGHTS_FILE: &str = "model.safetensors";
/// The network's [`TrackerConfig`].
pub const CONFIG_FILE: &str = "tracker.json";
/// AdamW's moments.
pub const OPTIMIZER_FILE: &str = "optimizer.safetensors";
/// [`TrackerTrainState`].
pub const STATE_FILE: &str = "tracker_train_state.json";

/// Frames of one camera and one object's ground-truth mask in each.
#[derive(Debug, Clone, PartialEq)]
pub struct Clip {
    /// Frame width, pixels.
    pub width: u32,
    /// Frame height, pixels.
    pub height: u32,
    /// RGB8 frames, `height * width * 3` bytes each, in time order.
    pub frames: Vec<Vec<u8>>,
    /// The object's mask in each frame, `height * width` values of 0 or 1.
    pub masks: Vec<Vec<u8>>,
    /// The click on frame 0, pixels (x right, y down, pixel centres at +0.5), on its mask.
    pub click: (f32, f32),
}

impl Clip {
    /// Why the clip cannot be trained on, if it cannot.
    pub fn check(&self) -> Result<(), String> {
        let (w, h) = (self.width as usize, self.height as usize);
        if self.frames.is_empty() {
            return Err("no frames".into());
        }
        if self.masks.len() != self.frames.len() {
            return Err(format!(
                "{} frames but {} masks",
                self.frames.len(),
                self.masks.len()
            ));
        }
        if let Some(i) = self.frames.iter().position(|f| f.len() != w * h * 3) {
            return Err(format!("frame {i} is not {w}x{h} rgb8"));
        }
        if let Some(i) = self.masks.iter().position(|m| m.len() != w * h) {
            return Err(format!("mask {i} is not {w}x{h}"));
        }
        let (x, y) = self.click;
        let inside = x >= 0.0 && y >= 0.0 && (x as usize) < w && (y as usize) < h;
        if !inside || self.masks[0][y as usize * w + x as usize] == 0 {
            return Err(format!(
                "the click ({x}, {y}) is not on the object in frame 0"
            ));
        }
        Ok(())
    }

    fn frame(&self, t: usize) -> Tensor {
        Tensor::from_slice(&self.frames[t]).view([i64::from(self.height), i64::from(self.width), 3])
    }

    fn mask(&self, t: usize) -> Tensor {
        Tensor::from_slice(&self.masks[t]).view([i64::from(self.height), i64::from(self.width)])
    }
}

/// How the tracker is trained.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrackerTrainConfig {
    /// Steps of the whole run.
    pub steps: usize,
    /// AdamW's learning rate.
    pub lr: f64,
    /// AdamW's decoupled weight decay (every parameter).
    pub weight_decay: f64,
    /// The global gradient norm is clipped to this.
    pub grad_clip: f64,
    /// The rate falls along a half cosine between two steps, if set.
    pub lr_decay: Option<LrDecay>,
    /// Weights of the loss terms.
    pub loss: LossWeights,
    /// Seed of the initial weights.
    pub seed: i64,
}

impl Default for TrackerTrainConfig {
    fn default() -> Self {
        Self {
            steps: 10_000,
            lr: 3e-4,
            weight_decay: 0.01,
            grad_clip: 1.0,
            lr_decay: None,
            loss: LossWeights::default(),
            seed: 0,
        }
    }
}

/// Where a run stands; saved with each checkpoint.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrackerTrainState {
    /// Steps taken.
    pub step: usize,
    /// The run's settings.
    pub train: TrackerTrainConfig,
    /// (step, mean training loss since the previous entry), one entry per checkpoint.
    pub history: Vec<(usize, f64)>,
    /// (step, validation mean IoU), one entry per validation.
    pub validation: Vec<(usize, f64)>,
}

/// A training step's loss terms (summed over the batch's frames, per object).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepLoss {
    /// The weighted total that was back-propagated.
    pub total: f64,
    /// Focal loss of the chosen masks.
    pub mask: f64,
    /// Dice loss of the chosen masks.
    pub dice: f64,
    /// L1 loss of the IoU predictions.
    pub iou: f64,
    /// Object-score cross-entropy.
    pub class: f64,
}

/// Training could not go on.
#[derive(Debug, thiserror::Error)]
pub enum TrackerTrainError {
    /// A clip of the batch cannot be trained on.
    #[error("clip {index} of the batch: {message}")]
    BadClip {
        /// Its place in the batch.
        index: usize,
        /// Why.
        message: String,
    },
    /// The network configuration is invalid.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// The weights do not fit the network.
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
    /// The streaming tracker refused a validation clip.
    #[error("validation: {0}")]
    Track(#[from] TrackerError),
    /// A checkpoint file could not be read or written.
    #[error("{path}: {message}")]
    File {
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
}

/// The tracker under training (see the [module docs](self)).
#[derive(Debug)]
pub struct TrackerTrainer {
    vs: nn::VarStore,
    model: EfficientTam,
    opt: AdamW,
    state: TrackerTrainState,
    loss_sum: f64,
    loss_steps: usize,
}

impl TrackerTrainer {
    /// A new run: `model` with random weights (seeded by `train.seed`) on `device`.
    pub fn new(
        model: TrackerConfig,
        train: TrackerTrainConfig,
        device: Device,
    ) -> Result<Self, TrackerTrainError> {
        tch::manual_seed(train.seed);
        let vs = nn::VarStore::new(device);
        let model = EfficientTam::new(&vs, model)?;
        let opt = optimizer(&vs, &train);
        Ok(Self {
            vs,
            model,
            opt,
            state: TrackerTrainState {
                step: 0,
                train,
                history: Vec::new(),
                validation: Vec::new(),
            },
            loss_sum: 0.0,
            loss_steps: 0,
        })
    }

    /// Continues the run saved in `dir` ([`TrackerTrainer::save`]); `next` may change its
    /// settings for the steps still to come (e.g. more steps).
    pub fn resume(
        dir: &Path,
        device: Device,
        next: impl FnOnce(&mut TrackerTrainConfig),
    ) -> Result<Self, TrackerTrainError> {
        let config: TrackerConfig = read_json(&dir.join(CONFIG_FILE))?;
        let mut state: TrackerTrainState = read_json(&dir.join(STATE_FILE))?;
        next(&mut state.train);
        let mut t = Self::new(config, state.train.clone(), device)?;
        load_safetensors(&t.vs, &dir.join(WEIGHTS_FILE))?;
        let moments = Tensor::read_safetensors(dir.join(OPTIMIZER_FILE)).map_err(|e| {
            TrackerTrainError::File {
                path: dir.join(OPTIMIZER_FILE),
                message: e.to_string(),
            }
        })?;
        t.opt
            .load_state(moments, state.step as i64)
            .map_err(TrackerTrainError::Optimizer)?;
        t.state = state;
        Ok(t)
    }

    /// One step on `clips` (all with the same number of frames): returns its loss terms.
    pub fn step(&mut self, clips: &[Clip]) -> Result<StepLoss, TrackerTrainError> {
        let batch = self.batch(clips)?;
        let train = &self.state.train;
        let factor = train.lr_decay.map_or(1.0, |d| d.factor(self.state.step));
        self.opt.set_lr(0, train.lr * factor);
        self.opt.zero_grad();
        let preds = track_clip(&self.model, &batch.frames, &batch.points, &batch.labels);
        let parts = clip_loss(&preds, &batch.targets, &train.loss);
        parts.total.backward();
        self.opt.clip_grad_norm(train.grad_clip);
        self.opt.step();
        self.state.step += 1;
        let loss = StepLoss {
            total: parts.total.double_value(&[]),
            mask: parts.mask.double_value(&[]),
            dice: parts.dice.double_value(&[]),
            iou: parts.iou.double_value(&[]),
            class: parts.class.double_value(&[]),
        };
        self.loss_sum += loss.total;
        self.loss_steps += 1;
        Ok(loss)
    }

    /// Mean IoU over `clips` of the streaming tracker with the current weights (every frame
    /// of each clip, [`clip_ious`]: the clicked frame's mask, then the tracked ones),
    /// recorded in the state at the current step. The clicked frame counts because its mask
    /// is the tracker's own prediction from a click, not a given mask; with clips of one
    /// frame it is all there is to measure.
    pub fn validate(&mut self, clips: &[Clip]) -> Result<f64, TrackerTrainError> {
        let mut tracker = Tracker::new(self.inference_copy()?, 1);
        let mut sum = 0.0;
        let mut n = 0usize;
        for clip in clips {
            let ious = clip_ious(&mut tracker, clip)?;
            sum += ious.iter().sum::<f64>();
            n += ious.len();
        }
        let miou = if n == 0 { 0.0 } else { sum / n as f64 };
        self.state.validation.push((self.state.step, miou));
        Ok(miou)
    }

    /// Writes the checkpoint into `dir` (created if needed): weights, configuration,
    /// optimiser state and the run's state, with the mean training loss since the last one.
    pub fn save(&mut self, dir: &Path) -> Result<(), TrackerTrainError> {
        std::fs::create_dir_all(dir).map_err(|e| TrackerTrainError::File {
            path: dir.to_path_buf(),
            message: e.to_string(),
        })?;
        if self.loss_steps > 0 {
            let mean = self.loss_sum / self.loss_steps as f64;
            self.state.history.push((self.state.step, mean));
            self.loss_sum = 0.0;
            self.loss_steps = 0;
        }
        self.vs.save(dir.join(WEIGHTS_FILE))?;
        let moments: Vec<(String, Tensor)> = self.opt.state();
        let named: Vec<(&str, Tensor)> = moments
            .iter()
            .map(|(k, t)| (k.as_str(), t.to_device(Device::Cpu)))
            .collect();
        Tensor::write_safetensors(&named, dir.join(OPTIMIZER_FILE))?;
        write_json(&dir.join(CONFIG_FILE), self.model.config())?;
        write_json(&dir.join(STATE_FILE), &self.state)
    }

    /// The network under training.
    pub fn model(&self) -> &EfficientTam {
        &self.model
    }

    /// Steps, settings and histories.
    pub fn state(&self) -> &TrackerTrainState {
        &self.state
    }

    /// A copy of the network with the current weights, for a streaming tracker.
    pub fn inference_copy(&self) -> Result<EfficientTam, TrackerTrainError> {
        let mut vs = nn::VarStore::new(self.vs.device());
        let model = EfficientTam::new(&vs, self.model.config().clone())?;
        vs.copy(&self.vs)?;
        vs.freeze();
        Ok(model)
    }

    fn batch(&self, clips: &[Clip]) -> Result<Batch, TrackerTrainError> {
        let bad = |index: usize, message: String| TrackerTrainError::BadClip { index, message };
        let Some(first) = clips.first() else {
            return Err(bad(0, "the batch is empty".into()));
        };
        let t = first.frames.len();
        for (i, c) in clips.iter().enumerate() {
            c.check().map_err(|m| bad(i, m))?;
            if c.frames.len() != t {
                return Err(bad(
                    i,
                    format!("{} frames, the batch's first {t}", c.frames.len()),
                ));
            }
        }
        let s = self.model.config().image_size;
        let _guard = tch::no_grad_guard();
        let frames = (0..t)
            .map(|f| {
                let per_clip: Vec<Tensor> = clips
                    .iter()
                    .map(|c| self.model.preprocess(&c.frame(f)))
                    .collect();
                Tensor::cat(&per_clip, 0)
            })
            .collect::<Vec<_>>();
        let device = self.vs.device();
        let targets = (0..t)
            .map(|f| {
                let per_clip: Vec<Tensor> = clips
                    .iter()
                    .map(|c| {
                        c.mask(f)
                            .to_device(device)
                            .to_kind(Kind::Float)
                            .view([1, 1, i64::from(c.height), i64::from(c.width)])
                            .upsample_nearest2d([s, s], None, None)
                            .view([1, s, s])
                    })
                    .collect();
                Tensor::cat(&per_clip, 0)
            })
            .collect::<Vec<_>>();
        let points: Vec<f32> = clips
            .iter()
            .flat_map(|c| {
                let (x, y) = c.click;
                [
                    x * s as f32 / c.width as f32,
                    y * s as f32 / c.height as f32,
                ]
            })
            .collect();
        let b = clips.len() as i64;
        Ok(Batch {
            frames: Tensor::stack(&frames, 0),
            targets: Tensor::stack(&targets, 0),
            points: Tensor::from_slice(&points)
                .view([b, 1, 2])
                .to_device(device),
            labels: Tensor::full([b, 1], label::POSITIVE, (Kind::Int64, device)),
        })
    }
}

/// A step's tensors: frames `T x B x 3 x S x S`, targets `T x B x S x S`, click `B x 1 x 2`
/// (model pixels) and its label `B x 1`.
struct Batch {
    frames: Tensor,
    targets: Tensor,
    points: Tensor,
    labels: Tensor,
}

/// IoU with the clip's masks of the streaming tracker's class-0 masks on each frame of `clip`
/// (frame 0 once clicked, the others tracked), at the clip's frame size. The click starts the
/// class afresh, so one tracker serves clip after clip.
pub fn clip_ious(tracker: &mut Tracker, clip: &Clip) -> Result<Vec<f64>, TrackerError> {
    let mut ious = Vec::with_capacity(clip.frames.len());
    let iou = |out: &crate::tracker::FrameOutput, t: usize| {
        mask_iou(&out.masks().get(0), &clip.mask(t).gt(0)).double_value(&[])
    };
    tracker.track(&clip.frame(0))?;
    let (x, y) = clip.click;
    let out = tracker.prompt(0, &TrackerPrompt::Points(vec![(x, y, true)]))?;
    ious.push(iou(&out, 0));
    for t in 1..clip.frames.len() {
        let out = tracker.track(&clip.frame(t))?;
        ious.push(iou(&out, t));
    }
    Ok(ious)
}

/// The network of a trained checkpoint directory (`tracker.json` and `model.safetensors`, as
/// [`TrackerTrainer::save`] writes them) on `device`, frozen for inference. The var store
/// owns the weights: keep it while the network runs.
pub fn load_trained(
    dir: &Path,
    device: Device,
) -> Result<(nn::VarStore, EfficientTam), TrackerTrainError> {
    let config: TrackerConfig = read_json(&dir.join(CONFIG_FILE))?;
    let mut vs = nn::VarStore::new(device);
    let model = EfficientTam::new(&vs, config)?;
    let weights = dir.join(WEIGHTS_FILE);
    if !weights.is_file() {
        return Err(TrackerTrainError::File {
            path: weights,
            message: "missing: not a trained tracker's checkpoint directory".into(),
        });
    }
    load_safetensors(&vs, &weights)?;
    vs.freeze();
    Ok((vs, model))
}

fn optimizer(vs: &nn::VarStore, train: &TrackerTrainConfig) -> AdamW {
    let named: Vec<(String, Tensor)> = vs.variables().into_iter().collect();
    AdamW::new(vec![(named, train.lr, train.weight_decay)])
}

fn read_json<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T, TrackerTrainError> {
    let file = |message: String| TrackerTrainError::File {
        path: path.to_path_buf(),
        message,
    };
    let text = std::fs::read_to_string(path).map_err(|e| file(e.to_string()))?;
    serde_json::from_str(&text).map_err(|e| file(e.to_string()))
}

fn write_json<T: Serialize>(path: &Path, value: &T) -> Result<(), TrackerTrainError> {
    let file = |message: String| TrackerTrainError::File {
        path: path.to_path_buf(),
        message,
    };
    let text = serde_json::to_string_pretty(value).map_err(|e| file(e.to_string()))?;
    std::fs::write(path, text).map_err(|e| file(e.to_string()))
}
