//! Fault injection across processes: the ml-worker slowed to 1 chunk/s, as a process of its
//! own. `vca-rt` runs as one process, each arm's drives in their own `vca-sim-drives` process,
//! this test as the operator's console; the ml-worker is this test binary run again as a child
//! (`child_worker_at_one_chunk_per_second`, which does nothing unless
//! `VCA_SLOW_WORKER_ENDPOINT` is set): health every 100 ms as a live worker does, but only one
//! chunk a second, each 25 actions (0.5 s) long from the newest Proprio's `t_obs`. (The real
//! `vca-ml` needs libtorch and camera frames; its own slowness is covered by the tests of
//! ml-worker/tests.) Asserted over 8 s of this:
//! - rt-core executes each chunk (chunks accepted as sent, `Executing` again after each) and
//!   starves between them (`RtStatus.starvation_events` counts each gap);
//! - while starved the arms hold still (speed 0 between two `Starved` statuses of the same gap);
//! - the worker stays alive (its health is on time), so this is starvation, not worker loss;
//! - every commanded Action is finite, in range and within one tick's speed limit (each chunk
//!   starts 0.5 s further along the task than where the arms held: the limiter takes the jump).
//!
//! Prints a `FAULT|` line for `scripts/faults`.

mod common;
#[path = "common/faults_net.rs"]
mod faults_net;

use common::cross::{Console, DrivesProcess, free_port, next, start_vca_rt};
use faults_net::*;

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

use vca_bus::{Bus, BusConfig, topics};
use vca_hw_drivers::can::UdpHub;
use vca_protocol::msg::*;

const HOME: [f64; 7] = [0.3, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0];
const EXTRA: &str = "[safety]\ntable_z = -0.6\nworkspace_min = [-1.2, -1.2, -0.7]\n\
                     [watchdogs]\nworker_heartbeat_ms = 500\ndrive_feedback_ms = 200\n\
                     drive_heartbeat_ms = 500\n";
const ENDPOINT_ENV: &str = "VCA_SLOW_WORKER_ENDPOINT";
/// Actions per chunk (at 50 Hz: 0.5 s, half the worker's period).
const CHUNK_LEN: u32 = 25;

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

