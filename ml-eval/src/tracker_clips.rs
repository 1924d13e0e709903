//! Clips for training and measuring the tracker, from the simulator: the scripted expert does
//! a seeded scene's task in the lock-step simulation (the arms reach, grasp, hand over and
//! occlude the target as in the policy's episodes) while the head camera is rendered at the
//! tracker's resolution every few policy ticks; clips of consecutive frames are cut at random
//! places, each with the clicked object's ground-truth mask in every frame and a click drawn
//! uniformly on its mask in the first frame (SAM 2's first click: a point of the object).
//!
//! Scenes are the pipeline's: the same task, variant and seed give the same scene, so seed
//! ranges keep training and measurement apart exactly as for the policies.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use vca_ml_worker::train::tracker::Clip;
use vca_robot::config::RobotConfig;
use vca_sim_scene::eval::Condition;
use vca_sim_scene::expert::ExpertError;
use vca_sim_scene::lockstep::{LockstepError, LockstepSim};
use vca_sim_scene::service::Renderer;
use vca_sim_scene::{TaskKind, TaskSpec, Variant, task};

/// Policy ticks after the click before the expert's idleness ends an episode (as the
/// collection waits).
const SETTLE_TICKS: u64 = 25;

/// What clips to cut from each episode.
#[derive(Debug, Clone, PartialEq)]
pub struct ClipSpec {
    /// The task and visual variant of the scenes.
    pub condition: Condition,
    /// The head camera's rendered size, pixels (width, height).
    pub resolution: (u32, u32),
    /// Frames per clip.
    pub frames: usize,
    /// Policy ticks between a clip's frames (the tracker's frame interval; 5 at 50 Hz: 10
    /// frames/s).
    pub frame_every: u64,
    /// Clips cut from each episode.
    pub clips_per_episode: usize,
    /// Smallest share of the frame the target covers in a clip's first frame (where it is
    /// clicked); at least one pixel.
    pub min_area: f64,
    /// The longest episode, simulated seconds (the expert finishes basic tasks well within).
    pub time_limit_s: f64,
}

impl Default for ClipSpec {
    fn default() -> Self {
        Self {
            condition: Condition::task(TaskKind::BlockSorting, Variant::Basic),
            resolution: (256, 192),
            frames: 8,
            frame_every: 5,
            clips_per_episode: 8,
            min_area: 4e-4,
            time_limit_s: 60.0,
        }
    }
}

/// An episode that gave no clips.
#[derive(Debug, thiserror::Error)]
pub enum ClipError {
    /// The scene could not be built.
    #[error(transparent)]
    Scene(#[from] LockstepError),
    /// The expert refused the target.
    #[error("scene {seed}: {source}")]
    Expert {
        /// The scene's seed.
        seed: u64,
        /// Why.
        source: ExpertError,
    },
    /// The tracker failed on a frame of the scene.
    #[error("scene {seed}: tracker: {message}")]
    Tracker {
        /// The scene's seed.
        seed: u64,
        /// Why.
        message: String,
    },
}

/// The clips of scene `seed` (see the [module docs](self)); fewer than
/// `spec.clips_per_episode` when the episode is too short or the target seldom visible.
pub fn episode_clips(
    config: &RobotConfig,
    spec: &ClipSpec,
    seed: u64,
) -> Result<Vec<Clip>, ClipError> {
    let task_spec = TaskSpec {
        kind: spec.condition.kind,
        variant: spec.condition.variant,
        seed,
    };
    let mut sim = LockstepSim::new(config, &task_spec)?;
    let mut renderer = Renderer::new(&sim.scene, Some(spec.resolution));
    let head = renderer.head();
    let target = task::choose_target(&sim.scene, seed);
    sim.prompt_instance(target)
        .map_err(|source| ClipError::Expert { seed, source })?;
    let max_ticks = (spec.time_limit_s * 50.0) as u64;
    let every = spec.frame_every.max(1);
    let mut frames: Vec<Vec<u8>> = Vec::new();
    let mut masks: Vec<Vec<u8>> = Vec::new();
    for tick in 0..max_ticks {
        if tick % every == 0 {
            let f = renderer.render(&mut sim.scene, head);
            frames.push(f.rgb.clone());
            masks.push(f.mask_of(target));
        }
        // The expert plans on the ticks after the click: idle only counts once it has begun.
        if tick >= SETTLE_TICKS && sim.expert.is_idle() {
            break;
        }
        sim.policy_step();
    }
    let (w, h) = spec.resolution;
    let min_area = ((spec.min_area * f64::from(w) * f64::from(h)).ceil() as usize).max(1);
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5eed_c11b_7a0c_4e21);
    let n = spec.frames.max(1);
    let starts: Vec<usize> = (0..frames.len().saturating_sub(n - 1))
        .filter(|&s| masks[s].iter().filter(|&&m| m != 0).count() >= min_area)
        .collect();
    let mut clips = Vec::new();
    for _ in 0..spec.clips_per_episode {
        if starts.is_empty() {
            break;
        }
        let s = starts[rng.random_range(0..starts.len())];
        let on: Vec<usize> = masks[s]
            .iter()
            .enumerate()
            .filter(|(_, m)| **m != 0)
            .map(|(i, _)| i)
            .collect();
        let p = on[rng.random_range(0..on.len())];
        clips.push(Clip {
            width: w,
            height: h,
            frames: frames[s..s + n].to_vec(),
            masks: masks[s..s + n].to_vec(),
            click: ((p % w as usize) as f32 + 0.5, (p / w as usize) as f32 + 0.5),
        });
    }
    Ok(clips)
}
