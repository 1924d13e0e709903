//! Fault injection across processes: the wall clock of the controller jumps (+1 h, then 2 h
//! back to -1 h) while `vca-rt` executes. `vca-rt` runs under libfaketime (LD_PRELOAD) with the
//! offset read from a file once a second (`FAKETIME_TIMESTAMP_FILE`, `FAKETIME_CACHE_DURATION`) and
//! the monotonic clock left alone (`FAKETIME_DONT_FAKE_MONOTONIC`), which is what a wall-clock
//! step (NTP, an operator's `date -s`) does to a process. Each arm's drives run in their own
//! `vca-sim-drives` process, this test is the console and the ml-worker (real clock).
//!
//! Asserted through each jump: no e-stop, fault or quick stop (state `Executing`, or `Starved`
//! if a loaded machine delays a chunk: counted in the row), chunks still accepted (their `t_obs` is in policy ticks, their age measured on the monotonic
//! clock), the worker and the operator still present (their signs of life are stamped on
//! arrival with the monotonic clock), every commanded Action within the limits. Measured: the
//! offset of vca-rt's message header stamps from the test's clock (the jump reaches what it
//! publishes: Proprio, Action, RtStatus header stamps are wall-clock time).
//!
//! Skipped (with a printed reason and a `not run` row) when libfaketime is not installed
//! (Debian package `faketime`; `.ci/run` installs it).

mod common;
#[path = "common/faults_net.rs"]
mod faults_net;

use common::cross::{Console, DrivesProcess, Killed, free_port, next};
use faults_net::*;

use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use vca_hw_drivers::can::UdpHub;
use vca_protocol::msg::*;

const HOME: [f64; 7] = [0.3, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0];
const EXTRA: &str = "[safety]\ntable_z = -0.6\nworkspace_min = [-1.2, -1.2, -0.7]\n\
                     [watchdogs]\nworker_heartbeat_ms = 1000\ndrive_feedback_ms = 200\n\
                     drive_heartbeat_ms = 500\n";

/// The left shoulder pan swinging around home, the right one a quarter turn later.
fn swing(t: u64, j: usize) -> f32 {
    let phase = 2.0 * std::f64::consts::PI * t as f64 / 150.0;
    let d = match j {
        0 => 0.25 * phase.sin(),
        7 => 0.25 * phase.cos(),
        _ => 0.0,
    };
    (HOME[j % 7] + d) as f32
}

/// libfaketime's preload library: `VCA_LIBFAKETIME`, or where Debian's `faketime` puts it.
fn libfaketime() -> Option<PathBuf> {
    if let Some(p) = std::env::var_os("VCA_LIBFAKETIME") {
        return Some(PathBuf::from(p));
    }
    [
        "/usr/lib/x86_64-linux-gnu/faketime/libfaketime.so.1",
        "/usr/lib/aarch64-linux-gnu/faketime/libfaketime.so.1",
        "/usr/lib/faketime/libfaketime.so.1",
        "/usr/local/lib/faketime/libfaketime.so.1",
    ]
    .iter()
    .map(PathBuf::from)
    .find(|p| p.exists())
}

/// Seconds from the test's wall clock to `stamp` (positive: the stamp is ahead).
fn offset_s(stamp: &Time) -> f64 {
    let now = SystemTime::now().duration_since(UNIX_EPOCH).unwrap();
    stamp.as_nanos() as f64 / 1e9 - now.as_secs_f64()
}

/// Over `secs` s: every RtStatus is Executing with the worker and operator present; returns
/// the counters at the end and the largest |offset - expected| of the header stamps seen (s).
async fn ride(c: &Console, secs: u64, expected_offset_s: f64, what: &str) -> (RtStatus, f64) {
    while let Ok(Some(_)) = c.status.try_recv() {}
    let first = next(&c.status, "RtStatus").await;
    let mut worst = (offset_s(&first.header.stamp) - expected_offset_s).abs();
    let mut last = first.clone();
    let until = std::time::Instant::now() + Duration::from_secs(secs);
    while std::time::Instant::now() < until {
        while let Ok(Some(_)) = c.proprio.try_recv() {}
        let s = next(&c.status, "RtStatus").await;
        // Starved is tolerated (a loaded machine may delay a chunk past its cover: counted and
        // reported); an e-stop, fault or quick stop is not.
        assert!(
            matches!(s.state, RtState::Executing | RtState::Starved),
            "{what}: {s:?}"
        );
        assert!(s.worker_alive && s.operator_present, "{what}: {s:?}");
        worst = worst.max((offset_s(&s.header.stamp) - expected_offset_s).abs());
        last = s;
    }
    assert!(
        last.chunks_accepted > first.chunks_accepted + 5,
        "{what}: chunks accepted {} -> {}",
        first.chunks_accepted,
        last.chunks_accepted
    );
    (last, worst)
}

