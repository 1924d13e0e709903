//! Flat cost on an unbounded stream: per-frame latency and resident memory of the streaming
//! tracker with 4 classes, at frames 20, 1,000 and 10,000 of the tiny configuration (random
//! weights; frame 20 is past the window fill), and at frames 20 and 200 of the real
//! EfficientTAM-Ti 512x512 configuration. Latency at frame N is the median of frames N-24..N.
//! Prints `name value unit` lines, and the ratios frame 10,000 / frame 20.
//!
//! `cargo bench -p vca-ml-worker --bench tracker_stream -- [--device cpu|cuda|cuda:N]
//! [--frames N] [--skip-tiny] [--skip-ti]`; `--frames` caps the tiny stream (default 10,000).
//! `TRACKER_BENCH_THREADS` sets libtorch's threads (default: libtorch's choice).
//! Besides wall time, each frame's process CPU time is printed (`..._cpu_ms`): on a shared,
//! loaded machine the wall time includes waiting for a core, the CPU time only the work, so the
//! flatness ratio is also given on CPU time.
//! The CUDA path runs the same code on the GPU; it is not exercised on the CPU-only CI.

use std::time::Instant;

use tch::{Device, Kind, Tensor, nn};
use vca_ml_worker::device::DeviceRequest;
use vca_ml_worker::tracker::{EfficientTam, Tracker, TrackerConfig, TrackerPrompt};

fn arg(name: &str) -> Option<String> {
    let args: Vec<String> = std::env::args().collect();
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1).cloned())
}

/// CPU time of this process (all threads), in milliseconds.
fn process_cpu_ms() -> f64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; CLOCK_PROCESS_CPUTIME_ID is always supported
    // on Linux.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_PROCESS_CPUTIME_ID, &mut ts) };
    assert_eq!(rc, 0, "clock_gettime(CLOCK_PROCESS_CPUTIME_ID)");
    ts.tv_sec as f64 * 1e3 + ts.tv_nsec as f64 / 1e6
}

/// Median of the last 25 values (fewer at the start).
fn median_last25(values: &[f64], t: usize) -> f64 {
    let mut w: Vec<f64> = values[t.saturating_sub(25)..].to_vec();
    w.sort_by(f64::total_cmp);
    w[w.len() / 2]
}

fn rss_mb() -> f64 {
    let statm = std::fs::read_to_string("/proc/self/statm").unwrap_or_default();
    let pages: f64 = statm
        .split_whitespace()
        .nth(1)
        .and_then(|v| v.parse().ok())
        .unwrap_or(0.0);
    pages * 4096.0 / 1_048_576.0
}

/// Synthetic frame `t`: a gradient with four discs drifting (deterministic).
fn frame(side: i64, t: i64, device: Device) -> Tensor {
    let opts = (Kind::Float, device);
    let y = Tensor::arange(side, opts)
        .view([side, 1])
        .expand([side, side], false);
    let x = Tensor::arange(side, opts)
        .view([1, side])
        .expand([side, side], false);
    let mut r = &x / side as f64 * 60.0;
    for k in 0..4 {
        let cx = side as f64 * (0.2 + 0.2 * k as f64) + ((t + 7 * k) % 20) as f64 - 10.0;
        let cy = side as f64 * 0.5;
        let disc = ((&x - cx).square() + (&y - cy).square()).le((side as f64 * 0.08).powi(2));
        r += disc.to_kind(Kind::Float) * (150.0 + 20.0 * k as f64);
    }
    let g = &y / side as f64 * 120.0;
    let b = (&x + &y) / (2 * side) as f64 * 90.0;
    Tensor::stack(&[r, g, b], 2)
        .clamp(0.0, 255.0)
        .to_kind(Kind::Uint8)
}

fn run(
    name: &str,
    config: TrackerConfig,
    checkpoints: &[usize],
    device: Device,
) -> Vec<(usize, f64, f64, f64)> {
    tch::manual_seed(0);
    let vs = nn::VarStore::new(device);
    let model = EfficientTam::new(&vs, config.clone()).expect("config");
    let side = config.image_size;
    let mut tracker = Tracker::new(model, 4);
    tracker.track(&frame(side, 0, device)).unwrap();
    for k in 0..4 {
        let x = side as f32 * (0.2 + 0.2 * k as f32);
        tracker
            .prompt(
                k,
                &TrackerPrompt::Points(vec![(x, side as f32 * 0.5, true)]),
            )
            .unwrap();
    }
    let last = *checkpoints.iter().max().unwrap();
    let mut times = Vec::new();
    let mut cpu_times = Vec::new();
    let mut out = Vec::new();
    for t in 1..=last {
        let f = frame(side, t as i64, device);
        let start = Instant::now();
        let cpu_start = process_cpu_ms();
        let o = tracker.track(&f).unwrap();
        if let Device::Cuda(i) = device {
            tch::Cuda::synchronize(i as i64);
        }
        let _ = o.present;
        times.push(start.elapsed().as_secs_f64() * 1e3);
        cpu_times.push(process_cpu_ms() - cpu_start);
        if checkpoints.contains(&t) {
            let ms = median_last25(&times, t);
            let cpu_ms = median_last25(&cpu_times, t);
            let rss = rss_mb();
            println!("tracker_{name}_4cls_frame{t}_ms {ms:.3} ms");
            println!("tracker_{name}_4cls_frame{t}_cpu_ms {cpu_ms:.3} ms");
            println!("tracker_{name}_4cls_frame{t}_rss {rss:.1} MB");
            println!(
                "tracker_{name}_4cls_frame{t}_memory_entries {} entries",
                tracker.memory_entries()
            );
            out.push((t, ms, rss, cpu_ms));
        }
    }
    out
}

fn main() {
    let device = arg("--device")
        .map(|d| {
            d.parse::<DeviceRequest>()
                .expect("--device")
                .resolve()
                .expect("device")
        })
        .unwrap_or(Device::Cpu);
    if let Some(threads) = std::env::var("TRACKER_BENCH_THREADS")
        .ok()
        .and_then(|v| v.parse().ok())
    {
        tch::set_num_threads(threads);
    }
    println!("tracker_bench_threads {} threads", tch::get_num_threads());
    let _g = tch::no_grad_guard();
    let frames: usize = arg("--frames")
        .and_then(|v| v.parse().ok())
        .unwrap_or(10_000);
    let marks: Vec<usize> = [20, 1000, 10_000]
        .into_iter()
        .filter(|&m| m <= frames)
        .collect();
    let r = if std::env::args().any(|a| a == "--skip-tiny") {
        Vec::new()
    } else {
        run("tiny", TrackerConfig::tiny(), &marks, device)
    };
    if let (Some(first), Some(last)) = (r.first(), r.last())
        && r.len() > 1
    {
        println!(
            "tracker_tiny_latency_ratio_frame{}_over_frame{} {:.3} x",
            last.0,
            first.0,
            last.1 / first.1
        );
        println!(
            "tracker_tiny_cpu_ratio_frame{}_over_frame{} {:.3} x",
            last.0,
            first.0,
            last.3 / first.3
        );
        println!(
            "tracker_tiny_rss_ratio_frame{}_over_frame{} {:.3} x",
            last.0,
            first.0,
            last.2 / first.2
        );
    }
    if !std::env::args().any(|a| a == "--skip-ti") {
        let r = run(
            "ti512",
            TrackerConfig::efficienttam_ti_512(),
            &[20, 200],
            device,
        );
        println!(
            "tracker_ti512_rss_growth_frame20_to_200 {:.1} MB",
            r[1].2 - r[0].2
        );
    }
}
