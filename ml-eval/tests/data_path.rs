//! The data path from a recorded demonstration to the network, checked before any tuning:
//!
//! - **Open-loop replay**: the actions of a recorded expert episode, read back through the
//!   trainer's dataset ([`EpisodeDataset`], the first action of each sample's chunk), replayed
//!   open-loop as chunks in the lock-step simulation on the same seed with the same click,
//!   reproduce the expert's outcome: success, the same object grasped first, the same final
//!   places of every object. This proves the recording, the dataset's tick alignment and the
//!   action semantics (absolute joint positions of the tick, through rt-core's executor).
//! - **Train = eval observation**: at ticks with a recorded frame, the network inputs a
//!   training batch builds from the dataset (images, mask, proprio, normalised with the
//!   trainer's statistics) equal, value for value, what the eval's [`PolicySource`] path feeds
//!   the network at that tick of the same scene.

use std::path::Path;
use std::sync::{Arc, Mutex};

use vca_ml_eval::configs::SimModel;
use vca_ml_eval::source::{policy_observation, policy_views};
use vca_ml_worker::policy::vca::{Observation as PolicyObservation, VcaConfig};
use vca_ml_worker::train::{Dataset, EpisodeDataset, EpisodeOptions, TrainConfig, Trainer};
use vca_protocol::msg::Time;
use vca_robot::config::RobotConfig;
use vca_sim_scene::eval::collect::{self, CollectConfig, Recorded};
use vca_sim_scene::eval::harness::click_prompt;
use vca_sim_scene::eval::{ChunkSource, Condition, Observation, SourceError, View};
use vca_sim_scene::expert::{Expert, ExpertConfig};
use vca_sim_scene::lockstep::LockstepSim;
use vca_sim_scene::scene::Place;
use vca_sim_scene::{SceneEvent, TaskKind, TaskSpec, Variant, task};

fn robot() -> RobotConfig {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/sim.toml");
    RobotConfig::load(&path).unwrap()
}

const CONDITION: Condition = Condition::task(TaskKind::BlockSorting, Variant::Basic);

/// Records episode 0 of `seed` with a frame every tick at `resolution`.
fn record(robot: &RobotConfig, dir: &Path, seed: u64, resolution: (u32, u32)) -> Recorded {
    let cfg = CollectConfig {
        condition: CONDITION,
        episodes: 1,
        seed,
        resolution,
        frame_every: 1,
        time_limit_s: 60.0,
        dir: dir.to_owned(),
        fixed_scene: None,
        perturb: Default::default(),
        reset_fraction: 0.0,
    };
    collect::record_episode(robot, &cfg, 0).unwrap()
}

fn model(resolution: (u32, u32)) -> VcaConfig {
    SimModel {
        resolution,
        ..SimModel::default()
    }
    .config(true)
    .unwrap()
}

/// Policy ticks of the samples, from their proprio stamps (tick 0 = the first sample).
fn sample_ticks(data: &EpisodeDataset, robot: &RobotConfig) -> Vec<u64> {
    let period_ns = 1e9 / f64::from(robot.rates.policy_hz);
    let first = data.recorded().t_obs_ns(0).unwrap();
    (0..data.len())
        .map(|i| {
            let t = data.recorded().t_obs_ns(i).unwrap();
            ((t - first) as f64 / period_ns).round() as u64
        })
        .collect()
}

/// The recorded episode's actions, open-loop: at tick `t` the chunk `a[t..t+K]` of the
/// dataset's per-tick actions (the last one repeated past the end).
#[derive(Debug)]
struct Replay {
    actions: Vec<Vec<f32>>,
    chunk_len: usize,
}

