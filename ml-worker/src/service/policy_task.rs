//! The policy thread: wakes on each new Proprio (at most at the policy rate), pairs it with the
//! newest frame of every policy camera and the newest mask of the selected class (an empty
//! mask when none), and publishes one chunk per new Proprio. Predicted values outside the
//! robot's ranges ([`ActionBounds`]: the joint limits, grippers in [0, 1]) are clamped into
//! them and counted, so that rt-core, which rejects a chunk with any value outside, executes
//! what the evaluation ran.
//!
//! Each step logs its inputs at debug level on the target [`INPUT_LOG_TARGET`]
//! (`t_obs`, `class`, `mask_stamp_ns`: the stamp of the `Masks` the mask came from, 0 when the
//! mask is the empty one, and `mask_pixels`), so that a test or an operator can check which
//! tracker output a chunk was conditioned on.

use std::collections::BTreeMap;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use vca_bus::{BusError, CameraSubscriber, Publisher, Subscriber};
use vca_protocol::msg::{ActionChunk, Header, Masks, OperatorCommand, Prompt, Proprio, Time};
use vca_protocol::rle;

use super::fatal::{Fault, guarded, maybe_inject};
use super::frames::{resize_image, resize_mask, to_rgb};
use super::served::ServedPolicy;
use super::stats::ServiceStats;
use crate::policy::vca::{Image, Mask, Observation};
use vca_robot::action_bounds::ActionBounds;
use vca_robot::targets::{Advance, TargetSelector};

/// `tracing` target of the per-step input log (debug level).
pub const INPUT_LOG_TARGET: &str = "vca_ml::policy_input";

/// Longest wait for a Proprio before the stop flag is looked at again.
const WAIT: Duration = Duration::from_millis(50);

/// Everything the policy thread owns.
#[derive(Debug)]
pub struct PolicyTask {
    /// The policy (a VCA checkpoint or a LeRobot ACT).
    pub policy: ServedPolicy,
    /// Model id for the chunks.
    pub model_id: String,
    /// One newest-only subscriber per policy camera, by name.
    pub cameras: BTreeMap<String, CameraSubscriber>,
    /// Proprio (newest only).
    pub proprio: Subscriber<Proprio>,
    /// Masks (FIFO: every one feeds the target selection; the newest is used).
    pub masks: Subscriber<Masks>,
    /// Prompts (to follow the selected class).
    pub prompts: Subscriber<Prompt>,
    /// Operator commands (`SelectClass`).
    pub commands: Subscriber<OperatorCommand>,
    /// Which class drives the policy (fed every prompt, command, mask and stepped Proprio).
    pub targets: TargetSelector,
    /// Where chunks go.
    pub chunks: Publisher<ActionChunk>,
    /// Steps per second at most, Hz; also the chunks' `policy_rate_hz`.
    pub rate_hz: f64,
    /// The robot's action ranges (None: the config is not a complete robot config, and
    /// chunks go out as predicted).
    pub bounds: Option<ActionBounds>,
    /// Shared counters.
    pub stats: Arc<ServiceStats>,
    /// Injected failure (tests).
    pub fault: Option<Fault>,
}

/// Every queued message of `sub`, oldest first (rejected ones skipped).
fn drain<M: vca_protocol::Message>(sub: &Subscriber<M>) -> Vec<M> {
    let mut out = Vec::new();
    loop {
        match sub.try_recv() {
            Ok(Some(r)) => out.push(r.msg),
            Err(BusError::Rejected { key, error }) => {
                vca_bus::log_rejected(&key, &error, sub.rejected().total());
            }
            Ok(None) | Err(_) => return out,
        }
    }
}

/// The mask of `class` in `masks` resized to `height x width`, with the stamp (ns) of the
/// `Masks` it came from; an empty mask and stamp 0 when there is none.
pub fn class_mask(
    masks: Option<&Masks>,
    class: Option<u8>,
    height: usize,
    width: usize,
) -> (Mask, i64) {
    let found = masks.zip(class).and_then(|(m, c)| {
        let cm = m.classes.iter().find(|x| x.class_id == c)?;
        let (h, w) = (m.height as usize, m.width as usize);
        let data = rle::decode(&cm.rle, h * w).ok()?;
        let mask = Mask {
            height: h,
            width: w,
            data,
        };
        Some((mask, m.header.stamp.as_nanos()))
    });
    match found {
        Some((m, stamp)) => (resize_mask(&m, height, width), stamp),
        None => (Mask::empty(height, width), 0),
    }
}

/// Logs the queue moving on.
fn log_advance(a: &Advance) {
    tracing::info!(class = a.class, why = ?a.why, next = ?a.next, "target done: next in the queue");
}

impl PolicyTask {
    fn publish_targets(&self) {
        self.stats.set_selected_class(self.targets.selected());
        self.stats.set_queued_classes(self.targets.queued());
    }

    fn take_inputs(&mut self, images: &mut BTreeMap<String, (i64, Image)>) -> Option<Masks> {
        for p in drain(&self.prompts) {
            self.targets.on_prompt(&p);
        }
        for c in drain(&self.commands) {
            self.targets.on_command(&c);
        }
        let mut last = None;
        for m in drain(&self.masks) {
            self.targets.on_masks(&m);
            last = Some(m);
        }
        self.publish_targets();
        for (name, sub) in &self.cameras {
            if let Ok(Some(r)) = sub.try_recv() {
                match to_rgb(&r.msg) {
                    Ok(img) => {
                        // Resized once on arrival, not at every step that uses it.
                        let img = match self.policy.cameras().iter().find(|c| &c.name == name) {
                            Some(c) => resize_image(&img, c.height as usize, c.width as usize),
                            None => img,
                        };
                        images.insert(name.clone(), (r.msg.header().stamp.as_nanos(), img));
                    }
                    Err(e) => self.stats.set_error(format!("camera {name}: {e}")),
                }
            }
        }
        last
    }

