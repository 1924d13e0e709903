//! The checks every moving command goes through, in one place: the Cartesian guard, the joint
//! limiter, the guard again ([`enforce`]). The servo cycle and the lock-step simulation
//! (`vca-sim-scene`) both call it, so that a plan the simulation accepts is one the real
//! controller accepts.
//!
//! Why the guard runs twice: before the limiter, a command that would leave the workspace or
//! bring the arms closer than the minimum becomes a hold, which the limiter then brakes to
//! smoothly (instead of the guard cutting the motion at once); after it, because the braking
//! itself must not leave the workspace or close the distance either. Only the second check
//! says whether a limit can still be kept ([`ChainOutcome::unkeepable`]).
//!
//! Units: rad, rad/s, s. **Real-time safety**: allocation- and lock-free, bounded (two guard
//! checks and one limiter pass on fixed-size arrays).

use crate::capacity::MAX_AXES;
use crate::cartesian::CartesianGuard;
use crate::safety::Limiter;

/// Which of the guard's checks run around the limiter.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Checks {
    /// The guard before the limiter (commands that follow a plan: chunks, teleoperation).
    pub before: bool,
    /// The guard after the limiter (every command that moves the arms but the home
    /// trajectory, whose end pose is checked at start-up).
    pub after: bool,
}

impl Checks {
    /// Both checks.
    pub const ALL: Checks = Checks {
        before: true,
        after: true,
    };
}

/// What [`enforce`] made of one desired command.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ChainOutcome {
    /// The command to send, rad (grippers: opening `[0, 1]`).
    pub command: [f64; MAX_AXES],
    /// Some arm was scaled back or held for the workspace or the table (either check).
    pub workspace_held: bool,
    /// The arms were held for their minimum distance (either check).
    pub distance_held: bool,
    /// The check after the limiter found a limit that cannot be kept at the current angles
    /// (false when that check did not run).
    pub unkeepable: bool,
    /// The limiter changed the command (position, velocity or acceleration limit).
    pub limited: bool,
}

/// The command for `desired`, from `current` moving at `velocity` (the last command and its
/// velocity), one servo period `dt` later: `guard` (if `checks.before`), `limiter`, `guard`
/// (if `checks.after`). The guard's handover flag is the caller's to set. Real-time safe.
pub fn enforce(
    guard: &mut CartesianGuard,
    limiter: &mut Limiter<MAX_AXES>,
    current: &[f64; MAX_AXES],
    velocity: &[f64; MAX_AXES],
    desired: &[f64; MAX_AXES],
    checks: Checks,
    dt: f64,
) -> ChainOutcome {
    let mut out = ChainOutcome {
        command: *desired,
        workspace_held: false,
        distance_held: false,
        unkeepable: false,
        limited: false,
    };
    if checks.before {
        let o = guard.enforce(current, &out.command);
        out.command = o.command;
        out.workspace_held |= o.workspace_held;
        out.distance_held |= o.distance_held;
    }
    let before = limiter.counters().interventions;
    out.command = limiter.enforce(current, velocity, &out.command, dt);
    out.limited = limiter.counters().interventions > before;
    if checks.after {
        let o = guard.enforce(current, &out.command);
        out.command = o.command;
        out.workspace_held |= o.workspace_held;
        out.distance_held |= o.distance_held;
        out.unkeepable |= o.unkeepable;
    }
    out
}

/// Moves the first `axes` entries of `command` to `next`, with `velocity` the speed that took
/// (`(next - command) / dt`, rad/s); the rest are left as they are. Real-time safe.
pub fn advance(
    command: &mut [f64; MAX_AXES],
    velocity: &mut [f64; MAX_AXES],
    next: &[f64; MAX_AXES],
    axes: usize,
    dt: f64,
) {
    for ((v, n), c) in velocity.iter_mut().zip(next).zip(command.iter()).take(axes) {
        *v = (n - c) / dt;
    }
    *command = *next;
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::safety::JointLimits;

    fn limiter() -> Limiter<MAX_AXES> {
        Limiter::new([JointLimits::new(-1.0, 1.0, 1.0, 10.0); MAX_AXES]).unwrap()
    }

    #[test]
    fn without_cartesian_checks_the_limiter_alone_bounds_the_step() {
        let (mut g, mut l) = (CartesianGuard::disabled(), limiter());
        let zero = [0.0; MAX_AXES];
        let mut far = zero;
        far[0] = 0.5;
        let o = enforce(&mut g, &mut l, &zero, &zero, &far, Checks::ALL, 0.01);
        assert!(o.limited);
        assert!(o.command[0] > 0.0 && o.command[0] < 0.5, "{}", o.command[0]);
        assert!(!o.workspace_held && !o.distance_held && !o.unkeepable);
        let o = enforce(&mut g, &mut l, &zero, &zero, &zero, Checks::ALL, 0.01);
        assert!(!o.limited);
        assert_eq!(o.command, zero);
    }

    #[test]
    fn advance_moves_the_command_and_its_velocity_over_the_axes_given() {
        let mut c = [0.0; MAX_AXES];
        let mut v = [7.0; MAX_AXES];
        let mut n = [0.0; MAX_AXES];
        n[0] = 0.01;
        n[1] = -0.02;
        advance(&mut c, &mut v, &n, 2, 0.01);
        assert_eq!(c, n);
        assert!((v[0] - 1.0).abs() < 1e-12 && (v[1] + 2.0).abs() < 1e-12);
        assert_eq!(v[2], 7.0, "beyond `axes`: untouched");
    }
}
