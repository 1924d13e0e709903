//! The paper's streaming tracker: a fixed number of classes, each empty until prompted; every
//! frame propagates the tracked classes from a bounded memory bank (one image-encoder pass for
//! all classes, memory attention and decoding batched over them); a prompt regenerates one class
//! and restarts the bank at the current frame; a reset removes one class.
//!
//! Memory bank per tracked class: the *first attended* entry (the frame of the last prompt or
//! bank restart, the official code's conditioning frame), a sliding window of the
//! `num_maskmem - 1` most recent frames, and the object pointers of the `max_obj_ptrs - 1` most
//! recent frames. Memory features are stored in bfloat16 as the official video predictor does.

use std::collections::VecDeque;

use tch::{Kind, Tensor};

use super::image_encoder::ImageFeatures;
use super::model::{EfficientTam, NO_OBJ_SCORE};
use super::prompt_encoder::label;

/// A prompt for one class, in frame pixel coordinates (x to the right, y down, pixel centres at
/// integer + 0.5 as SAM counts them).
#[derive(Debug, Clone, PartialEq)]
pub enum TrackerPrompt {
    /// Clicks: `(x, y, positive)`; at least one.
    Points(Vec<(f32, f32, bool)>),
    /// A box `(x0, y0)`-`(x1, y1)` with `x1 >= x0` and `y1 >= y0`.
    Box {
        /// Left edge, pixels.
        x0: f32,
        /// Top edge, pixels.
        y0: f32,
        /// Right edge, pixels.
        x1: f32,
        /// Bottom edge, pixels.
        y1: f32,
    },
}

/// Misuse of the tracker.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TrackerError {
    /// A class id outside `0..num_classes`.
    #[error("class {class} does not exist (the tracker has {num_classes} classes)")]
    BadClass {
        /// The id given.
        class: usize,
        /// Number of classes.
        num_classes: usize,
    },
    /// A point prompt without points.
    #[error("a point prompt needs at least one point")]
    EmptyPoints,
    /// A box whose right or bottom edge lies before its left or top edge.
    #[error("box ({x0}, {y0})-({x1}, {y1}) has a negative size")]
    NegativeBox {
        /// Left edge.
        x0: f32,
        /// Top edge.
        y0: f32,
        /// Right edge.
        x1: f32,
        /// Bottom edge.
        y1: f32,
    },
    /// A coordinate that is NaN or infinite.
    #[error("prompt coordinate {0} is not finite")]
    NotFinite(f32),
    /// A frame that is not `H x W x 3` uint8 with H, W > 0.
    #[error("frame must be an H x W x 3 uint8 RGB tensor, got shape {shape:?} of kind {kind}")]
    BadFrame {
        /// The frame's shape.
        shape: Vec<i64>,
        /// The frame's element kind.
        kind: String,
    },
    /// A frame with other than three channels.
    #[error("frame has {0} channels, expected 3 (RGB)")]
    WrongChannels(i64),
    /// A prompt before the first frame.
    #[error("prompt or reset before the first frame: call track() first")]
    NoFrame,
}

/// The tracker's answer for one frame.
#[derive(Debug)]
pub struct FrameOutput {
    /// Index of the frame in the stream (0 for the first `track` call).
    pub frame_index: u64,
    /// Mask logits at frame size, `num_classes x H x W` float32 (> 0: inside the object);
    /// `NO_OBJ_SCORE` (-1024) for empty classes and absent objects.
    pub mask_logits: Tensor,
    /// Object-score logits per class (> 0: present); `NO_OBJ_SCORE` for empty classes.
    pub object_scores: Vec<f32>,
    /// Predicted IoU of each class's mask (0 for empty classes).
    pub ious: Vec<f32>,
    /// Whether each class is present in this frame.
    pub present: Vec<bool>,
}

impl FrameOutput {
    /// Binary masks `num_classes x H x W` (bool).
    pub fn masks(&self) -> Tensor {
        self.mask_logits.gt(0.0)
    }
}

#[derive(Debug)]
struct Entry {
    frame: u64,
    /// `mem_dim x h x w`, bfloat16.
    features: Tensor,
    /// `C`.
    obj_ptr: Tensor,
}

#[derive(Debug, Default)]
struct ClassBank {
    first: Option<Entry>,
    recent: VecDeque<Entry>,
    ptrs: VecDeque<(u64, Tensor)>,
}

#[derive(Debug)]
struct ClassResult {
    low_res: Tensor,
    score: f32,
    iou: f32,
}

