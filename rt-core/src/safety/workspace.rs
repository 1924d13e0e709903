//! Cartesian workspace limits of one arm with one verb, [`WorkspaceLimiter::enforce`]: a box in
//! the robot frame and the table plane, for the tool point and optionally points along the arm
//! (the joint origins from forward kinematics, [`super::arm_distance::chain_points`]).
//!
//! A point is inside when it lies in [`WorkspaceConfig::bounds`] and at least
//! [`WorkspaceConfig::table_clearance`] above the table plane `z = table_z`. The *violation* of a
//! joint-angle vector is how far (m) its worst checked point is outside (0 inside). Given the
//! current and the commanded (desired) joint angles:
//! - commanded inside: passed unchanged;
//! - current inside, commanded outside: **scaled back** along the joint-space straight line from
//!   current to commanded, to the farthest fraction `s` found inside. The search brackets the
//!   boundary between `s = 0` (inside) and `s = 1` (outside) and narrows the bracket by false
//!   position on the signed excess (Illinois variant; bisection where a secant step would not
//!   narrow it), at most [`WorkspaceConfig::search_steps`] times, stopping early once the inside
//!   end is within [`BOUNDARY_TOLERANCE`] of the boundary. The inside end is returned, so the
//!   command is always inside; at servo rates a step is small enough that the path to it stays
//!   inside too. `s` is in per mille in the verdict; `s = 0` is a hold (the current angles);
//! - current outside already (after a disturbance, or a start outside): a command that does not
//!   increase the violation passes (the arm may move back in), one that increases it is held.
//!   An arm outside by more than [`WorkspaceConfig::unkeepable_violation`] is reported
//!   ([`WorkspaceOutcome::unkeepable`]): an `EStopSource::SafetyLimit` condition.
//! - a non-finite command is held; a non-finite current state passes only a command that is
//!   finite and inside (otherwise the current values are returned and the limiter downstream
//!   holds them). Nothing here panics on NaN or infinities.
//!
//! Units: joint angles rad, positions and lengths m (robot frame, z up).
//!
//! **Real-time safety**: [`WorkspaceLimiter::enforce`] is real-time safe: no allocation, no
//! locks, bounded time (at most `search_steps + 2` evaluations of the chain points, `O(n^2)`
//! forward-kinematics steps each; typically 3 to 5 when scaling back).
//! [`WorkspaceLimiter::new`] validates the settings.

use nalgebra::Vector3;

use super::arm_distance::{MAX_POINTS, chain_points};
use vca_robot::config::SafetySettings;
use vca_robot::kinematics::{ArmKinematics, MAX_JOINTS};

/// The scale-back stops searching once the command is this close inside the boundary, m.
pub const BOUNDARY_TOLERANCE: f64 = 1e-4;

/// An axis-aligned box in the robot frame, m.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Aabb {
    /// Lowest x, y, z, m.
    pub min: [f64; 3],
    /// Highest x, y, z, m.
    pub max: [f64; 3],
}

impl Aabb {
    /// How far `p` is outside the box, m: positive outside, negative inside (minus the distance
    /// to the nearest face); NaN for a NaN point.
    pub fn excess(&self, p: &Vector3<f64>) -> f64 {
        let mut e = f64::NEG_INFINITY;
        for k in 0..3 {
            let below = self.min[k] - p[k];
            let above = p[k] - self.max[k];
            if below.is_nan() || above.is_nan() {
                return f64::NAN;
            }
            e = e.max(below).max(above);
        }
        e
    }
}

/// Settings of a [`WorkspaceLimiter`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WorkspaceConfig {
    /// The box every checked point must stay in, robot frame, m.
    pub bounds: Aabb,
    /// Height of the table plane, m (robot frame z).
    pub table_z: f64,
    /// Smallest height of a checked point above the table, m.
    pub table_clearance: f64,
    /// First chain point checked: points `0..n` are the joint origins (base to wrist), `n` the
    /// tool point; `n` (or more) checks the tool point only.
    pub first_point: usize,
    /// Most narrowing steps of the scale-back's boundary search, 1..=30 (bisection alone would
    /// reach a resolution of `2^-steps` of the step).
    pub search_steps: u32,
    /// Violation above which the limit counts as not kept, m.
    pub unkeepable_violation: f64,
}

impl WorkspaceConfig {
    /// The box `bounds` over a table at `table_z` (2 cm clearance), checking the elbow, the wrist
    /// joints and the tool (points 2.. of a 6-joint arm), 12 search steps, not kept beyond
    /// 2 cm outside.
    pub fn new(bounds: Aabb, table_z: f64) -> Self {
        Self {
            bounds,
            table_z,
            table_clearance: 0.02,
            first_point: 2,
            search_steps: 12,
            unkeepable_violation: 0.02,
        }
    }

