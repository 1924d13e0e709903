//! `vca-ml-eval`: the learned policies (VCA, vanilla ACT) in the simulated experiment harness,
//! and the whole learning pipeline in simulation. `vca eval --policy vca|act` and
//! `vca pipeline` run this binary with their arguments.

use std::ffi::OsString;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::parser::ValueSource;
use clap::{CommandFactory, FromArgMatches, Parser, Subcommand, ValueEnum};
use vca_ml_eval::PolicySource;
use vca_ml_eval::configs::SimModel;
use vca_ml_eval::memorise::{self, MemoriseConfig};
use vca_ml_eval::pipeline::{self, PipelineConfig};
use vca_ml_eval::recipe::Recipe;
use vca_ml_eval::tracker_masks::TrackerMasks;
use vca_ml_worker::policy::vca::EncoderKind;
use vca_ml_worker::train::{LrDecay, TrainConfig};
use vca_robot::config::RobotConfig;
use vca_sim_scene::eval::cli::{EvalArgs, EvalCommand, MaskKind, PolicyKind};
use vca_sim_scene::eval::{
    ChunkSource, Condition, EvalPlan, GROUND_TRUTH_MASKS, PolicyLabel, Report, TrialConfig,
};
use vca_sim_scene::perturb::PerturbConfig;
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
    /// Masks: the simulator's ground truth of the clicked instance, or a trained tracker
    /// prompted with the click (--masks tracker --tracker DIR).
    Eval(EvalCommand),
    /// The learning pipeline: record expert episodes as MCAP, train VCA and vanilla ACT on
    /// them, evaluate both (and the expert) on unseen scenes, print the paper-style table.
    Pipeline(PipelineArgs),
    /// The memorisation check of the data path: demonstrations of one fixed scene and target,
    /// VCA trained on them, evaluated on that scene with idle lengths it was not shown.
    Memorise(MemoriseArgs),
    /// One trial traced tick by tick, the scripted expert beside a checkpoint on the same
    /// scene, idle length and click: `expert.csv`, `policy.csv` (commanded and measured
    /// positions per policy tick) and the scene's events, to see where a policy leaves the
    /// demonstrated path.
    Trace(TraceArgs),
    /// The chunk aggregators under inference latency: the same trials once per aggregator and
    /// simulated latency (each chunk reaching rt-core's executor that long after its
    /// observation); per cell success, the largest acceleration and jerk of the plan before
    /// the limiter, the limiter's interventions and the tracking error at chunk switches.
    /// Writes sweep.csv, sweep.md, sweep.json and sweep.png into --out.
    Aggregators(AggregatorsArgs),
    /// Train the tracker (the EfficientTAM architecture) on simulated video: clips of the
    /// scripted expert's episodes (the head camera, the clicked object's ground-truth mask in
    /// every frame, a click on it in the first), SAM 2's training loss through the streaming
    /// memory bank; checkpoints (official state-dict names) and tracker_curve.csv in --out,
    /// validation by the streaming tracker on scenes apart from the training ones. Resumable.
    TrainTracker(TrainTrackerArgs),
    /// Measure a trained tracker's masks where the policy uses them: on unseen scenes the
    /// scripted expert does the task while the tracker, prompted with the click, follows the
    /// target; J (IoU) and F (boundary) against the ground truth at the policy's head-mask
    /// resolution, per condition, with J on frames where the target is held, handed over or
    /// occluded, and where sequences are first lost (J below 0.5).
    TrackerQuality(TrackerQualityArgs),
}

#[derive(Debug, clap::Args)]
struct TrainTrackerArgs {
    /// Robot config of the simulated robot.
    #[arg(long, default_value = "config/sim.toml")]
    config: PathBuf,
    /// The network's configuration by name (efficienttam_sim_256: sized for two CPU cores;
    /// tiny: tests; the official EfficientTAM and SAM 2.1 names).
    #[arg(long, default_value = "efficienttam_sim_256")]
    model: String,
    /// Training steps of the whole run.
    #[arg(long, default_value_t = 10_000)]
    steps: usize,
    /// Clips per step.
    #[arg(long, default_value_t = 2)]
    batch_size: usize,
    /// Frames per clip: the first clicked, the others tracked from the memory bank.
    #[arg(long, default_value_t = 8, value_parser = clap::value_parser!(u16).range(1..))]
    frames: u16,
    /// Policy ticks between a clip's frames (5 at 50 Hz: 10 frames/s).
    #[arg(long, default_value_t = 5)]
    frame_every: u64,
    /// The head camera's rendered size, WxH (resized to the model's square input).
    #[arg(long, default_value = "256x192", value_parser = vca_sim_scene::render::parse_size)]
    resolution: (u32, u32),
    /// Task of the scenes.
    #[arg(long, default_value = "block-sorting")]
    task: String,
    /// Visual variant of the scenes.
    #[arg(long, default_value = "basic")]
    condition: String,
    /// Scale augmentation: each training clip a crop holding the click, zoomed back to the
    /// frame size by a factor drawn log-uniformly in [1, this] (1: whole frames). Validation
    /// clips are whole frames.
    #[arg(long, default_value_t = 1.0)]
    max_zoom: f64,
    /// AdamW's learning rate.
    #[arg(long, default_value_t = 3e-4)]
    lr: f64,
    /// Keep the rate constant to this step, then a half cosine to zero at the last step.
    #[arg(long)]
    lr_decay_from: Option<usize>,
    /// AdamW's weight decay.
    #[arg(long, default_value_t = 0.01)]
    weight_decay: f64,
    /// Clip the global gradient norm to this.
    #[arg(long, default_value_t = 1.0)]
    grad_clip: f64,
    /// Scene seed of the first training episode.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Scene seed of the first validation episode (away from the training scenes).
    #[arg(long, default_value_t = 1_000_000)]
    val_seed: u64,
    /// Validation episodes (8 clips each).
    #[arg(long, default_value_t = 4)]
    val_episodes: usize,
    /// Clips cut from each episode.
    #[arg(long, default_value_t = 8)]
    clips_per_episode: usize,
    /// Episodes drawn from at once.
    #[arg(long, default_value_t = 8)]
    pool_episodes: usize,
    /// Steps between new episodes.
    #[arg(long, default_value_t = 4)]
    steps_per_episode: usize,
    /// Steps between checkpoints (each validated).
    #[arg(long, default_value_t = 500)]
    checkpoint_every: usize,
    /// libtorch intra-op threads (0: libtorch's default).
    #[arg(long, default_value_t = 0)]
    threads: i32,
    /// Continue the run in --out (the other arguments must be the run's, --steps may grow).
    #[arg(long)]
    resume: bool,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
    /// Output folder.
    #[arg(long, short)]
    out: PathBuf,
}

