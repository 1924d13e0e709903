//! CAN frames: identifiers, classic and CAN FD payloads, remote and error frames, and the
//! on-wire bit count used to model bus load.
//!
//! A [`CanFrame`] is a plain `Copy` value of fixed size (no heap): the payload lives in a
//! `[u8; 64]` and only the first `len` bytes are meaningful (the rest are always zero, so the
//! derived `Eq`/`Hash` compare only what is on the wire). Every constructor validates its
//! arguments and returns a typed [`FrameError`]; once built, a frame is always valid.
//!
//! Flag bits and error classes follow Linux `<linux/can.h>` / `<linux/can/error.h>`, so frames
//! convert losslessly to and from SocketCAN and the cannelloni wire format.

use std::fmt;

use super::error::FrameError;

/// Linux `can_id` flag: the id is a 29-bit extended id.
pub const CAN_EFF_FLAG: u32 = 0x8000_0000;
/// Linux `can_id` flag: remote transmission request.
pub const CAN_RTR_FLAG: u32 = 0x4000_0000;
/// Linux `can_id` flag: error frame (the low 29 bits carry the error class).
pub const CAN_ERR_FLAG: u32 = 0x2000_0000;
/// Mask of a standard (11-bit) id.
pub const CAN_SFF_MASK: u32 = 0x0000_07FF;
/// Mask of an extended (29-bit) id, and of an error frame's class bits.
pub const CAN_EFF_MASK: u32 = 0x1FFF_FFFF;
/// Largest payload of a classic CAN frame, bytes.
pub const CAN_MAX_DLEN: usize = 8;
/// Largest payload of a CAN FD frame, bytes.
pub const CANFD_MAX_DLEN: usize = 64;
/// Linux `canfd_frame.flags`: bit rate switch (data phase at the data bit rate).
pub const CANFD_BRS: u8 = 0x01;
/// Linux `canfd_frame.flags`: error state indicator of the transmitter.
pub const CANFD_ESI: u8 = 0x02;
/// Linux `canfd_frame.flags`: marks a CAN FD frame (set by newer kernels; informative only).
pub const CANFD_FDF: u8 = 0x04;

/// The payload lengths a CAN FD frame may have, bytes, ascending.
pub const CANFD_VALID_LENGTHS: [usize; 16] =
    [0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64];

/// An 11-bit standard identifier (`0..=0x7FF`). Lower ids win arbitration.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct StandardId(u16);

impl StandardId {
    /// The largest standard id.
    pub const MAX: u16 = 0x7FF;

    /// Validates an 11-bit id.
    ///
    /// # Errors
    /// [`FrameError::StandardIdOutOfRange`] when `raw > 0x7FF`.
    pub const fn new(raw: u16) -> Result<Self, FrameError> {
        if raw > Self::MAX {
            Err(FrameError::StandardIdOutOfRange(raw as u32))
        } else {
            Ok(Self(raw))
        }
    }

    /// The raw 11-bit value.
    pub const fn as_raw(self) -> u16 {
        self.0
    }
}

/// A 29-bit extended identifier (`0..=0x1FFF_FFFF`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct ExtendedId(u32);

impl ExtendedId {
    /// The largest extended id.
    pub const MAX: u32 = CAN_EFF_MASK;

    /// Validates a 29-bit id.
    ///
    /// # Errors
    /// [`FrameError::ExtendedIdOutOfRange`] when `raw > 0x1FFF_FFFF`.
    pub const fn new(raw: u32) -> Result<Self, FrameError> {
        if raw > Self::MAX {
            Err(FrameError::ExtendedIdOutOfRange(raw))
        } else {
            Ok(Self(raw))
        }
    }

    /// The raw 29-bit value.
    pub const fn as_raw(self) -> u32 {
        self.0
    }
}

/// A CAN identifier, standard (11-bit) or extended (29-bit).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum CanId {
    /// 11-bit identifier (CAN 2.0A); CANopen uses these.
    Standard(StandardId),
    /// 29-bit identifier (CAN 2.0B).
    Extended(ExtendedId),
}

impl CanId {
    /// A validated standard id.
    ///
    /// # Errors
    /// [`FrameError::StandardIdOutOfRange`] when `raw > 0x7FF`.
    pub const fn standard(raw: u16) -> Result<Self, FrameError> {
        match StandardId::new(raw) {
            Ok(id) => Ok(Self::Standard(id)),
            Err(e) => Err(e),
        }
    }

    /// A validated extended id.
    ///
    /// # Errors
    /// [`FrameError::ExtendedIdOutOfRange`] when `raw > 0x1FFF_FFFF`.
    pub const fn extended(raw: u32) -> Result<Self, FrameError> {
        match ExtendedId::new(raw) {
            Ok(id) => Ok(Self::Extended(id)),
            Err(e) => Err(e),
        }
    }

    /// The numeric id without flags (11 or 29 significant bits).
    pub const fn as_raw(self) -> u32 {
        match self {
            Self::Standard(id) => id.0 as u32,
            Self::Extended(id) => id.0,
        }
    }

    /// `true` for a 29-bit id.
    pub const fn is_extended(self) -> bool {
        matches!(self, Self::Extended(_))
    }
}

impl From<StandardId> for CanId {
    fn from(id: StandardId) -> Self {
        Self::Standard(id)
    }
}

impl From<ExtendedId> for CanId {
    fn from(id: ExtendedId) -> Self {
        Self::Extended(id)
    }
}

/// Flags of a CAN FD frame.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub struct FdFlags {
    /// Bit rate switch: the data phase runs at the data bit rate.
    pub brs: bool,
    /// Error state indicator: the transmitter was error passive.
    pub esi: bool,
}

