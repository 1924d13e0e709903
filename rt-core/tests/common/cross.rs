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
