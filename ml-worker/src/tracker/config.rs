//! Hyperparameters of a SAM2-family model, as the official hydra configs set them:
//! EfficientTAM (`configs/efficienttam/*.yaml` of efficient-track-anything 1.0) and SAM 2.1
//! (`configs/sam2.1/sam2.1_hiera_*.yaml` of sam2 1.1.0).

use serde::{Deserialize, Serialize};

/// Which attention the memory-attention layers use to cross-attend to the memory bank.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum CrossAttention {
    /// `RoPEAttention`: full attention over every memory token (the `*_512x512`, `ti`, `s` configs).
    Plain,
    /// `EfficientRoPEAttention1`: spatial memory keys and values average-pooled 2x2, the pooled
    /// logits shifted by `2 ln 2` (the `*_1` configs).
    Efficient1,
    /// `EfficientRoPEAttention2`: as `Efficient1`, but the `2 ln 2` is added to the pooled keys
    /// themselves (the `*_2` configs).
    Efficient2,
}

/// The Hiera trunk of a SAM 2.1 image encoder (`image_encoder.trunk`, `sam2.modeling.backbones
/// .hieradet.Hiera`) with its FPN neck (`FpnNeck`: 1x1 lateral convolutions to `hidden_dim`,
/// nearest-neighbour top-down fusion into levels 2 and 3, `scalp` 1: the stride-32 level is
/// dropped from the outputs).
///
/// Stage `i` (0..4) works at stride `4 * 2^i` with width `embed_dim * 2^i` and
/// `num_heads * 2^i` heads; the first block of stages 1..3 pools its queries 2x2 (max pool).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HieraConfig {
    /// Width of stage 0 (96 for T and S, 112 for B+, 144 for L).
    pub embed_dim: i64,
    /// Heads of stage 0 (1 for T and S, 2 for B+ and L).
    pub num_heads: i64,
    /// Blocks per stage (4 stages).
    pub stages: Vec<i64>,
    /// Blocks (global index) with global attention; the others attend within windows.
    pub global_att_blocks: Vec<i64>,
    /// Window side per stage, tokens (`window_spec`); a stage's first block uses the previous
    /// stage's window, as the official code builds it.
    pub window_spec: Vec<i64>,
    /// Side of the background position embedding, tokens (`window_pos_embed_bkg_spatial_size`),
    /// bicubically interpolated to the stride-4 grid.
    pub pos_embed_bkg: [i64; 2],
}

impl HieraConfig {
    /// Total number of blocks.
    pub fn depth(&self) -> i64 {
        self.stages.iter().sum()
    }

    /// Channels of the four stage outputs, stride 4 first.
    pub fn channels(&self) -> [i64; 4] {
        [0, 1, 2, 3].map(|i| self.embed_dim << i)
    }
}

