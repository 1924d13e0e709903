//! The inference API and our checkpoint format ([`VcaPolicy`]): a VCA network with its
//! normalisation statistics on its device; `predict_chunk(observation) -> PredictedChunk`.
//!
//! A checkpoint is a directory (documented in `docs/vca-checkpoint.md`):
//!
//! ```text
//! config.json          the VcaConfig (serde JSON)
//! model.safetensors    every variable of the network, f32, by var-store name
//! stats.json           the NormStats (per camera image channels, proprio, action)
//! ```

use std::path::{Path, PathBuf};

use tch::nn;
use tch::{Device, Kind, Tensor};

use super::config::{Precision, VcaConfig, VcaConfigError};
use super::model::{ModelInputs, Vca};
use super::normalize::NormStats;
use super::observation::{Observation, PredictError, PredictedChunk, check_proprio, check_size};
use crate::device::{DeviceError, DeviceRequest};
use crate::policy::act::backbone::InferenceOptions;
use crate::policy::act::model::{StateDictError, load_state_dict};

/// The config file of a checkpoint.
pub const CONFIG_FILE: &str = "config.json";
/// The weights file of a checkpoint.
pub const WEIGHTS_FILE: &str = "model.safetensors";
/// The statistics file of a checkpoint.
pub const STATS_FILE: &str = "stats.json";

