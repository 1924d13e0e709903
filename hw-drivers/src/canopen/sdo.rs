//! SDO (CiA 301 service data objects): the frame codec both sides share, named abort codes,
//! and a non-blocking, allocation-free [`SdoClient`].
//!
//! Requests go to COB-ID `0x600 + node`, responses come from `0x580 + node`; every SDO frame
//! carries 8 bytes. Values up to 4 bytes travel *expedited* (in the initiate frame); longer ones
//! *segmented*, 7 bytes per segment with a toggle bit that alternates.

use std::fmt;

use super::{NodeId, ObjectAddr, cob};
use crate::can::{CanError, CanFrame};

/// Largest value the client transfers, bytes (its buffer is inline, so transfers never
/// allocate).
pub const SDO_BUFFER: usize = 256;

/// An SDO abort code (CiA 301 table 22), with names for the standard ones.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct AbortCode(pub u32);

impl AbortCode {
    /// Toggle bit not alternated.
    pub const TOGGLE_BIT: Self = Self(0x0503_0000);
    /// SDO protocol timed out.
    pub const TIMEOUT: Self = Self(0x0504_0000);
    /// Client/server command specifier not valid or unknown.
    pub const BAD_COMMAND: Self = Self(0x0504_0001);
    /// Out of memory.
    pub const OUT_OF_MEMORY: Self = Self(0x0504_0005);
    /// Unsupported access to an object.
    pub const UNSUPPORTED_ACCESS: Self = Self(0x0601_0000);
    /// Attempt to read a write-only object.
    pub const WRITE_ONLY: Self = Self(0x0601_0001);
    /// Attempt to write a read-only object.
    pub const READ_ONLY: Self = Self(0x0601_0002);
    /// Object does not exist in the object dictionary.
    pub const NO_OBJECT: Self = Self(0x0602_0000);
    /// Object cannot be mapped to the PDO.
    pub const NOT_MAPPABLE: Self = Self(0x0604_0041);
    /// The number and length of the objects to be mapped would exceed the PDO length.
    pub const PDO_TOO_LONG: Self = Self(0x0604_0042);
    /// General parameter incompatibility.
    pub const PARAMETER_INCOMPATIBLE: Self = Self(0x0604_0043);
    /// Access failed due to a hardware error.
    pub const HARDWARE: Self = Self(0x0606_0000);
    /// Data type does not match, length of service parameter does not match.
    pub const WRONG_LENGTH: Self = Self(0x0607_0010);
    /// Data type does not match, length of service parameter too high.
    pub const TOO_LONG: Self = Self(0x0607_0012);
    /// Data type does not match, length of service parameter too low.
    pub const TOO_SHORT: Self = Self(0x0607_0013);
    /// Sub-index does not exist.
    pub const NO_SUB_INDEX: Self = Self(0x0609_0011);
    /// Invalid value for parameter (download only).
    pub const INVALID_VALUE: Self = Self(0x0609_0030);
    /// Value of parameter written too high.
    pub const VALUE_TOO_HIGH: Self = Self(0x0609_0031);
    /// Value of parameter written too low.
    pub const VALUE_TOO_LOW: Self = Self(0x0609_0032);
    /// General error.
    pub const GENERAL: Self = Self(0x0800_0000);
    /// Data cannot be transferred or stored to the application.
    pub const CANNOT_STORE: Self = Self(0x0800_0020);
    /// ... because of local control.
    pub const LOCAL_CONTROL: Self = Self(0x0800_0021);
    /// ... because of the present device state.
    pub const DEVICE_STATE: Self = Self(0x0800_0022);

    /// The standard's description, `None` for a vendor-specific code.
    pub const fn name(self) -> Option<&'static str> {
        Some(match self.0 {
            0x0503_0000 => "toggle bit not alternated",
            0x0504_0000 => "SDO protocol timed out",
            0x0504_0001 => "client/server command specifier not valid or unknown",
            0x0504_0002 => "invalid block size",
            0x0504_0005 => "out of memory",
            0x0601_0000 => "unsupported access to an object",
            0x0601_0001 => "attempt to read a write only object",
            0x0601_0002 => "attempt to write a read only object",
            0x0602_0000 => "object does not exist in the object dictionary",
            0x0604_0041 => "object cannot be mapped to the PDO",
            0x0604_0042 => {
                "the number and length of the objects to be mapped would exceed PDO length"
            }
            0x0604_0043 => "general parameter incompatibility",
            0x0604_0047 => "general internal incompatibility in the device",
            0x0606_0000 => "access failed due to a hardware error",
            0x0607_0010 => "data type does not match, length of service parameter does not match",
            0x0607_0012 => "data type does not match, length of service parameter too high",
            0x0607_0013 => "data type does not match, length of service parameter too low",
            0x0609_0011 => "sub-index does not exist",
            0x0609_0030 => "invalid value for parameter",
            0x0609_0031 => "value of parameter written too high",
            0x0609_0032 => "value of parameter written too low",
            0x0609_0036 => "maximum value is less than minimum value",
            0x0800_0000 => "general error",
            0x0800_0020 => "data cannot be transferred or stored to the application",
            0x0800_0021 => "data cannot be transferred or stored because of local control",
            0x0800_0022 => {
                "data cannot be transferred or stored because of the present device state"
            }
            0x0800_0023 => {
                "object dictionary dynamic generation fails or no object dictionary is present"
            }
            _ => return None,
        })
    }
}