/// Everything that shapes a SAM2-family network (EfficientTAM or SAM 2.1) and its tracking
/// loop.
///
/// Invariants (checked by [`TrackerConfig::validate`]): `image_size` is a multiple of
/// `patch_size` (16: the mask decoder upsamples x4 and the memory encoder downsamples x16;
/// a multiple of 32 with a Hiera trunk, whose top-down fusion doubles the stride-32 level);
/// `hidden_dim` is divisible by 8 (decoder heads) and by `mem_dim`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrackerConfig {
    /// Side of the square model input, pixels (512 or 1024 for the official models).
    pub image_size: i64,
    /// ViT patch size, pixels (the backbone stride; 16).
    pub patch_size: i64,
    /// ViT width (192 for Ti, 384 for S).
    pub embed_dim: i64,
    /// ViT depth (12).
    pub depth: i64,
    /// ViT heads (3 for Ti, 6 for S).
    pub num_heads: i64,
    /// ViT MLP ratio (4).
    pub mlp_ratio: f64,
    /// Window side of the windowed ViT blocks, tokens (14).
    pub window_size: i64,
    /// Which ViT blocks use windowed attention (the others attend globally).
    pub window_block_indexes: Vec<i64>,
    /// Side of the pretraining image (224): the absolute position embedding has
    /// `(pretrain_img_size / patch_size)^2 + 1` rows (one for the class token).
    pub pretrain_img_size: i64,
    /// Model width of the neck, prompt encoder, mask decoder and memory attention (256).
    pub hidden_dim: i64,
    /// Width of the memory features (64).
    pub mem_dim: i64,
    /// Memory-attention layers (4).
    pub mem_attention_layers: i64,
    /// Feed-forward width of the memory-attention layers (2048).
    pub mem_attention_ffn: i64,
    /// Cross-attention variant of the memory attention.
    pub cross_attention: CrossAttention,
    /// ConvNeXt blocks of the memory encoder's fuser (2).
    pub fuser_layers: i64,
    /// Temporal memories attended: the prompt frame plus `num_maskmem - 1` recent frames (7).
    pub num_maskmem: i64,
    /// Object pointers attended: the prompt frame's plus `max_obj_ptrs - 1` recent ones (16).
    pub max_obj_ptrs: i64,
    /// `Some`: a SAM 2.1 model, whose image encoder is this Hiera trunk with an FPN neck (the
    /// ViT fields above, `embed_dim` to `pretrain_img_size`, are then unused) and which
    /// uses the SAM 2.1 options: high-resolution features in the mask decoder
    /// (`use_high_res_features_in_sam`), `no_obj_embed_spatial`, and temporal encodings of
    /// the object pointers (`add_tpos_enc_to_obj_ptrs`, `proj_tpos_enc_in_obj_ptrs`,
    /// `use_signed_tpos_enc_to_obj_ptrs`). `None`: EfficientTAM (ViT trunk, none of those).
    #[serde(default)]
    pub hiera: Option<HieraConfig>,
}

impl TrackerConfig {
    /// `efficienttam_ti_512x512.yaml`: ViT-Ti at 512x512 (the paper's tracker).
    pub fn efficienttam_ti_512() -> Self {
        Self {
            image_size: 512,
            patch_size: 16,
            embed_dim: 192,
            depth: 12,
            num_heads: 3,
            mlp_ratio: 4.0,
            window_size: 14,
            window_block_indexes: vec![0, 1, 3, 4, 6, 7, 9, 10],
            pretrain_img_size: 224,
            hidden_dim: 256,
            mem_dim: 64,
            mem_attention_layers: 4,
            mem_attention_ffn: 2048,
            cross_attention: CrossAttention::Plain,
            fuser_layers: 2,
            num_maskmem: 7,
            max_obj_ptrs: 16,
            hiera: None,
        }
    }

    /// `efficienttam_s_512x512.yaml`: ViT-S at 512x512.
    pub fn efficienttam_s_512() -> Self {
        Self {
            embed_dim: 384,
            num_heads: 6,
            ..Self::efficienttam_ti_512()
        }
    }

    /// `efficienttam_ti.yaml`: ViT-Ti at 1024x1024.
    pub fn efficienttam_ti() -> Self {
        Self {
            image_size: 1024,
            ..Self::efficienttam_ti_512()
        }
    }

    /// `efficienttam_s.yaml`: ViT-S at 1024x1024.
    pub fn efficienttam_s() -> Self {
        Self {
            image_size: 1024,
            ..Self::efficienttam_s_512()
        }
    }

    /// A configuration by its official name (`efficienttam_ti_512x512`, `efficienttam_s_512x512`,
    /// `efficienttam_ti`, `efficienttam_s`, each optionally with the `_1`/`_2` suffix of the
    /// efficient cross-attention variants; `sam2.1_hiera_t`, `sam2.1_hiera_s`,
    /// `sam2.1_hiera_b+`, `sam2.1_hiera_l`), `efficienttam_sim_256` and `efficienttam_sim_512`
    /// (the configurations trained on simulated video on the CI machine's kind) or `tiny`
    /// (tests and benchmarks only).
    pub fn by_name(name: &str) -> Option<Self> {
        match name {
            "sam2.1_hiera_t" => return Some(Self::sam21_hiera_t()),
            "sam2.1_hiera_s" => return Some(Self::sam21_hiera_s()),
            "sam2.1_hiera_b+" => return Some(Self::sam21_hiera_b_plus()),
            "sam2.1_hiera_l" => return Some(Self::sam21_hiera_l()),
            _ => {}
        }
        let (base, cross) = match name.strip_suffix("_1") {
            Some(b) => (b, CrossAttention::Efficient1),
            None => match name.strip_suffix("_2") {
                Some(b) => (b, CrossAttention::Efficient2),
                None => (name, CrossAttention::Plain),
            },
        };
        let config = match base {
            "efficienttam_ti_512x512" => Self::efficienttam_ti_512(),
            "efficienttam_s_512x512" => Self::efficienttam_s_512(),
            "efficienttam_ti" => Self::efficienttam_ti(),
            "efficienttam_s" => Self::efficienttam_s(),
            "efficienttam_sim_256" => Self::efficienttam_sim_256(),
            "efficienttam_sim_512" => Self::efficienttam_sim_512(),
            "tiny" => Self::tiny(),
            _ => return None,
        };
        Some(Self {
            cross_attention: cross,
            ..config
        })
    }

