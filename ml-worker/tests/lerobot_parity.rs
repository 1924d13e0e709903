//! Our ACT checked against LeRobot's own: python/crosscheck/lerobot_act.py builds two small LeRobot
//! ACTs with random weights, random frozen-BN stats and non-trivial normaliser stats, saves each
//! with LeRobot's `save_pretrained` (policy and both processors), reloads it and runs
//! `predict_action_chunk` on seeded inputs (batch 2). We load the same directories and must give
//! the same actions to 1e-4 (fp32, CPU).
//!
//! - `small`: one camera 3x64x96, state 14, action 14, chunk 10, dim 64, 4 heads, FFN 128, 2
//!   encoder layers, 1 decoder layer, post-norm, ReLU, resnet18, CVAE encoder in the checkpoint,
//!   mean/std everywhere.
//! - `variant`: two cameras 3x64x64, pre-norm (final encoder norm), GELU, resnet34, 1 encoder
//!   layer, 2 decoder layers, no CVAE, min/max state normalisation.
//!
//! A policy made here (`LerobotAct::from_parts`: a network of ours with statistics as a trainer
//! computes them) saves to a folder LeRobot loads and runs to the same actions.
//!
//! Training (`lerobot_act.py train`): one training pass of both cases as LeRobot's trainer runs
//! it (train mode, a normalised batch with padded actions, the CVAE noise fixed, dropout 0 so
//! that it is exact) gives LeRobot's loss terms and every parameter's gradient, and our
//! optimiser groups are `get_optim_params`'; with LeRobot's dropout (0.1) training passes are
//! random and eval passes are not.
//!
//! Needs the LeRobot oracle venv (`python/crosscheck/setup-lerobot-venv`, which this test runs;
//! it builds the venv once, beside the project venv's torch). Without the project venv the test
//! fails, unless `VCA_SKIP_PY_ORACLES=1` says to skip the Python oracles on purpose.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

use tch::{Device, Kind, Tensor};
use vca_ml_worker::policy::act::model::{
    Act, ActInputs, StateDictError, act_loss, load_state_dict, new_lerobot_act,
};
use vca_ml_worker::policy::act::{ActConfig, CheckpointError, InferenceOptions, LerobotAct};

mod lerobot_common;

use lerobot_common::{lerobot_python, made_by_lerobot, script as oracle_script};

/// The oracle's output folder: `<case>/policy/` and `<case>/io.safetensors` for the cases
/// `small` and `variant` (`lerobot_act.py parity`).
fn oracle() -> Option<&'static Path> {
    static DIR: OnceLock<Option<PathBuf>> = OnceLock::new();
    DIR.get_or_init(|| made_by_lerobot("parity")).as_deref()
}

const CASES: [&str; 2] = ["small", "variant"];

/// The oracle's tensors of one case: `obs/<key>`, `actions`, `actions_normalised`.
fn io(case_dir: &Path) -> HashMap<String, Tensor> {
    Tensor::read_safetensors(case_dir.join("io.safetensors"))
        .unwrap()
        .into_iter()
        .collect()
}

/// The observation the oracle fed LeRobot's preprocessor.
fn observation(io: &HashMap<String, Tensor>) -> HashMap<String, Tensor> {
    io.iter()
        .filter_map(|(k, t)| Some((k.strip_prefix("obs/")?.to_owned(), t.shallow_clone())))
        .collect()
}

#[test]
fn actions_equal_lerobot_s_to_1e_4() {
    let Some(dir) = oracle() else { return };
    for case in CASES {
        let io = io(&dir.join(case));
        let policy = LerobotAct::load(&dir.join(case).join("policy"), Device::Cpu).unwrap();
        let obs = observation(&io);
        assert_eq!(obs.len(), 1 + policy.config().image_features().count());
        let ours = policy.predict_action_chunk(&obs).unwrap();
        let theirs = &io["actions"];
        assert_eq!(ours.size(), [2, 10, 14]);
        assert_eq!(ours.size(), theirs.size());
        let max_diff = (&ours - theirs).abs().max().double_value(&[]);
        let scale = theirs.abs().mean(None).double_value(&[]);
        eprintln!(
            "lerobot parity {case}: max |ours - lerobot| = {max_diff:.3e} (mean |a| {scale:.3})"
        );
        assert!(scale > 0.1, "{case}: degenerate oracle actions");
        assert!(
            max_diff <= 1e-4,
            "{case}: max |ours - lerobot| = {max_diff:e}"
        );
        // The two batch elements differ, so a batch mix-up would be seen.
        let gap = (ours.get(0) - ours.get(1)).abs().max().double_value(&[]);
        assert!(gap > 1e-2, "{case}: batch elements gave the same chunk");
        // The inference rewrites (folded BN, channels-last) keep parity.
        let mut fast = policy;
        fast.optimize_for_inference(InferenceOptions {
            fold_batch_norm: true,
            channels_last: true,
        });
        let d = (fast.predict_action_chunk(&obs).unwrap() - theirs)
            .abs()
            .max()
            .double_value(&[]);
        eprintln!("lerobot parity {case}, folded BN + channels-last: max diff {d:.3e}");
        assert!(d <= 1e-4, "{case}: optimised max |ours - lerobot| = {d:e}");
    }
}

