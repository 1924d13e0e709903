//! [`BusMaster`]: one CAN transport, N CiA 402 axes.
//!
//! # Start-up (steppable)
//!
//! [`BusMaster::step_startup`] never blocks: it takes the frames that are ready, advances every
//! axis and returns the [`MasterPhase`]. Call it as often as convenient (every servo period at
//! least), or let [`BusMaster::run_startup`] loop on it with `recv` timeouts. The sequence:
//!
//! 1. **Resetting**: NMT reset communication to each node; wait for its boot-up message (or
//!    the boot timeout: a drive that is already up may not send one, and an absent one then
//!    fails at its first SDO, naming node and object).
//! 2. **Configuring**: NMT enter pre-operational, then each axis's SDO plan, all axes in
//!    parallel (one SDO channel each): check 0x1000 (CiA 402) and read 0x1018:01, heartbeat
//!    producer time 0x1017, RPDO1/TPDO1/TPDO2 communication and mapping (synchronous), 0x1006
//!    and 0x60C2 = servo period, 0x6060 = CSP checked through 0x6061, read 0x6064.
//! 3. **Enabling**: NMT start (sent again to a node whose heartbeat still reports
//!    pre-operational: NMT is unconfirmed); SYNC every servo period; each RPDO carries the
//!    controlword towards operation enabled and, as target, the drive's actual position.
//! 4. **Operational**: every axis operation enabled; the cyclic path may run.
//!
//! # Cyclic path (real-time safe: no allocation, no wait beyond the deadline given)
//!
//! Per servo tick: [`BusMaster::write_targets`] (RPDOs), [`BusMaster::send_sync`] (SYNC and,
//! when due, the master's heartbeat), [`BusMaster::read_feedback`] (TPDOs until all arrived or
//! the deadline passed; EMCY, heartbeats and SDO answers are handled on the way). Each cycle
//! expects two TPDOs per axis; [`FeedbackStats`] accounts for every one (received, missing,
//! late, duplicated), with `expected == received + lost` at all times.
//!
//! # On a real bus
//!
//! The same code drives real drives on SocketCAN (`ip link set can0 up type can bitrate
//! 1000000` first); rt-core schedules the three cyclic calls on its absolute-deadline tick:
//!
//! ```no_run
//! # #[cfg(all(feature = "socketcan", target_os = "linux"))]
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! use std::sync::Arc;
//! use std::time::Duration;
//! use vca_hw_drivers::can::{Clock, MonotonicClock, SocketCan};
//! use vca_hw_drivers::canopen::{AxisKind, BusMaster, GripperScale, JointScale, MasterConfig, NodeId};
//!
//! let clock: Arc<dyn Clock> = Arc::new(MonotonicClock::new());
//! let mut axes = Vec::new();
//! for n in 1..=6 {
//!     axes.push((NodeId::new(n)?, AxisKind::Joint(JointScale::new(4096, 100.0, false, 0.0)?)));
//! }
//! axes.push((NodeId::new(7)?, AxisKind::Gripper(GripperScale::new(0, 10_000)?)));
//! let mut master = BusMaster::new(SocketCan::open("can0")?, clock.clone(), MasterConfig::default(), &axes)?;
//! master.run_startup(Duration::from_secs(5))?;
//! let targets: Vec<f64> = master.axes().iter().map(|a| a.feedback().position).collect();
//! // Every servo tick (4 ms):
//! master.write_targets(&targets)?;
//! master.send_sync()?;
//! let report = master.read_feedback(master.last_sync_ns() + 3_500_000)?;
//! assert!(report.all_good());
//! # Ok(())
//! # }
//! # #[cfg(not(all(feature = "socketcan", target_os = "linux")))]
//! # fn main() {}
//! ```

use std::time::Duration;

use super::cia402::{Goal, State};
use super::drive::{self, Axis, AxisKind, AxisStartup, Check, PlanStep};
use super::error::{ConfigError, CyclicError, StartupError};
use super::nmt::{NmtCommand, NmtState};
use super::pdo;
use super::sdo::{SdoClient, SdoDone, SdoError, SendFailure};
use super::{NodeId, ObjectAddr, cob, obj};
use crate::can::{
    BitRate, BusState, CanError, CanFrame, CanTransport, Clock, Received, Stuffing, wire_bits,
};

/// The master's own heartbeat.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct MasterHeartbeat {
    /// Id the master's heartbeat uses (`0x700 + id`); must not be an axis.
    pub node: NodeId,
    /// Period, ns.
    pub period_ns: u64,
}

