//! `vca-ml-eval train-tracker`: the tracker trained on simulated video
//! ([`crate::tracker_clips`]) with vca-ml-worker's [`TrackerTrainer`], checkpointed and
//! resumable, validated on clips of scenes disjoint from the training scenes.
//!
//! Clips come from a pool of the most recent episodes' clips: every `steps_per_episode` steps
//! the next training scene's episode replaces the oldest, and each step draws its batch from
//! the pool with a generator seeded by the step, so a resumed run rebuilds the pool and draws
//! exactly what the uninterrupted run would have drawn.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use rand::SeedableRng;
use rand::seq::IndexedRandom;
use rand_chacha::ChaCha8Rng;
use tch::Device;
use vca_ml_worker::tracker::TrackerConfig;
use vca_ml_worker::train::tracker::{
    Clip, STATE_FILE, StepLoss, TrackerTrainConfig, TrackerTrainError, TrackerTrainer,
};
use vca_robot::config::RobotConfig;

use crate::tracker_clips::{ClipError, ClipSpec, episode_clips};

/// The learning curve's file in the run's folder: step, mean training loss since the last
/// row, validation mean IoU.
pub const CURVE_FILE: &str = "tracker_curve.csv";

/// One training run.
#[derive(Debug, Clone)]
pub struct TrackerRun {
    /// The run's folder (checkpoint, curve).
    pub out: PathBuf,
    /// The network.
    pub model: TrackerConfig,
    /// Steps, rates, loss weights, initial-weight seed.
    pub train: TrackerTrainConfig,
    /// The clips' task, resolution and length.
    pub clips: ClipSpec,
    /// Clips per step.
    pub batch_size: usize,
    /// Episodes whose clips are drawn from at once.
    pub pool_episodes: usize,
    /// Steps between new episodes.
    pub steps_per_episode: usize,
    /// Scene seed of the first training episode (then one after the other).
    pub seed: u64,
    /// Scene seed of the first validation episode (keep it away from the training scenes).
    pub val_seed: u64,
    /// Validation episodes (their clips all validated).
    pub val_episodes: usize,
    /// Steps between checkpoints (each with a validation).
    pub checkpoint_every: usize,
    /// Continue the run saved in `out`.
    pub resume: bool,
}

/// What a finished run measured.
#[derive(Debug, Clone, PartialEq)]
pub struct TrackerRunSummary {
    /// Steps of the run (also those of an earlier process, when resumed).
    pub steps: usize,
    /// Mean wall time of this process's steps, ms (clip generation excluded).
    pub step_ms: f64,
    /// Mean wall time of an episode's clip generation, ms.
    pub episode_ms: f64,
    /// The last validation's mean IoU.
    pub val_miou: f64,
    /// Validation clips.
    pub val_clips: usize,
    /// The last checkpoint's mean training loss.
    pub train_loss: f64,
}

/// A run that could not go on.
#[derive(Debug, thiserror::Error)]
pub enum TrackerRunError {
    /// Training failed.
    #[error(transparent)]
    Train(#[from] TrackerTrainError),
    /// An episode could not be simulated.
    #[error(transparent)]
    Clips(#[from] ClipError),
    /// Validation scenes gave no clip.
    #[error(
        "the validation scenes {0} gave no clip (is the target ever visible at this resolution?)"
    )]
    NoValidation(String),
    /// The curve file could not be written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
}

