//! The cameras of a robot config: each `[[camera]]` entry (name and the output size, read
//! here tolerantly, whatever other fields rt-core's section has) plus this crate's capture
//! extension, `[camera_capture.<name>]`:
//!
//! ```toml
//! [camera_capture.head]
//! source = "v4l2"          # or "synthetic" (default)
//! device = "/dev/video0"
//! format = "mjpeg"         # or "yuyv"
//! capture_width = 2560     # what the device delivers (default: the output size,
//! capture_height = 720     #   doubled in width when stereo)
//! stereo = true            # side-by-side stereo: keep the left eye
//! rate_hz = 30.0
//! publish = "jpeg"         # "raw" (rgb8 Image, on this machine) or "jpeg" (CompressedImage)
//! jpeg_quality = 85
//! ```
//! A camera without a `[camera_capture.*]` table is synthetic, 30 Hz, published raw.

use std::path::{Path, PathBuf};

use serde::Deserialize;

use super::error::CameraError;
use super::frame::FrameSource;
#[cfg(feature = "sim")]
use super::synthetic::SyntheticSource;
use super::v4l2::{PixelFormat, V4l2Source};

/// Where frames come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum SourceKind {
    /// A moving test pattern (`SyntheticSource`; builds with the `sim` feature only).
    #[default]
    Synthetic,
    /// [`V4l2Source`].
    V4l2,
}

/// What is published.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Publish {
    /// `sensor_msgs/msg/Image`, rgb8: for consumers on this machine.
    #[default]
    Raw,
    /// `sensor_msgs/msg/CompressedImage`, JPEG: for topics that leave the machine.
    Jpeg,
}

/// The `[camera_capture.<name>]` table.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
struct CaptureTable {
    #[serde(default)]
    source: SourceKind,
    device: Option<PathBuf>,
    #[serde(default)]
    format: Option<String>,
    capture_width: Option<u32>,
    capture_height: Option<u32>,
    #[serde(default)]
    stereo: bool,
    rate_hz: Option<f64>,
    #[serde(default)]
    publish: Publish,
    jpeg_quality: Option<u8>,
}

/// One camera, ready to open.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraSpec {
    /// Name (topic `vca/{robot}/camera/{name}`).
    pub name: String,
    /// Published size, pixels (the robot config's `width`/`height`).
    pub width: u32,
    /// Published height, pixels.
    pub height: u32,
    /// Frame source.
    pub source: SourceKind,
    /// V4L2 device (`source = "v4l2"`).
    pub device: Option<PathBuf>,
    /// V4L2 pixel format.
    pub format: PixelFormat,
    /// Size the source delivers (before the left-eye crop and the resize).
    pub capture_width: u32,
    /// Height the source delivers.
    pub capture_height: u32,
    /// Side-by-side stereo: the left half is kept.
    pub stereo: bool,
    /// Frames per second.
    pub rate_hz: f64,
    /// Raw or JPEG.
    pub publish: Publish,
    /// JPEG quality, 1..=100.
    pub jpeg_quality: u8,
    /// Index in the config (seeds the synthetic pattern).
    pub index: u32,
}

#[derive(Debug, Deserialize)]
struct CameraEntry {
    name: String,
    width: u32,
    height: u32,
}

#[derive(Debug, Deserialize)]
struct File {
    #[serde(default)]
    camera: Vec<CameraEntry>,
    #[serde(default)]
    camera_capture: std::collections::BTreeMap<String, CaptureTable>,
}

/// The cameras of the robot config text `text`, in config order.
pub fn parse(text: &str) -> Result<Vec<CameraSpec>, CameraError> {
    let file: File = toml::from_str(text).map_err(|e| CameraError::Config(e.to_string()))?;
    for name in file.camera_capture.keys() {
        if !file.camera.iter().any(|c| &c.name == name) {
            return Err(CameraError::Config(format!(
                "[camera_capture.{name}] has no [[camera]] entry"
            )));
        }
    }
    file.camera
        .iter()
        .enumerate()
        .map(|(i, c)| {
            let t = file.camera_capture.get(&c.name);
            let stereo = t.is_some_and(|t| t.stereo);
            let format = match t.and_then(|t| t.format.as_deref()) {
                None | Some("mjpeg") => PixelFormat::Mjpeg,
                Some("yuyv") => PixelFormat::Yuyv,
                Some(other) => {
                    return Err(CameraError::Config(format!(
                        "camera {}: format {other:?} (mjpeg or yuyv)",
                        c.name
                    )));
                }
            };
            let spec = CameraSpec {
                name: c.name.clone(),
                width: c.width,
                height: c.height,
                source: t.map(|t| t.source).unwrap_or_default(),
                device: t.and_then(|t| t.device.clone()),
                format,
                capture_width: t.and_then(|t| t.capture_width).unwrap_or(if stereo {
                    2 * c.width
                } else {
                    c.width
                }),
                capture_height: t.and_then(|t| t.capture_height).unwrap_or(c.height),
                stereo,
                rate_hz: t.and_then(|t| t.rate_hz).unwrap_or(30.0),
                publish: t.map(|t| t.publish).unwrap_or_default(),
                jpeg_quality: t.and_then(|t| t.jpeg_quality).unwrap_or(85),
                index: i as u32,
            };
            spec.validate()?;
            Ok(spec)
        })
        .collect()
}

