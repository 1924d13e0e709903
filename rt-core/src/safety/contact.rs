//! Contact detection from the drives' torque feedback (0x6077, per mille of rated torque).
//!
//! **Model.** Per joint the residual `r = measured - expected` is watched; contact is
//! `|r| > threshold` for [`ContactConfig::consecutive`] (`K`) samples in a row on any joint, an
//! `EStopSource::Contact` condition for the [`crate::lifecycle`] (which latches it).
//!
//! Without a dynamics model the expected torque is a first-order low-pass of the measured torque
//! itself: `e += a (m - e)` with `a = dt / (T + dt)` (`T` = [`ContactConfig::time_constant_s`],
//! `dt` = [`ContactConfig::sample_period_s`]). The filter follows what changes slowly compared to
//! `T` (gravity load as the posture changes, friction, a grasped object's weight) and lags behind
//! what changes quickly (an impact, a collision). A step of `D` per mille gives the residuals
//! `D (1 - a)^k`, so it is detected when `D (1 - a)^(K - 1) > threshold`: with `T` = 0.2 s at
//! 250 Hz and `K` = 3, any step above 1.04 x the threshold. Force that builds up more slowly
//! than `T` (pressing gently and ever harder) is absorbed by the filter and not detected: that
//! is the model's limit, and the reason for [`ContactDetector::update_with_model`], which takes
//! the expected torque from a dynamics model instead (inverse dynamics of the commanded motion).
//!
//! Moving fast, the torque also carries the inertial part of the acceleration, which the filter
//! lags too: while a joint moves faster than [`ContactConfig::slow_speed`] its threshold is
//! [`ContactConfig::fast_threshold_permille`] (larger) instead of
//! [`ContactConfig::threshold_permille`].
//!
//! A non-finite sample is skipped for that joint (counted, no update, the run of samples over
//! the threshold restarts): lost feedback is the feedback watchdog's to judge. While the drives
//! are not enabled the torque is meaningless (a quick stop drops it to 0): the caller
//! [`ContactDetector::disarm`]s the detector, and [`ContactDetector::rearm`] seeds the filter
//! with the next sample, so a latched contact e-stop can be cleared once the drives are off.
//!
//! Units: torques per mille of the rated torque, speeds rad/s, times s.
//!
//! **Real-time safety**: [`ContactDetector::update`], [`ContactDetector::update_with_model`],
//! [`ContactDetector::disarm`] and [`ContactDetector::rearm`] are real-time safe (no
//! allocation, no locks, `O(N)`); [`ContactDetector::new`] validates the settings.

/// Settings of a [`ContactDetector`] for `N` joints.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContactConfig<const N: usize> {
    /// Largest |residual| of a slowly moving joint, per mille of rated torque, > 0.
    pub threshold_permille: [f64; N],
    /// Largest |residual| of a joint faster than `slow_speed`, per mille, >= the slow one.
    pub fast_threshold_permille: [f64; N],
    /// Speed up to which a joint counts as slow, rad/s, >= 0.
    pub slow_speed: f64,
    /// Consecutive samples over the threshold that make a contact (`K`), >= 1.
    pub consecutive: u32,
    /// Time constant of the low-pass expected torque, s, > 0.
    pub time_constant_s: f64,
    /// Time between samples (the servo period), s, > 0.
    pub sample_period_s: f64,
}

impl<const N: usize> ContactConfig<N> {
    /// Every joint at `threshold` per mille (twice that when fast above 0.2 rad/s), `K` = 3,
    /// `T` = 0.2 s, sampled at `servo_hz`.
    pub fn uniform(threshold: f64, servo_hz: u32) -> Self {
        Self {
            threshold_permille: [threshold; N],
            fast_threshold_permille: [2.0 * threshold; N],
            slow_speed: 0.2,
            consecutive: 3,
            time_constant_s: 0.2,
            sample_period_s: 1.0 / f64::from(servo_hz.max(1)),
        }
    }
}

/// Invalid [`ContactConfig`].
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum ContactError {
    /// A threshold is not finite, not positive, or the fast one below the slow one.
    #[error(
        "joint {joint}: thresholds {slow} / {fast} per mille must be finite, > 0, fast >= slow"
    )]
    Threshold {
        /// The joint.
        joint: usize,
        /// `threshold_permille`.
        slow: f64,
        /// `fast_threshold_permille`.
        fast: f64,
    },
    /// A time or speed that must be finite and positive (>= 0 for the speed) is not.
    #[error("contact {0} must be finite and > 0 (slow_speed >= 0)")]
    Setting(&'static str),
    /// `consecutive` is 0.
    #[error("contact consecutive must be >= 1")]
    Consecutive,
}

/// What the detector says after a sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContactStatus<const N: usize> {
    /// Some joint's residual has been over its threshold for `K` samples.
    pub contact: bool,
    /// The first such joint.
    pub joint: Option<usize>,
    /// This sample's residuals, per mille (0 where skipped or disarmed).
    pub residual: [f64; N],
}

/// Counters since start.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ContactCounters {
    /// Changes from no contact to contact.
    pub detections: u64,
    /// Samples over a threshold (joint-samples).
    pub over_threshold: u64,
    /// Non-finite samples skipped (joint-samples).
    pub non_finite: u64,
}

