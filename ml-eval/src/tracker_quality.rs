//! How good the tracker's masks are where the policy uses them: on unseen seeded scenes the
//! scripted expert does the task while the tracker, prompted with the click, follows the
//! target; every tracked frame's mask, at the policy's mask resolution (the head mask the
//! policy is fed, as [`crate::tracker_masks`] brings it there), is compared with the
//! simulator's ground truth rendered at that resolution.
//!
//! Per frame: J (the IoU; 1 when both masks are empty, DAVIS's convention) and F (the boundary
//! F-measure, boundaries matched within one pixel). Frames are also sorted by what happens to
//! the target: held in a gripper, after a handover, occluded (less than half the pixels it
//! showed when clicked). A sequence's first frame with J below 0.5 is where it is lost.

use serde::Serialize;
use vca_robot::config::RobotConfig;
use vca_sim_scene::eval::Condition;
use vca_sim_scene::scene::SceneEvent;
use vca_sim_scene::service::Renderer;

use crate::tracker_clips::{ClipError, ExpertEpisode};
use crate::tracker_masks::TrackerMasks;

/// What sequences to measure on.
#[derive(Debug, Clone, PartialEq)]
pub struct QualitySpec {
    /// The task and visual variant.
    pub condition: Condition,
    /// The policy's head mask, pixels (width, height).
    pub mask_size: (u32, u32),
    /// The longest sequence, simulated seconds.
    pub time_limit_s: f64,
}

/// One tracked frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct FrameQuality {
    /// Policy tick since the click.
    pub tick: u64,
    /// IoU with the ground truth (1 when both are empty).
    pub j: f64,
    /// Boundary F-measure (1 when both are empty).
    pub f: f64,
    /// Ground-truth pixels at the mask resolution.
    pub visible: usize,
    /// The target is in a gripper.
    pub held: bool,
    /// The target has been handed over.
    pub after_handover: bool,
    /// The target shows less than half the pixels it showed when clicked.
    pub occluded: bool,
}

/// One sequence.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SequenceQuality {
    /// Scene seed.
    pub seed: u64,
    /// The clicked object.
    pub target: u16,
    /// Every tracked frame, in order.
    pub frames: Vec<FrameQuality>,
}

impl SequenceQuality {
    /// Mean J over the frames (0 without frames).
    pub fn mean_j(&self) -> f64 {
        mean(self.frames.iter().map(|f| f.j))
    }

    /// The tick of the first frame with J below 0.5, if any.
    pub fn first_lost(&self) -> Option<u64> {
        self.frames.iter().find(|f| f.j < 0.5).map(|f| f.tick)
    }
}

fn mean(values: impl Iterator<Item = f64>) -> f64 {
    let (sum, n) = values.fold((0.0, 0usize), |(s, n), v| (s + v, n + 1));
    if n == 0 { f64::NAN } else { sum / n as f64 }
}

/// Figures over sequences: means over sequences of their per-frame means (J&F as DAVIS), and
/// J over the frames of each kind.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct QualitySummary {
    /// Sequences measured.
    pub sequences: usize,
    /// Frames measured.
    pub frames: usize,
    /// Mean J (mIoU).
    pub j: f64,
    /// Mean F.
    pub f: f64,
    /// Mean J over frames with the target in a gripper (NaN: none).
    pub j_held: f64,
    /// Mean J over frames after a handover.
    pub j_after_handover: f64,
    /// Mean J over frames with the target occluded.
    pub j_occluded: f64,
    /// Sequences with a frame below J 0.5.
    pub lost: usize,
    /// The median tick of the first such frame (NaN: none lost).
    pub median_first_lost_tick: f64,
}

