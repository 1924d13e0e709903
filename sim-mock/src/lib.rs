//! # vca-sim-mock: simulated drives, scene and cameras
//!
//! Simulated CiA 402 drives on the virtual CAN bus (so rt-core runs exactly as on hardware), a
//! tabletop scene with rendered cameras and ground-truth masks, a scripted expert and fault
//! injection. Builds without libtorch.
//!
//! This crate is being built (issues: CAN, simulation); it speaks the messages of
//! `vca-protocol` and the CAN transports of `vca-hw-drivers`.