#[derive(Debug, clap::Args)]
struct TrackerQualityArgs {
    /// Robot config of the simulated robot.
    #[arg(long, default_value = "config/sim.toml")]
    config: PathBuf,
    /// The trained tracker's checkpoint directory (train-tracker's --out).
    #[arg(long)]
    tracker: PathBuf,
    /// Task of the scenes.
    #[arg(long, default_value = "block-sorting")]
    task: String,
    /// Visual variants, comma-separated, or `all`.
    #[arg(long, default_value = "basic")]
    condition: String,
    /// Sequences per condition (scenes seed, seed + 1, ...).
    #[arg(long, default_value_t = 100)]
    sequences: usize,
    /// Scene seed of the first sequence (away from the tracker's training scenes).
    #[arg(long, default_value_t = 1_000_000)]
    seed: u64,
    /// The head camera's size for the tracker, WxH (the size it was trained at).
    #[arg(long, default_value = "256x192", value_parser = vca_sim_scene::render::parse_size)]
    tracker_resolution: (u32, u32),
    /// Policy ticks between tracked frames (5 at 50 Hz: 10 frames/s).
    #[arg(long, default_value_t = 5)]
    tracker_every: u64,
    /// The policy's head-mask size, WxH, at which masks are compared.
    #[arg(long, default_value = "64x48", value_parser = vca_sim_scene::render::parse_size)]
    mask_size: (u32, u32),
    /// The longest sequence, simulated seconds.
    #[arg(long, default_value_t = 60.0)]
    time_limit_s: f64,
    /// libtorch intra-op threads (0: libtorch's default).
    #[arg(long, default_value_t = 0)]
    threads: i32,
    /// Write every sequence's frames and the summaries as JSON to this file.
    #[arg(long)]
    json: Option<PathBuf>,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
}

#[derive(Debug, clap::Args)]
struct AggregatorsArgs {
    /// Robot config of the simulated robot (its aggregator is replaced cell by cell).
    #[arg(long, default_value = "config/sim.toml")]
    config: PathBuf,
    /// The policy: expert (the scripted expert), vca or act (a checkpoint).
    #[arg(long, value_enum, default_value_t = PolicyKind::Expert)]
    policy: PolicyKind,
    /// The checkpoint directory of a vca or act policy.
    #[arg(long, required_if_eq_any([("policy", "vca"), ("policy", "act")]))]
    checkpoint: Option<PathBuf>,
    /// Aggregators to compare.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "temporal-ensembling,latest,rtc-blend"
    )]
    aggregators: Vec<vca_robot::config::AggregatorKind>,
    /// Simulated inference latencies, ms.
    #[arg(long, value_delimiter = ',', default_value = "0,100,300,600")]
    latency_ms: Vec<f64>,
    /// Task.
    #[arg(long, default_value = "block-sorting")]
    task: String,
    /// The condition (one variant of the task).
    #[arg(long, default_value = "basic")]
    condition: String,
    /// Trials per cell (the same seeds in every cell).
    #[arg(long, default_value_t = 20)]
    trials: usize,
    /// Seed of trial 0 (unseen scenes: away from the collection's seeds).
    #[arg(long, default_value_t = 1_000_000)]
    seed: u64,
    /// Simulated seconds per trial of a learned policy.
    #[arg(long, default_value_t = 60.0)]
    time_limit_s: f64,
    /// Policy ticks between a learned policy's chunks.
    #[arg(long, default_value_t = 2)]
    query_every: u64,
    /// libtorch intra-op threads for a learned policy (0: libtorch's default).
    #[arg(long, default_value_t = 1)]
    threads: i32,
    /// Output folder.
    #[arg(long, short)]
    out: PathBuf,
}

#[derive(Debug, clap::Args)]
struct TraceArgs {
    /// Robot config of the simulated robot.
    #[arg(long, default_value = "config/sim.toml")]
    config: PathBuf,
    /// The checkpoint (VCA or vanilla ACT).
    #[arg(long)]
    checkpoint: PathBuf,
    /// Output folder.
    #[arg(long, short)]
    out: PathBuf,
    /// Task.
    #[arg(long, default_value = "block-sorting")]
    task: String,
    /// The scene (and target).
    #[arg(long, default_value_t = 0)]
    scene_seed: u64,
    /// Policy ticks before the click.
    #[arg(long, default_value_t = 50)]
    idle_ticks: u64,
    /// Policy ticks after the click.
    #[arg(long, default_value_t = 1500)]
    ticks: u64,
    /// Policy ticks between the policy's chunks.
    #[arg(long, default_value_t = 2)]
    query_every: u64,
}

