//! A checkpoint written by our tracker trainer is official weights: efficient-track-anything
//! 1.0's video predictor loads its `model.safetensors` strictly (every official key, no other)
//! and, on the synthetic stream of the `stream` oracle (python/crosscheck/tracker_efficienttam.py
//! `stream-weights`), gives the masks our streaming tracker gives with the same checkpoint.
//! The tiny configuration, trained a few steps from random weights on a clip of a moving disc
//! (trained weights, not an initialisation of either side).

mod tracker_common;

use std::process::Command;

use tch::{Device, Kind, Tensor};
use tracker_common::{assert_stream_matches, read, tracker_python, workspace_root};
use vca_ml_worker::tracker::{EfficientTam, TrackerConfig};
use vca_ml_worker::train::tracker::{Clip, TrackerTrainConfig, TrackerTrainer, WEIGHTS_FILE};

/// Four 128x128 frames of a bright disc moving right over a gradient, its mask, a click on it.
fn disc_clip() -> Clip {
    let s = 128;
    let opts = (Kind::Float, Device::Cpu);
    let y = Tensor::arange(s, opts).view([s, 1]).expand([s, s], false);
    let x = Tensor::arange(s, opts).view([1, s]).expand([s, s], false);
    let (mut frames, mut masks) = (Vec::new(), Vec::new());
    for t in 0..4 {
        let cx = 40.0 + 6.0 * f64::from(t);
        let disc = ((&x - cx).square() + (&y - 60.0).square())
            .le(14.0 * 14.0)
            .to_kind(Kind::Float);
        let r = &disc * 200.0 + &x / s as f64 * 50.0;
        let g = &y / s as f64 * 120.0;
        let b = (&x + &y) / (2 * s) as f64 * 90.0;
        let rgb = Tensor::stack(&[r, g, b], 2).round().to_kind(Kind::Uint8);
        frames.push(Vec::<u8>::try_from(rgb.flatten(0, -1)).unwrap());
        masks.push(Vec::<u8>::try_from(disc.to_kind(Kind::Uint8).flatten(0, -1)).unwrap());
    }
    Clip {
        width: s as u32,
        height: s as u32,
        frames,
        masks,
        click: (40.5, 60.5),
    }
}

#[test]
fn the_official_predictor_runs_our_trained_checkpoint_as_we_do() {
    let Some(python) = tracker_python() else {
        return;
    };
    let train = TrackerTrainConfig {
        steps: 20,
        lr: 1e-3,
        seed: 3,
        ..TrackerTrainConfig::default()
    };
    let mut trainer = TrackerTrainer::new(TrackerConfig::tiny(), train, Device::Cpu).unwrap();
    let clip = [disc_clip()];
    let first = trainer.step(&clip).unwrap().total;
    for _ in 1..20 {
        trainer.step(&clip).unwrap();
    }
    let last = trainer.step(&clip).unwrap().total;
    assert!(last < first, "20 steps trained nothing: {first} -> {last}");
    let dir = tempfile::tempdir().unwrap();
    let ckpt = dir.path().join("ckpt");
    trainer.save(&ckpt).unwrap();

    let oracle = dir.path().join("oracle");
    let out = Command::new(&python)
        .arg(workspace_root().join("python/crosscheck/tracker_efficienttam.py"))
        .arg("stream-weights")
        .arg(&oracle)
        .arg("12")
        .arg("tiny")
        .arg(ckpt.join(WEIGHTS_FILE))
        .env("OMP_NUM_THREADS", "2")
        .output()
        .expect("run tracker_efficienttam.py");
    assert!(
        out.status.success(),
        "the official predictor refused our checkpoint:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let io = read(&oracle.join("tiny/stream.safetensors"));
    let (_vs, model) =
        EfficientTam::load(&ckpt.join(WEIGHTS_FILE), TrackerConfig::tiny(), Device::Cpu).unwrap();
    let worst = assert_stream_matches(model, &io);
    eprintln!("worst IoU over the official stream with our trained checkpoint: {worst:.5}");
    // Teeth: trained weights are confident where random ones sit near 0.
    let confident = io["logits"]
        .abs()
        .gt(1.0)
        .to_kind(Kind::Float)
        .mean(Kind::Float);
    assert!(
        confident.double_value(&[]) > 0.5,
        "the official logits are not those of trained weights"
    );
}
