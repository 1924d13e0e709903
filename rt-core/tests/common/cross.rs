//! `vca-rt` and `vca-sim-drives` as separate processes: the drives of each arm in their own
//! process on a UDP CAN hub hosted here, the controller talking zenoh with the test (the
//! operator's console, the ml-worker's health reports and its chunks).

use std::io::{BufRead, BufReader, Write};
use std::net::{SocketAddr, TcpListener};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use vca_bus::{Bus, BusConfig, Publisher, Subscriber, topics};
use vca_protocol::msg::*;

use super::sim_arm::any;

/// A child process killed when dropped.
pub struct Killed(pub Child);

impl Drop for Killed {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// `vca-sim-drives` of the workspace's target folder, built first if it is not there (a
/// package's tests only get their own package's binaries).
pub fn sim_drives_exe() -> PathBuf {
    let exe = std::env::current_exe().unwrap();
    // target/<profile>/deps/<test> -> target/<profile>/vca-sim-drives
    let dir = exe.parent().unwrap().parent().unwrap();
    let path = dir.join("vca-sim-drives");
    if !path.exists() {
        let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
        let status = Command::new(cargo)
            .args(["build", "-p", "vca-sim-mock", "--bin", "vca-sim-drives"])
            .status()
            .unwrap();
        assert!(status.success(), "building vca-sim-drives");
    }
    assert!(path.exists(), "no {}", path.display());
    path
}

/// One arm's seven simulated drives (6 joints at 0 rad, gripper node 7) in their own process,
/// joined to the hub at `hub`; its stdin takes fault-injection lines (`fault 3`, `silence 2`).
pub struct DrivesProcess {
    child: Killed,
    stdin: ChildStdin,
}

impl DrivesProcess {
    /// Starts it and waits for its `ready` line.
    pub fn start(hub: SocketAddr, bus: &str) -> DrivesProcess {
        Self::start_with(hub, bus, &[])
    }

    /// [`DrivesProcess::start`] with more arguments (e.g. `--never-enable 4`).
    pub fn start_with(hub: SocketAddr, bus: &str, extra: &[&str]) -> DrivesProcess {
        let mut child = Command::new(sim_drives_exe())
            .args(["--hub", &hub.to_string(), "--bus", bus, "--nodes", "1-7"])
            .args(extra)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .spawn()
            .unwrap();
        let stdin = child.stdin.take().unwrap();
        let mut out = BufReader::new(child.stdout.take().unwrap());
        let mut line = String::new();
        loop {
            line.clear();
            assert!(
                out.read_line(&mut line).unwrap() > 0,
                "vca-sim-drives exited"
            );
            if line.trim() == "ready" {
                break;
            }
        }
        // Keep draining its output (replies to fault injection) so it never blocks.
        std::thread::spawn(move || for _ in out.lines() {});
        DrivesProcess {
            child: Killed(child),
            stdin,
        }
    }

    /// Sends one fault-injection line.
    pub fn inject(&mut self, line: &str) {
        writeln!(self.stdin, "{line}").unwrap();
        self.stdin.flush().unwrap();
    }

