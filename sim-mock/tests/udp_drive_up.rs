//! Drive-up and cyclic exchange across the cross-process UDP bus: the master on one endpoint,
//! the simulated drives on another, through a hub; the drives run in a thread, and in a
//! separate process (the `vca-sim-drives` binary). Real time (the UDP bus has no simulated
//! clock): 0.5 s of cyclic exchange at 250 Hz each.

mod common;

use std::io::{BufRead, BufReader};
use std::net::SocketAddr;
use std::process::{Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use common::{GRIPPER_NODE, PERIOD_NS, axis_kinds, sim_drives};
use vca_hw_drivers::can::{Clock, MonotonicClock, UdpEndpoint, UdpHub};
use vca_hw_drivers::canopen::cia402::State;
use vca_hw_drivers::canopen::{BusMaster, MasterConfig, MasterPhase};
use vca_sim_mock::SimBus;

fn any() -> SocketAddr {
    "127.0.0.1:0".parse().unwrap()
}

/// Starts up 7 drives through `hub` and runs 125 cycles; checks accounting.
fn drive_up_and_cycle(hub: SocketAddr) {
    let nodes: Vec<u8> = (1..=7).collect();
    let clock: Arc<dyn Clock> = Arc::new(MonotonicClock::new());
    let ep = UdpEndpoint::connect(any(), hub).unwrap();
    let mut master = BusMaster::new(
        ep,
        clock.clone(),
        MasterConfig::default(),
        &axis_kinds(&nodes),
    )
    .unwrap();
    master
        .run_startup(Duration::from_secs(10))
        .expect("start-up over UDP");
    assert_eq!(master.phase(), MasterPhase::Operational);
    assert!(
        master
            .axes()
            .iter()
            .all(|a| a.feedback().state == Some(State::OperationEnabled))
    );
    let bases: Vec<f64> = master
        .axes()
        .iter()
        .map(|a| a.feedback().position)
        .collect();
    let mut t0 = clock.now_ns() + PERIOD_NS;
    let cycles = 125;
    for k in 0..cycles {
        while clock.now_ns() < t0 {
            std::thread::sleep(Duration::from_nanos(
                t0.saturating_sub(clock.now_ns()).min(1_000_000),
            ));
        }
        let targets: Vec<f64> = (0..7)
            .map(|i| common::target(i, k, bases[i], nodes[i] == GRIPPER_NODE))
            .collect();
        master.write_targets(&targets).unwrap();
        master.send_sync().unwrap();
        let report = master.read_feedback(t0 + 3_500_000).unwrap();
        assert_eq!(report.lost, 0, "cycle {k}: drive lost");
        t0 += PERIOD_NS;
    }
    let s = master.stats();
    assert_eq!(s.cycles, cycles);
    assert_eq!(s.expected, cycles * 14);
    assert_eq!(
        s.expected,
        s.received + s.lost,
        "every feedback frame accounted for"
    );
    // Real time on a shared 2-core machine: feedback that misses its 3.5 ms deadline under load is
    // counted as lost (asserted exactly above); this only tells a working exchange from a broken
    // one, not how punctual the machine is (no timing assertions in tests).
    assert!(
        s.received * 2 >= s.expected,
        "received {} of {}",
        s.received,
        s.expected
    );
}

#[test]
fn drive_up_across_the_udp_bus_with_drives_in_a_thread() {
    let hub = UdpHub::bind(any()).unwrap();
    let addr = hub.local_addr();
    let stop = Arc::new(AtomicBool::new(false));
    let sims = {
        let stop = stop.clone();
        let ep = UdpEndpoint::connect(any(), addr).unwrap();
        std::thread::spawn(move || {
            let nodes: Vec<u8> = (1..=7).collect();
            let mut sims = SimBus::new(
                Arc::new(MonotonicClock::new()),
                sim_drives(&nodes),
                vec![ep],
            );
            while !stop.load(Ordering::Relaxed) {
                sims.wait_and_poll(Duration::from_micros(200)).unwrap();
            }
            sims.drives()
                .iter()
                .all(|d| d.state() == State::OperationEnabled)
        })
    };
    drive_up_and_cycle(addr);
    stop.store(true, Ordering::Relaxed);
    assert!(
        sims.join().unwrap(),
        "every simulated drive ended operation enabled"
    );
}

#[test]
fn drive_up_across_the_udp_bus_with_drives_in_another_process() {
    let hub = UdpHub::bind(any()).unwrap();
    let addr = hub.local_addr();
    let child = Command::new(env!("CARGO_BIN_EXE_vca-sim-drives"))
        .args([
            "--hub",
            &addr.to_string(),
            "--nodes",
            "1-7",
            "--bus",
            "arm-test",
            "--duration-s",
            "30",
        ])
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let mut child = KillOnDrop(child);
    let mut out = BufReader::new(child.0.stdout.take().unwrap());
    let deadline = Instant::now() + Duration::from_secs(10);
    let mut line = String::new();
    while line.trim() != "ready" {
        line.clear();
        assert!(
            out.read_line(&mut line).unwrap() > 0 && Instant::now() < deadline,
            "vca-sim-drives did not start"
        );
    }
    drive_up_and_cycle(addr);
}

/// Kills the child process however the test ends.
struct KillOnDrop(std::process::Child);

impl Drop for KillOnDrop {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

#[test]
fn vca_sim_drives_can_host_the_hub_itself() {
    // A free port (taken back from the OS; a race with other processes is unlikely here).
    let addr = std::net::UdpSocket::bind(any())
        .unwrap()
        .local_addr()
        .unwrap();
    let child = Command::new(env!("CARGO_BIN_EXE_vca-sim-drives"))
        .args(["--listen", &addr.to_string(), "--duration-s", "30"])
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let mut child = KillOnDrop(child);
    let mut out = BufReader::new(child.0.stdout.take().unwrap());
    let mut line = String::new();
    while line.trim() != "ready" {
        line.clear();
        assert!(
            out.read_line(&mut line).unwrap() > 0,
            "vca-sim-drives did not start"
        );
    }
    drive_up_and_cycle(addr);
}

#[test]
fn sim_drives_help_names_the_flags() {
    let out = Command::new(env!("CARGO_BIN_EXE_vca-sim-drives"))
        .arg("--help")
        .output()
        .unwrap();
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    for flag in ["--hub", "--listen", "--nodes", "--bus", "not settled"] {
        assert!(text.contains(flag), "--help lacks {flag}");
    }
    let bad = Command::new(env!("CARGO_BIN_EXE_vca-sim-drives"))
        .args(["--nodes", "0-3"])
        .output()
        .unwrap();
    assert_eq!(bad.status.code(), Some(2));
}
