//! The servo cycle rt-core runs on its real-time thread: one [`Controller::cycle`] per servo
//! tick, over one CiA 402 [`BusMaster`] per arm.
//!
//! ```text
//! watchdogs: last cycle's PDOs, drive heartbeats, operator heartbeat, ml-worker alive signal
//! take operator commands (to the lifecycle) and chunks (to the executor unless the ml-worker
//!   is lost: then the stored chunks finish and the arm holds)
//! lifecycle.tick(drives, executor, safety, homing done) -> state, drives enabled, source
//! command by source: FollowFeedback / QuickStop: the measured position (no limiter);
//!   FollowChunks: the executor's target; Hold: the last command; HomeTrajectory: the home
//!   pose; the last three through limiter.enforce(previous command, its velocity, desired)
//! drive goals: operation enabled while the lifecycle enables the drives, CiA 402 quick stop
//!   (controlword 0x02) in Fault and EStop, power stage off (disable voltage) otherwise
//! write the command to the drives, SYNC, read the feedback until the cycle's deadline
//! hand a snapshot to the bus side at every policy tick (Proprio, Action, status)
//! ```
//!
//! Every command that moves the arms (chunks, teleoperation, holds; not the home trajectory,
//! whose end pose is checked at start-up) goes through the Cartesian checks of
//! [`CartesianGuard`] twice: before the limiter (a command that would leave the workspace or
//! bring the arms closer than the minimum is scaled back or held, and the limiter brakes to it
//! smoothly) and after it (what the braking itself would do). Held commands are counted
//! ([`Snapshot::workspace_holds`], [`Snapshot::arm_distance_holds`]); a limit that cannot be
//! kept any more (an arm outside already, capsules intersecting) is the lifecycle's
//! `limit_unkeepable`. **Handovers**: while chunks are followed, the arm-distance check uses the
//! [`ActionChunk::handover`] flag of the chunk being executed ([`ChunkExecutor::handover`]):
//! the smaller `safety.handover_min_arm_distance` then applies to the pairs of capsules that
//! involve a wrist or tool segment, and only to them (every other pair keeps
//! `safety.min_arm_distance`; the workspace, table, joint and force limits are unchanged). In
//! every other source (hold, teleoperation, homing) the flag is off ([`Snapshot::handover_ticks`]
//! counts the ticks it was on). A gripper whose measured torque reaches its force limit is not closed
//! further. Contact detection runs on the torque feedback while the drives are powered.
//!
//! Action spaces: joint chunks are followed as they are; end-effector chunks
//! ([`Controller::with_task_space`]) are ensembled in task space and turned into joint targets
//! by the bounded IK of [`TaskSpace`]. Teleoperation ([`Controller::with_teleop`]) follows a
//! [`TeleopSource`] instead of chunks, under the same checks.
//!
//! Recovery: `ClearFault` resets faulted drives and, once their fault is gone, clears the latch
//! (one operator command). A drive whose heartbeat was lost is brought back by re-running its
//! bus's CANopen start-up (NMT reset communication, configuration, start; non-blocking steps on
//! this thread, while the arms are quick-stopped), and the latch clears once every drive
//! communicates again; the operator then enables. A bus whose start-up re-run gave up (every
//! attempt failed) is started again by the next `ClearFault`.
//!
//! Hand-off with the non-real-time bus side goes through bounded `std::sync::mpsc::sync_channel`s
//! used with `try_send`/`try_recv` only (preallocated arrays, no locks taken while nobody waits,
//! and the bus side never waits: it polls). Chunks arrive boxed and go back the same way to be
//! freed on the bus side, so the servo thread neither allocates nor frees.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, SyncSender};
use std::time::Instant;

use vca_hw_drivers::can::{BusState, CanTransport};
use vca_hw_drivers::canopen::BusMaster;
use vca_hw_drivers::canopen::cia402::Goal;
use vca_protocol::msg::{ActionChunk, CommandKind, EStopSource, RejectionCounters, RtState};

