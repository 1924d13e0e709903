//! `vca`: brings VCA-rs up on one machine, and sends an operator's prompts.
//!
//! `vca demo` starts, as separate processes over zenoh, the simulated drives of both arms
//! (`vca-sim-drives`, real CiA 402 over the UDP CAN bus), the controller (`vca-rt`), and the
//! source of masks and chunks: by default the simulated tabletop (`vca-sim-scene`: cameras,
//! ground-truth masks of the clicked instance, and the scripted expert, labelled as such); with
//! `--policy ml` the ml-worker (`vca-ml`: the tracker's masks and a trained policy's chunks,
//! `--policy-checkpoint`, `--tracker-checkpoint` or `--random-tracker`) beside the tabletop's
//! cameras (`vca-sim-scene --scene-only`); or with `--policy scripted-motion` the older scripted
//! chunk source (a smooth bimanual motion, a
//! one-second chunk every `--gap-ms`, so rt-core executes through real inference gaps). It
//! starts the operator console (`vca-console`, next to this binary) and prints its URL, plays a
//! present operator (Enable, heartbeats every 200 ms) unless `--operator-from-console` leaves that
//! to an open console page, prints what runs, rt-core's state once a second and `name value unit`
//! figures at the end; a child that exits is reported and ends the demo. `vca prompt` and
//! `vca reset` publish a Prompt as the console would. `vca eval` runs the experiment harness
//! on the lock-step simulation and `vca pipeline` the learning pipeline ([`eval`]).

mod eval;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand};
use vca_bus::{Bus, BusConfig, topics};
use vca_protocol::msg::*;

mod collect;
mod episode;
mod process;
mod sim_masters;

use process::{Process, sibling};

#[derive(Debug, Parser)]
#[command(version, about = "Bring VCA-rs up on one machine")]
struct Cli {
    #[command(subcommand)]
    command: Cmd,
}

