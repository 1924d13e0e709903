//! Our simulated CiA 402 drives (`vca-sim-drives`, a separate process hosting the UDP CAN hub)
//! driven by the Python `canopen` package (PyPI) as master, a CANopen stack nobody here wrote
//! (python/crosscheck/canopen_master.py): NMT reset and boot-up, SDO expedited, segmented and
//! aborted transfers, PDO configuration with canopen's own PDO code, its CiA 402 state machine
//! (`BaseNode402`) to operation enabled in cyclic synchronous position mode, and a ramp of
//! targets the drives follow.
//!
//! Needs the project venv (`scripts/setup-python`) or `VCA_PYTHON`; fails without one unless
//! `VCA_SKIP_PY_ORACLES=1` says to skip it on purpose.

use std::io::{BufRead, BufReader};
use std::net::UdpSocket;
use std::path::Path;
use std::process::{Child, Command, Stdio};

struct Killed(Child);
impl Drop for Killed {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

#[test]
fn canopen_as_master_drives_our_simulated_drives() {
    let Some(python) = vca_test_support::oracle_python("the canopen interop check") else {
        return;
    };
    let port = UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let hub = format!("127.0.0.1:{port}");
    let mut sim = Command::new(env!("CARGO_BIN_EXE_vca-sim-drives"))
        .args(["--listen", &hub, "--nodes", "1-3", "--duration-s", "60"])
        .stdout(Stdio::piped())
        .spawn()
        .expect("starting vca-sim-drives");
    let mut sim_out = BufReader::new(sim.stdout.take().unwrap()).lines();
    let _sim = Killed(sim);
    loop {
        let line = sim_out.next().expect("vca-sim-drives ended").unwrap();
        if line == "ready" {
            break;
        }
    }
    let script =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../python/crosscheck/canopen_master.py");
    let out = Command::new(&python)
        .arg(&script)
        .arg(&hub)
        .args(["1", "2"])
        .output()
        .expect("running the canopen master");
    let stdout = String::from_utf8_lossy(&out.stdout);
    println!("{stdout}{}", String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success(), "canopen master failed:\n{stdout}");
    let ok: Vec<&str> = stdout.lines().filter(|l| l.starts_with("ok ")).collect();
    assert_eq!(ok.len(), 2, "{stdout}");
    assert!(ok.iter().all(|l| l.contains("CiA 402")), "{stdout}");
}
