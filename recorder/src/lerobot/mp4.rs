//! mp4 files of camera frames, written and read through the system's FFmpeg libraries
//! (`ffmpeg-next`; the `video` feature), with the settings of [`super::video`].
//!
//! [`VideoWriter`] writes a file frame by frame, frame `n` at `n / fps` seconds; [`read_video`]
//! decodes one back to RGB with each frame's time (the importer, the tests).
//!
//! Colour: RGB is converted to YUV 4:2:0 and back by libswscale with its defaults (BT.601,
//! limited range), as PyAV's frame conversion and torchcodec's decoder do, so a frame survives
//! the round trip up to the codec's loss and the chroma subsampling.

use std::path::{Path, PathBuf};

use ffmpeg::format::Pixel;
use ffmpeg::software::scaling;
use ffmpeg::{Rational, codec, encoder, frame};
use ffmpeg_next as ffmpeg;

use super::LeRobotError;
use super::video::{VideoCodec, VideoOptions, VideoSpan};
use crate::dataset::Hwc;

/// SVT-AV1's preset (0 slowest and best .. 13 fastest). LeRobot asks for 12, which SVT-AV1 3.0
/// (PyAV's) maps to 10; Debian 12's SVT-AV1 1.4 takes 12 as it is and then leaves the frames
/// between keyframes of camera-like content at about 34.5 dB (crf 30), where 8 gives 37.
pub const AV1_PRESET: u32 = 8;

fn ff(path: &Path, what: &str, e: ffmpeg::Error) -> LeRobotError {
    LeRobotError::Video {
        file: path.to_owned(),
        message: format!("{what}: {e}"),
    }
}

fn init(path: &Path) -> Result<(), LeRobotError> {
    ffmpeg::init().map_err(|e| ff(path, "initialising FFmpeg", e))?;
    // FFmpeg's own log lines would interleave with ours; its errors come back as values.
    ffmpeg::util::log::set_level(ffmpeg::util::log::Level::Error);
    Ok(())
}

/// libswscale's converter between two pixel formats at one size (its defaults: BT.601,
/// limited range; bilinear chroma).
fn converter(
    path: &Path,
    from: Pixel,
    to: Pixel,
    width: u32,
    height: u32,
) -> Result<scaling::Context, LeRobotError> {
    scaling::Context::get(
        from,
        width,
        height,
        to,
        width,
        height,
        scaling::Flags::BILINEAR,
    )
    .map_err(|e| ff(path, &format!("a {from:?} to {to:?} converter"), e))
}

/// An mp4 file being written, one RGB frame at a time.
pub struct VideoWriter {
    path: PathBuf,
    output: ffmpeg::format::context::Output,
    encoder: encoder::Video,
    scaler: scaling::Context,
    rgb: frame::Video,
    stream_time_base: Rational,
    /// The encoder's time base, 1 / fps.
    time_base: Rational,
    width: usize,
    height: usize,
    frames: i64,
    bytes: u64,
}

impl std::fmt::Debug for VideoWriter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("VideoWriter")
            .field("path", &self.path)
            .field("width", &self.width)
            .field("height", &self.height)
            .field("frames", &self.frames)
            .field("bytes", &self.bytes)
            .finish_non_exhaustive()
    }
}

