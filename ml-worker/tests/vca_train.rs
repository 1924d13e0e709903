//! The trainer: reproducible from the seed, exact resume, validation loss going down, idle
//! ticks per model kind, the backbone learning rate group, pretrained trunks from a file, the
//! step's phase times; LeRobot's ACT trained on the same batches.

use tch::{Device, Tensor, nn};
use vca_ml_worker::policy::act::ActConfig;
use vca_ml_worker::policy::act::backbone::ResNet;
use vca_ml_worker::policy::act::config::VisionBackbone;
use vca_ml_worker::policy::vca::{EncoderKind, VcaConfig};
use vca_ml_worker::train::synthetic::MaskTask;
use vca_ml_worker::train::trainer::load_pretrained;
use vca_ml_worker::train::{
    Dataset, LrDecay, TrainConfig, TrainError, Trainer, VecDataset, lr_factor,
};

fn setup(name: &str) -> (VcaConfig, VecDataset, TrainConfig) {
    tch::set_num_threads(1);
    let config = VcaConfig::named(name).unwrap();
    let data = MaskTask::for_config(&config).dataset(&config, 20, 3);
    let train = TrainConfig {
        steps: 6,
        batch_size: 4,
        lr: 1e-3,
        val_every: 3,
        seed: 42,
        ..TrainConfig::default()
    };
    (config, data, train)
}

fn losses(t: &Trainer) -> Vec<f64> {
    t.state().history.iter().map(|l| l.loss).collect()
}

#[test]
fn the_same_seed_gives_the_same_loss_curve_and_another_seed_another() {
    let (config, data, train) = setup("vca-small");
    let mut a = Trainer::new(config.clone(), train.clone(), &data).unwrap();
    a.run(&data, None, false).unwrap();
    let mut b = Trainer::new(config.clone(), train.clone(), &data).unwrap();
    b.run(&data, None, false).unwrap();
    println!("loss curve {:?}", losses(&a));
    assert_eq!(losses(&a), losses(&b));
    assert_eq!(a.state().val_history, b.state().val_history);
    let mut c = Trainer::new(config, TrainConfig { seed: 43, ..train }, &data).unwrap();
    c.run(&data, None, false).unwrap();
    assert_ne!(losses(&a), losses(&c));
}

#[test]
fn each_step_s_time_is_split_into_its_phases() {
    let (config, data, train) = setup("vca-small");
    let mut t = Trainer::new(config, train, &data).unwrap();
    assert_eq!(t.phases().steps, 0);
    let started = std::time::Instant::now();
    t.step(&data).unwrap();
    t.step(&data).unwrap();
    let wall_ms = started.elapsed().as_secs_f64() * 1e3;
    let p = t.phases();
    assert_eq!(p.steps, 2);
    let per_step = p.per_step();
    let names: Vec<&str> = per_step.iter().map(|&(n, _)| n).collect();
    assert_eq!(
        names,
        ["batch", "augment", "forward", "backward", "optimizer"]
    );
    // Every phase is timed (the network's passes take time), and together they are the
    // steps' time, no more.
    assert!(p.forward_ms > 0.0 && p.backward_ms > 0.0 && p.optimizer_ms > 0.0);
    let sum = p.batch_ms + p.augment_ms + p.forward_ms + p.backward_ms + p.optimizer_ms;
    assert!(
        sum <= wall_ms,
        "phases {sum} ms within the steps' {wall_ms} ms"
    );
    // A run adds the steps it takes.
    t.run(&data, None, false).unwrap();
    assert_eq!(t.phases().steps, 6);
    assert_eq!((p + p).steps, 4);
}

