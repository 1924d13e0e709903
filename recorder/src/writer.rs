//! [`EpisodeWriter`]: one MCAP file of one episode.
//!
//! Layout, as Foxglove and the Python `mcap-ros2-support` decoder expect it:
//! - one schema per message type: encoding `ros2msg`, name = the full type name
//!   (`vca_msgs/msg/ActionChunk`), data = [`MsgDef::ros2msg_schema`];
//! - one channel per (topic key, message type): message encoding `cdr`, channel metadata
//!   [`MCAP_METADATA_KEY`] = [`PROTOCOL_VERSION`];
//! - every message: `log_time` = when the recorder received it, `publish_time` = its header
//!   stamp, data = the CDR bytes exactly as they arrived (never re-encoded);
//! - masks additionally as one `sensor_msgs/msg/Image` (`mono8`, 0/255) per present class on
//!   the derived channel `<masks key>/class_<id>`, so that Foxglove displays them.
//!
//! Crash safety: messages go into zstd-compressed chunks, which are buffered in memory and
//! written whole (`disable_seeking`) straight to the file (no user-space buffer), so that after
//! a `kill -9` the file holds every chunk completed before it. A chunk is completed when it
//! reaches [`WriterOptions::chunk_size`] bytes or when [`WriterOptions::flush_interval`] has
//! passed since the last one ([`EpisodeWriter::tick`] checks the time bound without a
//! message). [`crate::recover()`] reads such a truncated file.

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use mcap::records::{MessageHeader, Metadata};
use mcap::{Compression, WriteOptions};
use vca_protocol::msg::{Header, Image, Masks};
use vca_protocol::version::{MCAP_METADATA_KEY, PROTOCOL_VERSION};
use vca_protocol::{AnyMessage, Message, MsgDef, rle};

use crate::error::RecordError;

/// Schema encoding of every channel.
pub const SCHEMA_ENCODING: &str = "ros2msg";
/// Message encoding of every channel.
pub const MESSAGE_ENCODING: &str = "cdr";
/// MCAP profile written in the header.
pub const PROFILE: &str = "ros2";

/// How an [`EpisodeWriter`] chunks and compresses.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct WriterOptions {
    /// Uncompressed bytes after which a chunk is completed and written.
    pub chunk_size: u64,
    /// Longest time a message waits in memory before its chunk is written.
    pub flush_interval: Duration,
    /// zstd level (0: the library's default).
    pub compression_level: u32,
}

impl Default for WriterOptions {
    /// 1 MiB chunks, written at least once a second, zstd level 3.
    fn default() -> Self {
        WriterOptions {
            chunk_size: 1024 * 1024,
            flush_interval: Duration::from_secs(1),
            compression_level: 3,
        }
    }
}

/// The definition of a top-level type by its full name.
pub fn def_of(type_name: &str) -> Option<&'static MsgDef> {
    AnyMessage::DEFS
        .iter()
        .copied()
        .find(|d| d.name == type_name)
}

/// The header of any top-level message (every one has one).
pub fn header_of(msg: &AnyMessage) -> &Header {
    match msg {
        AnyMessage::Image(m) => &m.header,
        AnyMessage::CompressedImage(m) => &m.header,
        AnyMessage::JointState(m) => &m.header,
        AnyMessage::Proprio(m) => &m.header,
        AnyMessage::Action(m) => &m.header,
        AnyMessage::ActionChunk(m) => &m.header,
        AnyMessage::Prompt(m) => &m.header,
        AnyMessage::Masks(m) => &m.header,
        AnyMessage::RtStatus(m) => &m.header,
        AnyMessage::OperatorCommand(m) => &m.header,
        AnyMessage::WorkerHealth(m) => &m.header,
    }
}

/// The derived topic on which the mono8 image of class `class_id` of the masks published on
/// `masks_key` is recorded.
pub fn mask_image_topic(masks_key: &str, class_id: u8) -> String {
    format!("{masks_key}/class_{class_id}")
}

/// The mono8 images (0 background, 255 object) of the present classes of `masks`, with their
/// class ids; the images carry the masks' header.
pub fn mask_images(masks: &Masks) -> Result<Vec<(u8, Image)>, RecordError> {
    let pixels = masks.width as usize * masks.height as usize;
    let mut out = Vec::new();
    for class in masks.classes.iter().filter(|c| c.present) {
        let mut data = rle::decode(&class.rle, pixels).map_err(RecordError::Mask)?;
        for p in &mut data {
            *p = if *p != 0 { 255 } else { 0 };
        }
        out.push((
            class.class_id,
            Image {
                header: masks.header.clone(),
                height: masks.height,
                width: masks.width,
                encoding: "mono8".into(),
                is_bigendian: 0,
                step: masks.width,
                data,
            },
        ));
    }
    Ok(out)
}

