//! The learning pipeline in simulation: collect expert episodes with random prompts in the
//! lock-step simulation (recorded as MCAP through the real recorder), train VCA and vanilla
//! ACT on them with the trainer of vca-train (`--episodes DIR`), evaluate both (and the
//! expert) with the harness on unseen scenes, and return the paper-style report.
//!
//! Layout of the output folder: `episodes/*.mcap` with `episodes/collect.json` (the recorded
//! episodes; written last, so its presence marks a finished collection), `vca/` and `act/`
//! (checkpoints, see docs/vca-checkpoint.md, each with its learning curve `curve.csv`),
//! `curve.png`, `report.json`, `report.csv`, `table.txt`.
//!
//! **Resume** ([`PipelineConfig::resume`]): a finished collection is reused (an unfinished one,
//! `episodes.partial/`, is recorded again: it costs under a second an episode); a policy whose
//! checkpoint holds a training state continues from its last saved step (the trainer resumes
//! exactly) and its curve after its last point; the evaluation runs again. The arguments must
//! describe the same run: a resumed collection or model that differs from them is an error
//! naming what differs.
//!
//! **Learning curve** ([`PipelineConfig::curve_every`]): training stops every so many steps,
//! saves, and evaluates the checkpoint on the first condition with
//! [`PipelineConfig::curve_trials`] trials (the first seeds of the evaluation); the final
//! evaluation is the curve's last point.

use std::path::{Path, PathBuf};
use std::time::Instant;

use serde_json::{Value, json};

use indicatif::{ProgressBar, ProgressStyle};
use vca_robot::config::RobotConfig;
use vca_sim_scene::eval::collect::{self, CollectConfig, CollectError, Recorded};
use vca_sim_scene::eval::{
    ChunkSource, Condition, EvalError, EvalPlan, PolicyLabel, Report, harness,
};
use vca_sim_scene::perturb::PerturbConfig;

use crate::configs::SimModel;
use crate::curve::{CURVE_FILE, Curve, CurveError, CurvePoint};
use crate::plot::{PlotError, plot_curves};
use crate::source::PolicySource;
use vca_ml_worker::policy::vca::{VcaCheckpointError, VcaConfigError};
use vca_ml_worker::train::dataset::sample_bytes;
use vca_ml_worker::train::trainer::TRAIN_STATE_FILE;
use vca_ml_worker::train::{
    Dataset, EpisodeDataset, EpisodeError, EpisodeOptions, StepPhases, Strided, TrainConfig,
    TrainError, TrainState, Trainer, VecDataset, differing_keys,
};
use vca_sim_scene::task::Outcome;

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
    /// Fraction of the episodes with a reset mid-reach (the expert returns home and waits).
    pub reset_fraction: f64,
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
    /// Evaluation threads, each with its own copy of the policy and one libtorch thread
    /// ([`harness::evaluate_on`]): the same results in less wall time, up to the cores.
    pub eval_jobs: usize,
    /// Also train and evaluate vanilla ACT on the same episodes (the baseline column).
    pub train_act: bool,
    /// Progress bars on stderr.
    pub progress: bool,
    /// Episodes whose samples take at most this many bytes are read into memory once before
    /// training ([`VecDataset::preload`]); larger ones are read from the MCAP files at every
    /// batch. 0: never.
    pub preload_max_bytes: u64,
    /// Continue the run already in `out` (see the [module docs](self)).
    pub resume: bool,
    /// Evaluate each policy every this many training steps for its learning curve (0: only at
    /// the end).
    pub curve_every: usize,
    /// Trials of each curve point before the end (the first condition, the evaluation's first
    /// seeds).
    pub curve_trials: usize,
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
    /// Wall-clock time of this run's steps (not of a resumed run's earlier ones), s.
    pub wall_s: f64,
    /// The step the training resumed from (0: a fresh run).
    pub resumed_from: usize,
    /// The last step's loss.
    pub final_loss: f64,
    /// The last validation L1, if the run validates.
    pub final_val: Option<f64>,
    /// The learning curve (its last point is added by the final evaluation).
    pub curve: Curve,
    /// Wall-clock time of this run's curve evaluations, s.
    pub curve_wall_s: f64,
    /// Where this run's steps spent their time.
    pub phases: StepPhases,
}

