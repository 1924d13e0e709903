//! The ACT configuration: the fields of LeRobot's `ACTConfig` (lerobot 0.4,
//! `policies/act/configuration_act.py`) that shape the network, read from the `config.json` that
//! LeRobot's `save_pretrained` writes. Unknown fields (optimiser settings, hub metadata) are
//! ignored; missing ones take LeRobot's defaults.
//!
//! The named configuration `act-lerobot` is [`ActConfig::lerobot_default`]: LeRobot's defaults with
//! one camera `observation.images.top` (3x480x640), a 14-D state and 14-D actions.

use std::collections::BTreeMap;
use std::fmt;
use std::path::Path;

use serde::de::{MapAccess, Visitor};
use serde::{Deserialize, Deserializer, Serialize, Serializer};

/// The state observation key (LeRobot's `OBS_STATE`).
pub const OBS_STATE: &str = "observation.state";
/// The environment state observation key (LeRobot's `OBS_ENV_STATE`).
pub const OBS_ENV_STATE: &str = "observation.environment_state";
/// The action key (LeRobot's `ACTION`).
pub const ACTION: &str = "action";

/// What a configuration cannot be.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// config.json could not be read.
    #[error("cannot read {path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// Why.
        source: std::io::Error,
    },
    /// config.json is not an ACT configuration.
    #[error("{path} is not a LeRobot ACT config: {source}")]
    Json {
        /// The file.
        path: String,
        /// Why.
        source: serde_json::Error,
    },
    /// The `type` field names another policy.
    #[error("config type is {0:?}, not \"act\"")]
    NotAct(String),
    /// A rule of LeRobot's `ACTConfig.__post_init__`/`validate_features`, or a feature this
    /// implementation does not have.
    #[error("invalid ACT config: {0}")]
    Invalid(String),
}

/// LeRobot's `FeatureType`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "UPPERCASE")]
pub enum FeatureType {
    /// Proprioception (`observation.state`).
    State,
    /// A camera image, (C, H, W).
    Visual,
    /// Environment state (`observation.environment_state`).
    Env,
    /// The action.
    Action,
    /// Reward (unused by ACT).
    Reward,
    /// Language (unused by ACT).
    Language,
}

/// LeRobot's `PolicyFeature`: a type and a shape without the batch dimension.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Feature {
    /// What the feature is.
    #[serde(rename = "type")]
    pub kind: FeatureType,
    /// Its shape, e.g. `[14]` or `[3, 480, 640]`.
    pub shape: Vec<i64>,
}

/// Features by key, in the order of the JSON object (LeRobot's dicts keep insertion order, and
/// the order of the cameras is the order of their tokens).
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Features(pub Vec<(String, Feature)>);

impl Features {
    /// The feature named `key`.
    pub fn get(&self, key: &str) -> Option<&Feature> {
        self.0.iter().find(|(k, _)| k == key).map(|(_, f)| f)
    }

    /// Features of one type, in order.
    pub fn of_kind(&self, kind: FeatureType) -> impl Iterator<Item = (&str, &Feature)> {
        self.0
            .iter()
            .filter(move |(_, f)| f.kind == kind)
            .map(|(k, f)| (k.as_str(), f))
    }
}

impl Serialize for Features {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_map(self.0.iter().map(|(k, v)| (k, v)))
    }
}

impl<'de> Deserialize<'de> for Features {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct Ordered;
        impl<'de> Visitor<'de> for Ordered {
            type Value = Features;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str("a map of feature name to {type, shape}")
            }
            fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Features, A::Error> {
                let mut out = Vec::new();
                while let Some((k, v)) = map.next_entry::<String, Feature>()? {
                    out.push((k, v));
                }
                Ok(Features(out))
            }
        }
        d.deserialize_map(Ordered)
    }
}

/// The torchvision ResNet ACT uses as its backbone.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum VisionBackbone {
    /// ResNet-18 (BasicBlock x [2, 2, 2, 2]).
    Resnet18,
    /// ResNet-34 (BasicBlock x [3, 4, 6, 3]).
    Resnet34,
}

