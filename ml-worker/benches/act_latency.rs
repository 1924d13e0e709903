//! Inference latency of one ACT chunk, ours vs LeRobot's, same weights, inputs and thread count,
//! in one run: LeRobot's default ACT (one camera 3x480x640, state 14, action 14, chunk 100, dim
//! 512, 4 encoder layers, 1 decoder layer, resnet18), batch 1, CPU.
//!
//! python/crosscheck/lerobot_act.py (in the venv of python/crosscheck/setup-lerobot-venv) saves
//! the policy, times `predict_action_chunk` (median of N after a warm-up) and writes its inputs and
//! actions; we load the folder and time `LerobotAct::predict_action_chunk` the same way.
//! Prints `name value unit` lines. `ACT_BENCH_N` (default 10) and `ACT_BENCH_THREADS` (default:
//! the number of CPUs) set N and the threads.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use tch::{Device, Tensor};
use vca_ml_worker::policy::act::LerobotAct;

fn env_usize(name: &str, default: usize) -> usize {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap();
    let n = env_usize("ACT_BENCH_N", 10).max(1);
    let cpus = std::thread::available_parallelism().map_or(1, |n| n.get());
    let threads = env_usize("ACT_BENCH_THREADS", cpus);

    let setup = root.join("python/crosscheck/setup-lerobot-venv");
    let out = Command::new(&setup)
        .output()
        .expect("run setup-lerobot-venv");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let venv = String::from_utf8(out.stdout).unwrap();
    let python = PathBuf::from(venv.lines().last().unwrap()).join("bin/python");

    let dir = tempfile::tempdir().unwrap();
    let out = Command::new(python)
        .arg(root.join("python/crosscheck/lerobot_act.py"))
        .args(["bench", &dir.path().display().to_string()])
        .args([n.to_string(), threads.to_string()])
        .output()
        .expect("run lerobot_act.py");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8(out.stdout).unwrap();
    let lerobot_ms: f64 = stdout
        .lines()
        .find_map(|l| l.strip_prefix("lerobot_ms "))
        .and_then(|v| v.trim().parse().ok())
        .expect("lerobot_ms line");

    tch::set_num_threads(threads as i32);
    let policy = LerobotAct::load(&dir.path().join("policy"), Device::Cpu).unwrap();
    let io: HashMap<String, Tensor> = Tensor::read_safetensors(dir.path().join("io.safetensors"))
        .unwrap()
        .into_iter()
        .collect();
    let obs: HashMap<String, Tensor> = io
        .iter()
        .filter_map(|(k, t)| Some((k.strip_prefix("obs/")?.to_owned(), t.shallow_clone())))
        .collect();
    let first = policy.predict_action_chunk(&obs).unwrap(); // warm-up
    let max_diff = (&first - &io["actions"]).abs().max().double_value(&[]);
    let mut times = Vec::with_capacity(n);
    for _ in 0..n {
        let t0 = Instant::now();
        let a = policy.predict_action_chunk(&obs).unwrap();
        drop(std::hint::black_box(a));
        times.push(t0.elapsed().as_secs_f64() * 1e3);
    }
    let ours_ms = median(times);
    println!("act_default_threads {threads} threads");
    println!("act_default_chunk_lerobot_median {lerobot_ms:.1} ms");
    println!("act_default_chunk_ours_median {ours_ms:.1} ms");
    println!(
        "act_default_chunk_ratio_ours_over_lerobot {:.3} x",
        ours_ms / lerobot_ms
    );
    println!("act_default_max_abs_diff_vs_lerobot {max_diff:.2e} units");
}
