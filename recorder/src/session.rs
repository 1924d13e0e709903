//! [`Recorder`]: the recording state machine, driven by received samples.
//!
//! Each sample is (key, envelope tag, CDR payload, receive time). The recorder checks the tag
//! ([`vca_protocol::version::check_tag`]: version and type name) and decodes and validates the
//! payload; a sample that fails is counted by [`RejectReason`] and never written. Then:
//! - [`CommandKind::StartEpisode`] (outside an episode) opens
//!   `<dir>/<robot>_<UTC start, YYYYMMDDTHHMMSSZ>_<task>.mcap.part` and writes the command as the
//!   episode's first message;
//! - [`CommandKind::StopEpisode`] writes the command, the `vca_episode` metadata record (see
//!   [`EPISODE_METADATA`]), finishes the file and renames it to `.mcap`;
//! - [`CommandKind::DiscardEpisode`] closes and deletes the file;
//! - every other sample is written when an episode is open and dropped otherwise; masks are
//!   also written as mono8 images ([`crate::writer`]).
//!
//! A start during an episode and a stop or discard outside one are ignored (and reported as
//! [`Event::Ignored`]): a stray command never cuts a recording short.
//!
//! **Idle segment.** From the start of an episode until its first `Prompt` the robot waits for
//! the operator; the recorder marks that segment with a metadata record [`IDLE_METADATA`]
//! (`start_ns`, `end_ns`: receive times, ns since the epoch; `ended_by`: `prompt`, or `stop`
//! when no prompt came). It is written when the first prompt arrives (so it survives a later
//! crash) or at the stop. Messages with `log_time` in `[start_ns, end_ns)` are idle timesteps.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use vca_protocol::msg::{CommandKind, EpisodeOutcome, FailureCategory, OperatorCommand};
use vca_protocol::{AnyMessage, DecodeLimits, RejectReason, version};

use crate::error::RecordError;
use crate::writer::{EpisodeWriter, WriterOptions, header_of, stamp_ns};

/// Name of the episode metadata record, written at the stop. Keys: `task_name`,
/// `operator_note`, `operator_id`, `robot`, `config_sha256`, `start_ns`, `end_ns`, `start_utc`,
/// `end_utc`, `outcome` (`success`, `failure`, `aborted`), `failure_category` (`none`,
/// `poor_grasp`, `handover`, `wrong_target`, `placement`, `other`), `first_prompt_ns` (empty
/// when no prompt came), `messages`, `protocol_version`.
pub const EPISODE_METADATA: &str = "vca_episode";
/// Name of the idle-segment metadata record (see the module documentation).
pub const IDLE_METADATA: &str = "vca_idle";

/// Suffix of a file still being written.
pub const PART_SUFFIX: &str = ".mcap.part";

/// What the recorder was given to work with.
#[derive(Debug, Clone)]
pub struct RecorderConfig {
    /// Folder of the episode files (created if missing).
    pub dir: PathBuf,
    /// Robot name (file names and metadata).
    pub robot: String,
    /// SHA-256 of the robot config file, hex.
    pub config_sha256: String,
    /// Chunking of the files.
    pub writer: WriterOptions,
    /// Decoding limits for received payloads.
    pub limits: DecodeLimits,
}

/// Something the recorder did with a sample.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Event {
    /// The sample was written to the open episode.
    Written,
    /// No episode is open: the sample was dropped.
    Dropped,
    /// The sample failed its envelope check or decoding (counted, not written).
    Rejected(RejectReason),
    /// An episode started; its file (`.mcap.part` until it stops).
    Started(PathBuf),
    /// An episode stopped; its finished file.
    Stopped(PathBuf),
    /// An episode was discarded; its file was deleted.
    Discarded(PathBuf),
    /// The idle segment of the open episode ended (its first prompt).
    IdleEnded,
    /// An episode command that does not apply now (start in an episode, stop outside one).
    Ignored(CommandKind),
    /// Writing the open episode failed (disk full, a file-size limit, an I/O error): the episode
    /// is closed without its summary, its file stays `.mcap.part`, readable up to its last
    /// complete chunk ([`crate::recover`]); samples are dropped until the next StartEpisode.
    Abandoned {
        /// The episode's `.mcap.part` file (or the folder, if the file could not be created).
        file: PathBuf,
        /// Samples of the episode handed to the writer before the failure (mask images not
        /// counted); those after the last complete chunk are lost.
        samples: u64,
        /// The write error.
        error: String,
    },
}

