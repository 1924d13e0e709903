//! One CiA 402 axis as the master sees it: its configuration plan, SDO client, heartbeat
//! consumer, state-machine bookkeeping and latest feedback.
//!
//! [`Axis`] holds no transport: the [`BusMaster`](super::BusMaster) feeds it frames and sends
//! what it returns. Its cyclic methods ([`Axis::rpdo_frame`], [`Axis::accept_tpdo1`],
//! [`Axis::accept_tpdo2`]) are O(1) and never allocate.

use super::cia402::{self, Goal, State};
use super::emcy::Emcy;
use super::nmt::{HeartbeatConsumer, NmtState};
use super::pdo::{self, SdoWrite};
use super::scale::{GripperScale, JointScale, ScaleError};
use super::sdo::SdoClient;
use super::{NodeId, ObjectAddr, cob, obj};
use crate::can::CanFrame;

/// What an axis moves, and how its command maps to drive counts.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum AxisKind {
    /// A joint: commands and feedback in radians.
    Joint(JointScale),
    /// A gripper: commands and feedback as opening in `[0, 1]`.
    Gripper(GripperScale),
}

impl AxisKind {
    /// Command (rad or opening) -> counts.
    ///
    /// # Errors
    /// As [`JointScale::to_counts`] / [`GripperScale::to_counts`].
    pub fn to_counts(&self, value: f64) -> Result<i32, ScaleError> {
        match self {
            Self::Joint(s) => s.to_counts(value),
            Self::Gripper(s) => s.to_counts(value),
        }
    }

    /// Counts -> rad or opening.
    pub fn from_counts(&self, counts: i32) -> f64 {
        match self {
            Self::Joint(s) => s.to_rad(counts),
            Self::Gripper(s) => s.to_opening(counts),
        }
    }

    /// Counts/s -> rad/s or opening/s.
    pub fn velocity_from_counts(&self, counts_per_s: i32) -> f64 {
        match self {
            Self::Joint(s) => s.velocity_to_rad_s(counts_per_s),
            Self::Gripper(s) => s.to_opening(counts_per_s) - s.to_opening(0),
        }
    }
}

/// What a step of the configuration plan checks after reading.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Check {
    /// 0x1000: low 16 bits must be 402.
    DeviceType,
    /// 0x1018:01 vendor id: stored.
    VendorId,
    /// 0x6061 must read CSP.
    ModeCsp,
    /// 0x6064: becomes the hold target.
    PositionActual,
}

/// One step of an axis's SDO configuration.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum PlanStep {
    /// Read and check.
    Read(ObjectAddr, Check),
    /// Write.
    Write(SdoWrite),
}

/// Where an axis is in the start-up sequence.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum AxisStartup {
    /// Not started.
    Idle,
    /// NMT reset communication sent at this time (ns); waiting for the boot-up message.
    WaitBootUp {
        /// When the reset was sent, ns.
        since_ns: u64,
    },
    /// Running SDO configuration step `step`.
    Configure {
        /// Index into the plan.
        step: usize,
    },
    /// Configured, waiting for the others (NMT start goes to all together).
    Configured,
    /// NMT started; driving the state machine to operation enabled.
    Enabling,
    /// Operation enabled in CSP.
    Ready,
}

/// Latest feedback of one axis.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct AxisFeedback {
    /// Statusword 0x6041.
    pub statusword: u16,
    /// Decoded state (`None` before the first TPDO1, or for an invalid statusword).
    pub state: Option<State>,
    /// Position actual 0x6064, counts.
    pub position_counts: i32,
    /// Velocity actual 0x606C, counts/s.
    pub velocity_counts: i32,
    /// Torque actual 0x6077, per mille of rated torque.
    pub torque_permille: i16,
    /// Position in rad (joint) or opening `[0, 1]` (gripper).
    pub position: f64,
    /// Velocity in rad/s (joint) or opening/s (gripper).
    pub velocity: f64,
    /// Arrival of the last TPDO1, ns (0: never).
    pub tpdo1_ns: u64,
    /// Arrival of the last TPDO2, ns (0: never).
    pub tpdo2_ns: u64,
}

