//! The trained tracker as the mask source of a policy in the lock-step loop (`--masks
//! tracker`): the paper's loop click -> tracker -> mask -> policy, with the simulator's ground
//! truth only where the operator's eye is (which object the click lands on).
//!
//! The tracker watches the head camera at its own resolution (a view of its own beside the
//! policy's views). The harness's click selects the target; the tracker is prompted with a
//! point on that object in its own frame (the pixel nearest the centroid of its visible
//! pixels, the rule the harness clicks by), on the first frame after the prompt. From then on
//! it tracks a frame at most every `every` policy ticks (the lock-step loop renders frames only
//! when a chunk is due: a frame every `every` ticks rounded up to the next chunk tick), and the
//! policy is fed its latest mask brought to the policy's mask resolution (a policy pixel is on
//! where at least half the tracker pixels it covers are). A reset prompt removes the object;
//! the masks are then empty, as after a reset in vca-ml.

use std::path::Path;

use tch::{Device, Kind, Tensor};
use vca_ml_worker::policy::vca::observation::Mask;
use vca_ml_worker::tracker::{Tracker, TrackerPrompt};
use vca_ml_worker::train::tracker::{TrackerTrainError, load_trained};
use vca_sim_scene::eval::{SourceError, View};
use vca_sim_scene::render::Frame;

/// The camera the tracker watches (the console's clicks are head-camera pixels).
pub const TRACKED_CAMERA: &str = "head";

/// What the tracker has produced so far, counted over a source's trials.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct TrackerCounts {
    /// Frames tracked.
    pub frames: u64,
    /// Prompts given to the tracker.
    pub prompts: u64,
    /// Prompts whose target was not visible in the tracker's frame (the masks stay empty).
    pub unseen_targets: u64,
}

/// A trained tracker following the clicked object in the head camera (see the
/// [module docs](self)).
#[derive(Debug)]
pub struct TrackerMasks {
    tracker: Tracker,
    view: View,
    every: u64,
    model_id: String,
    /// A target prompted and not yet given to the tracker (it needs a frame).
    pending: Option<u16>,
    /// The policy tick of the last tracked frame.
    last_tick: Option<u64>,
    /// The latest mask, tracker resolution, `H x W` bool; `None` while nothing is tracked.
    mask: Option<Tensor>,
    counts: TrackerCounts,
    /// Keeps the weights alive with the network.
    _weights: tch::nn::VarStore,
}

impl TrackerMasks {
    /// The trained tracker of checkpoint directory `dir` (as `vca-ml-eval train-tracker`
    /// writes it) on `device`, watching the head camera at `resolution` (width, height; the
    /// size it was trained at) and tracking a frame at most every `every` policy ticks.
    pub fn load(
        dir: &Path,
        device: Device,
        resolution: (u32, u32),
        every: u64,
    ) -> Result<Self, TrackerTrainError> {
        let (weights, model) = load_trained(dir, device)?;
        let model_id = format!(
            "tracker:{}",
            dir.file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default()
        );
        Ok(Self {
            tracker: Tracker::new(model, 1),
            view: View {
                camera: TRACKED_CAMERA.into(),
                width: resolution.0,
                height: resolution.1,
            },
            every: every.max(1),
            model_id,
            pending: None,
            last_tick: None,
            mask: None,
            counts: TrackerCounts::default(),
            _weights: weights,
        })
    }

    /// The view the tracker needs rendered with every chunk's frames.
    pub fn view(&self) -> &View {
        &self.view
    }

    /// `tracker:<checkpoint directory>`, for reports.
    pub fn model_id(&self) -> &str {
        &self.model_id
    }

    /// The least number of policy ticks between tracked frames.
    pub fn every(&self) -> u64 {
        self.every
    }

    /// What it has done so far.
    pub fn counts(&self) -> TrackerCounts {
        self.counts
    }

