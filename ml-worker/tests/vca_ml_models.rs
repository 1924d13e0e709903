//! The worker's model loading (`service::models`) from checkpoints saved in their official
//! formats (the tracker's state dict as `convert-tracker-checkpoint` writes it, the policy as
//! `vca-train` writes it), in process: `[ml] precision` per model on the CPU (f32 loads and
//! matches the saved network; bf16 and f16 are refused at start with the reason) and the
//! refusal of a policy that does not fit the robot config, naming the mismatch.

use std::path::Path;

use tch::{Device, Tensor, nn};
use vca_ml_worker::policy::act::InferenceOptions;
use vca_ml_worker::policy::vca::{EncoderKind, NormStats, VcaConfig, VcaPolicy};
use vca_ml_worker::service::config::MlConfig;
use vca_ml_worker::service::models::{self, ModelError, blank_observation};
use vca_ml_worker::tracker::{EfficientTam, Tracker, TrackerConfig, TrackerPrompt};

/// A random tiny tracker saved key for key, and its outputs on two frames (track, then a point
/// prompt on the second).
fn save_tracker(path: &Path) -> (Vec<f32>, Vec<f32>) {
    tch::manual_seed(11);
    let vs = nn::VarStore::new(Device::Cpu);
    let model = EfficientTam::new(&vs, TrackerConfig::by_name("tiny").unwrap()).unwrap();
    let named: Vec<(String, Tensor)> = vs.variables().into_iter().collect();
    Tensor::write_safetensors(&named, path).unwrap();
    run_tracker(Tracker::new(model, 2))
}

fn frame(k: u8) -> Tensor {
    let data: Vec<u8> = (0..48 * 64 * 3)
        .map(|i| ((i as u32 * 7 + u32::from(k) * 13) % 251) as u8)
        .collect();
    Tensor::from_slice(&data).view([48, 64, 3])
}

