//! The image backbone: torchvision's ResNet-18/34 up to layer4, with frozen batch norm, as
//! LeRobot's ACT builds it (`IntermediateLayerGetter(resnet, {"layer4": "feature_map"})` with
//! `norm_layer=FrozenBatchNorm2d`). Variable names are torchvision's state-dict keys
//! (`conv1.weight`, `bn1.running_var`, `layer2.0.downsample.1.weight`, ...); `fc` and `avgpool`
//! are dropped, as IntermediateLayerGetter drops them.

use tch::Tensor;
use tch::nn::{self, ConvConfig, Module};

use super::config::VisionBackbone;

/// torchvision's `FrozenBatchNorm2d` (eps 1e-5): `weight`, `bias`, `running_mean`, `running_var`
/// are buffers (loaded, never trained); `y = x * w / sqrt(var + eps) + (b - mean * w / sqrt(var
/// + eps))`.
#[derive(Debug)]
pub struct FrozenBatchNorm2d {
    weight: Tensor,
    bias: Tensor,
    running_mean: Tensor,
    running_var: Tensor,
    eps: f64,
}

impl FrozenBatchNorm2d {
    /// Buffers of `channels` under `p` (identity until loaded).
    pub fn new(p: &nn::Path<'_>, channels: i64) -> Self {
        FrozenBatchNorm2d {
            weight: p.ones_no_train("weight", &[channels]),
            bias: p.zeros_no_train("bias", &[channels]),
            running_mean: p.zeros_no_train("running_mean", &[channels]),
            running_var: p.ones_no_train("running_var", &[channels]),
            eps: 1e-5,
        }
    }

    /// (scale, shift), each (1, C, 1, 1), computed as torchvision does.
    fn scale_shift(&self) -> (Tensor, Tensor) {
        let scale = &self.weight * (&self.running_var + self.eps).rsqrt();
        let shift = &self.bias - &self.running_mean * &scale;
        (scale.view([1, -1, 1, 1]), shift.view([1, -1, 1, 1]))
    }
}

impl Module for FrozenBatchNorm2d {
    /// (B, C, H, W) -> (B, C, H, W).
    fn forward(&self, x: &Tensor) -> Tensor {
        let (scale, shift) = self.scale_shift();
        x * scale + shift
    }
}

fn conv(p: nn::Path<'_>, cin: i64, cout: i64, k: i64, stride: i64, padding: i64) -> nn::Conv2D {
    nn::conv2d(
        p,
        cin,
        cout,
        k,
        ConvConfig {
            stride,
            padding,
            bias: false,
            ..Default::default()
        },
    )
}

/// Inference-only rewrites of the trunk ([`ResNet::optimize_for_inference`]); both keep the
/// result within float rounding of the plain trunk (about 1e-6 relative).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct InferenceOptions {
    /// Fold each frozen batch norm into the convolution before it (weight x scale, bias =
    /// shift): one pass over each feature map instead of three.
    pub fold_batch_norm: bool,
    /// Convolution weights and inputs in channels-last (NHWC) strides, the layout oneDNN's CPU
    /// convolutions prefer.
    pub channels_last: bool,
}

impl InferenceOptions {
    /// Every rewrite: what vca-ml and the evaluation serve by default.
    pub const ALL: InferenceOptions = InferenceOptions {
        fold_batch_norm: true,
        channels_last: true,
    };

    /// Both sets of rewrites (a rewrite once applied stays applied).
    pub fn union(self, other: InferenceOptions) -> InferenceOptions {
        InferenceOptions {
            fold_batch_norm: self.fold_batch_norm || other.fold_batch_norm,
            channels_last: self.channels_last || other.channels_last,
        }
    }
}

/// (N, C, H, W) with NHWC strides (PyTorch's `channels_last` memory format).
pub fn to_channels_last(x: &Tensor) -> Tensor {
    x.permute([0, 2, 3, 1]).contiguous().permute([0, 3, 1, 2])
}

