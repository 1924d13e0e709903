//! Expert demonstrations in the lock-step simulation, recorded as MCAP episodes through the
//! real recorder ([`vca_recorder::Recorder`], fed the same envelope-tagged CDR samples it gets
//! from zenoh in `vca-record`), so `vca-train --episodes DIR` reads them as it reads a
//! teleoperated session.
//!
//! Per episode: a random scene (seed; or one fixed scene for every episode), a StartEpisode
//! command, an idle segment (the arms wait at home; 0.5..2 s, see [`idle_ticks`]), a click on a random object through the operator's Prompt,
//! the scripted expert's pick and place until it is idle again, then StopEpisode with the
//! judged outcome; in a reset episode ([`CollectConfig::reset_fraction`]) the operator resets the
//! class mid-reach, the expert returns home and waits there with the empty mask. Per policy tick: `Proprio` (rt-core's 29 features, `t_obs` = the tick),
//! `Action` (the commanded position of that tick and its handover flag, source `scripted`; with
//! [`CollectConfig::perturb`], the expert's plan for the tick while the arms execute it with a
//! smooth offset, see [`crate::perturb`]); every
//! [`CollectConfig::frame_every`] ticks each camera's rgb8 `Image` and the head camera's
//! ground-truth `Masks` (class 0 = the clicked instance, absent before the click). Stamps are
//! simulated time from a fixed epoch, episodes 1000 s apart, so file names sort in episode
//! order.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use vca_protocol::msg::{
    Action, ActionSource, CommandKind, EpisodeOutcome, FailureCategory, Header, OperatorCommand,
    Proprio, Time,
};
use vca_protocol::{AnyMessage, DecodeLimits, version};
use vca_recorder::{Event, RecordError, Recorder, RecorderConfig, WriterOptions};
use vca_robot::config::RobotConfig;

use crate::eval::harness::{
    Condition, HOME_TOLERANCE_RAD, Probe, click_prompt, reset_delay_s, reset_prompt,
};
use crate::lockstep::LockstepError;
use crate::lockstep::LockstepSim;
use crate::perturb::{PerturbConfig, Perturbation};
use crate::service::Renderer;
use crate::task::{self, Outcome, TaskSpec};

/// The stamp of episode 0's start: 2026-01-01T00:00:00Z, ns since the epoch.
pub const EPOCH_NS: u64 = 1_767_225_600_000_000_000;
/// Spacing of the episodes' start stamps, ns.
pub const EPISODE_SPACING_NS: u64 = 1_000_000_000_000;

/// What to record.
#[derive(Debug, Clone, PartialEq)]
pub struct CollectConfig {
    /// The task and variant of every episode.
    pub condition: Condition,
    /// Episodes.
    pub episodes: usize,
    /// Seed of episode 0 (episode `i` has `seed + i`).
    pub seed: u64,
    /// Camera resolution (width, height), pixels: the training config's cameras must match.
    pub resolution: (u32, u32),
    /// Policy ticks between camera frames (1: every tick).
    pub frame_every: u64,
    /// Simulated seconds after which an unfinished episode is stopped, s.
    pub time_limit_s: f64,
    /// Where the `*.mcap` episodes go (created if missing).
    pub dir: PathBuf,
    /// `Some(s)`: every episode shows scene `s` with its target (a memorisation set), the idle
    /// segments spread evenly over 0.5..2 s across the episodes ([`idle_ticks`]); `None`: episode
    /// `i` shows scene `seed + i` with an idle segment drawn from that seed.
    pub fixed_scene: Option<u64>,
    /// Offsets the executed commands get while the recorded actions stay the expert's plan
    /// (DART); the default pushes nothing and records the commanded positions.
    pub perturb: PerturbConfig,
    /// Fraction of the episodes in which the operator resets the class mid-reach
    /// ([`reset_tick`]): the expert returns home and waits there with the empty mask
    /// ([`RESET_WAIT_TICKS`]), which the policy learns as the paper's reset behaviour.
    pub reset_fraction: f64,
}

/// Policy ticks a reset episode records at home after the expert is back (1 s at 50 Hz): the
/// mask is empty and the arms wait.
pub const RESET_WAIT_TICKS: u64 = 50;