impl fmt::Display for AbortCode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.name() {
            Some(n) => write!(f, "{n} (abort code {:#010x})", self.0),
            None => write!(f, "vendor-specific abort code {:#010x}", self.0),
        }
    }
}

/// An SDO transfer failed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum SdoError {
    /// The server (or the client) aborted the transfer.
    #[error("SDO {node}, {addr}: aborted: {code}")]
    Aborted {
        /// The server.
        node: NodeId,
        /// The object.
        addr: ObjectAddr,
        /// Why.
        code: AbortCode,
    },
    /// No answer within the timeout, after every retry.
    #[error("SDO {node}, {addr}: no response after {attempts} attempt(s) of {timeout_ms} ms each")]
    Timeout {
        /// The server.
        node: NodeId,
        /// The object.
        addr: ObjectAddr,
        /// Attempts made (1 + retries).
        attempts: u8,
        /// Timeout per attempt, ms.
        timeout_ms: u32,
    },
    /// The server answered something the protocol does not allow here.
    #[error("SDO {node}, {addr}: protocol error: {what}")]
    Protocol {
        /// The server.
        node: NodeId,
        /// The object.
        addr: ObjectAddr,
        /// What was wrong.
        what: &'static str,
    },
    /// The value does not fit the client's buffer ([`SDO_BUFFER`] bytes) or the expected size.
    #[error("SDO {node}, {addr}: value of {len} bytes exceeds {capacity} bytes")]
    TooLong {
        /// The server.
        node: NodeId,
        /// The object.
        addr: ObjectAddr,
        /// Size announced or sent.
        len: usize,
        /// Capacity.
        capacity: usize,
    },
    /// A transfer is already running on this client.
    #[error("SDO {node}: a transfer is already in progress")]
    Busy {
        /// The server.
        node: NodeId,
    },
    /// The value read has an unexpected length.
    #[error("SDO {node}, {addr}: expected {expected} bytes, got {got}")]
    UnexpectedLength {
        /// The server.
        node: NodeId,
        /// The object.
        addr: ObjectAddr,
        /// Bytes expected.
        expected: usize,
        /// Bytes received.
        got: usize,
    },
    /// The request could not be sent.
    #[error("SDO {node}, {addr}: could not send: {reason}")]
    Send {
        /// The server.
        node: NodeId,
        /// The object.
        addr: ObjectAddr,
        /// The transport's error, reduced to its message class.
        reason: SendFailure,
    },
}

/// Why a request could not be sent (a `Copy` summary of [`CanError`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum SendFailure {
    /// The bus is off.
    #[error("bus-off")]
    BusOff,
    /// The transmit queue is full.
    #[error("transmit queue full")]
    QueueFull,
    /// Anything else (I/O, closed).
    #[error("transport error")]
    Other,
}

impl From<&CanError> for SendFailure {
    fn from(e: &CanError) -> Self {
        match e {
            CanError::BusOff => Self::BusOff,
            CanError::TxQueueFull { .. } => Self::QueueFull,
            _ => Self::Other,
        }
    }
}

/// A client -> server SDO frame (COB-ID `0x600 + node`), decoded.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Request {
    /// Initiate download. `expedited`: `data[..len]` is the value; otherwise `size` (if
    /// indicated) announces a segmented transfer.
    InitiateDownload {
        /// Object.
        addr: ObjectAddr,
        /// Value travels in this frame.
        expedited: bool,
        /// Bytes valid in `data` (expedited) or the announced total size (segmented);
        /// `None` when the size is not indicated.
        size: Option<u32>,
        /// Expedited payload.
        data: [u8; 4],
    },
    /// Download segment.
    DownloadSegment {
        /// Toggle bit.
        toggle: bool,
        /// Last segment.
        last: bool,
        /// Payload bytes valid (1..=7, or 0).
        len: u8,
        /// Payload.
        data: [u8; 7],
    },
    /// Initiate upload.
    InitiateUpload {
        /// Object.
        addr: ObjectAddr,
    },
    /// Upload segment request.
    UploadSegment {
        /// Toggle bit.
        toggle: bool,
    },
    /// Abort.
    Abort {
        /// Object.
        addr: ObjectAddr,
        /// Why.
        code: AbortCode,
    },
}

