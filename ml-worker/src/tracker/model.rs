//! The SAM2-family network (`SAM2Base` of efficient-track-anything with the EfficientTAM
//! configs, or of sam2 1.1.0 with the SAM 2.1 Hiera configs): its modules under the official
//! state-dict names, and the per-frame steps of the official tracking loop
//! (`_forward_sam_heads`, `_prepare_memory_conditioned_features`, `_encode_new_memory`),
//! batched over objects.

use std::path::Path;

use tch::nn::{self, Module};
use tch::{Device, Kind, Tensor};

use super::checkpoint::{CheckpointError, load_safetensors};
use super::config::TrackerConfig;
use super::image_encoder::{ImageEncoder, ImageFeatures};
use super::layers::{Activation, Mlp};
use super::mask_decoder::MaskDecoder;
use super::memory_attention::MemoryAttention;
use super::memory_encoder::{EncodedMemory, MemoryEncoder};
use super::position::sine_1d;
use super::prompt_encoder::PromptEncoder;

/// Mask logit of "no object here" (`NO_OBJ_SCORE`).
pub const NO_OBJ_SCORE: f64 = -1024.0;

/// ImageNet mean and standard deviation the official loader normalises RGB in `[0, 1]` with.
pub const IMG_MEAN: [f64; 3] = [0.485, 0.456, 0.406];
/// See [`IMG_MEAN`].
pub const IMG_STD: [f64; 3] = [0.229, 0.224, 0.225];

/// Outputs of the SAM heads for a batch of objects.
#[derive(Debug)]
pub struct SamOutput {
    /// All candidate mask logits `B x M x S/4 x S/4` (object-score gated).
    pub low_res_multimasks: Tensor,
    /// Their IoU predictions `B x M`.
    pub ious: Tensor,
    /// The chosen mask logits `B x 1 x S/4 x S/4`.
    pub low_res_masks: Tensor,
    /// The chosen mask logits upsampled to the model input, `B x 1 x S x S`.
    pub high_res_masks: Tensor,
    /// IoU prediction of the chosen mask, `B`.
    pub iou: Tensor,
    /// Object pointers `B x C`.
    pub obj_ptr: Tensor,
    /// Object-score logits `B x 1` (> 0: the object is present).
    pub object_score: Tensor,
}

/// A configuration the network cannot be built with.
#[derive(Debug, thiserror::Error)]
#[error("invalid tracker configuration: {0}")]
pub struct ConfigError(pub String);

/// The SAM2-family network: EfficientTAM or SAM 2.1 (Hiera), as the configuration says
/// ([`TrackerConfig::hiera`]). The name is historical; [`Sam2`] is the same type.
#[derive(Debug)]
pub struct EfficientTam {
    config: TrackerConfig,
    /// `image_encoder`.
    pub image_encoder: ImageEncoder,
    /// `memory_attention`.
    pub memory_attention: MemoryAttention,
    /// `memory_encoder`.
    pub memory_encoder: MemoryEncoder,
    /// `sam_prompt_encoder`.
    pub prompt_encoder: PromptEncoder,
    /// `sam_mask_decoder`.
    pub mask_decoder: MaskDecoder,
    obj_ptr_proj: Mlp,
    /// `mask_downsample`: only used by the official code for mask prompts taken as outputs
    /// (`use_mask_input_as_output_without_sam`), which this tracker does not offer; kept so
    /// that the checkpoint loads key for key.
    _mask_downsample: nn::Conv2D,
    /// `maskmem_tpos_enc`: `num_maskmem x 1 x 1 x mem_dim` temporal encodings.
    pub maskmem_tpos_enc: Tensor,
    /// `no_mem_embed`: `1 x 1 x C`, added to the features of a prompted frame.
    pub no_mem_embed: Tensor,
    /// `no_mem_pos_enc`: unused with `directly_add_no_mem_embed` (kept for the checkpoint).
    _no_mem_pos_enc: Tensor,
    /// `no_obj_ptr`: `1 x C`, the pointer of an absent object.
    pub no_obj_ptr: Tensor,
    /// SAM 2.1: `obj_ptr_tpos_proj`, the projection (`C` to `mem_dim`) of the pointers'
    /// temporal sine encoding (`proj_tpos_enc_in_obj_ptrs`).
    obj_ptr_tpos_proj: Option<nn::Linear>,
    /// SAM 2.1: `no_obj_embed_spatial`, `1 x mem_dim`, added to the memory features of a frame
    /// where the object is absent.
    pub no_obj_embed_spatial: Option<Tensor>,
    device: Device,
}

