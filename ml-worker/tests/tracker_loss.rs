//! The tracker's training loss (`vca_ml_worker::tracker::loss`) against SAM 2's own
//! `training.loss_fns.MultiStepMultiMasksAndIous` with SAM 2.1's training settings
//! (python/crosscheck/tracker_loss_sam2.py in the tracker venv): the same four terms, total and
//! gradients on a clip whose frames have one and three candidate masks, an object absent in
//! one frame, and candidates of every quality.

mod tracker_common;

use std::collections::HashMap;
use std::process::Command;

use tch::{Device, Kind, Tensor};
use tracker_common::{assert_close, tracker_python, workspace_root};
use vca_ml_worker::tracker::loss::{FramePrediction, LossWeights, clip_loss};

#[test]
fn loss_and_gradients_match_sam2_training_loss() {
    let Some(python) = tracker_python() else {
        return;
    };
    tch::manual_seed(11);
    let opts = (Kind::Float, Device::Cpu);
    let (t, b, h, w) = (3, 2, 16, 20);
    // Rectangles moving right; object 1 is absent in the last frame.
    let targets = Tensor::zeros([t, b, h, w], opts);
    for i in 0..t {
        for o in 0..b {
            if i == 2 && o == 1 {
                continue;
            }
            let _ = targets
                .get(i)
                .get(o)
                .narrow(0, 3 + 2 * o, 6)
                .narrow(1, 2 + 3 * i + o, 7)
                .fill_(1.0);
        }
    }
    // Frame 0 has one candidate (as after several clicks), the others three: a noisy copy of
    // the target, its complement and noise, so the choice of the best candidate matters.
    let m_of = |i: i64| if i == 0 { 1 } else { 3 };
    let leaf = |x: Tensor| x.set_requires_grad(true);
    let inputs: Vec<(Tensor, Tensor, Tensor)> = (0..t)
        .map(|i| {
            let target = targets.get(i).unsqueeze(1);
            let good = (&target * 2.0 - 1.0) * 3.0 + Tensor::randn([b, 1, h, w], opts);
            let masks = if m_of(i) == 1 {
                good
            } else {
                Tensor::cat(
                    &[
                        Tensor::randn([b, 1, h, w], opts) * 2.0,
                        good.shallow_clone(),
                        -good,
                    ],
                    1,
                )
            };
            (
                leaf(masks),
                leaf(Tensor::rand([b, m_of(i)], opts)),
                leaf(Tensor::randn([b, 1], opts) * 2.0),
            )
        })
        .collect();
    let frames: Vec<FramePrediction> = inputs
        .iter()
        .map(|(m, i, s)| FramePrediction {
            masks: m.shallow_clone(),
            ious: i.shallow_clone(),
            object_score: s.shallow_clone(),
        })
        .collect();
    let parts = clip_loss(&frames, &targets, &LossWeights::default());
    parts.total.backward();

    let dir = tempfile::tempdir().unwrap();
    let (input, output) = (dir.path().join("in.npz"), dir.path().join("out.npz"));
    let mut named: Vec<(String, Tensor)> = vec![("targets".into(), targets.copy())];
    for (i, (m, io, s)) in inputs.iter().enumerate() {
        named.push((format!("masks.{i}"), m.detach().copy()));
        named.push((format!("ious.{i}"), io.detach().copy()));
        named.push((format!("score.{i}"), s.detach().copy()));
    }
    let refs: Vec<(&str, &Tensor)> = named.iter().map(|(k, t)| (k.as_str(), t)).collect();
    Tensor::write_npz(&refs, &input).unwrap();
    let out = Command::new(&python)
        .arg(workspace_root().join("python/crosscheck/tracker_loss_sam2.py"))
        .arg(&input)
        .arg(&output)
        .env("OMP_NUM_THREADS", "1")
        .output()
        .expect("run tracker_loss_sam2.py");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let theirs: HashMap<String, Tensor> = Tensor::read_npz(&output).unwrap().into_iter().collect();
    for (name, ours) in [
        ("loss_mask", &parts.mask),
        ("loss_dice", &parts.dice),
        ("loss_iou", &parts.iou),
        ("loss_class", &parts.class),
        ("core_loss", &parts.total),
    ] {
        assert_close(name, &ours.detach().reshape([1]), &theirs[name]);
    }
    for (i, (m, io, s)) in inputs.iter().enumerate() {
        assert_close(
            &format!("grad masks {i}"),
            &m.grad(),
            &theirs[&format!("grad_masks.{i}")],
        );
        assert_close(
            &format!("grad ious {i}"),
            &io.grad(),
            &theirs[&format!("grad_ious.{i}")],
        );
        assert_close(
            &format!("grad score {i}"),
            &s.grad(),
            &theirs[&format!("grad_score.{i}")],
        );
    }
    // Teeth: only the chosen candidates carry mask gradients; the absent object none at all.
    let g1 = inputs[1].0.grad();
    let per_candidate = g1
        .abs()
        .sum_dim_intlist([2i64, 3].as_slice(), false, Kind::Float);
    let zero_candidates = per_candidate.eq(0.0).sum(Kind::Int64).int64_value(&[]);
    assert_eq!(
        zero_candidates,
        2 * 2,
        "two of three candidates per object unchosen: {per_candidate}"
    );
    let absent = inputs[2].0.grad().get(1).abs().max().double_value(&[]);
    assert_eq!(absent, 0.0, "an absent object's masks get no gradient");
    assert!(parts.class.double_value(&[]) > 0.0);
}
