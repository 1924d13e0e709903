//! End to end over zenoh: `vca-record` runs as a process on a loopback config; this test joins
//! the bus, starts an episode with an OperatorCommand, publishes every sample type plus a
//! malformed and a wrong-version sample, stops the episode, starts a second one and sends the
//! recorder SIGTERM. The first file holds exactly the valid samples; the second was finished
//! as aborted.

mod common;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use common::*;
use vca_bus::{Bus, BusConfig};
use vca_protocol::msg::CommandKind;
use vca_protocol::{AnyMessage, Keys};
use zenoh::Wait;

fn free_endpoint() -> String {
    let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    format!("tcp/127.0.0.1:{}", l.local_addr().unwrap().port())
}

fn put(bus: &Bus, key: &str, tag: &[u8], payload: &[u8]) {
    bus.session()
        .put(key, payload.to_vec())
        .attachment(tag.to_vec())
        .wait()
        .unwrap();
}

fn send(bus: &Bus, keys: &Keys, msg: &AnyMessage) {
    let (tag, payload) = wire(msg);
    put(bus, &key_of(keys, msg), &tag, &payload);
}

fn files_with(dir: &Path, suffix: &str) -> Vec<PathBuf> {
    std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.to_str().unwrap().ends_with(suffix))
        .collect()
}

fn wait_for(what: &str, mut f: impl FnMut() -> bool, mut each: impl FnMut()) {
    let deadline = Instant::now() + Duration::from_secs(15);
    while !f() {
        assert!(Instant::now() < deadline, "timed out waiting for {what}");
        each();
        std::thread::sleep(Duration::from_millis(100));
    }
}

fn metadata(bytes: &[u8]) -> BTreeMap<String, BTreeMap<String, String>> {
    let summary = mcap::Summary::read(bytes).unwrap().unwrap();
    summary
        .metadata_indexes
        .iter()
        .map(|i| {
            let m = mcap::read::metadata(bytes, i).unwrap();
            (m.name, m.metadata)
        })
        .collect()
}

#[test]
fn vca_record_records_an_episode_from_the_bus() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("episodes");
    let endpoint = free_endpoint();
    let config = dir.path().join("robot.toml");
    std::fs::write(
        &config,
        format!(
            "[robot]\nname = \"{ROBOT}\"\n\n[zenoh]\nlisten = [\"{endpoint}\"]\n\
             multicast_scouting = false\n"
        ),
    )
    .unwrap();
    let mut child = Command::new(env!("CARGO_BIN_EXE_vca-record"))
        .arg("--config")
        .arg(&config)
        .arg("--out")
        .arg(&out)
        .args(["--flush-ms", "100"])
        // No rt-core here: the recorder listens on the config's endpoint and this test joins.
        .args(["--listen", &endpoint])
        .stdout(Stdio::null())
        .stderr(Stdio::inherit())
        .spawn()
        .unwrap();

    let bus = Bus::open_blocking(&BusConfig::loopback(ROBOT, &[], &[endpoint]).unwrap()).unwrap();
    let keys = Keys::new(ROBOT).unwrap();
    // Start (repeated until the recorder is linked and has opened the file; repeats are ignored).
    let start = command(CommandKind::StartEpisode, "e2e task");
    wait_for(
        "the episode file",
        || out.exists() && !files_with(&out, ".mcap.part").is_empty(),
        || send(&bus, &keys, &start),
    );
    let body = episode_body(2);
    for msg in &body {
        send(&bus, &keys, msg);
    }
    // Never written: a payload that is not CDR, a wrong version, no tag at all (each with a
    // valid Proprio payload where there is one, so that only the envelope check rejects it).
    let proprio = body
        .iter()
        .find(|m| matches!(m, AnyMessage::Proprio(_)))
        .unwrap();
    let (tag, payload) = wire(proprio);
    put(&bus, &keys.proprio(), &tag, &[1, 2, 3]);
    put(
        &bus,
        &keys.proprio(),
        b"vc\x09\x00vca_msgs/msg/Proprio",
        &payload,
    );
    bus.session().put(keys.proprio(), payload).wait().unwrap();
    send(&bus, &keys, &command(CommandKind::StopEpisode, ""));
    wait_for(
        "the finished file",
        || !files_with(&out, ".mcap").is_empty(),
        || {},
    );

    // A second episode, open when the recorder is told to stop.
    send(&bus, &keys, &command(CommandKind::StartEpisode, "second"));
    send(&bus, &keys, &body[0]);
    wait_for(
        "the second file",
        || !files_with(&out, ".mcap.part").is_empty(),
        || {},
    );
    std::thread::sleep(Duration::from_millis(300));
    let term = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(term.success());
    let status = child.wait().unwrap();
    assert!(status.success(), "vca-record exited with {status}");

    let mut files = files_with(&out, ".mcap");
    files.sort_by_key(|p| p.to_str().unwrap().contains("_second"));
    assert_eq!(files.len(), 2, "{files:?}");
    assert!(files_with(&out, ".mcap.part").is_empty());

    let bytes = std::fs::read(&files[0]).unwrap();
    let msgs: Vec<mcap::Message<'_>> = mcap::MessageStream::new(&bytes)
        .unwrap()
        .collect::<Result<_, _>>()
        .unwrap();
    let recorded: Vec<&mcap::Message<'_>> = msgs
        .iter()
        .filter(|m| m.channel.topic != keys.command() && !m.channel.topic.contains("/class_"))
        .collect();
    assert_eq!(recorded.len(), body.len(), "exactly the valid samples");
    for (m, want) in recorded.iter().zip(&body) {
        assert_eq!(m.channel.topic, key_of(&keys, want));
        assert_eq!(m.data.as_ref(), want.encode().unwrap().as_slice());
    }
    let commands = msgs
        .iter()
        .filter(|m| m.channel.topic == keys.command())
        .count();
    assert_eq!(commands, 2, "the start and the stop");
    let meta = metadata(&bytes);
    assert_eq!(meta["vca_episode"]["task_name"], "e2e task");
    assert_eq!(meta["vca_episode"]["outcome"], "failure");
    assert_eq!(
        meta["vca_episode"]["config_sha256"],
        vca_recorder::sha256_hex(&std::fs::read(&config).unwrap())
    );

    let second = std::fs::read(&files[1]).unwrap();
    let meta = metadata(&second);
    assert_eq!(meta["vca_episode"]["task_name"], "second");
    assert_eq!(meta["vca_episode"]["outcome"], "aborted");
    assert_eq!(meta["vca_idle"]["ended_by"], "stop");
}
