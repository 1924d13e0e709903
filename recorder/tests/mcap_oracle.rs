//! The recorded file checked by readers nobody here wrote: the Python `mcap` and
//! `mcap-ros2-support` packages (PyPI) decode every message of a recorded episode from the
//! ros2msg schemas in the file and compare each field with the values this test sent
//! (python/crosscheck/mcap_ros2_read.py).
//!
//! Needs the project venv (`scripts/setup-python`), or `VCA_PYTHON` naming a Python with `mcap`
//! and `mcap-ros2-support`; `VCA_SKIP_PY_ORACLES=1` skips it on purpose.

mod common;

use std::collections::BTreeMap;
use std::process::Command;

use common::*;
use vca_protocol::msg::Image;
use vca_protocol::{AnyMessage, Message, PROTOCOL_VERSION};
use vca_recorder::writer::{header_of, mask_image_topic, mask_images, stamp_ns};

#[test]
fn python_mcap_ros2_decodes_every_message_like_we_sent_it() {
    let Some(python) = vca_test_support::oracle_python("the mcap-ros2-support cross-check") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let (path, sent) = record_episode(dir.path(), 2);

    let mut messages = Vec::new();
    for s in &sent {
        messages.push(serde_json::json!({
            "topic": s.topic,
            "type": s.msg.type_name(),
            "log_time": s.log_time,
            "publish_time": stamp_ns(header_of(&s.msg)),
            "value": serde_json::to_value(&s.msg).unwrap(),
        }));
        if let AnyMessage::Masks(m) = &s.msg {
            for (class_id, image) in mask_images(m).unwrap() {
                messages.push(serde_json::json!({
                    "topic": mask_image_topic(&s.topic, class_id),
                    "type": Image::DEF.name,
                    "log_time": s.log_time,
                    "publish_time": stamp_ns(&image.header),
                    "value": serde_json::to_value(&image).unwrap(),
                }));
            }
        }
    }
    // The metadata the Rust reader finds (its values are checked in roundtrip.rs).
    let bytes = std::fs::read(&path).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    let mut metadata = BTreeMap::new();
    for index in &summary.metadata_indexes {
        let m = mcap::read::metadata(&bytes, index).unwrap();
        metadata.insert(m.name, m.metadata);
    }
    assert!(metadata.contains_key("vca_episode") && metadata.contains_key("vca_idle"));
    let expected = dir.path().join("expected.json");
    std::fs::write(
        &expected,
        serde_json::to_vec_pretty(&serde_json::json!({
            "protocol_version": PROTOCOL_VERSION,
            "messages": messages,
            "metadata": metadata,
        }))
        .unwrap(),
    )
    .unwrap();

    let script = vca_test_support::crosscheck_script("mcap_ros2_read.py");
    let out = Command::new(&python)
        .arg(&script)
        .arg(&path)
        .arg(&expected)
        .output()
        .unwrap_or_else(|e| panic!("cannot run {}: {e}", python.display()));
    let report = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    println!("{report}");
    assert!(
        out.status.success(),
        "the Python mcap reader disagrees:\n{report}"
    );
    assert!(
        report.contains(&format!("mcap {} messages", messages.len())),
        "{report}"
    );
}
