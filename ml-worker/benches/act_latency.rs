//! Inference latency of one ACT chunk, ours vs LeRobot's, same weights, inputs and thread count,
//! in one run: LeRobot's default ACT (one camera 3x480x640, state 14, action 14, chunk 100, dim
//! 512, 4 encoder layers, 1 decoder layer, resnet18), batch 1, CPU.
//!
//! python/crosscheck/lerobot_act.py (in the venv of python/crosscheck/setup-lerobot-venv) saves
//! the policy and writes its inputs and actions; we load the folder. Then `ACT_BENCH_ROUNDS`
//! rounds (default 3) alternate LeRobot (`lerobot_act.py time`: N timed `predict_action_chunk`
//! calls after a warm-up, in a fresh process) and ours (N calls of each variant, the variants
//! taking turns call by call), so that load from other processes on a shared machine hits all
//! alike; each side's figure is the median
//! over all its calls. Variants: `plain` (LeRobot's computation), `fold` (frozen BN folded into
//! the convolutions), `fold_cl` (and channels-last convolutions). Prints `name value unit` lines.
//! `ACT_BENCH_N` (default 5) and `ACT_BENCH_THREADS` (default: the number of CPUs) set N and the
//! threads of both sides.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use tch::{Device, Tensor};
use vca_ml_worker::policy::act::{InferenceOptions, LerobotAct};

fn env_usize(name: &str, default: usize) -> usize {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

fn median(v: &[f64]) -> f64 {
    let mut v = v.to_vec();
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Runs lerobot_act.py with `args`; returns the `lerobot_ms` it prints.
fn lerobot(python: &Path, script: &Path, args: &[String]) -> f64 {
    let out = Command::new(python)
        .arg(script)
        .args(args)
        .output()
        .expect("run lerobot_act.py");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout)
        .unwrap()
        .lines()
        .find_map(|l| l.strip_prefix("lerobot_ms "))
        .and_then(|v| v.trim().parse().ok())
        .expect("lerobot_ms line")
}

fn main() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap();
    let n = env_usize("ACT_BENCH_N", 5).max(1);
    let rounds = env_usize("ACT_BENCH_ROUNDS", 3).max(1);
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
    let script = root.join("python/crosscheck/lerobot_act.py");

    let dir = tempfile::tempdir().unwrap();
    let d = dir.path().display().to_string();
    let (n_s, t_s) = (n.to_string(), threads.to_string());
    let mut theirs = vec![lerobot(
        &python,
        &script,
        &["bench".into(), d.clone(), n_s.clone(), t_s.clone()],
    )];

    tch::set_num_threads(threads as i32);
    let io: HashMap<String, Tensor> = Tensor::read_safetensors(dir.path().join("io.safetensors"))
        .unwrap()
        .into_iter()
        .collect();
    let obs: HashMap<String, Tensor> = io
        .iter()
        .filter_map(|(k, t)| Some((k.strip_prefix("obs/")?.to_owned(), t.shallow_clone())))
        .collect();
    let variants = [
        ("plain", InferenceOptions::default()),
        (
            "fold",
            InferenceOptions {
                fold_batch_norm: true,
                channels_last: false,
            },
        ),
        ("fold_cl", InferenceOptions::ALL),
    ];
    let policies: Vec<(&str, LerobotAct)> = variants
        .iter()
        .map(|(name, o)| {
            let mut p = LerobotAct::load(&dir.path().join("policy"), Device::Cpu).unwrap();
            p.optimize_for_inference(*o);
            let a = p.predict_action_chunk(&obs).unwrap(); // warm-up
            let diff = (&a - &io["actions"]).abs().max().double_value(&[]);
            println!("act_default_{name}_max_abs_diff_vs_lerobot {diff:.2e} units");
            (*name, p)
        })
        .collect();
    let mut ours: Vec<Vec<f64>> = vec![Vec::new(); policies.len()];
    for round in 0..rounds {
        if round > 0 {
            theirs.push(lerobot(
                &python,
                &script,
                &["time".into(), d.clone(), n_s.clone(), t_s.clone()],
            ));
        }
        // Variants take turns call by call, so that they see the same background load.
        for _ in 0..n {
            for ((_, p), times) in policies.iter().zip(&mut ours) {
                let t0 = Instant::now();
                drop(std::hint::black_box(p.predict_action_chunk(&obs).unwrap()));
                times.push(t0.elapsed().as_secs_f64() * 1e3);
            }
        }
    }
    // LeRobot reports one median per round; the median of those.
    let lerobot_ms = median(&theirs);
    println!("act_default_threads {threads} threads");
    if let Ok(load) = std::fs::read_to_string("/proc/loadavg") {
        let one_min = load.split_whitespace().next().unwrap_or("?");
        println!("act_default_machine_load_1min {one_min} runnable");
    }
    println!("act_default_rounds {rounds} x {n} calls");
    println!("act_default_chunk_lerobot_median {lerobot_ms:.1} ms");
    for ((name, _), times) in policies.iter().zip(&ours) {
        let m = median(times);
        println!("act_default_chunk_ours_{name}_median {m:.1} ms");
        println!(
            "act_default_chunk_ratio_ours_{name}_over_lerobot {:.3} x",
            m / lerobot_ms
        );
    }
}