#[test]
fn resume_continues_exactly_as_the_uninterrupted_run() {
    let (config, data, train) = setup("vca-small");
    let mut whole = Trainer::new(config.clone(), train.clone(), &data).unwrap();
    whole.run(&data, None, false).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let mut first = Trainer::new(config, TrainConfig { steps: 4, ..train }, &data).unwrap();
    first.run(&data, Some(dir.path()), false).unwrap();
    for f in [
        "config.json",
        "model.safetensors",
        "stats.json",
        "optimizer.safetensors",
        "train_state.json",
    ] {
        assert!(dir.path().join(f).is_file(), "{f}");
    }
    let mut resumed = Trainer::resume(dir.path(), &data, |t| t.steps = 6).unwrap();
    assert_eq!(resumed.state().step, 4);
    resumed.run(&data, None, false).unwrap();
    assert_eq!(losses(&resumed), losses(&whole), "bitwise the same curve");
    // The final weights too.
    let p1 = whole.into_policy().unwrap();
    let p2 = resumed.into_policy().unwrap();
    let (v1, v2) = (p1.var_store().variables(), p2.var_store().variables());
    for (k, t) in &v1 {
        assert!(t.equal(&v2[k]), "{k}");
    }
}

#[test]
fn a_decayed_run_sets_the_cosine_rates_and_resumes_exactly_but_never_rewrites_its_past() {
    let (config, data, train) = setup("vca-small");
    let train = TrainConfig {
        steps: 8,
        backbone_lr: 5e-4,
        lr_decay: Some(LrDecay { from: 3, to: 8 }),
        ..train
    };
    let mut whole = Trainer::new(config.clone(), train.clone(), &data).unwrap();
    whole.run(&data, None, false).unwrap();
    // The last step (7) ran at the cosine's value for it, in both groups.
    let f = lr_factor(&train, 7);
    assert!((f - 0.5 * (1.0 + (std::f64::consts::PI * 4.0 / 5.0).cos())).abs() < 1e-12);
    let lrs: Vec<f64> = whole.optimizer().groups().iter().map(|g| g.lr).collect();
    assert_eq!(lrs, vec![1e-3 * f, 5e-4 * f]);
    // Not the constant run's curve.
    let mut constant = Trainer::new(
        config.clone(),
        TrainConfig {
            lr_decay: None,
            ..train.clone()
        },
        &data,
    )
    .unwrap();
    constant.run(&data, None, false).unwrap();
    assert_eq!(
        losses(&constant)[..4],
        losses(&whole)[..4],
        "the same until the decay"
    );
    assert_ne!(losses(&constant), losses(&whole));

    // Saved at step 2 with no decay, continued with the decay set: as the whole run.
    let dir = tempfile::tempdir().unwrap();
    let first = TrainConfig {
        steps: 2,
        lr_decay: None,
        ..train.clone()
    };
    let mut t = Trainer::new(config.clone(), first, &data).unwrap();
    t.run(&data, Some(dir.path()), false).unwrap();
    let mut resumed = Trainer::resume(dir.path(), &data, |t| {
        t.steps = 8;
        t.lr_decay = train.lr_decay;
    })
    .unwrap();
    resumed.run(&data, Some(dir.path()), false).unwrap();
    assert_eq!(losses(&resumed), losses(&whole), "bitwise the same curve");

    // Now 8 steps in, 5 of them decayed: neither dropping the decay nor stretching it is
    // allowed; extending a run whose decay is done keeps its past.
    for change in [
        (|t: &mut TrainConfig| t.lr_decay = None) as fn(&mut TrainConfig),
        |t| t.lr_decay = Some(LrDecay { from: 3, to: 12 }),
    ] {
        let err = Trainer::resume(dir.path(), &data, change).unwrap_err();
        assert!(matches!(err, TrainError::Schedule { step: 8, .. }), "{err}");
        assert!(
            err.to_string().contains("cosine decay from step 3 to 8"),
            "{err}"
        );
    }
    Trainer::resume(dir.path(), &data, |t| t.steps = 10).unwrap();
}

#[test]
fn validation_loss_goes_down_on_synthetic_data() {
    let (config, data, train) = setup("vca-small");
    let train = TrainConfig {
        steps: 60,
        batch_size: 16,
        val_every: 60,
        ..train
    };
    let mut t = Trainer::new(config, train, &data).unwrap();
    let before = t.validate(&data).unwrap().unwrap();
    t.run(&data, None, false).unwrap();
    let after = t.state().val_history.last().unwrap().1;
    println!("val_l1 before {before:.4} after {after:.4}");
    assert!(after < 0.8 * before, "validation L1 {before} -> {after}");
}

