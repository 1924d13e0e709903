//! Per-joint position, velocity and acceleration limits with one verb, [`Limiter::enforce`].
//!
//! Every servo tick the command for each joint is turned into a new velocity `v'` for the step
//! (`x' = x + v' dt`), chosen as close as possible to the desired one inside:
//! 1. the **acceleration** window `[v - a dt, v + a dt]` (always holds);
//! 2. the **velocity** window `[-v_max, v_max]` (always holds once the joint is inside it; a start
//!    faster than `v_max` decelerates at `a`);
//! 3. the **stopping-distance** window: after the step the joint must still be able to stop, at
//!    deceleration `a`, before the position limit it moves toward: `x' + v'^2 / (2a) <= max`
//!    (and mirrored for `min`), i.e. `v' <= a (sqrt(dt^2 + 2 (max - x) / a) - dt)`. A fast joint
//!    thus brakes before its limit instead of being clamped into it (a clamp overshoots in the
//!    next steps, since it cannot stop within one). The rule is invariant: braking at `a` from a
//!    state that satisfies it satisfies it again, so a sequence that starts feasible never leaves
//!    `[min, max]`. A joint outside its range may only move back toward it (`v' <= 0` above `max`,
//!    `v' >= 0` below `min`). Where the window cannot be met (an infeasible start), the
//!    acceleration bound wins and the joint brakes as hard as allowed.
//!
//! The desired velocity is `(desired - x) / dt`, limited further so that the joint can stop at
//! the desired position (relative to the desired position's own motion, estimated from the
//! previous desired value): a far or stationary target is approached without overshoot, so a
//! held target is reached smoothly, while a moving one is tracked exactly. A NaN or infinite
//! desired value is rejected: that joint holds (brakes to rest) and the rejection is counted.
//!
//! Units: positions rad (gripper: [0, 1]), velocities rad/s, accelerations rad/s², dt s.
//!
//! **Real-time safety**: every method is real-time safe (no allocation, no locks, `O(N)`);
//! [`Limiter::new`] is meant for start-up, where it validates the limits.

/// Limits of one joint (or gripper).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointLimits {
    /// Lowest position, rad (gripper: 0).
    pub min: f64,
    /// Highest position, rad (gripper: 1); `min <= max`.
    pub max: f64,
    /// Largest speed, rad/s, `> 0`.
    pub max_velocity: f64,
    /// Largest acceleration (and deceleration), rad/s², `> 0`.
    pub max_acceleration: f64,
}

impl JointLimits {
    /// Limits for a joint.
    pub fn new(min: f64, max: f64, max_velocity: f64, max_acceleration: f64) -> Self {
        Self {
            min,
            max,
            max_velocity,
            max_acceleration,
        }
    }

    /// Limits for a gripper: range [0, 1] (open fraction), speed in 1/s, acceleration in 1/s².
    pub fn gripper(max_velocity: f64, max_acceleration: f64) -> Self {
        Self::new(0.0, 1.0, max_velocity, max_acceleration)
    }

    /// Checks the invariants: finite values, `min <= max`, positive velocity and acceleration.
    pub fn validate(&self) -> Result<(), &'static str> {
        if !(self.min.is_finite() && self.max.is_finite()) {
            return Err("position limits must be finite");
        }
        if self.min > self.max {
            return Err("min above max");
        }
        if !(self.max_velocity.is_finite() && self.max_velocity > 0.0) {
            return Err("max_velocity must be finite and positive");
        }
        if !(self.max_acceleration.is_finite() && self.max_acceleration > 0.0) {
            return Err("max_acceleration must be finite and positive");
        }
        Ok(())
    }

    /// The largest speed toward a limit `distance` away (`>= 0`, rad) that still lets the joint
    /// stop before it after one step of `dt` s: `a (sqrt(dt^2 + 2 distance / a) - dt)`, rad/s.
    pub fn stopping_speed(&self, distance: f64, dt: f64) -> f64 {
        let a = self.max_acceleration;
        let d = distance.max(0.0);
        a * ((dt * dt + 2.0 * d / a).sqrt() - dt)
    }
}

