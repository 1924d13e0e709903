//! The chunk executor fed arbitrary chunk streams (chunks and servo ticks decoded from the
//! input by `vca_fuzz::executor::decode`), through the joint limiter, with config/sim.toml's
//! limits: see `vca_fuzz::executor` for what is checked on every step.
#![no_main]

use libfuzzer_sys::fuzz_target;
use vca_fuzz::executor::{decode, run};

fuzz_target!(|data: &[u8]| {
    run(vca_fuzz::sim_config(), &decode(data));
});
