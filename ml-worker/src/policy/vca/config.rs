//! The VCA model configuration (serialisable as JSON, the `config.json` of our checkpoints) and
//! its named configurations.
//!
//! | name               | views         | image encoder          | mask encoder       | proprio |
//! |--------------------|---------------|------------------------|--------------------|---------|
//! | `vca`              | 3 x 480x640   | ResNet-34 per view     | ResNet-18, view 0  | MLP     |
//! | `vca-nomask`       | 3 x 480x640   | ResNet-34 per view     | none               | MLP     |
//! | `vca-small`        | 1 x 32x32     | small CNN (stride 4)   | small CNN, view 0  | MLP     |
//! | `vca-nomask-small` | 1 x 32x32     | small CNN (stride 4)   | none               | MLP     |
//!
//! `act-lerobot` (exactly LeRobot's ACT) is [`crate::policy::act::ActConfig::lerobot_default`];
//! [`crate::policy::NamedConfig::named`] knows all of them. The paper's configuration is 14-D
//! actions (two 6-DoF arms with grippers), the 29-D proprio features of rt-core, chunk 100,
//! D = 512, 4 encoder layers, 1 decoder layer (LeRobot's default), latent 32. The `-small`
//! configurations are CPU configurations for tests and the learning check: 2-D proprio and
//! actions, chunk 4, D = 64, 2 encoder layers, 1 decoder layer.

use serde::{Deserialize, Serialize};

use crate::policy::act::config::{ActConfig, Activation, Feature, FeatureType, Features};

/// What a VCA configuration cannot be.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum VcaConfigError {
    /// No configuration of that name.
    #[error("no configuration named {0:?} (known: {known})", known = NAMES.join(", "))]
    UnknownName(String),
    /// A rule below is broken.
    #[error("invalid VCA config: {0}")]
    Invalid(String),
}

/// The named VCA configurations.
pub const NAMES: &[&str] = &["vca", "vca-nomask", "vca-small", "vca-nomask-small"];

/// A convolutional trunk turning a (B, C, H, W) image into a (B, channels, h, w) feature map.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum EncoderKind {
    /// torchvision ResNet-18 up to layer4 (stride 32, 512 channels), frozen batch norm.
    Resnet18,
    /// torchvision ResNet-34 up to layer4 (stride 32, 512 channels), frozen batch norm.
    Resnet34,
    /// A small CPU trunk for tests: two 3x3 stride-2 convolutions (32 then 64 channels) with
    /// ReLU, then a 3x3 stride-1 one (64 channels); stride 4, 64 channels.
    SmallCnn,
    /// The small trunk at stride 8: three 3x3 stride-2 convolutions (32, 64, 64 channels) and
    /// a 3x3 stride-1 one (64); a quarter of `SmallCnn`'s tokens, so the transformer's
    /// attention costs a sixteenth (the CPU recipe at 64x48).
    SmallCnn8,
}

impl EncoderKind {
    /// Channels of the feature map.
    pub fn out_channels(self) -> i64 {
        match self {
            EncoderKind::Resnet18 | EncoderKind::Resnet34 => 512,
            EncoderKind::SmallCnn | EncoderKind::SmallCnn8 => 64,
        }
    }

    /// Feature map size of an `h` x `w` input (convolution arithmetic of the trunk).
    pub fn feature_size(self, h: i64, w: i64) -> (i64, i64) {
        // (n + 2p - k) / s + 1 per layer.
        let down = |n: i64, k: i64, s: i64, p: i64| (n + 2 * p - k) / s + 1;
        match self {
            EncoderKind::Resnet18 | EncoderKind::Resnet34 => {
                let f = |n: i64| {
                    let mut n = down(n, 7, 2, 3); // conv1
                    n = down(n, 3, 2, 1); // maxpool
                    for _ in 0..3 {
                        n = down(n, 3, 2, 1); // layer2..4
                    }
                    n
                };
                (f(h), f(w))
            }
            EncoderKind::SmallCnn => {
                let f = |n: i64| down(down(n, 3, 2, 1), 3, 2, 1);
                (f(h), f(w))
            }
            EncoderKind::SmallCnn8 => {
                let f = |n: i64| down(down(down(n, 3, 2, 1), 3, 2, 1), 3, 2, 1);
                (f(h), f(w))
            }
        }
    }
}

/// How the proprioceptive state becomes its token.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", tag = "kind")]
pub enum ProprioEncoder {
    /// The paper's lightweight MLP: Linear(P, hidden), ReLU, Linear(hidden, D).
    Mlp {
        /// Hidden width.
        hidden: i64,
    },
    /// LeRobot's single linear projection Linear(P, D).
    Linear,
}

