//! # vca-rt-core: the hard-real-time controller
//!
//! Executes action chunks on the arms over CAN at the servo rate, through inference gaps, with
//! temporal ensembling and the safety limits of DESIGN.md. Builds and runs without libtorch; it
//! depends only on `vca-protocol` and `vca-hw-drivers`.
//!
//! Where to start reading: [`config`] (the robot config, checked at start-up: arms, drives, CAN
//! buses and their load, rates, watchdogs, cameras, the URDF), then [`kinematics`] (forward and
//! inverse kinematics on fixed-size types, the 29-D proprio features), [`servo_loop`] (the loop:
//! absolute deadlines, overruns, the grid kept) with [`rt`] (mlockall, SCHED_FIFO, pinning) and
//! [`loop_stats`] (lock-free period histogram).

pub mod config;
pub mod kinematics;
pub mod loop_stats;
pub mod rt;
pub mod servo_loop;
