//! Teleoperation: rt-core follows a master arm's joint targets (GELLO-style leader arms, for
//! data collection) under the same limits as the policy's chunks.
//!
//! A [`TeleopSource`] gives the newest [`TeleopSample`] without blocking; the controller polls
//! it once per servo tick while in teleoperation mode (`OperatorCommand` `FollowTeleop`, or the
//! config's `teleop.start_in_teleop`) and follows a sample no older than the config's
//! `teleop.max_sample_age_ms`; without a fresh one the arm holds and the state says `Starved`.
//! The hardware driver (a Dynamixel chain) lives in `vca-hw-drivers`; `ScriptedTeleop`
//! (feature `sim`) plays a fixed trajectory for tests.
//!
//! Units: rad for joints, opening `[0, 1]` for grippers; axis order as the controller's (arm by
//! arm, joints then gripper).
//!
//! Time: samples are stamped in ns on the controller's clock (the hand-off's), which the
//! controller passes to [`TeleopSource::latest`]; a source reads no clock of its own to stamp
//! with, so tests drive its time with the controller's.
//!
//! **Real-time safety**: [`TeleopSource::latest`] must not block or allocate (it runs on the
//! servo thread); `ScriptedTeleop::latest` does neither.

use crate::capacity::MAX_AXES;

/// One reading of the master arms.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TeleopSample {
    /// When the master arms were read, ns on the controller's clock (the `now_ns` given to
    /// [`TeleopSource::latest`], less the reading's age).
    pub stamp_ns: u64,
    /// Targets of the first `axes` axes: rad for joints, opening `[0, 1]` for grippers.
    pub positions: [f64; MAX_AXES],
    /// Axes given.
    pub axes: usize,
}

/// A master-arm source, polled once per servo tick on the servo thread.
pub trait TeleopSource: Send {
    /// The newest sample, if there is one newer than the last returned (non-blocking, no
    /// allocation); `now_ns` is now on the controller's clock, what the stamp is on.
    fn latest(&mut self, now_ns: u64) -> Option<TeleopSample>;
}

/// Plays waypoints (a test double: feature `sim`): each call to [`TeleopSource::latest`] returns the next point of the
/// piecewise-linear path through them, `steps` calls per segment, stamped `now_ns`; after the
/// last waypoint it returns `None` (the master arm went quiet).
#[cfg(feature = "sim")]
#[derive(Debug, Clone)]
pub struct ScriptedTeleop {
    waypoints: Vec<[f64; MAX_AXES]>,
    axes: usize,
    steps: u32,
    call: u64,
}

#[cfg(feature = "sim")]
impl ScriptedTeleop {
    /// A path through `waypoints` (the first `axes` values of each), `steps` (>= 1) calls per
    /// segment. Allocates here only.
    pub fn new(waypoints: Vec<[f64; MAX_AXES]>, axes: usize, steps: u32) -> Self {
        Self {
            waypoints,
            axes: axes.min(MAX_AXES),
            steps: steps.max(1),
            call: 0,
        }
    }
}

#[cfg(feature = "sim")]
impl TeleopSource for ScriptedTeleop {
    fn latest(&mut self, now_ns: u64) -> Option<TeleopSample> {
        let steps = u64::from(self.steps);
        let segment = (self.call / steps) as usize;
        let frac = (self.call % steps) as f64 / steps as f64;
        let last = self.waypoints.len().checked_sub(1)?;
        let positions = if segment < last {
            let (a, b) = (&self.waypoints[segment], &self.waypoints[segment + 1]);
            let mut p = [0.0; MAX_AXES];
            for i in 0..self.axes {
                p[i] = a[i] + (b[i] - a[i]) * frac;
            }
            p
        } else if segment == last && frac == 0.0 {
            self.waypoints[last]
        } else {
            return None;
        };
        self.call += 1;
        Some(TeleopSample {
            stamp_ns: now_ns,
            positions,
            axes: self.axes,
        })
    }
}

#[cfg(all(test, feature = "sim"))]
mod tests {
    use super::*;

    #[test]
    fn the_script_interpolates_its_waypoints_then_goes_quiet() {
        let mut a = [0.0; MAX_AXES];
        let mut b = [0.0; MAX_AXES];
        a[0] = 1.0;
        b[0] = 2.0;
        b[1] = -1.0;
        let mut s = ScriptedTeleop::new(vec![a, b], 2, 4);
        let got: Vec<[f64; 2]> = std::iter::from_fn(|| s.latest(7))
            .map(|x| [x.positions[0], x.positions[1]])
            .collect();
        assert_eq!(
            got,
            vec![
                [1.0, 0.0],
                [1.25, -0.25],
                [1.5, -0.5],
                [1.75, -0.75],
                [2.0, -1.0]
            ]
        );
        assert!(s.latest(8).is_none());
        assert!(ScriptedTeleop::new(vec![], 2, 1).latest(0).is_none());
    }
}
