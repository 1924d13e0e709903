//! `builtin_interfaces/msg/Time` and `std_msgs/msg/Header`, as ROS 2 defines them.

use serde::{Deserialize, Serialize};

use crate::error::ValidationError;
use crate::message::{MsgDef, check};

/// A point in time: seconds and nanoseconds since the epoch of the sender's clock
/// (`builtin_interfaces/msg/Time`). Every process stamps with the system clock (synchronised
/// across machines by chrony or PTP); rt-core's own scheduling uses a monotonic clock and only
/// stamps messages with this one.
#[derive(
    Debug, Clone, Copy, Default, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize,
)]
pub struct Time {
    /// Whole seconds.
    pub sec: i32,
    /// Nanoseconds, `0..1_000_000_000`.
    pub nanosec: u32,
}

impl Time {
    /// Definition of `builtin_interfaces/msg/Time`.
    pub const DEF: &'static MsgDef = &MsgDef {
        name: "builtin_interfaces/msg/Time",
        text: "int32 sec\nuint32 nanosec\n",
        deps: &[],
    };

    /// From nanoseconds since the epoch (saturating at the i32 second range).
    pub fn from_nanos(ns: i64) -> Time {
        let sec = ns.div_euclid(1_000_000_000);
        let nanosec = ns.rem_euclid(1_000_000_000) as u32;
        Time {
            sec: sec.clamp(i64::from(i32::MIN), i64::from(i32::MAX)) as i32,
            nanosec,
        }
    }

    /// Nanoseconds since the epoch.
    pub fn as_nanos(self) -> i64 {
        i64::from(self.sec) * 1_000_000_000 + i64::from(self.nanosec)
    }

    /// The current system (wall) time.
    pub fn now() -> Time {
        let d = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap_or_default();
        Time::from_nanos(i64::try_from(d.as_nanos()).unwrap_or(i64::MAX))
    }

    pub(crate) fn validate(&self, field: &'static str) -> Result<(), ValidationError> {
        check::range(field, f64::from(self.nanosec), 0.0, 999_999_999.0)
    }
}

/// Stamp and coordinate frame of a message (`std_msgs/msg/Header`).
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Header {
    /// When the data was acquired (sensor messages) or produced (everything else).
    pub stamp: Time,
    /// Coordinate frame or source name (camera name for images; `robot` for robot-frame data).
    pub frame_id: String,
}

impl Header {
    /// Definition of `std_msgs/msg/Header`.
    pub const DEF: &'static MsgDef = &MsgDef {
        name: "std_msgs/msg/Header",
        text: "# Standard metadata for higher-level stamped data types.\n\
               builtin_interfaces/Time stamp\n\
               string frame_id\n",
        deps: &[Time::DEF],
    };

    /// A header stamped `stamp` in frame `frame_id`.
    pub fn new(stamp: Time, frame_id: impl Into<String>) -> Header {
        Header {
            stamp,
            frame_id: frame_id.into(),
        }
    }

    pub(crate) fn validate(&self) -> Result<(), ValidationError> {
        self.stamp.validate("header.stamp.nanosec")
    }
}
