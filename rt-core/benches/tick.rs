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
//! - `controller_compute_worst_{joint,ee}`: the whole controller cycle's compute on the example
//!   robot (config/robot.toml: two 6-DoF arms, 14 axes), without the CAN exchange: watchdogs,
//!   contact detection, lifecycle, the executor's worst tick over the full ring (joint: 14-D;
//!   ee: 20-D end-effector chunks, then the IK of both arms from a far seed, so it runs to its
//!   iteration bound), the Cartesian checks twice with a command outside the workspace (the
//!   scale-back search, the worst case) and the arm-distance guard, and the limiter.
//!   `cartesian_enforce_scaleback`, `ik_two_arms_bound`: those parts alone.
//!
//! Instructions per worst-case tick (deterministic, unlike ns): `VCA_TICK_WORST_ONLY=N` runs only
//! the set-up and `N` worst-case ticks of the temporal ensembler, so that two runs under
//! callgrind give `(Ir(N) - Ir(0)) / N`:
//! `VCA_TICK_WORST_ONLY=2000 valgrind --tool=callgrind target/release/deps/tick-* --bench`.
//! With `VCA_TICK_PIPELINE=ee` (or `joint`) as well, the `N` ticks are the whole controller
//! compute of `controller_compute_worst_ee` (or `_joint`).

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

/// The controller's compute on the example robot, with full buffers (see the module doc).
struct Pipeline {
    exec: vca_rt_core::chunk::Executor,
    sup: vca_rt_core::supervision::Supervision,
    limiter: Limiter<MAX_AXES>,
    task_space: Option<vca_rt_core::task_space::TaskSpace>,
    home: [f64; MAX_AXES],
    outside: [f64; MAX_AXES],
    pos: [f64; MAX_AXES],
    vel: [f64; MAX_AXES],
    flip: bool,
}

use vca_rt_core::capacity::MAX_AXES;

impl Pipeline {
    fn new(ee: bool) -> Self {
        use vca_robot::config::RobotConfig;
        use vca_robot::kinematics::ArmKinematics;
        use vca_rt_core::assemble;
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/robot.toml");
        let mut cfg = RobotConfig::load(&path).unwrap();
        if ee {
            cfg.policy.action_space = ActionSpace::EndEffectorPose;
        }
        let kin: Vec<ArmKinematics> = cfg
            .arms
            .iter()
            .map(|a| ArmKinematics::from_config(&cfg, a).unwrap())
            .collect();
        let sup = assemble::supervision(&cfg, &kin).unwrap();
        let task_space = assemble::task_space(&cfg, &kin).unwrap();
        let home = sup.home;
        // Below the table: the left shoulder lift 1.2 rad down.
        let mut outside = home;
        outside[1] += 1.2;
        if sup.cartesian.check(&outside).0 == 0.0 {
            outside[1] -= 2.4;
        }
        assert!(sup.cartesian.check(&outside).0 > 0.0);
        // The chunks: joint targets around home, or their end-effector poses 0.3 rad away (a
        // far target for the IK seeded at home).
        let mut action = [0.0; 32];
        let dim = match &task_space {
            Some(ts) => {
                let mut q = home;
                for (i, v) in q.iter_mut().enumerate().take(14) {
                    if i % 7 != 6 {
                        *v += 0.3;
                    }
                }
                ts.to_actions(&q, &mut action)
            }
            None => {
                action[..14].copy_from_slice(&home[..14]);
                14
            }
        };
        let initial = assemble::initial_command(task_space.as_ref(), &home[..14]);
        let mut exec = assemble::executor(&cfg, &initial);
        let mut c = ActionChunk {
            policy_rate_hz: 50.0,
            length: K as u32,
            dim: dim as u32,
            action_space: cfg.policy.action_space,
            actions: (0..K * dim)
                .map(|i| action[i % dim] as f32 + ((i % 97) as f32 * 0.01).sin() * 1e-3)
                .collect(),
            model_id: "act".into(),
            ..ActionChunk::default()
        };
        for p in 0..K as u64 {
            c.seq = p;
            c.t_obs = p;
            exec.on_chunk(&c, p).unwrap();
        }
        Pipeline {
            exec,
            sup,
            limiter: assemble::limiter(&cfg).unwrap(),
            task_space,
            home,
            outside,
            pos: home,
            vel: [0.0; MAX_AXES],
            flip: false,
        }
    }

