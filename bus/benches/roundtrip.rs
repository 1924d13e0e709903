//! zenoh round trip of an ActionChunk (K=100, 14-D) between two processes on loopback, 10,000
//! rounds: `cargo bench -p vca-bus --bench roundtrip`. Runs `vca-ping --spawn-pong` and passes
//! its `name value unit` lines through, twice: scheduled freely, and with both processes pinned
//! to CPU 0 (`taskset -c 0`, where taskset exists). Target on the 2-core CI machine: p50 under
//! 150 us, p99 under 500 us.
//!
//! Why both: on a virtual machine, waking a thread that sleeps on another, idle vCPU costs an
//! inter-processor interrupt through the hypervisor (tens of µs), and every round trip has at
//! least four such wake-ups. Pinning the non-real-time communication processes to one
//! housekeeping core, as a robot computer does anyway to keep the servo core free, removes them.

use std::process::Command;

fn run(prefix: &[&str], name: &str) {
    let config = concat!(env!("CARGO_MANIFEST_DIR"), "/../config/robot.toml");
    let ping = env!("CARGO_BIN_EXE_vca-ping");
    let mut cmd = Command::new(prefix.first().copied().unwrap_or(ping));
    if !prefix.is_empty() {
        cmd.args(&prefix[1..]).arg(ping);
    }
    let status = cmd
        .args(["--config", config, "--spawn-pong", "--rounds", "10000"])
        .args(["--figure-name", name])
        .env("RUST_LOG", "warn")
        .status()
        .expect("running vca-ping");
    assert!(status.success(), "vca-ping failed: {status}");
}

fn main() {
    if !std::env::args().any(|a| a == "--bench") {
        return; // `cargo test --benches` builds and starts bench targets: nothing to do then.
    }
    run(&[], "zenoh_roundtrip_action_chunk_k100_d14");
    if Command::new("taskset").arg("-V").output().is_ok() {
        run(
            &["taskset", "-c", "0"],
            "zenoh_roundtrip_action_chunk_k100_d14_cpu0",
        );
    }
}
