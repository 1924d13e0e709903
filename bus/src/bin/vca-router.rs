//! `vca-router`: a zenoh router for VCA-rs processes in client mode (`[zenoh] mode = "client"`),
//! built from the same config code as every other process (so `[zenoh.tls]` and
//! `[zenoh.access]` apply to it too). `zenohd` is not needed: this is the router the fault tests
//! kill and restart to cut and restore the link between the controller and the ml-worker.
//! Prints `ready` on stdout once it listens.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::Parser;
use vca_bus::BusConfig;

#[derive(Debug, Parser)]
#[command(
    version,
    about = "A zenoh router for VCA-rs processes in client mode",
    long_about = "A zenoh router for VCA-rs processes in client mode.\n\n\
        Processes with `[zenoh] mode = \"client\"` and `connect = [\"tcp/HOST:PORT\"]` link to\n\
        this router only; peers may link to it too (it routes between all of them). With\n\
        --config the robot config's [zenoh] section (TLS, access control, overrides) is used and\n\
        --listen/--connect replace its endpoints; without it the router listens on --listen\n\
        with plain TCP. Prints `ready` on stdout once it listens; runs until Ctrl-C or SIGTERM."
)]
struct Args {
    /// Robot config (TOML) whose [zenoh] section to use (optional).
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Listen on these endpoints, e.g. `tcp/127.0.0.1:7447` (repeatable).
    #[arg(long, value_name = "ENDPOINT")]
    listen: Vec<String>,
    /// Link to these endpoints too (other routers or peers; repeatable).
    #[arg(long, value_name = "ENDPOINT")]
    connect: Vec<String>,
}

async fn shutdown_signal() -> Result<()> {
    let mut term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())
        .context("installing a SIGTERM handler")?;
    tokio::select! {
        _ = tokio::signal::ctrl_c() => {}
        _ = term.recv() => {}
    }
    Ok(())
}

#[tokio::main]
async fn main() -> Result<()> {
    vca_bus::logging::init();
    let args = Args::parse();
    let mut config = match &args.config {
        Some(path) => BusConfig::load(path)?,
        None => {
            if args.listen.is_empty() {
                bail!("without --config, --listen is required");
            }
            BusConfig::loopback("router", &args.listen, &args.connect)?
        }
    };
    if !args.listen.is_empty() {
        config.zenoh.listen = args.listen.clone();
    }
    if !args.connect.is_empty() {
        config.zenoh.connect = args.connect.clone();
    }
    config.check_security()?;
    let mut zenoh_config = config.to_zenoh()?;
    zenoh_config
        .insert_json5("mode", "\"router\"")
        .map_err(|e| anyhow::anyhow!("setting router mode: {e}"))?;
    let session = zenoh::open(zenoh_config)
        .await
        .map_err(|e| anyhow::anyhow!("opening the router session: {e}"))?;
    tracing::info!(listen = ?config.zenoh.listen, connect = ?config.zenoh.connect, "routing");
    println!("ready");
    shutdown_signal().await?;
    session
        .close()
        .await
        .map_err(|e| anyhow::anyhow!("closing the router session: {e}"))?;
    tracing::info!("stopped");
    Ok(())
}
