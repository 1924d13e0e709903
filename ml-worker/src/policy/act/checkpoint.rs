//! LeRobot ACT policy directories, as lerobot 0.4's `save_pretrained` writes them:
//!
//! ```text
//! config.json                                     ACTConfig (see config.rs)
//! model.safetensors                               the state dict of ACTPolicy (keys `model.*`)
//! policy_preprocessor.json                        {"name", "steps": [{"registry_name", "config",
//!                                                   "state_file"?}, ...]}
//! policy_preprocessor_step_3_normalizer_processor.safetensors    stats, "<feature>.<stat>"
//! policy_postprocessor.json
//! policy_postprocessor_step_0_unnormalizer_processor.safetensors
//! ```
//!
//! The preprocessor's steps are `rename_observations_processor` (its `rename_map` is applied),
//! `to_batch_processor` and `device_processor` (no-ops here: inputs are batched tensors on the
//! policy's device) and `normalizer_processor`; the postprocessor has `unnormalizer_processor`
//! and `device_processor`. The (un)normaliser is LeRobot's `_NormalizationMixin`: per feature,
//! the mode of its type in `norm_map`; a feature without stats, or in `IDENTITY` mode, passes
//! unchanged; `MEAN_STD` is `(x - mean) / (std + eps)` and `x * std + mean` back; `MIN_MAX`,
//! `QUANTILES` (q01/q99) and `QUANTILE10` (q10/q90) map `[lo, hi]` to `[-1, 1]` (a zero range
//! becomes eps). Stats broadcast as stored (images: (3, 1, 1)).
//!
//! [`LerobotAct::save`] writes the same layout (our export format *is* LeRobot's), so LeRobot
//! loads what we write; tests/lerobot_parity.rs checks both directions.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use serde::Deserialize;
use tch::{Device, Kind, TchError, Tensor, nn};

use super::backbone::InferenceOptions;
use super::config::{
    ACTION, ActConfig, ConfigError, FeatureType, Features, OBS_ENV_STATE, OBS_STATE,
};
use super::model::{Act, ActInputs, StateDictError, load_state_dict, new_lerobot_act};

/// File names in a LeRobot policy directory.
pub const CONFIG_FILE: &str = "config.json";
/// The weights.
pub const WEIGHTS_FILE: &str = "model.safetensors";
/// The input pipeline.
pub const PREPROCESSOR_FILE: &str = "policy_preprocessor.json";
/// The output pipeline.
pub const POSTPROCESSOR_FILE: &str = "policy_postprocessor.json";

/// Why a policy directory cannot be loaded or run.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    /// config.json.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// A file could not be read.
    #[error("cannot read {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// A processor JSON is malformed.
    #[error("{path}: {source}")]
    Json {
        /// The file.
        path: PathBuf,
        /// Why.
        source: serde_json::Error,
    },
    /// A processor step this loader does not know.
    #[error("{file}: unsupported processor step {step:?}")]
    UnsupportedStep {
        /// The JSON file.
        file: String,
        /// The step's registry name or class.
        step: String,
    },
    /// A normalisation mode this loader does not know, or stats it needs are absent.
    #[error("{feature}: {message}")]
    Normalization {
        /// The feature key.
        feature: String,
        /// What is wrong.
        message: String,
    },
    /// A safetensors file could not be read.
    #[error("{path}: {source}")]
    Safetensors {
        /// The file.
        path: PathBuf,
        /// Why.
        source: TchError,
    },
    /// model.safetensors does not fit the config.
    #[error("{path}: {source}")]
    StateDict {
        /// The file.
        path: PathBuf,
        /// Which keys or shapes.
        source: StateDictError,
    },
    /// An input the config needs is absent.
    #[error("observation lacks {0}")]
    MissingInput(String),
    /// An input of the wrong shape.
    #[error("{key}: shape {found:?}, expected (B, {expected:?})")]
    InputShape {
        /// The key.
        key: String,
        /// (C, H, W) or (D,).
        expected: Vec<i64>,
        /// What came.
        found: Vec<i64>,
    },
    /// Inputs with different batch sizes.
    #[error("inputs have different batch sizes: {0:?}")]
    BatchMismatch(Vec<(String, i64)>),
    /// An input with NaN or infinite values.
    #[error("{0} has non-finite values")]
    NonFinite(String),
}

