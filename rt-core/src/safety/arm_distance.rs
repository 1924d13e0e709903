//! The minimum distance between the two arms, as chains of capsules, with one verb:
//! [`ArmDistanceGuard::enforce`].
//!
//! Each arm is a chain of segments between consecutive joint origins from forward kinematics,
//! the last one ending at the tool point ([`chain_points`]); segment `i` of an arm is a capsule of
//! radius [`ArmDistanceConfig::radii`]`[arm][i]` (m). The clearance of a pair of capsules is
//! their axes' distance (exact, closed form: [`segment_distance`]) minus both radii; the arms'
//! clearance is the smallest over all pairs, each pair measured against its own minimum:
//! [`ArmDistanceConfig::min_clearance`], or during a handover (flagged by the policy on its
//! chunks, `ActionChunk::handover`) [`ArmDistanceConfig::handover_min_clearance`] for pairs that involve one of the last
//! [`ArmDistanceConfig::handover_segments`] segments of either arm (the wrists and tools, where
//! the arms meet to hand an object over). The arm bases are fixed and not part of the chain.
//!
//! A command whose margin (clearance minus the pair's minimum) is negative **and** smaller than
//! the current one (the arms get closer where they are already too close) is held: both arms
//! keep the current positions. A command that moves apart passes, so arms that end up too close
//! can always separate. Capsules that already intersect are reported
//! ([`ArmDistanceOutcome::unkeepable`], an `EStopSource::SafetyLimit` condition). A non-finite
//! command is held; a non-finite current state passes only a command that is finite and clear.
//!
//! Units: joint angles rad, lengths m.
//!
//! **Real-time safety**: [`ArmDistanceGuard::enforce`], [`chain_points`] and
//! [`segment_distance`] are real-time safe: no allocation, no locks, bounded loops
//! (`O(n^2)` forward-kinematics steps and `n^2` segment pairs for `n` joints per arm).
//! [`ArmDistanceGuard::new`] validates the settings.

use nalgebra::Vector3;

use vca_robot::config::SafetySettings;
use vca_robot::kinematics::{ArmKinematics, MAX_JOINTS};

/// Most points of a chain: one per joint origin, plus the tool point.
pub const MAX_POINTS: usize = MAX_JOINTS + 1;

/// Closest points of two segments: parameters along each (in `[0, 1]`) and the distance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SegmentClosest {
    /// Distance between the closest points, m.
    pub distance: f64,
    /// Parameter of the closest point on the first segment: `p0 + s (p1 - p0)`.
    pub s: f64,
    /// Parameter of the closest point on the second segment: `q0 + t (q1 - q0)`.
    pub t: f64,
}

/// The exact distance between segments `p0 p1` and `q0 q1`, in closed form (Ericson, Real-Time
/// Collision Detection, 5.1.9): the unconstrained closest points of the two lines, clamped to
/// the segments, with the degenerate cases (either segment a point; parallel segments) handled
/// apart. Non-finite input gives a non-finite distance (never a panic). Real-time safe.
pub fn segment_distance(
    p0: &Vector3<f64>,
    p1: &Vector3<f64>,
    q0: &Vector3<f64>,
    q1: &Vector3<f64>,
) -> SegmentClosest {
    let d1 = p1 - p0;
    let d2 = q1 - q0;
    let r = p0 - q0;
    let a = d1.norm_squared();
    let e = d2.norm_squared();
    let f = d2.dot(&r);
    // Lengths below 1e-12 m count as points.
    const EPS: f64 = 1e-24;
    // `clamp` panics only on NaN bounds; the bounds here are constants.
    let unit = |x: f64| if x.is_nan() { x } else { x.clamp(0.0, 1.0) };
    let (s, t) = if a <= EPS && e <= EPS {
        (0.0, 0.0)
    } else if a <= EPS {
        (0.0, unit(f / e))
    } else {
        let c = d1.dot(&r);
        if e <= EPS {
            (unit(-c / a), 0.0)
        } else {
            let b = d1.dot(&d2);
            let denom = a * e - b * b;
            // Parallel (or nearly): any s works for the lines; take s = 0 and let the clamping
            // below find the right t and s.
            let mut s = if denom > 1e-12 * a * e {
                unit((b * f - c * e) / denom)
            } else {
                0.0
            };
            let mut t = (b * s + f) / e;
            if t < 0.0 {
                t = 0.0;
                s = unit(-c / a);
            } else if t > 1.0 {
                t = 1.0;
                s = unit((b - c) / a);
            }
            (s, t)
        }
    };
    let c1 = p0 + d1 * s;
    let c2 = q0 + d2 * t;
    SegmentClosest {
        distance: (c1 - c2).norm(),
        s,
        t,
    }
}