/// The policy tick of episode `index`'s reset, counted from the click, when it is a reset
/// episode (drawn from `cfg.seed + index` with probability [`CollectConfig::reset_fraction`];
/// the delay is [`reset_delay_s`] of the scene's seed, as a reset trial's).
pub fn reset_tick(cfg: &CollectConfig, index: usize) -> Option<u64> {
    let draw = cfg.seed.wrapping_add(index as u64);
    let u: f64 = ChaCha8Rng::seed_from_u64(draw ^ 0x5e7c_1a55_0fe5_e7a1).random();
    let scene = cfg.fixed_scene.unwrap_or(draw);
    (u < cfg.reset_fraction).then(|| (reset_delay_s(scene) * 50.0).round() as u64)
}

/// The shortest and longest idle segments before the click, policy ticks (0.5 s and 2 s at
/// 50 Hz).
pub const IDLE_TICKS: std::ops::RangeInclusive<u64> = 25..=100;

/// The idle segment of episode `index` of `episodes`: drawn from the scene's `seed` for random
/// scenes, spread evenly over [`IDLE_TICKS`] for a fixed scene.
pub fn idle_ticks(cfg: &CollectConfig, index: usize) -> u64 {
    let (lo, hi) = (*IDLE_TICKS.start(), *IDLE_TICKS.end());
    match cfg.fixed_scene {
        Some(_) => {
            let n = cfg.episodes.max(2) as u64 - 1;
            lo + ((hi - lo) * index as u64 + n / 2) / n
        }
        None => {
            let seed = cfg.seed.wrapping_add(index as u64);
            ChaCha8Rng::seed_from_u64(seed ^ 0x1d1e_5e9e_47a1_0c3b).random_range(lo..hi)
        }
    }
}

/// One recorded episode.
#[derive(Debug, Clone, PartialEq)]
pub struct Recorded {
    /// The finished `.mcap` file.
    pub file: PathBuf,
    /// The scene's seed.
    pub seed: u64,
    /// The clicked object.
    pub target: u16,
    /// How the expert did.
    pub outcome: Outcome,
    /// Policy ticks (timesteps) recorded.
    pub ticks: u64,
    /// Policy ticks before the click.
    pub idle_ticks: u64,
    /// Policy ticks from the click to the reset, in a reset episode.
    pub reset_after_ticks: Option<u64>,
}

