//! `vca-ml --config robot.toml --role tracker|policy|both`: the ml-worker service. The tracker
//! serves masks of the head camera for the operator's prompts, the policy serves action chunks
//! stamped with the Proprio they were computed from, and a WorkerHealth report goes out at
//! 10 Hz. Models come from the config's `[ml]` section (or `--policy-checkpoint`,
//! `--tracker-checkpoint`, `--tracker-config`); `--random-weights` runs random networks (tests and
//! small CPU runs only) and `--random-tracker` a random tracker beside a trained policy (the
//! simulated demo, where no tracker weights exist), each reported as such in WorkerHealth.
//! Ctrl-C or SIGTERM stops it.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::Context;
use clap::{Parser, ValueEnum};
use vca_bus::{Bus, BusConfig, Mode, Queue, topics};
use vca_ml_worker::service::config::MlConfig;
use vca_ml_worker::service::fatal::Fault;
use vca_ml_worker::service::frames::{Frame, FrameRing, to_rgb};
use vca_ml_worker::service::health::{self, HealthInfo};
use vca_ml_worker::service::models;
use vca_ml_worker::service::policy_task::PolicyTask;
use vca_ml_worker::service::stats::ServiceStats;
use vca_ml_worker::service::tracker_task::TrackerTask;
use vca_protocol::msg::WorkerRole;
use vca_robot::action_bounds::ActionBounds;
use vca_robot::config::RobotConfig;
use vca_robot::targets::TargetSelector;

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Role {
    /// Masks only (the mask server of data collection).
    Tracker,
    /// Action chunks only (masks come from another tracker on the bus).
    Policy,
    /// Both in one process.
    Both,
}

/// The ml-worker: tracker masks and policy chunks over zenoh.
#[derive(Debug, Parser)]
#[command(name = "vca-ml", version)]
struct Args {
    /// The robot config (`[robot]`, `[zenoh]`, `[[camera]]`, `[rates]`, `[ml]`).
    #[arg(long)]
    config: PathBuf,
    /// What to run.
    #[arg(long, value_enum, default_value = "both")]
    role: Role,
    /// Connect to these zenoh endpoints instead of the config's (repeatable), e.g.
    /// `tcp/10.0.0.2:7447` (the rt-core machine).
    #[arg(long)]
    connect: Vec<String>,
    /// Listen on these endpoints instead of the config's (repeatable).
    #[arg(long)]
    listen: Vec<String>,
    /// Zenoh client mode (through a router named by --connect) instead of the config's mode.
    #[arg(long)]
    client: bool,
    /// Random-weight models instead of the [ml] checkpoints, for tests and small CPU runs:
    /// `TRACKER[,POLICY]` config names, e.g. `tiny,vca-small` (default policy `vca-small`).
    /// Reported in WorkerHealth as `random-weights`.
    #[arg(
        long,
        value_name = "TRACKER[,POLICY]",
        conflicts_with = "random_tracker"
    )]
    random_weights: Option<String>,
    /// A random-weight tracker of this architecture (e.g. `tiny`) beside the configured policy
    /// checkpoint: a trained policy where no tracker weights are at hand (the simulated demo).
    /// Reported in WorkerHealth as `random-tracker`.
    #[arg(long, value_name = "TRACKER")]
    random_tracker: Option<String>,
    /// With `--role policy`: what supplies the masks, reported in WorkerHealth's `fallback`
    /// (the console's banner) when it is not a real tracker, e.g. `masks: simulator ground
    /// truth` (`vca demo --policy ml --masks ground-truth`).
    #[arg(long, value_name = "TEXT")]
    masks_note: Option<String>,
    /// The policy checkpoint directory, instead of `[ml] policy_checkpoint`.
    #[arg(long, value_name = "DIR")]
    policy_checkpoint: Option<PathBuf>,
    /// The tracker weights (`model.safetensors`), instead of `[ml] tracker_checkpoint`.
    #[arg(long, value_name = "FILE")]
    tracker_checkpoint: Option<PathBuf>,
    /// The tracker architecture, instead of `[ml] tracker_config`.
    #[arg(long, value_name = "NAME")]
    tracker_config: Option<String>,
    /// Serve the policy as trained, without its inference rewrites (batch norm folding,
    /// channels-last convolutions), instead of `[ml] inference_rewrites`.
    #[arg(long)]
    no_inference_rewrites: bool,
    /// Stop after this many seconds (default: run until Ctrl-C).
    #[arg(long)]
    seconds: Option<f64>,
    /// Make the first forward pass of `tracker` or `policy` fail as a libtorch error would
    /// (tests of the fatal-error path: reported in WorkerHealth, the other task keeps running,
    /// exit status 3 once no model task is left).
    #[arg(long, value_name = "TASK", hide = true)]
    inject_fault: Option<Fault>,
}