/// A convolution and the frozen batch norm after it (`convN`/`bnN`, `downsample.0`/`.1`).
#[derive(Debug)]
struct ConvBn {
    conv: nn::Conv2D,
    bn: FrozenBatchNorm2d,
    /// The batch norm is folded into `conv` (whose weight and bias are then copies, not the
    /// var store's variables).
    folded: bool,
}

impl ConvBn {
    fn new(conv: nn::Conv2D, bn: FrozenBatchNorm2d) -> Self {
        ConvBn {
            conv,
            bn,
            folded: false,
        }
    }

    fn optimize(&mut self, o: InferenceOptions) {
        let _guard = tch::no_grad_guard();
        if o.fold_batch_norm && !self.folded {
            let (scale, shift) = self.bn.scale_shift();
            self.conv.ws = &self.conv.ws * scale.view([-1, 1, 1, 1]);
            self.conv.bs = Some(shift.view([-1]));
            self.folded = true;
        }
        if o.channels_last {
            self.conv.ws = to_channels_last(&self.conv.ws);
        }
    }
}

impl Module for ConvBn {
    /// (B, Cin, H, W) -> (B, Cout, H / stride, W / stride).
    fn forward(&self, x: &Tensor) -> Tensor {
        let y = self.conv.forward(x);
        if self.folded { y } else { self.bn.forward(&y) }
    }
}

/// torchvision's `BasicBlock` (expansion 1): two 3x3 convolutions, an optional 1x1 downsample.
#[derive(Debug)]
pub struct BasicBlock {
    /// `conv1`, `bn1`.
    c1: ConvBn,
    /// `conv2`, `bn2`.
    c2: ConvBn,
    /// `downsample.0` (conv 1x1, stride) and `downsample.1` (frozen BN).
    downsample: Option<ConvBn>,
}

impl BasicBlock {
    fn new(p: &nn::Path<'_>, cin: i64, cout: i64, stride: i64) -> Self {
        let downsample = (stride != 1 || cin != cout).then(|| {
            let d = p / "downsample";
            ConvBn::new(
                conv(&d / "0", cin, cout, 1, stride, 0),
                FrozenBatchNorm2d::new(&(&d / "1"), cout),
            )
        });
        BasicBlock {
            c1: ConvBn::new(
                conv(p / "conv1", cin, cout, 3, stride, 1),
                FrozenBatchNorm2d::new(&(p / "bn1"), cout),
            ),
            c2: ConvBn::new(
                conv(p / "conv2", cout, cout, 3, 1, 1),
                FrozenBatchNorm2d::new(&(p / "bn2"), cout),
            ),
            downsample,
        }
    }

    fn optimize(&mut self, o: InferenceOptions) {
        self.c1.optimize(o);
        self.c2.optimize(o);
        if let Some(d) = &mut self.downsample {
            d.optimize(o);
        }
    }
}

impl Module for BasicBlock {
    /// (B, Cin, H, W) -> (B, Cout, H / stride, W / stride).
    fn forward(&self, x: &Tensor) -> Tensor {
        let y = self.c1.forward(x).relu();
        let y = self.c2.forward(&y);
        let skip = match &self.downsample {
            Some(d) => d.forward(x),
            None => x.shallow_clone(),
        };
        (y + skip).relu_()
    }
}

/// ResNet-18/34 trunk exposing the feature maps of every stage.
#[derive(Debug)]
pub struct ResNet {
    /// `conv1`, `bn1`.
    stem: ConvBn,
    /// layer1..layer4.
    layers: [Vec<BasicBlock>; 4],
    /// What [`ResNet::optimize_for_inference`] applied.
    options: InferenceOptions,
}

/// The feature maps of one forward pass; strides relative to the input.
#[derive(Debug)]
pub struct ResNetFeatures {
    /// (B, 64, H/4, W/4).
    pub layer1: Tensor,
    /// (B, 128, H/8, W/8).
    pub layer2: Tensor,
    /// (B, 256, H/16, W/16).
    pub layer3: Tensor,
    /// (B, 512, H/32, W/32): what ACT uses.
    pub layer4: Tensor,
}