#[derive(Debug, clap::Args)]
struct PipelineArgs {
    /// A named set of the options below, filled in where the command line leaves them out
    /// (an option given wins): cpu is the CI machine's recipe (docs/results/README.md has its
    /// figures).
    #[arg(long, value_enum)]
    recipe: Option<Recipe>,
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
    /// Policy ticks (50 Hz) between recorded camera frames. 1: every training sample has the
    /// frame of its own tick, as the evaluation renders a fresh frame for every chunk (with 2,
    /// every other sample pairs its proprio with the previous tick's frame).
    #[arg(long, default_value_t = 1)]
    frame_every: u64,
    /// The collection's perturbations.
    #[command(flatten)]
    perturb: PerturbArgs,
    /// Fraction of the episodes in which the class is reset mid-reach, 0.5..2.5 s after the
    /// click (the expert returns home and waits there with the empty mask): the paper's reset
    /// behaviour, evaluated with a `+reset` condition (e.g. --condition basic,basic+reset).
    #[arg(long, default_value_t = 0.0)]
    reset_fraction: f64,
    /// The models and their training.
    #[command(flatten)]
    train: TrainArgs,
    /// Evaluation conditions: variants of the task (basic, ...), each optionally with +reset
    /// (the reset probe: a click, a reset 0.5..2.5 s later, judged on the arms back home and
    /// nothing taken), or all.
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
    /// Evaluation trials run at once, each on its own thread with its own copy of the policy
    /// and one libtorch thread: the same results in less wall time, up to the cores.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u16).range(1..))]
    eval_jobs: u16,
    /// Train and evaluate VCA only, not the vanilla ACT baseline.
    #[arg(long)]
    no_act: bool,
    /// Read the episodes into memory before training when their samples take at most this
    /// many GB (random batches then decode nothing; 200 episodes at 64x48 take about 9.3 GB);
    /// 0: read every batch from the MCAP files.
    #[arg(long, default_value_t = 12.0)]
    preload_gb: f64,
    /// Continue the run in --out: reuse its finished collection, continue each policy's
    /// training from its last checkpoint and its learning curve after its last point, then
    /// evaluate. The arguments must be those of the interrupted run.
    #[arg(long)]
    resume: bool,
    /// Evaluate each policy every this many training steps for the learning curve
    /// (<policy>/curve.csv, curve.png); 0: only at the end.
    #[arg(long, default_value_t = 0)]
    curve_every: usize,
    /// Trials of each learning-curve point before the end (the first condition, the first
    /// evaluation seeds).
    #[arg(long, default_value_t = 10)]
    curve_trials: usize,
    /// No progress bars.
    #[arg(long)]
    quiet: bool,
}

/// The models and their training (the same for VCA and vanilla ACT).
#[derive(Debug, Clone, clap::Args)]
struct TrainArgs {
    /// Camera resolution of the recording and the models, WxH.
    #[arg(long, default_value = "64x48", value_parser = vca_sim_scene::render::parse_size)]
    resolution: (u32, u32),
    /// Cameras of the models (scene names), the first one masked for VCA.
    #[arg(
        long,
        default_value = "head,wrist_left,wrist_right",
        value_delimiter = ','
    )]
    cameras: Vec<String>,
    /// Actions per chunk (2 s at 50 Hz by default).
    #[arg(long, default_value_t = SimModel::default().chunk_size)]
    chunk_size: i64,
    /// The image and mask trunks: small-cnn8 (stride 8: 8x6 tokens per view at 64x48) or
    /// small-cnn (stride 4: four times the tokens, about 5x the step time).
    #[arg(long, default_value = "small-cnn8", value_parser = parse_trunk)]
    trunk: EncoderKind,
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
    /// Random shifts of every view by up to this many pixels each way during training (the
    /// head mask with its image); 0: none.
    #[arg(long, default_value_t = 2)]
    shift_pixels: i64,
    /// Ticks from the prompt on that are an episode's onset, where the mask decides which arm
    /// starts and where to (see --onset-repeat).
    #[arg(long, default_value_t = 25)]
    onset_ticks: usize,
    /// Extra draws of every onset sample in the batches (0: every sample equally likely).
    #[arg(long, default_value_t = 0)]
    onset_repeat: usize,
    /// Train on every this-many-th recorded sample (1: all): consecutive ticks are nearly the
    /// same sample, so a stride fits more episodes' scenes into the preload's memory. The
    /// onset (--onset-ticks) is then counted in strided samples.
    #[arg(long, default_value_t = 1)]
    sample_every: usize,
    /// From this step on, both learning rates fall along a half cosine to zero at the last
    /// step (default: constant rates); with --resume it may be set or moved while the decay
    /// has not begun.
    #[arg(long)]
    lr_decay_from: Option<usize>,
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
}

impl TrainArgs {
    fn model(&self) -> SimModel {
        SimModel {
            cameras: self.cameras.clone(),
            resolution: self.resolution,
            chunk_size: self.chunk_size,
            trunk: self.trunk,
            ..SimModel::default()
        }
    }

    fn train(&self) -> Result<TrainConfig> {
        if let Some(from) = self.lr_decay_from
            && from >= self.steps
        {
            bail!(
                "--lr-decay-from {from}: expected a step before --steps ({})",
                self.steps
            );
        }
        Ok(TrainConfig {
            steps: self.steps,
            batch_size: self.batch_size,
            lr: self.lr,
            backbone_lr: self.backbone_lr,
            shift_pixels: self.shift_pixels,
            onset_ticks: self.onset_ticks,
            onset_repeat: self.onset_repeat,
            lr_decay: self.lr_decay_from.map(|from| LrDecay {
                from,
                to: self.steps,
            }),
            sample_every: self.sample_every.max(1),
            seed: self.train_seed,
            val_fraction: self.val_fraction,
            val_every: (self.steps / 4).max(1),
            checkpoint_every: self.steps.max(1),
            ..TrainConfig::default()
        })
    }
}

/// The collection's perturbations (DART): the arms execute the expert's plan with a smooth
/// random offset while the recorded actions stay the plan, so the demonstrations show how to
/// return to the path from states around it.
#[derive(Debug, Clone, clap::Args)]
struct PerturbArgs {
    /// RMS offset of every arm joint, rad (0: the arms follow the plan exactly).
    #[arg(long, default_value_t = 0.01)]
    perturb_rad: f64,
    /// Largest closing of an open gripper, fraction of its stroke (0..0.5).
    #[arg(long, default_value_t = 0.1)]
    perturb_gripper: f64,
}

