//! Trials on the lock-step simulation: a random scene from the trial's seed, a target chosen
//! from it, clicked through a [`Prompt`] at a head-camera pixel on it (the operator's path:
//! the click is resolved through the head camera's ground-truth id buffer), the chunk source
//! run until it is idle (the expert) or the time limit (a learned policy, which cannot say it
//! is done), and the scene judged into the paper's categories. A reset probe
//! ([`Probe::Reset`]) resets the class mid-reach and judges the return home instead.

use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::mpsc;
use std::time::Instant;

use serde::Serialize;
use vca_protocol::msg::{Header, Prompt, PromptKind, PromptPoint, Time};
use vca_robot::config::RobotConfig;

use crate::command_stats::CommandSummary;
use crate::eval::report::ConditionReport;
use crate::eval::source::{ChunkSource, SourceError};
use crate::lockstep::LockstepError;
use crate::lockstep::LockstepSim;
use crate::scene::SceneEvent;
use crate::task::{self, Outcome, TaskKind, TaskSpec, Variant};

/// One evaluation condition: a task in one of its variants, and what the trial asks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
pub struct Condition {
    /// The task.
    #[serde(serialize_with = "ser_task")]
    pub kind: TaskKind,
    /// The visual-shift variant (basic: the training condition).
    #[serde(serialize_with = "ser_variant")]
    pub variant: Variant,
    /// The task itself, or the reset probe.
    pub probe: Probe,
}

/// What a trial asks of the policy.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Probe {
    /// Click the target; the policy does the task (the paper's trials).
    #[default]
    Task,
    /// Click the target, reset the class after [`reset_delay_s`] (mid-reach, before the
    /// expert's grasp), then judge after [`RESET_SETTLE_S`] whether the arms are back at their
    /// waiting pose with nothing taken ([`task::judge_reset`]; the paper's behavioural
    /// analysis). Named `<variant>+reset`.
    Reset,
}

/// Seconds from the click to the reset of a reset trial or episode: drawn per seed from
/// 0.5..2.5 s (the expert closes its gripper about 4.5 s after the click).
pub const RESET_DELAY_S: std::ops::Range<f64> = 0.5..2.5;

/// Simulated seconds from the reset to the judging of a reset trial (the expert is home
/// within about 3 s).
pub const RESET_SETTLE_S: f64 = 10.0;

/// Largest joint error from home that a reset trial accepts as "home", rad.
pub const HOME_TOLERANCE_RAD: f64 = 0.05;

/// The reset delay of the trial or episode with scene `seed`, s (see [`RESET_DELAY_S`]).
pub fn reset_delay_s(seed: u64) -> f64 {
    use rand::{Rng, SeedableRng};
    rand_chacha::ChaCha8Rng::seed_from_u64(seed ^ 0x7e5e_7de1_a75e_ed00).random_range(RESET_DELAY_S)
}

/// The reset prompt of class 0, as the console's reset button sends it.
pub fn reset_prompt(stamp: Time, seq: u64) -> Prompt {
    Prompt {
        header: Header::new(stamp, "head"),
        seq,
        class_id: 0,
        kind: PromptKind::Reset,
        points: Vec::new(),
        box_xyxy: [0.0; 4],
    }
}

fn ser_task<S: serde::Serializer>(k: &TaskKind, s: S) -> Result<S::Ok, S::Error> {
    s.serialize_str(k.name())
}

fn ser_variant<S: serde::Serializer>(v: &Variant, s: S) -> Result<S::Ok, S::Error> {
    s.serialize_str(v.name())
}

impl Condition {
    /// The task's trials in `variant`.
    pub const fn task(kind: TaskKind, variant: Variant) -> Self {
        Condition {
            kind,
            variant,
            probe: Probe::Task,
        }
    }

    /// `task/variant`, e.g. `block-sorting/black-block`; a reset probe `task/variant+reset`.
    pub fn name(&self) -> String {
        format!("{}/{}", self.kind.name(), self.column())
    }

