//! Fault injection across processes, the ml-worker's side: `vca-rt` as one process, each arm's
//! drives in their own `vca-sim-drives` process, this test as the ml-worker (chunks, health) and
//! the console (heartbeats, commands) on zenoh. While good chunks keep the arms moving, bad ones
//! are slipped in after them, three of each kind:
//! - NaN values (sent as raw CDR: the publishing side refuses them): dropped by vca-rt's bus
//!   layer and logged (`chunk rejected`), never executed;
//! - a wrong dimension (13 instead of 14), a `t_obs` from the future, a sequence number below the
//!   last one, a duplicate sequence number, a value outside the joint range (10 rad): rejected by
//!   rt-core's inbox, each counted by reason in `RtStatus.rejected`;
//! - then the console's heartbeats stop: rt-core holds (Idle, the arms still), and executes again
//!   once they are back.
//!
//! Throughout, every commanded Action rt-core publishes is finite, inside the joint ranges and
//! moves at most `velocity_max / policy_hz` per policy tick. Each case prints a `FAULT|` line for
//! `scripts/faults`' summary table.

mod common;
use common::cross::{
    Console, DrivesProcess, Killed, POSITION_MAX, free_port, max_step, next, watch_commands,
};

use std::io::Read;
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use vca_hw_drivers::can::UdpHub;
use vca_protocol::cdr;
use vca_protocol::msg::*;

const HOME: [f64; 7] = [0.3, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0];
/// Joint range and speed limit of the rig's joints (common::rig::sim_config): rad, rad/s.
const EXTRA: &str = "[safety]\ntable_z = -0.6\nworkspace_min = [-1.2, -1.2, -0.7]\n\
                     [watchdogs]\nworker_heartbeat_ms = 1000\noperator_heartbeat_ms = 600\n\
                     drive_feedback_ms = 200\ndrive_heartbeat_ms = 500\n";

/// A bad chunk made from the good one just sent.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Bad {
    Nan,
    WrongDimension,
    FromTheFuture,
    OutOfOrder,
    Duplicate,
    OutOfRange,
}

/// The left shoulder pan swinging around home (0.37 rad/s at most), the rest at home.
fn swing(t: u64, j: usize) -> f32 {
    let phase = 2.0 * std::f64::consts::PI * t as f64 / 150.0;
    (HOME[j % 7] + if j == 0 { 0.25 * phase.sin() } else { 0.0 }) as f32
}