/// Configuration of a [`BusMaster`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MasterConfig {
    /// Servo period, ns (SYNC period; 0x1006 and 0x60C2 are set to it). Default 4 ms (250 Hz).
    pub servo_period_ns: u64,
    /// Bit rate of the bus, for the load check. Default 1 Mbit/s.
    pub bit_rate: BitRate,
    /// Refuse configurations whose computed bus load (worst-case stuffing) exceeds this
    /// fraction. Default 0.7.
    pub max_bus_load: f64,
    /// SDO timeout per attempt, ns. Default 50 ms.
    pub sdo_timeout_ns: u64,
    /// SDO retries after the first attempt. Default 2.
    pub sdo_retries: u8,
    /// Wait for a boot-up message after reset communication, ns. Default 500 ms.
    pub boot_timeout_ns: u64,
    /// Time allowed from NMT start to operation enabled, ns. Default 1 s.
    pub enable_timeout_ns: u64,
    /// Heartbeat producer time written to each drive (0x1017), ms. Default 50.
    pub drive_heartbeat_ms: u16,
    /// A drive whose heartbeat is older than this is lost, ns. Default 200 ms.
    pub heartbeat_timeout_ns: u64,
    /// The master's heartbeat producer (`None`: off). Default id 127 every 100 ms.
    pub master_heartbeat: Option<MasterHeartbeat>,
    /// Reset drive faults during start-up (otherwise a faulted drive fails the start-up).
    /// Default false: faults are reset only on an explicit [`BusMaster::recover`].
    pub reset_faults_at_startup: bool,
}

impl Default for MasterConfig {
    fn default() -> Self {
        Self {
            servo_period_ns: 4_000_000,
            bit_rate: BitRate::MBIT_1,
            max_bus_load: 0.7,
            sdo_timeout_ns: 50_000_000,
            sdo_retries: 2,
            boot_timeout_ns: 500_000_000,
            enable_timeout_ns: 1_000_000_000,
            drive_heartbeat_ms: 50,
            heartbeat_timeout_ns: 200_000_000,
            master_heartbeat: Some(MasterHeartbeat {
                node: NodeId(127),
                period_ns: 100_000_000,
            }),
            reset_faults_at_startup: false,
        }
    }
}

impl MasterConfig {
    /// Computed bus load (fraction of the bit rate) of `axes` drives with this configuration:
    /// per cycle SYNC + one RPDO and two TPDOs per axis, plus heartbeats, each frame with
    /// worst-case bit stuffing.
    pub fn bus_load(&self, axes: usize) -> f64 {
        let n = NodeId(1);
        let bits = |f: &CanFrame| f64::from(wire_bits(f, Stuffing::WorstCase).total());
        let six = pdo::encode_rpdo1(n, 0, 0);
        let sync = CanFrame::standard(cob::SYNC, &[]).unwrap_or_default();
        let hb = NmtState::Operational.heartbeat_frame(n);
        let per_cycle = bits(&sync) + axes as f64 * 3.0 * bits(&six);
        let rate = 1e9 / self.servo_period_ns.max(1) as f64;
        let mut bps = per_cycle * rate;
        if self.drive_heartbeat_ms > 0 {
            bps += axes as f64 * bits(&hb) * 1000.0 / f64::from(self.drive_heartbeat_ms);
        }
        if let Some(m) = self.master_heartbeat {
            bps += bits(&hb) * 1e9 / m.period_ns.max(1) as f64;
        }
        bps / f64::from(self.bit_rate.nominal_bps.max(1))
    }
}

/// Where the master is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MasterPhase {
    /// Nothing sent yet.
    Idle,
    /// Waiting for boot-up messages.
    Resetting,
    /// SDO configuration running.
    Configuring,
    /// NMT started; state machines on the way to operation enabled.
    Enabling,
    /// Every axis operation enabled; the cyclic path runs.
    Operational,
}

/// Feedback accounting since start (see the [module docs](self)).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct FeedbackStats {
    /// Cycles closed (SYNCs whose feedback was read).
    pub cycles: u64,
    /// TPDOs expected: two per axis per cycle.
    pub expected: u64,
    /// TPDOs that arrived within their cycle.
    pub received: u64,
    /// TPDOs missing at the end of their cycle (`expected - received`).
    pub lost: u64,
    /// TPDOs that arrived after their cycle closed (already counted as lost; ignored except
    /// that newer data still updates the feedback).
    pub late: u64,
    /// TPDOs received twice in one cycle (ignored).
    pub duplicates: u64,
    /// PDOs of the wrong length (ignored).
    pub malformed: u64,
}

/// The outcome of one [`BusMaster::read_feedback`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct CycleReport {
    /// TPDOs expected this cycle.
    pub expected: u16,
    /// TPDOs received this cycle.
    pub received: u16,
    /// Bit `i` set: axis `i` sent everything this cycle.
    pub complete: u32,
    /// Bit `i` set: axis `i` is not operation enabled.
    pub not_enabled: u32,
    /// Bit `i` set: axis `i` is in fault (or fault reaction).
    pub faulted: u32,
    /// Bit `i` set: axis `i` is lost (heartbeat timeout or unexpected reboot).
    pub lost: u32,
}