#[derive(Debug, Subcommand)]
enum Cmd {
    /// Simulated drives + rt-core + the simulated tabletop and scripted expert (or the
    /// ml-worker with a trained policy: --policy ml), over the real protocols.
    Demo {
        /// Robot config of the simulated robot (its buses must be `udp:` interfaces).
        #[arg(long, default_value = "config/sim.toml")]
        config: PathBuf,
        /// Seconds to run; 0 runs until Ctrl-C.
        #[arg(long, default_value_t = 0.0)]
        duration_s: f64,
        /// What produces the masks and chunks: `expert` (vca-sim-scene: cameras, ground-truth
        /// masks and the scripted expert), `ml` (the ml-worker `vca-ml`: the tracker and a
        /// trained policy, see --policy-checkpoint) or `scripted-motion` (a fixed motion, no
        /// scene).
        #[arg(long, value_enum, default_value_t = PolicyArg::Expert)]
        policy: PolicyArg,
        /// With `--policy ml`: the worker's models.
        #[command(flatten)]
        ml: MlArgs,
        /// With `--policy scripted-motion`: milliseconds between chunks (the inference gap).
        #[arg(long, default_value_t = 400)]
        gap_ms: u64,
        /// Task on the table (passed to vca-sim-scene): block-sorting or ring-placement.
        #[arg(long, default_value = "block-sorting")]
        task: String,
        /// Visual-shift variant (passed to vca-sim-scene), e.g. basic, black-block, dark-plaid.
        #[arg(long, default_value = "basic")]
        variant: String,
        /// Seed of the scene's random placement.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Camera frames per second of vca-sim-scene.
        #[arg(long, default_value_t = 30.0)]
        fps: f64,
        /// Render the cameras at WIDTHxHEIGHT instead of the config's sizes (e.g. 64x48: a
        /// policy trained on the lock-step simulation's 64x48 frames then gets frames rendered
        /// as it was trained on, not resized ones); clicks are in these pixels.
        #[arg(long, value_name = "WxH", value_parser = vca_sim_scene::render::parse_size)]
        resolution: Option<(u32, u32)>,
        /// A scripted operator: once rt-core is up, click head-camera pixel X,Y for class 0;
        /// given again, the next click is class 1, and so on (several need `[policy] targets =
        /// "queue"` in the config: the clicks are then worked in click order).
        #[arg(long, value_parser = parse_xy)]
        click: Vec<(f32, f32)>,
        /// A scripted operator that clicks the object a trial of `vca eval` on this seed would
        /// target (the harness's choice), at its head-camera pixel in the scene `--seed` builds
        /// (at `--resolution` if given): the real processes on the eval's scenes and targets.
        #[arg(long, conflicts_with = "click")]
        click_target: bool,
        /// End the demo once an object has been released at its goal, or as many as there are
        /// `--click`s (for scripted sessions).
        #[arg(long)]
        exit_after_place: bool,
        /// The operator console binary; by default `vca-console` next to this binary when it
        /// was built (scripts/demo builds it). Its URL is printed: open it in a browser.
        #[arg(long)]
        console: Option<PathBuf>,
        /// Start no console (headless runs: prompts come from `vca prompt` / `--click`).
        #[arg(long, conflicts_with = "console")]
        no_console: bool,
        /// Where the console serves its page (port 0: any free port; the URL printed says which).
        #[arg(long, default_value = "127.0.0.1:8080")]
        console_bind: String,
        /// Leave the operator's presence to the console: Enable and the heartbeats come from an
        /// open console page, and rt-core holds when it closes (the real set-up). Without it the
        /// demo plays a present operator itself, so `vca prompt` works with no page open.
        #[arg(long)]
        operator_from_console: bool,
        /// Ask for SCHED_FIFO and mlockall for the servo thread (needs the permissions).
        #[arg(long)]
        realtime: bool,
    },
    /// The experiment harness: N trials per condition on the lock-step simulated clock, a
    /// random scene per trial, a target clicked through the operator's Prompt path, judged
    /// into the paper's categories (success, bad grasp, handover failure, wrong target,
    /// misplacement); a paper-style table, --json and --csv. The scripted expert runs here;
    /// `--policy vca|act --checkpoint DIR` runs the sibling vca-ml-eval (libtorch) with the
    /// same arguments. Masks: the simulator's ground truth of the clicked instance.
    Eval(vca_sim_scene::eval::cli::EvalCommand),
    /// The learning pipeline in simulation (collect expert episodes as MCAP, train VCA and
    /// vanilla ACT, evaluate both): runs `vca-ml-eval pipeline` with these arguments (see
    /// `vca-ml-eval pipeline --help`).
    Pipeline {
        /// Arguments of `vca-ml-eval pipeline`.
        #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
        args: Vec<String>,
    },
    /// Publish a click for a class, as the console does: the object under head-camera pixel
    /// X,Y becomes the class's target.
    Prompt {
        /// Robot config (names the robot and the zenoh endpoints).
        #[arg(long, default_value = "config/sim.toml")]
        config: PathBuf,
        /// Class id, 0..15.
        #[arg(long, default_value_t = 0)]
        class: u8,
        /// Pixel X,Y of the head camera's frame (origin top-left).
        #[arg(long, value_parser = parse_xy)]
        xy: (f32, f32),
    },
    /// Publish a reset for a class: forget its target (the expert returns home).
    Reset {
        /// Robot config.
        #[arg(long, default_value = "config/sim.toml")]
        config: PathBuf,
        /// Class id, 0..15.
        #[arg(long, default_value_t = 0)]
        class: u8,
    },
    /// Record demonstrations by teleoperation: drives, rt-core following the master arms,
    /// cameras, the tracker as mask server and the recorder (docs/data.md).
    Collect(collect::CollectArgs),
    /// Start, stop or discard the recorder's episode (as the console's buttons do).
    Episode(episode::EpisodeArgs),
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum PolicyArg {
    /// The simulated tabletop's scripted expert with ground-truth masks.
    Expert,
    /// The ml-worker (`vca-ml`, libtorch): tracker masks and a trained policy's chunks; the
    /// simulated tabletop publishes its cameras only.
    Ml,
    /// The fixed scripted motion (no scene, no masks).
    ScriptedMotion,
}

fn parse_xy(s: &str) -> Result<(f32, f32), String> {
    let (x, y) = s.split_once(',').ok_or("expected X,Y")?;
    let x: f32 = x.trim().parse().map_err(|_| "bad X")?;
    let y: f32 = y.trim().parse().map_err(|_| "bad Y")?;
    if !(x.is_finite() && y.is_finite() && x >= 0.0 && y >= 0.0) {
        return Err("X and Y must be finite and >= 0".into());
    }
    Ok((x, y))
}

/// The ml-worker's models in `vca demo --policy ml` (each passed to `vca-ml`; unset ones come
/// from the config's `[ml]` section).
#[derive(Debug, Clone, Default, clap::Args)]
struct MlArgs {
    /// With `--policy ml`: the policy checkpoint directory (e.g. `vca pipeline`'s `OUT/vca`;
    /// its cameras, proprio and actions must be the simulated robot's).
    #[arg(long, value_name = "DIR")]
    policy_checkpoint: Option<PathBuf>,
    /// With `--policy ml`: the tracker weights (`model.safetensors`).
    #[arg(long, value_name = "FILE", conflicts_with = "random_tracker")]
    tracker_checkpoint: Option<PathBuf>,
    /// With `--policy ml`: the tracker architecture (e.g. `efficienttam_ti_512x512`).
    #[arg(long, value_name = "NAME")]
    tracker_config: Option<String>,
    /// With `--policy ml`: a random-weight tracker of this architecture (e.g. `tiny`) where no
    /// tracker weights are at hand; its masks are meaningless, and the demo says so.
    #[arg(long, value_name = "NAME")]
    random_tracker: Option<String>,
    /// With `--policy ml`: where the policy's masks come from: `tracker` (vca-ml's own
    /// tracker, from the click) or `ground-truth` (the simulator's masks of the clicked
    /// instance, published by vca-sim-scene; vca-ml runs the policy alone, and the demo and
    /// the console say so).
    #[arg(long, value_enum, default_value_t = MaskSource::Tracker,
        conflicts_with_all = ["tracker_checkpoint", "tracker_config", "random_tracker"])]
    masks: MaskSource,
}

