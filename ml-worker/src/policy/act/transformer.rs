//! ACT's transformer, as LeRobot's `ACTEncoder`, `ACTEncoderLayer`, `ACTDecoder` and
//! `ACTDecoderLayer` compute it, plus the positional embeddings
//! (`ACTSinusoidalPositionEmbedding2d`, `create_sinusoidal_pos_embedding`).
//!
//! **Dropout** (`ActConfig::dropout`, p) where LeRobot's modules have it, in training only (the
//! `*_t` methods with `train`; the others are eval mode, where dropout is the identity): on the
//! attention weights of every `nn.MultiheadAttention(dropout=p)` (after the softmax), on each
//! residual branch before it is added (`dropout1`, `dropout2`, `dropout3`), and between the
//! feed-forward's activation and `linear2` (`dropout`).
//!
//! Layout: LeRobot works sequence-first, (S, B, D); this module works batch-first, (B, S, D),
//! which is what libtorch's fused `scaled_dot_product_attention` wants. Positional embeddings
//! are (1, S, D) or (B, S, D) and are added to queries and keys, never to values. Variable names
//! are PyTorch's (`self_attn.in_proj_weight`, `self_attn.out_proj.weight`, `linear1`, `norm1`,
//! `multihead_attn`, ...).

use std::f64::consts::PI;

use tch::nn::{self, Module};
use tch::{Device, Kind, Tensor};

use super::config::{ActConfig, Activation};

/// `nn.MultiheadAttention(dim, heads, dropout)`: `in_proj_weight` (3D, D), `in_proj_bias`
/// (3D), `out_proj` (D -> D); attention through libtorch's `scaled_dot_product_attention`
/// (scale 1/sqrt(D/heads), as PyTorch's; its `dropout_p` drops attention weights after the
/// softmax, as `nn.MultiheadAttention` does in training).
#[derive(Debug)]
pub struct MultiheadAttention {
    in_proj_weight: Tensor,
    in_proj_bias: Tensor,
    out_proj: nn::Linear,
    heads: i64,
    /// Dropout probability of the attention weights in training.
    dropout: f64,
}

impl MultiheadAttention {
    /// Parameters under `p` (e.g. `model.encoder.layers.0.self_attn`), no dropout.
    pub fn new(p: &nn::Path<'_>, dim: i64, heads: i64) -> Self {
        Self::with_dropout(p, dim, heads, 0.0)
    }

    /// [`MultiheadAttention::new`] with `dropout` on the attention weights in training.
    pub fn with_dropout(p: &nn::Path<'_>, dim: i64, heads: i64, dropout: f64) -> Self {
        MultiheadAttention {
            in_proj_weight: p.var(
                "in_proj_weight",
                &[3 * dim, dim],
                nn::init::DEFAULT_KAIMING_UNIFORM,
            ),
            in_proj_bias: p.zeros("in_proj_bias", &[3 * dim]),
            out_proj: nn::linear(p / "out_proj", dim, dim, Default::default()),
            heads,
            dropout,
        }
    }

    /// (B, L, D) -> (B, H, L, D/H).
    fn split_heads(&self, x: &Tensor) -> Tensor {
        let (b, l, d) = x.size3().expect("(B, L, D)");
        x.view([b, l, self.heads, d / self.heads]).transpose(1, 2)
    }

    /// Attention of `query` (B, L, D) over `key` (B, S, D) with values `value` (B, S, D);
    /// returns (B, L, D). When `query` and `key` are the same tensor (self-attention) their
    /// projections are one matrix product.
    pub fn forward(&self, query: &Tensor, key: &Tensor, value: &Tensor) -> Tensor {
        self.forward_masked(query, key, value, None)
    }

    /// [`MultiheadAttention::forward`] with `key_padding_mask` (B, S), `true` where a key is
    /// padding and must not be attended to (PyTorch's `key_padding_mask`).
    pub fn forward_masked(
        &self,
        query: &Tensor,
        key: &Tensor,
        value: &Tensor,
        key_padding_mask: Option<&Tensor>,
    ) -> Tensor {
        self.forward_t(query, key, value, key_padding_mask, false)
    }