impl VideoWriter {
    /// Creates `path` (and its folder) for `width x height` frames at `fps`.
    pub fn create(
        path: &Path,
        width: usize,
        height: usize,
        fps: u32,
        options: VideoOptions,
    ) -> Result<VideoWriter, LeRobotError> {
        init(path)?;
        let chosen = options.codec_for(width, height);
        chosen
            .check_size(width, height)
            .map_err(|message| LeRobotError::Video {
                file: path.to_owned(),
                message,
            })?;
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).map_err(|e| LeRobotError::io(dir, e))?;
        }
        let name = chosen.encoder_name();
        let codec = encoder::find_by_name(name).ok_or_else(|| LeRobotError::Video {
            file: path.to_owned(),
            message: format!(
                "this FFmpeg has no {name} encoder (Debian's libavcodec has it; or choose \
                 another codec)"
            ),
        })?;
        let mut output = ffmpeg::format::output(&path).map_err(|e| ff(path, "creating", e))?;
        let global_header = output
            .format()
            .flags()
            .contains(ffmpeg::format::Flags::GLOBAL_HEADER);
        let fps_q = Rational::new(fps as i32, 1);
        let time_base = Rational::new(1, fps as i32);
        let mut video = codec::context::Context::new_with_codec(codec)
            .encoder()
            .video()
            .map_err(|e| ff(path, "an encoder context", e))?;
        video.set_width(width as u32);
        video.set_height(height as u32);
        video.set_format(Pixel::YUV420P);
        video.set_time_base(time_base);
        video.set_frame_rate(Some(fps_q));
        video.set_gop(options.gop);
        // No bit rate: the quality is the crf's (FFmpeg's context defaults to 200 kb/s, which
        // the encoders take as a rate target over the crf).
        video.set_bit_rate(0);
        if global_header {
            video.set_flags(codec::Flags::GLOBAL_HEADER);
        }
        let mut opts = ffmpeg::Dictionary::new();
        opts.set("crf", &options.crf.to_string());
        match chosen {
            VideoCodec::Av1 => {
                opts.set("preset", &AV1_PRESET.to_string());
                // Each of the gop's intra frames a key frame (closed GOP), as PyAV's SVT-AV1
                // writes them for LeRobot: Debian's SVT-AV1 1.4 otherwise makes them forward
                // (open-GOP) intra frames, which the mp4 does not mark as sync samples, so a
                // decoder seeking to a frame decodes the file from its first frame.
                opts.set("svtav1-params", "irefresh-type=2");
            }
            VideoCodec::H264 => {
                opts.set("preset", "medium");
                // No B-frames: without them a frame's decode time is its presentation time, so
                // the mp4 needs no edit list and every decoder (torchcodec included) puts frame
                // n at n / fps. With a keyframe every 2 frames they would buy little anyway.
                video.set_max_b_frames(0);
            }
        }
        let encoder = video
            .open_with(opts)
            .map_err(|e| ff(path, &format!("opening the {name} encoder"), e))?;
        let mut stream = output
            .add_stream(codec)
            .map_err(|e| ff(path, "adding the video stream", e))?;
        stream.set_parameters(&encoder);
        stream.set_time_base(time_base);
        stream.set_rate(fps_q);
        stream.set_avg_frame_rate(fps_q);
        output
            .write_header()
            .map_err(|e| ff(path, "writing the header", e))?;
        let stream_time_base = output.stream(0).map(|s| s.time_base()).unwrap_or(time_base);
        let scaler = converter(
            path,
            Pixel::RGB24,
            Pixel::YUV420P,
            width as u32,
            height as u32,
        )?;
        Ok(VideoWriter {
            path: path.to_owned(),
            output,
            encoder,
            scaler,
            rgb: frame::Video::new(Pixel::RGB24, width as u32, height as u32),
            stream_time_base,
            time_base,
            width,
            height,
            frames: 0,
            bytes: 0,
        })
    }

    /// Appends one RGB frame (shown at `frames() / fps` seconds).
    pub fn push(&mut self, img: &Hwc) -> Result<(), LeRobotError> {
        if (img.width, img.height, img.channels) != (self.width, self.height, 3) {
            return Err(LeRobotError::Video {
                file: self.path.clone(),
                message: format!(
                    "frame {}: {}x{}x{} where the video is {}x{}x3",
                    self.frames, img.width, img.height, img.channels, self.width, self.height
                ),
            });
        }
        let stride = self.rgb.stride(0);
        let row = self.width * 3;
        let plane = self.rgb.data_mut(0);
        for y in 0..self.height {
            plane[y * stride..y * stride + row].copy_from_slice(&img.data[y * row..(y + 1) * row]);
        }
        // A new YUV frame each time: the encoder holds references to the buffers of the frames
        // it has not encoded yet (its lookahead), so converting into the same buffer again
        // would change frames already sent.
        let mut yuv = frame::Video::empty();
        self.scaler
            .run(&self.rgb, &mut yuv)
            .map_err(|e| ff(&self.path, "converting to YUV", e))?;
        yuv.set_pts(Some(self.frames));
        self.encoder
            .send_frame(&yuv)
            .map_err(|e| ff(&self.path, "encoding", e))?;
        self.frames += 1;
        self.drain()
    }

    /// Frames written so far.
    pub fn frames(&self) -> u64 {
        self.frames as u64
    }

    /// Encoded bytes so far (the file's size but for the container's headers).
    pub fn bytes(&self) -> u64 {
        self.bytes
    }

    fn drain(&mut self) -> Result<(), LeRobotError> {
        let mut packet = ffmpeg::Packet::empty();
        while self.encoder.receive_packet(&mut packet).is_ok() {
            packet.set_stream(0);
            packet.rescale_ts(self.time_base, self.stream_time_base);
            self.bytes += packet.size() as u64;
            packet
                .write_interleaved(&mut self.output)
                .map_err(|e| ff(&self.path, "writing a packet", e))?;
        }
        Ok(())
    }

    /// Flushes the encoder and closes the file; returns the frames written.
    pub fn finish(mut self) -> Result<u64, LeRobotError> {
        self.encoder
            .send_eof()
            .map_err(|e| ff(&self.path, "flushing the encoder", e))?;
        self.drain()?;
        self.output
            .write_trailer()
            .map_err(|e| ff(&self.path, "writing the trailer", e))?;
        Ok(self.frames as u64)
    }
}