    /// The EfficientTAM architecture sized to be trained and run on two CPU cores: 256x256
    /// input (16x16 tokens, masks at 64x64 before upsampling, finer than the policy's 64x48
    /// mask), ViT-Ti width 192 with 6 blocks (4 windowed with window 8, 2 global), the
    /// official width 256 and memory width 64, 2 memory-attention layers with a 1024-wide
    /// feed-forward, the official memory bank (7 memories, 16 pointers). Not a released
    /// model: trained by `vca-ml-eval train-tracker`.
    pub fn efficienttam_sim_256() -> Self {
        Self {
            image_size: 256,
            depth: 6,
            window_size: 8,
            window_block_indexes: vec![0, 1, 3, 4],
            mem_attention_layers: 2,
            mem_attention_ffn: 1024,
            ..Self::efficienttam_ti_512()
        }
    }

    /// [`TrackerConfig::efficienttam_sim_256`] at 512x512 input: 32x32 tokens of 16 pixels,
    /// so that a block of about 10x8 pixels in a 256x192 head frame (upsampled 2x) spans more
    /// than one token instead of a fraction of one. Not a released model.
    pub fn efficienttam_sim_512() -> Self {
        Self {
            image_size: 512,
            ..Self::efficienttam_sim_256()
        }
    }

    /// A small random-weight configuration for tests and the flat-cost benchmark: 128x128 input
    /// (8x8 tokens), ViT width 48 with 3 blocks (2 windowed with window 4), width 64, memory
    /// width 32, 2 memory-attention layers. Not a released model.
    pub fn tiny() -> Self {
        Self {
            image_size: 128,
            patch_size: 16,
            embed_dim: 48,
            depth: 3,
            num_heads: 2,
            mlp_ratio: 4.0,
            window_size: 4,
            window_block_indexes: vec![0, 1],
            pretrain_img_size: 64,
            hidden_dim: 64,
            mem_dim: 32,
            mem_attention_layers: 2,
            mem_attention_ffn: 128,
            cross_attention: CrossAttention::Plain,
            fuser_layers: 2,
            num_maskmem: 7,
            max_obj_ptrs: 16,
            hiera: None,
        }
    }

    /// `sam2.1_hiera_t.yaml`: SAM 2.1 Hiera-T at 1024x1024.
    pub fn sam21_hiera_t() -> Self {
        Self::sam21(HieraConfig {
            embed_dim: 96,
            num_heads: 1,
            stages: vec![1, 2, 7, 2],
            global_att_blocks: vec![5, 7, 9],
            window_spec: vec![8, 4, 14, 7],
            pos_embed_bkg: [7, 7],
        })
    }

    /// `sam2.1_hiera_s.yaml`: SAM 2.1 Hiera-S at 1024x1024.
    pub fn sam21_hiera_s() -> Self {
        Self::sam21(HieraConfig {
            stages: vec![1, 2, 11, 2],
            global_att_blocks: vec![7, 10, 13],
            ..Self::sam21_hiera_t().hiera.expect("hiera")
        })
    }

    /// `sam2.1_hiera_b+.yaml`: SAM 2.1 Hiera-B+ at 1024x1024 (the Hiera defaults).
    pub fn sam21_hiera_b_plus() -> Self {
        Self::sam21(HieraConfig {
            embed_dim: 112,
            num_heads: 2,
            stages: vec![2, 3, 16, 3],
            global_att_blocks: vec![12, 16, 20],
            window_spec: vec![8, 4, 14, 7],
            pos_embed_bkg: [14, 14],
        })
    }

