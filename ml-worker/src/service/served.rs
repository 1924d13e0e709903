//! The policy as vca-ml serves it: a VCA checkpoint (this project's trainer), or a LeRobot ACT
//! policy directory as LeRobot 0.4 saves it (policy and processors), so a user's LeRobot ACT
//! runs on rt-core unchanged.
//!
//! A LeRobot policy is fitted to the robot by name: each image feature
//! `observation.images.<camera>` is the robot's `[[camera]]` of that name, at the feature's
//! size (frames are resized to it as for any policy); `observation.state` is, by `[ml]
//! lerobot_state`, the measured joint positions and grippers (`joints`, default: the usual
//! bimanual layout, 7 per arm) or the 29 proprio features (`proprio`). Images go in as LeRobot's
//! datasets give them: RGB, channels first, in [0, 1]; the policy's own processors normalise.
//! A LeRobot ACT has no mask input (the tracker's masks are not used) and no handover head
//! (its chunks are never flagged).

use std::collections::HashMap;
use std::path::Path;

use serde::Deserialize;
use tch::{Device, Kind, Tensor};
use vca_protocol::msg::Proprio;

use crate::policy::act::config::OBS_STATE;
use crate::policy::act::{CheckpointError, InferenceOptions, LerobotAct};
use crate::policy::vca::{CameraConfig, Observation, PredictError, PredictedChunk, VcaPolicy};

/// The file that tells a LeRobot policy directory from a VCA checkpoint.
pub const LEROBOT_MARKER: &str = crate::policy::act::checkpoint::PREPROCESSOR_FILE;

/// Prefix of a LeRobot image feature named after its camera.
pub const IMAGE_PREFIX: &str = "observation.images.";

/// What a LeRobot policy's `observation.state` is made of (`[ml] lerobot_state`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum LerobotState {
    /// `Proprio::joint_positions`: per arm its joints (rad) then its gripper ([0, 1]).
    #[default]
    Joints,
    /// `Proprio::state`: the 10 (one arm) or 29 (two arms) proprio features.
    Proprio,
}

impl LerobotState {
    /// The name used in the config.
    pub fn name(self) -> &'static str {
        match self {
            LerobotState::Joints => "joints",
            LerobotState::Proprio => "proprio",
        }
    }
}

