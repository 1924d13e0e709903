//! A checkpoint written by our tracker trainer is official weights: efficient-track-anything
//! 1.0's video predictor loads its `model.safetensors` strictly (every official key, no other)
//! and, on the synthetic stream of the `stream` oracle (python/crosscheck/tracker_efficienttam.py
//! `stream-weights`), gives the masks our streaming tracker gives with the same checkpoint.
//! The tiny configuration, trained a few steps from random weights on a clip of a moving disc
//! (trained weights, not an initialisation of either side); frames 160x120, resized to 128.

mod tracker_common;

use std::process::Command;

use tch::{Device, Kind};
use tracker_common::{
    assert_stream_matches, moving_disc_clip, read, tracker_python, workspace_root,
};
use vca_ml_worker::tracker::{EfficientTam, TrackerConfig};
use vca_ml_worker::train::tracker::{TrackerTrainConfig, TrackerTrainer, WEIGHTS_FILE};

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
    let clip = [moving_disc_clip(30.0, 4)];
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
