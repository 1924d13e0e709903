//! The chunk executor through inference gaps, starvation, late chunks, rejections,
//! interpolation and blend-in, with the limiter in the loop where motion matters.

// Joint-indexed parallel arrays (position, velocity, limits) read clearer by index.
#![allow(clippy::needless_range_loop)]

mod common;

use common::{chunk, reference_ensemble};
use vca_protocol::msg::{ActionChunk, ActionSpace};
use vca_rt_core::chunk::{
    Aggregator, ChunkExecutor, ExecutorConfig, InboxConfig, LatestOnly, Rejection,
    TemporalEnsembler,
};
use vca_rt_core::safety::{JointLimits, Limiter};

const K: usize = 100;
const DIM: usize = 14;
/// 250 Hz servo / 50 Hz policy.
const SUB: u32 = 5;
const DT: f64 = 0.004;

/// A smooth joint-space trajectory, rad (gripper values stay in [0, 1]).
fn traj(t: u64, j: usize) -> f32 {
    let s = (0.02 * t as f64 + j as f64).sin();
    if j % 7 == 6 {
        (0.5 + 0.4 * s) as f32
    } else {
        (0.3 * s) as f32
    }
}

fn config() -> ExecutorConfig<DIM> {
    let mut inbox = InboxConfig::new(DIM, ActionSpace::JointPositions, 50.0);
    inbox.max_age_ticks = 50;
    ExecutorConfig::new(inbox, SUB)
}

fn executor<A: Aggregator>(a: A, cfg: ExecutorConfig<DIM>) -> ChunkExecutor<A, K, DIM, K> {
    let initial: Vec<f64> = (0..DIM).map(|j| f64::from(traj(0, j))).collect();
    ChunkExecutor::new(cfg, a, &initial)
}

fn limiter() -> Limiter<DIM> {
    Limiter::new(std::array::from_fn(|j| {
        if j % 7 == 6 {
            JointLimits::gripper(2.0, 20.0)
        } else {
            JointLimits::new(-3.0, 3.0, 1.0, 5.0)
        }
    }))
    .unwrap()
}

/// The arm: the limiter fed the executor's target (or the held one when starved), tracking its
/// own commanded state, with the limits checked on every emitted command.
struct Arm {
    lim: Limiter<DIM>,
    pos: [f64; DIM],
    vel: [f64; DIM],
}

impl Arm {
    fn new(pos: &[f64]) -> Self {
        Self {
            lim: limiter(),
            pos: pos.try_into().unwrap(),
            vel: [0.0; DIM],
        }
    }

    fn step(&mut self, desired: &[f64]) {
        let desired: [f64; DIM] = desired.try_into().unwrap();
        let next = self.lim.enforce(&self.pos, &self.vel, &desired, DT);
        for j in 0..DIM {
            let l = self.lim.limits()[j];
            let v = (next[j] - self.pos[j]) / DT;
            assert!(v.abs() <= l.max_velocity + 1e-6, "joint {j} velocity {v}");
            let acc = (v - self.vel[j]) / DT;
            assert!(
                acc.abs() <= l.max_acceleration + 1e-6,
                "joint {j} acceleration {acc}"
            );
            assert!(next[j] >= l.min - 1e-9 && next[j] <= l.max + 1e-9);
            self.vel[j] = v;
        }
        self.pos = next;
    }

    fn speed(&self) -> f64 {
        self.vel.iter().fold(0.0, |m, v| m.max(v.abs()))
    }
}

/// Drives `exec` and an arm for policy ticks `ticks`; `arrive(p)` returns the chunk arriving at
/// policy tick `p`, if any. Returns per servo tick whether a target was produced.
fn run<A: Aggregator>(
    exec: &mut ChunkExecutor<A, K, DIM, K>,
    arm: &mut Arm,
    ticks: std::ops::Range<u64>,
    mut arrive: impl FnMut(u64) -> Option<ActionChunk>,
    mut each: impl FnMut(u64, Option<&[f64]>, &Arm),
) {
    for p in ticks {
        if let Some(c) = arrive(p) {
            exec.on_chunk(&c, p).unwrap();
        }
        for k in 0..u64::from(SUB) {
            let s = p * u64::from(SUB) + k;
            let target = exec.target(s).map(<[f64]>::to_vec);
            let desired = target.clone().unwrap_or_else(|| exec.held().to_vec());
            arm.step(&desired);
            each(s, target.as_deref(), arm);
        }
    }
}

