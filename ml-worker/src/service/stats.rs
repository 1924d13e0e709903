//! Counters and latency windows the tracker and policy threads update and the health report
//! reads.

use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

use super::latency::LatencyWindow;

/// Samples kept per latency window.
pub const LATENCY_WINDOW: usize = 200;

/// Shared, thread-safe service statistics.
#[derive(Debug)]
pub struct ServiceStats {
    /// Frames the tracker received.
    pub frames_received: AtomicU64,
    /// Frames the tracker skipped for a newer one.
    pub frames_dropped: AtomicU64,
    /// Chunks published.
    pub chunks_published: AtomicU64,
    /// Predicted action values moved into the robot's ranges before publishing.
    pub actions_clamped: AtomicU64,
    /// Model tasks running (set when started, cleared when a fatal error ends one).
    pub tracker_running: AtomicBool,
    /// See `tracker_running`.
    pub policy_running: AtomicBool,
    tracker: Mutex<LatencyWindow>,
    policy: Mutex<LatencyWindow>,
    skew_ms: Mutex<f32>,
    selected_class: Mutex<Option<u8>>,
    queued_classes: Mutex<Vec<u8>>,
    last_error: Mutex<String>,
    fatal: Mutex<String>,
}

impl Default for ServiceStats {
    fn default() -> Self {
        ServiceStats {
            frames_received: AtomicU64::new(0),
            frames_dropped: AtomicU64::new(0),
            chunks_published: AtomicU64::new(0),
            actions_clamped: AtomicU64::new(0),
            tracker_running: AtomicBool::new(false),
            policy_running: AtomicBool::new(false),
            tracker: Mutex::new(LatencyWindow::new(LATENCY_WINDOW)),
            policy: Mutex::new(LatencyWindow::new(LATENCY_WINDOW)),
            skew_ms: Mutex::new(0.0),
            selected_class: Mutex::new(None),
            queued_classes: Mutex::new(Vec::new()),
            last_error: Mutex::new(String::new()),
            fatal: Mutex::new(String::new()),
        }
    }
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}

impl ServiceStats {
    /// Adds `n` to a counter.
    pub fn add(counter: &AtomicU64, n: u64) {
        counter.fetch_add(n, Ordering::Relaxed);
    }
    /// Reads a counter.
    pub fn get(counter: &AtomicU64) -> u64 {
        counter.load(Ordering::Relaxed)
    }
    /// Records one tracker latency (frame arrival to masks published), ms.
    pub fn tracker_latency(&self, ms: f32) {
        lock(&self.tracker).push(ms);
    }
    /// Records one policy latency (observation to chunk published), ms.
    pub fn policy_latency(&self, ms: f32) {
        lock(&self.policy).push(ms);
    }
    /// The tracker's window.
    pub fn tracker_window(&self) -> LatencyWindow {
        lock(&self.tracker).clone()
    }
    /// The policy's window.
    pub fn policy_window(&self) -> LatencyWindow {
        lock(&self.policy).clone()
    }
    /// Sets the newest policy step's input skew, ms.
    pub fn set_skew_ms(&self, ms: f32) {
        *lock(&self.skew_ms) = ms;
    }
    /// The newest policy step's input skew, ms.
    pub fn skew_ms(&self) -> f32 {
        *lock(&self.skew_ms)
    }
    /// Sets the class driving the policy.
    pub fn set_selected_class(&self, class: Option<u8>) {
        *lock(&self.selected_class) = class;
    }
    /// The class driving the policy, if any.
    pub fn selected_class(&self) -> Option<u8> {
        *lock(&self.selected_class)
    }
    /// Sets the classes waiting after the selected one (the target queue), in order.
    pub fn set_queued_classes(&self, classes: Vec<u8>) {
        *lock(&self.queued_classes) = classes;
    }
    /// The classes waiting after the selected one, in order.
    pub fn queued_classes(&self) -> Vec<u8> {
        lock(&self.queued_classes).clone()
    }
    /// Records an error (logged by the caller).
    pub fn set_error(&self, error: impl Into<String>) {
        *lock(&self.last_error) = error.into();
    }
    /// Records a fatal error of one model task (`what`: `tracker` or `policy`) and marks it
    /// stopped; logged here.
    pub fn set_fatal(&self, what: &str, running: &AtomicBool, message: &str) {
        tracing::error!(
            task = what,
            error = message,
            "fatal model error: task stopped"
        );
        let message = super::fatal::first_line(message);
        running.store(false, Ordering::Relaxed);
        let mut fatal = lock(&self.fatal);
        if !fatal.is_empty() {
            fatal.push_str("; ");
        }
        fatal.push_str(&format!("{what}: fatal: {message}"));
    }
    /// Whether a flag (`tracker_running`, `policy_running`) is set.
    pub fn is_set(flag: &AtomicBool) -> bool {
        flag.load(Ordering::Relaxed)
    }
    /// The fatal errors when a task has stopped (they stay), else the newest error; empty
    /// when none.
    pub fn last_error(&self) -> String {
        let fatal = lock(&self.fatal);
        if !fatal.is_empty() {
            return fatal.clone();
        }
        lock(&self.last_error).clone()
    }
}
