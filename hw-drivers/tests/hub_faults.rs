//! The UDP hub's fault controls, switched while endpoints talk through it: noise set at run
//! time, CRC errors on the wire (dropped and counted by the hub), damaged datagrams (rejected
//! and counted by every receiving endpoint's parser), and bus-off (reported to every endpoint,
//! nothing relayed, then a restart report and traffic again).

use std::net::{SocketAddr, UdpSocket};
use std::time::{Duration, Instant};

use vca_hw_drivers::can::{
    BusState, CanError, CanFrame, CanTransport, ErrorFrame, HubCorruption, HubNoise, HubStats,
    UdpEndpoint, UdpHub,
};

fn any_port() -> SocketAddr {
    "127.0.0.1:0".parse().unwrap()
}

fn frame(id: u16, data: &[u8]) -> CanFrame {
    CanFrame::standard(id, data).unwrap()
}

/// A hub with two registered endpoints.
fn pair() -> (UdpHub, UdpEndpoint, UdpEndpoint) {
    let hub = UdpHub::bind(any_port()).unwrap();
    let a = UdpEndpoint::connect(any_port(), hub.local_addr()).unwrap();
    let b = UdpEndpoint::connect(any_port(), hub.local_addr()).unwrap();
    wait_stats(&hub, "two peers", |s| s.peers == 2);
    (hub, a, b)
}

fn wait_stats(hub: &UdpHub, what: &str, pred: impl Fn(&HubStats) -> bool) -> HubStats {
    let t = Instant::now();
    loop {
        let s = hub.stats();
        if pred(&s) {
            return s;
        }
        assert!(t.elapsed() < Duration::from_secs(5), "{what}: {s:?}");
        std::thread::sleep(Duration::from_millis(1));
    }
}

/// Everything `ep` receives within `d`.
fn drain(ep: &mut UdpEndpoint, d: Duration) -> Vec<CanFrame> {
    let until = Instant::now() + d;
    let mut out = Vec::new();
    while let Some(left) = until.checked_duration_since(Instant::now()) {
        match ep.recv(left).unwrap() {
            Some(r) => out.push(r.frame),
            None => break,
        }
    }
    out
}

/// Sends one frame from `a` and waits for it at `b` (the control change has been applied once
/// one frame made it through).
fn roundtrip(a: &mut UdpEndpoint, b: &mut UdpEndpoint, id: u16) {
    let t = Instant::now();
    loop {
        a.send(&frame(id, &[7])).unwrap();
        if drain(b, Duration::from_millis(20))
            .iter()
            .any(|f| f.id().as_raw() == u32::from(id))
        {
            return;
        }
        assert!(
            t.elapsed() < Duration::from_secs(5),
            "frame {id:#x} never arrived"
        );
    }
}

#[test]
fn noise_set_at_run_time_applies_from_the_next_packet() {
    let (hub, mut a, mut b) = pair();
    roundtrip(&mut a, &mut b, 0x181);
    hub.set_noise(HubNoise {
        drop_probability: 1.0,
        ..HubNoise::NONE
    })
    .unwrap();
    wait_until_dropping(&hub, &mut a);
    drain(&mut b, Duration::from_millis(50));
    for i in 0..50u8 {
        a.send(&frame(0x182, &[i])).unwrap();
    }
    assert!(drain(&mut b, Duration::from_millis(100)).is_empty());
    hub.set_noise(HubNoise::NONE).unwrap();
    roundtrip(&mut a, &mut b, 0x183);
    assert!(
        hub.set_noise(HubNoise {
            drop_probability: 2.0,
            ..HubNoise::NONE
        })
        .is_err()
    );
}

/// Sends until the hub reports a frame dropped by its noise (the change reached its thread).
fn wait_until_dropping(hub: &UdpHub, a: &mut UdpEndpoint) {
    let t = Instant::now();
    let before = hub.stats().noise_dropped + hub.stats().crc_errors;
    while hub.stats().noise_dropped + hub.stats().crc_errors == before {
        a.send(&frame(0x100, &[])).unwrap();
        assert!(t.elapsed() < Duration::from_secs(5), "noise never applied");
        std::thread::sleep(Duration::from_millis(2));
    }
}

