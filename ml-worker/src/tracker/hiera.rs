//! SAM 2.1's image encoder (`image_encoder`): the Hiera trunk (`trunk`: a 7x7 stride-4 patch
//! embedding, a background position embedding interpolated bicubically plus a tiled window
//! embedding, multi-scale blocks with windowed or global attention, 2x2 max-pooled queries at
//! each stage change) and the FPN neck (`neck`: 1x1 lateral convolutions, nearest-neighbour
//! top-down fusion into the two coarsest levels, the sine position encoding of each level),
//! with `scalp = 1` (the stride-32 level is dropped from the outputs).

use tch::nn::{self, Module};
use tch::{Kind, Tensor};

use super::config::HieraConfig;
use super::layers::{Activation, Mlp, layer_norm, sdpa, window_partition, window_unpartition};
use super::position::sine_2d;

/// `MultiScaleAttention`: joint `qkv` projection to the output width, optional 2x2 max
/// pooling of the queries (inside each window), attention, output projection.
#[derive(Debug)]
struct MultiScaleAttention {
    qkv: nn::Linear,
    proj: nn::Linear,
    num_heads: i64,
    q_pool: bool,
}

impl MultiScaleAttention {
    /// `x`: `B x H x W x C`; returns `B x H' x W' x C_out` (H' = H/2 with query pooling).
    fn forward(&self, x: &Tensor) -> Tensor {
        let (b, h, w, _) = x.size4().expect("B x H x W x C");
        let qkv = self
            .qkv
            .forward(x)
            .reshape([b, h * w, 3, self.num_heads, -1]);
        let (mut q, k, v) = (qkv.select(2, 0), qkv.select(2, 1), qkv.select(2, 2));
        let (mut h, mut w) = (h, w);
        if self.q_pool {
            let pooled = max_pool_2x2(&q.reshape([b, h, w, -1]));
            (h, w) = (pooled.size()[1], pooled.size()[2]);
            q = pooled.reshape([b, h * w, self.num_heads, -1]);
        }
        let x = sdpa(&q.transpose(1, 2), &k.transpose(1, 2), &v.transpose(1, 2))
            .transpose(1, 2)
            .reshape([b, h, w, -1]);
        self.proj.forward(&x)
    }
}

/// `nn.MaxPool2d(2, 2, ceil_mode=False)` over the spatial axes of `B x H x W x C`.
fn max_pool_2x2(x: &Tensor) -> Tensor {
    x.permute([0, 3, 1, 2])
        .max_pool2d([2, 2], [2, 2], [0, 0], [1, 1], false)
        .permute([0, 2, 3, 1])
}

/// `MultiScaleBlock`.
#[derive(Debug)]
struct MultiScaleBlock {
    norm1: nn::LayerNorm,
    attn: MultiScaleAttention,
    norm2: nn::LayerNorm,
    mlp: Mlp,
    /// `proj`: the shortcut's width change at a stage change.
    proj: Option<nn::Linear>,
    window_size: i64,
    q_pool: bool,
}

impl MultiScaleBlock {
    fn forward(&self, x: &Tensor) -> Tensor {
        let y = self.norm1.forward(x);
        let shortcut = match &self.proj {
            Some(p) => {
                let s = p.forward(&y);
                if self.q_pool { max_pool_2x2(&s) } else { s }
            }
            None => x.shallow_clone(),
        };
        let ws = self.window_size;
        let out = if ws > 0 {
            let (h, w) = (y.size()[1], y.size()[2]);
            let (win, pad) = window_partition(&y, ws);
            let a = self.attn.forward(&win);
            if self.q_pool {
                // The windows shrank with the queries: unpartition at the pooled size.
                let ws = ws / 2;
                let (h, w) = (shortcut.size()[1], shortcut.size()[2]);
                let pad = (h + (ws - h % ws) % ws, w + (ws - w % ws) % ws);
                window_unpartition(&a, ws, pad, (h, w))
            } else {
                window_unpartition(&a, ws, pad, (h, w))
            }
        } else {
            self.attn.forward(&y)
        };
        let x = shortcut + out;
        let m = self.mlp.forward(&self.norm2.forward(&x));
        x + m
    }
}

