//! [`GelloTeleop`]: the GELLO master arms ([`vca_hw_drivers::dynamixel::GelloArm`], one per
//! robot arm, in the robot config's arm order) as the controller's [`TeleopSource`].
//!
//! Each arm's reader thread publishes its newest reading; [`TeleopSource::latest`] copies them
//! (no allocation, no wait on a serial port) into one [`TeleopSample`] in the controller's axis
//! order (arm by arm: joints, rad, then the gripper opening in `[0, 1]`). The sample is stamped
//! with the *oldest* of the arms' capture times (converted from the driver's wall-clock stamp to
//! the controller's clock by its age), so the controller's `teleop.max_sample_age_ms` check
//! holds the arms as soon as any master arm goes silent. A sample is returned only when at least one arm has a reading
//! newer than the last one returned.

use std::path::PathBuf;
use std::time::{SystemTime, UNIX_EPOCH};

use vca_hw_drivers::dynamixel::calibration::CalibrationError;
use vca_hw_drivers::dynamixel::{DxlError, GelloArm, GelloCalibration};

use crate::capacity::{MAX_ARMS, MAX_AXES};
use crate::teleop::{TeleopSample, TeleopSource};
use vca_robot::config::RobotConfig;

/// Master arms that cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum TeleopGelloError {
    /// A calibration file could not be read or is invalid.
    #[error("teleop.masters[{arm}] ({path}): {source}")]
    Calibration {
        /// Index of the robot arm.
        arm: usize,
        /// The calibration file.
        path: PathBuf,
        /// Why.
        #[source]
        source: CalibrationError,
    },
    /// The master arm's serial port could not be opened or a servo did not answer.
    #[error("teleop.masters[{arm}] ({path}): master arm on {port}: {source}")]
    Open {
        /// Index of the robot arm.
        arm: usize,
        /// The calibration file.
        path: PathBuf,
        /// The serial port named in it.
        port: PathBuf,
        /// Why.
        #[source]
        source: DxlError,
    },
    /// The master arm's joints do not match the robot arm's.
    #[error("master arm {arm} has {master} joints; robot arm `{name}` has {robot}")]
    Joints {
        /// Index of the robot arm.
        arm: usize,
        /// The robot arm's name.
        name: String,
        /// Joints of the master arm.
        master: usize,
        /// Joints of the robot arm.
        robot: usize,
    },
    /// More arms or axes than the controller has.
    #[error("{arms} arms / {axes} axes: at most {MAX_ARMS} arms and {MAX_AXES} axes")]
    TooMany {
        /// Arms given.
        arms: usize,
        /// Axes they make.
        axes: usize,
    },
}

/// The master arms as one [`TeleopSource`] (see the module documentation).
#[derive(Debug)]
pub struct GelloTeleop {
    arms: Vec<GelloArm>,
    /// Per arm: the sequence number of the reading last returned.
    last_seq: [Option<u64>; MAX_ARMS],
    axes: usize,
}

impl GelloTeleop {
    /// Wraps started master arms, one per robot arm of `cfg` in its order; each must have as
    /// many joints as its robot arm (a master without a trigger gives opening 1).
    pub fn new(cfg: &RobotConfig, arms: Vec<GelloArm>) -> Result<GelloTeleop, TeleopGelloError> {
        let axes: usize = cfg.arms.iter().map(|a| a.joint.len() + 1).sum();
        if arms.len() > MAX_ARMS || axes > MAX_AXES || arms.len() != cfg.arms.len() {
            return Err(TeleopGelloError::TooMany {
                arms: arms.len(),
                axes,
            });
        }
        for (i, (m, a)) in arms.iter().zip(&cfg.arms).enumerate() {
            let master = m.calibration().joint_ids.len();
            if master != a.joint.len() {
                return Err(TeleopGelloError::Joints {
                    arm: i,
                    name: a.name.clone(),
                    master,
                    robot: a.joint.len(),
                });
            }
        }
        Ok(GelloTeleop {
            arms,
            last_seq: [None; MAX_ARMS],
            axes,
        })
    }

    /// Loads `cfg.teleop.masters` and opens the master arms; `Ok(None)` when the config names
    /// none. Errors name the calibration file and, for the port, the port.
    pub fn open(cfg: &RobotConfig) -> Result<Option<GelloTeleop>, TeleopGelloError> {
        if cfg.teleop.masters.is_empty() {
            return Ok(None);
        }
        let mut arms = Vec::with_capacity(cfg.teleop.masters.len());
        for (arm, path) in cfg.teleop.masters.iter().enumerate() {
            let cal =
                GelloCalibration::load(path).map_err(|source| TeleopGelloError::Calibration {
                    arm,
                    path: path.clone(),
                    source,
                })?;
            let port = cal.port.clone();
            let m = GelloArm::open(cal).map_err(|source| TeleopGelloError::Open {
                arm,
                path: path.clone(),
                port,
                source,
            })?;
            arms.push(m);
        }
        Self::new(cfg, arms).map(Some)
    }

    /// The master arms, in the robot's arm order.
    pub fn arms(&self) -> &[GelloArm] {
        &self.arms
    }
}

/// `stamp_ns` (ns since the Unix epoch, read at `wall_now_ns`) on the controller's clock,
/// which reads `now_ns`: as old there as it is on the wall clock (a stamp from the future counts
/// as now). `None` when it would be before the clock's origin (then the sample is not
/// followed).
fn to_clock(stamp_ns: u64, now_ns: u64, wall_now_ns: u64) -> Option<u64> {
    now_ns.checked_sub(wall_now_ns.saturating_sub(stamp_ns))
}

impl TeleopSource for GelloTeleop {
    fn latest(&mut self, now_ns: u64) -> Option<TeleopSample> {
        let wall_now_ns = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .ok()
            .and_then(|d| u64::try_from(d.as_nanos()).ok())?;
        let mut positions = [0.0; MAX_AXES];
        let mut at = 0;
        let mut oldest = u64::MAX;
        let mut newer = false;
        let mut seqs = [None; MAX_ARMS];
        for (i, arm) in self.arms.iter().enumerate() {
            // A heapless sample: copying it does not allocate.
            let s = arm.latest()?;
            for &j in &s.joints {
                positions[at] = j;
                at += 1;
            }
            positions[at] = s.gripper;
            at += 1;
            oldest = oldest.min(s.stamp_ns);
            newer |= self.last_seq[i].is_none_or(|l| s.seq > l);
            seqs[i] = Some(s.seq);
        }
        if !newer {
            return None;
        }
        self.last_seq = seqs;
        Some(TeleopSample {
            stamp_ns: to_clock(oldest, now_ns, wall_now_ns)?,
            positions,
            axes: self.axes.min(at),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_wall_clock_stamp_becomes_a_clock_stamp_as_old() {
        let now = 7_000_000_000;
        let t = to_clock(1_000_000_000, now, 1_050_000_000).unwrap();
        assert_eq!(now - t, 50_000_000);
        // A stamp from the future (clock step) counts as now.
        assert_eq!(to_clock(2_000_000_000, now, 1_000_000_000), Some(now));
        // Older than the clock: not followed.
        assert_eq!(to_clock(0, 1_000, 1_000_000_000), None);
    }
}
