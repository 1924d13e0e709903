//! The JSON messages between the page and the server (text WebSocket messages), and their
//! conversion into bus messages. Conversions are pure functions, checked here before anything
//! reaches the bus.
//!
//! Page to server: `{"t": "presence"}`, `{"t": "view", ...}`, `{"t": "prompt", ...}`,
//! `{"t": "command", ...}` ([`FromPage`]). Presence, prompts and commands are *control messages*:
//! each one is checked against the console's token when one is required ([`crate::auth`]).
//! Server to page: see [`crate::session`].

use serde::Deserialize;
use vca_protocol::msg::{
    CommandKind, EpisodeOutcome, FailureCategory, Header, OperatorCommand, Prompt, PromptKind,
    PromptPoint, Time,
};

/// A frame stamp as the page received it with the frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
pub struct Stamp {
    /// Whole seconds.
    pub sec: i32,
    /// Nanoseconds, `0..1e9`.
    pub nanosec: u32,
}

/// A point in frame pixels, as the page computed it from the click.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
pub struct PagePoint {
    /// Column, pixels of the frame, `[0, width]`.
    pub x: f32,
    /// Row, pixels of the frame, `[0, height]`.
    pub y: f32,
    /// Click (`true`) or shift-click (`false`).
    pub positive: bool,
}

/// What a prompt does, as the page names it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PageKind {
    /// Points.
    Points,
    /// A box (maybe refined by points).
    Box,
    /// Forget the class.
    Reset,
}

/// A prompt from the page.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct PagePrompt {
    /// The camera whose frame was clicked.
    pub camera: String,
    /// The stamp of the frame shown when the operator clicked.
    pub stamp: Stamp,
    /// Class, `0..classes`.
    pub class_id: u8,
    /// What the prompt does.
    pub kind: PageKind,
    /// Points in frame pixels.
    #[serde(default)]
    pub points: Vec<PagePoint>,
    /// `[x0, y0, x1, y1]` in frame pixels for a box.
    #[serde(default, rename = "box")]
    pub box_xyxy: Option<[f32; 4]>,
}

/// A robot or recording command from the page.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct PageCommand {
    /// `enable`, `disable`, `home`, `estop`, `clear_fault`, `select_class`, `start_episode`,
    /// `stop_episode`, `discard_episode`.
    pub command: String,
    /// For `select_class`.
    #[serde(default)]
    pub class_id: u8,
    /// For `start_episode`.
    #[serde(default)]
    pub task_name: String,
    /// For `stop_episode`: `success`, `failure`, `aborted`.
    #[serde(default)]
    pub outcome: String,
    /// For a failed episode: `poor_grasp`, `handover`, `wrong_target`, `placement`, `other`.
    #[serde(default)]
    pub failure_category: String,
    /// Free text recorded with the episode.
    #[serde(default)]
    pub note: String,
}

/// A message from the page.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(tag = "t", rename_all = "snake_case")]
pub enum FromPage {
    /// The operator is at the page (sent a few times a second while the page is visible).
    Presence,
    /// Show this camera.
    View {
        /// Camera name.
        camera: String,
    },
    /// A prompt.
    Prompt(PagePrompt),
    /// A command.
    Command(PageCommand),
}

impl FromPage {
    /// Whether this message acts on the robot (and so needs the token when one is required).
    pub fn is_control(&self) -> bool {
        !matches!(self, FromPage::View { .. })
    }
}

