//! The trained tracker as a policy's mask source (`--masks tracker`): the click prompts it on
//! the tracker's own head frame, it tracks at its interval, a reset empties the masks, a target
//! it cannot see gives none; and `vca-ml-eval eval --masks tracker` runs a VCA checkpoint with
//! a tracker checkpoint end to end, labelled as such in its output and report. The tracker is
//! the tiny network with its initial weights (what its masks look like does not matter here:
//! the test checks the path; a trained tracker's figures are docs/results').

use std::path::{Path, PathBuf};
use std::process::Command;

use tch::Device;
use vca_ml_eval::tracker_masks::{TRACKED_CAMERA, TrackerCounts, TrackerMasks};
use vca_ml_worker::tracker::TrackerConfig;
use vca_ml_worker::train::tracker::{TrackerTrainConfig, TrackerTrainer};
use vca_robot::config::RobotConfig;
use vca_sim_scene::service::Renderer;
use vca_sim_scene::{TaskKind, TaskSpec, Variant, lockstep::LockstepSim, task};

fn sim_config() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/sim.toml")
}

/// A checkpoint of the tiny tracker with its initial weights, as train-tracker writes one.
fn tiny_tracker(dir: &Path) {
    let mut t = TrackerTrainer::new(
        TrackerConfig::tiny(),
        TrackerTrainConfig::default(),
        Device::Cpu,
    )
    .unwrap();
    t.save(dir).unwrap();
}

#[test]
fn the_click_prompts_the_tracker_which_tracks_at_its_interval_until_a_reset() {
    let dir = tempfile::tempdir().unwrap();
    tiny_tracker(dir.path());
    let robot = RobotConfig::load(&sim_config()).unwrap();
    let spec = TaskSpec {
        kind: TaskKind::BlockSorting,
        variant: Variant::Basic,
        seed: 5,
    };
    let mut sim = LockstepSim::new(&robot, &spec).unwrap();
    let mut masks = TrackerMasks::load(dir.path(), Device::Cpu, (128, 96), 5).unwrap();
    assert_eq!(masks.view().camera, TRACKED_CAMERA);
    assert_eq!((masks.view().width, masks.view().height), (128, 96));
    let mut renderer = Renderer::new(&sim.scene, Some((128, 96)));
    let head = renderer.head();
    let counts = |frames, prompts, unseen_targets| TrackerCounts {
        frames,
        prompts,
        unseen_targets,
    };

    // Nothing clicked: empty masks at the policy's size, nothing tracked.
    let f = renderer.render(&mut sim.scene, head).clone();
    let m = masks.mask(0, &f, 64, 48).unwrap();
    assert_eq!((m.width, m.height, m.data.len()), (64, 48, 64 * 48));
    assert!(m.data.iter().all(|&v| v == 0));
    assert_eq!(masks.counts(), counts(0, 0, 0));

    // The click: tracked and prompted on the next frame, whatever the interval.
    let target = task::choose_target(&sim.scene, 5);
    masks.on_prompt(target);
    masks.mask(1, &f, 64, 48).unwrap();
    assert_eq!(masks.counts(), counts(1, 1, 0));
    // Then a frame every 5 ticks at most (frames come with chunks, every 2 ticks here).
    for tick in (3..=21).step_by(2) {
        for _ in 0..2 {
            sim.policy_step();
        }
        let f = renderer.render(&mut sim.scene, head).clone();
        masks.mask(tick, &f, 64, 48).unwrap();
    }
    // Tracked at 1, 7, 13, 19.
    assert_eq!(masks.counts(), counts(4, 1, 0));

    // A reset: empty masks and nothing tracked until the next click.
    masks.on_reset();
    let f = renderer.render(&mut sim.scene, head).clone();
    for tick in [30, 40] {
        let m = masks.mask(tick, &f, 64, 48).unwrap();
        assert!(m.data.iter().all(|&v| v == 0));
    }
    assert_eq!(masks.counts(), counts(4, 1, 0));

    // A click on nothing the tracker can see: counted, no mask.
    masks.on_prompt(u16::MAX - 1);
    let m = masks.mask(50, &f, 64, 48).unwrap();
    assert!(m.data.iter().all(|&v| v == 0));
    assert_eq!(masks.counts(), counts(5, 2, 1));
}

#[test]
fn a_missing_tracker_checkpoint_is_named() {
    let dir = tempfile::tempdir().unwrap();
    let err = TrackerMasks::load(dir.path(), Device::Cpu, (128, 96), 5).unwrap_err();
    assert!(err.to_string().contains("tracker.json"), "{err}");
    tiny_tracker(dir.path());
    std::fs::remove_file(dir.path().join("model.safetensors")).unwrap();
    let err = TrackerMasks::load(dir.path(), Device::Cpu, (128, 96), 5).unwrap_err();
    assert!(err.to_string().contains("model.safetensors"), "{err}");
}

