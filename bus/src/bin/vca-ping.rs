//! `vca-ping`: measures the zenoh round trip of action chunks between two VCA-rs processes,
//! the link every chunk and command takes. Run `vca-ping --pong` on one machine and `vca-ping`
//! on the other (same robot config), or `vca-ping --spawn-pong` for a loopback self-test.
//! Prints one `name value unit` line per figure.

use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use anyhow::{Context, Result, bail};
use clap::Parser;
use vca_bus::{Bus, BusConfig, ping};
use vca_protocol::sample;

#[derive(Debug, Parser)]
#[command(
    version,
    about = "Measure the zenoh round trip of action chunks between two VCA-rs processes",
    long_about = "Measure the zenoh round trip of action chunks between two VCA-rs processes.\n\n\
        On the remote machine run `vca-ping --config robot.toml --pong`; here run\n\
        `vca-ping --config robot.toml`. With --spawn-pong the answering process is started\n\
        locally on loopback, which checks the whole typed path (validation, CDR, zenoh, version\n\
        envelope) on one machine. Figures are printed as `name value unit` lines."
)]
struct Args {
    /// Robot config (TOML): the robot name and the zenoh endpoints.
    #[arg(long, value_name = "FILE")]
    config: PathBuf,
    /// Answer pings instead of sending them (until Ctrl-C or SIGTERM).
    #[arg(long, conflicts_with = "spawn_pong")]
    pong: bool,
    /// Start the answering process locally and talk to it over TCP on loopback.
    #[arg(long)]
    spawn_pong: bool,
    /// Measured round trips.
    #[arg(long, default_value_t = 10_000)]
    rounds: u64,
    /// Unmeasured round trips first.
    #[arg(long, default_value_t = 200)]
    warmup: u64,
    /// Actions per chunk in the payload.
    #[arg(long, default_value_t = 100)]
    chunk_len: u32,
    /// Values per action in the payload.
    #[arg(long, default_value_t = 14)]
    dim: u32,
    /// Listen on these endpoints instead of the config's (repeatable).
    #[arg(long, value_name = "ENDPOINT")]
    listen: Vec<String>,
    /// Connect to these endpoints instead of the config's (repeatable).
    #[arg(long, value_name = "ENDPOINT")]
    connect: Vec<String>,
    /// Name prefixing each printed figure [default: zenoh_roundtrip_action_chunk_k<K>_d<D>].
    #[arg(long)]
    figure_name: Option<String>,
    /// Seconds to wait for the other side.
    #[arg(long, default_value_t = 15.0)]
    connect_timeout: f64,
}

/// Kills the spawned pong process when the ping side ends, however it ends.
struct ChildGuard(Child);

impl Drop for ChildGuard {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn free_loopback_port() -> Result<u16> {
    let l = std::net::TcpListener::bind("127.0.0.1:0").context("finding a free port")?;
    Ok(l.local_addr()?.port())
}

async fn shutdown_signal() {
    let ctrl_c = tokio::signal::ctrl_c();
    #[cfg(unix)]
    {
        let mut term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())
            .expect("installing a SIGTERM handler");
        tokio::select! {
            _ = ctrl_c => {}
            _ = term.recv() => {}
        }
    }
    #[cfg(not(unix))]
    let _ = ctrl_c.await;
}

#[tokio::main]
async fn main() -> Result<()> {
    vca_bus::logging::init();
    let args = Args::parse();
    let mut config = BusConfig::load(&args.config)?;
    let mut _child = None;
    if args.spawn_pong {
        let port = free_loopback_port()?;
        let endpoint = format!("tcp/127.0.0.1:{port}");
        config.zenoh.listen = vec![endpoint.clone()];
        config.zenoh.connect.clear();
        let child = Command::new(std::env::current_exe()?)
            .arg("--config")
            .arg(&args.config)
            .arg("--pong")
            .arg("--connect")
            .arg(&endpoint)
            .stdin(Stdio::null())
            .spawn()
            .context("starting the pong process")?;
        tracing::info!(pid = child.id(), %endpoint, "started the pong process");
        _child = Some(ChildGuard(child));
    } else {
        if !args.listen.is_empty() {
            config.zenoh.listen = args.listen.clone();
        }
        if !args.connect.is_empty() {
            config.zenoh.connect = args.connect.clone();
        }
    }
    let bus = Bus::open(&config).await?;

    if args.pong {
        tracing::info!(
            robot = bus.keys().robot(),
            "answering pings; Ctrl-C to stop"
        );
        let stop = Arc::new(AtomicBool::new(false));
        let server = {
            let (bus, stop) = (bus.clone(), stop.clone());
            tokio::task::spawn_blocking(move || ping::serve_pong(&bus, &stop))
        };
        shutdown_signal().await;
        stop.store(true, Ordering::Relaxed);
        let answered = server.await??;
        tracing::info!(answered, "stopped");
        bus.close().await?;
        return Ok(());
    }

    if args.rounds == 0 {
        bail!("--rounds must be at least 1");
    }
    let msg = sample::action_chunk(args.chunk_len, args.dim);
    tracing::info!(
        rounds = args.rounds,
        chunk_len = args.chunk_len,
        dim = args.dim,
        "pinging"
    );
    let result = {
        let bus = bus.clone();
        let (rounds, warmup) = (args.rounds, args.warmup);
        let connect_timeout = Duration::from_secs_f64(args.connect_timeout);
        tokio::task::spawn_blocking(move || {
            ping::ping(
                &bus,
                msg,
                rounds,
                warmup,
                connect_timeout,
                Duration::from_secs(2),
            )
        })
        .await??
    };
    let name = args.figure_name.clone().unwrap_or_else(|| {
        format!(
            "zenoh_roundtrip_action_chunk_k{}_d{}",
            args.chunk_len, args.dim
        )
    });
    print!("{}", result.figures(&name));
    bus.close().await?;
    Ok(())
}