impl CycleReport {
    /// `true` when every expected TPDO arrived and every axis is enabled and alive.
    pub fn all_good(&self) -> bool {
        self.received == self.expected && self.not_enabled == 0 && self.lost == 0
    }
}

/// One transport, N CiA 402 axes (see the [module docs](self)).
#[derive(Debug)]
pub struct BusMaster<T: CanTransport> {
    transport: T,
    clock: std::sync::Arc<dyn Clock>,
    config: MasterConfig,
    axes: Vec<Axis>,
    /// Axis index by node id (`u8::MAX`: none).
    node_axis: [u8; 128],
    phase: MasterPhase,
    /// Start-up begun at, ns.
    started_ns: u64,
    /// Enabling begun at, ns.
    enabling_ns: u64,
    /// Time of the last SYNC, ns.
    sync_ns: u64,
    /// A cycle's feedback is being collected.
    cycle_open: bool,
    next_master_heartbeat_ns: u64,
    /// Feedback is accounted (from the first cyclic SYNC on).
    accounting: bool,
    stats: FeedbackStats,
}

impl<T: CanTransport> BusMaster<T> {
    /// A master for `axes` (node id + kind) on `transport`, reading time from `clock`.
    /// Allocates everything the cyclic path needs.
    ///
    /// # Errors
    /// [`ConfigError`] for 0 or more than 32 axes, duplicate nodes, a servo period that cannot
    /// be configured, heartbeat times out of range, or a bus load above the ceiling.
    pub fn new(
        transport: T,
        clock: std::sync::Arc<dyn Clock>,
        config: MasterConfig,
        axes: &[(NodeId, AxisKind)],
    ) -> Result<Self, ConfigError> {
        if axes.is_empty() || axes.len() > 32 {
            return Err(ConfigError::AxisCount(axes.len()));
        }
        let period_us = u32::try_from(config.servo_period_ns / 1_000)
            .ok()
            .filter(|_| config.servo_period_ns % 1_000 == 0)
            .ok_or(ConfigError::ServoPeriod(config.servo_period_ns))?;
        let interp = drive::interpolation_period(period_us)
            .ok_or(ConfigError::ServoPeriod(config.servo_period_ns))?;
        let hb_ms = u64::from(config.drive_heartbeat_ms);
        if hb_ms == 0 || config.heartbeat_timeout_ns <= hb_ms * 1_000_000 {
            return Err(ConfigError::Heartbeat {
                producer_ms: u32::from(config.drive_heartbeat_ms),
                timeout_ms: config.heartbeat_timeout_ns / 1_000_000,
            });
        }
        let load = config.bus_load(axes.len());
        if load > config.max_bus_load {
            return Err(ConfigError::BusOverload {
                load,
                ceiling: config.max_bus_load,
            });
        }
        let mut node_axis = [u8::MAX; 128];
        let mut list = Vec::with_capacity(axes.len());
        for (i, &(node, kind)) in axes.iter().enumerate() {
            let slot = &mut node_axis[usize::from(node.get())];
            if *slot != u8::MAX {
                return Err(ConfigError::DuplicateNode(node));
            }
            *slot = i as u8;
            let sdo = SdoClient::new(node, config.sdo_timeout_ns, config.sdo_retries);
            let plan =
                drive::configuration_plan(node, period_us, interp, config.drive_heartbeat_ms);
            list.push(Axis::new(
                node,
                kind,
                sdo,
                config.heartbeat_timeout_ns,
                plan,
            ));
        }
        if let Some(m) = config.master_heartbeat {
            if node_axis[usize::from(m.node.get())] != u8::MAX {
                return Err(ConfigError::MasterIdIsAxis(m.node));
            }
        }
        Ok(Self {
            transport,
            clock,
            config,
            axes: list,
            node_axis,
            phase: MasterPhase::Idle,
            started_ns: 0,
            enabling_ns: 0,
            sync_ns: 0,
            cycle_open: false,
            next_master_heartbeat_ns: 0,
            accounting: false,
            stats: FeedbackStats::default(),
        })
    }

    /// The configuration.
    pub fn config(&self) -> &MasterConfig {
        &self.config
    }

    /// The current phase.
    pub fn phase(&self) -> MasterPhase {
        self.phase
    }

    /// The axes, in configuration order.
    pub fn axes(&self) -> &[Axis] {
        &self.axes
    }

    /// Feedback accounting since start.
    pub fn stats(&self) -> FeedbackStats {
        self.stats
    }

    /// The transport (e.g. for its statistics).
    pub fn transport(&self) -> &T {
        &self.transport
    }

