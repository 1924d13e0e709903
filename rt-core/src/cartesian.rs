//! The Cartesian checks of a whole servo command (both arms, all axes), with one verb,
//! [`CartesianGuard::enforce`]: each arm's [`WorkspaceLimiter`] (box and table), then the
//! [`ArmDistanceGuard`] between the two arms, on the forward kinematics of the command
//! (fixed-size types). A command that would leave the workspace is scaled back toward the
//! current one or held; one that would bring the arms closer than the minimum is held (both
//! arms keep the current joint angles; grippers are not affected). The outcome says whether the
//! limits can still be kept (an arm already outside by more than the workspace tolerance, or
//! capsules that intersect: an `EStopSource::SafetyLimit` condition).
//!
//! Axis layout: as the controller's, arm by arm, the arm's joints then its gripper
//! ([`ArmAxes`]). Units: rad, m.
//!
//! **Real-time safety**: [`CartesianGuard::enforce`] and [`CartesianGuard::check`] are real-time
//! safe (no allocation, no locks, bounded: at most two workspace searches and two clearance
//! evaluations). [`CartesianGuard::new`] validates the settings.

use crate::capacity::{MAX_ARMS, MAX_AXES};
use crate::safety::arm_distance::{
    ArmDistanceConfig, ArmDistanceError, ArmDistanceGuard, ArmDistanceVerdict,
};
use crate::safety::workspace::{
    WorkspaceConfig, WorkspaceError, WorkspaceLimiter, WorkspaceVerdict,
};
use vca_robot::kinematics::{ArmKinematics, MAX_JOINTS};

/// Where one arm's axes are in the controller's axis vector.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ArmAxes {
    /// Index of the arm's first joint.
    pub first: usize,
    /// Joints of the arm (its gripper is at `first + joints`).
    pub joints: usize,
}

impl ArmAxes {
    /// The arm's joint angles out of a command vector (the rest zero).
    pub fn joints_of(&self, q: &[f64; MAX_AXES]) -> [f64; MAX_JOINTS] {
        let mut out = [0.0; MAX_JOINTS];
        let n = self.joints.min(MAX_JOINTS);
        out[..n].copy_from_slice(&q[self.first..self.first + n]);
        out
    }

    /// Writes the arm's joint angles back into a command vector.
    pub fn write(&self, joints: &[f64; MAX_JOINTS], q: &mut [f64; MAX_AXES]) {
        let n = self.joints.min(MAX_JOINTS);
        q[self.first..self.first + n].copy_from_slice(&joints[..n]);
    }
}