#[derive(Debug, Deserialize)]
struct PipelineJson {
    steps: Vec<StepJson>,
}

#[derive(Debug, Deserialize)]
struct StepJson {
    registry_name: Option<String>,
    class: Option<String>,
    #[serde(default)]
    config: serde_json::Value,
    state_file: Option<String>,
}

#[derive(Debug, Deserialize)]
struct NormalizerJson {
    #[serde(default = "default_eps")]
    eps: f64,
    features: Features,
    norm_map: BTreeMap<String, String>,
    normalize_observation_keys: Option<Vec<String>>,
}

fn default_eps() -> f64 {
    1e-8
}

/// LeRobot's normalisation modes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Mode {
    MeanStd,
    MinMax,
    Quantiles,
    Quantile10,
}

/// One feature's transform: `norm(x) = (x - shift) / denom`, `unnorm(x) = x * scale + shift`
/// for mean/std; the range modes are `2 (x - lo) / denom - 1` and `(x + 1) / 2 * denom + lo`.
#[derive(Debug)]
struct FeatureNorm {
    mode: Mode,
    /// mean or lo.
    a: Tensor,
    /// std or (hi - lo, zero replaced by eps).
    b: Tensor,
    eps: f64,
}

impl FeatureNorm {
    fn normalize(&self, x: &Tensor) -> Tensor {
        match self.mode {
            Mode::MeanStd => (x - &self.a) / (&self.b + self.eps),
            _ => (x - &self.a) * 2.0 / &self.b - 1.0,
        }
    }

    fn unnormalize(&self, x: &Tensor) -> Tensor {
        match self.mode {
            Mode::MeanStd => x * &self.b + &self.a,
            Mode::MinMax => (x + 1.0) / 2.0 * &self.b + &self.a,
            _ => (x + 1.0) * &self.b / 2.0 + &self.a,
        }
    }
}

/// LeRobot's `NormalizerProcessorStep` / `UnnormalizerProcessorStep` with its stats.
#[derive(Debug, Default)]
pub struct Normalizer {
    by_key: HashMap<String, FeatureNorm>,
    /// The step's `config` as LeRobot writes it (eps, features, norm_map, ...).
    step_config: serde_json::Value,
    /// The stats as stored, `"<feature>.<stat>"`, on the CPU.
    stats: Vec<(String, Tensor)>,
}