/// Exit status when every model task has stopped on a fatal error.
const EXIT_MODELS_FAILED: i32 = 3;

fn main() -> anyhow::Result<()> {
    vca_bus::logging::init();
    let args = Args::parse();
    let mut bus_config = BusConfig::load(&args.config)?;
    bus_config.override_endpoints(&args.connect, &args.listen);
    if args.client {
        bus_config.zenoh.mode = Mode::Client;
    }
    let mut config = MlConfig::load(&args.config)?;
    if let Some(p) = &args.policy_checkpoint {
        config.ml.policy_checkpoint = Some(p.clone());
    }
    if let Some(p) = &args.tracker_checkpoint {
        config.ml.tracker_checkpoint = Some(p.clone());
    }
    if let Some(n) = &args.tracker_config {
        config.ml.tracker_config = n.clone();
    }
    if args.no_inference_rewrites {
        config.ml.inference_rewrites = false;
    }
    let (random_tracker, random_policy) = match (&args.random_weights, &args.random_tracker) {
        (Some(s), _) => {
            let mut it = s.splitn(2, ',');
            let t = it.next().unwrap_or("tiny").to_owned();
            let p = it.next().unwrap_or("vca-small").to_owned();
            tracing::warn!(tracker = %t, policy = %p, "RANDOM WEIGHTS: outputs are meaningless (tests only)");
            (Some(t), Some(p))
        }
        (None, Some(t)) => {
            tracing::warn!(tracker = %t, "RANDOM TRACKER: its masks are meaningless; the policy is the configured checkpoint");
            (Some(t.clone()), None)
        }
        (None, None) => (None, None),
    };
    let device = models::device(&config)?;
    let device_name = vca_ml_worker::device::describe(device);
    let with_tracker = args.role != Role::Policy;
    let with_policy = args.role != Role::Tracker;
    if with_tracker && args.masks_note.is_some() {
        anyhow::bail!(
            "--masks-note says where the masks come from with --role policy; this role tracks itself"
        );
    }

    // Load everything before joining the bus: a bad checkpoint fails fast and clearly.
    let tracker = if with_tracker {
        Some(models::load_tracker(
            &config,
            random_tracker.as_deref(),
            device,
        )?)
    } else {
        None
    };
    let policy = if with_policy {
        Some(models::load_policy(
            &config,
            random_policy.as_deref(),
            device,
        )?)
    } else {
        None
    };
    let info = HealthInfo {
        role: match args.role {
            Role::Tracker => WorkerRole::Tracker,
            Role::Policy => WorkerRole::Policy,
            Role::Both => WorkerRole::Both,
        },
        tracker_model_id: tracker
            .as_ref()
            .map(|t| t.model_id.clone())
            .unwrap_or_default(),
        policy_model_id: policy
            .as_ref()
            .map(|p| p.model_id.clone())
            .unwrap_or_default(),
        device: device_name.clone(),
        fallback: if args.random_weights.is_some() {
            "random-weights".into()
        } else if args.random_tracker.is_some() && with_tracker {
            "random-tracker".into()
        } else if let Some(note) = args.masks_note.as_ref() {
            note.clone()
        } else {
            String::new()
        },
    };
    tracing::info!(role = ?args.role, device = %device_name, tracker = %info.tracker_model_id,
        policy = %info.policy_model_id, "models ready");

    let bus = Arc::new(Bus::open_blocking(&bus_config)?);
    let keys = bus.keys().clone();
    let stats = Arc::new(ServiceStats::default());
    let stop = Arc::new(AtomicBool::new(false));
    let mut threads = Vec::new();

    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    let ring = Arc::new(FrameRing::new(8));
    let camera_rx = if let Some(t) = tracker {
        let camera = config.ml.tracker_camera.clone();
        let task = TrackerTask {
            tracker: t.tracker,
            ring: ring.clone(),
            camera: camera.clone(),
            prompts: bus.subscriber(topics::prompt(&keys).with_queue(Queue::Fifo(64)))?,
            masks: bus.publisher(topics::masks(&keys))?,
            stats: stats.clone(),
            autocast: t.autocast,
            fault: args.inject_fault,
        };
        stats.tracker_running.store(true, Ordering::Relaxed);
        let (stop2, vs) = (stop.clone(), t.var_store);
        threads.push(
            std::thread::Builder::new()
                .name("tracker".into())
                .spawn(move || {
                    let _weights = vs;
                    task.run(&stop2);
                })?,
        );
        Some(
            bus.camera_subscriber(&camera)
                .context("subscribing to the tracker camera")?,
        )
    } else {
        None
    };
    if let Some(p) = policy {
        let robot = robot_config(&args.config);
        let targets = match &robot {
            Some(r) => TargetSelector::for_robot(r),
            None => TargetSelector::new(config.targets, Vec::new(), config.policy_rate_hz),
        };
        tracing::info!(mode = targets.mode().name(), "target selection");
        let mut cameras = BTreeMap::new();
        for c in p.policy.cameras() {
            cameras.insert(c.name.clone(), bus.camera_subscriber(&c.name)?);
        }
        let task = PolicyTask {
            policy: p.policy,
            model_id: p.model_id,
            cameras,
            proprio: bus.subscriber(topics::proprio(&keys).with_queue(Queue::Latest(1)))?,
            masks: bus.subscriber(topics::masks(&keys).with_queue(Queue::Fifo(64)))?,
            prompts: bus.subscriber(topics::prompt(&keys).with_queue(Queue::Fifo(64)))?,
            commands: bus.subscriber(topics::command(&keys).with_queue(Queue::Fifo(64)))?,
            targets,
            chunks: bus.publisher(topics::chunk(&keys))?,
            rate_hz: config.policy_rate_hz,
            bounds: robot.as_ref().map(ActionBounds::from_config),
            stats: stats.clone(),
            fault: args.inject_fault,
        };
        stats.policy_running.store(true, Ordering::Relaxed);
        let stop2 = stop.clone();
        threads.push(
            std::thread::Builder::new()
                .name("policy".into())
                .spawn(move || task.run(&stop2))?,
        );
    }
    {
        let publisher = bus.publisher(topics::worker_health(&keys))?;
        let (stats, stop2) = (stats.clone(), stop.clone());
        threads.push(
            std::thread::Builder::new()
                .name("health".into())
                .spawn(move || {
                    health::run(&info, &stats, &publisher, &stop2);
                })?,
        );
    }

    let seconds = args.seconds;
    let (stats2, ring2) = (stats.clone(), ring.clone());
    let failed = rt.block_on(async move {
        let mut term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())?;
        let deadline = async {
            match seconds {
                Some(s) => tokio::time::sleep(Duration::from_secs_f64(s)).await,
                None => std::future::pending().await,
            }
        };
        // Frames of the tracker camera into the ring, as they come.
        let receive = async {
            let Some(sub) = camera_rx else {
                return std::future::pending().await;
            };
            loop {
                match sub.next().await {
                    Ok(r) => {
                        ServiceStats::add(&stats2.frames_received, 1);
                        match to_rgb(&r.msg) {
                            Ok(image) => ring2.push(Frame {
                                stamp_ns: r.msg.header().stamp.as_nanos(),
                                arrived: Instant::now(),
                                image,
                            }),
                            Err(e) => stats2.set_error(format!("frame: {e}")),
                        }
                    }
                    Err(e) => return anyhow::Result::<()>::Err(e.into()),
                }
            }
        };
        // Every model task stopped on a fatal error: nothing left to serve.
        let all_failed = async {
            let mut tick = tokio::time::interval(Duration::from_millis(100));
            loop {
                tick.tick().await;
                if !ServiceStats::is_set(&stats2.tracker_running)
                    && !ServiceStats::is_set(&stats2.policy_running)
                {
                    return;
                }
            }
        };
        let failed = tokio::select! {
            _ = tokio::signal::ctrl_c() => { tracing::info!("Ctrl-C"); false }
            _ = term.recv() => { tracing::info!("SIGTERM"); false }
            _ = deadline => false,
            r = receive => { r?; false }
            () = all_failed => true,
        };
        if failed {
            // Let the health thread report the error before going.
            tokio::time::sleep(2 * health::HEALTH_PERIOD).await;
        }
        anyhow::Ok(failed)
    })?;
    stop.store(true, Ordering::Relaxed);
    ring.close();
    for t in threads {
        t.join()
            .map_err(|_| anyhow::anyhow!("a worker thread panicked"))?;
    }
    tracing::info!(
        frames = ServiceStats::get(&stats.frames_received),
        dropped = ServiceStats::get(&stats.frames_dropped),
        chunks = ServiceStats::get(&stats.chunks_published),
        actions_clamped = ServiceStats::get(&stats.actions_clamped),
        "stopped"
    );
    if failed {
        tracing::error!(error = %stats.last_error(), "every model task failed: exiting");
        std::process::exit(EXIT_MODELS_FAILED);
    }
    Ok(())
}

/// The whole robot config, when the file is one (arms with joints and their limits, the
/// URDF): the policy's chunks are kept in its action ranges and queued targets end when the
/// arms rest at its home pose. Otherwise none, said once: rt-core still rejects a chunk with a
/// value outside its ranges, and queued targets move on only by the operator's SelectClass or
/// reset (no home pose to rest at).
fn robot_config(config: &std::path::Path) -> Option<RobotConfig> {
    match RobotConfig::load(config) {
        Ok(robot) => Some(robot),
        Err(e) => {
            tracing::warn!(error = %e, "not a complete robot config: chunks published as predicted, queued targets move on only by SelectClass or reset");
            None
        }
    }
}
