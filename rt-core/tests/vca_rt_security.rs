//! The secure deployment against the running binary: `vca-rt` listening on zenoh over TLS with
//! mutual TLS and access control (`[zenoh.tls]`, `[zenoh.access]`), the drives of each arm in
//! their own `vca-sim-drives` process, certificates made by `scripts/gen-certs` in the test.
//! Every peer below sends the same things all the time: console heartbeats, Enable, Home and
//! EStop commands, worker health reports and chunks that would move every joint by 0.5 rad:
//! - a peer without a certificate and one with a certificate of another CA never link;
//! - a peer with a certificate of the robot's CA but the common name `vca-intruder` links, reads
//!   the telemetry, and moves nothing: `vca-rt` stays Disabled (no operator, no worker), then
//!   Idle at home with no chunk accepted or even rejected (none arrived), and its EStop is
//!   dropped too;
//! - the console's certificate enables and homes the arms, the worker's certificate makes them
//!   execute chunks, the worker's commands are dropped, the console's EStop latches.

mod common;
use common::cross::{DrivesProcess, Killed, free_port, newest, next, start_vca_rt};

use std::path::Path;
use std::process::Command;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use vca_bus::{Bus, BusConfig, Subscriber, TlsSection, topics};
use vca_hw_drivers::can::UdpHub;
use vca_protocol::msg::*;

/// Both arms' home (as in vca_rt_faults.rs).
const HOME: [f64; 7] = [0.3, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0];
const ROBOT: &str = "sim_pair";