impl Normalizer {
    /// From a step's `config` and its stats (`"<feature>.<stat>"` tensors).
    fn from_step(
        config: &serde_json::Value,
        stats: Vec<(String, Tensor)>,
        file: &Path,
        device: Device,
    ) -> Result<Self, CheckpointError> {
        let cfg: NormalizerJson =
            serde_json::from_value(config.clone()).map_err(|source| CheckpointError::Json {
                path: file.to_path_buf(),
                source,
            })?;
        let mut grouped: HashMap<String, HashMap<String, Tensor>> = HashMap::new();
        for (flat, t) in &stats {
            if let Some((key, stat)) = flat.rsplit_once('.') {
                grouped
                    .entry(key.to_owned())
                    .or_default()
                    .insert(stat.to_owned(), t.to_kind(Kind::Float).to_device(device));
            }
        }
        let mut by_key = HashMap::new();
        for (key, feature) in &cfg.features.0 {
            if let Some(keys) = &cfg.normalize_observation_keys
                && feature.kind != FeatureType::Action
                && !keys.contains(key)
            {
                continue;
            }
            let type_name = serde_json::to_value(feature.kind)
                .ok()
                .and_then(|v| v.as_str().map(str::to_owned))
                .unwrap_or_default();
            let mode = match cfg.norm_map.get(&type_name).map(String::as_str) {
                None | Some("IDENTITY") => continue,
                Some("MEAN_STD") => Mode::MeanStd,
                Some("MIN_MAX") => Mode::MinMax,
                Some("QUANTILES") => Mode::Quantiles,
                Some("QUANTILE10") => Mode::Quantile10,
                Some(other) => {
                    return Err(CheckpointError::Normalization {
                        feature: key.clone(),
                        message: format!("unsupported normalization mode {other}"),
                    });
                }
            };
            // LeRobot passes a feature without stats through unchanged.
            let Some(s) = grouped.get(key) else { continue };
            let need = |name: &str| {
                s.get(name).map(Tensor::shallow_clone).ok_or_else(|| {
                    CheckpointError::Normalization {
                        feature: key.clone(),
                        message: format!("{mode:?} normalization needs the stat {name:?}"),
                    }
                })
            };
            let (a, b) = match mode {
                Mode::MeanStd => (need("mean")?, need("std")?),
                Mode::MinMax => (need("min")?, need("max")?),
                Mode::Quantiles => (need("q01")?, need("q99")?),
                Mode::Quantile10 => (need("q10")?, need("q90")?),
            };
            let b = if mode == Mode::MeanStd {
                b
            } else {
                let range = &b - &a;
                range.masked_fill(&range.eq(0.0), cfg.eps)
            };
            by_key.insert(
                key.clone(),
                FeatureNorm {
                    mode,
                    a,
                    b,
                    eps: cfg.eps,
                },
            );
        }
        Ok(Normalizer {
            by_key,
            step_config: config.clone(),
            stats: stats
                .iter()
                .map(|(k, t)| (k.clone(), t.to_device(Device::Cpu)))
                .collect(),
        })
    }

    /// A normaliser as LeRobot's `NormalizerProcessorStep(features, norm_map, stats, eps)`:
    /// `norm_map` by `FeatureType` name (`"STATE"` -> `"MEAN_STD"`), `stats` as
    /// `"<feature>.<stat>"` tensors.
    pub fn new(
        features: &Features,
        norm_map: &[(String, String)],
        eps: f64,
        stats: Vec<(String, Tensor)>,
        device: Device,
    ) -> Result<Self, CheckpointError> {
        let config = serde_json::json!({
            "eps": eps,
            "features": features,
            "norm_map": norm_map.iter().cloned().collect::<BTreeMap<String, String>>(),
        });
        Self::from_step(&config, stats, Path::new("<in memory>"), device)
    }

    /// Normalises `x` as feature `key` (unchanged when the key has no stats).
    pub fn normalize(&self, key: &str, x: &Tensor) -> Tensor {
        match self.by_key.get(key) {
            Some(n) => n.normalize(x),
            None => x.shallow_clone(),
        }
    }

    /// Unnormalises `x` as feature `key` (unchanged when the key has no stats).
    pub fn unnormalize(&self, key: &str, x: &Tensor) -> Tensor {
        match self.by_key.get(key) {
            Some(n) => n.unnormalize(x),
            None => x.shallow_clone(),
        }
    }

    /// The step config to write: as loaded, or an empty normaliser when there was none.
    fn exported_config(&self) -> serde_json::Value {
        if self.step_config.is_null() {
            serde_json::json!({"eps": default_eps(), "features": {}, "norm_map": {}})
        } else {
            self.step_config.clone()
        }
    }

    /// Whether `key` has stats.
    pub fn has(&self, key: &str) -> bool {
        self.by_key.contains_key(key)
    }
}