impl PerturbArgs {
    /// One line for the run's header: how the demonstrations and the training views vary.
    fn describe(&self, shift_pixels: i64) -> String {
        format!(
            "collection perturbed by {} rad RMS per joint and up to {} of a gripper's stroke \
             (labels: the expert's plan); training views shifted by up to {shift_pixels} px",
            self.perturb_rad, self.perturb_gripper
        )
    }

    fn config(&self) -> Result<PerturbConfig> {
        if !(0.0..=0.1).contains(&self.perturb_rad) {
            bail!("--perturb-rad {}: expected 0..=0.1 rad", self.perturb_rad);
        }
        if !(0.0..=0.5).contains(&self.perturb_gripper) {
            bail!(
                "--perturb-gripper {}: expected 0..=0.5",
                self.perturb_gripper
            );
        }
        Ok(PerturbConfig {
            joint_rad: self.perturb_rad,
            gripper: self.perturb_gripper,
        })
    }
}

#[derive(Debug, clap::Args)]
struct MemoriseArgs {
    /// Robot config of the simulated robot.
    #[arg(long, default_value = "config/sim.toml")]
    config: PathBuf,
    /// Output folder (episodes/, vca/, report.json, report.csv, table.txt); episodes already there are
    /// reused.
    #[arg(long, short)]
    out: PathBuf,
    /// Task.
    #[arg(long, default_value = "block-sorting")]
    task: String,
    /// The one scene (and target) of every demonstration and trial.
    #[arg(long, default_value_t = 0)]
    scene_seed: u64,
    /// Demonstrations, their idle segments spread over 0.5..2 s.
    #[arg(long, default_value_t = 20)]
    demos: usize,
    /// Policy ticks (50 Hz) between recorded camera frames.
    #[arg(long, default_value_t = 1)]
    frame_every: u64,
    /// The collection's perturbations.
    #[command(flatten)]
    perturb: PerturbArgs,
    /// The model and its training.
    #[command(flatten)]
    train: TrainArgs,
    /// Trials, each with an idle length no demonstration had.
    #[arg(long, default_value_t = 10)]
    trials: usize,
    /// Simulated seconds per trial after the click.
    #[arg(long, default_value_t = 60.0)]
    time_limit_s: f64,
    /// Policy ticks between chunks.
    #[arg(long, default_value_t = 2)]
    query_every: u64,
    /// Exit with an error when fewer trials succeed (the check's bar: 9 of 10).
    #[arg(long)]
    min_success: Option<usize>,
    /// No progress bars.
    #[arg(long)]
    quiet: bool,
}

fn parse_trunk(s: &str) -> Result<EncoderKind, String> {
    match s {
        "small-cnn" => Ok(EncoderKind::SmallCnn),
        "small-cnn8" => Ok(EncoderKind::SmallCnn8),
        other => Err(format!("{other:?}: expected small-cnn8 or small-cnn")),
    }
}

fn eval(cmd: &EvalCommand) -> Result<()> {
    if cmd.threads > 0 {
        tch::set_num_threads(cmd.threads);
    }
    let args: &EvalArgs = &cmd.eval;
    let plan = args.plan()?;
    let config = args
        .robot_config()
        .with_context(|| format!("loading {}", args.config.display()))?;
    let load = || -> Result<Option<Box<dyn ChunkSource>>> {
        Ok(match (cmd.policy, &cmd.checkpoint) {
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
                Some(match (cmd.masks, &cmd.tracker) {
                    (MaskKind::GroundTruth, _) => Box::new(s),
                    (MaskKind::Tracker, None) => bail!("--masks tracker needs --tracker DIR"),
                    (MaskKind::Tracker, Some(t)) => {
                        let tracker = TrackerMasks::load(
                            t,
                            s.policy().device(),
                            cmd.tracker_resolution,
                            cmd.tracker_every,
                        )
                        .with_context(|| format!("loading the tracker {}", t.display()))?;
                        Box::new(s.with_tracker(tracker)?)
                    }
                })
            }
        })
    };
    if cmd.masks == MaskKind::Tracker && cmd.policy != PolicyKind::Vca {
        bail!(
            "--masks tracker feeds a VCA policy's masks; --policy {:?} takes none",
            cmd.policy
        );
    }
    let sources = (0..cmd.jobs).map(|_| load()).collect::<Result<Vec<_>>>()?;
    let label = match (cmd.masks, &cmd.tracker) {
        (MaskKind::Tracker, Some(t)) => PolicyLabel {
            name: cmd.policy.label().into(),
            masks: format!("tracker {} (prompted with the click)", t.display()),
        },
        _ => PolicyLabel::ground_truth(cmd.policy.label()),
    };
    println!(
        "eval: policy {} ({}); masks: {}; {} condition(s) x {} trials, seeds {}..{}; {} at once",
        cmd.policy.label(),
        sources[0]
            .as_ref()
            .map_or("scripted-expert".into(), |s| s.model_id()),
        label.masks,
        plan.conditions.len(),
        plan.trials,
        plan.seed,
        plan.seed + plan.trials as u64,
        cmd.jobs
    );
    let rows = pipeline::evaluate(&config, &plan, &label, sources, !args.quiet)?;
    let report = Report { rows };
    print!("{}", report.table());
    print_timings(&report);
    for l in report.rows.iter().flat_map(|r| r.command_lines()) {
        println!("{l}");
    }
    args.write(&report).context("writing --json/--csv")?;
    Ok(())
}

