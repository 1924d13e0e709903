//! Prompt to first arm motion across the real processes: the simulated drives of both arms on
//! UDP CAN, `vca-rt`, `vca-sim-scene` (ground-truth masks, scripted expert), zenoh on loopback;
//! this process is the operator (Enable, heartbeats, prompts as the console sends them).
//!
//! Per prompt: with the arms at rest at home, a click on a block's head-camera pixel; the time
//! from the Prompt's stamp to the stamp of the first Action (what rt-core commanded, published
//! every policy tick, 20 ms) whose positions differ from the ones before the prompt by more than
//! 0.1 mrad ("commanded speed leaves zero"); then a reset, and the arms go home before the next
//! prompt. Blocks in turn. Prints `name value unit` lines.
//!
//! `cargo bench -p vca-launcher --bench prompt_to_motion` (release; the sibling binaries must be
//! built in release too: `cargo build --release -p vca-launcher -p vca-rt-core -p vca-sim-mock
//! -p vca-sim-scene --bins`). `VCA_BENCH_PROMPTS=N` sets the number of prompts (default 50; 5 is
//! the CI-sized run). `VCA_BIN_DIR=<folder>` measures the binaries there instead (e.g. a
//! debug-built benchmark measuring `$CARGO_TARGET_DIR/release`).

#[path = "../tests/common/mod.rs"]
mod common;

use std::time::{Duration, Instant};

use common::SimRig;

/// The threshold of "moved", rad (gripper strokes): 0.1 mrad, above the `f32` rounding of a
/// resting command.
const MOVED: f32 = 1e-4;

fn percentile(sorted: &[f64], p: f64) -> f64 {
    let i = ((sorted.len() as f64 - 1.0) * p).round() as usize;
    sorted[i.min(sorted.len() - 1)]
}

fn main() {
    if std::env::args().any(|a| a == "--list") {
        return;
    }
    let n: usize = std::env::var("VCA_BENCH_PROMPTS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(50);
    let started = Instant::now();
    // `VCA_BENCH_RELAXED_WATCHDOGS=1`: the tests' tenfold drive watchdogs (for a machine too
    // loaded for 20 ms feedback), else config/sim.toml as shipped.
    let relaxed = std::env::var_os("VCA_BENCH_RELAXED_WATCHDOGS").is_some_and(|v| v == "1");
    println!(
        "prompt_to_motion_relaxed_watchdogs {} bool",
        u8::from(relaxed)
    );
    let mut rig = SimRig::start_with(1, 2.0, relaxed);
    let blocks: Vec<u16> = rig.scene.objects.iter().map(|o| o.id).collect();
    let home = rig.home.clone();
    let mut latencies = Vec::with_capacity(n);
    for i in 0..n {
        rig.wait_for(Duration::from_secs(60), "the arms at rest at home", |s| {
            s.at_rest_home(&home, 0.01)
        });
        let base = rig.command().expect("rt-core publishes its commands");
        let block = blocks[i % blocks.len()];
        let sent = rig.click_object(block);
        let deadline = Instant::now() + Duration::from_secs(30);
        let moved = loop {
            if let Some(t) = rig.first_motion_after(sent, &base, MOVED) {
                break t;
            }
            assert!(
                Instant::now() < deadline,
                "prompt {i}: no motion within 30 s; events {:?}",
                rig.drain_events()
            );
            rig.check_alive();
            std::thread::sleep(Duration::from_millis(5));
        };
        latencies.push((moved - sent) as f64 / 1e6);
        rig.reset();
        rig.drain_events();
    }
    let s = rig.status();
    let overruns = rig.seen.lock().unwrap().overruns;
    latencies.sort_by(f64::total_cmp);
    println!("prompt_to_motion_prompts {n} count");
    println!("prompt_to_motion_p50 {:.1} ms", percentile(&latencies, 0.5));
    println!(
        "prompt_to_motion_p99 {:.1} ms",
        percentile(&latencies, 0.99)
    );
    println!("prompt_to_motion_min {:.1} ms", latencies[0]);
    println!(
        "prompt_to_motion_max {:.1} ms",
        latencies[latencies.len() - 1]
    );
    println!(
        "prompt_to_motion_chunks_rejected {} count",
        s.rejected.total()
    );
    println!("prompt_to_motion_servo_overruns {overruns} count");
    println!(
        "prompt_to_motion_wall {:.0} s",
        started.elapsed().as_secs_f64()
    );
}
