//! The policy thread: pairs the newest frame of every policy camera, the newest mask of the
//! selected class (the last prompted one; an empty mask when none) and the newest Proprio, and
//! publishes one chunk per new Proprio, at most at the policy rate.

use std::collections::BTreeMap;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use vca_bus::{BusError, CameraSubscriber, Publisher, Subscriber};
use vca_protocol::msg::{ActionChunk, Header, Masks, Prompt, Proprio, Time};
use vca_protocol::rle;

use super::frames::{resize_image, resize_mask, to_rgb};
use super::stats::ServiceStats;
use crate::policy::vca::{Image, Mask, Observation, VcaPolicy};

/// Everything the policy thread owns.
#[derive(Debug)]
pub struct PolicyTask {
    /// The policy.
    pub policy: VcaPolicy,
    /// Model id for the chunks.
    pub model_id: String,
    /// One newest-only subscriber per policy camera, by name.
    pub cameras: BTreeMap<String, CameraSubscriber>,
    /// Proprio (newest only).
    pub proprio: Subscriber<Proprio>,
    /// Masks (newest only).
    pub masks: Subscriber<Masks>,
    /// Prompts (to follow the selected class).
    pub prompts: Subscriber<Prompt>,
    /// Where chunks go.
    pub chunks: Publisher<ActionChunk>,
    /// Steps per second at most, Hz; also the chunks' `policy_rate_hz`.
    pub rate_hz: f64,
    /// Shared counters.
    pub stats: Arc<ServiceStats>,
}

fn newest<M: vca_protocol::Message>(sub: &Subscriber<M>) -> Option<M> {
    let mut last = None;
    loop {
        match sub.try_recv() {
            Ok(Some(r)) => last = Some(r.msg),
            Ok(None) => return last,
            Err(BusError::Rejected { .. }) => continue,
            Err(_) => return last,
        }
    }
}

/// The mask of `class` in `masks`, an empty `height x width` mask when none.
pub fn class_mask(masks: Option<&Masks>, class: Option<u8>, height: usize, width: usize) -> Mask {
    let found = masks.zip(class).and_then(|(m, c)| {
        let cm = m.classes.iter().find(|x| x.class_id == c)?;
        let (h, w) = (m.height as usize, m.width as usize);
        let data = rle::decode(&cm.rle, h * w).ok()?;
        Some(Mask {
            height: h,
            width: w,
            data,
        })
    });
    found.map_or_else(
        || Mask::empty(height, width),
        |m| resize_mask(&m, height, width),
    )
}

impl PolicyTask {
    /// Runs until `stop`.
    pub fn run(self, stop: &AtomicBool) {
        let period = Duration::from_secs_f64(1.0 / self.rate_hz);
        let mut images: BTreeMap<String, (i64, Image)> = BTreeMap::new();
        let (mut last_masks, mut class, mut obs_proprio) =
            (None::<Masks>, None::<u8>, None::<(Instant, Proprio)>);
        let (mut last_t_obs, mut seq) = (None::<u64>, 0u64);
        let mut next = Instant::now();
        while !stop.load(Ordering::Relaxed) {
            std::thread::sleep(next.saturating_duration_since(Instant::now()));
            next = (next + period).max(Instant::now());
            if let Some(p) = newest(&self.prompts) {
                class = Some(p.class_id);
                self.stats.set_selected_class(class);
            }
            if let Some(m) = newest(&self.masks) {
                last_masks = Some(m);
            }
            if let Some(p) = newest(&self.proprio) {
                obs_proprio = Some((Instant::now(), p));
            }
            for (name, sub) in &self.cameras {
                if let Ok(Some(r)) = sub.try_recv() {
                    match to_rgb(&r.msg) {
                        Ok(img) => {
                            images.insert(name.clone(), (r.msg.header().stamp.as_nanos(), img));
                        }
                        Err(e) => self.stats.set_error(format!("camera {name}: {e}")),
                    }
                }
            }
            let Some((arrived, proprio)) = &obs_proprio else {
                continue;
            };
            if last_t_obs == Some(proprio.t_obs) || images.len() < self.cameras.len() {
                continue;
            }
            last_t_obs = Some(proprio.t_obs);
            let mut obs = Observation {
                proprio: proprio.state.clone(),
                ..Default::default()
            };
            let p_ns = proprio.header.stamp.as_nanos();
            let mut skew_ns = 0i64;
            for cam in &self.policy.config().cameras {
                let (h, w) = (cam.height as usize, cam.width as usize);
                if let Some((stamp, img)) = images.get(&cam.name) {
                    skew_ns = skew_ns.max((stamp - p_ns).abs());
                    obs.images.insert(cam.name.clone(), resize_image(img, h, w));
                }
                if cam.masked {
                    if let Some(m) = &last_masks {
                        skew_ns = skew_ns.max((m.header.stamp.as_nanos() - p_ns).abs());
                    }
                    obs.masks.insert(
                        cam.name.clone(),
                        class_mask(last_masks.as_ref(), class, h, w),
                    );
                }
            }
            self.stats.set_skew_ms(skew_ns as f32 / 1e6);
            let t0 = Instant::now();
            let chunk = match self.policy.predict_chunk(&obs) {
                Ok(c) => c,
                Err(e) => {
                    tracing::warn!(error = %e, "policy step refused");
                    self.stats.set_error(format!("policy: {e}"));
                    continue;
                }
            };
            let inference_us = t0.elapsed().as_micros();
            let msg = ActionChunk {
                header: Header::new(Time::now(), "robot"),
                seq,
                t_obs: proprio.t_obs,
                policy_rate_hz: self.rate_hz as f32,
                length: u32::try_from(chunk.chunk_size).unwrap_or(u32::MAX),
                dim: u32::try_from(chunk.action_dim).unwrap_or(u32::MAX),
                actions: chunk.actions,
                model_id: self.model_id.clone(),
                inference_time_us: u32::try_from(inference_us).unwrap_or(u32::MAX),
                // A learned policy flags no handover today: rt-core keeps the normal arm
                // distance (docs/sim.md, "Handovers through rt-core").
                handover: false,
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
