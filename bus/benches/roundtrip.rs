//! zenoh round trip of an ActionChunk (K=100, 14-D) between two processes on loopback, 10,000
//! rounds: `cargo bench -p vca-bus --bench roundtrip`. Runs `vca-ping --spawn-pong` and passes
//! its `name value unit` lines through. Targets on the 2-core CI machine: p50 < 150 us,
//! p99 < 500 us.

use std::process::Command;

fn main() {
    if !std::env::args().any(|a| a == "--bench") {
        return; // `cargo test --benches` builds and starts bench targets: nothing to do then.
    }
    let config = concat!(env!("CARGO_MANIFEST_DIR"), "/../config/robot.toml");
    let status = Command::new(env!("CARGO_BIN_EXE_vca-ping"))
        .args(["--config", config, "--spawn-pong", "--rounds", "10000"])
        .status()
        .expect("running vca-ping");
    assert!(status.success(), "vca-ping failed: {status}");
}
