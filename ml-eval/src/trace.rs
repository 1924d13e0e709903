//! One trial, traced tick by tick: the scripted expert and a learned policy on the same scene,
//! idle length and click, with every policy tick's commanded and measured positions, the
//! handover flag and the scene's events, as CSV. Where a policy leaves the demonstrated path,
//! the two traces say when and on which axis.

use std::fmt::Write as _;

use vca_protocol::msg::Time;
use vca_robot::config::RobotConfig;
use vca_sim_scene::eval::harness::click_prompt;
use vca_sim_scene::eval::{ChunkSource, Condition, EvalError, SourceError};
use vca_sim_scene::lockstep::LockstepSim;
use vca_sim_scene::task::{self, Outcome, TaskSpec};

/// One traced trial.
#[derive(Debug, Clone)]
pub struct Trace {
    /// The judged outcome.
    pub outcome: Outcome,
    /// The target clicked.
    pub target: u16,
    /// Per policy tick: commanded then measured positions (scene layout), the handover flag.
    pub rows: Vec<(u64, Vec<f64>, Vec<f64>, bool)>,
    /// Scene events with the policy tick they happened in.
    pub events: Vec<(u64, String)>,
}

impl Trace {
    /// The trace as CSV: `tick,handover,cmd0..cmdN,meas0..measN`.
    pub fn to_csv(&self) -> String {
        let mut out = String::new();
        let dim = self.rows.first().map_or(0, |r| r.1.len());
        out.push_str("tick,handover");
        for i in 0..dim {
            let _ = write!(out, ",cmd{i}");
        }
        for i in 0..dim {
            let _ = write!(out, ",meas{i}");
        }
        out.push('\n');
        for (t, cmd, meas, h) in &self.rows {
            let _ = write!(out, "{t},{}", u8::from(*h));
            for v in cmd.iter().chain(meas) {
                let _ = write!(out, ",{v:.5}");
            }
            out.push('\n');
        }
        out
    }
}

/// Runs `condition` on `seed` with `source` (None: the expert): idle for `idle_ticks` policy
/// ticks, click the seed's target as the harness does, then `ticks` more policy ticks
/// (`query_every`: ticks between a learned policy's chunks).
pub fn trace(
    robot: &RobotConfig,
    condition: Condition,
    seed: u64,
    idle_ticks: u64,
    ticks: u64,
    source: Option<Box<dyn ChunkSource>>,
    query_every: u64,
) -> Result<Trace, EvalError> {
    let spec = TaskSpec {
        kind: condition.kind,
        variant: condition.variant,
        seed,
    };
    let mut sim = LockstepSim::new(robot, &spec)?;
    if let Some(s) = source {
        sim.chunk_every = query_every.max(1);
        sim.set_source(s)
            .map_err(|source| EvalError::Source { seed, source })?;
    }
    let mut rows = Vec::new();
    let mut events = Vec::new();
    let mut scene_events = Vec::new();
    let mut target = 0;
    for tick in 0..idle_ticks + ticks {
        if tick == idle_ticks {
            target = task::choose_target(&sim.scene, seed);
            let (x, y) = sim
                .render_head()
                .click_point(target)
                .ok_or(EvalError::NotVisible { seed, target })?;
            let stamp = Time::from_nanos((sim.time_s() * 1e9) as i64);
            sim.prompt(&click_prompt(x, y, stamp, 1))
                .map_err(|source: SourceError| EvalError::Source { seed, source })?;
        }
        sim.policy_step();
        rows.push((
            sim.policy_tick(),
            sim.commanded().to_vec(),
            sim.measured(),
            sim.handover(),
        ));
        for e in sim.take_events() {
            events.push((sim.policy_tick(), format!("{e:?}")));
            scene_events.push(e);
        }
    }
    let outcome = if sim.source().takes_target() {
        task::judge(condition.kind, &sim.scene, target, &scene_events)
    } else {
        task::judge_untargeted(condition.kind, &sim.scene, &scene_events)
    };
    Ok(Trace {
        outcome,
        target,
        rows,
        events,
    })
}