/// The mp4 files of one camera feature of a dataset (`videos/<key>/chunk-XXX/file-XXX.mp4`):
/// episodes one after another in a file, a new file once one has passed `file_size_mb` when an
/// episode starts (as LeRobot rolls its files).
#[derive(Debug)]
pub struct CameraVideo {
    root: PathBuf,
    key: String,
    width: usize,
    height: usize,
    fps: u32,
    options: VideoOptions,
    file_size_mb: u64,
    chunks_size: u64,
    chunk_index: u64,
    file_index: u64,
    writer: Option<VideoWriter>,
    files: usize,
}

impl CameraVideo {
    /// No file yet: the first opens with the first episode.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        root: &Path,
        key: &str,
        width: usize,
        height: usize,
        fps: u32,
        options: VideoOptions,
        file_size_mb: u64,
        chunks_size: u64,
    ) -> CameraVideo {
        CameraVideo {
            root: root.to_owned(),
            key: key.to_owned(),
            width,
            height,
            fps,
            options,
            file_size_mb,
            chunks_size,
            chunk_index: 0,
            file_index: 0,
            writer: None,
            files: 0,
        }
    }

    fn path(&self) -> PathBuf {
        self.root.join(
            super::info::format_path(super::DEFAULT_VIDEO_PATH, self.chunk_index, self.file_index)
                .replace("{video_key}", &self.key),
        )
    }

    /// Starts an episode: where its frames will be.
    pub fn start_episode(&mut self) -> Result<VideoSpan, LeRobotError> {
        let full = self
            .writer
            .as_ref()
            .is_some_and(|w| w.bytes() >= self.file_size_mb * 1_000_000);
        if full {
            if let Some(w) = self.writer.take() {
                w.finish()?;
            }
            self.file_index += 1;
            if self.file_index >= self.chunks_size {
                self.file_index = 0;
                self.chunk_index += 1;
            }
        }
        if self.writer.is_none() {
            self.writer = Some(VideoWriter::create(
                &self.path(),
                self.width,
                self.height,
                self.fps,
                self.options,
            )?);
            self.files += 1;
        }
        let frames = self.writer.as_ref().map_or(0, VideoWriter::frames);
        Ok(VideoSpan {
            chunk_index: self.chunk_index,
            file_index: self.file_index,
            from_timestamp: frames as f64 / f64::from(self.fps),
        })
    }

    /// Appends a frame to the current episode.
    pub fn push(&mut self, img: &Hwc) -> Result<(), LeRobotError> {
        match self.writer.as_mut() {
            Some(w) => w.push(img),
            None => Err(LeRobotError::Video {
                file: self.path(),
                message: "a frame before the first episode".into(),
            }),
        }
    }

    /// Closes the last file; returns the files written.
    pub fn finish(self) -> Result<usize, LeRobotError> {
        if let Some(w) = self.writer {
            w.finish()?;
        }
        Ok(self.files)
    }
}

