//! Training the tracker through its clip loop (`tracker::clip::track_clip` with
//! `tracker::loss::clip_loss`) on the tiny configuration from random weights: a clip of a disc
//! moving past a distractor is memorised, and the trained weights then track the disc in the
//! streaming tracker (`Tracker`: the inference path, its bfloat16 memory and binarised prompt
//! memory) from one click on the first frame. No Python needed.

use tch::{Device, Kind, Tensor, nn};
use vca_ml_worker::tracker::clip::track_clip;
use vca_ml_worker::tracker::loss::{LossWeights, clip_loss, mask_iou};
use vca_ml_worker::tracker::prompt_encoder::label;
use vca_ml_worker::tracker::{EfficientTam, Tracker, TrackerConfig, TrackerPrompt};
use vca_ml_worker::train::optim::AdamW;

const S: i64 = 128;
const FRAMES: i64 = 5;

/// Frame `t` (`S x S x 3` uint8) and the disc's mask (`S x S`, 0/1 f32): a red disc moving
/// right and a blue square moving left over a smooth gradient; the disc's centre.
fn frame(t: i64) -> (Tensor, Tensor, (f32, f32)) {
    let opts = (Kind::Float, Device::Cpu);
    let y = Tensor::arange(S, opts).view([S, 1]).expand([S, S], false);
    let x = Tensor::arange(S, opts).view([1, S]).expand([S, S], false);
    let (cx, cy) = (30.0 + 8.0 * t as f64, 50.0 + 2.0 * t as f64);
    let disc = ((&x - cx).square() + (&y - cy).square())
        .le(14.0 * 14.0)
        .to_kind(Kind::Float);
    let (sx, sy) = (100.0 - 7.0 * t as f64, 85.0);
    let square = (&x - sx)
        .abs()
        .le(12.0)
        .logical_and(&(&y - sy).abs().le(12.0))
        .to_kind(Kind::Float);
    let bg_r = &x / S as f64 * 60.0 + 40.0;
    let bg_g = &y / S as f64 * 80.0 + 60.0;
    let bg_b = (&x + &y) / (2 * S) as f64 * 70.0 + 50.0;
    let keep = 1.0 - (&disc + &square).clamp_max(1.0);
    let r = &bg_r * &keep + &disc * 220.0 + &square * 30.0;
    let g = &bg_g * &keep + &disc * 40.0 + &square * 50.0;
    let b = &bg_b * &keep + &disc * 30.0 + &square * 210.0;
    let rgb = Tensor::stack(&[r, g, b], 2).round().to_kind(Kind::Uint8);
    (rgb, disc, (cx as f32 + 0.5, cy as f32 + 0.5))
}

fn model(seed: i64) -> (nn::VarStore, EfficientTam) {
    tch::manual_seed(seed);
    let vs = nn::VarStore::new(Device::Cpu);
    let m = EfficientTam::new(&vs, TrackerConfig::tiny()).unwrap();
    (vs, m)
}

/// Mean IoU of the streaming tracker's masks with the disc over the frames after the click.
fn stream_iou(model: EfficientTam) -> (f64, f64) {
    let mut tracker = Tracker::new(model, 1);
    let (f0, m0, (cx, cy)) = frame(0);
    tracker.track(&f0).unwrap();
    let out = tracker
        .prompt(0, &TrackerPrompt::Points(vec![(cx, cy, true)]))
        .unwrap();
    let prompt_iou = mask_iou(&out.masks().get(0), &m0.gt(0.5)).double_value(&[]);
    let mut tracked = 0.0;
    for t in 1..FRAMES {
        let (f, m, _) = frame(t);
        let out = tracker.track(&f).unwrap();
        tracked += mask_iou(&out.masks().get(0), &m.gt(0.5)).double_value(&[]);
    }
    (prompt_iou, tracked / (FRAMES - 1) as f64)
}

#[test]
fn a_clip_trained_through_the_clip_loop_is_tracked_by_the_stream() {
    let (untrained_prompt, untrained) = stream_iou(model(5).1);
    eprintln!("untrained: prompt IoU {untrained_prompt:.3}, tracked mean IoU {untrained:.3}");

    let (vs, net) = model(5);
    let clip: Vec<_> = (0..FRAMES).map(frame).collect();
    let frames = Tensor::stack(
        &clip
            .iter()
            .map(|(f, _, _)| {
                net.normalize(&(f.permute([2, 0, 1]).to_kind(Kind::Float) / 255.0).unsqueeze(0))
            })
            .collect::<Vec<_>>(),
        0,
    );
    let targets = Tensor::stack(
        &clip
            .iter()
            .map(|(_, m, _)| m.unsqueeze(0))
            .collect::<Vec<_>>(),
        0,
    );
    let (cx, cy) = clip[0].2;
    let points = Tensor::from_slice(&[cx, cy]).view([1, 1, 2]);
    let labels = Tensor::from_slice(&[label::POSITIVE]).view([1, 1]);
    let named: Vec<(String, Tensor)> = vs.variables().into_iter().collect();
    let mut opt = AdamW::new(vec![(named, 1e-3, 0.01)]);
    let weights = LossWeights::default();
    let mut first = None;
    let mut last = 0.0;
    for step in 0..250 {
        opt.zero_grad();
        let preds = track_clip(&net, &frames, &points, &labels);
        let parts = clip_loss(&preds, &targets, &weights);
        parts.total.backward();
        opt.clip_grad_norm(1.0);
        opt.step();
        last = parts.total.double_value(&[]);
        first.get_or_insert(last);
        if step % 50 == 0 {
            eprintln!("step {step}: loss {last:.4}");
        }
    }
    let first = first.unwrap();
    eprintln!("loss {first:.4} -> {last:.4}");
    assert!(last < first / 5.0, "loss {first} -> {last}");

    let (prompt, tracked) = stream_iou(net);
    eprintln!("trained: prompt IoU {prompt:.3}, tracked mean IoU {tracked:.3}");
    assert!(prompt >= 0.8, "prompt-frame IoU {prompt}");
    assert!(tracked >= 0.8, "tracked mean IoU {tracked}");
    assert!(
        untrained < 0.5,
        "the untrained tracker already tracks: {untrained}"
    );
}
