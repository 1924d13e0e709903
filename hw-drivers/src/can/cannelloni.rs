//! The cannelloni UDP packet format, version 2 (pure encoding and decoding, no I/O).
//!
//! ```text
//! header   version u8 (= 2) | op code u8 (DATA = 0) | sequence number u8 | frame count u16 BE
//! frame    can_id u32 BE (Linux encoding: 0x80000000 EFF, 0x40000000 RTR, 0x20000000 ERR)
//!          | length u8 (bit 0x80 set: CAN FD, and a flags byte follows)
//!          | [flags u8, CAN FD only: 0x01 BRS, 0x02 ESI]
//!          | data (length bytes; none for a remote frame, whose length byte is its DLC)
//! ```
//!
//! Everything is big-endian. A packet with a frame count of 0 is valid and carries nothing
//! (cannelloni ignores it; [`UdpHub`](super::UdpHub) uses it to register an endpoint). Encoding
//! writes into caller-provided buffers and decoding borrows the input: neither allocates.

use super::error::FrameError;
use super::frame::{CANFD_MAX_DLEN, CanFrame, FdFlags};

/// The protocol version this module speaks.
pub const VERSION: u8 = 2;
/// Op code of a data packet.
pub const OP_DATA: u8 = 0;
/// Op code of an acknowledgement (cannelloni's SCTP mode; not produced here).
pub const OP_ACK: u8 = 1;
/// Op code of a negative acknowledgement (cannelloni's SCTP mode; not produced here).
pub const OP_NACK: u8 = 2;
/// Bytes of the packet header.
pub const HEADER_LEN: usize = 5;
/// Bit of the length byte that marks a CAN FD frame.
pub const FD_LENGTH_FLAG: u8 = 0x80;
/// Largest encoded frame: id, length, flags, 64 data bytes.
pub const MAX_FRAME_LEN: usize = 4 + 1 + 1 + CANFD_MAX_DLEN;
/// cannelloni's default packet size limit (bytes of UDP payload it sends).
pub const DEFAULT_MAX_PACKET: usize = 1472;

/// A malformed packet, or a buffer too small to encode into.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum CodecError {
    /// The input ends before the header or a frame is complete.
    #[error("packet truncated: {needed} bytes needed at offset {offset}, {available} available")]
    Truncated {
        /// Offset of the incomplete element.
        offset: usize,
        /// Bytes the element needs.
        needed: usize,
        /// Bytes left.
        available: usize,
    },
    /// The header's version is not 2.
    #[error("unsupported cannelloni version {0} (expected 2)")]
    UnsupportedVersion(u8),
    /// The op code is not DATA.
    #[error("unsupported cannelloni op code {0} (expected DATA = 0)")]
    UnsupportedOpCode(u8),
    /// A frame's id, length or flags are invalid.
    #[error("invalid frame {index} in packet: {source}")]
    InvalidFrame {
        /// Index of the frame in the packet.
        index: u16,
        /// What is wrong with it.
        source: FrameError,
    },
    /// Bytes remain after the declared number of frames.
    #[error("{0} bytes after the last declared frame")]
    TrailingBytes(usize),
    /// The output buffer cannot hold what is being encoded.
    #[error("output buffer too small: {needed} bytes needed, {available} available")]
    BufferTooSmall {
        /// Bytes needed.
        needed: usize,
        /// Bytes available.
        available: usize,
    },
    /// More than 65,535 frames in one packet.
    #[error("more than 65535 frames in one packet")]
    TooManyFrames,
}

/// A decoded packet header.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Header {
    /// Protocol version (2).
    pub version: u8,
    /// Op code ([`OP_DATA`]).
    pub op_code: u8,
    /// Sender's packet sequence number (wraps at 256).
    pub seq: u8,
    /// Number of frames that follow.
    pub count: u16,
}

/// Bytes `frame` takes in a packet.
pub fn encoded_frame_len(frame: &CanFrame) -> usize {
    4 + 1 + usize::from(frame.is_fd()) + frame.data_len()
}

/// Encodes one frame at the start of `out`; returns the bytes written.
///
/// # Errors
/// [`CodecError::BufferTooSmall`] (nothing is written then).
pub fn encode_frame(frame: &CanFrame, out: &mut [u8]) -> Result<usize, CodecError> {
    let n = encoded_frame_len(frame);
    if out.len() < n {
        return Err(CodecError::BufferTooSmall {
            needed: n,
            available: out.len(),
        });
    }
    out[..4].copy_from_slice(&frame.linux_can_id().to_be_bytes());
    let mut at = 5;
    match frame.fd_flags() {
        Some(flags) => {
            // FD lengths are <= 64, so they never collide with the flag bit.
            out[4] = frame.data_len() as u8 | FD_LENGTH_FLAG;
            out[5] = flags.to_linux();
            at = 6;
        }
        // A remote frame sends its DLC and no data.
        None => out[4] = frame.requested_len(),
    }
    out[at..n].copy_from_slice(frame.data());
    Ok(n)
}

