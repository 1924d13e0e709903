//! The servo cycle rt-core runs on its real-time thread: one [`Controller::cycle`] per servo
//! tick, over one CiA 402 [`BusMaster`] per arm.
//!
//! ```text
//! take operator commands and chunks handed over by the bus side (bounded, non-blocking)
//! target  = executor.target(tick)   (chunks, ensembled, interpolated)   or hold when starved
//! command = limiter.enforce(previous command, its velocity, target)     (every source)
//! write the command to the drives, SYNC, read the feedback until the cycle's deadline
//! hand a snapshot to the bus side at every policy tick (Proprio, Action, status)
//! ```
//!
//! Hand-off with the non-real-time bus side goes through bounded `std::sync::mpsc::sync_channel`s
//! used with `try_send`/`try_recv` only (preallocated arrays, no locks taken while nobody waits,
//! and the bus side never waits: it polls). Chunks arrive boxed and go back the same way to be
//! freed on the bus side, so the servo thread neither allocates nor frees.

use std::sync::mpsc::{Receiver, SyncSender};

use vca_hw_drivers::can::{BusState, CanTransport};
use vca_hw_drivers::canopen::BusMaster;
use vca_protocol::msg::{ActionChunk, CommandKind, EStopSource, RejectionCounters, RtState};

use crate::chunk::{ChunkExecutor, TemporalEnsembler};
use crate::safety::Limiter;
use crate::servo_loop::Cycle;

/// Most axes rt-core drives (two arms of up to 7 joints and a gripper each).
pub const MAX_AXES: usize = 16;
/// Longest chunk kept.
pub const CHUNK_CAPACITY: usize = 128;
/// Largest action dimension kept.
pub const DIM_CAPACITY: usize = 32;
/// Most CAN buses.
pub const MAX_BUSES: usize = 4;
/// Chunk slots (ACT with a chunk every policy tick keeps up to its chunk length).
pub const SLOTS: usize = 128;

/// The executor rt-core uses.
pub type Executor = ChunkExecutor<TemporalEnsembler, CHUNK_CAPACITY, DIM_CAPACITY, SLOTS>;

/// What the servo thread hands the bus side at every policy tick. Plain data, `Copy`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Snapshot {
    /// Servo tick.
    pub servo_tick: u64,
    /// Policy tick (`servo_tick / substeps`): the `t_obs` of the Proprio built from this.
    pub policy_tick: u64,
    /// Monotonic wake time of the tick, ns.
    pub now_ns: u64,
    /// Axes used (arm by arm: joints, then the gripper).
    pub axes: usize,
    /// Measured positions, rad (grippers: [0, 1]).
    pub position: [f64; MAX_AXES],
    /// Measured velocities, rad/s.
    pub velocity: [f64; MAX_AXES],
    /// Commands sent this tick, rad (grippers: [0, 1]).
    pub command: [f64; MAX_AXES],
    /// Last CiA 402 statusword of each axis.
    pub statusword: [u16; MAX_AXES],
    /// Each axis is in "operation enabled".
    pub enabled: [bool; MAX_AXES],
    /// Each axis reports a fault.
    pub fault: [bool; MAX_AXES],
    /// Measured torque, per mille of rated.
    pub torque_permille: [i16; MAX_AXES],
    /// Age of each axis's newest position feedback, ns.
    pub feedback_age_ns: [u64; MAX_AXES],
    /// Buses used.
    pub buses: usize,
    /// Per bus: cycles, feedback frames expected, received, lost (since start).
    pub bus_feedback: [[u64; 4]; MAX_BUSES],
    /// Per bus: the controller is bus-off.
    pub bus_off: [bool; MAX_BUSES],
    /// State.
    pub state: RtState,
    /// What latched the e-stop, if anything.
    pub estop: EStopSource,
    /// Chunks rejected so far, by reason.
    pub rejected: RejectionCounters,
    /// Chunks accepted so far.
    pub chunks_accepted: u64,
    /// Latency of the newest accepted chunk, policy ticks.
    pub chunk_latency_ticks: Option<u64>,
    /// Age of the newest accepted chunk, policy ticks.
    pub chunk_age_ticks: Option<u64>,
    /// Transitions into starvation so far.
    pub starvation_events: u64,
    /// Commands the limiter changed so far.
    pub limit_interventions: u64,
    /// Feedback frames expected and received so far, all buses.
    pub feedback_expected: u64,
    /// Feedback frames received so far.
    pub feedback_received: u64,
}

/// The channels between the servo thread and the bus side.
#[derive(Debug)]
pub struct Handoff {
    /// Chunks from the bus side.
    pub chunks_in: Receiver<Box<ActionChunk>>,
    /// Chunks back to the bus side, to be freed there.
    pub chunks_back: SyncSender<Box<ActionChunk>>,
    /// Operator commands from the bus side.
    pub commands_in: Receiver<CommandKind>,
    /// Snapshots to the bus side.
    pub snapshots_out: SyncSender<Snapshot>,
}

