//! [`EpisodeIndex`]: one pass over an episode's chunks that keeps what sampling needs and
//! nothing heavy: the proprio and commanded action of every timestep (a few dozen floats each),
//! and for every image and mask message only where it is (chunk, position) and its stamp.
//! Pixels are read on demand.
//!
//! Timesteps are the `Proprio` messages (the policy rate). The action of a timestep is the
//! `Action` message with the same `t_obs` (the commanded target of that tick, and its handover
//! flag); a timestep
//! without one is left out. A timestep is idle when its receive time lies in the episode's
//! `vca_idle` segment.

use std::collections::{BTreeSet, HashMap};
use std::path::Path;

use vca_protocol::msg::{Action, Masks, Proprio};
use vca_protocol::{DecodeLimits, Message};

use super::error::DatasetError;
use super::file::McapFile;
use crate::session::IDLE_METADATA;

/// Where a message is: chunk number and position among the chunk's messages.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MessageRef {
    /// Header stamp (capture time), ns since the epoch.
    pub stamp_ns: u64,
    /// Chunk number (index into the summary's chunk indexes).
    pub chunk: u32,
    /// Position among the chunk's messages.
    pub ordinal: u32,
}

/// One timestep.
#[derive(Debug, Clone, PartialEq)]
pub struct Step {
    /// Proprio header stamp, ns since the epoch (the sample's `t_obs_ns`).
    pub t_obs_ns: u64,
    /// Receive time of the proprio message, ns since the epoch.
    pub log_ns: u64,
    /// Proprio state.
    pub proprio: Vec<f32>,
    /// Commanded action of this tick.
    pub action: Vec<f32>,
    /// Its handover flag (`Action.handover`; `false` in version-2 recordings).
    pub handover: bool,
    /// Whether the timestep lies in the idle segment (before the first prompt).
    pub idle: bool,
}

/// The index of one episode.
#[derive(Debug)]
pub struct EpisodeIndex {
    /// The open file.
    pub file: McapFile,
    /// Timesteps in time order.
    pub steps: Vec<Step>,
    /// Per configured camera, its image messages in stamp order (raw or JPEG).
    pub images: Vec<Vec<MessageRef>>,
    /// Whether each camera's messages are `CompressedImage` (else `Image`), per camera and
    /// message.
    pub compressed: Vec<Vec<bool>>,
    /// Per masked view, its `Masks` messages in stamp order.
    pub masks: Vec<Vec<MessageRef>>,
    /// Per masked view, the class ids present in at least one of its masks.
    pub mask_classes: Vec<BTreeSet<u8>>,
    /// Every camera the episode records (the names after `camera/`), configured or not.
    pub recorded_cameras: BTreeSet<String>,
    /// `Proprio` messages with no `Action` of the same `t_obs` (no timestep: nothing commanded).
    pub unpaired_proprio: usize,
}

/// The part of a topic after `vca/{robot}/`.
fn local_topic(topic: &str) -> &str {
    let mut it = topic.splitn(3, '/');
    match (it.next(), it.next(), it.next()) {
        (Some("vca"), Some(_), Some(rest)) => rest,
        _ => topic,
    }
}