    /// The robot config's `[safety]` box, table and clearance, with [`WorkspaceConfig::new`]'s
    /// checked points and search.
    pub fn from_settings(s: &SafetySettings) -> Self {
        let mut w = WorkspaceConfig::new(
            Aabb {
                min: s.workspace_min,
                max: s.workspace_max,
            },
            s.table_z,
        );
        w.table_clearance = s.table_clearance;
        w
    }
}

/// Invalid [`WorkspaceConfig`].
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum WorkspaceError {
    /// The box has a non-finite or inverted side.
    #[error("workspace box axis {axis}: [{min}, {max}] m is inverted or not finite")]
    Bounds {
        /// 0 x, 1 y, 2 z.
        axis: usize,
        /// Lowest value.
        min: f64,
        /// Highest value.
        max: f64,
    },
    /// A length that must be finite (and >= 0 where it is a clearance) is not.
    #[error("workspace {0} must be finite and >= 0 (table_z finite)")]
    Length(&'static str),
    /// Search steps outside 1..=30.
    #[error("workspace search_steps {0} is outside 1..=30")]
    Steps(u32),
}

/// What [`WorkspaceLimiter::enforce`] did.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum WorkspaceVerdict {
    /// The command stays inside: unchanged.
    Passed,
    /// Scaled back to this fraction of the step, per mille (1..=999).
    Scaled(u16),
    /// Held at the current angles (no fraction of the step stays inside, or it would go
    /// further out).
    Held,
    /// The arm is outside already and the command does not go further out: passed.
    Recovering,
    /// The command is not finite: held.
    NonFinite,
    /// The current angles are not finite (see the module doc).
    BadState,
}

/// The result of [`WorkspaceLimiter::enforce`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WorkspaceOutcome {
    /// The command to use, rad.
    pub command: [f64; MAX_JOINTS],
    /// What happened.
    pub verdict: WorkspaceVerdict,
    /// Violation at the current angles, m (0 inside, NaN when not finite).
    pub current_violation: f64,
    /// Violation at the returned command, m.
    pub command_violation: f64,
    /// Whether the violation at the current angles is above the tolerance (or not finite).
    unkeepable: bool,
}

impl WorkspaceOutcome {
    /// The arm is outside by more than [`WorkspaceConfig::unkeepable_violation`] (or its state
    /// is not finite): the limit could not be kept, an `EStopSource::SafetyLimit` condition.
    pub fn unkeepable(&self) -> bool {
        self.unkeepable
    }
}

/// What the limiter did, counted since start.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct WorkspaceCounters {
    /// Commands scaled back.
    pub scaled: u64,
    /// Commands held.
    pub held: u64,
    /// Commands passed while outside (moving back in).
    pub recovering: u64,
    /// Non-finite commands held.
    pub non_finite: u64,
    /// Calls with non-finite current angles.
    pub bad_state: u64,
}

/// Keeps one arm's checked points in the workspace (see the module doc).
#[derive(Debug, Clone)]
pub struct WorkspaceLimiter {
    /// The arm's kinematics (robot frame).
    kin: ArmKinematics,
    /// Settings.
    config: WorkspaceConfig,
    /// Counters.
    counters: WorkspaceCounters,
}