/// The bus side's ends of a [`Handoff`].
#[derive(Debug)]
pub struct BusEnds {
    /// Send chunks here (`try_send`: when full, the chunk is dropped and counted there).
    pub chunks: SyncSender<Box<ActionChunk>>,
    /// Chunks coming back, to free.
    pub chunks_back: Receiver<Box<ActionChunk>>,
    /// Send operator commands here.
    pub commands: SyncSender<CommandKind>,
    /// Snapshots from the servo thread.
    pub snapshots: Receiver<Snapshot>,
}

/// Both ends of the hand-off channels (allocated here, once).
pub fn handoff() -> (Handoff, BusEnds) {
    let (chunks, chunks_in) = std::sync::mpsc::sync_channel(16);
    let (chunks_back, back_rx) = std::sync::mpsc::sync_channel(32);
    let (commands, commands_in) = std::sync::mpsc::sync_channel(32);
    let (snapshots_out, snapshots) = std::sync::mpsc::sync_channel(256);
    (
        Handoff {
            chunks_in,
            chunks_back,
            commands_in,
            snapshots_out,
        },
        BusEnds {
            chunks,
            chunks_back: back_rx,
            commands,
            snapshots,
        },
    )
}

/// The servo cycle over `T`-transport buses.
#[derive(Debug)]
pub struct Controller<T: CanTransport> {
    masters: Vec<BusMaster<T>>,
    /// Axes of each master, in order (arm by arm).
    axes_per_bus: Vec<usize>,
    axes: usize,
    executor: Executor,
    limiter: Limiter<MAX_AXES>,
    substeps: u64,
    dt: f64,
    period_ns: u64,
    position: [f64; MAX_AXES],
    velocity: [f64; MAX_AXES],
    statusword: [u16; MAX_AXES],
    torque: [i16; MAX_AXES],
    feedback_ns: [u64; MAX_AXES],
    command: [f64; MAX_AXES],
    command_velocity: [f64; MAX_AXES],
    state: RtState,
    estop: EStopSource,
    was_starved: bool,
    starvation_events: u64,
    handoff: Handoff,
}

impl<T: CanTransport> Controller<T> {
    /// A controller over started-up `masters` (in arm order), holding the measured positions.
    /// `limiter` covers the first `axes` entries (the rest never move); `substeps` servo ticks
    /// per policy tick at `period_ns` each.
    pub fn new(
        masters: Vec<BusMaster<T>>,
        executor: Executor,
        limiter: Limiter<MAX_AXES>,
        substeps: u32,
        period_ns: u64,
        handoff: Handoff,
    ) -> Self {
        let axes_per_bus: Vec<usize> = masters.iter().map(|m| m.axes().len()).collect();
        let axes = axes_per_bus.iter().sum::<usize>().min(MAX_AXES);
        let mut c = Controller {
            masters,
            axes_per_bus,
            axes,
            executor,
            limiter,
            substeps: u64::from(substeps.max(1)),
            dt: period_ns as f64 * 1e-9,
            period_ns,
            position: [0.0; MAX_AXES],
            velocity: [0.0; MAX_AXES],
            statusword: [0; MAX_AXES],
            torque: [0; MAX_AXES],
            feedback_ns: [0; MAX_AXES],
            command: [0.0; MAX_AXES],
            command_velocity: [0.0; MAX_AXES],
            state: RtState::Idle,
            estop: EStopSource::None,
            was_starved: false,
            starvation_events: 0,
            handoff,
        };
        c.read_positions();
        c.command = c.position;
        c.executor.set_command(&c.position[..c.axes]);
        c
    }

    /// Number of axes.
    pub fn axes(&self) -> usize {
        self.axes
    }

    /// The current state.
    pub fn state(&self) -> RtState {
        self.state
    }

    fn read_positions(&mut self) {
        let mut i = 0;
        for m in &self.masters {
            for a in m.axes() {
                if i < MAX_AXES {
                    let f = a.feedback();
                    self.position[i] = f.position;
                    self.velocity[i] = f.velocity;
                    self.statusword[i] = f.statusword;
                    self.torque[i] = f.torque_permille;
                    self.feedback_ns[i] = m.now_ns().saturating_sub(f.tpdo1_ns);
                }
                i += 1;
            }
        }
    }

    fn on_command(&mut self, c: CommandKind) {
        match c {
            CommandKind::EStop => {
                self.state = RtState::EStop;
                self.estop = EStopSource::Operator;
            }
            CommandKind::ClearFault if self.state == RtState::EStop => {
                self.state = RtState::Idle;
                self.estop = EStopSource::None;
                // Restart from where the arm is: no replay of the plan from before the e-stop.
                self.executor.clear();
                self.executor.set_command(&self.command[..self.axes]);
            }
            CommandKind::Disable if self.state != RtState::EStop => self.state = RtState::Disabled,
            CommandKind::Enable if self.state == RtState::Disabled => {
                self.state = RtState::Idle;
                self.executor.clear();
                self.executor.set_command(&self.command[..self.axes]);
            }
            _ => {}
        }
    }