impl FdFlags {
    /// Linux `canfd_frame.flags` encoding (`CANFD_BRS`, `CANFD_ESI`).
    pub const fn to_linux(self) -> u8 {
        (if self.brs { CANFD_BRS } else { 0 }) | (if self.esi { CANFD_ESI } else { 0 })
    }

    /// From Linux `canfd_frame.flags`; unknown bits (such as `CANFD_FDF`) are ignored.
    pub const fn from_linux(flags: u8) -> Self {
        Self {
            brs: flags & CANFD_BRS != 0,
            esi: flags & CANFD_ESI != 0,
        }
    }
}

/// What kind of frame a [`CanFrame`] is.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum FrameKind {
    /// Classic data frame, 0..=8 bytes.
    Data,
    /// Classic remote frame (RTR): no payload, a requested length (DLC) 0..=8.
    Remote,
    /// CAN FD data frame, one of [`CANFD_VALID_LENGTHS`] bytes.
    Fd(FdFlags),
    /// Error frame as reported by a controller/driver (Linux `CAN_ERR_FLAG`): the id holds the
    /// error class bits, the 8 data bytes the details (see [`ErrorFrame`]).
    Error,
}

/// One CAN frame, classic or FD, data, remote or error. Fixed size, `Copy`, no heap.
///
/// Invariants (upheld by every constructor): standard ids `<= 0x7FF`, extended `<= 0x1FFF_FFFF`;
/// classic payloads `<= 8` bytes, FD payloads one of [`CANFD_VALID_LENGTHS`]; remote frames carry
/// no payload and a DLC `<= 8`; error frames have exactly 8 data bytes; payload bytes past `len`
/// are zero.
#[derive(Clone, Copy, PartialEq, Eq, Hash)]
pub struct CanFrame {
    id: CanId,
    kind: FrameKind,
    /// Payload length in bytes, or the DLC of a remote frame.
    len: u8,
    data: [u8; CANFD_MAX_DLEN],
}

impl Default for CanFrame {
    /// An empty classic data frame with standard id 0 (NMT); a placeholder for buffers.
    fn default() -> Self {
        Self {
            id: CanId::Standard(StandardId(0)),
            kind: FrameKind::Data,
            len: 0,
            data: [0; 64],
        }
    }
}

impl CanFrame {
    /// A classic data frame.
    ///
    /// # Errors
    /// [`FrameError::ClassicDataTooLong`] when `data.len() > 8`.
    pub fn new(id: impl Into<CanId>, data: &[u8]) -> Result<Self, FrameError> {
        if data.len() > CAN_MAX_DLEN {
            return Err(FrameError::ClassicDataTooLong(data.len()));
        }
        Ok(Self::with_payload(id.into(), FrameKind::Data, data))
    }

    /// A classic data frame with a standard id: `CanFrame::standard(0x181, &[..])`.
    ///
    /// # Errors
    /// [`FrameError::StandardIdOutOfRange`], [`FrameError::ClassicDataTooLong`].
    pub fn standard(id: u16, data: &[u8]) -> Result<Self, FrameError> {
        Self::new(CanId::standard(id)?, data)
    }

    /// A classic remote frame (RTR) requesting `dlc` bytes.
    ///
    /// # Errors
    /// [`FrameError::RemoteDlcTooLarge`] when `dlc > 8`.
    pub fn new_remote(id: impl Into<CanId>, dlc: u8) -> Result<Self, FrameError> {
        if usize::from(dlc) > CAN_MAX_DLEN {
            return Err(FrameError::RemoteDlcTooLarge(dlc));
        }
        Ok(Self {
            id: id.into(),
            kind: FrameKind::Remote,
            len: dlc,
            data: [0; CANFD_MAX_DLEN],
        })
    }

    /// A CAN FD data frame.
    ///
    /// # Errors
    /// [`FrameError::InvalidFdLength`] unless `data.len()` is one of [`CANFD_VALID_LENGTHS`].
    pub fn new_fd(id: impl Into<CanId>, data: &[u8], flags: FdFlags) -> Result<Self, FrameError> {
        if !CANFD_VALID_LENGTHS.contains(&data.len()) {
            return Err(FrameError::InvalidFdLength(data.len()));
        }
        Ok(Self::with_payload(id.into(), FrameKind::Fd(flags), data))
    }

    /// An error frame with Linux error class bits `class` (see [`error_class`]) and details.
    ///
    /// # Errors
    /// [`FrameError::ErrorClassOutOfRange`] when `class` has bits outside `CAN_EFF_MASK`.
    pub fn new_error(class: u32, data: [u8; 8]) -> Result<Self, FrameError> {
        if class > CAN_EFF_MASK {
            return Err(FrameError::ErrorClassOutOfRange(class));
        }
        let id = CanId::Extended(ExtendedId(class));
        Ok(Self::with_payload(id, FrameKind::Error, &data))
    }

    fn with_payload(id: CanId, kind: FrameKind, data: &[u8]) -> Self {
        let mut buf = [0u8; CANFD_MAX_DLEN];
        buf[..data.len()].copy_from_slice(data);
        // `data.len() <= 64` was checked by every caller.
        Self {
            id,
            kind,
            len: data.len() as u8,
            data: buf,
        }
    }