/// Where `vca demo --policy ml` takes its masks from.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, clap::ValueEnum)]
enum MaskSource {
    /// vca-ml's tracker.
    #[default]
    Tracker,
    /// The simulator's ground truth (vca-sim-scene --masks-only; vca-ml --role policy).
    GroundTruth,
}

/// What a policy-only worker reports as its masks' source (WorkerHealth `fallback`).
const GROUND_TRUTH_NOTE: &str = "masks: simulator ground truth";

fn sim_drives(hub: &str, bus: &str) -> Result<Process> {
    let mut cmd = Command::new(sibling("vca-sim-drives")?);
    cmd.args(["--listen", hub, "--nodes", "1-7", "--bus", bus]);
    let (p, _) = process::start_ready("vca-sim-drives", cmd, Duration::from_secs(60))
        .with_context(|| format!("the drives of bus {bus}"))?;
    Ok(p)
}

#[derive(Debug, serde::Deserialize)]
struct Buses {
    #[serde(default)]
    can_bus: Vec<BusEntry>,
}

#[derive(Debug, serde::Deserialize)]
struct BusEntry {
    name: String,
    interface: String,
}

/// (name, hub address) of every bus in the config; all must be `udp:` buses.
fn udp_buses(config: &Path) -> Result<Vec<(String, String)>> {
    let text =
        std::fs::read_to_string(config).with_context(|| format!("reading {}", config.display()))?;
    let buses: Buses =
        toml::from_str(&text).with_context(|| format!("parsing {}", config.display()))?;
    if buses.can_bus.is_empty() {
        bail!("{}: no [[can_bus]]", config.display());
    }
    buses
        .can_bus
        .into_iter()
        .map(|b| match b.interface.strip_prefix("udp:") {
            Some(addr) => Ok((b.name, addr.to_owned())),
            None => bail!(
                "{}: bus {} has interface {:?}; the demo simulates every bus, so each must be udp:HOST:PORT",
                config.display(),
                b.name,
                b.interface
            ),
        })
        .collect()
}

/// The scripted motion: every joint swings about the position it had when the chunk was made,
/// shoulders and elbows by up to 0.5 rad, the grippers open and close; `t` in seconds since
/// start.
fn motion(base: &[f64], t: f64, out: &mut Vec<f32>) {
    for (i, b) in base.iter().enumerate() {
        let joint = i % 7;
        let v = match joint {
            // From the opening it had, up to 0.8 more and back (within [0, 1]).
            6 => (b + 0.4 * (1.0 - (0.8 * t).cos())).clamp(0.0, 1.0),
            // Zero offset at t = 0, so the first chunk starts where the arm is.
            0..=2 => {
                let phase = joint as f64;
                b + 0.25 * ((0.6 * t + phase).sin() - phase.sin())
            }
            _ => *b,
        };
        out.push(v as f32);
    }
}

/// What `vca demo` was asked to do.
#[derive(Debug)]
struct DemoArgs {
    config: PathBuf,
    duration: Option<Duration>,
    policy: PolicyArg,
    ml: MlArgs,
    gap: Duration,
    task: String,
    variant: String,
    seed: u64,
    fps: f64,
    resolution: Option<(u32, u32)>,
    clicks: Vec<Click>,
    exit_after_place: bool,
    console: Option<PathBuf>,
    console_bind: String,
    operator_from_console: bool,
    realtime: bool,
}