/// Invalid settings of a [`CartesianGuard`].
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CartesianError {
    /// More arms than [`MAX_ARMS`], or an arm's axes beyond [`MAX_AXES`].
    #[error("arm layout: {0}")]
    Layout(String),
    /// The workspace settings.
    #[error(transparent)]
    Workspace(#[from] WorkspaceError),
    /// The arm-distance settings.
    #[error(transparent)]
    ArmDistance(#[from] ArmDistanceError),
}

/// What [`CartesianGuard::enforce`] did to one command.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CartesianOutcome {
    /// The command to use, rad (grippers unchanged).
    pub command: [f64; MAX_AXES],
    /// Some arm's command was scaled back or held for the workspace or the table.
    pub workspace_held: bool,
    /// The command was held for the minimum distance between the arms.
    pub distance_held: bool,
    /// A limit cannot be kept at the current angles (outside already, capsules intersecting,
    /// or a non-finite state).
    pub unkeepable: bool,
    /// Worst workspace violation at the current angles over the arms, m (0 inside).
    pub workspace_violation: f64,
    /// Clearance between the arms' capsules at the returned command, m (infinite with fewer
    /// than two arms or no distance check).
    pub clearance: f64,
}

/// Workspace, table and arm-distance checks of the whole command (see the module doc).
#[derive(Debug, Clone)]
pub struct CartesianGuard {
    arms: [Option<ArmAxes>; MAX_ARMS],
    workspace: [Option<WorkspaceLimiter>; MAX_ARMS],
    distance: Option<ArmDistanceGuard>,
    /// A handover is in progress (the smaller handover minimum applies to the wrists).
    handover: bool,
}

impl CartesianGuard {
    /// No Cartesian checks (every command passes). Real-time safe.
    pub fn disabled() -> Self {
        Self {
            arms: [None, None],
            workspace: [None, None],
            distance: None,
            handover: false,
        }
    }

    /// Checks for `arms` (kinematics in the robot frame, and where their axes are): the
    /// workspace `workspace` for each arm (if given), and with two arms the minimum distance
    /// `distance` (if given).
    pub fn new(
        arms: &[(ArmKinematics, ArmAxes)],
        workspace: Option<WorkspaceConfig>,
        distance: Option<ArmDistanceConfig>,
    ) -> Result<Self, CartesianError> {
        if arms.len() > MAX_ARMS {
            return Err(CartesianError::Layout(format!(
                "{} arms, at most {MAX_ARMS}",
                arms.len()
            )));
        }
        let mut g = Self::disabled();
        for (i, (kin, axes)) in arms.iter().enumerate() {
            if axes.joints != kin.joints() || axes.first + axes.joints >= MAX_AXES {
                return Err(CartesianError::Layout(format!(
                    "arm {i}: {} joints from axis {} for a chain of {}",
                    axes.joints,
                    axes.first,
                    kin.joints()
                )));
            }
            g.arms[i] = Some(*axes);
            if let Some(w) = workspace {
                g.workspace[i] = Some(WorkspaceLimiter::new(kin.clone(), w)?);
            }
        }
        if let (Some(d), [(k0, _), (k1, _)]) = (distance, arms) {
            g.distance = Some(ArmDistanceGuard::new([k0.clone(), k1.clone()], d)?);
        }
        Ok(g)
    }

    /// Flags a handover: the smaller handover minimum applies to the pairs of capsules that
    /// involve a wrist or tool segment (see [`crate::safety::arm_distance`]); the workspace and
    /// every other pair are unchanged. The controller sets it every tick from the flag of the
    /// chunk being executed ([`vca_protocol::msg::ActionChunk::handover`]). Real-time safe.
    pub fn set_handover(&mut self, handover: bool) {
        self.handover = handover;
    }

    /// Whether the pose `q` (rad) is inside every workspace and the arms are clear of each
    /// other: the check of a configured pose (home) at start-up. Returns the worst workspace
    /// violation (m) and the arms' clearance margin (m, negative: too close).
    pub fn check(&self, q: &[f64; MAX_AXES]) -> (f64, f64) {
        let mut violation = 0.0f64;
        for (axes, ws) in self.arms.iter().zip(&self.workspace) {
            if let (Some(a), Some(w)) = (axes, ws) {
                violation = violation.max(w.violation(&a.joints_of(q)));
            }
        }
        let margin = match (&self.distance, self.arms) {
            (Some(d), [Some(a), Some(b)]) => {
                d.clearance(&[a.joints_of(q), b.joints_of(q)], self.handover)
                    .margin
            }
            _ => f64::INFINITY,
        };
        (violation, margin)
    }

    /// The command that keeps the workspace and the arms' distance: `desired` (rad), changed
    /// where it would not (see the module doc); `current` is where the arms are commanded now.
    /// Real-time safe.
    pub fn enforce(
        &mut self,
        current: &[f64; MAX_AXES],
        desired: &[f64; MAX_AXES],
    ) -> CartesianOutcome {
        let mut out = CartesianOutcome {
            command: *desired,
            workspace_held: false,
            distance_held: false,
            unkeepable: false,
            workspace_violation: 0.0,
            clearance: f64::INFINITY,
        };
        for (axes, ws) in self.arms.iter().zip(self.workspace.iter_mut()) {
            let (Some(a), Some(w)) = (axes, ws) else {
                continue;
            };
            let o = w.enforce(&a.joints_of(current), &a.joints_of(&out.command));
            a.write(&o.command, &mut out.command);
            out.unkeepable |= o.unkeepable();
            out.workspace_violation = out.workspace_violation.max(o.current_violation);
            if matches!(
                o.verdict,
                WorkspaceVerdict::Scaled(_)
                    | WorkspaceVerdict::Held
                    | WorkspaceVerdict::NonFinite
                    | WorkspaceVerdict::BadState
            ) {
                out.workspace_held = true;
            }
        }
        if let (Some(d), [Some(a), Some(b)]) = (self.distance.as_mut(), self.arms) {
            let cur = [a.joints_of(current), b.joints_of(current)];
            let des = [a.joints_of(&out.command), b.joints_of(&out.command)];
            let o = d.enforce(&cur, &des, self.handover);
            a.write(&o.command[0], &mut out.command);
            b.write(&o.command[1], &mut out.command);
            out.unkeepable |= o.unkeepable();
            out.distance_held = !matches!(o.verdict, ArmDistanceVerdict::Passed);
            out.clearance = if out.distance_held {
                o.current.clearance
            } else {
                o.desired.clearance
            };
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use vca_robot::config::RobotConfig;

    fn guard() -> (CartesianGuard, [f64; MAX_AXES]) {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/robot.toml");
        let cfg = RobotConfig::load(&path).unwrap();
        let arms: Vec<(ArmKinematics, ArmAxes)> = cfg
            .arms
            .iter()
            .enumerate()
            .map(|(i, a)| {
                (
                    ArmKinematics::from_config(&cfg, a).unwrap(),
                    ArmAxes {
                        first: i * 7,
                        joints: 6,
                    },
                )
            })
            .collect();
        let g = CartesianGuard::new(
            &arms,
            Some(WorkspaceConfig::from_settings(&cfg.safety)),
            Some(ArmDistanceConfig::from_settings(&cfg.safety)),
        )
        .unwrap();
        let mut home = [0.0; MAX_AXES];
        for (h, q) in home
            .iter_mut()
            .zip(cfg.arms.iter().flat_map(|a| a.home.iter()))
        {
            *h = *q;
        }
        (g, home)
    }

    #[test]
    fn inside_passes_outside_is_scaled_back_and_far_outside_cannot_be_kept() {
        let (mut g, home) = guard();
        assert_eq!(g.check(&home).0, 0.0);
        let o = g.enforce(&home, &home);
        assert_eq!(o.command, home);
        assert!(!o.workspace_held && !o.distance_held && !o.unkeepable);
        // The left shoulder lift far down: below the table.
        let mut down = home;
        down[1] += 1.2;
        if g.check(&down).0 == 0.0 {
            down[1] -= 2.4;
        }
        assert!(g.check(&down).0 > 0.0);
        let o = g.enforce(&home, &down);
        assert!(o.workspace_held);
        assert_eq!(g.check(&o.command).0, 0.0, "the command stays inside");
        assert_ne!(o.command, home, "scaled back, not only held");
        assert_eq!(o.command[7..], home[7..], "the other arm untouched");
        // Commanded from far outside: a limit that cannot be kept any more.
        let o = g.enforce(&down, &down);
        assert!(o.unkeepable);
        // Non-finite commands are held.
        let mut bad = home;
        bad[3] = f64::NAN;
        let o = g.enforce(&home, &bad);
        assert_eq!(o.command[..7], home[..7]);
        assert!(o.workspace_held);
    }

    #[test]
    fn without_settings_every_command_passes() {
        let mut g = CartesianGuard::disabled();
        let mut q = [0.0; MAX_AXES];
        q[1] = 3.0;
        let o = g.enforce(&[0.0; MAX_AXES], &q);
        assert_eq!(o.command, q);
        assert!(!o.workspace_held && !o.unkeepable);
    }
}
