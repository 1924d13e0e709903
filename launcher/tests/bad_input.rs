//! Every process of the demo survives bad input from the network: an independent zenoh client
//! joins a running `vca demo` (drives, vca-rt, vca-sim-scene, the console, the launcher) and
//! sends every kind of bad message (undecodable, another protocol version, another type, a
//! field out of range, a non-finite value, an oversized length, and a Prompt of class 200) on
//! every topic they subscribe to. Afterwards every process still does its job: the console
//! serves its stats, vca-sim-scene answers a good click and the expert sorts the block through
//! rt-core, the launcher keeps reporting rt-core's status and ends the demo normally, and
//! rt-core counted the bad chunks by reason.

mod common;

use std::io::{BufRead, BufReader, Read, Write};
use std::process::{Command, Stdio};
use std::sync::mpsc::{Receiver, channel};
use std::time::{Duration, Instant};

use common::bad::{Bad, bad_messages};
use common::{click, click_point, needs_handover, scene_for, siblings_built, sim_config};
use vca_bus::{Bus, BusConfig, Publisher, topics};
use vca_protocol::Message;
use vca_protocol::msg::{
    ActionChunk, ActionSpace, Header, Image, Masks, OperatorCommand, Prompt, Proprio, RtStatus,
    Time, WorkerHealth,
};

fn header(frame: &str) -> Header {
    Header::new(Time::now(), frame)
}

/// The next line of `lines` that starts with `prefix`, within `timeout`; every line read is
/// appended to `log`.
fn wait_line(
    lines: &Receiver<String>,
    log: &mut Vec<String>,
    prefix: &str,
    timeout: Duration,
) -> Option<String> {
    let deadline = Instant::now() + timeout;
    while let Some(left) = deadline.checked_duration_since(Instant::now()) {
        let Ok(l) = lines.recv_timeout(left) else {
            return None;
        };
        log.push(l.clone());
        if l.starts_with(prefix) {
            return Some(l);
        }
    }
    None
}

/// `GET path` on `host:port`: the status code.
fn http_get(addr: &str, path: &str) -> u16 {
    let mut s = std::net::TcpStream::connect(addr).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    write!(
        s,
        "GET {path} HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n\r\n"
    )
    .unwrap();
    let mut reply = String::new();
    let _ = s.read_to_string(&mut reply);
    reply
        .split_whitespace()
        .nth(1)
        .and_then(|c| c.parse().ok())
        .unwrap_or(0)
}