fn print_timings(report: &Report) {
    // A row without trials (`--trials 0`: train only) has no time per trial.
    for r in report.rows.iter().filter(|r| r.trials > 0) {
        let n = r.trials as f64;
        println!(
            "eval_{}_{}_wall_per_trial {:.2} s (simulated {:.1} s, {:.2}x real time)",
            r.policy,
            r.condition.column(),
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

/// The training summary of one policy and its `train_step_<label>` figure.
fn print_trained(t: &vca_ml_eval::pipeline::Trained, device: &str) {
    println!(
        "trained {} {} steps x batch {} on {} samples{}: {:.1} s, final loss {:.4}, validation \
         L1 {} -> {}",
        t.label,
        t.steps,
        t.batch_size,
        t.train_samples,
        if t.resumed_from > 0 {
            format!(" (resumed at step {})", t.resumed_from)
        } else {
            String::new()
        },
        t.wall_s,
        t.final_loss,
        t.final_val.map_or("-".into(), |v| format!("{v:.4}")),
        t.checkpoint.display()
    );
    let steps_now = t.steps.saturating_sub(t.resumed_from);
    if steps_now > 0 {
        println!(
            "train_step_{} {:.1} ms (batch {}, {device})",
            t.label.to_lowercase(),
            1e3 * t.wall_s / steps_now as f64,
            t.batch_size,
        );
        for (phase, ms) in t.phases.per_step() {
            println!("train_phase_{}_{phase} {ms:.2} ms", t.label.to_lowercase());
        }
    }
    for p in &t.curve.points {
        println!(
            "curve {} step {} val_l1 {} success {}/{} bad_grasp {} wrong_target {}",
            t.label,
            p.step,
            p.val_l1.map_or("-".into(), |v| format!("{v:.4}")),
            p.success,
            p.trials,
            p.bad_grasp,
            p.wrong_target.map_or("-".into(), |w| w.to_string()),
        );
    }
}

fn run_pipeline(a: &PipelineArgs) -> Result<()> {
    if a.train.threads > 0 {
        tch::set_num_threads(a.train.threads);
    }
    let kind = TaskKind::parse(&a.task).with_context(|| format!("unknown task {}", a.task))?;
    let cfg = PipelineConfig {
        robot_config: a.config.clone(),
        out: a.out.clone(),
        collect_condition: Condition::task(kind, vca_sim_scene::Variant::Basic),
        episodes: a.episodes,
        collect_seed: a.collect_seed,
        frame_every: a.frame_every,
        collect_time_limit_s: 60.0,
        perturb: a.perturb.config()?,
        reset_fraction: if (0.0..=1.0).contains(&a.reset_fraction) {
            a.reset_fraction
        } else {
            bail!("--reset-fraction {}: expected 0..=1", a.reset_fraction)
        },
        model: a.train.model(),
        train: a.train.train()?,
        device: a.train.device.clone(),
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
        eval_jobs: usize::from(a.eval_jobs),
        train_act: !a.no_act,
        progress: !a.quiet,
        preload_max_bytes: (a.preload_gb.max(0.0) * 1e9) as u64,
        resume: a.resume,
        curve_every: a.curve_every,
        curve_trials: a.curve_trials,
    };
    println!(
        "pipeline: {} expert episodes ({} {}x{}), {} steps x batch {} per policy, {} trials per \
         condition; masks: {GROUND_TRUTH_MASKS}",
        a.episodes,
        a.train.cameras.join("+"),
        a.train.resolution.0,
        a.train.resolution.1,
        a.train.steps,
        a.train.batch_size,
        a.trials
    );
    if let Some(r) = a.recipe {
        let set: Vec<String> = r
            .settings()
            .iter()
            .map(|(id, v)| format!("{id}={v}"))
            .collect();
        println!(
            "recipe {}: {} (options given on the command line win)",
            r.to_possible_value()
                .map_or("?".into(), |v| v.get_name().to_owned()),
            set.join(" ")
        );
    }
    println!("{}", a.perturb.describe(a.train.shift_pixels));
    if a.train.onset_repeat > 0 {
        println!(
            "onset: the {} ticks from each prompt on drawn {} more times",
            a.train.onset_ticks, a.train.onset_repeat
        );
    }
    if let Some(from) = a.train.lr_decay_from {
        println!(
            "learning rates: constant to step {from}, then a cosine to zero at step {}",
            a.train.steps
        );
    }
    println!(
        "seeds: collection {}..{}, evaluation {}..{}",
        a.collect_seed,
        a.collect_seed + a.episodes as u64,
        a.eval_seed,
        a.eval_seed + a.trials as u64
    );
    let started = Instant::now();
    let r = pipeline::run(&cfg)?;
    let ok = r
        .episodes
        .iter()
        .filter(|e| e.outcome == vca_sim_scene::Outcome::Success)
        .count();
    let ticks: u64 = r.episodes.iter().map(|e| e.ticks).sum();
    let resets = r
        .episodes
        .iter()
        .filter(|e| e.reset_after_ticks.is_some())
        .count();
    let resets = if resets > 0 {
        format!(", {resets} with a reset mid-reach")
    } else {
        String::new()
    };
    if r.collected_now {
        println!(
            "collected {} episodes ({ok} successful{resets}, {ticks} timesteps) in {:.1} s",
            r.episodes.len(),
            r.collect_wall_s
        );
    } else {
        println!(
            "reused the collection of {} episodes ({ok} successful{resets}, {ticks} timesteps)",
            r.episodes.len()
        );
    }
    for t in &r.trained {
        print_trained(t, &a.train.device);
    }
    print!("{}", r.report.table());
    print_timings(&r.report);
    println!("pipeline_collect_wall {:.1} s", r.collect_wall_s);
    for t in &r.trained {
        let label = t.label.to_lowercase();
        println!("pipeline_train_{label}_wall {:.1} s", t.wall_s);
        println!("pipeline_curve_{label}_wall {:.1} s", t.curve_wall_s);
    }
    println!("pipeline_eval_wall {:.1} s", r.eval_wall_s);
    println!(
        "pipeline_total_wall {:.1} s{}",
        started.elapsed().as_secs_f64(),
        if a.resume {
            " (this run; a resumed run's earlier time is not in it)"
        } else {
            ""
        }
    );
    println!(
        "report: {}; learning curves: {}",
        a.out.join("report.json").display(),
        a.out.join("curve.png").display()
    );
    Ok(())
}

fn run_memorise(a: &MemoriseArgs) -> Result<()> {
    if a.train.threads > 0 {
        tch::set_num_threads(a.train.threads);
    }
    let kind = TaskKind::parse(&a.task).with_context(|| format!("unknown task {}", a.task))?;
    let mut train = a.train.train()?;
    // One scene: every demonstration is training data.
    train.val_fraction = 0.0;
    let cfg = MemoriseConfig {
        robot_config: a.config.clone(),
        out: a.out.clone(),
        condition: Condition::task(kind, vca_sim_scene::Variant::Basic),
        scene_seed: a.scene_seed,
        demos: a.demos,
        frame_every: a.frame_every,
        perturb: a.perturb.config()?,
        model: a.train.model(),
        train,
        device: a.train.device.clone(),
        trials: a.trials,
        time_limit_s: a.time_limit_s,
        query_every: a.query_every,
        progress: !a.quiet,
    };
    println!(
        "memorise: scene {} ({}), {} demonstrations, {} steps x batch {}, {} trials with unseen \
         idle lengths; masks: {GROUND_TRUTH_MASKS}",
        a.scene_seed,
        cfg.condition.name(),
        a.demos,
        a.train.steps,
        a.train.batch_size,
        a.trials
    );
    println!("{}", a.perturb.describe(a.train.shift_pixels));
    let r = memorise::run(&cfg)?;
    if r.recorded_now {
        let ok = r
            .episodes
            .iter()
            .filter(|e| e.outcome == vca_sim_scene::Outcome::Success)
            .count();
        println!(
            "collected {} demonstrations ({ok} successful; idle ticks {:?}) in {:.1} s",
            r.episodes.len(),
            r.episodes.iter().map(|e| e.idle_ticks).collect::<Vec<_>>(),
            r.collect_wall_s
        );
    }
    println!(
        "expert on scene {}: {} (target {}, {} handovers, {:.1} s)",
        a.scene_seed,
        r.expert.outcome.name(),
        r.expert.target,
        r.expert.handovers,
        r.expert.sim_s
    );
    print_trained(&r.trained, &a.train.device);
    for (idle, trial) in r.trial_idle_ticks.iter().zip(&r.report.trial_results) {
        println!(
            "trial idle {idle} ticks: {} (first grasped {:?}, target {}, handovers {}, rejected \
             chunks {}, handover-flagged servo ticks {} of which {} with nothing held)",
            trial.outcome.name(),
            trial.first_grasped,
            trial.target,
            trial.handovers,
            trial.rejected_chunks,
            trial.handover_ticks,
            trial.handover_ticks_unheld
        );
    }
    println!(
        "memorise_success {} of {} trials",
        r.report.success, r.report.trials
    );
    println!("report: {}", a.out.join("report.json").display());
    if let Some(min) = a.min_success
        && r.report.success < min
    {
        bail!(
            "{} of {} trials succeeded, fewer than --min-success {min}",
            r.report.success,
            r.report.trials
        );
    }
    Ok(())
}

fn run_trace(a: &TraceArgs) -> Result<()> {
    let kind = TaskKind::parse(&a.task).with_context(|| format!("unknown task {}", a.task))?;
    let condition = Condition::task(kind, vca_sim_scene::Variant::Basic);
    let robot =
        RobotConfig::load(&a.config).with_context(|| format!("loading {}", a.config.display()))?;
    let policy = PolicySource::load(&a.checkpoint, None, &robot)
        .with_context(|| format!("loading the checkpoint {}", a.checkpoint.display()))?;
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    for (name, source) in [
        ("expert", None),
        ("policy", Some(Box::new(policy) as Box<dyn ChunkSource>)),
    ] {
        let t = vca_ml_eval::trace::trace(
            &robot,
            condition,
            a.scene_seed,
            a.idle_ticks,
            a.ticks,
            source,
            a.query_every,
        )?;
        let file = a.out.join(format!("{name}.csv"));
        std::fs::write(&file, t.to_csv()).with_context(|| format!("writing {}", file.display()))?;
        println!("{name}: {} (target {})", t.outcome.name(), t.target);
        for (tick, e) in &t.events {
            println!("{name} tick {tick}: {e}");
        }
    }
    println!("traces: {}", a.out.display());
    Ok(())
}

fn run_aggregators(a: &AggregatorsArgs) -> Result<()> {
    use vca_ml_eval::aggregators;
    if a.threads > 0 {
        tch::set_num_threads(a.threads);
    }
    let kind = TaskKind::parse(&a.task).with_context(|| format!("unknown task {}", a.task))?;
    let conditions = Condition::parse_list(kind, &a.condition)?;
    if conditions.len() != 1 {
        bail!("--condition {}: expected one condition", a.condition);
    }
    let robot =
        RobotConfig::load(&a.config).with_context(|| format!("loading {}", a.config.display()))?;
    let plan = EvalPlan {
        conditions,
        trials: a.trials,
        seed: a.seed,
        trial: TrialConfig {
            time_limit_s: a.time_limit_s,
            query_every: a.query_every,
            ..TrialConfig::default()
        },
    };
    let label = vca_sim_scene::eval::PolicyLabel::ground_truth(a.policy.label());
    let mut source = || -> Result<Option<Box<dyn ChunkSource>>, vca_sim_scene::eval::EvalError> {
        match (a.policy, &a.checkpoint) {
            (PolicyKind::Expert, _) | (_, None) => Ok(None),
            (_, Some(dir)) => PolicySource::load(dir, None, &robot)
                .map(|s| Some(Box::new(s) as Box<dyn ChunkSource>))
                .map_err(|e| vca_sim_scene::eval::EvalError::Source {
                    seed: a.seed,
                    source: vca_sim_scene::eval::SourceError::Policy(format!(
                        "loading {}: {e}",
                        dir.display()
                    )),
                }),
        }
    };
    if a.policy != PolicyKind::Expert && a.checkpoint.is_none() {
        bail!("--policy {:?} needs --checkpoint DIR", a.policy);
    }
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    println!(
        "aggregators: {} on {} x {} trials (seeds {}..{}), latencies {:?} ms, aggregators {}",
        a.policy.label(),
        plan.conditions[0].name(),
        a.trials,
        a.seed,
        a.seed + a.trials as u64,
        a.latency_ms,
        a.aggregators
            .iter()
            .map(|k| k.name())
            .collect::<Vec<_>>()
            .join(", ")
    );
    let started = std::time::Instant::now();
    let cells = aggregators::sweep(
        &robot,
        &plan,
        &label,
        &a.aggregators,
        &a.latency_ms,
        &mut source,
        &mut |c| {
            println!(
                "{} at {} ms: {:.0} % success, max acceleration {:.2} rad/s^2, limiter {:.1} \
                 ticks per trial, switch error {:.4} rad",
                c.aggregator,
                c.latency_ms,
                c.success_pct,
                c.max_acceleration,
                c.limiter_per_trial,
                c.switch_error_mean
            )
        },
    )?;
    let prefix = format!("aggregators_{}", a.policy.label());
    for l in aggregators::figure_lines(&prefix, &cells) {
        println!("{l}");
    }
    println!("{prefix}_wall {:.1} s", started.elapsed().as_secs_f64());
    let write = |name: &str, text: String| -> Result<()> {
        let p = a.out.join(name);
        std::fs::write(&p, text).with_context(|| format!("writing {}", p.display()))
    };
    write("sweep.csv", aggregators::to_csv(&cells))?;
    write("sweep.md", aggregators::to_markdown(&cells))?;
    write(
        "sweep.json",
        serde_json::to_string_pretty(&cells).expect("cells are plain data"),
    )?;
    let png = a.out.join("sweep.png");
    vca_ml_eval::plot::plot_sweep(
        &cells,
        &format!(
            "{} on {}: aggregators under latency, {} trials a point",
            a.policy.label(),
            plan.conditions[0].name(),
            a.trials
        ),
        &png,
    )?;
    println!("sweep: {}", a.out.display());
    Ok(())
}

/// The command line, with a pipeline `--recipe`'s options added where it leaves them out.
fn parse_with_recipe(argv: Vec<OsString>) -> Result<Cli> {
    let matches = Cli::command().get_matches_from(argv.clone());
    let recipe = match matches.subcommand() {
        Some(("pipeline", m)) => m.get_one::<Recipe>("recipe").map(|r| (*r, m)),
        _ => None,
    };
    let Some((recipe, m)) = recipe else {
        return Ok(Cli::from_arg_matches(&matches)?);
    };
    let given = |id: &str| m.value_source(id) == Some(ValueSource::CommandLine);
    let mut argv = argv;
    argv.extend(recipe.arguments(given));
    Ok(Cli::try_parse_from(argv)?)
}

fn main() -> Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "warn".into()),
        )
        .with_writer(std::io::stderr)
        .init();
    match parse_with_recipe(std::env::args_os().collect())?.command {
        Cmd::Eval(cmd) => eval(&cmd),
        Cmd::Pipeline(a) => run_pipeline(&a),
        Cmd::Memorise(a) => run_memorise(&a),
        Cmd::Trace(a) => run_trace(&a),
        Cmd::Aggregators(a) => run_aggregators(&a),
        Cmd::TrainTracker(a) => run_train_tracker(&a),
        Cmd::TrackerQuality(a) => run_tracker_quality(&a),
    }
}

