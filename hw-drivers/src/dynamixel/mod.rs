//! Dynamixel protocol 2.0: the servos of GELLO-style master arms (XL330) and of small
//! grippers (XM430), over a serial port.
//!
//! # Where to start reading
//!
//! - [`packet`]: framing (header, length, byte stuffing, CRC from [`crc`]) and the stream
//!   [`packet::Decoder`];
//! - [`master::Bus`]: the transactions (ping, read, write, sync read/write, bulk read) on a
//!   [`transport::Port`], usually a [`transport::SerialPort`];
//! - `sim` (feature `sim`): a simulated servo chain, served on a pseudo-terminal for tests;
//! - [`control_table`]: X-series addresses and the tick/radian conversion;
//! - [`gello::GelloArm`]: a GELLO-style master arm (one sync read per cycle in a reader thread,
//!   [`gello::GelloArm::latest`] non-blocking), calibrated by [`calibration`].
//!
//! Errors are [`DxlError`]; a servo's own error byte is [`StatusError`].

pub mod calibration;
pub mod control_table;
pub mod crc;
pub mod error;
pub mod gello;
pub mod master;
pub mod packet;
#[cfg(feature = "sim")]
pub mod sim;
pub mod transport;

pub use calibration::{GelloCalibration, GripperCalibration, find_offsets};
pub use error::{DxlError, StatusError, StatusErrorKind};
pub use gello::{GelloArm, LoopStats, TeleopSample};
pub use master::{BulkRequest, Bus, PingInfo};
pub use packet::{BROADCAST_ID, Decoded, Decoder, Instruction, Packet};
#[cfg(feature = "sim")]
pub use sim::{PtyChain, SimChain, SimServo};
pub use transport::{Port, SerialPort};