    fn snapshot(&self, tick: u64, now_ns: u64) -> Snapshot {
        let status = self.executor.status();
        let (mut expected, mut received) = (0, 0);
        let mut bus_feedback = [[0u64; 4]; MAX_BUSES];
        let mut bus_off = [false; MAX_BUSES];
        for (b, m) in self.masters.iter().enumerate() {
            let s = m.stats();
            expected += s.expected;
            received += s.received;
            if b < MAX_BUSES {
                bus_feedback[b] = [s.cycles, s.expected, s.received, s.lost];
                bus_off[b] = m.transport().bus_state() == BusState::BusOff;
            }
        }
        let mut enabled = [false; MAX_AXES];
        let mut fault = [false; MAX_AXES];
        for i in 0..self.axes {
            // CiA 402 masks: operation enabled 0x6F/0x27, fault 0x4F/0x08.
            enabled[i] = self.statusword[i] & 0x6F == 0x27;
            fault[i] = self.statusword[i] & 0x4F == 0x08;
        }
        let counters = self.limiter.counters();
        Snapshot {
            servo_tick: tick,
            policy_tick: tick / self.substeps,
            now_ns,
            axes: self.axes,
            position: self.position,
            velocity: self.velocity,
            command: self.command,
            statusword: self.statusword,
            enabled,
            fault,
            torque_permille: self.torque,
            feedback_age_ns: self.feedback_ns,
            buses: self.masters.len().min(MAX_BUSES),
            bus_feedback,
            bus_off,
            state: self.state,
            estop: self.estop,
            rejected: self.executor.rejections(),
            chunks_accepted: self.executor.counters().accepted,
            chunk_latency_ticks: status.last_latency_ticks,
            chunk_age_ticks: self.executor.chunk_age(tick / self.substeps),
            starvation_events: self.starvation_events,
            limit_interventions: counters.interventions,
            feedback_expected: expected,
            feedback_received: received,
        }
    }
}

impl<T: CanTransport> Cycle for Controller<T> {
    fn cycle(&mut self, tick: u64, now_ns: u64) -> bool {
        let policy_tick = tick / self.substeps;
        // Bounded: the channels hold at most 32 commands and 16 chunks.
        while let Ok(c) = self.handoff.commands_in.try_recv() {
            self.on_command(c);
        }
        while let Ok(chunk) = self.handoff.chunks_in.try_recv() {
            if matches!(
                self.state,
                RtState::Idle | RtState::Executing | RtState::Starved
            ) {
                // Rejections are counted by the executor.
                let _ = self.executor.on_chunk(&chunk, policy_tick);
            }
            // Back to the bus side to be freed there. Its queue holds twice the inbound one, so
            // it is never full while the bus side drains it; if it were, the box would be freed
            // here rather than leaked.
            let _ = self.handoff.chunks_back.try_send(chunk);
        }

        let mut desired = self.command;
        let following = matches!(
            self.state,
            RtState::Idle | RtState::Executing | RtState::Starved
        );
        if following {
            match self.executor.target(tick) {
                Some(t) => {
                    desired[..self.axes].copy_from_slice(&t[..self.axes]);
                    self.was_starved = false;
                }
                None => {
                    desired[..self.axes].copy_from_slice(&self.executor.held()[..self.axes]);
                    if !self.was_starved && self.state == RtState::Executing {
                        self.starvation_events += 1;
                    }
                    self.was_starved = true;
                }
            }
        }
        // E-stop and disabled: hold the last command (the limiter brakes to rest).
        let limited =
            self.limiter
                .enforce(&self.command, &self.command_velocity, &desired, self.dt);
        let mut moving = false;
        for ((v, l), c) in self
            .command_velocity
            .iter_mut()
            .zip(&limited)
            .zip(&self.command)
            .take(self.axes)
        {
            *v = (l - c) / self.dt;
            moving |= v.abs() > 1e-3;
        }
        self.command = limited;
        if following {
            self.state = if self.was_starved && self.executor.counters().accepted > 0 && moving {
                RtState::Starved
            } else if moving {
                RtState::Executing
            } else {
                RtState::Idle
            };
        }

        let mut first = 0;
        for (m, &n) in self.masters.iter_mut().zip(&self.axes_per_bus) {
            let end = (first + n).min(MAX_AXES);
            let _ = m.write_targets(&self.command[first..end]);
            let _ = m.send_sync();
            first = end;
        }
        for m in &mut self.masters {
            // The master's own clock (its epoch differs from the loop's).
            let deadline = m.now_ns() + self.period_ns * 3 / 4;
            let _ = m.read_feedback(deadline);
        }
        self.read_positions();

        if tick % self.substeps == 0 {
            let _ = self
                .handoff
                .snapshots_out
                .try_send(self.snapshot(tick, now_ns));
        }
        true
    }
}
