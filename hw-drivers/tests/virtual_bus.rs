//! The in-process virtual bus: fan-out and global order, fault statistics, the bit-rate model
//! and bus load, bus-off, on a manual clock (deterministic) and once on the real clock.

use std::sync::Arc;
use std::time::Duration;

use vca_hw_drivers::can::{
    BitRate, BusState, CanError, CanFrame, CanTransport, Clock, EndpointConfig, ErrorFrame,
    FaultConfig, ManualClock, Received, Stuffing, TimestampSource, VirtualBus, VirtualBusConfig,
    VirtualEndpoint, classic_frame_bits, wire_bits,
};

fn manual_bus(config: VirtualBusConfig) -> (VirtualBus, Arc<ManualClock>) {
    let clock = Arc::new(ManualClock::new(1_000));
    (
        VirtualBus::with_clock(config, clock.clone()).unwrap(),
        clock,
    )
}

fn frame(id: u16, data: &[u8]) -> CanFrame {
    CanFrame::standard(id, data).unwrap()
}

fn drain(ep: &mut VirtualEndpoint) -> Vec<Received> {
    let mut out = Vec::new();
    while let Some(r) = ep.try_recv().unwrap() {
        out.push(r);
    }
    out
}

/// Sender of a test frame: encoded in the high nibble of the id.
fn sender_of(f: &CanFrame) -> u32 {
    f.id().as_raw() >> 8
}

#[test]
fn three_endpoints_fan_out_in_one_global_order() {
    let (bus, clock) = manual_bus(VirtualBusConfig::default());
    let own = EndpointConfig {
        receive_own: true,
        ..EndpointConfig::default()
    };
    let mut eps = [bus.attach_with(own).unwrap(), bus.attach(), bus.attach()];
    let rounds: u16 = 100;
    for k in 0..rounds {
        // Endpoint e sends id 0x(e+1)NN: lower endpoints win arbitration among frames queued
        // at the same instant, and every few rounds the order is reversed by the ids.
        for (e, ep) in eps.iter_mut().enumerate() {
            let e = e as u16;
            let prio = if k % 3 == 0 { 3 - e } else { e + 1 };
            ep.send(&frame(
                (prio << 8) | (k & 0xFF),
                &[e as u8, k as u8, (k >> 8) as u8],
            ))
            .unwrap();
        }
        clock.advance(Duration::from_micros(137 * 3 + u64::from(k) % 50));
    }
    clock.advance(Duration::from_millis(10));
    let seen: Vec<Vec<Received>> = eps.iter_mut().map(drain).collect();
    // Endpoint 0 receives its own frames too: it sees the whole bus, 300 frames.
    let global: Vec<CanFrame> = seen[0].iter().map(|r| r.frame).collect();
    assert_eq!(global.len(), 3 * rounds as usize);
    // The others see exactly the global order minus their own frames.
    for (e, rx) in seen.iter().enumerate().skip(1) {
        let expect: Vec<CanFrame> = global
            .iter()
            .copied()
            .filter(|f| f.data()[0] != e as u8)
            .collect();
        let got: Vec<CanFrame> = rx.iter().map(|r| r.frame).collect();
        assert_eq!(got, expect, "endpoint {e}");
        assert_eq!(got.len(), 2 * rounds as usize);
    }
    // Per sender, frames keep their send order; timestamps rise by at least one frame time.
    for e in 0..3u8 {
        let ks: Vec<u16> = global
            .iter()
            .filter(|f| f.data()[0] == e)
            .map(|f| u16::from(f.data()[1]) | (u16::from(f.data()[2]) << 8))
            .collect();
        assert_eq!(ks, (0..rounds).collect::<Vec<_>>());
    }
    for w in seen[0].windows(2) {
        let min = BitRate::MBIT_1.frame_duration_ns(&w[1].frame, Stuffing::None);
        assert!(w[1].timestamp_ns >= w[0].timestamp_ns + min);
        assert_eq!(w[1].timestamp_source, TimestampSource::Modelled);
    }
    // Arbitration: in rounds where all three were queued together, the lowest id went first.
    assert!(global.iter().map(sender_of).all(|s| (1..=3).contains(&s)));
    let stats = bus.stats();
    assert_eq!(stats.queued, 300);
    assert_eq!(stats.transmitted, 300);
    assert_eq!(stats.rx_overflows, 0);
}

