//! [`Dropped`]: why the timesteps of an indexed folder that are not samples were left out,
//! counted by reason, so that "no training sample" can say why and what to change.

use std::collections::BTreeSet;
use std::fmt;

/// The timesteps of a [`super::Dataset`] that are no sample, by reason, and the facts that
/// explain them (what the episodes record). A timestep may count under several cameras.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Dropped {
    /// Timesteps in all (every `Proprio` of every loaded episode).
    pub timesteps: usize,
    /// `Proprio` messages with no `Action` of the same `t_obs` (nothing was commanded).
    pub no_action: usize,
    /// Idle timesteps left out ([`super::DatasetOptions::keep_idle`] false).
    pub idle: usize,
    /// Per configured camera (in [`super::DatasetOptions::cameras`] order): timesteps with no
    /// frame of it within [`super::DatasetOptions::max_image_age_ns`].
    pub no_frame: Vec<usize>,
    /// Per configured camera: episodes that record no frame of it at all.
    pub episodes_without_camera: Vec<usize>,
    /// Per masked view (in [`super::DatasetOptions::masked_views`] order): episodes where the
    /// selected class is present in none of its masks (its samples then have empty masks).
    pub episodes_without_class: Vec<usize>,
    /// The cameras the episodes record (the names after `camera/`).
    pub recorded_cameras: BTreeSet<String>,
    /// Episodes loaded.
    pub episodes: usize,
    /// The configured cameras, masked views, class and frame age (ns), for the message.
    pub cameras: Vec<String>,
    /// See [`Dropped::cameras`].
    pub masked_views: Vec<String>,
    /// See [`Dropped::cameras`].
    pub mask_class: u8,
    /// See [`Dropped::cameras`].
    pub max_image_age_ns: u64,
}

impl Dropped {
    /// Whether any timestep was dropped or any masked view lacks the class somewhere.
    pub fn any(&self) -> bool {
        self.no_action > 0
            || self.idle > 0
            || self.no_frame.iter().any(|&n| n > 0)
            || self.episodes_without_class.iter().any(|&n| n > 0)
    }
}

/// One reason per `; `-separated clause, each with its count and the change that would
/// keep those timesteps, e.g. `1200 of 1200 timesteps have no frame of camera overhead
/// within 200 ms (no episode records it; they record head, wrist_left: name the model's
/// cameras as recorded)`.
impl fmt::Display for Dropped {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let mut clauses = Vec::new();
        let recorded = if self.recorded_cameras.is_empty() {
            "no camera".to_owned()
        } else {
            self.recorded_cameras
                .iter()
                .cloned()
                .collect::<Vec<_>>()
                .join(", ")
        };
        let ms = self.max_image_age_ns as f64 / 1e6;
        for (c, &n) in self.no_frame.iter().enumerate() {
            if n == 0 {
                continue;
            }
            let name = &self.cameras[c];
            let without = self.episodes_without_camera[c];
            let fix = if without == self.episodes {
                format!(
                    "no episode records it; they record {recorded}: name the model's cameras \
                     as recorded"
                )
            } else if without > 0 {
                format!(
                    "{without} of {} episodes record none of it; the others' frames are older \
                     than that: allow older frames or record the camera throughout",
                    self.episodes
                )
            } else {
                "its frames are older than that: allow older frames (e.g. vca-train \
                 --max-image-age-ms) or record the camera at a higher rate"
                    .to_owned()
            };
            clauses.push(format!(
                "{n} of {} timesteps have no frame of camera {name} within {ms} ms ({fix})",
                self.timesteps
            ));
        }
        if self.no_action > 0 {
            clauses.push(format!(
                "{} of {} timesteps have no commanded Action of the same t_obs (record the \
                 action topic with the proprio)",
                self.no_action, self.timesteps
            ));
        }
        if self.idle > 0 {
            clauses.push(format!(
                "{} idle timesteps left out (keep them: keep_idle, vca-train --keep-idle)",
                self.idle
            ));
        }
        for (v, &n) in self.episodes_without_class.iter().enumerate() {
            if n > 0 {
                clauses.push(format!(
                    "{n} of {} episodes have no mask of class {} in view {} (their masks are \
                     empty: choose the recorded class, vca-train --mask-class)",
                    self.episodes, self.mask_class, self.masked_views[v]
                ));
            }
        }
        if clauses.is_empty() {
            write!(f, "no timestep dropped")
        } else {
            write!(f, "{}", clauses.join("; "))
        }
    }
}
