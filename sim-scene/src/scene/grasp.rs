//! Kinematic grasping rules: when a closing gripper takes an object, when it lets go, and where
//! a released object lands.
//!
//! - **Grasp**: during a step in which the finger gap shrinks from `prev_gap` to `gap`, an
//!   object is taken when the gap passes its width `w` across the fingers
//!   (`prev_gap >= w - slack` and `gap <= w + slack`) while its centre lies between the fingers
//!   in the tool-centre-point frame (across the gap: within the free play `(prev_gap - w) / 2`
//!   plus `lateral`; along the finger width: within `lateral`; along the fingers: within
//!   `depth`). A gripper that closes past an object without surrounding it takes nothing;
//!   of several objects it surrounds in one step (packed rings), it takes the one whose centre
//!   is nearest the tool centre point.
//! - **Hold**: the object keeps its pose relative to the holding tool; the fingers rest on it
//!   (drawn `w` apart however far the drive closes).
//! - **Release**: when the commanded gap opens beyond `w + release_margin`, the object drops
//!   straight down: into a bin whose inside is under its centre, onto the rod when it is a ring
//!   whose hole is over the rod, otherwise onto the table; it keeps only its rotation about the
//!   vertical.
//! - **Handover**: an arm whose closing gripper surrounds an object the other arm holds takes
//!   it over; the first arm opening afterwards releases nothing.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

use super::objects::{Bin, Object, Place, Rod};

/// Tolerances of the grasp rules, m.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GraspTolerance {
    /// Off-centre play across and beside the fingers, m.
    pub lateral: f64,
    /// Off-centre play along the fingers, m.
    pub depth: f64,
    /// How far the gap may be from the object's width when it passes it, m.
    pub slack: f64,
    /// Opening beyond the width that releases the object, m.
    pub release_margin: f64,
}

impl Default for GraspTolerance {
    fn default() -> Self {
        GraspTolerance {
            lateral: 0.02,
            depth: 0.025,
            slack: 0.006,
            release_margin: 0.008,
        }
    }
}

/// Width of `obj` across the fingers of a gripper at `tcp` (its y axis), m.
pub fn width_across(tcp: &Isometry3<f64>, obj: &Object) -> f64 {
    obj.shape
        .extent_along(&obj.pose.rotation, &(tcp.rotation * Vector3::y()))
}

/// Whether a gripper at `tcp` closing from `prev_gap` to `gap` (m) takes `obj`.
pub fn takes(
    tcp: &Isometry3<f64>,
    prev_gap: f64,
    gap: f64,
    obj: &Object,
    tol: &GraspTolerance,
) -> bool {
    if gap >= prev_gap {
        return false;
    }
    let w = width_across(tcp, obj);
    if prev_gap < w - tol.slack || gap > w + tol.slack {
        return false;
    }
    let p = tcp.inverse_transform_point(&obj.center());
    let play = ((prev_gap - w) / 2.0).max(0.0);
    p.y.abs() <= play + tol.lateral && p.x.abs() <= tol.lateral && p.z.abs() <= tol.depth
}

/// Whether a commanded gap `gap` (m) lets go of an object `width` wide.
pub fn releases(gap: f64, width: f64, tol: &GraspTolerance) -> bool {
    gap > width + tol.release_margin
}

/// Where `obj`, let go at its current pose, comes to rest: the place and the pose.
pub fn landing(obj: &Object, bins: &[Bin], rod: Option<&Rod>) -> (Place, Isometry3<f64>) {
    let c = obj.center();
    let upright = |z: f64| {
        Isometry3::from_parts(
            Translation3::new(c.x, c.y, z),
            UnitQuaternion::from_euler_angles(0.0, 0.0, obj.yaw()),
        )
    };
    let h = obj.shape.height();
    if let Some((i, bin)) = bins
        .iter()
        .enumerate()
        .find(|(_, b)| b.contains_xy(c.x, c.y))
    {
        return (Place::InBin(i), upright(bin.wall + h / 2.0));
    }
    if let Some(rod) = rod {
        let hole = obj.shape.hole_radius();
        let d = ((c.x - rod.center[0]).powi(2) + (c.y - rod.center[1]).powi(2)).sqrt();
        if hole > rod.radius && d < hole - rod.radius {
            // Threaded on the rod: it slides down to the table, centred on the rod.
            let pose = Isometry3::from_parts(
                Translation3::new(rod.center[0], rod.center[1], h / 2.0),
                UnitQuaternion::from_euler_angles(0.0, 0.0, obj.yaw()),
            );
            return (Place::OnRod, pose);
        }
    }
    (Place::Table, upright(h / 2.0))
}
