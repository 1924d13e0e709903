//! `vca-can-hub`: a standalone [`UdpHub`], so that processes sharing a UDP CAN bus (rt-core, the
//! simulated drives, a cannelloni bridge) need not host it themselves.
//!
//! ```text
//! vca-can-hub [--listen 127.0.0.1:20000] [--peer 127.0.0.1:20001]... [--stats-every-s 10]
//!             [--drop P] [--duplicate P] [--delay-ms N --delay-probability P] [--seed N]
//!             [--crc-errors P] [--damaged-datagrams P]
//! ```
//!
//! The noise options make the hub lose, duplicate or delay frames (see `HubNoise`), or corrupt
//! them (see `HubCorruption`: CRC errors on the wire, dropped and counted; damaged datagrams,
//! rejected by the receivers' parser), for soak and fault tests across processes.
//!
//! `--peer` adds a static peer that is relayed to without registering first (the `cannelloni`
//! tool). Runs until killed; prints the hub counters every `--stats-every-s` seconds (0: never).

use std::net::SocketAddr;
use std::process::ExitCode;
use std::time::Duration;

use vca_hw_drivers::can::{HubCorruption, HubNoise, UdpHub};

struct Args {
    listen: SocketAddr,
    peers: Vec<SocketAddr>,
    stats_every: Duration,
    noise: HubNoise,
    corruption: HubCorruption,
}

const USAGE: &str = "usage: vca-can-hub [--listen ADDR] [--peer ADDR]... [--stats-every-s N] \
                     [--drop P] [--duplicate P] [--delay-ms N] [--delay-probability P] [--seed N]\n\
                     [--crc-errors P] [--damaged-datagrams P]\n\
  --drop P               probability that a frame is lost (0..1)\n\
  --duplicate P          probability that a frame is delivered twice\n\
  --delay-ms N           hold delayed packets N ms ...\n\
  --delay-probability P  ... with this probability per packet\n\
  --seed N               seed of the noise\n\
  --crc-errors P         probability that a data frame is corrupted on the wire: the CAN CRC\n\
                         catches it, the frame is dropped and counted (crc_errors)\n\
  --damaged-datagrams P  probability that a relayed datagram is damaged (truncated, bad version\n\
                         or frame count): every receiver's parser rejects and counts it";

/// A probability argument.
fn prob(flag: &str, v: &str) -> Result<f64, String> {
    let p: f64 = v.parse().map_err(|e| format!("{flag}: {e}"))?;
    if !(0.0..=1.0).contains(&p) {
        return Err(format!("{flag} must be in [0, 1]"));
    }
    Ok(p)
}

/// The arguments, or `None` for `--help`.
fn parse_args() -> Result<Option<Args>, String> {
    let mut args = Args {
        listen: "127.0.0.1:20000".parse().map_err(|e| format!("{e}"))?,
        peers: Vec::new(),
        stats_every: Duration::from_secs(10),
        noise: HubNoise::NONE,
        corruption: HubCorruption::NONE,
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
            "--drop" => args.noise.drop_probability = prob(&flag, &value()?)?,
            "--duplicate" => args.noise.duplicate_probability = prob(&flag, &value()?)?,
            "--delay-probability" => args.noise.delay_probability = prob(&flag, &value()?)?,
            "--delay-ms" => {
                let ms: f64 = value()?.parse().map_err(|e| format!("--delay-ms: {e}"))?;
                if !(ms.is_finite() && ms >= 0.0) {
                    return Err("--delay-ms must be >= 0".into());
                }
                args.noise.delay = Duration::from_secs_f64(ms / 1000.0);
            }
            "--crc-errors" => args.corruption.crc_error_probability = prob(&flag, &value()?)?,
            "--damaged-datagrams" => {
                args.corruption.damaged_datagram_probability = prob(&flag, &value()?)?;
            }
            "--seed" => args.noise.seed = value()?.parse().map_err(|e| format!("--seed: {e}"))?,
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
    let hub = match UdpHub::bind_with_noise(args.listen, &args.peers, args.noise) {
        Ok(h) => h,
        Err(e) => {
            eprintln!("vca-can-hub: {e}");
            return ExitCode::FAILURE;
        }
    };
    if let Err(e) = hub.set_corruption(args.corruption) {
        eprintln!("vca-can-hub: {e}");
        return ExitCode::FAILURE;
    }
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