/// One CiA 402 node on a bus (see the [module docs](self)).
#[derive(Debug)]
pub struct Axis {
    pub(crate) node: NodeId,
    pub(crate) kind: AxisKind,
    pub(crate) sdo: SdoClient,
    pub(crate) heartbeat: HeartbeatConsumer,
    pub(crate) plan: Vec<PlanStep>,
    pub(crate) startup: AxisStartup,
    pub(crate) feedback: AxisFeedback,
    /// Last EMCY, and how many arrived.
    pub(crate) last_emcy: Option<Emcy>,
    pub(crate) emcy_count: u32,
    pub(crate) vendor_id: Option<u32>,
    /// Where the state machine is driven.
    pub(crate) goal: Goal,
    /// Controlword sent last.
    pub(crate) last_controlword: u16,
    /// Target sent in the RPDO, counts.
    pub(crate) target_counts: i32,
    /// The application commanded `target_counts` (otherwise it holds the actual position).
    pub(crate) commanded: bool,
    /// TPDO1 / TPDO2 received in the current cycle.
    pub(crate) got1: bool,
    pub(crate) got2: bool,
    /// Heartbeat lost (or the node rebooted) since start-up.
    pub(crate) lost: bool,
    /// TPDOs missing at the end of a cycle, total.
    pub(crate) tpdo_lost: u64,
    /// When NMT start was last sent to this node, ns.
    pub(crate) nmt_start_ns: u64,
}

impl Axis {
    /// An axis; `plan` is the SDO configuration, built by the master.
    pub(crate) fn new(
        node: NodeId,
        kind: AxisKind,
        sdo: SdoClient,
        heartbeat_timeout_ns: u64,
        plan: Vec<PlanStep>,
    ) -> Self {
        Self {
            node,
            kind,
            sdo,
            heartbeat: HeartbeatConsumer::new(heartbeat_timeout_ns),
            plan,
            startup: AxisStartup::Idle,
            feedback: AxisFeedback::default(),
            last_emcy: None,
            emcy_count: 0,
            vendor_id: None,
            goal: Goal::OperationEnabled,
            last_controlword: cia402::cw::DISABLE_VOLTAGE,
            target_counts: 0,
            commanded: false,
            got1: false,
            got2: false,
            lost: false,
            tpdo_lost: 0,
            nmt_start_ns: 0,
        }
    }

    /// An axis outside any [`BusMaster`](super::BusMaster) (for tools and benchmarks of the
    /// cyclic codec): default SDO timing, no heartbeat check, no configuration plan.
    pub fn detached(node: NodeId, kind: AxisKind) -> Self {
        Self::new(
            node,
            kind,
            SdoClient::new(node, 50_000_000, 2),
            0,
            Vec::new(),
        )
    }

    /// The node id.
    pub fn node(&self) -> NodeId {
        self.node
    }

    /// Joint or gripper, with its scale.
    pub fn kind(&self) -> &AxisKind {
        &self.kind
    }

    /// Start-up progress.
    pub fn startup(&self) -> AxisStartup {
        self.startup
    }

    /// Latest feedback.
    pub fn feedback(&self) -> &AxisFeedback {
        &self.feedback
    }

    /// The last emergency message and how many arrived since start.
    pub fn last_emcy(&self) -> (Option<Emcy>, u32) {
        (self.last_emcy, self.emcy_count)
    }

    /// Vendor id read from 0x1018:01 at start-up.
    pub fn vendor_id(&self) -> Option<u32> {
        self.vendor_id
    }

    /// `true` once the heartbeat stopped (or the node rebooted) after start-up began.
    pub fn is_lost(&self) -> bool {
        self.lost
    }

    /// TPDOs that never arrived in their cycle, total.
    pub fn tpdos_lost(&self) -> u64 {
        self.tpdo_lost
    }

    /// The target last sent, counts.
    pub fn target_counts(&self) -> i32 {
        self.target_counts
    }

    /// Where the master drives this axis's CiA 402 state machine.
    pub fn goal(&self) -> Goal {
        self.goal
    }

    /// Sets where the next RPDOs drive this axis's state machine (e.g. [`Goal::Disabled`] to
    /// switch the power stage off, [`Goal::QuickStop`] for a CiA 402 quick stop). Real-time safe.
    pub fn set_goal(&mut self, goal: Goal) {
        self.goal = goal;
    }

    /// `true` when the last statusword says operation enabled.
    pub fn is_enabled(&self) -> bool {
        self.feedback.state == Some(State::OperationEnabled)
    }

    /// The next RPDO1: the controlword towards the goal and the target. While the drive is not
    /// operation enabled the target follows the actual position, so that enabling never makes
    /// the joint jump; once enabled it is the commanded target (or the position latched at
    /// enabling until one is commanded). Real-time safe.
    pub fn rpdo_frame(&mut self) -> CanFrame {
        let state = self.feedback.state.unwrap_or(State::NotReadyToSwitchOn);
        let cw = cia402::controlword_towards(state, self.goal, self.last_controlword)
            .unwrap_or(cia402::cw::DISABLE_VOLTAGE);
        if state != State::OperationEnabled {
            self.target_counts = self.feedback.position_counts;
            self.commanded = false;
        } else if self.goal == Goal::ResetAndEnable {
            // Recovered: stop resetting faults by ourselves.
            self.goal = Goal::OperationEnabled;
        }
        self.last_controlword = cw;
        pdo::encode_rpdo1(self.node, cw, self.target_counts)
    }