/// Every 5 policy ticks a chunk observed 2 ticks earlier, except during `gap`.
fn stream(gap: std::ops::Range<u64>) -> impl FnMut(u64) -> Option<ActionChunk> {
    let mut seq = 0;
    move |p| {
        if p % 5 == 0 && p >= 2 && !gap.contains(&p) {
            seq += 1;
            Some(chunk(seq, p - 2, K as u32, DIM as u32, traj))
        } else if p == 0 {
            Some(chunk(0, 0, K as u32, DIM as u32, traj))
        } else {
            None
        }
    }
}

/// The trajectory interpolated at servo tick `s`.
fn traj_at(s: u64, j: usize) -> f64 {
    let (p, k) = (s / u64::from(SUB), s % u64::from(SUB));
    let (a, b) = (f64::from(traj(p, j)), f64::from(traj(p + 1, j)));
    a + (b - a) * k as f64 / f64::from(SUB)
}

#[test]
fn a_300_ms_inference_gap_mid_stream_does_not_stop_the_motion() {
    let mut exec = executor(TemporalEnsembler::default(), config());
    let mut arm = Arm::new(exec.held());
    // No chunk for 300 ms (15 policy ticks) beyond the usual 100 ms: arrivals at 100 and 120
    // only (none at 105, 110, 115).
    let mut min_speed_in_gap = f64::INFINITY;
    run(
        &mut exec,
        &mut arm,
        0..200,
        stream(101..120),
        |s, target, arm| {
            let target = target.expect("never starved");
            for (j, v) in target.iter().enumerate() {
                assert!((v - traj_at(s, j)).abs() < 1e-5, "servo tick {s} joint {j}");
            }
            if (500..600).contains(&s) {
                min_speed_in_gap = min_speed_in_gap.min(arm.speed());
            }
        },
    );
    assert!(!exec.is_starved());
    assert_eq!(exec.status().starvations, 0);
    // The arm kept moving through the gap (the trajectory's peak joint speed there is about
    // 0.3 * 0.02 * 50 * |cos| rad/s over 14 phases).
    assert!(min_speed_in_gap > 0.1, "{min_speed_in_gap}");
}

#[test]
fn a_gap_longer_than_the_chunk_starves_holds_smoothly_and_recovers() {
    let mut exec = executor(TemporalEnsembler::default(), config());
    let mut arm = Arm::new(exec.held());
    let mut starved_ticks = Vec::new();
    let mut first_after = None;
    let mut last_target: Option<Vec<f64>> = None;
    // While holding, each joint brakes, and returns to the held target at most once: no
    // oscillation (velocity sign changes per joint).
    let mut reversals = [0u32; DIM];
    let mut prev_vel = [0.0f64; DIM];
    // The last chunk before the gap arrives at tick 100 (t_obs 98, covering 98..=197); none
    // until tick 300.
    let mut arrive = stream(101..300);
    run(
        &mut exec,
        &mut arm,
        0..300,
        &mut arrive,
        |s, target, arm| {
            match target {
                None => {
                    starved_ticks.push(s);
                    for j in 0..DIM {
                        if arm.vel[j] * prev_vel[j] < 0.0 {
                            reversals[j] += 1;
                        }
                    }
                    if s == 299 * u64::from(SUB) + 4 {
                        assert!(arm.speed() < 1e-9, "at rest while starved: {}", arm.speed());
                    }
                }
                Some(t) => last_target = Some(t.to_vec()),
            }
            prev_vel = arm.vel;
        },
    );
    assert!(reversals.iter().all(|r| *r <= 1), "{reversals:?}");
    assert_eq!(starved_ticks.first(), Some(&(198 * u64::from(SUB))));
    assert_eq!(starved_ticks.len(), 102 * SUB as usize);
    assert!(exec.is_starved());
    let held = exec.held().to_vec();
    assert_eq!(Some(&held), last_target.as_ref());
    for (j, v) in held.iter().enumerate() {
        assert_eq!(*v, f64::from(traj(197, j)), "holds the plan's last action");
    }
    let hold_pos = arm.pos;
    for j in 0..DIM {
        // It stopped near the held target, after braking (not clamped onto it).
        assert!((hold_pos[j] - held[j]).abs() < 1e-6, "joint {j}");
    }
    // Chunks return at 300: no jump, then the trajectory again.
    let mut tracking_error = 0.0;
    run(
        &mut exec,
        &mut arm,
        300..500,
        &mut arrive,
        |s, target, arm| {
            let t = target.expect("recovered");
            if first_after.is_none() {
                first_after = Some(t.to_vec());
            }
            if s >= 450 * u64::from(SUB) {
                for j in 0..DIM {
                    tracking_error = f64::max(tracking_error, (arm.pos[j] - traj_at(s, j)).abs());
                }
            }
        },
    );
    assert_eq!(
        first_after.unwrap(),
        held,
        "the blend-in starts at the held target"
    );
    assert!(tracking_error < 1e-5, "{tracking_error}");
    assert!(!exec.is_starved());
    assert_eq!(exec.status().starvations, 1);
}