use crate::capacity::{CHUNK_CAPACITY, DIM_CAPACITY, MAX_AXES, MAX_BUSES, SLOTS};
use crate::cartesian::CartesianGuard;
use crate::chunk::{ChunkExecutor, TemporalEnsembler};
use crate::lifecycle::{
    DriveConditions, ExecutorConditions, Lifecycle, SafetyConditions, ServoSource, TickInput,
};
use crate::safety::Limiter;
use crate::safety::contact::ContactDetector;
use crate::safety::watchdog::SafetyWatchdogs;
use crate::servo_loop::Cycle;
use crate::task_space::TaskSpace;
use crate::teleop::{TeleopSample, TeleopSource};
use vca_hw_drivers::canopen::MasterPhase;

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
    /// The operator's console was heard from within its watchdog timeout.
    pub operator_present: bool,
    /// The ml-worker was heard from within its watchdog timeout.
    pub worker_alive: bool,
    /// Where the servo command came from this tick.
    pub source: ServoSource,
    /// Operator commands the lifecycle refused so far.
    pub commands_refused: u64,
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
    /// Ticks whose command was scaled back or held for the workspace or the table, so far.
    pub workspace_holds: u64,
    /// Ticks whose command was held for the minimum distance between the arms, so far.
    pub arm_distance_holds: u64,
    /// Ticks the arm-distance check ran with the handover minimum (a chunk flagged a
    /// handover), so far.
    pub handover_ticks: u64,
    /// Ticks a gripper was kept from closing further at its force limit, so far.
    pub gripper_force_holds: u64,
    /// Following the teleoperation source instead of chunks.
    pub teleop: bool,
    /// Per bus: the CANopen start-up is being re-run (recovery of a lost drive).
    pub restarting: [bool; MAX_BUSES],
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
    /// The ml-worker's last sign of life, on the hand-off's clock.
    pub worker: WorkerAlive,
}

/// A lock-free "ml-worker alive" signal: the bus side [`WorkerAlive::mark`]s every worker
/// health report, the servo thread [`WorkerAlive::last_ns`] reads the time of the newest one.
/// Both read one clock: ns since the hand-off was made (0: never marked).
#[derive(Debug, Clone)]
pub struct WorkerAlive {
    epoch: Instant,
    last: Arc<AtomicU64>,
}

impl WorkerAlive {
    /// ns since the hand-off was made (at least 1). Real-time safe.
    pub fn now_ns(&self) -> u64 {
        u64::try_from(self.epoch.elapsed().as_nanos())
            .unwrap_or(u64::MAX)
            .max(1)
    }

    /// The ml-worker was heard from now.
    pub fn mark(&self) {
        self.last.store(self.now_ns(), Ordering::Release);
    }

    /// When the ml-worker was last heard from (`None`: never). Real-time safe.
    pub fn last_ns(&self) -> Option<u64> {
        match self.last.load(Ordering::Acquire) {
            0 => None,
            t => Some(t),
        }
    }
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
    /// Mark every ml-worker health report here.
    pub worker: WorkerAlive,
}

/// Both ends of the hand-off channels (allocated here, once).
pub fn handoff() -> (Handoff, BusEnds) {
    let (chunks, chunks_in) = std::sync::mpsc::sync_channel(16);
    let (chunks_back, back_rx) = std::sync::mpsc::sync_channel(32);
    let (commands, commands_in) = std::sync::mpsc::sync_channel(32);
    let (snapshots_out, snapshots) = std::sync::mpsc::sync_channel(256);
    let worker = WorkerAlive {
        epoch: Instant::now(),
        last: Arc::new(AtomicU64::new(0)),
    };
    (
        Handoff {
            chunks_in,
            chunks_back,
            commands_in,
            snapshots_out,
            worker: worker.clone(),
        },
        BusEnds {
            chunks,
            chunks_back: back_rx,
            commands,
            snapshots,
            worker,
        },
    )
}

