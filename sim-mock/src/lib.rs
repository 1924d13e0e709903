//! # vca-sim-mock: simulated drives
//!
//! Simulated CiA 402 drives on the virtual CAN bus (so rt-core runs exactly as on hardware),
//! their joint dynamics and fault injection. Builds without libtorch.
//!
//! # Where to start reading
//!
//! - [`drives`]: [`SimDrive`] (one CiA 402 node: object dictionary, NMT, SDO server, PDOs from
//!   the dictionary, SYNC, heartbeat, EMCY, state machine, joint dynamics) and [`SimBus`]
//!   (drives on CAN endpoints); [`od`] and [`dynamics`] are its parts.
//! - [`faults`]: per-drive fault injection (bus-level faults are the virtual bus's).
//! - [`lockstep`]: master and drives in one thread on simulated time, for fast tests.
//! - The binary `vca-sim-drives` runs drives on the cross-process UDP bus.
//!
//! The tabletop scene, its cameras and the scripted expert are in `vca-sim-scene` (sim-scene/).

pub mod drives;
pub mod dynamics;
pub mod faults;
pub mod lockstep;
pub mod od;

pub use drives::{SimBus, SimDrive, SimDriveConfig, SimNmt};
pub use dynamics::{JointSim, MotionLimits};
pub use faults::DriveFaults;
pub use lockstep::Lockstep;