#[test]
fn a_chunk_120_ms_late_is_aligned_by_t_obs() {
    let mut cfg = config();
    cfg.blend_in_ticks = 0;
    let mut exec = executor(TemporalEnsembler::default(), cfg);
    let a = chunk(0, 0, K as u32, DIM as u32, traj);
    // A different plan, observed at 20, arriving at 26 (120 ms late at 50 Hz).
    let b = chunk(1, 20, K as u32, DIM as u32, |t, j| {
        traj(t, j) + 0.01 * (t - 20) as f32
    });
    exec.on_chunk(&a, 0).unwrap();
    for s in 0..26 * u64::from(SUB) {
        exec.target(s).unwrap();
    }
    let accepted = exec.on_chunk(&b, 26).unwrap();
    assert_eq!(accepted.latency_ticks, 6);
    assert_eq!(accepted.first_tick, 26);
    assert_eq!(exec.status().last_latency_ticks, Some(6));
    assert_eq!(exec.chunk_age(26), Some(6));
    for s in 26 * u64::from(SUB)..60 * u64::from(SUB) {
        let (p, k) = (s / u64::from(SUB), s % u64::from(SUB));
        let e0 = reference_ensemble(&[&a, &b], p, 0.01).unwrap();
        let e1 = reference_ensemble(&[&a, &b], p + 1, 0.01).unwrap();
        let target = exec.target(s).unwrap();
        for j in 0..DIM {
            let expected = e0[j] + (e1[j] - e0[j]) * k as f64 / f64::from(SUB);
            assert!(
                (target[j] - expected).abs() < 1e-9,
                "servo tick {s} joint {j}"
            );
        }
    }
    // Latest-only executes b's action 6 at tick 26: actions 0..=5 are never replayed.
    let mut cfg = config();
    cfg.blend_in_ticks = 0;
    let mut latest = executor(LatestOnly, cfg);
    latest.on_chunk(&a, 0).unwrap();
    latest.on_chunk(&b, 26).unwrap();
    let t = latest.target(26 * u64::from(SUB)).unwrap();
    for j in 0..DIM {
        assert_eq!(t[j], f64::from(b.action(6).unwrap()[j]));
    }
}

