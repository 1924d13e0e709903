//! Camera frames as the models take them (8-bit RGB, row-major), and the short ring of recent
//! frames the tracker serves from: newest frame first, older ones kept so that a prompt is
//! applied on the frame the operator clicked.

use std::collections::VecDeque;
use std::sync::{Condvar, Mutex};
use std::time::{Duration, Instant};

use tch::{Kind, Tensor};
use vca_protocol::CameraFrame;

use crate::policy::vca::{Image, Mask};

/// Why a camera frame cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum FrameError {
    /// An encoding other than rgb8, bgr8 or mono8.
    #[error("unsupported image encoding {0:?} (rgb8, bgr8, mono8 are)")]
    Encoding(String),
    /// The buffer is shorter than `step * height` or `step < width * channels`.
    #[error("image buffer of {len} bytes does not hold {height} rows of step {step}")]
    Buffer {
        /// Bytes given.
        len: usize,
        /// Rows.
        height: u32,
        /// Bytes per row.
        step: u32,
    },
    /// A compressed frame that is not a decodable JPEG.
    #[error("decoding {format} frame: {message}")]
    Jpeg {
        /// The frame's `format` field.
        format: String,
        /// The decoder's message.
        message: String,
    },
}

/// One decoded frame.
#[derive(Debug, Clone)]
pub struct Frame {
    /// The frame's header stamp, ns since the epoch (what prompts refer to).
    pub stamp_ns: i64,
    /// When it reached the worker.
    pub arrived: Instant,
    /// The pixels.
    pub image: Image,
}

/// Converts a raw or JPEG frame to RGB.
pub fn to_rgb(frame: &CameraFrame) -> Result<Image, FrameError> {
    match frame {
        CameraFrame::Raw(img) => {
            let (w, h) = (img.width as usize, img.height as usize);
            let channels = match img.encoding.as_str() {
                "rgb8" | "bgr8" => 3,
                "mono8" => 1,
                other => return Err(FrameError::Encoding(other.into())),
            };
            let step = img.step as usize;
            if step < w * channels || img.data.len() < step * h {
                return Err(FrameError::Buffer {
                    len: img.data.len(),
                    height: img.height,
                    step: img.step,
                });
            }
            let mut data = Vec::with_capacity(w * h * 3);
            for row in img.data.chunks_exact(step).take(h) {
                let row = &row[..w * channels];
                match img.encoding.as_str() {
                    "rgb8" => data.extend_from_slice(row),
                    "bgr8" => row
                        .chunks_exact(3)
                        .for_each(|p| data.extend_from_slice(&[p[2], p[1], p[0]])),
                    _ => row.iter().for_each(|&v| data.extend_from_slice(&[v, v, v])),
                }
            }
            Ok(Image {
                height: h,
                width: w,
                data,
            })
        }
        CameraFrame::Compressed(c) => {
            let jpeg_error = |message: String| FrameError::Jpeg {
                format: c.format.clone(),
                message,
            };
            let img = vca_protocol::jpeg::decode_rgb8(&c.data).map_err(|e| jpeg_error(e.0))?;
            Ok(Image {
                height: img.height,
                width: img.width,
                data: img.data,
            })
        }
    }
}

/// An RGB image as the tracker takes it: `H x W x 3` uint8 on the CPU.
pub fn image_tensor(image: &Image) -> Tensor {
    Tensor::from_slice(&image.data).view([image.height as i64, image.width as i64, 3])
}

/// `image` resized (bilinear) to `height x width`; a copy when it already has that size.
pub fn resize_image(image: &Image, height: usize, width: usize) -> Image {
    if image.height == height && image.width == width {
        return image.clone();
    }
    let t = image_tensor(image)
        .permute([2, 0, 1])
        .unsqueeze(0)
        .to_kind(Kind::Float)
        .upsample_bilinear2d([height as i64, width as i64], false, None, None)
        .squeeze_dim(0)
        .permute([1, 2, 0])
        .round()
        .clamp(0.0, 255.0)
        .to_kind(Kind::Uint8)
        .contiguous();
    Image {
        height,
        width,
        data: Vec::<u8>::try_from(t.view([-1])).unwrap_or_default(),
    }
}

/// `mask` resized (nearest) to `height x width`, values in {0, 1}.
pub fn resize_mask(mask: &Mask, height: usize, width: usize) -> Mask {
    if mask.height == height && mask.width == width {
        return mask.clone();
    }
    if mask.height == 0 || mask.width == 0 {
        return Mask::empty(height, width);
    }
    let data = (0..height)
        .flat_map(|r| {
            let sr = r * mask.height / height;
            (0..width).map(move |c| (sr, c * mask.width / width))
        })
        .map(|(sr, sc)| u8::from(mask.data[sr * mask.width + sc] != 0))
        .collect();
    Mask {
        height,
        width,
        data,
    }
}