/// A joint's limits were invalid.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LimitsError {
    /// Index of the joint.
    pub joint: usize,
    /// What is wrong.
    pub reason: &'static str,
}

impl core::fmt::Display for LimitsError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "joint {}: {}", self.joint, self.reason)
    }
}

impl std::error::Error for LimitsError {}

/// What the limiter did, counted per joint and tick since start.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LimiterCounters {
    /// Joint-ticks where a position (stopping-distance) bound changed the command.
    pub position: u64,
    /// Joint-ticks where the velocity bound changed the command.
    pub velocity: u64,
    /// Joint-ticks where the acceleration bound changed the command.
    pub acceleration: u64,
    /// Desired values rejected as NaN or infinite (the joint held).
    pub non_finite: u64,
    /// Non-finite current positions or velocities passed in (treated as described at
    /// [`Limiter::enforce`]).
    pub bad_state: u64,
    /// Calls with a non-finite or non-positive `dt` (every joint held in place).
    pub bad_dt: u64,
    /// Ticks with at least one intervention of any kind above.
    pub interventions: u64,
}

/// Which window bounded a joint's velocity.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Bound {
    Acceleration,
    Velocity,
    Position,
}

/// Enforces [`JointLimits`] on `N` joints.
#[derive(Debug, Clone)]
pub struct Limiter<const N: usize> {
    /// Per-joint limits (validated).
    limits: [JointLimits; N],
    /// The previous call's desired positions (for the target's velocity).
    prev_desired: [f64; N],
    /// Whether `prev_desired` holds a previous call's values.
    has_prev: bool,
    /// Counters.
    counters: LimiterCounters,
}

impl<const N: usize> Limiter<N> {
    /// A limiter for `limits`, after checking each with [`JointLimits::validate`].
    pub fn new(limits: [JointLimits; N]) -> Result<Self, LimitsError> {
        for (joint, l) in limits.iter().enumerate() {
            l.validate()
                .map_err(|reason| LimitsError { joint, reason })?;
        }
        Ok(Self {
            limits,
            prev_desired: [0.0; N],
            has_prev: false,
            counters: LimiterCounters::default(),
        })
    }

    /// The limits.
    pub fn limits(&self) -> &[JointLimits; N] {
        &self.limits
    }

    /// The counters.
    pub fn counters(&self) -> &LimiterCounters {
        &self.counters
    }

    /// Forgets the previous desired positions (after a change of command source), keeping the
    /// counters.
    pub fn reset(&mut self) {
        self.has_prev = false;
    }

