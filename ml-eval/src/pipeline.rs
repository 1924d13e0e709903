//! The learning pipeline in simulation: collect expert episodes with random prompts in the
//! lock-step simulation (recorded as MCAP through the real recorder), train VCA and vanilla
//! ACT on them with the trainer of vca-train (`--episodes DIR`), evaluate both (and the
//! expert) with the harness on unseen scenes, and return the paper-style report.
//!
//! Layout of the output folder: `episodes/*.mcap`, `vca/` and `act/` (checkpoints, see
//! docs/vca-checkpoint.md), `report.json`, `report.csv`, `table.txt`.

use std::path::{Path, PathBuf};
use std::time::Instant;

use indicatif::{ProgressBar, ProgressStyle};
use vca_robot::config::RobotConfig;
use vca_sim_scene::eval::collect::{self, CollectConfig, CollectError, Recorded};
use vca_sim_scene::eval::{
    ChunkSource, Condition, EvalError, EvalPlan, GROUND_TRUTH_MASKS, PolicyLabel, Report, harness,
};
use vca_sim_scene::perturb::PerturbConfig;

use crate::configs::SimModel;
use crate::source::PolicySource;
use vca_ml_worker::policy::vca::{VcaCheckpointError, VcaConfigError};
use vca_ml_worker::train::dataset::sample_bytes;
use vca_ml_worker::train::{
    Dataset, EpisodeDataset, EpisodeError, EpisodeOptions, TrainConfig, TrainError, Trainer,
    VecDataset,
};

/// What the pipeline does.
#[derive(Debug, Clone)]
pub struct PipelineConfig {
    /// The robot config (config/sim.toml).
    pub robot_config: PathBuf,
    /// The output folder.
    pub out: PathBuf,
    /// The condition of the demonstrations (the paper trains on the basic one).
    pub collect_condition: Condition,
    /// Expert episodes to record.
    pub episodes: usize,
    /// Seed of episode 0 (episode i: seed + i).
    pub collect_seed: u64,
    /// Policy ticks between recorded camera frames.
    pub frame_every: u64,
    /// Simulated seconds after which an episode is stopped, s.
    pub collect_time_limit_s: f64,
    /// Offsets of the executed commands during collection (DART; the labels stay the plan).
    pub perturb: PerturbConfig,
    /// The models' cameras, resolution, dimensions and chunk size.
    pub model: SimModel,
    /// Training (steps, batch size, learning rates, seed; the same for both policies).
    pub train: TrainConfig,
    /// Device of training and evaluation (`cpu`, `cuda`, `auto`).
    pub device: String,
    /// The evaluation (its seeds should not overlap the episodes').
    pub eval: EvalPlan,
    /// Also evaluate the scripted expert (a reference column).
    pub eval_expert: bool,
    /// Also train and evaluate vanilla ACT on the same episodes (the baseline column).
    pub train_act: bool,
    /// Progress bars on stderr.
    pub progress: bool,
    /// Episodes whose samples take at most this many bytes are read into memory once before
    /// training ([`VecDataset::preload`]); larger ones are read from the MCAP files at every
    /// batch. 0: never.
    pub preload_max_bytes: u64,
}

/// One trained policy.
#[derive(Debug, Clone, PartialEq)]
pub struct Trained {
    /// `VCA` or `ACT`.
    pub label: String,
    /// The checkpoint folder.
    pub checkpoint: PathBuf,
    /// Optimiser steps.
    pub steps: usize,
    /// Samples per step.
    pub batch_size: usize,
    /// Training samples (timesteps) of the split.
    pub train_samples: usize,
    /// Wall-clock time of the steps, s.
    pub wall_s: f64,
    /// The last step's loss.
    pub final_loss: f64,
}

/// What the pipeline produced.
#[derive(Debug, Clone)]
pub struct PipelineResult {
    /// The recorded episodes.
    pub episodes: Vec<Recorded>,
    /// Wall-clock time of the recording, s.
    pub collect_wall_s: f64,
    /// VCA, then ACT (when [`PipelineConfig::train_act`]).
    pub trained: Vec<Trained>,
    /// The evaluation (expert, VCA, ACT columns).
    pub report: Report,
}

