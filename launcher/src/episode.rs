//! `vca episode start|stop|discard|handover-begin|handover-end`: the recorder's episode
//! commands and the teleoperated handover's label from the command line, as the console's
//! Start / Stop / Discard and Handover buttons send them (an [`OperatorCommand`] on
//! `vca/{robot}/command`, which `vca-record` and rt-core follow).

use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::{Result, bail};
use clap::{Args, Subcommand, ValueEnum};
use vca_bus::{Bus, BusConfig, topics};
use vca_protocol::msg::{
    CommandKind, EpisodeOutcome, FailureCategory, Header, OperatorCommand, Time,
};

/// `vca episode`: start, stop or discard the recorder's episode.
#[derive(Debug, Args)]
pub(crate) struct EpisodeArgs {
    /// Robot config (names the robot and the zenoh endpoints to join).
    #[arg(long, global = true, default_value = "config/sim.toml")]
    config: PathBuf,
    /// Operator name recorded with the episode.
    #[arg(long, global = true, default_value = "vca-cli")]
    operator: String,
    #[command(subcommand)]
    action: EpisodeAction,
}

#[derive(Debug, Subcommand)]
enum EpisodeAction {
    /// Start recording an episode (the recorder opens `<robot>_<UTC>_<task>.mcap.part`).
    Start {
        /// Task name (non-empty; part of the file name and of the `vca_episode` metadata).
        #[arg(long)]
        task: String,
        /// Free text recorded with the episode.
        #[arg(long, default_value = "")]
        note: String,
    },
    /// Stop the episode and keep it, with its outcome (as the paper labels trials).
    Stop {
        /// How the episode ended.
        #[arg(long, value_enum, default_value_t = OutcomeArg::Success)]
        outcome: OutcomeArg,
        /// Why it failed (with `--outcome failure`).
        #[arg(long, value_enum)]
        failure: Option<FailureArg>,
        /// Free text appended to the start's note.
        #[arg(long, default_value = "")]
        note: String,
    },
    /// Stop the episode and delete its file.
    Discard,
    /// Under teleoperation, the arms are handing an object over from now on: rt-core lets the
    /// wrists and tools come to the handover distance and records the label (`Action.handover`)
    /// that a policy's handover head learns, until `handover-end` (the console's Handover
    /// button or held H key sends the same pair).
    HandoverBegin,
    /// The teleoperated handover is over: the normal arm distance applies again.
    HandoverEnd,
}

/// How an episode ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum OutcomeArg {
    /// The task succeeded.
    Success,
    /// The task failed (give `--failure`).
    Failure,
    /// Stopped before the task could end.
    Aborted,
}

/// The paper's failure categories.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum FailureArg {
    /// The grasp slipped or missed.
    PoorGrasp,
    /// The handover between the arms failed.
    Handover,
    /// The wrong object was picked.
    WrongTarget,
    /// The object was not placed at its goal.
    Placement,
    /// Anything else.
    Other,
}

/// The command `args` asks for (`seq` from the clock, so that later commands of this operator
/// always have larger numbers).
fn command(args: &EpisodeArgs) -> Result<OperatorCommand> {
    let now = Time::now();
    let mut cmd = OperatorCommand {
        header: Header::new(now, "vca-episode"),
        seq: u64::try_from(now.as_nanos()).unwrap_or(0),
        operator_id: args.operator.clone(),
        ..OperatorCommand::default()
    };
    match &args.action {
        EpisodeAction::Start { task, note } => {
            if task.trim().is_empty() {
                bail!("--task must not be empty");
            }
            cmd.command = CommandKind::StartEpisode;
            cmd.task_name = task.clone();
            cmd.note = note.clone();
        }
        EpisodeAction::Stop {
            outcome,
            failure,
            note,
        } => {
            cmd.command = CommandKind::StopEpisode;
            cmd.note = note.clone();
            cmd.outcome = match outcome {
                OutcomeArg::Success => EpisodeOutcome::Success,
                OutcomeArg::Failure => EpisodeOutcome::Failure,
                OutcomeArg::Aborted => EpisodeOutcome::Aborted,
            };
            cmd.failure_category = match (outcome, failure) {
                (OutcomeArg::Failure, None) => bail!("--outcome failure needs --failure CATEGORY"),
                (OutcomeArg::Failure, Some(f)) => match f {
                    FailureArg::PoorGrasp => FailureCategory::PoorGrasp,
                    FailureArg::Handover => FailureCategory::Handover,
                    FailureArg::WrongTarget => FailureCategory::WrongTarget,
                    FailureArg::Placement => FailureCategory::Placement,
                    FailureArg::Other => FailureCategory::Other,
                },
                (_, Some(_)) => bail!("--failure goes with --outcome failure"),
                (_, None) => FailureCategory::None,
            };
        }
        EpisodeAction::Discard => cmd.command = CommandKind::DiscardEpisode,
        EpisodeAction::HandoverBegin => cmd.command = CommandKind::HandoverBegin,
        EpisodeAction::HandoverEnd => cmd.command = CommandKind::HandoverEnd,
    }
    Ok(cmd)
}

