//! `config/sim.toml` for the cross-process tests: free ports (zenoh, both CAN hubs), the URDF by
//! absolute path, optionally the watchdogs relaxed for a loaded test machine.

use std::net::{TcpListener, UdpSocket};
use std::path::{Path, PathBuf};

use crate::workspace_root as root;

fn free_udp() -> u16 {
    UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

fn free_tcp() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// config/sim.toml on free ports (zenoh, both CAN hubs), the URDF by absolute path, written to
/// `dir`, with the watchdogs relaxed: the drives' tenfold (feedback 200 ms, heartbeat 1 s), the
/// operator's and the worker's fivefold (5 s, 10 s). The tests run debug builds of every process
/// on a shared 2-core machine, where a 20 ms feedback gap or a heartbeat thread starved for a
/// second is load, not a fault; at load 15-35 the shipped values latched FeedbackLost and
/// OperatorLost e-stops that the tests are not about (the watchdogs have their own tests in
/// rt-core). The benchmarks use [`sim_config_as_shipped`].
pub fn sim_config(dir: &Path) -> PathBuf {
    let config = sim_config_as_shipped(dir);
    let text = std::fs::read_to_string(&config).unwrap();
    let relaxed = [
        ("drive_feedback_ms = 20\n", "drive_feedback_ms = 200\n"),
        ("drive_heartbeat_ms = 100\n", "drive_heartbeat_ms = 1000\n"),
        (
            "operator_heartbeat_ms = 1000\n",
            "operator_heartbeat_ms = 5000\n",
        ),
        (
            "worker_heartbeat_ms = 2000\n",
            "worker_heartbeat_ms = 10000\n",
        ),
    ];
    let mut text = text;
    for (shipped, test) in relaxed {
        assert!(text.contains(shipped), "config/sim.toml has no {shipped:?}");
        text = text.replace(shipped, test);
    }
    std::fs::write(&config, text).unwrap();
    config
}

/// config/sim.toml on free ports (zenoh, both CAN hubs), the URDF by absolute path, written to
/// `dir`; everything else as shipped.
pub fn sim_config_as_shipped(dir: &Path) -> PathBuf {
    let text = std::fs::read_to_string(root().join("config/sim.toml")).unwrap();
    let urdf = root().join("config/bimanual_ur5.urdf");
    let text = text
        .replace(
            "udp:127.0.0.1:20001",
            &format!("udp:127.0.0.1:{}", free_udp()),
        )
        .replace(
            "udp:127.0.0.1:20002",
            &format!("udp:127.0.0.1:{}", free_udp()),
        )
        .replace(
            "tcp/127.0.0.1:7447",
            &format!("tcp/127.0.0.1:{}", free_tcp()),
        )
        .replace(
            "urdf = \"bimanual_ur5.urdf\"",
            &format!("urdf = {:?}", urdf.display().to_string()),
        );
    let config = dir.join("sim.toml");
    std::fs::write(&config, text).unwrap();
    config
}