/// Why the console refused a page message (sent back to the page, counted, logged).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum Refusal {
    /// A control message without a valid token.
    #[error("not authorised: this console requires its token for control")]
    Unauthorised,
    /// Not JSON, or not one of the known messages.
    #[error("malformed message: {0}")]
    Malformed(String),
    /// A prompt for a class past the configured count.
    #[error("class {class} is not one of the {classes} classes")]
    Class {
        /// The class asked for.
        class: u8,
        /// Configured class count.
        classes: u8,
    },
    /// A prompt for a camera that has shown no frame yet.
    #[error("camera {0:?} has shown no frame")]
    NoFrame(String),
    /// A point or box outside the frame, or a prompt without what its kind needs.
    #[error("invalid prompt: {0}")]
    Prompt(&'static str),
    /// An unknown command, outcome or category, or a missing task name.
    #[error("invalid command: {0}")]
    Command(String),
    /// The bus refused the message (validation or a closed session): nothing was sent.
    #[error("not sent: {0}")]
    Bus(String),
}

/// Converts a page prompt into the bus message. `frame_size` is the (width, height) of the
/// camera's newest frame, `None` when it has none; `seq` the console's next prompt number.
/// Coordinates must lie inside `[0, width] x [0, height]` (the page clamps at the edges).
pub fn to_prompt(
    p: &PagePrompt,
    frame_size: Option<(u32, u32)>,
    classes: u8,
    seq: u64,
) -> Result<Prompt, Refusal> {
    if p.class_id >= classes {
        return Err(Refusal::Class {
            class: p.class_id,
            classes,
        });
    }
    let (w, h) = frame_size.ok_or_else(|| Refusal::NoFrame(p.camera.clone()))?;
    let (w, h) = (w as f32, h as f32);
    let inside = |x: f32, y: f32| {
        x.is_finite() && y.is_finite() && (0.0..=w).contains(&x) && (0.0..=h).contains(&y)
    };
    if p.stamp.nanosec >= 1_000_000_000 {
        return Err(Refusal::Prompt("stamp nanoseconds past 1e9"));
    }
    if p.points.iter().any(|q| !inside(q.x, q.y)) {
        return Err(Refusal::Prompt("point outside the frame"));
    }
    let mut box_xyxy = [0.0; 4];
    match p.kind {
        PageKind::Points if p.points.is_empty() => {
            return Err(Refusal::Prompt("a points prompt needs a point"));
        }
        PageKind::Box => {
            let b = p
                .box_xyxy
                .ok_or(Refusal::Prompt("a box prompt needs a box"))?;
            if !(inside(b[0], b[1]) && inside(b[2], b[3]) && b[0] < b[2] && b[1] < b[3]) {
                return Err(Refusal::Prompt("box outside the frame or empty"));
            }
            box_xyxy = b;
        }
        PageKind::Reset if !p.points.is_empty() => {
            return Err(Refusal::Prompt("a reset carries no points"));
        }
        _ => {}
    }
    Ok(Prompt {
        header: Header::new(
            Time {
                sec: p.stamp.sec,
                nanosec: p.stamp.nanosec,
            },
            p.camera.clone(),
        ),
        seq,
        class_id: p.class_id,
        kind: match p.kind {
            PageKind::Points => PromptKind::Points,
            PageKind::Box => PromptKind::Box,
            PageKind::Reset => PromptKind::Reset,
        },
        points: p
            .points
            .iter()
            .map(|q| PromptPoint {
                x: q.x,
                y: q.y,
                positive: q.positive,
            })
            .collect(),
        box_xyxy,
    })
}