fn ml_eval(args: &[&str]) -> (bool, String) {
    let o = Command::new(env!("CARGO_BIN_EXE_vca-ml-eval"))
        .args(args)
        .output()
        .unwrap();
    (
        o.status.success(),
        format!(
            "{}\n{}",
            String::from_utf8_lossy(&o.stdout),
            String::from_utf8_lossy(&o.stderr)
        ),
    )
}

/// `vca-ml-eval eval --masks tracker` on the committed trained VCA checkpoint: one trial runs
/// with the tracker's masks and both the output and the report say where the masks came from.
#[test]
fn eval_with_tracker_masks_runs_and_says_so() {
    let dir = tempfile::tempdir().unwrap();
    let tracker = dir.path().join("tracker");
    tiny_tracker(&tracker);
    let ckpt = Path::new(env!("CARGO_MANIFEST_DIR")).join("checkpoints/sim-vca-small-scene0");
    let json = dir.path().join("eval.json");
    let config = sim_config();
    let base = [
        "eval",
        "--config",
        config.to_str().unwrap(),
        "--checkpoint",
        ckpt.to_str().unwrap(),
        "--trials",
        "1",
        "--time-limit-s",
        "1",
        "--query-every",
        "5",
        "--seed",
        "7",
        "--quiet",
        "--tracker-resolution",
        "128x96",
    ];
    let mut args = base.to_vec();
    args.extend([
        "--policy",
        "vca",
        "--masks",
        "tracker",
        "--tracker",
        tracker.to_str().unwrap(),
        "--json",
        json.to_str().unwrap(),
    ]);
    let (ok, out) = ml_eval(&args);
    assert!(ok, "{out}");
    assert!(out.contains("masks: tracker "), "{out}");
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let row = &report["rows"][0];
    assert_eq!(row["trials"], 1, "{report}");
    assert!(
        row["masks"].as_str().unwrap().starts_with("tracker "),
        "{report}"
    );

    // Without its checkpoint, and for a policy that takes no mask: refused, saying why.
    let mut args = base.to_vec();
    args.extend(["--policy", "vca", "--masks", "tracker"]);
    let (ok, out) = ml_eval(&args);
    assert!(!ok && out.contains("--tracker"), "{out}");
    let mut args = base.to_vec();
    args.extend([
        "--policy",
        "act",
        "--masks",
        "tracker",
        "--tracker",
        tracker.to_str().unwrap(),
    ]);
    let (ok, out) = ml_eval(&args);
    assert!(!ok && out.contains("takes none"), "{out}");
}

/// A quality sequence follows the expert's episode: a frame every 5 ticks from the click, the
/// target visible when clicked, held in a gripper on some frames, a summary over them.
#[test]
fn a_quality_sequence_measures_every_tracked_frame_of_the_episode() {
    use vca_ml_eval::tracker_quality::{QualitySpec, QualitySummary, sequence_quality};
    use vca_sim_scene::eval::Condition;
    let dir = tempfile::tempdir().unwrap();
    tiny_tracker(dir.path());
    let robot = RobotConfig::load(&sim_config()).unwrap();
    let mut masks = TrackerMasks::load(dir.path(), Device::Cpu, (128, 96), 5).unwrap();
    let spec = QualitySpec {
        condition: Condition::task(TaskKind::BlockSorting, Variant::Basic),
        mask_size: (64, 48),
        time_limit_s: 60.0,
    };
    let s = sequence_quality(&robot, &spec, &mut masks, 5).unwrap();
    assert!(s.frames.len() > 20, "{} frames", s.frames.len());
    for (i, f) in s.frames.iter().enumerate() {
        assert_eq!(f.tick, 5 * i as u64);
        assert!(
            (0.0..=1.0).contains(&f.j) && (0.0..=1.0).contains(&f.f),
            "{f:?}"
        );
    }
    assert!(s.frames[0].visible > 0 && !s.frames[0].held);
    assert!(
        s.frames.iter().any(|f| f.held),
        "the expert grasps the target"
    );
    assert_eq!(masks.counts().frames as usize, s.frames.len());
    assert_eq!(masks.counts().prompts, 1);
    // The same tracker serves the next sequence afresh.
    let again = sequence_quality(&robot, &spec, &mut masks, 5).unwrap();
    assert_eq!(again, s);
    let q = QualitySummary::of(&[s]);
    assert_eq!((q.sequences, q.frames), (1, again.frames.len()));
}