    /// One worst-case tick's compute.
    fn tick(&mut self) {
        use vca_rt_core::lifecycle::{
            DriveConditions, ExecutorConditions, SafetyConditions, TickInput,
        };
        self.flip = !self.flip;
        let s = if self.flip { 99 * SUB } else { 98 * SUB };
        black_box(
            self.sup
                .watchdogs
                .tick(black_box(1_000_000), &[true; MAX_AXES]),
        );
        let torque = [10.0; MAX_AXES];
        let contact = self.sup.contact.update(&torque, &self.vel).contact;
        let out = self.sup.lifecycle.tick(&TickInput {
            drives: DriveConditions {
                communicating: true,
                all_enabled: true,
                ..DriveConditions::default()
            },
            executor: ExecutorConditions {
                chunk_covers_tick: true,
                commanded_speed: 0.5,
            },
            safety: SafetyConditions {
                contact,
                hold: false,
                ..SafetyConditions::default()
            },
            homing_done: true,
        });
        black_box(out);
        let t = self.exec.target(black_box(s)).unwrap();
        let mut desired = self.home;
        match self.task_space.as_mut() {
            Some(ts) => {
                let mut j = [0.0; MAX_AXES];
                // Seeded at home, far from the target: the IK runs to its bound.
                ts.to_joints(&t[..ts.dim()], &self.home, &mut j);
                desired[..14].copy_from_slice(&j[..14]);
            }
            None => desired[..14].copy_from_slice(&t[..14]),
        }
        black_box(&desired);
        // The Cartesian checks in their worst case: a command outside, scaled back.
        let o = self
            .sup
            .cartesian
            .enforce(&self.home, black_box(&self.outside));
        let limited = self.limiter.enforce(&self.pos, &self.vel, &o.command, DT);
        let o2 = self
            .sup
            .cartesian
            .enforce(&self.home, black_box(&self.outside));
        black_box(o2);
        for j in 0..MAX_AXES {
            self.vel[j] = (limited[j] - self.pos[j]) / DT;
        }
        self.pos = limited;
    }
}

fn pipeline_benches() {
    for (name, ee) in [("joint", false), ("ee", true)] {
        let mut p = Pipeline::new(ee);
        let t = time_per_call(|| p.tick());
        println!("controller_compute_worst_{name} {:.0} ns/tick", t * 1e9);
    }
    let mut p = Pipeline::new(true);
    let (home, outside) = (p.home, p.outside);
    let t = time_per_call(|| {
        black_box(p.sup.cartesian.enforce(&home, black_box(&outside)));
    });
    println!("cartesian_enforce_scaleback {:.0} ns/call", t * 1e9);
    let mut a = [0.0; 32];
    let mut far = home;
    for (i, v) in far.iter_mut().enumerate().take(14) {
        if i % 7 != 6 {
            *v += 0.3;
        }
    }
    let ts = p.task_space.as_mut().unwrap();
    let n = ts.to_actions(&far, &mut a);
    let mut out = [0.0; MAX_AXES];
    let t = time_per_call(|| {
        ts.to_joints(black_box(&a[..n]), &home, &mut out);
    });
    println!("ik_two_arms_bound {:.0} ns/call", t * 1e9);
    let c = ts.counters();
    println!(
        "ik_not_converged_fraction {:.2} ratio",
        c.not_converged as f64 / c.solved.max(1) as f64
    );
}

fn main() {
    // `cargo test --benches` runs bench targets with `--bench` absent: keep that quick.
    if !std::env::args().any(|a| a == "--bench") {
        return;
    }
    let pipeline = std::env::var("VCA_TICK_PIPELINE").ok();
    if let Some(n) = std::env::var("VCA_TICK_WORST_ONLY")
        .ok()
        .and_then(|s| s.parse::<u64>().ok())
        .filter(|_| pipeline.is_some())
    {
        let mut p = Pipeline::new(pipeline.as_deref() == Some("ee"));
        for _ in 0..n {
            p.tick();
        }
        black_box(p.pos);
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
    pipeline_benches();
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