/// The chain's points at `q` (rad): the origins of the arm's `n` joints in order, then the tool
/// point, in the robot frame (m), written to `out[..n + 1]`; returns `n + 1`.
///
/// One pass over the chain ([`ArmKinematics::joint_origins`]): a joint's origin is where its
/// fixed transform puts it (its own rotation does not move it). Real-time safe (`O(n)`).
pub fn chain_points(
    kin: &ArmKinematics,
    q: &[f64; MAX_JOINTS],
    out: &mut [Vector3<f64>; MAX_POINTS],
) -> usize {
    kin.joint_origins(&q[..kin.joints()], out)
}

/// Settings of the [`ArmDistanceGuard`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmDistanceConfig {
    /// Capsule radius of each segment (segment `i` from point `i` to `i + 1`), per arm, m.
    pub radii: [[f64; MAX_JOINTS]; 2],
    /// Smallest clearance between capsule surfaces, m.
    pub min_clearance: f64,
    /// Smallest clearance during a handover for the pairs that involve a handover segment, m
    /// (at most `min_clearance`).
    pub handover_min_clearance: f64,
    /// The last this-many segments of each arm are handover segments (1: the tool segment).
    pub handover_segments: usize,
}

impl ArmDistanceConfig {
    /// Every segment of radius `radius` (m), `min_clearance` m apart, `handover` m during a
    /// handover for the last two segments (wrist and tool).
    pub fn uniform(radius: f64, min_clearance: f64, handover: f64) -> Self {
        Self {
            radii: [[radius; MAX_JOINTS]; 2],
            min_clearance,
            handover_min_clearance: handover,
            handover_segments: 2,
        }
    }

    /// The robot config's `[safety]` capsules and clearances, the same for both arms (wrist
    /// and tool are the handover segments).
    pub fn from_settings(s: &SafetySettings) -> Self {
        let mut radii = [0.0; MAX_JOINTS];
        for (r, &v) in radii.iter_mut().zip(&s.capsule_radius) {
            *r = v;
        }
        ArmDistanceConfig {
            radii: [radii; 2],
            min_clearance: s.min_arm_distance,
            handover_min_clearance: s.handover_min_arm_distance,
            handover_segments: 2,
        }
    }
}

/// Invalid [`ArmDistanceConfig`].
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum ArmDistanceError {
    /// A radius is negative or not finite.
    #[error("arm {arm} segment {segment}: radius {radius} m must be finite and >= 0")]
    Radius {
        /// Arm index.
        arm: usize,
        /// Segment index.
        segment: usize,
        /// The value.
        radius: f64,
    },
    /// A minimum clearance is negative or not finite, or the handover one exceeds the other.
    #[error("clearances must be finite, >= 0, handover <= normal: {min} m, {handover} m")]
    Clearance {
        /// `min_clearance`.
        min: f64,
        /// `handover_min_clearance`.
        handover: f64,
    },
}

/// The clearance between the arms at one pair of joint-angle vectors.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmClearance {
    /// Smallest distance between capsule surfaces, m (negative: they intersect).
    pub clearance: f64,
    /// Smallest clearance minus the pair's minimum, m (negative: too close).
    pub margin: f64,
    /// The segments (arm 0, arm 1) of the smallest margin.
    pub pair: (usize, usize),
}

/// What [`ArmDistanceGuard::enforce`] did.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ArmDistanceVerdict {
    /// The command keeps the arms apart (or moves them apart): passed unchanged.
    Passed,
    /// The command brings the arms closer than allowed while getting closer: held.
    Held,
    /// The command is not finite: held.
    NonFinite,
    /// The current positions are not finite: a clear, finite command passes, else the current
    /// positions are returned (non-finite: the limiter downstream holds).
    BadState,
}

/// The result of [`ArmDistanceGuard::enforce`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmDistanceOutcome {
    /// The command to use, rad, per arm.
    pub command: [[f64; MAX_JOINTS]; 2],
    /// What happened.
    pub verdict: ArmDistanceVerdict,
    /// Clearance at the current positions.
    pub current: ArmClearance,
    /// Clearance at the desired positions.
    pub desired: ArmClearance,
}

impl ArmDistanceOutcome {
    /// The capsules intersect at the current positions (or it cannot be told): the limit could
    /// not be kept, an `EStopSource::SafetyLimit` condition.
    pub fn unkeepable(&self) -> bool {
        self.current.clearance.is_nan() || self.current.clearance < 0.0
    }
}

