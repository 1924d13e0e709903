//! What the executed plan asks of the arms, measured where rt-core's limiter has not yet
//! smoothed it: the largest acceleration and jerk of the executor's target, and how far the
//! arms are from each new chunk when it arrives (the tracking error at a chunk switch). These
//! are the figures that tell the chunk aggregators apart under inference latency.
//!
//! The target is sampled once per policy tick (the aggregated plan; the executor interpolates
//! linearly between policy ticks, so servo-rate differences would measure the interpolation's
//! kinks rather than the plan). Arm joints only: grippers move in strokes, not radians.

use serde::Serialize;

/// Per-trial figures (see the [module docs](self)).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct CommandSummary {
    /// Largest |acceleration| of any arm joint's target, rad/s^2.
    pub max_acceleration: f64,
    /// Largest |jerk| of any arm joint's target, rad/s^3.
    pub max_jerk: f64,
    /// Chunks that arrived while an earlier chunk still covered their arrival tick.
    pub switches: u64,
    /// Mean over those switches of the largest arm-joint distance between the measured
    /// position and the new chunk's action for its arrival tick, rad.
    pub switch_error_mean: f64,
    /// The largest such distance, rad.
    pub switch_error_max: f64,
}

/// Accumulates a [`CommandSummary`].
#[derive(Debug, Clone)]
pub struct CommandStats {
    /// Seconds between samples (the policy period).
    dt: f64,
    /// Which axes are arm joints (the rest are grippers).
    joint: Vec<bool>,
    /// The last three samples' position, velocity, acceleration (per axis), once known.
    last: Option<Vec<f64>>,
    velocity: Option<Vec<f64>>,
    acceleration: Option<Vec<f64>>,
    switch_error_sum: f64,
    summary: CommandSummary,
}

impl CommandStats {
    /// Stats of targets sampled every `dt` s; `joint[i]`: axis `i` is an arm joint.
    pub fn new(dt: f64, joint: Vec<bool>) -> Self {
        CommandStats {
            dt,
            joint,
            last: None,
            velocity: None,
            acceleration: None,
            switch_error_sum: 0.0,
            summary: CommandSummary::default(),
        }
    }

    /// One policy tick's target (every axis, in order).
    pub fn sample(&mut self, target: &[f64]) {
        let diff = |a: &[f64], b: &[f64]| -> Vec<f64> {
            a.iter().zip(b).map(|(x, y)| (x - y) / self.dt).collect()
        };
        if let Some(last) = &self.last {
            let v = diff(target, last);
            if let Some(pv) = &self.velocity {
                let a = diff(&v, pv);
                if let Some(pa) = &self.acceleration {
                    let j = diff(&a, pa);
                    self.summary.max_jerk = self.summary.max_jerk.max(self.joint_max(&j));
                }
                self.summary.max_acceleration =
                    self.summary.max_acceleration.max(self.joint_max(&a));
                self.acceleration = Some(a);
            }
            self.velocity = Some(v);
        }
        self.last = Some(target.to_vec());
    }

    /// A chunk arrived whose action for the arrival tick is `action`, with the arms measured
    /// at `measured`.
    pub fn switch(&mut self, action: &[f64], measured: &[f64]) {
        let d: Vec<f64> = action.iter().zip(measured).map(|(a, m)| a - m).collect();
        let e = self.joint_max(&d);
        self.summary.switches += 1;
        self.switch_error_sum += e;
        self.summary.switch_error_max = self.summary.switch_error_max.max(e);
    }

    /// The figures so far.
    pub fn summary(&self) -> CommandSummary {
        let mut s = self.summary;
        if s.switches > 0 {
            s.switch_error_mean = self.switch_error_sum / s.switches as f64;
        }
        s
    }

    fn joint_max(&self, v: &[f64]) -> f64 {
        v.iter()
            .zip(&self.joint)
            .filter(|(_, j)| **j)
            .map(|(x, _)| x.abs())
            .fold(0.0, f64::max)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_cubic_has_its_acceleration_and_jerk_and_grippers_are_left_out() {
        // x = t^3 on the joint: acceleration 6t, jerk 6; the gripper jumps and is ignored.
        let dt = 0.02;
        let mut s = CommandStats::new(dt, vec![true, false]);
        for i in 0..=50 {
            let t = f64::from(i) * dt;
            s.sample(&[t.powi(3), if i % 2 == 0 { 0.0 } else { 1.0 }]);
        }
        let m = s.summary();
        // Backward differences lag: the last second difference is 6 (t - dt) at t = 1.
        assert!(
            (m.max_acceleration - 6.0 * (1.0 - dt)).abs() < 1e-6,
            "{m:?}"
        );
        assert!((m.max_jerk - 6.0).abs() < 1e-6, "{m:?}");
    }

    #[test]
    fn switch_errors_are_the_largest_joint_distance_per_chunk() {
        let mut s = CommandStats::new(0.02, vec![true, true, false]);
        s.switch(&[0.1, -0.3, 1.0], &[0.0, 0.0, 0.0]);
        s.switch(&[0.0, 0.1, 0.0], &[0.0, 0.0, 0.0]);
        let m = s.summary();
        assert_eq!(m.switches, 2);
        assert!((m.switch_error_max - 0.3).abs() < 1e-12);
        assert!((m.switch_error_mean - 0.2).abs() < 1e-12);
    }
}