/// The SAM2-family network under a family-neutral name (EfficientTAM or SAM 2.1).
pub type Sam2 = EfficientTam;

impl EfficientTam {
    /// Builds the network (random weights) in the root of `vs`.
    pub fn new(vs: &nn::VarStore, config: TrackerConfig) -> Result<Self, ConfigError> {
        config.validate().map_err(ConfigError)?;
        let p = vs.root();
        let c = &config;
        let d = c.hidden_dim;
        let sam21 = c.is_sam21();
        let mut mask_decoder = MaskDecoder::with_high_res(&(&p / "sam_mask_decoder"), d, sam21);
        // build_efficienttam_video_predictor's post-processing.
        mask_decoder.dynamic_multimask = Some((0.05, 0.98));
        let init = nn::Init::Randn {
            mean: 0.0,
            stdev: 0.02,
        };
        Ok(Self {
            image_encoder: ImageEncoder::new(&(&p / "image_encoder"), c),
            memory_attention: MemoryAttention::new(&(&p / "memory_attention"), c),
            memory_encoder: MemoryEncoder::new(
                &(&p / "memory_encoder"),
                d,
                c.mem_dim,
                c.fuser_layers,
            ),
            prompt_encoder: PromptEncoder::new(
                &(&p / "sam_prompt_encoder"),
                d,
                c.feat_size(),
                c.image_size,
            ),
            mask_decoder,
            obj_ptr_proj: Mlp::new(&(&p / "obj_ptr_proj"), d, d, d, 3, Activation::Relu, false),
            _mask_downsample: nn::conv2d(
                &p / "mask_downsample",
                1,
                1,
                4,
                nn::ConvConfig {
                    stride: 4,
                    ..Default::default()
                },
            ),
            maskmem_tpos_enc: p.var("maskmem_tpos_enc", &[c.num_maskmem, 1, 1, c.mem_dim], init),
            no_mem_embed: p.var("no_mem_embed", &[1, 1, d], init),
            _no_mem_pos_enc: p.var("no_mem_pos_enc", &[1, 1, d], init),
            no_obj_ptr: p.var("no_obj_ptr", &[1, d], init),
            obj_ptr_tpos_proj: sam21
                .then(|| nn::linear(&p / "obj_ptr_tpos_proj", d, c.mem_dim, Default::default())),
            no_obj_embed_spatial: sam21
                .then(|| p.var("no_obj_embed_spatial", &[1, c.mem_dim], init)),
            device: vs.device(),
            config,
        })
    }

    /// Builds the network on `device` and loads a converted official checkpoint strictly.
    pub fn load(
        path: &Path,
        config: TrackerConfig,
        device: Device,
    ) -> Result<(nn::VarStore, Self), LoadError> {
        let mut vs = nn::VarStore::new(device);
        let model = Self::new(&vs, config)?;
        load_safetensors(&vs, path)?;
        vs.freeze();
        Ok((vs, model))
    }

    /// The configuration.
    pub fn config(&self) -> &TrackerConfig {
        &self.config
    }

    /// The device of the weights.
    pub fn device(&self) -> Device {
        self.device
    }

    /// RGB frames `B x 3 x S x S` with values in `[0, 1]` to normalised model input.
    pub fn normalize(&self, rgb01: &Tensor) -> Tensor {
        let mean = Tensor::from_slice(&IMG_MEAN)
            .to_kind(Kind::Float)
            .to_device(rgb01.device())
            .view([1, 3, 1, 1]);
        let std = Tensor::from_slice(&IMG_STD)
            .to_kind(Kind::Float)
            .to_device(rgb01.device())
            .view([1, 3, 1, 1]);
        (rgb01 - mean) / std
    }