/// The safety and lifecycle parts of a [`Controller`], built at start-up.
#[derive(Debug, Clone)]
pub struct Supervision {
    /// The state machine (starts in `Init`; the drives must be enabled by an operator command).
    pub lifecycle: Lifecycle,
    /// Drive feedback and heartbeats, ml-worker and operator watchdogs.
    pub watchdogs: SafetyWatchdogs<MAX_AXES>,
    /// Contact detection on the torque feedback.
    pub contact: ContactDetector<MAX_AXES>,
    /// Home pose, per axis (arm by arm: joints, then the gripper).
    pub home: [f64; MAX_AXES],
    /// Homing is done when every axis's command and measured position are within this of the
    /// home pose (rad; grippers: opening)...
    pub home_tolerance: f64,
    /// ...and every axis moves slower than this (rad/s).
    pub rest_speed: f64,
    /// Workspace, table and arm-distance checks.
    pub cartesian: CartesianGuard,
    /// Per axis: the gripper force limit, per mille of rated torque (0: not a gripper, no
    /// limit). At the limit the gripper is not closed further.
    pub gripper_force_permille: [f64; MAX_AXES],
}

/// Ticks a `ClearFault` waits for the drives to come back (faults reset, start-up re-run)
/// before the lifecycle judges it.
const CLEAR_WINDOW_S: f64 = 10.0;

/// A gripper slower than this (strokes/s) counts as stalled for its force limit.
pub const GRIP_STALL_SPEED: f64 = 0.05;

/// Start-up attempts per bus recovery.
const RESTART_ATTEMPTS: u32 = 3;

/// A teleoperation source (boxed: the driver's type is not the controller's).
struct TeleopSlot(Box<dyn TeleopSource>);

impl std::fmt::Debug for TeleopSlot {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("TeleopSource")
    }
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
    supervision: Supervision,
    substeps: u64,
    dt: f64,
    period_ns: u64,
    position: [f64; MAX_AXES],
    velocity: [f64; MAX_AXES],
    statusword: [u16; MAX_AXES],
    torque: [i16; MAX_AXES],
    feedback_ns: [u64; MAX_AXES],
    /// Each axis's feedback PDOs all arrived in the last cycle.
    pdo_received: [bool; MAX_AXES],
    command: [f64; MAX_AXES],
    command_velocity: [f64; MAX_AXES],
    /// The executor's previous target (for the commanded speed).
    last_target: [f64; MAX_AXES],
    state: RtState,
    estop: EStopSource,
    source: ServoSource,
    /// The goal last given to the drives.
    goal: Goal,
    contact_armed: bool,
    operator_present: bool,
    worker_alive: bool,
    handoff: Handoff,
    /// End-effector action space: the IK (None: joint positions).
    task_space: Option<TaskSpace>,
    /// The teleoperation source, if any.
    teleop: Option<TeleopSlot>,
    /// Oldest teleoperation sample followed.
    teleop_max_age: std::time::Duration,
    /// Following teleoperation instead of chunks.
    teleop_mode: bool,
    /// Newest teleoperation sample.
    teleop_last: Option<TeleopSample>,
    /// The last tick's Cartesian checks found a limit that cannot be kept.
    limit_unkeepable: bool,
    workspace_holds: u64,
    arm_distance_holds: u64,
    handover_ticks: u64,
    gripper_force_holds: u64,
    /// Ticks left for a pending `ClearFault` (0: none pending).
    clear_pending: u32,
    /// Per bus: start-up attempts left while its start-up is re-run (0: not restarting).
    restarting: [u32; MAX_BUSES],
}

