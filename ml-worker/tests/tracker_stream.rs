//! A whole stream against the official video predictor (efficient-track-anything 1.0's
//! `SAM2VideoPredictor` with `build_efficienttam_video_predictor`'s settings): 20 synthetic
//! frames of moving shapes (python/crosscheck/tracker_efficienttam.py `stream`), one positive
//! click at frame 0, the tiny configuration with random weights. Our streaming tracker with one
//! class, prompted on frame 0, must give the official per-frame masks: the semantics coincide
//! here (the click frame is the conditioning frame; the window of 6 recent memories and 15
//! recent pointers is what the official predictor attends to in a 20-frame video), and memory
//! features are stored in bfloat16 as the official predictor stores them.
//!
//! Checks per frame: logits within 1e-4 absolute + 1e-4 relative (measured: below 2e-7; the
//! bfloat16 rounding of memory features could in principle round a last-bit float difference
//! the other way, which has not happened on this stream), and the IoU of the
//! binarised masks > 0.99 over the pixels where the official |logit| exceeds 1e-3 (random-weight
//! logits sit near 0).

mod tracker_common;

use tch::Device;
use tracker_common::{assert_stream_matches, oracle, read};
use vca_ml_worker::tracker::{EfficientTam, TrackerConfig};

#[test]
fn stream_matches_official_video_predictor() {
    let Some(dir) = oracle(&["stream", "20"]) else {
        return;
    };
    let d = dir.join("tiny");
    let (_vs, model) = EfficientTam::load(
        &d.join("model.safetensors"),
        TrackerConfig::tiny(),
        Device::Cpu,
    )
    .unwrap();
    let io = read(&d.join("stream.safetensors"));
    let worst_iou = assert_stream_matches(model, &io);
    eprintln!("worst IoU over the stream: {worst_iou:.5}");
}
