//! Crash safety: a recorder killed with SIGKILL mid-episode leaves a file that is readable up
//! to its last complete chunk.
//!
//! The test runs this test binary again as a child (`child_records_until_killed`, which does
//! nothing unless `VCA_RECORDER_CRASH_DIR` is set): the child records an endless episode through
//! the `Recorder` with 16 KiB chunks and reports on stdout how many messages it has handed to
//! the writer. The parent kills it with SIGKILL once it has reported enough, and reads the
//! `.mcap.part` file with the tolerant reader `vca_recorder::recover` (the Rust `mcap` crate's
//! record reader, stopping at the first record that does not parse). The strict reader must
//! refuse the file (it has no summary or footer), the tolerant one must return a gap-free prefix
//! of what was written, which lacks at most one chunk's worth of the messages reported. An
//! independent reader agrees: the Python `mcap` stream reader with `mcap-ros2-support`
//! (python/crosscheck/mcap_truncated_read.py) decodes the same messages up to the cut.

mod common;

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use common::*;
use vca_protocol::msg::{CommandKind, Proprio};
use vca_protocol::{AnyMessage, DecodeLimits, Keys, sample};
use vca_recorder::{Event, Recorder, WriterOptions, recover};

const DIR_ENV: &str = "VCA_RECORDER_CRASH_DIR";
const CHUNK: u64 = 16 * 1024;

fn proprio(i: u64) -> AnyMessage {
    let mut p = sample::all()
        .into_iter()
        .find_map(|m| match m {
            AnyMessage::Proprio(p) => Some(p),
            _ => None,
        })
        .unwrap();
    p.t_obs = i;
    AnyMessage::Proprio(p)
}

#[test]
fn child_records_until_killed() {
    let Some(dir) = std::env::var_os(DIR_ENV) else {
        return;
    };
    let keys = Keys::new(ROBOT).unwrap();
    let mut rec = Recorder::new(config(
        std::path::Path::new(&dir),
        WriterOptions {
            chunk_size: CHUNK,
            flush_interval: Duration::from_secs(3600),
            compression_level: 1,
        },
    ));
    let (tag, payload) = wire(&command(CommandKind::StartEpisode, "crash"));
    let started = rec
        .handle(&keys.command(), Some(&tag), &payload, 1)
        .unwrap();
    assert!(matches!(started, Event::Started(_)));
    for i in 0u64.. {
        let (tag, payload) = wire(&proprio(i));
        rec.handle(&keys.proprio(), Some(&tag), &payload, 2 + i)
            .unwrap();
        if i % 50 == 49 {
            println!("written {}", i + 1);
        }
        if i % 500 == 0 {
            std::thread::sleep(Duration::from_millis(1));
        }
    }
}

#[test]
fn a_killed_recorder_leaves_a_file_readable_up_to_its_last_chunk() {
    let dir = tempfile::tempdir().unwrap();
    let mut child = Command::new(std::env::current_exe().unwrap())
        .args(["--exact", "child_records_until_killed", "--nocapture"])
        .env(DIR_ENV, dir.path())
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut lines = BufReader::new(child.stdout.take().unwrap()).lines();
    let deadline = Instant::now() + Duration::from_secs(20);
    let mut reported = 0u64;
    while reported < 20_000 {
        assert!(
            Instant::now() < deadline,
            "the child reported only {reported}"
        );
        let line = lines.next().expect("the child ended").unwrap();
        if let Some(n) = line.strip_prefix("written ") {
            reported = n.parse().unwrap();
        }
    }
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();

    let part: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    assert_eq!(part.len(), 1, "{part:?}");
    assert!(part[0].to_str().unwrap().ends_with(".mcap.part"));
    let bytes = std::fs::read(&part[0]).unwrap();
    assert!(
        mcap::Summary::read(&bytes).is_err() || mcap::MessageStream::new(&bytes).is_err(),
        "the strict reader should refuse a file without a footer"
    );

    let got = recover(&part[0]).unwrap();
    println!(
        "{} bytes, {} chunks, {} messages recovered of {reported} reported; stopped: {:?}",
        bytes.len(),
        got.chunks,
        got.messages.len(),
        got.stopped
    );
    assert!(got.stopped.is_some(), "a killed recording is not complete");
    assert!(got.chunks >= 5, "only {} chunks", got.chunks);
    // First the start command, then proprio t_obs 0, 1, 2, ... without a gap.
    assert_eq!(got.messages[0].type_name, "vca_msgs/msg/OperatorCommand");
    for (i, m) in got.messages[1..].iter().enumerate() {
        let p: Proprio = vca_protocol::decode(&m.data, DecodeLimits::DEFAULT).unwrap();
        assert_eq!(p.t_obs, i as u64, "gap in the recovered messages");
        assert_eq!(m.log_time, 2 + i as u64);
    }
    // At most one chunk lost: a chunk holds at most CHUNK bytes of messages (plus records).
    let per_chunk = CHUNK as usize / got.messages[1].data.len() + 1;
    let recovered = got.messages.len() as u64 - 1;
    assert!(
        recovered + per_chunk as u64 >= reported,
        "{recovered} recovered, {reported} were written before the kill ({per_chunk} per chunk)"
    );

    // The Python mcap reader, nobody's code here, reads the same prefix.
    let Some(python) = vca_test_support::oracle_python("the truncated-MCAP cross-check") else {
        return;
    };
    let out = Command::new(&python)
        .arg(vca_test_support::crosscheck_script(
            "mcap_truncated_read.py",
        ))
        .arg(&part[0])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let line = |prefix: &str| {
        stdout
            .lines()
            .find_map(|l| l.strip_prefix(prefix))
            .unwrap_or_else(|| panic!("no {prefix:?} in {stdout}"))
            .to_owned()
    };
    println!(
        "python: messages {}, stopped: {}",
        line("messages "),
        line("stopped: ")
    );
    assert_eq!(
        line("messages ").parse::<usize>().unwrap(),
        got.messages.len()
    );
    assert_ne!(line("stopped: "), "none", "python read a complete file");
    let t_obs: Vec<u64> = line("t_obs ")
        .split_whitespace()
        .map(|t| t.parse().unwrap())
        .collect();
    assert_eq!(t_obs, (0..recovered).collect::<Vec<_>>());
}