/// Converts a page command into the bus message, stamped `now`, from console `operator_id`.
/// `classes` bounds `select_class`.
pub fn to_command(
    c: &PageCommand,
    operator_id: &str,
    classes: u8,
    seq: u64,
    now: Time,
) -> Result<OperatorCommand, Refusal> {
    let command = match c.command.as_str() {
        "enable" => CommandKind::Enable,
        "disable" => CommandKind::Disable,
        "home" => CommandKind::Home,
        "estop" => CommandKind::EStop,
        "clear_fault" => CommandKind::ClearFault,
        "select_class" => CommandKind::SelectClass,
        "start_episode" => CommandKind::StartEpisode,
        "stop_episode" => CommandKind::StopEpisode,
        "discard_episode" => CommandKind::DiscardEpisode,
        "handover_begin" => CommandKind::HandoverBegin,
        "handover_end" => CommandKind::HandoverEnd,
        other => return Err(Refusal::Command(format!("unknown command {other:?}"))),
    };
    let mut msg = heartbeat(operator_id, seq, now);
    msg.command = command;
    match command {
        CommandKind::SelectClass => {
            if c.class_id >= classes {
                return Err(Refusal::Class {
                    class: c.class_id,
                    classes,
                });
            }
            msg.class_id = c.class_id;
        }
        CommandKind::StartEpisode => {
            let name = c.task_name.trim();
            if name.is_empty() {
                return Err(Refusal::Command("start episode needs a task name".into()));
            }
            msg.task_name = name.to_owned();
        }
        CommandKind::StopEpisode => {
            msg.outcome = match c.outcome.as_str() {
                "success" => EpisodeOutcome::Success,
                "failure" => EpisodeOutcome::Failure,
                "aborted" => EpisodeOutcome::Aborted,
                other => return Err(Refusal::Command(format!("unknown outcome {other:?}"))),
            };
            if msg.outcome == EpisodeOutcome::Failure {
                msg.failure_category = match c.failure_category.as_str() {
                    "poor_grasp" => FailureCategory::PoorGrasp,
                    "handover" => FailureCategory::Handover,
                    "wrong_target" => FailureCategory::WrongTarget,
                    "placement" => FailureCategory::Placement,
                    "other" | "" => FailureCategory::Other,
                    other => {
                        return Err(Refusal::Command(format!("unknown category {other:?}")));
                    }
                };
            }
            msg.note = c.note.clone();
        }
        _ => {}
    }
    Ok(msg)
}

