//! The tracker thread: newest frame only, prompts in arrival order on the frame the operator
//! clicked (or the newest when it has left the ring), one `Masks` per processed frame.

use std::collections::VecDeque;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use tch::Kind;
use vca_bus::{Publisher, Subscriber};
use vca_protocol::msg::{ClassMask, Header, Masks, Prompt as PromptMsg, PromptKind, Time};
use vca_protocol::rle;

use super::fatal::{Fault, guarded, maybe_inject};
use super::frames::{Frame, FrameRing, image_tensor};
use super::stats::ServiceStats;
use crate::tracker::{FrameOutput, Tracker, TrackerError, TrackerPrompt};

/// The tracker's prompt form of a bus prompt; `None` for a reset.
pub fn to_tracker_prompt(p: &PromptMsg) -> Option<TrackerPrompt> {
    match p.kind {
        PromptKind::Reset => None,
        PromptKind::Box => {
            let [x0, y0, x1, y1] = p.box_xyxy;
            Some(TrackerPrompt::Box { x0, y0, x1, y1 })
        }
        _ => Some(TrackerPrompt::Points(
            p.points.iter().map(|q| (q.x, q.y, q.positive)).collect(),
        )),
    }
}

/// The tracker's output as a bus message: one entry per class that has a prompt (`tracked`,
/// indexed by class), score the sigmoid of the object-score logit, RLE row-major.
pub fn to_masks(out: &FrameOutput, frame: &Frame, camera: &str, tracked: &[bool]) -> Masks {
    let (h, w) = (frame.image.height, frame.image.width);
    let bits = out.masks().to_kind(Kind::Uint8).contiguous().view([-1]);
    let bits = Vec::<u8>::try_from(bits).unwrap_or_default();
    let classes = (0..out.present.len())
        .filter(|&i| tracked.get(i).copied().unwrap_or(false))
        .map(|i| ClassMask {
            class_id: u8::try_from(i).unwrap_or(u8::MAX),
            present: out.present[i],
            score: 1.0 / (1.0 + (-out.object_scores[i]).exp()),
            rle: rle::encode(bits.get(i * h * w..(i + 1) * h * w).unwrap_or(&[])),
        })
        .collect();
    let latency = frame.arrived.elapsed().as_micros();
    Masks {
        header: Header::new(Time::from_nanos(frame.stamp_ns), camera),
        height: u32::try_from(h).unwrap_or(u32::MAX),
        width: u32::try_from(w).unwrap_or(u32::MAX),
        tracker_latency_us: u32::try_from(latency).unwrap_or(u32::MAX),
        classes,
    }
}

/// Everything the tracker thread owns.
#[derive(Debug)]
pub struct TrackerTask {
    /// The tracker.
    pub tracker: Tracker,
    /// Frames of the tracked camera (filled by the receiving thread).
    pub ring: Arc<FrameRing>,
    /// The camera's name (the masks' `frame_id`).
    pub camera: String,
    /// Prompts (FIFO, bounded).
    pub prompts: Subscriber<PromptMsg>,
    /// Where masks go.
    pub masks: Publisher<Masks>,
    /// Shared counters.
    pub stats: Arc<ServiceStats>,
    /// Run the forward passes under libtorch's CUDA autocast (`precision = "f16"` on CUDA).
    pub autocast: bool,
    /// Injected failure (tests).
    pub fault: Option<Fault>,
}

/// Why a tracker step failed.
enum StepError {
    /// The input was refused (the task goes on).
    Refused(TrackerError),
    /// libtorch failed inside the model (the task stops).
    Fatal(String),
}