/// One camera view, in token order.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct CameraConfig {
    /// The camera's name (`overhead`, `wrist_left`, ...), as observations name it.
    pub name: String,
    /// Image height, pixels.
    pub height: i64,
    /// Image width, pixels.
    pub width: i64,
    /// Whether a mask encoder reads this view's object mask (the masks of masked views come in
    /// config order).
    pub masked: bool,
}

/// Reduced precision for inference on CUDA (ignored on the CPU, where it is always fp32).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Precision {
    /// fp32 everywhere.
    #[default]
    F32,
    /// libtorch's CUDA autocast (fp16 matrix products and convolutions, fp32 reductions), as
    /// `tch::autocast` enables it.
    AutocastF16,
    /// Weights and inputs cast to bf16 (outputs cast back to fp32).
    Bf16,
}

/// The VCA network: per-view image encoders, mask encoders on the masked views, a proprio
/// token, ACT's transformer and CVAE.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VcaConfig {
    /// The configuration's name (informational).
    pub name: String,
    /// The views, in token order (at least one).
    pub cameras: Vec<CameraConfig>,
    /// The per-view image trunk (each view has its own weights).
    pub image_encoder: EncoderKind,
    /// The mask trunk (1-channel input), one per masked view. Its feature map must have the
    /// image trunk's size (checked by [`VcaConfig::validate`]).
    pub mask_encoder: EncoderKind,
    /// Proprio dimension (29 for two arms with rt-core's features).
    pub proprio_dim: i64,
    /// The proprio token's encoder.
    pub proprio_encoder: ProprioEncoder,
    /// Action dimension.
    pub action_dim: i64,
    /// Actions per chunk (decoder queries), K.
    pub chunk_size: i64,
    /// Token width D.
    pub dim_model: i64,
    /// Attention heads (divides D).
    pub n_heads: i64,
    /// Feed-forward hidden width.
    pub dim_feedforward: i64,
    /// Feed-forward activation.
    pub feedforward_activation: Activation,
    /// Pre-norm transformer layers.
    pub pre_norm: bool,
    /// Transformer encoder layers.
    pub n_encoder_layers: usize,
    /// Transformer decoder layers.
    pub n_decoder_layers: usize,
    /// CVAE latent width.
    pub latent_dim: i64,
    /// CVAE encoder layers.
    pub n_vae_encoder_layers: usize,
    /// Weight of the KL term in the training loss.
    pub kl_weight: f64,
    /// Inference device: `auto`, `cpu`, `cuda`, `cuda:N`.
    pub device: String,
    /// Inference precision on CUDA.
    #[serde(default)]
    pub precision: Precision,
    /// A second head beside the action head (`handover_head`, D -> 1 per action query): the
    /// logit that the action belongs to a handover between the arms, trained on the recorded
    /// `Action.handover` flags; the chunk's `handover` flag is its first action's. Off in the
    /// paper's configuration (and in checkpoints written before it existed).
    #[serde(default)]
    pub handover_head: bool,
}

impl VcaConfig {
    /// A named configuration (see the module table).
    pub fn named(name: &str) -> Result<Self, VcaConfigError> {
        let paper_cameras = |masked: bool| {
            ["overhead", "wrist_left", "wrist_right"]
                .into_iter()
                .enumerate()
                .map(|(i, n)| CameraConfig {
                    name: n.into(),
                    height: 480,
                    width: 640,
                    masked: masked && i == 0,
                })
                .collect()
        };
        let paper = |masked: bool| VcaConfig {
            name: name.into(),
            cameras: paper_cameras(masked),
            image_encoder: EncoderKind::Resnet34,
            mask_encoder: EncoderKind::Resnet18,
            proprio_dim: 29,
            proprio_encoder: ProprioEncoder::Mlp { hidden: 256 },
            action_dim: 14,
            chunk_size: 100,
            dim_model: 512,
            n_heads: 8,
            dim_feedforward: 3200,
            feedforward_activation: Activation::Relu,
            pre_norm: false,
            n_encoder_layers: 4,
            n_decoder_layers: 1,
            latent_dim: 32,
            n_vae_encoder_layers: 4,
            kl_weight: 10.0,
            device: "auto".into(),
            precision: Precision::F32,
            handover_head: false,
        };
        let small = |masked: bool| VcaConfig {
            name: name.into(),
            cameras: vec![CameraConfig {
                name: "overhead".into(),
                height: 32,
                width: 32,
                masked,
            }],
            image_encoder: EncoderKind::SmallCnn,
            mask_encoder: EncoderKind::SmallCnn,
            proprio_dim: 2,
            proprio_encoder: ProprioEncoder::Mlp { hidden: 32 },
            action_dim: 2,
            chunk_size: 4,
            dim_model: 64,
            n_heads: 4,
            dim_feedforward: 128,
            feedforward_activation: Activation::Relu,
            pre_norm: false,
            n_encoder_layers: 2,
            n_decoder_layers: 1,
            latent_dim: 8,
            n_vae_encoder_layers: 1,
            kl_weight: 10.0,
            device: "cpu".into(),
            precision: Precision::F32,
            handover_head: false,
        };
        match name {
            "vca" => Ok(paper(true)),
            "vca-nomask" => Ok(paper(false)),
            "vca-small" => Ok(small(true)),
            "vca-nomask-small" => Ok(small(false)),
            other => Err(VcaConfigError::UnknownName(other.into())),
        }
    }