    /// `sam2.1_hiera_l.yaml`: SAM 2.1 Hiera-L at 1024x1024.
    pub fn sam21_hiera_l() -> Self {
        Self::sam21(HieraConfig {
            embed_dim: 144,
            num_heads: 2,
            stages: vec![2, 6, 36, 4],
            global_att_blocks: vec![23, 33, 43],
            window_spec: vec![8, 4, 16, 8],
            pos_embed_bkg: [7, 7],
        })
    }

    /// The parts every SAM 2.1 config shares (1024x1024, width 256, memory width 64, 4
    /// memory-attention layers with plain RoPE cross-attention, 7 memories, 16 pointers).
    fn sam21(hiera: HieraConfig) -> Self {
        Self {
            image_size: 1024,
            hiera: Some(hiera),
            ..Self::efficienttam_ti_512()
        }
    }

    /// The same network at another input side `image_size` (pixels); the official models
    /// accept it through `++model.image_size` (the parity tests run Hiera-T at 256).
    pub fn with_image_size(self, image_size: i64) -> Self {
        Self { image_size, ..self }
    }

    /// Whether this is a SAM 2.1 (Hiera) model.
    pub fn is_sam21(&self) -> bool {
        self.hiera.is_some()
    }

    /// Side of the backbone feature map, tokens (`image_size / patch_size`).
    pub fn feat_size(&self) -> i64 {
        self.image_size / self.patch_size
    }

    /// Checks the invariants listed on the type.
    pub fn validate(&self) -> Result<(), String> {
        if self.patch_size != 16 || self.image_size % 16 != 0 || self.image_size <= 0 {
            return Err(format!(
                "image_size {} must be a positive multiple of patch_size 16 (got patch_size {})",
                self.image_size, self.patch_size
            ));
        }
        if self.hidden_dim % 8 != 0 || self.mem_dim <= 0 || self.hidden_dim % self.mem_dim != 0 {
            return Err(format!(
                "hidden_dim {} must be divisible by 8 and by mem_dim {}",
                self.hidden_dim, self.mem_dim
            ));
        }
        if let Some(h) = &self.hiera {
            if self.image_size % 32 != 0 {
                return Err(format!(
                    "a Hiera trunk needs image_size a multiple of 32 (got {})",
                    self.image_size
                ));
            }
            if h.stages.len() != 4 || h.window_spec.len() != 4 || h.stages.iter().any(|&n| n < 1) {
                return Err(
                    "a Hiera trunk has 4 stages of at least one block each, with 4 window sizes"
                        .into(),
                );
            }
            if (self.image_size / 4) % h.window_spec[0] != 0 {
                return Err(format!(
                    "the window position embedding tiles the stride-4 grid: image_size / 4 = {} must be a multiple of window_spec[0] = {}",
                    self.image_size / 4,
                    h.window_spec[0]
                ));
            }
            let ends: Vec<i64> = h
                .stages
                .iter()
                .scan(0, |a, &n| {
                    *a += n;
                    Some(*a)
                })
                .collect();
            for &b in &ends[..3] {
                // The first block of stages 1..3 pools queries inside its windows.
                let stage = ends
                    .iter()
                    .position(|&e| e > b - 1)
                    .expect("block in a stage");
                if !h.global_att_blocks.contains(&b) && h.window_spec[stage] % 2 != 0 {
                    return Err(format!(
                        "block {b} pools its queries 2x2 inside windows of side {}: the side must be even",
                        h.window_spec[stage]
                    ));
                }
            }
            if self.hidden_dim % 8 != 0 {
                return Err("hidden_dim must be divisible by 8".into());
            }
        } else if self.embed_dim % self.num_heads != 0 {
            return Err(format!(
                "embed_dim {} not divisible by num_heads {}",
                self.embed_dim, self.num_heads
            ));
        }
        if self.num_maskmem < 1 || self.max_obj_ptrs < 1 {
            return Err("num_maskmem and max_obj_ptrs must be at least 1".into());
        }
        if self.cross_attention != CrossAttention::Plain && self.feat_size() % 2 != 0 {
            return Err(
                "the efficient cross-attention pools 2x2: the feature side must be even".into(),
            );
        }
        Ok(())
    }
}
