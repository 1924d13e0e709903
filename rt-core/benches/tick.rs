//! Compute per servo tick with full buffers, one `name value unit` line each:
//! `cargo bench -p vca-rt-core --bench tick`.
//!
//! Set-up: chunk length 100, 14-D, a ring of 100 slots filled with overlapping chunks observed
//! one policy tick apart (ACT's one-chunk-per-tick worst case: up to 100 chunks cover a tick),
//! 5 servo ticks per policy tick, the limiter on 14 joints.
//!
//! - `tick_worst_<aggregator>`: the most expensive servo tick, the first of a policy tick, which
//!   aggregates ticks `p` and `p + 1` over 99 and 100 covering chunks, interpolates and enforces
//!   the limits: median over 25 batches of the time per tick.
//! - `tick_substep_<aggregator>`: the other four servo ticks (interpolation from the cache +
//!   limiter).
//! - `on_chunk_100x14`: checking and storing one chunk into the full ring.
//! - `limiter_enforce_14`: the limiter alone.
//! - `stream_<aggregator>_{mean,p99,max}`: a chunk every policy tick over 20,000 servo ticks,
//!   each tick timed alone (includes `on_chunk` on the ticks it arrives; the clock's own cost,
//!   tens of ns, included; max is noisy on a shared machine).
//!
//! Instructions per worst-case tick (deterministic, unlike ns): `VCA_TICK_WORST_ONLY=N` runs only
//! the set-up and `N` worst-case ticks of the temporal ensembler, so that two runs under
//! callgrind give `(Ir(N) - Ir(0)) / N`:
//! `VCA_TICK_WORST_ONLY=2000 valgrind --tool=callgrind target/release/deps/tick-* --bench`.

// Joint-indexed parallel arrays (position, velocity, limits) read clearer by index.
#![allow(clippy::needless_range_loop)]

use std::hint::black_box;
use std::time::Instant;

use vca_protocol::msg::{ActionChunk, ActionSpace};
use vca_rt_core::chunk::{
    Aggregator, ChunkExecutor, ExecutorConfig, InboxConfig, LatestOnly, RtcBlend, TemporalEnsembler,
};
use vca_rt_core::safety::{JointLimits, Limiter};

const K: usize = 100;
const DIM: usize = 14;
const SUB: u64 = 5;
const DT: f64 = 0.004;

type Exec<A> = ChunkExecutor<A, K, DIM, K>;

use vca_test_support::median_time_per_call as time_per_call;

fn chunk_template() -> ActionChunk {
    ActionChunk {
        policy_rate_hz: 50.0,
        length: K as u32,
        dim: DIM as u32,
        action_space: ActionSpace::JointPositions,
        actions: (0..K * DIM)
            .map(|i| ((i % 97) as f32 * 0.01).sin() * 0.5)
            .collect(),
        model_id: "act".into(),
        ..ActionChunk::default()
    }
}

fn limiter() -> Limiter<DIM> {
    Limiter::new([JointLimits::new(-3.0, 3.0, 2.0, 20.0); DIM]).unwrap()
}

/// An executor whose ring holds chunks observed at ticks 0..=99, each 100 long.
fn full<A: Aggregator>(a: A) -> Exec<A> {
    let cfg = ExecutorConfig::new(
        InboxConfig::new(DIM, ActionSpace::JointPositions, 50.0),
        SUB as u32,
    );
    let mut exec = Exec::new(cfg, a, &[0.0; DIM]);
    let mut c = chunk_template();
    for p in 0..K as u64 {
        c.seq = p;
        c.t_obs = p;
        exec.on_chunk(&c, p).unwrap();
    }
    exec
}

/// One worst-case servo tick on `exec` (full ring): the first servo tick of policy tick 98 or
/// 99 (alternating, so the cache always misses), interpolation and the limiter.
fn worst_tick<A: Aggregator>(
    exec: &mut Exec<A>,
    lim: &mut Limiter<DIM>,
    flip: &mut bool,
    pos: &mut [f64; DIM],
    vel: &mut [f64; DIM],
) {
    *flip = !*flip;
    let s = if *flip { 99 * SUB } else { 98 * SUB };
    let desired: [f64; DIM] = exec.target(black_box(s)).unwrap().try_into().unwrap();
    let next = lim.enforce(pos, vel, &desired, DT);
    for j in 0..DIM {
        vel[j] = (next[j] - pos[j]) / DT;
    }
    *pos = next;
}