/// Builds a DATA packet in a caller-provided buffer, frame by frame.
#[derive(Debug)]
pub struct PacketBuilder<'a> {
    buf: &'a mut [u8],
    len: usize,
    count: u16,
}

impl<'a> PacketBuilder<'a> {
    /// Starts a packet with sequence number `seq` in `buf`.
    ///
    /// # Errors
    /// [`CodecError::BufferTooSmall`] if `buf` cannot hold the header.
    pub fn new(buf: &'a mut [u8], seq: u8) -> Result<Self, CodecError> {
        if buf.len() < HEADER_LEN {
            return Err(CodecError::BufferTooSmall {
                needed: HEADER_LEN,
                available: buf.len(),
            });
        }
        buf[0] = VERSION;
        buf[1] = OP_DATA;
        buf[2] = seq;
        buf[3] = 0;
        buf[4] = 0;
        Ok(Self {
            buf,
            len: HEADER_LEN,
            count: 0,
        })
    }

    /// Appends a frame.
    ///
    /// # Errors
    /// [`CodecError::BufferTooSmall`] when it does not fit (the packet is unchanged, so the
    /// caller can send it and start another), [`CodecError::TooManyFrames`].
    pub fn push(&mut self, frame: &CanFrame) -> Result<(), CodecError> {
        if self.count == u16::MAX {
            return Err(CodecError::TooManyFrames);
        }
        self.len += encode_frame(frame, &mut self.buf[self.len..])?;
        self.count += 1;
        Ok(())
    }

    /// Frames pushed so far.
    pub fn count(&self) -> u16 {
        self.count
    }

    /// Bytes the packet has so far.
    pub fn len(&self) -> usize {
        self.len
    }

    /// `true` while no frame has been pushed.
    pub fn is_empty(&self) -> bool {
        self.count == 0
    }

    /// Writes the frame count; returns the packet length in bytes.
    pub fn finish(self) -> usize {
        self.buf[3..5].copy_from_slice(&self.count.to_be_bytes());
        self.len
    }
}

/// Encodes a whole DATA packet into `out`; returns its length.
///
/// # Errors
/// [`CodecError::BufferTooSmall`], [`CodecError::TooManyFrames`].
pub fn encode_packet(seq: u8, frames: &[CanFrame], out: &mut [u8]) -> Result<usize, CodecError> {
    let mut b = PacketBuilder::new(out, seq)?;
    for f in frames {
        b.push(f)?;
    }
    Ok(b.finish())
}

/// Decodes the header only (any op code accepted).
///
/// # Errors
/// [`CodecError::Truncated`], [`CodecError::UnsupportedVersion`].
pub fn decode_header(bytes: &[u8]) -> Result<Header, CodecError> {
    if bytes.len() < HEADER_LEN {
        return Err(CodecError::Truncated {
            offset: 0,
            needed: HEADER_LEN,
            available: bytes.len(),
        });
    }
    if bytes[0] != VERSION {
        return Err(CodecError::UnsupportedVersion(bytes[0]));
    }
    Ok(Header {
        version: bytes[0],
        op_code: bytes[1],
        seq: bytes[2],
        count: u16::from_be_bytes([bytes[3], bytes[4]]),
    })
}

/// Decodes one frame at `offset`; returns it and the offset after it.
fn decode_frame(bytes: &[u8], offset: usize, index: u16) -> Result<(CanFrame, usize), CodecError> {
    let truncated = |needed: usize| CodecError::Truncated {
        offset,
        needed,
        available: bytes.len().saturating_sub(offset),
    };
    let rest = bytes.get(offset..).unwrap_or_default();
    if rest.len() < 5 {
        return Err(truncated(5));
    }
    let can_id = u32::from_be_bytes([rest[0], rest[1], rest[2], rest[3]]);
    let len_byte = rest[4];
    let (fd, head) = if len_byte & FD_LENGTH_FLAG != 0 {
        let flags = *rest.get(5).ok_or_else(|| truncated(6))?;
        (Some(FdFlags::from_linux(flags)), 6)
    } else {
        (None, 5)
    };
    let len = usize::from(len_byte & !FD_LENGTH_FLAG);
    let remote = fd.is_none() && can_id & super::frame::CAN_RTR_FLAG != 0;
    let data_len = if remote { 0 } else { len };
    let data = rest
        .get(head..head + data_len)
        .ok_or_else(|| truncated(head + data_len))?;
    let frame = CanFrame::from_linux(can_id, data, len.min(255) as u8, fd)
        .map_err(|source| CodecError::InvalidFrame { index, source })?;
    Ok((frame, offset + head + data_len))
}

