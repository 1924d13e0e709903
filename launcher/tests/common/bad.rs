//! Bad messages of every kind a receiver must survive, as an independent client sends them
//! (raw payloads and envelope tags, past the sender's own validation).

use serde::Serialize;
use vca_protocol::msg::{Header, OperatorCommand, Prompt, PromptKind, PromptPoint, Time};
use vca_protocol::{Message, PROTOCOL_VERSION, cdr, version};

/// One bad message: what is wrong with it, the payload and the envelope tag.
#[derive(Debug, Clone)]
pub struct Bad {
    /// `undecodable`, `wrong_version`, `wrong_type`, `out_of_range`, `non_finite`,
    /// `oversized_length` (or a type's own out-of-range case, e.g. `class_id_200`).
    pub kind: String,
    /// The payload.
    pub payload: Vec<u8>,
    /// The envelope tag (attachment).
    pub tag: Vec<u8>,
}

/// A named change to a good message that puts it out of its documented range.
pub type Change<M> = (&'static str, fn(&mut M));

/// Offset of the header stamp's `nanosec` in a CDR payload of a message that starts with its
/// `std_msgs/Header` (every message here): after the 4-byte encapsulation and `sec`.
const NANOSEC_AT: usize = 8;
/// Offset of the length of the header's `frame_id` string.
const FRAME_ID_LEN_AT: usize = 12;

/// Every kind of bad message for topic type `M`, made from the valid `good`: `non_finite`, a
/// change that puts NaN into a float field (None for types without floats), and `more`, the
/// type's own out-of-range changes by name. Every one of them must be rejected by the
/// receiver's decoding and validation.
pub fn bad_messages<M: Message + Serialize + Clone>(
    good: &M,
    non_finite: Option<fn(&mut M)>,
    more: &[Change<M>],
) -> Vec<Bad> {
    let tag = version::tag(M::DEF.name);
    let payload = vca_protocol::encode(good).expect("the good message is valid");
    let mut out = Vec::new();
    let mut push = |kind: &str, payload: Vec<u8>, tag: Vec<u8>| {
        out.push(Bad {
            kind: kind.to_owned(),
            payload,
            tag,
        });
    };
    push(
        "undecodable",
        vec![0x00, 0x01, 0x00, 0x00, 0xde, 0xad, 0xbe],
        tag.clone(),
    );
    let mut other_version = b"vc".to_vec();
    other_version.extend_from_slice(&(PROTOCOL_VERSION + 1).to_le_bytes());
    other_version.extend_from_slice(M::DEF.name.as_bytes());
    push("wrong_version", payload.clone(), other_version);
    let (other_payload, other_tag) = if M::DEF.name == Prompt::DEF.name {
        let c = OperatorCommand {
            header: Header::new(Time::now(), "bad-client"),
            ..OperatorCommand::default()
        };
        (
            vca_protocol::encode(&c).unwrap(),
            version::tag(OperatorCommand::DEF.name),
        )
    } else {
        let p = Prompt {
            header: Header::new(Time::now(), "head"),
            seq: 1,
            class_id: 0,
            kind: PromptKind::Points,
            points: vec![PromptPoint {
                x: 1.0,
                y: 1.0,
                positive: true,
            }],
            box_xyxy: [0.0; 4],
        };
        (
            vca_protocol::encode(&p).unwrap(),
            version::tag(Prompt::DEF.name),
        )
    };
    push("wrong_type", other_payload, other_tag);
    let mut stamp = payload.clone();
    stamp[NANOSEC_AT..NANOSEC_AT + 4].copy_from_slice(&2_000_000_000u32.to_le_bytes());
    push("out_of_range", stamp, tag.clone());
    if let Some(f) = non_finite {
        let mut m = good.clone();
        f(&mut m);
        push("non_finite", cdr::to_vec(&m).unwrap(), tag.clone());
    }
    let mut long = payload.clone();
    long[FRAME_ID_LEN_AT..FRAME_ID_LEN_AT + 4].copy_from_slice(&0xffff_fff0u32.to_le_bytes());
    push("oversized_length", long, tag.clone());
    for (kind, f) in more {
        let mut m = good.clone();
        f(&mut m);
        push(kind, cdr::to_vec(&m).unwrap(), tag.clone());
    }
    for b in &out {
        let decoded = version::check_tag(&b.tag).and_then(|name| {
            vca_protocol::AnyMessage::decode(name, &b.payload, vca_protocol::DecodeLimits::DEFAULT)
        });
        // Wrong type: valid on its own, refused only by a subscriber of M's topic.
        if b.kind != "wrong_type" {
            assert!(decoded.is_err(), "{} {} decodes", M::DEF.name, b.kind);
        }
    }
    out
}