fn bench<A: Aggregator>(name: &str, a: A) {
    let mut exec = full(a);
    assert_eq!(exec.inbox().len(), K);
    assert_eq!(exec.inbox().iter().filter(|c| c.covers(99)).count(), K);
    let mut lim = limiter();
    let (mut pos, mut vel) = ([0.0; DIM], [0.0; DIM]);
    // Alternate between the first servo ticks of policy ticks 98 and 99, so every call misses
    // the cache and aggregates twice.
    let mut flip = false;
    let worst = time_per_call(|| worst_tick(&mut exec, &mut lim, &mut flip, &mut pos, &mut vel));
    let mut k = 0;
    let substep = time_per_call(|| {
        k = k % (SUB - 1) + 1;
        let desired: [f64; DIM] = exec
            .target(black_box(99 * SUB + k))
            .unwrap()
            .try_into()
            .unwrap();
        let next = lim.enforce(&pos, &vel, &desired, DT);
        for j in 0..DIM {
            vel[j] = (next[j] - pos[j]) / DT;
        }
        pos = next;
    });
    println!("tick_worst_{name} {:.0} ns/tick", worst * 1e9);
    println!("tick_substep_{name} {:.0} ns/tick", substep * 1e9);
}

fn stream<A: Aggregator>(name: &str, a: A) {
    let mut exec = full(a);
    let mut lim = limiter();
    let mut c = chunk_template();
    let (mut pos, mut vel) = ([0.0; DIM], [0.0; DIM]);
    let mut times = Vec::with_capacity(20_000);
    for p in K as u64..K as u64 + 4_000 {
        for k in 0..SUB {
            let t = Instant::now();
            if k == 0 {
                c.seq = p;
                c.t_obs = p;
                exec.on_chunk(black_box(&c), p).unwrap();
            }
            let desired: [f64; DIM] = exec.target(p * SUB + k).unwrap().try_into().unwrap();
            let next = lim.enforce(&pos, &vel, &desired, DT);
            for j in 0..DIM {
                vel[j] = (next[j] - pos[j]) / DT;
            }
            pos = next;
            times.push(t.elapsed().as_secs_f64());
        }
    }
    let mean = times.iter().sum::<f64>() / times.len() as f64;
    times.sort_by(f64::total_cmp);
    let p99 = times[times.len() * 99 / 100];
    let max = times[times.len() - 1];
    println!("stream_{name}_mean {:.0} ns/tick", mean * 1e9);
    println!("stream_{name}_p99 {:.0} ns/tick", p99 * 1e9);
    println!("stream_{name}_max {:.0} ns/tick", max * 1e9);
}

fn main() {
    // `cargo test --benches` runs bench targets with `--bench` absent: keep that quick.
    if !std::env::args().any(|a| a == "--bench") {
        return;
    }
    if let Some(n) = std::env::var("VCA_TICK_WORST_ONLY")
        .ok()
        .and_then(|s| s.parse::<u64>().ok())
    {
        let mut exec = full(TemporalEnsembler::default());
        let mut lim = limiter();
        let (mut pos, mut vel, mut flip) = ([0.0; DIM], [0.0; DIM], false);
        for _ in 0..n {
            worst_tick(&mut exec, &mut lim, &mut flip, &mut pos, &mut vel);
        }
        black_box(pos);
        return;
    }
    let rtc = RtcBlend {
        delay_ticks: 5,
        horizon_ticks: 10,
    };
    bench("temporal", TemporalEnsembler::default());
    bench("latest", LatestOnly);
    bench("rtc", rtc);

    let mut exec = full(TemporalEnsembler::default());
    let mut c = chunk_template();
    let mut p = K as u64;
    let on_chunk = time_per_call(|| {
        c.seq = p;
        c.t_obs = p;
        exec.on_chunk(black_box(&c), p).unwrap();
        p += 1;
    });
    println!("on_chunk_100x14 {:.0} ns/chunk", on_chunk * 1e9);

    let mut lim = limiter();
    let (mut pos, mut vel) = ([0.0; DIM], [0.0; DIM]);
    let mut i = 0u64;
    let enforce = time_per_call(|| {
        i += 1;
        let d = [((i % 500) as f64 * 0.01).sin(); DIM];
        let next = lim.enforce(&pos, &vel, black_box(&d), DT);
        for j in 0..DIM {
            vel[j] = (next[j] - pos[j]) / DT;
        }
        pos = next;
    });
    println!("limiter_enforce_14 {:.0} ns/call", enforce * 1e9);

    stream("temporal", TemporalEnsembler::default());
    stream("latest", LatestOnly);
    stream("rtc", rtc);
}
