//! The watchdogs, the chunk executor and the lifecycle together, as the servo loop wires them:
//! the ml-worker's heartbeat stops (the current chunk finishes, then hold), the operator's stops
//! (hold at once, resume when back), a drive's feedback stops (latched e-stop until cleared).

mod common;

use vca_protocol::msg::{CommandKind, EStopSource, RtState};
use vca_robot::config::Watchdogs;
use vca_rt_core::chunk::{ChunkExecutor, ExecutorConfig, InboxConfig, TemporalEnsembler};
use vca_rt_core::lifecycle::{
    DriveConditions, ExecutorConditions, Lifecycle, LifecycleConfig, SafetyConditions, ServoSource,
    TickInput, TickOutput,
};
use vca_rt_core::safety::watchdog::{SafetyWatchdogs, WatchdogReport};

const DIM: usize = 2;
const LEN: u32 = 10;
const SUB: u64 = 5;
const DT_NS: u64 = 4_000_000;

type Exec = ChunkExecutor<TemporalEnsembler, 10, DIM, 10>;

/// rt-core's servo path in miniature.
struct Rig {
    exec: Exec,
    life: Lifecycle,
    dogs: SafetyWatchdogs<2>,
    prev: [f64; DIM],
    seq: u64,
    /// Chunks the executor path refused to take because the worker was lost.
    dropped: u32,
}

impl Rig {
    fn new() -> Self {
        let w = Watchdogs {
            worker_heartbeat_ms: 100,
            operator_heartbeat_ms: 100,
            ..Watchdogs::default()
        };
        let cfg = ExecutorConfig::new(
            InboxConfig::new(DIM, vca_protocol::msg::ActionSpace::JointPositions, 50.0),
            SUB as u32,
        );
        let mut rig = Rig {
            exec: ChunkExecutor::new(cfg, TemporalEnsembler::new(0.01), &[0.0; DIM]),
            life: Lifecycle::new(LifecycleConfig::for_servo_rate(250)).unwrap(),
            dogs: SafetyWatchdogs::new(&w, 250).unwrap(),
            prev: [0.0; DIM],
            seq: 0,
            dropped: 0,
        };
        // Start-up: communicating, enable, home, idle.
        rig.feed_all(0);
        rig.servo(0, None, false);
        rig.life.command(CommandKind::Enable).unwrap();
        rig.servo(1, None, false);
        assert_eq!(rig.life.state(), RtState::Homing);
        rig.feed_all(2 * DT_NS);
        let out = rig.servo(2, None, true);
        assert_eq!(out.state, RtState::Idle);
        rig
    }

    fn feed_all(&mut self, now: u64) {
        self.dogs.worker.feed(now);
        self.dogs.operator.feed(now);
        self.dogs
            .drive_heartbeat
            .iter_mut()
            .for_each(|d| d.feed(now));
    }

    /// One servo tick `s`; `chunk_at`: a chunk observed at that policy tick arrives now.
    fn servo(&mut self, s: u64, chunk_at: Option<u64>, homing_done: bool) -> TickOutput {
        self.servo_with(s, chunk_at, homing_done, [true; 2]).0
    }

    fn servo_with(
        &mut self,
        s: u64,
        chunk_at: Option<u64>,
        homing_done: bool,
        pdo: [bool; 2],
    ) -> (TickOutput, WatchdogReport) {
        let now = s * DT_NS;
        let p = s / SUB;
        let report = self.dogs.tick(now, &pdo);
        if let Some(t_obs) = chunk_at {
            if report.finish_then_hold {
                self.dropped += 1;
            } else {
                self.seq += 1;
                // Joint 0 ramps at 0.5 rad/s (0.01 rad per policy tick).
                let c = common::chunk(self.seq, t_obs, LEN, DIM as u32, |t, j| {
                    if j == 0 { 0.01 * t as f32 } else { 0.2 }
                });
                self.exec.on_chunk(&c, p).unwrap();
            }
        }
        let (covers, target) = match self.exec.target(s) {
            Some(t) => (true, [t[0], t[1]]),
            None => (false, self.prev),
        };
        let dt = DT_NS as f64 * 1e-9;
        let speed = (target[0] - self.prev[0])
            .abs()
            .max((target[1] - self.prev[1]).abs())
            / dt;
        self.prev = target;
        let input = TickInput {
            drives: DriveConditions {
                communicating: report.communicating,
                all_enabled: self.life.state() != RtState::Disabled,
                any_fault: false,
                feedback_lost: report.feedback_lost,
                bus_off: false,
            },
            executor: ExecutorConditions {
                chunk_covers_tick: covers,
                commanded_speed: speed,
            },
            safety: SafetyConditions {
                hold: report.hold,
                ..SafetyConditions::default()
            },
            homing_done,
        };
        (self.life.tick(&input), report)
    }
}

