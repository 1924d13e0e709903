//! `vca-sim-drives`: simulated CiA 402 drives on the cross-process UDP CAN bus.
//!
//! ```text
//! vca-sim-drives [--hub ADDR | --listen ADDR] [--nodes 1-7] [--grippers 7] [--bus arm0]
//!                [--local ADDR] [--duration-s N] [--never-enable LIST]
//! ```
//!
//! Until the robot configuration format is settled, node ids and the bus name come from these
//! flags (defaults: nodes 1..=7, the last one a gripper, bus `arm0`). Run one process per bus
//! (one bus per arm). Prints one `ready` line once its endpoint is registered with the hub.

use std::io::Write;
use std::net::SocketAddr;
use std::process::ExitCode;
use std::sync::Arc;
use std::time::{Duration, Instant};

use vca_hw_drivers::can::{MonotonicClock, UdpEndpoint, UdpHub};
use vca_hw_drivers::canopen::NodeId;
use vca_sim_mock::{SimBus, SimDrive, SimDriveConfig};

const HELP: &str = "\
vca-sim-drives: simulated CiA 402 drives (joints and grippers) on the UDP CAN bus

USAGE:
    vca-sim-drives [OPTIONS]

OPTIONS:
    --hub ADDR         join the bus of an existing hub (vca-can-hub, or a process hosting one)
    --listen ADDR      host the hub here instead [default: 127.0.0.1:20000; used without --hub]
    --nodes LIST       node ids, e.g. 1-7 or 1,2,3 [default: 1-7]
    --grippers LIST    which of them are grippers [default: the last node]
    --bus NAME         bus name, for messages only [default: arm0]
    --local ADDR       local UDP address of the drives' endpoint [default: 127.0.0.1:0]
    --duration-s N     exit after N seconds [default: run until killed]
    --never-enable LIST  these nodes refuse \"enable operation\" from the start (they stay in
                       switched on), as `never-enable NODE` below [default: none]
    -h, --help         this text

Fault injection (for tests): lines on stdin, one command each:
    fault NODE [CODE]  the drive faults (EMCY CODE, hex or decimal; default 0x2310 over-current)
    silence NODE       the drive stops producing heartbeats
    unsilence NODE     and starts again
    never-enable NODE  the drive refuses \"enable operation\": it stays in switched on
    allow-enable NODE  and accepts it again

The robot configuration format is not settled yet, so node ids and the bus name are taken from
these flags; run one process per bus (one per arm: 6 joints + 1 gripper).
Joints: 4096-count encoder, 100:1 gear (about 65,190 counts/rad), 2 rad/s, 20 rad/s^2.
Gripper: 0..=10,000 counts of jaw travel.";

struct Args {
    hub: Option<SocketAddr>,
    listen: SocketAddr,
    nodes: Vec<u8>,
    grippers: Option<Vec<u8>>,
    bus: String,
    local: SocketAddr,
    duration: Option<Duration>,
    never_enable: Vec<u8>,
}

fn parse_list(s: &str) -> Result<Vec<u8>, String> {
    let mut out = Vec::new();
    for part in s.split(',').filter(|p| !p.is_empty()) {
        let id = |t: &str| -> Result<u8, String> {
            let v: u8 = t
                .trim()
                .parse()
                .map_err(|e| format!("node id {t:?}: {e}"))?;
            NodeId::new(v).map(NodeId::get).map_err(|e| e.to_string())
        };
        match part.split_once('-') {
            Some((a, b)) => {
                let (a, b) = (id(a)?, id(b)?);
                if a > b {
                    return Err(format!("empty range {part:?}"));
                }
                out.extend(a..=b);
            }
            None => out.push(id(part)?),
        }
    }
    if out.is_empty() {
        return Err("no node ids".into());
    }
    let mut sorted = out.clone();
    sorted.sort_unstable();
    sorted.dedup();
    if sorted.len() != out.len() {
        return Err("a node id appears twice".into());
    }
    Ok(out)
}

fn parse_args() -> Result<Option<Args>, String> {
    let addr = |s: &str, flag: &str| s.parse::<SocketAddr>().map_err(|e| format!("{flag}: {e}"));
    let mut a = Args {
        hub: None,
        listen: addr("127.0.0.1:20000", "--listen")?,
        nodes: (1..=7).collect(),
        grippers: None,
        bus: "arm0".into(),
        local: addr("127.0.0.1:0", "--local")?,
        duration: None,
        never_enable: Vec::new(),
    };
    let mut it = std::env::args().skip(1);
    while let Some(flag) = it.next() {
        let mut value = || it.next().ok_or_else(|| format!("{flag} needs a value"));
        match flag.as_str() {
            "--hub" => a.hub = Some(addr(&value()?, "--hub")?),
            "--listen" => a.listen = addr(&value()?, "--listen")?,
            "--nodes" => a.nodes = parse_list(&value()?)?,
            "--grippers" => a.grippers = Some(parse_list(&value()?)?),
            "--bus" => a.bus = value()?,
            "--local" => a.local = addr(&value()?, "--local")?,
            "--duration-s" => {
                let s: f64 = value()?.parse().map_err(|e| format!("--duration-s: {e}"))?;
                if !(s.is_finite() && s >= 0.0) {
                    return Err("--duration-s must be >= 0".into());
                }
                a.duration = Some(Duration::from_secs_f64(s));
            }
            "--never-enable" => a.never_enable = parse_list(&value()?)?,
            "-h" | "--help" => return Ok(None),
            other => return Err(format!("unknown argument {other:?} (see --help)")),
        }
    }
    Ok(Some(a))
}