/// The Hiera trunk (`image_encoder.trunk`).
#[derive(Debug)]
pub struct Hiera {
    patch_embed: nn::Conv2D,
    pos_embed: Tensor,
    pos_embed_window: Tensor,
    blocks: Vec<MultiScaleBlock>,
    stage_ends: Vec<usize>,
}

impl Hiera {
    /// As `Hiera(...)` with the config's sizes (q_pool 3, q_stride 2x2, dim_mul and head_mul
    /// 2, MLP ratio 4, LayerNorm eps 1e-6, no drop path).
    pub fn new(p: &nn::Path<'_>, c: &HieraConfig) -> Self {
        let patch_embed = nn::conv2d(
            p / "patch_embed" / "proj",
            3,
            c.embed_dim,
            7,
            nn::ConvConfig {
                stride: 4,
                padding: 3,
                ..Default::default()
            },
        );
        let [bh, bw] = c.pos_embed_bkg;
        let pos_embed = p.zeros("pos_embed", &[1, c.embed_dim, bh, bw]);
        let w0 = c.window_spec[0];
        let pos_embed_window = p.zeros("pos_embed_window", &[1, c.embed_dim, w0, w0]);
        let mut ends = Vec::new();
        let mut acc = 0;
        for &n in &c.stages {
            acc += n;
            ends.push((acc - 1) as usize);
        }
        let q_pool_blocks: Vec<usize> = ends[..ends.len() - 1].iter().map(|e| e + 1).collect();
        let bp = p / "blocks";
        let (mut dim, mut heads, mut stage) = (c.embed_dim, c.num_heads, 0usize);
        let mut blocks = Vec::new();
        for i in 0..c.depth() as usize {
            // The window size lags by a block: a stage's first block uses the previous one's.
            let mut window_size = c.window_spec[stage];
            if c.global_att_blocks.contains(&(i as i64)) {
                window_size = 0;
            }
            let mut dim_out = dim;
            if i > 0 && ends.contains(&(i - 1)) {
                dim_out = dim * 2;
                heads *= 2;
                stage += 1;
            }
            let b = &bp / i;
            let q_pool = q_pool_blocks.contains(&i);
            blocks.push(MultiScaleBlock {
                norm1: layer_norm(&(&b / "norm1"), dim, 1e-6),
                attn: MultiScaleAttention {
                    qkv: nn::linear(&b / "attn" / "qkv", dim, 3 * dim_out, Default::default()),
                    proj: nn::linear(&b / "attn" / "proj", dim_out, dim_out, Default::default()),
                    num_heads: heads,
                    q_pool,
                },
                norm2: layer_norm(&(&b / "norm2"), dim_out, 1e-6),
                mlp: Mlp::new(
                    &(&b / "mlp"),
                    dim_out,
                    4 * dim_out,
                    dim_out,
                    2,
                    Activation::Gelu,
                    false,
                ),
                proj: (dim != dim_out)
                    .then(|| nn::linear(&b / "proj", dim, dim_out, Default::default())),
                window_size,
                q_pool,
            });
            dim = dim_out;
        }
        Self {
            patch_embed,
            pos_embed,
            pos_embed_window,
            blocks,
            stage_ends: ends,
        }
    }

    /// `_get_pos_embed`: the background embedding resized to `h x w` (bicubic, no corner
    /// alignment) plus the window embedding tiled over it: `1 x h x w x C`.
    fn pos(&self, h: i64, w: i64) -> Tensor {
        let bg = self.pos_embed.upsample_bicubic2d([h, w], false, None, None);
        let ws = self.pos_embed_window.size()[2];
        let win = self.pos_embed_window.repeat([1, 1, h / ws, w / ws]);
        (bg + win).permute([0, 2, 3, 1])
    }