impl ResNet {
    /// Channels of layer4 (torchvision's `fc.in_features`).
    pub const OUT_CHANNELS: i64 = 512;

    /// The trunk of `kind` under `p` (e.g. `model.backbone`).
    pub fn new(p: &nn::Path<'_>, kind: VisionBackbone) -> Self {
        Self::with_input_channels(p, kind, 3)
    }

    /// The trunk with `in_channels` inputs to `conv1` (3 for images; 1 for a mask encoder).
    pub fn with_input_channels(p: &nn::Path<'_>, kind: VisionBackbone, in_channels: i64) -> Self {
        let blocks: [usize; 4] = match kind {
            VisionBackbone::Resnet18 => [2, 2, 2, 2],
            VisionBackbone::Resnet34 => [3, 4, 6, 3],
        };
        let widths = [64, 128, 256, 512];
        let mut cin = 64;
        let layers = std::array::from_fn(|i| {
            let lp = p / format!("layer{}", i + 1);
            let stride = if i == 0 { 1 } else { 2 };
            (0..blocks[i])
                .map(|j| {
                    let b = BasicBlock::new(
                        &(&lp / j.to_string()),
                        cin,
                        widths[i],
                        if j == 0 { stride } else { 1 },
                    );
                    cin = widths[i];
                    b
                })
                .collect()
        });
        ResNet {
            stem: ConvBn::new(
                conv(p / "conv1", in_channels, 64, 7, 2, 3),
                FrozenBatchNorm2d::new(&(p / "bn1"), 64),
            ),
            layers,
            options: InferenceOptions::default(),
        }
    }

    /// Applies `options` for inference. Call it after the weights are loaded: folded weights
    /// are copies, so a later load into the var store would not reach them (the var store
    /// keeps the original, unfolded weights, which is what saving writes).
    pub fn optimize_for_inference(&mut self, options: InferenceOptions) {
        self.stem.optimize(options);
        for b in self.layers.iter_mut().flatten() {
            b.optimize(options);
        }
        self.options = self.options.union(options);
    }

    /// conv1, bn1, relu, maxpool: (B, C, H, W) -> (B, 64, H/4, W/4).
    fn stem(&self, x: &Tensor) -> Tensor {
        let x = if self.options.channels_last {
            to_channels_last(x)
        } else {
            x.shallow_clone()
        };
        let x = self.stem.forward(&x).relu_();
        x.max_pool2d([3, 3], [2, 2], [1, 1], [1, 1], false)
    }

    /// (B, C, H, W) -> every stage's feature map.
    pub fn features(&self, x: &Tensor) -> ResNetFeatures {
        let x = self.stem(x);
        let run = |x: &Tensor, blocks: &[BasicBlock]| {
            blocks.iter().fold(x.shallow_clone(), |x, b| b.forward(&x))
        };
        let layer1 = run(&x, &self.layers[0]);
        let layer2 = run(&layer1, &self.layers[1]);
        let layer3 = run(&layer2, &self.layers[2]);
        let layer4 = run(&layer3, &self.layers[3]);
        ResNetFeatures {
            layer1,
            layer2,
            layer3,
            layer4,
        }
    }