    /// [`MultiheadAttention::forward_masked`] in training (`train`: attention dropout) or not.
    pub fn forward_t(
        &self,
        query: &Tensor,
        key: &Tensor,
        value: &Tensor,
        key_padding_mask: Option<&Tensor>,
        train: bool,
    ) -> Tensor {
        let attend = key_padding_mask.map(|pad| {
            let (b, s) = pad.size2().expect("(B, S) key padding mask");
            pad.logical_not().view([b, 1, 1, s])
        });
        let d = self.in_proj_weight.size()[1];
        let w = self.in_proj_weight.split(d, 0);
        let b = self.in_proj_bias.split(d, 0);
        let (q, k) = if std::ptr::eq(query, key) {
            let wqk = self.in_proj_weight.narrow(0, 0, 2 * d);
            let bqk = self.in_proj_bias.narrow(0, 0, 2 * d);
            let qk = query.linear(&wqk, Some(&bqk)).chunk(2, -1);
            (qk[0].shallow_clone(), qk[1].shallow_clone())
        } else {
            (
                query.linear(&w[0], Some(&b[0])),
                key.linear(&w[1], Some(&b[1])),
            )
        };
        let v = value.linear(&w[2], Some(&b[2]));
        let o = Tensor::scaled_dot_product_attention::<&Tensor>(
            &self.split_heads(&q),
            &self.split_heads(&k),
            &self.split_heads(&v),
            attend.as_ref(),
            if train { self.dropout } else { 0.0 },
            false,
            None,
            false,
        );
        let (bs, _, l, _) = o.size4().expect("(B, H, L, D/H)");
        self.out_proj
            .forward(&o.transpose(1, 2).reshape([bs, l, d]))
    }
}

/// The feed-forward block `linear2(dropout(activation(linear1(x))))`.
#[derive(Debug)]
struct FeedForward {
    linear1: nn::Linear,
    linear2: nn::Linear,
    activation: Activation,
    dropout: f64,
}

impl FeedForward {
    fn new(p: &nn::Path<'_>, c: &ActConfig) -> Self {
        FeedForward {
            linear1: nn::linear(
                p / "linear1",
                c.dim_model,
                c.dim_feedforward,
                Default::default(),
            ),
            linear2: nn::linear(
                p / "linear2",
                c.dim_feedforward,
                c.dim_model,
                Default::default(),
            ),
            activation: c.feedforward_activation,
            dropout: c.dropout,
        }
    }

    /// (B, S, D) -> (B, S, D).
    fn forward_t(&self, x: &Tensor, train: bool) -> Tensor {
        let h = self.linear1.forward(x);
        let h = match self.activation {
            Activation::Relu => h.relu(),
            Activation::Gelu => h.gelu("none"),
        };
        self.linear2.forward(&h.dropout(self.dropout, train))
    }
}

fn layer_norm(p: nn::Path<'_>, dim: i64) -> nn::LayerNorm {
    nn::layer_norm(p, vec![dim], Default::default())
}

/// `nn.MultiheadAttention` of layer config `c` under `p`.
fn attention(p: nn::Path<'_>, c: &ActConfig) -> MultiheadAttention {
    MultiheadAttention::with_dropout(&p, c.dim_model, c.n_heads, c.dropout)
}

fn add_pos(x: &Tensor, pos: Option<&Tensor>) -> Tensor {
    match pos {
        Some(pos) => x + pos,
        None => x.shallow_clone(),
    }
}

/// LeRobot's `ACTEncoderLayer`: self-attention and feed-forward, pre- or post-norm.
#[derive(Debug)]
pub struct EncoderLayer {
    self_attn: MultiheadAttention,
    ff: FeedForward,
    norm1: nn::LayerNorm,
    norm2: nn::LayerNorm,
    pre_norm: bool,
    /// `dropout1` and `dropout2`'s probability (training only).
    dropout: f64,
}

