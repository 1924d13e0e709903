//! The robot config's `[safety]` and `[teleop]` sections: every safety setting that is not a
//! per-joint limit or a watchdog timeout (those live with the joints and in `[watchdogs]`),
//! checked at start-up with the dotted name of the field that is wrong. rt-core turns them into
//! the settings of its workspace and arm-distance checks.
//!
//! ```toml
//! [safety]
//! contact_threshold_permille = 2000       # residual torque, per mille of rated (slow joints)
//! workspace_min = [-1.2, -1.2, -0.05]     # box every checked point stays in, robot frame, m
//! workspace_max = [1.2, 1.2, 1.6]
//! table_z = 0.0                           # table plane height, m
//! table_clearance = 0.02                  # smallest height above it, m
//! min_arm_distance = 0.05                 # smallest clearance between the arms' capsules, m
//! handover_min_arm_distance = 0.01        # ... during a handover (wrists and tools), m
//! capsule_radius = [0.08, 0.06, 0.05, 0.045, 0.045, 0.04]   # per segment, base to tool, m
//!
//! [teleop]
//! start_in_teleop = false                 # follow the master arm instead of chunks at start
//! masters = ["gello_left.toml", "gello_right.toml"]  # GELLO calibrations, one per arm
//! max_sample_age_ms = 100                 # older master-arm samples are not followed (hold)
//! ```
//!
//! Units: m, per mille of rated torque, ms.

use serde::Deserialize;

use crate::kinematics::MAX_JOINTS;

/// The `[safety]` section (defaults in the module doc).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SafetySettings {
    /// Contact threshold of a slowly moving joint: |measured - expected torque|, per mille of
    /// rated (twice that above 0.2 rad/s), > 0.
    #[serde(default = "default_contact")]
    pub contact_threshold_permille: f64,
    /// Lowest x, y, z of the workspace box, robot frame, m.
    #[serde(default = "default_ws_min")]
    pub workspace_min: [f64; 3],
    /// Highest x, y, z of the workspace box, robot frame, m.
    #[serde(default = "default_ws_max")]
    pub workspace_max: [f64; 3],
    /// Height of the table plane, robot frame z, m.
    #[serde(default)]
    pub table_z: f64,
    /// Smallest height of the checked points (elbow to tool) above the table, m, >= 0.
    #[serde(default = "default_table_clearance")]
    pub table_clearance: f64,
    /// Smallest clearance between the capsules of the two arms, m, >= 0.
    #[serde(default = "default_min_distance")]
    pub min_arm_distance: f64,
    /// Smallest clearance during a handover, for the wrist and tool segments, m, in
    /// `[0, min_arm_distance]`.
    #[serde(default = "default_handover_distance")]
    pub handover_min_arm_distance: f64,
    /// Capsule radius of each arm segment (segment `i` from joint `i`'s origin to the next, the
    /// last one to the tool point), m, >= 0: one per joint, the same for both arms.
    #[serde(default = "default_radii")]
    pub capsule_radius: Vec<f64>,
}

fn default_contact() -> f64 {
    2000.0
}
fn default_ws_min() -> [f64; 3] {
    [-1.2, -1.2, -0.05]
}
fn default_ws_max() -> [f64; 3] {
    [1.2, 1.2, 1.6]
}
fn default_table_clearance() -> f64 {
    0.02
}
fn default_min_distance() -> f64 {
    0.05
}
fn default_handover_distance() -> f64 {
    0.01
}
fn default_radii() -> Vec<f64> {
    vec![0.08, 0.06, 0.05, 0.045, 0.045, 0.04]
}

impl Default for SafetySettings {
    fn default() -> Self {
        Self {
            contact_threshold_permille: default_contact(),
            workspace_min: default_ws_min(),
            workspace_max: default_ws_max(),
            table_z: 0.0,
            table_clearance: default_table_clearance(),
            min_arm_distance: default_min_distance(),
            handover_min_arm_distance: default_handover_distance(),
            capsule_radius: default_radii(),
        }
    }
}

