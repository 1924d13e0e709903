//! `vca-ml-eval`: the learned policies (VCA, vanilla ACT) in the simulated experiment harness,
//! and the whole learning pipeline in simulation. `vca eval --policy vca|act` and
//! `vca pipeline` run this binary with their arguments.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand};
use vca_ml_eval::PolicySource;
use vca_ml_eval::configs::SimModel;
use vca_ml_eval::pipeline::{self, PipelineConfig};
use vca_ml_worker::train::TrainConfig;
use vca_robot::config::RobotConfig;
use vca_sim_scene::eval::cli::{EvalArgs, EvalCommand, PolicyKind};
use vca_sim_scene::eval::{
    ChunkSource, Condition, EvalPlan, GROUND_TRUTH_MASKS, Report, TrialConfig,
};
use vca_sim_scene::task::TaskKind;

#[derive(Debug, Parser)]
#[command(
    name = "vca-ml-eval",
    version,
    about = "Learned policies in the simulated experiment harness"
)]
struct Cli {
    #[command(subcommand)]
    command: Cmd,
}

#[derive(Debug, Subcommand)]
enum Cmd {
    /// Evaluate a checkpoint (or the expert) on the lock-step simulation: N trials per
    /// condition, a target clicked through the operator's Prompt path, the paper's categories.
    /// Masks: the simulator's ground truth of the clicked instance (the tracker in the loop is
    /// a later option).
    Eval(EvalCommand),
    /// The learning pipeline: record expert episodes as MCAP, train VCA and vanilla ACT on
    /// them, evaluate both (and the expert) on unseen scenes, print the paper-style table.
    Pipeline(PipelineArgs),
}

#[derive(Debug, clap::Args)]
struct PipelineArgs {
    /// Robot config of the simulated robot.
    #[arg(long, default_value = "config/sim.toml")]
    config: PathBuf,
    /// Output folder (episodes/, vca/, act/, report.json, report.csv, table.txt).
    #[arg(long, short)]
    out: PathBuf,
    /// Task.
    #[arg(long, default_value = "block-sorting")]
    task: String,
    /// Expert episodes to record (basic condition, random prompts).
    #[arg(long, default_value_t = 50)]
    episodes: usize,
    /// Seed of the first episode's scene.
    #[arg(long, default_value_t = 0)]
    collect_seed: u64,
    /// Policy ticks (50 Hz) between recorded camera frames.
    #[arg(long, default_value_t = 2)]
    frame_every: u64,
    /// Camera resolution of the recording and the models, WxH.
    #[arg(long, default_value = "64x48", value_parser = parse_size)]
    resolution: (u32, u32),
    /// Cameras of the models (scene names), the first one masked for VCA.
    #[arg(
        long,
        default_value = "head,wrist_left,wrist_right",
        value_delimiter = ','
    )]
    cameras: Vec<String>,
    /// Actions per chunk.
    #[arg(long, default_value_t = 25)]
    chunk_size: i64,
    /// Training steps of each policy (the paper: 200000 at batch 128, GPU work).
    #[arg(long, default_value_t = 2000)]
    steps: usize,
    /// Samples per step.
    #[arg(long, default_value_t = 16)]
    batch_size: usize,
    /// Learning rate.
    #[arg(long, default_value_t = 1e-4)]
    lr: f64,
    /// Learning rate of the image and mask trunks (the small CNN trunks train from scratch,
    /// so the same as --lr by default here).
    #[arg(long, default_value_t = 1e-4)]
    backbone_lr: f64,
    /// Fraction of the episodes held out for validation.
    #[arg(long, default_value_t = 0.1)]
    val_fraction: f64,
    /// Training seed.
    #[arg(long, default_value_t = 0)]
    train_seed: u64,
    /// Device: cpu, cuda, auto.
    #[arg(long, default_value = "cpu")]
    device: String,
    /// libtorch intra-op threads (0: libtorch's default).
    #[arg(long, default_value_t = 0)]
    threads: i32,
    /// Evaluation conditions (variants of the task, or all).
    #[arg(long, default_value = "basic")]
    condition: String,
    /// Evaluation trials per condition and policy.
    #[arg(long, default_value_t = 20)]
    trials: usize,
    /// Seed of the first evaluation trial (unseen scenes: away from the episodes' seeds).
    #[arg(long, default_value_t = 1_000_000)]
    eval_seed: u64,
    /// Simulated seconds per trial (the limit of a learned policy's trial; the expert's trial
    /// ends when it is idle, or here): a handover takes the expert up to about 40 s.
    #[arg(long, default_value_t = 60.0)]
    time_limit_s: f64,
    /// Policy ticks between a learned policy's chunks.
    #[arg(long, default_value_t = 2)]
    query_every: u64,
    /// Leave the expert's column out.
    #[arg(long)]
    no_expert: bool,
    /// Read the episodes into memory before training when their samples take at most this
    /// many GB (random batches then decode nothing); 0: read every batch from the MCAP files.
    #[arg(long, default_value_t = 4.0)]
    preload_gb: f64,
    /// No progress bars.
    #[arg(long)]
    quiet: bool,
}

fn parse_size(s: &str) -> Result<(u32, u32), String> {
    let (w, h) = s.split_once('x').ok_or("expected WxH, e.g. 64x48")?;
    Ok((
        w.parse().map_err(|e| format!("width: {e}"))?,
        h.parse().map_err(|e| format!("height: {e}"))?,
    ))
}