/// LeRobot's ACT architecture, small (D = 32, one layer each), fitted to `config`'s data
/// (its first camera, proprio and actions, chunk).
fn small_act(config: &VcaConfig) -> ActConfig {
    let cam = &config.cameras[0];
    ActConfig {
        chunk_size: config.chunk_size as usize,
        n_action_steps: config.chunk_size as usize,
        dim_model: 32,
        n_heads: 4,
        dim_feedforward: 64,
        n_encoder_layers: 1,
        n_vae_encoder_layers: 1,
        latent_dim: 8,
        ..ActConfig::lerobot_default()
    }
    .fitted(
        &[(cam.name.clone(), cam.width, cam.height)],
        config.proprio_dim,
        config.action_dim,
    )
    .unwrap()
}

#[test]
fn lerobot_s_act_trains_on_the_same_batches_with_its_backbone_apart() {
    let (config, data, train) = setup("vca-nomask-small");
    let act = small_act(&config);
    let train = TrainConfig {
        steps: 60,
        batch_size: 16,
        val_every: 60,
        ..train
    };
    let mut t = Trainer::new_act(act, "cpu", train, &data).unwrap();
    let groups = t.optimizer().groups();
    assert_eq!(groups.len(), 2);
    assert!(
        groups[1]
            .names
            .iter()
            .all(|n| n.starts_with("model.backbone."))
    );
    assert!(
        !groups[0]
            .names
            .iter()
            .any(|n| n.starts_with("model.backbone."))
    );
    assert!(
        groups[0]
            .names
            .iter()
            .any(|n| n.starts_with("model.vae_encoder"))
    );
    let before = t.validate(&data).unwrap().unwrap();
    t.run(&data, None, false).unwrap();
    let after = t.state().val_history.last().unwrap().1;
    println!("act-lerobot val_l1 before {before:.4} after {after:.4}");
    assert!(after < 0.8 * before, "validation L1 {before} -> {after}");
    assert!(
        t.state()
            .history
            .iter()
            .all(|l| l.kl.is_finite() && l.kl >= 0.0)
    );
    // It is a LeRobot policy, not a VCA one.
    assert!(matches!(t.into_policy(), Err(TrainError::Unsupported(_))));

    // A resumed run continues exactly (dropout and the CVAE noise are drawn per step from
    // the seed).
    let short = TrainConfig {
        steps: 6,
        val_every: 3,
        ..TrainConfig::default()
    };
    let act_small = || small_act(&config);
    let mut whole = Trainer::new_act(act_small(), "cpu", short.clone(), &data).unwrap();
    whole.run(&data, None, false).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let mut first =
        Trainer::new_act(act_small(), "cpu", TrainConfig { steps: 4, ..short }, &data).unwrap();
    first.run(&data, Some(dir.path()), false).unwrap();
    let mut resumed = Trainer::resume(dir.path(), &data, |t| t.steps = 6).unwrap();
    resumed.run(&data, Some(dir.path()), false).unwrap();
    assert_eq!(losses(&resumed), losses(&whole));
    // (The first part validated at its own end, step 4, as well.)
    assert_eq!(
        resumed.state().val_history.last(),
        whole.state().val_history.last()
    );
}

