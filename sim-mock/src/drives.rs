//! Simulated CiA 402 drives: the device side of the protocol the master speaks.
//!
//! A [`SimDrive`] is one node: an [`ObjectDictionary`] with the objects the master uses (plus
//! 0x1000, 0x1001, 0x1008 device name, 0x1017, 0x1018, 0x603F, and a writable string
//! [`APPLICATION_LABEL`]), NMT states, an SDO server
//! (expedited and segmented, aborts for unknown objects, read-only objects and wrong lengths),
//! PDOs whose COB-IDs, transmission types and mappings are read from the dictionary (so they are
//! exactly what SDO writes to 0x1400/0x1600/0x1800/0x1A00 made them), SYNC-driven TPDOs,
//! heartbeat producer, EMCY on fault, the CiA 402 device state machine of
//! [`vca_hw_drivers::canopen::cia402`], and [`JointSim`] dynamics that track CSP targets.
//!
//! A [`SimBus`] runs several drives on [`CanTransport`] endpoints (one per drive, or one shared),
//! polled from the caller's thread; [`crate::lockstep::Lockstep`] runs them in simulated time
//! inside the master's transport.

use std::sync::Arc;
use std::time::Duration;

use vca_hw_drivers::can::{CanError, CanFrame, CanTransport, Clock};
use vca_hw_drivers::canopen::cia402::{self, Command, Event, State};
use vca_hw_drivers::canopen::nmt::{NmtCommand, NmtState};
use vca_hw_drivers::canopen::pdo::{COB_ID_INVALID, MapEntry};
use vca_hw_drivers::canopen::sdo::{Request, Response};
use vca_hw_drivers::canopen::{AbortCode, Emcy, NodeId, ObjectAddr, cob, obj};

use crate::dynamics::{JointSim, MotionLimits};
use crate::faults::{DriveFaults, error_register_for};
use crate::od::{Access, ObjectDictionary};

/// A writable visible string (manufacturer-specific area): an application label.
pub const APPLICATION_LABEL: u16 = 0x2001;

/// Configuration of one simulated drive.
#[derive(Clone, Debug, PartialEq)]
pub struct SimDriveConfig {
    /// Node id.
    pub node: NodeId,
    /// Limits of the joint (counts/s, counts/s^2).
    pub limits: MotionLimits,
    /// Power-on position, counts.
    pub initial_position: f64,
    /// Encoder resolution, counts per reported step (>= 1).
    pub encoder_quantum: f64,
    /// Mechanical range, counts (the gripper's jaws; `None` for a joint).
    pub range: Option<(f64, f64)>,
    /// 0x1008 manufacturer device name (long, so that reading it is a segmented transfer).
    pub device_name: String,
    /// 0x1018:01 vendor id.
    pub vendor_id: u32,
    /// 0x1018:02 product code.
    pub product_code: u32,
    /// Time from power-on to the boot-up message, ns.
    pub boot_delay_ns: u64,
    /// Dynamics integration step, ns.
    pub step_ns: u64,
}

impl SimDriveConfig {
    /// A joint drive: 4096-count encoder behind a 100:1 gear is about 65,000 counts/rad; limits
    /// 2 rad/s and 20 rad/s^2 at the joint, in counts.
    pub fn joint(node: NodeId, initial_position: f64) -> Self {
        let counts_per_rad = 4096.0 * 100.0 / std::f64::consts::TAU;
        Self {
            node,
            limits: MotionLimits {
                max_velocity: 2.0 * counts_per_rad,
                max_acceleration: 20.0 * counts_per_rad,
            },
            initial_position,
            encoder_quantum: 1.0,
            range: None,
            device_name: format!(
                "VCA simulated CiA 402 servo drive (joint), node {}, firmware 1.0.0",
                node.get()
            ),
            vendor_id: 0x0000_0FCA,
            product_code: 0x0000_0402,
            boot_delay_ns: 1_000_000,
            step_ns: 100_000,
        }
    }

    /// A gripper drive: 0..=10,000 counts of jaw travel, quicker but shorter than a joint.
    pub fn gripper(node: NodeId) -> Self {
        Self {
            limits: MotionLimits {
                max_velocity: 40_000.0,
                max_acceleration: 400_000.0,
            },
            range: Some((0.0, 10_000.0)),
            device_name: format!(
                "VCA simulated CiA 402 gripper drive, node {}, firmware 1.0.0",
                node.get()
            ),
            product_code: 0x0000_0403,
            ..Self::joint(node, 0.0)
        }
    }
}

/// The NMT state of a simulated node.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SimNmt {
    /// Powered, not yet booted.
    Initialising,
    /// Pre-operational.
    PreOperational,
    /// Operational.
    Operational,
    /// Stopped.
    Stopped,
}

/// A segmented SDO transfer in progress.
#[derive(Clone, Debug, PartialEq, Eq)]
enum Transfer {
    Upload {
        addr: ObjectAddr,
        data: Vec<u8>,
        pos: usize,
        toggle: bool,
    },
    Download {
        addr: ObjectAddr,
        data: Vec<u8>,
        toggle: bool,
    },
}

