//! The streaming tracker's semantics (the paper's "Real-Time SAM-2 Adaptation"), on the tiny
//! configuration with random weights, no Python needed: a prompt mid-stream changes only the
//! prompted class; a reset removes a class and it stays removed; the memory bank stops growing
//! once its windows are full; classes batched together give what each gives alone; frames of
//! any size; typed errors.

use tch::{Device, Kind, Tensor, nn};
use vca_ml_worker::tracker::{EfficientTam, Tracker, TrackerConfig, TrackerError, TrackerPrompt};

fn model() -> EfficientTam {
    tch::manual_seed(7);
    let vs = nn::VarStore::new(Device::Cpu);
    EfficientTam::new(&vs, TrackerConfig::tiny()).unwrap()
}

/// A frame `h x w` with a bright disc at `(cx, cy)` on a gradient.
fn frame(h: i64, w: i64, t: i64) -> Tensor {
    let y = Tensor::arange(h, (Kind::Float, Device::Cpu))
        .view([h, 1])
        .expand([h, w], false);
    let x = Tensor::arange(w, (Kind::Float, Device::Cpu))
        .view([1, w])
        .expand([h, w], false);
    let (cx, cy) = (w as f64 * 0.3 + 2.0 * t as f64, h as f64 * 0.5);
    let disc = ((&x - cx).square() + (&y - cy).square()).le((h.min(w) as f64 * 0.15).powi(2));
    let r = disc.to_kind(Kind::Float) * 200.0 + &x / w as f64 * 40.0;
    let g = &y / h as f64 * 120.0;
    let b = (&x + &y) / (h + w) as f64 * 90.0;
    Tensor::stack(&[r, g, b], 2).to_kind(Kind::Uint8)
}

fn click(x: f32, y: f32) -> TrackerPrompt {
    TrackerPrompt::Points(vec![(x, y, true)])
}

fn max_diff(a: &Tensor, b: &Tensor) -> f64 {
    (a - b).abs().max().double_value(&[])
}

#[test]
fn prompt_mid_stream_changes_only_that_class() {
    let mut t = Tracker::new(model(), 3);
    t.track(&frame(128, 128, 0)).unwrap();
    t.prompt(0, &click(38.0, 64.0)).unwrap();
    for i in 1..5 {
        t.track(&frame(128, 128, i)).unwrap();
    }
    let before = t.track(&frame(128, 128, 5)).unwrap();
    let after = t
        .prompt(
            1,
            &TrackerPrompt::Box {
                x0: 70.0,
                y0: 20.0,
                x1: 110.0,
                y1: 60.0,
            },
        )
        .unwrap();
    assert_eq!(
        max_diff(&before.mask_logits.get(0), &after.mask_logits.get(0)),
        0.0,
        "class 0 untouched"
    );
    assert_eq!(
        max_diff(&before.mask_logits.get(2), &after.mask_logits.get(2)),
        0.0,
        "class 2 untouched"
    );
    // Regenerated: a decoder output now (object score and IoU of the model, not the empty
    // class's placeholders).
    assert!(
        after.object_scores[1] != -1024.0 && after.ious[1] > 0.0,
        "class 1 regenerated"
    );
    assert!(
        !before.present[1] && before.object_scores[1] == -1024.0,
        "class 1 was empty"
    );
    assert!(t.is_tracked(0) && t.is_tracked(1) && !t.is_tracked(2));
    // After the prompt the bank restarts at frame 5: two entries (memory + pointer) per class.
    assert_eq!(t.memory_entries(), 4);
    let next = t.track(&frame(128, 128, 6)).unwrap();
    assert_eq!(next.frame_index, 6);
    assert_eq!(
        next.mask_logits.get(2).max().double_value(&[]),
        -1024.0,
        "class 2 still empty"
    );
}