    /// The transport, mutably (e.g. to inject traffic in tests).
    pub fn transport_mut(&mut self) -> &mut T {
        &mut self.transport
    }

    /// Time of the last SYNC, ns on the master's clock.
    pub fn last_sync_ns(&self) -> u64 {
        self.sync_ns
    }

    /// Now, ns on the master's clock.
    pub fn now_ns(&self) -> u64 {
        self.clock.now_ns()
    }

    fn send(&mut self, frame: &CanFrame) -> Result<(), CanError> {
        self.transport.send(frame)
    }

    // ----- frame dispatch -------------------------------------------------------------------

    /// Handles one received frame: PDOs, EMCY, heartbeats, SDO responses. Real-time safe.
    fn dispatch(&mut self, rx: &Received) -> Result<(), CanError> {
        let f = &rx.frame;
        if f.is_error_frame() || f.is_remote() || f.id().is_extended() {
            return Ok(());
        }
        let Some((base, node)) = cob::split(f.id().as_raw() as u16) else {
            return Ok(());
        };
        let idx = self.node_axis[usize::from(node)];
        if idx == u8::MAX {
            return Ok(());
        }
        let idx = usize::from(idx);
        let now = rx.timestamp_ns;
        let in_cycle = self.cycle_open && now >= self.sync_ns;
        let axis = &mut self.axes[idx];
        match base {
            cob::TPDO1 | cob::TPDO2 => {
                let first = base == cob::TPDO1;
                let ok = if first {
                    axis.accept_tpdo1(f.data(), now)
                } else {
                    axis.accept_tpdo2(f.data(), now)
                };
                if !self.accounting {
                    // Start-up traffic (up to the first cyclic SYNC): used, not accounted.
                } else if !ok {
                    self.stats.malformed += 1;
                } else if !in_cycle {
                    self.stats.late += 1;
                } else {
                    let got = if first {
                        &mut axis.got1
                    } else {
                        &mut axis.got2
                    };
                    if *got {
                        self.stats.duplicates += 1;
                    } else {
                        *got = true;
                        self.stats.received += 1;
                    }
                }
            }
            cob::EMCY => axis.accept_emcy(f.data()),
            cob::HEARTBEAT => {
                axis.accept_heartbeat(f.data(), now);
                if let AxisStartup::WaitBootUp { .. } = axis.startup {
                    if f.data().first() == Some(&NmtState::BootUp.code()) {
                        self.begin_configure(idx)?;
                    }
                }
            }
            cob::SDO_TX => {
                if let Some(next) = axis.sdo.on_response(f.data(), now) {
                    if let Err(e) = self.transport.send(&next) {
                        self.axes[idx].sdo.fail_send(&e);
                    }
                }
            }
            _ => {}
        }
        Ok(())
    }

    /// Takes every frame that is ready. Real-time safe.
    fn drain(&mut self) -> Result<(), CanError> {
        while let Some(rx) = self.transport.try_recv()? {
            self.dispatch(&rx)?;
        }
        Ok(())
    }

    /// SDO timeouts and retries of every axis.
    fn tick_sdo(&mut self, now: u64) {
        for i in 0..self.axes.len() {
            if let Some(f) = self.axes[i].sdo.on_tick(now) {
                if let Err(e) = self.transport.send(&f) {
                    self.axes[i].sdo.fail_send(&e);
                }
            }
        }
    }

    /// Heartbeat timeouts: marks lost axes; returns the mask.
    fn check_heartbeats(&mut self, now: u64) -> u32 {
        let mut mask = 0;
        for (i, a) in self.axes.iter_mut().enumerate() {
            if a.heartbeat.is_lost(now) {
                a.lost = true;
            }
            if a.lost {
                mask |= 1 << i;
            }
        }
        mask
    }

    fn send_master_heartbeat(&mut self, now: u64) -> Result<(), CanError> {
        if let Some(m) = self.config.master_heartbeat {
            if now >= self.next_master_heartbeat_ns {
                let state = if self.phase == MasterPhase::Operational {
                    NmtState::Operational
                } else {
                    NmtState::PreOperational
                };
                self.send(&state.heartbeat_frame(m.node))?;
                self.next_master_heartbeat_ns = now + m.period_ns;
            }
        }
        Ok(())
    }

    // ----- start-up ---------------------------------------------------------------------------

    fn begin_configure(&mut self, idx: usize) -> Result<(), CanError> {
        let node = self.axes[idx].node;
        self.send(&NmtCommand::EnterPreOperational.to_frame(Some(node)))?;
        self.axes[idx].startup = AxisStartup::Configure { step: 0 };
        let now = self.clock.now_ns();
        self.axes[idx].heartbeat.arm(now);
        self.start_step(idx, now)
    }

