//! LeRobot's video features: how camera frames are encoded as mp4 (the codec and its settings),
//! and how close a decoded frame is to the original ([`psnr`]). The encoder and decoder
//! themselves are [`super::mp4`] (the `video` feature: the system's FFmpeg libraries).
//!
//! LeRobot 0.4.4 writes each camera of a dataset as `videos/<key>/chunk-XXX/file-XXX.mp4`, one
//! file holding whole episodes one after another, with `encode_video_frames`' defaults: AV1
//! through SVT-AV1 (`libsvtav1`, preset 12), `yuv420p`, a keyframe every 2 frames (`g = 2`, so a
//! random frame decodes after at most one other), `crf = 30`. Frame `n` of a file is shown at
//! `n / fps` seconds; an episode's frames are found through its `from_timestamp` in the
//! episodes table. This crate writes the same but for SVT-AV1's preset (8, see
//! `mp4::AV1_PRESET`), and H.264 where SVT-AV1 cannot take the frames ([`VideoCodec::default_for`]).

/// The video codecs an export can write.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum VideoCodec {
    /// AV1 through SVT-AV1 (`libsvtav1`): LeRobot's default.
    Av1,
    /// H.264 through x264 (`libx264`): any even frame size.
    H264,
}

impl VideoCodec {
    /// The smallest width and height SVT-AV1 encodes (version 1.4, Debian 12's).
    pub const AV1_MIN_SIDE: usize = 64;

    /// LeRobot's AV1 where the frames are large enough for SVT-AV1, else H.264 (the
    /// simulator's 64x48 cameras).
    pub fn default_for(width: usize, height: usize) -> VideoCodec {
        if width.min(height) >= Self::AV1_MIN_SIDE {
            VideoCodec::Av1
        } else {
            VideoCodec::H264
        }
    }

    /// Whether this codec encodes `width x height` frames (yuv420p: even sides; SVT-AV1: at
    /// least [`Self::AV1_MIN_SIDE`]); why not.
    pub fn check_size(self, width: usize, height: usize) -> Result<(), String> {
        if width % 2 != 0 || height % 2 != 0 {
            return Err(format!(
                "{width}x{height}: yuv420p video needs an even width and height"
            ));
        }
        if self == VideoCodec::Av1 && width.min(height) < Self::AV1_MIN_SIDE {
            return Err(format!(
                "{width}x{height}: SVT-AV1 encodes frames of at least {m}x{m}; choose H.264 \
                 (--video-codec h264)",
                m = Self::AV1_MIN_SIDE
            ));
        }
        Ok(())
    }

    /// FFmpeg's encoder name.
    pub fn encoder_name(self) -> &'static str {
        match self {
            VideoCodec::Av1 => "libsvtav1",
            VideoCodec::H264 => "libx264",
        }
    }

    /// The codec's name as LeRobot records it in info.json (`video.codec`: PyAV's
    /// `codec.canonical_name`).
    pub fn canonical_name(self) -> &'static str {
        match self {
            VideoCodec::Av1 => "av1",
            VideoCodec::H264 => "h264",
        }
    }
}

/// How camera frames are encoded.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct VideoOptions {
    /// The codec; `None`: [`VideoCodec::default_for`] the frame size.
    pub codec: Option<VideoCodec>,
    /// Constant rate factor (lower: better quality, larger files). LeRobot: 30.
    pub crf: u32,
    /// Frames between keyframes. LeRobot: 2.
    pub gop: u32,
}

impl Default for VideoOptions {
    /// LeRobot 0.4.4's `encode_video_frames` defaults: AV1 (where the frames are large enough
    /// for it), crf 30, a keyframe every 2 frames.
    fn default() -> Self {
        VideoOptions {
            codec: None,
            crf: 30,
            gop: 2,
        }
    }
}

impl VideoOptions {
    /// The codec of `width x height` frames: the one asked for, else the default for the size.
    pub fn codec_for(&self, width: usize, height: usize) -> VideoCodec {
        self.codec
            .unwrap_or_else(|| VideoCodec::default_for(width, height))
    }
}

/// Why a build without the `video` feature cannot read or write video features.
pub const NOT_BUILT: &str = "video features need vca-recorder built with its `video` feature \
     (the system's FFmpeg libraries: cargo build --features vca-recorder/video)";

/// The pixel format written (LeRobot's default).
pub const PIX_FMT: &str = "yuv420p";

/// Where an episode's frames are in a camera's video files (the episodes table's
/// `videos/<key>/...` columns).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VideoSpan {
    /// `videos/<key>/chunk_index`.
    pub chunk_index: u64,
    /// `videos/<key>/file_index`.
    pub file_index: u64,
    /// `videos/<key>/from_timestamp`: the time of the episode's first frame in the file, s.
    pub from_timestamp: f64,
}

/// The `info` of a video feature in info.json, as LeRobot's `get_video_info` reads it from
/// the file.
pub fn feature_info(width: usize, height: usize, fps: u32, codec: VideoCodec) -> serde_json::Value {
    serde_json::json!({
        "video.height": height,
        "video.width": width,
        "video.codec": codec.canonical_name(),
        "video.pix_fmt": PIX_FMT,
        "video.is_depth_map": false,
        "video.fps": fps,
        "video.channels": 3,
        "has_audio": false,
    })
}

/// Peak signal-to-noise ratio of `b` against `a` (8-bit samples), dB; infinite when equal.
pub fn psnr(a: &[u8], b: &[u8]) -> f64 {
    assert_eq!(a.len(), b.len(), "psnr of images of different sizes");
    let se: f64 = a
        .iter()
        .zip(b)
        .map(|(&x, &y)| (f64::from(x) - f64::from(y)).powi(2))
        .sum();
    if se == 0.0 {
        return f64::INFINITY;
    }
    let mse = se / a.len() as f64;
    10.0 * (255.0f64 * 255.0 / mse).log10()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn av1_where_svt_av1_takes_the_frames_else_h264() {
        let auto = VideoOptions::default();
        assert_eq!(auto.codec_for(640, 480), VideoCodec::Av1);
        assert_eq!(auto.codec_for(64, 64), VideoCodec::Av1);
        assert_eq!(auto.codec_for(64, 48), VideoCodec::H264);
        let asked = VideoOptions {
            codec: Some(VideoCodec::H264),
            ..auto
        };
        assert_eq!(asked.codec_for(640, 480), VideoCodec::H264);
        assert!(
            VideoCodec::Av1
                .check_size(64, 48)
                .unwrap_err()
                .contains("h264")
        );
        assert!(VideoCodec::H264.check_size(64, 48).is_ok());
        assert!(
            VideoCodec::H264
                .check_size(63, 48)
                .unwrap_err()
                .contains("even")
        );
    }

    #[test]
    fn psnr_is_infinite_for_equal_images_and_falls_with_the_error() {
        let a = [10u8, 20, 30, 40];
        assert_eq!(psnr(&a, &a), f64::INFINITY);
        let one = psnr(&a, &[11, 20, 30, 40]);
        let two = psnr(&a, &[12, 20, 30, 40]);
        // MSE 1/4: 10 log10(255^2 * 4).
        assert!((one - 54.15).abs() < 0.01, "{one}");
        assert!(two < one);
    }
}
