//! The codec against itself and against hand-computed bytes: round trips of every message type,
//! exact layouts, and every malformed-input case the protocol promises to reject with a typed
//! error (never a panic).

use proptest::prelude::*;
use vca_protocol::msg::*;
use vca_protocol::{
    AnyMessage, DecodeError, DecodeLimits, EncodeError, Message, RejectReason, ValidationError,
    cdr, decode, encode, sample,
};

#[test]
fn every_sample_round_trips_and_consumes_every_byte() {
    for msg in sample::all() {
        let bytes = msg.encode().unwrap();
        assert_eq!(&bytes[..4], &cdr::CDR_LE_HEADER, "{}", msg.type_name());
        let back = AnyMessage::decode(msg.type_name(), &bytes, DecodeLimits::DEFAULT).unwrap();
        assert_eq!(back, msg);
        // One byte more than alignment padding allows is an error: decode consumed everything.
        let mut longer = bytes.clone();
        longer.extend_from_slice(&[0, 0, 0, 0]);
        assert_eq!(
            AnyMessage::decode(msg.type_name(), &longer, DecodeLimits::DEFAULT),
            Err(DecodeError::TrailingBytes(4))
        );
    }
}

#[test]
fn every_top_level_type_has_a_sample() {
    let names: Vec<&str> = sample::all().iter().map(|m| m.type_name()).collect();
    for def in AnyMessage::DEFS {
        assert!(names.contains(&def.name), "no sample of {}", def.name);
    }
    assert_eq!(AnyMessage::DEFS.len(), 11);
}

#[test]
fn exact_layout_with_string_padding() {
    let msg = CompressedImage {
        header: Header::new(Time { sec: 1, nanosec: 2 }, "ab"),
        format: "jpeg".into(),
        data: vec![1, 2, 3],
    };
    #[rustfmt::skip]
    let expected: &[u8] = &[
        0x00, 0x01, 0x00, 0x00,            // CDR_LE encapsulation
        1, 0, 0, 0,                        // stamp.sec
        2, 0, 0, 0,                        // stamp.nanosec
        3, 0, 0, 0, b'a', b'b', 0,         // frame_id, NUL counted
        0,                                 // pad to 4
        5, 0, 0, 0, b'j', b'p', b'e', b'g', 0,
        0, 0, 0,                           // pad to 4
        3, 0, 0, 0, 1, 2, 3,               // data
    ];
    assert_eq!(encode(&msg).unwrap(), expected);
}

#[test]
fn eight_byte_fields_align_to_eight() {
    let chunk = ActionChunk {
        header: Header::new(Time { sec: 0, nanosec: 0 }, ""),
        seq: 0x0102_0304_0506_0708,
        t_obs: 9,
        policy_rate_hz: 50.0,
        length: 1,
        dim: 1,
        action_space: ActionSpace::JointPositions,
        actions: vec![0.5],
        model_id: "m".into(),
        inference_time_us: 7,
        handover: false,
    };
    let b = encode(&chunk).unwrap();
    // payload: sec(4) nanosec(4) frame_id len(4) NUL(1) -> 13, pad to 16, seq at 16.
    assert_eq!(&b[4 + 12..4 + 16], &[0u8; 4]); // frame_id's NUL, then 3 bytes of padding
    assert_eq!(&b[4 + 8..4 + 12], &1u32.to_le_bytes());
    assert_eq!(&b[4 + 16..4 + 24], &0x0102_0304_0506_0708u64.to_le_bytes());
    assert_eq!(&b[4 + 24..4 + 32], &9u64.to_le_bytes());
    assert_eq!(&b[4 + 32..4 + 36], &50.0f32.to_le_bytes());
}