#[derive(Debug)]
struct Current {
    index: u64,
    height: i64,
    width: i64,
    image: ImageFeatures,
}

/// The streaming tracker over `num_classes` classes; it owns its network (one per camera
/// stream; `Send`, so it can live on a worker thread).
#[derive(Debug)]
pub struct Tracker {
    model: EfficientTam,
    banks: Vec<ClassBank>,
    results: Vec<Option<ClassResult>>,
    current: Option<Current>,
    next_index: u64,
    mem_pos: Option<Tensor>,
}

impl Tracker {
    /// A tracker with every class empty.
    pub fn new(model: EfficientTam, num_classes: usize) -> Self {
        Self {
            model,
            banks: (0..num_classes).map(|_| ClassBank::default()).collect(),
            results: (0..num_classes).map(|_| None).collect(),
            current: None,
            next_index: 0,
            mem_pos: None,
        }
    }

    /// The network.
    pub fn model(&self) -> &EfficientTam {
        &self.model
    }

    /// Number of classes.
    pub fn num_classes(&self) -> usize {
        self.banks.len()
    }

    /// Whether class `class` is being tracked (prompted and not reset since).
    pub fn is_tracked(&self, class: usize) -> bool {
        self.banks.get(class).is_some_and(|b| b.first.is_some())
    }

    /// Number of memory entries held (spatial memories plus object pointers, all classes):
    /// bounded by `num_classes * (num_maskmem + max_obj_ptrs)`.
    pub fn memory_entries(&self) -> usize {
        self.banks
            .iter()
            .map(|b| usize::from(b.first.is_some()) * 2 + b.recent.len() + b.ptrs.len())
            .sum()
    }

    /// Propagates every tracked class into `frame` (`H x W x 3` uint8 RGB, any size).
    pub fn track(&mut self, frame: &Tensor) -> Result<FrameOutput, TrackerError> {
        let (height, width) = check_frame(frame)?;
        let _guard = tch::no_grad_guard();
        let model = &self.model;
        let image = model.encode_image(&model.preprocess(frame));
        let index = self.next_index;
        self.next_index += 1;
        self.current = Some(Current {
            index,
            height,
            width,
            image,
        });
        self.propagate();
        Ok(self.output())
    }

    /// Regenerates class `class` on the current (last tracked) frame from `prompt`, overwrites
    /// only that class's memory, then restarts every class's memory bank at the current frame.
    pub fn prompt(
        &mut self,
        class: usize,
        prompt: &TrackerPrompt,
    ) -> Result<FrameOutput, TrackerError> {
        self.check_class(class)?;
        let cur = self.current.as_ref().ok_or(TrackerError::NoFrame)?;
        let (coords, labels) = prompt_points(prompt, cur, self.model.config().image_size)?;
        let _guard = tch::no_grad_guard();
        let model = &self.model;
        let dev = model.device();
        let n = labels.len() as i64;
        let coords = Tensor::from_slice(&coords).view([1, n, 2]).to_device(dev);
        let labels = Tensor::from_slice(&labels).view([1, n]).to_device(dev);
        let cur = self.current.as_ref().expect("checked above");
        let feats = model.condition_on_memory(&cur.image, None);
        let out = model.forward_sam_heads_hr(
            &feats,
            &cur.image.high_res,
            Some((&coords, &labels)),
            None,
            n == 1,
        );
        let mem = model.encode_memory_scored(
            &cur.image.features,
            &out.high_res_masks,
            true,
            &out.object_score,
        );
        self.mem_pos
            .get_or_insert_with(|| mem.pos.flatten(2, -1).permute([0, 2, 1]));
        let index = cur.index;
        let bank = &mut self.banks[class];
        bank.recent.clear();
        bank.ptrs.clear();
        bank.first = Some(Entry {
            frame: index,
            features: mem.features.get(0).to_kind(Kind::BFloat16),
            obj_ptr: out.obj_ptr.get(0),
        });
        self.results[class] = Some(ClassResult {
            low_res: out.low_res_masks.get(0),
            score: out.object_score.double_value(&[0, 0]) as f32,
            iou: out.iou.double_value(&[0]) as f32,
        });
        self.restart_banks(index);
        Ok(self.output())
    }