/// What [`read_video`] found in a file.
#[derive(Debug, Clone, PartialEq)]
pub struct DecodedVideo {
    /// The codec's name as LeRobot records it (`av1`, `h264`, ...).
    pub codec: String,
    /// Frames per second of the stream (its average rate).
    pub fps: f64,
    /// The frames in presentation order: (time in s, RGB frame).
    pub frames: Vec<(f64, Hwc)>,
}

/// Decodes every frame of the first video stream of `path` to RGB.
pub fn read_video(path: &Path) -> Result<DecodedVideo, LeRobotError> {
    let mut reader = VideoReader::open(path)?;
    let mut frames = Vec::new();
    while let Some(f) = reader.next_frame()? {
        frames.push(f);
    }
    Ok(DecodedVideo {
        codec: reader.codec.clone(),
        fps: reader.fps,
        frames,
    })
}

/// An mp4 file decoded frame by frame, in presentation order, to RGB; [`VideoReader::frame_at`]
/// finds the frame shown at a time as LeRobot's decoders do (within a tolerance).
pub struct VideoReader {
    path: PathBuf,
    input: ffmpeg::format::context::Input,
    decoder: ffmpeg::decoder::Video,
    scaler: scaling::Context,
    stream: usize,
    time_base: f64,
    /// Decoded frames not handed out yet.
    ready: std::collections::VecDeque<(f64, Hwc)>,
    /// The last frame handed out by [`Self::frame_at`].
    current: Option<(f64, Hwc)>,
    flushed: bool,
    /// The codec's name as LeRobot records it (`av1`, `h264`, ...).
    pub codec: String,
    /// Frames per second of the stream (its average rate; 0 when unknown).
    pub fps: f64,
}

impl std::fmt::Debug for VideoReader {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("VideoReader")
            .field("path", &self.path)
            .field("codec", &self.codec)
            .field("fps", &self.fps)
            .finish_non_exhaustive()
    }
}

impl VideoReader {
    /// Opens the first video stream of `path`.
    pub fn open(path: &Path) -> Result<VideoReader, LeRobotError> {
        init(path)?;
        let input = ffmpeg::format::input(&path).map_err(|e| ff(path, "opening", e))?;
        let stream = input
            .streams()
            .best(ffmpeg::media::Type::Video)
            .ok_or_else(|| LeRobotError::Video {
                file: path.to_owned(),
                message: "no video stream".into(),
            })?;
        let index = stream.index();
        let time_base = f64::from(stream.time_base());
        let rate = stream.avg_frame_rate();
        let fps = if rate.denominator() != 0 {
            f64::from(rate)
        } else {
            0.0
        };
        let context = codec::context::Context::from_parameters(stream.parameters())
            .map_err(|e| ff(path, "the stream's parameters", e))?;
        let decoder = context
            .decoder()
            .video()
            .map_err(|e| ff(path, "opening a decoder", e))?;
        let codec = decoder.id().name().to_owned();
        let scaler = converter(
            path,
            decoder.format(),
            Pixel::RGB24,
            decoder.width(),
            decoder.height(),
        )?;
        Ok(VideoReader {
            path: path.to_owned(),
            input,
            decoder,
            scaler,
            stream: index,
            time_base,
            ready: Default::default(),
            current: None,
            flushed: false,
            codec,
            fps,
        })
    }