#[test]
fn the_handover_flag_is_the_chunks_last_byte() {
    // Protocol version 2 appended `bool handover` after `inference_time_us`: one byte, 0 or 1,
    // and every field before it where version 1 had it.
    let mut chunk = sample::action_chunk(3, 2);
    for flag in [false, true] {
        chunk.handover = flag;
        let b = encode(&chunk).unwrap();
        assert_eq!(b.last(), Some(&u8::from(flag)));
        assert_eq!(
            &b[b.len() - 5..b.len() - 1],
            &chunk.inference_time_us.to_le_bytes()
        );
        assert_eq!(
            decode::<ActionChunk>(&b, DecodeLimits::DEFAULT).unwrap(),
            chunk
        );
        // A version-1 payload (without the flag) is a typed error, not a silent default.
        let e = decode::<ActionChunk>(&b[..b.len() - 1], DecodeLimits::DEFAULT).unwrap_err();
        assert_eq!(e.reason(), RejectReason::Malformed, "{e}");
        // Any other byte is not a bool.
        let mut bad = b.clone();
        *bad.last_mut().unwrap() = 2;
        assert!(decode::<ActionChunk>(&bad, DecodeLimits::DEFAULT).is_err());
    }
    assert!(ActionChunk::DEF.text.ends_with("bool handover\n"));
}

#[test]
fn every_truncation_is_a_typed_error() {
    for msg in sample::all() {
        let bytes = msg.encode().unwrap();
        for cut in 0..bytes.len().saturating_sub(3) {
            let r = AnyMessage::decode(msg.type_name(), &bytes[..cut], DecodeLimits::DEFAULT);
            let e = r.expect_err("a truncated buffer decoded");
            assert_eq!(e.reason(), RejectReason::Malformed, "{e}");
        }
    }
}

#[test]
fn missing_header_and_other_encapsulations() {
    assert_eq!(
        decode::<Prompt>(&[0, 1], DecodeLimits::DEFAULT),
        Err(DecodeError::MissingHeader(2))
    );
    let mut be = encode(&sample::action_chunk(2, 2)).unwrap();
    be[1] = 0x00; // CDR_BE
    assert_eq!(
        decode::<ActionChunk>(&be, DecodeLimits::DEFAULT),
        Err(DecodeError::UnsupportedEncapsulation(0x0000))
    );
}

#[test]
fn a_huge_length_field_is_refused_before_allocating() {
    let mut bytes = encode(&sample::image(4, 4)).unwrap();
    // The data length field is the last u32 before the 48 data bytes.
    let at = bytes.len() - 48 - 4;
    assert_eq!(&bytes[at..at + 4], &48u32.to_le_bytes());
    bytes[at..at + 4].copy_from_slice(&u32::MAX.to_le_bytes());
    match decode::<Image>(&bytes, DecodeLimits::DEFAULT) {
        Err(DecodeError::LengthTooLarge { len, .. }) => assert_eq!(len, u64::from(u32::MAX)),
        other => panic!("{other:?}"),
    }
    // A length within the bytes present but over the configured maximum.
    let ok = encode(&sample::image(4, 4)).unwrap();
    let tight = DecodeLimits {
        max_sequence_len: 47,
        ..DecodeLimits::DEFAULT
    };
    match decode::<Image>(&ok, tight) {
        Err(DecodeError::LengthTooLarge {
            len: 48, max: 47, ..
        }) => {}
        other => panic!("{other:?}"),
    }
    let tight_strings = DecodeLimits {
        max_string_len: 3,
        ..DecodeLimits::DEFAULT
    };
    assert!(matches!(
        decode::<Image>(&ok, tight_strings),
        Err(DecodeError::LengthTooLarge { max: 3, .. })
    ));
}

#[test]
fn non_finite_values_are_rejected_both_ways() {
    let mut chunk = sample::action_chunk(3, 2);
    chunk.actions[4] = f32::NAN;
    let err = ValidationError::NonFinite {
        field: "ActionChunk.actions",
        index: 4,
    };
    assert_eq!(encode(&chunk), Err(EncodeError::Invalid(err.clone())));
    let raw = cdr::to_vec(&chunk).unwrap(); // what a broken sender would put on the wire
    let e = decode::<ActionChunk>(&raw, DecodeLimits::DEFAULT).unwrap_err();
    assert_eq!(e, DecodeError::Invalid(err));
    assert_eq!(e.reason(), RejectReason::NonFinite);

    chunk.actions[4] = f32::INFINITY;
    assert!(encode(&chunk).is_err());

    let mut p = match &sample::all()[3] {
        AnyMessage::Proprio(p) => p.clone(),
        _ => unreachable!(),
    };
    p.joint_positions[0] = f64::NAN;
    let raw = cdr::to_vec(&p).unwrap();
    assert_eq!(
        decode::<Proprio>(&raw, DecodeLimits::DEFAULT)
            .unwrap_err()
            .reason(),
        RejectReason::NonFinite
    );
}