#[test]
fn the_cases_cover_what_they_claim() {
    let Some(dir) = oracle() else { return };
    let small = LerobotAct::load(&dir.join("small/policy"), Device::Cpu).unwrap();
    let variant = LerobotAct::load(&dir.join("variant/policy"), Device::Cpu).unwrap();
    let (s, v) = (small.config(), variant.config());
    assert!(!s.pre_norm && s.use_vae && small.model().vae_encoder().is_some());
    assert!(v.pre_norm && !v.use_vae && variant.model().vae_encoder().is_none());
    assert_eq!(v.image_features().count(), 2);
    assert_eq!((s.n_decoder_layers, v.n_decoder_layers), (1, 2));
    for policy in [&small, &variant] {
        for (key, _) in policy.config().image_features() {
            assert!(policy.normalizer().has(key), "{key} has stats");
        }
        assert!(policy.normalizer().has("observation.state"));
    }
    // Without the unnormaliser our output would be LeRobot's raw network output.
    let io = io(&dir.join("small"));
    assert!(
        (&io["actions_normalised"] - &io["actions"])
            .abs()
            .max()
            .double_value(&[])
            > 0.1
    );
}

#[test]
fn lerobot_loads_what_we_save_and_gives_the_same_actions() {
    let Some(dir) = oracle() else { return };
    for case in CASES {
        let io_in = dir.join(case).join("io.safetensors");
        let policy = LerobotAct::load(&dir.join(case).join("policy"), Device::Cpu).unwrap();
        let out = tempfile::tempdir().unwrap();
        let saved = out.path().join("policy");
        policy.save(&saved).unwrap();
        // We read back what we wrote.
        let again = LerobotAct::load(&saved, Device::Cpu).unwrap();
        let obs = observation(&io(&dir.join(case)));
        let ours = again.predict_action_chunk(&obs).unwrap();
        // LeRobot reads it too.
        let theirs = lerobot_actions(&saved, &io_in);
        let original = &io(&dir.join(case))["actions"];
        for (who, a) in [("ours", &ours), ("lerobot", &theirs)] {
            let d = (a - original).abs().max().double_value(&[]);
            assert!(d <= 1e-4, "{case}: {who} on our export differs by {d:e}");
        }
    }
}

/// The oracle's training passes: `<case>/policy/`, `<case>/train.safetensors`,
/// `<case>/groups.json` (`lerobot_act.py train`).
fn train_oracle() -> Option<&'static Path> {
    static DIR: OnceLock<Option<PathBuf>> = OnceLock::new();
    DIR.get_or_init(|| made_by_lerobot("train")).as_deref()
}