// Not in the CI tier: passed 4 of 7 runs at load 12-19 (once an e-stop, FeedbackLost with the
// servo period at 100 ms, after the 2 h step back; once no Executing within 30 s), under
// investigation (docs/reliability.md). `scripts/faults` runs it (`--run-ignored all`).
#[ignore = "slow tier: flaky under load, see docs/reliability.md (clock jumps)"]
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn wall_clock_jumps_leave_vca_rt_executing_within_limits() {
    let Some(lib) = libfaketime() else {
        println!(
            "skipped: libfaketime not found (apt-get install faketime, or set VCA_LIBFAKETIME)"
        );
        println!(
            "FAULT|wall clock of vca-rt jumps +1 h / -1 h|keeps executing, no e-stop, chunks accepted|not run (libfaketime absent)|n/a|n/a"
        );
        return;
    };
    let hubs: Vec<UdpHub> = (0..2)
        .map(|_| UdpHub::bind(common::sim_arm::any()).unwrap())
        .collect();
    let _drives = [
        DrivesProcess::start(hubs[0].local_addr(), "left"),
        DrivesProcess::start(hubs[1].local_addr(), "right"),
    ];
    let port = free_port();
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("robot.toml");
    let text = common::rig::sim_config(
        [hubs[0].local_addr(), hubs[1].local_addr()],
        port,
        &HOME,
        EXTRA,
    );
    std::fs::write(&cfg, text).unwrap();
    let offset_file = dir.path().join("faketime");
    std::fs::write(&offset_file, "+0\n").unwrap();
    let _rt = Killed(
        Command::new(env!("CARGO_BIN_EXE_vca-rt"))
            .arg("--config")
            .arg(&cfg)
            .args(["--rt-priority", "0", "--no-mlock", "--duration-s", "80"])
            .env("LD_PRELOAD", &lib)
            .env("FAKETIME_TIMESTAMP_FILE", &offset_file)
            // Re-read at most once a second (reading it at every clock call slows vca-rt to a
            // crawl: zenoh and tokio read the clock constantly).
            .env("FAKETIME_CACHE_DURATION", "1")
            .env("FAKETIME_DONT_FAKE_MONOTONIC", "1")
            .stdin(Stdio::null())
            .spawn()
            .unwrap(),
    );
    let mut c = Console::connect("sim_pair", port).await;
    let on = Arc::new(AtomicBool::new(true));
    let counts = Arc::new(WorkerCounts::default());
    let bus = c.bus.clone();
    let _worker = worker(&bus, on.clone(), counts.clone(), swing);
    let stop = Arc::new(AtomicBool::new(false));
    let watcher = watch_commands(&c, stop.clone());

    status_until_draining(&c, "Disabled", 20, |s| s.state == RtState::Disabled).await;
    c.command(CommandKind::Enable).await;
    status_until_draining(&c, "Executing", 30, |s| s.state == RtState::Executing).await;
    tokio::time::sleep(Duration::from_millis(500)).await;
    let (base, base_skew) = ride(&c, 2, 0.0, "before the jumps").await;

    let mut observed = Vec::new();
    let mut last = base.clone();
    // Forward 1 h, then 2 h back. (Not back to +0 after that: libfaketime times its re-reads
    // of the file on the faked clock, so after a step back it does not look again for as long.)
    for (offset, seconds) in [("+1h", 3600.0), ("-1h", -3600.0)] {
        // Written aside and renamed: libfaketime never reads a half-written file.
        let next_file = dir.path().join("faketime.next");
        std::fs::write(&next_file, format!("{offset}\n")).unwrap();
        std::fs::rename(&next_file, &offset_file).unwrap();
        // libfaketime re-reads the file about once a second: wait for vca-rt's stamps to move.
        let moved = std::time::Instant::now();
        loop {
            while let Ok(Some(_)) = c.proprio.try_recv() {}
            let s = next(&c.status, "RtStatus").await;
            if (offset_s(&s.header.stamp) - seconds).abs() < 30.0 {
                break;
            }
            assert!(
                moved.elapsed() < Duration::from_secs(10),
                "vca-rt's clock did not move to {offset} within 10 s"
            );
        }
        let (s, skew) = ride(&c, 3, seconds, offset).await;
        assert!(
            skew < 30.0,
            "vca-rt's stamps should be {seconds} s off after {offset}: {skew} s from that"
        );
        observed.push(format!(
            "{offset}: Executing, +{} chunks, stamps {seconds:+.0} s (within {skew:.2} s)",
            s.chunks_accepted - last.chunks_accepted
        ));
        last = s;
    }
    assert_eq!(last.estop_source, base.estop_source);
    let starved = last.starvation_events - base.starvation_events;

    on.store(false, Ordering::Relaxed);
    stop.store(true, Ordering::Relaxed);
    let commanded = watcher.join().unwrap();
    assert!(
        commanded.violations.is_empty(),
        "{:?}",
        &commanded.violations[..commanded.violations.len().min(5)]
    );
    assert!(commanded.actions > 100, "{} actions", commanded.actions);
    println!(
        "FAULT|wall clock of vca-rt jumps +1 h, then 2 h back to -1 h (libfaketime, monotonic clock untouched)|\
         keeps executing: no e-stop or quick stop, chunks accepted, worker and operator present (starvations counted)|\
         {}; no e-stop, {starved} starvations; header stamps of vca-rt's messages follow the jump (before: within {base_skew:.2} s)|{}|\
         none lost; vca-rt's header stamps (Proprio, Action, RtStatus) jump with its wall clock (a recorder stores them as publish_time)",
        observed.join("; "),
        commanded.cell()
    );
    c.close().await;
    drop(hubs);
}