#[test]
fn crc_errors_are_dropped_and_counted_by_the_hub() {
    let (hub, mut a, mut b) = pair();
    hub.set_corruption(HubCorruption {
        crc_error_probability: 1.0,
        ..HubCorruption::NONE
    })
    .unwrap();
    wait_until_dropping(&hub, &mut a);
    drain(&mut b, Duration::from_millis(50));
    let before = hub.stats().crc_errors;
    for i in 0..20u8 {
        a.send(&frame(0x181, &[i; 8])).unwrap();
    }
    // Error frames carry no CRC-checked payload here: they still pass.
    a.send(&ErrorFrame::RESTARTED.to_frame()).unwrap();
    let got = drain(&mut b, Duration::from_millis(200));
    assert_eq!(got, vec![ErrorFrame::RESTARTED.to_frame()], "{got:?}");
    let s = wait_stats(&hub, "20 CRC errors", |s| s.crc_errors >= before + 20);
    assert_eq!(s.crc_errors, before + 20);
    assert_eq!(
        b.stats().malformed_packets,
        0,
        "the bus delivers nothing damaged"
    );
}

#[test]
fn damaged_datagrams_are_rejected_and_counted_by_the_receivers() {
    let (hub, mut a, mut b) = pair();
    roundtrip(&mut a, &mut b, 0x181);
    hub.set_corruption(HubCorruption {
        damaged_datagram_probability: 1.0,
        ..HubCorruption::NONE
    })
    .unwrap();
    // Wait until the change applies: a datagram counted as damaged.
    let t = Instant::now();
    while hub.stats().damaged_datagrams == 0 {
        a.send(&frame(0x100, &[])).unwrap();
        assert!(t.elapsed() < Duration::from_secs(5));
        std::thread::sleep(Duration::from_millis(2));
    }
    drain(&mut b, Duration::from_millis(50));
    let (hub0, b0) = (hub.stats().damaged_datagrams, b.stats().malformed_packets);
    for i in 0..30u8 {
        a.send(&frame(0x182, &[i; 4])).unwrap();
    }
    assert!(drain(&mut b, Duration::from_millis(200)).is_empty());
    let s = wait_stats(&hub, "30 damaged", |s| s.damaged_datagrams >= hub0 + 30);
    assert_eq!(s.damaged_datagrams, hub0 + 30);
    assert_eq!(b.stats().malformed_packets, b0 + 30, "{:?}", b.stats());
    hub.set_corruption(HubCorruption::NONE).unwrap();
    roundtrip(&mut a, &mut b, 0x183);
}

#[test]
fn bus_off_is_reported_to_every_endpoint_and_relays_nothing_until_restarted() {
    let (hub, mut a, mut b) = pair();
    roundtrip(&mut a, &mut b, 0x181);
    hub.set_bus_off(true);
    for ep in [&mut a, &mut b] {
        let got = drain(ep, Duration::from_millis(300));
        assert_eq!(got, vec![ErrorFrame::BUS_OFF.to_frame()]);
        assert_eq!(ep.bus_state(), BusState::BusOff);
        assert!(matches!(ep.send(&frame(0x181, &[])), Err(CanError::BusOff)));
    }
    assert!(hub.stats().bus_off);
    // A sender that ignores the report (a raw socket): the hub relays nothing.
    let raw = UdpSocket::bind(any_port()).unwrap();
    let mut pkt = [0u8; 32];
    let n =
        vca_hw_drivers::can::cannelloni::encode_packet(0, &[frame(0x185, &[1])], &mut pkt).unwrap();
    raw.send_to(&pkt[..n], hub.local_addr()).unwrap();
    wait_stats(&hub, "dropped while off", |s| s.bus_off_dropped >= 1);
    assert!(drain(&mut b, Duration::from_millis(100)).is_empty());
    hub.set_bus_off(false);
    for ep in [&mut a, &mut b] {
        let got = drain(ep, Duration::from_millis(300));
        assert_eq!(got, vec![ErrorFrame::RESTARTED.to_frame()]);
        assert_eq!(ep.bus_state(), BusState::ErrorActive);
    }
    assert!(!hub.stats().bus_off);
    roundtrip(&mut a, &mut b, 0x186);
}
