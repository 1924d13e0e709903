//! Building blocks shared by the tracker's modules, each with PyPI `sam2`'s parameter names:
//! `LayerNorm2d`, the `MLP` of `sam2_utils`, and SAM's multi-head `Attention` (with the
//! optional internal downsampling of the two-way transformer).

use tch::nn::{self, Module};
use tch::{Kind, Tensor};

/// Activation functions the official modules use.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Activation {
    /// `nn.ReLU`.
    Relu,
    /// `nn.GELU` (exact, erf form).
    Gelu,
}

impl Activation {
    /// Applies the activation.
    pub fn apply(self, x: &Tensor) -> Tensor {
        match self {
            Activation::Relu => x.relu(),
            Activation::Gelu => x.gelu("none"),
        }
    }
}

/// Layer norm over the channel axis of an `N x C x H x W` tensor (`weight`, `bias`).
#[derive(Debug)]
pub struct LayerNorm2d {
    weight: Tensor,
    bias: Tensor,
    eps: f64,
}

impl LayerNorm2d {
    /// `C` channels, epsilon `eps` (the official default is 1e-6).
    pub fn new(p: &nn::Path<'_>, channels: i64, eps: f64) -> Self {
        Self {
            weight: p.var("weight", &[channels], nn::Init::Const(1.0)),
            bias: p.var("bias", &[channels], nn::Init::Const(0.0)),
            eps,
        }
    }
}

impl Module for LayerNorm2d {
    fn forward(&self, x: &Tensor) -> Tensor {
        let u = x.mean_dim(1, true, Kind::Float);
        let d = x - &u;
        let s = d.pow_tensor_scalar(2).mean_dim(1, true, Kind::Float);
        let x = d / (s + self.eps).sqrt();
        x * self.weight.view([-1, 1, 1]) + self.bias.view([-1, 1, 1])
    }
}

/// `nn.LayerNorm(dim, eps)` over the last axis.
pub fn layer_norm(p: &nn::Path<'_>, dim: i64, eps: f64) -> nn::LayerNorm {
    nn::layer_norm(
        p,
        vec![dim],
        nn::LayerNormConfig {
            eps,
            ..Default::default()
        },
    )
}

/// `MLP(input_dim, hidden_dim, output_dim, num_layers)`: linear layers `layers.{i}` with the
/// activation between them, optionally a sigmoid at the end.
#[derive(Debug)]
pub struct Mlp {
    layers: Vec<nn::Linear>,
    act: Activation,
    sigmoid_output: bool,
}

impl Mlp {
    /// As the official constructor.
    pub fn new(
        p: &nn::Path<'_>,
        input_dim: i64,
        hidden_dim: i64,
        output_dim: i64,
        num_layers: i64,
        act: Activation,
        sigmoid_output: bool,
    ) -> Self {
        let p = p / "layers";
        let layers = (0..num_layers)
            .map(|i| {
                let n = if i == 0 { input_dim } else { hidden_dim };
                let k = if i == num_layers - 1 {
                    output_dim
                } else {
                    hidden_dim
                };
                nn::linear(&p / i, n, k, Default::default())
            })
            .collect();
        Self {
            layers,
            act,
            sigmoid_output,
        }
    }
}

impl Module for Mlp {
    fn forward(&self, x: &Tensor) -> Tensor {
        let n = self.layers.len();
        let mut x = x.shallow_clone();
        for (i, layer) in self.layers.iter().enumerate() {
            x = layer.forward(&x);
            if i + 1 < n {
                x = self.act.apply(&x);
            }
        }
        if self.sigmoid_output { x.sigmoid() } else { x }
    }
}

/// `F.scaled_dot_product_attention(q, k, v)` without mask or dropout.
pub fn sdpa(q: &Tensor, k: &Tensor, v: &Tensor) -> Tensor {
    Tensor::scaled_dot_product_attention(q, k, v, None::<Tensor>, 0.0, false, None, false)
}

/// `B x N x C` to `B x heads x N x C/heads`.
pub fn separate_heads(x: &Tensor, heads: i64) -> Tensor {
    let (b, n, c) = x.size3().expect("B x N x C");
    x.reshape([b, n, heads, c / heads]).transpose(1, 2)
}