#[test]
fn reset_removes_a_class_and_it_stays_removed() {
    let mut t = Tracker::new(model(), 2);
    t.track(&frame(128, 128, 0)).unwrap();
    t.prompt(0, &click(38.0, 64.0)).unwrap();
    t.prompt(1, &click(90.0, 30.0)).unwrap();
    for i in 1..4 {
        t.track(&frame(128, 128, i)).unwrap();
    }
    let out = t.reset(0).unwrap();
    assert!(!out.present[0] && !t.is_tracked(0));
    assert_eq!(out.mask_logits.get(0).max().double_value(&[]), -1024.0);
    assert_eq!(
        t.memory_entries(),
        2,
        "class 1 restarted at the current frame, class 0 empty"
    );
    for i in 4..12 {
        let out = t.track(&frame(128, 128, i)).unwrap();
        assert!(!out.present[0], "frame {i}: class 0 came back");
        assert_eq!(out.mask_logits.get(0).max().double_value(&[]), -1024.0);
        assert!(out.ious[1] > 0.0, "class 1 still tracked");
    }
    // A new prompt brings it back.
    let out = t.prompt(0, &click(38.0, 64.0)).unwrap();
    assert!(t.is_tracked(0));
    assert!(out.object_scores[0] != -1024.0 && out.ious[0] > 0.0);
}

#[test]
fn window_bounds_the_memory_bank() {
    let config = TrackerConfig::tiny();
    let mut t = Tracker::new(model(), 2);
    t.track(&frame(64, 96, 0)).unwrap();
    t.prompt(0, &click(30.0, 32.0)).unwrap();
    t.prompt(1, &click(70.0, 20.0)).unwrap();
    let full = 2 * (2 + (config.num_maskmem - 1) + (config.max_obj_ptrs - 1)) as usize;
    let mut sizes = Vec::new();
    for i in 1..28 {
        t.track(&frame(64, 96, i % 10)).unwrap();
        sizes.push(t.memory_entries());
    }
    assert!(
        sizes.windows(2).all(|w| w[0] <= w[1]),
        "grows monotonically while filling: {sizes:?}"
    );
    assert_eq!(*sizes.last().unwrap(), full);
    assert!(
        sizes[20..].iter().all(|&s| s == full),
        "constant once full: {sizes:?}"
    );
}

#[test]
fn batched_classes_equal_each_class_alone() {
    let frames: Vec<Tensor> = (0..8).map(|i| frame(128, 128, i)).collect();
    let prompts = [click(38.0, 64.0), click(90.0, 30.0)];
    let mut both = Tracker::new(model(), 2);
    let mut alone: Vec<Tracker> = (0..2).map(|_| Tracker::new(model(), 1)).collect();
    for (i, f) in frames.iter().enumerate() {
        let mut out_both = both.track(f).unwrap();
        let mut outs: Vec<_> = alone.iter_mut().map(|t| t.track(f).unwrap()).collect();
        if i == 0 {
            for (c, p) in prompts.iter().enumerate() {
                out_both = both.prompt(c, p).unwrap();
                outs[c] = alone[c].prompt(0, p).unwrap();
            }
        }
        for (c, o) in outs.iter().enumerate() {
            let d = max_diff(&out_both.mask_logits.get(c as i64), &o.mask_logits.get(0));
            assert!(d < 1e-3, "frame {i} class {c}: batched differs by {d}");
        }
    }
}

#[test]
fn any_frame_size_and_masks_at_frame_size() {
    let mut t = Tracker::new(model(), 1);
    let out = t.track(&frame(90, 160, 0)).unwrap();
    assert_eq!(out.mask_logits.size(), [1, 90, 160]);
    let out = t.prompt(0, &click(48.0, 45.0)).unwrap();
    assert_eq!(out.masks().size(), [1, 90, 160]);
    assert_eq!(out.masks().kind(), Kind::Bool);
    let out = t.track(&frame(90, 160, 1)).unwrap();
    assert_eq!(out.mask_logits.size(), [1, 90, 160]);
}