#[derive(Debug)]
struct Episode {
    writer: EpisodeWriter,
    part: PathBuf,
    done: PathBuf,
    task_name: String,
    note: String,
    operator_id: String,
    start_ns: u64,
    first_prompt_ns: Option<u64>,
}

/// The recording state machine (see the module documentation).
#[derive(Debug)]
pub struct Recorder {
    config: RecorderConfig,
    episode: Option<Episode>,
    rejected: BTreeMap<&'static str, u64>,
    written: u64,
    dropped: u64,
    /// Samples written into the open episode.
    episode_written: u64,
    /// Episodes ended by a write error.
    abandoned: u64,
}

impl Recorder {
    /// A recorder with no episode open.
    pub fn new(config: RecorderConfig) -> Recorder {
        Recorder {
            config,
            episode: None,
            rejected: BTreeMap::new(),
            written: 0,
            dropped: 0,
            episode_written: 0,
            abandoned: 0,
        }
    }

    /// Episodes ended by a write error ([`Event::Abandoned`]).
    pub fn abandoned(&self) -> u64 {
        self.abandoned
    }

    /// Whether an episode is open.
    pub fn recording(&self) -> bool {
        self.episode.is_some()
    }

    /// The open episode's file, if any.
    pub fn current_file(&self) -> Option<&Path> {
        self.episode.as_ref().map(|e| e.part.as_path())
    }