/// A server -> client SDO frame (COB-ID `0x580 + node`), decoded.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Response {
    /// Initiate upload response: expedited value, or the size of a segmented one.
    InitiateUpload {
        /// Object.
        addr: ObjectAddr,
        /// Value travels in this frame.
        expedited: bool,
        /// Bytes valid (expedited) or total size (segmented), `None` if not indicated.
        size: Option<u32>,
        /// Expedited payload.
        data: [u8; 4],
    },
    /// Upload segment response.
    UploadSegment {
        /// Toggle bit.
        toggle: bool,
        /// Last segment.
        last: bool,
        /// Bytes valid.
        len: u8,
        /// Payload.
        data: [u8; 7],
    },
    /// Initiate download response.
    InitiateDownload {
        /// Object.
        addr: ObjectAddr,
    },
    /// Download segment response.
    DownloadSegment {
        /// Toggle bit.
        toggle: bool,
    },
    /// Abort.
    Abort {
        /// Object.
        addr: ObjectAddr,
        /// Why.
        code: AbortCode,
    },
}

fn addr_bytes(b: &mut [u8; 8], addr: ObjectAddr) {
    b[1..3].copy_from_slice(&addr.index.to_le_bytes());
    b[3] = addr.sub;
}

fn addr_of(b: &[u8; 8]) -> ObjectAddr {
    ObjectAddr::new(u16::from_le_bytes([b[1], b[2]]), b[3])
}

fn word(b: &[u8; 8]) -> u32 {
    u32::from_le_bytes([b[4], b[5], b[6], b[7]])
}

fn seg_data(b: &[u8; 8]) -> [u8; 7] {
    let mut d = [0; 7];
    d.copy_from_slice(&b[1..8]);
    d
}

/// Command byte and payload of an initiate frame (shared by download request and upload
/// response; `base` is `0x20` or `0x40`).
fn encode_initiate(
    base: u8,
    addr: ObjectAddr,
    expedited: bool,
    size: Option<u32>,
    data: [u8; 4],
) -> [u8; 8] {
    let mut b = [0u8; 8];
    addr_bytes(&mut b, addr);
    b[0] = base;
    match (expedited, size) {
        (true, Some(n)) => {
            let n = n.min(4) as u8;
            b[0] |= ((4 - n) << 2) | 0x03;
            b[4..8].copy_from_slice(&data);
        }
        (true, None) => {
            b[0] |= 0x02;
            b[4..8].copy_from_slice(&data);
        }
        (false, Some(n)) => {
            b[0] |= 0x01;
            b[4..8].copy_from_slice(&n.to_le_bytes());
        }
        (false, None) => {}
    }
    b
}

fn decode_initiate(b: &[u8; 8]) -> (ObjectAddr, bool, Option<u32>, [u8; 4]) {
    let expedited = b[0] & 0x02 != 0;
    let indicated = b[0] & 0x01 != 0;
    let mut data = [0; 4];
    if expedited {
        data.copy_from_slice(&b[4..8]);
    }
    let size = match (expedited, indicated) {
        (true, true) => Some(4 - u32::from((b[0] >> 2) & 0x03)),
        (false, true) => Some(word(b)),
        _ => None,
    };
    (addr_of(b), expedited, size, data)
}

fn encode_segment(base: u8, toggle: bool, last: bool, len: u8, data: [u8; 7]) -> [u8; 8] {
    let len = len.min(7);
    let mut b = [0u8; 8];
    b[0] = base | (u8::from(toggle) << 4) | ((7 - len) << 1) | u8::from(last);
    b[1..8].copy_from_slice(&data);
    b
}

fn abort_bytes(addr: ObjectAddr, code: AbortCode) -> [u8; 8] {
    let mut b = [0u8; 8];
    b[0] = 0x80;
    addr_bytes(&mut b, addr);
    b[4..8].copy_from_slice(&code.0.to_le_bytes());
    b
}

impl Request {
    /// The 8 data bytes.
    pub fn encode(&self) -> [u8; 8] {
        match *self {
            Self::InitiateDownload {
                addr,
                expedited,
                size,
                data,
            } => encode_initiate(0x20, addr, expedited, size, data),
            Self::DownloadSegment {
                toggle,
                last,
                len,
                data,
            } => encode_segment(0x00, toggle, last, len, data),
            Self::InitiateUpload { addr } => {
                let mut b = [0u8; 8];
                b[0] = 0x40;
                addr_bytes(&mut b, addr);
                b
            }
            Self::UploadSegment { toggle } => {
                let mut b = [0u8; 8];
                b[0] = 0x60 | (u8::from(toggle) << 4);
                b
            }
            Self::Abort { addr, code } => abort_bytes(addr, code),
        }
    }