    /// Starts the SDO transfer of the axis's current plan step.
    fn start_step(&mut self, idx: usize, now: u64) -> Result<(), CanError> {
        let axis = &mut self.axes[idx];
        let AxisStartup::Configure { step } = axis.startup else {
            return Ok(());
        };
        let Some(&s) = axis.plan.get(step) else {
            axis.startup = AxisStartup::Configured;
            return Ok(());
        };
        let frame = match s {
            PlanStep::Read(addr, _) => axis.sdo.start_upload(addr, now),
            PlanStep::Write(w) => {
                let (b, n) = w.bytes();
                axis.sdo.start_download(w.addr, &b[..n], now)
            }
        };
        match frame {
            Ok(f) => self.send(&f),
            // The client is idle here (the previous outcome was taken), so this cannot happen;
            // treat it as a protocol slip and retry on the next step.
            Err(_) => Ok(()),
        }
    }

    /// Checks a finished plan step.
    fn finish_step(&mut self, idx: usize, done: SdoDone) -> Result<(), StartupError> {
        let axis = &mut self.axes[idx];
        let AxisStartup::Configure { step } = axis.startup else {
            return Ok(());
        };
        let node = axis.node;
        if let (Some(PlanStep::Read(addr, check)), SdoDone::Uploaded(..)) =
            (axis.plan.get(step).copied(), done)
        {
            let data = axis.sdo.data();
            let want = match check {
                Check::DeviceType | Check::VendorId | Check::PositionActual => 4,
                Check::ModeCsp => 1,
            };
            if data.len() != want {
                return Err(SdoError::UnexpectedLength {
                    node,
                    addr,
                    expected: want,
                    got: data.len(),
                }
                .into());
            }
            let mut w = [0u8; 4];
            w[..want].copy_from_slice(data);
            let v = u32::from_le_bytes(w);
            match check {
                Check::DeviceType if v & 0xFFFF != 402 => {
                    return Err(StartupError::NotCia402 {
                        node,
                        device_type: v,
                    });
                }
                Check::DeviceType => {}
                Check::VendorId => axis.vendor_id = Some(v),
                Check::ModeCsp if v as u8 as i8 != obj::MODE_CSP => {
                    return Err(StartupError::ModeNotAccepted {
                        node,
                        mode: v as u8 as i8,
                    });
                }
                Check::ModeCsp => {}
                Check::PositionActual => {
                    axis.feedback.position_counts = v as i32;
                    axis.feedback.position = axis.kind.from_counts(v as i32);
                    axis.target_counts = v as i32;
                }
            }
        }
        axis.startup = AxisStartup::Configure { step: step + 1 };
        Ok(self.start_step(idx, self.clock.now_ns())?)
    }