#[test]
fn a_training_pass_equals_lerobot_s_loss_gradients_and_parameter_groups() {
    let Some(dir) = train_oracle() else { return };
    for case in CASES {
        let case_dir = dir.join(case);
        let oracle: HashMap<String, Tensor> =
            Tensor::read_safetensors(case_dir.join("train.safetensors"))
                .unwrap()
                .into_iter()
                .collect();
        let policy_dir = case_dir.join("policy");
        // The oracle ran with dropout 0 (exact); the saved config keeps LeRobot's 0.1.
        let mut config = ActConfig::from_json_file(&policy_dir.join("config.json")).unwrap();
        assert_eq!(config.dropout, 0.1);
        config.dropout = 0.0;
        let (vs, act) = new_lerobot_act(&config, Device::Cpu);
        load_state_dict(
            &vs,
            Tensor::read_safetensors(policy_dir.join("model.safetensors")).unwrap(),
        )
        .unwrap();
        let batch = |key: &str| oracle[&format!("batch/{key}")].shallow_clone();
        let cameras: Vec<Tensor> = config.image_features().map(|(k, _)| batch(k)).collect();
        let state = batch("observation.state");
        let inputs = ActInputs {
            state: Some(&state),
            env_state: None,
            images: cameras.iter().collect(),
        };
        let (actions, pad) = (batch("action"), batch("action_is_pad").to_kind(Kind::Bool));
        let out = act.forward_train(&inputs, &actions, &pad, &oracle["noise"], true);
        let terms = act_loss(&out, &actions, &pad, config.kl_weight);
        let value = |key: &str| oracle[key].double_value(&[0]);
        let (l1, kld, loss) = (value("l1_loss"), value("kld_loss"), value("loss"));
        eprintln!(
            "lerobot training pass {case}: loss ours {:.6} lerobot {loss:.6}, l1 {:.6} / {l1:.6}, kld {:.6} / {kld:.6}",
            terms.loss.double_value(&[]),
            terms.l1,
            terms.kld
        );
        assert_eq!(out.posterior.is_some(), config.use_vae);
        assert!(
            (terms.l1 - l1).abs() <= 1e-5,
            "{case}: l1 {} vs {l1}",
            terms.l1
        );
        assert!(
            (terms.kld - kld).abs() <= 1e-4 * kld.max(1.0),
            "{case}: kld"
        );
        assert!(
            (terms.loss.double_value(&[]) - loss).abs() <= 1e-4 * loss.max(1.0),
            "{case}: loss"
        );
        // Padding counts: the loss without the mask differs.
        let unmasked = act_loss(&out, &actions, &pad.zeros_like(), config.kl_weight);
        assert!(
            (unmasked.l1 - l1).abs() > 1e-3,
            "{case}: the padding mask is inert"
        );

        terms.loss.backward();
        let vars = vs.variables();
        let mut worst = (0.0f64, String::new());
        let mut compared = 0;
        for (key, theirs) in &oracle {
            let Some(name) = key.strip_prefix("grad/") else {
                continue;
            };
            let ours = vars[name].grad();
            assert!(ours.defined(), "{case}: no gradient for {name}");
            let scale = theirs.abs().max().double_value(&[]).max(1e-3);
            let d = (&ours - theirs).abs().max().double_value(&[]) / scale;
            if d > worst.0 {
                worst = (d, name.to_owned());
            }
            compared += 1;
        }
        eprintln!(
            "lerobot training pass {case}: {compared} gradients, worst relative difference {:.2e} ({})",
            worst.0, worst.1
        );
        assert!(
            worst.0 <= 1e-3,
            "{case}: gradient of {} differs by {:e}",
            worst.1,
            worst.0
        );

        // The optimiser's parameter groups are get_optim_params': the backbone apart.
        let groups: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(case_dir.join("groups.json")).unwrap())
                .unwrap();
        let ours = Act::optim_groups(&vs);
        let theirs = groups["groups"].as_array().unwrap();
        assert_eq!(theirs.len(), 2);
        for (g, t) in ours.iter().zip(theirs) {
            let mut names: Vec<&str> = g.iter().map(|(n, _)| n.as_str()).collect();
            names.sort_unstable();
            let want: Vec<&str> = t["names"]
                .as_array()
                .unwrap()
                .iter()
                .map(|n| n.as_str().unwrap())
                .collect();
            assert_eq!(names, want, "{case}: a parameter group differs");
        }
        assert_eq!(
            compared,
            ours[0].len() + ours[1].len(),
            "{case}: every parameter has a gradient"
        );
    }
}

#[test]
fn dropout_acts_in_training_only() {
    let Some(dir) = train_oracle() else { return };
    let case_dir = dir.join("small");
    let policy_dir = case_dir.join("policy");
    let config = ActConfig::from_json_file(&policy_dir.join("config.json")).unwrap();
    let (vs, act) = new_lerobot_act(&config, Device::Cpu);
    load_state_dict(
        &vs,
        Tensor::read_safetensors(policy_dir.join("model.safetensors")).unwrap(),
    )
    .unwrap();
    let oracle: HashMap<String, Tensor> =
        Tensor::read_safetensors(case_dir.join("train.safetensors"))
            .unwrap()
            .into_iter()
            .collect();
    let state = oracle["batch/observation.state"].shallow_clone();
    let camera = oracle["batch/observation.images.top"].shallow_clone();
    let inputs = ActInputs {
        state: Some(&state),
        env_state: None,
        images: vec![&camera],
    };
    let actions = &oracle["batch/action"];
    let pad = oracle["batch/action_is_pad"].to_kind(Kind::Bool);
    let zero = oracle["noise"].zeros_like();
    tch::no_grad(|| {
        let pass = |train| {
            act.forward_train(&inputs, actions, &pad, &zero, train)
                .actions
        };
        // The same latent (the posterior's mean) each time: eval passes repeat exactly,
        // training passes draw their dropout masks.
        let (e1, e2) = (pass(false), pass(false));
        assert_eq!((&e1 - &e2).abs().max().double_value(&[]), 0.0);
        let (t1, t2) = (pass(true), pass(true));
        let d = (&t1 - &t2).abs().max().double_value(&[]);
        assert!(d > 1e-3, "dropout 0.1 in training changed nothing: {d:e}");
        assert!((&t1 - &e1).abs().max().double_value(&[]) > 1e-3);
    });
}