    /// Builds a frame from a Linux `can_id` word (with `CAN_EFF_FLAG`/`CAN_RTR_FLAG`/
    /// `CAN_ERR_FLAG`), a payload, and `Some(flags)` for a CAN FD frame. For a remote frame,
    /// `rtr_dlc` is the requested length and `data` must be empty.
    ///
    /// # Errors
    /// Any [`FrameError`] the matching constructor returns, and
    /// [`FrameError::ErrorFrameLength`] for an error frame whose payload is not 8 bytes.
    pub fn from_linux(
        can_id: u32,
        data: &[u8],
        rtr_dlc: u8,
        fd: Option<FdFlags>,
    ) -> Result<Self, FrameError> {
        if can_id & CAN_ERR_FLAG != 0 {
            let bytes: [u8; 8] = data
                .try_into()
                .map_err(|_| FrameError::ErrorFrameLength(data.len()))?;
            return Self::new_error(can_id & CAN_EFF_MASK, bytes);
        }
        let id = if can_id & CAN_EFF_FLAG != 0 {
            CanId::extended(can_id & CAN_EFF_MASK)?
        } else {
            // Linux ignores bits 11..29 of a standard id word; we refuse them instead of
            // silently truncating, so a corrupted word is noticed.
            CanId::standard(u16::try_from(can_id & CAN_EFF_MASK).unwrap_or(u16::MAX))
                .map_err(|_| FrameError::StandardIdOutOfRange(can_id & CAN_EFF_MASK))?
        };
        match fd {
            Some(_) if can_id & CAN_RTR_FLAG != 0 => Err(FrameError::FdRemote),
            Some(flags) => Self::new_fd(id, data, flags),
            None if can_id & CAN_RTR_FLAG != 0 => {
                if !data.is_empty() {
                    return Err(FrameError::RemoteWithData(data.len()));
                }
                Self::new_remote(id, rtr_dlc)
            }
            None => Self::new(id, data),
        }
    }

    /// The Linux `can_id` word: the id plus `CAN_EFF_FLAG`/`CAN_RTR_FLAG`; for an error frame
    /// `CAN_ERR_FLAG | class`.
    pub const fn linux_can_id(&self) -> u32 {
        match self.kind {
            FrameKind::Error => CAN_ERR_FLAG | self.id.as_raw(),
            _ => {
                let eff = if self.id.is_extended() {
                    CAN_EFF_FLAG
                } else {
                    0
                };
                let rtr = if matches!(self.kind, FrameKind::Remote) {
                    CAN_RTR_FLAG
                } else {
                    0
                };
                self.id.as_raw() | eff | rtr
            }
        }
    }

    /// The identifier. For an error frame it is `Extended(class bits)`; use [`Self::error`].
    pub const fn id(&self) -> CanId {
        self.id
    }

    /// The frame kind.
    pub const fn kind(&self) -> FrameKind {
        self.kind
    }

    /// The payload (`&[]` for a remote frame).
    pub fn data(&self) -> &[u8] {
        &self.data[..self.data_len()]
    }

    /// Payload length in bytes (0 for a remote frame).
    pub const fn data_len(&self) -> usize {
        match self.kind {
            FrameKind::Remote => 0,
            _ => self.len as usize,
        }
    }

    /// The 4-bit data length code sent on the wire: the length for classic frames and remote
    /// frames (the requested length), the FD code (9..=15 for 12..=64 bytes) for FD frames.
    pub const fn dlc(&self) -> u8 {
        match self.len {
            0..=8 => self.len,
            12 => 9,
            16 => 10,
            20 => 11,
            24 => 12,
            32 => 13,
            48 => 14,
            _ => 15,
        }
    }

    /// The length a remote frame requests (its DLC); for other frames the payload length.
    pub const fn requested_len(&self) -> u8 {
        self.len
    }

    /// `true` for a remote (RTR) frame.
    pub const fn is_remote(&self) -> bool {
        matches!(self.kind, FrameKind::Remote)
    }

    /// `true` for a CAN FD frame.
    pub const fn is_fd(&self) -> bool {
        matches!(self.kind, FrameKind::Fd(_))
    }

    /// `true` for an error frame.
    pub const fn is_error_frame(&self) -> bool {
        matches!(self.kind, FrameKind::Error)
    }

    /// The FD flags of an FD frame.
    pub const fn fd_flags(&self) -> Option<FdFlags> {
        match self.kind {
            FrameKind::Fd(flags) => Some(flags),
            _ => None,
        }
    }

    /// The decoded error report of an error frame, `None` for other frames.
    pub fn error(&self) -> Option<ErrorFrame> {
        ErrorFrame::from_frame(self)
    }

    /// Flips payload bit `bit` (0 = LSB of byte 0) in place; used by fault injection to model an
    /// undetected corruption. Bits past the payload are ignored (the frame stays valid).
    pub fn flip_payload_bit(&mut self, bit: usize) {
        if bit / 8 < self.data_len() {
            self.data[bit / 8] ^= 1 << (bit % 8);
        }
    }
}

impl fmt::Debug for CanFrame {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let mut s = f.debug_struct("CanFrame");
        match self.id {
            CanId::Standard(id) => s.field("id", &format_args!("{:03X}", id.0)),
            CanId::Extended(id) => s.field("id", &format_args!("{:08X}x", id.0)),
        };
        s.field("kind", &self.kind);
        if self.is_remote() {
            s.field("dlc", &self.len);
        } else {
            s.field("data", &format_args!("{:02X?}", self.data()));
        }
        s.finish()
    }
}

impl fmt::Display for CanFrame {
    /// candump style: `181#0102`, `12345678#..`, `181#R2`, `181##1<data>` for FD.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.id {
            CanId::Standard(id) => write!(f, "{:03X}", id.0)?,
            CanId::Extended(id) => write!(f, "{:08X}", id.0)?,
        }
        match self.kind {
            FrameKind::Remote => return write!(f, "#R{}", self.len),
            FrameKind::Fd(flags) => write!(f, "##{:X}", flags.to_linux())?,
            FrameKind::Error => write!(f, "#ERR:")?,
            FrameKind::Data => write!(f, "#")?,
        }
        for b in self.data() {
            write!(f, "{b:02X}")?;
        }
        Ok(())
    }
}

