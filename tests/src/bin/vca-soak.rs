//! `vca-soak`: the whole simulated robot for a bounded time with random prompts, resets, worker
//! restarts and CAN noise; prints a summary and exits non-zero if a check failed. See
//! `vca_tests::soak` for what runs and what is checked; `scripts/soak` builds and runs it.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::{Context, Result};
use clap::Parser;
use vca_hw_drivers::can::HubNoise;
use vca_tests::soak::{self, Options};

#[derive(Debug, Parser)]
#[command(
    version,
    about = "Soak the simulated robot: random prompts, resets, worker restarts and CAN noise",
    long_about = "Runs vca-sim-drives (both arms, on UDP CAN hubs with frame loss, duplication and \
delay), vca-rt and vca-sim-scene (the scripted expert) as separate processes, plays the operator \
and the console over zenoh, kills and restarts vca-sim-scene (the worker) at random, and checks: \
no process dies, resident memory stays within a bound, no commanded speed and no measured position \
leaves the limits (measured over-speed only inside a fault or e-stop episode, where it is the \
drive's catch-up after a stall), every fault or e-stop is cleared within --max-latched-s of the \
first ClearFault, and rt-core follows commands again after every worker restart; faults and \
e-stops (none is injected) are counted, and fail the soak with --strict. Prints `name value unit` lines and tables; exits 1 if a check failed."
)]
struct Args {
    /// Length of the session after start-up, s.
    #[arg(long, default_value_t = 60.0)]
    seconds: f64,
    /// Seed of the schedule, the CAN noise and the scene.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Folder of vca-rt, vca-sim-drives and vca-sim-scene [default: this binary's folder].
    #[arg(long)]
    bin_dir: Option<PathBuf>,
    /// The robot config to simulate (two udp: buses).
    #[arg(long, default_value = concat!(env!("CARGO_MANIFEST_DIR"), "/../config/sim.toml"))]
    config: PathBuf,
    /// Probability that a CAN frame is lost.
    #[arg(long, default_value_t = 0.01)]
    drop: f64,
    /// Probability that a CAN frame is delivered twice.
    #[arg(long, default_value_t = 0.005)]
    duplicate: f64,
    /// Probability that a relayed CAN packet is delayed by --delay-ms.
    #[arg(long, default_value_t = 0.01)]
    delay_probability: f64,
    /// Delay of a delayed packet, ms (below the 20 ms feedback watchdog of config/sim.toml).
    #[arg(long, default_value_t = 5.0)]
    delay_ms: f64,
    /// Mean seconds between prompts (0: none).
    #[arg(long, default_value_t = 6.0)]
    prompt_every_s: f64,
    /// Mean seconds between resets (0: none).
    #[arg(long, default_value_t = 20.0)]
    reset_every_s: f64,
    /// Mean seconds between worker restarts (0: none).
    #[arg(long, default_value_t = 25.0)]
    restart_every_s: f64,
    /// Camera frames per second of vca-sim-scene.
    #[arg(long, default_value_t = 2.0)]
    fps: f64,
    /// Seconds before the first memory sample.
    #[arg(long, default_value_t = 10.0)]
    warmup_s: f64,
    /// Allowed RSS growth per process: MiB ...
    #[arg(long, default_value_t = 16.0)]
    rss_growth_mib: f64,
    /// ... plus this fraction of its first sample.
    #[arg(long, default_value_t = 0.10)]
    rss_growth_fraction: f64,
    /// rt-core's drive feedback watchdog, ms (config/sim.toml has 20, which the scheduling
    /// stalls of a loaded host without real-time priorities trip with no fault anywhere).
    #[arg(long, default_value_t = 100)]
    feedback_watchdog_ms: u32,
    /// Fail on an unexplained fault or e-stop (none is injected); without it they are reported
    /// (`soak_unexplained_states`) but do not fail the soak, since on a loaded host without
    /// real-time scheduling a stall of the processes trips the drive feedback watchdog.
    #[arg(long)]
    strict: bool,
    /// Longest a fault or e-stop may stay latched after the first ClearFault the soak sends for
    /// it, s; asserted with or without --strict (rt-core gives a ClearFault 10 s for the drives
    /// to come back, a bus start-up re-run takes 1-3 s).
    #[arg(long, default_value_t = 30.0)]
    max_latched_s: f64,
    /// Folder for the generated config and the processes' logs [default: a new one under the
    /// system's temporary folder].
    #[arg(long)]
    work_dir: Option<PathBuf>,
}

#[tokio::main(flavor = "multi_thread", worker_threads = 2)]
async fn main() -> Result<ExitCode> {
    vca_bus::logging::init();
    let a = Args::parse();
    let bin_dir = match a.bin_dir {
        Some(d) => d,
        None => std::env::current_exe()?
            .parent()
            .context("the binary's folder")?
            .to_owned(),
    };
    let work_dir = a
        .work_dir
        .unwrap_or_else(|| std::env::temp_dir().join(format!("vca-soak-{}", std::process::id())));
    let opts = Options {
        duration: Duration::from_secs_f64(a.seconds),
        seed: a.seed,
        bin_dir,
        config: a.config,
        noise: HubNoise {
            drop_probability: a.drop,
            duplicate_probability: a.duplicate,
            delay_probability: a.delay_probability,
            delay: Duration::from_secs_f64(a.delay_ms / 1000.0),
            seed: a.seed,
        },
        prompt_every_s: a.prompt_every_s,
        reset_every_s: a.reset_every_s,
        restart_every_s: a.restart_every_s,
        fps: a.fps,
        warmup_s: a.warmup_s,
        rss_growth_mib: a.rss_growth_mib,
        rss_growth_fraction: a.rss_growth_fraction,
        feedback_ms: a.feedback_watchdog_ms,
        strict: a.strict,
        max_latched_s: a.max_latched_s,
        work_dir: work_dir.clone(),
    };
    let report = soak::run(&opts).await?;
    print!("{}", report.summary());
    println!("soak_logs {} path", work_dir.display());
    let failures = report.failures();
    if failures.is_empty() {
        println!("soak_result pass");
        Ok(ExitCode::SUCCESS)
    } else {
        for f in &failures {
            println!("soak_failure: {f}");
        }
        println!("soak_result fail");
        Ok(ExitCode::FAILURE)
    }
}