impl TrackerTask {
    /// One model call, guarded against libtorch failures, under autocast when configured.
    fn model_call(
        &mut self,
        f: impl FnOnce(&mut Tracker) -> Result<FrameOutput, TrackerError>,
    ) -> Result<FrameOutput, StepError> {
        let (fault, autocast) = (self.fault, self.autocast);
        let tracker = &mut self.tracker;
        match guarded(|| {
            maybe_inject(fault, Fault::Tracker);
            tch::autocast(autocast, || f(tracker))
        }) {
            Ok(Ok(out)) => Ok(out),
            Ok(Err(e)) => Err(StepError::Refused(e)),
            Err(message) => Err(StepError::Fatal(message)),
        }
    }

    fn fatal(&self, message: &str) {
        self.stats
            .set_fatal("tracker", &self.stats.tracker_running, message);
    }

    /// Runs until `stop`, or until a fatal model error (reported in the stats).
    pub fn run(mut self, stop: &AtomicBool) {
        let mut pending: VecDeque<PromptMsg> = VecDeque::new();
        let mut current: Option<i64> = None;
        while !stop.load(Ordering::Relaxed) {
            loop {
                match self.prompts.try_recv() {
                    Ok(Some(r)) => pending.push_back(r.msg),
                    Ok(None) => break,
                    Err(vca_bus::BusError::Rejected { key, error }) => {
                        vca_bus::log_rejected(&key, &error, self.prompts.rejected().total());
                    }
                    Err(_) => return,
                }
            }
            if current.is_some() {
                while let Some(p) = pending.pop_front() {
                    match self.apply(&p, &mut current) {
                        Ok(()) => {}
                        Err(StepError::Refused(e)) => {
                            tracing::warn!(seq = p.seq, class = p.class_id, error = %e, "prompt refused");
                            self.stats.set_error(format!("prompt {}: {e}", p.seq));
                        }
                        Err(StepError::Fatal(message)) => return self.fatal(&message),
                    }
                }
            }
            let Some(taken) = self.ring.take_newest(Duration::from_millis(50)) else {
                continue;
            };
            ServiceStats::add(&self.stats.frames_dropped, taken.skipped);
            let image = image_tensor(&taken.frame.image);
            match self.model_call(|t| t.track(&image)) {
                Ok(out) => {
                    current = Some(taken.frame.stamp_ns);
                    self.publish(&out, &taken.frame);
                }
                Err(StepError::Refused(e)) => {
                    tracing::warn!(error = %e, "frame refused");
                    self.stats.set_error(format!("frame: {e}"));
                }
                Err(StepError::Fatal(message)) => return self.fatal(&message),
            }
        }
    }

    fn apply(&mut self, p: &PromptMsg, current: &mut Option<i64>) -> Result<(), StepError> {
        let stamp = p.header.stamp.as_nanos();
        let Some((frame, exact)) = self.ring.find(stamp) else {
            return Err(StepError::Refused(TrackerError::NoFrame));
        };
        if !exact {
            tracing::info!(
                seq = p.seq,
                "clicked frame no longer in the ring: prompting the newest"
            );
        }
        if *current != Some(frame.stamp_ns) {
            let image = image_tensor(&frame.image);
            self.model_call(|t| t.track(&image))?;
            *current = Some(frame.stamp_ns);
        }
        let class = usize::from(p.class_id);
        let out = match to_tracker_prompt(p) {
            Some(prompt) => self.model_call(|t| t.prompt(class, &prompt))?,
            None => self.model_call(|t| t.reset(class))?,
        };
        tracing::info!(seq = p.seq, class, exact, "prompt applied");
        self.publish(&out, &frame);
        Ok(())
    }

    fn publish(&self, out: &FrameOutput, frame: &Frame) {
        let tracked: Vec<bool> = (0..self.tracker.num_classes())
            .map(|c| self.tracker.is_tracked(c))
            .collect();
        let msg = to_masks(out, frame, &self.camera, &tracked);
        let latency_ms = msg.tracker_latency_us as f32 / 1000.0;
        match self.masks.put_blocking(&msg) {
            Ok(()) => self.stats.tracker_latency(latency_ms),
            Err(e) => self.stats.set_error(format!("publishing masks: {e}")),
        }
    }
}