/// Linux error class bits (`<linux/can/error.h>`), carried in an error frame's id.
pub mod error_class {
    /// TX timeout (by netdevice driver).
    pub const TX_TIMEOUT: u32 = 0x0001;
    /// Lost arbitration; data\[0\] holds the bit.
    pub const LOSTARB: u32 = 0x0002;
    /// Controller problems; data\[1\] holds [`super::controller`] bits.
    pub const CRTL: u32 = 0x0004;
    /// Protocol violations; data\[2\] type, data\[3\] location.
    pub const PROT: u32 = 0x0008;
    /// Transceiver status; data\[4\].
    pub const TRX: u32 = 0x0010;
    /// No acknowledge received after transmission.
    pub const ACK: u32 = 0x0020;
    /// The controller went bus-off.
    pub const BUSOFF: u32 = 0x0040;
    /// Bus error (may flood).
    pub const BUSERROR: u32 = 0x0080;
    /// The controller restarted after bus-off (back to error active).
    pub const RESTARTED: u32 = 0x0100;
    /// Error counters are valid in data\[6\] (TX) and data\[7\] (RX).
    pub const CNT: u32 = 0x0200;
}

/// Linux controller status bits (`CAN_ERR_CRTL_*`), carried in data\[1\] of a `CRTL` error.
pub mod controller {
    /// RX buffer overflow.
    pub const RX_OVERFLOW: u8 = 0x01;
    /// TX buffer overflow.
    pub const TX_OVERFLOW: u8 = 0x02;
    /// Reached warning level for RX errors.
    pub const RX_WARNING: u8 = 0x04;
    /// Reached warning level for TX errors.
    pub const TX_WARNING: u8 = 0x08;
    /// Reached error passive status for RX.
    pub const RX_PASSIVE: u8 = 0x10;
    /// Reached error passive status for TX.
    pub const TX_PASSIVE: u8 = 0x20;
    /// Recovered to error active state.
    pub const ACTIVE: u8 = 0x40;
}

/// The fault-confinement state of a CAN controller (ISO 11898-1), as far as it is known.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum BusState {
    /// Normal operation (error counters below 96).
    #[default]
    ErrorActive,
    /// Error counters reached the warning level (96).
    ErrorWarning,
    /// Error counters reached 128: the controller sends passive error flags only.
    ErrorPassive,
    /// TX error counter passed 255: the controller takes no part in bus traffic until restarted.
    BusOff,
}

/// A decoded error frame (Linux `CAN_ERR_FLAG` format).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct ErrorFrame {
    /// Error class bits, see [`error_class`].
    pub class: u32,
    /// Detail bytes: \[0\] lost-arbitration bit, \[1\] controller status ([`controller`]),
    /// \[2\] protocol error type, \[3\] protocol error location, \[4\] transceiver status,
    /// \[6\] TX error counter, \[7\] RX error counter.
    pub data: [u8; 8],
}

impl ErrorFrame {
    /// A bus-off report.
    pub const BUS_OFF: Self = Self {
        class: error_class::BUSOFF,
        data: [0; 8],
    };
    /// A "restarted after bus-off" report.
    pub const RESTARTED: Self = Self {
        class: error_class::RESTARTED,
        data: [0; 8],
    };

    /// Decodes an error frame; `None` if `frame` is not one.
    pub fn from_frame(frame: &CanFrame) -> Option<Self> {
        if !frame.is_error_frame() {
            return None;
        }
        let mut data = [0u8; 8];
        data.copy_from_slice(&frame.data[..8]);
        Some(Self {
            class: frame.id.as_raw(),
            data,
        })
    }

    /// The error frame as a [`CanFrame`].
    pub fn to_frame(&self) -> CanFrame {
        let id = CanId::Extended(ExtendedId(self.class & CAN_EFF_MASK));
        CanFrame::with_payload(id, FrameKind::Error, &self.data)
    }

    /// `true` if the controller reports bus-off.
    pub const fn is_bus_off(&self) -> bool {
        self.class & error_class::BUSOFF != 0
    }

    /// `true` if the controller reports a restart after bus-off.
    pub const fn is_restarted(&self) -> bool {
        self.class & error_class::RESTARTED != 0
    }

    /// The controller status bits (data\[1\]) when the class includes `CRTL`, else 0.
    pub const fn controller_status(&self) -> u8 {
        if self.class & error_class::CRTL != 0 {
            self.data[1]
        } else {
            0
        }
    }

    /// `(tx, rx)` error counters when the class includes `CNT`.
    pub const fn error_counters(&self) -> Option<(u8, u8)> {
        if self.class & error_class::CNT != 0 {
            Some((self.data[6], self.data[7]))
        } else {
            None
        }
    }

    /// The bus state this report implies, if it implies one (bus-off wins over restart, which
    /// wins over controller status bits).
    pub const fn implied_state(&self) -> Option<BusState> {
        let ctrl = self.controller_status();
        if self.is_bus_off() {
            Some(BusState::BusOff)
        } else if self.is_restarted() || ctrl & controller::ACTIVE != 0 {
            Some(BusState::ErrorActive)
        } else if ctrl & (controller::RX_PASSIVE | controller::TX_PASSIVE) != 0 {
            Some(BusState::ErrorPassive)
        } else if ctrl & (controller::RX_WARNING | controller::TX_WARNING) != 0 {
            Some(BusState::ErrorWarning)
        } else {
            None
        }
    }
}

// ---------------------------------------------------------------------------------------------
// On-wire bit count
// ---------------------------------------------------------------------------------------------