    /// Removes class `class` (it stays empty until prompted again) and restarts every other
    /// class's memory bank at the current frame.
    pub fn reset(&mut self, class: usize) -> Result<FrameOutput, TrackerError> {
        self.check_class(class)?;
        let index = self.current.as_ref().ok_or(TrackerError::NoFrame)?.index;
        self.banks[class] = ClassBank::default();
        self.results[class] = None;
        self.restart_banks(index);
        Ok(self.output())
    }

    fn check_class(&self, class: usize) -> Result<(), TrackerError> {
        if class >= self.banks.len() {
            return Err(TrackerError::BadClass {
                class,
                num_classes: self.banks.len(),
            });
        }
        Ok(())
    }

    /// Makes the current frame the first attended one: each tracked class keeps only its entry
    /// of frame `index` (and that frame's object pointer).
    fn restart_banks(&mut self, index: u64) {
        for bank in &mut self.banks {
            if bank.first.as_ref().is_some_and(|e| e.frame == index) {
                bank.recent.clear();
                bank.ptrs.clear();
            } else if let Some(pos) = bank.recent.iter().position(|e| e.frame == index) {
                let entry = bank.recent.remove(pos).expect("position found");
                bank.recent.clear();
                bank.ptrs.clear();
                bank.first = Some(entry);
            } else {
                // A tracked class always has an entry of the current frame.
                debug_assert!(bank.first.is_none(), "tracked class without current entry");
            }
        }
    }

    /// One propagation step of all tracked classes on the current frame, batched over classes
    /// whose banks have the same layout (all of them, except transiently).
    fn propagate(&mut self) {
        let model = &self.model;
        let cur = self.current.as_ref().expect("a current frame");
        let index = cur.index;
        let mut groups: Vec<((usize, usize), Vec<usize>)> = Vec::new();
        for (c, bank) in self.banks.iter().enumerate() {
            if bank.first.is_none() {
                continue;
            }
            let key = (bank.recent.len(), bank.ptrs.len());
            match groups.iter_mut().find(|(k, _)| *k == key) {
                Some((_, v)) => v.push(c),
                None => groups.push((key, vec![c])),
            }
        }
        let cfg = model.config();
        let Some(mem_pos) = self.mem_pos.as_ref() else {
            // Nothing was ever prompted: no class is tracked.
            return;
        };
        let mut new_entries = Vec::new();
        for (_, classes) in groups {
            let g = classes.len() as i64;
            let banks: Vec<&ClassBank> = classes.iter().map(|&c| &self.banks[c]).collect();
            // The group's banks have the same layout: stack them into a batch.
            let stack = |of: &dyn Fn(&ClassBank) -> Tensor| {
                Tensor::stack(&banks.iter().map(|b| of(b)).collect::<Vec<_>>(), 0)
            };
            let first = |b: &ClassBank| b.first.as_ref().expect("tracked").features.shallow_clone();
            let first_ptr =
                |b: &ClassBank| b.first.as_ref().expect("tracked").obj_ptr.shallow_clone();
            let first_frame = banks[0].first.as_ref().expect("tracked").frame;
            let recent: Vec<(u64, Tensor)> = (0..banks[0].recent.len())
                .map(|j| {
                    let frame = banks[0].recent[j].frame;
                    (frame, stack(&|b| b.recent[j].features.shallow_clone()))
                })
                .collect();
            let ptrs: Vec<(u64, Tensor)> = (0..banks[0].ptrs.len())
                .map(|j| (banks[0].ptrs[j].0, stack(&|b| b.ptrs[j].1.shallow_clone())))
                .collect();
            let (memory, memory_pos, n_ptr_tokens) = model.memory_tokens(
                index,
                (first_frame, &stack(&first), &stack(&first_ptr)),
                &recent,
                &ptrs,
                mem_pos,
            );
            let image = ImageFeatures {
                features: cur.image.features.expand([g, -1, -1, -1], false),
                pos: cur.image.pos.expand([g, -1, -1, -1], false),
                high_res: cur
                    .image
                    .high_res
                    .iter()
                    .map(|t| t.shallow_clone())
                    .collect(),
            };
            let feats =
                model.condition_on_memory(&image, Some((&memory, &memory_pos, n_ptr_tokens)));
            let out = model.forward_sam_heads_hr(&feats, &image.high_res, None, None, true);
            let enc = model.encode_memory_scored(
                &image.features,
                &out.high_res_masks,
                false,
                &out.object_score,
            );
            let feats_bf16 = enc.features.to_kind(Kind::BFloat16);
            for (i, &c) in classes.iter().enumerate() {
                let i = i as i64;
                new_entries.push((
                    c,
                    Entry {
                        frame: index,
                        features: feats_bf16.get(i),
                        obj_ptr: out.obj_ptr.get(i),
                    },
                    ClassResult {
                        low_res: out.low_res_masks.get(i),
                        score: out.object_score.double_value(&[i, 0]) as f32,
                        iou: out.iou.double_value(&[i]) as f32,
                    },
                ));
            }
        }
        let window = (cfg.num_maskmem - 1).max(0) as usize;
        let ptr_window = (cfg.max_obj_ptrs - 1).max(0) as usize;
        for (c, entry, result) in new_entries {
            let bank = &mut self.banks[c];
            bank.ptrs
                .push_back((entry.frame, entry.obj_ptr.shallow_clone()));
            while bank.ptrs.len() > ptr_window {
                bank.ptrs.pop_front();
            }
            bank.recent.push_back(entry);
            while bank.recent.len() > window {
                bank.recent.pop_front();
            }
            self.results[c] = Some(result);
        }
    }