    /// The variant's name, with `+reset` for the reset probe.
    pub fn column(&self) -> String {
        match self.probe {
            Probe::Task => self.variant.name().to_owned(),
            Probe::Reset => format!("{}+reset", self.variant.name()),
        }
    }

    /// The conditions of `kind` listed in `list`: comma-separated variant names, each
    /// optionally ending in `+reset` (the reset probe), or `all` (every variant of the task,
    /// basic first).
    pub fn parse_list(kind: TaskKind, list: &str) -> Result<Vec<Condition>, EvalError> {
        if list.trim() == "all" {
            return Ok(Variant::for_task(kind)
                .iter()
                .map(|&v| Condition::task(kind, v))
                .collect());
        }
        list.split(',')
            .map(|s| {
                let s = s.trim();
                let (name, probe) = match s.strip_suffix("+reset") {
                    Some(n) => (n, Probe::Reset),
                    None => (s, Probe::Task),
                };
                Variant::parse(name)
                    .filter(|v| Variant::for_task(kind).contains(v))
                    .map(|variant| Condition {
                        kind,
                        variant,
                        probe,
                    })
                    .ok_or_else(|| EvalError::UnknownCondition {
                        name: s.to_owned(),
                        task: kind.name(),
                        known: Variant::for_task(kind)
                            .iter()
                            .map(|v| v.name())
                            .collect::<Vec<_>>()
                            .join(", "),
                    })
            })
            .collect()
    }
}

/// How each trial runs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrialConfig {
    /// Simulated seconds of waiting before the click (the idle segment), s.
    pub idle_s: f64,
    /// Simulated seconds from the click after which the trial is judged as it stands, s.
    pub time_limit_s: f64,
    /// Policy ticks between chunks of a learned policy (the expert keeps its own cadence of 5).
    pub query_every: u64,
    /// Simulated seconds from each chunk's observation to its arrival at the executor (an
    /// inference latency, rounded to policy ticks; 0: at once).
    pub latency_s: f64,
}

impl Default for TrialConfig {
    /// 0.5 s idle, 60 s limit (the expert's longest sort with a handover takes about 20 s),
    /// a learned policy queried every 2 policy ticks.
    fn default() -> Self {
        TrialConfig {
            idle_s: 0.5,
            time_limit_s: 60.0,
            query_every: 2,
            latency_s: 0.0,
        }
    }
}

/// One trial's record.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TrialResult {
    /// The trial's seed (scene placement and target choice).
    pub seed: u64,
    /// The intended object's instance id.
    pub target: u16,
    /// The clicked head-camera pixel (x, y).
    pub click: (f32, f32),
    /// The category (see [`crate::task::judge`]; for a policy that takes no target,
    /// [`crate::task::judge_untargeted`]).
    #[serde(serialize_with = "ser_outcome")]
    pub outcome: Outcome,
    /// For a policy that takes no target (vanilla ACT) on a task trial: what the targeted judge
    /// says of the same trial, against the target the harness clicked (the paper's untargeted
    /// success in `outcome`, and this, whose wrong target shows what the mask buys). `None`
    /// for a targeted policy (its `outcome` is that judge) and for reset probes.
    #[serde(serialize_with = "ser_outcome_opt")]
    pub targeted_outcome: Option<Outcome>,
    /// The first object grasped, if any.
    pub first_grasped: Option<u16>,
    /// Handovers that happened.
    pub handovers: usize,
    /// Simulated seconds from the click to the judging, s.
    pub sim_s: f64,
    /// Whether the trial ran to its time limit (a learned policy always does; the expert when
    /// it did not finish).
    pub ran_to_limit: bool,
    /// Chunks the executor refused or the source failed to give.
    pub rejected_chunks: u64,
    /// Servo ticks the arm-distance check ran with the handover minimum (a chunk flagged a
    /// handover).
    pub handover_ticks: u64,
    /// Of those, ticks at which no gripper held an object (flagged outside any handover).
    pub handover_ticks_unheld: u64,
    /// Servo ticks at which rt-core's joint limiter changed the command.
    pub limiter_interventions: u64,
    /// What the executed plan asked of the arms before the limiter.
    pub command: CommandSummary,
}

