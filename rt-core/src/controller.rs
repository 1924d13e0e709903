//! The servo cycle rt-core runs on its real-time thread: one [`Controller::cycle`] per servo
//! tick over one CiA 402 [`BusMaster`] per arm, under the [`Lifecycle`], which decides every
//! tick whether the drives are powered and where the command comes from (chunks, teleoperation,
//! a hold, the home trajectory, or the measured position).
//!
//! Safety invariants the cycle keeps:
//! - Every command that moves the arms goes through [`chain::enforce`]: the joint limiter
//!   always, the Cartesian checks of [`crate::cartesian::CartesianGuard`] (workspace, table, arm distance) too
//!   except on the home trajectory, whose end pose is checked at start-up. A limit that cannot
//!   be kept any more is the lifecycle's `limit_unkeepable` (an e-stop).
//! - With the drives off or quick-stopping the command tracks the measured position, so that
//!   enabling again never jumps.
//! - A lost ml-worker delivers no new chunk (the stored ones finish, then the arm holds); a
//!   silent operator holds the arms.
//! - The smaller handover distance applies only while a chunk flagged as a handover
//!   ([`vca_protocol::msg::ActionChunk::handover`]) is executed, or under teleoperation between
//!   the operator's `HandoverBegin` and `HandoverEnd` (and until the arms stop following), and
//!   only to the wrists and tools.
//! - A gripper stalled at its force limit is not closed further.
//! - The cycle allocates, frees and locks nothing (`tests/controller_no_alloc.rs`), and reads
//!   time from one clock, the hand-off's ([`Handoff::now_ns`]).
//!
//! Where to read next: the phases of [`Controller::cycle`]; [`crate::lifecycle`] for states and
//! command sources; [`crate::safety::chain`] for the checks; [`crate::handoff`] for the bus
//! side; [`crate::assemble`] for how `vca-rt` builds a controller from its config.

use vca_hw_drivers::can::{BusState, CanTransport};
use vca_hw_drivers::canopen::BusMaster;
use vca_hw_drivers::canopen::MasterPhase;
use vca_hw_drivers::canopen::cia402::Goal;
use vca_protocol::msg::{CommandKind, EStopSource, RtState};