    /// Decodes a request; `None` for a frame that is not 8 bytes or has an unknown command
    /// specifier (the server answers [`AbortCode::BAD_COMMAND`]).
    pub fn decode(data: &[u8]) -> Option<Self> {
        let b: &[u8; 8] = data.try_into().ok()?;
        Some(match b[0] >> 5 {
            0 => Self::DownloadSegment {
                toggle: b[0] & 0x10 != 0,
                last: b[0] & 0x01 != 0,
                len: 7 - ((b[0] >> 1) & 0x07),
                data: seg_data(b),
            },
            1 => {
                let (addr, expedited, size, data) = decode_initiate(b);
                Self::InitiateDownload {
                    addr,
                    expedited,
                    size,
                    data,
                }
            }
            2 => Self::InitiateUpload { addr: addr_of(b) },
            3 => Self::UploadSegment {
                toggle: b[0] & 0x10 != 0,
            },
            4 => Self::Abort {
                addr: addr_of(b),
                code: AbortCode(word(b)),
            },
            _ => return None,
        })
    }

    /// The frame to `node`'s SDO server.
    pub fn to_frame(&self, node: NodeId) -> CanFrame {
        sdo_frame(cob::SDO_RX + u16::from(node.get()), &self.encode())
    }
}

impl Response {
    /// The 8 data bytes.
    pub fn encode(&self) -> [u8; 8] {
        match *self {
            Self::InitiateUpload {
                addr,
                expedited,
                size,
                data,
            } => encode_initiate(0x40, addr, expedited, size, data),
            Self::UploadSegment {
                toggle,
                last,
                len,
                data,
            } => encode_segment(0x00, toggle, last, len, data),
            Self::InitiateDownload { addr } => {
                let mut b = [0u8; 8];
                b[0] = 0x60;
                addr_bytes(&mut b, addr);
                b
            }
            Self::DownloadSegment { toggle } => {
                let mut b = [0u8; 8];
                b[0] = 0x20 | (u8::from(toggle) << 4);
                b
            }
            Self::Abort { addr, code } => abort_bytes(addr, code),
        }
    }

    /// Decodes a response; `None` for a frame that is not 8 bytes or an unknown specifier.
    pub fn decode(data: &[u8]) -> Option<Self> {
        let b: &[u8; 8] = data.try_into().ok()?;
        Some(match b[0] >> 5 {
            0 => Self::UploadSegment {
                toggle: b[0] & 0x10 != 0,
                last: b[0] & 0x01 != 0,
                len: 7 - ((b[0] >> 1) & 0x07),
                data: seg_data(b),
            },
            1 => Self::DownloadSegment {
                toggle: b[0] & 0x10 != 0,
            },
            2 => {
                let (addr, expedited, size, data) = decode_initiate(b);
                Self::InitiateUpload {
                    addr,
                    expedited,
                    size,
                    data,
                }
            }
            3 => Self::InitiateDownload { addr: addr_of(b) },
            4 => Self::Abort {
                addr: addr_of(b),
                code: AbortCode(word(b)),
            },
            _ => return None,
        })
    }

    /// The frame from `node`'s SDO server.
    pub fn to_frame(&self, node: NodeId) -> CanFrame {
        sdo_frame(cob::SDO_TX + u16::from(node.get()), &self.encode())
    }
}

fn sdo_frame(id: u16, data: &[u8; 8]) -> CanFrame {
    CanFrame::standard(id, data)
        .unwrap_or_else(|_| unreachable!("SDO COB-IDs are 11-bit and SDO frames carry 8 bytes"))
}

/// What the client is doing.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Phase {
    Idle,
    /// Waiting for the initiate response.
    Initiate,
    /// Segmented download: waiting for the response to the segment ending at `pos`.
    DownloadSegment {
        toggle: bool,
        end: usize,
    },
    /// Segmented upload: waiting for a segment with this toggle.
    UploadSegment {
        toggle: bool,
    },
    /// Finished; the outcome waits to be taken.
    Done,
}

/// What a transfer is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Kind {
    Upload,
    Download,
}

/// A finished transfer.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SdoDone {
    /// A value was written.
    Downloaded(ObjectAddr),
    /// A value of this many bytes was read; it is in [`SdoClient::data`].
    Uploaded(ObjectAddr, usize),
}

