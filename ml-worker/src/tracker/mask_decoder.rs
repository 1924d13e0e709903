//! SAM's mask decoder (`sam_mask_decoder`): the two-way transformer between prompt tokens and
//! image features, the upscaling path, the hypernetwork MLPs of the mask tokens, and the IoU
//! and object-score heads (object-score token with an MLP head, IoU through a sigmoid), and
//! for SAM 2.1 the high-resolution features added in the upscaling path (`conv_s0`,
//! `conv_s1`).

use tch::nn::{self, Module};
use tch::{Kind, Tensor};

use super::layers::{Activation, Attention, LayerNorm2d, Mlp, layer_norm};

#[derive(Debug)]
struct TwoWayBlock {
    self_attn: Attention,
    norm1: nn::LayerNorm,
    cross_attn_token_to_image: Attention,
    norm2: nn::LayerNorm,
    mlp: Mlp,
    norm3: nn::LayerNorm,
    norm4: nn::LayerNorm,
    cross_attn_image_to_token: Attention,
    skip_first_layer_pe: bool,
}

impl TwoWayBlock {
    fn forward(
        &self,
        queries: &Tensor,
        keys: &Tensor,
        query_pe: &Tensor,
        key_pe: &Tensor,
    ) -> (Tensor, Tensor) {
        let queries = if self.skip_first_layer_pe {
            self.self_attn.forward(queries, queries, queries)
        } else {
            let q = queries + query_pe;
            queries + self.self_attn.forward(&q, &q, queries)
        };
        let queries = self.norm1.forward(&queries);
        let q = &queries + query_pe;
        let k = keys + key_pe;
        let queries = self
            .norm2
            .forward(&(&queries + self.cross_attn_token_to_image.forward(&q, &k, keys)));
        let queries = self.norm3.forward(&(&queries + self.mlp.forward(&queries)));
        let q = &queries + query_pe;
        let keys = self
            .norm4
            .forward(&(keys + self.cross_attn_image_to_token.forward(&k, &q, &queries)));
        (queries, keys)
    }
}

/// `TwoWayTransformer(depth=2, mlp_dim=2048, num_heads=8)` as SAM2Base builds it.
#[derive(Debug)]
pub struct TwoWayTransformer {
    layers: Vec<TwoWayBlock>,
    final_attn_token_to_image: Attention,
    norm_final_attn: nn::LayerNorm,
}

impl TwoWayTransformer {
    /// `depth` blocks of width `dim`.
    pub fn new(p: &nn::Path<'_>, depth: i64, dim: i64, num_heads: i64, mlp_dim: i64) -> Self {
        let lp = p / "layers";
        let layers = (0..depth)
            .map(|i| {
                let b = &lp / i;
                TwoWayBlock {
                    self_attn: Attention::new(&(&b / "self_attn"), dim, num_heads, 1, None),
                    norm1: layer_norm(&(&b / "norm1"), dim, 1e-5),
                    cross_attn_token_to_image: Attention::new(
                        &(&b / "cross_attn_token_to_image"),
                        dim,
                        num_heads,
                        2,
                        None,
                    ),
                    norm2: layer_norm(&(&b / "norm2"), dim, 1e-5),
                    mlp: Mlp::new(&(&b / "mlp"), dim, mlp_dim, dim, 2, Activation::Relu, false),
                    norm3: layer_norm(&(&b / "norm3"), dim, 1e-5),
                    norm4: layer_norm(&(&b / "norm4"), dim, 1e-5),
                    cross_attn_image_to_token: Attention::new(
                        &(&b / "cross_attn_image_to_token"),
                        dim,
                        num_heads,
                        2,
                        None,
                    ),
                    skip_first_layer_pe: i == 0,
                }
            })
            .collect();
        Self {
            layers,
            final_attn_token_to_image: Attention::new(
                &(p / "final_attn_token_to_image"),
                dim,
                num_heads,
                2,
                None,
            ),
            norm_final_attn: layer_norm(&(p / "norm_final_attn"), dim, 1e-5),
        }
    }

