//! CPU latency per frame of EfficientTAM-Ti 512x512 with 1 and 4 classes, ours vs the official
//! Python video predictor (efficient-track-anything 1.0) on the same CPU, the same random
//! weights and the same thread count; then the resident-memory growth of both over a 60-frame
//! stream with 4 classes (the official predictor keeps every frame's memory; ours is bounded).
//!
//! python/crosscheck/tracker_efficienttam.py `time` (in the venv of
//! python/crosscheck/setup-tracker-venv) writes the weights once and times the official
//! propagation (median over frames after 3 warm-up frames, fresh process); ours loads the
//! converted weights and times `Tracker::track` the same way. `TRACKER_BENCH_ROUNDS` rounds
//! (default 2) alternate the two sides so machine load hits both alike; each side's figure is
//! the median of its round medians. `TRACKER_BENCH_N` (default 8) frames are timed per round;
//! `TRACKER_BENCH_THREADS` (default: the CPUs) sets both sides' threads. Prints `name value unit`.
//! `TRACKER_BENCH_CONFIG=efficienttam_sim_256` times the configuration trained on simulated
//! video instead of Ti-512 (figures named `sim256`).
//!
//! Then SAM 2.1 Hiera-T at its released 1024x1024 input, 1 and 4 classes, ours vs the official
//! sam2 1.1.0 video predictor (python/crosscheck/tracker_sam21.py `time`), the same way
//! (`--skip-sam21` leaves it out).
//!
//! `cargo bench -p vca-ml-worker --bench tracker_latency -- [--device cuda] [--skip-growth]
//! [--skip-sam21]`: with `--device cuda` only our side runs (on the GPU; untested on the
//! CPU-only CI).

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use tch::{Device, Kind, Tensor};
use vca_ml_worker::device::DeviceRequest;
use vca_ml_worker::tracker::{EfficientTam, Tracker, TrackerConfig, TrackerPrompt};

/// The EfficientTAM configuration timed (`TRACKER_BENCH_CONFIG`, default the paper's Ti-512;
/// `efficienttam_sim_256` is the one trained on simulated video) and its short name in the
/// printed figures (`ti512`, `sim256`).
fn config() -> (String, &'static str) {
    let name =
        std::env::var("TRACKER_BENCH_CONFIG").unwrap_or_else(|_| "efficienttam_ti_512x512".into());
    let short = match name.as_str() {
        "efficienttam_ti_512x512" => "ti512",
        "efficienttam_sim_256" => "sim256",
        "efficienttam_sim_256_1" => "sim256e",
        "efficienttam_sim_512" => "sim512",
        "efficienttam_sim_512_1" => "sim512e",
        other => panic!(
            "TRACKER_BENCH_CONFIG={other}: efficienttam_ti_512x512 or efficienttam_sim_256 / \
             efficienttam_sim_512 (each optionally _1)"
        ),
    };
    (name, short)
}
const SAM21: &str = "sam2.1_hiera_t";

fn env_usize(name: &str, default: usize) -> usize {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

fn arg(name: &str) -> Option<String> {
    let args: Vec<String> = std::env::args().collect();
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1).cloned())
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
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

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .to_path_buf()
}

fn python() -> PathBuf {
    let out = Command::new(root().join("python/crosscheck/setup-tracker-venv"))
        .output()
        .expect("setup-tracker-venv");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let venv = String::from_utf8(out.stdout).unwrap();
    Path::new(venv.lines().last().unwrap()).join("bin/python")
}

/// Runs the official EfficientTAM timing; returns its `key value` lines.
fn official(py: &Path, dir: &Path, classes: usize, n: usize, threads: usize) -> Vec<(String, f64)> {
    official_script(
        py,
        "tracker_efficienttam.py",
        dir,
        &[&config().0],
        classes,
        n,
        threads,
    )
}

/// Runs `python/crosscheck/<script> time DIR <config...> CLASSES N`; returns its `key value`
/// lines.
fn official_script(
    py: &Path,
    script: &str,
    dir: &Path,
    config: &[&str],
    classes: usize,
    n: usize,
    threads: usize,
) -> Vec<(String, f64)> {
    let out = Command::new(py)
        .arg(root().join("python/crosscheck").join(script))
        .args(["time"])
        .arg(dir)
        .args(config)
        .args([classes.to_string(), n.to_string()])
        .env("OMP_NUM_THREADS", threads.to_string())
        .output()
        .expect("run tracker_efficienttam.py");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout)
        .unwrap()
        .lines()
        .filter_map(|l| {
            let mut it = l.split_whitespace();
            Some((it.next()?.to_string(), it.next()?.parse().ok()?))
        })
        .collect()
}

fn frame(side: i64, t: i64, device: Device) -> Tensor {
    let opts = (Kind::Float, device);
    let y = Tensor::arange(side, opts)
        .view([side, 1])
        .expand([side, side], false);
    let x = Tensor::arange(side, opts)
        .view([1, side])
        .expand([side, side], false);
    let cx = side as f64 * 0.3 + 2.0 * t as f64;
    let disc =
        ((&x - cx).square() + (&y - side as f64 * 0.4).square()).le((side as f64 * 0.12).powi(2));
    let r = disc.to_kind(Kind::Float) * 200.0 + &x / side as f64 * 50.0;
    let g = &y / side as f64 * 120.0;
    let b = (&x + &y) / (2 * side) as f64 * 90.0;
    Tensor::stack(&[r, g, b], 2)
        .clamp(0.0, 255.0)
        .to_kind(Kind::Uint8)
}