impl ChunkSource for Replay {
    fn model_id(&self) -> String {
        "replay".into()
    }
    fn takes_target(&self) -> bool {
        true
    }
    fn views(&self) -> Vec<View> {
        Vec::new()
    }
    fn chunk_len(&self) -> usize {
        self.chunk_len
    }
    fn on_prompt(&mut self, _: &Observation<'_>, _: u16) -> Result<(), SourceError> {
        Ok(())
    }
    fn on_reset(&mut self, _: &Observation<'_>) {}
    fn update(&mut self, _: &Observation<'_>) {}
    fn chunk(&mut self, obs: &Observation<'_>) -> Result<Vec<f32>, SourceError> {
        let last = self.actions.len() - 1;
        Ok((0..self.chunk_len)
            .flat_map(|k| {
                self.actions[(obs.tick as usize + k).min(last)]
                    .iter()
                    .copied()
            })
            .collect())
    }
    fn is_idle(&self) -> Option<bool> {
        None
    }
}

/// What an episode ended with.
#[derive(Debug, PartialEq)]
struct Ending {
    outcome: task::Outcome,
    first_grasped: Option<u16>,
    handovers: usize,
    places: Vec<(u16, Place)>,
}

/// Runs `ticks` policy ticks of `seed`'s scene with `source` (None: the scripted expert),
/// clicking the seed's target at `click_tick` as the collection does, and judges the scene.
fn run(
    robot: &RobotConfig,
    seed: u64,
    click_tick: u64,
    ticks: u64,
    source: Option<Box<dyn ChunkSource>>,
    chunk_every: u64,
) -> (Ending, LockstepSim) {
    let spec = TaskSpec {
        kind: CONDITION.kind,
        variant: CONDITION.variant,
        seed,
    };
    let mut sim = LockstepSim::new(robot, &spec).unwrap();
    if let Some(s) = source {
        sim.set_source(s).unwrap();
        sim.chunk_every = chunk_every;
    }
    let mut target = 0;
    for tick in 0..ticks {
        if tick == click_tick {
            target = task::choose_target(&sim.scene, seed);
            let (x, y) = sim.render_head().click_point(target).unwrap();
            let stamp = Time::from_nanos((sim.time_s() * 1e9) as i64);
            assert_eq!(
                sim.prompt(&click_prompt(x, y, stamp, 1)).unwrap(),
                Some(target)
            );
        }
        sim.policy_step();
    }
    let events = sim.take_events();
    let ending = Ending {
        outcome: task::judge(CONDITION.kind, &sim.scene, target, &events),
        first_grasped: SceneEvent::first_grasped(&events),
        handovers: SceneEvent::handovers(&events),
        places: sim.scene.objects.iter().map(|o| (o.id, o.place)).collect(),
    };
    (ending, sim)
}

#[test]
fn recorded_actions_replayed_open_loop_reproduce_the_experts_outcome() {
    let robot = robot();
    let dir = tempfile::tempdir().unwrap();
    // Scenes until one is sorted with one arm and one with a handover.
    let (mut one_arm, mut handover) = (false, false);
    for seed in 0..12 {
        if one_arm && handover {
            break;
        }
        let rec = record(&robot, dir.path(), seed, (32, 24));
        assert_eq!(rec.outcome, task::Outcome::Success, "seed {seed}");
        let ep_dir = tempfile::tempdir().unwrap();
        std::fs::rename(&rec.file, ep_dir.path().join("episode.mcap")).unwrap();
        let config = model((32, 24));
        let data =
            EpisodeDataset::open(ep_dir.path(), &config, &EpisodeOptions::default()).unwrap();
        // Every recorded tick is a sample, in tick order, and the idle ones are those before
        // the click.
        let ticks = sample_ticks(&data, &robot);
        assert_eq!(ticks, (0..rec.ticks).collect::<Vec<_>>(), "seed {seed}");
        let idle = (0..data.len())
            .filter(|&i| data.meta(i).unwrap().idle)
            .count() as u64;
        assert_eq!(idle, rec.idle_ticks, "seed {seed}: idle samples");
        let dim = config.action_dim as usize;
        let actions: Vec<Vec<f32>> = (0..data.len())
            .map(|i| data.get(i).unwrap().actions[..dim].to_vec())
            .collect();

        let (expert, _) = run(&robot, seed, rec.idle_ticks, rec.ticks + 15, None, 5);
        let replay = Replay {
            actions,
            chunk_len: config.chunk_size as usize,
        };
        let (replayed, sim) = run(
            &robot,
            seed,
            rec.idle_ticks,
            rec.ticks + 15,
            Some(Box::new(replay)),
            1,
        );
        assert_eq!(expert.outcome, task::Outcome::Success, "seed {seed}");
        assert_eq!(replayed, expert, "seed {seed}: replay against the expert");
        assert_eq!(sim.rejected_chunks(), 0);
        one_arm |= expert.handovers == 0;
        handover |= expert.handovers > 0;
    }
    assert!(
        one_arm && handover,
        "seeds 0..12: a one-arm sort and a handover"
    );
}

/// The scripted expert as the chunk source, with the eval's views rendered for every chunk:
/// at the listed ticks it keeps what the eval's policy path builds from the observation.
#[derive(Debug)]
struct Probe {
    expert: Expert,
    config: VcaConfig,
    at: Vec<u64>,
    seen: Seen,
}

type Seen = Arc<Mutex<Vec<(u64, PolicyObservation)>>>;

impl ChunkSource for Probe {
    fn model_id(&self) -> String {
        self.expert.model_id()
    }
    fn takes_target(&self) -> bool {
        true
    }
    fn views(&self) -> Vec<View> {
        policy_views(&self.config)
    }
    fn chunk_len(&self) -> usize {
        ChunkSource::chunk_len(&self.expert)
    }
    fn on_prompt(&mut self, obs: &Observation<'_>, target: u16) -> Result<(), SourceError> {
        ChunkSource::on_prompt(&mut self.expert, obs, target)
    }
    fn on_reset(&mut self, obs: &Observation<'_>) {
        ChunkSource::on_reset(&mut self.expert, obs);
    }
    fn update(&mut self, obs: &Observation<'_>) {
        ChunkSource::update(&mut self.expert, obs);
    }
    fn chunk(&mut self, obs: &Observation<'_>) -> Result<Vec<f32>, SourceError> {
        let mut seen = self.seen.lock().unwrap();
        if self.at.contains(&obs.tick) && !seen.iter().any(|(t, _)| *t == obs.tick) {
            seen.push((obs.tick, policy_observation(&self.config, obs)?));
        }
        ChunkSource::chunk(&mut self.expert, obs)
    }
    fn is_idle(&self) -> Option<bool> {
        ChunkSource::is_idle(&self.expert)
    }
    fn handover(&self, t_obs: u64) -> bool {
        ChunkSource::handover(&self.expert, t_obs)
    }
}

#[test]
fn the_trainers_inputs_equal_the_evals_at_every_probed_tick() {
    let robot = robot();
    let dir = tempfile::tempdir().unwrap();
    let seed = 3;
    let rec = record(&robot, dir.path(), seed, (64, 48));
    let config = model((64, 48));
    let data = EpisodeDataset::open(dir.path(), &config, &EpisodeOptions::default()).unwrap();
    assert_eq!(
        sample_ticks(&data, &robot),
        (0..rec.ticks).collect::<Vec<_>>()
    );
    let trainer = Trainer::new(
        config.clone(),
        TrainConfig {
            steps: 0,
            val_fraction: 0.0,
            ..TrainConfig::default()
        },
        &data,
    )
    .unwrap();

    // Ticks on the expert's chunk cadence (every 5): idle, just after the click, mid-reach,
    // late in the episode.
    let click = rec.idle_ticks;
    let after = |d: u64| (click + d).div_ceil(5) * 5;
    let at = vec![
        10,
        after(1),
        after(60),
        after(300).min(rec.ticks - 5) / 5 * 5,
    ];
    let spec = TaskSpec {
        kind: CONDITION.kind,
        variant: CONDITION.variant,
        seed,
    };
    let mut sim = LockstepSim::new(&robot, &spec).unwrap();
    let seen = Seen::default();
    let probe = Probe {
        expert: Expert::new(ExpertConfig::default(), spec.kind, &sim.scene),
        config: config.clone(),
        at: at.clone(),
        seen: seen.clone(),
    };
    sim.set_source(Box::new(probe)).unwrap();
    for tick in 0..rec.ticks {
        if tick == click {
            let target = task::choose_target(&sim.scene, seed);
            let (x, y) = sim.render_head().click_point(target).unwrap();
            let stamp = Time::from_nanos((sim.time_s() * 1e9) as i64);
            sim.prompt(&click_prompt(x, y, stamp, 1)).unwrap();
        }
        sim.policy_step();
    }
    drop(sim);
    let seen = std::mem::take(&mut *seen.lock().unwrap());
    assert_eq!(
        seen.iter().map(|(t, _)| *t).collect::<Vec<_>>(),
        at,
        "probed ticks"
    );

    // The trainer's inputs for the samples of those ticks (sample i is tick i), then the
    // trained policy's for the eval's observations: equal, value for value.
    let train_inputs: Vec<_> = at
        .iter()
        .map(|&t| trainer.inputs(&data, &[t as usize]).unwrap())
        .collect();
    let policy = trainer.into_policy().unwrap();
    for ((tick, obs), train) in seen.iter().zip(&train_inputs) {
        let sample = data.get(*tick as usize).unwrap();
        for (cam, img) in config.cameras.iter().zip(&sample.images) {
            assert!(
                obs.images[&cam.name].data == img.data,
                "tick {tick}: camera {} differs between the recording and the eval",
                cam.name
            );
        }
        for (cam, m) in config.masked_cameras().zip(&sample.masks) {
            let eval = &obs.masks[&cam.name].data;
            assert!(
                *eval == m.data,
                "tick {tick}: mask of {} differs ({} vs {} pixels set)",
                cam.name,
                eval.iter().filter(|&&v| v != 0).count(),
                m.data.iter().filter(|&&v| v != 0).count()
            );
        }
        assert_eq!(obs.proprio, sample.proprio, "tick {tick}: proprio");
        let eval = policy.inputs(obs).unwrap();
        for (v, (a, b)) in train.images.iter().zip(&eval.images).enumerate() {
            assert!(a.equal(b), "tick {tick}: normalised image of view {v}");
        }
        for (a, b) in train.masks.iter().zip(&eval.masks) {
            assert!(a.equal(b), "tick {tick}: mask tensor");
        }
        assert!(
            train.proprio.equal(&eval.proprio),
            "tick {tick}: normalised proprio"
        );
    }
    // The masked view shows the target after the click and nothing before it.
    let set = |t: usize| {
        seen[t].1.masks["head"]
            .data
            .iter()
            .filter(|&&v| v != 0)
            .count()
    };
    assert_eq!(set(0), 0);
    assert!(set(1) > 0 && set(2) > 0);
}