fn eval(cmd: &EvalCommand) -> Result<()> {
    if cmd.threads > 0 {
        tch::set_num_threads(cmd.threads);
    }
    let args: &EvalArgs = &cmd.eval;
    let plan = args.plan()?;
    let config = RobotConfig::load(&args.config)
        .with_context(|| format!("loading {}", args.config.display()))?;
    let source: Option<Box<dyn ChunkSource>> = match (cmd.policy, &cmd.checkpoint) {
        (PolicyKind::Expert, _) => None,
        (_, None) => bail!("--policy {:?} needs --checkpoint DIR", cmd.policy),
        (kind, Some(dir)) => {
            let s = PolicySource::load(dir, None, &config)
                .with_context(|| format!("loading the checkpoint {}", dir.display()))?;
            let masked = s.takes_target();
            if masked != (kind == PolicyKind::Vca) {
                bail!(
                    "{} is a {} checkpoint, not {:?}",
                    dir.display(),
                    if masked {
                        "VCA (masked)"
                    } else {
                        "vanilla ACT (unmasked)"
                    },
                    kind
                );
            }
            Some(Box::new(s))
        }
    };
    println!(
        "eval: policy {} ({}); masks: {GROUND_TRUTH_MASKS} (tracker-in-the-loop eval is a later \
         option); {} condition(s) x {} trials, seeds {}..{}",
        cmd.policy.label(),
        source
            .as_ref()
            .map_or("scripted-expert".into(), |s| s.model_id()),
        plan.conditions.len(),
        plan.trials,
        plan.seed,
        plan.seed + plan.trials as u64
    );
    let rows = pipeline::evaluate(&config, &plan, cmd.policy.label(), source, !args.quiet)?;
    let report = Report { rows };
    print!("{}", report.table());
    print_timings(&report);
    args.write(&report).context("writing --json/--csv")?;
    Ok(())
}

fn print_timings(report: &Report) {
    for r in &report.rows {
        let n = r.trials.max(1) as f64;
        println!(
            "eval_{}_{}_wall_per_trial {:.2} s (simulated {:.1} s, {:.2}x real time)",
            r.policy,
            r.condition.variant.name(),
            r.wall_s / n,
            r.sim_s / n,
            if r.wall_s > 0.0 {
                r.sim_s / r.wall_s
            } else {
                0.0
            }
        );
    }
}

fn run_pipeline(a: &PipelineArgs) -> Result<()> {
    if a.threads > 0 {
        tch::set_num_threads(a.threads);
    }
    let kind = TaskKind::parse(&a.task).with_context(|| format!("unknown task {}", a.task))?;
    let cfg = PipelineConfig {
        robot_config: a.config.clone(),
        out: a.out.clone(),
        collect_condition: Condition {
            kind,
            variant: vca_sim_scene::Variant::Basic,
        },
        episodes: a.episodes,
        collect_seed: a.collect_seed,
        frame_every: a.frame_every,
        collect_time_limit_s: 60.0,
        model: SimModel {
            cameras: a.cameras.clone(),
            resolution: a.resolution,
            chunk_size: a.chunk_size,
            ..SimModel::default()
        },
        train: TrainConfig {
            steps: a.steps,
            batch_size: a.batch_size,
            lr: a.lr,
            backbone_lr: a.backbone_lr,
            seed: a.train_seed,
            val_fraction: a.val_fraction,
            val_every: (a.steps / 4).max(1),
            checkpoint_every: a.steps.max(1),
            ..TrainConfig::default()
        },
        device: a.device.clone(),
        eval: EvalPlan {
            conditions: Condition::parse_list(kind, &a.condition)?,
            trials: a.trials,
            seed: a.eval_seed,
            trial: TrialConfig {
                time_limit_s: a.time_limit_s,
                query_every: a.query_every,
                ..TrialConfig::default()
            },
        },
        eval_expert: !a.no_expert,
        progress: !a.quiet,
        preload_max_bytes: (a.preload_gb.max(0.0) * 1e9) as u64,
    };
    println!(
        "pipeline: {} expert episodes ({} {}x{}), {} steps x batch {} per policy, {} trials per \
         condition; masks: {GROUND_TRUTH_MASKS}",
        a.episodes,
        a.cameras.join("+"),
        a.resolution.0,
        a.resolution.1,
        a.steps,
        a.batch_size,
        a.trials
    );
    let r = pipeline::run(&cfg)?;
    let ok = r
        .episodes
        .iter()
        .filter(|e| e.outcome == vca_sim_scene::Outcome::Success)
        .count();
    let ticks: u64 = r.episodes.iter().map(|e| e.ticks).sum();
    println!(
        "collected {} episodes ({ok} successful, {ticks} timesteps) in {:.1} s",
        r.episodes.len(),
        r.collect_wall_s
    );
    for t in &r.trained {
        println!(
            "trained {} {} steps x batch {} on {} samples: {:.1} s, final loss {:.4} -> {}",
            t.label,
            t.steps,
            t.batch_size,
            t.train_samples,
            t.wall_s,
            t.final_loss,
            t.checkpoint.display()
        );
        println!(
            "train_step_{} {:.1} ms (batch {}, {})",
            t.label.to_lowercase(),
            1e3 * t.wall_s / t.steps.max(1) as f64,
            t.batch_size,
            a.device
        );
    }
    print!("{}", r.report.table());
    print_timings(&r.report);
    println!("report: {}", a.out.join("report.json").display());
    Ok(())
}

fn main() -> Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "warn".into()),
        )
        .with_writer(std::io::stderr)
        .init();
    match Cli::parse().command {
        Cmd::Eval(cmd) => eval(&cmd),
        Cmd::Pipeline(a) => run_pipeline(&a),
    }
}