/// LeRobot's actions (`lerobot_act.py run`) for the observation of `io_in` from the policy
/// folder `policy`.
fn lerobot_actions(policy: &Path, io_in: &Path) -> Tensor {
    let out = tempfile::tempdir().unwrap();
    let io_out = out.path().join("actions.safetensors");
    let run = Command::new(lerobot_python().unwrap())
        .arg(oracle_script())
        .arg("run")
        .args([policy, io_in, &io_out])
        .output()
        .unwrap();
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    Tensor::read_safetensors(&io_out)
        .unwrap()
        .into_iter()
        .find(|(k, _)| k == "actions")
        .unwrap()
        .1
}

#[test]
fn a_policy_made_here_saves_for_lerobot_with_the_same_actions() {
    let Some(dir) = oracle() else { return };
    let case = dir.join("small");
    let config = ActConfig::from_json_file(&case.join("policy/config.json")).unwrap();
    tch::manual_seed(31);
    let (vs, act) = new_lerobot_act(&config, Device::Cpu);
    // Statistics as a trainer computes them, none of them trivial.
    let vector =
        |n: i64, at: f64, spread: f64| Tensor::rand([n], (Kind::Float, Device::Cpu)) * spread + at;
    let stats = vec![
        ("observation.state.mean".to_owned(), vector(14, -0.5, 1.0)),
        ("observation.state.std".to_owned(), vector(14, 0.5, 1.0)),
        (
            "observation.images.top.mean".to_owned(),
            vector(3, 0.4, 0.2).view([3, 1, 1]),
        ),
        (
            "observation.images.top.std".to_owned(),
            vector(3, 0.2, 0.1).view([3, 1, 1]),
        ),
        ("action.mean".to_owned(), vector(14, -1.0, 2.0)),
        ("action.std".to_owned(), vector(14, 0.5, 1.5)),
    ];
    let ours = LerobotAct::from_parts(config, vs, act, stats).unwrap();
    let io_in = case.join("io.safetensors");
    let obs = observation(&io(&case));
    let predicted = ours.predict_action_chunk(&obs).unwrap();
    let out = tempfile::tempdir().unwrap();
    let saved = out.path().join("policy");
    ours.save(&saved).unwrap();
    let theirs = lerobot_actions(&saved, &io_in);
    let d = (&predicted - &theirs).abs().max().double_value(&[]);
    let scale = theirs.abs().mean(None).double_value(&[]);
    eprintln!("a policy made here, in LeRobot: max diff {d:.3e} (mean |a| {scale:.3})");
    assert!(scale > 0.1, "degenerate actions");
    assert!(d <= 1e-4, "LeRobot's actions differ by {d:e}");
    // And we read back what we wrote.
    let again = LerobotAct::load(&saved, Device::Cpu).unwrap();
    let reread = again.predict_action_chunk(&obs).unwrap();
    assert!((&reread - &predicted).abs().max().double_value(&[]) <= 1e-6);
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
    let policy = dir.join("small/policy");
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
    let io = io(&dir.join("small"));
    let policy = LerobotAct::load(&dir.join("small/policy"), Device::Cpu).unwrap();
    let obs = observation(&io);
    let state = obs["observation.state"].shallow_clone();
    let image = obs["observation.images.top"].shallow_clone();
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
    let mismatched = HashMap::from([
        ("observation.state".to_owned(), state.narrow(0, 0, 1)),
        ("observation.images.top".to_owned(), image.shallow_clone()),
    ]);
    assert!(matches!(
        policy.predict_action_chunk(&mismatched),
        Err(CheckpointError::BatchMismatch(_))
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
