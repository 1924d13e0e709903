//! The chunk executor fed an arbitrary stream of chunks and servo ticks, exactly as the
//! controller's chunk path runs it: `ChunkExecutor::on_chunk` at the current policy tick,
//! `ChunkExecutor::target` once per servo tick (holding the last command when starved), then
//! `Limiter::enforce(previous command, its velocity, desired, dt)`.
//!
//! Checked on every step (a panic otherwise):
//! - every command stays inside its joint's position range, its speed at most `max_velocity`,
//!   its change of speed at most `max_acceleration * dt` (the limits of `config/sim.toml`, or of
//!   any config handed to [`run`]);
//! - the executor's targets are finite (a rejected chunk is never executed, so no NaN ever
//!   reaches the limiter: its `non_finite` counter stays 0);
//! - a chunk that is bad in itself (non-finite or out-of-range values, wrong dimension, action
//!   space or rate, inconsistent length, longer than the slots, from the future) is rejected;
//!   every rejection adds exactly one to the rejection counters and leaves `accepted` as it
//!   was, every acceptance adds one to `accepted`.

use vca_protocol::msg::{ActionChunk, ActionSpace, Header};
use vca_robot::config::RobotConfig;
use vca_rt_core::assemble;
use vca_rt_core::capacity::{CHUNK_CAPACITY, MAX_AXES};

/// One step of the stream.
#[derive(Debug, Clone, PartialEq)]
pub enum Op {
    /// A chunk offered at the current policy tick.
    Chunk(ChunkSpec),
    /// `n + 1` servo ticks.
    Ticks(u8),
    /// Many servo ticks (`4 * (n + 1)`), to run chunks out and starve.
    LongWait(u8),
    /// The executor drops its chunks (what e-stop and reset do) and holds.
    Clear,
}

/// A chunk, described relative to the robot and the current tick so that most generated chunks
/// are plausible and the fuzzer spends its time near the acceptance boundary.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ChunkSpec {
    /// Added to the source's previous `seq` (wrapping): 0 repeats it, negative goes back.
    pub seq_step: i8,
    /// Source: `model_id` is `worker-{source % 6}`; bit 7 sets the chunk's handover flag.
    pub source: u8,
    /// Ticks between `t_obs` and now (`t_obs = now - age`, saturating).
    pub age: u8,
    /// `t_obs` lies `age + 1` ticks ahead of now instead.
    pub future: bool,
    /// Number of actions (0 and above the slot capacity are malformed).
    pub length: u8,
    /// Added to the robot's dimension (kept only when in `-2..=2`, else 0).
    pub dim_delta: i8,
    /// Added to `actions.len()` (kept only when in `-1..=1`, else 0).
    pub len_delta: i8,
    /// The policy rate is off by this many permille (0: the robot's rate).
    pub rate_permille: i8,
    /// Another action space than the robot's.
    pub wrong_space: bool,
    /// Per-axis start, as a fraction of the axis range: `b / 255`.
    pub base: [u8; 16],
    /// Per-axis slope, range fraction per action / 500.
    pub slope: [i8; 16],
    /// Let values leave the axis range (by up to the range's width) instead of clamping them.
    pub escape: bool,
    /// A poisoned value at flat index `at % len`: NaN, +inf, -inf, or +-1e30.
    pub poison: Option<(u16, u8)>,
}

