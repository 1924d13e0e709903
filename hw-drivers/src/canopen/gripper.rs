//! Grippers: a small [`Gripper`] trait (position command in `[0, 1]`, 0 closed, 1 open) and its
//! default implementation, a CiA 402 drive on the arm's bus ([`Cia402Gripper`]).

use super::drive::AxisKind;
use super::master::BusMaster;
use super::scale::ScaleError;
use crate::can::CanTransport;

/// A gripper command or query failed.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum GripperError {
    /// The command cannot be converted (NaN, infinity).
    #[error("gripper command rejected: {0}")]
    Command(#[from] ScaleError),
    /// The axis index does not exist or is not a gripper axis.
    #[error("axis {0} is not a gripper")]
    NotAGripper(usize),
}

/// A 1-DoF gripper. Real-time safe implementations: `set_position` only records the command;
/// the owner of the bus sends it on its next cycle.
pub trait Gripper {
    /// Commands the opening, 0 = closed, 1 = open (values outside are clamped to the range).
    ///
    /// # Errors
    /// [`GripperError::Command`] for a non-finite value.
    fn set_position(&mut self, opening: f64) -> Result<(), GripperError>;

    /// The measured opening (may leave `[0, 1]` slightly on overshoot); `None` before feedback.
    fn position(&self) -> Option<f64>;
}

/// A gripper that is a CiA 402 axis of a [`BusMaster`] (configured with
/// [`AxisKind::Gripper`]): the opening maps linearly to drive counts.
#[derive(Debug)]
pub struct Cia402Gripper<'m, T: CanTransport> {
    master: &'m mut BusMaster<T>,
    axis: usize,
}

impl<'m, T: CanTransport> Cia402Gripper<'m, T> {
    /// The gripper on axis `axis` of `master`.
    ///
    /// # Errors
    /// [`GripperError::NotAGripper`] when that axis is missing or a joint.
    pub fn new(master: &'m mut BusMaster<T>, axis: usize) -> Result<Self, GripperError> {
        match master.axes().get(axis).map(|a| a.kind()) {
            Some(AxisKind::Gripper(_)) => Ok(Self { master, axis }),
            _ => Err(GripperError::NotAGripper(axis)),
        }
    }
}

impl<T: CanTransport> Gripper for Cia402Gripper<'_, T> {
    fn set_position(&mut self, opening: f64) -> Result<(), GripperError> {
        match self.master.set_target(self.axis, opening) {
            Ok(_) => Ok(()),
            Err(super::CyclicError::Target { source, .. }) => Err(GripperError::Command(source)),
            Err(_) => Err(GripperError::NotAGripper(self.axis)),
        }
    }

    fn position(&self) -> Option<f64> {
        let a = &self.master.axes()[self.axis];
        (a.feedback().tpdo1_ns != 0).then_some(a.feedback().position)
    }
}