/// The normaliser and unnormaliser LeRobot's `make_act_pre_post_processors` sets up for
/// `config` with `stats` (flat, `"<feature>.<stat>"`): the preprocessor normalises the input
/// and output features, the postprocessor unnormalises the output ones, both by the config's
/// `normalization_mapping`.
pub fn processors(
    config: &ActConfig,
    stats: Vec<(String, Tensor)>,
    device: Device,
) -> Result<(Normalizer, Normalizer), CheckpointError> {
    let norm_map: Vec<(String, String)> = config
        .normalization_mapping
        .iter()
        .map(|(k, v)| (k.clone(), v.clone()))
        .collect();
    let every = Features(
        config
            .input_features
            .0
            .iter()
            .chain(&config.output_features.0)
            .cloned()
            .collect(),
    );
    let copy = || stats.iter().map(|(k, t)| (k.clone(), t.copy())).collect();
    Ok((
        Normalizer::new(&every, &norm_map, default_eps(), copy(), device)?,
        Normalizer::new(
            &config.output_features,
            &norm_map,
            default_eps(),
            copy(),
            device,
        )?,
    ))
}

/// Writes a LeRobot ACT policy folder as LeRobot 0.4's `save_pretrained` lays it out (see
/// [`LerobotAct::save`]): `config`, the variables of `vs` (LeRobot's keys, under `model`), the
/// preprocessor with `normalizers[0]` and the postprocessor with `normalizers[1]`.
pub fn write_policy_dir(
    dir: &Path,
    config: &ActConfig,
    vs: &nn::VarStore,
    normalizers: [&Normalizer; 2],
    rename_map: &BTreeMap<String, String>,
) -> Result<(), CheckpointError> {
    let [pre, post] = normalizers;
    let io = |path: PathBuf| move |source| CheckpointError::Io { path, source };
    std::fs::create_dir_all(dir).map_err(io(dir.to_path_buf()))?;
    let write_json = |name: &str, value: &serde_json::Value| {
        let path = dir.join(name);
        let text = serde_json::to_string_pretty(value).map_err(|source| CheckpointError::Json {
            path: path.clone(),
            source,
        })?;
        std::fs::write(&path, text).map_err(io(path))
    };
    let write_tensors = |name: &str, tensors: &[(String, Tensor)]| {
        let path = dir.join(name);
        let cpu: Vec<(String, Tensor)> = tensors
            .iter()
            .map(|(k, t)| (k.clone(), t.to_device(Device::Cpu).contiguous()))
            .collect();
        Tensor::write_safetensors(&cpu, &path)
            .map_err(|source| CheckpointError::Safetensors { path, source })
    };
    let config = serde_json::to_value(config).map_err(|source| CheckpointError::Json {
        path: dir.join(CONFIG_FILE),
        source,
    })?;
    write_json(CONFIG_FILE, &config)?;
    let mut weights: Vec<(String, Tensor)> = vs.variables().into_iter().collect();
    weights.sort_by(|a, b| a.0.cmp(&b.0));
    write_tensors(WEIGHTS_FILE, &weights)?;

    let device_step = serde_json::json!({
        "registry_name": "device_processor",
        "config": {"device": "cpu", "float_dtype": null},
    });
    let pre_state = "policy_preprocessor_step_3_normalizer_processor.safetensors";
    write_tensors(pre_state, &pre.stats)?;
    write_json(
        PREPROCESSOR_FILE,
        &serde_json::json!({
            "name": "policy_preprocessor",
            "steps": [
                {"registry_name": "rename_observations_processor",
                 "config": {"rename_map": rename_map}},
                {"registry_name": "to_batch_processor", "config": {}},
                device_step,
                {"registry_name": "normalizer_processor",
                 "config": pre.exported_config(),
                 "state_file": pre_state},
            ],
        }),
    )?;
    let post_state = "policy_postprocessor_step_0_unnormalizer_processor.safetensors";
    write_tensors(post_state, &post.stats)?;
    write_json(
        POSTPROCESSOR_FILE,
        &serde_json::json!({
            "name": "policy_postprocessor",
            "steps": [
                {"registry_name": "unnormalizer_processor",
                 "config": post.exported_config(),
                 "state_file": post_state},
                device_step,
            ],
        }),
    )
}

/// A loaded LeRobot ACT policy: network, input normaliser and output unnormaliser.
#[derive(Debug)]
pub struct LerobotAct {
    config: ActConfig,
    vs: nn::VarStore,
    model: Act,
    rename_map: BTreeMap<String, String>,
    normalizer: Normalizer,
    unnormalizer: Normalizer,
}