#[test]
fn typed_errors() {
    let mut t = Tracker::new(model(), 2);
    assert_eq!(
        t.prompt(0, &click(1.0, 1.0)).unwrap_err(),
        TrackerError::NoFrame
    );
    assert_eq!(t.reset(0).unwrap_err(), TrackerError::NoFrame);
    let four = Tensor::zeros([32, 32, 4], (Kind::Uint8, Device::Cpu));
    assert_eq!(t.track(&four).unwrap_err(), TrackerError::WrongChannels(4));
    let float = Tensor::zeros([32, 32, 3], (Kind::Float, Device::Cpu));
    assert!(matches!(
        t.track(&float).unwrap_err(),
        TrackerError::BadFrame { .. }
    ));
    let flat = Tensor::zeros([32, 96], (Kind::Uint8, Device::Cpu));
    assert!(matches!(
        t.track(&flat).unwrap_err(),
        TrackerError::BadFrame { .. }
    ));
    t.track(&frame(64, 64, 0)).unwrap();
    assert_eq!(
        t.prompt(2, &click(1.0, 1.0)).unwrap_err(),
        TrackerError::BadClass {
            class: 2,
            num_classes: 2
        }
    );
    assert_eq!(
        t.reset(5).unwrap_err(),
        TrackerError::BadClass {
            class: 5,
            num_classes: 2
        }
    );
    assert_eq!(
        t.prompt(0, &TrackerPrompt::Points(vec![])).unwrap_err(),
        TrackerError::EmptyPoints
    );
    assert!(matches!(
        t.prompt(
            0,
            &TrackerPrompt::Box {
                x0: 10.0,
                y0: 10.0,
                x1: 5.0,
                y1: 20.0
            }
        )
        .unwrap_err(),
        TrackerError::NegativeBox { .. }
    ));
    assert!(matches!(
        t.prompt(0, &click(f32::NAN, 1.0)).unwrap_err(),
        TrackerError::NotFinite(_)
    ));
    // Nothing was changed by the failed calls.
    assert!(!t.is_tracked(0) && t.memory_entries() == 0);
}

// The choices below are where the VCA authors' predictor (robrosinc/REALTIME_SAM2) behaves
// otherwise; python/crosscheck/realtime_sam2_compare.py's `DIFFERENCES` names each of them and
// docs/tracker.md explains them.

#[test]
fn class_never_prompted_is_absent_and_costs_nothing() {
    // Theirs prompts every class at frame 0 with a "not a point" click and tracks it; ours
    // leaves it empty: no memory, placeholder outputs, and the prompted class's outputs are
    // what a tracker with that class alone gives.
    let mut t = Tracker::new(model(), 3);
    let mut alone = Tracker::new(model(), 1);
    for i in 0..2 {
        let out = t.track(&frame(128, 128, i)).unwrap();
        assert!(
            out.present.iter().all(|p| !p),
            "frame {i}: nothing prompted yet"
        );
        assert_eq!(out.mask_logits.max().double_value(&[]), -1024.0);
        assert_eq!(t.memory_entries(), 0, "no memory before any prompt");
    }
    alone.track(&frame(128, 128, 1)).unwrap();
    let out = t.prompt(2, &click(38.0, 64.0)).unwrap();
    let one = alone.prompt(0, &click(38.0, 64.0)).unwrap();
    assert_eq!(
        max_diff(&out.mask_logits.get(2), &one.mask_logits.get(0)),
        0.0
    );
    for i in 2..5 {
        let out = t.track(&frame(128, 128, i)).unwrap();
        let one = alone.track(&frame(128, 128, i)).unwrap();
        assert_eq!(
            t.memory_entries(),
            alone.memory_entries(),
            "frame {i}: only class 2 stores"
        );
        for c in [0, 1] {
            assert!(!out.present[c] && out.object_scores[c] == -1024.0);
            assert_eq!(
                out.mask_logits.get(c as i64).max().double_value(&[]),
                -1024.0
            );
        }
        assert_eq!(
            max_diff(&out.mask_logits.get(2), &one.mask_logits.get(0)),
            0.0
        );
        assert_eq!(out.object_scores[2], one.object_scores[0]);
    }
}

#[test]
fn a_prompt_replaces_the_earlier_prompt_of_its_class() {
    // Theirs accumulates a class's clicks on a frame (`clear_old_points=False`); ours decodes
    // each prompt alone: a second prompt on the same frame gives what that prompt alone gives.
    let f = frame(128, 128, 0);
    let mut twice = Tracker::new(model(), 1);
    twice.track(&f).unwrap();
    twice.prompt(0, &click(38.0, 64.0)).unwrap();
    let second = twice.prompt(0, &click(90.0, 30.0)).unwrap();
    let mut once = Tracker::new(model(), 1);
    once.track(&f).unwrap();
    let only = once.prompt(0, &click(90.0, 30.0)).unwrap();
    // Mask logits are -1024 where the object-score head says absent: compare the scores too.
    assert_eq!(max_diff(&second.mask_logits, &only.mask_logits), 0.0);
    assert_eq!(
        (second.object_scores[0], second.ious[0]),
        (only.object_scores[0], only.ious[0])
    );
    let mut both = Tracker::new(model(), 1);
    both.track(&f).unwrap();
    let accumulated = both
        .prompt(
            0,
            &TrackerPrompt::Points(vec![(38.0, 64.0, true), (90.0, 30.0, true)]),
        )
        .unwrap();
    assert_ne!(
        second.object_scores[0], accumulated.object_scores[0],
        "the two clicks together decode differently, so the check above can fail"
    );
    let mut first = Tracker::new(model(), 1);
    first.track(&f).unwrap();
    let first = first.prompt(0, &click(38.0, 64.0)).unwrap();
    assert_ne!(
        second.object_scores[0], first.object_scores[0],
        "the first prompt is gone"
    );
    assert_eq!(twice.memory_entries(), once.memory_entries());
    let a = twice.track(&frame(128, 128, 1)).unwrap();
    let b = once.track(&frame(128, 128, 1)).unwrap();
    assert_eq!(
        max_diff(&a.mask_logits, &b.mask_logits),
        0.0,
        "the same memory follows"
    );
}

