//! Clips for training and measuring the tracker, from the simulator: the scripted expert does
//! a seeded scene's task in the lock-step simulation (the arms reach, grasp, hand over and
//! occlude the target as in the policy's episodes) while the head camera is rendered at the
//! tracker's resolution every few policy ticks; clips of consecutive frames are cut at random
//! places, each with the clicked object's ground-truth mask in every frame and a click drawn
//! uniformly on its mask in the first frame (SAM 2's first click: a point of the object).
//!
//! With `max_zoom` above 1, each clip is a crop of its frames (the same window in every frame,
//! holding the click) scaled back to the frame size by a factor drawn log-uniformly in
//! `[1, max_zoom]`: scale augmentation, so that the small objects of the head view also appear
//! at sizes a network from random weights learns first (at 256x192 a block covers about 80
//! pixels, a fraction of one 16-pixel token). Measurement clips are never zoomed.
//!
//! Scenes are the pipeline's: the same task, variant and seed give the same scene, so seed
//! ranges keep training and measurement apart exactly as for the policies.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tch::{Kind, Tensor};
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
    /// The largest zoom of a clip's crop (1: whole frames; see the [module docs](self)).
    pub max_zoom: f64,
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
            max_zoom: 1.0,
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

/// The scripted expert doing the task of a seeded scene on the target the eval would click
/// (`task::choose_target`), a policy tick at a time: what clips are cut from and what the
/// tracker's quality is measured on.
#[derive(Debug)]
pub struct ExpertEpisode {
    /// The simulation (its scene renders the frames).
    pub sim: LockstepSim,
    /// The prompted object.
    pub target: u16,
    tick: u64,
    max_ticks: u64,
    done: bool,
}

impl ExpertEpisode {
    /// Scene `seed` of `condition`, the target prompted at tick 0; at most `time_limit_s`
    /// simulated seconds.
    pub fn start(
        config: &RobotConfig,
        condition: Condition,
        time_limit_s: f64,
        seed: u64,
    ) -> Result<Self, ClipError> {
        let task_spec = TaskSpec {
            kind: condition.kind,
            variant: condition.variant,
            seed,
        };
        let mut sim = LockstepSim::new(config, &task_spec)?;
        let target = task::choose_target(&sim.scene, seed);
        sim.prompt_instance(target)
            .map_err(|source| ClipError::Expert { seed, source })?;
        let max_ticks = (time_limit_s * f64::from(config.rates.policy_hz)) as u64;
        Ok(Self {
            sim,
            target,
            tick: 0,
            max_ticks,
            done: max_ticks == 0,
        })
    }

    /// The current policy tick (0 at the prompt).
    pub fn tick(&self) -> u64 {
        self.tick
    }

    /// Whether the episode goes on.
    pub fn running(&self) -> bool {
        !self.done
    }

    /// One policy tick on, or the end: the expert idle once it has begun, or the time limit.
    pub fn advance(&mut self) {
        // The expert plans on the ticks after the click: idle only counts once it has begun.
        if self.tick >= SETTLE_TICKS && self.sim.expert.is_idle() {
            self.done = true;
            return;
        }
        self.sim.policy_step();
        self.tick += 1;
        self.done = self.tick >= self.max_ticks;
    }
}

/// A pixel drawn uniformly among the set pixels of `mask` (`width` columns; at least one set),
/// as a click at its centre.
fn click_on(mask: &[u8], width: u32, rng: &mut ChaCha8Rng) -> (f32, f32) {
    let on: Vec<usize> = mask
        .iter()
        .enumerate()
        .filter(|(_, m)| **m != 0)
        .map(|(i, _)| i)
        .collect();
    let p = on[rng.random_range(0..on.len())];
    let w = width as usize;
    ((p % w) as f32 + 0.5, (p / w) as f32 + 0.5)
}

/// The clips of scene `seed` (see the [module docs](self)); fewer than
/// `spec.clips_per_episode` when the episode is too short or the target seldom visible.
pub fn episode_clips(
    config: &RobotConfig,
    spec: &ClipSpec,
    seed: u64,
) -> Result<Vec<Clip>, ClipError> {
    let mut episode = ExpertEpisode::start(config, spec.condition, spec.time_limit_s, seed)?;
    let mut renderer = Renderer::new(&episode.sim.scene, Some(spec.resolution));
    let head = renderer.head();
    let every = spec.frame_every.max(1);
    let mut frames: Vec<Vec<u8>> = Vec::new();
    let mut masks: Vec<Vec<u8>> = Vec::new();
    while episode.running() {
        if episode.tick() % every == 0 {
            let f = renderer.render(&mut episode.sim.scene, head);
            frames.push(f.rgb.clone());
            masks.push(f.mask_of(episode.target));
        }
        episode.advance();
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
        let clip = Clip {
            width: w,
            height: h,
            frames: frames[s..s + n].to_vec(),
            masks: masks[s..s + n].to_vec(),
            click: click_on(&masks[s], w, &mut rng),
        };
        clips.push(if spec.max_zoom > 1.0 {
            let zoom = spec.max_zoom.ln() * rng.random::<f64>();
            zoomed(clip, zoom.exp(), &mut rng)
        } else {
            clip
        });
    }
    Ok(clips)
}