/// The activation of the transformer's feed-forward layers.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Activation {
    /// ReLU (LeRobot's default).
    Relu,
    /// GELU (exact, erf).
    Gelu,
}

/// The fields of LeRobot's `ACTConfig` that matter to the network, with LeRobot's defaults.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct ActConfig {
    /// Policy type; `"act"`.
    #[serde(rename = "type")]
    pub policy_type: String,
    /// Observation steps; LeRobot's ACT handles only 1.
    pub n_obs_steps: usize,
    /// Inputs: `observation.state` (STATE), `observation.environment_state` (ENV), cameras
    /// (VISUAL, (3, H, W)).
    pub input_features: Features,
    /// Outputs: `action` (ACTION).
    pub output_features: Features,
    /// How each feature type is normalised (`MEAN_STD`, `MIN_MAX`, `IDENTITY`, ...), by
    /// `FeatureType` name.
    pub normalization_mapping: BTreeMap<String, String>,
    /// Actions per chunk (decoder queries).
    pub chunk_size: usize,
    /// Actions executed per chunk.
    pub n_action_steps: usize,
    /// The image backbone.
    pub vision_backbone: VisionBackbone,
    /// torchvision weights name the backbone was initialised from (informational here: the
    /// checkpoint holds the weights).
    pub pretrained_backbone_weights: Option<String>,
    /// Dilation instead of stride in layer4 (torchvision's BasicBlock refuses it, so ResNet-18/34
    /// with `true` cannot be built by LeRobot either).
    pub replace_final_stride_with_dilation: bool,
    /// Pre-norm transformer layers (and a final encoder LayerNorm).
    pub pre_norm: bool,
    /// Token width.
    pub dim_model: i64,
    /// Attention heads.
    pub n_heads: i64,
    /// Hidden width of the feed-forward layers.
    pub dim_feedforward: i64,
    /// Feed-forward activation.
    pub feedforward_activation: Activation,
    /// Transformer encoder layers.
    pub n_encoder_layers: usize,
    /// Transformer decoder layers.
    pub n_decoder_layers: usize,
    /// Train with the CVAE objective (builds the VAE encoder).
    pub use_vae: bool,
    /// Latent width.
    pub latent_dim: i64,
    /// VAE encoder layers.
    pub n_vae_encoder_layers: usize,
    /// Temporal ensembling coefficient (rt-core executes chunks; kept for completeness).
    pub temporal_ensemble_coeff: Option<f64>,
    /// Dropout (training only).
    pub dropout: f64,
    /// KL weight (training only).
    pub kl_weight: f64,
}

impl Default for ActConfig {
    fn default() -> Self {
        ActConfig {
            policy_type: "act".into(),
            n_obs_steps: 1,
            input_features: Features::default(),
            output_features: Features::default(),
            normalization_mapping: ["VISUAL", "STATE", "ACTION"]
                .into_iter()
                .map(|k| (k.to_owned(), "MEAN_STD".to_owned()))
                .collect(),
            chunk_size: 100,
            n_action_steps: 100,
            vision_backbone: VisionBackbone::Resnet18,
            pretrained_backbone_weights: None,
            replace_final_stride_with_dilation: false,
            pre_norm: false,
            dim_model: 512,
            n_heads: 8,
            dim_feedforward: 3200,
            feedforward_activation: Activation::Relu,
            n_encoder_layers: 4,
            n_decoder_layers: 1,
            use_vae: true,
            latent_dim: 32,
            n_vae_encoder_layers: 4,
            temporal_ensemble_coeff: None,
            dropout: 0.1,
            kl_weight: 10.0,
        }
    }
}

impl ActConfig {
    /// The `act-lerobot` configuration: LeRobot's defaults, one camera
    /// `observation.images.top` of 3x480x640, state 14, action 14, chunk 100.
    pub fn lerobot_default() -> Self {
        ActConfig {
            input_features: Features(vec![
                (
                    OBS_STATE.into(),
                    Feature {
                        kind: FeatureType::State,
                        shape: vec![14],
                    },
                ),
                (
                    "observation.images.top".into(),
                    Feature {
                        kind: FeatureType::Visual,
                        shape: vec![3, 480, 640],
                    },
                ),
            ]),
            output_features: Features(vec![(
                ACTION.into(),
                Feature {
                    kind: FeatureType::Action,
                    shape: vec![14],
                },
            )]),
            ..ActConfig::default()
        }
    }