impl EncoderLayer {
    /// Parameters under `p` (e.g. `model.encoder.layers.0`).
    pub fn new(p: &nn::Path<'_>, c: &ActConfig) -> Self {
        EncoderLayer {
            self_attn: attention(p / "self_attn", c),
            ff: FeedForward::new(p, c),
            norm1: layer_norm(p / "norm1", c.dim_model),
            norm2: layer_norm(p / "norm2", c.dim_model),
            pre_norm: c.pre_norm,
            dropout: c.dropout,
        }
    }

    /// `x` (B, S, D), `pos` (1 or B, S, D) -> (B, S, D).
    pub fn forward(&self, x: &Tensor, pos: Option<&Tensor>) -> Tensor {
        self.forward_masked(x, pos, None)
    }

    /// [`EncoderLayer::forward`] with a (B, S) key padding mask (`true` = padding).
    pub fn forward_masked(
        &self,
        x: &Tensor,
        pos: Option<&Tensor>,
        key_padding_mask: Option<&Tensor>,
    ) -> Tensor {
        self.forward_t(x, pos, key_padding_mask, false)
    }

    /// [`EncoderLayer::forward_masked`] in training (`train`: dropout) or not.
    pub fn forward_t(
        &self,
        x: &Tensor,
        pos: Option<&Tensor>,
        key_padding_mask: Option<&Tensor>,
        train: bool,
    ) -> Tensor {
        let p = self.dropout;
        let skip = x;
        let normed;
        let x_in = if self.pre_norm {
            normed = self.norm1.forward(x);
            &normed
        } else {
            x
        };
        let qk = add_pos(x_in, pos);
        let x = skip
            + self
                .self_attn
                .forward_t(&qk, &qk, x_in, key_padding_mask, train)
                .dropout(p, train);
        let (skip, h) = if self.pre_norm {
            let h = self.norm2.forward(&x);
            (x, h)
        } else {
            let x = self.norm1.forward(&x);
            (x.shallow_clone(), x)
        };
        let x = skip + self.ff.forward_t(&h, train).dropout(p, train);
        if self.pre_norm {
            x
        } else {
            self.norm2.forward(&x)
        }
    }
}

/// LeRobot's `ACTEncoder` (also the CVAE encoder): layers, then a final LayerNorm `norm` only
/// with `pre_norm` (an `nn.Identity` otherwise, which has no parameters).
#[derive(Debug)]
pub struct Encoder {
    layers: Vec<EncoderLayer>,
    norm: Option<nn::LayerNorm>,
}

impl Encoder {
    /// `n_layers` layers under `p / "layers" / i`.
    pub fn new(p: &nn::Path<'_>, c: &ActConfig, n_layers: usize) -> Self {
        let lp = p / "layers";
        Encoder {
            layers: (0..n_layers)
                .map(|i| EncoderLayer::new(&(&lp / i.to_string()), c))
                .collect(),
            norm: c.pre_norm.then(|| layer_norm(p / "norm", c.dim_model)),
        }
    }

    /// `x` (B, S, D), `pos` (1 or B, S, D) -> (B, S, D).
    pub fn forward(&self, x: &Tensor, pos: Option<&Tensor>) -> Tensor {
        self.forward_masked(x, pos, None)
    }

    /// [`Encoder::forward`] with a (B, S) key padding mask (`true` = padding), as LeRobot's
    /// CVAE encoder uses for padded action chunks.
    pub fn forward_masked(
        &self,
        x: &Tensor,
        pos: Option<&Tensor>,
        key_padding_mask: Option<&Tensor>,
    ) -> Tensor {
        self.forward_t(x, pos, key_padding_mask, false)
    }

    /// [`Encoder::forward_masked`] in training (`train`: dropout) or not.
    pub fn forward_t(
        &self,
        x: &Tensor,
        pos: Option<&Tensor>,
        key_padding_mask: Option<&Tensor>,
        train: bool,
    ) -> Tensor {
        let x = self.layers.iter().fold(x.shallow_clone(), |x, l| {
            l.forward_t(&x, pos, key_padding_mask, train)
        });
        match &self.norm {
            Some(n) => n.forward(&x),
            None => x,
        }
    }
}

