//! A VCA checkpoint (with or without a mask encoder) as a [`ChunkSource`] of the lock-step
//! simulation.

use std::collections::BTreeMap;
use std::path::Path;

use tch::Device;
use vca_sim_scene::eval::{ChunkSource, Observation, SourceError, View};

use vca_ml_worker::policy::act::InferenceOptions;
use vca_ml_worker::policy::vca::observation::{Image, Mask, Observation as PolicyObservation};
use vca_ml_worker::policy::vca::policy::VcaCheckpointError;
use vca_ml_worker::policy::vca::{VcaConfig, VcaPolicy};
use vca_robot::action_bounds::ActionBounds;
use vca_robot::config::RobotConfig;

use crate::tracker_masks::{TRACKED_CAMERA, TrackerMasks};

/// A trained policy in the loop. Its cameras must be scene camera names (`head`,
/// `wrist_left`, `wrist_right` in config/sim.toml); the masked views get the ground-truth mask
/// of the clicked instance in that view (empty before a click), or with
/// [`PolicySource::with_tracker`] the trained tracker's mask; actions are the scene's joint
/// positions, clamped into the robot's [`ActionBounds`] as vca-ml clamps them (counted:
/// [`PolicySource::clamped`]).
#[derive(Debug)]
pub struct PolicySource {
    policy: VcaPolicy,
    model_id: String,
    bounds: ActionBounds,
    clamped: u64,
    /// The last chunk's handover flag.
    handover: bool,
    /// Where the masks come from: `None`, the simulator's ground truth.
    tracker: Option<TrackerMasks>,
}

impl PolicySource {
    /// `policy`, called `model_id` in the chunks and reports, its actions kept in `bounds`.
    pub fn new(policy: VcaPolicy, model_id: impl Into<String>, bounds: ActionBounds) -> Self {
        PolicySource {
            policy,
            model_id: model_id.into(),
            bounds,
            clamped: 0,
            handover: false,
            tracker: None,
        }
    }

    /// The same policy fed the masks of `tracker` (which watches the head camera) instead of
    /// the ground truth. Errors when the policy masks a camera the tracker does not watch.
    pub fn with_tracker(mut self, tracker: TrackerMasks) -> Result<Self, SourceError> {
        let config = self.policy.config();
        if let Some(cam) = config
            .cameras
            .iter()
            .find(|c| c.masked && c.name != TRACKED_CAMERA)
        {
            return Err(SourceError::Policy(format!(
                "the policy masks camera {:?}; the tracker watches {TRACKED_CAMERA:?} only",
                cam.name
            )));
        }
        if !config.has_masks() {
            return Err(SourceError::Policy(
                "the policy takes no mask (vanilla ACT): a tracker has nothing to feed it".into(),
            ));
        }
        self.tracker = Some(tracker);
        Ok(self)
    }

    /// The tracker feeding the masks, if any.
    pub fn tracker(&self) -> Option<&TrackerMasks> {
        self.tracker.as_ref()
    }

    /// Loads the checkpoint directory `dir` (on `device`, else the config's device) for the
    /// robot of `robot`; the model id is `<config name>:<directory name>`.
    pub fn load(
        dir: &Path,
        device: Option<Device>,
        robot: &RobotConfig,
    ) -> Result<Self, VcaCheckpointError> {
        let mut policy = VcaPolicy::load(dir, device)?;
        // What vca-ml serves by default, so the figures are those of the deployed network.
        policy.optimize_for_inference(InferenceOptions::ALL);
        let id = format!(
            "{}:{}",
            policy.config().name,
            dir.file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default()
        );
        Ok(PolicySource::new(
            policy,
            id,
            ActionBounds::from_config(robot),
        ))
    }

    /// Predicted action values moved into the robot's ranges so far.
    pub fn clamped(&self) -> u64 {
        self.clamped
    }

    /// The policy.
    pub fn policy(&self) -> &VcaPolicy {
        &self.policy
    }
}

impl ChunkSource for PolicySource {
    fn model_id(&self) -> String {
        self.model_id.clone()
    }

    fn takes_target(&self) -> bool {
        self.policy.config().has_masks()
    }