/// How stuff bits are counted by [`wire_bits`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum Stuffing {
    /// No stuff bits: the lower bound.
    None,
    /// The worst case for the frame's length (`floor((n - 1) / 4)` over the `n` stuffed bits),
    /// as used in schedulability analysis (Davis et al. 2007).
    WorstCase,
    /// Exactly the stuff bits this frame's id and data produce (the CRC is computed).
    #[default]
    Exact,
}

/// Bits a frame occupies on the wire, split by bit-rate phase.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub struct WireBits {
    /// Bits sent at the nominal (arbitration) bit rate, including stuff bits, ACK, EOF and the
    /// 3-bit intermission (IFS).
    pub nominal: u32,
    /// Bits sent at the data bit rate (only CAN FD frames with BRS; 0 otherwise).
    pub data: u32,
}

impl WireBits {
    /// `nominal + data`.
    pub const fn total(self) -> u32 {
        self.nominal + self.data
    }
}

/// Bits after the CRC sequence of a classic frame: CRC delimiter, ACK slot, ACK delimiter,
/// 7-bit EOF, 3-bit intermission.
const CLASSIC_TRAILER_BITS: u32 = 1 + 1 + 1 + 7 + 3;
/// Bits after the CRC delimiter of an FD frame: ACK slot, ACK delimiter, EOF, intermission.
const FD_TRAILER_BITS: u32 = 1 + 1 + 7 + 3;
/// An active error frame: 6-bit error flag, 8-bit delimiter, 3-bit intermission.
const ERROR_FRAME_BITS: u32 = 6 + 8 + 3;
/// Worst case error frame: superposed error flags (12 bits), delimiter, intermission.
const ERROR_FRAME_BITS_WORST: u32 = 12 + 8 + 3;

/// The bit count of a classic frame (data or remote) on the wire from SOF to the end of the
/// intermission: `wire_bits(frame, stuffing).total()`. For a standard data frame of `n` bytes it
/// lies between `47 + 8n` (no stuffing) and `47 + 8n + floor((33 + 8n) / 4)` (worst case):
/// 111..=135 bits for 8 bytes.
pub fn classic_frame_bits(frame: &CanFrame, stuffing: Stuffing) -> u32 {
    wire_bits(frame, stuffing).total()
}

/// The bits `frame` occupies on the wire, SOF to the end of the intermission, stuff bits counted
/// as `stuffing` says.
///
/// Classic frames: SOF..CRC is stuffed (`Exact` builds the real bit sequence and its CRC-15).
/// CAN FD frames: SOF..data is dynamically stuffed (`Exact` counts it from the bits), the stuff
/// count + CRC field has its fixed stuff bits (ISO 11898-1:2015); with BRS the bits from ESI to
/// the CRC delimiter are counted as data-phase bits. Error frames: 17 bits (23 worst case).
pub fn wire_bits(frame: &CanFrame, stuffing: Stuffing) -> WireBits {
    match frame.kind {
        FrameKind::Error => {
            let n = if stuffing == Stuffing::WorstCase {
                ERROR_FRAME_BITS_WORST
            } else {
                ERROR_FRAME_BITS
            };
            WireBits {
                nominal: n,
                data: 0,
            }
        }
        FrameKind::Data | FrameKind::Remote => classic_bits(frame, stuffing),
        FrameKind::Fd(flags) => fd_bits(frame, flags, stuffing),
    }
}

/// Counts stuff bits on the fly: after five equal bits a complementary bit is inserted, which
/// itself starts the next run.
#[derive(Clone, Copy, Debug, Default)]
struct StuffCounter {
    prev: bool,
    run: u8,
    bits: u32,
    stuffed: u32,
}

impl StuffCounter {
    fn push(&mut self, bit: bool) {
        self.bits += 1;
        if self.run > 0 && bit == self.prev {
            self.run += 1;
        } else {
            self.prev = bit;
            self.run = 1;
        }
        if self.run == 5 {
            self.stuffed += 1;
            self.prev = !bit;
            self.run = 1;
        }
    }
}

/// CRC-15/CAN (polynomial 0x4599, initial value 0), bit-serial as in ISO 11898-1.
#[derive(Clone, Copy, Debug, Default)]
struct Crc15(u16);

impl Crc15 {
    fn push(&mut self, bit: bool) {
        let next = bit ^ (self.0 & 0x4000 != 0);
        self.0 = (self.0 << 1) & 0x7FFF;
        if next {
            self.0 ^= 0x4599;
        }
    }
}

/// Feeds bits MSB first to a stuff counter and (optionally) a CRC.
struct BitSink {
    stuff: StuffCounter,
    crc: Crc15,
}

impl BitSink {
    fn new() -> Self {
        Self {
            stuff: StuffCounter::default(),
            crc: Crc15::default(),
        }
    }

    fn push(&mut self, value: u32, bits: u32) {
        for i in (0..bits).rev() {
            let bit = (value >> i) & 1 != 0;
            self.stuff.push(bit);
            self.crc.push(bit);
        }
    }
}

/// Worst-case stuff bits over `n` stuffed bits.
const fn worst_stuff(n: u32) -> u32 {
    if n == 0 { 0 } else { (n - 1) / 4 }
}

/// Pushes SOF, the arbitration field and the control field of a classic frame.
fn push_classic_header(sink: &mut BitSink, frame: &CanFrame) {
    let rtr = u32::from(frame.is_remote());
    sink.push(0, 1); // SOF
    match frame.id {
        CanId::Standard(id) => {
            sink.push(u32::from(id.0), 11);
            sink.push(rtr, 1); // RTR
            sink.push(0, 1); // IDE
            sink.push(0, 1); // r0
        }
        CanId::Extended(id) => {
            sink.push(id.0 >> 18, 11); // base id
            sink.push(1, 1); // SRR
            sink.push(1, 1); // IDE
            sink.push(id.0 & 0x3FFFF, 18);
            sink.push(rtr, 1); // RTR
            sink.push(0, 1); // r1
            sink.push(0, 1); // r0
        }
    }
    sink.push(u32::from(frame.dlc()), 4);
}