fn read_json<T: for<'de> Deserialize<'de>>(path: &Path) -> Result<T, CheckpointError> {
    let text = std::fs::read_to_string(path).map_err(|source| CheckpointError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    serde_json::from_str(&text).map_err(|source| CheckpointError::Json {
        path: path.to_path_buf(),
        source,
    })
}

fn read_safetensors(path: &Path) -> Result<Vec<(String, Tensor)>, CheckpointError> {
    Tensor::read_safetensors(path).map_err(|source| CheckpointError::Safetensors {
        path: path.to_path_buf(),
        source,
    })
}

/// The normaliser step of a pipeline JSON (`registry` is `normalizer_processor` or
/// `unnormalizer_processor`) and the rename map, if any.
fn read_pipeline(
    dir: &Path,
    file: &str,
    registry: &str,
    device: Device,
) -> Result<(Normalizer, BTreeMap<String, String>), CheckpointError> {
    let path = dir.join(file);
    let pipeline: PipelineJson = read_json(&path)?;
    let mut normalizer = Normalizer::default();
    let mut rename = BTreeMap::new();
    for step in &pipeline.steps {
        let name = step
            .registry_name
            .clone()
            .or_else(|| step.class.clone())
            .unwrap_or_default();
        match name.as_str() {
            "to_batch_processor" | "device_processor" => {}
            "rename_observations_processor" => {
                if let Some(map) = step.config.get("rename_map") {
                    rename = serde_json::from_value(map.clone()).map_err(|source| {
                        CheckpointError::Json {
                            path: path.clone(),
                            source,
                        }
                    })?;
                }
            }
            n if n == registry => {
                let stats = match &step.state_file {
                    Some(f) => read_safetensors(&dir.join(f))?,
                    None => Vec::new(),
                };
                normalizer = Normalizer::from_step(&step.config, stats, &path, device)?;
            }
            _ => {
                return Err(CheckpointError::UnsupportedStep {
                    file: file.to_owned(),
                    step: name,
                });
            }
        }
    }
    Ok((normalizer, rename))
}

impl LerobotAct {
    /// Loads a LeRobot ACT policy directory onto `device` (strictly: every key of
    /// model.safetensors must be a variable of the network and the reverse).
    pub fn load(dir: &Path, device: Device) -> Result<Self, CheckpointError> {
        let config = ActConfig::from_json_file(&dir.join(CONFIG_FILE))?;
        let (vs, model) = new_lerobot_act(&config, device);
        let weights = dir.join(WEIGHTS_FILE);
        load_state_dict(&vs, read_safetensors(&weights)?).map_err(|source| {
            CheckpointError::StateDict {
                path: weights,
                source,
            }
        })?;
        let (normalizer, rename_map) =
            read_pipeline(dir, PREPROCESSOR_FILE, "normalizer_processor", device)?;
        let (unnormalizer, _) =
            read_pipeline(dir, POSTPROCESSOR_FILE, "unnormalizer_processor", device)?;
        Ok(LerobotAct {
            config,
            vs,
            model,
            rename_map,
            normalizer,
            unnormalizer,
        })
    }

    /// A policy from a network made here, e.g. trained by this crate: `vs` holds `model` under
    /// `model` (as [`new_lerobot_act`] builds it), `stats` are LeRobot's flat statistics
    /// (`"<feature>.<stat>"`: `observation.state.mean` (S), `observation.images.<camera>.std`
    /// (3, 1, 1), `action.mean` (A), ...) for the config's `normalization_mapping`. The
    /// preprocessor normalises the input and output features, the postprocessor unnormalises
    /// the action, as LeRobot's `make_act_pre_post_processors` sets them up; [`LerobotAct::save`]
    /// then writes a directory LeRobot loads.
    pub fn from_parts(
        config: ActConfig,
        vs: nn::VarStore,
        model: Act,
        stats: Vec<(String, Tensor)>,
    ) -> Result<Self, CheckpointError> {
        let (normalizer, unnormalizer) = processors(&config, stats, vs.device())?;
        Ok(LerobotAct {
            config,
            vs,
            model,
            rename_map: BTreeMap::new(),
            normalizer,
            unnormalizer,
        })
    }

    /// The policy's config.
    pub fn config(&self) -> &ActConfig {
        &self.config
    }

    /// The network.
    pub fn model(&self) -> &Act {
        &self.model
    }

    /// Inference-only rewrites of the network (see [`InferenceOptions`]); saving still writes
    /// the loaded weights.
    pub fn optimize_for_inference(&mut self, options: InferenceOptions) {
        self.model.optimize_for_inference(options);
    }

    /// The device the weights are on.
    pub fn device(&self) -> Device {
        self.vs.device()
    }

    /// The input normaliser (preprocessor stats).
    pub fn normalizer(&self) -> &Normalizer {
        &self.normalizer
    }

    /// Writes the policy as LeRobot 0.4's `save_pretrained` lays it out (the module doc), so
    /// that LeRobot's `ACTPolicy.from_pretrained` and `PolicyProcessorPipeline.from_pretrained`
    /// load it: config.json (the fields of [`ActConfig`]; LeRobot fills the rest with its
    /// defaults), model.safetensors (every variable, LeRobot's keys), the two processor JSONs
    /// and their stats.
    pub fn save(&self, dir: &Path) -> Result<(), CheckpointError> {
        write_policy_dir(
            dir,
            &self.config,
            &self.vs,
            [&self.normalizer, &self.unnormalizer],
            &self.rename_map,
        )
    }

    /// The input at `key` (after LeRobot's rename map), checked against `(B, *shape)`.
    fn input<'a>(
        &self,
        obs: &'a HashMap<String, Tensor>,
        key: &str,
        shape: &[i64],
    ) -> Result<&'a Tensor, CheckpointError> {
        let t = obs
            .get(key)
            .or_else(|| {
                self.rename_map
                    .iter()
                    .find(|(_, to)| to.as_str() == key)
                    .and_then(|(from, _)| obs.get(from))
            })
            .ok_or_else(|| CheckpointError::MissingInput(key.to_owned()))?;
        let size = t.size();
        if size.len() != shape.len() + 1 || size[1..] != *shape {
            return Err(CheckpointError::InputShape {
                key: key.to_owned(),
                expected: shape.to_vec(),
                found: size,
            });
        }
        if t.isfinite().all().int64_value(&[]) == 0 {
            return Err(CheckpointError::NonFinite(key.to_owned()));
        }
        Ok(t)
    }

    /// LeRobot's `postprocessor(policy.predict_action_chunk(preprocessor(obs)))`: from raw
    /// observations (`observation.state` (B, S), each camera (B, 3, H, W) in [0, 1], ...) to
    /// actions in the dataset's units, (B, chunk_size, action_dim). No gradients are tracked.
    pub fn predict_action_chunk(
        &self,
        obs: &HashMap<String, Tensor>,
    ) -> Result<Tensor, CheckpointError> {
        let _guard = tch::no_grad_guard();
        let device = self.device();
        let prepare = |key: &str, shape: &[i64]| -> Result<Tensor, CheckpointError> {
            let t = self.input(obs, key, shape)?;
            Ok(self
                .normalizer
                .normalize(key, &t.to_device(device).to_kind(Kind::Float)))
        };
        let state = match self.config.state_dim() {
            Some(d) => Some(prepare(OBS_STATE, &[d])?),
            None => None,
        };
        let env_state = match self.config.env_state_dim() {
            Some(d) => Some(prepare(OBS_ENV_STATE, &[d])?),
            None => None,
        };
        let images = self
            .config
            .image_features()
            .map(|(key, f)| prepare(key, &f.shape))
            .collect::<Result<Vec<_>, _>>()?;
        let mut batch: Vec<(String, i64)> = Vec::new();
        for (key, t) in [
            (OBS_STATE, state.as_ref()),
            (OBS_ENV_STATE, env_state.as_ref()),
        ]
        .into_iter()
        .filter_map(|(k, t)| Some((k, t?)))
        .chain(self.config.image_features().map(|(k, _)| k).zip(&images))
        {
            batch.push((key.to_owned(), t.size()[0]));
        }
        if batch.windows(2).any(|w| w[0].1 != w[1].1) {
            return Err(CheckpointError::BatchMismatch(batch));
        }
        let actions = self.model.forward(&ActInputs {
            state: state.as_ref(),
            env_state: env_state.as_ref(),
            images: images.iter().collect(),
        });
        Ok(self.unnormalizer.unnormalize(ACTION, &actions))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::policy::act::config::Feature;

    fn features() -> Features {
        Features(vec![
            (
                OBS_STATE.to_owned(),
                Feature {
                    kind: FeatureType::State,
                    shape: vec![2],
                },
            ),
            (
                ACTION.to_owned(),
                Feature {
                    kind: FeatureType::Action,
                    shape: vec![2],
                },
            ),
        ])
    }

    fn t(v: &[f32]) -> Tensor {
        Tensor::from_slice(v)
    }

    fn values(x: &Tensor) -> Vec<f32> {
        Vec::try_from(x.flatten(0, -1)).unwrap()
    }

    #[test]
    fn modes_are_lerobot_s() {
        let stats = vec![
            ("observation.state.min".to_owned(), t(&[0.0, 1.0])),
            ("observation.state.max".to_owned(), t(&[2.0, 1.0])),
            ("action.mean".to_owned(), t(&[1.0, -1.0])),
            ("action.std".to_owned(), t(&[2.0, 0.5])),
        ];
        let map = [
            ("STATE".to_owned(), "MIN_MAX".to_owned()),
            ("ACTION".to_owned(), "MEAN_STD".to_owned()),
        ];
        let n = Normalizer::new(&features(), &map, 1e-8, stats, Device::Cpu).unwrap();
        // MIN_MAX to [-1, 1]; a zero range divides by eps, so the minimum maps to -1.
        let s = values(&n.normalize(OBS_STATE, &t(&[1.0, 1.0])));
        assert!(
            (s[0] - 0.0).abs() < 1e-6 && (s[1] + 1.0).abs() < 1e-6,
            "{s:?}"
        );
        let back = values(&n.unnormalize(OBS_STATE, &t(&[0.0, -1.0])));
        assert!(
            (back[0] - 1.0).abs() < 1e-6 && (back[1] - 1.0).abs() < 1e-6,
            "{back:?}"
        );
        // MEAN_STD: (x - mean) / (std + eps), back x * std + mean.
        let a = values(&n.normalize(ACTION, &t(&[3.0, 0.0])));
        assert!(
            (a[0] - 1.0).abs() < 1e-6 && (a[1] - 2.0).abs() < 1e-6,
            "{a:?}"
        );
        let a = values(&n.unnormalize(ACTION, &t(&[1.0, 2.0])));
        assert!((a[0] - 3.0).abs() < 1e-6 && a[1].abs() < 1e-6, "{a:?}");
        // Keys without stats pass through.
        assert_eq!(
            values(&n.normalize("observation.images.top", &t(&[5.0]))),
            [5.0]
        );
    }

    #[test]
    fn missing_stats_and_unknown_modes_are_refused() {
        let map = [("STATE".to_owned(), "MEAN_STD".to_owned())];
        let only_mean = vec![("observation.state.mean".to_owned(), t(&[0.0, 0.0]))];
        let e = Normalizer::new(&features(), &map, 1e-8, only_mean, Device::Cpu).unwrap_err();
        assert!(e.to_string().contains("std"), "{e}");
        let map = [("STATE".to_owned(), "LOG".to_owned())];
        let stats = vec![("observation.state.mean".to_owned(), t(&[0.0, 0.0]))];
        let e = Normalizer::new(&features(), &map, 1e-8, stats, Device::Cpu).unwrap_err();
        assert!(e.to_string().contains("LOG"), "{e}");
    }
}