#[derive(Debug, Default)]
struct RingState {
    frames: VecDeque<Frame>,
    /// Stamp of the newest frame handed to the tracker.
    taken: Option<i64>,
    /// Frames pushed and not yet taken.
    unserved: u64,
    closed: bool,
}

/// The last `capacity` frames of one camera, shared between the receiving thread (push) and
/// the tracker (take newest). Frames pushed and never taken because a newer one came first
/// count as dropped.
#[derive(Debug)]
pub struct FrameRing {
    state: Mutex<RingState>,
    ready: Condvar,
    capacity: usize,
}

/// What [`FrameRing::take_newest`] hands out.
#[derive(Debug, Clone)]
pub struct Taken {
    /// The newest frame.
    pub frame: Frame,
    /// Frames skipped since the previous take (dropped).
    pub skipped: u64,
}

impl FrameRing {
    /// An empty ring keeping `capacity` (>= 1) frames.
    pub fn new(capacity: usize) -> Self {
        FrameRing {
            state: Mutex::new(RingState::default()),
            ready: Condvar::new(),
            capacity: capacity.max(1),
        }
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, RingState> {
        self.state
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    /// Adds the newest frame (the oldest falls out when full) and wakes the tracker.
    pub fn push(&self, frame: Frame) {
        let mut s = self.lock();
        if s.frames.len() == self.capacity {
            s.frames.pop_front();
        }
        s.frames.push_back(frame);
        s.unserved += 1;
        self.ready.notify_all();
    }

    /// Wakes every waiter for good (shutdown).
    pub fn close(&self) {
        self.lock().closed = true;
        self.ready.notify_all();
    }

    /// The newest frame not handed out yet, waiting up to `timeout`; `None` on timeout or
    /// when closed.
    pub fn take_newest(&self, timeout: Duration) -> Option<Taken> {
        let deadline = Instant::now() + timeout;
        let mut s = self.lock();
        while s.unserved == 0 && !s.closed {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return None;
            }
            s = self
                .ready
                .wait_timeout(s, left)
                .unwrap_or_else(std::sync::PoisonError::into_inner)
                .0;
        }
        if s.unserved == 0 {
            return None;
        }
        let frame = s.frames.back()?.clone();
        let skipped = s.unserved - 1;
        s.unserved = 0;
        s.taken = Some(frame.stamp_ns);
        Some(Taken { frame, skipped })
    }

    /// The frame stamped `stamp_ns` if still in the ring, else the newest (`None` when empty).
    /// The flag says whether it is the one asked for.
    pub fn find(&self, stamp_ns: i64) -> Option<(Frame, bool)> {
        let s = self.lock();
        match s.frames.iter().rev().find(|f| f.stamp_ns == stamp_ns) {
            Some(f) => Some((f.clone(), true)),
            None => s.frames.back().map(|f| (f.clone(), false)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(stamp_ns: i64) -> Frame {
        Frame {
            stamp_ns,
            arrived: Instant::now(),
            image: Image {
                height: 1,
                width: 1,
                data: vec![0; 3],
            },
        }
    }

    #[test]
    fn newest_is_served_and_older_ones_count_as_dropped() {
        let ring = FrameRing::new(3);
        assert!(ring.take_newest(Duration::from_millis(1)).is_none());
        for s in 1..=5 {
            ring.push(frame(s));
        }
        let t = ring.take_newest(Duration::ZERO).unwrap();
        assert_eq!((t.frame.stamp_ns, t.skipped), (5, 4));
        assert!(ring.take_newest(Duration::from_millis(1)).is_none());
        // 3 is still in the ring, 1 fell out: the newest stands in for it.
        assert_eq!(
            ring.find(3).map(|(f, hit)| (f.stamp_ns, hit)),
            Some((3, true))
        );
        assert_eq!(
            ring.find(1).map(|(f, hit)| (f.stamp_ns, hit)),
            Some((5, false))
        );
    }

    #[test]
    fn bgr_and_mono_become_rgb_and_masks_resize_nearest() {
        let img = vca_protocol::msg::Image {
            height: 1,
            width: 2,
            encoding: "bgr8".into(),
            step: 8,
            data: vec![1, 2, 3, 4, 5, 6, 0, 0],
            ..Default::default()
        };
        let rgb = to_rgb(&CameraFrame::Raw(img)).unwrap();
        assert_eq!(rgb.data, vec![3, 2, 1, 6, 5, 4]);
        let m = Mask {
            height: 2,
            width: 2,
            data: vec![1, 0, 0, 255],
        };
        let r = resize_mask(&m, 4, 4);
        assert_eq!(&r.data[..4], &[1, 1, 0, 0]);
        assert_eq!(&r.data[12..], &[0, 0, 1, 1]);
    }
}