impl<T: CanTransport> Controller<T> {
    /// A controller over started-up `masters` (in arm order), following the measured positions
    /// until the lifecycle enables the drives. `limiter` covers the first `axes` entries (the
    /// rest never move); `substeps` servo ticks per policy tick at `period_ns` each.
    pub fn new(
        masters: Vec<BusMaster<T>>,
        executor: Executor,
        limiter: Limiter<MAX_AXES>,
        supervision: Supervision,
        substeps: u32,
        period_ns: u64,
        handoff: Handoff,
    ) -> Self {
        let axes_per_bus: Vec<usize> = masters.iter().map(|m| m.axes().len()).collect();
        let axes = axes_per_bus.iter().sum::<usize>().min(MAX_AXES);
        let state = supervision.lifecycle.state();
        let mut c = Controller {
            masters,
            axes_per_bus,
            axes,
            executor,
            limiter,
            supervision,
            substeps: u64::from(substeps.max(1)),
            dt: period_ns as f64 * 1e-9,
            period_ns,
            position: [0.0; MAX_AXES],
            velocity: [0.0; MAX_AXES],
            statusword: [0; MAX_AXES],
            torque: [0; MAX_AXES],
            feedback_ns: [0; MAX_AXES],
            pdo_received: [true; MAX_AXES],
            command: [0.0; MAX_AXES],
            command_velocity: [0.0; MAX_AXES],
            last_target: [0.0; MAX_AXES],
            state,
            estop: EStopSource::None,
            source: ServoSource::FollowFeedback,
            // What the masters' start-up left the drives at.
            goal: Goal::OperationEnabled,
            contact_armed: false,
            operator_present: false,
            worker_alive: false,
            handoff,
            task_space: None,
            teleop: None,
            teleop_max_age: std::time::Duration::from_millis(100),
            teleop_mode: false,
            teleop_last: None,
            limit_unkeepable: false,
            workspace_holds: 0,
            arm_distance_holds: 0,
            handover_ticks: 0,
            gripper_force_holds: 0,
            clear_pending: 0,
            restarting: [0; MAX_BUSES],
        };
        c.supervision.contact.disarm();
        c.read_positions();
        c.command = c.position;
        c.last_target = c.position;
        c.sync_executor();
        c
    }

    /// Chunks are end-effector poses (10 values per arm), turned into joint targets by
    /// `task_space`'s IK. Set before the loop starts.
    pub fn with_task_space(mut self, task_space: TaskSpace) -> Self {
        self.task_space = Some(task_space);
        self.sync_executor();
        self
    }

    /// A teleoperation source, followed (samples up to `max_age` old) after a `FollowTeleop`
    /// command, or from the start when `start_in_teleop`. Set before the loop starts.
    pub fn with_teleop(
        mut self,
        source: Box<dyn TeleopSource>,
        max_age: std::time::Duration,
        start_in_teleop: bool,
    ) -> Self {
        self.teleop = Some(TeleopSlot(source));
        self.teleop_max_age = max_age;
        self.teleop_mode = start_in_teleop;
        self
    }

    /// Whether teleoperation is followed (instead of chunks).
    pub fn teleop_mode(&self) -> bool {
        self.teleop_mode
    }

    /// Tells the executor where the command is (in its action space), so that chunks that
    /// resume blend in from there. Real-time safe.
    fn sync_executor(&mut self) {
        match &self.task_space {
            Some(ts) => {
                let mut a = [0.0; DIM_CAPACITY];
                let n = ts.to_actions(&self.command, &mut a);
                self.executor.set_command(&a[..n]);
            }
            // (A joint-space executor; an end-effector one is set by `with_task_space`.)
            None if self.executor.dim() == self.axes => {
                self.executor.set_command(&self.command[..self.axes]);
            }
            None => {}
        }
    }

    /// Number of axes.
    pub fn axes(&self) -> usize {
        self.axes
    }

    /// The current state.
    pub fn state(&self) -> RtState {
        self.state
    }

    /// The lifecycle (counters, latched e-stop source).
    pub fn lifecycle(&self) -> &Lifecycle {
        &self.supervision.lifecycle
    }

