//! A synthetic episode (every message type of `vca_protocol::sample::all()`) recorded through
//! the `Recorder` and read back with the `mcap` crate's own reader: every message byte for byte,
//! schemas, channel metadata, mask images and the episode and idle metadata.

mod common;

use std::collections::BTreeMap;

use common::*;
use vca_protocol::msg::{Image, Masks};
use vca_protocol::version::{MCAP_METADATA_KEY, PROTOCOL_VERSION};
use vca_protocol::{AnyMessage, DecodeLimits, Message, rle};
use vca_recorder::writer::{def_of, header_of, mask_image_topic, stamp_ns};

#[test]
fn every_message_schema_and_metadata_comes_back() {
    let dir = tempfile::tempdir().unwrap();
    let (path, sent) = record_episode(dir.path(), 3);
    assert_eq!(path.extension().unwrap(), "mcap");
    assert!(
        path.file_name()
            .unwrap()
            .to_str()
            .unwrap()
            .starts_with("testbot_2025")
    );
    assert!(
        path.to_str().unwrap().ends_with("_pick_cube.mcap"),
        "{path:?}"
    );
    let bytes = std::fs::read(&path).unwrap();

    // Messages: the recorded ones in order, each mask followed by its class images.
    let got: Vec<mcap::Message<'_>> = mcap::MessageStream::new(&bytes)
        .unwrap()
        .collect::<Result<_, _>>()
        .unwrap();
    let mut i = 0;
    for s in &sent {
        let m = &got[i];
        i += 1;
        assert_eq!(m.channel.topic, s.topic);
        let schema = m.channel.schema.as_ref().unwrap();
        assert_eq!(schema.name, s.msg.type_name());
        assert_eq!(schema.encoding, "ros2msg");
        assert_eq!(
            schema.data.as_ref(),
            def_of(s.msg.type_name())
                .unwrap()
                .ros2msg_schema()
                .as_bytes()
        );
        assert_eq!(m.channel.message_encoding, "cdr");
        assert_eq!(
            m.channel.metadata.get(MCAP_METADATA_KEY),
            Some(&PROTOCOL_VERSION.to_string())
        );
        assert_eq!(m.data.as_ref(), s.msg.encode().unwrap().as_slice());
        let back = AnyMessage::decode(s.msg.type_name(), &m.data, DecodeLimits::DEFAULT).unwrap();
        assert_eq!(back, s.msg);
        assert_eq!(m.log_time, s.log_time);
        assert_eq!(m.publish_time, stamp_ns(header_of(&s.msg)));
        if let AnyMessage::Masks(masks) = &s.msg {
            i = check_mask_images(&got, i, &s.topic, masks, s.log_time);
        }
    }
    assert_eq!(i, got.len(), "more messages than were sent");

    // Metadata: the episode record and the idle segment.
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    let mut meta = BTreeMap::new();
    for index in &summary.metadata_indexes {
        let m = mcap::read::metadata(&bytes, index).unwrap();
        meta.insert(m.name, m.metadata);
    }
    let ep = &meta["vca_episode"];
    assert_eq!(ep["task_name"], "pick cube");
    assert_eq!(ep["operator_note"], "first try");
    assert_eq!(ep["robot"], ROBOT);
    assert_eq!(ep["config_sha256"], "00ff");
    assert_eq!(ep["outcome"], "failure");
    assert_eq!(ep["failure_category"], "handover");
    assert_eq!(ep["start_ns"], sent[0].log_time.to_string());
    assert_eq!(ep["end_ns"], sent.last().unwrap().log_time.to_string());
    assert_eq!(ep["messages"], got.len().to_string());
    let prompt = sent
        .iter()
        .find(|s| matches!(s.msg, AnyMessage::Prompt(_)))
        .unwrap();
    assert_eq!(ep["first_prompt_ns"], prompt.log_time.to_string());
    let idle = &meta["vca_idle"];
    assert_eq!(idle["start_ns"], sent[0].log_time.to_string());
    assert_eq!(idle["end_ns"], prompt.log_time.to_string());
    assert_eq!(idle["ended_by"], "prompt");

    // Chunked and compressed.
    assert!(!summary.chunk_indexes.is_empty());
    assert!(
        summary
            .chunk_indexes
            .iter()
            .all(|c| c.compression == "zstd")
    );
}

/// Checks the mono8 images following a masks message at `got[i..]`; returns the next index.
fn check_mask_images(
    got: &[mcap::Message<'_>],
    mut i: usize,
    key: &str,
    masks: &Masks,
    log_time: u64,
) -> usize {
    let present: Vec<_> = masks.classes.iter().filter(|c| c.present).collect();
    assert!(!present.is_empty(), "the sample masks have a present class");
    for class in present {
        let m = &got[i];
        i += 1;
        assert_eq!(m.channel.topic, mask_image_topic(key, class.class_id));
        assert_eq!(m.channel.schema.as_ref().unwrap().name, Image::DEF.name);
        assert_eq!(m.log_time, log_time);
        let img: Image = vca_protocol::decode(&m.data, DecodeLimits::DEFAULT).unwrap();
        assert_eq!(img.encoding, "mono8");
        assert_eq!(
            (img.width, img.height, img.step),
            (masks.width, masks.height, masks.width)
        );
        let want: Vec<u8> = rle::decode(&class.rle, img.data.len())
            .unwrap()
            .into_iter()
            .map(|p| if p != 0 { 255 } else { 0 })
            .collect();
        assert_eq!(img.data, want);
        assert!(img.data.contains(&255) && img.data.contains(&0));
    }
    i
}