    /// Image `B x C x h x w`, its encoding `B x C x h x w`, tokens `B x N x C`: returns the
    /// processed tokens `B x N x C` and image tokens `B x hw x C`.
    pub fn forward(&self, image: &Tensor, image_pe: &Tensor, tokens: &Tensor) -> (Tensor, Tensor) {
        let image = image.flatten(2, -1).permute([0, 2, 1]);
        let image_pe = image_pe.flatten(2, -1).permute([0, 2, 1]);
        let mut queries = tokens.shallow_clone();
        let mut keys = image;
        for layer in &self.layers {
            (queries, keys) = layer.forward(&queries, &keys, tokens, &image_pe);
        }
        let q = &queries + tokens;
        let k = &keys + &image_pe;
        let queries = self
            .norm_final_attn
            .forward(&(&queries + self.final_attn_token_to_image.forward(&q, &k, &keys)));
        (queries, keys)
    }
}

/// Raw decoder outputs for all mask tokens.
#[derive(Debug)]
pub struct DecoderOutput {
    /// Mask logits `B x 4 x 4h x 4w` (token 0 is the single-mask token).
    pub masks: Tensor,
    /// Predicted IoU `B x 4`.
    pub iou: Tensor,
    /// Mask-token outputs `B x 4 x C`.
    pub mask_tokens: Tensor,
    /// Object-score logits `B x 1`.
    pub object_score: Tensor,
}

/// Which masks of the decoder an output is made of.
#[derive(Debug)]
pub struct SelectedMasks {
    /// Mask logits `B x M x 4h x 4w` (M = 3 with multimask output, else 1).
    pub masks: Tensor,
    /// IoU `B x M`.
    pub iou: Tensor,
    /// SAM output tokens for the object pointer: `B x 3 x C` with multimask output (the
    /// multimask tokens are used for the pointer), else `B x 1 x C`.
    pub tokens: Tensor,
    /// Object-score logits `B x 1`.
    pub object_score: Tensor,
}

/// The mask decoder.
#[derive(Debug)]
pub struct MaskDecoder {
    /// The two-way transformer.
    pub transformer: TwoWayTransformer,
    iou_token: Tensor,
    mask_tokens: Tensor,
    obj_score_token: Tensor,
    upscaling: (nn::ConvTranspose2D, LayerNorm2d, nn::ConvTranspose2D),
    hyper_mlps: Vec<Mlp>,
    iou_head: Mlp,
    obj_score_head: Mlp,
    /// `conv_s0` (stride 4, to `dim / 8`) and `conv_s1` (stride 8, to `dim / 4`): the 1x1
    /// projections of the high-resolution FPN levels (`use_high_res_features`).
    high_res_convs: Option<(nn::Conv2D, nn::Conv2D)>,
    /// Dynamic fallback to the best multimask output when the single mask is unstable (the
    /// video predictor's post-processing): `(delta, threshold)`.
    pub dynamic_multimask: Option<(f64, f64)>,
}

const NUM_MASK_TOKENS: i64 = 4;

impl MaskDecoder {
    /// Width `dim` (`pred_obj_scores`, `pred_obj_scores_mlp`, `iou_prediction_use_sigmoid`,
    /// `use_multimask_token_for_obj_ptr` all on, as in EfficientTAM and SAM 2.1), without
    /// high-resolution features (EfficientTAM).
    pub fn new(p: &nn::Path<'_>, dim: i64) -> Self {
        Self::with_high_res(p, dim, false)
    }