impl EpisodeIndex {
    /// Indexes `path` for the cameras and masked views named.
    pub fn build(
        path: &Path,
        cameras: &[String],
        masked_views: &[String],
        limits: DecodeLimits,
    ) -> Result<EpisodeIndex, DatasetError> {
        let file = McapFile::open(path)?;
        let idle = match file.metadata(IDLE_METADATA)? {
            Some(m) => {
                let get = |k: &str| m.get(k).and_then(|v| v.parse::<u64>().ok());
                get("start_ns").zip(get("end_ns"))
            }
            None => None,
        };
        // Channel id -> (local topic, type name).
        let channels: HashMap<u16, (String, String)> = file
            .summary
            .channels
            .iter()
            .map(|(&id, c)| {
                let ty = c
                    .schema
                    .as_ref()
                    .map(|s| s.name.clone())
                    .unwrap_or_default();
                (id, (local_topic(&c.topic).to_owned(), ty))
            })
            .collect();
        let camera_topics: Vec<String> = cameras.iter().map(|c| format!("camera/{c}")).collect();
        let mut images = vec![Vec::new(); cameras.len()];
        let mut compressed = vec![Vec::new(); cameras.len()];
        let mut masks = vec![Vec::new(); masked_views.len()];
        let mut mask_classes = vec![BTreeSet::new(); masked_views.len()];
        let mut recorded_cameras = BTreeSet::new();
        let mut proprio: Vec<(u64, u64, Proprio)> = Vec::new();
        let mut actions: HashMap<u64, (Vec<f32>, bool)> = HashMap::new();
        let chunk_indexes = file.summary.chunk_indexes.clone();
        for (ci, index) in chunk_indexes.iter().enumerate() {
            let chunk = file.read_chunk(index)?;
            for (ordinal, (channel, log_time, publish_time, data)) in chunk.iter().enumerate() {
                let Some((topic, ty)) = channels.get(channel) else {
                    continue;
                };
                let at = MessageRef {
                    stamp_ns: *publish_time,
                    chunk: ci as u32,
                    ordinal: ordinal as u32,
                };
                let bad = |message: String| DatasetError::BadMessage {
                    file: path.to_owned(),
                    topic: topic.clone(),
                    log_time: *log_time,
                    message,
                };
                if let Some(name) = topic.strip_prefix("camera/") {
                    recorded_cameras.insert(name.to_owned());
                }
                if let Some(c) = camera_topics.iter().position(|t| t == topic) {
                    match ty.as_str() {
                        "sensor_msgs/msg/Image" => compressed[c].push(false),
                        "sensor_msgs/msg/CompressedImage" => compressed[c].push(true),
                        _ => continue,
                    }
                    images[c].push(at);
                } else if topic == "masks" && ty == Masks::DEF.name {
                    let m: Masks =
                        vca_protocol::decode(data, limits).map_err(|e| bad(e.to_string()))?;
                    if let Some(v) = masked_views.iter().position(|v| *v == m.header.frame_id) {
                        masks[v].push(at);
                        mask_classes[v]
                            .extend(m.classes.iter().filter(|c| c.present).map(|c| c.class_id));
                    }
                } else if topic == "proprio" && ty == Proprio::DEF.name {
                    let p: Proprio =
                        vca_protocol::decode(data, limits).map_err(|e| bad(e.to_string()))?;
                    proprio.push((*log_time, *publish_time, p));
                } else if topic == "action" && ty == Action::DEF.name {
                    // Recordings of protocol version 2 have no handover flag yet.
                    let a: Action = vca_protocol::decode(data, limits)
                        .or_else(|e| Action::decode_v2(data, limits).map_err(|_| e))
                        .map_err(|e| bad(e.to_string()))?;
                    actions.insert(a.t_obs, (a.values, a.handover));
                }
            }
        }
        proprio.sort_by_key(|(_, stamp, _)| *stamp);
        let proprio_count = proprio.len();
        let steps: Vec<Step> = proprio
            .into_iter()
            .filter_map(|(log_ns, stamp, p)| {
                let (action, handover) = actions.get(&p.t_obs)?.clone();
                Some(Step {
                    t_obs_ns: stamp,
                    log_ns,
                    proprio: p.state,
                    action,
                    handover,
                    idle: idle.is_some_and(|(s, e)| log_ns >= s && log_ns < e),
                })
            })
            .collect();
        for (refs, flags) in images.iter_mut().zip(compressed.iter_mut()) {
            let mut both: Vec<(MessageRef, bool)> =
                refs.iter().copied().zip(flags.iter().copied()).collect();
            both.sort_by_key(|(r, _)| r.stamp_ns);
            (*refs, *flags) = both.into_iter().unzip();
        }
        for m in &mut masks {
            m.sort_by_key(|r| r.stamp_ns);
        }
        Ok(EpisodeIndex {
            file,
            unpaired_proprio: proprio_count - steps.len(),
            steps,
            images,
            compressed,
            masks,
            mask_classes,
            recorded_cameras,
        })
    }

    /// The newest message of `refs` stamped at or before `t_ns`.
    pub fn latest_at(refs: &[MessageRef], t_ns: u64) -> Option<usize> {
        refs.partition_point(|r| r.stamp_ns <= t_ns).checked_sub(1)
    }
}