    /// The operator selected `target`: the tracker is prompted on the next frame.
    pub fn on_prompt(&mut self, target: u16) {
        self.pending = Some(target);
    }

    /// A reset prompt: the object is removed and the masks are empty until the next prompt.
    pub fn on_reset(&mut self) {
        self.pending = None;
        self.mask = None;
        if self.tracker.is_tracked(0) {
            // The class is tracked, so a frame exists and the reset cannot fail.
            let _ = self.tracker.reset(0);
        }
    }

    /// The mask to feed the policy at policy tick `tick`, `width x height` (the policy's head
    /// mask); `frame` is the tracker's view rendered now. Tracks `frame` when a prompt waits
    /// or `every` ticks have passed since the last tracked frame.
    pub fn mask(
        &mut self,
        tick: u64,
        frame: &Frame,
        width: usize,
        height: usize,
    ) -> Result<Mask, SourceError> {
        let due = self.pending.is_some()
            || self
                .last_tick
                .is_none_or(|t| tick >= t.saturating_add(self.every));
        if due && (self.pending.is_some() || self.tracker.is_tracked(0)) {
            self.track(tick, frame)?;
        }
        Ok(match &self.mask {
            Some(m) => downsample(m, width, height),
            None => Mask::empty(height, width),
        })
    }

    fn track(&mut self, tick: u64, frame: &Frame) -> Result<(), SourceError> {
        let err = |e: vca_ml_worker::tracker::TrackerError| SourceError::Policy(e.to_string());
        let (h, w) = (i64::from(frame.height), i64::from(frame.width));
        let rgb = Tensor::from_slice(&frame.rgb).view([h, w, 3]);
        let mut out = self.tracker.track(&rgb).map_err(err)?;
        self.counts.frames += 1;
        self.last_tick = Some(tick);
        if let Some(target) = self.pending.take() {
            self.counts.prompts += 1;
            match frame.click_point(target) {
                Some((x, y)) => {
                    out = self
                        .tracker
                        .prompt(0, &TrackerPrompt::Points(vec![(x, y, true)]))
                        .map_err(err)?;
                }
                None => {
                    self.counts.unseen_targets += 1;
                    tracing::warn!(
                        target,
                        "the clicked object is not visible in the tracker's frame: no mask"
                    );
                    if self.tracker.is_tracked(0) {
                        let _ = self.tracker.reset(0);
                    }
                    self.mask = None;
                    return Ok(());
                }
            }
        }
        self.mask = self.tracker.is_tracked(0).then(|| out.masks().get(0));
        Ok(())
    }
}

/// `mask` (`H x W` bool) at `width x height`: a pixel is on where at least half of the area
/// it covers is on.
fn downsample(mask: &Tensor, width: usize, height: usize) -> Mask {
    let area = mask
        .to_kind(Kind::Float)
        .unsqueeze(0)
        .unsqueeze(0)
        .adaptive_avg_pool2d([height as i64, width as i64]);
    let on = area.ge(0.5).to_kind(Kind::Uint8).flatten(0, -1);
    Mask {
        height,
        width,
        data: Vec::<u8>::try_from(&on).expect("a uint8 tensor converts"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_pixel_is_on_where_half_its_area_is() {
        // 4 x 8 to 2 x 4: each output pixel covers a 2 x 2 block.
        let mut m = vec![0u8; 32];
        // Block (0, 0): 2 of 4 on -> on; block (0, 1): 1 of 4 -> off; block (1, 3): 4 of 4.
        m[0] = 1;
        m[9] = 1;
        m[2] = 1;
        for (r, c) in [(2, 6), (2, 7), (3, 6), (3, 7)] {
            m[r * 8 + c] = 1;
        }
        let t = Tensor::from_slice(&m).view([4, 8]).gt(0);
        let out = downsample(&t, 4, 2);
        assert_eq!((out.width, out.height), (4, 2));
        assert_eq!(out.data, vec![1, 0, 0, 0, 0, 0, 0, 1]);
    }
}