#[test]
fn bad_chunks_are_rejected_and_counted() {
    let mut exec = executor(TemporalEnsembler::default(), config());
    let good = |seq, t_obs| chunk(seq, t_obs, K as u32, DIM as u32, traj);
    exec.on_chunk(&good(10, 40), 42).unwrap();

    // (Not newer than t_obs 40: with a newer t_obs these would be a worker restart.)
    assert_eq!(
        exec.on_chunk(&good(10, 40), 43),
        Err(Rejection::Duplicate { seq: 10 })
    );
    assert_eq!(
        exec.on_chunk(&good(9, 40), 43),
        Err(Rejection::OutOfOrder { seq: 9, last: 10 })
    );
    // Observed before the newest stored chunk.
    assert!(matches!(
        exec.on_chunk(&good(11, 39), 43),
        Err(Rejection::OutOfOrder { .. })
    ));
    // Every action's tick passed: t_obs + K - 1 = 40 + 99 < 140. And older than 50 ticks.
    assert_eq!(
        exec.on_chunk(&good(12, 40), 140),
        Err(Rejection::Stale {
            last_tick: 139,
            now: 140
        })
    );
    assert_eq!(
        exec.on_chunk(&good(12, 41), 92),
        Err(Rejection::TooOld { age: 51, max: 50 })
    );
    let mut nan = good(13, 41);
    nan.actions[5 * DIM + 3] = f32::NAN;
    assert_eq!(
        exec.on_chunk(&nan, 43),
        Err(Rejection::NonFinite { index: 5 * DIM + 3 })
    );
    let mut inf = good(13, 41);
    inf.actions[0] = f32::NEG_INFINITY;
    assert_eq!(
        exec.on_chunk(&inf, 43),
        Err(Rejection::NonFinite { index: 0 })
    );
    let wrong_dim = chunk(14, 41, K as u32, 12, traj);
    assert_eq!(
        exec.on_chunk(&wrong_dim, 43),
        Err(Rejection::WrongDimension {
            expected: DIM,
            got: 12
        })
    );
    let mut wrong_space = good(15, 41);
    wrong_space.action_space = ActionSpace::EndEffectorPose;
    assert_eq!(
        exec.on_chunk(&wrong_space, 43),
        Err(Rejection::WrongActionSpace)
    );
    let mut short = good(16, 41);
    short.actions.pop();
    assert_eq!(exec.on_chunk(&short, 43), Err(Rejection::Malformed));
    let too_long = chunk(17, 41, K as u32 + 1, DIM as u32, traj);
    assert!(matches!(
        exec.on_chunk(&too_long, 43),
        Err(Rejection::TooLong { .. })
    ));
    let mut wrong_rate = good(18, 41);
    wrong_rate.policy_rate_hz = 30.0;
    assert_eq!(exec.on_chunk(&wrong_rate, 43), Err(Rejection::WrongRate));
    assert!(matches!(
        exec.on_chunk(&good(19, 50), 43),
        Err(Rejection::FromTheFuture { .. })
    ));

    let r = exec.rejections();
    assert_eq!(r.duplicate, 1);
    assert_eq!(r.out_of_order, 2);
    assert_eq!(r.stale, 2);
    assert_eq!(r.non_finite, 2);
    assert_eq!(r.wrong_dimension, 2);
    assert_eq!(r.malformed, 4);
    assert_eq!(r.out_of_range, 0);
    assert_eq!(r.unknown_version, 0);
    assert_eq!(r.total(), 13);
    // Nothing rejected was stored; the good chunk still executes, and the sequence continues.
    assert_eq!(exec.inbox().len(), 1);
    assert_eq!(exec.counters().accepted, 1);
    exec.on_chunk(&good(11, 41), 43).unwrap();
    assert_eq!(exec.inbox().len(), 2);
}

#[test]
fn interpolates_at_the_servo_rate_then_holds_the_last_action() {
    let mut cfg = config();
    cfg.blend_in_ticks = 0;
    let mut exec = executor(LatestOnly, cfg);
    let c = chunk(0, 10, 4, DIM as u32, |t, j| (t * 10 + j as u64) as f32);
    exec.on_chunk(&c, 10).unwrap();
    let sub = u64::from(SUB);
    for s in 10 * sub..13 * sub {
        let (p, k) = (s / sub, s % sub);
        let t = exec.target(s).unwrap();
        let expected = (p * 10) as f64 + 10.0 * k as f64 / sub as f64;
        assert!((t[0] - expected).abs() < 1e-12, "servo tick {s}: {}", t[0]);
        assert!((t[3] - expected - 3.0).abs() < 1e-12);
    }
    // Tick 13 is the last action: held for its substeps, then starved.
    for s in 13 * sub..14 * sub {
        assert_eq!(exec.target(s).unwrap()[0], 130.0);
    }
    assert!(exec.target(14 * sub).is_none());
    assert!(exec.is_starved());
    assert_eq!(exec.held()[0], 130.0);
}

