//! Protocol decoding of every message type: the first byte picks the type (an index into
//! `AnyMessage::DEFS`), the rest is the CDR payload. Decoding must never panic; a message that
//! decodes must validate, encode, and decode again to the same value (a round trip). The envelope
//! tag parser (`version::check_tag`) gets the same bytes.
#![no_main]

use libfuzzer_sys::fuzz_target;
use vca_protocol::{AnyMessage, DecodeLimits, version};

fuzz_target!(|data: &[u8]| {
    let _ = version::check_tag(data);
    let Some((&which, payload)) = data.split_first() else {
        return;
    };
    let defs = AnyMessage::DEFS;
    let def = defs[usize::from(which) % defs.len()];
    let Ok(msg) = AnyMessage::decode(def.name, payload, DecodeLimits::default()) else {
        return;
    };
    assert_eq!(msg.type_name(), def.name);
    let bytes = msg.encode().expect("a decoded (validated) message encodes");
    let again = AnyMessage::decode(def.name, &bytes, DecodeLimits::default())
        .expect("an encoded message decodes");
    assert_eq!(again, msg, "round trip of {}", def.name);
});
