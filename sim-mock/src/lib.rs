//! # vca-sim-mock: simulated drives, scene and cameras
//!
//! Simulated CiA 402 drives on the virtual CAN bus (so rt-core runs exactly as on hardware), a
//! tabletop scene with rendered cameras and ground-truth masks, a scripted expert and fault
//! injection. Builds without libtorch.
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
//! The scene, cameras and expert are still to come (simulation issue).

pub mod drives;
pub mod dynamics;
pub mod faults;
pub mod lockstep;
pub mod od;

pub use drives::{SimBus, SimDrive, SimDriveConfig, SimNmt};
pub use dynamics::{JointLimits, JointSim};
pub use faults::DriveFaults;
pub use lockstep::Lockstep;