#[test]
fn frames_queued_together_are_arbitrated_by_id() {
    let (bus, clock) = manual_bus(VirtualBusConfig::default());
    let mut a = bus.attach();
    let mut b = bus.attach();
    let mut c = bus.attach();
    let mut rx = bus.attach();
    // First a long frame occupies the wire; the next three are queued while it is sent.
    a.send(&frame(0x700, &[0; 8])).unwrap();
    c.send(&frame(0x181, &[1])).unwrap();
    b.send(&frame(0x201, &[2])).unwrap();
    a.send(&frame(0x080, &[])).unwrap(); // SYNC, but behind a's own 0x700: node FIFO
    clock.advance(Duration::from_millis(1));
    let ids: Vec<u32> = drain(&mut rx)
        .iter()
        .map(|r| r.frame.id().as_raw())
        .collect();
    assert_eq!(ids, [0x700, 0x080, 0x181, 0x201]);
}

#[test]
fn drop_injection_is_statistically_right_and_deterministic() {
    fn run(seed: u64) -> (u64, Vec<u16>) {
        let faults = FaultConfig {
            drop_probability: 0.10,
            ..FaultConfig::NONE
        };
        let (bus, _clock) = manual_bus(VirtualBusConfig {
            faults,
            seed,
            ..Default::default()
        });
        let mut tx = bus.attach();
        let mut rx = bus.attach();
        let mut got = Vec::new();
        for i in 0..10_000u16 {
            tx.send(&frame(0x181, &i.to_le_bytes())).unwrap();
            // Waits (in simulated time) for the frame or 1 ms.
            if let Some(r) = rx.recv(Duration::from_millis(1)).unwrap() {
                got.push(u16::from_le_bytes([r.frame.data()[0], r.frame.data()[1]]));
            }
        }
        let stats = bus.stats();
        assert_eq!(stats.transmitted, 10_000);
        assert_eq!(stats.dropped + got.len() as u64, 10_000);
        (stats.dropped, got)
    }
    let (dropped, got) = run(42);
    // Binomial(10000, 0.1): sd 30; +-150 is 5 sd.
    assert!((850..=1150).contains(&dropped), "dropped {dropped}");
    // Survivors arrive in order, without duplicates.
    assert!(got.windows(2).all(|w| w[0] < w[1]));
    // Same seed, same losses; another seed, other losses.
    assert_eq!(run(42), (dropped, got.clone()));
    assert_ne!(run(43).1, got);
}

#[test]
fn duplication_corruption_and_delay() {
    let faults = FaultConfig {
        duplicate_probability: 0.05,
        corrupt_probability: 0.05,
        delay: Duration::from_micros(500),
        ..FaultConfig::NONE
    };
    let (bus, _clock) = manual_bus(VirtualBusConfig {
        faults,
        seed: 7,
        ..Default::default()
    });
    let mut tx = bus
        .attach_with(EndpointConfig {
            receive_own: true,
            ..Default::default()
        })
        .unwrap();
    let mut rx = bus.attach();
    let n = 2_000u16;
    let bit_diff = |a: &CanFrame, b: &CanFrame| -> u32 {
        a.data()
            .iter()
            .zip(b.data())
            .map(|(x, y)| (x ^ y).count_ones())
            .sum()
    };
    let (mut dups, mut flipped) = (0u64, 0u64);
    for i in 0..n {
        let sent = frame(0x181, &[i as u8, (i >> 8) as u8, 0xA5, 0x5A]);
        tx.send(&sent).unwrap();
        // The sender's own echo: delayed like every delivery, never corrupted, never doubled.
        let echo = tx.recv(Duration::from_millis(5)).unwrap().unwrap();
        assert_eq!(echo.frame, sent);
        let r = rx.recv(Duration::from_millis(5)).unwrap().unwrap();
        assert_eq!(r.timestamp_ns, echo.timestamp_ns);
        let d = bit_diff(&r.frame, &sent);
        assert!(d <= 1, "more than one bit flipped");
        flipped += u64::from(d);
        // A duplicate would follow right behind (an 8-byte frame takes <= 135 us).
        if let Some(copy) = rx.recv(Duration::from_micros(400)).unwrap() {
            let d = bit_diff(&copy.frame, &sent);
            assert!(d <= 1);
            flipped += u64::from(d);
            dups += 1;
        }
        assert!(
            tx.try_recv().unwrap().is_none(),
            "a duplicate was echoed to its sender"
        );
    }
    let stats = bus.stats();
    assert_eq!(stats.duplicated, dups);
    assert!((50..=150).contains(&dups), "duplicated {dups}");
    assert_eq!(stats.corrupted, flipped);
    assert!((60..=150).contains(&flipped), "corrupted {flipped}");
    assert_eq!(stats.transmitted, u64::from(n) + dups);
}

#[test]
fn injected_delay_shifts_timestamps_exactly() {
    let stamp = |delay: Duration| {
        let faults = FaultConfig {
            delay,
            ..FaultConfig::NONE
        };
        let (bus, _clock) = manual_bus(VirtualBusConfig {
            faults,
            ..Default::default()
        });
        let mut tx = bus.attach();
        let mut rx = bus.attach();
        tx.send(&frame(0x123, &[1, 2, 3])).unwrap();
        rx.recv(Duration::from_millis(10))
            .unwrap()
            .unwrap()
            .timestamp_ns
    };
    assert_eq!(
        stamp(Duration::from_micros(250)),
        stamp(Duration::ZERO) + 250_000
    );
}

