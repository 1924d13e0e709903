//! Disk full under the recorder: `vca-record` runs as a process under a file-size limit
//! (RLIMIT_FSIZE, set in the child before exec; no privileges needed, unlike a small tmpfs), so
//! the episode file cannot grow past [`LIMIT`] bytes and the write that would fails with EFBIG,
//! the way a full disk fails with ENOSPC. This test joins the bus, starts an episode and
//! publishes Proprio messages (numbered by `t_obs`, with varied values so that zstd does not
//! squeeze them into one chunk) until the recorder logs the abandoned episode. Asserted:
//! - the recorder does not die (SIGXFSZ ignored, no panic) and logs the error at error level,
//!   naming the file, the samples written and the cause (`File too large`);
//! - the episode's file stays `.mcap.part`, no larger than the limit, and the tolerant reader
//!   recovers a gap-free prefix of the messages (the start command, then `t_obs` 0, 1, 2, ...)
//!   up to the last complete chunk; the strict reader refuses it (no footer);
//! - samples after the failure are dropped (no episode is open), a stop is ignored, and the next
//!   StartEpisode records a complete, strictly readable episode (a new file starts at size 0);
//! - SIGTERM ends the recorder with status 0.
//!
//! Prints a `FAULT|` line for `scripts/faults` with what was lost.

mod common;

use std::io::{BufRead, BufReader};
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::mpsc::{Receiver, channel};
use std::time::{Duration, Instant};

use common::*;
use vca_bus::{Bus, BusConfig};
use vca_protocol::msg::{CommandKind, Proprio};
use vca_protocol::{AnyMessage, DecodeLimits, Keys, sample};
use vca_recorder::recover;
use zenoh::Wait;
use zenoh::qos::CongestionControl;

/// The file-size limit of the recorder process, bytes.
const LIMIT: u64 = 96 * 1024;
/// The recorder's chunk size, KiB.
const CHUNK_KIB: u64 = 16;

fn free_endpoint() -> String {
    let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    format!("tcp/127.0.0.1:{}", l.local_addr().unwrap().port())
}

/// A Proprio numbered `i`, its values varied by `i` (poorly compressible).
fn proprio(i: u64) -> AnyMessage {
    let mut p = sample::all()
        .into_iter()
        .find_map(|m| match m {
            AnyMessage::Proprio(p) => Some(p),
            _ => None,
        })
        .unwrap();
    p.t_obs = i;
    let mut x = i.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    for v in p
        .joint_positions
        .iter_mut()
        .chain(p.joint_velocities.iter_mut())
    {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        *v = (x % 100_000) as f64 / 30_000.0;
    }
    AnyMessage::Proprio(p)
}

fn send(bus: &Bus, keys: &Keys, msg: &AnyMessage) {
    let (tag, payload) = wire(msg);
    bus.session()
        .put(key_of(keys, msg), payload)
        .attachment(tag)
        .congestion_control(CongestionControl::Block)
        .wait()
        .unwrap();
}

fn files_with(dir: &Path, suffix: &str) -> Vec<PathBuf> {
    if !dir.exists() {
        return Vec::new();
    }
    std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.to_str().unwrap().ends_with(suffix))
        .collect()
}

/// The recorder's log lines, as they come.
fn log_lines(child: &mut std::process::Child) -> Receiver<String> {
    let (tx, rx) = channel();
    let err = BufReader::new(child.stderr.take().unwrap());
    std::thread::spawn(move || {
        for line in err.lines() {
            let Ok(line) = line else { break };
            eprintln!("vca-record: {line}");
            if tx.send(line).is_err() {
                break;
            }
        }
    });
    rx
}

/// The next log line containing `needle`, within 20 s; `each` runs between looks.
fn wait_log(rx: &Receiver<String>, needle: &str, mut each: impl FnMut()) -> String {
    let deadline = Instant::now() + Duration::from_secs(20);
    loop {
        assert!(Instant::now() < deadline, "no log line with {needle:?}");
        while let Ok(line) = rx.try_recv() {
            if line.contains(needle) {
                return line;
            }
        }
        each();
    }
}

/// `name=value` of a tracing log line, as a number.
fn field(line: &str, name: &str) -> u64 {
    let at = line
        .find(&format!("{name}="))
        .unwrap_or_else(|| panic!("no {name} in {line}"));
    line[at + name.len() + 1..]
        .chars()
        .take_while(char::is_ascii_digit)
        .collect::<String>()
        .parse()
        .unwrap()
}

