//! VCA benchmarks, printing `name value unit` lines:
//!
//! - `train`: one training step, ours vs LeRobot's ACT, the same architecture (LeRobot's
//!   default ACT: one camera, resnet18, linear state projection, dim 512, 4 encoder layers,
//!   1 decoder layer, 4 VAE layers, chunk 100, state and action 14, dropout 0), the same batch
//!   and image size, CPU, equal threads. Ours is `Trainer::step` on an in-memory dataset (which
//!   includes turning the u8 samples into tensors); LeRobot's is forward, backward, clipping and
//!   AdamW in python/crosscheck/lerobot_act_train.py (the lerobot venv). Rounds alternate the two
//!   sides; each figure is the median over all its timed steps.
//! - `full`: the paper's full VCA config (`vca`: 3 views at 480x640, a ResNet-34 per view, the
//!   ResNet-18 mask encoder on the overhead view, chunk 100): parameters and latency of one
//!   `predict_chunk` (batch 1), plain and with batch norm folded and channels-last; on CUDA also
//!   with fp16 autocast and bf16.
//!
//! Usage: `scripts/cargo-torch bench -p vca-ml-worker --bench vca_bench [-- --device cuda]`.
//! Environment: `VCA_BENCH_PART` (`train`, `full` or `all`, default all), `VCA_BENCH_N` timed
//! steps/calls per round (default 3), `VCA_BENCH_ROUNDS` (default 2), `VCA_BENCH_THREADS`
//! (default 1: on a shared 2-core machine more threads mostly wait for each other),
//! `VCA_BENCH_BATCH` (default 8), `VCA_BENCH_H`/`VCA_BENCH_W` (train images, default 96x128).

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use vca_ml_worker::policy::act::InferenceOptions;
use vca_ml_worker::policy::act::config::Activation;
use vca_ml_worker::policy::vca::{
    CameraConfig, EncoderKind, Image, Mask, NormStats, Observation, Precision, ProprioEncoder,
    VcaConfig, VcaPolicy,
};
use vca_ml_worker::train::{Sample, TrainConfig, Trainer, VecDataset};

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

/// LeRobot's default ACT as a VcaConfig (one unmasked view, linear proprio).
fn act_like(h: i64, w: i64, device: &str) -> VcaConfig {
    VcaConfig {
        name: "act-like".into(),
        cameras: vec![CameraConfig {
            name: "top".into(),
            height: h,
            width: w,
            masked: false,
        }],
        image_encoder: EncoderKind::Resnet18,
        mask_encoder: EncoderKind::Resnet18,
        proprio_dim: 14,
        proprio_encoder: ProprioEncoder::Linear,
        action_dim: 14,
        chunk_size: 100,
        dim_model: 512,
        n_heads: 8,
        dim_feedforward: 3200,
        feedforward_activation: Activation::Relu,
        pre_norm: false,
        n_encoder_layers: 4,
        n_decoder_layers: 1,
        latent_dim: 32,
        n_vae_encoder_layers: 4,
        kl_weight: 10.0,
        device: device.into(),
        precision: Precision::F32,
        handover_head: false,
    }
}

fn random_image(rng: &mut StdRng, h: usize, w: usize) -> Image {
    Image {
        height: h,
        width: w,
        data: (0..h * w * 3).map(|_| rng.random()).collect(),
    }
}

fn lerobot_python(root: &Path) -> PathBuf {
    let out = Command::new(root.join("python/crosscheck/setup-lerobot-venv"))
        .output()
        .expect("run setup-lerobot-venv");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let venv = String::from_utf8(out.stdout).unwrap();
    PathBuf::from(venv.lines().last().unwrap()).join("bin/python")
}

