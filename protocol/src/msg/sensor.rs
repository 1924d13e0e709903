//! `sensor_msgs/msg/Image`, `sensor_msgs/msg/CompressedImage` and `sensor_msgs/msg/JointState`,
//! field for field as ROS 2 defines them.

use serde::{Deserialize, Serialize};

use crate::error::ValidationError;
use crate::message::{Message, MsgDef, check};
use crate::msg::Header;

/// An uncompressed image (`sensor_msgs/msg/Image`). Raw frames stay on the machine that captured
/// them; topics that leave it carry [`CompressedImage`].
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Image {
    /// `stamp`: capture time; `frame_id`: the camera's name (`head`, `wrist_left`, ...).
    pub header: Header,
    /// Rows, pixels.
    pub height: u32,
    /// Columns, pixels.
    pub width: u32,
    /// Pixel encoding as ROS names it: `rgb8` (what every VCA-rs producer writes), `bgr8`,
    /// `rgba8`, `bgra8`, `mono8`, `mono16`, `yuv422_yuy2`, ...
    pub encoding: String,
    /// 1 if multi-byte pixel values are big-endian.
    pub is_bigendian: u8,
    /// Bytes per row, at least `width * bytes_per_pixel`.
    pub step: u32,
    /// `step * height` bytes, row-major from the top-left pixel.
    #[serde(with = "serde_bytes")]
    pub data: Vec<u8>,
}

/// Bytes per pixel of the ROS image encodings we know, `None` for others.
pub fn bytes_per_pixel(encoding: &str) -> Option<u32> {
    Some(match encoding {
        "mono8" | "8UC1" | "8SC1" | "bayer_rggb8" | "bayer_bggr8" | "bayer_gbrg8"
        | "bayer_grbg8" => 1,
        "mono16" | "16UC1" | "16SC1" | "yuv422" | "uyvy" | "yuv422_yuy2" | "yuyv" => 2,
        "rgb8" | "bgr8" | "8UC3" => 3,
        "rgba8" | "bgra8" | "8UC4" | "32FC1" | "32SC1" => 4,
        "rgb16" | "bgr16" | "16UC3" => 6,
        "rgba16" | "bgra16" | "16UC4" => 8,
        _ => return None,
    })
}

impl Image {
    /// A tightly packed `rgb8` image (`step = 3 * width`).
    pub fn rgb8(header: Header, width: u32, height: u32, data: Vec<u8>) -> Image {
        Image {
            header,
            height,
            width,
            encoding: "rgb8".into(),
            is_bigendian: 0,
            step: width * 3,
            data,
        }
    }
}

impl Message for Image {
    const DEF: &'static MsgDef = &MsgDef {
        name: "sensor_msgs/msg/Image",
        text: "# This message contains an uncompressed image\n\
               # (0, 0) is at top-left corner of image\n\
               std_msgs/Header header\n\
               uint32 height\n\
               uint32 width\n\
               string encoding\n\
               uint8 is_bigendian\n\
               uint32 step\n\
               uint8[] data\n",
        deps: &[Header::DEF],
    };

    fn validate(&self) -> Result<(), ValidationError> {
        self.header.validate()?;
        if let Some(bpp) = bytes_per_pixel(&self.encoding) {
            let min_step = u64::from(self.width) * u64::from(bpp);
            if u64::from(self.step) < min_step {
                return Err(ValidationError::Invalid {
                    field: "Image.step",
                    reason: "smaller than width * bytes per pixel",
                });
            }
        }
        if self.is_bigendian > 1 {
            return Err(ValidationError::OutOfRange {
                field: "Image.is_bigendian",
                value: f64::from(self.is_bigendian),
                min: 0.0,
                max: 1.0,
                min_exclusive: false,
            });
        }
        let expected = u64::from(self.step) * u64::from(self.height);
        check::len("Image.data", expected as usize, self.data.len())
    }
}

/// A compressed image (`sensor_msgs/msg/CompressedImage`): what camera topics that leave the
/// machine, and recordings, carry.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct CompressedImage {
    /// `stamp`: capture time; `frame_id`: the camera's name.
    pub header: Header,
    /// `jpeg` or `png` (ROS also allows e.g. `rgb8; jpeg compressed bgr8`).
    pub format: String,
    /// The compressed bytes.
    #[serde(with = "serde_bytes")]
    pub data: Vec<u8>,
}

impl Message for CompressedImage {
    const DEF: &'static MsgDef = &MsgDef {
        name: "sensor_msgs/msg/CompressedImage",
        text: "# This message contains a compressed image.\n\
               std_msgs/Header header\n\
               string format\n\
               uint8[] data\n",
        deps: &[Header::DEF],
    };

    fn validate(&self) -> Result<(), ValidationError> {
        self.header.validate()?;
        if self.format.is_empty() {
            return Err(ValidationError::Invalid {
                field: "CompressedImage.format",
                reason: "empty",
            });
        }
        Ok(())
    }
}

/// Joint positions, velocities and efforts (`sensor_msgs/msg/JointState`), published by rt-core
/// at the servo rate, decimated. Each array is either empty or as long as `name`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct JointState {
    /// `stamp`: when the drive feedback was read.
    pub header: Header,
    /// Joint names from the robot config, arm by arm (`left_joint_1`.., `left_gripper`, ...).
    pub name: Vec<String>,
    /// rad for revolute joints, m for prismatic, the normalised [0, 1] opening for grippers.
    pub position: Vec<f64>,
    /// rad/s (m/s).
    pub velocity: Vec<f64>,
    /// N m (N).
    pub effort: Vec<f64>,
}

impl Message for JointState {
    const DEF: &'static MsgDef = &MsgDef {
        name: "sensor_msgs/msg/JointState",
        text: "# This is a message that holds data to describe the state of a set of torque controlled joints.\n\
               std_msgs/Header header\n\
               string[] name\n\
               float64[] position\n\
               float64[] velocity\n\
               float64[] effort\n",
        deps: &[Header::DEF],
    };

    fn validate(&self) -> Result<(), ValidationError> {
        self.header.validate()?;
        let n = self.name.len();
        for (field, values) in [
            ("JointState.position", &self.position),
            ("JointState.velocity", &self.velocity),
            ("JointState.effort", &self.effort),
        ] {
            if !values.is_empty() {
                check::len(field, n, values.len())?;
                check::finite64(field, values)?;
            }
        }
        Ok(())
    }
}