/// Runs `run` on the robot of `config` (see the [module docs](self)); `progress(step, loss)`
/// after each step.
pub fn train_tracker(
    run: &TrackerRun,
    config: &RobotConfig,
    mut progress: impl FnMut(usize, &StepLoss),
) -> Result<TrackerRunSummary, TrackerRunError> {
    let mut trainer = if run.resume && run.out.join(STATE_FILE).exists() {
        let steps = run.train.steps;
        let decay = run.train.lr_decay;
        TrackerTrainer::resume(&run.out, Device::Cpu, |t| {
            t.steps = steps;
            t.lr_decay = decay;
        })?
    } else {
        TrackerTrainer::new(run.model.clone(), run.train.clone(), Device::Cpu)?
    };
    let mut episode_ms = Vec::new();
    let mut episode = |k: u64| -> Result<Vec<Clip>, TrackerRunError> {
        let t0 = Instant::now();
        let clips = episode_clips(config, &run.clips, run.seed + k)?;
        episode_ms.push(t0.elapsed().as_secs_f64() * 1e3);
        Ok(clips)
    };
    // Validation measures the task itself: whole frames.
    let val_spec = ClipSpec {
        max_zoom: 1.0,
        ..run.clips.clone()
    };
    let val: Vec<Clip> = (0..run.val_episodes as u64)
        .map(|k| episode_clips(config, &val_spec, run.val_seed + k))
        .collect::<Result<Vec<_>, _>>()?
        .into_iter()
        .flatten()
        .collect();
    if val.is_empty() && run.val_episodes > 0 {
        return Err(TrackerRunError::NoValidation(format!(
            "{}..{}",
            run.val_seed,
            run.val_seed + run.val_episodes as u64
        )));
    }
    let per_episode = run.steps_per_episode.max(1);
    let pool_len = run.pool_episodes.max(1);
    // The pool as the uninterrupted run has it at the current step.
    let start = trainer.state().step;
    let newest = (start / per_episode) as u64;
    let mut pool: std::collections::VecDeque<Vec<Clip>> =
        (newest.saturating_sub(pool_len as u64 - 1)..=newest)
            .map(&mut episode)
            .collect::<Result<_, _>>()?;
    let curve = run.out.join(CURVE_FILE);
    let mut step_time = 0.0;
    let mut steps_here = 0usize;
    let mut val_miou = trainer.state().validation.last().map_or(0.0, |v| v.1);
    // The loss terms since the last checkpoint, summed (the curve's per-term columns).
    let mut terms = [0.0f64; 4];
    let mut term_steps = 0usize;
    while trainer.state().step < run.train.steps {
        let step = trainer.state().step;
        if step > start && step % per_episode == 0 {
            pool.push_back(episode((step / per_episode) as u64)?);
            while pool.len() > pool_len {
                pool.pop_front();
            }
        }
        let all: Vec<&Clip> = pool.iter().flatten().collect();
        let mut rng = ChaCha8Rng::seed_from_u64(run.seed ^ (step as u64).wrapping_mul(0x9e37_79b9));
        let batch: Vec<Clip> = all
            .choose_multiple(&mut rng, run.batch_size.max(1))
            .map(|c| (*c).clone())
            .collect();
        let t0 = Instant::now();
        let loss = trainer.step(&batch)?;
        step_time += t0.elapsed().as_secs_f64();
        steps_here += 1;
        progress(trainer.state().step, &loss);
        for (sum, v) in terms
            .iter_mut()
            .zip([loss.mask, loss.dice, loss.iou, loss.class])
        {
            *sum += v;
        }
        term_steps += 1;
        let done = trainer.state().step;
        if done % run.checkpoint_every.max(1) == 0 || done == run.train.steps {
            if !val.is_empty() {
                val_miou = trainer.validate(&val)?;
            }
            trainer.save(&run.out)?;
            let (s, l) = *trainer.state().history.last().expect("saved with a step");
            let n = term_steps.max(1) as f64;
            append_curve(&curve, s, l, terms.map(|t| t / n), val_miou)?;
            terms = [0.0; 4];
            term_steps = 0;
        }
    }
    let n_ep = episode_ms.len().max(1) as f64;
    Ok(TrackerRunSummary {
        steps: trainer.state().step,
        step_ms: step_time * 1e3 / steps_here.max(1) as f64,
        episode_ms: episode_ms.iter().sum::<f64>() / n_ep,
        val_miou,
        val_clips: val.len(),
        train_loss: trainer.state().history.last().map_or(f64::NAN, |h| h.1),
    })
}

/// One row of [`CURVE_FILE`]: the step, the mean training loss since the last row and its
/// terms (focal, dice, IoU, object score; unweighted, per object), the validation mIoU.
fn append_curve(
    path: &Path,
    step: usize,
    loss: f64,
    terms: [f64; 4],
    miou: f64,
) -> Result<(), TrackerRunError> {
    let io = |source| TrackerRunError::Io {
        path: path.to_path_buf(),
        source,
    };
    let new = !path.exists();
    let mut f = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(path)
        .map_err(io)?;
    if new {
        writeln!(f, "step,train_loss,focal,dice,iou,class,val_miou").map_err(io)?;
    }
    let [focal, dice, iou, class] = terms;
    writeln!(
        f,
        "{step},{loss:.6},{focal:.6},{dice:.6},{iou:.6},{class:.6},{miou:.4}"
    )
    .map_err(io)
}