/// The operator-presence heartbeat rt-core's watchdog waits for.
pub fn heartbeat(operator_id: &str, seq: u64, now: Time) -> OperatorCommand {
    OperatorCommand {
        header: Header::new(now, operator_id),
        seq,
        operator_id: operator_id.to_owned(),
        command: CommandKind::Heartbeat,
        ..OperatorCommand::default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use vca_protocol::{Message, encode};

    fn parse(s: &str) -> FromPage {
        serde_json::from_str(s).unwrap()
    }

    #[test]
    fn page_messages_parse() {
        assert_eq!(parse(r#"{"t":"presence"}"#), FromPage::Presence);
        assert!(!parse(r#"{"t":"view","camera":"wrist"}"#).is_control());
        let FromPage::Prompt(p) = parse(
            r#"{"t":"prompt","camera":"head","stamp":{"sec":5,"nanosec":6},"class_id":2,
                "kind":"box","points":[],"box":[1,2,30,40]}"#,
        ) else {
            panic!("not a prompt")
        };
        let msg = to_prompt(&p, Some((640, 480)), 4, 9).unwrap();
        assert_eq!(msg.kind, PromptKind::Box);
        assert_eq!(msg.box_xyxy, [1.0, 2.0, 30.0, 40.0]);
        assert_eq!(msg.header.stamp, Time { sec: 5, nanosec: 6 });
        assert_eq!(msg.header.frame_id, "head");
        assert_eq!((msg.seq, msg.class_id), (9, 2));
        msg.validate().unwrap();
        assert!(serde_json::from_str::<FromPage>(r#"{"t":"reboot"}"#).is_err());
    }

    fn points(pts: &[(f32, f32, bool)]) -> PagePrompt {
        PagePrompt {
            camera: "head".into(),
            stamp: Stamp { sec: 1, nanosec: 0 },
            class_id: 0,
            kind: PageKind::Points,
            points: pts
                .iter()
                .map(|&(x, y, positive)| PagePoint { x, y, positive })
                .collect(),
            box_xyxy: None,
        }
    }

    #[test]
    fn prompts_outside_the_frame_or_class_range_are_refused() {
        let ok = points(&[(0.0, 0.0, true), (640.0, 480.0, false)]);
        let m = to_prompt(&ok, Some((640, 480)), 4, 1).unwrap();
        assert!(encode(&m).is_ok());
        assert!(!m.points[1].positive);
        for bad in [(-0.1, 1.0), (640.1, 1.0), (1.0, 480.5), (f32::NAN, 1.0)] {
            let p = points(&[(bad.0, bad.1, true)]);
            assert!(matches!(
                to_prompt(&p, Some((640, 480)), 4, 1),
                Err(Refusal::Prompt(_))
            ));
        }
        assert_eq!(
            to_prompt(&points(&[]), Some((640, 480)), 4, 1),
            Err(Refusal::Prompt("a points prompt needs a point"))
        );
        assert!(matches!(
            to_prompt(&ok, None, 4, 1),
            Err(Refusal::NoFrame(_))
        ));
        let mut c4 = ok.clone();
        c4.class_id = 4;
        assert_eq!(
            to_prompt(&c4, Some((640, 480)), 4, 1),
            Err(Refusal::Class {
                class: 4,
                classes: 4
            })
        );
        let mut inverted = ok.clone();
        inverted.kind = PageKind::Box;
        inverted.box_xyxy = Some([50.0, 10.0, 40.0, 20.0]);
        assert!(to_prompt(&inverted, Some((640, 480)), 4, 1).is_err());
        let mut reset = points(&[]);
        reset.kind = PageKind::Reset;
        let r = to_prompt(&reset, Some((640, 480)), 4, 1).unwrap();
        assert_eq!(r.kind, PromptKind::Reset);
        assert!(encode(&r).is_ok());
    }

    fn cmd(command: &str) -> PageCommand {
        PageCommand {
            command: command.into(),
            class_id: 0,
            task_name: String::new(),
            outcome: String::new(),
            failure_category: String::new(),
            note: String::new(),
        }
    }

    #[test]
    fn commands_map_to_their_kinds_and_are_valid() {
        for (name, kind) in [
            ("enable", CommandKind::Enable),
            ("disable", CommandKind::Disable),
            ("home", CommandKind::Home),
            ("estop", CommandKind::EStop),
            ("clear_fault", CommandKind::ClearFault),
            ("discard_episode", CommandKind::DiscardEpisode),
            ("handover_begin", CommandKind::HandoverBegin),
            ("handover_end", CommandKind::HandoverEnd),
        ] {
            let m = to_command(&cmd(name), "console", 4, 3, Time { sec: 1, nanosec: 2 }).unwrap();
            assert_eq!(m.command, kind);
            assert_eq!(m.operator_id, "console");
            assert!(encode(&m).is_ok());
        }
        assert!(to_command(&cmd("start_episode"), "c", 4, 1, Time::now()).is_err());
        let mut start = cmd("start_episode");
        start.task_name = "  pick the red block ".into();
        let m = to_command(&start, "c", 4, 1, Time::now()).unwrap();
        assert_eq!(m.task_name, "pick the red block");
        let mut stop = cmd("stop_episode");
        stop.outcome = "failure".into();
        stop.failure_category = "handover".into();
        let m = to_command(&stop, "c", 4, 1, Time::now()).unwrap();
        assert_eq!(
            (m.outcome, m.failure_category),
            (EpisodeOutcome::Failure, FailureCategory::Handover)
        );
        assert!(encode(&m).is_ok());
        stop.outcome = "success".into();
        let m = to_command(&stop, "c", 4, 1, Time::now()).unwrap();
        assert_eq!(m.failure_category, FailureCategory::None);
        assert!(encode(&m).is_ok());
        let mut sel = cmd("select_class");
        sel.class_id = 9;
        assert!(to_command(&sel, "c", 4, 1, Time::now()).is_err());
        assert!(to_command(&cmd("self_destruct"), "c", 4, 1, Time::now()).is_err());
        let hb = heartbeat("c", 5, Time::now());
        assert_eq!(hb.command, CommandKind::Heartbeat);
        assert!(encode(&hb).is_ok());
    }
}
