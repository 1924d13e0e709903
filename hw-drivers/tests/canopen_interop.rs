//! Our CiA 402 master against drives made of the Python `canopen` package's LocalNode (PyPI),
//! a CANopen stack nobody here wrote (python/crosscheck/canopen_slave.py): NMT, SDO
//! configuration, PDO mapping through SDO, the CiA 402 state machine to operation enabled, and
//! cyclic synchronous position exchange, over the UDP CAN bus.
//!
//! Needs the project venv (`scripts/setup-python`) or `VCA_PYTHON`; fails without one unless
//! `VCA_SKIP_PY_ORACLES=1` says to skip it on purpose.

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Command, Stdio};
use std::sync::Arc;
use std::time::Duration;

use vca_hw_drivers::can::{Clock, MonotonicClock, UdpEndpoint, UdpHub};
use vca_hw_drivers::canopen::cia402::State;
use vca_hw_drivers::canopen::{AxisKind, BusMaster, JointScale, MasterConfig, MasterPhase, NodeId};

#[test]
fn our_master_drives_canopen_local_nodes_to_operation_enabled() {
    let Some(python) = vca_test_support::oracle_python("the canopen interop check") else {
        return;
    };
    let hub = UdpHub::bind("127.0.0.1:0".parse().unwrap()).unwrap();
    let nodes = [3u8, 5];
    let script =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../python/crosscheck/canopen_slave.py");
    let mut child = Command::new(&python)
        .arg(&script)
        .arg(hub.local_addr().to_string())
        .args(nodes.map(|n| n.to_string()))
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .expect("starting the canopen slaves");
    let mut lines = BufReader::new(child.stdout.take().unwrap()).lines();
    assert_eq!(lines.next().unwrap().unwrap(), "ready");

    let clock: Arc<dyn Clock> = Arc::new(MonotonicClock::new());
    let ep = UdpEndpoint::connect("127.0.0.1:0".parse().unwrap(), hub.local_addr()).unwrap();
    let axes: Vec<(NodeId, AxisKind)> = nodes
        .iter()
        .map(|&n| {
            (
                NodeId::new(n).unwrap(),
                AxisKind::Joint(JointScale::new(4096, 100.0, false, 0.0).unwrap()),
            )
        })
        .collect();
    let mut master = BusMaster::new(ep, clock.clone(), MasterConfig::default(), &axes).unwrap();
    let startup = master.run_startup(Duration::from_secs(15));
    if let Err(e) = &startup {
        drop(child.stdin.take());
        let rest: Vec<String> = lines.map_while(Result::ok).collect();
        let _ = child.wait();
        panic!(
            "start-up against canopen LocalNodes failed: {e}\nslave log:\n{}",
            rest.join("\n")
        );
    }
    assert_eq!(master.phase(), MasterPhase::Operational);
    for a in master.axes() {
        assert_eq!(a.feedback().state, Some(State::OperationEnabled), "{a:?}");
    }

    // Cyclic synchronous position: ramp each joint by 0.2 rad over 100 cycles (the Python
    // drive moves at most 200 counts per SYNC, about 0.49 mrad).
    let period = 4_000_000u64;
    let base: Vec<f64> = master
        .axes()
        .iter()
        .map(|a| a.feedback().position)
        .collect();
    let mut t = clock.now_ns() + period;
    let mut received = 0;
    for k in 0..150u64 {
        while clock.now_ns() < t {
            std::thread::sleep(Duration::from_micros(200));
        }
        let ramp = 0.2 * (k.min(100) as f64 / 100.0);
        let targets: Vec<f64> = base.iter().map(|b| b + ramp).collect();
        master.write_targets(&targets).unwrap();
        master.send_sync().unwrap();
        let report = master.read_feedback(t + 3_500_000).unwrap();
        received += u64::from(report.received);
        t += period;
    }
    for (a, b) in master.axes().iter().zip(&base) {
        let moved = a.feedback().position - b;
        assert!(
            (moved - 0.2).abs() < 0.01,
            "node moved {moved} rad, asked 0.2"
        );
    }
    // Real time against a Python process on a shared machine: a working exchange, not
    // punctuality (frames past their deadline count as lost).
    assert!(
        received >= 150 * 2 * 2 / 2,
        "received {received} feedback frames"
    );

    drop(child.stdin.take());
    let rest: Vec<String> = lines.map_while(Result::ok).collect();
    assert!(child.wait().unwrap().success(), "{rest:?}");
    assert!(
        rest.iter().all(|l| l.contains("statusword 0x0237")),
        "{rest:?}"
    );
}
