//! # vca-rt-core: the hard-real-time controller
//!
//! Executes action chunks on the arms over CAN at the servo rate, through inference gaps, with
//! temporal ensembling and the safety limits of `docs/design.md`. Builds and runs without
//! libtorch: the library depends on `vca-protocol` (its messages: `Proprio`, `Action`,
//! `ActionChunk`, `RtStatus`, `OperatorCommand`), `vca-robot` (the robot config, kinematics and
//! proprio features) and, with the `servo` feature, `vca-hw-drivers` (CAN and CiA 402); the
//! binary `vca-rt` adds the zenoh bus (`vca-bus`, tokio) on its non-real-time threads.
//!
//! Features: `servo` (default) is the servo cycle over the CAN masters ([`controller`],
//! [`servo_loop`], [`rt`], [`handoff`], [`teleop_gello`]); without it the crate is the executor
//! and the safety chain as a library, which the lock-step simulation runs (it links no CAN
//! master). `socketcan` (default) adds real CAN interfaces, `bins` the binary's dependencies,
//! `sim` the test doubles (`teleop::ScriptedTeleop`), off in the arm computer's build.
//!
//! Where to start reading:
//! - [`chunk`]: [`chunk::ChunkExecutor`] takes chunks (`on_chunk`, policy ticks) and gives one
//!   target per servo tick (`target`), aggregated by an [`chunk::Aggregator`] (ACT's temporal
//!   ensembling by default); [`safety::Limiter::enforce`] then bounds the command. Both are pure
//!   and clock-free (ticks are integers passed in) and real-time safe after construction.
//! - [`controller`]: the servo cycle over the CAN masters under the [`lifecycle`] (fed every
//!   tick with the drives' feedback, the executor's coverage and speed, contact detection and
//!   the operator and ml-worker watchdogs; it follows the lifecycle's command source and
//!   powers, disables or quick-stops the drives), with the executor and the safety chain
//!   ([`safety::chain`]); [`handoff`]: the channels to the bus side and the cycle's clock, with
//!   [`snapshot::ServoSnapshot`] what goes out; [`servo_loop`]: the loop (absolute deadlines,
//!   overruns counted, the grid kept), with [`rt`] (mlockall, SCHED_FIFO, pinning) and
//!   [`loop_stats`] (lock-free period histogram).
//! - [`capacity`]: the fixed sizes every servo-side array is built with (`MAX_AXES`, ...).
//! - [`cartesian`]: the workspace, table and arm-distance checks of a whole command;
//!   [`task_space`]: end-effector actions to joint targets (IK); [`teleop`]: the master-arm
//!   source followed in teleoperation mode, [`teleop_gello`] the GELLO master arms as one.
//! - [`lifecycle`]: the state machine (Disabled, Enabling, Homing, Idle, Executing, Starved,
//!   latched Fault and EStop): per tick, whether the drives are enabled and where the command
//!   comes from; pure and clock-free like the rest, with the watchdogs and the workspace,
//!   arm-distance and contact checks of [`safety`] as its inputs.

pub mod assemble;
pub mod capacity;
pub mod cartesian;
pub mod chunk;
#[cfg(feature = "servo")]
pub mod controller;
#[cfg(feature = "servo")]
pub mod handoff;
pub mod lifecycle;
#[cfg(feature = "servo")]
pub mod loop_stats;
#[cfg(feature = "servo")]
pub mod rt;
pub mod safety;
#[cfg(feature = "servo")]
pub mod servo_loop;
#[cfg(feature = "servo")]
pub mod snapshot;
pub mod supervision;
pub mod task_space;
pub mod teleop;
#[cfg(feature = "servo")]
pub mod teleop_gello;
