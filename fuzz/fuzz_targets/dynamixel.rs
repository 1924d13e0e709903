//! The Dynamixel protocol 2.0 stream decoder and status packet parsing (what the GELLO master
//! arms' reader runs on the serial bytes). The first byte splits the rest into pushes of
//! `1 + first % 32` bytes, so partial packets across reads are covered. Decoding must never
//! panic or lose count: every byte pushed is skipped, still buffered, or part of a packet or of
//! a CRC failure; a decoded packet re-encodes and decodes to itself, and its status data (if it
//! is a status packet without error) is its parameters after the error byte.
#![no_main]

use libfuzzer_sys::fuzz_target;
use vca_hw_drivers::dynamixel::{Decoded, Decoder};

fuzz_target!(|data: &[u8]| {
    let Some((&split, stream)) = data.split_first() else {
        return;
    };
    let step = 1 + usize::from(split % 32);
    let mut decoder = Decoder::new();
    let mut packets = 0usize;
    for piece in stream.chunks(step) {
        decoder.push(piece);
        while let Some(d) = decoder.next_packet() {
            match d {
                Decoded::Packet(p) => {
                    packets += 1;
                    if let Ok(status) = p.status_data() {
                        assert_eq!(status.len() + 1, p.params.len());
                    }
                    if let Ok(bytes) = p.encode() {
                        let mut again = Decoder::new();
                        again.push(&bytes);
                        assert_eq!(again.next_packet(), Some(Decoded::Packet(p.clone())));
                        assert_eq!(again.buffered(), 0);
                    }
                }
                Decoded::BadCrc { .. } => {}
            }
            assert!(packets <= stream.len());
        }
        assert!(decoder.buffered() as u64 + decoder.skipped() <= stream.len() as u64);
    }
});
