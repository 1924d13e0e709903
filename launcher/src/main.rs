//! `vca`: brings VCA-rs up on one machine.
//!
//! `vca demo` starts the simulated drives of both arms (`vca-sim-drives`, real CiA 402 over the
//! UDP CAN bus) and the controller (`vca-rt`) as separate processes, joins their zenoh session,
//! plays the operator's console (heartbeats every 200 ms, and the Enable rt-core starts waiting
//! for: it homes on the first one) and the ml-worker's part (health reports every 200 ms, and a
//! scripted chunk source: every `--gap-ms` it takes the newest
//! Proprio and publishes a one-second chunk of a smooth bimanual motion computed from it, so
//! rt-core executes through real inference gaps. It prints what rt-core reports once a second
//! and `name value unit` figures at the end. The tracker, the learned policy, the tabletop scene
//! and the console join this command as they land.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand};
use vca_bus::{Bus, BusConfig, topics};
use vca_protocol::msg::*;

#[derive(Debug, Parser)]
#[command(version, about = "Bring VCA-rs up on one machine")]
struct Cli {
    #[command(subcommand)]
    command: Cmd,
}

#[derive(Debug, Subcommand)]
enum Cmd {
    /// Simulated drives + rt-core + a scripted chunk source, all over the real protocols.
    Demo {
        /// Robot config of the simulated robot (its buses must be `udp:` interfaces).
        #[arg(long, default_value = "config/sim.toml")]
        config: PathBuf,
        /// Seconds to run.
        #[arg(long, default_value_t = 20.0)]
        duration_s: f64,
        /// Milliseconds between chunks (the simulated inference gap).
        #[arg(long, default_value_t = 400)]
        gap_ms: u64,
        /// Ask for SCHED_FIFO and mlockall for the servo thread (needs the permissions).
        #[arg(long)]
        realtime: bool,
    },
}

/// A child process killed when the demo ends, however it ends.
struct Process {
    name: &'static str,
    child: Child,
}