/// Starts `vca-sim-scene` and waits for its `ready`; its later stdout lines come through the
/// returned channel.
fn sim_scene(a: &DemoArgs) -> Result<(Process, std::sync::mpsc::Receiver<String>)> {
    let mut cmd = Command::new(sibling("vca-sim-scene")?);
    if a.policy == PolicyArg::Ml {
        cmd.arg(match a.ml.masks {
            MaskSource::Tracker => "--scene-only",
            MaskSource::GroundTruth => "--masks-only",
        });
    }
    cmd.arg("--config")
        .arg(&a.config)
        .args(["--task", &a.task, "--variant", &a.variant])
        .args(["--seed", &a.seed.to_string(), "--fps", &a.fps.to_string()]);
    if let Some((w, h)) = a.resolution {
        cmd.args(["--resolution", &format!("{w}x{h}")]);
    }
    process::start_ready("vca-sim-scene", cmd, Duration::from_secs(120))
}

/// Starts the console as a client of rt-core's endpoint (`connect`), serving at `bind`, and
/// returns the URL it prints.
fn console(
    path: &Path,
    config: &Path,
    connect: &[String],
    bind: &str,
) -> Result<(Process, Option<String>)> {
    let mut cmd = Command::new(path);
    cmd.arg("--config").arg(config).args(["--bind", bind]);
    for endpoint in connect {
        cmd.args(["--connect", endpoint]);
    }
    // Listen too, on an ephemeral loopback port, so the processes that join rt-core link to it
    // directly (zenoh's gossip): its prompts reach vca-sim-scene without going through rt-core.
    cmd.args(["--listen", "tcp/127.0.0.1:0"]);
    let started = process::start(
        "console",
        cmd,
        process::Output::Stdout,
        Duration::from_secs(30),
        |l| l.contains("http://"),
    )
    .with_context(|| format!("the console {}", path.display()))?;
    let url = started.ready.as_deref().and_then(|l| {
        let i = l.find("http://")?;
        Some(l[i..].split_whitespace().next().unwrap_or("").to_owned())
    });
    Ok((started.process, url))
}

/// Starts the ml-worker `vca-ml` (tracker and policy) as a peer of rt-core's endpoints.
fn ml_worker(a: &DemoArgs, rt_endpoints: &[String]) -> Result<Process> {
    let path = sibling("vca-ml").context(
        "--policy ml runs the ml-worker, which links libtorch: build it with \
         scripts/cargo-torch build --release -p vca-ml-worker --bin vca-ml",
    )?;
    let mut cmd = Command::new(path);
    cmd.arg("--config").arg(&a.config);
    match a.ml.masks {
        MaskSource::Tracker => cmd.args(["--role", "both"]),
        MaskSource::GroundTruth => {
            cmd.args(["--role", "policy", "--masks-note", GROUND_TRUTH_NOTE])
        }
    };
    for endpoint in rt_endpoints {
        cmd.args(["--connect", endpoint]);
    }
    cmd.args(["--listen", "tcp/127.0.0.1:0"]);
    if let Some(p) = &a.ml.policy_checkpoint {
        cmd.arg("--policy-checkpoint").arg(p);
    }
    if let Some(p) = &a.ml.tracker_checkpoint {
        cmd.arg("--tracker-checkpoint").arg(p);
    }
    if let Some(n) = &a.ml.tracker_config {
        cmd.args(["--tracker-config", n]);
    }
    if let Some(n) = &a.ml.random_tracker {
        cmd.args(["--random-tracker", n]);
    }
    Ok(Process {
        name: "vca-ml",
        child: process::spawn_tied(&mut cmd).context("starting vca-ml")?,
    })
}

