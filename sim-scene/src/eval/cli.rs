//! The options of an evaluation, shared by `vca eval` (the scripted expert, in-process) and
//! `vca-ml-eval eval` (VCA and vanilla ACT checkpoints, which need libtorch), so that
//! `vca eval --policy vca ...` can hand its arguments to the sibling binary unchanged.

use std::path::PathBuf;

use crate::eval::harness::{Condition, EvalError, EvalPlan, TrialConfig};
use crate::eval::report::Report;
use crate::task::TaskKind;
use vca_robot::config::{AggregatorKind, ConfigError, RobotConfig};

/// The trials, the conditions and the output files.
#[derive(Debug, Clone, clap::Args)]
pub struct EvalArgs {
    /// Robot config of the simulated robot.
    #[arg(long, default_value = "config/sim.toml")]
    pub config: PathBuf,
    /// Task: block-sorting or ring-placement.
    #[arg(long, default_value = "block-sorting")]
    pub task: String,
    /// Conditions: comma-separated visual-shift variants of the task (basic, black-block,
    /// light-checker, dark-plaid; ring placement: basic, square-rings, orange-rings,
    /// light-checker, dark-plaid), each optionally with `+reset` (the reset probe: a click, a
    /// reset 0.5..2.5 s later, judged on the arms back home with nothing taken), or `all`.
    #[arg(long, default_value = "basic")]
    pub condition: String,
    /// Trials per condition (the paper: 100).
    #[arg(long, default_value_t = 100)]
    pub trials: usize,
    /// Seed of trial 0; trial i uses seed + i in every condition (same scenes for every
    /// policy).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Simulated seconds from the click after which a trial is judged as it stands (a learned
    /// policy always runs this long; the expert stops when done).
    #[arg(long, default_value_t = 60.0)]
    pub time_limit_s: f64,
    /// Simulated seconds of waiting at home before the click.
    #[arg(long, default_value_t = 0.5)]
    pub idle_s: f64,
    /// Policy ticks between a learned policy's chunks.
    #[arg(long, default_value_t = 2)]
    pub query_every: u64,
    /// Simulated inference latency: each chunk reaches rt-core's executor this many ms after
    /// the observation it was computed from (rounded to policy ticks; it keeps its t_obs).
    #[arg(long, default_value_t = 0.0)]
    pub latency_ms: f64,
    /// The chunk aggregator (temporal-ensembling, latest, rtc-blend) in place of the robot
    /// config's `[policy] aggregator`.
    #[arg(long)]
    pub aggregator: Option<AggregatorKind>,
    /// Write the results (every trial included) as JSON to this file.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Write the results as CSV (one line per policy and condition) to this file.
    #[arg(long)]
    pub csv: Option<PathBuf>,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

impl EvalArgs {
    /// The plan these options describe.
    pub fn plan(&self) -> Result<EvalPlan, EvalError> {
        let kind = TaskKind::parse(&self.task).ok_or_else(|| EvalError::UnknownCondition {
            name: self.task.clone(),
            task: "the tasks",
            known: TaskKind::ALL.map(|k| k.name()).join(", "),
        })?;
        Ok(EvalPlan {
            conditions: Condition::parse_list(kind, &self.condition)?,
            trials: self.trials,
            seed: self.seed,
            trial: TrialConfig {
                idle_s: self.idle_s,
                time_limit_s: self.time_limit_s,
                query_every: self.query_every,
                latency_s: self.latency_ms / 1000.0,
            },
        })
    }

    /// The robot config of `--config`, with `--aggregator` in place of its own.
    pub fn robot_config(&self) -> Result<RobotConfig, ConfigError> {
        let mut c = RobotConfig::load(&self.config)?;
        if let Some(a) = self.aggregator {
            c.policy.aggregator = a;
        }
        Ok(c)
    }

    /// Writes `report` to the `--json` and `--csv` files given.
    pub fn write(&self, report: &Report) -> std::io::Result<()> {
        if let Some(p) = &self.json {
            std::fs::write(p, report.to_json())?;
        }
        if let Some(p) = &self.csv {
            std::fs::write(p, report.to_csv())?;
        }
        Ok(())
    }
}

/// Which policy an evaluation runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum PolicyKind {
    /// The scripted expert (ground-truth mask and scene geometry; no libtorch).
    Expert,
    /// A VCA checkpoint (mask-conditioned; vca-ml-eval, libtorch).
    Vca,
    /// A vanilla ACT checkpoint (no mask; judged on any block; vca-ml-eval, libtorch).
    Act,
}

impl PolicyKind {
    /// The table's name: `expert`, `VCA`, `ACT`.
    pub fn label(self) -> &'static str {
        match self {
            PolicyKind::Expert => "expert",
            PolicyKind::Vca => "VCA",
            PolicyKind::Act => "ACT",
        }
    }
}

/// `eval`: the policy, its checkpoint and the [`EvalArgs`].
#[derive(Debug, Clone, clap::Args)]
pub struct EvalCommand {
    /// The policy: expert (the scripted expert, in-process), vca or act (a checkpoint from
    /// vca-train, run by the sibling binary vca-ml-eval, which links libtorch).
    #[arg(long, value_enum, default_value_t = PolicyKind::Expert)]
    pub policy: PolicyKind,
    /// The checkpoint directory of a vca or act policy (vca-train's --out).
    #[arg(long, required_if_eq_any([("policy", "vca"), ("policy", "act")]))]
    pub checkpoint: Option<PathBuf>,
    /// libtorch intra-op threads for a learned policy (0: libtorch's default).
    #[arg(long, default_value_t = 1)]
    pub threads: i32,
    /// Trials run at once, each on its own thread with its own copy of the policy (a learned
    /// policy's libtorch work then on that thread alone): the same results in less wall time,
    /// up to the machine's cores.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u16).range(1..))]
    pub jobs: u16,
    /// Where a VCA policy's masks come from: ground-truth (the simulator's mask of the clicked
    /// instance) or tracker (the trained tracker of --tracker, prompted with the click: the
    /// paper's whole loop; vca-ml-eval).
    #[arg(long, value_enum, default_value_t = MaskKind::GroundTruth)]
    pub masks: MaskKind,
    /// The trained tracker's checkpoint directory (vca-ml-eval train-tracker's --out).
    #[arg(long, required_if_eq("masks", "tracker"))]
    pub tracker: Option<PathBuf>,
    /// The head camera's size for the tracker, WxH (the size it was trained at).
    #[arg(long, default_value = "256x192", value_parser = crate::render::parse_size)]
    pub tracker_resolution: (u32, u32),
    /// Policy ticks between the tracker's frames, at least (5 at 50 Hz: the 10 frames/s it
    /// was trained at; frames are rendered on chunk ticks, so the interval rounds up to one).
    #[arg(long, default_value_t = 5)]
    pub tracker_every: u64,
    /// Trials, conditions and output files.
    #[command(flatten)]
    pub eval: EvalArgs,
}

/// Where a masked policy's masks come from in an evaluation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum MaskKind {
    /// The simulator's ground-truth mask of the clicked instance.
    GroundTruth,
    /// A trained tracker prompted with the click.
    Tracker,
}