    /// Rejected samples by reason ([`RejectReason::as_str`]).
    pub fn rejected(&self) -> &BTreeMap<&'static str, u64> {
        &self.rejected
    }

    /// Samples written (mask images not counted) and dropped outside episodes.
    pub fn counts(&self) -> (u64, u64) {
        (self.written, self.dropped)
    }

    /// Takes one received sample: `tag` is the zenoh attachment (None if it had none),
    /// `recv_ns` the receive time in ns since the epoch. A write error of the episode's file
    /// is not an error here: the episode is abandoned ([`Event::Abandoned`]) and the recorder
    /// carries on (the next StartEpisode opens a new file); other errors are returned.
    pub fn handle(
        &mut self,
        key: &str,
        tag: Option<&[u8]>,
        payload: &[u8],
        recv_ns: u64,
    ) -> Result<Event, RecordError> {
        let result = self.handle_inner(key, tag, payload, recv_ns);
        self.abandon_on_storage_error(result)
    }

    /// A storage error ([`RecordError::is_storage`]) of `result` abandons the open episode.
    fn abandon_on_storage_error(
        &mut self,
        result: Result<Event, RecordError>,
    ) -> Result<Event, RecordError> {
        match result {
            Err(e) if e.is_storage() => {
                let file = match self.episode.take() {
                    // Dropping the writer: the MCAP library's attempt to finish the file
                    // fails the same way and is ignored; the file keeps its complete chunks.
                    Some(ep) => ep.part,
                    None => e.path().to_owned(),
                };
                self.abandoned += 1;
                let samples = std::mem::take(&mut self.episode_written);
                // The whole chain: the MCAP library's message alone does not name the cause.
                let mut error = e.to_string();
                let mut cause = std::error::Error::source(&e);
                while let Some(c) = cause {
                    let text = c.to_string();
                    if !error.ends_with(&text) {
                        error = format!("{error}: {text}");
                    }
                    cause = c.source();
                }
                tracing::error!(file = %file.display(), samples, error = %error,
                    "episode abandoned: writing failed; the file stays .mcap.part, readable up \
                     to its last complete chunk");
                Ok(Event::Abandoned {
                    file,
                    samples,
                    error,
                })
            }
            other => other,
        }
    }

    fn handle_inner(
        &mut self,
        key: &str,
        tag: Option<&[u8]>,
        payload: &[u8],
        recv_ns: u64,
    ) -> Result<Event, RecordError> {
        let decoded = version::check_tag(tag.unwrap_or(&[])).and_then(|type_name| {
            AnyMessage::decode(type_name, payload, self.config.limits).map(|m| (type_name, m))
        });
        let (type_name, msg) = match decoded {
            Ok(d) => d,
            Err(e) => {
                let reason = e.reason();
                *self.rejected.entry(reason.as_str()).or_insert(0) += 1;
                tracing::debug!(key, error = %e, "rejected sample");
                return Ok(Event::Rejected(reason));
            }
        };
        match &msg {
            AnyMessage::OperatorCommand(cmd) if cmd.command == CommandKind::StartEpisode => {
                if self.episode.is_some() {
                    return Ok(Event::Ignored(cmd.command));
                }
                let path = self.start(cmd, recv_ns)?;
                self.write(key, type_name, &msg, payload, recv_ns)?;
                Ok(Event::Started(path))
            }
            AnyMessage::OperatorCommand(cmd) if cmd.command == CommandKind::StopEpisode => {
                if self.episode.is_none() {
                    return Ok(Event::Ignored(cmd.command));
                }
                self.write(key, type_name, &msg, payload, recv_ns)?;
                let note = cmd.note.clone();
                self.stop(cmd.outcome, cmd.failure_category, &note, recv_ns)
                    .map(Event::Stopped)
            }
            AnyMessage::OperatorCommand(cmd) if cmd.command == CommandKind::DiscardEpisode => {
                match self.discard()? {
                    Some(p) => Ok(Event::Discarded(p)),
                    None => Ok(Event::Ignored(cmd.command)),
                }
            }
            _ => {
                if self.episode.is_none() {
                    self.dropped += 1;
                    return Ok(Event::Dropped);
                }
                self.write(key, type_name, &msg, payload, recv_ns)?;
                if matches!(msg, AnyMessage::Prompt(_)) {
                    if let Some(ep) = self.episode.as_mut() {
                        if ep.first_prompt_ns.is_none() {
                            ep.first_prompt_ns = Some(recv_ns);
                            let idle = idle_record(ep.start_ns, recv_ns, "prompt");
                            ep.writer.write_metadata(IDLE_METADATA, idle)?;
                            return Ok(Event::IdleEnded);
                        }
                    }
                }
                Ok(Event::Written)
            }
        }
    }

    fn write(
        &mut self,
        key: &str,
        type_name: &str,
        msg: &AnyMessage,
        payload: &[u8],
        recv_ns: u64,
    ) -> Result<(), RecordError> {
        let Some(ep) = self.episode.as_mut() else {
            return Ok(());
        };
        let stamp = stamp_ns(header_of(msg));
        ep.writer
            .write_raw(key, type_name, payload, recv_ns, stamp)?;
        if let AnyMessage::Masks(m) = msg {
            ep.writer.write_mask_images(key, m, recv_ns)?;
        }
        self.written += 1;
        self.episode_written += 1;
        Ok(())
    }

    fn start(&mut self, cmd: &OperatorCommand, recv_ns: u64) -> Result<PathBuf, RecordError> {
        let dir = &self.config.dir;
        std::fs::create_dir_all(dir).map_err(|e| RecordError::io(dir, e))?;
        let stem = format!(
            "{}_{}_{}",
            sanitize(&self.config.robot),
            utc_compact(recv_ns),
            sanitize(&cmd.task_name)
        );
        let mut n = 0;
        let (part, done) = loop {
            let base = if n == 0 {
                stem.clone()
            } else {
                format!("{stem}_{n}")
            };
            let part = dir.join(format!("{base}{PART_SUFFIX}"));
            let done = dir.join(format!("{base}.mcap"));
            if !part.exists() && !done.exists() {
                break (part, done);
            }
            n += 1;
        };
        let writer = EpisodeWriter::create(&part, self.config.writer)?;
        self.episode_written = 0;
        tracing::info!(file = %part.display(), task = %cmd.task_name, "episode started");
        self.episode = Some(Episode {
            writer,
            part: part.clone(),
            done,
            task_name: cmd.task_name.clone(),
            note: cmd.note.clone(),
            operator_id: cmd.operator_id.clone(),
            start_ns: recv_ns,
            first_prompt_ns: None,
        });
        Ok(part)
    }

    /// Stops the open episode with `outcome` (the note is appended to the start's note):
    /// writes the metadata, finishes the file and renames it to `.mcap`. Returns the file;
    /// [`RecordError::NoEpisode`] when none is open.
    pub fn stop(
        &mut self,
        outcome: EpisodeOutcome,
        failure: FailureCategory,
        note: &str,
        end_ns: u64,
    ) -> Result<PathBuf, RecordError> {
        // The episode stays open until its file is finished, so that a write error on the way
        // abandons it ([`Event::Abandoned`]) like one in the middle.
        let Some(ep) = self.episode.as_mut() else {
            return Err(RecordError::NoEpisode);
        };
        if ep.first_prompt_ns.is_none() {
            ep.writer
                .write_metadata(IDLE_METADATA, idle_record(ep.start_ns, end_ns, "stop"))?;
        }
        let note = match (ep.note.is_empty(), note.is_empty()) {
            (_, true) => ep.note.clone(),
            (true, false) => note.to_owned(),
            (false, false) => format!("{}\n{note}", ep.note),
        };
        let meta: BTreeMap<String, String> = [
            ("task_name", ep.task_name.clone()),
            ("operator_note", note),
            ("operator_id", ep.operator_id.clone()),
            ("robot", self.config.robot.clone()),
            ("config_sha256", self.config.config_sha256.clone()),
            ("start_ns", ep.start_ns.to_string()),
            ("end_ns", end_ns.to_string()),
            ("start_utc", utc_compact(ep.start_ns)),
            ("end_utc", utc_compact(end_ns)),
            ("outcome", outcome_name(outcome).to_owned()),
            ("failure_category", failure_name(failure).to_owned()),
            (
                "first_prompt_ns",
                ep.first_prompt_ns
                    .map(|t| t.to_string())
                    .unwrap_or_default(),
            ),
            ("messages", ep.writer.messages().to_string()),
            (
                "protocol_version",
                vca_protocol::PROTOCOL_VERSION.to_string(),
            ),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_owned(), v))
        .collect();
        ep.writer.write_metadata(EPISODE_METADATA, meta)?;
        let Some(ep) = self.episode.take() else {
            return Err(RecordError::NoEpisode);
        };
        self.episode_written = 0;
        let part = ep.writer.finish()?;
        std::fs::rename(&part, &ep.done).map_err(|e| RecordError::io(&part, e))?;
        tracing::info!(file = %ep.done.display(), outcome = outcome_name(outcome), "episode stopped");
        Ok(ep.done)
    }

    /// Closes the open episode and deletes its file; returns the deleted file (None when no
    /// episode was open).
    pub fn discard(&mut self) -> Result<Option<PathBuf>, RecordError> {
        let Some(ep) = self.episode.take() else {
            return Ok(None);
        };
        let part = ep.writer.finish()?;
        std::fs::remove_file(&part).map_err(|e| RecordError::io(&part, e))?;
        tracing::info!(file = %part.display(), "episode discarded");
        Ok(Some(part))
    }

    /// Completes the open episode's chunk when its time bound has passed (call it about once a
    /// second, so that a quiet bus does not keep messages in memory). Returns
    /// [`Event::Abandoned`] when that write failed, else `None`.
    pub fn tick(&mut self) -> Result<Option<Event>, RecordError> {
        let result = match self.episode.as_mut() {
            Some(ep) => ep.writer.tick().map(|()| Event::Written),
            None => return Ok(None),
        };
        match self.abandon_on_storage_error(result)? {
            e @ Event::Abandoned { .. } => Ok(Some(e)),
            _ => Ok(None),
        }
    }

    /// Shutdown: finishes an open episode as aborted; returns its file (None when none was open,
    /// or when finishing it failed: then it is abandoned, see [`Event::Abandoned`]).
    pub fn shutdown(&mut self, now_ns: u64) -> Result<Option<PathBuf>, RecordError> {
        if self.episode.is_none() {
            return Ok(None);
        }
        match self.stop(
            EpisodeOutcome::Aborted,
            FailureCategory::None,
            "recorder shut down",
            now_ns,
        ) {
            Ok(p) => Ok(Some(p)),
            // Abandoned (logged): the file stays `.mcap.part`.
            Err(e) if e.is_storage() => self.abandon_on_storage_error(Err(e)).map(|_| None),
            Err(e) => Err(e),
        }
    }
}