    /// As [`MaskDecoder::new`], with `conv_s0` / `conv_s1` when `use_high_res` (SAM 2.1).
    pub fn with_high_res(p: &nn::Path<'_>, dim: i64, use_high_res: bool) -> Self {
        let init = nn::Init::Randn {
            mean: 0.0,
            stdev: 1.0,
        };
        let up = p / "output_upscaling";
        let t2 = nn::ConvTransposeConfig {
            stride: 2,
            ..Default::default()
        };
        let hp = p / "output_hypernetworks_mlps";
        Self {
            transformer: TwoWayTransformer::new(&(p / "transformer"), 2, dim, 8, 2048),
            iou_token: (p / "iou_token").var("weight", &[1, dim], init),
            mask_tokens: (p / "mask_tokens").var("weight", &[NUM_MASK_TOKENS, dim], init),
            obj_score_token: (p / "obj_score_token").var("weight", &[1, dim], init),
            upscaling: (
                nn::conv_transpose2d(&up / 0, dim, dim / 4, 2, t2),
                LayerNorm2d::new(&(&up / 1), dim / 4, 1e-6),
                nn::conv_transpose2d(&up / 3, dim / 4, dim / 8, 2, t2),
            ),
            hyper_mlps: (0..NUM_MASK_TOKENS)
                .map(|i| Mlp::new(&(&hp / i), dim, dim, dim / 8, 3, Activation::Relu, false))
                .collect(),
            iou_head: Mlp::new(
                &(p / "iou_prediction_head"),
                dim,
                256,
                NUM_MASK_TOKENS,
                3,
                Activation::Relu,
                true,
            ),
            obj_score_head: Mlp::new(
                &(p / "pred_obj_score_head"),
                dim,
                dim,
                1,
                3,
                Activation::Relu,
                false,
            ),
            high_res_convs: use_high_res.then(|| {
                (
                    nn::conv2d(p / "conv_s0", dim, dim / 8, 1, Default::default()),
                    nn::conv2d(p / "conv_s1", dim, dim / 4, 1, Default::default()),
                )
            }),
            dynamic_multimask: None,
        }
    }

    /// Whether the decoder takes high-resolution features.
    pub fn uses_high_res(&self) -> bool {
        self.high_res_convs.is_some()
    }

    /// `conv_s0` / `conv_s1` applied to the raw stride-4 and stride-8 FPN levels (the official
    /// `forward_image`); `None` without high-resolution features.
    pub fn project_high_res(&self, levels: &[Tensor]) -> Option<Vec<Tensor>> {
        let (s0, s1) = self.high_res_convs.as_ref()?;
        Some(vec![s0.forward(&levels[0]), s1.forward(&levels[1])])
    }

    /// `predict_masks`: image features `B x C x h x w` (already batched per prompt), the dense
    /// PE `1 x C x h x w`, sparse `B x N x C` and dense `B x C x h x w` prompt embeddings.
    pub fn predict(
        &self,
        image: &Tensor,
        image_pe: &Tensor,
        sparse: &Tensor,
        dense: &Tensor,
    ) -> DecoderOutput {
        self.predict_hr(image, image_pe, sparse, dense, None)
    }

    /// As [`MaskDecoder::predict`] with the projected high-resolution features
    /// (`[feat_s0, feat_s1]`, `B x C/8 x 4h x 4w` and `B x C/4 x 2h x 2w`), required when the
    /// decoder [uses them](MaskDecoder::uses_high_res).
    pub fn predict_hr(
        &self,
        image: &Tensor,
        image_pe: &Tensor,
        sparse: &Tensor,
        dense: &Tensor,
        high_res: Option<&[Tensor]>,
    ) -> DecoderOutput {
        let b = sparse.size()[0];
        let out_tokens = Tensor::cat(
            &[&self.obj_score_token, &self.iou_token, &self.mask_tokens],
            0,
        )
        .unsqueeze(0)
        .expand([b, -1, -1], false);
        let tokens = Tensor::cat(&[out_tokens, sparse.shallow_clone()], 1);
        let src = image + dense;
        let pos = image_pe.expand([b, -1, -1, -1], false);
        let (_, c, h, w) = src.size4().expect("B x C x h x w");
        let (hs, src) = self.transformer.forward(&src, &pos, &tokens);
        let iou_out = hs.select(1, 1);
        let mask_tokens = hs.narrow(1, 2, NUM_MASK_TOKENS);
        let src = src.transpose(1, 2).reshape([b, c, h, w]);
        let (d1, ln, d2) = &self.upscaling;
        let up = match (&self.high_res_convs, high_res) {
            (Some(_), Some(hr)) => {
                let up = ln.forward(&(d1.forward(&src) + &hr[1])).gelu("none");
                (d2.forward(&up) + &hr[0]).gelu("none")
            }
            (Some(_), None) => panic!("this mask decoder needs the high-resolution features"),
            (None, _) => {
                let up = ln.forward(&d1.forward(&src)).gelu("none");
                d2.forward(&up).gelu("none")
            }
        };
        let hyper: Vec<Tensor> = self
            .hyper_mlps
            .iter()
            .enumerate()
            .map(|(i, m)| m.forward(&mask_tokens.select(1, i as i64)))
            .collect();
        let hyper = Tensor::stack(&hyper, 1);
        let (ub, uc, uh, uw) = up.size4().expect("B x C x H x W");
        let masks = hyper
            .matmul(&up.view([ub, uc, uh * uw]))
            .view([ub, -1, uh, uw]);
        DecoderOutput {
            masks,
            iou: self.iou_head.forward(&iou_out),
            mask_tokens,
            object_score: self.obj_score_head.forward(&hs.select(1, 0)),
        }
    }