impl Drop for Process {
    fn drop(&mut self) {
        // SIGTERM first so the process can shut down cleanly, then make sure.
        let _ = Command::new("kill")
            .arg(self.child.id().to_string())
            .status();
        let deadline = Instant::now() + Duration::from_secs(3);
        while Instant::now() < deadline {
            if let Ok(Some(_)) = self.child.try_wait() {
                return;
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        tracing::warn!(process = self.name, "did not stop; killing it");
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// A sibling binary of this one (same target folder).
fn sibling(name: &str) -> Result<PathBuf> {
    let exe = std::env::current_exe()?;
    let path = exe.with_file_name(name);
    if !path.exists() {
        bail!(
            "{} is missing next to {}: build it first (scripts/demo does)",
            name,
            exe.display()
        );
    }
    Ok(path)
}

fn sim_drives(hub: &str, bus: &str) -> Result<Process> {
    let mut child = Command::new(sibling("vca-sim-drives")?)
        .args(["--listen", hub, "--nodes", "1-7", "--bus", bus])
        .stdout(Stdio::piped())
        .spawn()
        .context("starting vca-sim-drives")?;
    let mut lines = BufReader::new(child.stdout.take().expect("piped")).lines();
    let p = Process {
        name: "vca-sim-drives",
        child,
    };
    loop {
        match lines.next() {
            Some(Ok(l)) if l == "ready" => break,
            Some(Ok(_)) => continue,
            _ => bail!("vca-sim-drives for bus {bus} ended before it was ready"),
        }
    }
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

async fn demo(config: &Path, duration: Duration, gap: Duration, realtime: bool) -> Result<()> {
    let buses = udp_buses(config)?;
    let mut processes = Vec::new();
    for (name, hub) in &buses {
        tracing::info!(bus = %name, %hub, "starting 7 simulated drives");
        processes.push(sim_drives(hub, name)?);
    }
    let mut rt = Command::new(sibling("vca-rt")?);
    rt.arg("--config").arg(config);
    if !realtime {
        rt.args(["--rt-priority", "0", "--no-mlock"]);
    }
    tracing::info!("starting vca-rt");
    processes.push(Process {
        name: "vca-rt",
        child: rt.spawn().context("starting vca-rt")?,
    });

    // Join the session as a client of rt-core's listen endpoints.
    let mut bus_cfg = BusConfig::load(config)?;
    bus_cfg.zenoh.connect = std::mem::take(&mut bus_cfg.zenoh.listen);
    let bus = Bus::open(&bus_cfg).await?;
    let k = bus.keys().clone();
    let proprio = bus.subscriber(topics::proprio(&k))?;
    let status = bus.subscriber(topics::status(&k))?;
    let chunks = bus.publisher(topics::chunk(&k))?;
    let commands = bus.publisher(topics::command(&k))?;
    let health = bus.publisher(topics::worker_health(&k))?;

    tokio::time::timeout(Duration::from_secs(30), proprio.recv())
        .await
        .context("rt-core did not come up within 30 s (drives not started?)")??;
    // rt-core starts Disabled: the console's heartbeats (without them it holds) and the
    // ml-worker's health reports (without them it takes no chunk) from now on, and Enable with
    // every heartbeat until rt-core reports Idle (a command can be lost while zenoh connects).
    let enabled = Arc::new(AtomicBool::new(false));
    let beats_enabled = enabled.clone();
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
            let report = WorkerHealth {
                header: Header::new(Time::now(), "vca-demo"),
                fallback: "scripted-demo".into(),
                ..WorkerHealth::default()
            };
            if let Err(e) = commands.put(&beat).await {
                tracing::warn!(%e, "operator heartbeat not sent");
            }
            if let Err(e) = health.put(&report).await {
                tracing::warn!(%e, "worker health not sent");
            }
            tokio::time::sleep(Duration::from_millis(200)).await;
        }
    });
    let homed = tokio::time::timeout(Duration::from_secs(30), async {
        loop {
            let s = status.recv().await?.msg;
            if s.state == RtState::Idle {
                return Ok::<_, vca_bus::BusError>(());
            }
        }
    })
    .await;
    homed
        .context("rt-core was not enabled and homed within 30 s")?
        .context("RtStatus")?;
    enabled.store(true, Ordering::Relaxed);
    // The newest Proprio: at the home pose.
    while let Ok(Some(_)) = proprio.try_recv() {}
    let first = proprio.recv().await?.msg;
    tracing::info!(
        axes = first.joint_positions.len(),
        "rt-core is up; sending chunks"
    );
    let base = first.joint_positions.clone();
    let start = Instant::now();
    let mut next_chunk = Instant::now();
    let mut seq = 0u64;
    let mut newest = first;
    let mut last_status: Option<RtStatus> = None;
    let mut last_print = Instant::now();
    let mut max_error = 0.0f64;
    let mut plan: Vec<(u64, Vec<f32>)> = Vec::new(); // (t_obs, actions) of the chunks sent
    let (len, policy_hz) = (50u32, 50.0);
    while start.elapsed() < duration {
        while let Ok(Some(p)) = proprio.try_recv() {
            newest = p.msg;
        }
        while let Ok(Some(s)) = status.try_recv() {
            last_status = Some(s.msg);
        }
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
            next_chunk += gap;
            seq += 1;
            let t_obs = newest.t_obs;
            let t = start.elapsed().as_secs_f64();
            let mut actions = Vec::with_capacity(len as usize * base.len());
            for a in 0..len {
                let mut row = Vec::with_capacity(base.len());
                motion(&base, t + f64::from(a) / policy_hz, &mut row);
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
                })
                .await?;
        }
        if last_print.elapsed() >= Duration::from_secs(1) {
            last_print = Instant::now();
            if let Some(s) = &last_status {
                println!(
                    "t={:5.1}s state={:?} chunks sent={seq} accepted={} latency={} ticks \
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
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
    let s = last_status.context("no RtStatus received")?;
    println!("demo_duration {:.1} s", start.elapsed().as_secs_f64());
    println!("demo_chunks_sent {seq} count");
    println!("demo_chunks_accepted {} count", s.chunks_accepted);
    println!("demo_chunks_rejected {} count", s.rejected.total());
    println!("demo_chunk_latency {} ticks", s.chunk_latency_ticks);
    println!("demo_starvation_events {} count", s.starvation_events);
    println!("demo_max_tracking_error {max_error:.4} rad");
    println!("demo_servo_period_p50 {:.0} us", s.loop_stats.period_p50_us);
    println!("demo_servo_period_p99 {:.0} us", s.loop_stats.period_p99_us);
    println!("demo_servo_overruns {} count", s.loop_stats.overruns);
    beats.abort();
    bus.close().await?;
    drop(processes);
    if s.chunks_accepted == 0 {
        bail!("rt-core accepted no chunk");
    }
    Ok(())
}

#[tokio::main]
async fn main() -> Result<()> {
    vca_bus::logging::init();
    match Cli::parse().command {
        Cmd::Demo {
            config,
            duration_s,
            gap_ms,
            realtime,
        } => {
            let run = demo(
                &config,
                Duration::from_secs_f64(duration_s),
                Duration::from_millis(gap_ms),
                realtime,
            );
            tokio::select! {
                r = run => r,
                _ = tokio::signal::ctrl_c() => {
                    tracing::info!("interrupted; stopping the processes");
                    Ok(())
                }
            }
        }
    }
}