#[test]
fn a_full_disk_abandons_the_episode_keeps_its_complete_chunks_and_the_recorder_running() {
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
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_vca-record"));
    cmd.arg("--config")
        .arg(&config)
        .arg("--out")
        .arg(&out)
        .args(["--chunk-kib", &CHUNK_KIB.to_string(), "--flush-ms", "100"])
        // No rt-core here: the recorder listens on the config's endpoint and this test joins.
        .args(["--listen", &endpoint])
        .env("RUST_LOG", "info,zenoh=warn")
        .env("NO_COLOR", "1")
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
    // SAFETY: setrlimit is async-signal-safe; nothing else runs between fork and exec.
    unsafe {
        cmd.pre_exec(|| {
            let lim = libc::rlimit {
                rlim_cur: LIMIT,
                rlim_max: LIMIT,
            };
            if libc::setrlimit(libc::RLIMIT_FSIZE, &lim) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        });
    }
    let mut child = cmd.spawn().unwrap();
    let log = log_lines(&mut child);

    let bus = Bus::open_blocking(&BusConfig::loopback(ROBOT, &[], &[endpoint]).unwrap()).unwrap();
    let keys = Keys::new(ROBOT).unwrap();
    let start = command(CommandKind::StartEpisode, "disk full");
    // Repeated until the recorder is linked and has opened the file (repeats are ignored).
    wait_log(&log, "episode started", || {
        send(&bus, &keys, &start);
        std::thread::sleep(Duration::from_millis(100));
    });
    let part = files_with(&out, ".mcap.part");
    assert_eq!(part.len(), 1, "{part:?}");
    let part = part[0].clone();

    // Proprio until the recorder gives up on the episode.
    let mut sent = 0u64;
    let abandoned = wait_log(&log, "episode abandoned", || {
        for _ in 0..50 {
            send(&bus, &keys, &proprio(sent));
            sent += 1;
        }
        std::thread::sleep(Duration::from_millis(5));
    });
    assert!(
        abandoned.contains("ERROR"),
        "logged at error level: {abandoned}"
    );
    assert!(
        abandoned.contains("File too large"),
        "the cause: {abandoned}"
    );
    assert!(abandoned.contains(part.to_str().unwrap()), "{abandoned}");
    let handed = field(&abandoned, "samples");
    assert!(
        child.try_wait().unwrap().is_none(),
        "the recorder ended on a full disk"
    );

    // After the failure: samples dropped, the stop ignored, the recorder still there.
    for i in 0..20 {
        send(&bus, &keys, &proprio(sent + i));
    }
    send(&bus, &keys, &command(CommandKind::StopEpisode, ""));
    wait_log(&log, "kind=StopEpisode", || {
        std::thread::sleep(Duration::from_millis(50));
    });
    assert!(child.try_wait().unwrap().is_none());

    // The abandoned file: no larger than the limit, refused by the strict reader, its complete
    // chunks readable.
    let bytes = std::fs::read(&part).unwrap();
    assert!(bytes.len() as u64 <= LIMIT, "{} bytes", bytes.len());
    assert!(
        mcap::Summary::read(&bytes).is_err() || mcap::MessageStream::new(&bytes).is_err(),
        "the strict reader should refuse a file without a footer"
    );
    let got = recover(&part).unwrap();
    assert!(got.stopped.is_some(), "an abandoned file is not complete");
    assert!(got.chunks >= 2, "only {} chunks", got.chunks);
    assert_eq!(got.messages[0].type_name, "vca_msgs/msg/OperatorCommand");
    let mut recovered = 0u64;
    for (i, m) in got.messages[1..].iter().enumerate() {
        let p: Proprio = vca_protocol::decode(&m.data, DecodeLimits::DEFAULT).unwrap();
        assert_eq!(p.t_obs, i as u64, "gap in the recovered messages");
        recovered += 1;
    }
    // The command is one of the samples handed to the writer.
    assert!(
        recovered < handed,
        "{recovered} recovered of {handed} handed over"
    );
    let per_chunk = (CHUNK_KIB * 1024) / got.messages[1].data.len() as u64 + 1;
    assert!(
        recovered + 1 + per_chunk >= handed,
        "more than a chunk lost: {recovered} recovered, {handed} handed over ({per_chunk} per chunk)"
    );

    // The next episode records completely (a new file starts at size 0).
    send(&bus, &keys, &command(CommandKind::StartEpisode, "after"));
    wait_log(&log, "episode started", || {
        std::thread::sleep(Duration::from_millis(50));
    });
    for i in 0..10 {
        send(&bus, &keys, &proprio(i));
    }
    send(&bus, &keys, &command(CommandKind::StopEpisode, ""));
    wait_log(&log, "episode written", || {
        std::thread::sleep(Duration::from_millis(50));
    });
    let done = files_with(&out, ".mcap");
    assert_eq!(done.len(), 1, "{done:?}");
    let next = std::fs::read(&done[0]).unwrap();
    let msgs = mcap::MessageStream::new(&next)
        .unwrap()
        .collect::<Result<Vec<_>, _>>()
        .unwrap();
    assert_eq!(msgs.len(), 12, "start, 10 Proprio, stop");

    let term = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(term.success());
    let status = child.wait().unwrap();
    assert!(status.success(), "vca-record exited with {status}");

    let lost_chunk = handed - 1 - recovered;
    println!(
        "FAULT|disk full under the recorder (file-size limit {} KiB, RLIMIT_FSIZE; {CHUNK_KIB} KiB chunks)|\
         error logged, episode abandoned (.mcap.part readable up to its last complete chunk), recorder keeps running, next episode records|\
         logged at ERROR (File too large, os error 27) after {handed} samples; {} bytes, {} complete chunks, {recovered} Proprio recovered gap-free; \
         alive, stop ignored, next episode complete (12 messages); exit 0 on SIGTERM|n/a (no rt-core in this test; the recorder only listens)|\
         {lost_chunk} samples of the incomplete chunk, the episode's summary and metadata, and the {} samples sent after the failure (dropped, no episode open)",
        LIMIT / 1024,
        bytes.len(),
        got.chunks,
        sent + 21 - handed
    );
}
