//! vca-ml serves a LeRobot ACT policy directory as LeRobot 0.4.4 saves it (policy and
//! processors), fitted to the robot by name (`service::served`). LeRobot itself makes the
//! fixture (`python/crosscheck/lerobot_act.py robot`: a small ACT for the simulated robot's
//! cameras head, wrist_left and wrist_right at 3x48x64, state and action 14, random weights and
//! statistics) and its actions on one observation whose images are 8-bit values, as a camera
//! gives them. In process, the served policy gives LeRobot's actions from our frames and
//! rt-core's joint positions, and a policy that does not fit the robot is refused naming what;
//! across the real processes, `vca demo --policy ml --policy-checkpoint <it>` runs it on the
//! simulated arms.

mod lerobot_common;

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::Command;

use tch::{Device, Tensor};
use vca_ml_worker::policy::act::InferenceOptions;
use vca_ml_worker::policy::vca::{Image, Observation};
use vca_ml_worker::service::config::MlConfig;
use vca_ml_worker::service::models::{self, ModelError};
use vca_protocol::msg::Proprio;

const CAMERAS: [&str; 3] = ["head", "wrist_left", "wrist_right"];

/// The folder `lerobot_act.py robot` made: `policy/` and `io.safetensors`.
fn fixture() -> Option<PathBuf> {
    lerobot_common::made_by_lerobot("robot")
}

fn config(dir: &Path, ml: &str, cameras: &[&str], arms: usize) -> MlConfig {
    let mut text = format!("[ml]\ndevice = \"cpu\"\n{ml}\n");
    for c in cameras {
        text.push_str(&format!(
            "[[camera]]\nname = \"{c}\"\nwidth = 64\nheight = 48\n"
        ));
    }
    for i in 0..arms {
        text.push_str(&format!("[[arm]]\nname = \"arm{i}\"\n"));
    }
    MlConfig::parse(&text, &dir.join("robot.toml")).unwrap()
}

fn io(dir: &Path) -> HashMap<String, Tensor> {
    Tensor::read_safetensors(dir.join("io.safetensors"))
        .unwrap()
        .into_iter()
        .collect()
}

/// An 8-bit RGB frame (rows, then columns, then R, G, B) from LeRobot's (1, 3, H, W) input in
/// [0, 1] that was made of 8-bit values: element by element, not through a permute.
fn frame(t: &Tensor) -> Image {
    let size = t.size();
    let (h, w) = (size[2] as usize, size[3] as usize);
    let v = Vec::<f32>::try_from(t.flatten(0, -1)).unwrap();
    let mut data = vec![0u8; h * w * 3];
    for c in 0..3 {
        for y in 0..h {
            for x in 0..w {
                data[(y * w + x) * 3 + c] = (v[(c * h + y) * w + x] * 255.0).round() as u8;
            }
        }
    }
    Image {
        height: h,
        width: w,
        data,
    }
}

#[test]
fn a_lerobot_act_directory_is_served_fitted_to_the_robot_with_lerobot_s_actions() {
    let Some(dir) = fixture() else { return };
    let policy_dir = dir.join("policy");
    let tmp = tempfile::tempdir().unwrap();
    let cfg = config(
        tmp.path(),
        &format!("policy_checkpoint = {:?}", policy_dir.display().to_string()),
        &CAMERAS,
        2,
    );
    let loaded = models::load_policy(&cfg, None, Device::Cpu).unwrap();
    assert_eq!(
        loaded.model_id,
        format!("lerobot-act:{}", policy_dir.display())
    );
    let p = &loaded.policy;
    assert!(p.as_vca().is_none());
    assert_eq!(
        p.rewrites(),
        InferenceOptions::ALL,
        "served with the rewrites"
    );
    let cams: Vec<(&str, i64, i64, bool)> = p
        .cameras()
        .iter()
        .map(|c| (c.name.as_str(), c.height, c.width, c.masked))
        .collect();
    assert_eq!(
        cams,
        CAMERAS.map(|c| (c, 48, 64, false)),
        "the robot's cameras by name, at the features' size, no mask"
    );
    // rt-core's Proprio: the state LeRobot got, as the measured joint positions and grippers
    // (`[ml] lerobot_state = "joints"`, the default).
    let io = io(&dir);
    let state = Vec::<f32>::try_from(io["obs/observation.state"].flatten(0, -1)).unwrap();
    let proprio = Proprio {
        num_arms: 2,
        joint_positions: state.iter().map(|&v| f64::from(v)).collect(),
        state: vec![0.5; 29],
        ..Default::default()
    };
    let mut obs = Observation {
        proprio: p.state_of(&proprio),
        ..Default::default()
    };
    assert_eq!(obs.proprio, state);
    for c in CAMERAS {
        obs.images.insert(
            c.to_owned(),
            frame(&io[&format!("obs/observation.images.{c}")]),
        );
    }
    let chunk = p.predict_chunk(&obs).unwrap();
    assert_eq!((chunk.chunk_size, chunk.action_dim), (10, 14));
    assert!(!chunk.handover(), "a LeRobot ACT has no handover head");
    let theirs = Vec::<f32>::try_from(io["actions"].flatten(0, -1)).unwrap();
    let d = chunk
        .actions
        .iter()
        .zip(&theirs)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0f32, f32::max);
    let scale = theirs.iter().map(|v| v.abs()).fold(0.0f32, f32::max);
    println!("served LeRobot ACT: |ours - LeRobot's| <= {d:e} (actions up to {scale})");
    assert!(d <= 1e-4, "actions differ from LeRobot's by {d:e}");
}