/// One episode's MCAP file, open for writing.
pub struct EpisodeWriter {
    writer: mcap::Writer<File>,
    path: PathBuf,
    options: WriterOptions,
    schemas: HashMap<&'static str, u16>,
    channels: HashMap<(String, &'static str), (u16, u32)>,
    last_flush: Instant,
    messages: u64,
}

impl std::fmt::Debug for EpisodeWriter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("EpisodeWriter")
            .field("path", &self.path)
            .field("channels", &self.channels.len())
            .field("messages", &self.messages)
            .finish_non_exhaustive()
    }
}

impl EpisodeWriter {
    /// Creates (or truncates) the file at `path` and writes the MCAP header.
    pub fn create(path: &Path, options: WriterOptions) -> Result<EpisodeWriter, RecordError> {
        let file = File::create(path).map_err(|e| RecordError::io(path, e))?;
        let writer = WriteOptions::new()
            .profile(PROFILE)
            .library(concat!("vca-recorder ", env!("CARGO_PKG_VERSION")))
            .compression(Some(Compression::Zstd))
            .compression_level(options.compression_level)
            .chunk_size(Some(options.chunk_size))
            .use_chunks(true)
            .disable_seeking(true)
            .create(file)
            .map_err(|e| RecordError::mcap(path, e))?;
        Ok(EpisodeWriter {
            writer,
            path: path.to_owned(),
            options,
            schemas: HashMap::new(),
            channels: HashMap::new(),
            last_flush: Instant::now(),
            messages: 0,
        })
    }

    /// The file being written.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Messages written so far (mask images included).
    pub fn messages(&self) -> u64 {
        self.messages
    }

    fn channel(&mut self, topic: &str, def: &'static MsgDef) -> Result<(u16, u32), RecordError> {
        if let Some(&c) = self.channels.get(&(topic.to_owned(), def.name)) {
            return Ok(c);
        }
        let schema_id = match self.schemas.get(def.name) {
            Some(&id) => id,
            None => {
                let id = self
                    .writer
                    .add_schema(def.name, SCHEMA_ENCODING, def.ros2msg_schema().as_bytes())
                    .map_err(|e| RecordError::mcap(&self.path, e))?;
                self.schemas.insert(def.name, id);
                id
            }
        };
        let metadata =
            BTreeMap::from([(MCAP_METADATA_KEY.to_owned(), PROTOCOL_VERSION.to_string())]);
        let id = self
            .writer
            .add_channel(schema_id, topic, MESSAGE_ENCODING, &metadata)
            .map_err(|e| RecordError::mcap(&self.path, e))?;
        self.channels.insert((topic.to_owned(), def.name), (id, 0));
        Ok((id, 0))
    }

    /// Writes one message of type `type_name` received on `topic`: `payload` is its CDR
    /// encoding as received, `log_time` the receive time and `publish_time` its header stamp
    /// (both ns since the epoch).
    pub fn write_raw(
        &mut self,
        topic: &str,
        type_name: &str,
        payload: &[u8],
        log_time: u64,
        publish_time: u64,
    ) -> Result<(), RecordError> {
        let def = def_of(type_name).ok_or_else(|| RecordError::UnknownType(type_name.into()))?;
        let (channel_id, sequence) = self.channel(topic, def)?;
        self.writer
            .write_to_known_channel(
                &MessageHeader {
                    channel_id,
                    sequence,
                    log_time,
                    publish_time,
                },
                payload,
            )
            .map_err(|e| RecordError::mcap(&self.path, e))?;
        if let Some(c) = self.channels.get_mut(&(topic.to_owned(), def.name)) {
            c.1 = c.1.wrapping_add(1);
        }
        self.messages += 1;
        self.tick()
    }

    /// Writes the mono8 image of every present class of `masks` (received on `masks_key` at
    /// `log_time`) on its derived channel ([`mask_image_topic`]).
    pub fn write_mask_images(
        &mut self,
        masks_key: &str,
        masks: &Masks,
        log_time: u64,
    ) -> Result<(), RecordError> {
        let publish_time = stamp_ns(&masks.header);
        for (class_id, image) in mask_images(masks)? {
            let bytes = vca_protocol::encode(&image).map_err(RecordError::Encode)?;
            self.write_raw(
                &mask_image_topic(masks_key, class_id),
                Image::DEF.name,
                &bytes,
                log_time,
                publish_time,
            )?;
        }
        Ok(())
    }

