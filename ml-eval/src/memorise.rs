//! The memorisation check of the data path: demonstrations of one fixed scene and target
//! (idle segments spread over 0.5..2 s), VCA trained on them, then evaluated on that scene
//! with other idle lengths. A policy that cannot reproduce what it was shown twenty times
//! points at the data path (a frame paired with the wrong tick, a feature that differs between
//! training and evaluation, the action semantics), not at generalisation.
//!
//! Layout of the output folder: `episodes/*.mcap`, `vca/` (the checkpoint), `report.json`,
//! `report.csv`, `table.txt`.

use std::collections::BTreeSet;
use std::path::PathBuf;
use std::time::Instant;

use vca_ml_worker::train::TrainConfig;
use vca_robot::config::RobotConfig;
use vca_sim_scene::eval::collect::{self, CollectConfig, IDLE_TICKS, Recorded};
use vca_sim_scene::eval::harness::run_trial;
use vca_sim_scene::eval::{
    ChunkSource, Condition, ConditionReport, PolicyLabel, Report, TrialConfig, TrialResult,
};
use vca_sim_scene::perturb::PerturbConfig;

use crate::configs::SimModel;
use crate::pipeline::{PipelineError, TrainJob, Trained, bar, write_report};
use crate::source::PolicySource;

/// What the check does.
#[derive(Debug, Clone)]
pub struct MemoriseConfig {
    /// The robot config (config/sim.toml).
    pub robot_config: PathBuf,
    /// The output folder; episodes already in `episodes/` are reused.
    pub out: PathBuf,
    /// The task and variant.
    pub condition: Condition,
    /// The one scene's seed (its target too).
    pub scene_seed: u64,
    /// Demonstrations of it.
    pub demos: usize,
    /// Policy ticks between recorded frames.
    pub frame_every: u64,
    /// Offsets of the executed commands during collection (DART; the labels stay the plan).
    pub perturb: PerturbConfig,
    /// The model.
    pub model: SimModel,
    /// Training.
    pub train: TrainConfig,
    /// `cpu`, `cuda`, `auto`.
    pub device: String,
    /// Evaluation trials, each with an idle length no demonstration had.
    pub trials: usize,
    /// Simulated seconds per trial after the click, s.
    pub time_limit_s: f64,
    /// Policy ticks between chunks.
    pub query_every: u64,
    /// Progress bars on stderr.
    pub progress: bool,
}

/// What the check found.
#[derive(Debug, Clone)]
pub struct MemoriseResult {
    /// The demonstrations (recorded now or found).
    pub episodes: Vec<Recorded>,
    /// Whether the episodes were recorded by this run (else reused).
    pub recorded_now: bool,
    /// Wall-clock time of the recording, s (0 when reused).
    pub collect_wall_s: f64,
    /// The trained VCA policy.
    pub trained: Trained,
    /// The scripted expert on the scene (with the first trial's idle length): the reference
    /// (its handovers say whether the scene needs one).
    pub expert: TrialResult,
    /// The idle length of each trial, policy ticks.
    pub trial_idle_ticks: Vec<u64>,
    /// The trials.
    pub report: ConditionReport,
}

/// `trials` idle lengths in [`IDLE_TICKS`], evenly spread and none equal to a demonstration's.
pub fn trial_idle_ticks(cfg: &CollectConfig, trials: usize) -> Vec<u64> {
    let demos: BTreeSet<u64> = (0..cfg.episodes)
        .map(|i| collect::idle_ticks(cfg, i))
        .collect();
    let (lo, hi) = (*IDLE_TICKS.start(), *IDLE_TICKS.end());
    let mut out = Vec::with_capacity(trials);
    for i in 0..trials {
        let mut t = lo + ((hi - lo) as f64 * (i as f64 + 0.5) / trials.max(1) as f64) as u64;
        while demos.contains(&t) || out.contains(&t) {
            t = if t >= hi { lo } else { t + 1 };
        }
        out.push(t);
    }
    out
}