async fn demo(a: DemoArgs) -> Result<()> {
    let config = a.config.as_path();
    // Where the scripted operator clicks, worked out before anything starts: a target that
    // cannot be clicked is an error now, not after the processes came up.
    let mut operator_clicks = Vec::new();
    for c in &a.clicks {
        operator_clicks.push(match c {
            Click::At(x, y) => (*x, *y, String::new()),
            Click::Target => {
                let (id, x, y) = eval_target(&a)?;
                (
                    x,
                    y,
                    format!(" (object {id}, the eval's target for seed {})", a.seed),
                )
            }
        });
    }
    if operator_clicks.len() > 1 {
        let robot = vca_robot::config::RobotConfig::load(config)?;
        if robot.policy.targets != vca_robot::targets::TargetMode::Queue {
            bail!(
                "--click given {} times, but {} has [policy] targets = \"{}\": each click would \
                 replace the one before; set targets = \"queue\" to work them in click order",
                operator_clicks.len(),
                config.display(),
                robot.policy.targets.name()
            );
        }
    }
    let buses = udp_buses(config)?;
    let mut processes = Vec::new();
    for (name, hub) in &buses {
        tracing::info!(bus = %name, %hub, "starting 7 simulated drives");
        processes.push(sim_drives(hub, name)?);
    }
    let mut rt = Command::new(sibling("vca-rt")?);
    rt.arg("--config").arg(config);
    if !a.realtime {
        rt.args(["--rt-priority", "0", "--no-mlock"]);
    }
    tracing::info!("starting vca-rt");
    processes.push(Process {
        name: "vca-rt",
        child: process::spawn_tied(&mut rt).context("starting vca-rt")?,
    });
    let expert = a.policy == PolicyArg::Expert;
    let ml = a.policy == PolicyArg::Ml;
    // The simulated tabletop runs with the expert and with the ml-worker (its cameras).
    let scene = expert || ml;
    let scripted = a.policy == PolicyArg::ScriptedMotion;
    let sim_lines = if scene {
        tracing::info!("starting vca-sim-scene");
        let (p, rx) = sim_scene(&a)?;
        processes.push(p);
        Some(rx)
    } else {
        None
    };
    if ml {
        tracing::info!("starting vca-ml");
        processes.push(ml_worker(&a, &BusConfig::load(config)?.zenoh.listen)?);
    }
    let mut console_url = None;
    if let Some(path) = &a.console {
        let rt_endpoints = BusConfig::load(config)?.zenoh.listen;
        let (p, url) = console(path, config, &rt_endpoints, &a.console_bind)?;
        processes.push(p);
        console_url = url;
    }

    // Join the session as a client of rt-core's listen endpoints.
    let mut bus_cfg = BusConfig::load(config)?;
    // Prompts go from here to vca-sim-scene directly, not through rt-core.
    bus_cfg.join_running();
    let bus = Bus::open(&bus_cfg).await?;
    let k = bus.keys().clone();
    let proprio = bus.subscriber(topics::proprio(&k))?;
    let status = bus.subscriber(topics::status(&k))?;
    let chunks = bus.publisher(topics::chunk(&k))?;
    let commands = bus.publisher(topics::command(&k))?;
    let health = bus.publisher(topics::worker_health(&k))?;
    let prompts = bus.publisher(topics::prompt(&k))?;
    // With --policy ml: the worker's health reports (they name its models).
    let worker_health = ml
        .then(|| bus.subscriber(topics::worker_health(&k)))
        .transpose()?;

    tokio::time::timeout(Duration::from_secs(30), proprio.next())
        .await
        .context("rt-core did not come up within 30 s (drives not started?)")??;
    // rt-core starts Disabled. Without a console, play its part: heartbeats (without them
    // rt-core holds) and Enable with every heartbeat until rt-core reports Idle (a command can
    // be lost while zenoh connects). The scripted motion also stands in for the ml-worker's
    // health reports (vca-sim-scene sends its own).
    let enabled = Arc::new(AtomicBool::new(false));
    let beats_enabled = enabled.clone();
    let play_console = !a.operator_from_console;
    let beats = tokio::spawn(async move {
        let mut seq = 0u64;
        loop {
            seq += 1;
            let beat = OperatorCommand {
                header: Header::new(Time::now(), "vca-demo"),
                seq,
                operator_id: "vca-demo".into(),
                command: if !beats_enabled.load(Ordering::Relaxed) {
                    CommandKind::Enable
                } else {
                    CommandKind::Heartbeat
                },
                ..OperatorCommand::default()
            };
            if play_console && let Err(e) = commands.put(&beat).await {
                tracing::warn!(%e, "operator heartbeat not sent");
            }
            if scripted {
                let report = WorkerHealth {
                    header: Header::new(Time::now(), "vca-demo"),
                    fallback: "scripted-demo".into(),
                    ..WorkerHealth::default()
                };
                if let Err(e) = health.put(&report).await {
                    tracing::warn!(%e, "worker health not sent");
                }
            }
            tokio::time::sleep(Duration::from_millis(200)).await;
        }
    });
    if let Some(url) = &console_url {
        println!("console: {url}");
    }
    if play_console {
        println!("operator: played by the demo (enabled, heartbeats every 200 ms)");
    } else {
        println!("operator: the console (open it and press Enable; rt-core holds without it)");
    }
    let homed = tokio::time::timeout(
        if play_console {
            Duration::from_secs(30)
        } else {
            Duration::from_secs(24 * 3600)
        },
        async {
            // Homed: past Homing into the states that run chunks. A policy that sends chunks
            // before any click (a learned one on empty masks does) can take rt-core from Idle
            // to Executing within one status period.
            loop {
                let s = status.next().await?.msg;
                if matches!(
                    s.state,
                    RtState::Idle | RtState::Executing | RtState::Starved
                ) {
                    return Ok::<_, vca_bus::BusError>(());
                }
            }
        },
    )
    .await;
    homed
        .context("rt-core was not enabled and homed within 30 s")?
        .context("RtStatus")?;
    enabled.store(true, Ordering::Relaxed);
    if let Some(worker_health) = &worker_health {
        // The worker's first health report names its models (loading them can take minutes).
        let report = tokio::time::timeout(Duration::from_secs(240), async {
            loop {
                let h = worker_health.next().await?.msg;
                if !h.policy_model_id.is_empty() {
                    return Ok::<_, vca_bus::BusError>(h);
                }
            }
        })
        .await
        .context("vca-ml sent no WorkerHealth with a policy within 240 s of the start")??;
        if report.fallback == GROUND_TRUTH_NOTE {
            println!(
                "masks: simulator ground truth (vca-sim-scene); policy: {} (vca-ml on {})",
                report.policy_model_id, report.device
            );
        } else {
            println!(
                "masks: tracker {}{}; policy: {} (vca-ml on {})",
                report.tracker_model_id,
                if report.fallback == "random-tracker" {
                    " (RANDOM WEIGHTS: its masks are meaningless)"
                } else {
                    ""
                },
                report.policy_model_id,
                report.device
            );
        }
    }
    println!(
        "running: drives x{} (vca-sim-drives), vca-rt{}{}",
        buses.len() * 7,
        if scene { ", vca-sim-scene" } else { "" },
        if ml { ", vca-ml" } else { "" }
    );
    if scene {
        if expert {
            println!("masks: simulator ground truth; policy: scripted expert");
        }
        println!(
            "prompt with: vca prompt --config {} --class 0 --xy X,Y   (head camera pixels); \
             vca reset --config {} --class 0",
            config.display(),
            config.display()
        );
    } else {
        println!("masks: none; policy: scripted motion (no scene)");
    }
    // The newest Proprio: at the home pose.
    while let Ok(Some(_)) = proprio.try_recv() {}
    let first = proprio.next().await?.msg;
    tracing::info!(axes = first.joint_positions.len(), "rt-core is up");
    if !operator_clicks.is_empty()
        && !prompts
            .wait_for_subscribers(Duration::from_secs(20))
            .await?
    {
        bail!("nobody subscribes to prompts within 20 s (vca-sim-scene not linked?)");
    }
    for (class, (x, y, what)) in operator_clicks.iter().enumerate() {
        let class = u8::try_from(class).context("more --click than classes")?;
        let p = click(class, *x, *y);
        prompts.put(&p).await?;
        println!("clicked class {class} at {x},{y}{what}");
    }
    let to_place = operator_clicks.len().max(1) as u64;
    let base = first.joint_positions.clone();
    let start = Instant::now();
    let mut next_chunk = Instant::now();
    let mut seq = 0u64;
    let mut newest = first;
    let mut last_status: Option<RtStatus> = None;
    let mut last_print = Instant::now();
    let mut max_error = 0.0f64;
    let mut placed = 0u64;
    let mut plan: Vec<(u64, Vec<f32>)> = Vec::new(); // (t_obs, actions) of the chunks sent
    let (len, policy_hz) = (50u32, 50.0);
    let mut interrupted = std::pin::pin!(tokio::signal::ctrl_c());
    let mut terminated = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())
        .context("installing the SIGTERM handler")?;
    loop {
        if a.duration.is_some_and(|d| start.elapsed() >= d) {
            break;
        }
        for p in processes.iter_mut() {
            if let Ok(Some(st)) = p.child.try_wait() {
                bail!("{} exited ({st}); stopping the demo", p.name);
            }
        }
        if let Some(rx) = &sim_lines {
            while let Ok(line) = rx.try_recv() {
                println!("sim: {line}");
                if line.contains("at_goal=true") {
                    placed += 1;
                }
            }
        }
        if a.exit_after_place && placed >= to_place {
            break;
        }
        while let Ok(Some(p)) = proprio.try_recv() {
            newest = p.msg;
        }
        while let Ok(Some(s)) = status.try_recv() {
            last_status = Some(s.msg);
        }
        if scripted {
            // Tracking error against what the newest covering chunk asked for this tick.
            if let Some((t0, actions)) = plan
                .iter()
                .rev()
                .find(|(t0, _)| newest.t_obs >= *t0 && newest.t_obs < *t0 + u64::from(len))
            {
                let row = (newest.t_obs - t0) as usize * base.len();
                for (i, q) in newest.joint_positions.iter().enumerate() {
                    max_error = max_error.max((q - f64::from(actions[row + i])).abs());
                }
            }
            if Instant::now() >= next_chunk {
                next_chunk += a.gap;
                seq += 1;
                let t_obs = newest.t_obs;
                let t = start.elapsed().as_secs_f64();
                let mut actions = Vec::with_capacity(len as usize * base.len());
                for i in 0..len {
                    let mut row = Vec::with_capacity(base.len());
                    motion(&base, t + f64::from(i) / policy_hz, &mut row);
                    actions.extend(row);
                }
                plan.push((t_obs, actions.clone()));
                if plan.len() > 8 {
                    plan.remove(0);
                }
                chunks
                    .put(&ActionChunk {
                        header: Header::new(Time::now(), "robot"),
                        seq,
                        t_obs,
                        policy_rate_hz: policy_hz as f32,
                        length: len,
                        dim: base.len() as u32,
                        action_space: ActionSpace::JointPositions,
                        actions,
                        model_id: "scripted-demo".into(),
                        inference_time_us: 0,
                        handover: false,
                    })
                    .await?;
            }
        }
        if let Some(s) = &last_status
            && s.state == RtState::EStop
            && scene
        {
            bail!(
                "rt-core latched EStop ({:?}: {}); stopping the demo",
                s.estop_source,
                s.estop_reason
            );
        }
        if last_print.elapsed() >= Duration::from_secs(1) {
            last_print = Instant::now();
            if let Some(s) = &last_status {
                println!(
                    "t={:5.1}s state={:?} chunks accepted={} latency={} ticks \
                     rejected={} starvations={} loop p99={:.0} us",
                    start.elapsed().as_secs_f64(),
                    s.state,
                    s.chunks_accepted,
                    s.chunk_latency_ticks,
                    s.rejected.total(),
                    s.starvation_events,
                    s.loop_stats.period_p99_us
                );
            }
        }
        tokio::select! {
            _ = tokio::time::sleep(Duration::from_millis(5)) => {}
            _ = &mut interrupted => {
                tracing::info!("interrupted; stopping the processes");
                break;
            }
            _ = terminated.recv() => {
                tracing::info!("SIGTERM; stopping the processes");
                break;
            }
        }
    }
    let s = last_status.context("no RtStatus received")?;
    println!("demo_duration {:.1} s", start.elapsed().as_secs_f64());
    if scripted {
        println!("demo_chunks_sent {seq} count");
    }
    println!("demo_chunks_accepted {} count", s.chunks_accepted);
    println!("demo_chunks_rejected {} count", s.rejected.total());
    if s.rejected.total() > 0 {
        let reasons: Vec<String> = s
            .rejected
            .by_reason()
            .iter()
            .map(|(name, n)| format!("{name} {n}"))
            .collect();
        println!("rejected chunks by reason: {}", reasons.join(", "));
    }
    println!("demo_chunk_latency {} ticks", s.chunk_latency_ticks);
    println!("demo_starvation_events {} count", s.starvation_events);
    if scripted {
        println!("demo_max_tracking_error {max_error:.4} rad");
    } else {
        println!("demo_objects_placed_at_goal {placed} count");
    }
    println!("demo_servo_period_p50 {:.0} us", s.loop_stats.period_p50_us);
    println!("demo_servo_period_p99 {:.0} us", s.loop_stats.period_p99_us);
    println!("demo_servo_overruns {} count", s.loop_stats.overruns);
    beats.abort();
    bus.close().await?;
    drop(processes);
    if s.chunks_accepted == 0 {
        bail!("rt-core accepted no chunk");
    }
    if a.exit_after_place && placed < to_place {
        bail!("{placed} of {to_place} objects reached their goals");
    }
    Ok(())
}

