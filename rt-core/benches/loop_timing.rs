//! Servo loop timing (the loop itself, an empty cycle: no CAN, labelled so), at 250 Hz and
//! 1 kHz, with ordinary scheduling and with SCHED_FIFO 50 + mlockall where the kernel allows:
//! `cargo bench -p vca-rt-core --bench loop_timing` (VCA_LOOP_SECONDS per run, default 10; the
//! slow tier uses 60). One `name value unit` line per figure. This machine is shared and noisy:
//! these are reports, not assertions.

use std::time::Duration;

use vca_rt_core::rt::RtRequest;
use vca_rt_core::servo_loop::{Cycle, spawn};

struct Empty {
    until: u64,
}

impl Cycle for Empty {
    fn cycle(&mut self, tick: u64, _now_ns: u64) -> bool {
        tick < self.until
    }
}

fn main() {
    if !std::env::args().any(|a| a == "--bench") {
        return;
    }
    let seconds: u64 = std::env::var("VCA_LOOP_SECONDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(10);
    for hz in [250u64, 1000] {
        for (label, req) in [
            ("other", RtRequest::default()),
            (
                "fifo50",
                RtRequest {
                    lock_memory: true,
                    fifo_priority: Some(50),
                    cpu: None,
                },
            ),
        ] {
            let h = spawn(
                "loop-bench",
                req,
                Duration::from_nanos(1_000_000_000 / hz),
                Empty {
                    until: hz * seconds,
                },
            )
            .expect("spawning the loop");
            let refused: Vec<String> = h.granted().warnings().map(str::to_owned).collect();
            while !h.is_finished() {
                std::thread::sleep(Duration::from_millis(50));
            }
            let snap = h.stats().snapshot();
            let s = snap.summary();
            let name = format!("servo_loop_empty_{hz}hz_{label}");
            if !refused.is_empty() {
                println!("# {name}: {}", refused.join("; "));
            }
            println!("{name}_period_p50 {} us", s.p50_us);
            println!("{name}_period_p99 {} us", s.p99_us);
            println!("{name}_period_p999 {} us", s.p999_us);
            println!("{name}_period_max {:.1} us", snap.max_ns as f64 / 1e3);
            println!("{name}_overruns {} count", snap.overruns);
            println!("{name}_cycles {} count", snap.cycles);
        }
    }
}