fn ser_outcome<S: serde::Serializer>(o: &Outcome, s: S) -> Result<S::Ok, S::Error> {
    s.serialize_str(o.name())
}

fn ser_outcome_opt<S: serde::Serializer>(o: &Option<Outcome>, s: S) -> Result<S::Ok, S::Error> {
    match o {
        Some(o) => s.serialize_str(o.name()),
        None => s.serialize_none(),
    }
}

/// Why an evaluation could not run.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    /// An evaluation was asked to run on no source (not even the expert's None).
    #[error("an evaluation needs at least one source (None for the scripted expert)")]
    NoSource,
    /// The scene could not be built from the robot config.
    #[error(transparent)]
    Scene(#[from] LockstepError),
    /// The chunk source refused the prompt or its views.
    #[error("seed {seed}: {source}")]
    Source {
        /// The trial's seed.
        seed: u64,
        /// What went wrong.
        source: SourceError,
    },
    /// The target is not visible in the head camera, so it cannot be clicked.
    #[error("seed {seed}: object {target} is not visible in the head camera")]
    NotVisible {
        /// The trial's seed.
        seed: u64,
        /// The object.
        target: u16,
    },
    /// A condition name that is not a variant of the task.
    #[error(
        "unknown condition {name:?} for {task} (known: {known}, each optionally with +reset; \
         or all)"
    )]
    UnknownCondition {
        /// What was given.
        name: String,
        /// The task.
        task: &'static str,
        /// The task's variants.
        known: String,
    },
}

/// The click an operator makes on object `target` at head-camera pixel `(x, y)`, as the
/// console sends it (class 0, one positive point, the frame's stamp).
pub fn click_prompt(x: f32, y: f32, stamp: Time, seq: u64) -> Prompt {
    Prompt {
        header: Header::new(stamp, "head"),
        seq,
        class_id: 0,
        kind: PromptKind::Points,
        points: vec![PromptPoint {
            x,
            y,
            positive: true,
        }],
        box_xyxy: [0.0; 4],
    }
}

/// Runs one trial of `condition` with `seed`. `source`: a learned policy (None: the scripted
/// expert); it is handed back with the result so it can serve the next trial.
pub fn run_trial(
    config: &RobotConfig,
    condition: Condition,
    seed: u64,
    source: Option<Box<dyn ChunkSource>>,
    trial: &TrialConfig,
) -> (Result<TrialResult, EvalError>, Option<Box<dyn ChunkSource>>) {
    let spec = TaskSpec {
        kind: condition.kind,
        variant: condition.variant,
        seed,
    };
    let mut sim = match LockstepSim::new(config, &spec) {
        Ok(s) => s,
        Err(e) => return (Err(e.into()), source),
    };
    let learned = source.is_some();
    sim.latency_ticks =
        (trial.latency_s.max(0.0) * f64::from(config.rates.policy_hz)).round() as u64;
    if let Some(s) = source {
        sim.chunk_every = trial.query_every.max(1);
        if let Err(e) = sim.set_source(s) {
            return (
                Err(EvalError::Source { seed, source: e }),
                sim.take_source(),
            );
        }
    }
    let result = trial_on(&mut sim, condition, seed, trial, learned);
    (result, sim.take_source())
}