/// The slow ml-worker (child process): health every 100 ms, one chunk a second; prints
/// `sent N` after each chunk. Ends after 60 s at the latest.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn child_worker_at_one_chunk_per_second() {
    let Ok(endpoint) = std::env::var(ENDPOINT_ENV) else {
        return;
    };
    let bus = Bus::open(&BusConfig::loopback("sim_pair", &[], &[endpoint]).unwrap())
        .await
        .unwrap();
    let k = bus.keys().clone();
    let proprio = bus.subscriber(topics::proprio(&k)).unwrap();
    let chunks = bus.publisher(topics::chunk(&k)).unwrap();
    let health = bus.publisher(topics::worker_health(&k)).unwrap();
    let started = Instant::now();
    let mut last_chunk: Option<Instant> = None;
    let mut seq = 0;
    while started.elapsed() < Duration::from_secs(60) {
        let mut t_obs = None;
        while let Ok(Some(p)) = proprio.try_recv() {
            t_obs = Some(p.msg.t_obs);
        }
        let report = WorkerHealth {
            header: Header::new(Time::now(), "worker"),
            ..WorkerHealth::default()
        };
        health.put(&report).await.unwrap();
        let due = last_chunk.is_none_or(|t| t.elapsed() >= Duration::from_secs(1));
        if let (true, Some(t)) = (due, t_obs) {
            seq += 1;
            let mut chunk = common::chunk(seq, t, CHUNK_LEN, 14, swing);
            chunk.header = Header::new(Time::now(), "slow-policy");
            chunks.put(&chunk).await.unwrap();
            last_chunk = Some(Instant::now());
            println!("sent {seq}");
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

/// One RtStatus, or one Proprio's policy tick and shoulder-pan speed (the faster one, rad/s).
enum Seen {
    Status(Box<RtStatus>),
    Speed(u64, f64),
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_worker_at_one_chunk_per_second_is_executed_chunk_by_chunk_and_rt_core_holds_between() {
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
    let _rt = start_vca_rt(std::path::Path::new(env!("CARGO_BIN_EXE_vca-rt")), &cfg, 80);
    let mut c = Console::connect("sim_pair", port).await;
    // Health comes from the worker process only.
    c.worker.store(false, Ordering::Relaxed);

    let mut child = common::cross::Killed(
        Command::new(std::env::current_exe().unwrap())
            .args([
                "--exact",
                "child_worker_at_one_chunk_per_second",
                "--nocapture",
            ])
            .env(ENDPOINT_ENV, format!("tcp/127.0.0.1:{port}"))
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    );
    let sent = Arc::new(AtomicU64::new(0));
    {
        let out = BufReader::new(child.0.stdout.take().unwrap());
        let sent = sent.clone();
        std::thread::spawn(move || {
            for line in out.lines() {
                let Ok(line) = line else { break };
                if let Some(n) = line.strip_prefix("sent ") {
                    sent.store(n.parse().unwrap_or(0), Ordering::Relaxed);
                }
            }
        });
    }

    let stop = Arc::new(AtomicBool::new(false));
    let watcher = watch_commands(&c, stop.clone());
    status_until_draining(&c, "Disabled", 20, |s| s.state == RtState::Disabled).await;
    c.command(CommandKind::Enable).await;
    // Homing, then the worker's chunks (they arrive from the start).
    status_until_draining(&c, "enabled", 20, |s| {
        matches!(
            s.state,
            RtState::Homing | RtState::Idle | RtState::Executing
        )
    })
    .await;
    status_until_draining(&c, "Executing a slow chunk", 15, |s| {
        s.state == RtState::Executing
    })
    .await;

    // 8 s of statuses and Proprio.
    while let Ok(Some(_)) = c.proprio.try_recv() {}
    while let Ok(Some(_)) = c.status.try_recv() {}
    let first = c.newest_status().await;
    let sent0 = sent.load(Ordering::Relaxed);
    let window = Instant::now();
    let mut seen = Vec::new();
    while window.elapsed() < Duration::from_secs(8) {
        tokio::select! {
            p = next(&c.proprio, "Proprio") => {
                let v = p.joint_velocities[0].abs().max(p.joint_velocities[7].abs());
                seen.push(Seen::Speed(p.t_obs, v));
            }
            s = next(&c.status, "RtStatus") => seen.push(Seen::Status(Box::new(s))),
        }
    }
    let last = c.newest_status().await;
    let sent_in_window = sent.load(Ordering::Relaxed) - sent0;
    let accepted = last.chunks_accepted - first.chunks_accepted;
    let starved = last.starvation_events - first.starvation_events;

    // Hold windows: between the policy ticks of two Starved statuses of the same gap (same
    // counters), from 5 ticks (100 ms) after the first (the arms decelerate), the arms are
    // still. Ticks, not arrival times: the two topics' messages arrive in their own order.
    let statuses: Vec<(u64, &RtStatus)> = seen
        .iter()
        .filter_map(|s| match s {
            Seen::Status(s) => Some((s.policy_tick, &**s)),
            Seen::Speed(..) => None,
        })
        .collect();
    let mut windows = 0;
    let mut held_max = 0.0f64;
    let mut moving_max = 0.0f64;
    for pair in statuses.windows(2) {
        let ((t0, a), (t1, b)) = (pair[0], pair[1]);
        let same_gap = a.state == RtState::Starved
            && b.state == RtState::Starved
            && a.starvation_events == b.starvation_events
            && a.chunks_accepted == b.chunks_accepted;
        let executing = a.state == RtState::Executing && b.state == RtState::Executing;
        for s in &seen {
            if let Seen::Speed(t, v) = s {
                if same_gap && *t > t0 + 5 && *t < t1 {
                    held_max = held_max.max(*v);
                }
                if executing && *t > t0 && *t < t1 {
                    moving_max = moving_max.max(*v);
                }
            }
        }
        if same_gap {
            windows += 1;
        }
    }
    let executing_entries = statuses
        .windows(2)
        .filter(|p| p[0].1.state == RtState::Starved && p[1].1.state == RtState::Executing)
        .count();
    let worker_lost = statuses.iter().any(|(_, s)| !s.worker_alive);
    let other: Vec<RtState> = statuses
        .iter()
        .map(|(_, s)| s.state)
        .filter(|s| !matches!(s, RtState::Executing | RtState::Starved | RtState::Idle))
        .collect();

    stop.store(true, Ordering::Relaxed);
    let commanded = watcher.join().unwrap();
    println!(
        "slow worker: {sent_in_window} chunks sent, {accepted} accepted, {starved} starvations, \
         {executing_entries} Starved->Executing seen, {windows} hold windows (max {held_max:.4} rad/s), \
         moving up to {moving_max:.3} rad/s, other states {other:?}"
    );
    assert!(
        sent_in_window >= 5,
        "the worker sent {sent_in_window} chunks in 8 s"
    );
    // None rejected; the counts may differ by the chunks in flight at either end (the status
    // is 5 Hz and reaches the test later than the worker's line).
    assert_eq!(last.rejected, first.rejected, "chunks rejected");
    assert!(
        accepted + 2 >= sent_in_window,
        "every chunk accepted: {accepted} of {sent_in_window}"
    );
    assert!(
        starved + 2 >= accepted && starved >= 4,
        "a starvation between chunks: {starved} for {accepted} chunks"
    );
    assert!(executing_entries >= 3, "executing again after each gap");
    assert!(
        other.is_empty(),
        "only Executing, Starved and Idle (held still long enough): {other:?}"
    );
    assert!(!worker_lost, "the worker's health kept it alive");
    assert!(windows >= 3, "only {windows} hold windows seen");
    assert!(
        held_max < 0.01,
        "held still while starved: {held_max} rad/s"
    );
    assert!(moving_max > 0.1, "moved while executing: {moving_max}");
    assert!(
        commanded.violations.is_empty(),
        "{:?}",
        &commanded.violations[..commanded.violations.len().min(5)]
    );
    assert!(commanded.actions > 100, "{} actions", commanded.actions);
    println!(
        "FAULT|ml-worker slowed to 1 chunk/s (separate process; 0.5 s chunks, health on time)|\
         executes each chunk, Starved between them and holding still (speed 0), worker not lost|\
         in 8 s: {sent_in_window} chunks sent, {accepted} accepted, {starved} starvations, Executing again {executing_entries} times; \
         held at <= {held_max:.4} rad/s in {windows} hold windows, moving up to {moving_max:.2} rad/s while executing; worker alive throughout|{}|none (nothing recorded)",
        commanded.cell()
    );
    c.close().await;
    drop(child);
    drop(hubs);
}
