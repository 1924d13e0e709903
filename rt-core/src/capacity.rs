//! The fixed capacities rt-core is built with. Every servo-side buffer is an array of one of
//! these sizes, so that nothing on the servo thread allocates; the robot config is checked
//! against them at start-up.
//!
//! Kept apart from the modules that use them so that those modules (the controller, the
//! Cartesian checks, the IK, teleoperation) depend on this one rather than on each other.

/// Most axes rt-core drives (two arms of up to 7 joints and a gripper each).
pub const MAX_AXES: usize = 16;
/// Most arms (the Cartesian checks, the IK and the master arms handle up to two).
pub const MAX_ARMS: usize = 2;
/// Longest chunk kept, actions.
pub const CHUNK_CAPACITY: usize = 128;
/// Largest action dimension kept.
pub const DIM_CAPACITY: usize = 32;
/// Most CAN buses.
pub const MAX_BUSES: usize = 4;
/// Chunk slots (ACT with a chunk every policy tick keeps up to its chunk length).
pub const SLOTS: usize = 128;
