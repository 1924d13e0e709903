//! Typed topics and their quality of service.
//!
//! Each topic of docs/design.md has a constructor in [`topics`] fixing its message type and QoS:
//! - **control** (chunks, prompts, operator commands): reliable, `CongestionControl::Block`
//!   (zenoh's default `Drop` would silently lose them under load), high priority, sent without
//!   batching; subscribers queue every message in order.
//! - **telemetry** (proprio, commanded actions, joint states, status, masks, worker health):
//!   `Drop` under congestion (a newer one follows shortly), data priority; subscribers queue.
//! - **camera frames**: best effort, `Drop`, low priority, batched; subscribers keep only the
//!   newest frame (a busy tracker must never work through a backlog).
//!
//! Over TCP and TLS every zenoh link is reliable; `Block` is what keeps the publisher's queue from
//! dropping.

use std::marker::PhantomData;

use vca_protocol::Keys;
use vca_protocol::Message;
use vca_protocol::keys::InvalidName;
use vca_protocol::msg::*;
use zenoh::qos::{CongestionControl, Priority};

/// How a subscriber buffers messages its owner has not taken yet.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Queue {
    /// Every message, in order, up to this many; beyond that zenoh's receive task waits, and
    /// with it the session's reception of every other topic (for topics whose every message
    /// matters and whose owner drains them: control).
    Fifo(usize),
    /// Only the newest this many; older ones are overwritten (frames).
    Latest(usize),
}

/// Quality of service of a topic.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Qos {
    /// Routing priority.
    pub priority: Priority,
    /// What a publisher does when its link's queue is full.
    pub congestion: CongestionControl,
    /// Send at once, without batching with other messages.
    pub express: bool,
    /// Subscriber-side buffering.
    pub queue: Queue,
}

impl Qos {
    /// Chunks, prompts, commands.
    pub const CONTROL: Qos = Qos {
        priority: Priority::InteractiveHigh,
        congestion: CongestionControl::Block,
        express: true,
        queue: Queue::Fifo(256),
    };
    /// Operator commands: e-stop goes before anything else.
    pub const COMMAND: Qos = Qos {
        priority: Priority::RealTime,
        ..Qos::CONTROL
    };
    /// Proprio, actions, joint states, status, masks, health. The subscriber keeps the newest
    /// 256 (about 5 s of Proprio at 50 Hz): one that is not drained loses its oldest, never
    /// stalls the session (zenoh's FIFO handler blocks the session's reception of every topic
    /// while one FIFO is full).
    pub const TELEMETRY: Qos = Qos {
        priority: Priority::DataHigh,
        congestion: CongestionControl::Drop,
        express: true,
        queue: Queue::Latest(256),
    };
    /// Camera frames.
    pub const FRAMES: Qos = Qos {
        priority: Priority::DataLow,
        congestion: CongestionControl::Drop,
        express: false,
        queue: Queue::Latest(1),
    };
}

/// A key expression carrying messages of type `M` with a given QoS.
#[derive(Debug, Clone)]
pub struct Topic<M> {
    /// The key expression (may contain wildcards for subscribers).
    pub key: String,
    /// Its QoS.
    pub qos: Qos,
    _message: PhantomData<fn() -> M>,
}

impl<M: Message> Topic<M> {
    /// A topic on `key` with `qos`.
    pub fn new(key: impl Into<String>, qos: Qos) -> Topic<M> {
        Topic {
            key: key.into(),
            qos,
            _message: PhantomData,
        }
    }

    /// The same topic with another subscriber queue (e.g. a recorder wants every frame:
    /// `Queue::Fifo(64)`).
    pub fn with_queue(mut self, queue: Queue) -> Topic<M> {
        self.qos.queue = queue;
        self
    }
}

/// The topics of docs/design.md, typed.
pub mod topics {
    use super::*;

    /// Raw frames of camera `name`.
    pub fn camera_raw(keys: &Keys, name: &str) -> Result<Topic<Image>, InvalidName> {
        Ok(Topic::new(keys.camera(name)?, Qos::FRAMES))
    }
    /// JPEG/PNG frames of camera `name`.
    pub fn camera_compressed(
        keys: &Keys,
        name: &str,
    ) -> Result<Topic<CompressedImage>, InvalidName> {
        Ok(Topic::new(keys.camera(name)?, Qos::FRAMES))
    }
    /// Proprio at the policy rate.
    pub fn proprio(keys: &Keys) -> Topic<Proprio> {
        Topic::new(keys.proprio(), Qos::TELEMETRY)
    }
    /// The commanded actions at the policy rate.
    pub fn action(keys: &Keys) -> Topic<Action> {
        Topic::new(keys.action(), Qos::TELEMETRY)
    }
    /// Joint states, servo rate decimated.
    pub fn joints(keys: &Keys) -> Topic<JointState> {
        Topic::new(keys.joints(), Qos::TELEMETRY)
    }
    /// Operator prompts.
    pub fn prompt(keys: &Keys) -> Topic<Prompt> {
        Topic::new(keys.prompt(), Qos::CONTROL)
    }
    /// Tracker masks.
    pub fn masks(keys: &Keys) -> Topic<Masks> {
        Topic::new(keys.masks(), Qos::TELEMETRY)
    }
    /// Policy action chunks.
    pub fn chunk(keys: &Keys) -> Topic<ActionChunk> {
        Topic::new(keys.chunk(), Qos::CONTROL)
    }
    /// rt-core status.
    pub fn status(keys: &Keys) -> Topic<RtStatus> {
        Topic::new(keys.status(), Qos::TELEMETRY)
    }
    /// Operator commands.
    pub fn command(keys: &Keys) -> Topic<OperatorCommand> {
        Topic::new(keys.command(), Qos::COMMAND)
    }
    /// ml-worker health.
    pub fn worker_health(keys: &Keys) -> Topic<WorkerHealth> {
        Topic::new(keys.worker_health(), Qos::TELEMETRY)
    }
    /// Link diagnostics requests (`vca-ping`): chunks, with the control QoS they are timed with.
    pub fn diag_ping(keys: &Keys) -> Topic<ActionChunk> {
        Topic::new(keys.diag_ping(), Qos::CONTROL)
    }
    /// Link diagnostics replies.
    pub fn diag_pong(keys: &Keys) -> Topic<ActionChunk> {
        Topic::new(keys.diag_pong(), Qos::CONTROL)
    }
}