    /// Advances start-up without blocking; see the [module docs](self).
    ///
    /// # Errors
    /// [`StartupError`] naming the node (and object) that failed. The master stays in its
    /// phase; call [`BusMaster::restart`] to begin again.
    pub fn step_startup(&mut self) -> Result<MasterPhase, StartupError> {
        self.drain()?;
        let now = self.clock.now_ns();
        if self.transport.bus_state() == BusState::BusOff {
            return Err(StartupError::BusOff);
        }
        match self.phase {
            MasterPhase::Idle => {
                self.started_ns = now;
                for i in 0..self.axes.len() {
                    let node = self.axes[i].node;
                    self.send(&NmtCommand::ResetCommunication.to_frame(Some(node)))?;
                    let a = &mut self.axes[i];
                    a.startup = AxisStartup::WaitBootUp { since_ns: now };
                    a.lost = false;
                    a.feedback = Default::default();
                    a.goal = if self.config.reset_faults_at_startup {
                        Goal::ResetAndEnable
                    } else {
                        Goal::OperationEnabled
                    };
                }
                self.phase = MasterPhase::Resetting;
            }
            MasterPhase::Resetting | MasterPhase::Configuring => {
                self.send_master_heartbeat(now)?;
                for i in 0..self.axes.len() {
                    if let AxisStartup::WaitBootUp { since_ns } = self.axes[i].startup {
                        if now.saturating_sub(since_ns) >= self.config.boot_timeout_ns {
                            self.begin_configure(i)?;
                        }
                    }
                }
                self.tick_sdo(now);
                for i in 0..self.axes.len() {
                    if let Some(outcome) = self.axes[i].sdo.take_outcome() {
                        self.finish_step(i, outcome?)?;
                    }
                }
                if self
                    .axes
                    .iter()
                    .any(|a| !matches!(a.startup, AxisStartup::WaitBootUp { .. }))
                {
                    self.phase = MasterPhase::Configuring;
                }
                if self
                    .axes
                    .iter()
                    .all(|a| a.startup == AxisStartup::Configured)
                {
                    for i in 0..self.axes.len() {
                        let node = self.axes[i].node;
                        self.send(&NmtCommand::Start.to_frame(Some(node)))?;
                        self.axes[i].nmt_start_ns = now;
                        self.axes[i].startup = AxisStartup::Enabling;
                        self.axes[i].heartbeat.arm(now);
                    }
                    self.enabling_ns = now;
                    self.sync_ns = 0;
                    self.phase = MasterPhase::Enabling;
                }
            }
            MasterPhase::Enabling => {
                if self.check_heartbeats(now) != 0 {
                    let a = self
                        .axes
                        .iter()
                        .find(|a| a.lost)
                        .map_or(NodeId(1), |a| a.node);
                    return Err(StartupError::DriveLost { node: a });
                }
                for a in &self.axes {
                    if !self.config.reset_faults_at_startup
                        && a.feedback.state.is_some_and(State::is_fault)
                    {
                        return Err(StartupError::Fault {
                            node: a.node,
                            emcy: a.last_emcy,
                        });
                    }
                }
                if self.axes.iter().all(Axis::is_enabled) {
                    for a in &mut self.axes {
                        a.startup = AxisStartup::Ready;
                        a.goal = Goal::OperationEnabled;
                    }
                    self.cycle_open = false;
                    self.phase = MasterPhase::Operational;
                    return Ok(self.phase);
                }
                if now.saturating_sub(self.enabling_ns) > self.config.enable_timeout_ns {
                    let a = self
                        .axes
                        .iter()
                        .find(|a| !a.is_enabled())
                        .unwrap_or(&self.axes[0]);
                    return Err(StartupError::EnableTimeout {
                        node: a.node,
                        state: a.feedback.state,
                        timeout_ms: self.config.enable_timeout_ns / 1_000_000,
                    });
                }
                // NMT is unconfirmed: a node whose heartbeat still says pre-operational after
                // the start was sent did not get it (a lost frame); send it again.
                for a in &mut self.axes {
                    let hb = &a.heartbeat;
                    if hb.last_state() == Some(NmtState::PreOperational)
                        && hb.last_ns() > a.nmt_start_ns
                    {
                        a.nmt_start_ns = now;
                        let f = NmtCommand::Start.to_frame(Some(a.node));
                        self.transport.send(&f)?;
                    }
                }
                if self.sync_ns == 0 || now >= self.sync_ns + self.config.servo_period_ns {
                    for i in 0..self.axes.len() {
                        // No RPDO before the drive's first statusword: its state is unknown.
                        if self.axes[i].feedback.tpdo1_ns != 0 {
                            let f = self.axes[i].rpdo_frame();
                            self.send(&f)?;
                        }
                    }
                    self.sync_raw(now)?;
                }
            }
            MasterPhase::Operational => {}
        }
        Ok(self.phase)
    }

    /// Runs [`BusMaster::step_startup`] until operational, waiting on the transport between
    /// steps (at most 1 ms at a time); fails after `timeout`.
    ///
    /// # Errors
    /// As [`BusMaster::step_startup`], and [`StartupError::Timeout`].
    pub fn run_startup(&mut self, timeout: Duration) -> Result<(), StartupError> {
        let deadline = self
            .clock
            .now_ns()
            .saturating_add(u64::try_from(timeout.as_nanos()).unwrap_or(u64::MAX));
        loop {
            if self.step_startup()? == MasterPhase::Operational {
                return Ok(());
            }
            let now = self.clock.now_ns();
            if now >= deadline {
                return Err(StartupError::Timeout(
                    u64::try_from(timeout.as_millis()).unwrap_or(u64::MAX),
                ));
            }
            let wait = (deadline - now).min(1_000_000);
            if let Some(rx) = self.transport.recv(Duration::from_nanos(wait))? {
                self.dispatch(&rx)?;
            }
        }
    }

    /// Forgets the start-up progress; the next [`BusMaster::step_startup`] begins again with
    /// reset communication.
    pub fn restart(&mut self) {
        for a in &mut self.axes {
            // Drop any transfer in flight: its answer would be taken for the new plan's.
            a.sdo = SdoClient::new(a.node, self.config.sdo_timeout_ns, self.config.sdo_retries);
            a.startup = AxisStartup::Idle;
        }
        self.phase = MasterPhase::Idle;
        self.cycle_open = false;
        self.accounting = false;
    }

    // ----- cyclic path ------------------------------------------------------------------------

    /// Sets axis `axis`'s target for the next [`BusMaster::send_targets`]: rad for joints,
    /// opening `[0, 1]` for grippers. Ignored (returns `Ok(false)`) while that drive is not
    /// operation enabled: it then holds its actual position. Real-time safe.
    ///
    /// # Errors
    /// [`CyclicError::NoSuchAxis`], [`CyclicError::Target`] for a value that cannot be
    /// converted (NaN, out of range).
    pub fn set_target(&mut self, axis: usize, value: f64) -> Result<bool, CyclicError> {
        let a = self
            .axes
            .get_mut(axis)
            .ok_or(CyclicError::NoSuchAxis(axis))?;
        let counts = a
            .kind
            .to_counts(value)
            .map_err(|source| CyclicError::Target {
                axis,
                node: a.node,
                source,
            })?;
        Ok(a.command_counts(counts))
    }