fn run_tracker(mut t: Tracker) -> (Vec<f32>, Vec<f32>) {
    t.track(&frame(0)).unwrap();
    let out = t
        .prompt(1, &TrackerPrompt::Points(vec![(32.0, 24.0, true)]))
        .unwrap();
    let next = t.track(&frame(1)).unwrap();
    let logits = Vec::<f32>::try_from(next.mask_logits.flatten(0, -1)).unwrap();
    let mut scores = out.object_scores.clone();
    scores.extend(next.object_scores);
    (logits, scores)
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

fn max_abs_diff(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

#[test]
fn tracker_checkpoint_at_each_precision_on_the_cpu() {
    let dir = tempfile::tempdir().unwrap();
    let (want_logits, want_scores) = save_tracker(&dir.path().join("tam.safetensors"));
    for precision in ["f32", "bf16", "f16"] {
        let c = config(
            dir.path(),
            &format!(
                "tracker_checkpoint = \"tam.safetensors\"\ntracker_config = \"tiny\"\nclasses = 2\n\
                 precision = \"{precision}\""
            ),
            &["head"],
            1,
        );
        match (precision, models::load_tracker(&c, None, Device::Cpu)) {
            ("f32", Ok(t)) => {
                assert!(!t.autocast);
                let _weights = t.var_store;
                let (logits, scores) = run_tracker(t.tracker);
                // Same weights, same arithmetic: the loaded checkpoint reproduces the network.
                assert!(max_abs_diff(&logits, &want_logits) <= 1e-4);
                assert!(max_abs_diff(&scores, &want_scores) <= 1e-4);
            }
            (_, Err(ModelError::PrecisionUnsupported(m))) if precision != "f32" => {
                println!("{precision}: {m}");
                assert!(
                    m.contains(precision) && m.contains("tracker") && m.contains("probe"),
                    "{m}"
                );
            }
            (p, other) => panic!("precision {p}: unexpected {other:?}"),
        }
    }
}

/// vca-small on the CPU, sized for one arm (its proprio features, 6 joints and a gripper).
fn one_arm_vca_small() -> VcaConfig {
    let mut c = VcaConfig::named("vca-small").unwrap();
    c.device = "cpu".into();
    c.proprio_dim = vca_protocol::msg::state_dim(1) as i64;
    c.action_dim = 7;
    c
}

/// A freshly initialised policy of `c` with identity statistics, saved as `dir/ckpt`.
fn saved_policy(c: &VcaConfig, dir: &Path) -> VcaPolicy {
    let stats = NormStats::identity(
        c.cameras.len(),
        c.proprio_dim as usize,
        c.action_dim as usize,
    );
    let policy = VcaPolicy::new(c.clone(), stats).unwrap();
    policy.save(&dir.join("ckpt")).unwrap();
    policy
}

#[test]
fn policy_checkpoint_at_each_precision_on_the_cpu() {
    let dir = tempfile::tempdir().unwrap();
    tch::manual_seed(5);
    let c = one_arm_vca_small();
    let policy = saved_policy(&c, dir.path());
    let mut obs = blank_observation(&c);
    obs.proprio
        .iter_mut()
        .enumerate()
        .for_each(|(i, v)| *v = i as f32 * 0.1);
    let want = policy.predict_chunk(&obs).unwrap().actions;
    for precision in ["f32", "bf16", "f16"] {
        let cfg = config(
            dir.path(),
            &format!("policy_checkpoint = \"ckpt\"\nprecision = \"{precision}\""),
            &["overhead"],
            1,
        );
        match (precision, models::load_policy(&cfg, None, Device::Cpu)) {
            ("f32", Ok(p)) => {
                let got = p.policy.predict_chunk(&obs).unwrap().actions;
                assert!(max_abs_diff(&got, &want) <= 1e-5, "{got:?} vs {want:?}");
            }
            (_, Err(ModelError::PrecisionUnsupported(m))) if precision != "f32" => {
                println!("{precision}: {m}");
                assert!(m.contains(precision) && m.contains("CPU"), "{m}");
            }
            (p, other) => panic!("precision {p}: unexpected {other:?}"),
        }
    }
}

#[test]
fn the_policy_is_served_with_its_inference_rewrites_unless_turned_off() {
    let dir = tempfile::tempdir().unwrap();
    tch::manual_seed(9);
    // ResNet trunks (frozen batch norms to fold) at a small view size.
    let mut c = one_arm_vca_small();
    c.image_encoder = EncoderKind::Resnet18;
    c.mask_encoder = EncoderKind::Resnet18;
    let policy = saved_policy(&c, dir.path());
    let mut obs = blank_observation(&c);
    for (i, v) in obs.proprio.iter_mut().enumerate() {
        *v = i as f32 * 0.05 - 0.3;
    }
    for img in obs.images.values_mut() {
        for (i, p) in img.data.iter_mut().enumerate() {
            *p = ((i * 37) % 251) as u8;
        }
    }
    let want = policy.predict_chunk(&obs).unwrap().actions;
    let cameras: Vec<&str> = c.cameras.iter().map(|v| v.name.as_str()).collect();
    for (ml, rewrites) in [
        ("", InferenceOptions::ALL),
        ("inference_rewrites = false", InferenceOptions::default()),
    ] {
        let cfg = config(
            dir.path(),
            &format!("policy_checkpoint = \"ckpt\"\n{ml}"),
            &cameras,
            1,
        );
        let p = models::load_policy(&cfg, None, Device::Cpu).unwrap();
        assert_eq!(p.policy.rewrites(), rewrites, "[ml] {ml:?}");
        let got = p.policy.predict_chunk(&obs).unwrap().actions;
        let scale = want.iter().fold(0.0f32, |m, v| m.max(v.abs()));
        let diff = max_abs_diff(&got, &want);
        println!("[ml] {ml:?}: largest difference {diff:e} (largest action {scale})");
        assert!(diff <= 1e-5 * scale.max(1.0), "[ml] {ml:?}: {diff}");
    }
}

#[test]
fn a_policy_that_does_not_fit_the_robot_is_refused_naming_the_mismatch() {
    let dir = tempfile::tempdir().unwrap();
    let mut c = VcaConfig::named("vca-small").unwrap();
    c.device = "cpu".into();
    // Two arms' worth of proprio and actions, camera "overhead".
    c.proprio_dim = vca_protocol::msg::state_dim(2) as i64;
    c.action_dim = 14;
    let stats = NormStats::identity(1, c.proprio_dim as usize, 14);
    VcaPolicy::new(c, stats)
        .unwrap()
        .save(&dir.path().join("ckpt"))
        .unwrap();
    let load = |cameras: &[&str], arms| {
        let cfg = config(dir.path(), "policy_checkpoint = \"ckpt\"", cameras, arms);
        models::load_policy(&cfg, None, Device::Cpu)
    };
    let msg = |r: Result<models::LoadedPolicy, ModelError>| match r {
        Err(e @ ModelError::Mismatch { .. }) => e.to_string(),
        other => panic!("expected a mismatch, got {other:?}"),
    };
    let m = msg(load(&["head"], 2));
    assert!(
        m.contains("camera \"overhead\"") && m.contains("head"),
        "{m}"
    );
    let m = msg(load(&["overhead"], 1));
    assert!(m.contains("proprio_dim") && m.contains("1 arm"), "{m}");
    // It fits two arms and an overhead camera.
    assert!(load(&["overhead", "head"], 2).is_ok());

    // Proprio of one arm, actions of two.
    let mut c = VcaConfig::named("vca-small").unwrap();
    c.device = "cpu".into();
    c.proprio_dim = vca_protocol::msg::state_dim(1) as i64;
    c.action_dim = 14;
    let stats = NormStats::identity(1, c.proprio_dim as usize, 14);
    VcaPolicy::new(c, stats)
        .unwrap()
        .save(&dir.path().join("ckpt"))
        .unwrap();
    let m = msg(load(&["overhead"], 1));
    assert!(m.contains("action_dim 14") && m.contains("give 7"), "{m}");
}