    fn read_positions(&mut self) {
        let mut i = 0;
        for (b, m) in self.masters.iter().enumerate() {
            // A bus re-running its start-up reports what its drives send while they are being
            // configured (a reset drive's position reads 0 on the simulated drives): its axes
            // keep their last cyclic feedback until it is operational again.
            if b < MAX_BUSES && self.restarting[b] > 0 {
                i += m.axes().len();
                continue;
            }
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
            CommandKind::FollowTeleop | CommandKind::FollowPolicy => {
                let teleop = c == CommandKind::FollowTeleop && self.teleop.is_some();
                if teleop != self.teleop_mode {
                    // No replay of the other mode's plan when switching back.
                    self.executor.clear();
                    self.teleop_last = None;
                    self.teleop_mode = teleop;
                }
                let _ = self.supervision.lifecycle.command(c);
                return;
            }
            CommandKind::ClearFault if matches!(self.state, RtState::Fault | RtState::EStop) => {
                // A faulted drive needs a fault reset, a lost one its start-up again (explicit
                // operator decisions); the lifecycle judges the clear once they are back. A bus
                // whose earlier start-up re-run gave up (all attempts failed: its master is not
                // operational, no PDO flows, and the failed start-up cleared the axes' lost
                // flags) is started again too: otherwise its FeedbackLost stays present and the
                // e-stop latched however often the operator clears.
                let mut waiting = false;
                for (b, m) in self.masters.iter_mut().enumerate() {
                    let mut lost = m.phase() != MasterPhase::Operational;
                    for i in 0..m.axes().len() {
                        let a = &m.axes()[i];
                        lost |= a.is_lost();
                        if a.feedback().state.is_some_and(|s| s.is_fault()) {
                            m.recover(i);
                            waiting = true;
                        }
                    }
                    if lost && b < MAX_BUSES && self.restarting[b] == 0 {
                        m.restart();
                        self.restarting[b] = RESTART_ATTEMPTS;
                    }
                    waiting |= lost;
                }
                if waiting {
                    self.clear_pending = (CLEAR_WINDOW_S / self.dt).ceil().max(1.0) as u32;
                    return;
                }
            }
            _ => {}
        }
        // Refusals are counted (and reported) by the lifecycle.
        let _ = self.supervision.lifecycle.command(c);
    }

    /// The drives a pending `ClearFault` waits for are back.
    fn drives_back(&self, d: &DriveConditions) -> bool {
        !d.any_fault
            && !d.feedback_lost
            && !d.bus_off
            && d.communicating
            && self.restarting.iter().all(|&r| r == 0)
            && self
                .masters
                .iter()
                .all(|m| m.axes().iter().all(|a| !a.is_lost()))
    }

    /// A gripper stalled at its force limit (holding an object: torque at the limit, slower
    /// than [`GRIP_STALL_SPEED`]) is not closed further (opening `[0, 1]`, 0 closed). While it
    /// moves freely its torque is the stroke's own acceleration, not a grip force.
    fn limit_grip(&mut self, desired: &mut [f64; MAX_AXES]) {
        for (i, d) in desired.iter_mut().enumerate().take(self.axes) {
            let limit = self.supervision.gripper_force_permille[i];
            if limit > 0.0
                && f64::from(self.torque[i]).abs() >= limit
                && self.velocity[i].abs() < GRIP_STALL_SPEED
                && *d < self.command[i]
            {
                *d = self.command[i];
                self.gripper_force_holds += 1;
            }
        }
    }

    /// The lifecycle's view of the drives.
    fn drive_conditions(&self, communicating: bool, feedback_lost: bool) -> DriveConditions {
        let mut all_enabled = true;
        let mut any_fault = false;
        for m in &self.masters {
            for a in m.axes() {
                all_enabled &= a.is_enabled();
                any_fault |= a.feedback().state.is_some_and(|s| s.is_fault());
            }
        }
        let bus_off = self
            .masters
            .iter()
            .any(|m| m.transport().bus_state() == BusState::BusOff);
        DriveConditions {
            communicating,
            all_enabled,
            any_fault,
            feedback_lost,
            bus_off,
        }
    }