    fn views(&self) -> Vec<View> {
        let mut views = policy_views(self.policy.config());
        views.extend(self.tracker.as_ref().map(|t| t.view().clone()));
        views
    }

    fn chunk_len(&self) -> usize {
        self.policy.config().chunk_size as usize
    }

    fn on_prompt(&mut self, _obs: &Observation<'_>, target: u16) -> Result<(), SourceError> {
        // The target reaches the network through the mask of every later observation.
        if let Some(t) = &mut self.tracker {
            t.on_prompt(target);
        }
        Ok(())
    }

    fn on_reset(&mut self, _obs: &Observation<'_>) {
        if let Some(t) = &mut self.tracker {
            t.on_reset();
        }
    }

    fn update(&mut self, _obs: &Observation<'_>) {}

    fn chunk(&mut self, obs: &Observation<'_>) -> Result<Vec<f32>, SourceError> {
        let input = match &mut self.tracker {
            None => policy_observation(self.policy.config(), obs)?,
            Some(tracker) => {
                // The tracker's view comes last (see `views`).
                let (tracked, frames) = obs
                    .frames
                    .split_last()
                    .ok_or_else(|| SourceError::Policy("no frames rendered".into()))?;
                let policy_obs = Observation { frames, ..*obs };
                let mut input = policy_observation(self.policy.config(), &policy_obs)?;
                if let Some(m) = input.masks.get_mut(TRACKED_CAMERA) {
                    *m = tracker.mask(obs.tick, tracked, m.width, m.height)?;
                }
                input
            }
        };
        let chunk = self
            .policy
            .predict_chunk(&input)
            .map_err(|e| SourceError::Policy(e.to_string()))?;
        self.handover = chunk.handover();
        let mut actions = chunk.actions;
        let moved = self.bounds.clamp(&mut actions) as u64;
        if moved > 0 && self.clamped == 0 {
            tracing::warn!(model = %self.model_id, moved,
                "predicted actions outside the robot's ranges: clamped (counted)");
        }
        self.clamped += moved;
        Ok(actions)
    }

    fn is_idle(&self) -> Option<bool> {
        None
    }

    /// The handover head's flag of the last chunk (see [`PredictedChunk::handover`]).
    ///
    /// [`PredictedChunk::handover`]: vca_ml_worker::policy::vca::PredictedChunk::handover
    fn handover(&self, _t_obs: u64) -> bool {
        self.handover
    }
}

/// The views a policy of `config` is fed: its cameras at their resolution.
pub fn policy_views(config: &VcaConfig) -> Vec<View> {
    config
        .cameras
        .iter()
        .map(|c| View {
            camera: c.name.clone(),
            width: c.width as u32,
            height: c.height as u32,
        })
        .collect()
}

/// What a policy of `config` is fed at `obs`: each camera's rendered frame, for a masked camera
/// the ground-truth mask of the clicked instance (empty before a click), and the proprio
/// features. Errors when the frames or the robot's axes do not fit the model.
pub fn policy_observation(
    config: &VcaConfig,
    obs: &Observation<'_>,
) -> Result<PolicyObservation, SourceError> {
    if obs.frames.len() != config.cameras.len() {
        return Err(SourceError::Policy(format!(
            "{} frames rendered, the model has {} cameras",
            obs.frames.len(),
            config.cameras.len()
        )));
    }
    let dim = obs.measured.len();
    if config.action_dim as usize != dim {
        return Err(SourceError::Policy(format!(
            "the model's actions have {} values, the robot has {dim} axes",
            config.action_dim
        )));
    }
    let mut images = BTreeMap::new();
    let mut masks = BTreeMap::new();
    for (cam, frame) in config.cameras.iter().zip(obs.frames) {
        let (h, w) = (frame.height as usize, frame.width as usize);
        images.insert(
            cam.name.clone(),
            Image {
                height: h,
                width: w,
                data: frame.rgb.clone(),
            },
        );
        if cam.masked {
            let mask = match obs.target {
                Some(id) => Mask {
                    height: h,
                    width: w,
                    data: frame.mask_of(id),
                },
                None => Mask::empty(h, w),
            };
            masks.insert(cam.name.clone(), mask);
        }
    }
    Ok(PolicyObservation {
        images,
        masks,
        proprio: obs.proprio.to_vec(),
    })
}