/// Why recording failed.
#[derive(Debug, thiserror::Error)]
pub enum CollectError {
    /// The scene could not be built.
    #[error(transparent)]
    Scene(#[from] LockstepError),
    /// The recorder failed (I/O).
    #[error(transparent)]
    Record(#[from] RecordError),
    /// The episode folder could not be created.
    #[error("{0}: {1}")]
    Io(PathBuf, std::io::Error),
    /// A message failed to encode.
    #[error("encoding a {0}: {1}")]
    Encode(&'static str, String),
    /// The chosen object is not visible in the head camera.
    #[error("seed {0}: the target is not visible in the head camera")]
    NotVisible(u64),
    /// The recorder did not do what an episode needs (start, stop).
    #[error("recorder: {0}")]
    Recorder(String),
}

/// The recorder and its clock.
struct Feed<'a> {
    rec: Recorder,
    keys: &'a vca_protocol::Keys,
}

impl Feed<'_> {
    fn send(&mut self, msg: AnyMessage, recv_ns: u64) -> Result<Event, CollectError> {
        let key = match &msg {
            AnyMessage::Image(m) => self
                .keys
                .camera(&m.header.frame_id)
                .map_err(|e| CollectError::Encode("camera key", e.to_string()))?,
            AnyMessage::Proprio(_) => self.keys.proprio(),
            AnyMessage::Action(_) => self.keys.action(),
            AnyMessage::Prompt(_) => self.keys.prompt(),
            AnyMessage::Masks(_) => self.keys.masks(),
            AnyMessage::OperatorCommand(_) => self.keys.command(),
            other => self.keys.everything().replace("**", other.type_name()),
        };
        let payload = msg
            .encode()
            .map_err(|e| CollectError::Encode(msg.type_name(), e.to_string()))?;
        let tag = version::tag(msg.type_name());
        Ok(self.rec.handle(&key, Some(&tag), &payload, recv_ns)?)
    }
}

fn command(kind: CommandKind, task: &str, outcome: Outcome, stamp: Time) -> OperatorCommand {
    let stop = kind == CommandKind::StopEpisode;
    OperatorCommand {
        header: Header::new(stamp, "sim-collect"),
        seq: 0,
        operator_id: "scripted-expert".into(),
        command: kind,
        class_id: 0,
        task_name: task.into(),
        outcome: match (stop, outcome) {
            (false, _) => EpisodeOutcome::None,
            (true, Outcome::Success) => EpisodeOutcome::Success,
            (true, _) => EpisodeOutcome::Failure,
        },
        failure_category: match (stop, outcome) {
            (false, _) | (true, Outcome::Success) => FailureCategory::None,
            (true, Outcome::BadGrasp) => FailureCategory::PoorGrasp,
            (true, Outcome::HandoverFailure) => FailureCategory::Handover,
            (true, Outcome::WrongTarget) => FailureCategory::WrongTarget,
            (true, Outcome::Misplacement) => FailureCategory::Placement,
            (true, Outcome::NotHome | Outcome::Taken) => FailureCategory::Other,
        },
        note: if stop {
            String::new()
        } else {
            "simulation; scripted expert; masks: simulator ground truth".into()
        },
    }
}

/// Records episode `index` (scene `cfg.seed + index`, or the fixed scene).
pub fn record_episode(
    config: &RobotConfig,
    cfg: &CollectConfig,
    index: usize,
) -> Result<Recorded, CollectError> {
    let seed = cfg
        .fixed_scene
        .unwrap_or_else(|| cfg.seed.wrapping_add(index as u64));
    let spec = TaskSpec {
        kind: cfg.condition.kind,
        variant: cfg.condition.variant,
        seed,
    };
    let mut sim = LockstepSim::new(config, &spec)?;
    let mut renderer = Renderer::new(&sim.scene, Some(cfg.resolution));
    let perturbed = cfg.perturb.is_active();
    if perturbed {
        // Every demonstration its own offsets, also of one fixed scene.
        let p = Perturbation::new(
            &cfg.perturb,
            &sim.scene,
            cfg.seed.wrapping_add(index as u64),
        );
        sim.set_perturbation(Some(p));
    }
    let idle_ticks = idle_ticks(cfg, index);
    let reset_after = reset_tick(cfg, index);
    let reset_at = reset_after.map(|d| idle_ticks + d);
    let keys = &config.keys;
    let mut feed = Feed {
        rec: Recorder::new(RecorderConfig {
            dir: cfg.dir.clone(),
            robot: keys.robot().to_owned(),
            config_sha256: String::new(),
            writer: WriterOptions::default(),
            limits: DecodeLimits::DEFAULT,
        }),
        keys,
    };
    let t0 = EPOCH_NS + index as u64 * EPISODE_SPACING_NS;
    let stamp_of = |sim: &LockstepSim| t0 + 1_000_000 + (sim.time_s() * 1e9).round() as u64;
    let task_name = match reset_after {
        Some(_) => Condition {
            probe: Probe::Reset,
            ..cfg.condition
        }
        .name(),
        None => cfg.condition.name(),
    };
    let start = command(
        CommandKind::StartEpisode,
        &task_name,
        Outcome::Success,
        Time::from_nanos(t0 as i64),
    );
    if !matches!(feed.send(start.into(), t0)?, Event::Started(_)) {
        return Err(CollectError::Recorder("the episode did not start".into()));
    }
    let mut classes: BTreeMap<u8, u16> = BTreeMap::new();
    let mut target = 0;
    let max_ticks = idle_ticks + (cfg.time_limit_s * 50.0) as u64;
    let mut tick = 0;
    let mut prompted = false;
    // The settled tail recorded after the expert finishes: a reset episode records its wait at
    // home after the return.
    let settled_tail = if reset_at.is_some() {
        RESET_WAIT_TICKS
    } else {
        0
    };
    let mut waited = 0;
    loop {
        let now = stamp_of(&sim);
        let stamp = Time::from_nanos(now as i64);
        if tick % cfg.frame_every.max(1) == 0 {
            for c in 0..sim.scene.cameras.len() {
                let img = renderer.image(&mut sim.scene, c, stamp);
                feed.send(img.into(), now)?;
            }
            let masks = renderer.masks(&sim.scene, &classes, stamp);
            feed.send(masks.into(), now)?;
        }
        if tick == idle_ticks {
            target = task::choose_target(&sim.scene, seed);
            // The click is on the operator's full-size head image.
            let (x, y) = sim
                .render_head()
                .click_point(target)
                .ok_or(CollectError::NotVisible(seed))?;
            let prompt = click_prompt(x, y, stamp, 1);
            feed.send(prompt.clone().into(), now)?;
            let selected = sim
                .prompt(&prompt)
                .map_err(|e| CollectError::Recorder(e.to_string()))?;
            classes.insert(0, selected.unwrap_or(target));
            prompted = true;
        }
        if Some(tick) == reset_at {
            let prompt = reset_prompt(stamp, 2);
            feed.send(prompt.clone().into(), now)?;
            sim.prompt(&prompt)
                .map_err(|e| CollectError::Recorder(e.to_string()))?;
            classes.remove(&0);
        }
        let measured = sim.measured();
        let proprio = Proprio {
            header: Header::new(stamp, "robot"),
            t_obs: sim.policy_tick(),
            num_arms: sim.scene.arms.len() as u8,
            state: sim.proprio(),
            joint_positions: measured,
            joint_velocities: vec![],
        };
        feed.send(proprio.into(), now)?;
        let action = Action {
            header: Header::new(Time::from_nanos(now as i64 + 1000), "robot"),
            t_obs: sim.policy_tick(),
            action_space: vca_protocol::msg::ActionSpace::JointPositions,
            source: ActionSource::Scripted,
            values: if perturbed {
                sim.planned()
            } else {
                sim.commanded()
            }
            .iter()
            .map(|&v| v as f32)
            .collect(),
            handover: sim.handover(),
        };
        feed.send(action.into(), now + 1000)?;
        tick += 1;
        let done = prompted && sim.expert.is_idle() && reset_at.is_none_or(|r| tick > r);
        if tick >= max_ticks || (done && tick >= idle_ticks + 25) {
            if done && waited < settled_tail {
                waited += 1;
                sim.policy_step();
                continue;
            }
            if done {
                for _ in 0..15 {
                    sim.policy_step();
                }
            }
            break;
        }
        sim.policy_step();
    }
    let events = sim.take_events();
    let outcome = match reset_at {
        Some(_) => task::judge_reset(&events, sim.at_home(HOME_TOLERANCE_RAD)),
        None => task::judge(cfg.condition.kind, &sim.scene, target, &events),
    };
    let end = stamp_of(&sim) + 20_000_000;
    let stop = command(
        CommandKind::StopEpisode,
        &task_name,
        outcome,
        Time::from_nanos(end as i64),
    );
    let Event::Stopped(file) = feed.send(stop.into(), end)? else {
        return Err(CollectError::Recorder("the episode did not stop".into()));
    };
    Ok(Recorded {
        file,
        seed,
        target,
        outcome,
        ticks: tick,
        idle_ticks,
        reset_after_ticks: reset_after,
    })
}

/// Records `cfg.episodes` episodes into `cfg.dir`; `progress` is called after each.
pub fn collect(
    config: &RobotConfig,
    cfg: &CollectConfig,
    progress: &mut dyn FnMut(&Recorded),
) -> Result<Vec<Recorded>, CollectError> {
    std::fs::create_dir_all(&cfg.dir).map_err(|e| CollectError::Io(cfg.dir.clone(), e))?;
    let mut out = Vec::with_capacity(cfg.episodes);
    for i in 0..cfg.episodes {
        let r = record_episode(config, cfg, i)?;
        progress(&r);
        out.push(r);
    }
    Ok(out)
}

/// Whether `dir` already holds `*.mcap` files (the pipeline refuses to mix runs).
pub fn has_episodes(dir: &Path) -> bool {
    std::fs::read_dir(dir).is_ok_and(|d| {
        d.filter_map(Result::ok)
            .any(|e| e.path().extension().is_some_and(|x| x == "mcap"))
    })
}
