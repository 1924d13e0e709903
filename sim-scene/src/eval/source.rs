//! [`ChunkSource`]: what the lock-step simulation takes its action chunks from. The scripted
//! expert implements it here; the learned policies (VCA, vanilla ACT) implement it in
//! vca-ml-worker (which links libtorch; this crate does not).

use crate::expert::{Expert, ExpertError};
use crate::render::Frame;
use crate::scene::Scene;

/// A camera view a source wants rendered for its chunks: one of the scene's cameras at its own
/// resolution (the intrinsics are rescaled, as `--resolution` does for the demo).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct View {
    /// The scene camera's name (`head`, `wrist_left`, `wrist_right` by default).
    pub camera: String,
    /// Columns, pixels.
    pub width: u32,
    /// Rows, pixels.
    pub height: u32,
}

/// What a source sees at one policy tick.
#[derive(Debug, Clone, Copy)]
pub struct Observation<'a> {
    /// The policy tick (the simulation starts at 0).
    pub tick: u64,
    /// The whole scene: ground truth, which only the scripted expert may use (a learned policy
    /// reads `frames`, the masks in them and `proprio`).
    pub scene: &'a Scene,
    /// Measured positions per arm (joints rad, gripper opening 0..1), scene layout.
    pub measured: &'a [f64],
    /// vca-robot's proprio features of the measured positions (per arm: tool position m, 6-D
    /// rotation, gripper; then the relative pose for two arms: 29 values), as vca-rt publishes.
    pub proprio: &'a [f32],
    /// The views of [`ChunkSource::views`], in order, rendered now; empty in
    /// [`ChunkSource::update`] and for sources that ask for none.
    pub frames: &'a [Frame],
    /// The instance the last prompt selected (through the clicked pixel's ground-truth id),
    /// `None` before any prompt and after a reset. A view's ground-truth mask of it is
    /// `frame.mask_of(id)` (0/1 per pixel).
    pub target: Option<u16>,
}

/// Why a source could not act.
#[derive(Debug, thiserror::Error)]
pub enum SourceError {
    /// The scripted expert refused the prompt (not an object, not on the table, no plan).
    #[error(transparent)]
    Expert(#[from] ExpertError),
    /// A learned policy failed (inference error, wrong sizes).
    #[error("policy: {0}")]
    Policy(String),
}

/// A producer of action chunks in joint-position space (scene layout: per arm its joints in
/// rad, then the gripper opening 0..1). `Send`, so that an evaluation can run its trials on
/// several threads, a source each ([`crate::eval::harness::evaluate`]).
pub trait ChunkSource: std::fmt::Debug + Send {
    /// What the chunks' `model_id` says (e.g. `scripted-expert`, a checkpoint's name).
    fn model_id(&self) -> String;
    /// Whether the source is conditioned on the prompted target (false for vanilla ACT: it
    /// picks some block by itself, and the eval judges it as the paper's baseline).
    fn takes_target(&self) -> bool;
    /// The views to render for [`ChunkSource::chunk`] (none for the expert).
    fn views(&self) -> Vec<View>;
    /// Actions per chunk.
    fn chunk_len(&self) -> usize;
    /// A target prompt: `target` is the instance under the clicked pixel.
    fn on_prompt(&mut self, obs: &Observation<'_>, target: u16) -> Result<(), SourceError>;
    /// A reset prompt.
    fn on_reset(&mut self, obs: &Observation<'_>);
    /// Called every policy tick before any chunk of that tick (`obs.frames` is empty).
    fn update(&mut self, obs: &Observation<'_>);
    /// The chunk for `obs.tick`: `chunk_len() x dim` values, row-major.
    fn chunk(&mut self, obs: &Observation<'_>) -> Result<Vec<f32>, SourceError>;
    /// Whether it has finished what it was asked (the expert's plan ran out); `None` when the
    /// source cannot tell (a learned policy: trials then run to their time limit).
    fn is_idle(&self) -> Option<bool>;
    /// Whether the chunk for `t_obs` is flagged as a handover (`ActionChunk::handover`: rt-core
    /// then applies the smaller handover clearance to the wrists and tools). A learned policy
    /// flags none today.
    fn handover(&self, _t_obs: u64) -> bool {
        false
    }
}

impl ChunkSource for Expert {
    fn model_id(&self) -> String {
        crate::expert::MODEL_ID.into()
    }

    fn takes_target(&self) -> bool {
        true
    }

    fn views(&self) -> Vec<View> {
        Vec::new()
    }

    fn chunk_len(&self) -> usize {
        self.config().chunk_len
    }

    fn on_prompt(&mut self, obs: &Observation<'_>, target: u16) -> Result<(), SourceError> {
        Expert::on_prompt(self, obs.scene, target, obs.tick, obs.measured)?;
        Ok(())
    }

    fn on_reset(&mut self, obs: &Observation<'_>) {
        Expert::on_reset(self, obs.scene, obs.tick, obs.measured);
    }

    fn update(&mut self, obs: &Observation<'_>) {
        Expert::update(self, obs.scene, obs.tick, obs.measured);
    }

    fn chunk(&mut self, obs: &Observation<'_>) -> Result<Vec<f32>, SourceError> {
        Ok(Expert::chunk(self, obs.tick))
    }

    fn is_idle(&self) -> Option<bool> {
        Some(Expert::is_idle(self))
    }

    fn handover(&self, t_obs: u64) -> bool {
        Expert::handover(self, t_obs)
    }
}