    fn homing_done(&self) -> bool {
        let s = &self.supervision;
        (0..self.axes).all(|i| {
            (self.command[i] - s.home[i]).abs() <= s.home_tolerance
                && (self.position[i] - s.home[i]).abs() <= s.home_tolerance
                && self.command_velocity[i].abs() <= s.rest_speed
                && self.velocity[i].abs() <= s.rest_speed
        })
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
        let life = self.supervision.lifecycle.counters();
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
            operator_present: self.operator_present,
            worker_alive: self.worker_alive,
            source: self.source,
            commands_refused: life.refused_total(),
            rejected: self.executor.rejections(),
            chunks_accepted: self.executor.counters().accepted,
            chunk_latency_ticks: status.last_latency_ticks,
            chunk_age_ticks: self.executor.chunk_age(tick / self.substeps),
            starvation_events: life.starvations,
            limit_interventions: counters.interventions,
            feedback_expected: expected,
            feedback_received: received,
            workspace_holds: self.workspace_holds,
            arm_distance_holds: self.arm_distance_holds,
            handover_ticks: self.handover_ticks,
            gripper_force_holds: self.gripper_force_holds,
            teleop: self.teleop_mode,
            restarting: {
                let mut r = [false; MAX_BUSES];
                for (o, &left) in r.iter_mut().zip(&self.restarting) {
                    *o = left > 0;
                }
                r
            },
        }
    }
}