#[test]
fn restart_keeps_tracked_memories_as_encoded() {
    // On a restart theirs re-encodes every class's memory of the restart frame from its
    // binarised mask (`is_mask_from_pts=True`); ours keeps the tracked classes' memories as
    // encoded when tracked, so a restart by a prompt on another class equals a restart by a
    // reset of another class (neither touches class 0's entry; equal up to the float
    // differences of batching one class or two).
    let run = |restart_by_prompt: bool| {
        let mut t = Tracker::new(model(), 2);
        t.track(&frame(128, 128, 0)).unwrap();
        t.prompt(0, &click(38.0, 64.0)).unwrap();
        if !restart_by_prompt {
            t.prompt(1, &click(90.0, 30.0)).unwrap();
        }
        t.track(&frame(128, 128, 1)).unwrap();
        let tracked = t.track(&frame(128, 128, 2)).unwrap();
        let restarted = if restart_by_prompt {
            t.prompt(1, &click(90.0, 30.0)).unwrap()
        } else {
            t.reset(1).unwrap()
        };
        assert_eq!(
            max_diff(&tracked.mask_logits.get(0), &restarted.mask_logits.get(0)),
            0.0,
            "class 0's output of the restart frame is its tracked one"
        );
        (3..5)
            .map(|i| {
                let out = t.track(&frame(128, 128, i)).unwrap();
                (out.mask_logits.get(0), out.object_scores[0])
            })
            .collect::<Vec<_>>()
    };
    let by_prompt = run(true);
    let by_reset = run(false);
    for (i, ((a, sa), (b, sb))) in by_prompt.iter().zip(&by_reset).enumerate() {
        let d = max_diff(a, b) + f64::from((sa - sb).abs());
        assert!(d < 1e-4, "frame {}: {d}", i + 3);
    }
}

#[test]
fn pointers_after_a_restart_are_kept() {
    // Theirs restarts its frame count on a mid-stream first hit (`num_frames` = 1) while frame
    // indices go on, so its pointer loop stops at once and no non-conditioning pointer is
    // attended after the restart; ours keeps each tracked frame's pointer (up to 15) and
    // memory (up to 6) after a restart: the bank grows by a memory and a pointer per frame.
    let config = TrackerConfig::tiny();
    let mut t = Tracker::new(model(), 1);
    for i in 0..3 {
        t.track(&frame(128, 128, i)).unwrap();
    }
    t.prompt(0, &click(50.0, 64.0)).unwrap();
    assert_eq!(t.memory_entries(), 2);
    let mut fresh = Tracker::new(model(), 1);
    fresh.track(&frame(128, 128, 2)).unwrap();
    fresh.prompt(0, &click(50.0, 64.0)).unwrap();
    // Up to two frames past the memory window: the pointers outgrow the memories.
    for k in 1..=(config.num_maskmem as usize + 1) {
        let a = t.track(&frame(128, 128, 2 + k as i64)).unwrap();
        let memories = k.min(config.num_maskmem as usize - 1);
        let pointers = k.min(config.max_obj_ptrs as usize - 1);
        assert_eq!(
            t.memory_entries(),
            2 + memories + pointers,
            "{k} frames after the restart"
        );
        if k <= 2 {
            let b = fresh.track(&frame(128, 128, 2 + k as i64)).unwrap();
            assert_eq!(
                max_diff(&a.mask_logits, &b.mask_logits),
                0.0,
                "frame indices before the restart play no part"
            );
        }
    }
}