impl WorkspaceLimiter {
    /// A limiter for `kin` with `config`, after checking it.
    pub fn new(kin: ArmKinematics, config: WorkspaceConfig) -> Result<Self, WorkspaceError> {
        let b = &config.bounds;
        for axis in 0..3 {
            let (min, max) = (b.min[axis], b.max[axis]);
            if !(min.is_finite() && max.is_finite() && min <= max) {
                return Err(WorkspaceError::Bounds { axis, min, max });
            }
        }
        if !config.table_z.is_finite() {
            return Err(WorkspaceError::Length("table_z"));
        }
        for (name, v) in [
            ("table_clearance", config.table_clearance),
            ("unkeepable_violation", config.unkeepable_violation),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(WorkspaceError::Length(name));
            }
        }
        if !(1..=30).contains(&config.search_steps) {
            return Err(WorkspaceError::Steps(config.search_steps));
        }
        Ok(Self {
            kin,
            config,
            counters: WorkspaceCounters::default(),
        })
    }

    /// Counters.
    pub fn counters(&self) -> &WorkspaceCounters {
        &self.counters
    }

    /// The settings.
    pub fn config(&self) -> &WorkspaceConfig {
        &self.config
    }

    /// How far (m) the worst checked point at `q` (rad) is outside the workspace: 0 inside, NaN
    /// when `q` is not finite. Real-time safe.
    pub fn violation(&self, q: &[f64; MAX_JOINTS]) -> f64 {
        let w = self.excess(q);
        if w.is_nan() { w } else { w.max(0.0) }
    }

    /// The signed excess of the worst checked point at `q`, m: positive outside, negative inside
    /// (minus the distance of the point nearest to a limit), NaN when not finite.
    fn excess(&self, q: &[f64; MAX_JOINTS]) -> f64 {
        let c = &self.config;
        let floor = c.table_z + c.table_clearance;
        let excess = |p: &Vector3<f64>| {
            let box_excess = c.bounds.excess(p);
            let below_table = floor - p.z;
            if below_table.is_nan() {
                f64::NAN
            } else {
                box_excess.max(below_table)
            }
        };
        let n = self.kin.joints();
        if c.first_point >= n {
            return excess(&self.kin.forward(&q[..n]).translation.vector);
        }
        let mut pts = [Vector3::zeros(); MAX_POINTS];
        let count = chain_points(&self.kin, q, &mut pts);
        let mut w = f64::NEG_INFINITY;
        for p in &pts[c.first_point..count] {
            let e = excess(p);
            if e.is_nan() {
                return f64::NAN;
            }
            w = w.max(e);
        }
        w
    }

    /// The command that keeps the arm in the workspace: `desired` (rad), scaled back toward
    /// `current` (rad: where the arm is, or was last commanded) or held (see the module doc).
    /// Real-time safe.
    pub fn enforce(
        &mut self,
        current: &[f64; MAX_JOINTS],
        desired: &[f64; MAX_JOINTS],
    ) -> WorkspaceOutcome {
        let n = self.kin.joints();
        let finite = |q: &[f64; MAX_JOINTS]| q[..n].iter().all(|v| v.is_finite());
        let v_cur = self.violation(current);
        let tol = self.config.unkeepable_violation;
        let outcome = |command, verdict, v_cmd, unkeepable| WorkspaceOutcome {
            command,
            verdict,
            current_violation: v_cur,
            command_violation: v_cmd,
            unkeepable,
        };
        let unkeepable = v_cur.is_nan() || v_cur > tol;
        if !finite(desired) {
            self.counters.non_finite += 1;
            return outcome(*current, WorkspaceVerdict::NonFinite, v_cur, unkeepable);
        }
        let v_des = self.violation(desired);
        if !finite(current) {
            self.counters.bad_state += 1;
            return if v_des == 0.0 {
                outcome(*desired, WorkspaceVerdict::BadState, v_des, true)
            } else {
                outcome(*current, WorkspaceVerdict::BadState, v_cur, true)
            };
        }
        if v_des == 0.0 {
            return outcome(*desired, WorkspaceVerdict::Passed, v_des, unkeepable);
        }
        if v_cur > 0.0 {
            // Outside already: only moves that do not go further out.
            return if v_des <= v_cur {
                self.counters.recovering += 1;
                outcome(*desired, WorkspaceVerdict::Recovering, v_des, unkeepable)
            } else {
                self.counters.held += 1;
                outcome(*current, WorkspaceVerdict::Held, v_cur, unkeepable)
            };
        }
        // Inside now, outside at the command: bisect for the farthest fraction inside.
        let at = |s: f64| {
            let mut q = *current;
            for ((qj, c), d) in q.iter_mut().zip(current).zip(desired).take(n) {
                *qj = c + s * (d - c);
            }
            q
        };
        // Bracket [lo, hi]: excess(lo) <= 0 (inside), excess(hi) > 0 (outside). `w_lo`, `w_hi`
        // are the excesses the secant uses (Illinois halves a stale end's); `e_lo` is the true
        // excess at `lo`.
        let (mut lo, mut hi) = (0.0f64, 1.0f64);
        let mut e_lo = self.excess(current);
        let (mut w_lo, mut w_hi) = (e_lo, self.excess(desired));
        let mut last_side = 0i8;
        for _ in 0..self.config.search_steps {
            if -e_lo <= BOUNDARY_TOLERANCE {
                break;
            }
            // False position: where the secant through the bracket's ends crosses zero.
            let secant = lo + (hi - lo) * w_lo / (w_lo - w_hi);
            let s = if secant > lo && secant < hi {
                secant
            } else {
                0.5 * (lo + hi)
            };
            let e = self.excess(&at(s));
            if e <= 0.0 {
                lo = s;
                e_lo = e;
                w_lo = e;
                // Illinois: the same end moved twice, halve the other end's weight.
                if last_side == 1 {
                    w_hi *= 0.5;
                }
                last_side = 1;
            } else {
                // Outside, or NaN (never taken as inside).
                hi = s;
                if !e.is_nan() {
                    w_hi = e;
                }
                if last_side == -1 {
                    w_lo *= 0.5;
                }
                last_side = -1;
            }
        }
        let permille = (lo * 1000.0).floor() as u16;
        if permille == 0 {
            self.counters.held += 1;
            outcome(*current, WorkspaceVerdict::Held, v_cur, unkeepable)
        } else {
            self.counters.scaled += 1;
            let q = at(lo);
            outcome(q, WorkspaceVerdict::Scaled(permille), 0.0, unkeepable)
        }
    }
}