    /// A frame `H x W x 3` uint8 RGB (any size) as model input `1 x 3 x S x S`: scaled to
    /// `[0, 1]`, resized to `S x S` (antialiased bilinear, as the official loader's resize)
    /// where it has another size, normalised. The stream and the trainer both prepare frames
    /// here.
    pub fn preprocess(&self, frame: &Tensor) -> Tensor {
        let s = self.config.image_size;
        let x = frame
            .to_device(self.device)
            .permute([2, 0, 1])
            .unsqueeze(0)
            .to_kind(Kind::Float)
            / 255.0;
        let (h, w) = (x.size()[2], x.size()[3]);
        let x = if h != s || w != s {
            x.internal_upsample_bilinear2d_aa([s, s], false, None, None)
        } else {
            x
        };
        self.normalize(&x)
    }

    /// Image features of normalised frames `B x 3 x S x S` (`forward_image`: for SAM 2.1 the
    /// high-resolution levels projected by the mask decoder's `conv_s0` / `conv_s1`).
    pub fn encode_image(&self, images: &Tensor) -> ImageFeatures {
        let mut f = self.image_encoder.forward(images);
        if let Some(hr) = self.mask_decoder.project_high_res(&f.high_res) {
            f.high_res = hr;
        }
        f
    }

    /// `_forward_sam_heads`: features `B x C x h x w` (memory-conditioned), optional points
    /// (`B x N x 2` in model-input pixels, labels `B x N`), optional mask-logit inputs at the
    /// prompt encoder's mask size (`B x 1 x 4h x 4w`).
    pub fn forward_sam_heads(
        &self,
        features: &Tensor,
        points: Option<(&Tensor, &Tensor)>,
        mask_inputs: Option<&Tensor>,
        multimask: bool,
    ) -> SamOutput {
        self.forward_sam_heads_hr(features, &[], points, mask_inputs, multimask)
    }

    /// As [`EfficientTam::forward_sam_heads`] with the projected high-resolution features of
    /// the frame ([`ImageFeatures::high_res`] from [`EfficientTam::encode_image`], batch `B`
    /// or 1, expanded); SAM 2.1 needs them, EfficientTAM ignores them (pass `&[]`).
    pub fn forward_sam_heads_hr(
        &self,
        features: &Tensor,
        high_res: &[Tensor],
        points: Option<(&Tensor, &Tensor)>,
        mask_inputs: Option<&Tensor>,
        multimask: bool,
    ) -> SamOutput {
        let b = features.size()[0];
        let dev = features.device();
        let (coords, labels) = match points {
            Some((c, l)) => (c.shallow_clone(), l.shallow_clone()),
            None => (
                Tensor::zeros([b, 1, 2], (Kind::Float, dev)),
                Tensor::full([b, 1], -1, (Kind::Int64, dev)),
            ),
        };
        let (sparse, dense) =
            self.prompt_encoder
                .forward(Some((&coords, &labels)), None, mask_inputs);
        let hr: Option<Vec<Tensor>> = self.mask_decoder.uses_high_res().then(|| {
            high_res
                .iter()
                .map(|t| t.expand([b, -1, -1, -1], false))
                .collect()
        });
        let out = self.mask_decoder.forward_hr(
            features,
            &self.prompt_encoder.dense_pe(),
            &sparse,
            &dense,
            multimask,
            hr.as_deref(),
        );
        let is_obj = out.object_score.gt(0.0);
        let masks = out
            .masks
            .where_self(
                &is_obj.view([b, 1, 1, 1]),
                &Tensor::from(NO_OBJ_SCORE as f32).to_device(dev),
            )
            .to_kind(Kind::Float);
        let s = self.config.image_size;
        let (best, token) = if multimask {
            let best = out.iou.argmax(-1, true);
            let token = out
                .tokens
                .gather(
                    1,
                    &best
                        .view([b, 1, 1])
                        .expand([b, 1, out.tokens.size()[2]], false),
                    false,
                )
                .squeeze_dim(1);
            (Some(best), token)
        } else {
            (None, out.tokens.select(1, 0))
        };
        let (low, iou) = match &best {
            Some(best) => {
                let (_, _, h, w) = masks.size4().expect("B x M x h x w");
                (
                    masks.gather(
                        1,
                        &best.view([b, 1, 1, 1]).expand([b, 1, h, w], false),
                        false,
                    ),
                    out.iou.gather(1, best, false).squeeze_dim(1),
                )
            }
            None => (masks.shallow_clone(), out.iou.select(1, 0)),
        };
        let high = low.upsample_bilinear2d([s, s], false, None, None);
        let lambda = is_obj.to_kind(Kind::Float);
        let obj_ptr = self.obj_ptr_proj.forward(&token);
        let obj_ptr = &lambda * obj_ptr + (1.0 - &lambda) * &self.no_obj_ptr;
        SamOutput {
            low_res_multimasks: masks,
            ious: out.iou,
            low_res_masks: low,
            high_res_masks: high,
            iou,
            obj_ptr,
            object_score: out.object_score,
        }
    }