/// Why a step of the served policy is refused.
#[derive(Debug, thiserror::Error)]
pub enum ServedError {
    /// The VCA policy refused its inputs.
    #[error(transparent)]
    Vca(#[from] PredictError),
    /// The LeRobot policy refused its inputs.
    #[error(transparent)]
    Lerobot(#[from] CheckpointError),
    /// A camera's frame is missing from the observation.
    #[error("no frame of camera {0:?}")]
    MissingFrame(String),
    /// Reading the predicted actions back failed.
    #[error("actions: {0}")]
    Tensor(#[from] tch::TchError),
}

/// Why a LeRobot policy directory cannot be served on this robot.
#[derive(Debug, thiserror::Error)]
pub enum LerobotFitError {
    /// The directory does not load.
    #[error(transparent)]
    Load(#[from] CheckpointError),
    /// An image feature does not fit the robot's cameras.
    #[error("image feature {key:?}: {why} (the robot's cameras: {cameras:?})")]
    Camera {
        /// The feature.
        key: String,
        /// What is wrong with it.
        why: String,
        /// The robot's camera names.
        cameras: Vec<String>,
    },
}

/// A LeRobot ACT fitted to the robot.
#[derive(Debug)]
pub struct LerobotPolicy {
    act: LerobotAct,
    /// Per image feature: the robot camera (name, the feature's size) and the feature key.
    views: Vec<(CameraConfig, String)>,
    cameras: Vec<CameraConfig>,
    state: LerobotState,
    rewrites: InferenceOptions,
}

impl LerobotPolicy {
    /// Loads the LeRobot policy directory `dir` onto `device` and fits it to the robot's
    /// `cameras` (names): an image feature that names no robot camera, or one not named
    /// `observation.images.<camera>`, is an error naming it and the robot's cameras.
    pub fn load(
        dir: &Path,
        device: Device,
        cameras: &[&str],
        state: LerobotState,
    ) -> Result<Self, LerobotFitError> {
        let act = LerobotAct::load(dir, device)?;
        let mut views = Vec::new();
        for (key, f) in act.config().image_features() {
            let misfit = |why: String| LerobotFitError::Camera {
                key: key.to_owned(),
                why,
                cameras: cameras.iter().map(|c| c.to_string()).collect(),
            };
            let Some(name) = key.strip_prefix(IMAGE_PREFIX) else {
                return Err(misfit(format!("not named {IMAGE_PREFIX}<camera>")));
            };
            if !cameras.contains(&name) {
                return Err(misfit(format!("the robot has no camera {name:?}")));
            }
            let [3, h, w] = f.shape[..] else {
                return Err(misfit(format!(
                    "shape {:?}, not [3, height, width]",
                    f.shape
                )));
            };
            views.push((
                CameraConfig {
                    name: name.to_owned(),
                    height: h,
                    width: w,
                    masked: false,
                },
                key.to_owned(),
            ));
        }
        let cameras = views.iter().map(|(c, _)| c.clone()).collect();
        Ok(LerobotPolicy {
            act,
            views,
            cameras,
            state,
            rewrites: InferenceOptions::default(),
        })
    }

    /// The LeRobot policy.
    pub fn act(&self) -> &LerobotAct {
        &self.act
    }

    /// What `observation.state` is made of.
    pub fn state_source(&self) -> LerobotState {
        self.state
    }

    /// The LeRobot inputs of an observation: `observation.state` (1, S) and each image
    /// feature (1, 3, H, W) in [0, 1].
    pub fn inputs(&self, obs: &Observation) -> Result<HashMap<String, Tensor>, ServedError> {
        let mut inputs = HashMap::new();
        if self.act.config().state_dim().is_some() {
            inputs.insert(
                OBS_STATE.to_owned(),
                Tensor::from_slice(&obs.proprio).unsqueeze(0),
            );
        }
        for (cam, key) in &self.views {
            let img = obs
                .images
                .get(&cam.name)
                .ok_or_else(|| ServedError::MissingFrame(cam.name.clone()))?;
            let t = Tensor::from_slice(&img.data)
                .view([img.height as i64, img.width as i64, 3])
                .permute([2, 0, 1])
                .to_kind(Kind::Float)
                / 255.0;
            inputs.insert(key.clone(), t.unsqueeze(0));
        }
        Ok(inputs)
    }

    fn predict_chunk(&self, obs: &Observation) -> Result<PredictedChunk, ServedError> {
        let actions = self.act.predict_action_chunk(&self.inputs(obs)?)?;
        let size = actions.size();
        let actions = actions.squeeze_dim(0).contiguous().view([-1]);
        Ok(PredictedChunk {
            chunk_size: size[1] as usize,
            action_dim: size[2] as usize,
            actions: Vec::<f32>::try_from(&actions)?,
            handover_probability: Vec::new(),
        })
    }
}

/// The policy vca-ml serves.
#[derive(Debug)]
pub enum ServedPolicy {
    /// A VCA checkpoint.
    Vca(Box<VcaPolicy>),
    /// A LeRobot ACT policy directory.
    Lerobot(Box<LerobotPolicy>),
}

impl ServedPolicy {
    /// The cameras the policy reads, at the sizes it reads them (masked: a mask of the
    /// selected class goes with the frame).
    pub fn cameras(&self) -> &[CameraConfig] {
        match self {
            ServedPolicy::Vca(p) => &p.config().cameras,
            ServedPolicy::Lerobot(p) => &p.cameras,
        }
    }

    /// The state vector the policy takes from rt-core's Proprio.
    pub fn state_of(&self, p: &Proprio) -> Vec<f32> {
        match self {
            ServedPolicy::Lerobot(l) if l.state == LerobotState::Joints => {
                p.joint_positions.iter().map(|&q| q as f32).collect()
            }
            _ => p.state.clone(),
        }
    }

    /// One chunk for `obs` (its `proprio` from [`ServedPolicy::state_of`]), in the dataset's
    /// units.
    pub fn predict_chunk(&self, obs: &Observation) -> Result<PredictedChunk, ServedError> {
        match self {
            ServedPolicy::Vca(p) => Ok(p.predict_chunk(obs)?),
            ServedPolicy::Lerobot(p) => p.predict_chunk(obs),
        }
    }

    /// Applies the inference rewrites `options` (exact in inference).
    pub fn optimize_for_inference(&mut self, options: InferenceOptions) {
        match self {
            ServedPolicy::Vca(p) => p.optimize_for_inference(options),
            ServedPolicy::Lerobot(p) => {
                p.act.optimize_for_inference(options);
                p.rewrites = p.rewrites.union(options);
            }
        }
    }

    /// The inference rewrites applied.
    pub fn rewrites(&self) -> InferenceOptions {
        match self {
            ServedPolicy::Vca(p) => p.rewrites(),
            ServedPolicy::Lerobot(p) => p.rewrites,
        }
    }

    /// The VCA policy, if this is one.
    pub fn as_vca(&self) -> Option<&VcaPolicy> {
        match self {
            ServedPolicy::Vca(p) => Some(p),
            ServedPolicy::Lerobot(_) => None,
        }
    }
}