/// Runs the check (see the [module docs](self)).
pub fn run(cfg: &MemoriseConfig) -> Result<MemoriseResult, PipelineError> {
    let robot = RobotConfig::load(&cfg.robot_config)
        .map_err(|e| PipelineError::RobotConfig(format!("{}: {e}", cfg.robot_config.display())))?;
    let dir = cfg.out.join("episodes");
    let collect_cfg = CollectConfig {
        condition: cfg.condition,
        episodes: cfg.demos,
        seed: cfg.scene_seed,
        resolution: cfg.model.resolution,
        frame_every: cfg.frame_every,
        time_limit_s: 60.0,
        dir: dir.clone(),
        fixed_scene: Some(cfg.scene_seed),
        perturb: cfg.perturb,
        reset_fraction: 0.0,
    };
    let started = Instant::now();
    let recorded_now = !collect::has_episodes(&dir);
    let episodes = if recorded_now {
        let b = bar(cfg.demos, "collect", cfg.progress);
        let e = collect::collect(&robot, &collect_cfg, &mut |r| {
            b.set_message(format!("idle {} {}", r.idle_ticks, r.outcome.name()));
            b.inc(1);
        })?;
        b.finish_and_clear();
        e
    } else {
        tracing::info!(dir = %dir.display(), "reusing the recorded demonstrations");
        Vec::new()
    };
    let collect_wall_s = if recorded_now {
        started.elapsed().as_secs_f64()
    } else {
        0.0
    };
    let job = TrainJob {
        model: &cfg.model,
        train: &cfg.train,
        device: &cfg.device,
        preload_max_bytes: u64::MAX,
        progress: cfg.progress,
    };
    let trained = job.run(&dir, true, &cfg.out.join("vca"))?;
    let device = cfg
        .device
        .parse::<vca_ml_worker::device::DeviceRequest>()
        .ok()
        .and_then(|d| d.resolve().ok());
    let mut source: Option<Box<dyn ChunkSource>> = Some(Box::new(PolicySource::load(
        &trained.checkpoint,
        device,
        &robot,
    )?));
    let model_id = source.as_ref().map(|s| s.model_id()).unwrap_or_default();
    let idle = trial_idle_ticks(&collect_cfg, cfg.trials);
    let policy_hz = f64::from(robot.rates.policy_hz);
    let trial_config = |ticks: u64| TrialConfig {
        idle_s: ticks as f64 / policy_hz,
        time_limit_s: cfg.time_limit_s,
        query_every: cfg.query_every,
        ..TrialConfig::default()
    };
    let (expert, _) = run_trial(
        &robot,
        cfg.condition,
        cfg.scene_seed,
        None,
        &trial_config(idle.first().copied().unwrap_or(*IDLE_TICKS.start())),
    );
    let expert = expert?;
    let started = Instant::now();
    let b = bar(idle.len(), "eval", cfg.progress);
    let mut results: Vec<TrialResult> = Vec::with_capacity(idle.len());
    for &ticks in &idle {
        let (r, back) = run_trial(
            &robot,
            cfg.condition,
            cfg.scene_seed,
            source.take(),
            &trial_config(ticks),
        );
        source = back;
        let r = r?;
        b.set_message(format!("idle {ticks} {}", r.outcome.name()));
        b.inc(1);
        results.push(r);
    }
    b.finish_and_clear();
    let report = ConditionReport::new(
        &PolicyLabel::ground_truth("VCA"),
        &model_id,
        true,
        cfg.condition,
        results,
        started.elapsed().as_secs_f64(),
    );
    write_report(
        &cfg.out,
        &Report {
            rows: vec![report.clone()],
        },
    )?;
    Ok(MemoriseResult {
        episodes,
        recorded_now,
        collect_wall_s,
        trained,
        expert,
        trial_idle_ticks: idle,
        report,
    })
}
