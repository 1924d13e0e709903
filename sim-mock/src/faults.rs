//! Fault injection per simulated drive. Bus-level faults (frame loss, delay, duplication, bit
//! corruption, bus-off) belong to the bus: [`vca_hw_drivers::can::FaultConfig`] on a
//! [`VirtualBus`](vca_hw_drivers::can::VirtualBus).

/// What is wrong with one simulated drive (all off by default). Set with
/// [`SimDrive::faults_mut`](crate::drives::SimDrive::faults_mut); a drive fault is injected with
/// [`SimDrive::inject_fault`](crate::drives::SimDrive::inject_fault).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct DriveFaults {
    /// The drive stops producing heartbeats (but otherwise works): the master must report it
    /// lost within its heartbeat timeout.
    pub heartbeat_silent: bool,
    /// The drive ignores "enable operation": it never leaves switched on.
    pub never_enable: bool,
    /// The node is absent: it neither receives nor sends anything.
    pub absent: bool,
}

/// Common EMCY codes for [`SimDrive::inject_fault`](crate::drives::SimDrive::inject_fault).
pub mod codes {
    /// Continuous over-current.
    pub const OVER_CURRENT: u16 = 0x2310;
    /// DC link over-voltage.
    pub const OVER_VOLTAGE: u16 = 0x3210;
    /// Excess temperature of the drive.
    pub const OVER_TEMPERATURE: u16 = 0x4310;
    /// Following error.
    pub const FOLLOWING_ERROR: u16 = 0x8611;
}

/// The error register bit (0x1001) that goes with an EMCY code: bit 0 (generic) always, plus
/// current (1), voltage (2), temperature (3), communication (4) or profile (5) by code class.
pub const fn error_register_for(code: u16) -> u8 {
    0x01 | match code >> 12 {
        0x2 => 0x02,
        0x3 => 0x04,
        0x4 => 0x08,
        0x8 => 0x10,
        0x6 | 0x7 => 0x20,
        _ => 0,
    }
}
