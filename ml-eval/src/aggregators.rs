//! The chunk aggregators under inference latency: the same trials run once per aggregator
//! (`[policy] aggregator`: temporal ensembling, latest, rtc-blend) and per simulated latency
//! (each chunk reaching rt-core's executor that long after its observation, aligned by its
//! `t_obs`), and per cell the success rate beside what the executed plan asked of the arms
//! before rt-core's limiter (largest acceleration and jerk), how often the limiter stepped in,
//! and the tracking error at chunk switches (see [`vca_sim_scene::command_stats`]).
//!
//! The same seeds run in every cell, so cells differ by the aggregator and the latency only.

use serde::Serialize;
use vca_robot::config::{AggregatorKind, RobotConfig};
use vca_sim_scene::eval::{ChunkSource, EvalError, EvalPlan, PolicyLabel, harness};

/// One cell of the sweep.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SweepCell {
    /// The aggregator's config name.
    pub aggregator: String,
    /// The simulated inference latency, ms.
    pub latency_ms: f64,
    /// Trials.
    pub trials: usize,
    /// Successful trials, %.
    pub success_pct: f64,
    /// Largest |acceleration| of an arm joint's target before the limiter, any trial, rad/s^2.
    pub max_acceleration: f64,
    /// Largest |jerk| of an arm joint's target before the limiter, any trial, rad/s^3.
    pub max_jerk: f64,
    /// Servo ticks at which the limiter changed the command, per trial.
    pub limiter_per_trial: f64,
    /// Mean tracking error at a chunk switch (the largest arm-joint distance between the arms
    /// and the arriving chunk), rad.
    pub switch_error_mean: f64,
    /// The largest such error, rad.
    pub switch_error_max: f64,
    /// Chunks refused by the executor (too old, out of range, ...), all trials.
    pub rejected_chunks: u64,
}

/// The CSV header of [`to_csv`].
pub const CSV_HEADER: &str = "aggregator,latency_ms,trials,success_pct,max_acceleration_rad_s2,\
max_jerk_rad_s3,limiter_per_trial,switch_error_mean_rad,switch_error_max_rad,rejected_chunks";

/// Runs `plan` (its first condition) for every aggregator and latency, the aggregators in the
/// inner loop. `source` makes a fresh chunk source per cell (None: the scripted expert);
/// `progress` is told each finished cell.
pub fn sweep(
    robot: &RobotConfig,
    plan: &EvalPlan,
    label: &PolicyLabel,
    aggregators: &[AggregatorKind],
    latencies_ms: &[f64],
    source: &mut dyn FnMut() -> Result<Option<Box<dyn ChunkSource>>, EvalError>,
    progress: &mut dyn FnMut(&SweepCell),
) -> Result<Vec<SweepCell>, EvalError> {
    let mut plan = plan.clone();
    plan.conditions.truncate(1);
    let mut cells = Vec::with_capacity(aggregators.len() * latencies_ms.len());
    for &latency_ms in latencies_ms {
        for &aggregator in aggregators {
            let mut config = robot.clone();
            config.policy.aggregator = aggregator;
            plan.trial.latency_s = latency_ms / 1000.0;
            let rows = harness::evaluate(&config, &plan, label, source()?, &mut |_, _| {})?;
            let Some(r) = rows.first() else { continue };
            let cell = SweepCell {
                aggregator: aggregator.name().into(),
                latency_ms,
                trials: r.trials,
                success_pct: r.success_pct,
                max_acceleration: r.command.max_acceleration,
                max_jerk: r.command.max_jerk,
                limiter_per_trial: r.limiter_interventions as f64 / r.trials.max(1) as f64,
                switch_error_mean: r.command.switch_error_mean,
                switch_error_max: r.command.switch_error_max,
                rejected_chunks: r.trial_results.iter().map(|t| t.rejected_chunks).sum(),
            };
            progress(&cell);
            cells.push(cell);
        }
    }
    Ok(cells)
}