/// The cameras of the robot config file at `path`.
pub fn load(path: &Path) -> Result<Vec<CameraSpec>, CameraError> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| CameraError::Config(format!("{}: {e}", path.display())))?;
    parse(&text).map_err(|e| CameraError::Config(format!("{}: {e}", path.display())))
}

impl CameraSpec {
    fn validate(&self) -> Result<(), CameraError> {
        let bad = |m: String| Err(CameraError::Config(format!("camera {}: {m}", self.name)));
        if self.width == 0 || self.height == 0 || self.capture_width == 0 {
            return bad("zero size".into());
        }
        if self.stereo && self.capture_width % 2 != 0 {
            return bad("stereo capture of odd width".into());
        }
        if !(self.rate_hz > 0.0 && self.rate_hz <= 240.0) {
            return bad(format!("rate {} Hz", self.rate_hz));
        }
        if self.source == SourceKind::V4l2 && self.device.is_none() {
            return bad("source v4l2 without device".into());
        }
        if !(1..=100).contains(&self.jpeg_quality) {
            return bad(format!("jpeg_quality {}", self.jpeg_quality));
        }
        Ok(())
    }

    /// Opens the source (`force_synthetic`: a synthetic one whatever the config says).
    ///
    /// # Errors
    /// [`CameraError::Config`] for a synthetic source in a build without the `sim` feature (the
    /// arm computer's), naming the camera; the device's errors for V4L2.
    pub fn open(&self, force_synthetic: bool) -> Result<Box<dyn FrameSource>, CameraError> {
        if force_synthetic || self.source == SourceKind::Synthetic {
            return self.open_synthetic();
        }
        let device = self
            .device
            .as_deref()
            .expect("validated: v4l2 has a device");
        Ok(Box::new(V4l2Source::open(
            device,
            self.format,
            self.capture_width,
            self.capture_height,
            self.rate_hz,
        )?))
    }

    #[cfg(feature = "sim")]
    fn open_synthetic(&self) -> Result<Box<dyn FrameSource>, CameraError> {
        Ok(Box::new(SyntheticSource::new(
            self.capture_width,
            self.capture_height,
            self.rate_hz,
            self.index,
        )))
    }

    #[cfg(not(feature = "sim"))]
    fn open_synthetic(&self) -> Result<Box<dyn FrameSource>, CameraError> {
        Err(CameraError::Config(format!(
            "camera {}: the synthetic source is a test double, left out of this build (feature \
             `sim`); give it a device: [camera_capture.{}] source = \"v4l2\", device = ...",
            self.name, self.name
        )))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_example_robot_config_and_an_extension() {
        let robot = std::fs::read_to_string(
            Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/robot.toml"),
        )
        .unwrap();
        let specs = parse(&robot).unwrap();
        let names: Vec<&str> = specs.iter().map(|s| s.name.as_str()).collect();
        assert_eq!(names, ["head", "wrist_left", "wrist_right"]);
        assert!(
            specs
                .iter()
                .all(|s| s.source == SourceKind::Synthetic && s.rate_hz == 30.0)
        );

        let text = format!(
            "{robot}\n[camera_capture.head]\nsource = \"v4l2\"\ndevice = \"/dev/video0\"\n\
             format = \"yuyv\"\nstereo = true\npublish = \"jpeg\"\njpeg_quality = 70\n"
        );
        let head = parse(&text).unwrap().remove(0);
        assert_eq!(
            (
                head.capture_width,
                head.capture_height,
                head.format,
                head.publish
            ),
            (1280, 480, PixelFormat::Yuyv, Publish::Jpeg)
        );
        let bad = format!("{robot}\n[camera_capture.tail]\n");
        assert!(parse(&bad).unwrap_err().to_string().contains("tail"));
        let bad = format!("{robot}\n[camera_capture.head]\nsource = \"v4l2\"\n");
        assert!(parse(&bad).is_err(), "v4l2 without a device");
    }
}