    /// The next command, rad: positions that move from `current_pos` (rad; the previous
    /// command) at `current_vel` (rad/s; the previous command's velocity, `(x_k - x_{k-1}) /
    /// dt`) toward `desired` (rad) over `dt` s within the limits (see the module doc).
    ///
    /// Invalid input never yields an invalid command: a non-finite desired value holds that
    /// joint; a non-finite current velocity is taken as 0; a non-finite current position is
    /// replaced by the desired value (or the range's middle) clamped into the range; a non-finite
    /// or non-positive `dt` returns `current_pos` (finite values only). Each is counted.
    /// Real-time safe.
    pub fn enforce(
        &mut self,
        current_pos: &[f64; N],
        current_vel: &[f64; N],
        desired: &[f64; N],
        dt: f64,
    ) -> [f64; N] {
        let mut out = [0.0; N];
        if !(dt.is_finite() && dt > 0.0) {
            self.counters.bad_dt += 1;
            self.counters.interventions += 1;
            for j in 0..N {
                let l = &self.limits[j];
                out[j] = if current_pos[j].is_finite() {
                    current_pos[j]
                } else {
                    0.5 * (l.min + l.max)
                };
            }
            return out;
        }
        let mut intervened = false;
        for j in 0..N {
            let l = self.limits[j];
            let (x, d) = (current_pos[j], desired[j]);
            if !x.is_finite() {
                self.counters.bad_state += 1;
                intervened = true;
                let fallback = if d.is_finite() {
                    d
                } else {
                    0.5 * (l.min + l.max)
                };
                out[j] = fallback.clamp(l.min, l.max);
                continue;
            }
            let v = if current_vel[j].is_finite() {
                current_vel[j]
            } else {
                self.counters.bad_state += 1;
                intervened = true;
                0.0
            };
            let (a, vmax) = (l.max_acceleration, l.max_velocity);

            // The desired velocity, limited so that the joint can stop at the desired position.
            let goal = if d.is_finite() {
                let e = d - x;
                let target_vel = if self.has_prev && self.prev_desired[j].is_finite() {
                    ((d - self.prev_desired[j]) / dt).clamp(-vmax, vmax)
                } else {
                    0.0
                };
                let step = e / dt;
                if e > 0.0 {
                    step.min((target_vel + l.stopping_speed(e, dt)).max(0.0))
                } else if e < 0.0 {
                    step.max((target_vel - l.stopping_speed(-e, dt)).min(0.0))
                } else {
                    0.0
                }
            } else {
                self.counters.non_finite += 1;
                intervened = true;
                0.0
            };

            // 1 + 2: acceleration window, then the velocity window inside it.
            let (acc_lo, acc_hi) = (v - a * dt, v + a * dt);
            let (mut lo, mut hi) = (acc_lo.max(-vmax), acc_hi.min(vmax));
            let (mut lo_by, mut hi_by) = (
                if acc_lo >= -vmax {
                    Bound::Acceleration
                } else {
                    Bound::Velocity
                },
                if acc_hi <= vmax {
                    Bound::Acceleration
                } else {
                    Bound::Velocity
                },
            );
            if lo > hi {
                // Faster than v_max: brake at a toward the velocity range.
                let braked = if acc_lo > vmax { acc_lo } else { acc_hi };
                lo = braked;
                hi = braked;
                lo_by = Bound::Acceleration;
                hi_by = Bound::Acceleration;
            }

            // 3: stopping distance to the position limits; outside, only back toward the range.
            let pos_hi = if x <= l.max {
                l.stopping_speed(l.max - x, dt)
            } else {
                0.0
            };
            let pos_lo = if x >= l.min {
                -l.stopping_speed(x - l.min, dt)
            } else {
                0.0
            };
            if pos_lo > hi {
                // Cannot move back (or away from min) that fast: as fast as allowed.
                lo = hi;
                lo_by = hi_by;
            } else if pos_hi < lo {
                // Cannot brake that hard: brake as hard as allowed.
                hi = lo;
                hi_by = lo_by;
            } else {
                if pos_lo > lo {
                    lo = pos_lo;
                    lo_by = Bound::Position;
                }
                if pos_hi < hi {
                    hi = pos_hi;
                    hi_by = Bound::Position;
                }
            }

            let new_vel = goal.clamp(lo, hi);
            let bound = if goal > hi {
                Some(hi_by)
            } else if goal < lo {
                Some(lo_by)
            } else {
                None
            };
            match bound {
                Some(Bound::Position) => self.counters.position += 1,
                Some(Bound::Velocity) => self.counters.velocity += 1,
                Some(Bound::Acceleration) => self.counters.acceleration += 1,
                None => {}
            }
            intervened |= bound.is_some();
            let next = x + new_vel * dt;
            // A joint inside its range stays inside exactly: the stopping-distance window keeps
            // it there up to rounding, and the clamp removes the rounding (a change of the order
            // of 1e-16 rad, far below any velocity or acceleration bound's resolution).
            out[j] = if x >= l.min && x <= l.max {
                next.clamp(l.min, l.max)
            } else {
                next
            };
        }
        self.prev_desired = *desired;
        self.has_prev = true;
        if intervened {
            self.counters.interventions += 1;
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DT: f64 = 0.004;

    fn one(min: f64, max: f64) -> Limiter<1> {
        Limiter::new([JointLimits::new(min, max, 2.0, 10.0)]).unwrap()
    }

    #[test]
    fn invalid_limits_are_refused() {
        let err = Limiter::new([
            JointLimits::new(0.0, 1.0, 1.0, 1.0),
            JointLimits::new(1.0, 0.0, 1.0, 1.0),
        ])
        .unwrap_err();
        assert_eq!(err.joint, 1);
        assert!(Limiter::new([JointLimits::new(0.0, 1.0, 0.0, 1.0)]).is_err());
        assert!(Limiter::new([JointLimits::new(0.0, f64::NAN, 1.0, 1.0)]).is_err());
    }

    #[test]
    fn a_reachable_moving_target_is_tracked_exactly() {
        let mut lim = one(-3.0, 3.0);
        let (mut x, mut v) = (0.0, 1.0);
        // The target moves at 1 rad/s from where the joint is; after the first step (no previous
        // desired value), tracking is exact.
        for k in 1..100 {
            let d = f64::from(k) * DT;
            let next = lim.enforce(&[x], &[v], &[d], DT)[0];
            if k > 2 {
                assert!((next - d).abs() < 1e-12, "k {k}: {next} vs {d}");
            }
            v = (next - x) / DT;
            x = next;
        }
    }

    #[test]
    fn a_held_target_is_reached_without_overshoot() {
        let mut lim = one(-3.0, 3.0);
        let (mut x, mut v) = (0.0, 0.0);
        let mut reached = false;
        for _ in 0..2000 {
            let next = lim.enforce(&[x], &[v], &[1.0], DT)[0];
            assert!(next <= 1.0 + 1e-12);
            v = (next - x) / DT;
            x = next;
            reached |= (x - 1.0).abs() < 1e-6 && v.abs() < 1e-3;
        }
        assert!(reached, "x {x} v {v}");
        assert!(lim.counters().velocity > 0 && lim.counters().acceleration > 0);
    }

    #[test]
    fn a_fast_joint_brakes_before_its_limit() {
        let mut lim = one(-1.0, 1.0);
        // 2 rad/s toward max, with room to stop: 2^2 / 20 = 0.2 rad.
        let (mut x, mut v) = (0.5, 2.0);
        let mut max_x: f64 = x;
        for _ in 0..500 {
            let next = lim.enforce(&[x], &[v], &[5.0], DT)[0];
            let nv = (next - x) / DT;
            assert!((nv - v).abs() <= 10.0 * DT + 1e-9);
            v = nv;
            x = next;
            max_x = max_x.max(x);
        }
        assert!(max_x <= 1.0 + 1e-12, "{max_x}");
        assert!(x > 0.999, "stops at the limit: {x}");
        assert!(lim.counters().position > 0);
    }

    #[test]
    fn nan_holds_and_counts() {
        let mut lim = one(-1.0, 1.0);
        let next = lim.enforce(&[0.0], &[1.0], &[f64::NAN], DT)[0];
        // Brakes at a: v' = 1 - 10 * 0.004 = 0.96.
        assert!((next - 0.96 * DT).abs() < 1e-12);
        assert_eq!(lim.counters().non_finite, 1);
        let held = lim.enforce(&[0.0], &[0.0], &[f64::INFINITY], DT)[0];
        assert_eq!(held, 0.0);
        assert_eq!(lim.counters().non_finite, 2);
        assert_eq!(lim.enforce(&[0.3], &[0.0], &[0.5], f64::NAN)[0], 0.3);
        assert_eq!(lim.counters().bad_dt, 1);
    }

    #[test]
    fn outside_the_range_moves_only_back() {
        let mut lim = one(-1.0, 1.0);
        let (mut x, mut v) = (1.5, 0.0);
        for _ in 0..1000 {
            let next = lim.enforce(&[x], &[v], &[2.0], DT)[0];
            assert!(next <= x.max(1.0) + 1e-12);
            v = (next - x) / DT;
            x = next;
        }
        // Asked to go further out, it holds where it is.
        assert_eq!(x, 1.5);
        for _ in 0..1000 {
            let next = lim.enforce(&[x], &[v], &[0.0], DT)[0];
            assert!(next <= x.max(1.0) + 1e-12);
            v = (next - x) / DT;
            x = next;
        }
        assert!(x.abs() < 1e-6, "{x}");
    }
}
