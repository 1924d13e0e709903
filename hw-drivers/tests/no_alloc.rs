//! Proves that the cyclic path allocates nothing once running: `send`, `recv` and `try_recv`
//! on the in-process virtual bus (with the bit-rate model, faults and a manual clock) and on the
//! UDP bus, counted by a global allocator that counts only on the measuring thread.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::Arc;
use std::time::Duration;

use vca_hw_drivers::can::{
    CanFrame, CanTransport, EndpointConfig, FaultConfig, ManualClock, UdpEndpoint, UdpHub,
    VirtualBus, VirtualBusConfig,
};

/// Counts allocations (and reallocations) made while the current thread has counting on.
struct CountingAlloc;

thread_local! {
    /// Counting switched on for this thread.
    static COUNTING: Cell<bool> = const { Cell::new(false) };
    /// Allocations this thread made while counting (per thread, so that tests running in
    /// parallel cannot blame each other).
    static ALLOCATIONS: Cell<usize> = const { Cell::new(0) };
}

fn note_allocation() {
    if COUNTING.try_with(Cell::get).unwrap_or(false) {
        let _ = ALLOCATIONS.try_with(|n| n.set(n.get() + 1));
    }
}

// SAFETY: every method forwards to `System` with the caller's arguments unchanged, so the
// `GlobalAlloc` contract is exactly `System`'s; the counting touches only const-initialised
// thread-local `Cell`s (which never allocate).
unsafe impl GlobalAlloc for CountingAlloc {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note_allocation();
        // SAFETY: forwarded unchanged; the caller upholds `alloc`'s contract.
        unsafe { System.alloc(layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        note_allocation();
        // SAFETY: as above.
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` came from `System` through this allocator with this layout.
        unsafe { System.dealloc(ptr, layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note_allocation();
        // SAFETY: as for `dealloc`; `new_size` is the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: CountingAlloc = CountingAlloc;

/// Allocations `f` makes on this thread.
fn allocations_in(f: impl FnOnce()) -> usize {
    let before = ALLOCATIONS.with(Cell::get);
    COUNTING.with(|c| c.set(true));
    f();
    COUNTING.with(|c| c.set(false));
    ALLOCATIONS.with(Cell::get) - before
}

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
