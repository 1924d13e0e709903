//! A process started beside a running system joins it: `vca-record --config config/sim.toml`
//! started next to `vca demo` (which owns nothing but starts vca-rt, the owner of the config's
//! listen endpoint) joins as the CLIs do, instead of failing with "Address already in use",
//! and records an episode that `vca episode start` / `stop` delimit: a finished MCAP file whose
//! timesteps read back through the training dataset.

mod common;

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::sync::mpsc::{Receiver, channel};
use std::time::{Duration, Instant};

use common::{Proc, siblings_built, sim_config};
use vca_recorder::dataset::{Dataset, DatasetOptions};

/// Spawns `cmd` with `stream` (stdout or stderr) read into a channel of lines.
fn spawn_lines(name: &'static str, cmd: &mut Command, stderr: bool) -> (Proc, Receiver<String>) {
    let mut child = if stderr {
        cmd.stdout(Stdio::null()).stderr(Stdio::piped())
    } else {
        cmd.stdout(Stdio::piped()).stderr(Stdio::null())
    }
    .spawn()
    .unwrap_or_else(|e| panic!("starting {name}: {e}"));
    let out: Box<dyn std::io::Read + Send> = if stderr {
        Box::new(child.stderr.take().unwrap())
    } else {
        Box::new(child.stdout.take().unwrap())
    };
    let (tx, rx) = channel();
    std::thread::spawn(move || {
        for l in BufReader::new(out).lines().map_while(Result::ok) {
            if tx.send(l).is_err() {
                break;
            }
        }
    });
    (Proc { name, child }, rx)
}

/// Waits for a line containing `what`; panics with every line seen otherwise.
fn wait_for(lines: &Receiver<String>, what: &str, timeout: Duration, who: &str) {
    let deadline = Instant::now() + timeout;
    let mut seen = Vec::new();
    while let Some(left) = deadline.checked_duration_since(Instant::now()) {
        match lines.recv_timeout(left) {
            Ok(l) if l.contains(what) => return,
            Ok(l) => seen.push(l),
            Err(_) => break,
        }
    }
    panic!(
        "{who}: no {what:?} within {timeout:?}:\n{}",
        seen.join("\n")
    );
}

fn episode(config: &std::path::Path, args: &[&str]) {
    let out = Command::new(env!("CARGO_BIN_EXE_vca"))
        .arg("episode")
        .args(args)
        .arg("--config")
        .arg(config)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "vca episode {args:?}: {}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn vca_record_started_beside_a_running_demo_joins_it_and_records_an_episode() {
    siblings_built(&["vca-rt", "vca-sim-drives", "vca-sim-scene", "vca-record"]);
    let dir = tempfile::tempdir().unwrap();
    let config = sim_config(dir.path());
    let out = dir.path().join("rec");
    let (_demo, demo_lines) = spawn_lines(
        "vca demo",
        Command::new(env!("CARGO_BIN_EXE_vca"))
            .arg("demo")
            .arg("--config")
            .arg(&config)
            .args(["--seed", "1", "--fps", "10", "--duration-s", "60"]),
        false,
    );
    wait_for(&demo_lines, "running:", Duration::from_secs(90), "vca demo");

    let (_rec, rec_lines) = spawn_lines(
        "vca-record",
        Command::new(common::sibling("vca-record"))
            .arg("--config")
            .arg(&config)
            .arg("--out")
            .arg(&out)
            .env("RUST_LOG", "info"),
        true,
    );
    wait_for(
        &rec_lines,
        "waiting for StartEpisode",
        Duration::from_secs(30),
        "vca-record",
    );
    // The command goes out once a subscriber is there (rt-core subscribes too): sent again
    // until the recorder's route exists (a second start while recording is ignored).
    let mut started = false;
    for _ in 0..5 {
        episode(&config, &["start", "--task", "join-test"]);
        let deadline = Instant::now() + Duration::from_secs(3);
        while let Some(left) = deadline.checked_duration_since(Instant::now()) {
            if rec_lines
                .recv_timeout(left)
                .is_ok_and(|l| l.contains("episode started"))
            {
                started = true;
                break;
            }
        }
        if started {
            break;
        }
    }
    assert!(started, "vca-record never started the episode");
    std::thread::sleep(Duration::from_secs(3));
    episode(&config, &["stop", "--outcome", "success"]);
    wait_for(
        &rec_lines,
        "episode written",
        Duration::from_secs(10),
        "vca-record",
    );

    let files: Vec<_> = std::fs::read_dir(&out)
        .unwrap()
        .filter_map(|e| e.ok().map(|e| e.path()))
        .collect();
    assert_eq!(files.len(), 1, "{files:?}");
    assert!(
        files[0].extension().is_some_and(|x| x == "mcap"),
        "{files:?}"
    );
    let data = Dataset::open(
        &out,
        DatasetOptions {
            cameras: vec!["head".into()],
            masked_views: vec![],
            chunk_len: 10,
            ..DatasetOptions::default()
        },
    )
    .unwrap();
    assert!(data.skipped().is_empty(), "{:?}", data.skipped());
    // About 3 s at the 50 Hz policy rate, with the head camera's frames.
    assert!(data.len() > 50, "{} timesteps", data.len());
    let s = data.get(data.len() / 2).unwrap();
    assert_eq!(s.proprio.len(), 29);
    assert_eq!(s.images.len(), 1);
}