#[test]
fn idle_ticks_are_kept_for_vca_and_removed_for_vanilla_by_default() {
    let (config, data, train) = setup("vca-small");
    let idle = (0..data.len())
        .filter(|&i| data.meta(i).unwrap().idle)
        .count();
    assert!(idle > 0);
    let vca = Trainer::new(config, train.clone(), &data).unwrap();
    let (tr, val) = vca.split();
    assert_eq!(tr.len() + val.len(), data.len());
    // 20 episodes, 10 % held out by episode.
    let episode = |i: &usize| data.meta(*i).unwrap().episode;
    assert!(val.iter().map(episode).all(|e| e >= 18) && tr.iter().map(episode).all(|e| e < 18));
    let (nomask, data2, _) = setup("vca-nomask-small");
    let vanilla = Trainer::new(nomask.clone(), train.clone(), &data2).unwrap();
    let (tr, val) = vanilla.split();
    assert_eq!(tr.len() + val.len(), data2.len() - idle);
    assert!(tr.iter().all(|&i| !data2.meta(i).unwrap().idle));
    let kept = Trainer::new(
        nomask,
        TrainConfig {
            keep_idle: Some(true),
            ..train
        },
        &data2,
    )
    .unwrap();
    assert_eq!(kept.split().0.len() + kept.split().1.len(), data2.len());
}

#[test]
fn the_trunks_have_their_own_learning_rate() {
    let (config, data, train) = setup("vca-small");
    let t = Trainer::new(
        config,
        TrainConfig {
            lr: 1e-3,
            backbone_lr: 1e-5,
            ..train
        },
        &data,
    )
    .unwrap();
    let groups = t.optimizer().groups();
    assert_eq!(groups.len(), 2);
    assert_eq!(groups[1].lr, 1e-5);
    assert!(groups[1].names.iter().all(|n| n.contains(".trunk.")));
    assert!(
        groups[1]
            .names
            .iter()
            .any(|n| n.starts_with("mask_encoders.0.trunk."))
    );
    assert!(groups[0].names.iter().all(|n| !n.contains(".trunk.")));
    assert!(
        groups[0]
            .names
            .iter()
            .any(|n| n == "image_encoders.0.proj.weight")
    );
}

#[test]
fn pretrained_resnet_weights_load_from_a_local_file() {
    tch::manual_seed(0);
    // A torchvision-named ResNet-18 state dict (what `torchvision.models.resnet18(weights=...)
    // .state_dict()` saved with safetensors holds), with an fc layer that must be ignored.
    let src = nn::VarStore::new(Device::Cpu);
    let _ = ResNet::new(&src.root(), VisionBackbone::Resnet18);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("resnet18.safetensors");
    let mut named: Vec<(String, Tensor)> = src
        .variables()
        .into_iter()
        .map(|(k, t)| (k, t.randn_like()))
        .collect();
    named.push((
        "fc.weight".into(),
        Tensor::zeros([1000, 512], (tch::Kind::Float, Device::Cpu)),
    ));
    let refs: Vec<(&str, &Tensor)> = named.iter().map(|(k, t)| (k.as_str(), t)).collect();
    Tensor::write_safetensors(&refs, &path).unwrap();
    let mut config = VcaConfig::named("vca-small").unwrap();
    config.cameras[0].height = 64;
    config.cameras[0].width = 64;
    config.image_encoder = EncoderKind::Resnet18;
    config.mask_encoder = EncoderKind::Resnet18;
    let vs = nn::VarStore::new(Device::Cpu);
    let _ = vca_ml_worker::policy::vca::Vca::new(&vs.root(), &config);
    let (img, mask) = vca_ml_worker::policy::vca::model::trunk_prefixes(&config);
    load_pretrained(&vs, &img, &path, false).unwrap();
    load_pretrained(&vs, &mask, &path, true).unwrap();
    let vars = vs.variables();
    let file: std::collections::HashMap<_, _> = named.into_iter().collect();
    assert!(
        vars["image_encoders.0.trunk.layer3.1.conv2.weight"].equal(&file["layer3.1.conv2.weight"])
    );
    assert!(vars["image_encoders.0.trunk.bn1.running_var"].equal(&file["bn1.running_var"]));
    let summed = file["conv1.weight"].sum_dim_intlist(1, true, tch::Kind::Float);
    assert!(vars["mask_encoders.0.trunk.conv1.weight"].allclose(&summed, 1e-6, 1e-6, false));
    // A ResNet-18 file does not fit ResNet-34 trunks.
    config.image_encoder = EncoderKind::Resnet34;
    let vs34 = nn::VarStore::new(Device::Cpu);
    let _ = vca_ml_worker::policy::vca::Vca::new(&vs34.root(), &config);
    let err = load_pretrained(
        &vs34,
        &vca_ml_worker::policy::vca::model::trunk_prefixes(&config).0,
        &path,
        false,
    );
    assert!(matches!(err, Err(TrainError::Pretrained { .. })));
    // LeRobot's ACT (`vca-train --model act-lerobot --pretrained-image-backbone`): into its
    // ResNet, as the saved LeRobot folder shows.
    let (nomask, data, train) = setup("vca-nomask-small");
    let t = Trainer::new_act(
        small_act(&nomask),
        "cpu",
        TrainConfig {
            pretrained_image_backbone: Some(path.clone()),
            ..train
        },
        &data,
    )
    .unwrap();
    let out = tempfile::tempdir().unwrap();
    t.save(out.path()).unwrap();
    let saved: std::collections::HashMap<String, Tensor> =
        Tensor::read_safetensors(out.path().join("model.safetensors"))
            .unwrap()
            .into_iter()
            .collect();
    assert!(saved["model.backbone.layer3.1.conv2.weight"].equal(&file["layer3.1.conv2.weight"]));
    assert!(saved["model.backbone.bn1.running_var"].equal(&file["bn1.running_var"]));
}