    /// This configuration's architecture fitted to a robot: one view per camera of `cameras`
    /// (the robot config's order and names), each `width x height` pixels (`resolution`; by
    /// default this configuration's first view's size), the mask on `masked_camera` when this
    /// configuration reads masks, and the recorded `proprio_dim` and `action_dim`. Errors name
    /// what does not fit (no camera, a masked camera the robot lacks, sizes the trunks cannot
    /// take).
    pub fn fitted(
        &self,
        cameras: &[String],
        masked_camera: &str,
        resolution: Option<(u32, u32)>,
        proprio_dim: usize,
        action_dim: usize,
    ) -> Result<VcaConfig, VcaConfigError> {
        let Some(first) = self.cameras.first() else {
            return Err(VcaConfigError::Invalid(format!(
                "{} has no camera",
                self.name
            )));
        };
        if cameras.is_empty() {
            return Err(VcaConfigError::Invalid(
                "the robot has no camera ([[camera]] tables)".into(),
            ));
        }
        let masked = self.has_masks();
        if masked && !cameras.iter().any(|c| c == masked_camera) {
            return Err(VcaConfigError::Invalid(format!(
                "the masked camera {masked_camera:?} (the tracker's, [ml] tracker_camera) is not \
                 one of the robot's cameras: {}",
                cameras.join(", ")
            )));
        }
        let (width, height) = resolution.map_or((first.width, first.height), |(w, h)| {
            (i64::from(w), i64::from(h))
        });
        let fitted = VcaConfig {
            cameras: cameras
                .iter()
                .map(|name| CameraConfig {
                    name: name.clone(),
                    height,
                    width,
                    masked: masked && name == masked_camera,
                })
                .collect(),
            proprio_dim: proprio_dim as i64,
            action_dim: action_dim as i64,
            ..self.clone()
        };
        fitted.validate()?;
        Ok(fitted)
    }

    /// Checks the rules the network relies on.
    pub fn validate(&self) -> Result<(), VcaConfigError> {
        let invalid = |m: String| Err(VcaConfigError::Invalid(m));
        if self.cameras.is_empty() {
            return invalid("at least one camera view".into());
        }
        for c in &self.cameras {
            if c.height < 8 || c.width < 8 {
                return invalid(format!("camera {} is smaller than 8x8", c.name));
            }
            let img = self.image_encoder.feature_size(c.height, c.width);
            let mask = self.mask_encoder.feature_size(c.height, c.width);
            if c.masked && img != mask {
                return invalid(format!(
                    "camera {}: image features {img:?} and mask features {mask:?} differ in size",
                    c.name
                ));
            }
        }
        let mut names: Vec<&str> = self.cameras.iter().map(|c| c.name.as_str()).collect();
        names.sort_unstable();
        if names.windows(2).any(|w| w[0] == w[1]) {
            return invalid("camera names must be unique".into());
        }
        if self.proprio_dim <= 0 || self.action_dim <= 0 || self.chunk_size <= 0 {
            return invalid("proprio_dim, action_dim and chunk_size must be positive".into());
        }
        if self.dim_model <= 0 || self.n_heads <= 0 || self.dim_model % self.n_heads != 0 {
            return invalid(format!(
                "dim_model ({}) must be a positive multiple of n_heads ({})",
                self.dim_model, self.n_heads
            ));
        }
        if self.dim_model % 4 != 0 {
            return invalid("dim_model must be a multiple of 4 (2-D sinusoidal embedding)".into());
        }
        if let ProprioEncoder::Mlp { hidden } = self.proprio_encoder
            && hidden <= 0
        {
            return invalid("the proprio MLP needs a positive hidden width".into());
        }
        if self.latent_dim <= 0 || self.n_decoder_layers == 0 {
            return invalid("latent_dim and n_decoder_layers must be positive".into());
        }
        self.device
            .parse::<crate::device::DeviceRequest>()
            .map_err(|e| VcaConfigError::Invalid(e.to_string()))?;
        Ok(())
    }