/// Reads fuzz input as a stream of [`Op`]s: a tag byte (`% 4`: chunk, ticks, long wait,
/// clear), then the op's fields in declaration order, one byte each (`u16`: two, little-endian;
/// `bool`: the low bit; `Option`: a flag byte, then the value). Missing bytes read as 0.
pub fn decode(bytes: &[u8]) -> Vec<Op> {
    let mut r = Reader(bytes);
    let mut ops = Vec::new();
    while !r.0.is_empty() {
        ops.push(match r.u8() % 4 {
            0 => Op::Chunk(ChunkSpec {
                seq_step: r.u8() as i8,
                source: r.u8(),
                age: r.u8(),
                future: r.u8() & 1 != 0,
                length: r.u8(),
                dim_delta: r.u8() as i8,
                len_delta: r.u8() as i8,
                rate_permille: r.u8() as i8,
                wrong_space: r.u8() & 1 != 0,
                base: std::array::from_fn(|_| r.u8()),
                slope: std::array::from_fn(|_| r.u8() as i8),
                escape: r.u8() & 1 != 0,
                poison: (r.u8() & 1 != 0).then(|| (u16::from_le_bytes([r.u8(), r.u8()]), r.u8())),
            }),
            1 => Op::Ticks(r.u8()),
            2 => Op::LongWait(r.u8()),
            _ => Op::Clear,
        });
    }
    ops
}

/// The bytes [`decode`] reads as `ops` (for seed corpora and regression inputs).
pub fn encode(ops: &[Op]) -> Vec<u8> {
    let mut out = Vec::new();
    for op in ops {
        match op {
            Op::Chunk(c) => {
                out.push(0);
                out.extend_from_slice(&[
                    c.seq_step as u8,
                    c.source,
                    c.age,
                    u8::from(c.future),
                    c.length,
                    c.dim_delta as u8,
                    c.len_delta as u8,
                    c.rate_permille as u8,
                    u8::from(c.wrong_space),
                ]);
                out.extend_from_slice(&c.base);
                out.extend(c.slope.iter().map(|&s| s as u8));
                out.push(u8::from(c.escape));
                match c.poison {
                    Some((at, kind)) => {
                        out.push(1);
                        out.extend_from_slice(&at.to_le_bytes());
                        out.push(kind);
                    }
                    None => out.push(0),
                }
            }
            Op::Ticks(n) => out.extend_from_slice(&[1, *n]),
            Op::LongWait(n) => out.extend_from_slice(&[2, *n]),
            Op::Clear => out.push(3),
        }
    }
    out
}

/// Bytes read front to back, 0 past the end.
struct Reader<'a>(&'a [u8]);

impl Reader<'_> {
    fn u8(&mut self) -> u8 {
        match self.0.split_first() {
            Some((&b, rest)) => {
                self.0 = rest;
                b
            }
            None => 0,
        }
    }
}

/// What a run did (for the regression tests and the fuzz statistics).
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub struct Outcome {
    /// Chunks offered.
    pub offered: u64,
    /// Chunks accepted.
    pub accepted: u64,
    /// Chunks rejected.
    pub rejected: u64,
    /// Servo ticks run.
    pub ticks: u64,
    /// Servo ticks on which the executor was starved (the command held).
    pub starved_ticks: u64,
}

/// Longest stream run per input, servo ticks (bounds the time per input).
pub const MAX_TICKS: u64 = 20_000;

/// Per-axis checks of one command step: `x` the new command, `v`/`v0` its velocity after and
/// before, rad, rad/s.
fn check_step(axis: usize, l: &vca_rt_core::safety::JointLimits, x: f64, v: f64, v0: f64, dt: f64) {
    const TOL: f64 = 1e-9;
    assert!(x.is_finite(), "axis {axis}: command {x} is not finite");
    assert!(
        x >= l.min - TOL && x <= l.max + TOL,
        "axis {axis}: command {x} outside [{}, {}]",
        l.min,
        l.max
    );
    assert!(
        v.abs() <= l.max_velocity * (1.0 + TOL) + TOL,
        "axis {axis}: speed {v} above {}",
        l.max_velocity
    );
    assert!(
        (v - v0).abs() <= l.max_acceleration * dt * (1.0 + 1e-6) + TOL,
        "axis {axis}: speed change {} in one tick above {} * {dt}",
        v - v0,
        l.max_acceleration
    );
}

