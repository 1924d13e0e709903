//! The main job end to end: `vca demo` brings up the simulated drives of both arms and
//! `vca-rt` as separate processes and drives them with chunks over zenoh; every chunk must be
//! accepted and executed, with the joints tracking the plan. Needs the sibling binaries
//! (`vca-rt`, `vca-sim-drives`) built beside `vca`, as a workspace test run does.

use std::net::{TcpListener, UdpSocket};
use std::path::Path;
use std::process::Command;

fn free_udp() -> u16 {
    UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

fn figure(out: &str, name: &str) -> f64 {
    out.lines()
        .find_map(|l| {
            l.strip_prefix(name)?
                .split_whitespace()
                .next()?
                .parse()
                .ok()
        })
        .unwrap_or_else(|| panic!("no figure {name} in:\n{out}"))
}

#[test]
fn the_demo_executes_every_chunk_on_the_simulated_arms() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap();
    let exe = Path::new(env!("CARGO_BIN_EXE_vca"));
    for sibling in ["vca-rt", "vca-sim-drives"] {
        assert!(
            exe.with_file_name(sibling).exists(),
            "{sibling} is not built next to {}: run the workspace's tests (scripts/test)",
            exe.display()
        );
    }
    // config/sim.toml on free ports, the URDF by absolute path.
    let text = std::fs::read_to_string(root.join("config/sim.toml")).unwrap();
    let zenoh = TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let urdf = root.join("config/bimanual_ur5.urdf");
    let text = text
        .replace(
            "udp:127.0.0.1:20001",
            &format!("udp:127.0.0.1:{}", free_udp()),
        )
        .replace(
            "udp:127.0.0.1:20002",
            &format!("udp:127.0.0.1:{}", free_udp()),
        )
        .replace("tcp/127.0.0.1:7447", &format!("tcp/127.0.0.1:{zenoh}"))
        .replace(
            "urdf = \"bimanual_ur5.urdf\"",
            &format!("urdf = {:?}", urdf.display().to_string()),
        );
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("sim.toml");
    std::fs::write(&config, text).unwrap();

    let out = Command::new(exe)
        .arg("demo")
        .arg("--config")
        .arg(&config)
        .args(["--duration-s", "4", "--gap-ms", "300"])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(
        out.status.success(),
        "vca demo failed:\n{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let sent = figure(&stdout, "demo_chunks_sent ");
    let accepted = figure(&stdout, "demo_chunks_accepted ");
    assert!(sent >= 10.0, "{stdout}");
    // The last chunk may still be in flight when the demo stops.
    assert!(accepted >= sent - 1.0, "{stdout}");
    assert_eq!(figure(&stdout, "demo_chunks_rejected "), 0.0, "{stdout}");
    assert!(
        figure(&stdout, "demo_max_tracking_error ") < 0.05,
        "{stdout}"
    );
}