    /// Sends every axis's RPDO1 (controlword + target). Real-time safe.
    ///
    /// # Errors
    /// [`CyclicError::NotOperational`] before start-up finished, [`CyclicError::BusOff`],
    /// [`CyclicError::Transport`].
    pub fn send_targets(&mut self) -> Result<(), CyclicError> {
        if self.phase != MasterPhase::Operational {
            return Err(CyclicError::NotOperational);
        }
        for i in 0..self.axes.len() {
            let f = self.axes[i].rpdo_frame();
            self.transport.send(&f)?;
        }
        Ok(())
    }

    /// Converts and sends one target per axis (rad for joints, `[0, 1]` for grippers). All
    /// targets are checked before anything is sent: on error nothing goes out. Real-time safe.
    ///
    /// # Errors
    /// [`CyclicError::TargetCount`], [`CyclicError::Target`], and as [`BusMaster::send_targets`].
    pub fn write_targets(&mut self, targets: &[f64]) -> Result<(), CyclicError> {
        if self.phase != MasterPhase::Operational {
            return Err(CyclicError::NotOperational);
        }
        if targets.len() != self.axes.len() {
            return Err(CyclicError::TargetCount {
                expected: self.axes.len(),
                got: targets.len(),
            });
        }
        for (axis, (a, &t)) in self.axes.iter().zip(targets).enumerate() {
            a.kind.to_counts(t).map_err(|source| CyclicError::Target {
                axis,
                node: a.node,
                source,
            })?;
        }
        for (i, &t) in targets.iter().enumerate() {
            self.set_target(i, t)?;
        }
        self.send_targets()
    }

    fn sync_raw(&mut self, now: u64) -> Result<(), CanError> {
        for a in &mut self.axes {
            a.got1 = false;
            a.got2 = false;
        }
        self.sync_ns = now;
        self.send(&CanFrame::standard(cob::SYNC, &[]).unwrap_or_default())
    }

    /// Closes the previous cycle (if still open), sends SYNC, opens a new cycle expecting two
    /// TPDOs per axis, and sends the master heartbeat when due. Real-time safe.
    ///
    /// # Errors
    /// [`CyclicError::NotOperational`], [`CyclicError::BusOff`], [`CyclicError::Transport`].
    pub fn send_sync(&mut self) -> Result<(), CyclicError> {
        if self.phase != MasterPhase::Operational {
            return Err(CyclicError::NotOperational);
        }
        if self.cycle_open {
            self.close_cycle();
        }
        let now = self.clock.now_ns();
        // Frames of the previous cycle that are already here are late, not this cycle's.
        self.drain()?;
        self.sync_raw(now)?;
        self.cycle_open = true;
        self.accounting = true;
        self.send_master_heartbeat(now)?;
        Ok(())
    }

    fn close_cycle(&mut self) -> (u16, u16, u32) {
        let mut received = 0u16;
        let mut complete = 0u32;
        for (i, a) in self.axes.iter_mut().enumerate() {
            let got = u16::from(a.got1) + u16::from(a.got2);
            received += got;
            a.tpdo_lost += u64::from(2 - got);
            if got == 2 {
                complete |= 1 << i;
            }
        }
        let expected = 2 * self.axes.len() as u16;
        self.stats.cycles += 1;
        self.stats.expected += u64::from(expected);
        self.stats.lost += u64::from(expected - received);
        self.cycle_open = false;
        (expected, received, complete)
    }

    /// Collects this cycle's TPDOs until all arrived or the clock reaches `deadline_ns`
    /// (whichever is first), handling EMCY, heartbeats and SDO answers on the way; then closes
    /// the cycle's accounting and checks heartbeats. Never waits past `deadline_ns` (plus the
    /// transport's wake-up latency). Real-time safe.
    ///
    /// # Errors
    /// [`CyclicError::NotOperational`] (no SYNC sent), [`CyclicError::BusOff`] (also when the
    /// transport reports bus-off), [`CyclicError::Transport`].
    pub fn read_feedback(&mut self, deadline_ns: u64) -> Result<CycleReport, CyclicError> {
        if self.phase != MasterPhase::Operational || !self.cycle_open {
            return Err(CyclicError::NotOperational);
        }
        loop {
            self.drain()?;
            if self.axes.iter().all(|a| a.got1 && a.got2) {
                break;
            }
            let now = self.clock.now_ns();
            if now >= deadline_ns {
                break;
            }
            if let Some(rx) = self
                .transport
                .recv(Duration::from_nanos(deadline_ns - now))?
            {
                self.dispatch(&rx)?;
            }
        }
        let now = self.clock.now_ns();
        self.tick_sdo(now);
        let (expected, received, complete) = self.close_cycle();
        let lost = self.check_heartbeats(now);
        let mut report = CycleReport {
            expected,
            received,
            complete,
            lost,
            ..Default::default()
        };
        for (i, a) in self.axes.iter().enumerate() {
            if !a.is_enabled() {
                report.not_enabled |= 1 << i;
            }
            if a.feedback.state.is_some_and(State::is_fault) {
                report.faulted |= 1 << i;
            }
        }
        if self.transport.bus_state() == BusState::BusOff {
            return Err(CyclicError::BusOff);
        }
        Ok(report)
    }