/// Why the pipeline stopped.
#[derive(Debug, thiserror::Error)]
pub enum PipelineError {
    /// The robot config did not load.
    #[error("robot config: {0}")]
    RobotConfig(String),
    /// The episode folder already holds episodes (from another run).
    #[error("{0} already holds *.mcap episodes: use another --out or remove them")]
    NotEmpty(PathBuf),
    /// Recording failed.
    #[error(transparent)]
    Collect(#[from] CollectError),
    /// The episodes could not be read for training.
    #[error(transparent)]
    Episodes(#[from] EpisodeError),
    /// A model configuration is invalid.
    #[error(transparent)]
    Config(#[from] VcaConfigError),
    /// Training failed.
    #[error(transparent)]
    Train(#[from] TrainError),
    /// A checkpoint did not load.
    #[error(transparent)]
    Checkpoint(#[from] VcaCheckpointError),
    /// The evaluation failed.
    #[error(transparent)]
    Eval(#[from] EvalError),
    /// Writing the report failed.
    #[error("{0}: {1}")]
    Io(PathBuf, std::io::Error),
}

pub(crate) fn bar(len: usize, what: &str, progress: bool) -> ProgressBar {
    if !progress {
        return ProgressBar::hidden();
    }
    let b = ProgressBar::new(len as u64);
    b.set_style(
        ProgressStyle::with_template(&format!(
            "{what:10} {{msg:28}} [{{bar:30}}] {{pos}}/{{len}} ETA {{eta}}"
        ))
        .unwrap_or_else(|_| ProgressStyle::default_bar())
        .progress_chars("=> "),
    );
    b
}

/// Trains `masked` (VCA) or vanilla ACT on the episodes of `dir` into `out`.
fn train(
    cfg: &PipelineConfig,
    dir: &Path,
    masked: bool,
    out: &Path,
) -> Result<Trained, PipelineError> {
    let job = TrainJob {
        model: &cfg.model,
        train: &cfg.train,
        device: &cfg.device,
        preload_max_bytes: cfg.preload_max_bytes,
        progress: cfg.progress,
    };
    job.run(dir, masked, out)
}

/// How a policy is trained on a folder of episodes.
#[derive(Debug, Clone, Copy)]
pub struct TrainJob<'a> {
    /// The models' cameras, resolution, dimensions and chunk size.
    pub model: &'a SimModel,
    /// Steps, batch size, learning rates, seed.
    pub train: &'a TrainConfig,
    /// `cpu`, `cuda`, `auto`.
    pub device: &'a str,
    /// Episodes of at most this many sample bytes are read into memory first (0: never).
    pub preload_max_bytes: u64,
    /// Progress bars on stderr.
    pub progress: bool,
}

impl TrainJob<'_> {
    /// Trains `masked` (VCA) or vanilla ACT on the episodes of `dir`, checkpoints into `out`.
    pub fn run(&self, dir: &Path, masked: bool, out: &Path) -> Result<Trained, PipelineError> {
        let mut config = self.model.config(masked)?;
        config.device = self.device.to_owned();
        let episodes = EpisodeDataset::open(dir, &config, &EpisodeOptions::default())?;
        let bytes = episodes.len() as u64 * sample_bytes(&config);
        let preloaded;
        let data: &dyn Dataset = if bytes <= self.preload_max_bytes {
            let b = bar(episodes.len(), "preload", self.progress);
            b.set_message(format!("{} MB", bytes / 1_000_000));
            preloaded =
                VecDataset::preload(&episodes, &mut |_| b.inc(1)).map_err(TrainError::from)?;
            b.finish_and_clear();
            tracing::info!(
                samples = preloaded.len(),
                mbytes = bytes / 1_000_000,
                "episodes read into memory"
            );
            &preloaded
        } else {
            &episodes
        };
        let mut trainer = Trainer::new(config, self.train.clone(), data)?;
        let train_samples = trainer.split().0.len();
        let started = Instant::now();
        let state = trainer.run(data, Some(out), self.progress)?;
        Ok(Trained {
            label: if masked { "VCA" } else { "ACT" }.into(),
            checkpoint: out.to_owned(),
            steps: state.step,
            batch_size: self.train.batch_size,
            train_samples,
            wall_s: started.elapsed().as_secs_f64(),
            final_loss: state.history.last().map_or(f64::NAN, |l| l.loss),
        })
    }
}

/// Evaluates one policy (None: the expert) with a progress bar.
pub fn evaluate(
    robot: &RobotConfig,
    plan: &EvalPlan,
    label: &str,
    source: Option<Box<dyn ChunkSource>>,
    progress: bool,
) -> Result<Vec<vca_sim_scene::eval::ConditionReport>, EvalError> {
    let b = bar(plan.conditions.len() * plan.trials, label, progress);
    let rows = harness::evaluate(
        robot,
        plan,
        &PolicyLabel {
            name: label.into(),
            masks: GROUND_TRUTH_MASKS.into(),
        },
        source,
        &mut |c, _| {
            b.set_message(c.name());
            b.inc(1);
        },
    )?;
    b.finish_and_clear();
    Ok(rows)
}

/// Writes `report.json`, `report.csv` and `table.txt` into `out`.
pub(crate) fn write_report(out: &Path, report: &Report) -> Result<(), PipelineError> {
    for (name, text) in [
        ("report.json", report.to_json()),
        ("report.csv", report.to_csv()),
        ("table.txt", report.table()),
    ] {
        let p = out.join(name);
        std::fs::write(&p, text).map_err(|e| PipelineError::Io(p, e))?;
    }
    Ok(())
}

/// Runs the pipeline (see the [module docs](self)).
pub fn run(cfg: &PipelineConfig) -> Result<PipelineResult, PipelineError> {
    let robot = RobotConfig::load(&cfg.robot_config)
        .map_err(|e| PipelineError::RobotConfig(format!("{}: {e}", cfg.robot_config.display())))?;
    let dir = cfg.out.join("episodes");
    if collect::has_episodes(&dir) {
        return Err(PipelineError::NotEmpty(dir));
    }
    let collect_cfg = CollectConfig {
        condition: cfg.collect_condition,
        episodes: cfg.episodes,
        seed: cfg.collect_seed,
        resolution: cfg.model.resolution,
        frame_every: cfg.frame_every,
        time_limit_s: cfg.collect_time_limit_s,
        dir: dir.clone(),
        fixed_scene: None,
        perturb: cfg.perturb,
    };
    let started = Instant::now();
    let b = bar(cfg.episodes, "collect", cfg.progress);
    let episodes = collect::collect(&robot, &collect_cfg, &mut |r| {
        b.set_message(format!("seed {} {}", r.seed, r.outcome.name()));
        b.inc(1);
    })?;
    b.finish_and_clear();
    let collect_wall_s = started.elapsed().as_secs_f64();
    tracing::info!(
        episodes = episodes.len(),
        wall_s = collect_wall_s,
        "episodes recorded"
    );
    let mut trained = Vec::new();
    let policies: &[bool] = if cfg.train_act {
        &[true, false]
    } else {
        &[true]
    };
    for &masked in policies {
        let out = cfg.out.join(if masked { "vca" } else { "act" });
        trained.push(train(cfg, &dir, masked, &out)?);
    }
    let mut rows = Vec::new();
    if cfg.eval_expert {
        rows.extend(evaluate(&robot, &cfg.eval, "expert", None, cfg.progress)?);
    }
    for t in &trained {
        let device = cfg
            .device
            .parse::<vca_ml_worker::device::DeviceRequest>()
            .ok();
        let device = device.and_then(|d| d.resolve().ok());
        let source = PolicySource::load(&t.checkpoint, device, &robot)?;
        rows.extend(evaluate(
            &robot,
            &cfg.eval,
            &t.label,
            Some(Box::new(source)),
            cfg.progress,
        )?);
    }
    let report = Report { rows };
    write_report(&cfg.out, &report)?;
    Ok(PipelineResult {
        episodes,
        collect_wall_s,
        trained,
        report,
    })
}
