//! `vca-sim-scene`: the simulated tabletop on the bus, in place of the cameras and the
//! ml-worker when no trained checkpoint is given.
//!
//! Follows the real arms (rt-core's Proprio: the joint positions it measured from the simulated
//! drives over CAN), renders the head and wrist cameras (Images, rgb8, at `--fps`), publishes
//! the ground-truth Masks of the prompted classes, and runs the scripted expert: ActionChunks
//! for rt-core and WorkerHealth reports that say plainly what runs ("masks: simulator ground
//! truth; policy: scripted expert"). Prompts come from the console or `vca prompt` / `vca
//! reset`. Prints `ready` on stdout once it is on the bus. With `--scene-only` it publishes the
//! cameras alone (the ml-worker's tracker and trained policy take the rest) and still follows
//! the arms, grasps and prints the scene's events; with `--masks-only` it publishes the cameras
//! and the ground-truth masks, and a learned policy (`vca-ml --role policy`) takes the chunks.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::Duration;

use anyhow::{Context, Result, bail};
use clap::{Parser, ValueEnum};
use vca_bus::{Bus, BusConfig, topics};
use vca_protocol::msg::Time;
use vca_robot::config::RobotConfig;
use vca_sim_scene::scene::Scene;
use vca_sim_scene::service::{PromptOutcome, Renderer, ServiceConfig, SimService};
use vca_sim_scene::task::{TaskKind, TaskSpec, Variant};

#[derive(Debug, Clone, Copy, ValueEnum)]
enum Task {
    /// 4 orange + 4 blue blocks, two bins; both arms, with handovers.
    BlockSorting,
    /// 7 rings of different sizes and a rod; one arm.
    RingPlacement,
}

#[derive(Debug, Clone, Copy, ValueEnum)]
enum VariantArg {
    Basic,
    BlackBlock,
    SquareRings,
    OrangeRings,
    LightChecker,
    DarkPlaid,
}

#[derive(Debug, Parser)]
#[command(
    version,
    about = "The simulated tabletop on the bus: cameras, ground-truth masks and the scripted expert",
    long_about = "Follows rt-core's measured joint positions (Proprio), renders the config's \
cameras on the CPU, publishes the ground-truth masks of prompted classes (the instance under the \
clicked head-camera pixel) and the scripted expert's action chunks and worker health. Not a \
learned policy: everything it publishes is labelled scripted-expert / simulator-ground-truth."
)]
struct Cli {
    /// Robot config (the same file rt-core reads; its zenoh listen endpoints are joined).
    #[arg(long, default_value = "config/sim.toml")]
    config: PathBuf,
    /// Task on the table.
    #[arg(long, value_enum, default_value_t = Task::BlockSorting)]
    task: Task,
    /// Visual-shift variant of the paper.
    #[arg(long, value_enum, default_value_t = VariantArg::Basic)]
    variant: VariantArg,
    /// Seed of the random placement.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Camera frames per second (every camera), 0 for none.
    #[arg(long, default_value_t = 30.0)]
    fps: f64,
    /// Rendered size WIDTHxHEIGHT (e.g. 320x240); default: each camera's configured size.
    #[arg(long, value_parser = vca_sim_scene::render::parse_size)]
    resolution: Option<(u32, u32)>,
    /// Render and publish only these cameras (comma-separated names); masks need `head`.
    #[arg(long, value_delimiter = ',')]
    cameras: Vec<String>,
    /// Policy ticks between the expert's chunks.
    #[arg(long, default_value_t = 5)]
    chunk_every: u64,
    /// The scene and its cameras only: no ground-truth masks, no expert chunks, no worker
    /// health (the ml-worker's tracker and policy provide them; `vca demo --policy ml`).
    #[arg(long)]
    scene_only: bool,
    /// The scene, its cameras and the ground-truth masks of prompted classes, but no expert
    /// chunks and no worker health: a learned policy (`vca-ml --role policy`) acts on the
    /// simulator's masks (`vca demo --policy ml --masks ground-truth`).
    #[arg(long, conflicts_with = "scene_only")]
    masks_only: bool,
}