fn idle_record(start_ns: u64, end_ns: u64, ended_by: &str) -> BTreeMap<String, String> {
    BTreeMap::from([
        ("start_ns".to_owned(), start_ns.to_string()),
        ("end_ns".to_owned(), end_ns.to_string()),
        ("ended_by".to_owned(), ended_by.to_owned()),
    ])
}

/// The metadata spelling of an outcome.
pub fn outcome_name(o: EpisodeOutcome) -> &'static str {
    match o {
        EpisodeOutcome::None => "none",
        EpisodeOutcome::Success => "success",
        EpisodeOutcome::Failure => "failure",
        EpisodeOutcome::Aborted => "aborted",
    }
}

/// The metadata spelling of a failure category.
pub fn failure_name(f: FailureCategory) -> &'static str {
    match f {
        FailureCategory::None => "none",
        FailureCategory::PoorGrasp => "poor_grasp",
        FailureCategory::Handover => "handover",
        FailureCategory::WrongTarget => "wrong_target",
        FailureCategory::Placement => "placement",
        FailureCategory::Other => "other",
    }
}

/// `name` with every character outside `A-Z a-z 0-9 _ -` replaced by `_` (at most 64).
fn sanitize(name: &str) -> String {
    name.trim()
        .chars()
        .take(64)
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '_' || c == '-' {
                c
            } else {
                '_'
            }
        })
        .collect()
}

