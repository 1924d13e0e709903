//! Results in the paper's form: per policy and condition the success rate and the count of
//! each failure category, as a terminal table (rows: the categories; columns: policy and
//! condition, as the paper's tables), JSON (with every trial) and CSV (one line per column).

use serde::Serialize;

use crate::command_stats::CommandSummary;
use crate::eval::harness::{Condition, PolicyLabel, Probe, TrialResult};
use crate::task::Outcome;

/// The results of one policy on one condition.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ConditionReport {
    /// The policy's short name (`expert`, `VCA`, `ACT`).
    pub policy: String,
    /// The chunks' model id (`scripted-expert`, the checkpoint's name).
    pub model_id: String,
    /// Where the masks came from.
    pub masks: String,
    /// Whether the policy takes the target (false: vanilla ACT, judged on any block).
    pub targeted: bool,
    /// The condition.
    pub condition: Condition,
    /// Trials run.
    pub trials: usize,
    /// Successful trials.
    pub success: usize,
    /// Success rate, %.
    pub success_pct: f64,
    /// Trials judged bad grasp.
    pub bad_grasp: usize,
    /// Trials judged handover failure.
    pub handover_failure: usize,
    /// Trials judged wrong target; `None` for a policy that takes no target (the paper's '-').
    pub wrong_target: Option<usize>,
    /// Trials judged misplacement.
    pub misplacement: usize,
    /// For a policy that takes no target, on a task condition: its successes under the
    /// targeted judge (the harness's target sorted); `None` otherwise (`success` is that).
    pub targeted_success: Option<usize>,
    /// Likewise its trials the targeted judge calls wrong target.
    pub targeted_wrong_target: Option<usize>,
    /// Reset trials whose arms were not back home.
    pub not_home: usize,
    /// Reset trials in which an object was taken.
    pub taken: usize,
    /// Wall-clock time of the condition's trials, s.
    pub wall_s: f64,
    /// Simulated time of its trials (click to judging), s.
    pub sim_s: f64,
    /// Servo ticks at which rt-core's joint limiter changed the command, all trials.
    pub limiter_interventions: u64,
    /// What the executed plans asked of the arms before the limiter, over all trials (largest
    /// acceleration and jerk of any trial; switch error mean over every trial's switches).
    pub command: CommandSummary,
    /// Every trial.
    pub trial_results: Vec<TrialResult>,
}

impl ConditionReport {
    /// Counts `results` into the categories.
    pub fn new(
        label: &PolicyLabel,
        model_id: &str,
        targeted: bool,
        condition: Condition,
        results: Vec<TrialResult>,
        wall_s: f64,
    ) -> Self {
        let count = |o: Outcome| results.iter().filter(|r| r.outcome == o).count();
        let success = count(Outcome::Success);
        let both_ways = !targeted && condition.probe == Probe::Task;
        let targeted_count = |o: Outcome| {
            both_ways.then(|| {
                results
                    .iter()
                    .filter(|r| r.targeted_outcome == Some(o))
                    .count()
            })
        };
        ConditionReport {
            policy: label.name.clone(),
            model_id: model_id.to_owned(),
            masks: label.masks.clone(),
            targeted,
            condition,
            trials: results.len(),
            success,
            success_pct: if results.is_empty() {
                0.0
            } else {
                100.0 * success as f64 / results.len() as f64
            },
            bad_grasp: count(Outcome::BadGrasp),
            handover_failure: count(Outcome::HandoverFailure),
            wrong_target: targeted.then(|| count(Outcome::WrongTarget)),
            misplacement: count(Outcome::Misplacement),
            targeted_success: targeted_count(Outcome::Success),
            targeted_wrong_target: targeted_count(Outcome::WrongTarget),
            not_home: count(Outcome::NotHome),
            taken: count(Outcome::Taken),
            wall_s,
            sim_s: results.iter().map(|r| r.sim_s).sum(),
            limiter_interventions: results.iter().map(|r| r.limiter_interventions).sum(),
            command: combined(results.iter().map(|r| &r.command)),
            trial_results: results,
        }
    }

    /// `name value unit` lines of the command figures (see [`crate::command_stats`]), named
    /// `eval_<policy>_<column>_...`.
    pub fn command_lines(&self) -> Vec<String> {
        let p = format!("eval_{}_{}", self.policy, self.condition.column());
        let c = &self.command;
        vec![
            format!("{p}_max_acceleration {:.2} rad/s^2", c.max_acceleration),
            format!("{p}_max_jerk {:.1} rad/s^3", c.max_jerk),
            format!(
                "{p}_limiter_interventions_per_trial {:.1} ticks",
                self.limiter_interventions as f64 / self.trials.max(1) as f64
            ),
            format!("{p}_switch_error_mean {:.4} rad", c.switch_error_mean),
            format!("{p}_switch_error_max {:.4} rad", c.switch_error_max),
        ]
    }

    /// The column's heading: `policy condition` (the task left out when all columns share it).
    fn heading(&self, with_task: bool) -> String {
        if with_task {
            format!("{} {}", self.policy, self.condition.name())
        } else {
            format!("{} {}", self.policy, self.condition.column())
        }
    }
}

/// Trials' command figures as one: the largest maxima, the switch errors' mean over every
/// switch.
fn combined<'a>(trials: impl Iterator<Item = &'a CommandSummary>) -> CommandSummary {
    let mut out = CommandSummary::default();
    let mut sum = 0.0;
    for t in trials {
        out.max_acceleration = out.max_acceleration.max(t.max_acceleration);
        out.max_jerk = out.max_jerk.max(t.max_jerk);
        out.switch_error_max = out.switch_error_max.max(t.switch_error_max);
        out.switches += t.switches;
        sum += t.switch_error_mean * t.switches as f64;
    }
    if out.switches > 0 {
        out.switch_error_mean = sum / out.switches as f64;
    }
    out
}