    /// Runs until `stop`, or until a fatal model error (reported in the stats).
    pub fn run(mut self, stop: &AtomicBool) {
        let period = Duration::from_secs_f64(1.0 / self.rate_hz);
        let mut images: BTreeMap<String, (i64, Image)> = BTreeMap::new();
        let mut last_masks = None::<Masks>;
        let (mut last_t_obs, mut seq) = (None::<u64>, 0u64);
        let mut last_step = None::<Instant>;
        while !stop.load(Ordering::Relaxed) {
            // At most the policy rate: the next step starts a period after the previous one.
            if let Some(t) = last_step {
                std::thread::sleep(period.saturating_sub(t.elapsed()));
            }
            // Wake on the Proprio itself (no tick to wait for once it is there).
            let proprio = match self.proprio.recv_timeout(WAIT) {
                Ok(Some(r)) => Some(r.msg),
                Ok(None) => None,
                Err(BusError::Rejected { key, error }) => {
                    vca_bus::log_rejected(&key, &error, self.proprio.rejected().total());
                    None
                }
                Err(_) => return,
            };
            let arrived = Instant::now();
            // Drained at least every WAIT even without Proprio: a full FIFO would hold up the
            // session's receiving thread.
            if let Some(m) = self.take_inputs(&mut images) {
                last_masks = Some(m);
            }
            let Some(proprio) = proprio else {
                continue;
            };
            if let Some(a) = self.targets.on_proprio(&proprio) {
                log_advance(&a);
                self.publish_targets();
            }
            if last_t_obs == Some(proprio.t_obs) || images.len() < self.cameras.len() {
                continue;
            }
            last_t_obs = Some(proprio.t_obs);
            last_step = Some(arrived);
            let class = self.targets.selected();
            let mut obs = Observation {
                proprio: self.policy.state_of(&proprio),
                ..Default::default()
            };
            let p_ns = proprio.header.stamp.as_nanos();
            let (mut skew_ns, mut mask_stamp, mut mask_pixels) = (0i64, 0i64, 0usize);
            for cam in self.policy.cameras() {
                let (h, w) = (cam.height as usize, cam.width as usize);
                if let Some((stamp, img)) = images.get(&cam.name) {
                    skew_ns = skew_ns.max((stamp - p_ns).abs());
                    obs.images.insert(cam.name.clone(), img.clone());
                }
                if cam.masked {
                    let (mask, stamp) = class_mask(last_masks.as_ref(), class, h, w);
                    if stamp != 0 {
                        skew_ns = skew_ns.max((stamp - p_ns).abs());
                        mask_stamp = stamp;
                    }
                    mask_pixels += mask.data.iter().filter(|&&v| v != 0).count();
                    obs.masks.insert(cam.name.clone(), mask);
                }
            }
            self.stats.set_skew_ms(skew_ns as f32 / 1e6);
            tracing::debug!(target: INPUT_LOG_TARGET, t_obs = proprio.t_obs,
                class = class.map_or(-1, i32::from), mask_stamp_ns = mask_stamp, mask_pixels,
                "policy input");
            let t0 = Instant::now();
            let fault = self.fault;
            let result = guarded(|| {
                maybe_inject(fault, Fault::Policy);
                self.policy.predict_chunk(&obs)
            });
            let chunk = match result {
                Ok(Ok(c)) => c,
                Ok(Err(e)) => {
                    tracing::warn!(error = %e, "policy step refused");
                    self.stats.set_error(format!("policy: {e}"));
                    continue;
                }
                Err(message) => {
                    self.stats
                        .set_fatal("policy", &self.stats.policy_running, &message);
                    return;
                }
            };
            let inference_us = t0.elapsed().as_micros();
            let handover = chunk.handover();
            let mut actions = chunk.actions;
            if let Some(b) = &self.bounds {
                let moved = b.clamp(&mut actions);
                if moved > 0 {
                    if ServiceStats::get(&self.stats.actions_clamped) == 0 {
                        tracing::warn!(
                            t_obs = proprio.t_obs,
                            moved,
                            "predicted actions outside the robot's ranges: clamped (counted)"
                        );
                    }
                    ServiceStats::add(&self.stats.actions_clamped, moved as u64);
                }
            }
            let msg = ActionChunk {
                header: Header::new(Time::now(), "robot"),
                seq,
                t_obs: proprio.t_obs,
                policy_rate_hz: self.rate_hz as f32,
                length: u32::try_from(chunk.chunk_size).unwrap_or(u32::MAX),
                dim: u32::try_from(chunk.action_dim).unwrap_or(u32::MAX),
                actions,
                model_id: self.model_id.clone(),
                inference_time_us: u32::try_from(inference_us).unwrap_or(u32::MAX),
                // The policy's handover head on its first action (no head: never), so a
                // learned handover passes rt-core's arm-distance check with the handover
                // minimum (docs/sim.md, "Handovers through rt-core").
                handover,
                ..Default::default()
            };
            match self.chunks.put_blocking(&msg) {
                Ok(()) => {
                    seq += 1;
                    ServiceStats::add(&self.stats.chunks_published, 1);
                    self.stats
                        .policy_latency(arrived.elapsed().as_secs_f32() * 1000.0);
                }
                Err(e) => self.stats.set_error(format!("publishing chunk: {e}")),
            }
        }
    }
}
