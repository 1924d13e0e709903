//! The image encoder (`image_encoder`): EfficientTAM's plain ViT trunk of ViTDet (`trunk`:
//! patch embedding, absolute position embedding interpolated from the pretraining grid,
//! windowed and global attention blocks) and ViTDet neck (`neck`: 1x1 and 3x3 convolutions
//! with LayerNorm2d, and the sine position encoding of its output), or SAM 2.1's Hiera trunk
//! with its FPN neck ([`super::hiera`]).

use tch::Tensor;
use tch::nn::{self, Module};

use super::config::TrackerConfig;
use super::hiera::HieraEncoder;
use super::layers::{
    Activation, LayerNorm2d, Mlp, layer_norm, sdpa, window_partition, window_unpartition,
};
use super::position::sine_2d;

/// The image features of one batch of frames.
#[derive(Debug)]
pub struct ImageFeatures {
    /// `B x hidden_dim x h x w` (`vision_features`).
    pub features: Tensor,
    /// `B x hidden_dim x h x w` sine position encoding (`vision_pos_enc`).
    pub pos: Tensor,
    /// SAM 2.1 only (empty for EfficientTAM): the stride-4 and stride-8 FPN levels
    /// (`backbone_fpn[0..2]`), `B x hidden_dim x 4h x 4w` and `B x hidden_dim x 2h x 2w` as
    /// [`ImageEncoder::forward`] returns them; [`super::EfficientTam::encode_image`] projects
    /// them with the mask decoder's `conv_s0` / `conv_s1` (to `hidden_dim / 8` and
    /// `hidden_dim / 4` channels) as the official `forward_image` does.
    pub high_res: Vec<Tensor>,
}

#[derive(Debug)]
struct VitAttention {
    qkv: nn::Linear,
    proj: nn::Linear,
    num_heads: i64,
}

impl VitAttention {
    fn forward(&self, x: &Tensor) -> Tensor {
        let (b, h, w, c) = x.size4().expect("B x H x W x C");
        let qkv = self
            .qkv
            .forward(x)
            .reshape([b, h * w, 3, self.num_heads, -1])
            .permute([2, 0, 3, 1, 4]);
        let (q, k, v) = (qkv.get(0), qkv.get(1), qkv.get(2));
        let x = sdpa(&q, &k, &v)
            .view([b, self.num_heads, h, w, -1])
            .permute([0, 2, 3, 1, 4])
            .reshape([b, h, w, c]);
        self.proj.forward(&x)
    }
}

#[derive(Debug)]
struct Block {
    norm1: nn::LayerNorm,
    attn: VitAttention,
    norm2: nn::LayerNorm,
    mlp: Mlp,
    window_size: i64,
}

impl Block {
    fn forward(&self, x: &Tensor) -> Tensor {
        let shortcut = x;
        let y = self.norm1.forward(x);
        let y = if self.window_size > 0 {
            let (h, w) = (y.size()[1], y.size()[2]);
            let (win, pad) = window_partition(&y, self.window_size);
            window_unpartition(&self.attn.forward(&win), self.window_size, pad, (h, w))
        } else {
            self.attn.forward(&y)
        };
        let x = shortcut + y;
        let m = self.mlp.forward(&self.norm2.forward(&x));
        x + m
    }
}

/// The ViT trunk (`image_encoder.trunk`).
#[derive(Debug)]
pub struct Vit {
    patch_embed: nn::Conv2D,
    pos_embed: Tensor,
    blocks: Vec<Block>,
    last_global: usize,
}

impl Vit {
    /// As `ViT(...)` with the config's widths (`use_abs_pos`, class-token position row, no
    /// relative positions, no layer scale).
    pub fn new(p: &nn::Path<'_>, c: &TrackerConfig) -> Self {
        let patch_embed = nn::conv2d(
            p / "patch_embed" / "proj",
            3,
            c.embed_dim,
            c.patch_size,
            nn::ConvConfig {
                stride: c.patch_size,
                ..Default::default()
            },
        );
        let g = c.pretrain_img_size / c.patch_size;
        let pos_embed = p.zeros("pos_embed", &[1, g * g + 1, c.embed_dim]);
        let bp = p / "blocks";
        let hidden = (c.embed_dim as f64 * c.mlp_ratio) as i64;
        let blocks = (0..c.depth)
            .map(|i| {
                let b = &bp / i;
                Block {
                    norm1: layer_norm(&(&b / "norm1"), c.embed_dim, 1e-6),
                    attn: VitAttention {
                        qkv: nn::linear(
                            &b / "attn" / "qkv",
                            c.embed_dim,
                            3 * c.embed_dim,
                            Default::default(),
                        ),
                        proj: nn::linear(
                            &b / "attn" / "proj",
                            c.embed_dim,
                            c.embed_dim,
                            Default::default(),
                        ),
                        num_heads: c.num_heads,
                    },
                    norm2: layer_norm(&(&b / "norm2"), c.embed_dim, 1e-6),
                    mlp: Mlp::new(
                        &(&b / "mlp"),
                        c.embed_dim,
                        hidden,
                        c.embed_dim,
                        2,
                        Activation::Gelu,
                        false,
                    ),
                    window_size: if c.window_block_indexes.contains(&i) {
                        c.window_size
                    } else {
                        0
                    },
                }
            })
            .collect::<Vec<_>>();
        let last_global = (0..c.depth)
            .filter(|i| !c.window_block_indexes.contains(i))
            .max()
            .expect("at least one global-attention block") as usize;
        Self {
            patch_embed,
            pos_embed,
            blocks,
            last_global,
        }
    }

