//! Helpers the recorder's integration tests share.

#![allow(dead_code, unreachable_pub)]

use std::path::{Path, PathBuf};

use vca_protocol::msg::*;
use vca_protocol::{AnyMessage, DecodeLimits, Keys, sample, version};
use vca_recorder::{RecorderConfig, WriterOptions};

pub const ROBOT: &str = "testbot";

/// A recorder config writing into `dir`.
pub fn config(dir: &Path, writer: WriterOptions) -> RecorderConfig {
    RecorderConfig {
        dir: dir.to_owned(),
        robot: ROBOT.into(),
        config_sha256: "00ff".into(),
        writer,
        limits: DecodeLimits::DEFAULT,
    }
}

/// The envelope tag and CDR payload of `msg`, as a publisher sends them.
pub fn wire(msg: &AnyMessage) -> (Vec<u8>, Vec<u8>) {
    (version::tag(msg.type_name()), msg.encode().unwrap())
}

/// An operator command of kind `command`.
pub fn command(command: CommandKind, task: &str) -> AnyMessage {
    let failure = command == CommandKind::StopEpisode;
    OperatorCommand {
        header: Header::new(Time::now(), "console"),
        seq: 1,
        operator_id: "op".into(),
        command,
        class_id: 0,
        task_name: task.into(),
        outcome: if failure {
            EpisodeOutcome::Failure
        } else {
            EpisodeOutcome::None
        },
        failure_category: if failure {
            FailureCategory::Handover
        } else {
            FailureCategory::None
        },
        note: if command == CommandKind::StartEpisode {
            "first try".into()
        } else {
            String::new()
        },
    }
    .into()
}

/// The key each sample message travels on.
pub fn key_of(keys: &Keys, msg: &AnyMessage) -> String {
    match msg {
        AnyMessage::Image(m) => keys.camera(&m.header.frame_id).unwrap(),
        AnyMessage::CompressedImage(m) => keys.camera(&m.header.frame_id).unwrap(),
        AnyMessage::JointState(_) => keys.joints(),
        AnyMessage::Proprio(_) => keys.proprio(),
        AnyMessage::Action(_) => keys.action(),
        AnyMessage::ActionChunk(_) => keys.chunk(),
        AnyMessage::Prompt(_) => keys.prompt(),
        AnyMessage::Masks(_) => keys.masks(),
        AnyMessage::RtStatus(_) => keys.status(),
        AnyMessage::OperatorCommand(_) => keys.command(),
        AnyMessage::WorkerHealth(_) => keys.worker_health(),
    }
}

/// The synthetic episode body: every sample message (no commands), the prompt last so that
/// the first half is idle, repeated `rounds` times.
pub fn episode_body(rounds: usize) -> Vec<AnyMessage> {
    let all: Vec<AnyMessage> = sample::all()
        .into_iter()
        .filter(|m| !matches!(m, AnyMessage::OperatorCommand(_)))
        .collect();
    let (prompts, rest): (Vec<_>, Vec<_>) = all
        .into_iter()
        .partition(|m| matches!(m, AnyMessage::Prompt(_)));
    let mut out = Vec::new();
    for _ in 0..rounds {
        out.extend(rest.iter().cloned());
        if out.len() == rest.len() {
            out.extend(prompts.iter().cloned());
        }
    }
    out
}

/// The only `.mcap` file in `dir`.
pub fn only_mcap(dir: &Path) -> PathBuf {
    let files: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "mcap"))
        .collect();
    assert_eq!(files.len(), 1, "{files:?}");
    files.into_iter().next().unwrap()
}

/// One message the recorder was given, as it should come back.
#[derive(Debug, Clone)]
pub struct Sent {
    pub topic: String,
    pub msg: AnyMessage,
    pub log_time: u64,
}

/// Records a synthetic episode into `dir` through the [`vca_recorder::Recorder`]: a start, a
/// few samples outside it (dropped), the [`episode_body`] with receive times 1 ms apart, and a
/// stop with a failure outcome. Returns the file and what was written, in order.
pub fn record_episode(dir: &Path, rounds: usize) -> (PathBuf, Vec<Sent>) {
    use vca_recorder::{Event, Recorder};
    let keys = Keys::new(ROBOT).unwrap();
    let mut rec = Recorder::new(config(dir, WriterOptions::default()));
    let mut t = 1_765_650_000_000_000_000u64;
    let mut sent = Vec::new();
    let feed = |rec: &mut Recorder, msg: &AnyMessage, t: u64| {
        let (tag, payload) = wire(msg);
        rec.handle(&key_of(&keys, msg), Some(&tag), &payload, t)
            .unwrap()
    };
    let before = sample::all().remove(0);
    assert_eq!(feed(&mut rec, &before, t), Event::Dropped);
    let start = command(CommandKind::StartEpisode, "pick cube");
    t += 1_000_000;
    assert!(matches!(feed(&mut rec, &start, t), Event::Started(_)));
    sent.push(Sent {
        topic: keys.command(),
        msg: start,
        log_time: t,
    });
    for msg in episode_body(rounds) {
        t += 1_000_000;
        let ev = feed(&mut rec, &msg, t);
        assert!(matches!(ev, Event::Written | Event::IdleEnded), "{ev:?}");
        sent.push(Sent {
            topic: key_of(&keys, &msg),
            msg,
            log_time: t,
        });
    }
    let stop = command(CommandKind::StopEpisode, "");
    t += 1_000_000;
    let Event::Stopped(path) = feed(&mut rec, &stop, t) else {
        panic!("stop did not finish the episode");
    };
    sent.push(Sent {
        topic: keys.command(),
        msg: stop,
        log_time: t,
    });
    (path, sent)
}