    /// Sets the target for the next RPDO (counts) if the drive is enabled; returns whether it
    /// was taken. Real-time safe.
    pub fn command_counts(&mut self, counts: i32) -> bool {
        if self.is_enabled() {
            self.target_counts = counts;
            self.commanded = true;
            true
        } else {
            false
        }
    }

    /// Handles a TPDO1 payload received at `at_ns`; returns `false` for a malformed one.
    /// Real-time safe.
    pub fn accept_tpdo1(&mut self, data: &[u8], at_ns: u64) -> bool {
        let Some((sw, pos)) = pdo::decode_tpdo1(data) else {
            return false;
        };
        if at_ns >= self.feedback.tpdo1_ns {
            let f = &mut self.feedback;
            f.statusword = sw;
            f.state = State::from_statusword(sw);
            f.position_counts = pos;
            f.position = self.kind.from_counts(pos);
            f.tpdo1_ns = at_ns;
        }
        true
    }

    /// Handles a TPDO2 payload; returns `false` for a malformed one. Real-time safe.
    pub fn accept_tpdo2(&mut self, data: &[u8], at_ns: u64) -> bool {
        let Some((vel, torque)) = pdo::decode_tpdo2(data) else {
            return false;
        };
        if at_ns >= self.feedback.tpdo2_ns {
            let f = &mut self.feedback;
            f.velocity_counts = vel;
            f.velocity = self.kind.velocity_from_counts(vel);
            f.torque_permille = torque;
            f.tpdo2_ns = at_ns;
        }
        true
    }

    /// Handles an EMCY payload.
    pub(crate) fn accept_emcy(&mut self, data: &[u8]) {
        if let Some(e) = Emcy::decode(data) {
            self.last_emcy = Some(e);
            self.emcy_count = self.emcy_count.saturating_add(1);
        }
    }

    /// Handles a heartbeat / boot-up payload at `at_ns`.
    pub(crate) fn accept_heartbeat(&mut self, data: &[u8], at_ns: u64) {
        let Some(state) = data.first().and_then(|&b| NmtState::from_code(b)) else {
            return;
        };
        if state == NmtState::BootUp
            && matches!(self.startup, AxisStartup::Enabling | AxisStartup::Ready)
        {
            // The node reset itself behind our back: its configuration is gone.
            self.lost = true;
        }
        self.heartbeat.on_heartbeat(state, at_ns);
    }
}

/// The SDO configuration plan of one axis (see [`pdo`] for the PDO part).
pub(crate) fn configuration_plan(
    node: NodeId,
    period_us: u32,
    interp: (u8, i8),
    heartbeat_ms: u16,
) -> Vec<PlanStep> {
    let n = u16::from(node.get());
    let mut writes = Vec::with_capacity(32);
    pdo::pdo_writes(
        obj::RPDO1_COMM,
        obj::RPDO1_MAP,
        cob::RPDO1 + n,
        &pdo::RPDO1_MAP,
        &mut writes,
    );
    pdo::pdo_writes(
        obj::TPDO1_COMM,
        obj::TPDO1_MAP,
        cob::TPDO1 + n,
        &pdo::TPDO1_MAP,
        &mut writes,
    );
    pdo::pdo_writes(
        obj::TPDO1_COMM + 1,
        obj::TPDO1_MAP + 1,
        cob::TPDO2 + n,
        &pdo::TPDO2_MAP,
        &mut writes,
    );
    let mut plan = Vec::with_capacity(48);
    plan.push(PlanStep::Read(
        ObjectAddr::new(obj::DEVICE_TYPE, 0),
        Check::DeviceType,
    ));
    plan.push(PlanStep::Read(
        ObjectAddr::new(obj::IDENTITY, 1),
        Check::VendorId,
    ));
    plan.push(PlanStep::Write(SdoWrite::new(
        obj::PRODUCER_HEARTBEAT,
        0,
        u32::from(heartbeat_ms),
        2,
    )));
    plan.extend(writes.into_iter().map(PlanStep::Write));
    plan.push(PlanStep::Write(SdoWrite::new(
        obj::CYCLE_PERIOD,
        0,
        period_us,
        4,
    )));
    plan.push(PlanStep::Write(SdoWrite::new(
        obj::INTERPOLATION_PERIOD,
        1,
        u32::from(interp.0),
        1,
    )));
    plan.push(PlanStep::Write(SdoWrite::new(
        obj::INTERPOLATION_PERIOD,
        2,
        u32::from(interp.1 as u8),
        1,
    )));
    plan.push(PlanStep::Write(SdoWrite::new(
        obj::MODES_OF_OPERATION,
        0,
        u32::from(obj::MODE_CSP as u8),
        1,
    )));
    plan.push(PlanStep::Read(
        ObjectAddr::new(obj::MODES_OF_OPERATION_DISPLAY, 0),
        Check::ModeCsp,
    ));
    plan.push(PlanStep::Read(
        ObjectAddr::new(obj::POSITION_ACTUAL, 0),
        Check::PositionActual,
    ));
    plan
}