fn classic_bits(frame: &CanFrame, stuffing: Stuffing) -> WireBits {
    // SOF + arbitration + control: 19 (standard) or 39 (extended) bits; CRC 15 bits.
    let header = if frame.id.is_extended() { 39 } else { 19 };
    let stuffed_region = header + 8 * frame.data_len() as u32 + 15;
    let stuff = match stuffing {
        Stuffing::None => 0,
        Stuffing::WorstCase => worst_stuff(stuffed_region),
        Stuffing::Exact => {
            let mut sink = BitSink::new();
            push_classic_header(&mut sink, frame);
            for &b in frame.data() {
                sink.push(u32::from(b), 8);
            }
            let crc = sink.crc.0;
            // The CRC sequence is stuffed too (but not fed into the CRC).
            for i in (0..15).rev() {
                sink.stuff.push((crc >> i) & 1 != 0);
            }
            debug_assert_eq!(sink.stuff.bits, stuffed_region);
            sink.stuff.stuffed
        }
    };
    WireBits {
        nominal: stuffed_region + stuff + CLASSIC_TRAILER_BITS,
        data: 0,
    }
}

fn fd_bits(frame: &CanFrame, flags: FdFlags, stuffing: Stuffing) -> WireBits {
    let len = frame.data_len() as u32;
    // Nominal-rate bits up to and including BRS.
    let arbitration = if frame.id.is_extended() { 36 } else { 17 };
    // ESI + DLC + data: dynamically stuffed, data phase.
    let control_data = 1 + 4 + 8 * len;
    // Stuff count (3-bit Gray code + parity) and CRC-17/CRC-21, plus one fixed stuff bit before
    // the stuff count and after every 4 bits of the field.
    let crc_len = if len <= 16 { 17 } else { 21 };
    let crc_field = 4 + crc_len;
    let fixed_stuff = 1 + (crc_field - 1) / 4;
    let (arb_stuff, data_stuff) = match stuffing {
        Stuffing::None => (0, 0),
        Stuffing::WorstCase => {
            let total = worst_stuff(arbitration + control_data);
            let arb = worst_stuff(arbitration);
            (arb, total - arb)
        }
        Stuffing::Exact => {
            let mut sink = BitSink::new();
            sink.push(0, 1); // SOF
            match frame.id {
                CanId::Standard(id) => {
                    sink.push(u32::from(id.0), 11);
                    sink.push(0, 1); // RRS
                    sink.push(0, 1); // IDE
                }
                CanId::Extended(id) => {
                    sink.push(id.0 >> 18, 11);
                    sink.push(1, 1); // SRR
                    sink.push(1, 1); // IDE
                    sink.push(id.0 & 0x3FFFF, 18);
                    sink.push(0, 1); // RRS
                }
            }
            sink.push(1, 1); // FDF
            sink.push(0, 1); // res
            sink.push(u32::from(flags.brs), 1);
            let arb = sink.stuff.stuffed;
            sink.push(u32::from(flags.esi), 1);
            sink.push(u32::from(frame.dlc()), 4);
            for &b in frame.data() {
                sink.push(u32::from(b), 8);
            }
            (arb, sink.stuff.stuffed - arb)
        }
    };
    // CRC delimiter: counted with the data phase (the switch back happens at its sample point).
    let data_phase = control_data + data_stuff + crc_field + fixed_stuff + 1;
    let nominal = arbitration + arb_stuff + FD_TRAILER_BITS;
    if flags.brs {
        WireBits {
            nominal,
            data: data_phase,
        }
    } else {
        WireBits {
            nominal: nominal + data_phase,
            data: 0,
        }
    }
}

/// Nominal and data bit rates of a bus, bit/s.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct BitRate {
    /// Nominal (arbitration) bit rate, bit/s, > 0. Classic CAN: up to 1,000,000.
    pub nominal_bps: u32,
    /// Data-phase bit rate of CAN FD frames with BRS, bit/s, > 0 (equal to `nominal_bps` on a
    /// classic bus).
    pub data_bps: u32,
}

impl BitRate {
    /// Classic CAN at `bps` bit/s (no separate data rate).
    pub const fn classic(bps: u32) -> Self {
        Self {
            nominal_bps: bps,
            data_bps: bps,
        }
    }

    /// Classic CAN at 1 Mbit/s, the CANopen maximum and this project's default.
    pub const MBIT_1: Self = Self::classic(1_000_000);

    /// Time `bits` take on the wire, nanoseconds (rounded up, never 0 for a non-empty frame).
    pub fn duration_ns(&self, bits: WireBits) -> u64 {
        let ns = |bits: u32, bps: u32| (u64::from(bits) * 1_000_000_000).div_ceil(u64::from(bps));
        ns(bits.nominal, self.nominal_bps.max(1)) + ns(bits.data, self.data_bps.max(1))
    }

    /// Time `frame` takes on the wire, nanoseconds.
    pub fn frame_duration_ns(&self, frame: &CanFrame, stuffing: Stuffing) -> u64 {
        self.duration_ns(wire_bits(frame, stuffing))
    }
}