    /// (B, C, H, W) -> layer4, (B, 512, ceil(H/32), ceil(W/32)), without keeping the earlier
    /// stages alive.
    pub fn layer4(&self, x: &Tensor) -> Tensor {
        let x = self.stem(x);
        self.layers.iter().flatten().fold(x, |x, b| b.forward(&x))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::{Device, Kind};

    #[test]
    fn keys_and_shapes_are_torchvision_s() {
        let vs = nn::VarStore::new(Device::Cpu);
        let net = ResNet::new(&(vs.root() / "backbone"), VisionBackbone::Resnet18);
        let vars = vs.variables();
        for key in [
            "backbone.conv1.weight",
            "backbone.bn1.running_var",
            "backbone.layer1.1.conv2.weight",
            "backbone.layer2.0.downsample.0.weight",
            "backbone.layer4.1.bn2.bias",
        ] {
            assert!(vars.contains_key(key), "{key}");
        }
        assert!(!vars.contains_key("backbone.layer1.0.downsample.0.weight"));
        assert!(
            !vars
                .keys()
                .any(|k| k.contains("num_batches_tracked") || k.contains("fc"))
        );
        // 62 tensors in torchvision's resnet18 trunk (conv + 4 per BN), 20 of them convs.
        assert_eq!(vars.len(), 20 + 4 * 20);
        let x = Tensor::randn([2, 3, 64, 96], (Kind::Float, Device::Cpu));
        let f = net.features(&x);
        assert_eq!(f.layer1.size(), [2, 64, 16, 24]);
        assert_eq!(f.layer4.size(), [2, 512, 2, 3]);
        assert!(net.layer4(&x).allclose(&f.layer4, 1e-6, 1e-6, false));
        let vs34 = nn::VarStore::new(Device::Cpu);
        let _ = ResNet::new(&vs34.root(), VisionBackbone::Resnet34);
        assert!(vs34.variables().contains_key("layer3.5.conv2.weight"));
    }

    #[test]
    fn inference_rewrites_keep_the_result() {
        tch::manual_seed(3);
        let vs = nn::VarStore::new(Device::Cpu);
        let mut net = ResNet::new(&vs.root(), VisionBackbone::Resnet18);
        tch::no_grad(|| {
            for (k, mut v) in vs.variables() {
                if k.ends_with("running_var") {
                    v.copy_(&(v.rand_like() + 0.5));
                } else if !k.ends_with(".weight") || k.contains("bn") {
                    v.copy_(
                        &(v.randn_like() * 0.1 + if k.ends_with("weight") { 1.0 } else { 0.0 }),
                    );
                }
            }
        });
        let x = Tensor::randn([1, 3, 64, 64], (Kind::Float, Device::Cpu));
        let plain = tch::no_grad(|| net.layer4(&x));
        net.optimize_for_inference(InferenceOptions::ALL);
        let fast = tch::no_grad(|| net.layer4(&x));
        let rel =
            (&fast - &plain).abs().max().double_value(&[]) / plain.abs().max().double_value(&[]);
        assert!(rel < 1e-4, "relative difference {rel}");
        assert_eq!(fast.size(), [1, 512, 2, 2]);
        // The var store keeps the unfolded weights.
        assert!(vs.variables()["conv1.weight"].is_contiguous());
    }

    #[test]
    fn frozen_batch_norm_uses_its_stats() {
        let vs = nn::VarStore::new(Device::Cpu);
        let mut bn = FrozenBatchNorm2d::new(&vs.root(), 2);
        tch::no_grad(|| {
            bn.weight.copy_(&Tensor::from_slice(&[2.0f32, 1.0]));
            bn.bias.copy_(&Tensor::from_slice(&[0.5f32, 0.0]));
            bn.running_mean.copy_(&Tensor::from_slice(&[1.0f32, -1.0]));
            bn.running_var
                .copy_(&Tensor::from_slice(&[4.0f32 - 1e-5, 1.0 - 1e-5]));
        });
        let x = Tensor::from_slice(&[3.0f32, 3.0]).view([1, 2, 1, 1]);
        let y: Vec<f32> = Vec::try_from(bn.forward(&x).flatten(0, -1)).unwrap();
        // (3 - 1) * 2 / 2 + 0.5 and (3 + 1) * 1 / 1.
        assert!(
            (y[0] - 2.5).abs() < 1e-5 && (y[1] - 4.0).abs() < 1e-5,
            "{y:?}"
        );
    }
}