    /// The file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The next frame in presentation order (time in s, RGB), `None` after the last.
    pub fn next_frame(&mut self) -> Result<Option<(f64, Hwc)>, LeRobotError> {
        loop {
            if let Some(f) = self.ready.pop_front() {
                return Ok(Some(f));
            }
            if self.flushed {
                return Ok(None);
            }
            let mut packet = ffmpeg::Packet::empty();
            match packet.read(&mut self.input) {
                Ok(()) => {
                    if packet.stream() != self.stream {
                        continue;
                    }
                    self.decoder
                        .send_packet(&packet)
                        .map_err(|e| ff(&self.path, "decoding", e))?;
                }
                Err(ffmpeg::Error::Eof) => {
                    self.decoder
                        .send_eof()
                        .map_err(|e| ff(&self.path, "flushing the decoder", e))?;
                    self.flushed = true;
                }
                Err(e) => return Err(ff(&self.path, "reading a packet", e)),
            }
            self.receive()?;
        }
    }

    fn receive(&mut self) -> Result<(), LeRobotError> {
        let mut decoded = frame::Video::empty();
        while self.decoder.receive_frame(&mut decoded).is_ok() {
            let mut rgb = frame::Video::empty();
            self.scaler
                .run(&decoded, &mut rgb)
                .map_err(|e| ff(&self.path, "converting to RGB", e))?;
            let (width, height) = (rgb.width() as usize, rgb.height() as usize);
            let stride = rgb.stride(0);
            let row = width * 3;
            let plane = rgb.data(0);
            let mut data = Vec::with_capacity(row * height);
            for y in 0..height {
                data.extend_from_slice(&plane[y * stride..y * stride + row]);
            }
            let pts = decoded.timestamp().or(decoded.pts()).unwrap_or(0);
            self.ready.push_back((
                pts as f64 * self.time_base,
                Hwc {
                    width,
                    height,
                    channels: 3,
                    data,
                },
            ));
        }
        Ok(())
    }