    /// The absolute position embedding for an `h x w` token grid (`get_abs_pos`: class row
    /// dropped, bicubic interpolation when the grid differs from the pretraining one):
    /// `1 x h x w x C`.
    fn abs_pos(&self, h: i64, w: i64) -> Tensor {
        let p = self.pos_embed.narrow(1, 1, self.pos_embed.size()[1] - 1);
        let n = p.size()[1];
        let side = (n as f64).sqrt().round() as i64;
        let c = p.size()[2];
        let grid = p.reshape([1, side, side, c]);
        if side != h || side != w {
            grid.permute([0, 3, 1, 2])
                .upsample_bicubic2d([h, w], false, None, None)
                .permute([0, 2, 3, 1])
        } else {
            grid
        }
    }

    /// `B x 3 x S x S` normalised images to the output of the last global-attention block,
    /// `B x C x S/16 x S/16`.
    pub fn forward(&self, x: &Tensor) -> Tensor {
        let x = self.patch_embed.forward(x).permute([0, 2, 3, 1]);
        let (h, w) = (x.size()[1], x.size()[2]);
        let mut x = x + self.abs_pos(h, w);
        for blk in &self.blocks[..=self.last_global] {
            x = blk.forward(&x);
        }
        x.permute([0, 3, 1, 2])
    }
}

/// The ViTDet neck (`image_encoder.neck`, one level, `neck_norm: LN`).
#[derive(Debug)]
pub struct VitDetNeck {
    conv_1x1: nn::Conv2D,
    norm_0: LayerNorm2d,
    conv_3x3: nn::Conv2D,
    norm_1: LayerNorm2d,
    d_model: i64,
}

impl VitDetNeck {
    /// `backbone_channels` in, `d_model` out.
    pub fn new(p: &nn::Path<'_>, backbone_channels: i64, d_model: i64) -> Self {
        let p = p / "convs" / 0;
        let nobias = nn::ConvConfig {
            bias: false,
            ..Default::default()
        };
        Self {
            conv_1x1: nn::conv2d(&p / "conv_1x1", backbone_channels, d_model, 1, nobias),
            norm_0: LayerNorm2d::new(&(&p / "norm_0"), d_model, 1e-6),
            conv_3x3: nn::conv2d(
                &p / "conv_3x3",
                d_model,
                d_model,
                3,
                nn::ConvConfig {
                    padding: 1,
                    ..nobias
                },
            ),
            norm_1: LayerNorm2d::new(&(&p / "norm_1"), d_model, 1e-6),
            d_model,
        }
    }

    /// Trunk features to neck features and their position encoding.
    pub fn forward(&self, x: &Tensor) -> ImageFeatures {
        let x = self.norm_0.forward(&self.conv_1x1.forward(x));
        let x = self.norm_1.forward(&self.conv_3x3.forward(&x));
        let (b, _, h, w) = x.size4().expect("B x C x H x W");
        let pos = sine_2d(self.d_model, h, w, x.device()).expand([b, -1, -1, -1], false);
        ImageFeatures {
            features: x,
            pos,
            high_res: Vec::new(),
        }
    }
}

/// EfficientTAM's `image_encoder`: ViT trunk then ViTDet neck.
#[derive(Debug)]
pub struct VitEncoder {
    /// The ViT.
    pub trunk: Vit,
    /// The neck.
    pub neck: VitDetNeck,
}

/// `image_encoder`: the trunk and neck of either family.
#[derive(Debug)]
pub enum ImageEncoder {
    /// EfficientTAM.
    Vit(Box<VitEncoder>),
    /// SAM 2.1.
    Hiera(Box<HieraEncoder>),
}

impl ImageEncoder {
    /// The encoder of config `c` under `p` (`image_encoder`).
    pub fn new(p: &nn::Path<'_>, c: &TrackerConfig) -> Self {
        match &c.hiera {
            Some(h) => Self::Hiera(Box::new(HieraEncoder::new(p, h, c.hidden_dim))),
            None => Self::Vit(Box::new(VitEncoder {
                trunk: Vit::new(&(p / "trunk"), c),
                neck: VitDetNeck::new(&(p / "neck"), c.embed_dim, c.hidden_dim),
            })),
        }
    }

    /// `B x 3 x S x S` normalised images to features (the high-resolution levels raw, see
    /// [`ImageFeatures::high_res`]).
    pub fn forward(&self, x: &Tensor) -> ImageFeatures {
        match self {
            Self::Vit(e) => e.neck.forward(&e.trunk.forward(x)),
            Self::Hiera(e) => {
                let mut levels = e.forward(x);
                let (features, pos) = levels.pop().expect("three levels");
                ImageFeatures {
                    features,
                    pos,
                    high_res: levels.into_iter().map(|(f, _)| f).collect(),
                }
            }
        }
    }
}
