//! The learning check that cannot be faked: on the synthetic mask-ambiguity task (identical
//! squares; the action is the centre of the marked one) a short CPU training run makes VCA
//! pick the marked square far better than chance, while the same architecture without the mask
//! encoder (vca-nomask) stays at chance, as it must: its inputs do not say which square is
//! meant.
//!
//! Toy scale in CI (`vca-small`, 32x32, a few hundred steps on one thread); set
//! `VCA_LEARNING_STEPS` (e.g. 3000) for the slow tier.

use vca_ml_worker::policy::vca::VcaConfig;
use vca_ml_worker::train::synthetic::MaskTask;
use vca_ml_worker::train::{TrainConfig, Trainer};

/// Chance: one of three squares.
const CHANCE: f64 = 1.0 / 3.0;
/// Evaluation scenes (fresh, not from the training episodes). The binomial standard deviation
/// at chance is sqrt(1/3 * 2/3 / 300) = 0.027.
const EVAL_SCENES: usize = 300;

fn steps() -> usize {
    std::env::var("VCA_LEARNING_STEPS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(STEPS)
}

const STEPS: usize = 150;

/// Trains `name` and returns (accuracy untrained, accuracy trained); the untrained score only
/// when `score_untrained`.
fn train_and_score(name: &str, score_untrained: bool) -> (f64, f64) {
    tch::set_num_threads(1);
    let config = VcaConfig::named(name).unwrap();
    let task = MaskTask::for_config(&config);
    let data = task.dataset(&config, 400, 11);
    let train = TrainConfig {
        steps: steps(),
        batch_size: 32,
        lr: 1e-3,
        backbone_lr: 1e-3,
        val_every: usize::MAX,
        seed: 5,
        ..TrainConfig::default()
    };
    let before = if score_untrained {
        let untrained = Trainer::new(config.clone(), train.clone(), &data).unwrap();
        task.accuracy(&untrained.into_policy().unwrap(), EVAL_SCENES, 99)
            .unwrap()
    } else {
        f64::NAN
    };
    let mut trainer = Trainer::new(config, train, &data).unwrap();
    let state = trainer.run(&data, None, false).unwrap();
    let (first, last) = (state.history[0].l1, state.history.last().unwrap().l1);
    let val = state.val_history.last().unwrap().1;
    let after = task
        .accuracy(&trainer.into_policy().unwrap(), EVAL_SCENES, 99)
        .unwrap();
    println!(
        "{name}: accuracy_untrained {before:.3} accuracy_trained {after:.3} (chance {CHANCE:.3}) \
         train_l1 {first:.4} -> {last:.4} val_l1 {val:.4}"
    );
    (before, after)
}

// Two tests (two processes under nextest) so that each stays well inside the per-test time
// bound on a loaded machine; together they are the comparison.

#[test]
fn vca_picks_the_marked_object_far_above_chance() {
    let (before, vca) = train_and_score("vca-small", true);
    println!("vca_accuracy {vca:.3} fraction");
    // An untrained network is nowhere near: it predicts about one point for every scene.
    assert!(before < CHANCE + 0.15, "untrained VCA {before}");
    assert!(
        vca > CHANCE + 0.35,
        "VCA accuracy {vca} is not far above chance"
    );
}

#[test]
fn vanilla_without_the_mask_stays_at_chance() {
    let (_, vanilla) = train_and_score("vca-nomask-small", false);
    println!("vca_nomask_accuracy {vanilla:.3} fraction");
    assert!(
        (vanilla - CHANCE).abs() < 0.12,
        "vanilla accuracy {vanilla} is outside the chance band"
    );
}
