//! The UDP CAN bus against a second, independent reading of the cannelloni format: python-can
//! (`python/vca_can`, written from the format description) joins our hub, and echoes every frame
//! we send with the identifier plus one and the data reversed. Classic, extended, remote and FD
//! frames go both ways through our encoder and decoder and theirs.
//!
//! Needs the project venv (`scripts/setup-python`, which installs python-can) or `VCA_PYTHON`;
//! fails without one unless `VCA_SKIP_PY_ORACLES=1` says to skip it on purpose.

use std::io::{BufRead, BufReader};
use std::net::SocketAddr;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Duration;

use vca_hw_drivers::can::{CanFrame, CanId, CanTransport, FdFlags, UdpEndpoint, UdpHub};

fn frames() -> Vec<CanFrame> {
    let mut v = vec![
        CanFrame::standard(0x181, &[0x37, 0x12, 0x00, 0x10, 0x00, 0x00]).unwrap(),
        CanFrame::standard(0x000, &[0x01, 0x00]).unwrap(),
        CanFrame::standard(0x080, &[]).unwrap(),
        CanFrame::new(
            CanId::extended(0x1ABC_DEF0).unwrap(),
            &[1, 2, 3, 4, 5, 6, 7, 8],
        )
        .unwrap(),
        CanFrame::new_remote(CanId::standard(0x701).unwrap(), 1).unwrap(),
        CanFrame::new_fd(
            CanId::standard(0x123).unwrap(),
            &(0u8..48).collect::<Vec<_>>(),
            FdFlags {
                brs: true,
                esi: false,
            },
        )
        .unwrap(),
    ];
    for i in 0..50u16 {
        v.push(CanFrame::standard(0x200 + i, &[i as u8, 0xAA, 0x55]).unwrap());
    }
    v
}

fn expected_echo(f: &CanFrame) -> CanFrame {
    let id = match f.id() {
        CanId::Standard(s) => CanId::standard((s.as_raw() + 1) & 0x7FF).unwrap(),
        CanId::Extended(e) => CanId::extended((e.as_raw() + 1) & 0x1FFF_FFFF).unwrap(),
    };
    let data: Vec<u8> = f.data().iter().rev().copied().collect();
    if f.is_remote() {
        CanFrame::new_remote(id, f.dlc()).unwrap()
    } else if let Some(flags) = f.fd_flags() {
        CanFrame::new_fd(id, &data, flags).unwrap()
    } else {
        CanFrame::new(id, &data).unwrap()
    }
}

#[test]
fn python_can_and_our_udp_bus_agree_on_every_frame_kind() {
    let Some(python) = vca_test_support::oracle_python("the python-can interop check") else {
        return;
    };
    let hub = UdpHub::bind("127.0.0.1:0".parse().unwrap()).unwrap();
    let hub_addr: SocketAddr = hub.local_addr();
    let sent = frames();
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../python/crosscheck/can_echo.py");
    let mut child = Command::new(&python)
        .arg(&script)
        .arg(hub_addr.to_string())
        .arg(sent.len().to_string())
        .stdout(Stdio::piped())
        .spawn()
        .expect("starting the python-can echo peer");
    let mut lines = BufReader::new(child.stdout.take().unwrap()).lines();
    assert_eq!(lines.next().unwrap().unwrap(), "ready");

    let mut ep = UdpEndpoint::connect("127.0.0.1:0".parse().unwrap(), hub_addr).unwrap();
    for (i, f) in sent.iter().enumerate() {
        ep.send(f).unwrap();
        let echo = ep
            .recv(Duration::from_secs(10))
            .unwrap()
            .unwrap_or_else(|| panic!("no echo of frame {i}"));
        assert_eq!(echo.frame, expected_echo(f), "frame {i}: {f:?}");
    }
    assert_eq!(
        lines.next().unwrap().unwrap(),
        format!("echoed {}", sent.len())
    );
    let status = child.wait().unwrap();
    assert!(status.success(), "the echo peer failed: {status}");
    assert_eq!(ep.stats().lost_packets, 0);
}