/// Joins the robot's session as a client of `config`'s listen endpoints (listening on an
/// ephemeral loopback port too, so the processes that joined before link to this one).
pub(crate) async fn join(config: &Path) -> Result<Bus> {
    let mut bus_cfg = BusConfig::load(config)?;
    bus_cfg.join_running();
    Ok(Bus::open(&bus_cfg).await?)
}

/// `vca episode ...`: publishes the command once a subscriber (the recorder, rt-core) is there.
pub(crate) async fn run(args: EpisodeArgs) -> Result<()> {
    let cmd = command(&args)?;
    let bus = join(&args.config).await?;
    let commands = bus.publisher(topics::command(bus.keys()))?;
    if !commands
        .wait_for_subscribers(Duration::from_secs(5))
        .await?
    {
        bail!(
            "nobody subscribes to {} (is `vca collect` or vca-record running with this config?)",
            topics::command(bus.keys()).key
        );
    }
    // Subscribers of other processes are matched one by one (rt-core's first, the recorder's
    // once zenoh's gossip linked it to this process): give the recorder's a moment.
    tokio::time::sleep(Duration::from_millis(1500)).await;
    commands.put(&cmd).await?;
    // Let zenoh deliver before the session closes.
    tokio::time::sleep(Duration::from_millis(300)).await;
    bus.close().await?;
    println!("sent {:?}", cmd.command);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Debug, Parser)]
    struct Cli {
        #[command(flatten)]
        args: EpisodeArgs,
    }

    fn parse(words: &[&str]) -> Result<OperatorCommand> {
        let cli = Cli::try_parse_from(std::iter::once("vca-episode").chain(words.iter().copied()))?;
        command(&cli.args)
    }

    #[test]
    fn episode_commands_carry_task_note_and_outcome() {
        let c = parse(&["start", "--task", "pick", "--note", "n1"]).unwrap();
        assert_eq!(c.command, CommandKind::StartEpisode);
        assert_eq!((c.task_name.as_str(), c.note.as_str()), ("pick", "n1"));
        let c = parse(&["stop", "--outcome", "failure", "--failure", "poor-grasp"]).unwrap();
        assert_eq!(c.command, CommandKind::StopEpisode);
        assert_eq!(c.outcome, EpisodeOutcome::Failure);
        assert_eq!(c.failure_category, FailureCategory::PoorGrasp);
        let c = parse(&["stop"]).unwrap();
        assert_eq!(
            (c.outcome, c.failure_category),
            (EpisodeOutcome::Success, FailureCategory::None)
        );
        assert_eq!(
            parse(&["discard"]).unwrap().command,
            CommandKind::DiscardEpisode
        );
        assert_eq!(
            parse(&["handover-begin"]).unwrap().command,
            CommandKind::HandoverBegin
        );
        assert_eq!(
            parse(&["handover-end"]).unwrap().command,
            CommandKind::HandoverEnd
        );
    }

    #[test]
    fn inconsistent_episode_commands_are_refused() {
        assert!(parse(&["start", "--task", " "]).is_err());
        assert!(parse(&["stop", "--outcome", "failure"]).is_err());
        assert!(parse(&["stop", "--failure", "other"]).is_err());
    }
}