/// `Trainer::fine_tune` (`vca-train --init-from`): a new run from a finished one's weights and
/// statistics, under its own schedule from step 0, recorded in its settings; another model
/// config is refused naming the field.
#[test]
fn a_fine_tune_starts_from_the_checkpoint_s_weights_and_statistics_under_its_own_schedule() {
    let (config, data, train) = setup("vca-small");
    let dir = tempfile::tempdir().unwrap();
    let mut first = Trainer::new(config.clone(), train.clone(), &data).unwrap();
    first.run(&data, Some(dir.path()), false).unwrap();
    let again = TrainConfig {
        steps: 4,
        lr: 1e-4,
        lr_decay: Some(LrDecay { from: 0, to: 4 }),
        ..train.clone()
    };
    let tuned = Trainer::fine_tune(dir.path(), config.clone(), again.clone(), &data).unwrap();
    assert_eq!(tuned.state().step, 0);
    assert_eq!(tuned.state().train.init_from.as_deref(), Some(dir.path()));
    assert_eq!(tuned.state().train.steps, 4);
    assert_eq!(tuned.stats(), first.stats(), "the checkpoint's statistics");
    assert_eq!(tuned.split(), first.split(), "the same validation episodes");
    // Before any step, the checkpoint's weights.
    let saved: std::collections::HashMap<String, Tensor> =
        Tensor::read_safetensors(dir.path().join("model.safetensors"))
            .unwrap()
            .into_iter()
            .collect();
    let policy = tuned.into_policy().unwrap();
    let vars = policy.var_store().variables();
    assert_eq!(vars.len(), saved.len());
    for (k, t) in &vars {
        assert!(t.equal(&saved[k]), "{k}");
    }
    // It trains on from there: its first step's loss is below the first run's first, and
    // its rate follows its own cosine from step 0.
    let mut tuned = Trainer::fine_tune(dir.path(), config.clone(), again, &data).unwrap();
    tuned.run(&data, None, false).unwrap();
    assert_eq!(tuned.state().step, 4);
    assert!(
        losses(&tuned)[0] < losses(&first)[0],
        "fine-tune {:?} against the first run {:?}",
        losses(&tuned),
        losses(&first)
    );
    let other = VcaConfig {
        chunk_size: config.chunk_size + 1,
        ..config
    };
    match Trainer::fine_tune(dir.path(), other, train, &data) {
        Err(e @ TrainError::FineTuneConfig { .. }) => {
            assert!(e.to_string().contains("chunk_size"), "{e}")
        }
        other => panic!("another model config fine-tuned: {other:?}"),
    }
}