/// LeRobot's `ACTDecoderLayer`: self-attention over the queries, cross-attention over the
/// encoder output, feed-forward; pre- or post-norm.
#[derive(Debug)]
pub struct DecoderLayer {
    self_attn: MultiheadAttention,
    multihead_attn: MultiheadAttention,
    ff: FeedForward,
    norm1: nn::LayerNorm,
    norm2: nn::LayerNorm,
    norm3: nn::LayerNorm,
    pre_norm: bool,
    /// `dropout1`, `dropout2` and `dropout3`'s probability (training only).
    dropout: f64,
}

impl DecoderLayer {
    /// Parameters under `p` (e.g. `model.decoder.layers.0`).
    pub fn new(p: &nn::Path<'_>, c: &ActConfig) -> Self {
        DecoderLayer {
            self_attn: attention(p / "self_attn", c),
            multihead_attn: attention(p / "multihead_attn", c),
            ff: FeedForward::new(p, c),
            norm1: layer_norm(p / "norm1", c.dim_model),
            norm2: layer_norm(p / "norm2", c.dim_model),
            norm3: layer_norm(p / "norm3", c.dim_model),
            pre_norm: c.pre_norm,
            dropout: c.dropout,
        }
    }

    /// `x` (B, L, D) queries, `memory` (B, S, D) encoder output, `pos` (1 or B, L, D) and
    /// `memory_pos` (1 or B, S, D) -> (B, L, D).
    pub fn forward(
        &self,
        x: &Tensor,
        memory: &Tensor,
        pos: Option<&Tensor>,
        memory_pos: Option<&Tensor>,
    ) -> Tensor {
        self.forward_t(x, memory, pos, memory_pos, false)
    }

    /// [`DecoderLayer::forward`] in training (`train`: dropout) or not.
    pub fn forward_t(
        &self,
        x: &Tensor,
        memory: &Tensor,
        pos: Option<&Tensor>,
        memory_pos: Option<&Tensor>,
        train: bool,
    ) -> Tensor {
        let p = self.dropout;
        // Self-attention.
        let h = if self.pre_norm {
            self.norm1.forward(x)
        } else {
            x.shallow_clone()
        };
        let qk = add_pos(&h, pos);
        let x = x + self
            .self_attn
            .forward_t(&qk, &qk, &h, None, train)
            .dropout(p, train);
        // Cross-attention.
        let (skip, h) = if self.pre_norm {
            let h = self.norm2.forward(&x);
            (x, h)
        } else {
            let x = self.norm1.forward(&x);
            (x.shallow_clone(), x)
        };
        let x = skip
            + self
                .multihead_attn
                .forward_t(
                    &add_pos(&h, pos),
                    &add_pos(memory, memory_pos),
                    memory,
                    None,
                    train,
                )
                .dropout(p, train);
        // Feed-forward.
        let (skip, h) = if self.pre_norm {
            let h = self.norm3.forward(&x);
            (x, h)
        } else {
            let x = self.norm2.forward(&x);
            (x.shallow_clone(), x)
        };
        let x = skip + self.ff.forward_t(&h, train).dropout(p, train);
        if self.pre_norm {
            x
        } else {
            self.norm3.forward(&x)
        }
    }
}

/// LeRobot's `ACTDecoder`: layers, then a final LayerNorm `norm` (always).
#[derive(Debug)]
pub struct Decoder {
    layers: Vec<DecoderLayer>,
    norm: nn::LayerNorm,
}

impl Decoder {
    /// `n_decoder_layers` layers under `p / "layers" / i`, and `p / "norm"`.
    pub fn new(p: &nn::Path<'_>, c: &ActConfig) -> Self {
        let lp = p / "layers";
        Decoder {
            layers: (0..c.n_decoder_layers)
                .map(|i| DecoderLayer::new(&(&lp / i.to_string()), c))
                .collect(),
            norm: layer_norm(p / "norm", c.dim_model),
        }
    }

    /// `x` (B, L, D), `memory` (B, S, D), `pos` (1 or B, L, D), `memory_pos` (1 or B, S, D) ->
    /// (B, L, D).
    pub fn forward(
        &self,
        x: &Tensor,
        memory: &Tensor,
        pos: Option<&Tensor>,
        memory_pos: Option<&Tensor>,
    ) -> Tensor {
        self.forward_t(x, memory, pos, memory_pos, false)
    }

