//! Small CPU configurations of VCA and vanilla ACT for the simulated robot: vca-small's
//! network (small CNN trunks, D = 64, 2 encoder layers) on the simulation's cameras at a low
//! resolution, rt-core's 29 proprio features and the robot's joint-position actions.

use vca_ml_worker::policy::vca::{CameraConfig, EncoderKind, VcaConfig, VcaConfigError};

/// What the simulated robot's model sees and does.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SimModel {
    /// Scene camera names, in token order; the first is the head camera (the masked one).
    pub cameras: Vec<String>,
    /// Image size (width, height), pixels: the recorded episodes' resolution.
    pub resolution: (u32, u32),
    /// Proprio features (rt-core: 29 for two arms).
    pub proprio_dim: i64,
    /// Actions per step (the robot's axes: 14 for config/sim.toml).
    pub action_dim: i64,
    /// Actions per chunk.
    pub chunk_size: i64,
    /// The image and mask trunks.
    pub trunk: EncoderKind,
}

impl Default for SimModel {
    /// head, wrist_left, wrist_right at 64x48; 29 proprio; 14 actions; chunks of 100 (2 s at
    /// 50 Hz, ACT's default: a chunk spans a pause and the motion after it, which 25 did not,
    /// see docs/results/2026-12-24-memorisation-perturbed.md); the stride-8 small trunk (8x6
    /// tokens per view).
    fn default() -> Self {
        SimModel {
            cameras: vec!["head".into(), "wrist_left".into(), "wrist_right".into()],
            resolution: (64, 48),
            proprio_dim: 29,
            action_dim: 14,
            chunk_size: 100,
            trunk: EncoderKind::SmallCnn8,
        }
    }
}

impl SimModel {
    /// The VCA configuration (`masked`: the head camera has a mask encoder) or, unmasked,
    /// vanilla ACT (the same network without the mask token).
    pub fn config(&self, masked: bool) -> Result<VcaConfig, VcaConfigError> {
        let mut c = VcaConfig::named(if masked {
            "vca-small"
        } else {
            "vca-nomask-small"
        })?;
        c.name = if masked {
            "sim-vca-small"
        } else {
            "sim-act-small"
        }
        .into();
        c.cameras = self
            .cameras
            .iter()
            .enumerate()
            .map(|(i, n)| CameraConfig {
                name: n.clone(),
                height: i64::from(self.resolution.1),
                width: i64::from(self.resolution.0),
                masked: masked && i == 0,
            })
            .collect();
        c.proprio_dim = self.proprio_dim;
        c.action_dim = self.action_dim;
        c.chunk_size = self.chunk_size;
        c.image_encoder = self.trunk;
        c.mask_encoder = self.trunk;
        // The scene's demonstrations record the expert's handover flag: learn it.
        c.handover_head = true;
        c.validate()?;
        Ok(c)
    }
}
