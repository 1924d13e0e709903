//! Wall time of one full cyclic exchange in the lock-step simulation, for context beside
//! `vca-hw-drivers`' `cyclic` bench (codec only): two buses of 7 simulated drives (14 axes),
//! master `write_targets` + `send_sync` + `read_feedback` through the virtual bus model, and
//! the drives' SYNC handling and dynamics (the master's share is not separated here): the cost
//! of simulating one 4 ms cycle of both arms.
//!
//! Output: `name value unit` lines. Run with
//! `cargo bench -p vca-sim-mock --bench lockstep_cycle`.

#[path = "../tests/common/mod.rs"]
mod common;

use std::time::Instant;

use common::*;
use vca_hw_drivers::canopen::MasterConfig;

fn main() {
    let mut rigs = [rig(MasterConfig::default()), rig(MasterConfig::default())];
    let mut starts = [0u64; 2];
    let mut bases = [Vec::new(), Vec::new()];
    for (j, r) in rigs.iter_mut().enumerate() {
        r.start();
        starts[j] = r.now().div_ceil(PERIOD_NS) * PERIOD_NS + PERIOD_NS;
        bases[j] = r
            .master
            .axes()
            .iter()
            .map(|a| a.feedback().position)
            .collect();
    }
    let cycles = 2_500u64;
    let t = Instant::now();
    for k in 0..cycles {
        for (j, r) in rigs.iter_mut().enumerate() {
            let t0 = starts[j] + k * PERIOD_NS;
            r.master.transport_mut().idle_until(t0).expect("idle");
            let targets: [f64; 7] = std::array::from_fn(|i| target(i, k, bases[j][i], i == 6));
            r.master.write_targets(&targets).expect("targets");
            r.master.send_sync().expect("sync");
            r.master.read_feedback(t0 + DEADLINE_NS).expect("feedback");
            let _ = r.rpdos();
        }
    }
    let ns = t.elapsed().as_nanos() as f64 / cycles as f64;
    println!("lockstep_cycle_14_axes_simulated {ns:.0} ns/cycle");
    println!("lockstep_realtime_factor {:.1} x", PERIOD_NS as f64 / ns);
}
