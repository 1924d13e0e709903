//! Fault injection across processes: the zenoh link between rt-core and the ml-worker cut and
//! restored. `vca-rt` runs as one process (a peer listening for the console, and linked to a
//! `vca-router` process it connects to), each arm's drives in their own `vca-sim-drives`
//! process; this test is the operator's console (linked to `vca-rt` directly) and, on a second
//! zenoh session in client mode through the router, the ml-worker (health reports, and chunks
//! from the Proprio it receives through the router). Killing the router (SIGKILL) cuts every
//! path between the worker and rt-core while the console stays linked:
//! - rt-core finishes the chunk it has buffered (the arms keep moving after the cut), then holds
//!   (`Starved`, speed 0), with the ml-worker's health lost after `worker_heartbeat_ms`; the
//!   starvation is counted in `RtStatus.starvation_events`;
//! - a new router on the same port: both sessions (vca-rt's and the worker's) link again by
//!   themselves (zenoh's connect retry), health and chunks flow, rt-core executes new chunks.
//!
//! Throughout, every commanded Action is finite, in range and within one tick's speed limit.
//! Prints a `FAULT|` line for `scripts/faults`, with the measured times.

mod common;
#[path = "common/faults_net.rs"]
mod faults_net;

use common::cross::{Console, DrivesProcess, free_port, next, start_vca_rt};
use faults_net::*;

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use vca_bus::{Bus, BusConfig, Mode};
use vca_hw_drivers::can::UdpHub;
use vca_protocol::msg::*;

const HOME: [f64; 7] = [0.3, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0];
/// The ml-worker counts as lost after 500 ms without health reports; the console after 1 s.
const EXTRA: &str = "[safety]\ntable_z = -0.6\nworkspace_min = [-1.2, -1.2, -0.7]\n\
                     [watchdogs]\nworker_heartbeat_ms = 500\ndrive_feedback_ms = 200\n\
                     drive_heartbeat_ms = 500\n";