#[test]
fn a_lerobot_act_that_does_not_fit_the_robot_is_refused_naming_what() {
    let Some(dir) = fixture() else { return };
    let tmp = tempfile::tempdir().unwrap();
    let ckpt = format!(
        "policy_checkpoint = {:?}",
        dir.join("policy").display().to_string()
    );
    let refused = |ml: &str, cameras: &[&str], arms: usize| match models::load_policy(
        &config(tmp.path(), ml, cameras, arms),
        None,
        Device::Cpu,
    ) {
        Ok(_) => panic!("{ml} with cameras {cameras:?} and {arms} arms loaded"),
        Err(e) => e.to_string(),
    };
    let e = refused(&ckpt, &["head", "wrist_left"], 2);
    assert!(
        e.contains("observation.images.wrist_right")
            && e.contains("no camera \"wrist_right\"")
            && e.contains("[\"head\", \"wrist_left\"]"),
        "{e}"
    );
    let e = refused(&format!("{ckpt}\nlerobot_state = \"proprio\""), &CAMERAS, 2);
    assert!(
        e.contains("observation.state has 14 values")
            && e.contains("lerobot_state = \"proprio\" gives 29"),
        "{e}"
    );
    let e = refused(&ckpt, &CAMERAS, 1);
    assert!(
        e.contains("observation.state has 14 values") && e.contains("gives 7"),
        "{e}"
    );
    let e = refused(&format!("{ckpt}\nprecision = \"bf16\""), &CAMERAS, 2);
    assert!(e.contains("served in f32"), "{e}");
    // Not a robot's camera naming scheme at all: the message says what it expects.
    assert!(matches!(
        models::load_policy(&config(tmp.path(), &ckpt, &["top"], 2), None, Device::Cpu),
        Err(ModelError::Mismatch { .. })
    ));
}

fn target_dir() -> PathBuf {
    let exe = std::env::current_exe().unwrap();
    exe.parent().unwrap().parent().unwrap().to_owned()
}

/// The LeRobot policy through the real processes: the simulated drives on UDP CAN, vca-rt, the
/// tabletop (`vca-sim-scene --masks-only`, cameras rendered at the policy's 64x48) and vca-ml
/// serving the LeRobot directory. rt-core accepts its chunks (the worker keeps them inside the
/// robot's ranges) and refuses none for their contents; the demo names the LeRobot policy.
/// Random weights: this checks the path, not the task.
#[test]
fn vca_demo_runs_a_lerobot_act_on_the_simulated_arms() {
    let Some(dir) = fixture() else { return };
    let names = ["vca", "vca-rt", "vca-sim-drives", "vca-sim-scene"];
    if names.iter().any(|n| !target_dir().join(n).exists()) {
        // A package's tests get only its own binaries; the workspace's test run builds all.
        let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
        let status = Command::new(cargo)
            .args(["build", "-p", "vca-launcher", "-p", "vca-rt-core"])
            .args(["-p", "vca-sim-mock", "-p", "vca-sim-scene", "--bins"])
            .status()
            .unwrap();
        assert!(status.success(), "building the demo's binaries");
    }
    assert_eq!(
        Path::new(env!("CARGO_BIN_EXE_vca-ml")).parent().unwrap(),
        target_dir(),
        "vca demo finds vca-ml next to itself"
    );
    let tmp = tempfile::tempdir().unwrap();
    let config = vca_test_support::sim_config::sim_config(tmp.path());
    let out = Command::new(target_dir().join("vca"))
        .arg("demo")
        .arg("--config")
        .arg(&config)
        .args(["--policy", "ml", "--masks", "ground-truth"])
        .arg("--policy-checkpoint")
        .arg(dir.join("policy"))
        .args(["--resolution", "64x48", "--seed", "1", "--fps", "10"])
        .args(["--no-console", "--click", "32,24", "--duration-s", "20"])
        .output()
        .unwrap();
    let stdout = vca_test_support::succeeded(&out, "vca demo --policy ml");
    assert!(
        stdout.contains(&format!(
            "policy: lerobot-act:{} (vca-ml on cpu",
            dir.join("policy").display()
        )),
        "{stdout}"
    );
    assert!(
        vca_test_support::figure(&stdout, "demo_chunks_accepted ") >= 10.0,
        "{stdout}"
    );
    vca_test_support::assert_no_chunk_refused_for_its_contents(&stdout);
}
