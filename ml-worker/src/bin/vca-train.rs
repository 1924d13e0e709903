//! `vca-train`: trains a VCA policy (or its vanilla baseline) and writes a checkpoint.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::Parser;
use vca_ml_worker::policy::act::ActConfig;
use vca_ml_worker::policy::vca::VcaConfig;
use vca_ml_worker::policy::vca::policy::CONFIG_FILE;
use vca_ml_worker::service::config::MlConfig;
use vca_ml_worker::train::dataset::sample_bytes;
use vca_ml_worker::train::episodes::recorded_dims;
use vca_ml_worker::train::synthetic::MaskTask;
use vca_ml_worker::train::{
    Dataset, EpisodeDataset, EpisodeOptions, LrDecay, TrainConfig, Trainer, VecDataset, act_layout,
};

/// Train a VCA policy (`vca`, `vca-nomask`, `vca-small`, `vca-nomask-small`, or a config
/// file) and write a checkpoint directory (config.json, model.safetensors, stats.json,
/// optimizer.safetensors, train_state.json; see docs/vca-checkpoint.md).
///
/// `--model act-lerobot --robot robot.toml --episodes DIR` trains LeRobot's ACT instead
/// (LeRobot's architecture and defaults, its dropout, the robot's cameras at their configured
/// size or `--resolution`, `observation.state` the recorded proprio) and writes a LeRobot
/// policy folder (config.json, model.safetensors, the two processors with the statistics,
/// plus optimizer.safetensors and train_state.json) that LeRobot's `ACTPolicy.from_pretrained`
/// and vca-ml (`[ml] policy_checkpoint`, `lerobot_state = "proprio"`) load. LeRobot's own
/// optimiser preset is `--lr 1e-5 --backbone-lr 1e-5 --weight-decay 1e-4 --batch-size 8`.
/// `--resume` continues such a run (`--out` names it; no --init-from yet).
///
/// The model fitted to a robot: `--robot robot.toml` takes the views from the robot config's
/// cameras (names and order; the mask on the tracker's camera, `[ml] tracker_camera`) and the
/// proprio and action sizes from the episodes; the named `--model` gives the architecture and
/// the resolution (or `--resolution WxH`). Recorded frames of another size are resized as
/// vca-ml resizes live frames, so the checkpoint serves on that robot as trained.
///
/// Data: `--episodes DIR` trains on the MCAP episodes that vca-record wrote into DIR (the
/// config's cameras in config order, the masks of its masked cameras for --mask-class, action
/// chunks of the config's chunk_size; damaged files are skipped with a warning naming the file
/// and the byte offset; the newest episodes by file name are held out for validation; the
/// normalisation statistics are computed from the training episodes, images included, and
/// written to the checkpoint's stats.json). `--synthetic N` trains on N episodes of the
/// synthetic mask-ambiguity task (several identical squares; the action is the centre of the
/// one the mask marks).
///
/// Loss: L1 on the normalised chunk (padding masked) + kl_weight x KL. AdamW with a separate
/// learning rate for the image and mask trunks, weight decay and gradient-norm clipping.
/// Idle ticks are kept for models with a mask encoder and removed for vanilla ones unless
/// --keep-idle/--drop-idle says otherwise. The run is reproducible from --seed (and the thread
/// count); --resume continues a checkpoint to the same result as an uninterrupted run.
#[derive(Debug, Parser)]
#[command(name = "vca-train", version)]
struct Args {
    /// A named model configuration (vca, vca-nomask, vca-small, vca-nomask-small), or a JSON
    /// configuration file (a path ending in .json, e.g. a checkpoint's config.json).
    #[arg(
        long,
        visible_alias = "model",
        default_value = "vca-small",
        conflicts_with = "config_file"
    )]
    config: String,
    /// Fit the model to this robot config (its cameras; with --episodes, the recorded proprio
    /// and action sizes): see above.
    #[arg(long, value_name = "ROBOT_TOML", requires = "episodes", conflicts_with_all = ["config_file", "resume"])]
    robot: Option<PathBuf>,
    /// With --robot: every view's size in pixels (default: the named model's).
    #[arg(long, value_name = "WxH", requires = "robot", value_parser = parse_size)]
    resolution: Option<(u32, u32)>,
    /// A model configuration file (the config.json of a checkpoint).
    #[arg(long)]
    config_file: Option<PathBuf>,
    /// Override the model's device: auto, cpu, cuda, cuda:N.
    #[arg(long)]
    device: Option<String>,
    /// Train on the recorded MCAP episodes (*.mcap, as vca-record writes them) of this folder.
    #[arg(
        long,
        value_name = "DIR",
        conflicts_with = "synthetic",
        required_unless_present = "synthetic"
    )]
    episodes: Option<PathBuf>,
    /// With --episodes: the mask class (class_id of the recorded masks) the masked cameras see.
    #[arg(long, default_value_t = 0)]
    mask_class: u8,
    /// With --episodes: a timestep whose newest frame of some camera is older than this (ms)
    /// is no sample.
    #[arg(long, default_value_t = 200)]
    max_image_age_ms: u64,
    /// With --episodes: read the episodes into memory before training when their samples take
    /// at most this many GB (random batches then decode nothing); 0: read every batch from the
    /// MCAP files.
    #[arg(long, default_value_t = 4.0)]
    preload_gb: f64,
    /// Train on this many episodes of the synthetic mask task (square images of the first
    /// camera's height).
    #[arg(long, value_name = "EPISODES")]
    synthetic: Option<usize>,
    /// Seed of the synthetic data.
    #[arg(long, default_value_t = 1)]
    data_seed: u64,
    /// Where to write the checkpoint (overwritten every --checkpoint-every steps).
    #[arg(long, short)]
    out: PathBuf,
    /// Continue the training checkpoint in --out (to --steps in all, when given), with the
    /// checkpoint's config.json (--config is then ignored) and the same data source.
    #[arg(long)]
    resume: bool,
    /// Fine-tune: a new run in --out starting from the weights and statistics of the model
    /// checkpoint in DIR (a vca-train or pipeline output; its config.json is the model, --config
    /// is then ignored), with this command's schedule from step 0 and a fresh optimiser, e.g.
    /// more steps for a finished run: `--init-from runs/a --steps 16000 --lr 1e-4
    /// --lr-decay-from 0`.
    #[arg(long, value_name = "DIR", conflicts_with = "resume")]
    init_from: Option<PathBuf>,
    /// Optimiser steps in all (paper: up to 200000).
    #[arg(long)]
    steps: Option<usize>,
    /// Samples per step (paper: 128).
    #[arg(long, default_value_t = 128)]
    batch_size: usize,
    /// Learning rate (paper: 1e-4).
    #[arg(long, default_value_t = 1e-4)]
    lr: f64,
    /// Learning rate of the image and mask trunks.
    #[arg(long, default_value_t = 1e-5)]
    backbone_lr: f64,
    /// AdamW weight decay.
    #[arg(long, default_value_t = 1e-4)]
    weight_decay: f64,
    /// Gradient-norm clip.
    #[arg(long, default_value_t = 10.0)]
    grad_clip: f64,
    /// Random shifts of every view by up to this many pixels each way (a mask with its image);
    /// 0: none.
    #[arg(long, default_value_t = 0)]
    shift_pixels: i64,
    /// Samples from each episode's prompt on that are its onset (see --onset-repeat).
    #[arg(long, default_value_t = 25)]
    onset_ticks: usize,
    /// Extra draws of every onset sample, where only the mask tells which arm starts and where
    /// to (0: every sample equally likely).
    #[arg(long, default_value_t = 0)]
    onset_repeat: usize,
    /// From this step on, both learning rates fall along a half cosine to zero at the last
    /// step (default: constant rates); with --resume, a decay that has not begun yet may be
    /// set or moved.
    #[arg(long)]
    lr_decay_from: Option<usize>,
    /// Seed of the initial weights, batches and CVAE noise.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Keep idle ticks (default for models with masks).
    #[arg(long, conflicts_with = "drop_idle")]
    keep_idle: bool,
    /// Remove idle ticks (default for models without masks).
    #[arg(long)]
    drop_idle: bool,
    /// Fraction of the episodes held out for validation.
    #[arg(long, default_value_t = 0.1)]
    val_fraction: f64,
    /// Validate every N steps.
    #[arg(long, default_value_t = 1000)]
    val_every: usize,
    /// Save a checkpoint every N steps.
    #[arg(long, default_value_t = 10000)]
    checkpoint_every: usize,
    /// torchvision ResNet weights (safetensors) for the image trunks, e.g. ImageNet ResNet-34.
    #[arg(long)]
    pretrained_image_backbone: Option<PathBuf>,
    /// torchvision ResNet weights for the mask trunks, e.g. ImageNet ResNet-18 (conv1 summed
    /// to one channel).
    #[arg(long)]
    pretrained_mask_backbone: Option<PathBuf>,
    /// libtorch intra-op threads (0: libtorch's default).
    #[arg(long, default_value_t = 0)]
    threads: i32,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
}

