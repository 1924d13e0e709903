//! # vca-hw-drivers: CAN, drives, master arms and cameras
//!
//! CAN transports (SocketCAN and a user-space virtual bus), the CiA 402 drive master, the
//! gripper, GELLO-style master arms (Dynamixel protocol 2.0) and camera capture. Builds without
//! libtorch.
