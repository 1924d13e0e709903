//! Every message type, one file per topic family. Field names and order follow the `.msg` text
//! each type exports, so the serde derive is the CDR layout.

mod action;
mod builtin;
mod command;
mod health;
mod masks;
mod prompt;
mod proprio;
mod sensor;
mod status;

pub use action::{Action, ActionChunk, ActionSource, ActionSpace, MAX_ACTION_DIM, MAX_CHUNK_LEN};
pub use builtin::{Header, Time};
pub use command::{CommandKind, EpisodeOutcome, FailureCategory, OperatorCommand};
pub use health::{LatencyStats, NO_CLASS, WorkerHealth, WorkerRole};
pub use masks::{ClassMask, Masks};
pub use prompt::{MAX_CLASSES, Prompt, PromptKind, PromptPoint};
pub use proprio::{ARM_STATE_DIM, MAX_OTHER_STATE_DIM, Proprio, RELATIVE_POSE_DIM, state_dim};
pub use sensor::{CompressedImage, Image, JointState, bytes_per_pixel};
pub use status::{
    BusLoad, EStopSource, JointHealth, LoopStats, RejectionCounters, RtState, RtStatus,
};