fn bench_train(root: &Path, device: &str, n: usize, rounds: usize, threads: usize) {
    let batch = env_usize("VCA_BENCH_BATCH", 8);
    let (h, w) = (env_usize("VCA_BENCH_H", 96), env_usize("VCA_BENCH_W", 128));
    let config = act_like(h as i64, w as i64, device);
    let mut rng = StdRng::seed_from_u64(0);
    let k = config.chunk_size as usize;
    let data = VecDataset(
        (0..2 * batch)
            .map(|i| Sample {
                images: vec![random_image(&mut rng, h, w)],
                masks: vec![],
                proprio: (0..14).map(|_| rng.random_range(-1.0..1.0)).collect(),
                actions: (0..k * 14).map(|_| rng.random_range(-1.0..1.0)).collect(),
                action_is_pad: (0..k).map(|j| j >= k - 10).collect(),
                action_handover: vec![false; k],
                idle: false,
                episode: i,
            })
            .collect(),
    );
    let train = TrainConfig {
        steps: usize::MAX,
        batch_size: batch,
        lr: 1e-5,
        backbone_lr: 1e-5,
        val_fraction: 0.0,
        ..TrainConfig::default()
    };
    let mut trainer = Trainer::new(config, train, &data).expect("trainer");
    let python = lerobot_python(root);
    let script = root.join("python/crosscheck/lerobot_act_train.py");
    let (mut ours, mut theirs) = (Vec::new(), Vec::new());
    for _ in 0..2 {
        trainer.step(&data).expect("warm-up step");
    }
    for _ in 0..rounds {
        let out = Command::new(&python)
            .arg(&script)
            .args([n, threads, batch, h, w].map(|v| v.to_string()))
            .output()
            .expect("run lerobot_act_train.py");
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let ms: f64 = String::from_utf8(out.stdout)
            .unwrap()
            .lines()
            .find_map(|l| l.strip_prefix("lerobot_train_ms "))
            .and_then(|v| v.trim().parse().ok())
            .expect("lerobot_train_ms line");
        theirs.push(ms);
        for _ in 0..n {
            let t0 = Instant::now();
            trainer.step(&data).expect("step");
            ours.push(t0.elapsed().as_secs_f64() * 1e3);
        }
    }
    let (o, t) = (median(&ours), median(&theirs));
    println!("train_config act-lerobot-arch batch {batch} image 3x{h}x{w} threads {threads}");
    println!("vca_train_step_ms {o:.1} ms");
    println!("lerobot_train_step_ms {t:.1} ms");
    println!("train_step_ratio {:.3} x", o / t);
}

fn observation(config: &VcaConfig, rng: &mut StdRng) -> Observation {
    Observation {
        images: config
            .cameras
            .iter()
            .map(|c| {
                (
                    c.name.clone(),
                    random_image(rng, c.height as usize, c.width as usize),
                )
            })
            .collect(),
        masks: config
            .masked_cameras()
            .map(|c| {
                let (h, w) = (c.height as usize, c.width as usize);
                let mut m = Mask::empty(h, w);
                m.data[h / 2 * w..h / 2 * w + w / 4].fill(1);
                (c.name.clone(), m)
            })
            .collect(),
        proprio: (0..config.proprio_dim)
            .map(|_| rng.random_range(-1.0..1.0))
            .collect(),
    }
}

fn bench_full(device: &str, n: usize, threads: usize) {
    let mut config = VcaConfig::named("vca").unwrap();
    config.device = device.into();
    let mut variants: Vec<(&str, Precision, bool)> = vec![
        ("plain", Precision::F32, false),
        ("fold_cl", Precision::F32, true),
    ];
    if device.starts_with("cuda") {
        variants.push(("autocast_f16", Precision::AutocastF16, true));
        variants.push(("bf16", Precision::Bf16, true));
    }
    let mut rng = StdRng::seed_from_u64(1);
    let obs = observation(&config, &mut rng);
    let dev = if device.starts_with("cuda") {
        "cuda"
    } else {
        "cpu"
    };
    println!(
        "full_config vca views {} at {}x{} tokens {} device {device} threads {threads}",
        config.cameras.len(),
        config.cameras[0].height,
        config.cameras[0].width,
        config.n_tokens()
    );
    for (name, precision, optimise) in variants {
        config.precision = precision;
        let stats = NormStats::identity(3, 29, 14);
        let mut policy = VcaPolicy::new(config.clone(), stats).expect("policy");
        if name == "plain" {
            println!("vca_full_parameters {} params", policy.parameter_count());
        }
        if optimise {
            policy.optimize_for_inference(InferenceOptions::ALL);
        }
        policy.predict_chunk(&obs).expect("warm-up");
        let mut times = Vec::new();
        for _ in 0..n {
            let t0 = Instant::now();
            let chunk = policy.predict_chunk(&obs).expect("predict");
            times.push(t0.elapsed().as_secs_f64() * 1e3);
            assert_eq!(chunk.actions.len(), 100 * 14);
        }
        println!("vca_full_{dev}_{name}_ms {:.1} ms", median(&times));
    }
}

fn main() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap();
    let args: Vec<String> = std::env::args().collect();
    let device = args
        .iter()
        .position(|a| a == "--device")
        .and_then(|i| args.get(i + 1))
        .cloned()
        .unwrap_or_else(|| "cpu".into());
    let part = std::env::var("VCA_BENCH_PART").unwrap_or_else(|_| "all".into());
    let n = env_usize("VCA_BENCH_N", 3).max(1);
    let rounds = env_usize("VCA_BENCH_ROUNDS", 2).max(1);
    let threads = env_usize("VCA_BENCH_THREADS", 1).max(1);
    tch::set_num_threads(threads as i32);
    if (part == "train" || part == "all") && device != "cpu" {
        // LeRobot's side of the comparison runs on the CPU.
        println!("train comparison skipped: it is CPU against CPU (device {device})");
    } else if part == "train" || part == "all" {
        bench_train(root, &device, n, rounds, threads);
    }
    if part == "full" || part == "all" {
        bench_full(&device, n, threads);
    }
}