impl QualitySummary {
    /// The summary of `sequences`.
    pub fn of(sequences: &[SequenceQuality]) -> Self {
        let frames = || sequences.iter().flat_map(|s| s.frames.iter());
        let seq_mean = |g: fn(&FrameQuality) -> f64| {
            mean(
                sequences
                    .iter()
                    .filter(|s| !s.frames.is_empty())
                    .map(|s| mean(s.frames.iter().map(g))),
            )
        };
        let mut lost: Vec<u64> = sequences.iter().filter_map(|s| s.first_lost()).collect();
        lost.sort_unstable();
        let median = if lost.is_empty() {
            f64::NAN
        } else if lost.len() % 2 == 1 {
            lost[lost.len() / 2] as f64
        } else {
            (lost[lost.len() / 2 - 1] + lost[lost.len() / 2]) as f64 / 2.0
        };
        Self {
            sequences: sequences.len(),
            frames: frames().count(),
            j: seq_mean(|f| f.j),
            f: seq_mean(|f| f.f),
            j_held: mean(frames().filter(|f| f.held).map(|f| f.j)),
            j_after_handover: mean(frames().filter(|f| f.after_handover).map(|f| f.j)),
            j_occluded: mean(frames().filter(|f| f.occluded).map(|f| f.j)),
            lost: lost.len(),
            median_first_lost_tick: median,
        }
    }
}

/// Scene `seed` of `spec` with `masks` following the clicked target (see the
/// [module docs](self)). `masks` is prompted afresh, so one serves sequence after sequence.
pub fn sequence_quality(
    robot: &RobotConfig,
    spec: &QualitySpec,
    masks: &mut TrackerMasks,
    seed: u64,
) -> Result<SequenceQuality, ClipError> {
    let mut episode = ExpertEpisode::start(robot, spec.condition, spec.time_limit_s, seed)?;
    let target = episode.target;
    let view = masks.view().clone();
    let mut tracker_view = Renderer::new(&episode.sim.scene, Some((view.width, view.height)));
    let mut truth_view = Renderer::new(&episode.sim.scene, Some(spec.mask_size));
    let head = tracker_view.head();
    let (mw, mh) = (spec.mask_size.0 as usize, spec.mask_size.1 as usize);
    masks.on_reset();
    masks.on_prompt(target);
    let mut frames = Vec::new();
    let mut clicked_area = None;
    let (mut held, mut handed_over) = (false, false);
    let every = masks.every();
    while episode.running() {
        let tick = episode.tick();
        let sim = &mut episode.sim;
        for e in sim.take_events() {
            match e {
                SceneEvent::Grasped { object, .. } if object == target => held = true,
                SceneEvent::Released { object, .. } if object == target => held = false,
                SceneEvent::HandedOver { object, .. } if object == target => handed_over = true,
                _ => {}
            }
        }
        if tick % every == 0 {
            let frame = tracker_view.render(&mut sim.scene, head).clone();
            let mask = masks
                .mask(tick, &frame, mw, mh)
                .map_err(|e| ClipError::Tracker {
                    seed,
                    message: e.to_string(),
                })?;
            let area = frame.mask_of(target).iter().filter(|&&m| m != 0).count();
            let clicked = *clicked_area.get_or_insert(area);
            let truth = truth_view.render(&mut sim.scene, head).mask_of(target);
            frames.push(FrameQuality {
                tick,
                j: iou(&mask.data, &truth),
                f: boundary_f(&mask.data, &truth, mw, mh),
                visible: truth.iter().filter(|&&m| m != 0).count(),
                held,
                after_handover: handed_over,
                occluded: 2 * area < clicked,
            });
        }
        episode.advance();
    }
    Ok(SequenceQuality {
        seed,
        target,
        frames,
    })
}

/// IoU of two 0/1 masks of one size (1 when both are empty).
pub fn iou(a: &[u8], b: &[u8]) -> f64 {
    let (mut inter, mut union) = (0usize, 0usize);
    for (&x, &y) in a.iter().zip(b) {
        inter += usize::from(x != 0 && y != 0);
        union += usize::from(x != 0 || y != 0);
    }
    if union == 0 {
        1.0
    } else {
        inter as f64 / union as f64
    }
}

