//! The tracker trained on simulated video, at toy scale: clips cut from the scripted expert's
//! episodes hold the clicked object's ground truth and are the same for the same scene; then
//! `vca-ml-eval train-tracker` (tiny network, 64x48 frames) trains, validates on other scenes,
//! checkpoints, and resumes to more steps; its checkpoint loads as official weights load.

use std::path::Path;
use std::process::Command;

use tch::Device;
use vca_ml_eval::tracker_clips::{ClipSpec, episode_clips};
use vca_ml_worker::tracker::{EfficientTam, TrackerConfig};
use vca_ml_worker::train::tracker::{CONFIG_FILE, STATE_FILE, WEIGHTS_FILE};
use vca_robot::config::RobotConfig;

fn sim_config() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/sim.toml")
}

#[test]
fn clips_of_a_scene_hold_the_clicked_object_and_repeat_with_its_seed() {
    let robot = RobotConfig::load(&sim_config()).unwrap();
    let spec = ClipSpec {
        resolution: (128, 96),
        frames: 4,
        clips_per_episode: 3,
        ..ClipSpec::default()
    };
    let clips = episode_clips(&robot, &spec, 3).unwrap();
    assert_eq!(clips.len(), 3);
    for c in &clips {
        c.check().unwrap();
        assert_eq!((c.width, c.height, c.frames.len()), (128, 96, 4));
        let area = c.masks[0].iter().filter(|&&m| m != 0).count();
        assert!(area as f64 >= spec.min_area * 128.0 * 96.0, "area {area}");
    }
    // The arms move during a clip somewhere in the episode.
    assert!(
        clips.iter().any(|c| c.frames[0] != c.frames[3]),
        "every clip is a still picture"
    );
    assert_eq!(
        clips,
        episode_clips(&robot, &spec, 3).unwrap(),
        "same scene, same clips"
    );
    assert_ne!(
        clips,
        episode_clips(&robot, &spec, 4).unwrap(),
        "another scene"
    );
}

fn train(out: &Path, extra: &[&str]) -> String {
    let config = sim_config();
    let mut args = vec![
        "train-tracker",
        "--config",
        config.to_str().unwrap(),
        "--model",
        "tiny",
        "--resolution",
        "64x48",
        "--frames",
        "3",
        "--batch-size",
        "2",
        "--checkpoint-every",
        "2",
        "--val-episodes",
        "1",
        "--clips-per-episode",
        "2",
        "--pool-episodes",
        "2",
        "--steps-per-episode",
        "2",
        "--threads",
        "1",
        "--quiet",
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    let o = Command::new(env!("CARGO_BIN_EXE_vca-ml-eval"))
        .args(&args)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(
        o.status.success(),
        "train-tracker {extra:?}: {stdout}\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    stdout
}

#[test]
fn train_tracker_checkpoints_validates_and_resumes() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("tracker");
    let first = train(&out, &["--steps", "4"]);
    assert!(
        first.contains("scenes: training 0.., validation 1000000..1000001"),
        "{first}"
    );
    for name in [
        "tracker_train_step",
        "tracker_val_miou",
        "tracker_train_wall",
    ] {
        assert!(first.contains(name), "{name} missing: {first}");
    }
    let curve = std::fs::read_to_string(out.join("tracker_curve.csv")).unwrap();
    let rows: Vec<&str> = curve.lines().collect();
    assert_eq!(rows[0], "step,train_loss,focal,dice,iou,class,val_miou");
    assert_eq!(rows.len(), 3, "{curve}");
    assert!(
        rows[1].starts_with("2,") && rows[2].starts_with("4,"),
        "{curve}"
    );

    train(&out, &["--steps", "6", "--resume"]);
    let curve = std::fs::read_to_string(out.join("tracker_curve.csv")).unwrap();
    assert_eq!(curve.lines().count(), 4, "{curve}");
    assert!(curve.lines().last().unwrap().starts_with("6,"), "{curve}");
    let state: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join(STATE_FILE)).unwrap()).unwrap();
    assert_eq!(state["step"], 6);
    assert_eq!(state["validation"].as_array().unwrap().len(), 3);

    let config: TrackerConfig =
        serde_json::from_str(&std::fs::read_to_string(out.join(CONFIG_FILE)).unwrap()).unwrap();
    assert_eq!(config, TrackerConfig::tiny());
    EfficientTam::load(&out.join(WEIGHTS_FILE), config, Device::Cpu).unwrap();

    // A refused name says what is accepted.
    let o = Command::new(env!("CARGO_BIN_EXE_vca-ml-eval"))
        .args(["train-tracker", "--model", "huge", "--out"])
        .arg(dir.path().join("x"))
        .output()
        .unwrap();
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("--model huge") && err.contains("efficienttam_sim_256"),
        "{err}"
    );
}