#[test]
fn dimension_mismatches_are_rejected() {
    let mut chunk = sample::action_chunk(3, 2);
    chunk.length = 4;
    let raw = cdr::to_vec(&chunk).unwrap();
    let e = decode::<ActionChunk>(&raw, DecodeLimits::DEFAULT).unwrap_err();
    assert_eq!(
        e,
        DecodeError::Invalid(ValidationError::DimensionMismatch {
            field: "ActionChunk.actions",
            expected: 8,
            got: 6
        })
    );
    assert_eq!(e.reason(), RejectReason::WrongDimension);

    let mut img = sample::image(4, 4);
    img.data.pop();
    assert_eq!(
        decode::<Image>(&cdr::to_vec(&img).unwrap(), DecodeLimits::DEFAULT)
            .unwrap_err()
            .reason(),
        RejectReason::WrongDimension
    );

    let mut p = Proprio {
        num_arms: 2,
        state: vec![0.0; 20],
        ..Proprio::default()
    };
    assert!(encode(&p).is_err());
    p.num_arms = 1;
    p.state = vec![0.0; 10];
    assert!(encode(&p).is_ok());
    // No arms of VCA's layout: another robot's state, any length from 1 value, no gripper
    // rule (a joint angle of 3 rad is no gripper opening).
    p.num_arms = 0;
    p.state = vec![3.0; 6];
    assert!(encode(&p).is_ok());
    p.state.clear();
    assert!(encode(&p).is_err());
    p.state = vec![0.0; vca_protocol::msg::MAX_OTHER_STATE_DIM + 1];
    assert!(encode(&p).is_err());
    p.state = vec![f32::NAN; 6];
    assert!(encode(&p).is_err());
    p.num_arms = 3;
    p.state = vec![0.0; 29];
    assert!(encode(&p).is_err());
}

#[test]
fn unknown_enum_values_and_bad_bools_are_typed_errors() {
    let chunk = sample::action_chunk(1, 1);
    let mut raw = encode(&chunk).unwrap();
    // Payload: stamp (8), frame_id "robot" (4 + 6) = 18, pad to 24, seq (8), t_obs (8),
    // rate, length, dim (4 each): action_space at payload offset 52.
    let pos = 4 + 52;
    assert_eq!(raw[pos], 0);
    raw[pos] = 9;
    match decode::<ActionChunk>(&raw, DecodeLimits::DEFAULT) {
        Err(DecodeError::InvalidValue(m)) => {
            assert!(m.contains("ActionSpace has no value 9"), "{m}")
        }
        other => panic!("{other:?}"),
    }
    let mut pt = encode(&Prompt {
        points: vec![PromptPoint {
            x: 1.0,
            y: 2.0,
            positive: true,
        }],
        ..Prompt::default()
    })
    .unwrap();
    let last_bool = pt.iter().rposition(|&b| b == 1).unwrap();
    pt[last_bool] = 2;
    assert!(matches!(
        decode::<Prompt>(&pt, DecodeLimits::DEFAULT),
        Err(DecodeError::InvalidValue(_))
    ));
}

#[test]
fn strings_must_be_terminated_utf8() {
    let mut b = encode(&CompressedImage {
        header: Header::new(Time::default(), "ab"),
        format: "jpeg".into(),
        data: vec![],
    })
    .unwrap();
    b[4 + 12 + 2] = b'c'; // overwrite frame_id's NUL
    assert_eq!(
        decode::<CompressedImage>(&b, DecodeLimits::DEFAULT),
        Err(DecodeError::StringNotTerminated { offset: 8 })
    );
    b[4 + 12 + 2] = 0;
    b[4 + 12] = 0xff;
    assert_eq!(
        decode::<CompressedImage>(&b, DecodeLimits::DEFAULT),
        Err(DecodeError::InvalidUtf8 { offset: 8 })
    );
}

