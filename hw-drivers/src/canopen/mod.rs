//! The CANopen master: CiA 301 communication (NMT, SDO, PDO, SYNC, heartbeat, EMCY) and the
//! CiA 402 drive profile, on any [`CanTransport`](crate::can::CanTransport).
//!
//! Read in this order:
//! 1. [`cia402`]: the drive state machine as a *pure* module (statusword decoding, controlword
//!    commands, the device-side transition table the simulated drives use too).
//! 2. [`sdo`] (expedited and segmented transfers, named abort codes, a non-blocking client),
//!    [`nmt`] (commands, heartbeat states), [`pdo`] (mappings and the SDO writes that configure
//!    them), [`emcy`] (emergency messages).
//! 3. [`scale`]: [`JointScale`] (drive counts <-> radians) and [`GripperScale`] ([0, 1] <-> counts).
//! 4. [`drive`]: one [`Axis`] (a CiA 402 node: its SDO client, start-up steps, feedback).
//! 5. [`master`]: [`BusMaster`], one transport and N axes: the steppable start-up and the cyclic
//!    path (`write_targets` + `send_sync` + `read_feedback`) that allocates nothing.
//! 6. [`gripper`]: the [`Gripper`] trait and its CiA 402 implementation.
//!
//! Units: positions in radians (joints) or `[0, 1]` (grippers) at the API, drive counts on the
//! wire; times in nanoseconds on the master's [`Clock`](crate::can::Clock).

pub mod cia402;
pub mod drive;
pub mod emcy;
mod error;
pub mod gripper;
pub mod master;
pub mod nmt;
pub mod pdo;
pub mod scale;
pub mod sdo;

use std::fmt;

pub use drive::{Axis, AxisFeedback, AxisKind, AxisStartup};
pub use emcy::Emcy;
pub use error::{ConfigError, CyclicError, StartupError};
pub use gripper::{Cia402Gripper, Gripper, GripperError};
pub use master::{BusMaster, CycleReport, FeedbackStats, MasterConfig, MasterPhase};
pub use nmt::{NmtCommand, NmtState};
pub use scale::{GripperScale, JointScale, ScaleError};
pub use sdo::{AbortCode, SdoClient, SdoError};

/// A CANopen node id, `1..=127`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct NodeId(u8);

impl NodeId {
    /// Validates a node id.
    ///
    /// # Errors
    /// [`ConfigError::InvalidNodeId`] outside `1..=127`.
    pub const fn new(raw: u8) -> Result<Self, ConfigError> {
        if raw >= 1 && raw <= 127 {
            Ok(Self(raw))
        } else {
            Err(ConfigError::InvalidNodeId(raw))
        }
    }

    /// The raw id, `1..=127`.
    pub const fn get(self) -> u8 {
        self.0
    }
}

impl fmt::Display for NodeId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "node {}", self.0)
    }
}

/// An object dictionary address: index and sub-index.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct ObjectAddr {
    /// Object index, e.g. `0x6040`.
    pub index: u16,
    /// Sub-index.
    pub sub: u8,
}

impl ObjectAddr {
    /// `index:sub`.
    pub const fn new(index: u16, sub: u8) -> Self {
        Self { index, sub }
    }
}

impl fmt::Display for ObjectAddr {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "object {:#06x}:{:02}", self.index, self.sub)
    }
}

/// Predefined connection set (CiA 301): function codes, COB-ID = base + node id.
pub mod cob {
    /// NMT commands (master -> all).
    pub const NMT: u16 = 0x000;
    /// SYNC.
    pub const SYNC: u16 = 0x080;
    /// EMCY base (+ node id).
    pub const EMCY: u16 = 0x080;
    /// TPDO1 base (device -> master).
    pub const TPDO1: u16 = 0x180;
    /// RPDO1 base (master -> device).
    pub const RPDO1: u16 = 0x200;
    /// TPDO2 base.
    pub const TPDO2: u16 = 0x280;
    /// RPDO2 base.
    pub const RPDO2: u16 = 0x300;
    /// TPDO3 base.
    pub const TPDO3: u16 = 0x380;
    /// TPDO4 base.
    pub const TPDO4: u16 = 0x480;
    /// SDO server -> client (responses) base.
    pub const SDO_TX: u16 = 0x580;
    /// SDO client -> server (requests) base.
    pub const SDO_RX: u16 = 0x600;
    /// Heartbeat / boot-up base.
    pub const HEARTBEAT: u16 = 0x700;

    /// Splits a standard COB-ID into (function code base, node id); `None` for NMT/SYNC and
    /// ids outside the predefined set.
    pub const fn split(id: u16) -> Option<(u16, u8)> {
        let node = (id & 0x7F) as u8;
        let base = id & 0x780;
        if node == 0 {
            return None;
        }
        match base {
            EMCY | TPDO1 | RPDO1 | TPDO2 | RPDO2 | TPDO3 | TPDO4 | SDO_TX | SDO_RX | HEARTBEAT => {
                Some((base, node))
            }
            _ => None,
        }
    }
}

/// CiA 301 / 402 object indices used by the master and the simulated drives.
pub mod obj {
    /// Device type (u32; low 16 bits: device profile, 402 for drives).
    pub const DEVICE_TYPE: u16 = 0x1000;
    /// Error register (u8).
    pub const ERROR_REGISTER: u16 = 0x1001;
    /// Communication cycle period (u32, microseconds).
    pub const CYCLE_PERIOD: u16 = 0x1006;
    /// Manufacturer device name (visible string).
    pub const DEVICE_NAME: u16 = 0x1008;
    /// Consumer heartbeat time (array of u32).
    pub const CONSUMER_HEARTBEAT: u16 = 0x1016;
    /// Producer heartbeat time (u16, milliseconds).
    pub const PRODUCER_HEARTBEAT: u16 = 0x1017;
    /// Identity (vendor id, product code, revision, serial number).
    pub const IDENTITY: u16 = 0x1018;
    /// RPDO1 communication parameters (RPDO n at 0x1400 + n - 1).
    pub const RPDO1_COMM: u16 = 0x1400;
    /// RPDO1 mapping.
    pub const RPDO1_MAP: u16 = 0x1600;
    /// TPDO1 communication parameters.
    pub const TPDO1_COMM: u16 = 0x1800;
    /// TPDO1 mapping.
    pub const TPDO1_MAP: u16 = 0x1A00;
    /// Error code (u16).
    pub const ERROR_CODE: u16 = 0x603F;
    /// Controlword (u16).
    pub const CONTROLWORD: u16 = 0x6040;
    /// Statusword (u16).
    pub const STATUSWORD: u16 = 0x6041;
    /// Modes of operation (i8).
    pub const MODES_OF_OPERATION: u16 = 0x6060;
    /// Modes of operation display (i8).
    pub const MODES_OF_OPERATION_DISPLAY: u16 = 0x6061;
    /// Position actual value (i32, counts).
    pub const POSITION_ACTUAL: u16 = 0x6064;
    /// Velocity actual value (i32, counts/s).
    pub const VELOCITY_ACTUAL: u16 = 0x606C;
    /// Torque actual value (i16, per mille of rated torque).
    pub const TORQUE_ACTUAL: u16 = 0x6077;
    /// Target position (i32, counts).
    pub const TARGET_POSITION: u16 = 0x607A;
    /// Interpolation time period (sub 1: u8 value, sub 2: i8 exponent of ten, seconds).
    pub const INTERPOLATION_PERIOD: u16 = 0x60C2;
    /// Mode of operation value: cyclic synchronous position.
    pub const MODE_CSP: i8 = 8;
}