fn trial_on(
    sim: &mut LockstepSim,
    condition: Condition,
    seed: u64,
    trial: &TrialConfig,
    learned: bool,
) -> Result<TrialResult, EvalError> {
    sim.run_for(trial.idle_s);
    let target = task::choose_target(&sim.scene, seed);
    let (x, y) = sim
        .render_head()
        .click_point(target)
        .ok_or(EvalError::NotVisible { seed, target })?;
    let stamp = Time::from_nanos((sim.time_s() * 1e9) as i64);
    let t0 = sim.time_s();
    sim.prompt(&click_prompt(x, y, stamp, 1))
        .map_err(|source| EvalError::Source { seed, source })?;
    let limit_s = match condition.probe {
        Probe::Task => trial.time_limit_s,
        Probe::Reset => {
            sim.run_for(reset_delay_s(seed));
            let stamp = Time::from_nanos((sim.time_s() * 1e9) as i64);
            sim.prompt(&reset_prompt(stamp, 2))
                .map_err(|source| EvalError::Source { seed, source })?;
            RESET_SETTLE_S
        }
    };
    let finished = if learned {
        sim.run_for(limit_s);
        false
    } else {
        sim.run_until_idle(limit_s)
    };
    let sim_s = sim.time_s() - t0;
    let events = sim.take_events();
    let (outcome, targeted_outcome) = match condition.probe {
        Probe::Reset => (
            task::judge_reset(&events, sim.at_home(HOME_TOLERANCE_RAD)),
            None,
        ),
        Probe::Task if sim.source().takes_target() => (
            task::judge(condition.kind, &sim.scene, target, &events),
            None,
        ),
        Probe::Task => (
            task::judge_untargeted(condition.kind, &sim.scene, &events),
            Some(task::judge(condition.kind, &sim.scene, target, &events)),
        ),
    };
    Ok(TrialResult {
        seed,
        target,
        click: (x, y),
        outcome,
        targeted_outcome,
        first_grasped: SceneEvent::first_grasped(&events),
        handovers: SceneEvent::handovers(&events),
        sim_s,
        ran_to_limit: !finished,
        rejected_chunks: sim.rejected_chunks(),
        handover_ticks: sim.safety().handover_ticks,
        handover_ticks_unheld: sim.safety().handover_ticks_unheld,
        limiter_interventions: sim.safety().limiter_interventions,
        command: sim.command_stats(),
    })
}

/// An evaluation: trials per condition, the seeds of trial `i` being `seed + i` in every
/// condition (the same scenes for every policy and condition).
#[derive(Debug, Clone, PartialEq)]
pub struct EvalPlan {
    /// The conditions, in report order.
    pub conditions: Vec<Condition>,
    /// Trials per condition.
    pub trials: usize,
    /// Seed of trial 0.
    pub seed: u64,
    /// How each trial runs.
    pub trial: TrialConfig,
}

/// What the table and the files call the policy, and how its masks came about.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PolicyLabel {
    /// Short name for the table: `expert`, `VCA`, `ACT`.
    pub name: String,
    /// Where the masks came from (`simulator ground truth of the clicked instance`).
    pub masks: String,
}

impl PolicyLabel {
    /// Policy `name` fed the simulator's ground-truth masks ([`super::GROUND_TRUTH_MASKS`]).
    pub fn ground_truth(name: &str) -> Self {
        Self {
            name: name.into(),
            masks: super::GROUND_TRUTH_MASKS.into(),
        }
    }
}

/// Runs `plan` for one policy (`source`: a learned policy; None: the scripted expert).
/// `progress` is called after every trial with its condition and result. A trial that cannot
/// run (the target not visible, the source's error) ends the evaluation with the error.
pub fn evaluate(
    config: &RobotConfig,
    plan: &EvalPlan,
    label: &PolicyLabel,
    source: Option<Box<dyn ChunkSource>>,
    progress: &mut dyn FnMut(&Condition, &TrialResult),
) -> Result<Vec<ConditionReport>, EvalError> {
    evaluate_on(config, plan, label, vec![source], progress)
}