/// Sends every bad message of `bads` on `publisher` (three times each: delivery is best effort
/// for some topics); returns how many kinds were sent.
async fn send_all<M: Message>(publisher: &Publisher<M>, bads: &[Bad]) -> usize {
    assert!(
        publisher
            .wait_for_subscribers(Duration::from_secs(20))
            .await
            .unwrap(),
        "nobody subscribes to {}",
        publisher.key()
    );
    for _ in 0..3 {
        for b in bads {
            publisher
                .put_raw_for_tests(b.payload.clone(), b.tag.clone())
                .await
                .unwrap();
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    bads.len()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_process_of_the_demo_survives_every_kind_of_bad_message() {
    siblings_built(&["vca-rt", "vca-sim-drives", "vca-sim-scene", "vca-console"]);
    let dir = tempfile::tempdir().unwrap();
    let config = sim_config(dir.path());
    let mut scene = scene_for(&config, 1);
    let target = scene
        .objects
        .iter()
        .map(|o| o.id)
        .find(|&id| !needs_handover(&scene, id))
        .unwrap();
    let (x, y) = click_point(&mut scene, target);

    let mut demo = Command::new(env!("CARGO_BIN_EXE_vca"))
        .arg("demo")
        .arg("--config")
        .arg(&config)
        .args(["--seed", "1", "--fps", "2", "--duration-s", "150"])
        .args(["--console-bind", "127.0.0.1:0", "--exit-after-place"])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let (tx, lines) = channel();
    let stdout = demo.stdout.take().unwrap();
    let reader = std::thread::spawn(move || {
        for l in BufReader::new(stdout).lines().map_while(Result::ok) {
            let _ = tx.send(l);
        }
    });
    let mut log = Vec::new();
    let console = wait_line(
        &lines,
        &mut log,
        "console: http://",
        Duration::from_secs(90),
    )
    .unwrap_or_else(|| panic!("no console URL:\n{}", log.join("\n")));
    let console = console
        .trim_start_matches("console: http://")
        .trim_end_matches('/')
        .to_owned();
    wait_line(&lines, &mut log, "running:", Duration::from_secs(90))
        .unwrap_or_else(|| panic!("the demo did not come up:\n{}", log.join("\n")));

    // An independent client, joined as the CLIs join.
    let mut bus_cfg = BusConfig::load(&config).unwrap();
    bus_cfg.zenoh.connect = std::mem::take(&mut bus_cfg.zenoh.listen);
    bus_cfg.zenoh.listen = vec!["tcp/127.0.0.1:0".into()];
    let bus = Bus::open(&bus_cfg).await.unwrap();
    let k = bus.keys().clone();

    let prompt = click(1, x, y);
    let proprio = Proprio {
        header: header("robot"),
        t_obs: 1,
        num_arms: 2,
        state: vec![0.0; 29],
        joint_positions: vec![0.0; 14],
        joint_velocities: vec![],
    };
    let chunk = ActionChunk {
        header: header("robot"),
        seq: 1_000_000,
        t_obs: 0,
        policy_rate_hz: 50.0,
        length: 1,
        dim: 14,
        action_space: ActionSpace::JointPositions,
        actions: vec![0.0; 14],
        model_id: "bad-client".into(),
        inference_time_us: 0,
        handover: false,
    };
    let image = Image {
        header: header("head"),
        height: 2,
        width: 2,
        encoding: "rgb8".into(),
        is_bigendian: 0,
        step: 6,
        data: vec![0; 12],
    };
    let mut kinds = 0;
    let p = bus.publisher(topics::prompt(&k)).unwrap();
    let bads = bad_messages(
        &prompt,
        Some(|m: &mut Prompt| m.points[0].x = f32::NAN),
        &[("class_id_200", |m: &mut Prompt| m.class_id = 200)],
    );
    kinds += send_all(&p, &bads).await;
    let p = bus.publisher(topics::proprio(&k)).unwrap();
    let bads = bad_messages(&proprio, Some(|m: &mut Proprio| m.state[0] = f32::NAN), &[]);
    kinds += send_all(&p, &bads).await;
    let p = bus.publisher(topics::status(&k)).unwrap();
    let status = RtStatus {
        header: header("robot"),
        ..RtStatus::default()
    };
    let bads = bad_messages(
        &status,
        Some(|m: &mut RtStatus| m.chunk_age_ms = f32::NAN),
        &[],
    );
    kinds += send_all(&p, &bads).await;
    let p = bus.publisher(topics::worker_health(&k)).unwrap();
    let health = WorkerHealth {
        header: header("bad-client"),
        ..WorkerHealth::default()
    };
    let bads = bad_messages(
        &health,
        Some(|m: &mut WorkerHealth| m.input_skew_ms = f32::NAN),
        &[],
    );
    kinds += send_all(&p, &bads).await;
    let p = bus.publisher(topics::command(&k)).unwrap();
    let command = OperatorCommand {
        header: header("bad-client"),
        ..OperatorCommand::default()
    };
    kinds += send_all(&p, &bad_messages(&command, None, &[])).await;
    let p = bus.publisher(topics::chunk(&k)).unwrap();
    let bads = bad_messages(
        &chunk,
        Some(|m: &mut ActionChunk| m.actions[0] = f32::NAN),
        &[("policy_rate_0", |m: &mut ActionChunk| {
            m.policy_rate_hz = 0.0
        })],
    );
    kinds += send_all(&p, &bads).await;
    let p = bus.publisher(topics::masks(&k)).unwrap();
    let masks = Masks {
        header: header("head"),
        ..Masks::default()
    };
    kinds += send_all(&p, &bad_messages(&masks, None, &[])).await;
    let p = bus
        .publisher(topics::camera_raw(&k, "head").unwrap())
        .unwrap();
    let bads = bad_messages(
        &image,
        None,
        &[("is_bigendian_2", |m: &mut Image| m.is_bigendian = 2)],
    );
    kinds += send_all(&p, &bads).await;
    assert!(kinds >= 45, "{kinds} kinds of bad message sent");
    tokio::time::sleep(Duration::from_secs(2)).await;

    // Still there: the console serves, every process runs, the launcher reports status.
    assert_eq!(http_get(&console, "/api/stats"), 200, "the console's stats");
    assert!(
        demo.try_wait().unwrap().is_none(),
        "the demo ended after the bad messages:\n{}",
        log.join("\n")
    );
    log.extend(lines.try_iter());
    let before = log.len();
    wait_line(&lines, &mut log, "t=", Duration::from_secs(10))
        .unwrap_or_else(|| panic!("no status line after the bad messages:\n{}", log.join("\n")));

    // vca-sim-scene answers a good click and the block is sorted.
    let prompts = bus.publisher(topics::prompt(&k)).unwrap();
    prompts.put(&prompt).await.unwrap();
    let ended = tokio::task::spawn_blocking(move || {
        let deadline = Instant::now() + Duration::from_secs(150);
        loop {
            if let Some(st) = demo.try_wait().unwrap() {
                return Some(st);
            }
            if Instant::now() > deadline {
                let _ = demo.kill();
                return None;
            }
            std::thread::sleep(Duration::from_millis(100));
        }
    })
    .await
    .unwrap();
    bus.close().await.unwrap();
    reader.join().unwrap();
    log.extend(lines.try_iter());
    let out = log.join("\n");
    let status = ended.unwrap_or_else(|| panic!("the demo did not end:\n{out}"));
    assert!(status.success(), "the demo failed ({status}):\n{out}");
    let after = log[before..].join("\n");
    assert!(
        after.contains(&format!("event prompt class=0 object={target}")),
        "{out}"
    );
    assert!(
        after.contains(&format!("released object={target}")) && after.contains("at_goal=true"),
        "{out}"
    );
    // rt-core counted the bad chunks by reason (undecodable, oversized and another type:
    // malformed).
    let reasons = log
        .iter()
        .find_map(|l| l.strip_prefix("rejected chunks by reason: "))
        .unwrap_or_else(|| panic!("no rejected chunks:\n{out}"));
    for reason in ["malformed", "unknown_version", "out_of_range", "non_finite"] {
        let n: u64 = reasons
            .split(", ")
            .find_map(|r| r.strip_prefix(&format!("{reason} ")))
            .and_then(|n| n.parse().ok())
            .unwrap_or(0);
        assert!(n > 0, "no chunk rejected as {reason}: {reasons}");
    }
}
