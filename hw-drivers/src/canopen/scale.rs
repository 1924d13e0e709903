//! Unit conversion between drive counts and the units the controller uses.

/// A conversion could not be set up or a value cannot be represented.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ScaleError {
    /// Counts per revolution must be > 0.
    #[error("counts per revolution must be > 0")]
    ZeroCounts,
    /// The gear ratio must be finite and > 0.
    #[error("gear ratio {0} must be finite and > 0")]
    BadGearRatio(f64),
    /// The offset must be finite.
    #[error("offset {0} rad must be finite")]
    BadOffset(f64),
    /// A command that is NaN or infinite.
    #[error("command {0} is not finite")]
    NotFinite(f64),
    /// A command whose counts do not fit an `i32`.
    #[error("command {0} is outside the drive's 32-bit position range")]
    OutOfRange(f64),
    /// Gripper end points must differ.
    #[error("gripper closed and open counts must differ")]
    EmptyGripperRange,
}

/// Drive counts <-> joint radians for one joint.
///
/// `counts = sign * (rad - offset_rad) * counts_per_rev * gear_ratio / (2 pi)`, rounded to the
/// nearest count; the inverse for feedback. `gear_ratio` is motor revolutions per joint
/// revolution (the encoder sits on the motor); `sign` is +1 or -1 (the drive's positive
/// direction against the joint's); `offset_rad` is the joint angle at drive count 0.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct JointScale {
    counts_per_rad: f64,
    offset_rad: f64,
}

impl JointScale {
    /// A conversion. `reversed` flips the sign.
    ///
    /// # Errors
    /// [`ScaleError::ZeroCounts`], [`ScaleError::BadGearRatio`], [`ScaleError::BadOffset`].
    pub fn new(
        counts_per_rev: u32,
        gear_ratio: f64,
        reversed: bool,
        offset_rad: f64,
    ) -> Result<Self, ScaleError> {
        if counts_per_rev == 0 {
            return Err(ScaleError::ZeroCounts);
        }
        if !(gear_ratio.is_finite() && gear_ratio > 0.0) {
            return Err(ScaleError::BadGearRatio(gear_ratio));
        }
        if !offset_rad.is_finite() {
            return Err(ScaleError::BadOffset(offset_rad));
        }
        let sign = if reversed { -1.0 } else { 1.0 };
        Ok(Self {
            counts_per_rad: sign * f64::from(counts_per_rev) * gear_ratio / std::f64::consts::TAU,
            offset_rad,
        })
    }

    /// Signed counts per radian of joint motion.
    pub fn counts_per_rad(&self) -> f64 {
        self.counts_per_rad
    }

    /// Joint angle (rad) -> drive counts. Real-time safe.
    ///
    /// # Errors
    /// [`ScaleError::NotFinite`], [`ScaleError::OutOfRange`].
    pub fn to_counts(&self, rad: f64) -> Result<i32, ScaleError> {
        if !rad.is_finite() {
            return Err(ScaleError::NotFinite(rad));
        }
        let c = ((rad - self.offset_rad) * self.counts_per_rad).round();
        if c < f64::from(i32::MIN) || c > f64::from(i32::MAX) {
            return Err(ScaleError::OutOfRange(rad));
        }
        Ok(c as i32)
    }

    /// Drive counts -> joint angle, rad.
    pub fn to_rad(&self, counts: i32) -> f64 {
        f64::from(counts) / self.counts_per_rad + self.offset_rad
    }

    /// Drive velocity (counts/s) -> joint velocity (rad/s).
    pub fn velocity_to_rad_s(&self, counts_per_s: i32) -> f64 {
        f64::from(counts_per_s) / self.counts_per_rad
    }
}

/// Gripper opening `[0, 1]` (0 closed, 1 open) <-> drive counts, linear between two end points.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct GripperScale {
    closed_counts: i32,
    open_counts: i32,
}

impl GripperScale {
    /// A conversion from the drive positions of the closed and the open gripper.
    ///
    /// # Errors
    /// [`ScaleError::EmptyGripperRange`] when they are equal.
    pub fn new(closed_counts: i32, open_counts: i32) -> Result<Self, ScaleError> {
        if closed_counts == open_counts {
            return Err(ScaleError::EmptyGripperRange);
        }
        Ok(Self {
            closed_counts,
            open_counts,
        })
    }

    /// Opening -> counts; values outside `[0, 1]` are clamped to it (the range is the
    /// mechanical one).
    ///
    /// # Errors
    /// [`ScaleError::NotFinite`] for NaN or infinity.
    pub fn to_counts(&self, opening: f64) -> Result<i32, ScaleError> {
        if !opening.is_finite() {
            return Err(ScaleError::NotFinite(opening));
        }
        let o = opening.clamp(0.0, 1.0);
        let (c, op) = (f64::from(self.closed_counts), f64::from(self.open_counts));
        Ok((c + o * (op - c)).round() as i32)
    }

    /// Counts -> opening (not clamped, so an overshoot shows).
    pub fn to_opening(&self, counts: i32) -> f64 {
        let (c, op) = (f64::from(self.closed_counts), f64::from(self.open_counts));
        (f64::from(counts) - c) / (op - c)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    #[test]
    fn joint_round_trip_sign_gear_offset() {
        let s = JointScale::new(4096, 100.0, false, 0.0).unwrap();
        assert_eq!(s.to_counts(PI).unwrap(), 204_800);
        let r = JointScale::new(4096, 100.0, true, 0.5).unwrap();
        assert_eq!(r.to_counts(0.5).unwrap(), 0);
        assert_eq!(r.to_counts(0.5 + PI).unwrap(), -204_800);
        assert!((r.to_rad(-204_800) - (0.5 + PI)).abs() < 1e-12);
        assert!((s.velocity_to_rad_s(409_600) - TAU_PER_S).abs() < 1e-12);
        assert!(matches!(
            s.to_counts(f64::NAN),
            Err(ScaleError::NotFinite(_))
        ));
        assert!(matches!(s.to_counts(1e9), Err(ScaleError::OutOfRange(_))));
        assert!(JointScale::new(0, 1.0, false, 0.0).is_err());
        assert!(JointScale::new(1, -1.0, false, 0.0).is_err());
    }
    const TAU_PER_S: f64 = std::f64::consts::TAU;

    #[test]
    fn gripper_maps_and_clamps() {
        let g = GripperScale::new(1000, -9000).unwrap();
        assert_eq!(g.to_counts(0.0).unwrap(), 1000);
        assert_eq!(g.to_counts(1.0).unwrap(), -9000);
        assert_eq!(g.to_counts(0.5).unwrap(), -4000);
        assert_eq!(g.to_counts(7.0).unwrap(), -9000);
        assert!((g.to_opening(-4000) - 0.5).abs() < 1e-12);
        assert!(g.to_counts(f64::NAN).is_err());
        assert!(GripperScale::new(3, 3).is_err());
    }
}