/// What a drive counted.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct DriveCounters {
    /// SYNCs seen while operational.
    pub syncs: u64,
    /// RPDOs applied.
    pub rpdos: u64,
    /// TPDOs sent.
    pub tpdos: u64,
    /// SDO aborts sent.
    pub sdo_aborts: u64,
    /// EMCYs sent.
    pub emcys: u64,
    /// Heartbeats sent.
    pub heartbeats: u64,
}

/// One simulated CiA 402 drive (see the [module docs](self)).
#[derive(Debug)]
pub struct SimDrive {
    config: SimDriveConfig,
    od: ObjectDictionary,
    defaults: ObjectDictionary,
    nmt: SimNmt,
    state: State,
    last_controlword: u16,
    joint: JointSim,
    /// The joint follows CSP targets (otherwise it was told to brake).
    following: bool,
    faults: DriveFaults,
    sdo: Option<Transfer>,
    /// RPDO payloads received, applied at the next SYNC (synchronous transmission types).
    rpdo_pending: [Option<([u8; 8], usize)>; 4],
    /// SYNCs counted per TPDO (for transmission types 2..=240).
    sync_counts: [u8; 4],
    powered_at_ns: Option<u64>,
    next_heartbeat_ns: u64,
    dyn_ns: u64,
    counters: DriveCounters,
}

fn f(id: u16, data: &[u8]) -> CanFrame {
    CanFrame::standard(id, data)
        .unwrap_or_else(|_| unreachable!("CANopen ids are 11-bit, payloads <= 8"))
}

impl SimDrive {
    /// A drive, powered off until its first [`SimDrive::tick`].
    pub fn new(config: SimDriveConfig) -> Self {
        let od = Self::dictionary(&config);
        let joint = JointSim::new(
            config.initial_position,
            config.limits,
            config.encoder_quantum,
        );
        Self {
            defaults: od.clone(),
            od,
            nmt: SimNmt::Initialising,
            state: State::NotReadyToSwitchOn,
            last_controlword: 0,
            joint,
            following: false,
            faults: DriveFaults::default(),
            sdo: None,
            rpdo_pending: [None; 4],
            sync_counts: [0; 4],
            powered_at_ns: None,
            next_heartbeat_ns: 0,
            dyn_ns: 0,
            counters: DriveCounters::default(),
            config,
        }
    }

    fn dictionary(c: &SimDriveConfig) -> ObjectDictionary {
        use Access::{Const, Ro, Rw};
        let n = u32::from(c.node.get());
        let mut od = ObjectDictionary::new();
        od.add(obj::DEVICE_TYPE, 0, Const, false, 4, 0x0002_0192);
        od.add(obj::ERROR_REGISTER, 0, Ro, false, 1, 0);
        od.add(obj::CYCLE_PERIOD, 0, Rw, false, 4, 0);
        od.add_string(obj::DEVICE_NAME, 0, Const, &c.device_name);
        // Manufacturer-specific, writable string (exercises segmented downloads).
        od.add_string(APPLICATION_LABEL, 0, Rw, "unnamed axis");
        od.add(obj::PRODUCER_HEARTBEAT, 0, Rw, false, 2, 0);
        od.add(obj::IDENTITY, 0, Const, false, 1, 4);
        od.add(obj::IDENTITY, 1, Ro, false, 4, c.vendor_id);
        od.add(obj::IDENTITY, 2, Ro, false, 4, c.product_code);
        od.add(obj::IDENTITY, 3, Ro, false, 4, 0x0001_0000);
        od.add(obj::IDENTITY, 4, Ro, false, 4, 0x5151_0000 | n);
        let rpdo_default_cob = [0x200, 0x300, 0x400, 0x500];
        let tpdo_default_cob = [0x180, 0x280, 0x380, 0x480];
        for i in 0..4u16 {
            // RPDO1 and TPDO1 valid by default (CiA 402 predefined set), the rest disabled;
            // default mappings differ from what the master wants, so it must configure them.
            let valid = if i == 0 { 0 } else { COB_ID_INVALID };
            od.add(obj::RPDO1_COMM + i, 0, Const, false, 1, 2);
            od.add(
                obj::RPDO1_COMM + i,
                1,
                Rw,
                false,
                4,
                valid | (rpdo_default_cob[i as usize] + n),
            );
            od.add(obj::RPDO1_COMM + i, 2, Rw, false, 1, 0xFF);
            od.add(obj::TPDO1_COMM + i, 0, Const, false, 1, 2);
            od.add(
                obj::TPDO1_COMM + i,
                1,
                Rw,
                false,
                4,
                valid | (tpdo_default_cob[i as usize] + n),
            );
            od.add(obj::TPDO1_COMM + i, 2, Rw, false, 1, 0xFF);
            od.add(obj::RPDO1_MAP + i, 0, Rw, false, 1, u32::from(i == 0));
            od.add(obj::TPDO1_MAP + i, 0, Rw, false, 1, u32::from(i == 0));
            for s in 1..=8 {
                od.add(obj::RPDO1_MAP + i, s, Rw, false, 4, 0);
                od.add(obj::TPDO1_MAP + i, s, Rw, false, 4, 0);
            }
        }
        od.set_u32(obj::RPDO1_MAP, 1, 0x6040_0010);
        od.set_u32(obj::TPDO1_MAP, 1, 0x6041_0010);
        od.add(obj::ERROR_CODE, 0, Ro, true, 2, 0);
        od.add(obj::CONTROLWORD, 0, Rw, true, 2, 0);
        od.add(obj::STATUSWORD, 0, Ro, true, 2, 0);
        od.add(obj::MODES_OF_OPERATION, 0, Rw, true, 1, 0);
        od.add(obj::MODES_OF_OPERATION_DISPLAY, 0, Ro, true, 1, 0);
        od.add(obj::POSITION_ACTUAL, 0, Ro, true, 4, 0);
        od.add(obj::VELOCITY_ACTUAL, 0, Ro, true, 4, 0);
        od.add(obj::TORQUE_ACTUAL, 0, Ro, true, 2, 0);
        od.add(obj::TARGET_POSITION, 0, Rw, true, 4, 0);
        od.add(obj::INTERPOLATION_PERIOD, 0, Const, false, 1, 2);
        od.add(obj::INTERPOLATION_PERIOD, 1, Rw, false, 1, 1);
        od.add(obj::INTERPOLATION_PERIOD, 2, Rw, false, 1, 0xFD);
        od
    }