/// `clip` cropped to a window `1/zoom` of its size that holds the click (placed uniformly
/// where it does), scaled back to the clip's size (frames bilinear, masks nearest), with a new
/// click drawn uniformly on the zoomed object.
fn zoomed(clip: Clip, zoom: f64, rng: &mut ChaCha8Rng) -> Clip {
    let (w, h) = (f64::from(clip.width), f64::from(clip.height));
    let (cw, ch) = ((w / zoom).round().max(1.0), (h / zoom).round().max(1.0));
    let (cx, cy) = (f64::from(clip.click.0), f64::from(clip.click.1));
    // Left edges in [cx - cw, cx) within the frame: the click inside the window.
    let x0 = rng.random_range((cx - cw + 1.0).max(0.0).floor()..=(cx.floor()).min(w - cw)) as i64;
    let y0 = rng.random_range((cy - ch + 1.0).max(0.0).floor()..=(cy.floor()).min(h - ch)) as i64;
    let (cw, ch) = (cw as i64, ch as i64);
    let (fw, fh) = (i64::from(clip.width), i64::from(clip.height));
    let resize = |data: &[u8], channels: i64, nearest: bool| -> Vec<u8> {
        let t = Tensor::from_slice(data)
            .view([fh, fw, channels])
            .narrow(0, y0, ch)
            .narrow(1, x0, cw)
            .permute([2, 0, 1])
            .unsqueeze(0)
            .to_kind(Kind::Float);
        let t = if nearest {
            t.upsample_nearest2d([fh, fw], None, None)
        } else {
            t.upsample_bilinear2d([fh, fw], false, None, None)
        };
        let t = t
            .round()
            .clamp(0.0, 255.0)
            .to_kind(Kind::Uint8)
            .squeeze_dim(0)
            .permute([1, 2, 0])
            .contiguous()
            .flatten(0, -1);
        Vec::<u8>::try_from(&t).expect("a uint8 tensor converts")
    };
    let masks: Vec<Vec<u8>> = clip.masks.iter().map(|m| resize(m, 1, true)).collect();
    // The click drawn afresh on the zoomed mask (the clicked pixel, inside the window, covers
    // at least one pixel of it).
    let click = click_on(&masks[0], clip.width, rng);
    Clip {
        frames: clip.frames.iter().map(|f| resize(f, 3, false)).collect(),
        masks,
        click,
        ..clip
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_zoomed_clip_holds_the_clicked_object_larger() {
        let (w, h) = (16u32, 12u32);
        let mut mask = vec![0u8; 16 * 12];
        for y in 5..7 {
            for x in 5..7 {
                mask[y * 16 + x] = 1;
            }
        }
        let frame: Vec<u8> = mask.iter().flat_map(|&m| [m * 200, 10, 10]).collect();
        let clip = Clip {
            width: w,
            height: h,
            frames: vec![frame.clone(), frame],
            masks: vec![mask.clone(), mask],
            click: (6.5, 6.5),
        };
        for seed in 0..20 {
            let z = zoomed(clip.clone(), 2.0, &mut ChaCha8Rng::seed_from_u64(seed));
            z.check().unwrap();
            let area = z.masks[0].iter().filter(|&&m| m != 0).count();
            assert_eq!(area, 16, "seed {seed}: a 2x2 object at zoom 2");
            let (x, y) = (z.click.0 as usize, z.click.1 as usize);
            assert_eq!(
                z.masks[0][y * 16 + x],
                1,
                "seed {seed}: the click is on the object"
            );
            // Frames and masks moved together: the object's pixels are the red ones.
            for (i, &m) in z.masks[1].iter().enumerate() {
                assert_eq!(m != 0, z.frames[1][3 * i] > 100, "seed {seed} pixel {i}");
            }
        }
        // Any factor: the click stays on the object (the trainer refuses a clip otherwise).
        for seed in 0..50 {
            let zoom = 1.0 + seed as f64 * 0.07;
            let z = zoomed(clip.clone(), zoom, &mut ChaCha8Rng::seed_from_u64(seed));
            z.check().unwrap_or_else(|e| panic!("zoom {zoom}: {e}"));
        }
    }
}