/// 0x60C2 for a period in microseconds: `(value, exponent)` with `value * 10^exponent` s, the
/// smallest exponent in -6..=0 that keeps the value in u8 and the representation exact.
pub(crate) fn interpolation_period(period_us: u32) -> Option<(u8, i8)> {
    let mut v = u64::from(period_us);
    for exp in -6i8..=0 {
        if v <= 255 {
            return u8::try_from(v).ok().filter(|&v| v > 0).map(|v| (v, exp));
        }
        if v % 10 != 0 {
            return None;
        }
        v /= 10;
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn interpolation_period_encoding() {
        assert_eq!(interpolation_period(4_000), Some((40, -4)));
        assert_eq!(interpolation_period(250), Some((250, -6)));
        assert_eq!(interpolation_period(1_000), Some((100, -5)));
        assert_eq!(interpolation_period(2_500), Some((250, -5)));
        assert_eq!(interpolation_period(4_001), None);
        assert_eq!(interpolation_period(0), None);
    }

    #[test]
    fn plan_configures_every_required_object() {
        let plan = configuration_plan(NodeId::new(3).unwrap(), 4_000, (40, -4), 50);
        let writes: Vec<_> = plan
            .iter()
            .filter_map(|s| match s {
                PlanStep::Write(w) => Some((w.addr.index, w.addr.sub, w.value)),
                PlanStep::Read(..) => None,
            })
            .collect();
        for want in [
            (0x1400, 1, 0x203),
            (0x1600, 1, 0x6040_0010),
            (0x1600, 2, 0x607A_0020),
            (0x1800, 1, 0x183),
            (0x1A00, 2, 0x6064_0020),
            (0x1801, 1, 0x283),
            (0x1A01, 1, 0x606C_0020),
            (0x1A01, 2, 0x6077_0010),
            (0x1801, 2, 1),
            (0x1006, 0, 4_000),
            (0x60C2, 1, 40),
            (0x60C2, 2, 0xFC),
            (0x6060, 0, 8),
            (0x1017, 0, 50),
        ] {
            assert!(writes.contains(&want), "missing {want:x?}");
        }
        assert!(
            matches!(plan.last(), Some(PlanStep::Read(a, Check::PositionActual)) if a.index == 0x6064)
        );
    }

    #[test]
    fn rpdo_holds_actual_until_enabled() {
        let node = NodeId::new(1).unwrap();
        let kind = AxisKind::Joint(JointScale::new(1000, 1.0, false, 0.0).unwrap());
        let mut a = Axis::new(node, kind, SdoClient::new(node, 1, 0), 0, Vec::new());
        a.accept_tpdo1(&[0x40, 0, 0x10, 0x27, 0, 0], 1); // switch on disabled at 10000
        assert!(!a.command_counts(5));
        let f = a.rpdo_frame();
        assert_eq!(
            pdo::decode_rpdo1(f.data()),
            Some((cia402::cw::SHUTDOWN, 10_000))
        );
        a.accept_tpdo1(&[0x37, 0x02, 0x11, 0x27, 0, 0], 2); // enabled at 10001
        let f = a.rpdo_frame();
        assert_eq!(
            pdo::decode_rpdo1(f.data()),
            Some((cia402::cw::ENABLE_OPERATION, 10_000))
        );
        assert!(a.command_counts(12_345));
        let f = a.rpdo_frame();
        assert_eq!(
            pdo::decode_rpdo1(f.data()),
            Some((cia402::cw::ENABLE_OPERATION, 12_345))
        );
    }

    #[test]
    fn goals_quick_stop_and_disable_the_power_stage() {
        let node = NodeId::new(1).unwrap();
        let kind = AxisKind::Joint(JointScale::new(1000, 1.0, false, 0.0).unwrap());
        let mut a = Axis::new(node, kind, SdoClient::new(node, 1, 0), 0, Vec::new());
        a.accept_tpdo1(&[0x37, 0x02, 0x10, 0x27, 0, 0], 1); // operation enabled
        assert_eq!(a.goal(), Goal::OperationEnabled);
        a.set_goal(Goal::QuickStop);
        assert_eq!(a.goal(), Goal::QuickStop);
        let f = a.rpdo_frame();
        assert_eq!(
            pdo::decode_rpdo1(f.data()).unwrap().0,
            cia402::cw::QUICK_STOP
        );
        a.set_goal(Goal::Disabled);
        let f = a.rpdo_frame();
        assert_eq!(
            pdo::decode_rpdo1(f.data()).unwrap().0,
            cia402::cw::DISABLE_VOLTAGE
        );
    }
}