    /// Writes a metadata record `name` (outside chunks: it is on disk when this returns).
    pub fn write_metadata(
        &mut self,
        name: &str,
        metadata: BTreeMap<String, String>,
    ) -> Result<(), RecordError> {
        self.writer
            .write_metadata(&Metadata {
                name: name.to_owned(),
                metadata,
            })
            .map_err(|e| RecordError::mcap(&self.path, e))?;
        self.last_flush = Instant::now();
        Ok(())
    }

    /// Completes the current chunk if [`WriterOptions::flush_interval`] has passed since the
    /// last one was written.
    pub fn tick(&mut self) -> Result<(), RecordError> {
        if self.last_flush.elapsed() >= self.options.flush_interval {
            self.flush()?;
        }
        Ok(())
    }

    /// Completes the current chunk and writes it to the file now.
    pub fn flush(&mut self) -> Result<(), RecordError> {
        self.writer
            .flush()
            .map_err(|e| RecordError::mcap(&self.path, e))?;
        self.last_flush = Instant::now();
        Ok(())
    }

    /// Writes the last chunk, the summary and the footer, and syncs the file to disk.
    pub fn finish(mut self) -> Result<PathBuf, RecordError> {
        self.writer
            .finish()
            .map_err(|e| RecordError::mcap(&self.path, e))?;
        let file = self.writer.into_inner();
        file.sync_all()
            .map_err(|e| RecordError::io(&self.path, e))?;
        Ok(self.path)
    }
}

/// A header's stamp in ns since the epoch (0 for stamps before it).
pub fn stamp_ns(header: &Header) -> u64 {
    u64::try_from(header.stamp.as_nanos()).unwrap_or(0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use vca_protocol::sample;

    fn write_three(options: WriterOptions) -> (tempfile::TempDir, PathBuf, EpisodeWriter) {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("e.mcap.part");
        let mut w = EpisodeWriter::create(&path, options).unwrap();
        let msg = sample::all().remove(0);
        for t in 0..3 {
            w.write_raw(
                "vca/r/camera/head",
                msg.type_name(),
                &msg.encode().unwrap(),
                t,
                t,
            )
            .unwrap();
        }
        (dir, path, w)
    }

    #[test]
    fn the_time_bound_completes_chunks_without_waiting_for_the_size() {
        let (_dir, path, _w) = write_three(WriterOptions {
            flush_interval: Duration::ZERO,
            ..WriterOptions::default()
        });
        // Still open (as after a crash): every message is on disk in its own chunk.
        let got = crate::recover(&path).unwrap();
        assert_eq!(got.chunks, 3);
        assert_eq!(got.messages.len(), 3);
    }

    #[test]
    fn messages_wait_in_memory_until_a_bound_is_reached() {
        let (_dir, path, mut w) = write_three(WriterOptions {
            flush_interval: Duration::from_secs(3600),
            ..WriterOptions::default()
        });
        assert_eq!(crate::recover(&path).unwrap().messages.len(), 0);
        w.flush().unwrap();
        assert_eq!(crate::recover(&path).unwrap().messages.len(), 3);
        w.finish().unwrap();
        let got = crate::recover(&path).unwrap();
        assert_eq!((got.chunks, got.messages.len(), got.stopped), (1, 3, None));
    }

    #[test]
    fn unknown_types_and_mask_images() {
        let (_dir, _path, mut w) = write_three(WriterOptions::default());
        assert!(matches!(
            w.write_raw("k", "vca_msgs/msg/Nope", &[], 0, 0),
            Err(RecordError::UnknownType(_))
        ));
        let masks = sample::all()
            .into_iter()
            .find_map(|m| match m {
                AnyMessage::Masks(m) => Some(m),
                _ => None,
            })
            .unwrap();
        let images = mask_images(&masks).unwrap();
        assert_eq!(images.len(), 1, "one present class");
        let (id, img) = &images[0];
        assert_eq!(*id, 0);
        assert_eq!(img.data.iter().filter(|&&p| p == 255).count(), 12);
        assert!(img.data.iter().all(|&p| p == 0 || p == 255));
        assert_eq!(mask_image_topic("vca/r/masks", 3), "vca/r/masks/class_3");
    }
}