use crate::capacity::{DIM_CAPACITY, MAX_AXES, MAX_BUSES};
use crate::chunk::Executor;
use crate::handoff::Handoff;
use crate::lifecycle::{
    DriveConditions, ExecutorConditions, Lifecycle, SafetyConditions, ServoSource, TickInput,
    TickOutput,
};
use crate::safety::Limiter;
use crate::safety::chain::{self, Checks};
use crate::safety::watchdog::WatchdogReport;
use crate::servo_loop::Cycle;
use crate::snapshot::ServoSnapshot;
use crate::supervision::Supervision;
use crate::task_space::TaskSpace;
use crate::teleop::{TeleopSample, TeleopSource};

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
    /// The operator's handover under teleoperation (`HandoverBegin` .. `HandoverEnd`); what a
    /// chunk's flag is while following the policy.
    teleop_handover: bool,
    /// The last tick's Cartesian checks found a limit that cannot be kept.
    limit_unkeepable: bool,
    workspace_holds: u64,
    arm_distance_holds: u64,
    handover_ticks: u64,
    /// The arm-distance check ran with the handover minimum at the last tick.
    handover: bool,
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
            teleop_handover: false,
            limit_unkeepable: false,
            workspace_holds: 0,
            arm_distance_holds: 0,
            handover_ticks: 0,
            handover: false,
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

    /// Copies the masters' newest cyclic feedback into the controller's per-axis arrays.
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

    /// An operator command. `ClearFault` is the recovery: it resets faulted drives, re-runs
    /// the CANopen start-up of a bus whose drive was lost (NMT reset communication,
    /// configuration, start; non-blocking steps on this thread while the arms are
    /// quick-stopped), and leaves the clear to the lifecycle once every drive communicates
    /// again; the operator then enables.
    fn on_command(&mut self, c: CommandKind) {
        match c {
            CommandKind::FollowTeleop | CommandKind::FollowPolicy => {
                let teleop = c == CommandKind::FollowTeleop && self.teleop.is_some();
                if teleop != self.teleop_mode {
                    // No replay of the other mode's plan when switching back.
                    self.executor.clear();
                    self.teleop_last = None;
                    self.teleop_mode = teleop;
                    self.teleop_handover = false;
                }
                let _ = self.supervision.lifecycle.command(c);
                return;
            }
            CommandKind::HandoverBegin | CommandKind::HandoverEnd => {
                // Only the operator's hands label a teleoperated handover; a policy's chunks
                // carry their own flag (the lifecycle counts the command as ignored).
                self.teleop_handover = c == CommandKind::HandoverBegin && self.teleop_mode;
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

    /// Every axis is at the home pose and at rest, commanded and measured.
    fn homing_done(&self) -> bool {
        let s = &self.supervision;
        (0..self.axes).all(|i| {
            (self.command[i] - s.home[i]).abs() <= s.home_tolerance
                && (self.position[i] - s.home[i]).abs() <= s.home_tolerance
                && self.command_velocity[i].abs() <= s.rest_speed
                && self.velocity[i].abs() <= s.rest_speed
        })
    }

    /// What the bus side gets at a policy tick (`now_ns`: the loop's wake time).
    fn snapshot(&self, tick: u64, now_ns: u64) -> ServoSnapshot {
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
        ServoSnapshot {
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
            handover: self.handover,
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

/// This tick's target, from the executor or the teleoperation source.
#[derive(Debug, Clone, Copy)]
struct Plan {
    /// The target, rad (grippers: opening); the current command where nothing covers the tick.
    target: [f64; MAX_AXES],
    /// The source had a target for this tick.
    covers: bool,
    /// The fastest axis's speed towards it from the previous target, rad/s (NaN counts as
    /// motion; 0 when nothing covers the tick).
    speed: f64,
}

/// The phases of one cycle, in the order [`Controller::cycle`] runs them.
impl<T: CanTransport> Controller<T> {
    /// Supervise: feeds the watchdogs (the drives' heartbeats as the masters' consumers saw
    /// them, the ml-worker's stamp, the operator's commands, which also go to the lifecycle)
    /// and checks them at `now` (ns, the hand-off's clock) against the last exchange's PDOs.
    fn supervise(&mut self, now: u64) -> WatchdogReport {
        let axes = self.axes;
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
        report
    }

    /// Takes the chunks that arrived (at most 16) into the executor while chunks are
    /// followed, unless the ml-worker is lost (then the stored ones finish and the arm holds),
    /// and hands every box back to be freed on the bus side.
    fn take_chunks(&mut self, report: &WatchdogReport, policy_tick: u64) {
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
            // Its queue holds twice the inbound one, so it is never full while the bus side
            // drains it; if it were, the box would be freed here rather than leaked.
            let _ = self.handoff.chunks_back.try_send(chunk);
        }
    }

    /// Update targets: the teleoperation sample (no older than its maximum age at `now`, the
    /// hand-off's clock) or the executor's target for servo tick `tick` (end-effector chunks
    /// through the IK), and the speed it asks for.
    fn update_targets(&mut self, tick: u64, now: u64) -> Plan {
        let axes = self.axes;
        let mut target = self.command;
        let covers = if self.teleop_mode {
            if let Some(s) = self.teleop.as_mut().and_then(|t| t.0.latest(now)) {
                self.teleop_last = Some(s);
            }
            match self.teleop_last {
                Some(s)
                    if std::time::Duration::from_nanos(now.saturating_sub(s.stamp_ns))
                        <= self.teleop_max_age
                        && s.axes >= axes =>
                {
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
        Plan {
            target,
            covers,
            speed,
        }
    }

    /// Contact detection on the torque feedback, armed while the drives are powered.
    fn detect_contact(&mut self) -> bool {
        let powered = matches!(
            self.state,
            RtState::Idle | RtState::Executing | RtState::Starved | RtState::Homing
        );
        if powered {
            if !self.contact_armed {
                self.supervision.contact.rearm();
                self.contact_armed = true;
            }
            let mut torque = [0.0; MAX_AXES];
            for (t, &m) in torque.iter_mut().zip(&self.torque).take(self.axes) {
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
        }
    }

    /// Supervise, the lifecycle: one tick on the watchdogs' `report`, the `plan`'s coverage
    /// and speed, contact and the last tick's limits; a pending `ClearFault` is judged here.
    /// Leaving the chunk-following states clears the executor (no replay of an old plan).
    fn step_lifecycle(&mut self, report: &WatchdogReport, plan: &Plan) -> TickOutput {
        let contact = self.detect_contact();
        let input = TickInput {
            drives: self.drive_conditions(report.communicating, report.feedback_lost),
            executor: ExecutorConditions {
                chunk_covers_tick: plan.covers,
                commanded_speed: plan.speed,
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
            self.executor.clear();
            // A handover ends with the motion it was part of (a fault, a stop, homing).
            self.teleop_handover = false;
        }
        self.state = out.state;
        self.estop = out.estop_source;
        self.source = out.source;
        out
    }

    /// Enforce limits: the command by the lifecycle's source (the plan's target, a hold, the
    /// home pose) through [`chain::enforce`], or the measured position when the drives are off
    /// or quick-stopping (no limiter: enabling again never jumps).
    fn enforce_limits(&mut self, out: &TickOutput, target: &[f64; MAX_AXES]) {
        let axes = self.axes;
        let desired = match out.source {
            ServoSource::FollowFeedback | ServoSource::QuickStop => None,
            ServoSource::FollowChunks => Some(*target),
            ServoSource::Hold => Some(self.command),
            ServoSource::HomeTrajectory => {
                let mut h = self.command;
                h[..axes].copy_from_slice(&self.supervision.home[..axes]);
                Some(h)
            }
        };
        match desired {
            Some(mut d) => {
                let checks = Checks {
                    before: out.source == ServoSource::FollowChunks,
                    after: out.source != ServoSource::HomeTrajectory,
                };
                if checks.after {
                    self.limit_grip(&mut d);
                }
                let handover = out.source == ServoSource::FollowChunks
                    && if self.teleop_mode {
                        self.teleop_handover
                    } else {
                        self.executor.handover()
                    };
                self.supervision.cartesian.set_handover(handover);
                self.handover_ticks += u64::from(handover);
                self.handover = handover;
                let o = chain::enforce(
                    &mut self.supervision.cartesian,
                    &mut self.limiter,
                    &self.command,
                    &self.command_velocity,
                    &d,
                    checks,
                    self.dt,
                );
                self.workspace_holds += u64::from(o.workspace_held);
                self.arm_distance_holds += u64::from(o.distance_held);
                self.limit_unkeepable = o.unkeepable;
                chain::advance(
                    &mut self.command,
                    &mut self.command_velocity,
                    &o.command,
                    axes,
                    self.dt,
                );
            }
            None => {
                self.limit_unkeepable = false;
                self.handover = false;
                self.command[..axes].copy_from_slice(&self.position[..axes]);
                self.command_velocity = [0.0; MAX_AXES];
            }
        }
        if out.source != ServoSource::FollowChunks || self.teleop_mode {
            // Chunks that resume blend in from the current command.
            self.sync_executor();
        }
    }

    /// Write: the drives' goal (CiA 402 quick stop in Fault and EStop, operation enabled
    /// while the lifecycle powers the drives, disabled otherwise), then per bus the command
    /// and SYNC, or the next non-blocking step of a bus whose start-up is being re-run.
    fn write(&mut self, out: &TickOutput) {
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
    }

    /// Read feedback: each bus's TPDOs answering this cycle's SYNC, until 3/4 of the period
    /// has passed (on the master's clock), into the per-axis arrays the next cycle supervises
    /// and plans on. A restarting bus exchanges nothing: its PDOs count as missing.
    fn read_feedback(&mut self) {
        let mut first = 0;
        for (b, (m, &n)) in self.masters.iter_mut().zip(&self.axes_per_bus).enumerate() {
            let end = (first + n).min(MAX_AXES);
            if b < MAX_BUSES && self.restarting[b] > 0 {
                for got in &mut self.pdo_received[first..end] {
                    *got = false;
                }
                first = end;
                continue;
            }
            let deadline = m.now_ns() + self.period_ns * 3 / 4;
            let complete = match m.read_feedback(deadline) {
                Ok(r) => r.complete,
                Err(_) => 0,
            };
            for (k, got) in self.pdo_received[first..end].iter_mut().enumerate() {
                *got = complete & (1 << k) != 0;
            }
            first = end;
        }
        self.read_positions();
    }
}

impl<T: CanTransport> Cycle for Controller<T> {
    /// One servo tick, woken at `now_ns` (the loop's time base, reported in the snapshot). The
    /// cycle reads the hand-off's clock once and runs its phases in order:
    ///
    /// 1. [`supervise`](Self::supervise): watchdogs and operator commands, then the chunks
    ///    that arrived;
    /// 2. [`update_targets`](Self::update_targets): the executor's or teleoperation's target;
    /// 3. [`step_lifecycle`](Self::step_lifecycle): state, drive power and command source;
    /// 4. [`enforce_limits`](Self::enforce_limits): the command through the safety chain;
    /// 5. [`write`](Self::write): goal, command and SYNC to the drives;
    /// 6. [`read_feedback`](Self::read_feedback): the drives' answer to that SYNC, which the
    ///    next cycle supervises and plans on (reading it last keeps the command one exchange
    ///    behind the feedback, not two);
    ///
    /// and hands a snapshot to the bus side at every policy tick.
    fn cycle(&mut self, tick: u64, now_ns: u64) -> bool {
        let now = self.handoff.now_ns();
        let report = self.supervise(now);
        self.take_chunks(&report, tick / self.substeps);
        let plan = self.update_targets(tick, now);
        let out = self.step_lifecycle(&report, &plan);
        self.enforce_limits(&out, &plan.target);
        self.write(&out);
        self.read_feedback();
        if tick % self.substeps == 0 {
            let _ = self
                .handoff
                .snapshots_out
                .try_send(self.snapshot(tick, now_ns));
        }
        true
    }
}