    /// Asks for axis `axis` to be brought back to operation enabled: a fault is reset (rising
    /// edge of controlword bit 7) and the state machine driven up again by the following
    /// cycles, with the target held at the actual position until the drive is enabled. The
    /// explicit operator decision docs/design.md requires; never done automatically.
    pub fn recover(&mut self, axis: usize) {
        if let Some(a) = self.axes.get_mut(axis) {
            a.goal = Goal::ResetAndEnable;
        }
    }

    /// Sets every axis's CiA 402 goal: [`Goal::Disabled`] switches the power stages off,
    /// [`Goal::QuickStop`] sends quick stop (controlword 0x02) to enabled drives,
    /// [`Goal::OperationEnabled`] enables them again (faults are not reset: see
    /// [`BusMaster::recover`]). Takes effect with the next [`BusMaster::send_targets`].
    /// Real-time safe.
    pub fn set_goal(&mut self, goal: Goal) {
        for a in &mut self.axes {
            a.set_goal(goal);
        }
    }

    /// Sends an NMT command to one node (`Some`) or all (`None`). Not for the cyclic path's
    /// hot loop, but real-time safe.
    ///
    /// # Errors
    /// The transport's error.
    pub fn nmt(&mut self, command: NmtCommand, node: Option<NodeId>) -> Result<(), CanError> {
        self.send(&command.to_frame(node))
    }

    // ----- blocking SDO access (outside the cyclic path) ---------------------------------------

    fn sdo_wait(&mut self, axis: usize) -> Result<SdoDone, SdoError> {
        let (node, addr) = (self.axes[axis].node, self.axes[axis].sdo.addr());
        let send_err = |e: &CanError| SdoError::Send {
            node,
            addr,
            reason: SendFailure::from(e),
        };
        loop {
            if let Some(o) = self.axes[axis].sdo.take_outcome() {
                return o;
            }
            let now = self.clock.now_ns();
            self.tick_sdo(now);
            if let Some(o) = self.axes[axis].sdo.take_outcome() {
                return o;
            }
            match self.transport.recv(Duration::from_millis(1)) {
                Ok(Some(rx)) => self.dispatch(&rx).map_err(|e| send_err(&e))?,
                Ok(None) => {}
                Err(e) => return Err(send_err(&e)),
            }
        }
    }

    /// Reads an object of axis `axis`'s drive (expedited or segmented), waiting for the answer
    /// (SDO timeout and retries of the configuration). Frames that arrive meanwhile are handled
    /// as usual. Not for the cyclic path.
    ///
    /// # Errors
    /// [`SdoError`] naming node and object (abort code, timeout, ...).
    ///
    /// # Panics
    /// When `axis` is out of range.
    pub fn sdo_read(&mut self, axis: usize, addr: ObjectAddr) -> Result<&[u8], SdoError> {
        let now = self.clock.now_ns();
        let node = self.axes[axis].node;
        let f = self.axes[axis].sdo.start_upload(addr, now)?;
        self.transport.send(&f).map_err(|e| SdoError::Send {
            node,
            addr,
            reason: (&e).into(),
        })?;
        self.sdo_wait(axis)?;
        Ok(self.axes[axis].sdo.data())
    }

    /// Writes an object of axis `axis`'s drive, waiting for the confirmation. Not for the
    /// cyclic path.
    ///
    /// # Errors
    /// As [`BusMaster::sdo_read`].
    ///
    /// # Panics
    /// When `axis` is out of range.
    pub fn sdo_write(
        &mut self,
        axis: usize,
        addr: ObjectAddr,
        data: &[u8],
    ) -> Result<(), SdoError> {
        let now = self.clock.now_ns();
        let node = self.axes[axis].node;
        let f = self.axes[axis].sdo.start_download(addr, data, now)?;
        self.transport.send(&f).map_err(|e| SdoError::Send {
            node,
            addr,
            reason: (&e).into(),
        })?;
        self.sdo_wait(axis).map(|_| ())
    }
}