    /// The views with a mask encoder, in config order.
    pub fn masked_cameras(&self) -> impl Iterator<Item = &CameraConfig> {
        self.cameras.iter().filter(|c| c.masked)
    }

    /// Whether the model has at least one mask encoder.
    pub fn has_masks(&self) -> bool {
        self.masked_cameras().next().is_some()
    }

    /// Encoder tokens per sample: latent, proprio, then h*w per view and per masked view.
    pub fn n_tokens(&self) -> i64 {
        let view = |c: &CameraConfig| {
            let (h, w) = self.image_encoder.feature_size(c.height, c.width);
            h * w
        };
        2 + self.cameras.iter().map(view).sum::<i64>()
            + self.masked_cameras().map(view).sum::<i64>()
    }

    /// The transformer settings as ACT's config, for the shared encoder/decoder layers (the
    /// features describe the proprio and the action so the CVAE encoder is built alike).
    pub(crate) fn transformer_config(&self) -> ActConfig {
        ActConfig {
            input_features: Features(vec![(
                crate::policy::act::config::OBS_STATE.into(),
                Feature {
                    kind: FeatureType::State,
                    shape: vec![self.proprio_dim],
                },
            )]),
            output_features: Features(vec![(
                crate::policy::act::config::ACTION.into(),
                Feature {
                    kind: FeatureType::Action,
                    shape: vec![self.action_dim],
                },
            )]),
            chunk_size: self.chunk_size as usize,
            n_action_steps: self.chunk_size as usize,
            pre_norm: self.pre_norm,
            dim_model: self.dim_model,
            n_heads: self.n_heads,
            dim_feedforward: self.dim_feedforward,
            feedforward_activation: self.feedforward_activation,
            n_encoder_layers: self.n_encoder_layers,
            n_decoder_layers: self.n_decoder_layers,
            latent_dim: self.latent_dim,
            n_vae_encoder_layers: self.n_vae_encoder_layers,
            kl_weight: self.kl_weight,
            // VCA trains without dropout (the paper's recipe as this trainer runs it); its
            // forward passes are eval mode anyway.
            dropout: 0.0,
            ..ActConfig::default()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn named_configs_are_valid_and_round_trip_through_json() {
        for name in NAMES {
            let c = VcaConfig::named(name).unwrap();
            c.validate().unwrap();
            let json = serde_json::to_string_pretty(&c).unwrap();
            let back: VcaConfig = serde_json::from_str(&json).unwrap();
            assert_eq!(back, c);
        }
        assert!(VcaConfig::named("vca").unwrap().has_masks());
        assert!(!VcaConfig::named("vca-nomask").unwrap().has_masks());
        assert!(matches!(
            VcaConfig::named("vca-large"),
            Err(VcaConfigError::UnknownName(_))
        ));
    }

    #[test]
    fn feature_sizes_follow_the_convolution_arithmetic() {
        // torchvision: 480x640 -> 15x20 at layer4; 224 -> 7.
        assert_eq!(EncoderKind::Resnet34.feature_size(480, 640), (15, 20));
        assert_eq!(EncoderKind::Resnet18.feature_size(224, 225), (7, 8));
        assert_eq!(EncoderKind::SmallCnn.feature_size(32, 30), (8, 8));
        assert_eq!(EncoderKind::SmallCnn8.feature_size(48, 64), (6, 8));
        // vca: 2 + 3 views x 300 + 1 mask x 300.
        assert_eq!(VcaConfig::named("vca").unwrap().n_tokens(), 2 + 4 * 300);
        assert_eq!(
            VcaConfig::named("vca-small").unwrap().n_tokens(),
            2 + 2 * 64
        );
    }

    #[test]
    fn mismatched_mask_features_are_refused() {
        let mut c = VcaConfig::named("vca-small").unwrap();
        c.mask_encoder = EncoderKind::Resnet18;
        assert!(matches!(c.validate(), Err(VcaConfigError::Invalid(_))));
        let mut c = VcaConfig::named("vca-small").unwrap();
        c.cameras.push(c.cameras[0].clone());
        assert!(c.validate().is_err());
        let mut c = VcaConfig::named("vca-small").unwrap();
        c.device = "tpu".into();
        assert!(c.validate().is_err());
    }
}
