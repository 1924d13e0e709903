//! Hardware drivers of VCA-rs: CAN transports and the CANopen CiA 402 drive master (with the
//! gripper); the Dynamixel master arms and cameras build on them.
//!
//! # Where to start reading
//!
//! - [`can`]: the CAN transport layer. Start with [`can::CanFrame`] and the
//!   [`can::CanTransport`] trait (its docs state the real-time contract every backend keeps),
//!   then the backend you need: `can::VirtualBus` (in-process, deterministic, bit-rate model,
//!   fault injection), `can::UdpHub` / [`can::UdpEndpoint`] (a bus shared by several processes
//!   over loopback UDP, cannelloni format), or `can::SocketCan` (real interfaces, feature
//!   `socketcan`).
//! - [`canopen`]: the CiA 301/402 master on any transport. Start with [`canopen::cia402`] (the
//!   pure drive state machine), then [`canopen::BusMaster`] (start-up and the cyclic path);
//!   [`canopen::sdo`], [`canopen::pdo`], [`canopen::nmt`] and [`canopen::emcy`] hold the
//!   protocol pieces, [`canopen::JointScale`] the unit conversion.
//!
//! - [`dynamixel`]: Dynamixel protocol 2.0 and the GELLO-style master arm
//!   ([`dynamixel::GelloArm`]), with a simulated servo chain on a pseudo-terminal.
//! - [`camera`]: frame sources (V4L2, synthetic), stereo left eye, resize, JPEG, and the
//!   per-camera [`camera::Pipeline`] behind `vca-camera`.
//!
//! # Features
//!
//! - `socketcan` (default): real CAN interfaces through the kernel.
//! - `bins` (default): the binaries' dependencies (zenoh, tokio, clap).
//! - `sim` (default): the test doubles: the simulated wires (`can::VirtualBus`, `can::UdpHub`
//!   with its noise), the simulated Dynamixel chain (`dynamixel::SimChain`) and the synthetic
//!   camera. The arm computer's build leaves it off (`vca-rt-core` depends on this crate
//!   without default features); `scripts/test` checks that it stays off there.
//!
//! Units: times are nanoseconds (`u64`) on a [`can::Clock`] unless a `Duration` says otherwise;
//! bit rates are bit/s; bus load is a fraction in `[0, 1]`.

#![warn(missing_docs)]

pub mod camera;
pub mod can;
pub mod canopen;
pub mod dynamixel;
