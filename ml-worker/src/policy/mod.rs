//! Policies: ACT as LeRobot implements it ([`act`]), loadable from LeRobot checkpoints.

pub mod act;
