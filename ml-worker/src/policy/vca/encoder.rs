//! The convolutional trunks ([`Trunk`]) and the per-view image encoder ([`ImageEncoder`]):
//! a trunk of its own per camera view, then a 1x1 convolution to the model width, as ACT's
//! `encoder_img_feat_input_proj`.

use tch::Tensor;
use tch::nn::{self, ConvConfig, Module};

use super::config::EncoderKind;
use crate::policy::act::backbone::{InferenceOptions, ResNet};
use crate::policy::act::config::VisionBackbone;

/// The small CPU trunks: [`EncoderKind::SmallCnn`] is `conv1` 3x3/2 -> 32, ReLU, `conv2`
/// 3x3/2 -> 64, ReLU, `conv3` 3x3/1 -> 64, ReLU (stride 4); [`EncoderKind::SmallCnn8`] has
/// `conv3` at stride 2 and a `conv4` 3x3/1 -> 64 (stride 8: a quarter of the tokens).
#[derive(Debug)]
pub struct SmallCnn {
    convs: Vec<nn::Conv2D>,
}

impl SmallCnn {
    /// The stride-4 trunk under `p` with `in_channels` inputs.
    pub fn new(p: &nn::Path<'_>, in_channels: i64) -> Self {
        Self::with_strides(p, in_channels, &[(32, 2), (64, 2), (64, 1)])
    }

    /// The stride-8 trunk under `p` with `in_channels` inputs.
    pub fn stride8(p: &nn::Path<'_>, in_channels: i64) -> Self {
        Self::with_strides(p, in_channels, &[(32, 2), (64, 2), (64, 2), (64, 1)])
    }

    /// 3x3 convolutions `conv1..` of (output channels, stride), padding 1, each with a ReLU.
    fn with_strides(p: &nn::Path<'_>, in_channels: i64, layers: &[(i64, i64)]) -> Self {
        let mut convs = Vec::with_capacity(layers.len());
        let mut cin = in_channels;
        for (i, &(cout, stride)) in layers.iter().enumerate() {
            convs.push(nn::conv2d(
                p / format!("conv{}", i + 1),
                cin,
                cout,
                3,
                ConvConfig {
                    stride,
                    padding: 1,
                    ..Default::default()
                },
            ));
            cin = cout;
        }
        SmallCnn { convs }
    }
}

impl Module for SmallCnn {
    /// (B, C, H, W) -> (B, 64, ceil(H/s), ceil(W/s)) for stride s.
    fn forward(&self, x: &Tensor) -> Tensor {
        self.convs
            .iter()
            .fold(x.shallow_clone(), |x, c| c.forward(&x).relu())
    }
}

/// A trunk of any [`EncoderKind`].
#[derive(Debug)]
pub enum Trunk {
    /// ResNet-18/34 up to layer4 with frozen batch norm (torchvision key names).
    ResNet(Box<ResNet>),
    /// The small CPU trunk.
    Small(SmallCnn),
}

impl Trunk {
    /// A trunk of `kind` under `p` reading `in_channels` channels.
    pub fn new(p: &nn::Path<'_>, kind: EncoderKind, in_channels: i64) -> Self {
        match kind {
            EncoderKind::Resnet18 => Trunk::ResNet(Box::new(ResNet::with_input_channels(
                p,
                VisionBackbone::Resnet18,
                in_channels,
            ))),
            EncoderKind::Resnet34 => Trunk::ResNet(Box::new(ResNet::with_input_channels(
                p,
                VisionBackbone::Resnet34,
                in_channels,
            ))),
            EncoderKind::SmallCnn => Trunk::Small(SmallCnn::new(p, in_channels)),
            EncoderKind::SmallCnn8 => Trunk::Small(SmallCnn::stride8(p, in_channels)),
        }
    }

    /// Inference-only rewrites of a ResNet trunk (batch norm folding, channels-last); none for
    /// the small trunk.
    pub fn optimize_for_inference(&mut self, options: InferenceOptions) {
        if let Trunk::ResNet(r) = self {
            r.optimize_for_inference(options);
        }
    }
}

impl Module for Trunk {
    /// (B, C, H, W) -> the final feature map (B, channels, h, w).
    fn forward(&self, x: &Tensor) -> Tensor {
        match self {
            Trunk::ResNet(r) => r.layer4(x),
            Trunk::Small(s) => s.forward(x),
        }
    }
}

/// One camera view's image encoder: its own trunk (`trunk.*`) and a 1x1 projection to the
/// model width (`proj.*`).
#[derive(Debug)]
pub struct ImageEncoder {
    /// The trunk, 3 input channels.
    pub trunk: Trunk,
    proj: nn::Conv2D,
}

impl ImageEncoder {
    /// Under `p` (e.g. `image_encoders.0`), projecting to `dim_model` channels.
    pub fn new(p: &nn::Path<'_>, kind: EncoderKind, dim_model: i64) -> Self {
        ImageEncoder {
            trunk: Trunk::new(&(p / "trunk"), kind, 3),
            proj: nn::conv2d(
                p / "proj",
                kind.out_channels(),
                dim_model,
                1,
                Default::default(),
            ),
        }
    }
}

impl Module for ImageEncoder {
    /// A normalised (B, 3, H, W) image -> (B, D, h, w) features.
    fn forward(&self, x: &Tensor) -> Tensor {
        self.proj.forward(&self.trunk.forward(x))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::{Device, Kind};

    #[test]
    fn every_trunk_gives_the_feature_size_its_kind_computes() {
        let vs = nn::VarStore::new(Device::Cpu);
        for kind in [EncoderKind::SmallCnn, EncoderKind::SmallCnn8] {
            for (h, w) in [(48, 64), (24, 32), (30, 41)] {
                let trunk = Trunk::new(&(vs.root() / format!("{kind:?}")), kind, 3);
                let y = trunk.forward(&Tensor::zeros([2, 3, h, w], (Kind::Float, Device::Cpu)));
                let (fh, fw) = kind.feature_size(h, w);
                assert_eq!(
                    y.size(),
                    [2, kind.out_channels(), fh, fw],
                    "{kind:?} {h}x{w}"
                );
            }
        }
    }
}
