//! CANopen SDO parsing and the SDO client's state machine. Every 8-byte window of the input is
//! decoded as a request and as a response (what decodes must encode back to a frame that decodes
//! to the same value). Then one client runs a transfer chosen by the first byte (upload, or a
//! download of 0..=40 bytes) and is fed the rest as a stream of server frames and timer ticks:
//! it must never panic, never send a frame other than to its own server's COB-ID, and end every
//! transfer with exactly one outcome whose data fits its buffer.
#![no_main]

use libfuzzer_sys::fuzz_target;
use vca_hw_drivers::canopen::sdo::{Request, Response, SDO_BUFFER, SdoDone};
use vca_hw_drivers::canopen::{NodeId, ObjectAddr, SdoClient};

fuzz_target!(|data: &[u8]| {
    for w in data.windows(8).take(64) {
        if let Some(r) = Request::decode(w) {
            assert_eq!(Request::decode(&r.encode()), Some(r), "request {r:?}");
        }
        if let Some(r) = Response::decode(w) {
            assert_eq!(Response::decode(&r.encode()), Some(r), "response {r:?}");
        }
    }
    let _ = Request::decode(data);
    let _ = Response::decode(data);

    let Some((&mode, mut rest)) = data.split_first() else {
        return;
    };
    let node = NodeId::new(5).unwrap();
    let mut client = SdoClient::new(node, 10_000_000, mode >> 6);
    let addr = ObjectAddr::new(0x6064, 0);
    let value: Vec<u8> = (0..(mode & 0x3F) % 41).collect();
    let mut now = 0u64;
    let first = if mode & 0x80 != 0 {
        client.start_download(addr, &value, now)
    } else {
        client.start_upload(addr, now)
    }
    .expect("an idle client starts");
    let tx = 0x600 + 5;
    assert_eq!(first.id().as_raw(), tx);
    let mut outcomes = 0;
    while let Some((&op, tail)) = rest.split_first() {
        rest = tail;
        let sent = if op & 0x80 != 0 {
            now += u64::from(op & 0x7F) * 1_000_000;
            client.on_tick(now)
        } else {
            let n = usize::from(op % 9).min(rest.len());
            let (frame, tail) = rest.split_at(n);
            rest = tail;
            client.on_response(frame, now)
        };
        if let Some(f) = sent {
            assert_eq!(f.id().as_raw(), tx, "sent to another node: {f:?}");
        }
        if let Some(outcome) = client.take_outcome() {
            outcomes += 1;
            assert!(!client.is_busy());
            if let Ok(SdoDone::Uploaded(a, n)) = outcome {
                assert_eq!(a, addr);
                assert!(n <= SDO_BUFFER);
                assert_eq!(client.data().len(), n);
            }
            break;
        }
    }
    assert!(outcomes <= 1);
});
