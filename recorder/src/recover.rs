//! Reading an episode file that may have been cut short (the recorder crashed or was killed):
//! every message of every complete chunk before the cut, and every metadata record.
//!
//! This is the tolerant reader the crash test uses. It walks the file's records in order with
//! [`mcap::read::LinearReader`] (end magic not required), unpacks each chunk whole with
//! [`mcap::read::ChunkReader`], and stops at the first record that does not parse (the partly
//! written chunk of a crash, or a corrupt byte), reporting why in [`Recovered::stopped`]. A
//! chunk is taken all or nothing, so a cut inside a chunk loses that chunk only.

use std::collections::{BTreeMap, HashMap};
use std::path::Path;

use mcap::read::{ChunkReader, LinearReader, Options};
use mcap::records::Record;

use crate::error::RecordError;

/// One recovered message.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RecoveredMessage {
    /// The channel's topic.
    pub topic: String,
    /// The channel's schema name (the full message type name).
    pub type_name: String,
    /// Receive time, ns since the epoch.
    pub log_time: u64,
    /// Header stamp, ns since the epoch.
    pub publish_time: u64,
    /// The CDR payload.
    pub data: Vec<u8>,
}

/// What [`recover`] read.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Recovered {
    /// Messages of the complete chunks, in file order.
    pub messages: Vec<RecoveredMessage>,
    /// Metadata records (name, map), in file order.
    pub metadata: Vec<(String, BTreeMap<String, String>)>,
    /// Complete chunks read.
    pub chunks: usize,
    /// Why reading stopped before the end of a finished file (`None`: the file is complete).
    pub stopped: Option<String>,
}

#[derive(Default)]
struct Tables {
    schemas: HashMap<u16, String>,
    channels: HashMap<u16, (String, u16)>,
}

impl Tables {
    /// Takes one record; `out` gets messages and metadata.
    fn take(&mut self, record: Record<'_>, out: &mut Recovered) -> Result<(), String> {
        match record {
            Record::Schema { header, .. } => {
                self.schemas.insert(header.id, header.name);
            }
            Record::Channel(c) => {
                self.channels.insert(c.id, (c.topic, c.schema_id));
            }
            Record::Message { header, data } => {
                let (topic, schema_id) = self
                    .channels
                    .get(&header.channel_id)
                    .ok_or_else(|| format!("message on unknown channel {}", header.channel_id))?;
                out.messages.push(RecoveredMessage {
                    topic: topic.clone(),
                    type_name: self.schemas.get(schema_id).cloned().unwrap_or_default(),
                    log_time: header.log_time,
                    publish_time: header.publish_time,
                    data: data.into_owned(),
                });
            }
            Record::Metadata(m) => out.metadata.push((m.name, m.metadata)),
            _ => {}
        }
        Ok(())
    }
}

/// Reads what can be read of the MCAP file at `path` (see the module documentation). Fails
/// only if the file cannot be read or does not start with the MCAP magic.
pub fn recover(path: &Path) -> Result<Recovered, RecordError> {
    let bytes = std::fs::read(path).map_err(|e| RecordError::io(path, e))?;
    recover_bytes(&bytes).map_err(|e| RecordError::mcap(path, e))
}

/// [`recover`] over the bytes of a file.
pub fn recover_bytes(bytes: &[u8]) -> Result<Recovered, mcap::McapError> {
    let mut out = Recovered::default();
    let mut tables = Tables::default();
    let mut saw_footer = false;
    let reader = LinearReader::new_with_options(bytes, Options::IgnoreEndMagic.into())?;
    for record in reader {
        let record = match record {
            Ok(r) => r,
            Err(e) => {
                out.stopped = Some(format!("record does not parse: {e}"));
                return Ok(out);
            }
        };
        match record {
            Record::Chunk { header, data } => {
                // All or nothing: parse the whole chunk before taking its records.
                let records: Result<Vec<Record<'_>>, _> =
                    ChunkReader::new(header, &data).and_then(|r| r.collect());
                match records {
                    Ok(records) => {
                        for r in records {
                            if let Err(e) = tables.take(r, &mut out) {
                                out.stopped = Some(e);
                                return Ok(out);
                            }
                        }
                        out.chunks += 1;
                    }
                    Err(e) => {
                        out.stopped = Some(format!("chunk does not decode: {e}"));
                        return Ok(out);
                    }
                }
            }
            Record::Footer(_) => saw_footer = true,
            other => {
                if let Err(e) = tables.take(other, &mut out) {
                    out.stopped = Some(e);
                    return Ok(out);
                }
            }
        }
    }
    if !saw_footer {
        out.stopped = Some("the file ends before its footer".into());
    }
    Ok(out)
}