    /// [`Decoder::forward`] in training (`train`: dropout) or not.
    pub fn forward_t(
        &self,
        x: &Tensor,
        memory: &Tensor,
        pos: Option<&Tensor>,
        memory_pos: Option<&Tensor>,
        train: bool,
    ) -> Tensor {
        let x = self.layers.iter().fold(x.shallow_clone(), |x, l| {
            l.forward_t(&x, memory, pos, memory_pos, train)
        });
        self.norm.forward(&x)
    }
}

/// LeRobot's `ACTSinusoidalPositionEmbedding2d(dim_model / 2)` for an `h` x `w` feature map,
/// flattened row-major: (1, h*w, dim_model). Channels: y first, then x; within each, sine and
/// cosine interleaved; positions are 1..=n normalised to (0, 2 pi] (eps 1e-6), temperature 1e4.
pub fn sinusoidal_2d(h: i64, w: i64, dim_model: i64, device: Device) -> Tensor {
    let half = dim_model / 2;
    let opts = (Kind::Float, device);
    let inv_freq = {
        let i = Tensor::arange(half, opts).floor_divide_scalar(2.0);
        Tensor::from(10000.0f32)
            .to_device(device)
            .pow(&(i * 2.0 / half as f64))
    };
    let axis = |n: i64| -> Tensor {
        // (n, half): normalised position / inverse frequency, sine/cosine interleaved.
        let r = Tensor::arange_start(1, n + 1, opts) / (n as f64 + 1e-6) * (2.0 * PI);
        let r = r.unsqueeze(-1) / &inv_freq.unsqueeze(0);
        let sin = r.slice(1, 0, half, 2).sin();
        let cos = r.slice(1, 1, half, 2).cos();
        Tensor::stack(&[sin, cos], -1).flatten(1, 2)
    };
    let y = axis(h).unsqueeze(1).expand([h, w, half], false);
    let x = axis(w).unsqueeze(0).expand([h, w, half], false);
    Tensor::cat(&[y, x], -1).reshape([1, h * w, dim_model])
}

/// LeRobot's `create_sinusoidal_pos_embedding(n, dim)` (the 1-D table of the CVAE encoder):
/// (n, dim) with `sin` on even and `cos` on odd channels of `pos / 10000^(2 (j // 2) / dim)`,
/// computed in f64 and rounded to f32 as numpy does there.
pub fn sinusoidal_1d(n: i64, dim: i64) -> Tensor {
    let mut table = Vec::with_capacity((n * dim) as usize);
    for pos in 0..n {
        for j in 0..dim {
            let angle = pos as f64 / 10000f64.powf((2 * (j / 2)) as f64 / dim as f64);
            table.push(if j % 2 == 0 { angle.sin() } else { angle.cos() } as f32);
        }
    }
    Tensor::from_slice(&table).view([n, dim])
}

#[cfg(test)]
mod tests {
    use super::*;

    fn small() -> ActConfig {
        ActConfig {
            dim_model: 16,
            n_heads: 4,
            dim_feedforward: 32,
            ..ActConfig::lerobot_default()
        }
    }

    /// Attention written out as PyTorch's slow path does it: softmax(q k^T / sqrt(d)) v per head.
    #[test]
    fn attention_is_pytorch_s_multihead_attention() {
        tch::manual_seed(0);
        let vs = nn::VarStore::new(Device::Cpu);
        let mut mha = MultiheadAttention::new(&vs.root(), 16, 4);
        tch::no_grad(|| {
            mha.in_proj_bias
                .copy_(&Tensor::randn([48], (Kind::Float, Device::Cpu)))
        });
        let q = Tensor::randn([2, 5, 16], (Kind::Float, Device::Cpu));
        let kv = Tensor::randn([2, 7, 16], (Kind::Float, Device::Cpu));
        let got = mha.forward(&q, &kv, &kv);
        let w = mha.in_proj_weight.chunk(3, 0);
        let b = mha.in_proj_bias.chunk(3, 0);
        let heads = |x: Tensor| x.view([2, -1, 4, 4]).transpose(1, 2);
        let qh = heads(q.linear(&w[0], Some(&b[0])));
        let kh = heads(kv.linear(&w[1], Some(&b[1])));
        let vh = heads(kv.linear(&w[2], Some(&b[2])));
        let att = (qh.matmul(&kh.transpose(-1, -2)) / 2.0).softmax(-1, Kind::Float);
        let o = att.matmul(&vh).transpose(1, 2).reshape([2, 5, 16]);
        let want = mha.out_proj.forward(&o);
        assert!(got.allclose(&want, 1e-5, 1e-5, false));
        // Self-attention takes the fused q/k path; it must agree with the general one.
        let same = mha.forward(&kv, &kv, &kv);
        let general = mha.forward(&kv, &kv.copy(), &kv);
        assert!(same.allclose(&general, 1e-6, 1e-6, false));
    }

