//! The scripted expert on the in-process lock-step simulation (scene + expert + rt-core's chunk
//! executor + sim-mock's joint dynamics, simulated time).

use std::path::Path;

use vca_robot::config::RobotConfig;
use vca_sim_scene::lockstep::LockstepSim;
use vca_sim_scene::scene::Place;
use vca_sim_scene::task::{self, Outcome, TaskKind, TaskSpec, Variant};

fn config() -> RobotConfig {
    RobotConfig::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/sim.toml")).unwrap()
}

fn spec(kind: TaskKind, seed: u64) -> TaskSpec {
    TaskSpec {
        kind,
        variant: Variant::Basic,
        seed,
    }
}

/// A pixel on an object in the head camera (what an operator clicks).
fn pixel_of(sim: &mut LockstepSim, id: u16) -> (f32, f32) {
    sim.render_head()
        .click_point(id)
        .expect("the target is visible")
}

#[test]
fn a_clicked_block_ends_in_the_bin_of_its_colour() {
    let cfg = config();
    let mut sim = LockstepSim::new(&cfg, &spec(TaskKind::BlockSorting, 3)).unwrap();
    sim.run_for(0.5);
    let target = task::choose_target(&sim.scene, 3);
    let (x, y) = pixel_of(&mut sim, target);
    assert_eq!(sim.click(x, y).unwrap(), target);
    assert!(sim.run_until_idle(40.0), "the expert did not finish");
    let events = sim.take_events();
    let outcome = task::judge(TaskKind::BlockSorting, &sim.scene, target, &events);
    assert_eq!(outcome, Outcome::Success, "{events:?}");
}

/// Runs one trial: scene from `seed`, the target chosen from it, clicked at its centre.
fn trial(cfg: &RobotConfig, kind: TaskKind, variant: Variant, seed: u64) -> (Outcome, bool) {
    let mut sim = LockstepSim::new(
        cfg,
        &TaskSpec {
            kind,
            variant,
            seed,
        },
    )
    .unwrap();
    sim.run_for(0.3);
    let target = task::choose_target(&sim.scene, seed);
    let (x, y) = pixel_of(&mut sim, target);
    let clicked = sim.click(x, y);
    assert_eq!(
        clicked,
        Ok(target),
        "seed {seed}: the click did not hit the target"
    );
    assert!(
        sim.run_until_idle(60.0),
        "seed {seed}: the expert did not finish"
    );
    let events = sim.take_events();
    let handover = events
        .iter()
        .any(|e| matches!(e, vca_sim_scene::SceneEvent::HandedOver { .. }));
    let outcome = task::judge(kind, &sim.scene, target, &events);
    if outcome != Outcome::Success {
        eprintln!("seed {seed}: {outcome:?} {events:?}");
    }
    (outcome, handover)
}

/// Trials per run: `VCA_SIM_TRIALS` (the slow tier sets 20), else 5 (the debug build is slow).
fn trials() -> u64 {
    std::env::var("VCA_SIM_TRIALS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(5)
}

#[test]
fn the_expert_sorts_seeded_scenes_with_handovers() {
    let cfg = config();
    let n = trials();
    let mut handovers = 0;
    for seed in 0..n {
        let (outcome, handover) = trial(&cfg, TaskKind::BlockSorting, Variant::Basic, seed);
        assert_eq!(outcome, Outcome::Success, "seed {seed}");
        handovers += usize::from(handover);
    }
    // About half the targets sit on the other side from their bin (seeds 0..5 have 2).
    assert!(handovers >= 2, "only {handovers} handovers in {n} trials");
}

#[test]
fn the_expert_places_rings_in_every_variant() {
    let cfg = config();
    for (i, &v) in Variant::for_task(TaskKind::RingPlacement)
        .iter()
        .enumerate()
    {
        let (outcome, _) = trial(&cfg, TaskKind::RingPlacement, v, 100 + i as u64);
        assert_eq!(outcome, Outcome::Success, "{v:?}");
    }
}

#[test]
fn the_expert_sorts_blocks_in_every_variant() {
    let cfg = config();
    for (i, &v) in Variant::for_task(TaskKind::BlockSorting).iter().enumerate() {
        let (outcome, _) = trial(&cfg, TaskKind::BlockSorting, v, 200 + i as u64);
        assert_eq!(outcome, Outcome::Success, "{v:?}");
    }
}

fn at_home(sim: &LockstepSim) -> f64 {
    let m = sim.measured();
    let home: Vec<f64> = sim.scene.arms.iter().flat_map(|a| a.home.clone()).collect();
    m.iter()
        .zip(&home)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max)
}

#[test]
fn a_reset_mid_reach_sends_the_arms_home_and_leaves_the_block() {
    let cfg = config();
    let mut sim = LockstepSim::new(&cfg, &spec(TaskKind::BlockSorting, 7)).unwrap();
    sim.run_for(0.3);
    let target = task::choose_target(&sim.scene, 7);
    let before = sim
        .scene
        .objects
        .iter()
        .find(|o| o.id == target)
        .unwrap()
        .pose;
    sim.prompt_instance(target).unwrap();
    sim.run_for(1.5);
    assert!(at_home(&sim) > 0.1, "the arm has not left home after 1.5 s");
    sim.reset();
    assert!(sim.run_until_idle(30.0));
    assert!(at_home(&sim) < 0.01, "not home: {}", at_home(&sim));
    let o = sim.scene.objects.iter().find(|o| o.id == target).unwrap();
    assert_eq!(o.place, Place::Table);
    assert!((o.pose.translation.vector - before.translation.vector).norm() < 1e-9);
    let events = sim.take_events();
    assert!(events.is_empty(), "{events:?}");
}