    /// The official `forward(..., multimask_output, repeat_image=False)`.
    pub fn forward(
        &self,
        image: &Tensor,
        image_pe: &Tensor,
        sparse: &Tensor,
        dense: &Tensor,
        multimask: bool,
    ) -> SelectedMasks {
        self.forward_hr(image, image_pe, sparse, dense, multimask, None)
    }

    /// As [`MaskDecoder::forward`] with projected high-resolution features (see
    /// [`MaskDecoder::predict_hr`]).
    pub fn forward_hr(
        &self,
        image: &Tensor,
        image_pe: &Tensor,
        sparse: &Tensor,
        dense: &Tensor,
        multimask: bool,
        high_res: Option<&[Tensor]>,
    ) -> SelectedMasks {
        let out = self.predict_hr(image, image_pe, sparse, dense, high_res);
        let (masks, iou) = if multimask {
            (out.masks.narrow(1, 1, 3), out.iou.narrow(1, 1, 3))
        } else if let Some((delta, thresh)) = self.dynamic_multimask {
            dynamic_multimask(&out.masks, &out.iou, delta, thresh)
        } else {
            (out.masks.narrow(1, 0, 1), out.iou.narrow(1, 0, 1))
        };
        let tokens = if multimask {
            out.mask_tokens.narrow(1, 1, 3)
        } else {
            out.mask_tokens.narrow(1, 0, 1)
        };
        SelectedMasks {
            masks,
            iou,
            tokens,
            object_score: out.object_score,
        }
    }
}

/// `_dynamic_multimask_via_stability`: keeps the single mask where its stability score (area
/// above `delta` over area above `-delta`) reaches `thresh`, else the best multimask output.
fn dynamic_multimask(masks: &Tensor, iou: &Tensor, delta: f64, thresh: f64) -> (Tensor, Tensor) {
    let multi = masks.narrow(1, 1, 3);
    let multi_iou = iou.narrow(1, 1, 3);
    let best = multi_iou.argmax(-1, true);
    let (b, _, h, w) = masks.size4().expect("B x M x H x W");
    let best_masks = multi.gather(
        1,
        &best.view([b, 1, 1, 1]).expand([b, 1, h, w], false),
        false,
    );
    let best_iou = multi_iou.gather(1, &best, false);
    let single = masks.narrow(1, 0, 1);
    let single_iou = iou.narrow(1, 0, 1);
    let flat = single.flatten(-2, -1);
    let area_i = flat.gt(delta).sum_dim_intlist(-1, false, Kind::Float);
    let area_u = flat.gt(-delta).sum_dim_intlist(-1, false, Kind::Float);
    let ones = Tensor::ones_like(&area_i);
    let stability = (&area_i / &area_u).where_self(&area_u.gt(0.0), &ones);
    let stable = stability.ge(thresh);
    let m = single.where_self(&stable.view([b, 1, 1, 1]).expand_as(&single), &best_masks);
    let i = single_iou.where_self(&stable.view([b, 1]), &best_iou);
    (m, i)
}