    /// Kills the process (its drives vanish from the bus).
    pub fn kill(self) {
        drop(self.child);
    }
}

/// A free TCP port on loopback.
pub fn free_port() -> u16 {
    TcpListener::bind(any())
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// The test's end of the zenoh bus, with the console's heartbeats and the ml-worker's health
/// reports sent every 100 ms while their flags are set.
pub struct Console {
    pub bus: Bus,
    pub proprio: Subscriber<Proprio>,
    pub status: Subscriber<RtStatus>,
    pub chunks: Publisher<ActionChunk>,
    pub commands: Publisher<OperatorCommand>,
    pub operator: Arc<AtomicBool>,
    pub worker: Arc<AtomicBool>,
    seq: u64,
    beats: tokio::task::JoinHandle<()>,
}

impl Console {
    /// Connects to `vca-rt` listening on `zenoh_port`.
    pub async fn connect(robot: &str, zenoh_port: u16) -> Console {
        let bus = Bus::open(
            &BusConfig::loopback(robot, &[], &[format!("tcp/127.0.0.1:{zenoh_port}")]).unwrap(),
        )
        .await
        .unwrap();
        let k = bus.keys().clone();
        let operator = Arc::new(AtomicBool::new(true));
        let worker = Arc::new(AtomicBool::new(true));
        let beats = {
            let (operator, worker) = (operator.clone(), worker.clone());
            let heartbeats = bus.publisher(topics::command(&k)).unwrap();
            let health = bus.publisher(topics::worker_health(&k)).unwrap();
            tokio::spawn(async move {
                let mut seq = 1_000_000;
                loop {
                    if operator.load(Ordering::Relaxed) {
                        seq += 1;
                        let beat = OperatorCommand {
                            header: Header::new(Time::now(), "test"),
                            seq,
                            operator_id: "test".into(),
                            command: CommandKind::Heartbeat,
                            ..OperatorCommand::default()
                        };
                        if heartbeats.put(&beat).await.is_err() {
                            break;
                        }
                    }
                    if worker.load(Ordering::Relaxed) {
                        let report = WorkerHealth {
                            header: Header::new(Time::now(), "test"),
                            ..WorkerHealth::default()
                        };
                        if health.put(&report).await.is_err() {
                            break;
                        }
                    }
                    tokio::time::sleep(Duration::from_millis(100)).await;
                }
            })
        };
        let c = Console {
            proprio: bus.subscriber(topics::proprio(&k)).unwrap(),
            status: bus.subscriber(topics::status(&k)).unwrap(),
            chunks: bus.publisher(topics::chunk(&k)).unwrap(),
            commands: bus.publisher(topics::command(&k)).unwrap(),
            bus,
            operator,
            worker,
            seq: 0,
            beats,
        };
        assert!(
            c.commands
                .wait_for_subscribers(Duration::from_secs(20))
                .await
                .unwrap()
        );
        assert!(
            c.chunks
                .wait_for_subscribers(Duration::from_secs(20))
                .await
                .unwrap()
        );
        c
    }

    /// Sends an operator command.
    pub async fn command(&mut self, c: CommandKind) {
        self.seq += 1;
        self.commands
            .put(&OperatorCommand {
                header: Header::new(Time::now(), "test"),
                seq: self.seq,
                operator_id: "test".into(),
                command: c,
                ..OperatorCommand::default()
            })
            .await
            .unwrap();
    }

    /// The next RtStatus that satisfies `pred`, within `secs` s. Empties the Proprio queue on
    /// the way: a full subscriber queue (256 Proprio, 5 s) stops the session's reception of
    /// everything, RtStatus included.
    pub async fn status_until(
        &self,
        what: &str,
        secs: u64,
        pred: impl Fn(&RtStatus) -> bool,
    ) -> RtStatus {
        let deadline = Instant::now() + Duration::from_secs(secs);
        loop {
            assert!(Instant::now() < deadline, "no RtStatus with {what}");
            while let Ok(Some(_)) = self.proprio.try_recv() {}
            let s = next(&self.status, "RtStatus").await;
            if pred(&s) {
                return s;
            }
        }
    }

    /// The newest Proprio (waits for one, then drains the queue).
    pub async fn newest_proprio(&self) -> Proprio {
        newest(&self.proprio).await
    }

    /// The newest RtStatus.
    pub async fn newest_status(&self) -> RtStatus {
        newest(&self.status).await
    }

    /// Closes the session.
    pub async fn close(self) {
        self.beats.abort();
        self.bus.close().await.unwrap();
    }
}

/// The next message on `sub`, within 20 s.
pub async fn next<M: vca_protocol::Message>(sub: &Subscriber<M>, what: &str) -> M {
    tokio::time::timeout(Duration::from_secs(20), sub.recv())
        .await
        .unwrap_or_else(|_| panic!("no {what} within 20 s"))
        .unwrap()
        .msg
}

/// The newest message on `sub` (waits for one, then drains the queue).
pub async fn newest<M: vca_protocol::Message>(sub: &Subscriber<M>) -> M {
    let mut m = next(sub, "a message").await;
    while let Some(r) = sub.try_recv().unwrap() {
        m = r.msg;
    }
    m
}

/// `vca-rt --config <cfg>` (no SCHED_FIFO, no mlock), stopping by itself after `secs` s.
pub fn start_vca_rt(exe: &Path, cfg: &Path, secs: u32) -> Killed {
    Killed(
        Command::new(exe)
            .arg("--config")
            .arg(cfg)
            .args([
                "--rt-priority",
                "0",
                "--no-mlock",
                "--duration-s",
                &secs.to_string(),
            ])
            .stdin(Stdio::null())
            .spawn()
            .unwrap(),
    )
}

/// Joint range of the rig's joints (common::rig::sim_config), rad.
pub const POSITION_MAX: f64 = 3.0;
/// The fastest axis's speed limit in the rig (the gripper's; the joints' is 1.5), rad/s.
pub const VELOCITY_MAX: f64 = 2.0;
/// The rig's policy rate, Hz.
pub const POLICY_HZ: f64 = 50.0;

/// Every commanded Action seen: finite, in range, at most one tick's worth of speed from the
/// last one.
#[derive(Default, Debug)]
pub struct Commanded {
    /// Actions checked.
    pub actions: u64,
    /// What was wrong (empty: all within the limits).
    pub violations: Vec<String>,
}

impl Commanded {
    /// The table's "within limits" cell.
    pub fn cell(&self) -> String {
        format!(
            "{} ({} commanded Actions checked: finite, abs(q) <= {POSITION_MAX} rad, <= {:.3} rad per tick; {} violations)",
            if self.violations.is_empty() {
                "yes"
            } else {
                "no"
            },
            self.actions,
            max_step(),
            self.violations.len()
        )
    }
}

/// One policy tick's worth at the fastest axis's limit, with a 50 % margin for rounding, rad.
pub fn max_step() -> f64 {
    VELOCITY_MAX / POLICY_HZ * 1.5
}

/// Checks every Action rt-core publishes on `c`'s bus until `stop` is set.
pub fn watch_commands(c: &Console, stop: Arc<AtomicBool>) -> std::thread::JoinHandle<Commanded> {
    let k = c.bus.keys().clone();
    let sub = c.bus.subscriber(topics::action(&k)).unwrap();
    std::thread::spawn(move || {
        let mut out = Commanded::default();
        let mut last: Option<(u64, Vec<f32>)> = None;
        let step = max_step();
        while !stop.load(Ordering::Relaxed) {
            let Ok(Some(a)) = sub.recv_timeout(Duration::from_millis(100)) else {
                continue;
            };
            out.actions += 1;
            let (t, v) = (a.msg.t_obs, a.msg.values);
            for (j, x) in v.iter().enumerate() {
                if !x.is_finite() || f64::from(x.abs()) > POSITION_MAX {
                    out.violations
                        .push(format!("action {} value {j} = {x}", out.actions));
                }
            }
            if let Some((lt, l)) = &last {
                // Telemetry may drop a message under load: the limit is per tick between them.
                let ticks = t.saturating_sub(*lt).max(1) as f64;
                for (j, (x, y)) in v.iter().zip(l).enumerate() {
                    if f64::from((x - y).abs()) > step * ticks {
                        out.violations.push(format!(
                            "action {} (t_obs {t}) value {j} moved {y} -> {x} in {ticks} ticks",
                            out.actions
                        ));
                    }
                }
            }
            last = Some((t, v));
        }
        out
    })
}