    #[test]
    fn sinusoidal_2d_matches_lerobot_s_formula() {
        // LeRobot for a 2x3 map, dim_model 8 (dimension 4), checked by hand at a few entries:
        // channel c < 4 is y, c >= 4 is x; inverse frequency of channel j: 1e4^(2 (j//2) / 4).
        let e = sinusoidal_2d(2, 3, 8, Device::Cpu);
        assert_eq!(e.size(), [1, 6, 8]);
        let at = |token: i64, c: i64| e.double_value(&[0, token, c]);
        let two_pi = 2.0 * PI;
        let y1 = 1.0 / (2.0 + 1e-6) * two_pi; // row 0
        let x2 = 2.0 / (3.0 + 1e-6) * two_pi; // column 1
        let close = |a: f64, b: f64| assert!((a - b).abs() < 1e-5, "{a} vs {b}");
        close(at(1, 0), y1.sin());
        close(at(1, 1), y1.cos());
        close(at(1, 2), (y1 / 100.0).sin());
        close(at(1, 3), (y1 / 100.0).cos());
        close(at(1, 4), x2.sin());
        close(at(1, 7), (x2 / 100.0).cos());
        close(at(4, 4), x2.sin()); // token 4 = row 1, column 1
    }

    #[test]
    fn post_and_pre_norm_layers_keep_shapes_and_differ() {
        tch::manual_seed(1);
        let x = Tensor::randn([2, 6, 16], (Kind::Float, Device::Cpu));
        let pos = Tensor::randn([1, 6, 16], (Kind::Float, Device::Cpu));
        let mut outs = Vec::new();
        for pre_norm in [false, true] {
            tch::manual_seed(2);
            let c = ActConfig {
                pre_norm,
                ..small()
            };
            let vs = nn::VarStore::new(Device::Cpu);
            let enc = Encoder::new(&(vs.root() / "encoder"), &c, 2);
            let dec = Decoder::new(&(vs.root() / "decoder"), &c);
            let has_enc_norm = vs.variables().contains_key("encoder.norm.weight");
            assert_eq!(has_enc_norm, pre_norm);
            assert!(vs.variables().contains_key("decoder.norm.weight"));
            let m = enc.forward(&x, Some(&pos));
            let q = Tensor::zeros([2, 3, 16], (Kind::Float, Device::Cpu));
            let qpos = Tensor::randn([1, 3, 16], (Kind::Float, Device::Cpu));
            let y = dec.forward(&q, &m, Some(&qpos), Some(&pos));
            assert_eq!(y.size(), [2, 3, 16]);
            outs.push(y);
        }
        assert!(!outs[0].allclose(&outs[1], 1e-3, 1e-3, false));
    }

    #[test]
    fn sinusoidal_1d_is_the_numpy_table() {
        let t = sinusoidal_1d(3, 4);
        assert_eq!(t.size(), [3, 4]);
        let close = |a: f64, b: f64| assert!((a - b).abs() < 1e-6, "{a} vs {b}");
        close(t.double_value(&[0, 0]), 0.0);
        close(t.double_value(&[0, 1]), 1.0);
        close(t.double_value(&[2, 0]), 2f64.sin());
        close(t.double_value(&[2, 3]), (2.0 / 100.0f64).cos());
    }
}