    fn output(&self) -> FrameOutput {
        let cur = self.current.as_ref().expect("a current frame");
        let dev = self.model.device();
        let side = self.model.config().image_size / 4;
        let mut low = Vec::new();
        let mut scores = Vec::new();
        let mut ious = Vec::new();
        for r in &self.results {
            match r {
                Some(r) => {
                    low.push(r.low_res.shallow_clone());
                    scores.push(r.score);
                    ious.push(r.iou);
                }
                None => {
                    low.push(Tensor::full(
                        [1, side, side],
                        NO_OBJ_SCORE,
                        (Kind::Float, dev),
                    ));
                    scores.push(NO_OBJ_SCORE as f32);
                    ious.push(0.0);
                }
            }
        }
        let mask_logits = if low.is_empty() {
            Tensor::zeros([0, cur.height, cur.width], (Kind::Float, dev))
        } else {
            let _guard = tch::no_grad_guard();
            Tensor::stack(&low, 0)
                .upsample_bilinear2d([cur.height, cur.width], false, None, None)
                .squeeze_dim(1)
        };
        FrameOutput {
            frame_index: cur.index,
            mask_logits,
            present: scores.iter().map(|&s| s > 0.0).collect(),
            object_scores: scores,
            ious,
        }
    }
}

fn check_frame(frame: &Tensor) -> Result<(i64, i64), TrackerError> {
    let shape = frame.size();
    let bad = || TrackerError::BadFrame {
        shape: shape.clone(),
        kind: format!("{:?}", frame.kind()),
    };
    if shape.len() != 3 || frame.kind() != Kind::Uint8 || shape[0] <= 0 || shape[1] <= 0 {
        return Err(bad());
    }
    if shape[2] != 3 {
        return Err(TrackerError::WrongChannels(shape[2]));
    }
    Ok((shape[0], shape[1]))
}

/// A prompt in frame pixels to points in model-input pixels (scaled by `S / W` and `S / H`) and
/// labels (a box becomes its two corners, labels 2 and 3).
fn prompt_points(
    prompt: &TrackerPrompt,
    cur: &Current,
    s: i64,
) -> Result<(Vec<f32>, Vec<i64>), TrackerError> {
    let sx = s as f32 / cur.width as f32;
    let sy = s as f32 / cur.height as f32;
    let finite = |v: f32| {
        if v.is_finite() {
            Ok(v)
        } else {
            Err(TrackerError::NotFinite(v))
        }
    };
    match prompt {
        TrackerPrompt::Points(points) => {
            if points.is_empty() {
                return Err(TrackerError::EmptyPoints);
            }
            let mut coords = Vec::with_capacity(points.len() * 2);
            let mut labels = Vec::with_capacity(points.len());
            for &(x, y, positive) in points {
                coords.push(finite(x)? * sx);
                coords.push(finite(y)? * sy);
                labels.push(if positive {
                    label::POSITIVE
                } else {
                    label::NEGATIVE
                });
            }
            Ok((coords, labels))
        }
        &TrackerPrompt::Box { x0, y0, x1, y1 } => {
            for v in [x0, y0, x1, y1] {
                finite(v)?;
            }
            if x1 < x0 || y1 < y0 {
                return Err(TrackerError::NegativeBox { x0, y0, x1, y1 });
            }
            Ok((
                vec![x0 * sx, y0 * sy, x1 * sx, y1 * sy],
                vec![label::BOX_TOP_LEFT, label::BOX_BOTTOM_RIGHT],
            ))
        }
    }
}