/// Contact detector for `N` joints (see the module doc).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContactDetector<const N: usize> {
    /// Settings.
    config: ContactConfig<N>,
    /// Filter coefficient `dt / (T + dt)`.
    alpha: f64,
    /// Expected torque per joint, per mille.
    expected: [f64; N],
    /// Per joint: the filter holds a sample since the last rearm.
    seeded: [bool; N],
    /// Per joint: consecutive samples over the threshold.
    over: [u32; N],
    /// Evaluating samples (drives enabled).
    armed: bool,
    /// Contact after the last sample.
    contact: bool,
    /// Counters.
    counters: ContactCounters,
}

impl<const N: usize> ContactDetector<N> {
    /// A detector with `config`, armed, after checking it.
    pub fn new(config: ContactConfig<N>) -> Result<Self, ContactError> {
        let pairs = config
            .threshold_permille
            .iter()
            .zip(&config.fast_threshold_permille);
        for (joint, (&slow, &fast)) in pairs.enumerate() {
            if !(slow.is_finite() && fast.is_finite() && slow > 0.0 && fast >= slow) {
                return Err(ContactError::Threshold { joint, slow, fast });
            }
        }
        if !(config.slow_speed.is_finite() && config.slow_speed >= 0.0) {
            return Err(ContactError::Setting("slow_speed"));
        }
        let (t, dt) = (config.time_constant_s, config.sample_period_s);
        if !(t.is_finite() && t > 0.0) {
            return Err(ContactError::Setting("time_constant_s"));
        }
        if !(dt.is_finite() && dt > 0.0) {
            return Err(ContactError::Setting("sample_period_s"));
        }
        if config.consecutive == 0 {
            return Err(ContactError::Consecutive);
        }
        Ok(Self {
            config,
            alpha: dt / (t + dt),
            expected: [0.0; N],
            seeded: [false; N],
            over: [0; N],
            armed: true,
            contact: false,
            counters: ContactCounters::default(),
        })
    }

    /// One sample with the low-pass model: `measured` torques (per mille) and joint `velocity`
    /// (rad/s). Real-time safe.
    pub fn update(&mut self, measured: &[f64; N], velocity: &[f64; N]) -> ContactStatus<N> {
        self.step(measured, velocity, None)
    }

    /// One sample with the expected torques of a dynamics model (per mille) instead of the
    /// low-pass. Real-time safe.
    pub fn update_with_model(
        &mut self,
        measured: &[f64; N],
        velocity: &[f64; N],
        expected: &[f64; N],
    ) -> ContactStatus<N> {
        self.step(measured, velocity, Some(expected))
    }

    /// Stops evaluating (the drives are not enabled); contact reads false. Real-time safe.
    pub fn disarm(&mut self) {
        self.armed = false;
        self.contact = false;
        self.over = [0; N];
    }

    /// Evaluates again; the next sample seeds the low-pass. Real-time safe.
    pub fn rearm(&mut self) {
        self.armed = true;
        self.seeded = [false; N];
        self.over = [0; N];
    }

    /// Contact after the last sample.
    pub fn contact(&self) -> bool {
        self.contact
    }

    /// The expected torques, per mille.
    pub fn expected(&self) -> &[f64; N] {
        &self.expected
    }

    /// Counters.
    pub fn counters(&self) -> &ContactCounters {
        &self.counters
    }

    // Joint-indexed parallel arrays (measured, velocity, model, filter state) read clearer by
    // index.
    #[allow(clippy::needless_range_loop)]
    fn step(
        &mut self,
        measured: &[f64; N],
        velocity: &[f64; N],
        model: Option<&[f64; N]>,
    ) -> ContactStatus<N> {
        let mut residual = [0.0; N];
        if !self.armed {
            return ContactStatus {
                contact: false,
                joint: None,
                residual,
            };
        }
        let k = self.config.consecutive;
        let mut joint = None;
        for j in 0..N {
            let m = measured[j];
            let v = velocity[j];
            let e = match model {
                Some(x) => x[j],
                None if self.seeded[j] => self.expected[j],
                None => m,
            };
            if !(m.is_finite() && e.is_finite()) {
                self.counters.non_finite += 1;
                self.over[j] = 0;
                continue;
            }
            let r = m - e;
            residual[j] = r;
            if model.is_none() {
                self.expected[j] = e + self.alpha * r;
                self.seeded[j] = true;
            } else {
                self.expected[j] = e;
            }
            // A NaN speed is taken as fast (the larger threshold): never a false alarm from a
            // bad velocity sample, and the torque is still watched.
            let threshold = if v.abs() <= self.config.slow_speed {
                self.config.threshold_permille[j]
            } else {
                self.config.fast_threshold_permille[j]
            };
            if r.abs() > threshold {
                self.counters.over_threshold += 1;
                self.over[j] = self.over[j].saturating_add(1);
            } else {
                self.over[j] = 0;
            }
            if self.over[j] >= k && joint.is_none() {
                joint = Some(j);
            }
        }
        let contact = joint.is_some();
        if contact && !self.contact {
            self.counters.detections += 1;
        }
        self.contact = contact;
        ContactStatus {
            contact,
            joint,
            residual,
        }
    }
}