/// Non-blocking SDO client for one server: one transfer at a time, timeouts and retries, all
/// state inline (no allocation, `Copy`-free but fixed size).
///
/// Drive it with [`SdoClient::start_upload`] / [`SdoClient::start_download`] (which return the
/// first frame to send), [`SdoClient::on_response`] for every frame from `0x580 + node`, and
/// [`SdoClient::on_tick`] regularly (it returns a retry, or an abort frame after the last
/// attempt). [`SdoClient::take_outcome`] returns the result once. Real-time safe: every method
/// is O(1) plus copying at most [`SDO_BUFFER`] bytes, and never allocates.
#[derive(Clone, Debug)]
pub struct SdoClient {
    node: NodeId,
    timeout_ns: u64,
    retries: u8,
    phase: Phase,
    kind: Kind,
    addr: ObjectAddr,
    attempts: u8,
    deadline_ns: u64,
    /// Download: the value; upload: what arrived so far.
    buf: [u8; SDO_BUFFER],
    /// Download: value length; upload: bytes received.
    len: usize,
    /// Upload: size announced by the server, if any.
    announced: Option<usize>,
    outcome: Option<Result<SdoDone, SdoError>>,
}

impl SdoClient {
    /// A client for `node` with a per-attempt `timeout_ns` and `retries` extra attempts.
    pub fn new(node: NodeId, timeout_ns: u64, retries: u8) -> Self {
        Self {
            node,
            timeout_ns,
            retries,
            phase: Phase::Idle,
            kind: Kind::Upload,
            addr: ObjectAddr::new(0, 0),
            attempts: 0,
            deadline_ns: 0,
            buf: [0; SDO_BUFFER],
            len: 0,
            announced: None,
            outcome: None,
        }
    }

    /// The server's node id.
    pub fn node(&self) -> NodeId {
        self.node
    }

    /// `true` while a transfer runs (its outcome not yet available).
    pub fn is_busy(&self) -> bool {
        !matches!(self.phase, Phase::Idle | Phase::Done)
    }

    /// The object of the current or last transfer.
    pub fn addr(&self) -> ObjectAddr {
        self.addr
    }

    /// The value of the last successful upload (empty otherwise).
    pub fn data(&self) -> &[u8] {
        if self.kind == Kind::Upload {
            &self.buf[..self.len]
        } else {
            &[]
        }
    }

    /// Takes the outcome of a finished transfer (once); the client is then idle.
    pub fn take_outcome(&mut self) -> Option<Result<SdoDone, SdoError>> {
        let o = self.outcome.take();
        if o.is_some() {
            self.phase = Phase::Idle;
        }
        o
    }

    /// Starts reading `addr`; returns the frame to send.
    ///
    /// # Errors
    /// [`SdoError::Busy`] while a transfer runs.
    pub fn start_upload(&mut self, addr: ObjectAddr, now_ns: u64) -> Result<CanFrame, SdoError> {
        self.begin(addr, Kind::Upload, now_ns)?;
        Ok(self.initiate_frame())
    }

    /// Starts writing `data` to `addr` (expedited up to 4 bytes, segmented above); returns the
    /// frame to send.
    ///
    /// # Errors
    /// [`SdoError::Busy`] while a transfer runs, [`SdoError::TooLong`] above [`SDO_BUFFER`].
    pub fn start_download(
        &mut self,
        addr: ObjectAddr,
        data: &[u8],
        now_ns: u64,
    ) -> Result<CanFrame, SdoError> {
        if data.len() > SDO_BUFFER {
            return Err(SdoError::TooLong {
                node: self.node,
                addr,
                len: data.len(),
                capacity: SDO_BUFFER,
            });
        }
        self.begin(addr, Kind::Download, now_ns)?;
        self.buf[..data.len()].copy_from_slice(data);
        self.len = data.len();
        Ok(self.initiate_frame())
    }

    fn begin(&mut self, addr: ObjectAddr, kind: Kind, now_ns: u64) -> Result<(), SdoError> {
        if self.is_busy() {
            return Err(SdoError::Busy { node: self.node });
        }
        self.kind = kind;
        self.addr = addr;
        self.attempts = 1;
        self.len = 0;
        self.announced = None;
        self.outcome = None;
        self.phase = Phase::Initiate;
        self.deadline_ns = now_ns.saturating_add(self.timeout_ns);
        Ok(())
    }

    fn initiate_frame(&self) -> CanFrame {
        let req = match self.kind {
            Kind::Upload => Request::InitiateUpload { addr: self.addr },
            Kind::Download if self.len <= 4 => {
                let mut data = [0; 4];
                data[..self.len].copy_from_slice(&self.buf[..self.len]);
                Request::InitiateDownload {
                    addr: self.addr,
                    expedited: true,
                    size: Some(self.len as u32),
                    data,
                }
            }
            Kind::Download => Request::InitiateDownload {
                addr: self.addr,
                expedited: false,
                size: Some(self.len as u32),
                data: [0; 4],
            },
        };
        req.to_frame(self.node)
    }

    fn finish(&mut self, r: Result<SdoDone, SdoError>) {
        if r.is_err() && self.kind == Kind::Upload {
            self.len = 0;
        }
        self.outcome = Some(r);
        self.phase = Phase::Done;
    }