/// The scripted operator's click in `vca demo`.
#[derive(Debug, Clone, Copy)]
enum Click {
    /// Head-camera pixel (x, y).
    At(f32, f32),
    /// The object a `vca eval` trial of the demo's seed targets.
    Target,
}

/// The object a `vca eval` trial of the demo's task, variant and seed targets
/// (`task::choose_target`) and its head-camera pixel in the scene `vca-sim-scene` builds for
/// them, at the home pose and the demo's resolution: (id, x, y).
fn eval_target(a: &DemoArgs) -> Result<(u16, f32, f32)> {
    use vca_sim_scene::task::{self, TaskKind, TaskSpec, Variant};
    let spec = TaskSpec {
        kind: TaskKind::parse(&a.task)
            .with_context(|| format!("--task {}: no such task", a.task))?,
        variant: Variant::parse(&a.variant)
            .with_context(|| format!("--variant {}: no such variant", a.variant))?,
        seed: a.seed,
    };
    let robot = vca_robot::config::RobotConfig::load(&a.config)?;
    let mut scene = vca_sim_scene::scene::Scene::from_config(&robot)?;
    task::populate(&mut scene, &spec);
    let target = task::choose_target(&scene, a.seed);
    let mut renderer = vca_sim_scene::service::Renderer::new(&scene, a.resolution);
    let head = renderer.head();
    let (x, y) = renderer
        .render(&mut scene, head)
        .click_point(target)
        .with_context(|| {
            format!(
                "--click-target: object {target}, the eval's target for seed {}, is not visible \
                 in the head camera at this resolution",
                a.seed
            )
        })?;
    Ok((target, x, y))
}

