//! `vca-record --config robot.toml --out DIR`: records every topic of the robot into one MCAP
//! file per episode (see the `vca_recorder` crate documentation). Ctrl-C or SIGTERM finishes an
//! open episode as aborted. A write error (disk full, a file-size limit) abandons the open
//! episode: it is logged at error level, the file stays `.mcap.part`, readable up to its last
//! complete chunk, samples are dropped until the next StartEpisode, and the recorder keeps
//! running. SIGXFSZ is ignored, so that a file-size limit (RLIMIT_FSIZE) is a write error
//! (EFBIG) like a full disk instead of killing the process.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::Context;
use clap::Parser;
use vca_bus::{Bus, BusConfig};
use vca_protocol::DecodeLimits;
use vca_recorder::{Event, Recorder, RecorderConfig, WriterOptions, now_ns, sha256_hex};

/// Records a robot's topics into MCAP episodes.
#[derive(Debug, Parser)]
#[command(name = "vca-record", version)]
struct Args {
    /// The robot config (`[robot]` and `[zenoh]` sections).
    #[arg(long)]
    config: PathBuf,
    /// Folder of the episode files.
    #[arg(long)]
    out: PathBuf,
    /// Chunk size in KiB (a crash loses at most the last chunk).
    #[arg(long, default_value_t = 1024)]
    chunk_kib: u64,
    /// Longest time in ms a message waits in memory before its chunk is written.
    #[arg(long, default_value_t = 1000)]
    flush_ms: u64,
    /// Connect to these zenoh endpoints (repeatable), e.g. `tcp/10.0.0.2:7447` (the rt-core
    /// machine). Without --connect and --listen: join the running system as the CLIs do
    /// (connect to the config's listen endpoints, which rt-core owns, and listen on an
    /// ephemeral loopback port).
    #[arg(long, value_name = "ENDPOINT")]
    connect: Vec<String>,
    /// Listen on these zenoh endpoints (repeatable); with --listen and without --connect the
    /// recorder connects to nothing (the others join it).
    #[arg(long, value_name = "ENDPOINT")]
    listen: Vec<String>,
}

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    vca_bus::logging::init();
    let args = Args::parse();
    // SAFETY: setting a signal's disposition to SIG_IGN installs no handler code; it runs
    // before any other thread of this process exists.
    if unsafe { libc::signal(libc::SIGXFSZ, libc::SIG_IGN) } == libc::SIG_ERR {
        tracing::warn!("could not ignore SIGXFSZ: a file-size limit would end the recorder");
    }
    let config_bytes = std::fs::read(&args.config)
        .with_context(|| format!("reading {}", args.config.display()))?;
    let mut bus_config = BusConfig::load(&args.config)?;
    if args.connect.is_empty() && args.listen.is_empty() {
        // rt-core owns the config's endpoints: join it there.
        bus_config.join_running();
    } else {
        bus_config.zenoh.connect = args.connect.clone();
        bus_config.zenoh.listen = args.listen.clone();
    }
    let robot = bus_config.keys.robot().to_owned();
    let mut recorder = Recorder::new(RecorderConfig {
        dir: args.out.clone(),
        robot: robot.clone(),
        config_sha256: sha256_hex(&config_bytes),
        writer: WriterOptions {
            chunk_size: args.chunk_kib * 1024,
            flush_interval: Duration::from_millis(args.flush_ms),
            ..WriterOptions::default()
        },
        limits: DecodeLimits::DEFAULT,
    });
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;

    let bus = Bus::open(&bus_config).await?;
    let key = bus.keys().everything();
    let subscriber = bus
        .session()
        .declare_subscriber(key.clone())
        .await
        .map_err(|e| anyhow::anyhow!("subscribing {key}: {e}"))?;
    tracing::info!(%key, out = %args.out.display(), "recording; waiting for StartEpisode");

    let mut sigterm = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())
        .context("installing the SIGTERM handler")?;
    let mut tick = tokio::time::interval(Duration::from_millis(200));
    let mut last_report = Instant::now();
    loop {
        tokio::select! {
            sample = subscriber.recv_async() => {
                let Ok(sample) = sample else { break };
                let attachment = sample.attachment().map(|a| a.to_bytes());
                let payload = sample.payload().to_bytes();
                let event = recorder.handle(
                    sample.key_expr().as_str(),
                    attachment.as_deref(),
                    &payload,
                    now_ns(),
                )?;
                match event {
                    Event::Started(p) => tracing::info!(file = %p.display(), "episode started"),
                    Event::Stopped(p) => tracing::info!(file = %p.display(), "episode written"),
                    Event::Discarded(p) => tracing::info!(file = %p.display(), "episode discarded"),
                    Event::IdleEnded => tracing::info!("first prompt: idle segment ended"),
                    Event::Ignored(kind) => tracing::warn!(?kind, "episode command ignored"),
                    Event::Rejected(reason) => tracing::debug!(%reason, "sample rejected"),
                    // Logged at error level by the recorder.
                    Event::Abandoned { .. } => {}
                    Event::Written | Event::Dropped => {}
                }
            }
            _ = tick.tick() => {
                // An abandoned episode is logged at error level by the recorder.
                let _abandoned = recorder.tick()?;
                if last_report.elapsed() >= Duration::from_secs(10) {
                    last_report = Instant::now();
                    let (written, dropped) = recorder.counts();
                    tracing::info!(
                        written,
                        dropped,
                        abandoned = recorder.abandoned(),
                        rejected = ?recorder.rejected(),
                        file = ?recorder.current_file(),
                        "progress"
                    );
                }
            }
            _ = tokio::signal::ctrl_c() => {
                tracing::info!("Ctrl-C");
                break;
            }
            _ = sigterm.recv() => {
                tracing::info!("SIGTERM");
                break;
            }
        }
    }
    if let Some(p) = recorder.shutdown(now_ns())? {
        tracing::info!(file = %p.display(), "open episode finished as aborted");
    }
    let (written, dropped) = recorder.counts();
    tracing::info!(written, dropped, rejected = ?recorder.rejected(), "recorder stopped");
    Ok(())
}
