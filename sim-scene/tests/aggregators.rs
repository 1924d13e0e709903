//! The robot config's chunk aggregator runs in the lock-step simulation, chunks can arrive
//! after a simulated inference latency, and the command figures measured before the limiter
//! tell the aggregators apart: a source whose chunks disagree with each other makes `latest`
//! jump from chunk to chunk, while temporal ensembling averages the disagreement away.

use std::path::Path;

use vca_robot::config::{AggregatorKind, RobotConfig};
use vca_sim_scene::eval::{ChunkSource, Condition, Observation, SourceError, View, harness};
use vca_sim_scene::eval::{TrialConfig, TrialResult};
use vca_sim_scene::lockstep::LockstepSim;
use vca_sim_scene::task::{Outcome, TaskKind, TaskSpec, Variant};

fn config(aggregator: AggregatorKind) -> RobotConfig {
    let mut c =
        RobotConfig::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/sim.toml"))
            .unwrap();
    c.policy.aggregator = aggregator;
    c
}

/// Chunks of the arms' start pose with the first joint moved by +-0.05 rad, the sign
/// alternating from chunk to chunk: a policy that cannot make up its mind.
#[derive(Debug, Default)]
struct Dithering {
    start: Vec<f64>,
    chunks: usize,
}

impl ChunkSource for Dithering {
    fn model_id(&self) -> String {
        "dithering".into()
    }
    fn takes_target(&self) -> bool {
        false
    }
    fn views(&self) -> Vec<View> {
        Vec::new()
    }
    fn chunk_len(&self) -> usize {
        50
    }
    fn on_prompt(&mut self, _: &Observation<'_>, _: u16) -> Result<(), SourceError> {
        Ok(())
    }
    fn on_reset(&mut self, _: &Observation<'_>) {}
    fn update(&mut self, _: &Observation<'_>) {}
    fn chunk(&mut self, obs: &Observation<'_>) -> Result<Vec<f32>, SourceError> {
        if self.start.is_empty() {
            self.start = obs.measured.to_vec();
        }
        let sign = if self.chunks % 2 == 0 { 1.0 } else { -1.0 };
        self.chunks += 1;
        let mut row: Vec<f32> = self.start.iter().map(|&v| v as f32).collect();
        row[0] += 0.05 * sign;
        Ok(row.repeat(50))
    }
    fn is_idle(&self) -> Option<bool> {
        None
    }
}

fn dithering_trial(aggregator: AggregatorKind) -> TrialResult {
    let trial = TrialConfig {
        idle_s: 0.2,
        time_limit_s: 2.0,
        query_every: 2,
        latency_s: 0.0,
    };
    let condition = Condition::task(TaskKind::BlockSorting, Variant::Basic);
    let source: Box<dyn ChunkSource> = Box::<Dithering>::default();
    harness::run_trial(&config(aggregator), condition, 7, Some(source), &trial)
        .0
        .unwrap()
}

#[test]
fn the_configured_aggregator_decides_what_disagreeing_chunks_ask_of_the_arms() {
    let ensembled = dithering_trial(AggregatorKind::TemporalEnsembling);
    let latest = dithering_trial(AggregatorKind::Latest);
    let rtc = dithering_trial(AggregatorKind::RtcBlend);
    for r in [&ensembled, &latest, &rtc] {
        assert!(r.command.switches > 20, "{r:?}");
        assert!(r.command.max_acceleration.is_finite() && r.command.max_jerk.is_finite());
    }
    // Latest executes each chunk alone: the plan flips 0.1 rad every 2 policy ticks (the
    // executor's blend-in spreads each flip over a few ticks). Ensembling averages the stored
    // chunks, so after the first few a flip moves the plan by a fraction of that.
    assert!(latest.command.max_acceleration > 30.0, "{latest:?}");
    assert!(
        ensembled.command.max_acceleration < 0.75 * latest.command.max_acceleration,
        "ensembled {:?} latest {:?}",
        ensembled.command,
        latest.command
    );
    // rtc-blend (config: 100 ms frozen, 200 ms blend) keeps each chunk out for its first
    // 5 ticks and blends it in after: smaller steps than latest.
    assert!(
        rtc.command.max_acceleration < latest.command.max_acceleration,
        "rtc {:?} latest {:?}",
        rtc.command,
        latest.command
    );
    // The limiter (acceleration limits) holds back what is left: latest needs it most, the
    // ensemble least.
    assert!(
        latest.limiter_interventions > rtc.limiter_interventions
            && rtc.limiter_interventions > 2 * ensembled.limiter_interventions,
        "limiter: latest {} rtc {} ensembled {}",
        latest.limiter_interventions,
        rtc.limiter_interventions,
        ensembled.limiter_interventions
    );
}

#[test]
fn a_chunk_arrives_after_the_latency_and_the_expert_still_sorts() {
    let spec = TaskSpec {
        kind: TaskKind::BlockSorting,
        variant: Variant::Basic,
        seed: 3,
    };
    let cfg = config(AggregatorKind::TemporalEnsembling);
    let mut sim = LockstepSim::new(&cfg, &spec).unwrap();
    sim.latency_ticks = 15; // 300 ms at 50 Hz
    sim.run_for(0.2);
    let target = vca_sim_scene::task::choose_target(&sim.scene, 3);
    sim.prompt_instance(target).unwrap();
    // The plan computed at the prompt is in flight for 15 policy ticks: the arms wait.
    for _ in 0..14 {
        sim.policy_step();
    }
    assert!(!sim.moved_since_prompt(), "moved before the chunk arrived");
    for _ in 0..10 {
        sim.policy_step();
    }
    assert!(sim.moved_since_prompt(), "still waiting after the latency");

    // Whole trials: 300 ms late chunks of a consistent plan still sort, with each aggregator.
    for aggregator in [
        AggregatorKind::TemporalEnsembling,
        AggregatorKind::Latest,
        AggregatorKind::RtcBlend,
    ] {
        let trial = TrialConfig {
            latency_s: 0.3,
            ..TrialConfig::default()
        };
        let (r, _) = harness::run_trial(
            &config(aggregator),
            Condition::task(TaskKind::BlockSorting, Variant::Basic),
            3,
            None,
            &trial,
        );
        let r = r.unwrap();
        assert_eq!(r.outcome, Outcome::Success, "{aggregator}: {r:?}");
        assert_eq!(r.rejected_chunks, 0, "{aggregator}");
        assert!(r.command.switches > 0, "{aggregator}");
    }
}