fn gen_certs(dir: &Path, names: &[&str]) {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scripts/gen-certs");
    let out = Command::new(&script)
        .arg(dir)
        .args(names)
        .output()
        .expect("running scripts/gen-certs (needs bash and openssl)");
    assert!(
        out.status.success(),
        "scripts/gen-certs: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// Mutual TLS trusting `ca`'s CA and showing certificate `name` of `certs` (none: `None`).
fn tls(ca: &Path, certs: &Path, name: Option<&str>) -> TlsSection {
    let file = |ext: &str| name.map(|n| certs.join(format!("{n}.{ext}")));
    TlsSection {
        root_ca_certificate: ca.join("ca.pem"),
        certificate: file("pem"),
        private_key: file("key"),
        mtls: name.is_some(),
        verify_name_on_connect: true,
        identities: Default::default(),
    }
}

async fn join(port: u16, tls: TlsSection) -> Bus {
    let cfg = BusConfig::loopback(ROBOT, &[], &[format!("tls/127.0.0.1:{port}")])
        .unwrap()
        .with_tls(tls);
    Bus::open(&cfg).await.unwrap()
}

/// What a peer keeps sending every 100 ms while its flags are set.
#[derive(Clone, Default)]
struct Sends {
    heartbeats: Arc<AtomicBool>,
    health: Arc<AtomicBool>,
    chunks: Arc<AtomicBool>,
    commands: Arc<AtomicBool>,
}

/// Heartbeats, `commands` (each one per period), health and chunks towards `target(t, j)`.
fn sender(
    bus: &Bus,
    who: &'static str,
    sends: Sends,
    commands: Vec<CommandKind>,
    target: fn(u64, usize) -> f32,
) -> tokio::task::JoinHandle<()> {
    let k = bus.keys().clone();
    let command_pub = bus.publisher(topics::command(&k)).unwrap();
    let health_pub = bus.publisher(topics::worker_health(&k)).unwrap();
    let chunk_pub = bus.publisher(topics::chunk(&k)).unwrap();
    let proprio = bus.subscriber(topics::proprio(&k)).unwrap();
    tokio::spawn(async move {
        let (mut seq, mut chunk_seq, mut t_obs) = (0u64, 0u64, None);
        loop {
            while let Ok(Some(p)) = proprio.try_recv() {
                t_obs = Some(p.msg.t_obs);
            }
            let mut kinds = Vec::new();
            if sends.heartbeats.load(Ordering::Relaxed) {
                kinds.push(CommandKind::Heartbeat);
            }
            if sends.commands.load(Ordering::Relaxed) {
                kinds.extend(commands.iter().copied());
            }
            for command in kinds {
                seq += 1;
                let c = OperatorCommand {
                    header: Header::new(Time::now(), who),
                    seq,
                    operator_id: who.into(),
                    command,
                    ..OperatorCommand::default()
                };
                let _ = command_pub.put(&c).await;
            }
            if sends.health.load(Ordering::Relaxed) {
                let h = WorkerHealth {
                    header: Header::new(Time::now(), who),
                    ..WorkerHealth::default()
                };
                let _ = health_pub.put(&h).await;
            }
            if let (true, Some(t)) = (sends.chunks.load(Ordering::Relaxed), t_obs) {
                chunk_seq += 1;
                let mut c = common::chunk(chunk_seq, t, 50, 14, target);
                c.header = Header::new(Time::now(), who);
                let _ = chunk_pub.put(&c).await;
            }
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
    })
}

/// Every joint 0.5 rad away from home: executed, the arms would move at once.
fn away(_t: u64, j: usize) -> f32 {
    (HOME[j % 7] + if j % 7 == 6 { -0.5 } else { 0.5 }) as f32
}

/// The left shoulder pan swinging around home, the rest at home.
fn swing(t: u64, j: usize) -> f32 {
    let phase = 2.0 * std::f64::consts::PI * t as f64 / 150.0;
    (HOME[j % 7] + if j == 0 { 0.25 * phase.sin() } else { 0.0 }) as f32
}

async fn status_until(
    s: &Subscriber<RtStatus>,
    what: &str,
    secs: u64,
    pred: impl Fn(&RtStatus) -> bool,
) -> RtStatus {
    let deadline = Instant::now() + Duration::from_secs(secs);
    loop {
        assert!(Instant::now() < deadline, "no RtStatus with {what}");
        let st = next(s, "RtStatus").await;
        if pred(&st) {
            return st;
        }
    }
}

/// The next `n` RtStatus (5 Hz) all satisfy `pred`.
async fn statuses_all(
    s: &Subscriber<RtStatus>,
    what: &str,
    n: usize,
    pred: impl Fn(&RtStatus) -> bool,
) {
    for _ in 0..n {
        let st = next(s, "RtStatus").await;
        assert!(pred(&st), "{what}: {st:?}");
    }
}

fn at_home(p: &Proprio) -> bool {
    p.joint_positions
        .iter()
        .enumerate()
        .all(|(i, q)| (q - HOME[i % 7]).abs() < 0.02)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn only_the_console_and_worker_certificates_move_the_arms() {
    let dir = tempfile::tempdir().unwrap();
    let (ours, theirs) = (dir.path().join("ours"), dir.path().join("theirs"));
    gen_certs(
        &ours,
        &["vca-rt", "vca-worker", "vca-console", "vca-intruder"],
    );
    gen_certs(&theirs, &["vca-console", "vca-worker"]);

    let hubs: Vec<UdpHub> = (0..2)
        .map(|_| UdpHub::bind(common::sim_arm::any()).unwrap())
        .collect();
    let _drives = [
        DrivesProcess::start(hubs[0].local_addr(), "left"),
        DrivesProcess::start(hubs[1].local_addr(), "right"),
    ];
    let port = free_port();
    // vca-rt's certificate by its program name; the common names of each role.
    // Generous drive watchdogs: this test runs many TLS peers on a loaded machine, and what it
    // checks is who may command, not the drives' timing (vca_rt_faults.rs does that).
    let security = "[watchdogs]\nworker_heartbeat_ms = 1000\ndrive_feedback_ms = 500\n\
                    drive_heartbeat_ms = 1000\n\
                    [zenoh.tls]\nroot_ca_certificate = \"ours/ca.pem\"\nmtls = true\n\
                    [zenoh.tls.identities.vca-rt]\ncertificate = \"ours/vca-rt.pem\"\n\
                    private_key = \"ours/vca-rt.key\"\n\
                    [zenoh.access]\nenabled = true\nworker = [\"vca-worker\"]\n\
                    console = [\"vca-console\"]\ncontroller = [\"vca-rt\"]\n";
    let text = common::rig::sim_config(
        [hubs[0].local_addr(), hubs[1].local_addr()],
        port,
        &HOME,
        &format!("[safety]\ntable_z = -0.6\nworkspace_min = [-1.2, -1.2, -0.7]\n{security}"),
    )
    .replace(
        &format!("tcp/127.0.0.1:{port}"),
        &format!("tls/127.0.0.1:{port}"),
    );
    let cfg = dir.path().join("robot.toml");
    std::fs::write(&cfg, text).unwrap();
    let _rt: Killed = start_vca_rt(Path::new(env!("CARGO_BIN_EXE_vca-rt")), &cfg, 90);

    // Every intruder sends everything, all the time.
    let everything = [CommandKind::Enable, CommandKind::Home, CommandKind::EStop];
    let all_on = || {
        let s = Sends::default();
        for f in [&s.heartbeats, &s.health, &s.chunks, &s.commands] {
            f.store(true, Ordering::Relaxed);
        }
        s
    };
    let no_cert = join(port, tls(&ours, &ours, None)).await;
    let other_ca = join(port, tls(&ours, &theirs, Some("vca-console"))).await;
    let intruder = join(port, tls(&ours, &ours, Some("vca-intruder"))).await;
    let _attacks: Vec<_> = [
        (&no_cert, "no-cert"),
        (&other_ca, "other-ca"),
        (&intruder, "intruder"),
    ]
    .into_iter()
    .map(|(b, who)| sender(b, who, all_on(), everything.to_vec(), away))
    .collect();

    let console = join(port, tls(&ours, &ours, Some("vca-console"))).await;
    let worker = join(port, tls(&ours, &ours, Some("vca-worker"))).await;
    let k = console.keys().clone();
    let status = console.subscriber(topics::status(&k)).unwrap();
    let (console_sends, worker_sends) = (Sends::default(), Sends::default());
    let _console_task = sender(
        &console,
        "console",
        console_sends.clone(),
        vec![CommandKind::Enable],
        swing,
    );
    let _worker_task = sender(
        &worker,
        "worker",
        worker_sends.clone(),
        vec![CommandKind::EStop],
        swing,
    );

    // The intruder reads the telemetry (anyone may), the strangers reach no one.
    let seen = intruder.subscriber(topics::status(&k)).unwrap();
    next(&seen, "RtStatus at the intruder").await;
    // (A subscriber left undrained would stall its session's receiving once its queue is full.)
    drop(seen);
    for (who, b) in [("no certificate", &no_cert), ("another CA", &other_ca)] {
        let p = b.publisher(topics::command(&k)).unwrap();
        assert!(
            !p.wait_for_subscribers(Duration::from_secs(2))
                .await
                .unwrap(),
            "a peer with {who} linked to vca-rt"
        );
    }

    // Disabled whatever the intruders send: no operator, no worker, nothing received.
    status_until(&status, "Disabled", 20, |s| s.state == RtState::Disabled).await;
    statuses_all(
        &status,
        "the intruders' commands and chunks were dropped",
        10,
        |s| {
            s.state == RtState::Disabled
                && !s.operator_present
                && !s.worker_alive
                && s.chunks_accepted == 0
                && s.rejected == RejectionCounters::default()
        },
    )
    .await;

    // The console's certificate: heartbeats and Enable work (then only heartbeats).
    console_sends.heartbeats.store(true, Ordering::Relaxed);
    console_sends.commands.store(true, Ordering::Relaxed);
    status_until(&status, "Homing", 15, |s| s.state == RtState::Homing).await;
    console_sends.commands.store(false, Ordering::Relaxed);
    status_until(&status, "Idle at home", 25, |s| s.state == RtState::Idle).await;
    // The worker's health arrives; the intruders' chunks and EStops still do not.
    worker_sends.health.store(true, Ordering::Relaxed);
    status_until(&status, "worker alive", 5, |s| s.worker_alive).await;
    statuses_all(
        &status,
        "Idle, no intruder chunk or EStop arrived",
        10,
        |s| {
            s.state == RtState::Idle
                && s.operator_present
                && s.chunks_accepted == 0
                && s.rejected == RejectionCounters::default()
        },
    )
    .await;
    let proprio = console.subscriber(topics::proprio(&k)).unwrap();
    let p = newest(&proprio).await;
    assert!(at_home(&p), "the arms moved: {:?}", p.joint_positions);

    // The worker's certificate: its chunks are executed; its commands are not.
    worker_sends.chunks.store(true, Ordering::Relaxed);
    let executing = status_until(&status, "Executing", 10, |s| s.state == RtState::Executing).await;
    assert!(executing.chunks_accepted > 0);
    worker_sends.commands.store(true, Ordering::Relaxed);
    statuses_all(&status, "the worker's EStop was dropped", 10, |s| {
        s.state == RtState::Executing
    })
    .await;
    worker_sends.commands.store(false, Ordering::Relaxed);
    while let Ok(Some(_)) = proprio.try_recv() {}
    let moved = newest(&proprio).await;
    assert!(
        (moved.joint_positions[0] - HOME[0]).abs() < 0.3
            && moved.joint_positions[1..7]
                .iter()
                .enumerate()
                .all(|(i, q)| (q - HOME[i + 1]).abs() < 0.02),
        "only the left pan swings, within the chunks: {:?}",
        moved.joint_positions
    );

    // The console's EStop latches.
    let estop = Sends::default();
    let _console_estop = sender(
        &console,
        "console",
        estop.clone(),
        vec![CommandKind::EStop],
        swing,
    );
    estop.commands.store(true, Ordering::Relaxed);
    let s = status_until(&status, "EStop from the console", 5, |s| {
        s.state == RtState::EStop
    })
    .await;
    assert_eq!(s.estop_source, EStopSource::Operator);
    // Rows of `scripts/faults`' summary table.
    for (fault, observed) in [
        (
            "zenoh peer without a certificate / with another CA's, sending commands and chunks",
            "never linked (no subscriber matched); vca-rt stayed Disabled",
        ),
        (
            "zenoh peer with a valid certificate, wrong common name, sending Enable/Home/EStop, health, chunks",
            "all dropped by the ACL: Disabled, then Idle at home, 0 chunks accepted or rejected, its EStop ignored",
        ),
        (
            "the worker's certificate sending an EStop command",
            "dropped: kept executing; the console's EStop latched",
        ),
    ] {
        println!(
            "FAULT|{fault}|refused; the arms move only on the console's and worker's certificates|{observed}|yes (nothing executed but the worker's chunks)|none (nothing recorded)"
        );
    }
}