/// Every 100 ms a good chunk from the newest Proprio's `t_obs`, then the queued bad one.
fn policy(c: &Console, inject: Arc<Mutex<Vec<Bad>>>) -> tokio::task::JoinHandle<()> {
    let k = c.bus.keys().clone();
    let proprio = c.bus.subscriber(vca_bus::topics::proprio(&k)).unwrap();
    let chunks = c.bus.publisher(vca_bus::topics::chunk(&k)).unwrap();
    let tag = vca_protocol::version::tag("vca_msgs/msg/ActionChunk");
    tokio::spawn(async move {
        let mut seq = 0;
        loop {
            let mut t_obs = None;
            while let Ok(Some(p)) = proprio.try_recv() {
                t_obs = Some(p.msg.t_obs);
            }
            if let Some(t) = t_obs {
                seq += 1;
                let mut good = common::chunk(seq, t, 50, 14, swing);
                good.header = Header::new(Time::now(), "policy");
                if chunks.put(&good).await.is_err() {
                    break;
                }
                let bad = inject.lock().unwrap().pop();
                if let Some(bad) = bad {
                    let mut b = good.clone();
                    match bad {
                        Bad::Nan => {
                            seq += 1;
                            b.seq = seq;
                            b.actions[3] = f32::NAN;
                        }
                        Bad::WrongDimension => {
                            seq += 1;
                            b = common::chunk(seq, t, 50, 13, swing);
                        }
                        Bad::FromTheFuture => b.t_obs = t + 1000,
                        Bad::OutOfOrder => b.seq = seq - 1,
                        Bad::Duplicate => {}
                        Bad::OutOfRange => {
                            seq += 1;
                            b.seq = seq;
                            b.actions[14 * 10] = 10.0;
                        }
                    }
                    let sent = if bad == Bad::Nan {
                        chunks
                            .put_raw_for_tests(cdr::to_vec(&b).unwrap(), tag.clone())
                            .await
                    } else {
                        chunks.put(&b).await
                    };
                    if sent.is_err() {
                        break;
                    }
                }
            }
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
    })
}

/// The RtStatus rejection counter a bad chunk should move.
type Counter = fn(&RejectionCounters) -> u64;

fn summary(fault: &str, expected: &str, observed: &str, within_limits: bool) {
    println!(
        "FAULT|{fault}|{expected}|{observed}|{}|none (nothing recorded)",
        if within_limits { "yes" } else { "no" }
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_chunks_from_the_worker_are_rejected_and_a_lost_console_makes_rt_core_hold() {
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
    // vca-rt with its log captured (what it logged is part of the reaction).
    let log_path = dir.path().join("vca-rt.log");
    let log = std::fs::File::create(&log_path).unwrap();
    let _rt = Killed(
        Command::new(env!("CARGO_BIN_EXE_vca-rt"))
            .arg("--config")
            .arg(&cfg)
            .args(["--rt-priority", "0", "--no-mlock", "--duration-s", "90"])
            .env("RUST_LOG", "info")
            .env("NO_COLOR", "1")
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(log)
            .spawn()
            .unwrap(),
    );
    let mut c = Console::connect("sim_pair", port).await;
    let stop = Arc::new(AtomicBool::new(false));
    let watcher = watch_commands(&c, stop.clone());
    c.status_until("Disabled", 20, |s| s.state == RtState::Disabled)
        .await;
    c.command(CommandKind::Enable).await;
    c.status_until("Idle after homing", 30, |s| s.state == RtState::Idle)
        .await;

    let inject = Arc::new(Mutex::new(Vec::new()));
    let _policy = policy(&c, inject.clone());
    let start = c
        .status_until("Executing", 10, |s| s.state == RtState::Executing)
        .await;
    let r0 = start.rejected;

    let cases: [(Bad, &str, Counter); 6] = [
        (Bad::Nan, "ml-worker chunk with NaN", |r| r.non_finite),
        (
            Bad::WrongDimension,
            "ml-worker chunk of wrong dimension",
            |r| r.wrong_dimension,
        ),
        (
            Bad::FromTheFuture,
            "ml-worker chunk with t_obs from the future",
            |r| r.malformed,
        ),
        (
            Bad::OutOfOrder,
            "ml-worker chunk out of order (seq below the last)",
            |r| r.out_of_order,
        ),
        (
            Bad::Duplicate,
            "ml-worker chunk with a duplicate seq",
            |r| r.duplicate,
        ),
        (
            Bad::OutOfRange,
            "ml-worker chunk outside the joint range",
            |r| r.out_of_range,
        ),
    ];
    let mut before = start;
    for (bad, fault, counter) in cases {
        inject.lock().unwrap().extend([bad; 3]);
        let deadline = Instant::now() + Duration::from_secs(15);
        while !inject.lock().unwrap().is_empty() {
            assert!(Instant::now() < deadline, "{bad:?} never sent");
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
        let want = counter(&before.rejected) + 3;
        if bad == Bad::Nan {
            // Refused on arrival, before rt-core's inbox: the log says so, and RtStatus counts
            // it with the inbox's refusals.
            let deadline = Instant::now() + Duration::from_secs(15);
            loop {
                let mut text = String::new();
                std::fs::File::open(&log_path)
                    .unwrap()
                    .read_to_string(&mut text)
                    .unwrap();
                let n = text
                    .lines()
                    .filter(|l| l.contains("chunk rejected") && l.contains("is not finite"))
                    .count();
                if n >= 3 {
                    assert_eq!(n, 3, "{text}");
                    break;
                }
                assert!(
                    Instant::now() < deadline,
                    "no NaN rejection logged:\n{text}"
                );
                tokio::time::sleep(Duration::from_millis(100)).await;
            }
        }
        let after = c
            .status_until(&format!("{bad:?} counted"), 10, |s| {
                counter(&s.rejected) >= want
            })
            .await;
        assert_eq!(counter(&after.rejected), want, "{bad:?}");
        // Only this reason moved.
        let total = |r: &RejectionCounters| {
            r.malformed
                + r.unknown_version
                + r.non_finite
                + r.wrong_dimension
                + r.stale
                + r.out_of_order
                + r.duplicate
                + r.out_of_range
        };
        assert_eq!(
            total(&after.rejected),
            total(&before.rejected) + 3,
            "{:?}",
            after.rejected
        );
        assert!(
            matches!(after.state, RtState::Executing),
            "kept executing the good chunks: {:?}",
            after.state
        );
        assert!(after.chunks_accepted > before.chunks_accepted);
        let observed = if bad == Bad::Nan {
            "3 of 3 refused by vca-rt's bus layer on arrival (logged: chunk rejected, not finite), counted in RtStatus.rejected.non_finite, kept executing"
                .to_owned()
        } else {
            "3 of 3 rejected and counted in RtStatus.rejected, kept executing".to_owned()
        };
        summary(
            fault,
            "rejected; good chunks still executed",
            &observed,
            true,
        );
        before = after;
    }
    // The three NaN chunks, refused on arrival, are the only non-finite ones counted.
    assert_eq!(before.rejected.non_finite, r0.non_finite + 3);

    // The console vanishes (heartbeats stop): rt-core holds; back: it executes again.
    c.operator.store(false, Ordering::Relaxed);
    let held = c
        .status_until("operator absent, holding", 10, |s| {
            !s.operator_present && s.state == RtState::Idle
        })
        .await;
    tokio::time::sleep(Duration::from_millis(300)).await;
    while let Ok(Some(_)) = c.proprio.try_recv() {}
    let mut still = 0.0f64;
    for _ in 0..10 {
        let p = next(&c.proprio, "Proprio").await;
        still = still.max(p.joint_velocities[0].abs());
    }
    assert!(still < 0.01, "holding: {still} rad/s ({:?})", held.state);
    c.operator.store(true, Ordering::Relaxed);
    c.status_until("operator back, executing", 10, |s| {
        s.operator_present && s.state == RtState::Executing
    })
    .await;

    stop.store(true, Ordering::Relaxed);
    let commanded = watcher.join().unwrap();
    assert!(
        commanded.actions > 100,
        "{} actions seen",
        commanded.actions
    );
    assert!(
        commanded.violations.is_empty(),
        "{:?}",
        &commanded.violations[..commanded.violations.len().min(5)]
    );
    summary(
        "operator console heartbeat lost",
        "hold (Idle, arms still); executes again when it is back",
        &format!("Idle, operator_present false, pan {still:.4} rad/s; Executing again"),
        true,
    );
    println!(
        "FAULT_NOTE|commanded actions checked: {} (finite, |q| <= {POSITION_MAX} rad, step <= {:.3} rad/tick): {} violations",
        commanded.actions,
        max_step(),
        commanded.violations.len()
    );
    c.close().await;
    drop(hubs);
}