/// The left shoulder pan swinging around home (one turn in 3 s, 0.52 rad/s at most), the right
/// one the same a quarter turn later, the rest at home.
fn swing(t: u64, j: usize) -> f32 {
    let phase = 2.0 * std::f64::consts::PI * t as f64 / 150.0;
    let d = match j {
        0 => 0.25 * phase.sin(),
        7 => 0.25 * phase.cos(),
        _ => 0.0,
    };
    (HOME[j % 7] + d) as f32
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_cut_link_to_the_worker_makes_rt_core_finish_its_chunk_and_hold_and_it_heals_by_itself() {
    let hubs: Vec<UdpHub> = (0..2)
        .map(|_| UdpHub::bind(common::sim_arm::any()).unwrap())
        .collect();
    let _drives = [
        DrivesProcess::start(hubs[0].local_addr(), "left"),
        DrivesProcess::start(hubs[1].local_addr(), "right"),
    ];
    let router_ep = format!("tcp/127.0.0.1:{}", free_port());
    let router = start_router(&router_ep);
    let port = free_port();
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("robot.toml");
    let listen = format!("listen = [\"tcp/127.0.0.1:{port}\"]\n");
    let text = common::rig::sim_config(
        [hubs[0].local_addr(), hubs[1].local_addr()],
        port,
        &HOME,
        EXTRA,
    );
    assert!(text.contains(&listen));
    // vca-rt also links to the router (and re-links by itself when it is back).
    let text = text.replace(&listen, &format!("{listen}connect = [\"{router_ep}\"]\n"));
    // No gossip: the console (linked to vca-rt only) must not learn of the router and link to
    // it, so that the router carries the worker's traffic only.
    let text = format!("{text}[zenoh.overrides]\n\"scouting/gossip/enabled\" = 'false'\n");
    std::fs::write(&cfg, text).unwrap();
    let _rt = start_vca_rt(std::path::Path::new(env!("CARGO_BIN_EXE_vca-rt")), &cfg, 80);
    let mut c = Console::connect("sim_pair", port).await;
    // The console's session sends no health reports: the worker below does, through the router.
    c.worker.store(false, Ordering::Relaxed);

    let mut wcfg = BusConfig::loopback("sim_pair", &[], std::slice::from_ref(&router_ep)).unwrap();
    wcfg.zenoh.mode = Mode::Client;
    let wbus = Bus::open(&wcfg).await.unwrap();
    let on = Arc::new(AtomicBool::new(true));
    let counts = Arc::new(WorkerCounts::default());
    let _worker = worker(&wbus, on.clone(), counts.clone(), swing);

    let stop = Arc::new(AtomicBool::new(false));
    let watcher = watch_commands(&c, stop.clone());

    status_until_draining(&c, "Disabled", 20, |s| s.state == RtState::Disabled).await;
    c.command(CommandKind::Enable).await;
    eprintln!("faults_link: enable sent");
    // Homing, then the worker's chunks (they arrive from the start).
    status_until_draining(&c, "enabled", 20, |s| {
        matches!(
            s.state,
            RtState::Homing | RtState::Idle | RtState::Executing
        )
    })
    .await;
    status_until_draining(&c, "Executing the worker's chunks", 15, |s| {
        s.state == RtState::Executing
    })
    .await;
    tokio::time::sleep(Duration::from_millis(1500)).await;
    let before = c.newest_status().await;
    eprintln!("faults_link: executing; cutting the link");
    assert_eq!(before.state, RtState::Executing);
    assert!(before.worker_alive);

    // The cut: the router dies, the worker's chunks, health and Proprio stop.
    while let Ok(Some(_)) = c.proprio.try_recv() {}
    while let Ok(Some(_)) = c.status.try_recv() {}
    let cut = Instant::now();
    drop(router);
    let sent_at_cut = counts.sent.load(Ordering::Relaxed);
    // Until rt-core holds: it keeps executing the buffered chunk (the arms move), the worker's
    // health is seen lost, then Starved.
    let mut moving_after_cut = 0.0f64;
    let mut lost_after = None;
    let mut last_executing = Duration::ZERO;
    let held = loop {
        assert!(
            cut.elapsed() < Duration::from_secs(15),
            "no hold within 15 s of the cut"
        );
        tokio::select! {
            p = next(&c.proprio, "Proprio") => {
                let v = p.joint_velocities[0].abs().max(p.joint_velocities[7].abs());
                moving_after_cut = moving_after_cut.max(v);
            }
            s = next(&c.status, "RtStatus") => {
                if !s.worker_alive && lost_after.is_none() {
                    lost_after = Some(cut.elapsed());
                }
                if s.state == RtState::Executing {
                    last_executing = cut.elapsed();
                }
                if matches!(s.state, RtState::Starved | RtState::Idle) {
                    break s;
                }
                assert_eq!(s.state, RtState::Executing, "{s:?}");
            }
        }
    };
    let held_after = cut.elapsed();
    eprintln!("faults_link: held");
    assert!(
        moving_after_cut > 0.1,
        "the buffered chunk was executed after the cut: pan speed up to {moving_after_cut} rad/s"
    );
    // The chunks ran out while the arms moved: Starved (Idle once still for a while).
    assert_eq!(
        held.starvation_events,
        before.starvation_events + 1,
        "the starvation is counted"
    );
    assert!(
        held.operator_present,
        "the console's link was not cut: {held:?}"
    );
    let lost = c
        .status_until("worker health lost", 10, |s| !s.worker_alive)
        .await;
    let lost_after = lost_after.unwrap_or_else(|| cut.elapsed());
    tokio::time::sleep(Duration::from_millis(300)).await;
    let still = pan_speed_of_next(&c, 25).await;
    assert!(still < 0.01, "holding still while cut off: {still} rad/s");
    let during = c.newest_status().await;
    assert!(
        matches!(during.state, RtState::Starved | RtState::Idle),
        "{:?}",
        during.state
    );
    assert!(
        during.chunks_accepted <= before.chunks_accepted + 30,
        "no chunks arrive while cut off"
    );
    let accepted_cut = during.chunks_accepted;
    assert!(!lost.worker_alive);
    assert!(
        counts.sent.load(Ordering::Relaxed) >= sent_at_cut,
        "the worker keeps its loop"
    );

    // Restored: a new router on the same port; both sessions link again by themselves.
    tokio::time::sleep(Duration::from_millis(1000)).await;
    let down = cut.elapsed();
    let restored = Instant::now();
    let proprio_at_restore = counts.proprio.load(Ordering::Relaxed);
    let _router = start_router(&router_ep);
    eprintln!("faults_link: router restarted");
    let back = c
        .status_until("worker health back", 30, |s| s.worker_alive)
        .await;
    let health_back_after = restored.elapsed();
    let exec = c
        .status_until("executing new chunks", 20, |s| {
            s.state == RtState::Executing && s.chunks_accepted > accepted_cut
        })
        .await;
    let executing_after = restored.elapsed();
    eprintln!("faults_link: executing again");
    let _ = back;
    let moving = pan_speed_of_next(&c, 25).await;
    assert!(moving > 0.02, "moving again: {moving} rad/s");
    assert!(
        counts.proprio.load(Ordering::Relaxed) > proprio_at_restore,
        "the worker receives Proprio again"
    );
    let after = c.newest_status().await;
    assert!(after.chunks_accepted > exec.chunks_accepted || after.state == RtState::Executing);
    assert_eq!(
        after.starvation_events, held.starvation_events,
        "no further starvation once restored"
    );

    on.store(false, Ordering::Relaxed);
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
    let ms = |d: Duration| d.as_millis();
    println!(
        "FAULT|zenoh link rt-core <-> ml-worker cut (router killed, SIGKILL, {} ms down) and restored (new router on the port)|\
         finishes the buffered chunk, then Starved and holding (counted); worker health lost; both sessions re-link by themselves and new chunks execute|\
         executed the buffered chunk (pan up to {moving_after_cut:.2} rad/s) for {} ms after the cut, Starved at {} ms (starvation_events +1), \
         worker health lost at {} ms, held at {still:.4} rad/s; restored: health back after {} ms, executing new chunks after {} ms|{}|none (nothing recorded)",
        ms(down),
        ms(last_executing),
        ms(held_after),
        ms(lost_after),
        ms(health_back_after),
        ms(executing_after),
        commanded.cell()
    );
    c.close().await;
    wbus.close().await.unwrap();
    drop(hubs);
}