#[test]
fn a_second_prompt_sorts_the_next_block() {
    let cfg = config();
    let mut sim = LockstepSim::new(&cfg, &spec(TaskKind::BlockSorting, 11)).unwrap();
    sim.run_for(0.3);
    let ids: Vec<u16> = sim.scene.objects.iter().map(|o| o.id).collect();
    for &target in &ids[..2] {
        let (x, y) = pixel_of(&mut sim, target);
        assert_eq!(sim.click(x, y), Ok(target));
        assert!(sim.run_until_idle(60.0));
        assert!(task::at_goal(TaskKind::BlockSorting, &sim.scene, target));
    }
    // Nothing else moved.
    for o in &sim.scene.objects[2..] {
        assert_eq!(o.place, Place::Table);
    }
}

#[test]
fn the_expert_waits_before_a_prompt() {
    let cfg = config();
    let mut sim = LockstepSim::new(&cfg, &spec(TaskKind::BlockSorting, 1)).unwrap();
    sim.run_for(3.0);
    assert!(sim.expert.is_idle());
    assert!(!sim.moved_since_prompt());
    assert!(at_home(&sim) < 1e-5, "{}", at_home(&sim));
}

/// Seed 1's block 1 needs a handover from the right arm to the left one. The expert used to
/// take the first IK solution it found for the taker and for the placing pose: the left wrist
/// turned by 4.3 rad to meet the block and 5.1 rad over the bin (past its joint limit the
/// short way round), a plan of 50.6 s simulated (the same handover the other way takes 24 s),
/// and across the real processes the pick never finished within the demo's time. Now the
/// nearest solution of every accepted pose (both finger directions, the placing yaw in eighths
/// of a turn) is taken: the block is sorted within 40 s, and rt-core's checks never held the
/// arms.
#[test]
fn seed_1_block_1_is_handed_over_without_swinging_a_wrist_round() {
    let cfg = config();
    let mut sim = LockstepSim::new(&cfg, &spec(TaskKind::BlockSorting, 1)).unwrap();
    sim.run_for(0.3);
    let (x, y) = pixel_of(&mut sim, 1);
    assert_eq!(sim.click(x, y).unwrap(), 1);
    let t0 = sim.time_s();
    assert!(sim.run_until_idle(90.0), "the expert did not finish");
    let took = sim.time_s() - t0;
    let events = sim.take_events();
    assert!(
        events
            .iter()
            .any(|e| matches!(e, vca_sim_scene::SceneEvent::HandedOver { object: 1, .. })),
        "{events:?}"
    );
    let outcome = task::judge(TaskKind::BlockSorting, &sim.scene, 1, &events);
    assert_eq!(outcome, Outcome::Success, "{events:?}");
    assert!(took < 40.0, "the pick and place took {took:.1} s simulated");
    let s = sim.safety();
    assert_eq!(s.arm_distance_holds, 0, "{s:?}");
    assert_eq!(s.workspace_holds, 0, "{s:?}");
    assert!(s.handover_ticks > 0, "the handover minimum applied: {s:?}");
}

/// A prompt clicked while the arms are homing after a reset mid-reach (the reset's plan still
/// running, the arms moving) is planned from where the homing plan has the arms, and picks the
/// block: seeds 0..3, the reset after 1.5 or 2.5 s of reaching, the click 0.3 or 1 s into the
/// homing.
#[test]
fn a_prompt_while_the_arms_are_homing_picks_the_block() {
    let cfg = config();
    let mut tried = 0;
    for seed in 0..3 {
        for (reach_s, homing_s) in [(1.5, 0.3), (2.5, 1.0)] {
            let mut sim = LockstepSim::new(&cfg, &spec(TaskKind::BlockSorting, seed)).unwrap();
            sim.run_for(0.3);
            let target = task::choose_target(&sim.scene, seed);
            sim.prompt_instance(target).unwrap();
            sim.run_for(reach_s);
            sim.reset();
            sim.run_for(homing_s);
            assert!(!sim.expert.is_idle(), "seed {seed}: still homing");
            let before = sim.take_events();
            assert!(
                before.is_empty(),
                "seed {seed}: mid-reach, not grasped: {before:?}"
            );
            let (x, y) = pixel_of(&mut sim, target);
            assert_eq!(sim.click(x, y), Ok(target), "seed {seed}");
            assert!(
                sim.run_until_idle(90.0),
                "seed {seed}: the expert did not finish"
            );
            let events = sim.take_events();
            let outcome = task::judge(TaskKind::BlockSorting, &sim.scene, target, &events);
            assert_eq!(
                outcome,
                Outcome::Success,
                "seed {seed}, reset after {reach_s} s, click {homing_s} s into homing: {events:?}"
            );
            tried += 1;
        }
    }
    assert_eq!(tried, 6);
}
