//! Loading the tracker and the policy from the `[ml]` checkpoints, or random weights by
//! explicit request, and refusing a policy that does not fit the robot.

use std::path::{Path, PathBuf};

use tch::{Device, nn};

use super::config::MlConfig;
use super::fatal::{first_line, guarded};
use super::precision::{ServicePrecision, apply_tracker_precision, policy_precision};
use super::served::{LEROBOT_MARKER, LerobotFitError, LerobotPolicy, LerobotState, ServedPolicy};
use crate::device::DeviceRequest;
use crate::policy::act::InferenceOptions;
use crate::policy::vca::{Image, Mask, NormStats, Observation, Vca, VcaConfig, VcaPolicy};
use crate::tracker::{EfficientTam, Tracker, TrackerConfig};

/// Why a model cannot be loaded.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    /// No checkpoint configured or the file is missing.
    #[error("{what} checkpoint {path} not found: {hint}")]
    Missing {
        /// `tracker` or `policy`.
        what: &'static str,
        /// The path looked at.
        path: PathBuf,
        /// How to make or obtain it.
        hint: &'static str,
    },
    /// The tracker architecture name is unknown.
    #[error(
        "unknown tracker config {0:?} (efficienttam_ti_512x512, efficienttam_s_512x512, efficienttam_ti, efficienttam_s, optional _1/_2 suffix, tiny)"
    )]
    UnknownTracker(String),
    /// The device string is not valid or not present.
    #[error(transparent)]
    Device(#[from] crate::device::DeviceError),
    /// The tracker failed to build or load.
    #[error("tracker: {0}")]
    Tracker(String),
    /// The policy failed to build or load.
    #[error("policy: {0}")]
    Policy(#[from] crate::policy::vca::VcaCheckpointError),
    /// A LeRobot policy directory does not load.
    #[error("policy: {0}")]
    Lerobot(#[from] crate::policy::act::CheckpointError),
    /// The policy does not fit the robot config.
    #[error("policy checkpoint {checkpoint} does not fit the robot config: {mismatch}")]
    Mismatch {
        /// The checkpoint (or random config) name.
        checkpoint: String,
        /// What differs.
        mismatch: String,
    },
    /// An unknown precision name.
    #[error("[ml] {0}")]
    Precision(String),
    /// The precision cannot run for this model on this device.
    #[error("{0}")]
    PrecisionUnsupported(String),
    /// The model loads but its start probe (one forward pass on a blank input) fails.
    #[error("{what} {model_id} loads but fails its probe forward pass: {message}")]
    Probe {
        /// `tracker` or `policy`.
        what: &'static str,
        /// The model id.
        model_id: String,
        /// The failure.
        message: String,
    },
}

const TRACKER_HINT: &str = "convert an official EfficientTAM checkpoint with \
    python/tools/convert-tracker-checkpoint (docs/tracker.md) and set [ml] tracker_checkpoint, \
    or run with --random-weights for tests";
const POLICY_HINT: &str = "train one with vca-train (docs/vca-checkpoint.md), or take a \
    LeRobot ACT policy directory, and set [ml] policy_checkpoint to it, or run with \
    --random-weights for tests";

/// The loaded tracker, with its id for health reports.
#[derive(Debug)]
pub struct LoadedTracker {
    /// The streaming tracker.
    pub tracker: Tracker,
    /// The weights (kept alive with the model).
    pub var_store: nn::VarStore,
    /// `config:file` or `config:random`.
    pub model_id: String,
    /// Run the tracker under CUDA autocast (`precision = "f16"` on CUDA).
    pub autocast: bool,
}

/// The loaded policy, with its id for health reports.
#[derive(Debug)]
pub struct LoadedPolicy {
    /// The policy.
    pub policy: ServedPolicy,
    /// `name:dir`, `name:random`, or `lerobot-act:dir`.
    pub model_id: String,
}

/// The device `[ml] device` names.
pub fn device(config: &MlConfig) -> Result<Device, ModelError> {
    Ok(config.ml.device.parse::<DeviceRequest>()?.resolve()?)
}

fn existing(
    what: &'static str,
    path: Option<&Path>,
    file: &str,
    hint: &'static str,
) -> Result<PathBuf, ModelError> {
    let path = match path {
        Some(p) if p.is_dir() && !file.is_empty() => p.join(file),
        Some(p) => p.to_owned(),
        None => PathBuf::from(format!("(none: [ml] {what}_checkpoint is not set)")),
    };
    if path.is_file() {
        Ok(path)
    } else {
        Err(ModelError::Missing { what, path, hint })
    }
}

/// The tracker: from `[ml] tracker_checkpoint` with `[ml] tracker_config`, or random weights of
/// the config named `random` (e.g. `tiny`).
pub fn load_tracker(
    config: &MlConfig,
    random: Option<&str>,
    device: Device,
) -> Result<LoadedTracker, ModelError> {
    let name = random.unwrap_or(&config.ml.tracker_config);
    let arch =
        TrackerConfig::by_name(name).ok_or_else(|| ModelError::UnknownTracker(name.into()))?;
    let (var_store, model, model_id) = match random {
        Some(_) => {
            let mut vs = nn::VarStore::new(device);
            let model =
                EfficientTam::new(&vs, arch).map_err(|e| ModelError::Tracker(e.to_string()))?;
            vs.freeze();
            (vs, model, format!("{name}:random"))
        }
        None => {
            let path = existing(
                "tracker",
                config.ml.tracker_checkpoint.as_deref(),
                "model.safetensors",
                TRACKER_HINT,
            )?;
            let (vs, model) = EfficientTam::load(&path, arch, device)
                .map_err(|e| ModelError::Tracker(e.to_string()))?;
            (vs, model, format!("{name}:{}", path.display()))
        }
    };
    let tracker = Tracker::new(model, config.ml.classes);
    let mut var_store = var_store;
    let autocast = apply_tracker_precision(&tracker, &mut var_store, precision(config)?, device)
        .map_err(ModelError::PrecisionUnsupported)?;
    Ok(LoadedTracker {
        tracker,
        var_store,
        model_id,
        autocast,
    })
}

/// `[ml] precision` (f32 when unset).
pub fn precision(config: &MlConfig) -> Result<ServicePrecision, ModelError> {
    config
        .ml
        .precision
        .as_deref()
        .map_or(Ok(ServicePrecision::F32), str::parse)
        .map_err(ModelError::Precision)
}

/// The policy: from `[ml] policy_checkpoint`, or random weights of the named config (e.g.
/// `vca-small`, its proprio and action dimensions sized for the robot's arms) with identity
/// statistics. Refused when its cameras, proprio or action
/// dimensions do not fit the robot config. Served with every inference rewrite unless
/// `[ml] inference_rewrites = false`.
pub fn load_policy(
    config: &MlConfig,
    random: Option<&str>,
    device: Device,
) -> Result<LoadedPolicy, ModelError> {
    let (policy, model_id) = match random {
        Some(name) => {
            let mut c =
                VcaConfig::named(name).map_err(crate::policy::vca::VcaCheckpointError::from)?;
            c.device = match device {
                Device::Cuda(n) => format!("cuda:{n}"),
                _ => "cpu".into(),
            };
            c.precision = policy_precision(precision(config)?, device)
                .map_err(ModelError::PrecisionUnsupported)?;
            if config.arms > 0 {
                // Random weights fit any dimensions: take the robot's.
                let arms = u8::try_from(config.arms).unwrap_or(u8::MAX);
                c.proprio_dim = vca_protocol::msg::state_dim(arms) as i64;
                c.action_dim = 7 * config.arms as i64;
                tracing::info!(
                    proprio_dim = c.proprio_dim,
                    action_dim = c.action_dim,
                    "random policy sized for the robot's arms"
                );
            }
            let stats = NormStats::identity(
                c.cameras.len(),
                c.proprio_dim as usize,
                c.action_dim as usize,
            );
            (VcaPolicy::new(c, stats)?, format!("{name}:random"))
        }
        None => {
            let dir = config.ml.policy_checkpoint.clone();
            existing("policy", dir.as_deref(), "config.json", POLICY_HINT)?;
            let dir = dir.unwrap_or_default();
            if dir.join(LEROBOT_MARKER).exists() {
                return load_lerobot(config, &dir, device);
            }
            let p = VcaPolicy::load(&dir, Some(device))?;
            let id = format!("{}:{}", p.config().name, dir.display());
            match &config.ml.precision {
                Some(_) => {
                    let wanted = policy_precision(precision(config)?, device)
                        .map_err(ModelError::PrecisionUnsupported)?;
                    (with_precision(p, wanted)?, id)
                }
                None => (p, id),
            }
        }
    };
    check_fit(config, policy.config(), &model_id)?;
    serve(config, ServedPolicy::Vca(Box::new(policy)), model_id)
}

/// The served policy with its inference rewrites (unless `[ml] inference_rewrites = false`),
/// once its probe forward pass has run.
fn serve(
    config: &MlConfig,
    mut policy: ServedPolicy,
    model_id: String,
) -> Result<LoadedPolicy, ModelError> {
    if config.ml.inference_rewrites {
        policy.optimize_for_inference(InferenceOptions::ALL);
    }
    tracing::info!(model = %model_id, rewrites = ?policy.rewrites(), "policy inference rewrites");
    probe_policy(&policy, &model_id)?;
    Ok(LoadedPolicy { policy, model_id })
}

/// A LeRobot ACT policy directory, fitted to the robot (`service::served`): its cameras by
/// name among the robot's, its state and action sizes against the robot's arms. Served in f32.
fn load_lerobot(config: &MlConfig, dir: &Path, device: Device) -> Result<LoadedPolicy, ModelError> {
    let model_id = format!("lerobot-act:{}", dir.display());
    let mismatch = |mismatch: String| ModelError::Mismatch {
        checkpoint: model_id.clone(),
        mismatch,
    };
    if precision(config)? != ServicePrecision::F32 {
        return Err(ModelError::PrecisionUnsupported(format!(
            "[ml] precision: a LeRobot ACT policy ({}) is served in f32",
            dir.display()
        )));
    }
    let cameras: Vec<&str> = config.cameras.iter().map(|c| c.name.as_str()).collect();
    let state = config.ml.lerobot_state;
    let p = match LerobotPolicy::load(dir, device, &cameras, state) {
        Ok(p) => p,
        Err(LerobotFitError::Load(e)) => return Err(e.into()),
        Err(e @ LerobotFitError::Camera { .. }) => return Err(mismatch(e.to_string())),
    };
    if config.arms > 0 {
        let arms = config.arms as i64;
        let (want, what) = match state {
            LerobotState::Joints => (7 * arms, "joint positions and grippers"),
            LerobotState::Proprio => (
                vca_protocol::msg::state_dim(u8::try_from(arms).unwrap_or(u8::MAX)) as i64,
                "proprio features",
            ),
        };
        if let Some(have) = p.act().config().state_dim()
            && have != want
        {
            return Err(mismatch(format!(
                "observation.state has {have} values but [ml] lerobot_state = {:?} gives {want} \
                 ({what} of {} arm(s))",
                state.name(),
                config.arms
            )));
        }
        let action = p.act().config().action_dim();
        if action != 7 * arms {
            return Err(mismatch(format!(
                "action has {action} values but {} arm(s) of 6 joints and a gripper take {}",
                config.arms,
                7 * arms
            )));
        }
    }
    tracing::info!(model = %model_id, state = state.name(), "LeRobot ACT policy fitted to the robot");
    serve(config, ServedPolicy::Lerobot(Box::new(p)), model_id)
}

/// `policy` at precision `wanted` (its weights copied into a network built with that
/// precision; the policy casts them where the precision says so).
fn with_precision(
    policy: VcaPolicy,
    wanted: crate::policy::vca::Precision,
) -> Result<VcaPolicy, ModelError> {
    if policy.config().precision == wanted {
        return Ok(policy);
    }
    let mut c = policy.config().clone();
    c.precision = wanted;
    let mut vs = nn::VarStore::new(policy.device());
    let model = Vca::new(&vs.root(), &c);
    vs.copy(policy.var_store())
        .map_err(crate::policy::vca::VcaCheckpointError::from)?;
    Ok(VcaPolicy::from_parts(c, vs, model, policy.stats().clone()))
}

/// A blank observation of the policy's sizes (probe input).
pub fn blank_observation(c: &VcaConfig) -> Observation {
    blank_observation_for(&c.cameras, c.proprio_dim as usize)
}

/// A blank observation of these cameras and state size.
fn blank_observation_for(
    cameras: &[crate::policy::vca::CameraConfig],
    state: usize,
) -> Observation {
    let mut obs = Observation {
        proprio: vec![0.0; state],
        ..Default::default()
    };
    for cam in cameras {
        let (h, w) = (cam.height as usize, cam.width as usize);
        obs.images.insert(
            cam.name.clone(),
            Image {
                height: h,
                width: w,
                data: vec![0; h * w * 3],
            },
        );
        if cam.masked {
            obs.masks.insert(cam.name.clone(), Mask::empty(h, w));
        }
    }
    obs
}

/// One forward pass on a blank observation: a checkpoint that loads but cannot run (a bad
/// shape, a precision the device lacks) is refused at start.
fn probe_policy(policy: &ServedPolicy, model_id: &str) -> Result<(), ModelError> {
    let state = match policy {
        ServedPolicy::Vca(p) => p.config().proprio_dim,
        ServedPolicy::Lerobot(p) => p.act().config().state_dim().unwrap_or(0),
    };
    let obs = blank_observation_for(policy.cameras(), state as usize);
    let probe = |message: String| ModelError::Probe {
        what: "policy",
        model_id: model_id.to_owned(),
        message,
    };
    match guarded(|| policy.predict_chunk(&obs)) {
        Ok(Ok(_)) => Ok(()),
        Ok(Err(e)) => Err(probe(e.to_string())),
        Err(panic) => Err(probe(first_line(&panic))),
    }
}

/// Checks the policy's cameras (by name, in the robot config), action and proprio dimensions
/// (against the robot's `[[arm]]` count, when it has arms).
pub fn check_fit(
    config: &MlConfig,
    policy: &VcaConfig,
    checkpoint: &str,
) -> Result<(), ModelError> {
    let mismatch = |mismatch: String| ModelError::Mismatch {
        checkpoint: checkpoint.into(),
        mismatch,
    };
    for cam in &policy.cameras {
        if config.camera(&cam.name).is_none() {
            let have: Vec<&str> = config.cameras.iter().map(|c| c.name.as_str()).collect();
            return Err(mismatch(format!(
                "camera {:?} is not among the robot's cameras {have:?}",
                cam.name
            )));
        }
    }
    if config.arms > 0 {
        let arms = u8::try_from(config.arms).unwrap_or(u8::MAX);
        let proprio = vca_protocol::msg::state_dim(arms) as i64;
        if policy.proprio_dim != proprio {
            return Err(mismatch(format!(
                "proprio_dim {} but {} arm(s) give {proprio}",
                policy.proprio_dim, config.arms
            )));
        }
        let action = 7 * config.arms as i64;
        if policy.action_dim != action {
            return Err(mismatch(format!(
                "action_dim {} but {} arm(s) of 6 joints and a gripper give {action}",
                policy.action_dim, config.arms
            )));
        }
    }
    Ok(())
}