#[tokio::main]
async fn main() -> Result<()> {
    vca_bus::logging::init();
    let cli = Cli::parse();
    let config = RobotConfig::load(&cli.config)?;
    let scene = Scene::from_config(&config)?;
    let spec = TaskSpec {
        kind: match cli.task {
            Task::BlockSorting => TaskKind::BlockSorting,
            Task::RingPlacement => TaskKind::RingPlacement,
        },
        variant: match cli.variant {
            VariantArg::Basic => Variant::Basic,
            VariantArg::BlackBlock => Variant::BlackBlock,
            VariantArg::SquareRings => Variant::SquareRings,
            VariantArg::OrangeRings => Variant::OrangeRings,
            VariantArg::LightChecker => Variant::LightChecker,
            VariantArg::DarkPlaid => Variant::DarkPlaid,
        },
        seed: cli.seed,
    };
    if !Variant::for_task(spec.kind).contains(&spec.variant) {
        bail!(
            "variant {:?} does not apply to {:?}",
            spec.variant,
            spec.kind
        );
    }
    let mut service = SimService::new(
        scene,
        &spec,
        ServiceConfig {
            chunk_every: cli.chunk_every.max(1),
            resolution: cli.resolution,
            targets: config.policy.targets,
        },
    );
    let names = service.camera_names();
    let selected: Vec<usize> = (0..names.len())
        .filter(|&i| cli.cameras.is_empty() || cli.cameras.contains(&names[i]))
        .collect();

    let mut bus_cfg = BusConfig::load(&cli.config)?;
    // Prompts go from the console to here directly, not through rt-core.
    bus_cfg.join_running();
    let bus = Bus::open(&bus_cfg).await?;
    let k = bus.keys().clone();
    let proprio = bus.subscriber(topics::proprio(&k))?;
    let prompts = bus.subscriber(topics::prompt(&k))?;
    let chunks = bus.publisher(topics::chunk(&k))?;
    let masks = bus.publisher(topics::masks(&k))?;
    let health = bus.publisher(topics::worker_health(&k))?;
    let mut images = Vec::new();
    for &c in &selected {
        images.push((
            c,
            bus.publisher(topics::camera_raw(&k, &names[c]).context("camera name")?)?,
        ));
    }
    // Rendering runs on its own thread from snapshots of the scene, so a slow frame never
    // delays a chunk; a snapshot that arrives while it is busy is dropped (newest frame wins).
    let (snapshots, rendered) = {
        let (tx, rx) = std::sync::mpsc::sync_channel::<(Scene, BTreeMap<u8, u16>, Time)>(1);
        let mut renderer = Renderer::new(&service.scene, cli.resolution);
        let head_published = selected.contains(&renderer.head());
        let (done_tx, done_rx) = std::sync::mpsc::channel::<u64>();
        let scene_only = cli.scene_only;
        std::thread::Builder::new()
            .name("render".into())
            .spawn(move || {
                while let Ok((mut scene, classes, stamp)) = rx.recv() {
                    for (c, publisher) in &images {
                        let image = renderer.image(&mut scene, *c, stamp);
                        if let Err(e) = publisher.put_blocking(&image) {
                            tracing::warn!(%e, "image not published");
                        }
                    }
                    if scene_only {
                        let _ = done_tx.send(images.len() as u64);
                        continue;
                    }
                    if !head_published {
                        renderer.render(&mut scene, renderer.head());
                    }
                    if let Err(e) = masks.put_blocking(&renderer.masks(&scene, &classes, stamp)) {
                        tracing::warn!(%e, "masks not published");
                    }
                    let _ = done_tx.send(images.len() as u64);
                }
            })?;
        (tx, done_rx)
    };
    tracing::info!(
        task = ?spec.kind,
        variant = ?spec.variant,
        seed = spec.seed,
        cameras = ?selected.iter().map(|&c| names[c].as_str()).collect::<Vec<_>>(),
        "{}",
        if cli.scene_only {
            "scene and cameras only: masks and chunks come from the ml-worker"
        } else if cli.masks_only {
            "masks: simulator ground truth; chunks come from the ml-worker's policy"
        } else {
            "masks: simulator ground truth; policy: scripted expert"
        }
    );
    let publish_expert = !cli.scene_only && !cli.masks_only;
    println!("ready");

    let frame_period = if cli.fps > 0.0 {
        Duration::from_secs_f64(1.0 / cli.fps)
    } else {
        Duration::from_secs(3600)
    };
    let mut frames = tokio::time::interval(frame_period);
    frames.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let mut reports = tokio::time::interval(Duration::from_millis(200));
    loop {
        tokio::select! {
            r = proprio.next() => {
                let mut p = r?.msg;
                while let Ok(Some(newer)) = proprio.try_recv() {
                    p = newer.msg;
                }
                match service.on_proprio(&p) {
                    Ok(Some(chunk)) if publish_expert => chunks.put(&chunk).await?,
                    Ok(Some(_)) => {}
                    Ok(None) => {}
                    Err(e) => tracing::warn!(%e, "Proprio does not fit the scene"),
                }
                let scene_lines = service.take_events().into_iter().map(|(_, line)| line);
                for line in scene_lines.chain(service.take_queue_events()) {
                    // On stdout for the launcher (and tests): one event per line.
                    println!("event {line}");
                    tracing::info!("{line}");
                }
            }
            r = prompts.next() => {
                let p = r?.msg;
                let (outcome, chunk) = service.on_prompt(&p);
                match &outcome {
                    PromptOutcome::Ignored(why) => tracing::warn!(class = p.class_id, %why, "prompt ignored"),
                    PromptOutcome::Target { class, instance } => {
                        println!("event prompt class={class} object={instance}");
                    }
                    PromptOutcome::Queued { class, instance, ahead } => {
                        println!("event queued class={class} object={instance} ahead={ahead}");
                    }
                    PromptOutcome::Reset(class) => println!("event reset class={class}"),
                }
                for line in service.take_queue_events() {
                    println!("event {line}");
                    tracing::info!("{line}");
                }
                if let Some(chunk) = chunk.filter(|_| publish_expert) {
                    chunks.put(&chunk).await?;
                }
            }
            _ = frames.tick(), if cli.fps > 0.0 => {
                let snapshot = (service.scene.clone(), service.classes().clone(), Time::now());
                if let Err(std::sync::mpsc::TrySendError::Disconnected(_)) = snapshots.try_send(snapshot) {
                    bail!("the render thread stopped");
                }
            }
            _ = reports.tick() => {
                while let Ok(n) = rendered.try_recv() {
                    service.count_frames(n);
                }
                if publish_expert {
                    health.put(&service.health()).await?;
                }
            }
            _ = tokio::signal::ctrl_c() => break,
        }
    }
    tracing::info!("stopping");
    bus.close().await?;
    Ok(())
}
