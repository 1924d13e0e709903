//! The cannelloni UDP packet parser (what the UDP CAN hub and every UDP endpoint run on each
//! datagram). Decoding must never panic; a packet that decodes yields exactly its declared number
//! of valid frames, and encoding them again gives a packet that decodes to the same frames.
#![no_main]

use libfuzzer_sys::fuzz_target;
use vca_hw_drivers::can::CanFrame;
use vca_hw_drivers::can::cannelloni::{self, HEADER_LEN, MAX_FRAME_LEN};

fuzz_target!(|data: &[u8]| {
    let _ = cannelloni::decode_header(data);
    let Ok(packet) = cannelloni::decode_packet(data) else {
        return;
    };
    let header = packet.header();
    let frames: Vec<CanFrame> = packet.frames().collect();
    assert_eq!(frames.len(), usize::from(header.count));
    assert_eq!(packet.frames().count(), frames.len());
    let mut buf = vec![0u8; HEADER_LEN + frames.len() * MAX_FRAME_LEN];
    let n = cannelloni::encode_packet(header.seq, &frames, &mut buf).expect("frames re-encode");
    assert!(
        n <= data.len(),
        "re-encoding grew the packet: {n} > {}",
        data.len()
    );
    let again = cannelloni::decode_packet(&buf[..n]).expect("a re-encoded packet decodes");
    assert_eq!(again.header(), header);
    assert!(again.frames().eq(frames.iter().copied()));
});
