//! Time from Prompt to first arm motion, over 50 prompts, on the in-process lock-step
//! simulation (`cargo bench -p vca-sim-scene --bench prompt_latency`): per prompt, a fresh
//! block-sorting scene (seed 0..50), the target clicked at its pixel in the head camera.
//! Two figures: the wall time the prompt takes to handle (render the head camera's id buffer,
//! look up the instance, plan with IK, build the first chunk), and the simulated time from the
//! prompt until rt-core's executor commands a position that differs from the one at the
//! prompt (chunk cadence, ensembling and interpolation; no CAN or zenoh latency). Prints
//! `name value unit`.

use std::path::Path;
use std::time::Instant;

use vca_robot::config::RobotConfig;
use vca_sim_scene::lockstep::LockstepSim;
use vca_sim_scene::task::{self, TaskKind, TaskSpec, Variant};

fn percentile(v: &mut [f64], p: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * p).round() as usize]
}

fn main() {
    let root = vca_test_support::workspace_root();
    let config = RobotConfig::load(&root.join(Path::new("config/sim.toml"))).expect("config");
    let (mut handle_ms, mut motion_ms) = (Vec::new(), Vec::new());
    for seed in 0..50 {
        let spec = TaskSpec {
            kind: TaskKind::BlockSorting,
            variant: Variant::Basic,
            seed,
        };
        let mut sim = LockstepSim::new(&config, &spec).expect("sim");
        // Prompts arrive at arbitrary phases of the chunk cadence.
        sim.run_for(0.3 + 0.004 * (seed % 25) as f64);
        let target = task::choose_target(&sim.scene, seed);
        let (x, y) = sim.render_head().click_point(target).expect("visible");
        let t0 = sim.time_s();
        let started = Instant::now();
        sim.click(x, y).expect("planned");
        handle_ms.push(started.elapsed().as_secs_f64() * 1e3);
        while !sim.moved_since_prompt() && sim.time_s() < t0 + 5.0 {
            sim.servo_tick();
        }
        motion_ms.push((sim.time_s() - t0) * 1e3);
    }
    println!(
        "sim_prompt_handling_p50 {:.2} ms",
        percentile(&mut handle_ms, 0.5)
    );
    println!(
        "sim_prompt_handling_p99 {:.2} ms",
        percentile(&mut handle_ms, 0.99)
    );
    println!(
        "sim_prompt_to_motion_lockstep_p50 {:.1} ms",
        percentile(&mut motion_ms, 0.5)
    );
    println!(
        "sim_prompt_to_motion_lockstep_p99 {:.1} ms",
        percentile(&mut motion_ms, 0.99)
    );
}
