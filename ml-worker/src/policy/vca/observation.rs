//! Plain-data observations and chunks, the inference API's types: 8-bit RGB images and binary
//! masks as the cameras and the tracker produce them, proprio as f32, and the predicted chunk.

use std::collections::BTreeMap;

/// An 8-bit RGB image, row-major HxWx3 (`data.len() == height * width * 3`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Image {
    /// Rows, pixels.
    pub height: usize,
    /// Columns, pixels.
    pub width: usize,
    /// R, G, B per pixel, row-major.
    pub data: Vec<u8>,
}

/// A single-channel object mask, row-major HxW: 0 is background, any other value (1, or 255 as
/// mono8 images store it) is the object. Binarised to {0, 1}, never normalised.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Mask {
    /// Rows, pixels.
    pub height: usize,
    /// Columns, pixels.
    pub width: usize,
    /// One byte per pixel, row-major.
    pub data: Vec<u8>,
}

impl Mask {
    /// An empty mask (no object selected, or the object fully occluded).
    pub fn empty(height: usize, width: usize) -> Self {
        Mask {
            height,
            width,
            data: vec![0; height * width],
        }
    }
}

/// What the policy sees at one control step.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Observation {
    /// One image per camera, by camera name (every camera of the config must be present).
    pub images: BTreeMap<String, Image>,
    /// One mask per masked camera, by camera name (every masked camera must be present).
    pub masks: BTreeMap<String, Mask>,
    /// The proprio features (rt-core's, 29-D for two arms), in their units.
    pub proprio: Vec<f32>,
}

/// A predicted action chunk in the dataset's units: `chunk_size` actions of `action_dim`,
/// row-major (`actions[k * action_dim + j]` is action k's component j).
#[derive(Debug, Clone, PartialEq)]
pub struct PredictedChunk {
    /// K.
    pub chunk_size: usize,
    /// A.
    pub action_dim: usize,
    /// K x A, row-major.
    pub actions: Vec<f32>,
    /// Per action, the handover head's probability that it belongs to a handover between the
    /// arms (K values in 0..1); empty for a model without the head.
    pub handover_probability: Vec<f32>,
}

impl PredictedChunk {
    /// The chunk's handover flag (`ActionChunk::handover`): its first action is more likely a
    /// handover than not (rt-core holds a chunk's flag while the chunk executes, and a policy
    /// queried every few ticks replaces it long before its last action). `false` without a
    /// handover head.
    pub fn handover(&self) -> bool {
        self.handover_probability.first().is_some_and(|&p| p > 0.5)
    }

    /// Action `k` (0 is the next step), `action_dim` values.
    pub fn action(&self, k: usize) -> &[f32] {
        &self.actions[k * self.action_dim..(k + 1) * self.action_dim]
    }
}

/// Why an observation cannot be run.
#[derive(Debug, thiserror::Error)]
pub enum PredictError {
    /// A camera of the config has no image.
    #[error("no image for camera {0:?}")]
    MissingCamera(String),
    /// A masked camera has no mask.
    #[error("no mask for masked camera {0:?}")]
    MissingMask(String),
    /// An image or mask of another size than the config's.
    #[error(
        "{what} of camera {camera:?} is {found_h}x{found_w}, the model expects {expected_h}x{expected_w}"
    )]
    WrongSize {
        /// `image` or `mask`.
        what: &'static str,
        /// The camera.
        camera: String,
        /// Expected rows.
        expected_h: usize,
        /// Expected columns.
        expected_w: usize,
        /// Rows given.
        found_h: usize,
        /// Columns given.
        found_w: usize,
    },
    /// The buffer length does not match height x width x channels.
    #[error(
        "{what} of camera {camera:?} holds {found} bytes, {height}x{width}x{channels} needs {expected}"
    )]
    BufferLength {
        /// `image` or `mask`.
        what: &'static str,
        /// The camera.
        camera: String,
        /// Rows.
        height: usize,
        /// Columns.
        width: usize,
        /// 3 or 1.
        channels: usize,
        /// height x width x channels.
        expected: usize,
        /// What the buffer has.
        found: usize,
    },
    /// The proprio vector has another dimension.
    #[error("proprio has {found} values, the model expects {expected}")]
    ProprioDim {
        /// The config's proprio dimension.
        expected: usize,
        /// Given.
        found: usize,
    },
    /// NaN or infinity in the input.
    #[error("proprio component {index} is not finite ({value})")]
    NonFinite {
        /// The component.
        index: usize,
        /// Its value.
        value: f32,
    },
    /// libtorch failed (e.g. out of memory).
    #[error("libtorch: {0}")]
    Torch(#[from] tch::TchError),
}

/// Checks an image's or a mask's size and buffer against the expected `height` x `width`.
pub(crate) fn check_size(
    what: &'static str,
    camera: &str,
    (height, width, channels, len): (usize, usize, usize, usize),
    (expected_h, expected_w): (usize, usize),
) -> Result<(), PredictError> {
    if (height, width) != (expected_h, expected_w) {
        return Err(PredictError::WrongSize {
            what,
            camera: camera.to_owned(),
            expected_h,
            expected_w,
            found_h: height,
            found_w: width,
        });
    }
    if len != height * width * channels {
        return Err(PredictError::BufferLength {
            what,
            camera: camera.to_owned(),
            height,
            width,
            channels,
            expected: height * width * channels,
            found: len,
        });
    }
    Ok(())
}

/// Checks the proprio vector's dimension and that it is finite.
pub(crate) fn check_proprio(proprio: &[f32], expected: usize) -> Result<(), PredictError> {
    if proprio.len() != expected {
        return Err(PredictError::ProprioDim {
            expected,
            found: proprio.len(),
        });
    }
    if let Some((index, &value)) = proprio.iter().enumerate().find(|(_, v)| !v.is_finite()) {
        return Err(PredictError::NonFinite { index, value });
    }
    Ok(())
}