    /// The current features conditioned on the memory bank (`B x C x h x w`): without memory
    /// (a prompted frame), `no_mem_embed` is added (`directly_add_no_mem_embed`); with memory
    /// (`B x M x mem_dim` tokens, their encodings, the number of object-pointer tokens at the
    /// end), the memory attention runs.
    pub fn condition_on_memory(
        &self,
        image: &ImageFeatures,
        memory: Option<(&Tensor, &Tensor, i64)>,
    ) -> Tensor {
        let f = &image.features;
        match memory {
            None => f + self.no_mem_embed.view([1, -1, 1, 1]),
            Some((mem, mem_pos, n_ptr)) => {
                let (b, c, h, w) = f.size4().expect("B x C x h x w");
                let curr = f.flatten(2, -1).permute([0, 2, 1]);
                let pos = image.pos.flatten(2, -1).permute([0, 2, 1]);
                self.memory_attention
                    .forward(&curr, &pos, mem, mem_pos, n_ptr)
                    .permute([0, 2, 1])
                    .reshape([b, c, h, w])
            }
        }
    }

    /// `_encode_new_memory`: raw image features `B x C x h x w` and the chosen high-resolution
    /// mask logits `B x 1 x S x S`; masks from point prompts are binarised
    /// (`binarize_mask_from_pts_for_mem_enc`), others go through a sigmoid; then `x 20 - 10`.
    pub fn encode_memory(
        &self,
        features: &Tensor,
        high_res_masks: &Tensor,
        from_points: bool,
    ) -> EncodedMemory {
        let m = if from_points {
            high_res_masks.gt(0.0).to_kind(Kind::Float)
        } else {
            high_res_masks.sigmoid()
        };
        self.memory_encoder.forward(features, &(m * 20.0 - 10.0))
    }

    /// [`EfficientTam::encode_memory`] then, for SAM 2.1, `no_obj_embed_spatial` added to the
    /// memory features of the objects whose score logit (`B x 1`) is not positive.
    pub fn encode_memory_scored(
        &self,
        features: &Tensor,
        high_res_masks: &Tensor,
        from_points: bool,
        object_score: &Tensor,
    ) -> EncodedMemory {
        let mut mem = self.encode_memory(features, high_res_masks, from_points);
        if let Some(e) = &self.no_obj_embed_spatial {
            let present = object_score.gt(0.0).to_kind(Kind::Float);
            let absent: Tensor = 1.0 - &present;
            let (b, m) = (absent.size()[0], e.size()[1]);
            mem.features = &mem.features + absent.view([b, 1, 1, 1]) * e.view([1, m, 1, 1]);
        }
        mem
    }