/// One chunk source per evaluation thread ([`evaluate_on`]); None: the scripted expert.
pub type Sources = Vec<Option<Box<dyn ChunkSource>>>;

/// `jobs` (at least one) scripted experts' places, one per evaluation thread.
pub fn experts(jobs: usize) -> Sources {
    (0..jobs.max(1)).map(|_| None).collect()
}

/// [`evaluate`] with the trials of each condition shared out among `sources.len()` threads,
/// each with its own copy of the policy (all None: the scripted expert), a trial to whichever
/// thread is free. A trial depends on nothing but its seed, condition and the policy, so the
/// results and the report are those of one source, in their seed order; with the policy's
/// inference on one core per thread, the wall time falls about as the threads rise, up to the
/// cores. `progress` is called on this thread, in the order the trials finish.
pub fn evaluate_on(
    config: &RobotConfig,
    plan: &EvalPlan,
    label: &PolicyLabel,
    sources: Sources,
    progress: &mut dyn FnMut(&Condition, &TrialResult),
) -> Result<Vec<ConditionReport>, EvalError> {
    let Some(first) = sources.first() else {
        return Err(EvalError::NoSource);
    };
    let model_id = match first {
        Some(s) => s.model_id(),
        None => crate::expert::MODEL_ID.to_owned(),
    };
    let targeted = first.as_ref().is_none_or(|s| s.takes_target());
    let mut sources = sources;
    let mut out = Vec::with_capacity(plan.conditions.len());
    for &condition in &plan.conditions {
        let started = Instant::now();
        let (results, back) = condition_trials(config, plan, condition, sources, progress);
        sources = back;
        out.push(ConditionReport::new(
            label,
            &model_id,
            targeted,
            condition,
            results?,
            started.elapsed().as_secs_f64(),
        ));
    }
    Ok(out)
}

/// The trials of one condition on a thread per source: their results in seed order (or the
/// error of the first trial, in seed order, that could not run), and the sources back.
fn condition_trials(
    config: &RobotConfig,
    plan: &EvalPlan,
    condition: Condition,
    sources: Sources,
    progress: &mut dyn FnMut(&Condition, &TrialResult),
) -> (Result<Vec<TrialResult>, EvalError>, Sources) {
    let next = AtomicUsize::new(0);
    let failed = AtomicBool::new(false);
    let (tx, rx) = mpsc::channel::<(usize, Result<TrialResult, EvalError>)>();
    let mut slots: Vec<Option<Result<TrialResult, EvalError>>> =
        (0..plan.trials).map(|_| None).collect();
    let back = std::thread::scope(|scope| {
        let workers: Vec<_> = sources
            .into_iter()
            .map(|mut source| {
                let (tx, next, failed) = (tx.clone(), &next, &failed);
                scope.spawn(move || {
                    while !failed.load(Ordering::Relaxed) {
                        let i = next.fetch_add(1, Ordering::Relaxed);
                        if i >= plan.trials {
                            break;
                        }
                        let seed = plan.seed.wrapping_add(i as u64);
                        let (r, s) = run_trial(config, condition, seed, source.take(), &plan.trial);
                        source = s;
                        failed.fetch_or(r.is_err(), Ordering::Relaxed);
                        if tx.send((i, r)).is_err() {
                            break;
                        }
                    }
                    source
                })
            })
            .collect();
        drop(tx);
        for (i, r) in rx {
            if let Ok(t) = &r {
                progress(&condition, t);
            }
            slots[i] = Some(r);
        }
        workers
            .into_iter()
            .map(|w| w.join().expect("an evaluation thread panicked"))
            .collect()
    });
    // In seed order: the first error wins; trials skipped after it leave their slot empty.
    let mut results = Vec::with_capacity(plan.trials);
    for slot in slots {
        match slot {
            Some(Ok(r)) => results.push(r),
            Some(Err(e)) => return (Err(e), back),
            None => {}
        }
    }
    (Ok(results), back)
}
