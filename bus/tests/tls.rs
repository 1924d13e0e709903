//! zenoh over TLS with mutual TLS and access control, with certificates made in the test by
//! `scripts/gen-certs` (openssl):
//! - two processes with certificates of the robot's CA talk over `tls/`;
//! - a peer without a certificate, or with one of another CA, is refused: nothing it publishes
//!   ever matches a subscriber of the listener;
//! - with `[zenoh.access]`, a peer with a valid certificate but the wrong common name cannot
//!   publish chunks or commands (nor on a wildcard key that covers them); the right ones can.

use std::net::TcpListener;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use vca_bus::{AccessSection, Bus, BusConfig, Publisher, Subscriber, TlsSection, topics};
use vca_protocol::msg::{ActionChunk, CommandKind, Header, OperatorCommand, Time};
use vca_protocol::{encode, sample, version};

fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

struct Killed(Child);
impl Drop for Killed {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Runs `scripts/gen-certs DIR NAME...` (a CA in DIR, one certificate per name).
fn gen_certs(dir: &Path, names: &[&str]) {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scripts/gen-certs");
    let out = Command::new(&script)
        .arg(dir)
        .args(names)
        .output()
        .expect("running scripts/gen-certs (needs bash and openssl)");
    assert!(
        out.status.success(),
        "scripts/gen-certs failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// `[zenoh.tls]` with mutual TLS: CA of `ca_dir`, certificate `name` of `cert_dir`.
fn tls(ca_dir: &Path, cert_dir: &Path, name: Option<&str>) -> TlsSection {
    let id = |ext: &str| name.map(|n| cert_dir.join(format!("{n}.{ext}")));
    TlsSection {
        root_ca_certificate: ca_dir.join("ca.pem"),
        certificate: id("pem"),
        private_key: id("key"),
        mtls: true,
        verify_name_on_connect: true,
        identities: Default::default(),
    }
}

fn peer(robot: &str, listen: &[String], connect: &[String], tls: TlsSection) -> BusConfig {
    BusConfig::loopback(robot, listen, connect)
        .unwrap()
        .with_tls(tls)
}

struct Dirs {
    _tmp: tempfile::TempDir,
    ours: PathBuf,
    theirs: PathBuf,
}

/// The robot's CA with `vca-rt`, `vca-worker`, `vca-console`, `vca-intruder`; another CA with
/// its own `vca-worker` and `vca-console`.
fn certificates() -> Dirs {
    let tmp = tempfile::tempdir().unwrap();
    let ours = tmp.path().join("ours");
    let theirs = tmp.path().join("theirs");
    gen_certs(
        &ours,
        &["vca-rt", "vca-worker", "vca-console", "vca-intruder"],
    );
    gen_certs(&theirs, &["vca-worker", "vca-console"]);
    Dirs {
        _tmp: tmp,
        ours,
        theirs,
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn two_processes_talk_over_mutual_tls_and_strangers_are_refused() {
    let d = certificates();
    let port = free_port();
    let endpoint = format!("tls/127.0.0.1:{port}");
    // The answering process: its own config file, certificates relative to it, picked by
    // program name (vca-ping).
    let config = d.ours.join("robot.toml");
    std::fs::write(
        &config,
        format!(
            "[robot]\nname = \"tls_robot\"\n[zenoh]\nlisten = [\"{endpoint}\"]\n\
             [zenoh.tls]\nroot_ca_certificate = \"ca.pem\"\n\
             [zenoh.tls.identities.vca-ping]\ncertificate = \"vca-rt.pem\"\n\
             private_key = \"vca-rt.key\"\n"
        ),
    )
    .unwrap();
    let _pong = Killed(
        Command::new(env!("CARGO_BIN_EXE_vca-ping"))
            .arg("--config")
            .arg(&config)
            .arg("--pong")
            .stdin(Stdio::null())
            .spawn()
            .unwrap(),
    );

    // A stranger without a certificate and one with a certificate of another CA (trusting ours,
    // so that it is the listener that says no): the listener
    // refuses both links, so their pings never match its subscriber.
    let no_cert = Bus::open(&peer(
        "tls_robot",
        &[],
        std::slice::from_ref(&endpoint),
        TlsSection {
            mtls: false,
            ..tls(&d.ours, &d.ours, None)
        },
    ))
    .await
    .unwrap();
    let other_ca = Bus::open(&peer(
        "tls_robot",
        &[],
        std::slice::from_ref(&endpoint),
        tls(&d.ours, &d.theirs, Some("vca-worker")),
    ))
    .await
    .unwrap();

    // The robot's own worker: a full round trip over TLS.
    let bus = Bus::open(&peer(
        "tls_robot",
        &[],
        std::slice::from_ref(&endpoint),
        tls(&d.ours, &d.ours, Some("vca-worker")),
    ))
    .await
    .unwrap();
    let pinger = bus.clone();
    let trips = tokio::task::spawn_blocking(move || {
        vca_bus::ping::ping(
            &pinger,
            sample::action_chunk(100, 14),
            100,
            10,
            Duration::from_secs(20),
            Duration::from_secs(20),
        )
    })
    .await
    .unwrap()
    .unwrap();
    assert_eq!(trips.samples_us.len(), 100);
    println!(
        "zenoh_tls_roundtrip_action_chunk_k100_d14_p50 {:.0} us",
        trips.percentile(50.0)
    );

    // By now the pong side listens and answers; the strangers still reach no one.
    for (who, stranger) in [("no certificate", &no_cert), ("another CA", &other_ca)] {
        let p = stranger
            .publisher(topics::diag_ping(stranger.keys()))
            .unwrap();
        assert!(
            !p.wait_for_subscribers(Duration::from_secs(2))
                .await
                .unwrap(),
            "a peer with {who} linked to the listener"
        );
    }
    bus.close().await.unwrap();
}

/// Puts `msg` `n` times, then a mask-free marker on the open diagnostics key, through the same
/// link: when the marker arrived, whatever the ACL let through of the rest has arrived too.
async fn send_then_mark<M: vca_protocol::Message>(
    p: &Publisher<M>,
    msg: &M,
    n: usize,
    marker: &Publisher<ActionChunk>,
    id: u64,
) {
    for _ in 0..n {
        p.put(msg).await.unwrap();
    }
    let mut m = sample::action_chunk(1, 1);
    m.seq = id;
    marker.put(&m).await.unwrap();
}

async fn wait_marker(s: &Subscriber<ActionChunk>, id: u64) {
    let deadline = tokio::time::Instant::now() + Duration::from_secs(20);
    loop {
        let r = tokio::time::timeout_at(deadline, s.recv())
            .await
            .unwrap_or_else(|_| panic!("marker {id} never arrived"))
            .unwrap();
        if r.msg.seq == id {
            return;
        }
    }
}

fn drain<M: vca_protocol::Message>(s: &Subscriber<M>) -> usize {
    let mut n = 0;
    while let Ok(Some(_)) = s.try_recv() {
        n += 1;
    }
    n
}

fn command() -> OperatorCommand {
    OperatorCommand {
        header: Header::new(Time::now(), "test"),
        seq: 1,
        operator_id: "test".into(),
        command: CommandKind::Enable,
        ..OperatorCommand::default()
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn access_control_lets_only_the_worker_send_chunks_and_only_the_console_commands() {
    let d = certificates();
    let endpoint = format!("tls/127.0.0.1:{}", free_port());
    let access = AccessSection {
        enabled: true,
        worker: vec!["vca-worker".into()],
        console: vec!["vca-console".into()],
        ..AccessSection::default()
    };
    let mut controller = peer(
        "acl_robot",
        std::slice::from_ref(&endpoint),
        &[],
        tls(&d.ours, &d.ours, Some("vca-rt")),
    );
    controller.zenoh.access = access.clone();
    let rt = Bus::open(&controller).await.unwrap();
    let k = rt.keys().clone();
    let chunks = rt.subscriber(topics::chunk(&k)).unwrap();
    let commands = rt.subscriber(topics::command(&k)).unwrap();
    let markers = rt.subscriber(topics::diag_ping(&k)).unwrap();

    let join = |name: &str| {
        peer(
            "acl_robot",
            &[],
            std::slice::from_ref(&endpoint),
            tls(&d.ours, &d.ours, Some(name)),
        )
    };
    let mut marker_id = 0;
    let chunk = sample::action_chunk(10, 14);
    for (name, chunks_pass, commands_pass) in [
        ("vca-intruder", false, false),
        ("vca-worker", true, false),
        ("vca-console", false, true),
    ] {
        let b = Bus::open(&join(name)).await.unwrap();
        let cp = b.publisher(topics::chunk(&k)).unwrap();
        let mp = b.publisher(topics::command(&k)).unwrap();
        let marker = b.publisher(topics::diag_ping(&k)).unwrap();
        assert!(
            marker
                .wait_for_subscribers(Duration::from_secs(20))
                .await
                .unwrap(),
            "{name} never linked"
        );
        // The subscribers' declarations reach every peer, whatever it may publish.
        assert!(
            cp.wait_for_subscribers(Duration::from_secs(5))
                .await
                .unwrap()
        );
        assert!(
            mp.wait_for_subscribers(Duration::from_secs(5))
                .await
                .unwrap()
        );

        marker_id += 1;
        send_then_mark(&cp, &chunk, 5, &marker, marker_id).await;
        send_then_mark(&mp, &command(), 5, &marker, marker_id + 100).await;
        // A put on a wildcard key covering chunk and command: without the ACL it would reach
        // both subscribers (checked below on a plain link).
        b.session()
            .put(format!("vca/{}/*", k.robot()), encode(&chunk).unwrap())
            .attachment(version::tag("vca_msgs/msg/ActionChunk"))
            .await
            .unwrap();
        send_then_mark(&cp, &chunk, 0, &marker, marker_id + 200).await;
        wait_marker(&markers, marker_id).await;
        wait_marker(&markers, marker_id + 100).await;
        wait_marker(&markers, marker_id + 200).await;
        let (got_chunks, got_commands) = (drain(&chunks), drain(&commands));
        assert_eq!(
            got_chunks,
            if chunks_pass { 5 } else { 0 },
            "chunks from {name}"
        );
        assert_eq!(
            got_commands,
            if commands_pass { 5 } else { 0 },
            "commands from {name}"
        );
        b.close().await.unwrap();
    }
    rt.close().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn without_access_control_a_wildcard_put_reaches_the_chunk_subscriber() {
    // Why the generated rules deny every key not listed instead of only the control keys.
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let a = Bus::open(
        &BusConfig::loopback("open_robot", std::slice::from_ref(&endpoint), &[]).unwrap(),
    )
    .await
    .unwrap();
    let b = Bus::open(&BusConfig::loopback("open_robot", &[], &[endpoint]).unwrap())
        .await
        .unwrap();
    let k = a.keys().clone();
    let chunks = a.subscriber(topics::chunk(&k)).unwrap();
    let probe = b.publisher(topics::chunk(&k)).unwrap();
    assert!(
        probe
            .wait_for_subscribers(Duration::from_secs(20))
            .await
            .unwrap()
    );
    let chunk = sample::action_chunk(10, 14);
    b.session()
        .put(format!("vca/{}/*", k.robot()), encode(&chunk).unwrap())
        .attachment(version::tag("vca_msgs/msg/ActionChunk"))
        .await
        .unwrap();
    let got = tokio::time::timeout(Duration::from_secs(20), chunks.recv())
        .await
        .expect("the wildcard put never arrived")
        .unwrap();
    assert_eq!(got.msg, chunk);
    a.close().await.unwrap();
    b.close().await.unwrap();
}