impl SafetySettings {
    /// Checks the section for arms of `joints` joints each; `Err((field, message))` names the
    /// field (`safety.<name>`).
    pub fn check(&self, joints: &[usize]) -> Result<(), (String, String)> {
        let f = |name: &str| format!("safety.{name}");
        let c = self.contact_threshold_permille;
        if !(c.is_finite() && c > 0.0 && c <= 10_000.0) {
            return Err((
                f("contact_threshold_permille"),
                format!("{c} must be in (0, 10000] per mille"),
            ));
        }
        for k in 0..3 {
            let (lo, hi) = (self.workspace_min[k], self.workspace_max[k]);
            if !(lo.is_finite() && hi.is_finite() && lo < hi) {
                return Err((
                    f("workspace_max"),
                    format!(
                        "axis {}: [{lo}, {hi}] m is inverted, empty or not finite",
                        ["x", "y", "z"][k]
                    ),
                ));
            }
        }
        if !self.table_z.is_finite() {
            return Err((f("table_z"), "must be finite".into()));
        }
        for (name, v) in [
            ("table_clearance", self.table_clearance),
            ("min_arm_distance", self.min_arm_distance),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err((f(name), format!("{v} m must be finite and >= 0")));
            }
        }
        if self.table_z + self.table_clearance >= self.workspace_max[2] {
            return Err((
                f("table_z"),
                format!(
                    "the table ({} m + {} m clearance) leaves no room below workspace_max z = {} m",
                    self.table_z, self.table_clearance, self.workspace_max[2]
                ),
            ));
        }
        let h = self.handover_min_arm_distance;
        if !(h.is_finite() && h >= 0.0 && h <= self.min_arm_distance) {
            return Err((
                f("handover_min_arm_distance"),
                format!(
                    "{h} m must be in [0, min_arm_distance = {}]",
                    self.min_arm_distance
                ),
            ));
        }
        if let Some(&n) = joints.iter().max() {
            if self.capsule_radius.len() < n {
                return Err((
                    f("capsule_radius"),
                    format!(
                        "{} radii; needs one per joint ({n})",
                        self.capsule_radius.len()
                    ),
                ));
            }
        }
        if self.capsule_radius.len() > MAX_JOINTS {
            return Err((
                f("capsule_radius"),
                format!("more than {MAX_JOINTS} segments"),
            ));
        }
        for (i, &r) in self.capsule_radius.iter().enumerate() {
            if !(r.is_finite() && (0.0..1.0).contains(&r)) {
                return Err((
                    format!("safety.capsule_radius[{i}]"),
                    format!("{r} m must be in [0, 1)"),
                ));
            }
        }
        Ok(())
    }
}

/// The `[teleop]` section.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TeleopSettings {
    /// Follow the master arm (instead of chunks) from start-up; `OperatorCommand`s
    /// `FollowTeleop` / `FollowPolicy` switch at run time.
    #[serde(default)]
    pub start_in_teleop: bool,
    /// A master-arm sample older than this is not followed (the arm holds), ms, > 0.
    #[serde(default = "default_teleop_age")]
    pub max_sample_age_ms: u32,
    /// The master arms: one GELLO calibration file (`vca-gello calibrate`) per robot arm, in
    /// the robot config's arm order; relative paths are resolved against the config file's
    /// folder by [`crate::config::RobotConfig::parse`]. Empty: no master arms (no teleop).
    #[serde(default)]
    pub masters: Vec<std::path::PathBuf>,
}

fn default_teleop_age() -> u32 {
    100
}

impl Default for TeleopSettings {
    fn default() -> Self {
        Self {
            start_in_teleop: false,
            max_sample_age_ms: default_teleop_age(),
            masters: Vec::new(),
        }
    }
}

impl TeleopSettings {
    /// Checks the section; `Err((field, message))`.
    pub fn check(&self) -> Result<(), (String, String)> {
        if self.max_sample_age_ms == 0 || self.max_sample_age_ms > 10_000 {
            return Err((
                "teleop.max_sample_age_ms".into(),
                format!("{} ms must be in 1..=10000", self.max_sample_age_ms),
            ));
        }
        Ok(())
    }
}
