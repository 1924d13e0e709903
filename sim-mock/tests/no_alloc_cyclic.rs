//! Proves that the master's cyclic path (`write_targets` + `send_sync` + `read_feedback`, with
//! its frame dispatch, accounting and heartbeat checks) allocates nothing once started: a global
//! allocator counts allocations on the measuring thread. The simulated drives run in the same
//! thread (lock-step) and are counted too, so the figure covers the whole exchange.

mod common;

use common::*;
use vca_hw_drivers::can::FaultConfig;
use vca_hw_drivers::canopen::MasterConfig;

#[global_allocator]
static GLOBAL: vca_test_support::CountingAlloc = vca_test_support::CountingAlloc;

use vca_test_support::allocations_in;

#[test]
fn the_counter_counts() {
    let n = allocations_in(|| drop(std::hint::black_box(vec![1u8; 32])));
    assert_eq!(n, 1);
}

#[test]
fn cyclic_exchange_allocates_nothing() {
    let mut r = rig(MasterConfig::default());
    r.start();
    // Frame loss too, so that the loss paths (missing TPDOs, late frames) run as well.
    r.set_faults(FaultConfig {
        drop_probability: 0.02,
        ..FaultConfig::NONE
    });
    let start = r.now().div_ceil(PERIOD_NS) * PERIOD_NS + PERIOD_NS;
    let bases: Vec<f64> = r
        .master
        .axes()
        .iter()
        .map(|a| a.feedback().position)
        .collect();
    let mut targets = [0.0f64; 7];
    let mut run = |r: &mut Rig, k0: u64, n: u64| {
        for k in k0..k0 + n {
            let t0 = start + k * PERIOD_NS;
            r.master.transport_mut().idle_until(t0).unwrap();
            for (i, t) in targets.iter_mut().enumerate() {
                *t = target(i, k, bases[i], i == 6);
            }
            r.master.write_targets(&targets).unwrap();
            r.master.send_sync().unwrap();
            let report = r.master.read_feedback(t0 + DEADLINE_NS).unwrap();
            std::hint::black_box(report);
        }
    };
    run(&mut r, 0, 50); // warm-up
    let n = allocations_in(|| run(&mut r, 50, 500));
    assert_eq!(n, 0, "allocations in 500 cycles (2 s) of cyclic exchange");
    assert!(r.master.stats().lost > 0, "the loss paths ran");
}