/// What the guard did, counted since start.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ArmDistanceCounters {
    /// Commands held for getting too close.
    pub held: u64,
    /// Non-finite commands held.
    pub non_finite: u64,
    /// Calls with a non-finite current state.
    pub bad_state: u64,
}

/// Keeps two arms apart (see the module doc).
#[derive(Debug, Clone)]
pub struct ArmDistanceGuard {
    /// Kinematics of arm 0 and arm 1 (both in the robot frame).
    arms: [ArmKinematics; 2],
    /// Settings.
    config: ArmDistanceConfig,
    /// Counters.
    counters: ArmDistanceCounters,
}

impl ArmDistanceGuard {
    /// A guard for `arms` with `config`, after checking it.
    pub fn new(
        arms: [ArmKinematics; 2],
        config: ArmDistanceConfig,
    ) -> Result<Self, ArmDistanceError> {
        for (arm, radii) in config.radii.iter().enumerate() {
            for (segment, &radius) in radii.iter().enumerate() {
                if !(radius.is_finite() && radius >= 0.0) {
                    return Err(ArmDistanceError::Radius {
                        arm,
                        segment,
                        radius,
                    });
                }
            }
        }
        let (min, handover) = (config.min_clearance, config.handover_min_clearance);
        if !(min.is_finite() && handover.is_finite() && handover >= 0.0 && handover <= min) {
            return Err(ArmDistanceError::Clearance { min, handover });
        }
        Ok(Self {
            arms,
            config,
            counters: ArmDistanceCounters::default(),
        })
    }

    /// Counters.
    pub fn counters(&self) -> &ArmDistanceCounters {
        &self.counters
    }

    /// The clearance of the arms at `q` (rad per arm), with the handover minimum when
    /// `handover`. NaN in `q` gives NaN clearance and margin. Real-time safe.
    pub fn clearance(&self, q: &[[f64; MAX_JOINTS]; 2], handover: bool) -> ArmClearance {
        let mut pa = [Vector3::zeros(); MAX_POINTS];
        let mut pb = [Vector3::zeros(); MAX_POINTS];
        let na = chain_points(&self.arms[0], &q[0], &mut pa) - 1;
        let nb = chain_points(&self.arms[1], &q[1], &mut pb) - 1;
        let c = &self.config;
        let mut best = ArmClearance {
            clearance: f64::INFINITY,
            margin: f64::INFINITY,
            pair: (0, 0),
        };
        let mut nan = false;
        for i in 0..na {
            for j in 0..nb {
                let d = segment_distance(&pa[i], &pa[i + 1], &pb[j], &pb[j + 1]).distance;
                let clearance = d - c.radii[0][i] - c.radii[1][j];
                let hand =
                    handover && (i + c.handover_segments >= na || j + c.handover_segments >= nb);
                let min = if hand {
                    c.handover_min_clearance
                } else {
                    c.min_clearance
                };
                let margin = clearance - min;
                nan |= margin.is_nan();
                if margin < best.margin {
                    best.margin = margin;
                    best.pair = (i, j);
                }
                best.clearance = best.clearance.min(clearance);
            }
        }
        if nan {
            best.clearance = f64::NAN;
            best.margin = f64::NAN;
        }
        best
    }

    /// The command that keeps the arms apart: `desired` (rad per arm) unchanged, or `current`
    /// (rad per arm, where the arms are or were last commanded) when `desired` is too close
    /// while getting closer. `handover`: the operator or the policy flags a handover. Real-time
    /// safe.
    pub fn enforce(
        &mut self,
        current: &[[f64; MAX_JOINTS]; 2],
        desired: &[[f64; MAX_JOINTS]; 2],
        handover: bool,
    ) -> ArmDistanceOutcome {
        let cur = self.clearance(current, handover);
        let des = self.clearance(desired, handover);
        let finite = |q: &[[f64; MAX_JOINTS]; 2]| q.iter().flatten().all(|v| v.is_finite());
        let (command, verdict) = if !finite(desired) {
            self.counters.non_finite += 1;
            (*current, ArmDistanceVerdict::NonFinite)
        } else if !finite(current) {
            self.counters.bad_state += 1;
            if des.margin >= 0.0 {
                (*desired, ArmDistanceVerdict::BadState)
            } else {
                (*current, ArmDistanceVerdict::BadState)
            }
        } else if des.margin < 0.0 && des.margin < cur.margin {
            self.counters.held += 1;
            (*current, ArmDistanceVerdict::Held)
        } else {
            (*desired, ArmDistanceVerdict::Passed)
        };
        ArmDistanceOutcome {
            command,
            verdict,
            current: cur,
            desired: des,
        }
    }
}