    /// The node id.
    pub fn node(&self) -> NodeId {
        self.config.node
    }

    /// The configuration.
    pub fn config(&self) -> &SimDriveConfig {
        &self.config
    }

    /// The CiA 402 state.
    pub fn state(&self) -> State {
        self.state
    }

    /// The NMT state.
    pub fn nmt(&self) -> SimNmt {
        self.nmt
    }

    /// The joint.
    pub fn joint(&self) -> &JointSim {
        &self.joint
    }

    /// The object dictionary.
    pub fn od(&self) -> &ObjectDictionary {
        &self.od
    }

    /// Counters.
    pub fn counters(&self) -> DriveCounters {
        self.counters
    }

    /// The injected faults, to change them.
    pub fn faults_mut(&mut self) -> &mut DriveFaults {
        &mut self.faults
    }

    /// Injects a drive fault now: EMCY `code` (with the matching error register), 0x603F and
    /// 0x1001 set, state machine to fault reaction active (then fault at the next tick). The
    /// EMCY goes into `out`.
    pub fn inject_fault(&mut self, code: u16, out: &mut Vec<CanFrame>) {
        if let Some((s, _)) = cia402::device_transition(self.state, Event::FaultDetected) {
            self.state = s;
            let register = error_register_for(code);
            self.od.set_u32(obj::ERROR_CODE, 0, u32::from(code));
            self.od.set_u32(obj::ERROR_REGISTER, 0, u32::from(register));
            self.emcy(code, register, out);
        }
    }

    fn emcy(&mut self, code: u16, register: u8, out: &mut Vec<CanFrame>) {
        if self.nmt == SimNmt::Initialising || self.nmt == SimNmt::Stopped {
            return;
        }
        let e = Emcy {
            code,
            register,
            manufacturer: [0; 5],
        };
        out.push(f(
            cob::EMCY + u16::from(self.config.node.get()),
            &e.encode(),
        ));
        self.counters.emcys += 1;
    }

    fn nmt_code(&self) -> NmtState {
        match self.nmt {
            SimNmt::Initialising | SimNmt::PreOperational => NmtState::PreOperational,
            SimNmt::Operational => NmtState::Operational,
            SimNmt::Stopped => NmtState::Stopped,
        }
    }

    /// Boots (power-on, reset node or reset communication): boot-up message, pre-operational.
    fn boot(&mut self, now_ns: u64, out: &mut Vec<CanFrame>) {
        self.nmt = SimNmt::PreOperational;
        self.sdo = None;
        self.rpdo_pending = [None; 4];
        self.sync_counts = [0; 4];
        out.push(NmtState::BootUp.heartbeat_frame(self.config.node));
        self.next_heartbeat_ns = now_ns;
        if self.state == State::NotReadyToSwitchOn {
            if let Some((s, _)) = cia402::device_transition(self.state, Event::Initialised) {
                self.state = s;
            }
        }
    }

    /// Advances time to `now_ns`: power-on boot, dynamics, fault reaction, heartbeat.
    pub fn tick(&mut self, now_ns: u64, out: &mut Vec<CanFrame>) {
        if self.faults.absent {
            self.dyn_ns = now_ns;
            return;
        }
        let powered = *self.powered_at_ns.get_or_insert(now_ns);
        if self.dyn_ns == 0 {
            self.dyn_ns = now_ns;
        }
        let step = self.config.step_ns.max(1);
        while self.dyn_ns + step <= now_ns {
            self.dyn_ns += step;
            self.joint.step(step as f64 * 1e-9);
        }
        if self.nmt == SimNmt::Initialising {
            if now_ns >= powered + self.config.boot_delay_ns {
                self.boot(now_ns, out);
            }
            return;
        }
        if self.state == State::FaultReactionActive {
            self.joint.brake();
            if let Some((s, _)) = cia402::device_transition(self.state, Event::FaultReactionDone) {
                self.state = s;
            }
        }
        let period_ms = self.od.get_u32(obj::PRODUCER_HEARTBEAT, 0);
        if period_ms > 0 && now_ns >= self.next_heartbeat_ns {
            self.next_heartbeat_ns = now_ns + u64::from(period_ms) * 1_000_000;
            if !self.faults.heartbeat_silent {
                out.push(self.nmt_code().heartbeat_frame(self.config.node));
                self.counters.heartbeats += 1;
            }
        }
    }