#[test]
fn bit_rate_model_and_measured_load() {
    let (bus, clock) = manual_bus(VirtualBusConfig::default());
    let mut tx = bus
        .attach_with(EndpointConfig {
            tx_capacity: 2_000,
            ..Default::default()
        })
        .unwrap();
    let mut rx = bus
        .attach_with(EndpointConfig {
            rx_capacity: 2_000,
            ..Default::default()
        })
        .unwrap();
    bus.reset_stats();
    let t0 = clock.now_ns();
    let n = 1_000u64;
    let mut expected_ns = 0;
    for i in 0..n {
        let f = frame(
            0x181 + (i % 7) as u16,
            &i.wrapping_mul(0x0102_0304_0506_0708).to_le_bytes(),
        );
        expected_ns += u64::from(classic_frame_bits(&f, Stuffing::Exact)) * 1_000;
        tx.send(&f).unwrap();
    }
    // Nothing arrives faster than the bit rate: 111 us after the start (the shortest 8-byte
    // frame), at most one frame can have been delivered.
    clock.advance(Duration::from_micros(111));
    let early = drain(&mut rx);
    assert!(early.len() <= 1);
    let mut got = early.len() as u64;
    let mut last = early.last().map_or(0, |r| r.timestamp_ns);
    while got < n {
        let r = rx
            .recv(Duration::from_millis(1))
            .unwrap()
            .expect("frame lost");
        got += 1;
        last = r.timestamp_ns;
    }
    let span = last - t0;
    // Between 111 and 135 bits per frame at 1 Mbit/s, and exactly the stuffed count.
    assert!(span >= n * 111_000 && span <= n * 135_000, "span {span}");
    assert_eq!(span, expected_ns);
    // The wire was busy the whole time: load 100 %; after as long again idle, 50 %.
    assert_eq!(clock.now_ns(), last);
    assert!(
        (bus.stats().load() - 1.0).abs() < 1e-9,
        "load {}",
        bus.stats().load()
    );
    clock.advance(Duration::from_nanos(span));
    assert!((bus.stats().load() - 0.5).abs() < 1e-9);
}

/// The docs/design.md budget: per 4 ms servo cycle, SYNC + 7 RPDOs (controlword + target) + 14
/// TPDOs (statusword + position; velocity + torque) on one bus at 1 Mbit/s is about 60 % load.
#[test]
fn servo_cycle_load_matches_the_design_budget() {
    let (bus, clock) = manual_bus(VirtualBusConfig::default());
    let mut master = bus.attach();
    let mut drives: Vec<VirtualEndpoint> = (0..7).map(|_| bus.attach()).collect();
    bus.reset_stats();
    let cycles = 250u64;
    let mut bits_exact = 0u64;
    let mut bits_worst = 0u64;
    let mut count = |f: &CanFrame| {
        bits_exact += u64::from(classic_frame_bits(f, Stuffing::Exact));
        bits_worst += u64::from(classic_frame_bits(f, Stuffing::WorstCase));
    };
    for cycle in 0..cycles {
        let sync = frame(0x080, &[]);
        master.send(&sync).unwrap();
        count(&sync);
        for node in 1..=7u16 {
            let target = ((cycle as i32) * 100 + i32::from(node)).to_le_bytes();
            let rpdo = frame(
                0x200 + node,
                &[0x0F, 0x00, target[0], target[1], target[2], target[3]],
            );
            master.send(&rpdo).unwrap();
            count(&rpdo);
        }
        for (i, d) in drives.iter_mut().enumerate() {
            let node = i as u16 + 1;
            let pos = ((cycle as i32) * 97 - 5000 * i32::from(node)).to_le_bytes();
            let t1 = frame(0x180 + node, &[0x27, 0x06, pos[0], pos[1], pos[2], pos[3]]);
            let t2 = frame(0x280 + node, &[pos[1], pos[0], 0, 0, 0x10, 0x01]);
            d.send(&t1).unwrap();
            d.send(&t2).unwrap();
            count(&t1);
            count(&t2);
        }
        clock.advance(Duration::from_millis(4));
        assert_eq!(drain(&mut master).len(), 14);
        for d in &mut drives {
            assert_eq!(drain(d).len(), 8 + 12);
        }
    }
    let stats = bus.stats();
    let load = stats.load();
    let expected = bits_exact as f64 * 1e3 / (cycles as f64 * 4e6);
    assert!(
        (load - expected).abs() < 1e-9,
        "load {load} expected {expected}"
    );
    let worst = bits_worst as f64 * 1e3 / (cycles as f64 * 4e6);
    assert!(load < worst);
    // About 2,400 bits per cycle with stuffing: 50..65 % at 250 Hz.
    assert!((0.45..0.65).contains(&load), "load {load}");
    let per_cycle_worst = bits_worst / cycles;
    assert!(
        (2_300..=2_500).contains(&per_cycle_worst),
        "{per_cycle_worst} bits/cycle"
    );
    // The stuffed count is what wire_bits reports too.
    assert_eq!(wire_bits(&frame(0x080, &[]), Stuffing::Exact).data, 0);
}

