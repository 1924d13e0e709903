//! Helpers of the link and clock fault tests (`faults_link.rs`, `faults_clock.rs`): the
//! `vca-router` process, an ml-worker played by the test on its own zenoh session, and the
//! check of every commanded Action against the rig's limits. Included with `#[path]` next to
//! `mod common;`.

#![allow(dead_code, unreachable_pub)]

use std::io::{BufRead, BufReader};
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::Duration;

use vca_bus::{Bus, topics};
use vca_protocol::msg::*;

use crate::common::cross::{Console, Killed};

// The limit check of every commanded Action, for the tests that glob-import this module.
#[allow(unused_imports)]
pub use crate::common::cross::{
    Commanded, POLICY_HZ, POSITION_MAX, VELOCITY_MAX, max_step, watch_commands,
};

/// `vca-router` of the workspace's target folder, built first if it is not there (a package's
/// tests only get their own package's binaries).
pub fn router_exe() -> PathBuf {
    let exe = std::env::current_exe().unwrap();
    let dir = exe.parent().unwrap().parent().unwrap();
    let path = dir.join("vca-router");
    if !path.exists() {
        let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
        let status = Command::new(cargo)
            .args(["build", "-p", "vca-bus", "--bin", "vca-router"])
            .status()
            .unwrap();
        assert!(status.success(), "building vca-router");
    }
    assert!(path.exists(), "no {}", path.display());
    path
}

/// A `vca-router` listening on `endpoint`; started when it printed `ready`; killed with SIGKILL
/// when dropped.
pub fn start_router(endpoint: &str) -> Killed {
    let mut child = Command::new(router_exe())
        .args(["--listen", endpoint])
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let mut out = BufReader::new(child.stdout.take().unwrap());
    let mut line = String::new();
    loop {
        line.clear();
        assert!(out.read_line(&mut line).unwrap() > 0, "vca-router exited");
        if line.trim() == "ready" {
            break;
        }
    }
    std::thread::spawn(move || for _ in out.lines() {});
    Killed(child)
}

/// What the test's ml-worker did.
#[derive(Default)]
pub struct WorkerCounts {
    /// Chunks published.
    pub sent: AtomicU64,
    /// Proprio messages received (it needs them for `t_obs`).
    pub proprio: AtomicU64,
}

/// The ml-worker played on `bus`: a health report and, from the newest Proprio's `t_obs`, a
/// 50-action (1 s) chunk of `task` every 100 ms (while `on`). Runs until aborted.
pub fn worker(
    bus: &Bus,
    on: Arc<AtomicBool>,
    counts: Arc<WorkerCounts>,
    task: fn(u64, usize) -> f32,
) -> tokio::task::JoinHandle<()> {
    let k = bus.keys().clone();
    let proprio = bus.subscriber(topics::proprio(&k)).unwrap();
    let chunks = bus.publisher(topics::chunk(&k)).unwrap();
    let health = bus.publisher(topics::worker_health(&k)).unwrap();
    tokio::spawn(async move {
        let mut seq = 0;
        loop {
            let mut t_obs = None;
            while let Ok(Some(p)) = proprio.try_recv() {
                counts.proprio.fetch_add(1, Ordering::Relaxed);
                t_obs = Some(p.msg.t_obs);
            }
            let report = WorkerHealth {
                header: Header::new(Time::now(), "worker"),
                ..WorkerHealth::default()
            };
            if health.put(&report).await.is_err() {
                break;
            }
            if let (true, Some(t)) = (on.load(Ordering::Relaxed), t_obs) {
                seq += 1;
                let mut chunk = crate::common::chunk(seq, t, 50, 14, task);
                chunk.header = Header::new(Time::now(), "policy");
                if chunks.put(&chunk).await.is_err() {
                    break;
                }
                counts.sent.fetch_add(1, Ordering::Relaxed);
            }
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
    })
}

/// The shoulder pans' speed (the faster of the two, rad/s) of the next `n` Proprio messages:
/// its largest value.
pub async fn pan_speed_of_next(c: &Console, n: usize) -> f64 {
    while let Ok(Some(_)) = c.proprio.try_recv() {}
    let mut max = 0.0f64;
    for _ in 0..n {
        let p = crate::common::cross::next(&c.proprio, "Proprio").await;
        max = max.max(p.joint_velocities[0].abs().max(p.joint_velocities[7].abs()));
    }
    max
}

/// [`Console::status_until`] that also empties the console's Proprio queue at each status: a
/// full subscriber queue (256 Proprio, 5 s at 50 Hz) makes zenoh's receive task wait, which
/// stops every other topic of the session too (RtStatus included).
pub async fn status_until_draining(
    c: &Console,
    what: &str,
    secs: u64,
    pred: impl Fn(&RtStatus) -> bool,
) -> RtStatus {
    let deadline = std::time::Instant::now() + Duration::from_secs(secs);
    loop {
        assert!(
            std::time::Instant::now() < deadline,
            "no RtStatus with {what}"
        );
        while let Ok(Some(_)) = c.proprio.try_recv() {}
        let s = crate::common::cross::next(&c.status, "RtStatus").await;
        if pred(&s) {
            return s;
        }
    }
}
