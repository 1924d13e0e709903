//! CAN frame parsing and the CANopen payload decoders. Input: a Linux `can_id` word (4 bytes,
//! little-endian), the remote frame's DLC, a mode byte (bit 0: CAN FD, bits 1-2: its flags),
//! then the payload. A frame that builds must keep the invariants of `CanFrame` (ids in range,
//! classic payloads <= 8 bytes, FD lengths valid), rebuild from its own Linux word, and have a
//! wire length; the payload goes through every CANopen decoder (EMCY, NMT, heartbeat, PDOs, the
//! CiA 402 statusword), and what decodes must encode back to the same bytes.
#![no_main]

use libfuzzer_sys::fuzz_target;
use vca_hw_drivers::can::frame::CANFD_VALID_LENGTHS;
use vca_hw_drivers::can::{BitRate, CanFrame, FdFlags, FrameKind, Stuffing, wire_bits};
use vca_hw_drivers::canopen::cia402::State;
use vca_hw_drivers::canopen::{Emcy, NmtCommand, NmtState, pdo};

fuzz_target!(|data: &[u8]| {
    let Some((head, payload)) = data.split_first_chunk::<6>() else {
        return;
    };
    let can_id = u32::from_le_bytes([head[0], head[1], head[2], head[3]]);
    let fd = (head[5] & 1 != 0).then(|| FdFlags::from_linux(head[5] >> 1));
    if let Ok(f) = CanFrame::from_linux(can_id, payload, head[4], fd) {
        match f.kind() {
            FrameKind::Data | FrameKind::Remote => assert!(f.data().len() <= 8),
            FrameKind::Fd(_) => assert!(CANFD_VALID_LENGTHS.contains(&f.data().len())),
            FrameKind::Error => {
                assert_eq!(f.data().len(), 8);
                let e = f.error().expect("an error frame decodes");
                assert_eq!(e.to_frame(), f);
                let _ = e.implied_state();
            }
        }
        assert!(f.dlc() <= 15);
        let rebuilt =
            CanFrame::from_linux(f.linux_can_id(), f.data(), f.requested_len(), f.fd_flags())
                .expect("a frame rebuilds from its own Linux word");
        assert_eq!(rebuilt, f);
        for s in [Stuffing::None, Stuffing::WorstCase, Stuffing::Exact] {
            let bits = wire_bits(&f, s);
            assert!(bits.total() > 0);
            assert!(BitRate::MBIT_1.frame_duration_ns(&f, s) > 0);
        }
        let _ = format!("{f} {f:?}");
    }
    if let Some(e) = Emcy::decode(payload) {
        assert_eq!(e.encode().as_slice(), payload);
    }
    if let Some((cmd, node)) = NmtCommand::decode(payload) {
        assert_eq!([cmd.specifier(), node].as_slice(), payload);
    }
    if let [code] = payload
        && let Some(s) = NmtState::from_code(*code)
    {
        assert_eq!(s.code(), code & 0x7F);
    }
    if let Some((cw, counts)) = pdo::decode_rpdo1(payload) {
        let node = vca_hw_drivers::canopen::NodeId::new(1).unwrap();
        assert_eq!(pdo::encode_rpdo1(node, cw, counts).data(), payload);
        if let Some(s) = State::from_statusword(cw) {
            let _ = (s.is_enabled(), s.is_fault(), s.statusword_bits());
        }
    }
    let _ = pdo::decode_tpdo2(payload);
});
