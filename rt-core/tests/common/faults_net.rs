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

/// Joint range of the rig's joints (common::rig::sim_config), rad.
pub const POSITION_MAX: f64 = 3.0;
/// The fastest axis's speed limit in the rig (the gripper's; the joints' is 1.5), rad/s.
pub const VELOCITY_MAX: f64 = 2.0;
/// The rig's policy rate, Hz.
pub const POLICY_HZ: f64 = 50.0;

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

/// Every commanded Action seen: finite, in range, at most one tick's worth of speed from the
/// last one.
#[derive(Default, Debug)]
pub struct Commanded {
    /// Actions checked.
    pub actions: u64,
    /// What was wrong (empty: all within the limits).
    pub violations: Vec<String>,
}

impl Commanded {
    /// The table's "within limits" cell.
    pub fn cell(&self) -> String {
        format!(
            "{} ({} commanded Actions checked: finite, abs(q) <= {POSITION_MAX} rad, <= {:.3} rad per tick; {} violations)",
            if self.violations.is_empty() {
                "yes"
            } else {
                "no"
            },
            self.actions,
            max_step(),
            self.violations.len()
        )
    }
}

/// One policy tick's worth at the fastest axis's limit, with a 50 % margin for rounding, rad.
pub fn max_step() -> f64 {
    VELOCITY_MAX / POLICY_HZ * 1.5
}

/// Checks every Action rt-core publishes on `c`'s bus until `stop` is set.
pub fn watch_commands(c: &Console, stop: Arc<AtomicBool>) -> std::thread::JoinHandle<Commanded> {
    let k = c.bus.keys().clone();
    let sub = c.bus.subscriber(topics::action(&k)).unwrap();
    std::thread::spawn(move || {
        let mut out = Commanded::default();
        let mut last: Option<(u64, Vec<f32>)> = None;
        let step = max_step();
        while !stop.load(Ordering::Relaxed) {
            let Ok(Some(a)) = sub.recv_timeout(Duration::from_millis(100)) else {
                continue;
            };
            out.actions += 1;
            let (t, v) = (a.msg.t_obs, a.msg.values);
            for (j, x) in v.iter().enumerate() {
                if !x.is_finite() || f64::from(x.abs()) > POSITION_MAX {
                    out.violations
                        .push(format!("action {} value {j} = {x}", out.actions));
                }
            }
            if let Some((lt, l)) = &last {
                // Telemetry may drop a message under load: the limit is per tick between them.
                let ticks = t.saturating_sub(*lt).max(1) as f64;
                for (j, (x, y)) in v.iter().zip(l).enumerate() {
                    if f64::from((x - y).abs()) > step * ticks {
                        out.violations.push(format!(
                            "action {} (t_obs {t}) value {j} moved {y} -> {x} in {ticks} ticks",
                            out.actions
                        ));
                    }
                }
            }
            last = Some((t, v));
        }
        out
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