#[test]
fn decoding_as_another_type_never_panics() {
    for msg in sample::all() {
        let bytes = msg.encode().unwrap();
        for def in AnyMessage::DEFS {
            let _ = AnyMessage::decode(def.name, &bytes, DecodeLimits::DEFAULT);
        }
    }
    assert!(matches!(
        AnyMessage::decode("std_msgs/msg/String", &[0, 1, 0, 0], DecodeLimits::DEFAULT),
        Err(DecodeError::WrongType { .. })
    ));
}

#[test]
fn schemas_name_their_dependencies_once() {
    let s = RtStatus::DEF.ros2msg_schema();
    assert!(s.starts_with("# rt-core's state"));
    assert_eq!(s.matches("MSG: std_msgs/Header\n").count(), 1);
    assert_eq!(s.matches("MSG: builtin_interfaces/Time\n").count(), 1);
    assert_eq!(s.matches("MSG: vca_msgs/JointHealth\n").count(), 1);
    assert_eq!(Image::DEF.name, "sensor_msgs/msg/Image");
    assert_eq!(
        Image::DEF
            .closure()
            .iter()
            .map(|d| d.name)
            .collect::<Vec<_>>(),
        [
            "sensor_msgs/msg/Image",
            "std_msgs/msg/Header",
            "builtin_interfaces/msg/Time"
        ]
    );
}

fn any_sample() -> impl Strategy<Value = AnyMessage> {
    let all = sample::all();
    (0..all.len()).prop_map(move |i| all[i].clone())
}

proptest! {
    #![proptest_config(ProptestConfig {
        cases: std::env::var("PROPTEST_CASES").ok().and_then(|c| c.parse().ok()).unwrap_or(512),
        ..ProptestConfig::default()
    })]

    #[test]
    fn random_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..256)) {
        for def in AnyMessage::DEFS {
            let _ = AnyMessage::decode(def.name, &bytes, DecodeLimits::DEFAULT);
        }
    }

    #[test]
    fn mutated_messages_never_panic(
        msg in any_sample(),
        flips in proptest::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 1..8),
    ) {
        let mut bytes = msg.encode().unwrap();
        for (i, v) in flips {
            let at = i.index(bytes.len());
            bytes[at] = v;
        }
        if let Ok(decoded) = AnyMessage::decode(msg.type_name(), &bytes, DecodeLimits::DEFAULT) {
            // Whatever decodes is valid and re-encodes to a message that decodes to itself.
            let again = decoded.encode().unwrap();
            prop_assert_eq!(
                AnyMessage::decode(msg.type_name(), &again, DecodeLimits::DEFAULT).unwrap(),
                decoded
            );
        }
    }

    #[test]
    fn random_chunks_round_trip(
        k in 1u32..40, d in 1u32..20, seq: u64, t_obs: u64, rate in 1.0f32..1000.0,
        seed: u32, model in "[a-z0-9@._-]{0,24}",
    ) {
        let chunk = ActionChunk {
            header: Header::new(Time::from_nanos(i64::from(seed) * 1_000_003), model.clone()),
            seq,
            t_obs,
            policy_rate_hz: rate,
            length: k,
            dim: d,
            action_space: if seed % 2 == 0 { ActionSpace::JointPositions } else { ActionSpace::EndEffectorPose },
            actions: (0..k * d).map(|i| (i ^ seed) as f32 * 1e-3 - 2.0).collect(),
            model_id: model,
            inference_time_us: seed,
            handover: seed % 3 == 0,
        };
        let bytes = encode(&chunk).unwrap();
        prop_assert_eq!(decode::<ActionChunk>(&bytes, DecodeLimits::DEFAULT).unwrap(), chunk);
    }
}