    /// This configuration's architecture with the features of a robot: one image feature
    /// `observation.images.<camera>` of (3, height, width) per camera of `cameras` (name,
    /// width, height; in that order), `observation.state` of `state_dim` values and `action`
    /// of `action_dim`.
    pub fn fitted(
        &self,
        cameras: &[(String, i64, i64)],
        state_dim: i64,
        action_dim: i64,
    ) -> Result<Self, ConfigError> {
        let feature = |kind, shape| Feature { kind, shape };
        let mut inputs = vec![(
            OBS_STATE.to_owned(),
            feature(FeatureType::State, vec![state_dim]),
        )];
        inputs.extend(cameras.iter().map(|(name, w, h)| {
            (
                format!("observation.images.{name}"),
                feature(FeatureType::Visual, vec![3, *h, *w]),
            )
        }));
        let fitted = ActConfig {
            input_features: Features(inputs),
            output_features: Features(vec![(
                ACTION.to_owned(),
                feature(FeatureType::Action, vec![action_dim]),
            )]),
            ..self.clone()
        };
        fitted.validate()?;
        Ok(fitted)
    }

    /// The named configurations: `act-lerobot` ([`ActConfig::lerobot_default`]).
    pub fn named(name: &str) -> Result<Self, ConfigError> {
        match name {
            "act-lerobot" => Ok(Self::lerobot_default()),
            other => Err(ConfigError::Invalid(format!(
                "no configuration named {other:?} (known: act-lerobot)"
            ))),
        }
    }