/// `WxH` in pixels, both positive.
fn parse_size(s: &str) -> Result<(u32, u32), String> {
    let (w, h) = s
        .split_once('x')
        .ok_or_else(|| format!("{s:?}: expected WIDTHxHEIGHT, e.g. 64x48"))?;
    let parse = |v: &str| {
        v.parse::<u32>()
            .ok()
            .filter(|&n| n > 0)
            .ok_or_else(|| format!("{s:?}: {v:?} is not a positive number of pixels"))
    };
    Ok((parse(w)?, parse(h)?))
}

/// The named model fitted to the robot config at `robot` and the episodes of `dir`.
fn fitted(
    model: &VcaConfig,
    robot: &Path,
    dir: &Path,
    resolution: Option<(u32, u32)>,
) -> Result<VcaConfig> {
    let ml = MlConfig::load(robot)?;
    let cameras: Vec<String> = ml.cameras.iter().map(|c| c.name.clone()).collect();
    let (proprio, action) =
        recorded_dims(dir).with_context(|| format!("reading the episodes of {}", dir.display()))?;
    let config = model
        .fitted(&cameras, &ml.ml.tracker_camera, resolution, proprio, action)
        .with_context(|| format!("fitting {} to {}", model.name, robot.display()))?;
    tracing::info!(
        model = %model.name,
        robot = %robot.display(),
        cameras = %cameras.join(","),
        masked = %ml.ml.tracker_camera,
        size = %format!("{}x{}", config.cameras[0].width, config.cameras[0].height),
        proprio,
        action,
        "model fitted to the robot"
    );
    Ok(config)
}