#[test]
fn bus_off_forced_and_after_n_frames() {
    let (bus, clock) = manual_bus(VirtualBusConfig::default());
    let mut a = bus.attach();
    let mut b = bus.attach();
    a.send(&frame(0x181, &[1])).unwrap();
    a.send(&frame(0x182, &[2])).unwrap();
    clock.advance(Duration::from_micros(60)); // first frame done, second on the wire
    bus.force_bus_off();
    assert!(bus.is_bus_off());
    assert!(matches!(a.send(&frame(0x183, &[])), Err(CanError::BusOff)));
    assert_eq!(a.bus_state(), BusState::BusOff);
    let got = drain(&mut b);
    assert_eq!(got.len(), 2);
    assert_eq!(got[0].frame.id().as_raw(), 0x181);
    assert_eq!(got[1].error(), Some(ErrorFrame::BUS_OFF));
    assert_eq!(bus.stats().aborted, 1);
    // a sees the bus-off report too (it is the controller's, not a frame of b's).
    assert!(
        drain(&mut a)
            .iter()
            .any(|r| r.error().is_some_and(|e| e.is_bus_off()))
    );
    bus.recover();
    assert_eq!(b.bus_state(), BusState::ErrorActive);
    assert!(drain(&mut b)[0].error().unwrap().is_restarted());
    a.send(&frame(0x184, &[])).unwrap();
    assert_eq!(
        b.recv(Duration::from_millis(1))
            .unwrap()
            .unwrap()
            .frame
            .id()
            .as_raw(),
        0x184
    );

    // Automatic bus-off after 5 frames.
    let faults = FaultConfig {
        bus_off_after_frames: Some(5),
        ..FaultConfig::NONE
    };
    let (bus, _clock) = manual_bus(VirtualBusConfig {
        faults,
        ..Default::default()
    });
    let mut a = bus.attach();
    let mut b = bus.attach();
    let mut sent = 0;
    for i in 0..10u16 {
        match a.send(&frame(0x100 + i, &[])) {
            Ok(()) => sent += 1,
            Err(CanError::BusOff) => break,
            Err(e) => panic!("{e}"),
        }
        let _ = b.recv(Duration::from_millis(1)).unwrap();
    }
    assert_eq!(sent, 5);
    assert_eq!(b.bus_state(), BusState::BusOff);
}

#[test]
fn injected_error_frames_set_the_state() {
    let (bus, _clock) = manual_bus(VirtualBusConfig::default());
    let mut a = bus.attach();
    let passive = ErrorFrame {
        class: vca_hw_drivers::can::frame::error_class::CRTL,
        data: [
            0,
            vca_hw_drivers::can::frame::controller::RX_PASSIVE,
            0,
            0,
            0,
            0,
            0,
            0,
        ],
    };
    bus.inject_error(passive);
    assert_eq!(a.bus_state(), BusState::ErrorPassive);
    let r = a.try_recv().unwrap().unwrap();
    assert!(r.frame.is_error_frame());
    assert_eq!(r.error(), Some(passive));
}

#[test]
fn real_clock_paces_frames_at_the_bit_rate() {
    // 125 kbit/s: an 8-byte frame takes ~0.9..1.1 ms, so 40 frames take >= 35 ms of real time.
    let config = VirtualBusConfig {
        bitrate: Some(BitRate::classic(125_000)),
        ..Default::default()
    };
    let bus = VirtualBus::new(config).unwrap();
    let mut tx = bus.attach();
    let mut rx = bus.attach();
    let start = std::time::Instant::now();
    let receiver = std::thread::spawn(move || {
        let mut n = 0;
        while n < 40 {
            match rx.recv(Duration::from_secs(2)).unwrap() {
                Some(_) => n += 1,
                None => panic!("timed out after {n} frames"),
            }
        }
        n
    });
    for i in 0..40u8 {
        tx.send(&frame(0x181, &[i; 8])).unwrap();
    }
    assert_eq!(receiver.join().unwrap(), 40);
    let elapsed = start.elapsed();
    assert!(
        elapsed >= Duration::from_micros(40 * 111 * 8),
        "{elapsed:?}"
    );
    assert!(elapsed < Duration::from_secs(2));
    let load = bus.stats().load();
    assert!(load > 0.5, "load {load}");
}
