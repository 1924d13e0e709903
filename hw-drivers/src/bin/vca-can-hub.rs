//! `vca-can-hub`: a standalone [`UdpHub`], so that processes sharing a UDP CAN bus (rt-core, the
//! simulated drives, a cannelloni bridge) need not host it themselves.
//!
//! ```text
//! vca-can-hub [--listen 127.0.0.1:20000] [--peer 127.0.0.1:20001]... [--stats-every-s 10]
//! ```
//!
//! `--peer` adds a static peer that is relayed to without registering first (the `cannelloni`
//! tool). Runs until killed; prints the hub counters every `--stats-every-s` seconds (0: never).

use std::net::SocketAddr;
use std::process::ExitCode;
use std::time::Duration;

use vca_hw_drivers::can::UdpHub;

struct Args {
    listen: SocketAddr,
    peers: Vec<SocketAddr>,
    stats_every: Duration,
}

const USAGE: &str = "usage: vca-can-hub [--listen ADDR] [--peer ADDR]... [--stats-every-s N]";

/// The arguments, or `None` for `--help`.
fn parse_args() -> Result<Option<Args>, String> {
    let mut args = Args {
        listen: "127.0.0.1:20000".parse().map_err(|e| format!("{e}"))?,
        peers: Vec::new(),
        stats_every: Duration::from_secs(10),
    };
    let mut it = std::env::args().skip(1);
    while let Some(flag) = it.next() {
        let mut value = || it.next().ok_or_else(|| format!("{flag} needs a value"));
        match flag.as_str() {
            "--listen" => args.listen = value()?.parse().map_err(|e| format!("--listen: {e}"))?,
            "--peer" => args
                .peers
                .push(value()?.parse().map_err(|e| format!("--peer: {e}"))?),
            "--stats-every-s" => {
                let s: u64 = value()?
                    .parse()
                    .map_err(|e| format!("--stats-every-s: {e}"))?;
                args.stats_every = Duration::from_secs(s);
            }
            "-h" | "--help" => return Ok(None),
            other => return Err(format!("unknown argument {other:?} (see --help)")),
        }
    }
    Ok(Some(args))
}

fn main() -> ExitCode {
    let args = match parse_args() {
        Ok(Some(a)) => a,
        Ok(None) => {
            println!("{USAGE}");
            return ExitCode::SUCCESS;
        }
        Err(e) => {
            eprintln!("vca-can-hub: {e}\n{USAGE}");
            return ExitCode::from(2);
        }
    };
    let hub = match UdpHub::bind_with_peers(args.listen, &args.peers) {
        Ok(h) => h,
        Err(e) => {
            eprintln!("vca-can-hub: {e}");
            return ExitCode::FAILURE;
        }
    };
    println!(
        "vca-can-hub listening on {} ({} static peers)",
        hub.local_addr(),
        args.peers.len()
    );
    loop {
        if args.stats_every.is_zero() {
            std::thread::sleep(Duration::from_secs(3600));
        } else {
            std::thread::sleep(args.stats_every);
            println!("{:?}", hub.stats());
        }
    }
}