    /// Handles one received frame at `now_ns`; replies go into `out`.
    pub fn handle(&mut self, frame: &CanFrame, now_ns: u64, out: &mut Vec<CanFrame>) {
        if self.faults.absent || self.nmt == SimNmt::Initialising {
            return;
        }
        if frame.is_error_frame() || frame.is_remote() || frame.id().is_extended() {
            return;
        }
        let id = frame.id().as_raw() as u16;
        let me = u16::from(self.config.node.get());
        if id == cob::NMT {
            if let Some((cmd, target)) = NmtCommand::decode(frame.data()) {
                if target == 0 || u16::from(target) == me {
                    self.on_nmt(cmd, now_ns, out);
                }
            }
            return;
        }
        if self.nmt == SimNmt::Stopped {
            return;
        }
        if id == cob::SYNC {
            if self.nmt == SimNmt::Operational {
                self.on_sync(out);
            }
            return;
        }
        if id == cob::SDO_RX + me {
            self.on_sdo(frame.data(), out);
            return;
        }
        if self.nmt == SimNmt::Operational {
            for i in 0..4u16 {
                let cob_id = self.od.get_u32(obj::RPDO1_COMM + i, 1);
                if cob_id & COB_ID_INVALID == 0 && cob_id & 0x7FF == u32::from(id) {
                    let mut b = [0u8; 8];
                    let n = frame.data_len().min(8);
                    b[..n].copy_from_slice(frame.data());
                    let ttype = self.od.get_u32(obj::RPDO1_COMM + i, 2);
                    if ttype >= 0xFE {
                        self.apply_rpdo(i, &b[..n], out);
                    } else {
                        self.rpdo_pending[usize::from(i)] = Some((b, n));
                    }
                }
            }
        }
    }

    fn on_nmt(&mut self, cmd: NmtCommand, now_ns: u64, out: &mut Vec<CanFrame>) {
        match cmd {
            NmtCommand::Start => self.nmt = SimNmt::Operational,
            NmtCommand::Stop => self.nmt = SimNmt::Stopped,
            NmtCommand::EnterPreOperational => self.nmt = SimNmt::PreOperational,
            NmtCommand::ResetCommunication => {
                self.od.restore(&self.defaults, 0x1000..=0x1FFF);
                self.boot(now_ns, out);
            }
            NmtCommand::ResetNode => {
                self.od = self.defaults.clone();
                if !self.state.is_fault() {
                    self.state = State::NotReadyToSwitchOn;
                }
                self.last_controlword = 0;
                self.joint.brake();
                self.boot(now_ns, out);
            }
        }
    }

    /// Refreshes the dictionary's process values from the drive.
    fn refresh(&mut self) {
        let sw = self.state.statusword_bits() | cia402::sw::REMOTE;
        self.od.set_u32(obj::STATUSWORD, 0, u32::from(sw));
        self.od
            .set_u32(obj::POSITION_ACTUAL, 0, self.joint.encoder_counts() as u32);
        self.od.set_u32(
            obj::VELOCITY_ACTUAL,
            0,
            self.joint.velocity.round() as i32 as u32,
        );
        let torque =
            (self.joint.acceleration / self.joint.limits.max_acceleration * 800.0).round() as i16;
        self.od
            .set_u32(obj::TORQUE_ACTUAL, 0, u32::from(torque as u16));
    }

    fn on_sync(&mut self, out: &mut Vec<CanFrame>) {
        self.counters.syncs += 1;
        for i in 0..4u16 {
            if let Some((b, n)) = self.rpdo_pending[usize::from(i)].take() {
                self.apply_rpdo(i, &b[..n], out);
            }
        }
        self.refresh();
        for i in 0..4u16 {
            let cob_id = self.od.get_u32(obj::TPDO1_COMM + i, 1);
            let ttype = self.od.get_u32(obj::TPDO1_COMM + i, 2) as u8;
            if cob_id & COB_ID_INVALID != 0 || ttype == 0 || ttype > 240 {
                continue;
            }
            let c = &mut self.sync_counts[usize::from(i)];
            *c += 1;
            if *c < ttype {
                continue;
            }
            *c = 0;
            let mut b = [0u8; 8];
            let mut len = 0;
            for s in 1..=self.od.get_u32(obj::TPDO1_MAP + i, 0) as u8 {
                let e = MapEntry::from_u32(self.od.get_u32(obj::TPDO1_MAP + i, s));
                let n = usize::from(e.bits / 8);
                let v = self.od.read(ObjectAddr::new(e.index, e.sub)).unwrap_or(&[]);
                let m = n.min(v.len()).min(8 - len);
                b[len..len + m].copy_from_slice(&v[..m]);
                len += n.min(8 - len);
            }
            out.push(f((cob_id & 0x7FF) as u16, &b[..len]));
            self.counters.tpdos += 1;
        }
    }

