//! Camera capture: frames from a [`FrameSource`] (a V4L2/UVC device or a synthetic pattern),
//! the left eye of side-by-side stereo frames, resized to the configured size, published by
//! `vca-camera` as rgb8 `Image` (on this machine) or JPEG `CompressedImage` (topics that
//! leave it), stamped with the capture time.
//!
//! # Where to start reading
//!
//! - [`FrameSource`] and [`Frame`]; the sources `SyntheticSource` (a test pattern, feature `sim`)
//!   and [`V4l2Source`];
//! - [`config`]: the cameras of a robot config and the `[camera_capture.<name>]` extension;
//! - [`Pipeline`]: frame -> message; [`process`] and [`jpeg`] hold the pixel work.

pub mod config;
pub mod error;
pub mod frame;
pub mod jpeg;
pub mod pipeline;
pub mod process;
#[cfg(feature = "sim")]
pub mod synthetic;
pub mod v4l2;

pub use config::{CameraSpec, Publish, SourceKind};
pub use error::CameraError;
pub use frame::{Frame, FrameSource};
pub use pipeline::{Output, Pipeline};
#[cfg(feature = "sim")]
pub use synthetic::SyntheticSource;
pub use v4l2::{PixelFormat, V4l2Source};
