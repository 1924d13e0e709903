//! Our ACT checked against LeRobot's own: python/crosscheck/lerobot_act.py builds a small LeRobot
//! ACT (one camera 3x64x96, state 14, action 14, chunk 10, dim 64, 4 heads, FFN 128, 2 encoder
//! layers, 1 decoder layer, resnet18) with random weights, random frozen-BN stats and
//! non-trivial normaliser stats, saves it with LeRobot's `save_pretrained` (policy and both
//! processors), reloads it and runs `predict_action_chunk` on seeded inputs. We load the same
//! directory and must give the same actions to 1e-4 (fp32, CPU).
//!
//! Needs the LeRobot oracle venv (`python/crosscheck/setup-lerobot-venv`, which this test runs;
//! it builds the venv once, beside the project venv's torch). Without the project venv the test
//! fails, unless `VCA_SKIP_PY_ORACLES=1` says to skip the Python oracles on purpose.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

use tch::{Device, Tensor};
use vca_ml_worker::policy::act::model::StateDictError;
use vca_ml_worker::policy::act::{CheckpointError, LerobotAct};

fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .to_path_buf()
}

/// The LeRobot venv's python, or `None` when skipping was asked for.
fn lerobot_python() -> Option<PathBuf> {
    if std::env::var_os("VCA_SKIP_PY_ORACLES").is_some_and(|v| v == "1") {
        eprintln!("VCA_SKIP_PY_ORACLES=1: skipping the LeRobot parity check");
        return None;
    }
    let setup = workspace_root().join("python/crosscheck/setup-lerobot-venv");
    let out = Command::new(&setup)
        .output()
        .unwrap_or_else(|e| panic!("cannot run {}: {e}", setup.display()));
    assert!(
        out.status.success(),
        "{} failed (set VCA_SKIP_PY_ORACLES=1 to skip the Python oracles deliberately):\n{}",
        setup.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    let venv = String::from_utf8(out.stdout).unwrap();
    let venv = venv.lines().last().expect("venv path on the last line");
    Some(Path::new(venv).join("bin/python"))
}

/// The oracle's output folder, made once for all tests of this file: `policy/` and
/// `io.safetensors`.
fn oracle() -> Option<&'static Path> {
    static DIR: OnceLock<Option<tempfile::TempDir>> = OnceLock::new();
    DIR.get_or_init(|| {
        let python = lerobot_python()?;
        let dir = tempfile::tempdir().unwrap();
        let script = workspace_root().join("python/crosscheck/lerobot_act.py");
        let out = Command::new(&python)
            .arg(&script)
            .arg("parity")
            .arg(dir.path())
            .env("OMP_NUM_THREADS", "2")
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "lerobot_act.py failed:\n{}",
            String::from_utf8_lossy(&out.stderr)
        );
        Some(dir)
    })
    .as_ref()
    .map(|d| d.path())
}

fn io(dir: &Path) -> HashMap<String, Tensor> {
    Tensor::read_safetensors(dir.join("io.safetensors"))
        .unwrap()
        .into_iter()
        .collect()
}

#[test]
fn actions_equal_lerobot_s_to_1e_4() {
    let Some(dir) = oracle() else { return };
    let io = io(dir);
    let policy = LerobotAct::load(&dir.join("policy"), Device::Cpu).unwrap();
    let obs = HashMap::from([
        ("observation.state".to_owned(), io["state"].shallow_clone()),
        (
            "observation.images.top".to_owned(),
            io["image"].shallow_clone(),
        ),
    ]);
    let ours = policy.predict_action_chunk(&obs).unwrap();
    let theirs = &io["actions"];
    assert_eq!(ours.size(), [2, 10, 14]);
    assert_eq!(ours.size(), theirs.size());
    let max_diff = (&ours - theirs).abs().max().double_value(&[]);
    let scale = theirs.abs().mean(None).double_value(&[]);
    eprintln!("lerobot parity: max |ours - lerobot| = {max_diff:.3e} (mean |a| {scale:.3})");
    assert!(scale > 0.1, "degenerate oracle actions");
    assert!(max_diff <= 1e-4, "max |ours - lerobot| = {max_diff:e}");
    // The two batch elements differ, so a batch mix-up would be seen.
    let gap = (ours.get(0) - ours.get(1)).abs().max().double_value(&[]);
    assert!(gap > 1e-2, "batch elements gave the same chunk");
}