    fn apply_rpdo(&mut self, i: u16, data: &[u8], out: &mut Vec<CanFrame>) {
        let count = self.od.get_u32(obj::RPDO1_MAP + i, 0) as u8;
        let mut total = 0usize;
        for s in 1..=count {
            total +=
                usize::from(MapEntry::from_u32(self.od.get_u32(obj::RPDO1_MAP + i, s)).bits / 8);
        }
        if data.len() < total {
            // CiA 301: PDO not processed due to length error.
            self.emcy(0x8210, 0x10, out);
            return;
        }
        self.counters.rpdos += 1;
        let mut pos = 0;
        for s in 1..=count {
            let e = MapEntry::from_u32(self.od.get_u32(obj::RPDO1_MAP + i, s));
            let n = usize::from(e.bits / 8);
            let addr = ObjectAddr::new(e.index, e.sub);
            self.od.set(addr, &data[pos..pos + n]);
            pos += n;
            self.after_write(addr, out);
        }
    }

    /// Reacts to a new value of an application object.
    fn after_write(&mut self, addr: ObjectAddr, out: &mut Vec<CanFrame>) {
        match addr.index {
            obj::CONTROLWORD => {
                let cw = self.od.get_u32(obj::CONTROLWORD, 0) as u16;
                let cmd = Command::decode(cw, self.last_controlword);
                self.last_controlword = cw;
                // "3 + 4": enable operation from ready to switch on goes through switched on.
                for _ in 0..2 {
                    if self.faults.never_enable
                        && cmd == Command::EnableOperation
                        && self.state == State::SwitchedOn
                    {
                        break;
                    }
                    let Some((s, n)) = cia402::device_transition(self.state, Event::Command(cmd))
                    else {
                        break;
                    };
                    self.state = s;
                    if n == 15 {
                        self.od.set_u32(obj::ERROR_CODE, 0, 0);
                        self.od.set_u32(obj::ERROR_REGISTER, 0, 0);
                        self.emcy(0, 0, out);
                    }
                    if n != 3 {
                        break;
                    }
                }
                self.follow();
            }
            obj::TARGET_POSITION | obj::MODES_OF_OPERATION => self.follow(),
            _ => {}
        }
    }

    /// Sets the joint's target: the CSP target while enabled in CSP (interpolated over the
    /// interpolation period 0x60C2), else brake to rest.
    fn follow(&mut self) {
        let csp = self.od.get_u32(obj::MODES_OF_OPERATION_DISPLAY, 0) as u8 as i8 == obj::MODE_CSP;
        if self.state == State::OperationEnabled && csp {
            let mut t = f64::from(self.od.get_u32(obj::TARGET_POSITION, 0) as i32);
            if let Some((lo, hi)) = self.config.range {
                t = t.clamp(lo, hi);
            }
            if !self.following || t != self.joint.target {
                self.joint.set_target(t, self.interpolation_period_s());
            }
            self.following = true;
        } else if self.following || self.state.is_fault() {
            self.joint.brake();
            self.following = false;
        }
    }

    /// 0x60C2 in seconds (4 ms if unset or invalid).
    fn interpolation_period_s(&self) -> f64 {
        let v = f64::from(self.od.get_u32(obj::INTERPOLATION_PERIOD, 1) as u8);
        let e = i32::from(self.od.get_u32(obj::INTERPOLATION_PERIOD, 2) as u8 as i8);
        let p = v * 10f64.powi(e);
        if p > 0.0 && p < 1.0 { p } else { 0.004 }
    }

    fn abort(&mut self, addr: ObjectAddr, code: AbortCode, out: &mut Vec<CanFrame>) {
        self.sdo = None;
        self.counters.sdo_aborts += 1;
        out.push(Response::Abort { addr, code }.to_frame(self.config.node));
    }

