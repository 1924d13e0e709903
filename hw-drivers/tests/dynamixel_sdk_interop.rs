//! ROBOTIS's own `dynamixel-sdk` (PyPI, pure Python over pyserial) against our simulated servo
//! chain on a pseudo-terminal, so that an implementation nobody here wrote agrees with ours:
//! its packets are decoded by our decoder and answered by our encoder. Checked: ping model
//! numbers, broadcast ping, one GroupSyncRead of every present position equal to what the
//! simulator holds, writes (unicast and GroupSyncWrite) reflected in the simulator's control
//! tables, a refused write's error byte; and the SDK's CRC and byte stuffing equal ours.
//!
//! Needs the oracle venv (`python/crosscheck/setup-dxl-venv`, which this test runs); fails
//! without it unless `VCA_SKIP_PY_ORACLES=1` says to skip it on purpose.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use serde_json::Value;
use vca_hw_drivers::dynamixel::control_table as ct;
use vca_hw_drivers::dynamixel::crc::crc16;
use vca_hw_drivers::dynamixel::packet::{Instruction, Packet};
use vca_hw_drivers::dynamixel::{PtyChain, SimChain, SimServo, StatusError, StatusErrorKind};

/// The workspace root, from this crate's own manifest directory (the test-support crate's may
/// have been compiled in another checkout sharing the target directory).
fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .to_path_buf()
}

fn crosscheck_script(name: &str) -> PathBuf {
    workspace_root().join("python/crosscheck").join(name)
}

fn dxl_python() -> Option<PathBuf> {
    vca_test_support::oracle_venv_python("setup-dxl-venv", "the dynamixel-sdk interop check")
}

fn run_sdk(python: &Path, pty: &PtyChain, baud: u32, ids: &[u8]) -> Value {
    let mut cmd = Command::new("timeout");
    cmd.arg("30")
        .arg(python)
        .arg(crosscheck_script("dynamixel_sdk_client.py"));
    cmd.arg(pty.path()).arg(baud.to_string());
    cmd.args(ids.iter().map(u8::to_string));
    let started = Instant::now();
    let out = cmd.output().expect("run the dynamixel-sdk client");
    assert!(
        out.status.success(),
        "dynamixel_sdk_client.py failed after {:?}:\n{}",
        started.elapsed(),
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("one JSON object")
}

fn int(v: &Value) -> i64 {
    v.as_i64().unwrap_or_else(|| panic!("integer, got {v}"))
}

#[test]
fn dynamixel_sdk_and_our_simulated_chain_agree() {
    let Some(python) = dxl_python() else { return };
    let ids = [1u8, 2, 3, 4, 5, 6, 7];
    let mut servos: Vec<SimServo> = ids[..6]
        .iter()
        .map(|&id| SimServo::new(id, ct::MODEL_XL330_M288))
        .collect();
    servos.push(SimServo::new(7, ct::MODEL_XM430_W350));
    let pty = PtyChain::spawn(SimChain::new(servos)).unwrap();
    let held: Vec<i32> = ids
        .iter()
        .map(|&id| 17 * i32::from(id) * i32::from(id) - 300)
        .collect();
    for (&id, &p) in ids.iter().zip(&held) {
        pty.chain().set_present_position(id, p);
    }

    for baud in [57_600u32, 1_000_000] {
        let out = run_sdk(&python, &pty, baud, &ids);
        for (i, &id) in ids.iter().enumerate() {
            let key = id.to_string();
            let model = if id == 7 {
                ct::MODEL_XM430_W350
            } else {
                ct::MODEL_XL330_M288
            };
            assert_eq!(int(&out["ping"][&key]), i64::from(model), "ping {id}");
            assert_eq!(
                int(&out["broadcast"][&key][0]),
                i64::from(model),
                "broadcast {id}"
            );
            assert_eq!(int(&out["broadcast"][&key][1]), 52, "firmware {id}");
            assert_eq!(
                int(&out["positions"][&key]),
                i64::from(held[i]),
                "sync read {id}"
            );
        }
        // The SDK's writes, as our simulator took them.
        let chain = pty.chain();
        let first = chain.servo(1).unwrap();
        assert_eq!(first.get_i32(ct::GOAL_POSITION), 3210);
        assert_eq!(
            first.get_i32(ct::PRESENT_POSITION),
            3210,
            "torque on: followed"
        );
        assert_eq!(int(&out["present_first"]), 3210);
        for &id in &ids[1..] {
            let goal = 100 * i32::from(id) + 7;
            assert_eq!(chain.servo(id).unwrap().get_i32(ct::GOAL_POSITION), goal);
            assert_eq!(int(&out["goal_readback"][id.to_string()]), i64::from(goal));
        }
        let refused = StatusError::from_byte(u8::try_from(int(&out["refused"])).unwrap());
        assert_eq!(refused.kind, StatusErrorKind::Access);
        drop(chain);

        // Their CRC and stuffing, ours.
        for (n, crc) in out["crc"].as_array().unwrap().iter().enumerate() {
            let s: Vec<u8> = (0..n)
                .map(|k| ((n * 131 + k * 29 + (k * k) % 7) % 256) as u8)
                .collect();
            assert_eq!(i64::from(crc16(&s)), int(crc), "crc of {n} bytes");
        }
        for case in out["stuffing"].as_array().unwrap() {
            let params: Vec<u8> = case["params"]
                .as_array()
                .unwrap()
                .iter()
                .map(|v| int(v) as u8)
                .collect();
            let theirs: Vec<u8> = case["wire"]
                .as_array()
                .unwrap()
                .iter()
                .map(|v| int(v) as u8)
                .collect();
            let ours = Packet::new(1, Instruction::Write, params).encode().unwrap();
            assert_eq!(ours, theirs);
        }
        // Servo 1 followed the SDK's goal: put it back where the next round expects it.
        pty.chain().set_present_position(1, held[0]);
    }
}
