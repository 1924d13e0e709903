//! Joint dynamics of a simulated drive: tracks the position setpoint under velocity and
//! acceleration limits, with an encoder that quantises the reported position.
//!
//! Like a CSP drive, the joint interpolates linearly from the previous target to a new one over
//! the interpolation period (so a moving target is followed with its velocity as feed-forward
//! and about one period of lag). Each step (fixed `dt`) it picks that feed-forward velocity plus
//! the velocity that closes the remaining error soonest while it can still brake to rest
//! (`sqrt(2 a |e|)`, and no overshoot within one step), clamps it to the velocity limit, and
//! moves its velocity towards it by at most `a dt`. So by construction `|v| <= v_max` and
//! `|dv/dt| <= a_max`; the joint records the largest values it actually used so tests can check.

/// Limits of a joint, in drive counts.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MotionLimits {
    /// Largest speed, counts/s (> 0).
    pub max_velocity: f64,
    /// Largest acceleration and deceleration, counts/s^2 (> 0).
    pub max_acceleration: f64,
}

/// The simulated joint's state.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct JointSim {
    /// Position, counts (continuous).
    pub position: f64,
    /// Velocity, counts/s.
    pub velocity: f64,
    /// Acceleration of the last step, counts/s^2.
    pub acceleration: f64,
    /// Setpoint (the interpolated target), counts.
    pub setpoint: f64,
    /// Setpoint velocity while interpolating, counts/s.
    pub setpoint_velocity: f64,
    /// Interpolation time left, s.
    pub interpolation_left: f64,
    /// Final target of the current interpolation, counts.
    pub target: f64,
    /// Limits.
    pub limits: MotionLimits,
    /// Encoder resolution: reported positions are multiples of this many counts (>= 1).
    pub quantum: f64,
    /// Largest |velocity| ever used, counts/s.
    pub max_speed_seen: f64,
    /// Largest |acceleration| ever used, counts/s^2.
    pub max_acceleration_seen: f64,
}

impl JointSim {
    /// A joint at rest at `position`.
    pub fn new(position: f64, limits: MotionLimits, quantum: f64) -> Self {
        Self {
            position,
            velocity: 0.0,
            acceleration: 0.0,
            setpoint: position,
            setpoint_velocity: 0.0,
            interpolation_left: 0.0,
            target: position,
            limits,
            quantum: quantum.max(1.0),
            max_speed_seen: 0.0,
            max_acceleration_seen: 0.0,
        }
    }

    /// A new target (counts), reached by the setpoint after `period_s` (> 0) of linear
    /// interpolation from where the setpoint is now.
    pub fn set_target(&mut self, target: f64, period_s: f64) {
        self.setpoint_velocity = (target - self.setpoint) / period_s;
        self.interpolation_left = period_s;
        self.target = target;
    }

    /// Advances by `dt` seconds.
    pub fn step(&mut self, dt: f64) {
        let a = self.limits.max_acceleration;
        let mut ff = 0.0;
        if self.interpolation_left > 0.0 {
            let h = dt.min(self.interpolation_left);
            self.interpolation_left -= h;
            if self.interpolation_left > 0.0 {
                self.setpoint += self.setpoint_velocity * h;
                ff = self.setpoint_velocity;
            } else {
                self.setpoint = self.target;
            }
        }
        let err = self.setpoint + ff * dt - self.position;
        let fb = err.signum() * (2.0 * a * err.abs()).sqrt().min(err.abs() / dt);
        let want = (ff + fb).clamp(-self.limits.max_velocity, self.limits.max_velocity);
        let dv = (want - self.velocity).clamp(-a * dt, a * dt);
        let v = self.velocity + dv;
        self.acceleration = dv / dt;
        self.position += 0.5 * (self.velocity + v) * dt;
        self.velocity = v;
        self.max_speed_seen = self.max_speed_seen.max(v.abs());
        self.max_acceleration_seen = self.max_acceleration_seen.max(self.acceleration.abs());
    }

    /// Sets the setpoint to where the joint comes to rest when braking at full deceleration
    /// now (used when the drive is not enabled, or in fault).
    pub fn brake(&mut self) {
        let v = self.velocity;
        self.setpoint = self.position + v * v.abs() / (2.0 * self.limits.max_acceleration);
        self.target = self.setpoint;
        self.interpolation_left = 0.0;
        self.setpoint_velocity = 0.0;
    }

    /// Position as the encoder reports it, counts.
    pub fn encoder_counts(&self) -> i32 {
        ((self.position / self.quantum).round() * self.quantum)
            .clamp(f64::from(i32::MIN), f64::from(i32::MAX)) as i32
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reaches_a_far_setpoint_within_limits() {
        let limits = MotionLimits {
            max_velocity: 10_000.0,
            max_acceleration: 50_000.0,
        };
        let mut j = JointSim::new(0.0, limits, 4.0);
        j.set_target(20_000.0, 0.004);
        for _ in 0..40_000 {
            j.step(1e-4);
        }
        assert!((j.position - 20_000.0).abs() < 1.0, "{}", j.position);
        assert!(j.velocity.abs() < 1.0);
        assert!(j.max_speed_seen <= 10_000.0 + 1e-9);
        assert!(j.max_speed_seen > 9_999.0, "never reached the speed limit");
        assert!(j.max_acceleration_seen <= 50_000.0 * (1.0 + 1e-9));
        assert_eq!(j.encoder_counts() % 4, 0);
    }

    #[test]
    fn follows_a_ramp_with_one_period_of_lag() {
        let limits = MotionLimits {
            max_velocity: 10_000.0,
            max_acceleration: 50_000.0,
        };
        let mut j = JointSim::new(0.0, limits, 1.0);
        let (period, v) = (0.004, 2_000.0);
        for k in 1..=500 {
            j.set_target(v * period * f64::from(k), period);
            for _ in 0..40 {
                j.step(1e-4);
            }
        }
        // At the end of period k the setpoint is target k: lag well under a period's travel.
        let lag = v * period * 500.0 - j.position;
        assert!(lag.abs() < 0.25 * v * period, "lag {lag}");
        assert!((j.velocity - v).abs() < 1.0);
    }
}
