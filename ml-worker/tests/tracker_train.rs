//! Training the tracker (`vca_ml_worker::train::tracker`) on the tiny configuration from random
//! weights, no Python needed: clips of a disc moving past a distractor are learnt through the
//! clip loop (`tracker::clip::track_clip`, SAM 2's loss) and the trained weights then track the
//! disc in the streaming tracker (the inference path, with its bfloat16 memory and binarised
//! prompt memory) from one click; a resumed run continues exactly; bad clips are refused by
//! name; a checkpoint loads as official weights load.

mod tracker_common;

use tch::Device;
use tracker_common::moving_disc_clip;
use vca_ml_worker::tracker::TrackerConfig;
use vca_ml_worker::tracker::{EfficientTam, Tracker};
use vca_ml_worker::train::tracker::{
    CONFIG_FILE, Clip, TrackerTrainConfig, TrackerTrainError, TrackerTrainer, WEIGHTS_FILE,
    clip_ious,
};

const FRAMES: usize = 5;

fn clip(x0: f64) -> Clip {
    moving_disc_clip(x0, FRAMES)
}

fn train_config(steps: usize) -> TrackerTrainConfig {
    TrackerTrainConfig {
        steps,
        lr: 1e-3,
        seed: 5,
        ..TrackerTrainConfig::default()
    }
}

fn trainer(steps: usize) -> TrackerTrainer {
    // One intra-op thread: the test runner runs two tests at once on the 2-core CI host, and two
    // libtorch pools of two threads each there made the 250-step test 3x slower than alone.
    tch::set_num_threads(1);
    TrackerTrainer::new(TrackerConfig::tiny(), train_config(steps), Device::Cpu).unwrap()
}

#[test]
fn clips_learnt_by_the_trainer_are_tracked_by_the_stream() {
    let train = [clip(30.0), clip(40.0)];
    let held_out = [clip(35.0)];
    let mut t = trainer(250);
    let untrained = t.validate(&train).unwrap();
    let mut first = None;
    let mut last = 0.0;
    for step in 0..250 {
        last = t.step(&train).unwrap().total;
        first.get_or_insert(last);
        if step % 50 == 0 {
            eprintln!("step {step}: loss {last:.4}");
        }
    }
    let first = first.unwrap();
    let trained = t.validate(&train).unwrap();
    let between = t.validate(&held_out).unwrap();
    eprintln!(
        "loss {first:.4} -> {last:.4}; mean IoU of the trained clips {untrained:.3} -> \
         {trained:.3}, of a clip between them {between:.3}"
    );
    assert!(last < first / 5.0, "loss {first} -> {last}");
    assert!(
        untrained < 0.5,
        "the untrained tracker already tracks: {untrained}"
    );
    assert!(trained >= 0.8, "tracked mean IoU {trained}");
    assert!(
        between > untrained + 0.3,
        "the clip between them: {between}"
    );
    assert_eq!(t.state().validation.len(), 3);
    // The click frame too, through the stream.
    let mut tracker = Tracker::new(t.inference_copy().unwrap(), 1);
    let ious = clip_ious(&mut tracker, &train[0]).unwrap();
    assert!(ious[0] >= 0.8, "click-frame IoU {}", ious[0]);
    // Validation counts the clicked frame, so clips of one frame (single-frame training
    // runs validate on such clips) measure it rather than nothing.
    let single: Vec<Clip> = train
        .iter()
        .map(|c| Clip {
            frames: c.frames[..1].to_vec(),
            masks: c.masks[..1].to_vec(),
            ..c.clone()
        })
        .collect();
    let one_frame = t.validate(&single).unwrap();
    assert!(one_frame >= 0.8, "single-frame validation {one_frame}");

    // The checkpoint loads as converted official weights load, and tracks alike.
    let dir = tempfile::tempdir().unwrap();
    t.save(dir.path()).unwrap();
    let config: TrackerConfig =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join(CONFIG_FILE)).unwrap())
            .unwrap();
    let (_vs, loaded) =
        EfficientTam::load(&dir.path().join(WEIGHTS_FILE), config, Device::Cpu).unwrap();
    let again = clip_ious(&mut Tracker::new(loaded, 1), &train[0]).unwrap();
    assert_eq!(
        again, ious,
        "the loaded checkpoint tracks as the trained weights do"
    );
}

#[test]
fn a_resumed_run_continues_exactly() {
    let clips = [clip(30.0)];
    let mut straight = trainer(5);
    let dir = tempfile::tempdir().unwrap();
    for _ in 0..3 {
        straight.step(&clips).unwrap();
    }
    straight.save(dir.path()).unwrap();
    let tail: Vec<f64> = (0..2)
        .map(|_| straight.step(&clips).unwrap().total)
        .collect();

    let mut resumed = TrackerTrainer::resume(dir.path(), Device::Cpu, |_| {}).unwrap();
    assert_eq!(resumed.state().step, 3);
    assert_eq!(
        resumed.state().history.len(),
        1,
        "one mean loss per checkpoint"
    );
    let again: Vec<f64> = (0..2)
        .map(|_| resumed.step(&clips).unwrap().total)
        .collect();
    assert_eq!(tail, again, "the resumed steps' losses");
    let w = |t: &TrackerTrainer| {
        t.model()
            .no_mem_embed
            .shallow_clone()
            .flatten(0, -1)
            .double_value(&[0])
    };
    assert_eq!(w(&straight), w(&resumed));
}

#[test]
fn bad_clips_are_refused_naming_the_clip() {
    let mut t = trainer(1);
    let good = clip(30.0);
    let mut short = clip(30.0);
    short.frames.pop();
    short.masks.pop();
    let err = t.step(&[good.clone(), short]).unwrap_err();
    assert!(
        matches!(&err, TrackerTrainError::BadClip { index: 1, message } if message.contains("4 frames")),
        "{err}"
    );
    let mut off = clip(30.0);
    off.click = (2.5, 2.5);
    let err = t.step(&[off]).unwrap_err();
    assert!(err.to_string().contains("not on the object"), "{err}");
    let mut torn = clip(30.0);
    torn.masks[2].pop();
    let err = t.step(&[torn]).unwrap_err();
    assert!(err.to_string().contains("mask 2"), "{err}");
    assert_eq!(t.state().step, 0, "nothing refused was trained on");
}