fn run(a: &Args) -> Result<(), String> {
    let hub = match a.hub {
        Some(_) => None,
        None => Some(UdpHub::bind(a.listen).map_err(|e| format!("hub on {}: {e}", a.listen))?),
    };
    let hub_addr = a
        .hub
        .or(hub.as_ref().map(UdpHub::local_addr))
        .ok_or("no hub address")?;
    let endpoint = UdpEndpoint::connect(a.local, hub_addr).map_err(|e| format!("endpoint: {e}"))?;
    let grippers = a
        .grippers
        .clone()
        .unwrap_or_else(|| a.nodes.last().copied().into_iter().collect());
    let mut drives = Vec::new();
    for &n in &a.nodes {
        let node = NodeId::new(n).map_err(|e| e.to_string())?;
        let c = if grippers.contains(&n) {
            SimDriveConfig::gripper(node)
        } else {
            SimDriveConfig::joint(node, 0.0)
        };
        let mut d = SimDrive::new(c);
        d.faults_mut().never_enable = a.never_enable.contains(&n);
        drives.push(d);
    }
    if let Some(n) = a.never_enable.iter().find(|n| !a.nodes.contains(n)) {
        return Err(format!("--never-enable: node {n} is not in --nodes"));
    }
    let mut sims = SimBus::new(Arc::new(MonotonicClock::new()), drives, vec![endpoint]);
    // Output errors (a closed pipe) must not stop the drives.
    let mut stdout = std::io::stdout();
    let _ = writeln!(
        stdout,
        "vca-sim-drives: bus {}: nodes {:?} (grippers {:?}) on hub {hub_addr}",
        a.bus, a.nodes, grippers
    );
    let _ = writeln!(stdout, "ready");
    let _ = stdout.flush();
    let commands = stdin_commands();
    let started = Instant::now();
    while a.duration.is_none_or(|d| started.elapsed() < d) {
        sims.wait_and_poll(Duration::from_micros(200))
            .map_err(|e| format!("bus: {e}"))?;
        while let Ok(line) = commands.try_recv() {
            let reply = inject(&mut sims, &line);
            let _ = writeln!(stdout, "vca-sim-drives: {line}: {reply}");
            let _ = stdout.flush();
        }
    }
    let s = sims.stats();
    let _ = writeln!(
        stdout,
        "vca-sim-drives: bus {}: received {} frames, sent {}, send errors {}",
        a.bus, s.received, s.sent, s.send_errors
    );
    Ok(())
}

/// Lines read from stdin on a thread (fault injection; see the help). Ends with stdin.
fn stdin_commands() -> std::sync::mpsc::Receiver<String> {
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for line in std::io::stdin().lines() {
            let Ok(line) = line else { break };
            if tx.send(line.trim().to_string()).is_err() {
                break;
            }
        }
    });
    rx
}

/// Applies one fault-injection line; returns what happened.
fn inject<T: vca_hw_drivers::can::CanTransport>(sims: &mut SimBus<T>, line: &str) -> String {
    let mut words = line.split_whitespace();
    let (Some(verb), Some(node)) = (
        words.next(),
        words.next().and_then(|n| n.parse::<u8>().ok()),
    ) else {
        return "not understood (see --help)".into();
    };
    let Some(drive) = sims.drive_mut(node) else {
        return format!("no node {node}");
    };
    match verb {
        "fault" => {
            let code = words
                .next()
                .and_then(|c| match c.strip_prefix("0x") {
                    Some(h) => u16::from_str_radix(h, 16).ok(),
                    None => c.parse().ok(),
                })
                .unwrap_or(vca_sim_mock::faults::codes::OVER_CURRENT);
            sims.inject_fault(node, code);
            format!("node {node} faulted (EMCY {code:#06x})")
        }
        "silence" | "unsilence" => {
            drive.faults_mut().heartbeat_silent = verb == "silence";
            format!("node {node} heartbeat {verb}d")
        }
        "never-enable" | "allow-enable" => {
            drive.faults_mut().never_enable = verb == "never-enable";
            format!(
                "node {node} {} enable operation",
                if verb == "never-enable" {
                    "refuses"
                } else {
                    "accepts"
                }
            )
        }
        _ => "not understood (see --help)".into(),
    }
}

fn main() -> ExitCode {
    match parse_args() {
        Ok(None) => {
            println!("{HELP}");
            ExitCode::SUCCESS
        }
        Ok(Some(a)) => match run(&a) {
            Ok(()) => ExitCode::SUCCESS,
            Err(e) => {
                eprintln!("vca-sim-drives: {e}");
                ExitCode::FAILURE
            }
        },
        Err(e) => {
            eprintln!("vca-sim-drives: {e}");
            ExitCode::from(2)
        }
    }
}