/// What the pipeline produced.
#[derive(Debug, Clone)]
pub struct PipelineResult {
    /// The recorded episodes.
    pub episodes: Vec<Recorded>,
    /// Whether this run recorded them (false: a resumed run reused them).
    pub collected_now: bool,
    /// Wall-clock time of this run's recording, s (0 when reused).
    pub collect_wall_s: f64,
    /// Wall-clock time of the final evaluation (expert and policies), s.
    pub eval_wall_s: f64,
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
    #[error(
        "{0} already holds *.mcap episodes: continue that run with --resume, or use another --out"
    )]
    NotEmpty(PathBuf),
    /// A resumed run's saved state does not match the arguments.
    #[error("--resume: {0}")]
    Mismatch(String),
    /// The learning curve could not be read or written.
    #[error(transparent)]
    Curve(#[from] CurveError),
    /// The learning curve could not be drawn.
    #[error(transparent)]
    Plot(#[from] PlotError),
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

/// A progress bar of `len` steps labelled `what` (hidden without `progress`).
pub fn progress_bar(len: usize, what: &str, progress: bool) -> ProgressBar {
    bar(len, what, progress)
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
    /// Trains `masked` (VCA) or vanilla ACT on the episodes of `dir`, checkpoints into `out`
    /// (a fresh run, whatever `out` holds).
    pub fn run(&self, dir: &Path, masked: bool, out: &Path) -> Result<Trained, PipelineError> {
        self.run_with_curve(dir, masked, out, false, &[], &mut |_, _| Ok(0.0))
    }

    /// As [`TrainJob::run`], stopping at each of `stops` (steps before the last) to save and
    /// call `at_stop(step, state)` (which returns the wall time it spent, s); with `resume`,
    /// continues the training state saved in `out` (checked against this job's model and
    /// settings), skipping the stops it has passed.
    pub fn run_with_curve(
        &self,
        dir: &Path,
        masked: bool,
        out: &Path,
        resume: bool,
        stops: &[usize],
        at_stop: &mut dyn FnMut(usize, &TrainState) -> Result<f64, PipelineError>,
    ) -> Result<Trained, PipelineError> {
        let mut config = self.model.config(masked)?;
        config.device = self.device.to_owned();
        let saved_step = if resume {
            saved_training(out, &config, self.train)?
        } else {
            None
        };
        let recorded = EpisodeDataset::open(dir, &config, &EpisodeOptions::default())?;
        let episodes = Strided::new(&recorded, self.train.sample_every);
        if self.train.sample_every > 1 {
            tracing::info!(
                recorded = recorded.len(),
                kept = episodes.len(),
                every = self.train.sample_every,
                "training on every n-th recorded sample"
            );
        }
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
        let resumed_from = saved_step.unwrap_or(0);
        // A resumed run past the requested steps is reported as it is.
        let total = self.train.steps.max(resumed_from);
        let mut targets: Vec<usize> = stops.iter().copied().filter(|&s| s < total).collect();
        targets.push(total);
        if let Some(step) = saved_step {
            tracing::info!(step, dir = %out.display(), "resuming the training");
        }
        let mut step = resumed_from;
        let mut wall_s = 0.0;
        let mut curve_wall_s = 0.0;
        let mut last: Option<(TrainState, usize)> = None;
        let mut phases = StepPhases::default();
        for &target in &targets {
            // Stops behind the saved step are passed; one at it is visited again (its curve
            // point may be what the interrupted run did not finish).
            if target < step {
                continue;
            }
            let mut trainer = if step == 0 && saved_step.is_none() {
                let mut first = self.train.clone();
                first.steps = target;
                Trainer::new(config.clone(), first, data)?
            } else {
                Trainer::resume(out, data, |train| {
                    train.steps = target.max(step);
                    train.lr_decay = self.train.lr_decay;
                })?
            };
            let started = Instant::now();
            trainer.run(data, Some(out), self.progress)?;
            wall_s += started.elapsed().as_secs_f64();
            phases = phases + trainer.phases();
            step = trainer.state().step;
            let train_samples = trainer.split().0.len();
            if target < total {
                curve_wall_s += at_stop(step, trainer.state())?;
            }
            last = Some((trainer.state().clone(), train_samples));
        }
        let (state, train_samples) = last.expect("the last target always trains or loads");
        Ok(Trained {
            label: if masked { "VCA" } else { "ACT" }.into(),
            checkpoint: out.to_owned(),
            steps: state.step,
            batch_size: self.train.batch_size,
            train_samples,
            wall_s,
            resumed_from,
            final_loss: state.history.last().map_or(f64::NAN, |l| l.loss),
            final_val: state.val_history.last().map(|&(_, v)| v),
            curve: Curve::read(&out.join(CURVE_FILE))?,
            curve_wall_s,
            phases,
        })
    }
}

/// The step of the training state saved in `out`, if any, after checking that its model and
/// settings are `config` and `train` (the step counts aside).
fn saved_training(
    out: &Path,
    config: &vca_ml_worker::policy::vca::VcaConfig,
    train: &TrainConfig,
) -> Result<Option<usize>, PipelineError> {
    let state_file = out.join(TRAIN_STATE_FILE);
    if !state_file.exists() {
        return Ok(None);
    }
    let saved_config = read_json(&out.join(vca_ml_worker::policy::vca::policy::CONFIG_FILE))?;
    let state = read_json(&state_file)?;
    let want_config = serde_json::to_value(config).expect("a VcaConfig serialises");
    let want_train = serde_json::to_value(train).expect("a TrainConfig serialises");
    let mut differ = differing_keys(&saved_config, &want_config, &[]);
    differ.extend(
        differing_keys(
            &state["train"],
            &want_train,
            &["steps", "val_every", "checkpoint_every", "lr_decay"],
        )
        .into_iter()
        .map(|k| format!("train.{k}")),
    );
    let step = state["step"]
        .as_u64()
        .ok_or_else(|| PipelineError::Mismatch(format!("{}: no step", state_file.display())))?
        as usize;
    // A decay may be set or moved while it has not begun: it changes only steps to come.
    let saved_train: TrainConfig = serde_json::from_value(state["train"].clone())
        .map_err(|e| PipelineError::Mismatch(format!("{}: {e}", state_file.display())))?;
    if !vca_ml_worker::train::schedule_keeps_past(&saved_train, train, step) {
        differ.push("train.lr_decay (begun already)".into());
    }
    refuse_differences(out, "trained", &differ)?;
    Ok(Some(step))
}

/// A saved JSON file of a run.
fn read_json(path: &Path) -> Result<Value, PipelineError> {
    let text = std::fs::read_to_string(path).map_err(|e| PipelineError::Io(path.to_owned(), e))?;
    serde_json::from_str(&text)
        .map_err(|e| PipelineError::Mismatch(format!("{}: {e}", path.display())))
}

/// Refuses to resume `what` (`recorded` or `trained` in `dir`) when settings `differ`.
fn refuse_differences(dir: &Path, what: &str, differ: &[String]) -> Result<(), PipelineError> {
    if differ.is_empty() {
        return Ok(());
    }
    Err(PipelineError::Mismatch(format!(
        "{} was {what} with other settings than these arguments ({}); use the same arguments \
         or another --out",
        dir.display(),
        differ.join(", ")
    )))
}

/// Evaluates one policy (None: the expert) with a progress bar, on a thread per source (one
/// copy of the policy each; [`harness::evaluate_on`]). With several, each thread's libtorch
/// work runs on that thread alone (libtorch's own threads would only contend for the same
/// cores), and the thread count is restored afterwards.
pub fn evaluate(
    robot: &RobotConfig,
    plan: &EvalPlan,
    label: &PolicyLabel,
    sources: harness::Sources,
    progress: bool,
) -> Result<Vec<vca_sim_scene::eval::ConditionReport>, EvalError> {
    let b = bar(plan.conditions.len() * plan.trials, &label.name, progress);
    let threads = tch::get_num_threads();
    if sources.len() > 1 {
        // The threads started by the evaluation take this count.
        tch::set_num_threads(1);
    }
    let rows = harness::evaluate_on(robot, plan, label, sources, &mut |c, _| {
        b.set_message(c.name());
        b.inc(1);
    });
    tch::set_num_threads(threads);
    b.finish_and_clear();
    rows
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

/// The file in `episodes/` listing a finished collection.
pub const COLLECT_FILE: &str = "collect.json";

/// The collection as `collect.json`: its settings (to check a resumed run against) and
/// every episode.
fn collect_json(cfg: &CollectConfig, episodes: &[Recorded], wall_s: f64) -> Value {
    json!({
        "settings": collect_settings(cfg),
        "wall_s": wall_s,
        "episodes": episodes.iter().map(|r| json!({
            "file": r.file.file_name().map(|f| f.to_string_lossy().into_owned()),
            "seed": r.seed,
            "target": r.target,
            "outcome": r.outcome.name(),
            "ticks": r.ticks,
            "idle_ticks": r.idle_ticks,
            "reset_after_ticks": r.reset_after_ticks,
        })).collect::<Vec<_>>(),
    })
}

/// What a resumed collection must share with the arguments.
fn collect_settings(cfg: &CollectConfig) -> Value {
    json!({
        "task": cfg.condition.kind.name(),
        "variant": cfg.condition.variant.name(),
        "episodes": cfg.episodes,
        "seed": cfg.seed,
        "resolution": [cfg.resolution.0, cfg.resolution.1],
        "frame_every": cfg.frame_every,
        "time_limit_s": cfg.time_limit_s,
        "perturb_rad": cfg.perturb.joint_rad,
        "perturb_gripper": cfg.perturb.gripper,
        "reset_fraction": cfg.reset_fraction,
    })
}

/// The episodes of a finished collection in `dir` (its `collect.json`), checked against `cfg`.
fn read_collection(dir: &Path, cfg: &CollectConfig) -> Result<Vec<Recorded>, PipelineError> {
    let path = dir.join(COLLECT_FILE);
    let bad = |why: String| PipelineError::Mismatch(format!("{}: {why}", path.display()));
    let mut v = read_json(&path)?;
    // Collections from before reset episodes existed had none.
    if let Some(settings) = v["settings"].as_object_mut() {
        settings.entry("reset_fraction").or_insert(json!(0.0));
    }
    refuse_differences(
        dir,
        "recorded",
        &differing_keys(&v["settings"], &collect_settings(cfg), &[]),
    )?;
    let rows = v["episodes"]
        .as_array()
        .ok_or_else(|| bad("no episodes".into()))?;
    rows.iter()
        .enumerate()
        .map(|(i, r)| {
            let field = |k: &str| {
                r[k].as_u64()
                    .ok_or_else(|| bad(format!("episode {i}: no {k}")))
            };
            let outcome = r["outcome"]
                .as_str()
                .and_then(Outcome::parse)
                .ok_or_else(|| bad(format!("episode {i}: no outcome")))?;
            let file = r["file"]
                .as_str()
                .ok_or_else(|| bad(format!("episode {i}: no file")))?;
            Ok(Recorded {
                file: dir.join(file),
                seed: field("seed")?,
                target: u16::try_from(field("target")?)
                    .map_err(|_| bad(format!("episode {i}: target")))?,
                outcome,
                ticks: field("ticks")?,
                idle_ticks: field("idle_ticks")?,
                reset_after_ticks: r["reset_after_ticks"].as_u64(),
            })
        })
        .collect()
}

/// The collection phase: the finished collection of a resumed run, or a new one recorded into
/// `episodes.partial/` and renamed to `episodes/` with its `collect.json` once complete.
/// Returns the episodes, whether they were recorded now, and the wall time, s.
fn collect_phase(
    cfg: &PipelineConfig,
    robot: &RobotConfig,
) -> Result<(Vec<Recorded>, bool, f64), PipelineError> {
    let dir = cfg.out.join("episodes");
    let partial = cfg.out.join("episodes.partial");
    let collect_cfg = CollectConfig {
        condition: cfg.collect_condition,
        episodes: cfg.episodes,
        seed: cfg.collect_seed,
        resolution: cfg.model.resolution,
        frame_every: cfg.frame_every,
        time_limit_s: cfg.collect_time_limit_s,
        dir: partial.clone(),
        fixed_scene: None,
        perturb: cfg.perturb,
        reset_fraction: cfg.reset_fraction,
    };
    if collect::has_episodes(&dir) {
        if !cfg.resume {
            return Err(PipelineError::NotEmpty(dir));
        }
        if !dir.join(COLLECT_FILE).exists() {
            return Err(PipelineError::Mismatch(format!(
                "{} holds episodes but no {COLLECT_FILE} (recorded by an older version): \
                 remove the folder to record again",
                dir.display()
            )));
        }
        let episodes = read_collection(&dir, &collect_cfg)?;
        tracing::info!(episodes = episodes.len(), dir = %dir.display(), "reusing the collection");
        return Ok((episodes, false, 0.0));
    }
    if partial.exists() {
        tracing::warn!(dir = %partial.display(), "recording the interrupted collection again");
        std::fs::remove_dir_all(&partial).map_err(|e| PipelineError::Io(partial.clone(), e))?;
    }
    let started = Instant::now();
    let b = bar(cfg.episodes, "collect", cfg.progress);
    let mut episodes = collect::collect(robot, &collect_cfg, &mut |r| {
        b.set_message(format!("seed {} {}", r.seed, r.outcome.name()));
        b.inc(1);
    })?;
    b.finish_and_clear();
    let wall_s = started.elapsed().as_secs_f64();
    let text = serde_json::to_string_pretty(&collect_json(&collect_cfg, &episodes, wall_s))
        .expect("json values serialise");
    let list = partial.join(COLLECT_FILE);
    std::fs::write(&list, text).map_err(|e| PipelineError::Io(list, e))?;
    if dir.exists() {
        // An empty folder (no *.mcap) from a user or an older run.
        std::fs::remove_dir_all(&dir).map_err(|e| PipelineError::Io(dir.clone(), e))?;
    }
    std::fs::rename(&partial, &dir).map_err(|e| PipelineError::Io(dir.clone(), e))?;
    for r in &mut episodes {
        if let Some(name) = r.file.file_name() {
            r.file = dir.join(name);
        }
    }
    tracing::info!(episodes = episodes.len(), wall_s, "episodes recorded");
    Ok((episodes, true, wall_s))
}

/// `cfg.eval_jobs` copies of the checkpoint's policy, one per evaluation thread.
fn policy_sources(
    cfg: &PipelineConfig,
    robot: &RobotConfig,
    checkpoint: &Path,
) -> Result<harness::Sources, PipelineError> {
    let device = cfg
        .device
        .parse::<vca_ml_worker::device::DeviceRequest>()
        .ok()
        .and_then(|d| d.resolve().ok());
    (0..cfg.eval_jobs.max(1))
        .map(|_| {
            let s: Box<dyn ChunkSource> = Box::new(PolicySource::load(checkpoint, device, robot)?);
            Ok(Some(s))
        })
        .collect()
}

/// Runs the pipeline (see the [module docs](self)).
pub fn run(cfg: &PipelineConfig) -> Result<PipelineResult, PipelineError> {
    let robot = RobotConfig::load(&cfg.robot_config)
        .map_err(|e| PipelineError::RobotConfig(format!("{}: {e}", cfg.robot_config.display())))?;
    let (episodes, collected_now, collect_wall_s) = collect_phase(cfg, &robot)?;
    let dir = cfg.out.join("episodes");
    let job = TrainJob {
        model: &cfg.model,
        train: &cfg.train,
        device: &cfg.device,
        preload_max_bytes: cfg.preload_max_bytes,
        progress: cfg.progress,
    };
    let curve_plan = EvalPlan {
        conditions: cfg.eval.conditions.iter().take(1).copied().collect(),
        trials: cfg.curve_trials.min(cfg.eval.trials).max(1),
        ..cfg.eval.clone()
    };
    let stops = crate::curve::stops(cfg.train.steps, cfg.curve_every);
    let mut trained = Vec::new();
    let policies: &[bool] = if cfg.train_act {
        &[true, false]
    } else {
        &[true]
    };
    for &masked in policies {
        let label = if masked { "VCA" } else { "ACT" };
        let out = cfg.out.join(label.to_lowercase());
        let curve_file = out.join(CURVE_FILE);
        if !cfg.resume && curve_file.exists() {
            std::fs::remove_file(&curve_file)
                .map_err(|e| PipelineError::Io(curve_file.clone(), e))?;
        }
        let mut at_stop = |step: usize, state: &TrainState| -> Result<f64, PipelineError> {
            let mut curve = Curve::read(&curve_file)?;
            if curve.has(step) {
                return Ok(0.0);
            }
            let started = Instant::now();
            let sources = policy_sources(cfg, &robot, &out)?;
            let rows = evaluate(
                &robot,
                &curve_plan,
                &PolicyLabel::ground_truth(&format!("{label}@{step}")),
                sources,
                cfg.progress,
            )?;
            let val = state
                .val_history
                .last()
                .filter(|v| v.0 == step)
                .map(|v| v.1);
            let loss = state.history.last().map_or(f64::NAN, |l| l.loss);
            if let Some(r) = rows.first() {
                tracing::info!(
                    policy = label,
                    step,
                    success = r.success,
                    trials = r.trials,
                    val_l1 = val,
                    "learning-curve point"
                );
                curve.push(CurvePoint::new(step, val, loss, r));
                curve.write(&curve_file)?;
            }
            Ok(started.elapsed().as_secs_f64())
        };
        trained.push(job.run_with_curve(&dir, masked, &out, cfg.resume, &stops, &mut at_stop)?);
    }
    let started = Instant::now();
    let mut rows = Vec::new();
    if cfg.eval_expert {
        rows.extend(evaluate(
            &robot,
            &cfg.eval,
            &PolicyLabel::ground_truth("expert"),
            harness::experts(cfg.eval_jobs),
            cfg.progress,
        )?);
    }
    for t in &mut trained {
        let sources = policy_sources(cfg, &robot, &t.checkpoint)?;
        let policy_rows = evaluate(
            &robot,
            &cfg.eval,
            &PolicyLabel::ground_truth(&t.label),
            sources,
            cfg.progress,
        )?;
        if let Some(r) = policy_rows.first() {
            t.curve
                .push(CurvePoint::new(t.steps, t.final_val, t.final_loss, r));
            t.curve.write(&t.checkpoint.join(CURVE_FILE))?;
        }
        rows.extend(policy_rows);
    }
    let eval_wall_s = started.elapsed().as_secs_f64();
    let report = Report { rows };
    write_report(&cfg.out, &report)?;
    let curves: Vec<(&str, &Curve)> = trained
        .iter()
        .map(|t| (t.label.as_str(), &t.curve))
        .collect();
    let condition = cfg
        .eval
        .conditions
        .first()
        .map_or_else(String::new, Condition::name);
    plot_curves(
        &curves,
        &format!(
            "{} episodes, batch {}; success on {condition} (seeds {}..)",
            episodes.len(),
            cfg.train.batch_size,
            cfg.eval.seed
        ),
        &cfg.out.join("curve.png"),
    )?;
    Ok(PipelineResult {
        episodes,
        collected_now,
        collect_wall_s,
        eval_wall_s,
        trained,
        report,
    })
}