fn run_train_tracker(a: &TrainTrackerArgs) -> Result<()> {
    use vca_ml_eval::tracker_clips::ClipSpec;
    use vca_ml_eval::tracker_run::{TrackerRun, train_tracker};
    use vca_ml_worker::tracker::TrackerConfig;
    use vca_ml_worker::train::tracker::TrackerTrainConfig;
    if a.threads > 0 {
        tch::set_num_threads(a.threads);
    }
    let model = TrackerConfig::by_name(&a.model).with_context(|| {
        format!(
            "--model {}: not a tracker configuration (efficienttam_sim_256, tiny, or an \
             official EfficientTAM / SAM 2.1 name)",
            a.model
        )
    })?;
    if !(a.max_zoom >= 1.0 && a.max_zoom.is_finite()) {
        bail!(
            "--max-zoom {}: must be at least 1 (1: whole frames)",
            a.max_zoom
        );
    }
    let kind = TaskKind::parse(&a.task).with_context(|| format!("unknown task {}", a.task))?;
    let conditions = Condition::parse_list(kind, &a.condition)?;
    let [condition] = conditions[..] else {
        bail!("--condition {}: expected one condition", a.condition);
    };
    if let Some(from) = a.lr_decay_from
        && from >= a.steps
    {
        bail!(
            "--lr-decay-from {from} must come before --steps {}",
            a.steps
        );
    }
    let robot =
        RobotConfig::load(&a.config).with_context(|| format!("loading {}", a.config.display()))?;
    let run = TrackerRun {
        out: a.out.clone(),
        model,
        train: TrackerTrainConfig {
            steps: a.steps,
            lr: a.lr,
            weight_decay: a.weight_decay,
            grad_clip: a.grad_clip,
            lr_decay: a.lr_decay_from.map(|from| LrDecay { from, to: a.steps }),
            ..TrackerTrainConfig::default()
        },
        clips: ClipSpec {
            condition,
            resolution: a.resolution,
            frames: usize::from(a.frames),
            frame_every: a.frame_every,
            clips_per_episode: a.clips_per_episode,
            max_zoom: a.max_zoom,
            ..ClipSpec::default()
        },
        batch_size: a.batch_size,
        pool_episodes: a.pool_episodes,
        steps_per_episode: a.steps_per_episode,
        seed: a.seed,
        val_seed: a.val_seed,
        val_episodes: a.val_episodes,
        checkpoint_every: a.checkpoint_every,
        resume: a.resume,
    };
    println!(
        "tracker {} ({}x{} input), {} steps of {} clips x {} frames every {} ticks at {}x{}; \
         scenes: training {}.., validation {}..{}",
        a.model,
        run.model.image_size,
        run.model.image_size,
        a.steps,
        a.batch_size,
        a.frames,
        a.frame_every,
        a.resolution.0,
        a.resolution.1,
        a.seed,
        a.val_seed,
        a.val_seed + a.val_episodes as u64
    );
    let bar = vca_ml_eval::pipeline::progress_bar(a.steps, "tracker", !a.quiet);
    let t0 = Instant::now();
    let summary = train_tracker(&run, &robot, |step, loss| {
        bar.set_position(step as u64);
        bar.set_message(format!("loss {:.4}", loss.total));
    })?;
    bar.finish_and_clear();
    println!(
        "tracker_train_step {:.1} ms (batch {}, cpu)",
        summary.step_ms, a.batch_size
    );
    println!("tracker_episode_clips {:.1} ms", summary.episode_ms);
    println!("tracker_train_loss {:.4}", summary.train_loss);
    println!(
        "tracker_val_miou {:.4} ({} clips)",
        summary.val_miou, summary.val_clips
    );
    println!("tracker_train_wall {:.1} s", t0.elapsed().as_secs_f64());
    println!("checkpoint: {}", a.out.display());
    Ok(())
}