/// A validated DATA packet borrowed from its bytes.
#[derive(Clone, Copy, Debug)]
pub struct Packet<'a> {
    header: Header,
    bytes: &'a [u8],
}

impl<'a> Packet<'a> {
    /// The header.
    pub fn header(&self) -> Header {
        self.header
    }

    /// The frames, in packet order (already validated: the iterator yields exactly
    /// `header().count` frames).
    pub fn frames(&self) -> Frames<'a> {
        Frames {
            bytes: self.bytes,
            offset: HEADER_LEN,
            index: 0,
            count: self.header.count,
        }
    }
}

/// Iterator over the frames of a [`Packet`].
#[derive(Clone, Debug)]
pub struct Frames<'a> {
    bytes: &'a [u8],
    offset: usize,
    index: u16,
    count: u16,
}

impl Iterator for Frames<'_> {
    type Item = CanFrame;

    fn next(&mut self) -> Option<CanFrame> {
        if self.index == self.count {
            return None;
        }
        // Validated by `decode_packet`, so this cannot fail; stop quietly if it ever did.
        let (frame, next) = decode_frame(self.bytes, self.offset, self.index).ok()?;
        self.offset = next;
        self.index += 1;
        Some(frame)
    }

    fn size_hint(&self) -> (usize, Option<usize>) {
        let n = usize::from(self.count - self.index);
        (n, Some(n))
    }
}