    /// The frame shown at `t` s: the one whose time is within `tolerance` s of it (LeRobot's
    /// `tolerance_s`, 1e-4 by default). Queries go forward through the file (earlier frames are
    /// dropped as it goes); one before the last answered starts over from the beginning.
    pub fn frame_at(&mut self, t: f64, tolerance: f64) -> Result<&Hwc, LeRobotError> {
        if self
            .current
            .as_ref()
            .is_some_and(|(ct, _)| t < ct - tolerance)
        {
            *self = VideoReader::open(&self.path)?;
        }
        loop {
            match &self.current {
                Some((ct, _)) if (ct - t).abs() <= tolerance => break,
                Some((ct, _)) if *ct > t => {
                    return Err(LeRobotError::Video {
                        file: self.path.clone(),
                        message: format!(
                            "no frame at {t:.6} s (within {tolerance} s): the next is at \
                             {ct:.6} s"
                        ),
                    });
                }
                _ => {}
            }
            match self.next_frame()? {
                Some(f) => self.current = Some(f),
                None => {
                    return Err(LeRobotError::Video {
                        file: self.path.clone(),
                        message: format!(
                            "no frame at {t:.6} s: the video ends at {:.6} s",
                            self.current.as_ref().map_or(0.0, |c| c.0)
                        ),
                    });
                }
            }
        }
        Ok(&self.current.as_ref().expect("a frame was found").1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lerobot::video::psnr;

    /// A moving scene as a camera sees one: shading, and an object whose edges blur over a
    /// few pixels (a hard one-pixel edge of saturated colour at an odd column costs 4:2:0
    /// chroma alone about 30 dB, whatever the codec).
    fn scene(w: usize, h: usize, i: usize) -> Hwc {
        let mut data = Vec::with_capacity(w * h * 3);
        let ramp = |d: f64| (d / 3.0 + 0.5).clamp(0.0, 1.0);
        let (x0, x1, y0, y1) = (4.0 + i as f64, 20.0 + i as f64, 10.0, 26.0);
        for y in 0..h {
            for x in 0..w {
                let (fx, fy) = (x as f64, y as f64);
                let a = ramp((fx - x0).min(x1 - fx)) * ramp((fy - y0).min(y1 - fy));
                let base = [40.0 + fx * 2.0, 60.0 + fy * 2.0, 120.0 + (fx + fy) / 2.0];
                let object = [200.0, 40.0, 30.0];
                for c in 0..3 {
                    data.push((base[c] * (1.0 - a) + object[c] * a).round() as u8);
                }
            }
        }
        Hwc {
            width: w,
            height: h,
            channels: 3,
            data,
        }
    }

    #[test]
    fn frames_come_back_at_their_times_within_the_codecs_loss() {
        let dir = tempfile::tempdir().unwrap();
        for codec in [VideoCodec::Av1, VideoCodec::H264] {
            let path = dir.path().join(format!("{codec:?}.mp4"));
            // At 160x128 the object covers what one does in a camera's view; at 80x64 the
            // same object's edges are so large a share of the frame that AV1's frames between
            // keyframes decode at about 34 dB.
            let (w, h) = (160, 128);
            let options = VideoOptions {
                codec: Some(codec),
                ..VideoOptions::default()
            };
            let mut v = VideoWriter::create(&path, w, h, 25, options).unwrap();
            for i in 0..12 {
                v.push(&scene(w, h, i)).unwrap();
            }
            assert_eq!(v.finish().unwrap(), 12);
            let back = read_video(&path).unwrap();
            assert_eq!(back.codec, codec.canonical_name());
            assert_eq!(back.fps, 25.0);
            assert_eq!(back.frames.len(), 12, "{codec:?}");
            for (i, (t, img)) in back.frames.iter().enumerate() {
                assert!(
                    (t - i as f64 / 25.0).abs() < 1e-6,
                    "{codec:?} frame {i} at {t} s"
                );
                let p = psnr(&scene(w, h, i).data, &img.data);
                assert!(p >= 35.0, "{codec:?} frame {i}: PSNR {p:.1} dB");
            }
        }
    }

    #[test]
    fn frames_are_found_at_their_times_forward_and_back() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("a.mp4");
        let (w, h) = (160, 128);
        let mut v = VideoWriter::create(&path, w, h, 50, VideoOptions::default()).unwrap();
        for i in 0..10 {
            v.push(&scene(w, h, i)).unwrap();
        }
        v.finish().unwrap();
        let mut r = VideoReader::open(&path).unwrap();
        for i in [2, 3, 7, 1, 9] {
            let img = r.frame_at(i as f64 / 50.0 + 3e-5, 1e-4).unwrap();
            assert!(psnr(&scene(w, h, i).data, &img.data) >= 35.0, "frame {i}");
        }
        let err = r.frame_at(0.011, 1e-4).unwrap_err().to_string();
        assert!(
            err.contains("a.mp4") && err.contains("no frame at 0.011"),
            "{err}"
        );
        let err = r.frame_at(0.5, 1e-4).unwrap_err().to_string();
        assert!(err.contains("the video ends at 0.18"), "{err}");
    }

    #[test]
    fn a_wrong_frame_size_is_refused_naming_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("a.mp4");
        let mut v = VideoWriter::create(&path, 64, 48, 25, VideoOptions::default()).unwrap();
        let err = v.push(&scene(32, 48, 0)).unwrap_err().to_string();
        assert!(err.contains("a.mp4") && err.contains("32x48x3"), "{err}");
        let odd = VideoWriter::create(
            &dir.path().join("b.mp4"),
            63,
            48,
            25,
            VideoOptions::default(),
        );
        assert!(odd.unwrap_err().to_string().contains("even"));
        let av1 = VideoOptions {
            codec: Some(VideoCodec::Av1),
            ..VideoOptions::default()
        };
        let small = VideoWriter::create(&dir.path().join("c.mp4"), 64, 48, 25, av1);
        let err = small.unwrap_err().to_string();
        assert!(
            err.contains("c.mp4") && err.contains("at least 64x64"),
            "{err}"
        );
    }
}