fn run_tracker_quality(a: &TrackerQualityArgs) -> Result<()> {
    use vca_ml_eval::tracker_quality::{QualitySpec, QualitySummary, sequence_quality};
    if a.threads > 0 {
        tch::set_num_threads(a.threads);
    }
    let kind = TaskKind::parse(&a.task).with_context(|| format!("unknown task {}", a.task))?;
    let conditions = Condition::parse_list(kind, &a.condition)?;
    let robot =
        RobotConfig::load(&a.config).with_context(|| format!("loading {}", a.config.display()))?;
    let mut masks = TrackerMasks::load(
        &a.tracker,
        tch::Device::Cpu,
        a.tracker_resolution,
        a.tracker_every,
    )
    .with_context(|| format!("loading the tracker {}", a.tracker.display()))?;
    println!(
        "tracker-quality: {} at {}x{} every {} ticks; masks compared at {}x{}; {} condition(s) \
         x {} sequences, seeds {}..{}",
        masks.model_id(),
        a.tracker_resolution.0,
        a.tracker_resolution.1,
        a.tracker_every,
        a.mask_size.0,
        a.mask_size.1,
        conditions.len(),
        a.sequences,
        a.seed,
        a.seed + a.sequences as u64
    );
    let bar =
        vca_ml_eval::pipeline::progress_bar(conditions.len() * a.sequences, "sequences", !a.quiet);
    let mut json = Vec::new();
    for c in &conditions {
        let spec = QualitySpec {
            condition: *c,
            mask_size: a.mask_size,
            time_limit_s: a.time_limit_s,
        };
        let frames_before = masks.counts().frames;
        let t0 = Instant::now();
        let mut sequences = Vec::with_capacity(a.sequences);
        for k in 0..a.sequences as u64 {
            bar.set_message(c.name());
            sequences.push(sequence_quality(&robot, &spec, &mut masks, a.seed + k)?);
            bar.inc(1);
        }
        let wall = t0.elapsed().as_secs_f64();
        let q = QualitySummary::of(&sequences);
        let name = c.column();
        bar.suspend(|| {
            println!("tracker_quality_{name}_j {:.4}", q.j);
            println!("tracker_quality_{name}_f {:.4}", q.f);
            println!("tracker_quality_{name}_jf {:.4}", (q.j + q.f) / 2.0);
            println!("tracker_quality_{name}_j_held {:.4}", q.j_held);
            println!(
                "tracker_quality_{name}_j_after_handover {:.4}",
                q.j_after_handover
            );
            println!("tracker_quality_{name}_j_occluded {:.4}", q.j_occluded);
            println!(
                "tracker_quality_{name}_lost {} of {} sequences (median first lost at tick {})",
                q.lost, q.sequences, q.median_first_lost_tick
            );
            let tracked = masks.counts().frames - frames_before;
            println!(
                "tracker_quality_{name}_wall_per_frame {:.1} ms ({tracked} frames, simulation \
                 and rendering included)",
                1e3 * wall / tracked.max(1) as f64
            );
        });
        json.push(serde_json::json!({
            "condition": name,
            "summary": q,
            "sequences": sequences,
        }));
    }
    bar.finish_and_clear();
    if let Some(p) = &a.json {
        std::fs::write(p, serde_json::to_string_pretty(&json)?)
            .with_context(|| format!("writing {}", p.display()))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pipeline(args: &[&str]) -> PipelineArgs {
        let argv = ["vca-ml-eval", "pipeline", "--out", "x"]
            .iter()
            .chain(args)
            .map(OsString::from)
            .collect();
        match parse_with_recipe(argv).unwrap().command {
            Cmd::Pipeline(a) => a,
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn a_recipe_fills_in_what_the_command_line_leaves_out() {
        let plain = pipeline(&[]);
        assert_eq!(
            (plain.episodes, plain.train.steps, plain.trials),
            (50, 2000, 20)
        );
        let cpu = pipeline(&["--recipe", "cpu"]);
        assert_eq!(cpu.episodes, 300);
        assert_eq!(cpu.reset_fraction, 0.2);
        assert_eq!(cpu.train.steps, 48_000);
        assert_eq!(cpu.train.lr, 3e-4);
        assert_eq!(cpu.train.backbone_lr, 3e-4);
        assert_eq!(cpu.train.lr_decay_from, Some(24_000));
        assert_eq!(cpu.train.onset_repeat, 8);
        assert_eq!(cpu.curve_every, 8000);
        assert_eq!(
            (cpu.trials, cpu.condition.as_str()),
            (100, "basic,basic+reset")
        );
        let mine = pipeline(&["--steps", "400", "--recipe", "cpu", "--trials", "5"]);
        assert_eq!(
            (mine.train.steps, mine.trials, mine.episodes),
            (400, 5, 300)
        );
        // Checked like a user's values: the recipe's decay start must precede the given steps.
        assert!(mine.train.train().is_err());
    }
}