/// Ours: `classes` clicked at frame 0, then `n` timed frames after 2 warm-up ones (median ms),
/// and the RSS after the warm-up and at the end (MB).
fn ours(weights: &Path, classes: usize, n: usize, device: Device) -> (f64, f64, f64) {
    ours_with(
        weights,
        TrackerConfig::by_name(&config().0).expect("a known configuration"),
        classes,
        n,
        device,
    )
}

/// As [`ours`] for any configuration (frames at its input size).
fn ours_with(
    weights: &Path,
    config: TrackerConfig,
    classes: usize,
    n: usize,
    device: Device,
) -> (f64, f64, f64) {
    let _g = tch::no_grad_guard();
    let s = config.image_size;
    let (_vs, model) = EfficientTam::load(weights, config, device).expect("load");
    let mut t = Tracker::new(model, classes);
    t.track(&frame(s, 0, device)).unwrap();
    for c in 0..classes {
        let x = s as f32 * (0.2 + 0.15 * c as f32);
        t.prompt(c, &TrackerPrompt::Points(vec![(x, s as f32 * 0.4, true)]))
            .unwrap();
    }
    let mut times = Vec::new();
    let mut rss_first = 0.0;
    for i in 1..=(n + 2) {
        let f = frame(s, i as i64, device);
        let start = Instant::now();
        let o = t.track(&f).unwrap();
        if let Device::Cuda(i) = device {
            tch::Cuda::synchronize(i as i64);
        }
        let _ = o.present;
        if i > 2 {
            times.push(start.elapsed().as_secs_f64() * 1e3);
        } else {
            rss_first = rss_mb();
        }
    }
    (median(&mut times), rss_first, rss_mb())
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
    let threads = env_usize(
        "TRACKER_BENCH_THREADS",
        std::thread::available_parallelism().map_or(1, |n| n.get()),
    );
    let n = env_usize("TRACKER_BENCH_N", 8);
    let rounds = env_usize("TRACKER_BENCH_ROUNDS", 2);
    tch::set_num_threads(threads as i32);
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("tracker-bench");
    std::fs::create_dir_all(&dir).unwrap();
    let (name, short) = config();
    let weights = dir.join(&name).join("model.safetensors");
    let py = python();
    if device.is_cuda() {
        if !weights.exists() {
            official(&py, &dir, 1, 1, threads);
        }
        for classes in [1, 4] {
            let (ms, _, _) = ours(&weights, classes, n, device);
            println!("tracker_{short}_{classes}cls_cuda_ours_ms {ms:.3} ms");
        }
        return;
    }
    println!("tracker_bench_threads {threads} threads");
    for classes in [1usize, 4] {
        let (mut o, mut p) = (Vec::new(), Vec::new());
        for _ in 0..rounds {
            let off = official(&py, &dir, classes, n, threads);
            p.push(
                off.iter()
                    .find(|(k, _)| k == "official_ms")
                    .expect("official_ms")
                    .1,
            );
            o.push(ours(&weights, classes, n, device).0);
        }
        let (ours_ms, official_ms) = (median(&mut o), median(&mut p));
        println!("tracker_{short}_{classes}cls_cpu_ours_ms {ours_ms:.1} ms");
        println!("tracker_{short}_{classes}cls_cpu_official_ms {official_ms:.1} ms");
        println!(
            "tracker_{short}_{classes}cls_cpu_ratio {:.3} x",
            ours_ms / official_ms
        );
    }
    if !std::env::args().any(|a| a == "--skip-sam21") {
        sam21(&py, &dir, n, rounds, threads, device);
    }
    if !std::env::args().any(|a| a == "--skip-growth") {
        let off = official(&py, &dir, 4, 57, threads);
        let get = |k: &str| {
            off.iter()
                .find(|(key, _)| key == k)
                .map_or(f64::NAN, |v| v.1)
        };
        println!(
            "tracker_{short}_4cls_60frames_official_rss_growth {:.1} MB",
            get("official_rss_mb_last") - get("official_rss_mb_first")
        );
        let (_, first, last) = ours(&weights, 4, 57, device);
        println!(
            "tracker_{short}_4cls_60frames_ours_rss_growth {:.1} MB",
            last - first
        );
    }
}

/// SAM 2.1 Hiera-T at 1024, 1 and 4 classes, ours vs the official sam2 1.1.0 predictor (its
/// `time` writes the weights on its first run).
fn sam21(py: &Path, dir: &Path, n: usize, rounds: usize, threads: usize, device: Device) {
    let config = TrackerConfig::by_name(SAM21).expect("known config");
    let size = config.image_size.to_string();
    let weights = dir.join(SAM21).join("model.safetensors");
    for classes in [1usize, 4] {
        let (mut o, mut p) = (Vec::new(), Vec::new());
        for _ in 0..rounds {
            let off = official_script(
                py,
                "tracker_sam21.py",
                dir,
                &[SAM21, &size],
                classes,
                n,
                threads,
            );
            let ms = off
                .iter()
                .find(|(k, _)| k == "official_ms")
                .expect("official_ms");
            p.push(ms.1);
            o.push(ours_with(&weights, config.clone(), classes, n, device).0);
        }
        let (ours_ms, official_ms) = (median(&mut o), median(&mut p));
        println!("tracker_sam21_hiera_t_{classes}cls_cpu_ours_ms {ours_ms:.1} ms");
        println!("tracker_sam21_hiera_t_{classes}cls_cpu_official_ms {official_ms:.1} ms");
        println!(
            "tracker_sam21_hiera_t_{classes}cls_cpu_ratio {:.3} x",
            ours_ms / official_ms
        );
    }
}