#[test]
fn a_far_chunk_is_blended_in_over_n_ticks() {
    let mut cfg = config();
    cfg.blend_in_ticks = 25;
    cfg.blend_threshold = 0.02;
    let mut exec = executor(LatestOnly, cfg);
    exec.set_command(&[0.0; DIM]);
    exec.on_chunk(&chunk(0, 0, K as u32, DIM as u32, |_, _| 0.0), 0)
        .unwrap();
    for s in 0..50 {
        assert_eq!(exec.target(s).unwrap()[0], 0.0);
    }
    // A chunk 0.5 rad away arrives: the target moves there linearly over 25 servo ticks.
    exec.on_chunk(&chunk(1, 10, K as u32, DIM as u32, |_, _| 0.5), 10)
        .unwrap();
    for k in 0..30u64 {
        let t = exec.target(50 + k).unwrap()[0];
        let expected = if k < 25 {
            0.5 - 0.5 * (25 - k) as f64 / 25.0
        } else {
            0.5
        };
        assert!((t - expected).abs() < 1e-12, "k {k}: {t}");
    }
    // A jump under the threshold is taken directly.
    exec.on_chunk(&chunk(2, 16, K as u32, DIM as u32, |_, _| 0.51), 16)
        .unwrap();
    let t = exec.target(80).unwrap()[0];
    assert!((t - 0.51).abs() < 1e-7, "{t}");
    assert_eq!(exec.status().blend_left, 0);
}

#[test]
fn rtc_keeps_the_previous_plan_through_the_inference_delay() {
    let mut cfg = config();
    cfg.blend_in_ticks = 0;
    let rtc = vca_rt_core::chunk::RtcBlend {
        delay_ticks: 6,
        horizon_ticks: 4,
    };
    let mut exec = executor(rtc, cfg);
    let a = chunk(0, 0, K as u32, DIM as u32, traj);
    let b = chunk(1, 20, K as u32, DIM as u32, |t, j| traj(t, j) + 0.2);
    exec.on_chunk(&a, 0).unwrap();
    exec.on_chunk(&b, 22).unwrap();
    let sub = u64::from(SUB);
    for p in 22..40u64 {
        let t = exec.target(p * sub).unwrap().to_vec();
        // Weight of b: 0 while p - 20 < 6, then 1/5 .. 4/5, then 1.
        let w = vca_rt_core::chunk::RtcBlend::weight(&rtc, 20, p);
        let expected_w = match p - 20 {
            r if r < 6 => 0.0,
            r if r < 10 => (r - 5) as f64 / 5.0,
            _ => 1.0,
        };
        assert_eq!(w, expected_w);
        for j in 0..DIM {
            let (pa, pb) = (f64::from(traj(p, j)), f64::from(traj(p, j) + 0.2));
            let expected = pa * (1.0 - w) + pb * w;
            assert!((t[j] - expected).abs() < 1e-9, "tick {p} joint {j}");
        }
        for k in 1..sub {
            exec.target(p * sub + k).unwrap();
        }
    }
}

#[test]
fn the_handover_flag_is_the_executed_chunks_and_holds_until_an_unflagged_one_takes_over() {
    let mut ex = executor(TemporalEnsembler::default(), config());
    let sub = u64::from(SUB);
    assert!(!ex.handover(), "off before any chunk");
    // A flagged chunk observed at tick 0, 20 actions (ticks 0..=19).
    let mut flagged = chunk(1, 0, 20, DIM as u32, traj);
    flagged.handover = true;
    ex.on_chunk(&flagged, 0).unwrap();
    ex.target(0).unwrap();
    assert!(ex.handover(), "the chunk being executed is flagged");
    // A newer unflagged chunk covering the same ticks takes over at once.
    ex.on_chunk(&chunk(2, 5, 20, DIM as u32, traj), 5).unwrap();
    ex.target(5 * sub).unwrap();
    assert!(!ex.handover(), "the newest covering chunk is unflagged");
    // A newer flagged chunk: on again, and it holds through its ticks...
    let mut again = chunk(3, 10, 10, DIM as u32, traj);
    again.handover = true;
    ex.on_chunk(&again, 10).unwrap();
    for p in 10..20 {
        ex.target(p * sub).unwrap();
        assert!(ex.handover(), "tick {p}");
    }
    // ...past its end the older unflagged chunk (ticks 5..=24) is executed again.
    ex.target(20 * sub).unwrap();
    assert!(!ex.handover(), "the flag ended with its chunk");
    // Starved: off.
    assert!(ex.target(30 * sub).is_none());
    assert!(!ex.handover());
    // Cleared: off.
    let mut late = chunk(4, 30, 10, DIM as u32, traj);
    late.handover = true;
    ex.on_chunk(&late, 30).unwrap();
    ex.target(30 * sub + 1).unwrap();
    assert!(ex.handover());
    ex.clear();
    assert!(!ex.handover());
}
