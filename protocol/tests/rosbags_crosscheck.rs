//! The wire format checked by an implementation nobody here wrote: the `rosbags` Python package
//! (PyPI) reads our bytes from the schema text we export, re-encodes them byte for byte, and
//! encodes the same values itself for us to decode (python/crosscheck/cdr_rosbags.py).
//!
//! Needs the project venv (`scripts/setup-python`), or `VCA_PYTHON` naming a Python with
//! `rosbags` and `numpy`. Without one the test fails, unless `VCA_SKIP_PY_ORACLES=1` says to skip
//! the Python oracles on purpose (e.g. on an arm controller without Python).

use std::path::{Path, PathBuf};
use std::process::Command;

use vca_protocol::msg::*;
use vca_protocol::{AnyMessage, DecodeLimits, sample};

fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .to_path_buf()
}

/// Samples of every type plus edge cases for alignment: empty strings, empty sequences, a box.
fn messages() -> Vec<AnyMessage> {
    let mut all = sample::all();
    all.push(
        JointState {
            header: Header::new(
                Time {
                    sec: -5,
                    nanosec: 1,
                },
                "",
            ),
            ..JointState::default()
        }
        .into(),
    );
    all.push(
        Masks {
            header: Header::new(Time::default(), "abc"),
            height: 480,
            width: 640,
            tracker_latency_us: 0,
            classes: vec![],
        }
        .into(),
    );
    all.push(
        Prompt {
            header: Header::new(Time { sec: 3, nanosec: 4 }, "head"),
            seq: u64::MAX,
            class_id: 15,
            kind: PromptKind::Reset,
            points: vec![],
            box_xyxy: [0.0; 4],
        }
        .into(),
    );
    all.push(sample::action_chunk(100, 14).into());
    all
}

#[test]
fn rosbags_reads_and_writes_every_message_type_like_we_do() {
    let Some(python) = vca_test_support::oracle_python("the rosbags cross-check") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let msgs = messages();
    let mut manifest = Vec::new();
    for (i, msg) in msgs.iter().enumerate() {
        let file = format!("{i:02}_{}.cdr", msg.type_name().replace('/', "_"));
        std::fs::write(dir.path().join(&file), msg.encode().unwrap()).unwrap();
        let schema = AnyMessage::DEFS
            .iter()
            .find(|d| d.name == msg.type_name())
            .unwrap()
            .ros2msg_schema();
        manifest.push(serde_json::json!({
            "type": msg.type_name(),
            "schema": schema,
            "cdr": file,
            "value": serde_json::to_value(msg).unwrap(),
        }));
    }
    std::fs::write(
        dir.path().join("manifest.json"),
        serde_json::to_vec_pretty(&manifest).unwrap(),
    )
    .unwrap();

    let script = workspace_root().join("python/crosscheck/cdr_rosbags.py");
    let out = Command::new(&python)
        .arg(&script)
        .arg(dir.path())
        .output()
        .unwrap_or_else(|e| panic!("cannot run {}: {e}", python.display()));
    let report = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    println!("{report}");
    assert!(out.status.success(), "rosbags disagrees:\n{report}");

    // The other way: what rosbags encoded from the values, we decode to the same message.
    for (i, msg) in msgs.iter().enumerate() {
        let file = format!(
            "{i:02}_{}.cdr.rosbags.cdr",
            msg.type_name().replace('/', "_")
        );
        let theirs = std::fs::read(dir.path().join(&file)).unwrap();
        let decoded = AnyMessage::decode(msg.type_name(), &theirs, DecodeLimits::DEFAULT)
            .unwrap_or_else(|e| panic!("{}: rosbags' bytes do not decode: {e}", msg.type_name()));
        assert_eq!(&decoded, msg, "{}", msg.type_name());
        assert_eq!(theirs, msg.encode().unwrap(), "{}", msg.type_name());
    }
}