    /// `B x 3 x S x S` normalised images to the four stage outputs, stride 4 first
    /// (`B x C_i x S/4/2^i x S/4/2^i`).
    pub fn forward(&self, x: &Tensor) -> Vec<Tensor> {
        let x = self.patch_embed.forward(x).permute([0, 2, 3, 1]);
        let (h, w) = (x.size()[1], x.size()[2]);
        let mut x = x + self.pos(h, w);
        let mut outs = Vec::with_capacity(4);
        for (i, blk) in self.blocks.iter().enumerate() {
            x = blk.forward(&x);
            if self.stage_ends.contains(&i) {
                outs.push(x.permute([0, 3, 1, 2]));
            }
        }
        outs
    }
}

/// The FPN neck (`image_encoder.neck`): `convs.{k}.conv` is the lateral 1x1 convolution of
/// backbone level `3 - k` (the coarsest first, as `backbone_channel_list`).
#[derive(Debug)]
pub struct FpnNeck {
    convs: Vec<nn::Conv2D>,
    d_model: i64,
    top_down_levels: Vec<usize>,
}

impl FpnNeck {
    /// Stage channels (stride 4 first) in, `d_model` out; top-down fusion into levels 2 and 3
    /// (`fpn_top_down_levels: [2, 3]`, `fpn_interp_model: nearest`, `fuse_type: sum`).
    pub fn new(p: &nn::Path<'_>, channels: [i64; 4], d_model: i64) -> Self {
        let cp = p / "convs";
        let convs = (0..4)
            .map(|k| {
                nn::conv2d(
                    &cp / k / "conv",
                    channels[3 - k],
                    d_model,
                    1,
                    Default::default(),
                )
            })
            .collect();
        Self {
            convs,
            d_model,
            top_down_levels: vec![2, 3],
        }
    }

    /// Stage outputs (stride 4 first) to the neck's levels and their sine encodings (stride 4
    /// first, all four levels).
    pub fn forward(&self, xs: &[Tensor]) -> Vec<(Tensor, Tensor)> {
        let n = self.convs.len() - 1;
        let mut out: Vec<Option<(Tensor, Tensor)>> = (0..=n).map(|_| None).collect();
        let mut prev: Option<Tensor> = None;
        for i in (0..=n).rev() {
            let lateral = self.convs[n - i].forward(&xs[i]);
            let feat = match (&prev, self.top_down_levels.contains(&i)) {
                (Some(p), true) => {
                    let (h, w) = (p.size()[2], p.size()[3]);
                    let td = p.to_kind(Kind::Float).upsample_nearest2d(
                        [2 * h, 2 * w],
                        Some(2.0),
                        Some(2.0),
                    );
                    lateral + td
                }
                _ => lateral,
            };
            let (b, _, h, w) = feat.size4().expect("B x C x h x w");
            let pos = sine_2d(self.d_model, h, w, feat.device()).expand([b, -1, -1, -1], false);
            prev = Some(feat.shallow_clone());
            out[i] = Some((feat, pos));
        }
        out.into_iter().map(|o| o.expect("every level")).collect()
    }
}

/// SAM 2.1's `image_encoder`: Hiera trunk, FPN neck, `scalp` 1.
#[derive(Debug)]
pub struct HieraEncoder {
    /// The trunk.
    pub trunk: Hiera,
    /// The neck.
    pub neck: FpnNeck,
}

impl HieraEncoder {
    /// The encoder of `c` with neck width `d_model` under `p` (`image_encoder`).
    pub fn new(p: &nn::Path<'_>, c: &HieraConfig, d_model: i64) -> Self {
        Self {
            trunk: Hiera::new(&(p / "trunk"), c),
            neck: FpnNeck::new(&(p / "neck"), c.channels(), d_model),
        }
    }

    /// `B x 3 x S x S` normalised images to the kept levels (strides 4, 8, 16) and their
    /// encodings (`backbone_fpn`, `vision_pos_enc`; the last is `vision_features`).
    pub fn forward(&self, x: &Tensor) -> Vec<(Tensor, Tensor)> {
        let mut levels = self.neck.forward(&self.trunk.forward(x));
        levels.truncate(levels.len() - 1);
        levels
    }
}