#[test]
fn normalisation_is_part_of_the_parity() {
    let Some(dir) = oracle() else { return };
    let io = io(dir);
    let policy = LerobotAct::load(&dir.join("policy"), Device::Cpu).unwrap();
    for key in ["observation.state", "observation.images.top"] {
        assert!(policy.normalizer().has(key), "{key} has stats");
    }
    // Without the unnormaliser our output would be LeRobot's raw network output.
    let normalised = &io["actions_normalised"];
    let actions = &io["actions"];
    assert!((normalised - actions).abs().max().double_value(&[]) > 0.1);
}

/// Writes a copy of the policy folder whose model.safetensors went through `edit`.
fn edited_copy(src: &Path, edit: impl FnOnce(&mut Vec<(String, Tensor)>)) -> tempfile::TempDir {
    let dst = tempfile::tempdir().unwrap();
    for entry in std::fs::read_dir(src).unwrap() {
        let entry = entry.unwrap();
        std::fs::copy(entry.path(), dst.path().join(entry.file_name())).unwrap();
    }
    let mut tensors = Tensor::read_safetensors(src.join("model.safetensors")).unwrap();
    edit(&mut tensors);
    Tensor::write_safetensors(&tensors, dst.path().join("model.safetensors")).unwrap();
    dst
}

#[test]
fn a_missing_or_extra_key_is_refused_by_name() {
    let Some(dir) = oracle() else { return };
    let policy = dir.join("policy");
    let gone = "model.decoder.layers.0.multihead_attn.in_proj_bias";
    let missing = edited_copy(&policy, |t| {
        let n = t.len();
        t.retain(|(k, _)| k != gone);
        assert_eq!(t.len(), n - 1, "{gone} is in LeRobot's checkpoint");
    });
    let err = LerobotAct::load(missing.path(), Device::Cpu).unwrap_err();
    match &err {
        CheckpointError::StateDict {
            source:
                StateDictError::Keys {
                    missing,
                    unexpected,
                },
            ..
        } => {
            assert_eq!(missing, &[gone.to_owned()]);
            assert!(unexpected.is_empty());
        }
        other => panic!("expected a missing key, got {other:?}"),
    }
    assert!(err.to_string().contains(gone), "{err}");

    let extra = "model.encoder.layers.7.linear1.weight";
    let extra_dir = edited_copy(&policy, |t| {
        t.push((
            extra.to_owned(),
            Tensor::zeros([2, 2], (tch::Kind::Float, Device::Cpu)),
        ))
    });
    let err = LerobotAct::load(extra_dir.path(), Device::Cpu).unwrap_err();
    match &err {
        CheckpointError::StateDict {
            source:
                StateDictError::Keys {
                    missing,
                    unexpected,
                },
            ..
        } => {
            assert!(missing.is_empty());
            assert_eq!(unexpected, &[extra.to_owned()]);
        }
        other => panic!("expected an unexpected key, got {other:?}"),
    }
    assert!(err.to_string().contains(extra), "{err}");
}

#[test]
fn wrong_inputs_are_typed_errors() {
    let Some(dir) = oracle() else { return };
    let io = io(dir);
    let policy = LerobotAct::load(&dir.join("policy"), Device::Cpu).unwrap();
    let state = io["state"].shallow_clone();
    let image = io["image"].shallow_clone();
    let only_state = HashMap::from([("observation.state".to_owned(), state.shallow_clone())]);
    assert!(matches!(
        policy.predict_action_chunk(&only_state),
        Err(CheckpointError::MissingInput(k)) if k == "observation.images.top"
    ));
    let small = HashMap::from([
        ("observation.state".to_owned(), state.narrow(1, 0, 6)),
        ("observation.images.top".to_owned(), image.shallow_clone()),
    ]);
    assert!(matches!(
        policy.predict_action_chunk(&small),
        Err(CheckpointError::InputShape { .. })
    ));
    let nan = HashMap::from([
        ("observation.state".to_owned(), &state * f64::NAN),
        ("observation.images.top".to_owned(), image),
    ]);
    assert!(matches!(
        policy.predict_action_chunk(&nan),
        Err(CheckpointError::NonFinite(_))
    ));
}