#[test]
fn worker_lost_the_current_chunk_finishes_then_hold() {
    let mut rig = Rig::new();
    let mut states = Vec::new();
    // Policy ticks 4..: a chunk every 4 policy ticks, observed 1 tick before arrival; the
    // worker's heartbeat stops at policy tick 20 (servo 100); chunks still in flight arrive at
    // policy ticks 24 and 28.
    let mut last_accepted_end = 0;
    for s in 5..400u64 {
        let now = s * DT_NS;
        let p = s / SUB;
        rig.dogs.operator.feed(now);
        rig.dogs
            .drive_heartbeat
            .iter_mut()
            .for_each(|d| d.feed(now));
        if p < 20 {
            rig.dogs.worker.feed(now);
        }
        let chunk_at = (s % SUB == 0 && p % 4 == 0 && p <= 28).then(|| p - 1);
        let before = rig.seq;
        let out = rig.servo(s, chunk_at, false);
        if rig.seq > before {
            last_accepted_end = (p - 1) + u64::from(LEN) - 1;
        }
        states.push((p, out.state, out.source));
    }
    // The worker was lost after 100 ms: policy tick 25. The chunk at 24 was still taken, the one
    // at 28 dropped.
    assert_eq!(rig.dropped, 1);
    assert_eq!(last_accepted_end, 23 + 9);
    for &(p, state, source) in &states {
        if (5..=last_accepted_end).contains(&p) {
            assert_eq!(
                (state, source),
                (RtState::Executing, ServoSource::FollowChunks),
                "p = {p}: the stored chunks finish"
            );
        }
        if p > last_accepted_end {
            assert_eq!(
                (state, source),
                (RtState::Starved, ServoSource::Hold),
                "p = {p}"
            );
        }
    }
    assert_eq!(rig.life.counters().starvations, 1);
}

#[test]
fn operator_lost_holds_at_once_and_resumes() {
    let mut rig = Rig::new();
    let mut seen = Vec::new();
    for s in 5..300u64 {
        let now = s * DT_NS;
        let p = s / SUB;
        rig.dogs.worker.feed(now);
        rig.dogs
            .drive_heartbeat
            .iter_mut()
            .for_each(|d| d.feed(now));
        // The console is silent from servo tick 100 to 200.
        if !(100..200).contains(&s) {
            rig.dogs.operator.feed(now);
        }
        let chunk_at = (s % SUB == 0 && p % 4 == 0).then(|| p - 1);
        let out = rig.servo(s, chunk_at, false);
        seen.push((s, out.state, out.source));
    }
    for &(s, state, source) in &seen {
        // The last feed at tick 99; stale from tick 125 (104 ms > 100 ms); fresh again at 200.
        let held = (125..200).contains(&s);
        // The first chunk arrives at servo tick 20.
        if s > 20 {
            if held {
                assert_eq!(
                    (state, source),
                    (RtState::Idle, ServoSource::Hold),
                    "s = {s}"
                );
            } else {
                assert_eq!(source, ServoSource::FollowChunks, "s = {s}");
                assert_eq!(state, RtState::Executing, "s = {s}");
            }
        }
    }
}

#[test]
fn drive_feedback_lost_latches_an_estop_until_cleared() {
    let mut rig = Rig::new();
    let mut s = 5;
    let mut step = |rig: &mut Rig, pdo: [bool; 2]| {
        rig.feed_all(s * DT_NS);
        let p = s / SUB;
        let chunk_at = (s % SUB == 0 && p % 4 == 0).then(|| p - 1);
        let r = rig.servo_with(s, chunk_at, false, pdo);
        s += 1;
        r
    };
    for _ in 0..50 {
        step(&mut rig, [true; 2]);
    }
    assert_eq!(rig.life.state(), RtState::Executing);
    // Drive 1 misses 5 cycles (20 ms): e-stop on the fifth.
    for k in 1..=5 {
        let (out, _) = step(&mut rig, [true, false]);
        assert_eq!(out.state == RtState::EStop, k == 5, "k = {k}");
    }
    let (out, _) = step(&mut rig, [true, false]);
    assert_eq!(out.estop_source, EStopSource::FeedbackLost);
    assert_eq!(out.source, ServoSource::QuickStop);
    assert!(!out.drives_enabled);
    // Still lost: the clear is refused.
    assert!(rig.life.command(CommandKind::ClearFault).is_err());
    // Feedback back: still latched until the clear, then Disabled.
    let (out, report) = step(&mut rig, [true, true]);
    assert!(!report.feedback_lost);
    assert_eq!(out.state, RtState::EStop);
    rig.life.command(CommandKind::ClearFault).unwrap();
    let (out, _) = step(&mut rig, [true, true]);
    assert_eq!(out.state, RtState::Disabled);
}
