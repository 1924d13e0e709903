//! Proves that the cyclic path allocates nothing once running: `send`, `recv` and `try_recv`
//! on the in-process virtual bus (with the bit-rate model, faults and a manual clock) and on the
//! UDP bus, counted by a global allocator that counts only on the measuring thread.

use std::sync::Arc;
use std::time::Duration;

use vca_hw_drivers::can::{
    CanFrame, CanTransport, EndpointConfig, FaultConfig, ManualClock, UdpEndpoint, UdpHub,
    VirtualBus, VirtualBusConfig,
};

#[global_allocator]
static GLOBAL: vca_test_support::CountingAlloc = vca_test_support::CountingAlloc;

use vca_test_support::allocations_in;

fn frame(id: u16, i: u32) -> CanFrame {
    let b = i.to_le_bytes();
    CanFrame::standard(id, &[b[0], b[1], b[2], b[3], 0x0F, 0x00]).unwrap()
}

#[test]
fn the_counter_counts() {
    // Without this the test below could pass by measuring nothing.
    let n = allocations_in(|| drop(std::hint::black_box(vec![1u8; 32])));
    assert!(n >= 1);
}

#[test]
fn virtual_bus_cyclic_path_does_not_allocate() {
    let clock = Arc::new(ManualClock::new(0));
    let faults = FaultConfig {
        drop_probability: 0.01,
        duplicate_probability: 0.01,
        corrupt_probability: 0.01,
        delay: Duration::from_micros(20),
        bus_off_after_frames: None,
    };
    let config = VirtualBusConfig {
        faults,
        seed: 1,
        ..Default::default()
    };
    let bus = VirtualBus::with_clock(config, clock.clone()).unwrap();
    let own = EndpointConfig {
        receive_own: true,
        ..EndpointConfig::default()
    };
    let mut master = bus.attach_with(own).unwrap();
    let mut drive = bus.attach();
    let mut cycle = |i: u32| {
        master.send(&frame(0x080, i)).unwrap();
        master.send(&frame(0x201, i)).unwrap();
        drive.send(&frame(0x181, i)).unwrap();
        // Blocking receive (advances simulated time), then drain without blocking.
        let _ = drive.recv(Duration::from_millis(1)).unwrap();
        while drive.try_recv().unwrap().is_some() {}
        let _ = master.recv(Duration::from_millis(1)).unwrap();
        while master.try_recv().unwrap().is_some() {}
        let _ = master.bus_state();
        clock.advance(Duration::from_millis(4));
    };
    for i in 0..100 {
        cycle(i);
    }
    let n = allocations_in(|| {
        for i in 100..10_100 {
            cycle(i);
        }
    });
    assert_eq!(n, 0, "{n} allocations in 10,000 cycles");
    assert!(bus.stats().transmitted >= 30_000);
}

#[test]
fn udp_bus_cyclic_path_does_not_allocate() {
    let hub = UdpHub::bind("127.0.0.1:0".parse().unwrap()).unwrap();
    let any = "127.0.0.1:0".parse().unwrap();
    let mut a = UdpEndpoint::connect(any, hub.local_addr()).unwrap();
    let mut b = UdpEndpoint::connect(any, hub.local_addr()).unwrap();
    while hub.stats().peers < 2 {
        std::thread::sleep(Duration::from_millis(1));
    }
    let mut cycle = |i: u32| {
        a.send(&frame(0x181, i)).unwrap();
        let got = b
            .recv(Duration::from_secs(2))
            .unwrap()
            .expect("lost on loopback");
        b.send(&got.frame).unwrap();
        assert!(a.recv(Duration::from_secs(2)).unwrap().is_some());
        assert!(a.try_recv().unwrap().is_none());
    };
    for i in 0..50 {
        cycle(i);
    }
    let n = allocations_in(|| {
        for i in 50..2_050 {
            cycle(i);
        }
    });
    assert_eq!(n, 0, "{n} allocations in 2,000 UDP round trips");
}