/// Every column of one evaluation (or of several: the pipeline puts VCA and ACT side by
/// side).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Report {
    /// One entry per policy and condition.
    pub rows: Vec<ConditionReport>,
}

/// The CSV header of [`Report::to_csv`].
pub const CSV_HEADER: &str = "policy,model_id,task,variant,trials,success,success_pct,\
bad_grasp,handover_failure,wrong_target,misplacement,masks,wall_s,sim_s,not_home,taken,\
targeted_success,targeted_wrong_target";

impl Report {
    /// The paper-style table: one column per policy and condition; rows success rate (%),
    /// bad grasp, handover failure (left out when no column is block sorting, as the paper's
    /// ring table), wrong target ('-' for a policy that takes no target), misplacement, with a reset
    /// probe among the columns not home and taken, trials.
    pub fn table(&self) -> String {
        let tasks: std::collections::BTreeSet<&str> =
            self.rows.iter().map(|r| r.condition.kind.name()).collect();
        let with_task = tasks.len() > 1;
        let headings: Vec<String> = self.rows.iter().map(|r| r.heading(with_task)).collect();
        let handovers = self
            .rows
            .iter()
            .any(|r| r.condition.kind == crate::task::TaskKind::BlockSorting);
        let mut lines: Vec<(String, Vec<String>)> = vec![(
            "Success rate (%)".into(),
            self.rows
                .iter()
                .map(|r| format!("{:.0}", r.success_pct))
                .collect(),
        )];
        let counts = |f: &dyn Fn(&ConditionReport) -> String| -> Vec<String> {
            self.rows.iter().map(f).collect()
        };
        lines.push(("Bad grasp".into(), counts(&|r| r.bad_grasp.to_string())));
        if handovers {
            lines.push((
                "Handover failure".into(),
                counts(&|r| r.handover_failure.to_string()),
            ));
        }
        lines.push((
            "Wrong target".into(),
            counts(&|r| r.wrong_target.map_or("-".into(), |n| n.to_string())),
        ));
        lines.push((
            "Misplacement".into(),
            counts(&|r| r.misplacement.to_string()),
        ));
        if self.rows.iter().any(|r| r.targeted_success.is_some()) {
            // A policy without target judged both ways (the paper's untargeted success above):
            // under the targeted judge; a targeted policy's columns repeat its figures.
            lines.push((
                "Targeted judge: success (%)".into(),
                counts(&|r| match (r.targeted_success, r.condition.probe) {
                    (Some(n), _) => format!("{:.0}", 100.0 * n as f64 / r.trials.max(1) as f64),
                    (None, Probe::Task) if r.targeted => format!("{:.0}", r.success_pct),
                    _ => "-".into(),
                }),
            ));
            lines.push((
                "Targeted judge: wrong target".into(),
                counts(&|r| match (r.targeted_wrong_target, r.wrong_target) {
                    (Some(n), _) | (None, Some(n)) if r.condition.probe == Probe::Task => {
                        n.to_string()
                    }
                    _ => "-".into(),
                }),
            ));
        }
        if self.rows.iter().any(|r| r.condition.probe == Probe::Reset) {
            lines.push(("Not home".into(), counts(&|r| r.not_home.to_string())));
            lines.push(("Taken".into(), counts(&|r| r.taken.to_string())));
        }
        lines.push(("Trials".into(), counts(&|r| r.trials.to_string())));
        let first = lines.iter().map(|(l, _)| l.len()).max().unwrap_or(0).max(6);
        let widths: Vec<usize> = headings
            .iter()
            .enumerate()
            .map(|(i, h)| {
                lines
                    .iter()
                    .map(|(_, v)| v[i].len())
                    .max()
                    .unwrap_or(0)
                    .max(h.len())
            })
            .collect();
        let mut out = String::new();
        let row = |label: &str, cells: &[String]| {
            let mut s = format!("{label:<first$}");
            for (c, w) in cells.iter().zip(&widths) {
                s.push_str(&format!(" | {c:>w$}"));
            }
            s.push('\n');
            s
        };
        out.push_str(&row("", &headings));
        let rule: usize = first + widths.iter().map(|w| w + 3).sum::<usize>();
        out.push_str(&"-".repeat(rule));
        out.push('\n');
        for (label, cells) in &lines {
            out.push_str(&row(label, cells));
        }
        out
    }

    /// JSON: `{"rows": [...]}`, each row with its counts and every trial.
    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).expect("a report is plain data")
    }

    /// CSV: [`CSV_HEADER`], then one line per policy and condition (wrong target `-` where
    /// it does not apply; the targeted judge's columns `-` but for a policy without target). Names never hold commas (ours have none; any are replaced by `;`).
    pub fn to_csv(&self) -> String {
        let clean = |s: &str| s.replace(',', ";");
        let mut out = String::from(CSV_HEADER);
        out.push('\n');
        for r in &self.rows {
            out.push_str(&format!(
                "{},{},{},{},{},{},{:.2},{},{},{},{},{},{:.3},{:.3},{},{},{},{}\n",
                clean(&r.policy),
                clean(&r.model_id),
                r.condition.kind.name(),
                r.condition.column(),
                r.trials,
                r.success,
                r.success_pct,
                r.bad_grasp,
                r.handover_failure,
                r.wrong_target.map_or("-".into(), |n| n.to_string()),
                r.misplacement,
                clean(&r.masks),
                r.wall_s,
                r.sim_s,
                r.not_home,
                r.taken,
                r.targeted_success.map_or("-".into(), |n| n.to_string()),
                r.targeted_wrong_target
                    .map_or("-".into(), |n| n.to_string()),
            ));
        }
        out
    }
}