/// Why a checkpoint cannot be read or written, or a policy built.
#[derive(Debug, thiserror::Error)]
pub enum VcaCheckpointError {
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// A JSON file is malformed.
    #[error("{path}: {source}")]
    Json {
        /// The file.
        path: PathBuf,
        /// Why.
        source: serde_json::Error,
    },
    /// The config is invalid.
    #[error(transparent)]
    Config(#[from] VcaConfigError),
    /// The statistics do not fit the config.
    #[error("stats.json does not fit the config: {0}")]
    Stats(String),
    /// The weights do not fit the network.
    #[error(transparent)]
    StateDict(#[from] StateDictError),
    /// The device cannot be used.
    #[error(transparent)]
    Device(#[from] DeviceError),
    /// libtorch failed.
    #[error("libtorch: {0}")]
    Torch(#[from] tch::TchError),
}

/// Reads a JSON file.
pub(crate) fn read_json<T: serde::de::DeserializeOwned>(
    path: &Path,
) -> Result<T, VcaCheckpointError> {
    let text = std::fs::read_to_string(path).map_err(|source| VcaCheckpointError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    serde_json::from_str(&text).map_err(|source| VcaCheckpointError::Json {
        path: path.to_path_buf(),
        source,
    })
}

/// Writes a JSON file (pretty).
pub(crate) fn write_json<T: serde::Serialize>(
    path: &Path,
    value: &T,
) -> Result<(), VcaCheckpointError> {
    let text = serde_json::to_string_pretty(value).map_err(|source| VcaCheckpointError::Json {
        path: path.to_path_buf(),
        source,
    })?;
    std::fs::write(path, text).map_err(|source| VcaCheckpointError::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// Checks that `stats` fits `config`.
pub fn check_stats(config: &VcaConfig, stats: &NormStats) -> Result<(), VcaCheckpointError> {
    let bad = |m: String| Err(VcaCheckpointError::Stats(m));
    if stats.images.len() != config.cameras.len()
        || stats
            .images
            .iter()
            .any(|s| s.mean.len() != 3 || s.std.len() != 3)
    {
        return bad(format!(
            "{} cameras need 3 channel stats each",
            config.cameras.len()
        ));
    }
    for (what, s, d) in [
        ("proprio", &stats.proprio, config.proprio_dim),
        ("action", &stats.action, config.action_dim),
    ] {
        if s.mean.len() != d as usize || s.std.len() != d as usize {
            return bad(format!("{what} stats need {d} components"));
        }
    }
    Ok(())
}

/// Writes `config`, the variables of `vs` and `stats` into `dir` (created if needed).
pub fn save_checkpoint(
    dir: &Path,
    config: &VcaConfig,
    vs: &nn::VarStore,
    stats: &NormStats,
) -> Result<(), VcaCheckpointError> {
    std::fs::create_dir_all(dir).map_err(|source| VcaCheckpointError::Io {
        path: dir.to_path_buf(),
        source,
    })?;
    write_json(&dir.join(CONFIG_FILE), config)?;
    write_json(&dir.join(STATS_FILE), stats)?;
    let vars = vs.variables();
    let named: Vec<(&str, Tensor)> = vars
        .iter()
        .map(|(k, t)| (k.as_str(), t.to_device(Device::Cpu).to_kind(Kind::Float)))
        .collect();
    Tensor::write_safetensors(&named, dir.join(WEIGHTS_FILE))?;
    Ok(())
}

/// A VCA policy ready for inference.
#[derive(Debug)]
pub struct VcaPolicy {
    config: VcaConfig,
    vs: nn::VarStore,
    model: Vca,
    stats: NormStats,
    device: Device,
    /// The inference rewrites applied so far (none after loading).
    rewrites: InferenceOptions,
}

impl VcaPolicy {
    /// A freshly initialised network (libtorch's generator) with `stats`, on the config's
    /// device.
    pub fn new(config: VcaConfig, stats: NormStats) -> Result<Self, VcaCheckpointError> {
        config.validate()?;
        check_stats(&config, &stats)?;
        let device = config.device.parse::<DeviceRequest>()?.resolve()?;
        let vs = nn::VarStore::new(device);
        let model = Vca::new(&vs.root(), &config);
        Ok(Self::from_parts(config, vs, model, stats))
    }

    /// From a trained network (the trainer's) and its statistics; the precision of the config
    /// applies.
    pub fn from_parts(
        config: VcaConfig,
        mut vs: nn::VarStore,
        model: Vca,
        stats: NormStats,
    ) -> Self {
        let device = vs.device();
        if device.is_cuda() && config.precision == Precision::Bf16 {
            vs.bfloat16();
        }
        VcaPolicy {
            config,
            vs,
            model,
            stats,
            device,
            rewrites: InferenceOptions::default(),
        }
    }

    /// Loads a checkpoint directory onto `device` (the config's device when `None`).
    pub fn load(dir: &Path, device: Option<Device>) -> Result<Self, VcaCheckpointError> {
        let config: VcaConfig = read_json(&dir.join(CONFIG_FILE))?;
        config.validate()?;
        let stats: NormStats = read_json(&dir.join(STATS_FILE))?;
        check_stats(&config, &stats)?;
        let device = match device {
            Some(d) => d,
            None => config.device.parse::<DeviceRequest>()?.resolve()?,
        };
        let vs = nn::VarStore::new(device);
        let model = Vca::new(&vs.root(), &config);
        let tensors = Tensor::read_safetensors(dir.join(WEIGHTS_FILE))?;
        load_state_dict(&vs, tensors)?;
        Ok(Self::from_parts(config, vs, model, stats))
    }

    /// Saves as a checkpoint directory (weights in f32).
    pub fn save(&self, dir: &Path) -> Result<(), VcaCheckpointError> {
        save_checkpoint(dir, &self.config, &self.vs, &self.stats)
    }

    /// The configuration.
    pub fn config(&self) -> &VcaConfig {
        &self.config
    }

    /// The statistics.
    pub fn stats(&self) -> &NormStats {
        &self.stats
    }

    /// The device the network runs on.
    pub fn device(&self) -> Device {
        self.device
    }

    /// The variables (for parameter counts and export).
    pub fn var_store(&self) -> &nn::VarStore {
        &self.vs
    }

    /// Trainable parameters (batch-norm buffers and fixed embeddings excluded).
    pub fn parameter_count(&self) -> i64 {
        self.vs
            .trainable_variables()
            .iter()
            .map(Tensor::numel)
            .map(|n| n as i64)
            .sum()
    }

    /// Inference-only rewrites of the ResNet trunks (batch norm folding, channels-last).
    /// They change the network's outputs by float rounding only (about 1e-6 relative); the
    /// var store keeps the loaded weights, so saving still writes them.
    pub fn optimize_for_inference(&mut self, options: InferenceOptions) {
        self.model.optimize_for_inference(options);
        self.rewrites = self.rewrites.union(options);
    }

    /// The inference rewrites applied (see [`VcaPolicy::optimize_for_inference`]).
    pub fn rewrites(&self) -> InferenceOptions {
        self.rewrites
    }

    /// The network's inputs for one observation (batch of 1, on the policy's device, in the
    /// precision it runs): images and proprio normalised with the checkpoint's statistics,
    /// binary masks. Errors: a missing camera or mask, an image or mask of another size, a
    /// proprio vector of another dimension or with NaN/infinity.
    pub fn inputs(&self, obs: &Observation) -> Result<ModelInputs, PredictError> {
        let c = &self.config;
        check_proprio(&obs.proprio, c.proprio_dim as usize)?;
        let mut images = Vec::with_capacity(c.cameras.len());
        for cam in &c.cameras {
            let img = obs
                .images
                .get(&cam.name)
                .ok_or_else(|| PredictError::MissingCamera(cam.name.clone()))?;
            check_size(
                "image",
                &cam.name,
                (img.height, img.width, 3, img.data.len()),
                (cam.height as usize, cam.width as usize),
            )?;
            images.push(img);
        }
        let mut masks = Vec::new();
        for cam in c.masked_cameras() {
            let m = obs
                .masks
                .get(&cam.name)
                .ok_or_else(|| PredictError::MissingMask(cam.name.clone()))?;
            check_size(
                "mask",
                &cam.name,
                (m.height, m.width, 1, m.data.len()),
                (cam.height as usize, cam.width as usize),
            )?;
            masks.push(m);
        }
        let _guard = tch::no_grad_guard();
        let d = self.device;
        let kind = if d.is_cuda() && c.precision == Precision::Bf16 {
            Kind::BFloat16
        } else {
            Kind::Float
        };
        let image_t: Vec<Tensor> = images
            .iter()
            .enumerate()
            .map(|(v, img)| self.stats.images(v, &[img], d).to_kind(kind))
            .collect();
        let mask_t: Vec<Tensor> = masks
            .iter()
            .map(|m| NormStats::masks(&[m], d).to_kind(kind))
            .collect();
        let proprio = self.stats.proprio(&[&obs.proprio], d).to_kind(kind);
        Ok(ModelInputs {
            images: image_t,
            masks: mask_t,
            proprio,
        })
    }

    /// The chunk for one observation, in the data's units. No gradients are tracked. Errors:
    /// those of [`VcaPolicy::inputs`].
    pub fn predict_chunk(&self, obs: &Observation) -> Result<PredictedChunk, PredictError> {
        let c = &self.config;
        let _guard = tch::no_grad_guard();
        let inputs = self.inputs(obs)?;
        let d = self.device;
        let autocast = d.is_cuda() && c.precision == Precision::AutocastF16;
        let (out, handover) = tch::autocast(autocast, || {
            self.model.forward_with_handover(&inputs.as_inputs(), None)
        });
        let actions = self
            .stats
            .unnormalize_actions(&out.to_kind(Kind::Float))
            .to_device(Device::Cpu)
            .flatten(0, -1);
        let handover_probability = match handover {
            Some(logits) => Vec::<f32>::try_from(
                logits
                    .to_kind(Kind::Float)
                    .sigmoid()
                    .to_device(Device::Cpu)
                    .flatten(0, -1),
            )?,
            None => Vec::new(),
        };
        Ok(PredictedChunk {
            chunk_size: c.chunk_size as usize,
            action_dim: c.action_dim as usize,
            actions: Vec::<f32>::try_from(actions)?,
            handover_probability,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::policy::vca::observation::{Image, Mask};

    fn small() -> VcaPolicy {
        tch::manual_seed(4);
        let c = VcaConfig::named("vca-small").unwrap();
        let stats = NormStats::identity(1, c.proprio_dim as usize, c.action_dim as usize);
        VcaPolicy::new(c, stats).unwrap()
    }

    fn observation(p: &VcaPolicy) -> Observation {
        let cam = &p.config().cameras[0];
        let (h, w) = (cam.height as usize, cam.width as usize);
        let mut mask = Mask::empty(h, w);
        mask.data[w * 3 + 4] = 1;
        Observation {
            images: [(
                cam.name.clone(),
                Image {
                    height: h,
                    width: w,
                    data: (0..h * w * 3).map(|i| (i % 251) as u8).collect(),
                },
            )]
            .into(),
            masks: [(cam.name.clone(), mask)].into(),
            proprio: vec![0.5; p.config().proprio_dim as usize],
        }
    }

    #[test]
    fn predicts_a_chunk_and_round_trips_through_a_checkpoint() {
        let p = small();
        let obs = observation(&p);
        let chunk = p.predict_chunk(&obs).unwrap();
        assert_eq!(chunk.actions.len(), 4 * 2);
        assert_eq!(chunk.action(3).len(), 2);
        assert!(chunk.actions.iter().all(|a| a.is_finite()));
        let dir = tempfile::tempdir().unwrap();
        p.save(dir.path()).unwrap();
        let back = VcaPolicy::load(dir.path(), Some(Device::Cpu)).unwrap();
        assert_eq!(back.predict_chunk(&obs).unwrap(), chunk);
        assert_eq!(back.parameter_count(), p.parameter_count());
        // The mask matters.
        let mut other = obs.clone();
        other.masks.values_mut().next().unwrap().data.fill(0);
        assert_ne!(p.predict_chunk(&other).unwrap(), chunk);
    }

    #[test]
    fn bad_observations_get_typed_errors() {
        let p = small();
        let good = observation(&p);
        let mut o = good.clone();
        o.images.clear();
        assert!(
            matches!(p.predict_chunk(&o), Err(PredictError::MissingCamera(c)) if c == "overhead")
        );
        let mut o = good.clone();
        o.masks.clear();
        assert!(matches!(
            p.predict_chunk(&o),
            Err(PredictError::MissingMask(_))
        ));
        let mut o = good.clone();
        let img = o.images.get_mut("overhead").unwrap();
        img.height = 16;
        img.data.truncate(16 * 32 * 3);
        assert!(matches!(
            p.predict_chunk(&o),
            Err(PredictError::WrongSize {
                what: "image",
                found_h: 16,
                expected_h: 32,
                ..
            })
        ));
        let mut o = good.clone();
        o.images.get_mut("overhead").unwrap().data.pop();
        assert!(matches!(
            p.predict_chunk(&o),
            Err(PredictError::BufferLength { .. })
        ));
        let mut o = good.clone();
        o.masks.insert("overhead".into(), Mask::empty(32, 31));
        assert!(matches!(
            p.predict_chunk(&o),
            Err(PredictError::WrongSize { what: "mask", .. })
        ));
        let mut o = good.clone();
        o.proprio.push(0.0);
        assert!(matches!(
            p.predict_chunk(&o),
            Err(PredictError::ProprioDim {
                expected: 2,
                found: 3
            })
        ));
        let mut o = good.clone();
        o.proprio[1] = f32::NAN;
        assert!(matches!(
            p.predict_chunk(&o),
            Err(PredictError::NonFinite { index: 1, .. })
        ));
        let mut o = good;
        o.proprio[0] = f32::INFINITY;
        assert!(matches!(
            p.predict_chunk(&o),
            Err(PredictError::NonFinite { index: 0, .. })
        ));
    }

    #[test]
    fn a_checkpoint_that_does_not_fit_is_refused() {
        let p = small();
        let dir = tempfile::tempdir().unwrap();
        p.save(dir.path()).unwrap();
        let mut c = p.config().clone();
        c.dim_model = 32;
        write_json(&dir.path().join(CONFIG_FILE), &c).unwrap();
        assert!(matches!(
            VcaPolicy::load(dir.path(), Some(Device::Cpu)),
            Err(VcaCheckpointError::StateDict(_))
        ));
        let mut c = p.config().clone();
        c.proprio_dim = 3;
        write_json(&dir.path().join(CONFIG_FILE), &c).unwrap();
        assert!(matches!(
            VcaPolicy::load(dir.path(), Some(Device::Cpu)),
            Err(VcaCheckpointError::Stats(_))
        ));
    }
}