/// The arbitration priority of a frame: lower wins. Orders standard before extended frames with
/// the same 11-bit base id, data before remote frames (ISO 11898-1 bit order: base id,
/// RTR/SRR, IDE, extended id, RTR).
// Arbitration happens on the wire: only the simulated one (feature `sim`) needs it.
#[cfg_attr(not(feature = "sim"), allow(dead_code))]
pub(crate) const fn arbitration_key(frame: &CanFrame) -> u32 {
    let rtr = matches!(frame.kind, FrameKind::Remote) as u32;
    match frame.id {
        CanId::Standard(id) => ((id.0 as u32) << 21) | (rtr << 20),
        CanId::Extended(id) => {
            ((id.0 >> 18) << 21) | (1 << 20) | (1 << 19) | ((id.0 & 0x3FFFF) << 1) | rtr
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn std_frame(id: u16, data: &[u8]) -> CanFrame {
        CanFrame::standard(id, data).unwrap()
    }

    #[test]
    fn constructors_validate() {
        assert_eq!(
            CanId::standard(0x800),
            Err(FrameError::StandardIdOutOfRange(0x800))
        );
        assert!(CanId::standard(0x7FF).is_ok());
        assert_eq!(
            CanId::extended(0x2000_0000),
            Err(FrameError::ExtendedIdOutOfRange(0x2000_0000))
        );
        assert!(CanId::extended(0x1FFF_FFFF).is_ok());
        let id = CanId::standard(1).unwrap();
        assert_eq!(
            CanFrame::new(id, &[0; 9]),
            Err(FrameError::ClassicDataTooLong(9))
        );
        assert_eq!(
            CanFrame::new_remote(id, 9),
            Err(FrameError::RemoteDlcTooLarge(9))
        );
        for n in 0..=64 {
            let r = CanFrame::new_fd(id, &[0u8; 64][..n], FdFlags::default());
            assert_eq!(r.is_ok(), CANFD_VALID_LENGTHS.contains(&n), "len {n}");
        }
        assert_eq!(
            CanFrame::new_fd(id, &[0; 9], FdFlags::default()),
            Err(FrameError::InvalidFdLength(9))
        );
        assert_eq!(
            CanFrame::new_error(0x2000_0000, [0; 8]),
            Err(FrameError::ErrorClassOutOfRange(0x2000_0000))
        );
    }

    #[test]
    fn accessors_and_dlc() {
        let f = CanFrame::new_fd(
            CanId::standard(5).unwrap(),
            &[7; 48],
            FdFlags {
                brs: true,
                esi: false,
            },
        )
        .unwrap();
        assert_eq!(f.dlc(), 14);
        assert_eq!(f.data_len(), 48);
        assert!(f.is_fd());
        let r = CanFrame::new_remote(CanId::standard(0x701).unwrap(), 1).unwrap();
        assert!(r.is_remote());
        assert_eq!(r.data(), &[] as &[u8]);
        assert_eq!(r.dlc(), 1);
        assert_eq!(r.linux_can_id(), 0x701 | CAN_RTR_FLAG);
        let e = CanFrame::new_extended_for_test();
        assert_eq!(e.linux_can_id(), 0x1234_5678 | CAN_EFF_FLAG);
        assert_eq!(format!("{r}"), "701#R1");
        assert_eq!(format!("{}", std_frame(0x181, &[1, 0xAB])), "181#01AB");
    }

    impl CanFrame {
        fn new_extended_for_test() -> Self {
            CanFrame::new(CanId::extended(0x1234_5678).unwrap(), &[1, 2, 3]).unwrap()
        }
    }

    #[test]
    fn linux_round_trip() {
        let frames = [
            std_frame(0x7FF, &[1, 2, 3, 4, 5, 6, 7, 8]),
            CanFrame::new_extended_for_test(),
            CanFrame::new_remote(CanId::extended(0x1FFF_FFFF).unwrap(), 8).unwrap(),
            CanFrame::new_fd(
                CanId::standard(0x10).unwrap(),
                &[9; 64],
                FdFlags {
                    brs: true,
                    esi: true,
                },
            )
            .unwrap(),
            ErrorFrame::BUS_OFF.to_frame(),
        ];
        for f in frames {
            let back =
                CanFrame::from_linux(f.linux_can_id(), f.data(), f.requested_len(), f.fd_flags())
                    .unwrap();
            assert_eq!(back, f);
        }
        // A standard id word with bits above 0x7FF is refused, not truncated.
        assert_eq!(
            CanFrame::from_linux(0x800, &[], 0, None),
            Err(FrameError::StandardIdOutOfRange(0x800))
        );
        assert_eq!(
            CanFrame::from_linux(CAN_ERR_FLAG | 0x40, &[0; 4], 0, None),
            Err(FrameError::ErrorFrameLength(4))
        );
    }

    #[test]
    fn error_frames_decode() {
        let e = ErrorFrame::BUS_OFF.to_frame();
        assert!(e.is_error_frame());
        assert_eq!(e.linux_can_id(), CAN_ERR_FLAG | 0x40);
        assert_eq!(e.error().unwrap().implied_state(), Some(BusState::BusOff));
        assert_eq!(
            ErrorFrame::RESTARTED.implied_state(),
            Some(BusState::ErrorActive)
        );
        let passive = ErrorFrame {
            class: error_class::CRTL,
            data: [0, controller::TX_PASSIVE, 0, 0, 0, 0, 0, 0],
        };
        assert_eq!(passive.implied_state(), Some(BusState::ErrorPassive));
        let cnt = ErrorFrame {
            class: error_class::CNT,
            data: [0, 0, 0, 0, 0, 0, 130, 4],
        };
        assert_eq!(cnt.error_counters(), Some((130, 4)));
        assert_eq!(cnt.implied_state(), None);
        assert!(std_frame(1, &[]).error().is_none());
    }

    #[test]
    fn crc15_check_value() {
        // CRC-15/CAN catalogue check: CRC of ASCII "123456789" is 0x059E.
        let mut crc = Crc15::default();
        for b in b"123456789" {
            for i in (0..8).rev() {
                crc.push((b >> i) & 1 != 0);
            }
        }
        assert_eq!(crc.0, 0x059E);
    }

    #[test]
    fn stuffing_bounds() {
        // Standard 8-byte frame: 111 bits unstuffed, 135 worst case.
        let f = std_frame(0x181, &[0x55; 8]);
        assert_eq!(classic_frame_bits(&f, Stuffing::None), 111);
        assert_eq!(classic_frame_bits(&f, Stuffing::WorstCase), 135);
        // Extended 8-byte frame: 131 unstuffed, 160 worst case.
        let e = CanFrame::new(CanId::extended(0x1234_5678).unwrap(), &[0x55; 8]).unwrap();
        assert_eq!(classic_frame_bits(&e, Stuffing::None), 131);
        assert_eq!(classic_frame_bits(&e, Stuffing::WorstCase), 160);
        // Empty standard frame: 47 bits + up to 8 stuff bits.
        let z = std_frame(0x080, &[]);
        assert_eq!(classic_frame_bits(&z, Stuffing::None), 47);
        assert_eq!(classic_frame_bits(&z, Stuffing::WorstCase), 55);
        // Exact always lies within the bounds.
        let mut x: u32 = 0x1234_5678;
        for _ in 0..2000 {
            x ^= x << 13;
            x ^= x >> 17;
            x ^= x << 5;
            let len = (x % 9) as usize;
            let data = x.to_le_bytes().repeat(2);
            let f = std_frame((x >> 8) as u16 & 0x7FF, &data[..len]);
            let exact = classic_frame_bits(&f, Stuffing::Exact);
            assert!(exact >= classic_frame_bits(&f, Stuffing::None));
            assert!(exact <= classic_frame_bits(&f, Stuffing::WorstCase));
        }
    }

    #[test]
    fn exact_stuffing_known_frames() {
        // All-zero payloads stuff heavily, alternating bits barely.
        let z = std_frame(0x000, &[]);
        assert_eq!(classic_frame_bits(&z, Stuffing::Exact), 47 + Z_STUFF);
        let a = std_frame(0x555, &[0x55; 8]);
        assert_eq!(classic_frame_bits(&a, Stuffing::Exact), 111 + A_STUFF);
        let zz = std_frame(0x000, &[0; 8]);
        assert_eq!(classic_frame_bits(&zz, Stuffing::Exact), 111 + ZZ_STUFF);
        let ff = std_frame(0x7FF, &[0xFF; 8]);
        assert_eq!(classic_frame_bits(&ff, Stuffing::Exact), 111 + FF_STUFF);
        let pdo = std_frame(0x181, &[1, 2, 3, 4, 5, 6, 7, 8]);
        assert_eq!(classic_frame_bits(&pdo, Stuffing::Exact), 120);
    }

    // Stuff-bit counts from an independent Python encoder that builds the bit list, appends
    // the CRC-15 and literally inserts the stuff bits.
    const Z_STUFF: u32 = 6;
    const A_STUFF: u32 = 1;
    const ZZ_STUFF: u32 = 16;
    const FF_STUFF: u32 = 15;

    #[test]
    fn fd_bits_plausible() {
        let id = CanId::standard(0x100).unwrap();
        let f = CanFrame::new_fd(
            id,
            &[0xA5; 64],
            FdFlags {
                brs: true,
                esi: false,
            },
        )
        .unwrap();
        let none = wire_bits(&f, Stuffing::None);
        // Nominal: 17 arbitration + 12 trailer. Data: ESI + DLC + 512 + 25 CRC field + 7 fixed
        // stuff bits + CRC delimiter.
        assert_eq!(
            none,
            WireBits {
                nominal: 29,
                data: 1 + 4 + 512 + 25 + 7 + 1
            }
        );
        let worst = wire_bits(&f, Stuffing::WorstCase);
        let exact = wire_bits(&f, Stuffing::Exact);
        assert!(exact.total() >= none.total() && exact.total() <= worst.total());
        let no_brs = CanFrame::new_fd(id, &[0xA5; 64], FdFlags::default()).unwrap();
        assert_eq!(wire_bits(&no_brs, Stuffing::None).data, 0);
        assert_eq!(wire_bits(&no_brs, Stuffing::None).total(), none.total());
        // 64 bytes at 1/5 Mbit/s take far less than at 1 Mbit/s nominal only.
        let fd_rate = BitRate {
            nominal_bps: 1_000_000,
            data_bps: 5_000_000,
        };
        assert!(
            fd_rate.frame_duration_ns(&f, Stuffing::Exact)
                < BitRate::MBIT_1.frame_duration_ns(&f, Stuffing::Exact) / 3
        );
    }

    #[test]
    fn durations() {
        let f = std_frame(0x181, &[0; 8]);
        let bits = classic_frame_bits(&f, Stuffing::Exact);
        assert_eq!(
            BitRate::MBIT_1.frame_duration_ns(&f, Stuffing::Exact),
            u64::from(bits) * 1000
        );
        assert_eq!(
            BitRate::classic(500_000).frame_duration_ns(&f, Stuffing::Exact),
            u64::from(bits) * 2000
        );
    }

    #[test]
    fn arbitration_order() {
        let s = |id| arbitration_key(&std_frame(id, &[]));
        assert!(s(0x080) < s(0x181));
        let remote =
            arbitration_key(&CanFrame::new_remote(CanId::standard(0x080).unwrap(), 0).unwrap());
        assert!(s(0x080) < remote);
        // Extended frame with base id 0x080 loses against the standard 0x080, even its remote.
        let ext =
            arbitration_key(&CanFrame::new(CanId::extended(0x080 << 18).unwrap(), &[]).unwrap());
        assert!(remote < ext);
        // ... but beats standard 0x081.
        assert!(ext < s(0x081));
    }
}