/// A click prompt for `class` at head-camera pixel (x, y).
fn click(class: u8, x: f32, y: f32) -> Prompt {
    Prompt {
        header: Header::new(Time::now(), "head"),
        seq: Time::now().sec as u64 * 1000 + u64::from(Time::now().nanosec / 1_000_000),
        class_id: class,
        kind: PromptKind::Points,
        points: vec![PromptPoint {
            x,
            y,
            positive: true,
        }],
        box_xyxy: [0.0; 4],
    }
}

/// `vca prompt` / `vca reset`: publishes `prompt` once a subscriber (the worker or the
/// simulator) is there.
async fn send_prompt(config: &Path, prompt: Prompt) -> Result<()> {
    if prompt.class_id >= MAX_CLASSES {
        bail!("class must be 0..{}", MAX_CLASSES - 1);
    }
    let mut bus_cfg = BusConfig::load(config)?;
    // Prompts go from here to vca-sim-scene directly, not through rt-core.
    bus_cfg.join_running();
    let bus = Bus::open(&bus_cfg).await?;
    let k = bus.keys().clone();
    let prompts = bus.publisher(topics::prompt(&k))?;
    if !prompts.wait_for_subscribers(Duration::from_secs(5)).await? {
        bail!("nobody subscribes to prompts (is `vca demo` running with this config?)");
    }
    prompts.put(&prompt).await?;
    // Let zenoh deliver before the session closes.
    tokio::time::sleep(Duration::from_millis(300)).await;
    bus.close().await?;
    println!("sent {:?} for class {}", prompt.kind, prompt.class_id);
    Ok(())
}