/// The boundary F-measure of mask `a` against `b` (`w x h`, 0/1): boundary pixels (on, with a
/// 4-neighbour off or outside) of each matched when a boundary pixel of the other lies within
/// one pixel (8-neighbourhood). 1 when both are empty, 0 when one is.
pub fn boundary_f(a: &[u8], b: &[u8], w: usize, h: usize) -> f64 {
    let (ba, bb) = (boundary(a, w, h), boundary(b, w, h));
    let (na, nb) = (
        ba.iter().filter(|&&v| v).count(),
        bb.iter().filter(|&&v| v).count(),
    );
    if na == 0 && nb == 0 {
        return 1.0;
    }
    if na == 0 || nb == 0 {
        return 0.0;
    }
    let near = |m: &[bool], i: usize| {
        let (x, y) = ((i % w) as i64, (i / w) as i64);
        (-1..=1).any(|dy| {
            (-1..=1).any(|dx| {
                let (u, v) = (x + dx, y + dy);
                u >= 0
                    && v >= 0
                    && (u as usize) < w
                    && (v as usize) < h
                    && m[v as usize * w + u as usize]
            })
        })
    };
    let hits = |from: &[bool], to: &[bool]| {
        from.iter()
            .enumerate()
            .filter(|&(i, &on)| on && near(to, i))
            .count()
    };
    let precision = hits(&ba, &bb) as f64 / na as f64;
    let recall = hits(&bb, &ba) as f64 / nb as f64;
    if precision + recall == 0.0 {
        0.0
    } else {
        2.0 * precision * recall / (precision + recall)
    }
}

fn boundary(m: &[u8], w: usize, h: usize) -> Vec<bool> {
    let on = |x: i64, y: i64| {
        x >= 0
            && y >= 0
            && (x as usize) < w
            && (y as usize) < h
            && m[y as usize * w + x as usize] != 0
    };
    (0..w * h)
        .map(|i| {
            let (x, y) = ((i % w) as i64, (i / w) as i64);
            on(x, y) && !(on(x - 1, y) && on(x + 1, y) && on(x, y - 1) && on(x, y + 1))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn j_and_f_of_masks() {
        let (w, h) = (6, 4);
        let square = |x0: usize, y0: usize| {
            let mut m = vec![0u8; w * h];
            for y in y0..y0 + 2 {
                for x in x0..x0 + 2 {
                    m[y * w + x] = 1;
                }
            }
            m
        };
        let a = square(1, 1);
        assert_eq!(iou(&a, &a), 1.0);
        assert_eq!(boundary_f(&a, &a, w, h), 1.0);
        // Shifted by one: J 2/6; every boundary pixel within one pixel of the other's.
        let b = square(2, 1);
        assert!((iou(&a, &b) - 2.0 / 6.0).abs() < 1e-12);
        assert_eq!(boundary_f(&a, &b, w, h), 1.0);
        // Far apart: both 0.
        let c = square(4, 2);
        assert_eq!(iou(&a, &c), 0.0);
        assert_eq!(boundary_f(&a, &c, w, h), 0.0);
        // Empty against empty counts as right; empty against an object as wrong.
        let e = vec![0u8; w * h];
        assert_eq!((iou(&e, &e), boundary_f(&e, &e, w, h)), (1.0, 1.0));
        assert_eq!((iou(&e, &a), boundary_f(&e, &a, w, h)), (0.0, 0.0));
    }

    #[test]
    fn a_summary_counts_lost_sequences_and_kinds_of_frames() {
        let frame = |tick, j, held| FrameQuality {
            tick,
            j,
            f: j,
            visible: 10,
            held,
            after_handover: false,
            occluded: false,
        };
        let s = [
            SequenceQuality {
                seed: 0,
                target: 1,
                frames: vec![frame(0, 1.0, false), frame(5, 0.4, true)],
            },
            SequenceQuality {
                seed: 1,
                target: 1,
                frames: vec![frame(0, 0.8, false)],
            },
        ];
        let q = QualitySummary::of(&s);
        assert_eq!((q.sequences, q.frames, q.lost), (2, 3, 1));
        assert!((q.j - (0.7 + 0.8) / 2.0).abs() < 1e-12);
        assert!((q.j_held - 0.4).abs() < 1e-12);
        assert!(q.j_after_handover.is_nan());
        assert_eq!(q.median_first_lost_tick, 5.0);
    }
}