    /// Fails the transfer with a protocol error and returns the abort frame for the server.
    /// Whether `resp` is an initiate response for another object or of the other kind while
    /// this transfer waits for its initiate response: the answer to an earlier transfer.
    fn answers_an_earlier_request(&self, resp: &Response) -> bool {
        match (self.phase, resp) {
            (Phase::Initiate, Response::InitiateDownload { addr }) => {
                *addr != self.addr || self.kind != Kind::Download
            }
            (Phase::Initiate, Response::InitiateUpload { addr, .. }) => {
                *addr != self.addr || self.kind != Kind::Upload
            }
            _ => false,
        }
    }

    fn protocol_error(&mut self, what: &'static str, code: AbortCode) -> Option<CanFrame> {
        self.finish(Err(SdoError::Protocol {
            node: self.node,
            addr: self.addr,
            what,
        }));
        Some(
            Request::Abort {
                addr: self.addr,
                code,
            }
            .to_frame(self.node),
        )
    }

    fn next_download_segment(&mut self, start: usize, toggle: bool) -> CanFrame {
        let end = (start + 7).min(self.len);
        let mut data = [0; 7];
        data[..end - start].copy_from_slice(&self.buf[start..end]);
        self.phase = Phase::DownloadSegment { toggle, end };
        Request::DownloadSegment {
            toggle,
            last: end == self.len,
            len: (end - start) as u8,
            data,
        }
        .to_frame(self.node)
    }

    /// Handles a frame from the server (`0x580 + node`); returns the next frame to send, if any.
    pub fn on_response(&mut self, data: &[u8], now_ns: u64) -> Option<CanFrame> {
        if !self.is_busy() {
            return None;
        }
        let Some(resp) = Response::decode(data) else {
            return self.protocol_error("malformed response", AbortCode::BAD_COMMAND);
        };
        if self.answers_an_earlier_request(&resp) {
            // A duplicated or late frame (CAN repeats a frame after an error in its last bits;
            // a retry's answer can follow the original's): ignored, the awaited answer may
            // still come, and the timeout retries otherwise.
            return None;
        }
        self.deadline_ns = now_ns.saturating_add(self.timeout_ns);
        let node = self.node;
        let addr = self.addr;
        match (self.phase, resp) {
            (_, Response::Abort { code, .. }) => {
                self.finish(Err(SdoError::Aborted { node, addr, code }));
                None
            }
            (Phase::Initiate, Response::InitiateDownload { addr: a })
                if self.kind == Kind::Download =>
            {
                if a != addr {
                    return self.protocol_error("response for another object", AbortCode::GENERAL);
                }
                if self.len <= 4 {
                    self.finish(Ok(SdoDone::Downloaded(addr)));
                    None
                } else {
                    Some(self.next_download_segment(0, false))
                }
            }
            (Phase::DownloadSegment { toggle, end }, Response::DownloadSegment { toggle: t }) => {
                if t != toggle {
                    return self.protocol_error("toggle bit not alternated", AbortCode::TOGGLE_BIT);
                }
                if end == self.len {
                    self.finish(Ok(SdoDone::Downloaded(addr)));
                    None
                } else {
                    Some(self.next_download_segment(end, !toggle))
                }
            }
            (
                Phase::Initiate,
                Response::InitiateUpload {
                    addr: a,
                    expedited,
                    size,
                    data,
                },
            ) if self.kind == Kind::Upload => {
                if a != addr {
                    return self.protocol_error("response for another object", AbortCode::GENERAL);
                }
                if expedited {
                    let n = size.map_or(4, |s| s as usize).min(4);
                    self.buf[..n].copy_from_slice(&data[..n]);
                    self.len = n;
                    self.finish(Ok(SdoDone::Uploaded(addr, n)));
                    None
                } else {
                    let announced = size.map(|s| s as usize);
                    if let Some(n) = announced.filter(|&n| n > SDO_BUFFER) {
                        self.finish(Err(SdoError::TooLong {
                            node,
                            addr,
                            len: n,
                            capacity: SDO_BUFFER,
                        }));
                        return Some(
                            Request::Abort {
                                addr,
                                code: AbortCode::OUT_OF_MEMORY,
                            }
                            .to_frame(node),
                        );
                    }
                    self.announced = announced;
                    self.phase = Phase::UploadSegment { toggle: false };
                    Some(Request::UploadSegment { toggle: false }.to_frame(node))
                }
            }
            (
                Phase::UploadSegment { toggle },
                Response::UploadSegment {
                    toggle: t,
                    last,
                    len,
                    data,
                },
            ) => {
                if t != toggle {
                    return self.protocol_error("toggle bit not alternated", AbortCode::TOGGLE_BIT);
                }
                let n = usize::from(len);
                if self.len + n > SDO_BUFFER {
                    self.finish(Err(SdoError::TooLong {
                        node,
                        addr,
                        len: self.len + n,
                        capacity: SDO_BUFFER,
                    }));
                    return Some(
                        Request::Abort {
                            addr,
                            code: AbortCode::OUT_OF_MEMORY,
                        }
                        .to_frame(node),
                    );
                }
                self.buf[self.len..self.len + n].copy_from_slice(&data[..n]);
                self.len += n;
                if last {
                    if let Some(want) = self.announced.filter(|&w| w != self.len) {
                        self.finish(Err(SdoError::UnexpectedLength {
                            node,
                            addr,
                            expected: want,
                            got: self.len,
                        }));
                        return None;
                    }
                    self.finish(Ok(SdoDone::Uploaded(addr, self.len)));
                    None
                } else {
                    self.phase = Phase::UploadSegment { toggle: !toggle };
                    Some(Request::UploadSegment { toggle: !toggle }.to_frame(node))
                }
            }
            _ => self.protocol_error("unexpected response", AbortCode::BAD_COMMAND),
        }
    }

