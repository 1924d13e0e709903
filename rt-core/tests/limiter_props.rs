//! Property: for arbitrary chunk streams (values beyond the limits, arrival times, latencies,
//! gaps, non-finite desired values slipped past the executor) and arbitrary start states, every
//! command the limiter emits respects the velocity and acceleration limits, and the position
//! limits: a joint that starts inside never leaves its range; one that starts outside only moves
//! back toward it, and once back stays inside.
//!
//! `PROPTEST_CASES` raises the number of cases (default 256 here, to keep the suite fast).

// Joint-indexed parallel arrays (position, velocity, limits) read clearer by index.
#![allow(clippy::needless_range_loop)]

mod common;

use common::chunk;
use proptest::prelude::*;
use vca_protocol::msg::ActionSpace;
use vca_rt_core::chunk::{
    Aggregator, ChunkExecutor, ExecutorConfig, InboxConfig, LatestOnly, RtcBlend, TemporalEnsembler,
};
use vca_rt_core::safety::{JointLimits, Limiter};

const N: usize = 4;
const K: usize = 40;
const SUB: u32 = 5;
const DT: f64 = 0.004;

/// One policy tick of the fuzzed stream.
#[derive(Debug, Clone)]
enum Event {
    /// Nothing arrives.
    Nothing,
    /// A chunk observed `latency` ticks ago, `len` long, values `base + slope * i` per joint
    /// (plus a per-joint offset), possibly far outside the limits.
    Chunk {
        latency: u64,
        len: u32,
        base: f64,
        slope: f64,
    },
    /// The desired values of this tick are replaced by garbage (NaN, inf, far values).
    Garbage(u8),
}

fn event() -> impl Strategy<Value = Event> {
    prop_oneof![
        4 => Just(Event::Nothing),
        3 => (0u64..12, 1u32..K as u32, -6.0f64..6.0, -0.5f64..0.5)
            .prop_map(|(latency, len, base, slope)| Event::Chunk { latency, len, base, slope }),
        1 => any::<u8>().prop_map(Event::Garbage),
    ]
}

/// Limits of a joint (gripper for the last one) and its start state.
#[derive(Debug, Clone)]
struct Joint {
    limits: JointLimits,
    pos: f64,
    vel: f64,
}

fn joint(gripper: bool) -> impl Strategy<Value = Joint> {
    (
        -3.0f64..0.0,
        0.05f64..4.0,
        0.1f64..5.0,
        0.5f64..50.0,
        0u8..4,
        0.0f64..1.0,
        0.0f64..1.0,
        any::<bool>(),
    )
        .prop_map(move |(min, span, vmax, amax, kind, u, w, up)| {
            let limits = if gripper {
                JointLimits::gripper(vmax, amax)
            } else {
                JointLimits::new(min, min + span, vmax, amax)
            };
            let (lo, hi) = (limits.min, limits.max);
            // Inside (kinds 0..=1) or outside (2: above, 3: below); the velocity is one the
            // joint can still stop from before the limit it moves toward.
            let pos = match kind {
                0 | 1 => lo + u * (hi - lo),
                2 => hi + 0.01 + u,
                _ => lo - 0.01 - u,
            };
            let room = |dist: f64| (2.0 * amax * dist.max(0.0)).sqrt().min(vmax);
            let vel = match kind {
                0 | 1 if up => w * room(hi - pos),
                0 | 1 => -w * room(pos - lo),
                2 => -w * room(pos - lo),
                _ => w * room(hi - pos),
            };
            Joint { limits, pos, vel }
        })
}