/// Whether `spec` describes a chunk that must be rejected whatever the stream before it.
fn inherently_bad(c: &ActionChunk, cfg: &RobotConfig, bounds: &[(f32, f32)], now: u64) -> bool {
    let dim = c.dim as usize;
    if c.length == 0 || c.actions.len() != c.length as usize * dim {
        return true;
    }
    if dim != cfg.action_dim()
        || c.action_space != cfg.policy.action_space
        || c.length as usize > CHUNK_CAPACITY
    {
        return true;
    }
    let rate = f64::from(cfg.rates.policy_hz);
    if (f64::from(c.policy_rate_hz) - rate).abs() > 1e-3 * rate {
        return true;
    }
    if c.t_obs > now {
        return true;
    }
    c.actions.chunks_exact(dim).any(|row| {
        row.iter()
            .zip(bounds)
            .any(|(v, &(lo, hi))| !v.is_finite() || *v < lo || *v > hi)
    })
}

/// Builds the chunk `spec` describes at policy tick `now`, after `prev_seq` of its source.
fn build(
    spec: &ChunkSpec,
    cfg: &RobotConfig,
    bounds: &[(f32, f32)],
    now: u64,
    prev_seq: u64,
) -> ActionChunk {
    let robot_dim = cfg.action_dim();
    let dim = if (-2..=2).contains(&spec.dim_delta) {
        (robot_dim as i64 + i64::from(spec.dim_delta)).max(0) as usize
    } else {
        robot_dim
    };
    let length = usize::from(spec.length);
    let mut actions = Vec::with_capacity(length * dim + 1);
    for i in 0..length {
        for j in 0..dim {
            let (lo, hi) = bounds.get(j).copied().unwrap_or((-1.0, 1.0));
            let (lo, hi) = (f64::from(lo), f64::from(hi));
            let mut frac = f64::from(spec.base[j % 16]) / 255.0
                + f64::from(spec.slope[j % 16]) * i as f64 / 500.0;
            frac = if spec.escape {
                frac.clamp(-1.0, 2.0)
            } else {
                frac.clamp(0.0, 1.0)
            };
            actions.push((lo + (hi - lo) * frac) as f32);
        }
    }
    match spec.len_delta {
        1 => actions.push(0.0),
        -1 => {
            actions.pop();
        }
        _ => {}
    }
    if let Some((at, kind)) = spec.poison
        && !actions.is_empty()
    {
        let i = usize::from(at) % actions.len();
        actions[i] = match kind % 5 {
            0 => f32::NAN,
            1 => f32::INFINITY,
            2 => f32::NEG_INFINITY,
            3 => 1e30,
            _ => -1e30,
        };
    }
    let t_obs = if spec.future {
        now + u64::from(spec.age) + 1
    } else {
        now.saturating_sub(u64::from(spec.age))
    };
    let rate = cfg.rates.policy_hz as f32 * (1.0 + f32::from(spec.rate_permille) / 1000.0);
    let action_space = if spec.wrong_space {
        match cfg.policy.action_space {
            ActionSpace::JointPositions => ActionSpace::EndEffectorPose,
            _ => ActionSpace::JointPositions,
        }
    } else {
        cfg.policy.action_space
    };
    ActionChunk {
        header: Header::default(),
        seq: prev_seq.wrapping_add_signed(i64::from(spec.seq_step)),
        t_obs,
        policy_rate_hz: rate,
        length: length as u32,
        dim: dim as u32,
        action_space,
        actions,
        model_id: format!("worker-{}", spec.source % 6),
        inference_time_us: 0,
        handover: spec.source & 0x80 != 0,
    }
}