/// `B x heads x N x c` to `B x N x heads*c`.
pub fn recombine_heads(x: &Tensor) -> Tensor {
    let (b, h, n, c) = x.size4().expect("B x heads x N x c");
    x.transpose(1, 2).reshape([b, n, h * c])
}

/// SAM's `Attention`: projections `q_proj`, `k_proj`, `v_proj` to `embedding_dim /
/// downsample_rate` channels, multi-head attention, `out_proj` back.
#[derive(Debug)]
pub struct Attention {
    pub(crate) q_proj: nn::Linear,
    pub(crate) k_proj: nn::Linear,
    pub(crate) v_proj: nn::Linear,
    pub(crate) out_proj: nn::Linear,
    pub(crate) num_heads: i64,
    pub(crate) internal_dim: i64,
}

impl Attention {
    /// Queries of width `embedding_dim`; keys and values of width `kv_in_dim` (default
    /// `embedding_dim`).
    pub fn new(
        p: &nn::Path<'_>,
        embedding_dim: i64,
        num_heads: i64,
        downsample_rate: i64,
        kv_in_dim: Option<i64>,
    ) -> Self {
        let internal_dim = embedding_dim / downsample_rate;
        let kv = kv_in_dim.unwrap_or(embedding_dim);
        Self {
            q_proj: nn::linear(
                p / "q_proj",
                embedding_dim,
                internal_dim,
                Default::default(),
            ),
            k_proj: nn::linear(p / "k_proj", kv, internal_dim, Default::default()),
            v_proj: nn::linear(p / "v_proj", kv, internal_dim, Default::default()),
            out_proj: nn::linear(
                p / "out_proj",
                internal_dim,
                embedding_dim,
                Default::default(),
            ),
            num_heads,
            internal_dim,
        }
    }

    /// `q`: `B x Nq x C`, `k`, `v`: `B x Nk x Ckv`; returns `B x Nq x C`.
    pub fn forward(&self, q: &Tensor, k: &Tensor, v: &Tensor) -> Tensor {
        let q = separate_heads(&self.q_proj.forward(q), self.num_heads);
        let k = separate_heads(&self.k_proj.forward(k), self.num_heads);
        let v = separate_heads(&self.v_proj.forward(v), self.num_heads);
        self.out_proj.forward(&recombine_heads(&sdpa(&q, &k, &v)))
    }
}

/// `B x H x W x C` to windows `B*nW x ws x ws x C`, zero-padding H and W up to multiples of
/// `ws`; also returns the padded size.
pub(crate) fn window_partition(x: &Tensor, ws: i64) -> (Tensor, (i64, i64)) {
    let (b, h, w, c) = x.size4().expect("B x H x W x C");
    let pad_h = (ws - h % ws) % ws;
    let pad_w = (ws - w % ws) % ws;
    let x = if pad_h > 0 || pad_w > 0 {
        x.constant_pad_nd([0, 0, 0, pad_w, 0, pad_h])
    } else {
        x.shallow_clone()
    };
    let (hp, wp) = (h + pad_h, w + pad_w);
    let windows = x
        .view([b, hp / ws, ws, wp / ws, ws, c])
        .permute([0, 1, 3, 2, 4, 5])
        .contiguous()
        .view([-1, ws, ws, c]);
    (windows, (hp, wp))
}

/// Windows `B*nW x ws x ws x C` of a padded `hp x wp` map back to `B x h x w x C`.
pub(crate) fn window_unpartition(
    windows: &Tensor,
    ws: i64,
    (hp, wp): (i64, i64),
    (h, w): (i64, i64),
) -> Tensor {
    let b = windows.size()[0] / (hp * wp / ws / ws);
    let x = windows
        .view([b, hp / ws, wp / ws, ws, ws, -1])
        .permute([0, 1, 3, 2, 4, 5])
        .contiguous()
        .view([b, hp, wp, -1]);
    if hp > h || wp > w {
        x.slice(1, 0, h, 1).slice(2, 0, w, 1).contiguous()
    } else {
        x
    }
}