    /// Validates and performs an SDO write (dictionary checks, then object semantics).
    fn sdo_write(
        &mut self,
        addr: ObjectAddr,
        data: &[u8],
        out: &mut Vec<CanFrame>,
    ) -> Result<(), AbortCode> {
        self.od.check_write(addr, data.len())?;
        let mut w = [0u8; 4];
        let n = data.len().min(4);
        w[..n].copy_from_slice(&data[..n]);
        let value = u32::from_le_bytes(w);
        let map_of = |index: u16| match index {
            0x1600..=0x1603 => Some((index - 0x1600, obj::RPDO1_COMM + index - 0x1600, true)),
            0x1A00..=0x1A03 => Some((index - 0x1A00, obj::TPDO1_COMM + index - 0x1A00, false)),
            _ => None,
        };
        if let Some((_, comm, receive)) = map_of(addr.index) {
            if self.od.get_u32(comm, 1) & COB_ID_INVALID == 0 {
                return Err(AbortCode::DEVICE_STATE); // mapping of a valid PDO
            }
            if addr.sub == 0 {
                let count = value as u8;
                if count > 8 {
                    return Err(AbortCode::VALUE_TOO_HIGH);
                }
                let mut bits = 0u32;
                for s in 1..=count {
                    let e = MapEntry::from_u32(self.od.get_u32(addr.index, s));
                    let target = self
                        .od
                        .entry(ObjectAddr::new(e.index, e.sub))
                        .ok_or(AbortCode::NOT_MAPPABLE)?;
                    let writable = matches!(target.access, Access::Rw | Access::Wo);
                    if !target.mappable
                        || target.data.len() * 8 != usize::from(e.bits)
                        || (receive && !writable)
                    {
                        return Err(AbortCode::NOT_MAPPABLE);
                    }
                    bits += u32::from(e.bits);
                }
                if bits > 64 {
                    return Err(AbortCode::PDO_TOO_LONG);
                }
            } else if self.od.get_u32(addr.index, 0) != 0 {
                return Err(AbortCode::UNSUPPORTED_ACCESS); // entries change only while count is 0
            }
        }
        if addr.index == obj::MODES_OF_OPERATION {
            let mode = value as u8 as i8;
            if mode != obj::MODE_CSP && mode != 0 {
                return Err(AbortCode::INVALID_VALUE);
            }
            self.od
                .set_u32(obj::MODES_OF_OPERATION_DISPLAY, 0, u32::from(mode as u8));
        }
        let comm =
            (0x1400..=0x1403).contains(&addr.index) || (0x1800..=0x1803).contains(&addr.index);
        if comm && addr.sub == 1 && value & 0x7FFF_F800 != 0 {
            return Err(AbortCode::INVALID_VALUE); // a COB-ID must be 11-bit (bit 31: invalid)
        }
        self.od.set(addr, data);
        self.after_write(addr, out);
        Ok(())
    }

    fn on_sdo(&mut self, data: &[u8], out: &mut Vec<CanFrame>) {
        let node = self.config.node;
        let Some(req) = Request::decode(data) else {
            self.abort(ObjectAddr::new(0, 0), AbortCode::BAD_COMMAND, out);
            return;
        };
        self.refresh();
        match req {
            Request::InitiateUpload { addr } => {
                self.sdo = None;
                match self.od.read(addr) {
                    Err(code) => self.abort(addr, code, out),
                    Ok(v) if v.len() <= 4 => {
                        let mut d = [0; 4];
                        d[..v.len()].copy_from_slice(v);
                        let r = Response::InitiateUpload {
                            addr,
                            expedited: true,
                            size: Some(v.len() as u32),
                            data: d,
                        };
                        out.push(r.to_frame(node));
                    }
                    Ok(v) => {
                        let size = v.len() as u32;
                        self.sdo = Some(Transfer::Upload {
                            addr,
                            data: v.to_vec(),
                            pos: 0,
                            toggle: false,
                        });
                        out.push(
                            Response::InitiateUpload {
                                addr,
                                expedited: false,
                                size: Some(size),
                                data: [0; 4],
                            }
                            .to_frame(node),
                        );
                    }
                }
            }
            Request::UploadSegment { toggle } => match self.sdo.take() {
                Some(Transfer::Upload {
                    addr,
                    data,
                    pos,
                    toggle: t,
                }) => {
                    if t != toggle {
                        self.abort(addr, AbortCode::TOGGLE_BIT, out);
                        return;
                    }
                    let end = (pos + 7).min(data.len());
                    let mut d = [0; 7];
                    d[..end - pos].copy_from_slice(&data[pos..end]);
                    let last = end == data.len();
                    out.push(
                        Response::UploadSegment {
                            toggle,
                            last,
                            len: (end - pos) as u8,
                            data: d,
                        }
                        .to_frame(node),
                    );
                    if !last {
                        self.sdo = Some(Transfer::Upload {
                            addr,
                            data,
                            pos: end,
                            toggle: !toggle,
                        });
                    }
                }
                _ => self.abort(ObjectAddr::new(0, 0), AbortCode::BAD_COMMAND, out),
            },
            Request::InitiateDownload {
                addr,
                expedited: true,
                size,
                data,
            } => {
                self.sdo = None;
                let len = match size {
                    Some(n) => n as usize,
                    None => self.od.entry(addr).map_or(4, |e| e.data.len().min(4)),
                };
                match self.sdo_write(addr, &data[..len.min(4)], out) {
                    Ok(()) => out.push(Response::InitiateDownload { addr }.to_frame(node)),
                    Err(code) => self.abort(addr, code, out),
                }
            }
            Request::InitiateDownload {
                addr,
                expedited: false,
                size,
                ..
            } => {
                // Check what can be checked before the data arrives.
                let check = self.od.check_write(addr, size.map_or(0, |s| s as usize));
                match check {
                    Err(code) if code != AbortCode::TOO_SHORT || size.is_some() => {
                        self.abort(addr, code, out)
                    }
                    _ => {
                        self.sdo = Some(Transfer::Download {
                            addr,
                            data: Vec::new(),
                            toggle: false,
                        });
                        out.push(Response::InitiateDownload { addr }.to_frame(node));
                    }
                }
            }
            Request::DownloadSegment {
                toggle,
                last,
                len,
                data,
            } => match self.sdo.take() {
                Some(Transfer::Download {
                    addr,
                    data: mut buf,
                    toggle: t,
                }) => {
                    if t != toggle {
                        self.abort(addr, AbortCode::TOGGLE_BIT, out);
                        return;
                    }
                    buf.extend_from_slice(&data[..usize::from(len.min(7))]);
                    if last {
                        match self.sdo_write(addr, &buf, out) {
                            Ok(()) => out.push(Response::DownloadSegment { toggle }.to_frame(node)),
                            Err(code) => self.abort(addr, code, out),
                        }
                    } else {
                        out.push(Response::DownloadSegment { toggle }.to_frame(node));
                        self.sdo = Some(Transfer::Download {
                            addr,
                            data: buf,
                            toggle: !toggle,
                        });
                    }
                }
                _ => self.abort(ObjectAddr::new(0, 0), AbortCode::BAD_COMMAND, out),
            },
            Request::Abort { .. } => self.sdo = None,
        }
    }
}