/// `--model act-lerobot`: LeRobot's ACT fitted to the robot's cameras (at their configured
/// size or `--resolution`) and the recorded proprio and action sizes.
fn fitted_act(args: &Args) -> Result<ActConfig> {
    let (Some(robot), Some(dir)) = (&args.robot, &args.episodes) else {
        bail!("--model act-lerobot trains on --episodes DIR for --robot ROBOT_TOML (its cameras)");
    };
    if args.init_from.is_some() {
        bail!("--model act-lerobot: --init-from is not supported yet");
    }
    let ml = MlConfig::load(robot)?;
    let cameras: Vec<(String, i64, i64)> = ml
        .cameras
        .iter()
        .map(|c| {
            let (w, h) = args.resolution.unwrap_or((c.width, c.height));
            (c.name.clone(), i64::from(w), i64::from(h))
        })
        .collect();
    let (proprio, action) =
        recorded_dims(dir).with_context(|| format!("reading the episodes of {}", dir.display()))?;
    let act = ActConfig::lerobot_default()
        .fitted(&cameras, proprio as i64, action as i64)
        .with_context(|| format!("fitting act-lerobot to {}", robot.display()))?;
    tracing::info!(
        robot = %robot.display(),
        cameras = %cameras.iter().map(|c| format!("{}:{}x{}", c.0, c.1, c.2)).collect::<Vec<_>>().join(","),
        proprio,
        action,
        "act-lerobot fitted to the robot"
    );
    Ok(act)
}

/// The training settings of the command line (a new run).
fn train_config(args: &Args) -> Result<TrainConfig> {
    let steps = args.steps.unwrap_or(TrainConfig::default().steps);
    if let Some(from) = args.lr_decay_from
        && from >= steps
    {
        bail!("--lr-decay-from {from}: expected a step before --steps ({steps})");
    }
    Ok(TrainConfig {
        steps,
        batch_size: args.batch_size,
        lr: args.lr,
        backbone_lr: args.backbone_lr,
        weight_decay: args.weight_decay,
        grad_clip_norm: args.grad_clip,
        shift_pixels: args.shift_pixels,
        onset_ticks: args.onset_ticks,
        onset_repeat: args.onset_repeat,
        lr_decay: args.lr_decay_from.map(|from| LrDecay { from, to: steps }),
        seed: args.seed,
        keep_idle: match (args.keep_idle, args.drop_idle) {
            (true, _) => Some(true),
            (_, true) => Some(false),
            _ => None,
        },
        val_fraction: args.val_fraction,
        val_every: args.val_every,
        checkpoint_every: args.checkpoint_every,
        pretrained_image_backbone: args.pretrained_image_backbone.clone(),
        pretrained_mask_backbone: args.pretrained_mask_backbone.clone(),
        ..TrainConfig::default()
    })
}

/// A model configuration file (JSON).
fn read_config(p: &Path) -> Result<VcaConfig> {
    serde_json::from_str(
        &std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?,
    )
    .with_context(|| format!("parsing {}", p.display()))
}