    /// Encodings of the pointer tokens of [`EfficientTam::pointer_tokens`], `B x
    /// P*(C/mem_dim) x mem_dim`, for pointers `t_rel` frames before the current one (signed:
    /// `use_signed_tpos_enc_to_obj_ptrs`): SAM 2.1 projects the 1-D sine encoding of
    /// `t_rel / (max_obj_ptrs - 1)` (the official `min(num_frames, max_obj_ptrs) - 1` for a
    /// stream of at least `max_obj_ptrs` frames); EfficientTAM uses zeros.
    pub fn pointer_pos(&self, t_rel: &[i64], b: i64) -> Tensor {
        let c = self.config.hidden_dim;
        let m = self.config.mem_dim;
        let p = t_rel.len() as i64;
        let dev = self.device;
        let pos = match &self.obj_ptr_tpos_proj {
            Some(proj) => {
                let t_diff_max = (self.config.max_obj_ptrs - 1).max(1) as f64;
                let rel: Vec<f32> = t_rel.iter().map(|&t| t as f32).collect();
                let rel = Tensor::from_slice(&rel).to_device(dev) / t_diff_max;
                proj.forward(&sine_1d(&rel, c))
            }
            None => Tensor::zeros([p, m], (Kind::Float, dev)),
        };
        pos.repeat_interleave_self_int(c / m, Some(0), None)
            .unsqueeze(0)
            .expand([b, -1, -1], false)
    }

    /// The memory bank of `B` objects as the memory attention's tokens for frame `index`
    /// (`_prepare_memory_conditioned_features`): the spatial memories (the first-attended
    /// entry `first` = (frame, features `B x mem_dim x h x w`, pointer `B x C`) in the oldest
    /// temporal slot, then `recent` (frame, features), oldest first, each in the slot of its
    /// distance, 1 to `num_maskmem - 1` frames back), then the object pointers (the first
    /// entry's, then `ptrs` (frame, `B x C`), given oldest first, most recent first in the
    /// tokens). `mem_pos`: the memory features' sine encoding as tokens, `1 x hw x mem_dim`.
    /// Memory features of any float kind are attended in f32. Returns the tokens `B x n x
    /// mem_dim`, their encodings and the number of pointer tokens at the end.
    pub fn memory_tokens(
        &self,
        index: u64,
        first: (u64, &Tensor, &Tensor),
        recent: &[(u64, Tensor)],
        ptrs: &[(u64, Tensor)],
        mem_pos: &Tensor,
    ) -> (Tensor, Tensor, i64) {
        let (first_frame, first_features, first_ptr) = first;
        let b = first_features.size()[0];
        let slots = self.config.num_maskmem;
        let tpos = |slot: i64| self.maskmem_tpos_enc.get(slot).view([1, 1, -1]);
        let tokens = |f: &Tensor| f.flatten(2, -1).permute([0, 2, 1]).to_kind(Kind::Float);
        let mut mem = vec![tokens(first_features)];
        let mut pos = vec![mem_pos + tpos(slots - 1)];
        for (frame, features) in recent {
            let t_rel = (index - frame) as i64;
            debug_assert!((1..slots).contains(&t_rel), "memory {t_rel} frames back");
            mem.push(tokens(features));
            pos.push(mem_pos + tpos(t_rel - 1));
        }
        let mut ptr_rel = vec![(index - first_frame) as i64];
        let mut all_ptrs = vec![first_ptr.shallow_clone()];
        for (frame, ptr) in ptrs.iter().rev() {
            ptr_rel.push((index - frame) as i64);
            all_ptrs.push(ptr.shallow_clone());
        }
        let ptr_tokens = self.pointer_tokens(&Tensor::stack(&all_ptrs, 0));
        let n_ptr_tokens = ptr_tokens.size()[1];
        let spatial_pos = Tensor::cat(&pos, 1).expand([b, -1, -1], false);
        let memory = Tensor::cat(&[Tensor::cat(&mem, 1), ptr_tokens], 1);
        let memory_pos = Tensor::cat(&[spatial_pos, self.pointer_pos(&ptr_rel, b)], 1);
        (memory, memory_pos, n_ptr_tokens)
    }

    /// Object pointers `P x B x C` as memory tokens `B x P*(C/mem_dim) x mem_dim` (each pointer
    /// split into `C / mem_dim` tokens, as the official code does when `mem_dim < C`).
    pub fn pointer_tokens(&self, ptrs: &Tensor) -> Tensor {
        let (p, b, c) = ptrs.size3().expect("P x B x C");
        let m = self.config.mem_dim;
        ptrs.reshape([p, b, c / m, m])
            .permute([0, 2, 1, 3])
            .flatten(0, 1)
            .transpose(0, 1)
    }
}

/// A checkpoint that could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum LoadError {
    /// Bad configuration.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// Bad file or keys.
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
}