#[tokio::main]
async fn main() -> Result<()> {
    vca_bus::logging::init();
    match Cli::parse().command {
        Cmd::Eval(cmd) => {
            let raw: Vec<String> = std::env::args().skip(2).collect();
            tokio::task::block_in_place(|| eval::run(&cmd, &raw))
        }
        Cmd::Pipeline { args } => {
            tokio::task::block_in_place(|| eval::sibling_ml_eval("pipeline", &args))
        }
        Cmd::Demo {
            config,
            duration_s,
            policy,
            ml,
            gap_ms,
            task,
            variant,
            seed,
            fps,
            resolution,
            click,
            click_target,
            exit_after_place,
            console,
            no_console,
            console_bind,
            operator_from_console,
            realtime,
        } => {
            let console = match (console, no_console) {
                (Some(path), _) => Some(path),
                (None, true) => None,
                (None, false) => sibling("vca-console").ok(),
            };
            if operator_from_console && console.is_none() {
                bail!("--operator-from-console needs a console (vca-console was not found)");
            }
            demo(DemoArgs {
                config,
                duration: (duration_s > 0.0).then(|| Duration::from_secs_f64(duration_s)),
                policy,
                ml,
                gap: Duration::from_millis(gap_ms),
                task,
                variant,
                seed,
                fps,
                resolution,
                clicks: if click_target {
                    vec![Click::Target]
                } else {
                    click.into_iter().map(|(x, y)| Click::At(x, y)).collect()
                },
                exit_after_place,
                console,
                console_bind,
                operator_from_console,
                realtime,
            })
            .await
        }
        Cmd::Collect(args) => collect::run(args).await,
        Cmd::Episode(args) => episode::run(args).await,
        Cmd::Prompt { config, class, xy } => send_prompt(&config, click(class, xy.0, xy.1)).await,
        Cmd::Reset { config, class } => {
            send_prompt(
                &config,
                Prompt {
                    header: Header::new(Time::now(), "head"),
                    seq: Time::now().sec as u64 * 1000,
                    class_id: class,
                    kind: PromptKind::Reset,
                    ..Prompt::default()
                },
            )
            .await
        }
    }
}