/// What a [`SimBus`] counted.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SimBusStats {
    /// Frames received.
    pub received: u64,
    /// Frames sent.
    pub sent: u64,
    /// Frames that could not be sent (queue full, bus-off).
    pub send_errors: u64,
}

/// Simulated drives on CAN endpoints, polled by the caller.
#[derive(Debug)]
pub struct SimBus<T: CanTransport> {
    clock: Arc<dyn Clock>,
    drives: Vec<SimDrive>,
    /// Endpoints: one per drive, or a single shared one.
    ports: Vec<T>,
    out: Vec<CanFrame>,
    stats: SimBusStats,
}

impl<T: CanTransport> SimBus<T> {
    /// Drives on endpoints: `ports` has one endpoint per drive (each drive then arbitrates
    /// for itself, like real nodes), or exactly one that all drives share.
    ///
    /// # Panics
    /// When `ports` is neither one nor one per drive.
    pub fn new(clock: Arc<dyn Clock>, drives: Vec<SimDrive>, ports: Vec<T>) -> Self {
        assert!(
            ports.len() == 1 || ports.len() == drives.len(),
            "one port, or one per drive"
        );
        Self {
            clock,
            drives,
            ports,
            out: Vec::with_capacity(64),
            stats: SimBusStats::default(),
        }
    }

    /// The drives.
    pub fn drives(&self) -> &[SimDrive] {
        &self.drives
    }

    /// The drives, mutably (to inject faults).
    pub fn drives_mut(&mut self) -> &mut [SimDrive] {
        &mut self.drives
    }

    /// The drive with node id `node`.
    pub fn drive_mut(&mut self, node: u8) -> Option<&mut SimDrive> {
        self.drives.iter_mut().find(|d| d.node().get() == node)
    }

    /// Counters.
    pub fn stats(&self) -> SimBusStats {
        self.stats
    }

    fn port_of(&self, drive: usize) -> usize {
        if self.ports.len() == 1 { 0 } else { drive }
    }

    fn flush(&mut self, port: usize) {
        for fr in self.out.drain(..) {
            match self.ports[port].send(&fr) {
                Ok(()) => self.stats.sent += 1,
                Err(_) => self.stats.send_errors += 1,
            }
        }
    }

    fn handle_on(&mut self, port: usize, frame: &CanFrame, now: u64) {
        self.stats.received += 1;
        for i in 0..self.drives.len() {
            if self.port_of(i) == port {
                self.drives[i].handle(frame, now, &mut self.out);
                self.flush(port);
            }
        }
    }

    /// Injects a drive fault on `node` now (EMCY sent at once).
    pub fn inject_fault(&mut self, node: u8, code: u16) {
        if let Some(i) = self.drives.iter().position(|d| d.node().get() == node) {
            self.drives[i].inject_fault(code, &mut self.out);
            self.flush(self.port_of(i));
        }
    }

    /// Advances every drive to now and handles every frame that is ready. Never blocks.
    ///
    /// # Errors
    /// A receive error of an endpoint.
    pub fn poll(&mut self) -> Result<(), CanError> {
        let now = self.clock.now_ns();
        for i in 0..self.drives.len() {
            self.drives[i].tick(now, &mut self.out);
            self.flush(self.port_of(i));
        }
        for p in 0..self.ports.len() {
            while let Some(rx) = self.ports[p].try_recv()? {
                self.handle_on(p, &rx.frame, now);
            }
        }
        Ok(())
    }