fn cases() -> u32 {
    std::env::var("PROPTEST_CASES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(256)
}

/// Runs the stream through an executor with aggregator `a` and the limiter, checking every
/// emitted command.
fn check<A: Aggregator>(a: A, joints: &[Joint], events: &[Event]) -> Result<(), TestCaseError> {
    let limits: [JointLimits; N] = std::array::from_fn(|j| joints[j].limits);
    let mut lim = Limiter::new(limits).unwrap();
    let mut pos: [f64; N] = std::array::from_fn(|j| joints[j].pos);
    let mut vel: [f64; N] = std::array::from_fn(|j| joints[j].vel);
    let mut inside: [bool; N] = std::array::from_fn(|j| {
        let l = limits[j];
        pos[j] >= l.min && pos[j] <= l.max
    });
    let mut cfg = ExecutorConfig::new(InboxConfig::new(N, ActionSpace::JointPositions, 50.0), SUB);
    cfg.inbox.max_age_ticks = 10;
    let mut exec: ChunkExecutor<A, K, N, K> = ChunkExecutor::new(cfg, a, &pos);
    let mut seq = 0;
    let mut last_t_obs = 0;
    for (p, ev) in events.iter().enumerate() {
        let p = p as u64;
        let mut garbage = None;
        match *ev {
            Event::Nothing => {}
            Event::Chunk {
                latency,
                len,
                base,
                slope,
            } => {
                let t_obs = p.saturating_sub(latency).max(last_t_obs);
                let c = chunk(seq, t_obs, len, N as u32, |t, j| {
                    (base + slope * (t - t_obs) as f64 + 0.7 * j as f64) as f32
                });
                seq += 1;
                if exec.on_chunk(&c, p).is_ok() {
                    last_t_obs = t_obs;
                }
            }
            Event::Garbage(g) => garbage = Some(g),
        }
        for k in 0..u64::from(SUB) {
            let s = p * u64::from(SUB) + k;
            let mut desired: [f64; N] = match exec.target(s) {
                Some(t) => t.try_into().unwrap(),
                None => exec.held().try_into().unwrap(),
            };
            if let Some(g) = garbage {
                let j = g as usize % N;
                desired[j] = match g / 4 % 4 {
                    0 => f64::NAN,
                    1 => f64::INFINITY,
                    2 => f64::NEG_INFINITY,
                    _ => 1e6,
                };
            }
            let next = lim.enforce(&pos, &vel, &desired, DT);
            for j in 0..N {
                let l = limits[j];
                prop_assert!(next[j].is_finite());
                let v = (next[j] - pos[j]) / DT;
                let tol_v = 1e-6 * (1.0 + l.max_velocity);
                prop_assert!(
                    v.abs() <= l.max_velocity + tol_v,
                    "tick {} joint {}: |v| {} > {}",
                    s,
                    j,
                    v,
                    l.max_velocity
                );
                let acc = (v - vel[j]) / DT;
                prop_assert!(
                    acc.abs() <= l.max_acceleration * (1.0 + 1e-6) + 1e-6,
                    "tick {} joint {}: |a| {} > {}",
                    s,
                    j,
                    acc,
                    l.max_acceleration
                );
                // Exact: inside stays inside, outside never moves further out.
                let tol_x = 0.0;
                if inside[j] {
                    prop_assert!(
                        next[j] >= l.min - tol_x && next[j] <= l.max + tol_x,
                        "tick {} joint {}: {} left [{}, {}]",
                        s,
                        j,
                        next[j],
                        l.min,
                        l.max
                    );
                } else if pos[j] > l.max {
                    prop_assert!(
                        next[j] <= pos[j] + tol_x,
                        "tick {} joint {} moved out",
                        s,
                        j
                    );
                } else {
                    prop_assert!(
                        next[j] >= pos[j] - tol_x,
                        "tick {} joint {} moved out",
                        s,
                        j
                    );
                }
                if next[j] >= l.min - tol_x && next[j] <= l.max + tol_x {
                    inside[j] = true;
                }
                vel[j] = v;
            }
            pos = next;
        }
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: cases(), ..ProptestConfig::default() })]

    #[test]
    fn limits_hold_for_any_stream_and_start(
        joints in (joint(false), joint(false), joint(false), joint(true))
            .prop_map(|(a, b, c, d)| vec![a, b, c, d]),
        events in prop::collection::vec(event(), 20..160),
        aggregator in 0u8..3,
    ) {
        match aggregator {
            0 => check(TemporalEnsembler::default(), &joints, &events)?,
            1 => check(LatestOnly, &joints, &events)?,
            _ => check(RtcBlend { delay_ticks: 3, horizon_ticks: 5 }, &joints, &events)?,
        }
    }
}