    /// Checks the timeout at `now_ns`: returns a retry (the transfer restarts with its initiate
    /// frame) or, after the last attempt, fails with [`SdoError::Timeout`] and returns the
    /// abort frame telling the server.
    pub fn on_tick(&mut self, now_ns: u64) -> Option<CanFrame> {
        if !self.is_busy() || now_ns < self.deadline_ns {
            return None;
        }
        if self.attempts <= self.retries {
            self.attempts += 1;
            self.phase = Phase::Initiate;
            if self.kind == Kind::Upload {
                self.len = 0;
            }
            self.deadline_ns = now_ns.saturating_add(self.timeout_ns);
            return Some(self.initiate_frame());
        }
        let (node, addr) = (self.node, self.addr);
        self.finish(Err(SdoError::Timeout {
            node,
            addr,
            attempts: self.attempts,
            timeout_ms: u32::try_from(self.timeout_ns / 1_000_000).unwrap_or(u32::MAX),
        }));
        Some(
            Request::Abort {
                addr,
                code: AbortCode::TIMEOUT,
            }
            .to_frame(node),
        )
    }

    /// Fails the running transfer because its request could not be sent.
    pub fn fail_send(&mut self, error: &CanError) {
        if self.is_busy() {
            let (node, addr) = (self.node, self.addr);
            self.finish(Err(SdoError::Send {
                node,
                addr,
                reason: error.into(),
            }));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn node() -> NodeId {
        NodeId::new(5).unwrap()
    }

    #[test]
    fn codec_round_trips() {
        let a = ObjectAddr::new(0x6040, 0);
        let reqs = [
            Request::InitiateDownload {
                addr: a,
                expedited: true,
                size: Some(2),
                data: [0x0F, 0, 0, 0],
            },
            Request::InitiateDownload {
                addr: a,
                expedited: false,
                size: Some(300),
                data: [0; 4],
            },
            Request::DownloadSegment {
                toggle: true,
                last: true,
                len: 3,
                data: [1, 2, 3, 0, 0, 0, 0],
            },
            Request::InitiateUpload { addr: a },
            Request::UploadSegment { toggle: true },
            Request::Abort {
                addr: a,
                code: AbortCode::NO_OBJECT,
            },
        ];
        for r in reqs {
            assert_eq!(Request::decode(&r.encode()), Some(r));
        }
        let resps = [
            Response::InitiateUpload {
                addr: a,
                expedited: true,
                size: Some(4),
                data: [1, 2, 3, 4],
            },
            Response::InitiateUpload {
                addr: a,
                expedited: false,
                size: Some(40),
                data: [0; 4],
            },
            Response::UploadSegment {
                toggle: false,
                last: false,
                len: 7,
                data: [1; 7],
            },
            Response::InitiateDownload { addr: a },
            Response::DownloadSegment { toggle: true },
            Response::Abort {
                addr: a,
                code: AbortCode::READ_ONLY,
            },
        ];
        for r in resps {
            assert_eq!(Response::decode(&r.encode()), Some(r));
        }
        // Bytes as CiA 301 writes them: expedited download of 2 bytes to 0x6040:00.
        assert_eq!(reqs[0].encode(), [0x2B, 0x40, 0x60, 0x00, 0x0F, 0, 0, 0]);
        assert_eq!(reqs[3].encode(), [0x40, 0x40, 0x60, 0x00, 0, 0, 0, 0]);
        assert_eq!(Request::decode(&[0xE0, 0, 0, 0, 0, 0, 0, 0]), None);
        assert_eq!(Request::decode(&[0x40, 0, 0]), None);
    }

    #[test]
    fn abort_codes_have_names() {
        assert_eq!(
            AbortCode::NO_OBJECT.to_string(),
            "object does not exist in the object dictionary (abort code 0x06020000)"
        );
        assert_eq!(AbortCode(0x1234_5678).name(), None);
        assert!(
            AbortCode(0x1234_5678)
                .to_string()
                .contains("vendor-specific")
        );
    }

    #[test]
    fn segmented_upload_with_toggles() {
        let mut c = SdoClient::new(node(), 1_000, 0);
        let a = ObjectAddr::new(0x1008, 0);
        let f = c.start_upload(a, 0).unwrap();
        assert_eq!(f.id().as_raw(), 0x605);
        let r = Response::InitiateUpload {
            addr: a,
            expedited: false,
            size: Some(10),
            data: [0; 4],
        };
        let f = c.on_response(&r.encode(), 1).unwrap();
        assert_eq!(
            Request::decode(f.data()),
            Some(Request::UploadSegment { toggle: false })
        );
        let r = Response::UploadSegment {
            toggle: false,
            last: false,
            len: 7,
            data: *b"abcdefg",
        };
        let f = c.on_response(&r.encode(), 2).unwrap();
        assert_eq!(
            Request::decode(f.data()),
            Some(Request::UploadSegment { toggle: true })
        );
        let r = Response::UploadSegment {
            toggle: true,
            last: true,
            len: 3,
            data: *b"hij\0\0\0\0",
        };
        assert!(c.on_response(&r.encode(), 3).is_none());
        assert_eq!(c.take_outcome(), Some(Ok(SdoDone::Uploaded(a, 10))));
        assert_eq!(c.data(), b"abcdefghij");
    }

    #[test]
    fn wrong_toggle_aborts() {
        let mut c = SdoClient::new(node(), 1_000, 0);
        let a = ObjectAddr::new(0x1008, 0);
        c.start_upload(a, 0).unwrap();
        let r = Response::InitiateUpload {
            addr: a,
            expedited: false,
            size: None,
            data: [0; 4],
        };
        c.on_response(&r.encode(), 1).unwrap();
        let r = Response::UploadSegment {
            toggle: true,
            last: true,
            len: 1,
            data: [0; 7],
        };
        let f = c.on_response(&r.encode(), 2).unwrap();
        assert_eq!(
            Request::decode(f.data()),
            Some(Request::Abort {
                addr: a,
                code: AbortCode::TOGGLE_BIT
            })
        );
        assert!(matches!(
            c.take_outcome(),
            Some(Err(SdoError::Protocol { .. }))
        ));
    }

    #[test]
    fn timeout_retries_then_fails() {
        let mut c = SdoClient::new(node(), 1_000_000, 2);
        let a = ObjectAddr::new(0x1000, 0);
        c.start_upload(a, 0).unwrap();
        assert!(c.on_tick(999_999).is_none());
        assert!(c.on_tick(1_000_000).is_some()); // retry 1
        assert!(c.on_tick(2_000_000).is_some()); // retry 2
        let abort = c.on_tick(3_000_000).unwrap();
        assert_eq!(
            Request::decode(abort.data()),
            Some(Request::Abort {
                addr: a,
                code: AbortCode::TIMEOUT
            })
        );
        let e = c.take_outcome().unwrap().unwrap_err();
        assert_eq!(
            e,
            SdoError::Timeout {
                node: node(),
                addr: a,
                attempts: 3,
                timeout_ms: 1
            }
        );
        assert_eq!(
            e.to_string(),
            "SDO node 5, object 0x1000:00: no response after 3 attempt(s) of 1 ms each"
        );
        assert!(!c.is_busy());
    }

    #[test]
    fn segmented_download() {
        let mut c = SdoClient::new(node(), 1_000, 0);
        let a = ObjectAddr::new(0x1008, 0);
        let value = b"0123456789ABCDEF"; // 16 bytes: 3 segments
        let f = c.start_download(a, value, 0).unwrap();
        assert_eq!(
            Request::decode(f.data()),
            Some(Request::InitiateDownload {
                addr: a,
                expedited: false,
                size: Some(16),
                data: [0; 4]
            })
        );
        let mut got = Vec::new();
        let mut f = c.on_response(&Response::InitiateDownload { addr: a }.encode(), 1);
        let mut toggle = false;
        while let Some(frame) = f {
            let Some(Request::DownloadSegment {
                toggle: t,
                last,
                len,
                data,
            }) = Request::decode(frame.data())
            else {
                panic!("expected a segment");
            };
            assert_eq!(t, toggle);
            got.extend_from_slice(&data[..usize::from(len)]);
            f = c.on_response(&Response::DownloadSegment { toggle: t }.encode(), 2);
            toggle = !toggle;
            if last {
                assert!(f.is_none());
            }
        }
        assert_eq!(got, value);
        assert_eq!(c.take_outcome(), Some(Ok(SdoDone::Downloaded(a))));
    }
}
