//! `vca_msgs/msg/WorkerHealth`: the ml-worker's heartbeat and statistics, about once a second.

use serde::{Deserialize, Serialize};

use crate::error::ValidationError;
use crate::message::{Message, MsgDef, check, wire_enum};
use crate::msg::Header;

/// [`WorkerHealth::selected_class`] when no class is selected.
pub const NO_CLASS: u8 = 255;

wire_enum! {
    /// What a worker process runs.
    pub enum WorkerRole {
        /// Tracker only (the paper's mask server for data collection).
        Tracker = 0,
        /// Policy only.
        Policy = 1,
        /// Tracker and policy.
        #[default]
        Both = 2,
    }
}

/// Latency statistics over a recent window, ms.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct LatencyStats {
    /// Median, ms.
    pub p50_ms: f32,
    /// 99th percentile, ms.
    pub p99_ms: f32,
    /// Largest, ms.
    pub max_ms: f32,
    /// Samples in the window (0: no data yet, the other fields are 0).
    pub samples: u32,
}

impl LatencyStats {
    /// Definition of `vca_msgs/msg/LatencyStats`.
    pub const DEF: &'static MsgDef = &MsgDef {
        name: "vca_msgs/msg/LatencyStats",
        text: "# over a recent window, milliseconds\n\
               float32 p50_ms\n\
               float32 p99_ms\n\
               float32 max_ms\n\
               # 0: no data yet\n\
               uint32 samples\n",
        deps: &[],
    };
}

/// The ml-worker's health.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct WorkerHealth {
    /// `stamp`: when the report was assembled; `frame_id`: the worker's host name.
    pub header: Header,
    /// What this process runs.
    pub role: WorkerRole,
    /// Tracker model (config name and checkpoint hash), empty when the role has none.
    pub tracker_model_id: String,
    /// Policy model, empty when the role has none.
    pub policy_model_id: String,
    /// Device the models run on, e.g. `cuda:0 (NVIDIA GeForce RTX 4070 Ti)` or `cpu`.
    pub device: String,
    /// Frame arrival to masks published.
    pub tracker_latency: LatencyStats,
    /// Observation to chunk published.
    pub policy_latency: LatencyStats,
    /// Frames received since start.
    pub frames_received: u64,
    /// Frames dropped because the tracker was busy, since start.
    pub frames_dropped: u64,
    /// Chunks published since start.
    pub chunks_published: u64,
    /// Largest time difference between the frame, mask and Proprio paired for the newest policy
    /// step, ms.
    pub input_skew_ms: f32,
    /// Class driving the policy, [`NO_CLASS`] when none.
    pub selected_class: u8,
    /// What runs in place of a model, empty when nothing does (e.g. `scripted-policy`,
    /// `ground-truth-masks`); the console shows a banner.
    pub fallback: String,
    /// The newest error, empty when none.
    pub last_error: String,
    /// Classes waiting after [`WorkerHealth::selected_class`] in the target queue (`[policy]
    /// targets = "queue"`), in the order they will drive; empty otherwise.
    pub queued_classes: Vec<u8>,
}

impl Message for WorkerHealth {
    const DEF: &'static MsgDef = &MsgDef {
        name: "vca_msgs/msg/WorkerHealth",
        text: "# The ml-worker's heartbeat and statistics.\n\
               uint8 ROLE_TRACKER=0\n\
               uint8 ROLE_POLICY=1\n\
               uint8 ROLE_BOTH=2\n\
               uint8 NO_CLASS=255\n\
               std_msgs/Header header\n\
               uint8 role\n\
               string tracker_model_id\n\
               string policy_model_id\n\
               string device\n\
               vca_msgs/LatencyStats tracker_latency\n\
               vca_msgs/LatencyStats policy_latency\n\
               uint64 frames_received\n\
               uint64 frames_dropped\n\
               uint64 chunks_published\n\
               # ms, between the frame, mask and proprio of the newest policy step\n\
               float32 input_skew_ms\n\
               uint8 selected_class\n\
               # what runs in place of a model, empty when nothing does\n\
               string fallback\n\
               string last_error\n\
               # classes waiting after selected_class in the target queue, in order\n\
               uint8[] queued_classes\n",
        deps: &[Header::DEF, LatencyStats::DEF],
    };

    fn validate(&self) -> Result<(), ValidationError> {
        self.header.validate()?;
        for l in [&self.tracker_latency, &self.policy_latency] {
            check::finite32("WorkerHealth.latency", &[l.p50_ms, l.p99_ms, l.max_ms])?;
        }
        check::finite32("WorkerHealth.input_skew_ms", &[self.input_skew_ms])?;
        if self.selected_class != NO_CLASS {
            check::range(
                "WorkerHealth.selected_class",
                f64::from(self.selected_class),
                0.0,
                f64::from(crate::msg::MAX_CLASSES - 1),
            )?;
        }
        for &c in &self.queued_classes {
            check::range(
                "WorkerHealth.queued_classes",
                f64::from(c),
                0.0,
                f64::from(crate::msg::MAX_CLASSES - 1),
            )?;
        }
        Ok(())
    }
}