/// A cell's fields in [`CSV_HEADER`]'s order, as the CSV and the Markdown table print them.
fn fields(c: &SweepCell) -> [String; 10] {
    [
        c.aggregator.clone(),
        c.latency_ms.to_string(),
        c.trials.to_string(),
        format!("{:.1}", c.success_pct),
        format!("{:.3}", c.max_acceleration),
        format!("{:.1}", c.max_jerk),
        format!("{:.1}", c.limiter_per_trial),
        format!("{:.5}", c.switch_error_mean),
        format!("{:.5}", c.switch_error_max),
        c.rejected_chunks.to_string(),
    ]
}

/// One CSV line per cell under [`CSV_HEADER`].
pub fn to_csv(cells: &[SweepCell]) -> String {
    let mut out = String::from(CSV_HEADER);
    out.push('\n');
    for c in cells {
        out.push_str(&fields(c).join(","));
        out.push('\n');
    }
    out
}

/// A Markdown table, one row per cell.
pub fn to_markdown(cells: &[SweepCell]) -> String {
    let mut out = String::from(
        "| aggregator | latency (ms) | trials | success (%) | max accel. (rad/s²) | max jerk \
         (rad/s³) | limiter ticks / trial | switch error mean (rad) | switch error max (rad) | \
         refused chunks |\n| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |\n",
    );
    for c in cells {
        out.push_str(&format!("| {} |\n", fields(c).join(" | ")));
    }
    out
}

/// `name value unit` lines, `<prefix>_<aggregator>_<latency>ms_<figure>`.
pub fn figure_lines(prefix: &str, cells: &[SweepCell]) -> Vec<String> {
    cells
        .iter()
        .flat_map(|c| {
            let p = format!("{prefix}_{}_{}ms", c.aggregator, c.latency_ms);
            [
                format!("{p}_success {:.1} %", c.success_pct),
                format!("{p}_max_acceleration {:.3} rad/s^2", c.max_acceleration),
                format!("{p}_max_jerk {:.2} rad/s^3", c.max_jerk),
                format!("{p}_limiter_per_trial {:.2} ticks", c.limiter_per_trial),
                format!("{p}_switch_error_mean {:.5} rad", c.switch_error_mean),
            ]
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use vca_sim_scene::eval::{Condition, TrialConfig};
    use vca_sim_scene::task::{TaskKind, Variant};

    #[test]
    fn the_expert_sweeps_every_aggregator_and_latency_on_the_same_seeds() {
        let robot = RobotConfig::load(
            &std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/sim.toml"),
        )
        .unwrap();
        let plan = EvalPlan {
            conditions: vec![Condition::task(TaskKind::BlockSorting, Variant::Basic)],
            trials: 2,
            seed: 1_000_000,
            trial: TrialConfig::default(),
        };
        let label = PolicyLabel::ground_truth("expert");
        let kinds = [
            AggregatorKind::TemporalEnsembling,
            AggregatorKind::Latest,
            AggregatorKind::RtcBlend,
        ];
        let mut seen = 0;
        let cells = sweep(
            &robot,
            &plan,
            &label,
            &kinds,
            &[0.0, 300.0],
            &mut || Ok(None),
            &mut |_| seen += 1,
        )
        .unwrap();
        assert_eq!((cells.len(), seen), (6, 6));
        for (c, (latency, kind)) in cells.iter().zip(
            [0.0, 300.0]
                .iter()
                .flat_map(|l| kinds.iter().map(move |k| (*l, *k))),
        ) {
            assert_eq!(
                (c.latency_ms, c.aggregator.as_str()),
                (latency, kind.name())
            );
            // The expert's chunks are slices of one plan: late or not, it sorts.
            assert_eq!(c.success_pct, 100.0, "{c:?}");
            assert_eq!(c.rejected_chunks, 0, "{c:?}");
            assert!(
                c.max_acceleration > 0.0 && c.switch_error_mean >= 0.0,
                "{c:?}"
            );
        }
        assert_eq!(to_csv(&cells).lines().count(), 7);
        assert_eq!(to_markdown(&cells).lines().count(), 8);
        assert_eq!(figure_lines("x", &cells).len(), 30);
        let dir = tempfile::tempdir().unwrap();
        let png = dir.path().join("sweep.png");
        crate::plot::plot_sweep(&cells, "test", &png).unwrap();
        assert_eq!(&std::fs::read(&png).unwrap()[..4], b"\x89PNG");
    }
}