    /// Reads LeRobot's `config.json` and checks it.
    pub fn from_json_file(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
            path: path.display().to_string(),
            source,
        })?;
        let config: ActConfig =
            serde_json::from_str(&text).map_err(|source| ConfigError::Json {
                path: path.display().to_string(),
                source,
            })?;
        config.validate()?;
        Ok(config)
    }

    /// LeRobot's construction-time rules, plus what this implementation supports.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let invalid = |m: String| Err(ConfigError::Invalid(m));
        if self.policy_type != "act" {
            return Err(ConfigError::NotAct(self.policy_type.clone()));
        }
        if self.n_action_steps > self.chunk_size {
            return invalid(format!(
                "n_action_steps ({}) > chunk_size ({})",
                self.n_action_steps, self.chunk_size
            ));
        }
        if self.n_obs_steps != 1 {
            return invalid(format!("n_obs_steps must be 1, got {}", self.n_obs_steps));
        }
        if self.chunk_size == 0 || self.dim_model <= 0 || self.n_heads <= 0 {
            return invalid("chunk_size, dim_model and n_heads must be positive".into());
        }
        if self.dim_model % self.n_heads != 0 {
            return invalid(format!(
                "dim_model ({}) is not a multiple of n_heads ({})",
                self.dim_model, self.n_heads
            ));
        }
        if self.dim_model % 4 != 0 {
            return invalid(format!(
                "dim_model ({}) must be a multiple of 4 for the 2-D sinusoidal embedding",
                self.dim_model
            ));
        }
        if self.replace_final_stride_with_dilation {
            return invalid(
                "replace_final_stride_with_dilation: torchvision's BasicBlock (resnet18/34) does \
                 not support dilation"
                    .into(),
            );
        }
        if self.image_features().next().is_none() && self.env_state_dim().is_none() {
            return invalid(
                "you must provide at least one image or the environment state among the inputs"
                    .into(),
            );
        }
        for (key, f) in self.image_features() {
            if f.shape.len() != 3 || f.shape[0] != 3 {
                return invalid(format!("camera {key} must be (3, H, W), got {:?}", f.shape));
            }
        }
        for (what, dim) in [
            ("state", self.state_dim()),
            ("env state", self.env_state_dim()),
        ] {
            if dim.is_some_and(|d| d <= 0) {
                return invalid(format!("{what} dimension must be positive"));
            }
        }
        match self.output_features.get(ACTION) {
            Some(f) if f.kind == FeatureType::Action && f.shape.len() == 1 && f.shape[0] > 0 => {}
            _ => return invalid("output_features needs `action` of shape [D]".into()),
        }
        Ok(())
    }

    /// The cameras, in token order: (key, (3, H, W)).
    pub fn image_features(&self) -> impl Iterator<Item = (&str, &Feature)> {
        self.input_features.of_kind(FeatureType::Visual)
    }

    /// The state dimension, if `observation.state` is a STATE input.
    pub fn state_dim(&self) -> Option<i64> {
        self.input_features
            .get(OBS_STATE)
            .filter(|f| f.kind == FeatureType::State)
            .and_then(|f| f.shape.first().copied())
    }

    /// The environment state dimension, if `observation.environment_state` is an ENV input.
    pub fn env_state_dim(&self) -> Option<i64> {
        self.input_features
            .get(OBS_ENV_STATE)
            .filter(|f| f.kind == FeatureType::Env)
            .and_then(|f| f.shape.first().copied())
    }

    /// The action dimension.
    pub fn action_dim(&self) -> i64 {
        self.output_features
            .get(ACTION)
            .and_then(|f| f.shape.first().copied())
            .unwrap_or(0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_lerobot_json_keeping_camera_order_and_defaults() {
        let json = r#"{"type": "act", "n_obs_steps": 1, "device": "cpu",
            "normalization_mapping": {"VISUAL": "MEAN_STD", "STATE": "MIN_MAX", "ACTION": "MEAN_STD"},
            "input_features": {
              "observation.state": {"type": "STATE", "shape": [6]},
              "observation.images.wrist": {"type": "VISUAL", "shape": [3, 96, 128]},
              "observation.images.front": {"type": "VISUAL", "shape": [3, 96, 128]}},
            "output_features": {"action": {"type": "ACTION", "shape": [7]}},
            "chunk_size": 20, "n_action_steps": 20, "dim_model": 64, "n_heads": 4,
            "optimizer_lr": 1e-5}"#;
        let c: ActConfig = serde_json::from_str(json).unwrap();
        c.validate().unwrap();
        let cams: Vec<&str> = c.image_features().map(|(k, _)| k).collect();
        assert_eq!(
            cams,
            ["observation.images.wrist", "observation.images.front"]
        );
        assert_eq!((c.state_dim(), c.action_dim()), (Some(6), 7));
        assert_eq!(c.n_decoder_layers, 1);
        assert_eq!(c.dim_feedforward, 3200);
        assert!(c.use_vae && !c.pre_norm);
        assert_eq!(c.normalization_mapping["STATE"], "MIN_MAX");
    }

    #[test]
    fn act_lerobot_is_lerobot_s_default_and_round_trips() {
        let c = ActConfig::named("act-lerobot").unwrap();
        assert_eq!((c.chunk_size, c.dim_model, c.n_heads), (100, 512, 8));
        assert_eq!(
            (c.n_encoder_layers, c.n_decoder_layers, c.latent_dim),
            (4, 1, 32)
        );
        assert_eq!(c.image_features().next().unwrap().1.shape, [3, 480, 640]);
        let back: ActConfig = serde_json::from_str(&serde_json::to_string(&c).unwrap()).unwrap();
        assert_eq!(back, c);
        assert!(ActConfig::named("vca-large").is_err());
    }

    #[test]
    fn refuses_what_lerobot_refuses() {
        let mut c = ActConfig::lerobot_default();
        c.validate().unwrap();
        c.n_action_steps = 101;
        assert!(
            c.validate()
                .unwrap_err()
                .to_string()
                .contains("n_action_steps")
        );
        let mut c = ActConfig::lerobot_default();
        c.n_heads = 7;
        assert!(c.validate().is_err());
        let mut c = ActConfig::lerobot_default();
        c.input_features.0.retain(|(k, _)| k == OBS_STATE);
        assert!(
            c.validate()
                .unwrap_err()
                .to_string()
                .contains("at least one image")
        );
        let mut c = ActConfig::lerobot_default();
        c.policy_type = "diffusion".into();
        assert!(matches!(c.validate(), Err(ConfigError::NotAct(_))));
    }
}
