//! The 10 Hz `WorkerHealth` report.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use vca_bus::Publisher;
use vca_protocol::msg::{Header, NO_CLASS, Time, WorkerHealth, WorkerRole};

use super::stats::ServiceStats;

/// Period of the report.
pub const HEALTH_PERIOD: Duration = Duration::from_millis(100);

/// What does not change between reports.
#[derive(Debug, Clone)]
pub struct HealthInfo {
    /// Role of the process.
    pub role: WorkerRole,
    /// Tracker model id, empty without a tracker.
    pub tracker_model_id: String,
    /// Policy model id, empty without a policy.
    pub policy_model_id: String,
    /// The device, in words.
    pub device: String,
    /// `random-weights` when the models are random, else empty.
    pub fallback: String,
}

/// One report from the current statistics.
pub fn report(info: &HealthInfo, stats: &ServiceStats) -> WorkerHealth {
    WorkerHealth {
        header: Header::new(Time::now(), "vca-ml"),
        role: info.role,
        tracker_model_id: info.tracker_model_id.clone(),
        policy_model_id: info.policy_model_id.clone(),
        device: info.device.clone(),
        tracker_latency: stats.tracker_window().stats(),
        policy_latency: stats.policy_window().stats(),
        frames_received: ServiceStats::get(&stats.frames_received),
        frames_dropped: ServiceStats::get(&stats.frames_dropped),
        chunks_published: ServiceStats::get(&stats.chunks_published),
        input_skew_ms: stats.skew_ms(),
        selected_class: stats.selected_class().unwrap_or(NO_CLASS),
        fallback: info.fallback.clone(),
        last_error: stats.last_error(),
        queued_classes: stats.queued_classes(),
    }
}

/// Publishes a report every [`HEALTH_PERIOD`] until `stop`.
pub fn run(
    info: &HealthInfo,
    stats: &ServiceStats,
    publisher: &Publisher<WorkerHealth>,
    stop: &AtomicBool,
) {
    let mut next = Instant::now();
    while !stop.load(Ordering::Relaxed) {
        if let Err(e) = publisher.put_blocking(&report(info, stats)) {
            tracing::warn!(error = %e, "publishing health");
        }
        next += HEALTH_PERIOD;
        std::thread::sleep(next.saturating_duration_since(Instant::now()));
    }
}