    /// Waits up to `timeout` for a frame on the first endpoint (use with one shared endpoint,
    /// on a real clock), handles it, then [`SimBus::poll`]s.
    ///
    /// # Errors
    /// A receive error.
    pub fn wait_and_poll(&mut self, timeout: Duration) -> Result<(), CanError> {
        if let Some(rx) = self.ports[0].recv(timeout)? {
            let now = self.clock.now_ns();
            self.handle_on(0, &rx.frame, now);
        }
        self.poll()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn drive() -> (SimDrive, Vec<CanFrame>) {
        let mut d = SimDrive::new(SimDriveConfig::joint(NodeId::new(4).unwrap(), 1234.0));
        let mut out = Vec::new();
        d.tick(1, &mut out);
        d.tick(2_000_000, &mut out);
        assert_eq!(out.len(), 1, "boot-up");
        assert_eq!((out[0].id().as_raw(), out[0].data()), (0x704, &[0u8][..]));
        out.clear();
        (d, out)
    }

    fn sdo(d: &mut SimDrive, out: &mut Vec<CanFrame>, req: Request) -> Response {
        out.clear();
        d.handle(&req.to_frame(d.node()), 3_000_000, out);
        assert_eq!(out.len(), 1);
        assert_eq!(out[0].id().as_raw(), 0x584);
        Response::decode(out[0].data()).unwrap()
    }

    fn write(
        d: &mut SimDrive,
        out: &mut Vec<CanFrame>,
        index: u16,
        sub: u8,
        value: u32,
        len: u32,
    ) -> Response {
        let req = Request::InitiateDownload {
            addr: ObjectAddr::new(index, sub),
            expedited: true,
            size: Some(len),
            data: value.to_le_bytes(),
        };
        sdo(d, out, req)
    }

    #[test]
    fn broadcast_nmt_and_node_addressing() {
        let (mut d, mut out) = drive();
        d.handle(&NmtCommand::Start.to_frame(None), 3, &mut out);
        assert_eq!(d.nmt(), SimNmt::Operational);
        d.handle(
            &NmtCommand::Stop.to_frame(Some(NodeId::new(5).unwrap())),
            3,
            &mut out,
        );
        assert_eq!(d.nmt(), SimNmt::Operational, "addressed to another node");
        d.handle(&NmtCommand::Stop.to_frame(Some(d.node())), 3, &mut out);
        assert_eq!(d.nmt(), SimNmt::Stopped);
        // Stopped: SDO is not served.
        d.handle(
            &Request::InitiateUpload {
                addr: ObjectAddr::new(0x1000, 0),
            }
            .to_frame(d.node()),
            3,
            &mut out,
        );
        assert!(out.is_empty());
    }

    #[test]
    fn tpdo_layout_follows_the_mapping_written_by_sdo() {
        let (mut d, mut out) = drive();
        let ok = |r: Response| assert!(matches!(r, Response::InitiateDownload { .. }), "{r:?}");
        // TPDO3 (disabled by default): position actual then statusword, on 0x390, every SYNC.
        ok(write(&mut d, &mut out, 0x1802, 1, 0x8000_0390, 4));
        ok(write(&mut d, &mut out, 0x1A02, 0, 0, 1));
        ok(write(&mut d, &mut out, 0x1A02, 1, 0x6064_0020, 4));
        ok(write(&mut d, &mut out, 0x1A02, 2, 0x6041_0010, 4));
        ok(write(&mut d, &mut out, 0x1A02, 0, 2, 1));
        ok(write(&mut d, &mut out, 0x1802, 2, 1, 1));
        ok(write(&mut d, &mut out, 0x1802, 1, 0x390, 4));
        // Refused: mapping while valid, a non-mappable object, too many bits.
        let aborted = |r: Response| match r {
            Response::Abort { code, .. } => code,
            other => panic!("expected an abort, got {other:?}"),
        };
        assert_eq!(
            aborted(write(&mut d, &mut out, 0x1A02, 0, 0, 1)),
            AbortCode::DEVICE_STATE
        );
        ok(write(&mut d, &mut out, 0x1A03, 1, 0x1000_0020, 4)); // device type: not mappable
        assert_eq!(
            aborted(write(&mut d, &mut out, 0x1A03, 0, 1, 1)),
            AbortCode::NOT_MAPPABLE
        );
        for s in 1..=3 {
            ok(write(&mut d, &mut out, 0x1A03, s, 0x6064_0020, 4));
        }
        assert_eq!(
            aborted(write(&mut d, &mut out, 0x1A03, 0, 3, 1)),
            AbortCode::PDO_TOO_LONG
        );
        assert_eq!(
            aborted(write(&mut d, &mut out, 0x1802, 1, 0x0000_0900, 4)),
            AbortCode::INVALID_VALUE
        );
        d.handle(&NmtCommand::Start.to_frame(None), 3, &mut out);
        out.clear();
        d.handle(
            &CanFrame::standard(0x080, &[]).unwrap(),
            4_000_000,
            &mut out,
        );
        let f = out
            .iter()
            .find(|f| f.id().as_raw() == 0x390)
            .expect("TPDO3");
        let mut want = 1234i32.to_le_bytes().to_vec();
        want.extend_from_slice(&0x0240u16.to_le_bytes()); // switch on disabled + remote
        assert_eq!(f.data(), &want[..]);
    }
}
