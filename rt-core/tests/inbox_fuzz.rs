//! Property: whatever arrives (inconsistent lengths, dimensions, rates, ticks near `u64::MAX`,
//! NaN, repeated or decreasing sequence numbers), the inbox never panics, rejects with exactly
//! one counter per chunk, and keeps its invariants: at most `S` chunks, oldest first in
//! non-decreasing `t_obs`, every stored value finite and in bounds, each source's accepted `seq`
//! strictly increasing except at a restart (which needs a strictly newer `t_obs`).
//!
//! `PROPTEST_CASES` raises the number of cases (default 256 here).

use proptest::prelude::*;
use vca_protocol::msg::{ActionChunk, ActionSpace};
use vca_rt_core::chunk::{Inbox, InboxConfig};

fn cases() -> u32 {
    std::env::var("PROPTEST_CASES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(256)
}

#[derive(Debug, Clone)]
struct Arrival {
    seq: u64,
    t_obs_back: u64,
    huge_t_obs: bool,
    length: u32,
    dim: u32,
    extra_values: i8,
    rate: f32,
    space: bool,
    source: u8,
    poison: Option<(usize, f32)>,
    advance: u64,
}

fn arrival() -> impl Strategy<Value = Arrival> {
    (
        (0u64..20, 0u64..30, prop::bool::weighted(0.05), 0u32..24),
        (
            prop_oneof![8 => Just(3u32), 1 => 0u32..6],
            prop_oneof![8 => Just(0i8), 1 => -2i8..3],
        ),
        (
            prop_oneof![8 => Just(50.0f32), 1 => any::<f32>()],
            prop::bool::weighted(0.9),
            0u8..3,
        ),
        (
            prop::option::weighted(
                0.1,
                (
                    any::<usize>(),
                    prop_oneof![Just(f32::NAN), Just(f32::INFINITY), Just(5.0f32)],
                ),
            ),
            0u64..4,
        ),
    )
        .prop_map(
            |(
                (seq, t_obs_back, huge_t_obs, length),
                (dim, extra_values),
                (rate, space, source),
                (poison, advance),
            )| Arrival {
                seq,
                t_obs_back,
                huge_t_obs,
                length,
                dim,
                extra_values,
                rate,
                space,
                source,
                poison,
                advance,
            },
        )
}

proptest! {
    #![proptest_config(ProptestConfig { cases: cases(), ..ProptestConfig::default() })]

    #[test]
    fn the_inbox_never_panics_and_keeps_its_invariants(
        arrivals in prop::collection::vec(arrival(), 1..80),
        start in prop_oneof![Just(0u64), Just(u64::MAX - 50), 0u64..1000],
    ) {
        let mut cfg = InboxConfig::new(3, ActionSpace::JointPositions, 50.0);
        cfg.max_age_ticks = 20;
        cfg.lower[2] = 0.0;
        cfg.upper[2] = 1.0;
        let mut inbox: Inbox<16, 4, 6> = Inbox::new(cfg);
        let mut now = start;
        let mut last = [None::<(u64, u64)>; 3];
        for a in &arrivals {
            now = now.saturating_add(a.advance);
            let t_obs = if a.huge_t_obs { u64::MAX } else { now.saturating_sub(a.t_obs_back) };
            let n = (a.length as usize * a.dim as usize) as i64 + i64::from(a.extra_values);
            let mut actions: Vec<f32> =
                (0..n.max(0)).map(|i| 0.1 * (i % 7) as f32).collect();
            if let (Some((i, v)), false) = (a.poison, actions.is_empty()) {
                let i = i % actions.len();
                actions[i] = v;
            }
            let chunk = ActionChunk {
                seq: a.seq,
                t_obs,
                policy_rate_hz: a.rate,
                length: a.length,
                dim: a.dim,
                action_space: if a.space { ActionSpace::JointPositions } else { ActionSpace::EndEffectorPose },
                actions,
                model_id: format!("worker-{}", a.source),
                ..ActionChunk::default()
            };
            let before = inbox.rejections().total() + inbox.counters().accepted;
            let result = inbox.accept(&chunk, now);
            let after = inbox.rejections().total() + inbox.counters().accepted;
            prop_assert_eq!(after, before + 1, "exactly one counter per chunk");
            if let Ok(accepted) = result {
                let src = a.source as usize;
                if let Some((seq, t)) = last[src] {
                    prop_assert_eq!(accepted.restart, a.seq <= seq);
                    if accepted.restart {
                        prop_assert!(t_obs > t);
                    }
                } else {
                    prop_assert!(!accepted.restart);
                }
                last[src] = Some((a.seq, t_obs));
                prop_assert!(accepted.last_tick >= now);
                prop_assert!(now - t_obs <= 20);
                prop_assert_eq!(accepted.latency_ticks, now - t_obs);
            }
            prop_assert!(inbox.len() <= 6);
            let mut prev = None;
            for c in inbox.iter() {
                if let Some(p) = prev {
                    prop_assert!(c.t_obs() >= p);
                }
                prev = Some(c.t_obs());
                for t in c.t_obs()..=c.last_tick() {
                    let action = c.action_for(t).unwrap();
                    prop_assert_eq!(action.len(), 3);
                    prop_assert!(action.iter().all(|v| v.is_finite()));
                    prop_assert!((0.0..=1.0).contains(&action[2]));
                }
            }
        }
    }
}
