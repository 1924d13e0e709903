//! PDOs: mapping entries, the fixed process-data layout the master uses, and the SDO writes that
//! configure it at start-up (CiA 301 procedure: disable the PDO, clear the mapping count, write
//! the entries, set the count, set the transmission type, enable the PDO).
//!
//! Layout (all little-endian):
//! - RPDO1 (`0x200 + node`): controlword 0x6040 (u16) + target position 0x607A (i32), 6 bytes;
//! - TPDO1 (`0x180 + node`): statusword 0x6041 (u16) + position actual 0x6064 (i32), 6 bytes;
//! - TPDO2 (`0x280 + node`): velocity actual 0x606C (i32) + torque actual 0x6077 (i16), 6 bytes.
//!
//! All three use transmission type 1: synchronous, every SYNC.

use super::{NodeId, ObjectAddr, cob, obj};
use crate::can::CanFrame;

/// One mapped object: index, sub-index, length in bits (encoded `index << 16 | sub << 8 | bits`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct MapEntry {
    /// Object index.
    pub index: u16,
    /// Sub-index.
    pub sub: u8,
    /// Length, bits (8, 16 or 32 here).
    pub bits: u8,
}

impl MapEntry {
    /// An entry.
    pub const fn new(index: u16, sub: u8, bits: u8) -> Self {
        Self { index, sub, bits }
    }

    /// The 32-bit value written to a mapping sub-index.
    pub const fn to_u32(self) -> u32 {
        ((self.index as u32) << 16) | ((self.sub as u32) << 8) | self.bits as u32
    }

    /// From a mapping sub-index value.
    pub const fn from_u32(v: u32) -> Self {
        Self {
            index: (v >> 16) as u16,
            sub: (v >> 8) as u8,
            bits: v as u8,
        }
    }
}

/// Transmission type "synchronous, every SYNC".
pub const TRANSMISSION_SYNC: u8 = 1;
/// COB-ID bit 31: PDO not valid (disabled).
pub const COB_ID_INVALID: u32 = 0x8000_0000;

/// RPDO1 mapping: controlword + target position.
pub const RPDO1_MAP: [MapEntry; 2] = [
    MapEntry::new(obj::CONTROLWORD, 0, 16),
    MapEntry::new(obj::TARGET_POSITION, 0, 32),
];
/// TPDO1 mapping: statusword + position actual.
pub const TPDO1_MAP: [MapEntry; 2] = [
    MapEntry::new(obj::STATUSWORD, 0, 16),
    MapEntry::new(obj::POSITION_ACTUAL, 0, 32),
];
/// TPDO2 mapping: velocity actual + torque actual.
pub const TPDO2_MAP: [MapEntry; 2] = [
    MapEntry::new(obj::VELOCITY_ACTUAL, 0, 32),
    MapEntry::new(obj::TORQUE_ACTUAL, 0, 16),
];

/// One SDO write of an integer value of `len` bytes (1, 2 or 4), little-endian.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct SdoWrite {
    /// The object.
    pub addr: ObjectAddr,
    /// The value (low `len` bytes are sent).
    pub value: u32,
    /// Bytes.
    pub len: u8,
}

impl SdoWrite {
    /// A write.
    pub const fn new(index: u16, sub: u8, value: u32, len: u8) -> Self {
        Self {
            addr: ObjectAddr::new(index, sub),
            value,
            len,
        }
    }

    /// The bytes sent.
    pub fn bytes(&self) -> ([u8; 4], usize) {
        (self.value.to_le_bytes(), usize::from(self.len.min(4)))
    }
}

/// The writes configuring one PDO: `comm` is 0x1400+n or 0x1800+n, `map` 0x1600+n or 0x1A00+n.
/// Pushes 7 + entries writes into `out`.
pub fn pdo_writes(comm: u16, map: u16, cob_id: u16, entries: &[MapEntry], out: &mut Vec<SdoWrite>) {
    let id = u32::from(cob_id);
    out.push(SdoWrite::new(comm, 1, COB_ID_INVALID | id, 4));
    out.push(SdoWrite::new(map, 0, 0, 1));
    for (i, e) in entries.iter().enumerate() {
        out.push(SdoWrite::new(map, i as u8 + 1, e.to_u32(), 4));
    }
    out.push(SdoWrite::new(map, 0, entries.len() as u32, 1));
    out.push(SdoWrite::new(comm, 2, u32::from(TRANSMISSION_SYNC), 1));
    out.push(SdoWrite::new(comm, 1, id, 4));
}

/// The RPDO1 frame to `node`: controlword and target position (counts).
pub fn encode_rpdo1(node: NodeId, controlword: u16, target_counts: i32) -> CanFrame {
    let c = controlword.to_le_bytes();
    let t = target_counts.to_le_bytes();
    CanFrame::standard(
        cob::RPDO1 + u16::from(node.get()),
        &[c[0], c[1], t[0], t[1], t[2], t[3]],
    )
    .unwrap_or_else(|_| unreachable!("RPDO ids are 11-bit, 6 bytes"))
}

/// Decodes an RPDO1 payload into (controlword, target counts).
pub fn decode_rpdo1(data: &[u8]) -> Option<(u16, i32)> {
    match *data {
        [c0, c1, t0, t1, t2, t3] => Some((
            u16::from_le_bytes([c0, c1]),
            i32::from_le_bytes([t0, t1, t2, t3]),
        )),
        _ => None,
    }
}

/// Decodes a TPDO1 payload into (statusword, position actual counts).
pub fn decode_tpdo1(data: &[u8]) -> Option<(u16, i32)> {
    decode_rpdo1(data)
}

/// Decodes a TPDO2 payload into (velocity actual counts/s, torque actual per mille).
pub fn decode_tpdo2(data: &[u8]) -> Option<(i32, i16)> {
    match *data {
        [v0, v1, v2, v3, q0, q1] => Some((
            i32::from_le_bytes([v0, v1, v2, v3]),
            i16::from_le_bytes([q0, q1]),
        )),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mapping_words() {
        assert_eq!(RPDO1_MAP[1].to_u32(), 0x607A_0020);
        assert_eq!(TPDO2_MAP[1].to_u32(), 0x6077_0010);
        assert_eq!(MapEntry::from_u32(0x6041_0010), TPDO1_MAP[0]);
    }

    #[test]
    fn configuration_sequence() {
        let mut w = Vec::new();
        pdo_writes(0x1800, 0x1A00, 0x185, &TPDO1_MAP, &mut w);
        let seq: Vec<_> = w
            .iter()
            .map(|w| (w.addr.index, w.addr.sub, w.value))
            .collect();
        assert_eq!(
            seq,
            [
                (0x1800, 1, 0x8000_0185),
                (0x1A00, 0, 0),
                (0x1A00, 1, 0x6041_0010),
                (0x1A00, 2, 0x6064_0020),
                (0x1A00, 0, 2),
                (0x1800, 2, 1),
                (0x1800, 1, 0x185),
            ]
        );
    }

    #[test]
    fn process_data() {
        let n = NodeId::new(2).unwrap();
        let f = encode_rpdo1(n, 0x0F, -5);
        assert_eq!(f.id().as_raw(), 0x202);
        assert_eq!(decode_rpdo1(f.data()), Some((0x0F, -5)));
        assert_eq!(decode_tpdo2(&[1, 0, 0, 0, 0xFF, 0xFF]), Some((1, -1)));
        assert_eq!(decode_tpdo1(&[0; 5]), None);
    }
}