/// Decodes and validates a whole DATA packet: header, every frame, no trailing bytes.
///
/// # Errors
/// Any [`CodecError`] but the encoding-only ones.
pub fn decode_packet(bytes: &[u8]) -> Result<Packet<'_>, CodecError> {
    let header = decode_header(bytes)?;
    if header.op_code != OP_DATA {
        return Err(CodecError::UnsupportedOpCode(header.op_code));
    }
    let mut offset = HEADER_LEN;
    for index in 0..header.count {
        offset = decode_frame(bytes, offset, index)?.1;
    }
    if offset != bytes.len() {
        return Err(CodecError::TrailingBytes(bytes.len() - offset));
    }
    Ok(Packet { header, bytes })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::can::{CanId, ErrorFrame};

    fn sample_frames() -> Vec<CanFrame> {
        vec![
            CanFrame::standard(0x123, &[0xDE, 0xAD]).unwrap(),
            CanFrame::new(
                CanId::extended(0x1ABC_DEF0).unwrap(),
                &[1, 2, 3, 4, 5, 6, 7, 8],
            )
            .unwrap(),
            CanFrame::new_remote(CanId::standard(0x701).unwrap(), 1).unwrap(),
            CanFrame::new_fd(
                CanId::standard(0x10).unwrap(),
                &[0x5A; 12],
                FdFlags {
                    brs: true,
                    esi: false,
                },
            )
            .unwrap(),
            ErrorFrame::BUS_OFF.to_frame(),
            CanFrame::standard(0x080, &[]).unwrap(),
        ]
    }

    #[test]
    fn hand_written_bytes_decode() {
        #[rustfmt::skip]
        let bytes = [
            2, 0, 7, 0x00, 0x04,                       // v2, DATA, seq 7, 4 frames
            0x00, 0x00, 0x01, 0x23, 2, 0xDE, 0xAD,     // 0x123 [DE AD]
            0x9A, 0xBC, 0xDE, 0xF0, 1, 0x42,           // EFF 0x1ABCDEF0 [42]
            0x40, 0x00, 0x07, 0x01, 1,                 // RTR 0x701, DLC 1, no data
            0x00, 0x00, 0x00, 0x10, 0x88, 0x01,        // FD 0x010, len 8, BRS
                1, 2, 3, 4, 5, 6, 7, 8,
        ];
        let p = decode_packet(&bytes).unwrap();
        assert_eq!(
            p.header(),
            Header {
                version: 2,
                op_code: 0,
                seq: 7,
                count: 4
            }
        );
        let frames: Vec<_> = p.frames().collect();
        assert_eq!(frames[0], CanFrame::standard(0x123, &[0xDE, 0xAD]).unwrap());
        assert_eq!(
            frames[1],
            CanFrame::new(CanId::extended(0x1ABC_DEF0).unwrap(), &[0x42]).unwrap()
        );
        assert_eq!(
            frames[2],
            CanFrame::new_remote(CanId::standard(0x701).unwrap(), 1).unwrap()
        );
        assert_eq!(
            frames[3],
            CanFrame::new_fd(
                CanId::standard(0x10).unwrap(),
                &[1, 2, 3, 4, 5, 6, 7, 8],
                FdFlags {
                    brs: true,
                    esi: false
                }
            )
            .unwrap()
        );
        // And encoding those frames gives the same bytes back.
        let mut out = [0u8; 64];
        let n = encode_packet(7, &frames, &mut out).unwrap();
        assert_eq!(&out[..n], &bytes);
    }

    #[test]
    fn hand_written_bytes_encode() {
        let mut out = [0u8; 32];
        let n = encode_packet(
            0xFF,
            &[CanFrame::standard(0x181, &[0x27, 0x00]).unwrap()],
            &mut out,
        )
        .unwrap();
        assert_eq!(
            &out[..n],
            &[2, 0, 0xFF, 0, 1, 0, 0, 0x01, 0x81, 2, 0x27, 0x00]
        );
        let n = encode_packet(1, &[ErrorFrame::BUS_OFF.to_frame()], &mut out).unwrap();
        assert_eq!(
            &out[..n],
            &[2, 0, 1, 0, 1, 0x20, 0, 0, 0x40, 8, 0, 0, 0, 0, 0, 0, 0, 0]
        );
        let n = encode_packet(3, &[], &mut out).unwrap();
        assert_eq!(&out[..n], &[2, 0, 3, 0, 0]);
    }

    #[test]
    fn round_trip_consumes_every_byte() {
        let frames = sample_frames();
        let mut out = [0u8; 512];
        let n = encode_packet(42, &frames, &mut out).unwrap();
        assert_eq!(
            n,
            HEADER_LEN + frames.iter().map(encoded_frame_len).sum::<usize>()
        );
        let p = decode_packet(&out[..n]).unwrap();
        assert_eq!(p.header().count as usize, frames.len());
        assert_eq!(p.frames().collect::<Vec<_>>(), frames);
        // Every proper prefix is refused (truncation is always noticed).
        for cut in 0..n {
            assert!(decode_packet(&out[..cut]).is_err(), "prefix {cut} accepted");
        }
    }

    #[test]
    fn malformed_packets_are_typed_errors() {
        assert_eq!(
            decode_packet(&[3, 0, 0, 0, 0]).unwrap_err(),
            CodecError::UnsupportedVersion(3)
        );
        assert_eq!(
            decode_packet(&[2, 1, 0, 0, 0]).unwrap_err(),
            CodecError::UnsupportedOpCode(1)
        );
        assert_eq!(
            decode_packet(&[2, 0, 0, 0, 0, 9]).unwrap_err(),
            CodecError::TrailingBytes(1)
        );
        assert!(matches!(
            decode_packet(&[2, 0, 0, 0, 1, 0, 0, 0, 1, 9, 0, 0, 0, 0, 0, 0, 0, 0, 0]).unwrap_err(),
            CodecError::InvalidFrame {
                index: 0,
                source: FrameError::ClassicDataTooLong(9)
            }
        ));
        assert!(matches!(
            decode_packet(&[
                2, 0, 0, 0, 1, 0, 0, 0, 1, 0x89, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0
            ])
            .unwrap_err(),
            CodecError::InvalidFrame {
                index: 0,
                source: FrameError::InvalidFdLength(9)
            }
        ));
        assert!(matches!(
            decode_packet(&[2, 0, 0, 0, 1, 0, 0, 0x08, 0, 0]).unwrap_err(),
            CodecError::InvalidFrame {
                index: 0,
                source: FrameError::StandardIdOutOfRange(0x800)
            }
        ));
        assert!(matches!(
            decode_packet(&[2, 0]).unwrap_err(),
            CodecError::Truncated { .. }
        ));
    }

    #[test]
    fn builder_refuses_overflow_without_corrupting() {
        let mut buf = [0u8; HEADER_LEN + 13];
        let mut b = PacketBuilder::new(&mut buf, 0).unwrap();
        let f = CanFrame::standard(1, &[0; 8]).unwrap();
        b.push(&f).unwrap();
        assert!(matches!(
            b.push(&f),
            Err(CodecError::BufferTooSmall {
                needed: 13,
                available: 0
            })
        ));
        let n = b.finish();
        assert_eq!(
            decode_packet(&buf[..n])
                .unwrap()
                .frames()
                .collect::<Vec<_>>(),
            [f]
        );
        assert!(matches!(
            PacketBuilder::new(&mut [0u8; 4], 0),
            Err(CodecError::BufferTooSmall { .. })
        ));
    }
}