impl<T: CanTransport> Cycle for Controller<T> {
    fn cycle(&mut self, tick: u64, now_ns: u64) -> bool {
        let policy_tick = tick / self.substeps;
        let axes = self.axes;
        // The watchdogs' clock: the hand-off's (the ml-worker signal is stamped on it).
        let now = self.handoff.worker.now_ns();

        // Watchdogs: the last cycle's PDOs, the drives' heartbeats (the masters' consumers).
        let mut i = 0;
        for m in &self.masters {
            for a in m.axes() {
                if i < MAX_AXES && !a.is_lost() {
                    self.supervision.watchdogs.drive_heartbeat[i].feed(now);
                }
                i += 1;
            }
        }
        for d in self.supervision.watchdogs.drive_heartbeat[axes..].iter_mut() {
            d.feed(now);
        }
        if let Some(t) = self.handoff.worker.last_ns() {
            self.supervision.watchdogs.worker.feed(t);
        }
        // Bounded: the channel holds at most 32 commands. Any command is the operator's sign
        // of presence (the console sends heartbeats between the others).
        while let Ok(c) = self.handoff.commands_in.try_recv() {
            self.supervision.watchdogs.operator.feed(now);
            self.on_command(c);
        }
        let report = self.supervision.watchdogs.tick(now, &self.pdo_received);
        self.operator_present = report.operator_present;
        self.worker_alive = report.worker_alive;

        // Chunks (at most 16): taken while following, unless the ml-worker is lost (then the
        // stored ones finish and the arm holds).
        let taking = !report.finish_then_hold
            && !self.teleop_mode
            && matches!(
                self.state,
                RtState::Idle | RtState::Executing | RtState::Starved
            );
        while let Ok(chunk) = self.handoff.chunks_in.try_recv() {
            if taking {
                // Rejections are counted by the executor.
                let _ = self.executor.on_chunk(&chunk, policy_tick);
            }
            // Back to the bus side to be freed there. Its queue holds twice the inbound one, so
            // it is never full while the bus side drains it; if it were, the box would be freed
            // here rather than leaked.
            let _ = self.handoff.chunks_back.try_send(chunk);
        }

        // The executor's target and commanded speed.
        let mut target = self.command;
        let covers = if self.teleop_mode {
            if let Some(s) = self.teleop.as_mut().and_then(|t| t.0.latest()) {
                self.teleop_last = Some(s);
            }
            match self.teleop_last {
                Some(s) if s.stamp.elapsed() <= self.teleop_max_age && s.axes >= axes => {
                    target[..axes].copy_from_slice(&s.positions[..axes]);
                    true
                }
                _ => false,
            }
        } else {
            match self.executor.target(tick) {
                Some(t) => {
                    match self.task_space.as_mut() {
                        Some(ts) => {
                            let dim = ts.dim().min(t.len());
                            let mut joints = [0.0; MAX_AXES];
                            ts.to_joints(&t[..dim], &self.command, &mut joints);
                            target[..axes].copy_from_slice(&joints[..axes]);
                        }
                        None => target[..axes].copy_from_slice(&t[..axes]),
                    }
                    true
                }
                None => false,
            }
        };
        let mut speed = 0.0f64;
        if covers {
            for (t, l) in target.iter().zip(&self.last_target).take(axes) {
                let v = (t - l).abs() / self.dt;
                // NaN counts as motion.
                speed = if v.is_nan() { v } else { speed.max(v) };
            }
            self.last_target = target;
        } else {
            self.last_target = self.command;
        }

        // Contact detection on the torque feedback while the drives are powered.
        let powered = matches!(
            self.state,
            RtState::Idle | RtState::Executing | RtState::Starved | RtState::Homing
        );
        let contact = if powered {
            if !self.contact_armed {
                self.supervision.contact.rearm();
                self.contact_armed = true;
            }
            let mut torque = [0.0; MAX_AXES];
            for (t, &m) in torque.iter_mut().zip(&self.torque).take(axes) {
                *t = f64::from(m);
            }
            self.supervision
                .contact
                .update(&torque, &self.velocity)
                .contact
        } else {
            if self.contact_armed {
                self.supervision.contact.disarm();
                self.contact_armed = false;
            }
            false
        };

        let input = TickInput {
            drives: self.drive_conditions(report.communicating, report.feedback_lost),
            executor: ExecutorConditions {
                chunk_covers_tick: covers,
                commanded_speed: speed,
            },
            safety: SafetyConditions {
                contact,
                hold: report.hold,
                limit_unkeepable: self.limit_unkeepable,
                ..SafetyConditions::default()
            },
            homing_done: self.homing_done(),
        };
        let out = self.supervision.lifecycle.tick(&input);
        if self.clear_pending > 0 {
            // Judged against this tick's conditions: the transition shows next tick.
            self.clear_pending -= 1;
            if self.drives_back(&input.drives) || self.clear_pending == 0 {
                self.clear_pending = 0;
                let _ = self.supervision.lifecycle.command(CommandKind::ClearFault);
            }
        }
        if out.state != self.state
            && !matches!(
                out.state,
                RtState::Idle | RtState::Executing | RtState::Starved
            )
        {
            // Leaving the following states: no replay of the plan from before.
            self.executor.clear();
        }
        self.state = out.state;
        self.estop = out.estop_source;
        self.source = out.source;

        // The command, by source.
        let desired = match out.source {
            ServoSource::FollowFeedback | ServoSource::QuickStop => None,
            ServoSource::FollowChunks => Some(target),
            ServoSource::Hold => Some(self.command),
            ServoSource::HomeTrajectory => {
                let mut h = self.command;
                h[..axes].copy_from_slice(&self.supervision.home[..axes]);
                Some(h)
            }
        };
        match desired {
            Some(mut d) => {
                let checked = out.source != ServoSource::HomeTrajectory;
                let (mut ws_held, mut dist_held, mut unkeepable) = (false, false, false);
                if checked {
                    self.limit_grip(&mut d);
                }
                // The handover minimum only while a flagged chunk is being executed.
                let handover = out.source == ServoSource::FollowChunks
                    && !self.teleop_mode
                    && self.executor.handover();
                self.supervision.cartesian.set_handover(handover);
                self.handover_ticks += u64::from(handover);
                if out.source == ServoSource::FollowChunks {
                    // Before the limiter: a command that would leave the workspace or bring
                    // the arms too close becomes a hold the limiter brakes to smoothly.
                    let o = self.supervision.cartesian.enforce(&self.command, &d);
                    d = o.command;
                    ws_held |= o.workspace_held;
                    dist_held |= o.distance_held;
                }
                let mut limited =
                    self.limiter
                        .enforce(&self.command, &self.command_velocity, &d, self.dt);
                if checked {
                    // After it: the braking must not leave the workspace either.
                    let o = self.supervision.cartesian.enforce(&self.command, &limited);
                    limited = o.command;
                    ws_held |= o.workspace_held;
                    dist_held |= o.distance_held;
                    unkeepable |= o.unkeepable;
                }
                self.workspace_holds += u64::from(ws_held);
                self.arm_distance_holds += u64::from(dist_held);
                self.limit_unkeepable = unkeepable;
                for ((v, l), c) in self
                    .command_velocity
                    .iter_mut()
                    .zip(&limited)
                    .zip(&self.command)
                    .take(axes)
                {
                    *v = (l - c) / self.dt;
                }
                self.command = limited;
            }
            None => {
                self.limit_unkeepable = false;
                // Drives off or quick-stopping: the command tracks the measured position, so
                // that enabling again never jumps.
                self.command[..axes].copy_from_slice(&self.position[..axes]);
                self.command_velocity = [0.0; MAX_AXES];
            }
        }
        if out.source != ServoSource::FollowChunks || self.teleop_mode {
            // Chunks that resume blend in from the current command.
            self.sync_executor();
        }

        // The drives' goal: quick stop in Fault and EStop, powered while the lifecycle says so.
        let goal = if out.source == ServoSource::QuickStop {
            Goal::QuickStop
        } else if out.drives_enabled {
            Goal::OperationEnabled
        } else {
            Goal::Disabled
        };
        if goal != self.goal {
            for m in &mut self.masters {
                m.set_goal(goal);
            }
            self.goal = goal;
        }

        let mut first = 0;
        for (b, (m, &n)) in self.masters.iter_mut().zip(&self.axes_per_bus).enumerate() {
            let end = (first + n).min(MAX_AXES);
            if b < MAX_BUSES && self.restarting[b] > 0 {
                // Re-running the bus's start-up (non-blocking steps): no cyclic exchange.
                match m.step_startup() {
                    Ok(MasterPhase::Operational) => {
                        self.restarting[b] = 0;
                        // The start-up leaves the drives enabled: back to the current goal.
                        m.set_goal(self.goal);
                    }
                    Ok(_) => {}
                    Err(_) => {
                        self.restarting[b] -= 1;
                        if self.restarting[b] > 0 {
                            m.restart();
                        }
                    }
                }
            } else {
                let _ = m.write_targets(&self.command[first..end]);
                let _ = m.send_sync();
            }
            first = end;
        }
        let mut first = 0;
        for (b, (m, &n)) in self.masters.iter_mut().zip(&self.axes_per_bus).enumerate() {
            if b < MAX_BUSES && self.restarting[b] > 0 {
                for got in &mut self.pdo_received[first..(first + n).min(MAX_AXES)] {
                    *got = false;
                }
                first = (first + n).min(MAX_AXES);
                continue;
            }
            // The master's own clock (its epoch differs from the loop's).
            let deadline = m.now_ns() + self.period_ns * 3 / 4;
            let complete = match m.read_feedback(deadline) {
                Ok(r) => r.complete,
                Err(_) => 0,
            };
            for (k, got) in self.pdo_received[first..(first + n).min(MAX_AXES)]
                .iter_mut()
                .enumerate()
            {
                *got = complete & (1 << k) != 0;
            }
            first = (first + n).min(MAX_AXES);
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