fn main() -> Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "info".into()),
        )
        .with_writer(std::io::stderr)
        .init();
    let args = Args::parse();
    if args.threads > 0 {
        tch::set_num_threads(args.threads);
    }
    // A new act-lerobot run: the data laid out as its features say.
    let act = if args.config == "act-lerobot" && !args.resume {
        Some(fitted_act(&args)?)
    } else {
        None
    };
    // A resumed run or a fine-tune reads its data for the checkpoint's config (the one it
    // trains).
    let mut config = match (&act, &args.config_file, &args.init_from) {
        (Some(act), _, _) => act_layout(act)?,
        _ if args.resume => {
            Trainer::saved_layout(&args.out)
                .with_context(|| format!("reading the run in {}", args.out.display()))?
                .0
        }
        (None, _, Some(from)) => read_config(&from.join(CONFIG_FILE))?,
        (None, Some(p), None) => read_config(p)?,
        (None, None, None) if args.config.ends_with(".json") => {
            read_config(Path::new(&args.config))?
        }
        (None, None, None) => VcaConfig::named(&args.config)?,
    };
    if let (None, Some(robot), Some(dir)) = (&act, &args.robot, &args.episodes) {
        config = fitted(&config, robot, dir, args.resolution)?;
    }
    if let Some(d) = &args.device {
        config.device = d.clone();
    }
    let data: Box<dyn Dataset> = match (&args.episodes, args.synthetic) {
        (Some(dir), _) => {
            let options = EpisodeOptions {
                mask_class: args.mask_class,
                max_image_age_ns: args.max_image_age_ms.saturating_mul(1_000_000),
                ..EpisodeOptions::default()
            };
            let data = EpisodeDataset::open(dir, &config, &options)
                .with_context(|| format!("reading the episodes of {}", dir.display()))?;
            tracing::info!(
                dir = %dir.display(),
                episodes = data.episode_files().len(),
                skipped = data.skipped().len(),
                samples = data.len(),
                "episodes"
            );
            let dropped = data.recorded().dropped();
            if dropped.any() {
                tracing::warn!(%dropped, "timesteps that are no sample, and episodes without the mask class");
            }
            let bytes = data.len() as u64 * sample_bytes(&config);
            if bytes as f64 <= args.preload_gb * 1e9 {
                let started = std::time::Instant::now();
                let held = VecDataset::preload(&data, &mut |_| {})
                    .with_context(|| format!("reading the episodes of {}", dir.display()))?;
                tracing::info!(
                    mbytes = bytes / 1_000_000,
                    wall_s = started.elapsed().as_secs_f64(),
                    "episodes read into memory"
                );
                Box::new(held)
            } else {
                Box::new(data)
            }
        }
        (None, Some(n)) => {
            Box::new(MaskTask::for_config(&config).dataset(&config, n, args.data_seed))
        }
        (None, None) => bail!("no data source: pass --episodes DIR or --synthetic N"),
    };
    let data = data.as_ref();
    let mut trainer = if args.resume {
        Trainer::resume(&args.out, data, |train| {
            if let Some(steps) = args.steps {
                train.steps = steps;
            }
            if let Some(from) = args.lr_decay_from {
                train.lr_decay = Some(LrDecay {
                    from,
                    to: train.steps,
                });
            }
        })
        .with_context(|| format!("resuming {}", args.out.display()))?
    } else {
        let train = train_config(&args)?;
        match (act, &args.init_from) {
            (Some(act), _) => {
                let device = args.device.as_deref().unwrap_or("auto");
                Trainer::new_act(act, device, train, data)?
            }
            (None, Some(from)) => Trainer::fine_tune(from, config, train, data)
                .with_context(|| format!("fine-tuning {}", from.display()))?,
            (None, None) => Trainer::new(config, train, data)?,
        }
    };
    let (tr, val) = trainer.split();
    tracing::info!(
        config = %trainer.config().name,
        train_samples = tr.len(),
        val_samples = val.len(),
        "training"
    );
    trainer.run(data, Some(&args.out), !args.quiet)?;
    let phases = trainer.phases();
    let state = trainer.state();
    if let Some(last) = state.history.last() {
        tracing::info!(step = last.step, loss = last.loss, "done");
    }
    if let Some((step, v)) = state.val_history.last() {
        println!("val_l1 {v:.6} at step {step}");
    }
    // Where a step's time goes, for choosing what to make cheaper (validation excluded).
    if phases.steps > 0 {
        for (name, ms) in phases.per_step() {
            println!("train_phase_{name} {ms:.2} ms");
        }
    }
    println!("checkpoint {}", args.out.display());
    Ok(())
}