/// Runs `ops` against the executor and limiter of `cfg` (joint-position action space) from its
/// home pose, checking the invariants of the module doc on every step.
///
/// # Panics
/// On a violated invariant (the bug the fuzzer reports), or when `cfg` is not a joint-position
/// config with at most [`MAX_AXES`] axes.
pub fn run(cfg: &RobotConfig, ops: &[Op]) -> Outcome {
    assert_eq!(cfg.policy.action_space, ActionSpace::JointPositions);
    let home: Vec<f64> = cfg
        .arms
        .iter()
        .flat_map(|a| a.home.iter().copied())
        .collect();
    let axes = home.len();
    assert!(axes <= MAX_AXES && axes == cfg.action_dim());
    let mut executor = assemble::executor(cfg, &home);
    let mut limiter = assemble::limiter(cfg).expect("a checked config has valid limits");
    let limits = *limiter.limits();
    let bounds: Vec<(f32, f32)> = cfg
        .arms
        .iter()
        .flat_map(|a| {
            a.joint
                .iter()
                .map(|j| (j.position_min as f32, j.position_max as f32))
                .chain(std::iter::once((0.0, 1.0)))
        })
        .collect();
    let substeps = u64::from(cfg.substeps());
    let dt = 1.0 / f64::from(cfg.rates.servo_hz);

    let mut command = [0.0; MAX_AXES];
    command[..axes].copy_from_slice(&home);
    let mut velocity = [0.0; MAX_AXES];
    let mut tick = 0u64;
    let mut seqs = [0u64; 6];
    let mut out = Outcome::default();

    let mut servo = |executor: &mut vca_rt_core::chunk::Executor,
                     command: &mut [f64; MAX_AXES],
                     velocity: &mut [f64; MAX_AXES],
                     tick: u64,
                     out: &mut Outcome| {
        let mut desired = *command;
        match executor.target(tick) {
            Some(t) => {
                assert!(
                    t.iter().all(|v| v.is_finite()),
                    "tick {tick}: executor target not finite: {t:?}"
                );
                desired[..axes].copy_from_slice(t);
            }
            None => out.starved_ticks += 1,
        }
        let next = limiter.enforce(command, velocity, &desired, dt);
        for j in 0..MAX_AXES {
            let v = (next[j] - command[j]) / dt;
            check_step(j, &limits[j], next[j], v, velocity[j], dt);
            velocity[j] = v;
        }
        *command = next;
        out.ticks += 1;
        assert_eq!(
            limiter.counters().non_finite,
            0,
            "a non-finite target reached the limiter"
        );
    };

    for op in ops {
        if tick >= MAX_TICKS {
            break;
        }
        match op {
            Op::Chunk(spec) => {
                let now = tick / substeps;
                let source = usize::from(spec.source % 6);
                let chunk = build(spec, cfg, &bounds, now, seqs[source]);
                let bad = inherently_bad(&chunk, cfg, &bounds, now);
                let before = *executor.counters();
                let result = executor.on_chunk(&chunk, now);
                let after = *executor.counters();
                out.offered += 1;
                match result {
                    Ok(_) => {
                        assert!(!bad, "accepted a bad chunk: {chunk:?}");
                        assert_eq!(after.accepted, before.accepted + 1);
                        assert_eq!(after.rejected.total(), before.rejected.total());
                        seqs[source] = chunk.seq;
                        out.accepted += 1;
                    }
                    Err(r) => {
                        assert_eq!(
                            after.rejected.total(),
                            before.rejected.total() + 1,
                            "rejection {r:?} not counted once"
                        );
                        assert_eq!(after.accepted, before.accepted);
                        out.rejected += 1;
                    }
                }
            }
            Op::Ticks(n) | Op::LongWait(n) => {
                let n = match op {
                    Op::Ticks(_) => u64::from(*n) + 1,
                    _ => 4 * (u64::from(*n) + 1),
                };
                for _ in 0..n.min(MAX_TICKS - tick.min(MAX_TICKS)) {
                    servo(&mut executor, &mut command, &mut velocity, tick, &mut out);
                    tick += 1;
                }
            }
            Op::Clear => executor.clear(),
        }
    }
    // Run out what is stored: the arm must come to rest inside its limits.
    for _ in 0..(CHUNK_CAPACITY as u64 * substeps + 200) {
        servo(&mut executor, &mut command, &mut velocity, tick, &mut out);
        tick += 1;
    }
    out
}