/// `YYYYMMDDTHHMMSSZ` of a time in ns since the epoch (UTC).
pub fn utc_compact(ns: u64) -> String {
    let secs = ns / 1_000_000_000;
    let days = i64::try_from(secs / 86_400).unwrap_or(i64::MAX);
    let rem = secs % 86_400;
    // Civil date from days since 1970-01-01 (H. Hinnant's algorithm).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!(
        "{y:04}{m:02}{d:02}T{:02}{:02}{:02}Z",
        rem / 3600,
        rem % 3600 / 60,
        rem % 60
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use vca_protocol::msg::{Header, Prompt, Time};
    use vca_protocol::sample;

    fn recorder(dir: &Path) -> Recorder {
        Recorder::new(RecorderConfig {
            dir: dir.to_owned(),
            robot: "bot".into(),
            config_sha256: "abc".into(),
            writer: WriterOptions::default(),
            limits: DecodeLimits::DEFAULT,
        })
    }

    fn cmd(kind: CommandKind, task: &str) -> AnyMessage {
        OperatorCommand {
            header: Header::new(Time { sec: 1, nanosec: 0 }, "console"),
            command: kind,
            task_name: task.into(),
            outcome: if kind == CommandKind::StopEpisode {
                EpisodeOutcome::Success
            } else {
                EpisodeOutcome::None
            },
            ..OperatorCommand::default()
        }
        .into()
    }

    fn feed(rec: &mut Recorder, msg: &AnyMessage, t: u64) -> Event {
        let tag = version::tag(msg.type_name());
        rec.handle("vca/bot/x", Some(&tag), &msg.encode().unwrap(), t)
            .unwrap()
    }

    fn files(dir: &Path) -> Vec<String> {
        let mut v: Vec<String> = std::fs::read_dir(dir)
            .map(|r| {
                r.map(|e| e.unwrap().file_name().into_string().unwrap())
                    .collect()
            })
            .unwrap_or_default();
        v.sort();
        v
    }

    const T0: u64 = 1_765_650_000_000_000_000;

    #[test]
    fn start_stop_names_and_renames_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let mut rec = recorder(dir.path());
        let img = sample::all().remove(0);
        assert_eq!(feed(&mut rec, &img, T0), Event::Dropped);
        assert!(files(dir.path()).is_empty());
        let Event::Started(part) = feed(&mut rec, &cmd(CommandKind::StartEpisode, "pick a/b"), T0)
        else {
            panic!("no start")
        };
        assert_eq!(
            part.file_name().unwrap(),
            "bot_20251213T182000Z_pick_a_b.mcap.part"
        );
        assert!(rec.recording());
        assert_eq!(feed(&mut rec, &img, T0 + 1), Event::Written);
        let Event::Stopped(done) = feed(&mut rec, &cmd(CommandKind::StopEpisode, ""), T0 + 2)
        else {
            panic!("no stop")
        };
        assert!(!rec.recording());
        assert_eq!(files(dir.path()), ["bot_20251213T182000Z_pick_a_b.mcap"]);
        assert_eq!(done, dir.path().join("bot_20251213T182000Z_pick_a_b.mcap"));
        assert_eq!(rec.counts(), (3, 1));
        // The same second again: a new name, not an overwrite.
        let Event::Started(again) = feed(&mut rec, &cmd(CommandKind::StartEpisode, "pick a/b"), T0)
        else {
            panic!("no start")
        };
        assert_eq!(
            again.file_name().unwrap(),
            "bot_20251213T182000Z_pick_a_b_1.mcap.part"
        );
    }

    #[test]
    fn discard_deletes_and_stray_commands_are_ignored() {
        let dir = tempfile::tempdir().unwrap();
        let mut rec = recorder(dir.path());
        assert_eq!(
            feed(&mut rec, &cmd(CommandKind::StopEpisode, ""), T0),
            Event::Ignored(CommandKind::StopEpisode)
        );
        assert_eq!(
            feed(&mut rec, &cmd(CommandKind::DiscardEpisode, ""), T0),
            Event::Ignored(CommandKind::DiscardEpisode)
        );
        assert!(matches!(
            feed(&mut rec, &cmd(CommandKind::StartEpisode, "t"), T0),
            Event::Started(_)
        ));
        assert_eq!(
            feed(&mut rec, &cmd(CommandKind::StartEpisode, "other"), T0),
            Event::Ignored(CommandKind::StartEpisode)
        );
        assert_eq!(files(dir.path()).len(), 1);
        assert!(matches!(
            feed(&mut rec, &cmd(CommandKind::DiscardEpisode, ""), T0),
            Event::Discarded(_)
        ));
        assert!(files(dir.path()).is_empty());
        assert!(!rec.recording());
    }

    #[test]
    fn bad_samples_are_counted_and_never_written() {
        let dir = tempfile::tempdir().unwrap();
        let mut rec = recorder(dir.path());
        feed(&mut rec, &cmd(CommandKind::StartEpisode, "t"), T0);
        let msg = sample::all().remove(0);
        let payload = msg.encode().unwrap();
        let tag = version::tag(msg.type_name());
        let r = |rec: &mut Recorder, tag: Option<&[u8]>, p: &[u8]| {
            rec.handle("vca/bot/camera/head", tag, p, T0).unwrap()
        };
        assert_eq!(
            r(&mut rec, None, &payload),
            Event::Rejected(RejectReason::UnknownVersion)
        );
        assert_eq!(
            r(&mut rec, Some(b"vc\x07\x00sensor_msgs/msg/Image"), &payload),
            Event::Rejected(RejectReason::UnknownVersion)
        );
        assert!(matches!(
            r(&mut rec, Some(&tag), &payload[..payload.len() - 3]),
            Event::Rejected(_)
        ));
        assert!(matches!(
            r(&mut rec, Some(&version::tag("vca_msgs/msg/Nope")), &payload),
            Event::Rejected(_)
        ));
        assert_eq!(rec.rejected().values().sum::<u64>(), 4);
        assert_eq!(rec.counts(), (1, 0), "only the start was written");
        let done = rec
            .stop(EpisodeOutcome::Aborted, FailureCategory::None, "", T0 + 5)
            .unwrap();
        let got = crate::recover(&done).unwrap();
        assert_eq!(got.messages.len(), 1);
        assert_eq!(got.stopped, None);
    }

    #[test]
    fn idle_ends_at_the_first_prompt() {
        let dir = tempfile::tempdir().unwrap();
        let mut rec = recorder(dir.path());
        let prompt: AnyMessage = Prompt {
            header: Header::new(Time::default(), "head"),
            ..sample::all()
                .into_iter()
                .find_map(|m| match m {
                    AnyMessage::Prompt(p) => Some(p),
                    _ => None,
                })
                .unwrap()
        }
        .into();
        // A prompt outside an episode does not count.
        assert_eq!(feed(&mut rec, &prompt, T0), Event::Dropped);
        feed(&mut rec, &cmd(CommandKind::StartEpisode, "t"), T0 + 10);
        assert_eq!(
            feed(&mut rec, &sample::all().remove(0), T0 + 20),
            Event::Written
        );
        assert_eq!(feed(&mut rec, &prompt, T0 + 30), Event::IdleEnded);
        assert_eq!(feed(&mut rec, &prompt, T0 + 40), Event::Written);
        let done = rec.shutdown(T0 + 50).unwrap().unwrap();
        let got = crate::recover(&done).unwrap();
        let meta: BTreeMap<_, _> = got.metadata.into_iter().collect();
        assert_eq!(meta[IDLE_METADATA]["start_ns"], (T0 + 10).to_string());
        assert_eq!(meta[IDLE_METADATA]["end_ns"], (T0 + 30).to_string());
        assert_eq!(meta[IDLE_METADATA]["ended_by"], "prompt");
        let ep = &meta[EPISODE_METADATA];
        assert_eq!(ep["outcome"], "aborted");
        assert_eq!(ep["first_prompt_ns"], (T0 + 30).to_string());
        assert_eq!(ep["operator_note"], "recorder shut down");
        assert_eq!(rec.shutdown(T0 + 60).unwrap(), None);
        assert!(matches!(
            rec.stop(EpisodeOutcome::Success, FailureCategory::None, "", T0),
            Err(RecordError::NoEpisode)
        ));
    }

    #[test]
    fn utc_names() {
        assert_eq!(utc_compact(1_765_650_000_000_000_000), "20251213T182000Z");
        assert_eq!(
            utc_compact((951_782_400 + 86_399) * 1_000_000_000),
            "20000229T235959Z"
        );
        assert_eq!(utc_compact(0), "19700101T000000Z");
        assert_eq!(sanitize(" a b/c-d_é "), "a_b_c-d__");
    }
}
