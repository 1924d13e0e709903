//! Proves that once constructed, the executor and the limiter allocate nothing: `on_chunk`
//! (accepted and rejected chunks), `target` and `enforce` over thousands of servo ticks with full
//! buffers, for each aggregator, counted by a global allocator that counts only on the
//! measuring thread.

// Joint-indexed parallel arrays (position, velocity, limits) read clearer by index.
#![allow(clippy::needless_range_loop)]

use vca_protocol::msg::{ActionChunk, ActionSpace};
use vca_rt_core::chunk::{
    Aggregator, ChunkAggregator, ChunkExecutor, ExecutorConfig, InboxConfig, LatestOnly, RtcBlend,
    TemporalEnsembler,
};
use vca_rt_core::safety::{JointLimits, Limiter};

#[global_allocator]
static GLOBAL: vca_test_support::CountingAlloc = vca_test_support::CountingAlloc;

use vca_test_support::allocations_in;

const K: usize = 100;
const DIM: usize = 14;
const SUB: u64 = 5;
const DT: f64 = 0.004;

#[test]
fn the_counter_counts() {
    // Without this the test below could pass by measuring nothing.
    let n = allocations_in(|| drop(std::hint::black_box(vec![1u8; 32])));
    assert_eq!(n, 1);
}

/// Runs 5,000 servo ticks (1,000 policy ticks): a chunk every policy tick for 600 ticks (the
/// ring fills with 100 overlapping chunks), a duplicate and a NaN chunk now and then, then a gap
/// long enough to starve, then chunks again. Returns the allocations counted in the loop.
fn run<A: Aggregator>(aggregator: A) -> usize {
    let cfg = ExecutorConfig::new(
        InboxConfig::new(DIM, ActionSpace::JointPositions, 50.0),
        SUB as u32,
    );
    let mut exec: ChunkExecutor<A, K, DIM, K> = ChunkExecutor::new(cfg, aggregator, &[0.0; DIM]);
    let mut lim = Limiter::new([JointLimits::new(-3.0, 3.0, 2.0, 20.0); DIM]).unwrap();
    // The chunks are built before counting (decoding them is the bus side's job) and then
    // restamped in place.
    let mut good = ActionChunk {
        policy_rate_hz: 50.0,
        length: K as u32,
        dim: DIM as u32,
        action_space: ActionSpace::JointPositions,
        actions: (0..K * DIM)
            .map(|i| ((i % 97) as f32 * 0.01).sin())
            .collect(),
        model_id: "act".into(),
        ..ActionChunk::default()
    };
    let mut bad = good.clone();
    bad.actions[17] = f32::NAN;
    let (mut pos, mut vel) = ([0.0; DIM], [0.0; DIM]);
    let mut starved = 0;
    let mut accepted = 0;
    let n = allocations_in(|| {
        let mut seq = 0;
        for p in 0..1000u64 {
            if !(600..800).contains(&p) {
                seq += 1;
                good.seq = seq;
                good.t_obs = p.saturating_sub(3);
                if exec.on_chunk(&good, p).is_ok() {
                    accepted += 1;
                }
                let _ = exec.on_chunk(&good, p);
                if p % 7 == 0 {
                    bad.seq = seq + 1;
                    bad.t_obs = good.t_obs;
                    let _ = exec.on_chunk(&bad, p);
                }
            }
            for k in 0..SUB {
                let desired: [f64; DIM] = match exec.target(p * SUB + k) {
                    Some(t) => t.try_into().unwrap(),
                    None => {
                        starved += 1;
                        exec.held().try_into().unwrap()
                    }
                };
                let next = lim.enforce(&pos, &vel, &desired, DT);
                for j in 0..DIM {
                    vel[j] = (next[j] - pos[j]) / DT;
                }
                pos = next;
            }
        }
    });
    // The loop did what it says: the ring filled, chunks were rejected, the executor starved.
    assert_eq!(exec.inbox().len(), K);
    assert!(accepted > 700, "{accepted}");
    assert!(exec.rejections().duplicate > 700);
    assert!(exec.rejections().non_finite > 100);
    assert!(starved > 0);
    n
}

#[test]
fn the_executor_and_limiter_allocate_nothing_per_tick() {
    assert_eq!(run(TemporalEnsembler::default()), 0, "temporal ensembler");
    assert_eq!(run(LatestOnly), 0, "latest only");
    assert_eq!(
        run(RtcBlend {
            delay_ticks: 5,
            horizon_ticks: 10
        }),
        0,
        "rtc"
    );
    // The config's choice, dispatched per tick.
    assert_eq!(
        run(ChunkAggregator::from(RtcBlend {
            delay_ticks: 5,
            horizon_ticks: 10
        })),
        0,
        "the config's aggregator"
    );
}
