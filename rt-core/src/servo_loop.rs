//! The servo loop: one thread, absolute deadlines on `CLOCK_MONOTONIC`, one [`Cycle`] per tick.
//!
//! ```text
//! prepare (mlockall, SCHED_FIFO, pin)      -- rt::prepare_thread, once
//! loop {
//!     sleep until deadline k               -- clock_nanosleep(TIMER_ABSTIME): no drift
//!     woke m whole periods late? overruns += m, tick k + m (the grid is kept, ticks skipped)
//!     cycle.cycle(tick, now)               -- read feedback, compute, write targets
//!     record the period in LoopStats       -- atomic counters, no locks
//!     deadline = k + m + 1
//! }
//! ```
//!
//! The loop itself allocates nothing, takes no lock and makes two syscalls per tick
//! (`clock_nanosleep`, `clock_gettime`); what the [`Cycle`] does is its own business and must
//! keep the same rules (rt-core's cycle does: see `tests/servo_loop.rs`).

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::Duration;

use crate::loop_stats::LoopStats;
use crate::rt::{self, RtGranted, RtRequest};

/// The work of one servo tick.
pub trait Cycle {
    /// Runs tick `tick` (counted on the period grid from 0; ticks missed by an overrun are
    /// skipped, so `tick * period` is always the time since start), woken at `now_ns`
    /// (`CLOCK_MONOTONIC`). Return `false` to end the loop. Must be real-time safe.
    fn cycle(&mut self, tick: u64, now_ns: u64) -> bool;
}

/// Why the loop ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LoopExit {
    /// [`ServoHandle::stop`] (or the shared stop flag) asked it to.
    Stopped,
    /// The cycle returned `false`.
    CycleEnded,
}

/// Runs `cycle` every `period` on the calling thread until `stop` is set or the cycle ends.
/// Real-time safe once running.
pub fn run<C: Cycle>(
    period: Duration,
    cycle: &mut C,
    stats: &LoopStats,
    stop: &AtomicBool,
) -> LoopExit {
    let period = rt::period_ns(period).max(1);
    let start = rt::monotonic_ns();
    let mut tick: u64 = 0;
    let mut last_wake: Option<u64> = None;
    while !stop.load(Ordering::Relaxed) {
        let deadline = start + tick * period;
        rt::sleep_until_ns(deadline);
        let now = rt::monotonic_ns();
        let missed = now.saturating_sub(deadline) / period;
        tick += missed;
        if let Some(prev) = last_wake {
            stats.record(now - prev, missed);
        }
        last_wake = Some(now);
        if !cycle.cycle(tick, now) {
            return LoopExit::CycleEnded;
        }
        tick += 1;
    }
    LoopExit::Stopped
}

/// A servo loop running on its own thread.
#[derive(Debug)]
pub struct ServoHandle<C> {
    thread: Option<JoinHandle<(LoopExit, C)>>,
    stop: Arc<AtomicBool>,
    stats: Arc<LoopStats>,
    granted: RtGranted,
}

/// Starts `cycle` on a new thread named `name`, applying `rt` to it first (refusals are logged
/// as warnings and returned in [`ServoHandle::granted`]), then running [`run`].
pub fn spawn<C: Cycle + Send + 'static>(
    name: &str,
    rt_request: RtRequest,
    period: Duration,
    mut cycle: C,
) -> std::io::Result<ServoHandle<C>> {
    let stop = Arc::new(AtomicBool::new(false));
    let stats = Arc::new(LoopStats::new());
    let (granted_tx, granted_rx) = std::sync::mpsc::sync_channel(1);
    let thread = {
        let (stop, stats) = (stop.clone(), stats.clone());
        std::thread::Builder::new()
            .name(name.to_owned())
            .spawn(move || {
                let granted = rt::prepare_thread(&rt_request);
                let _ = granted_tx.send(granted);
                let exit = run(period, &mut cycle, &stats, &stop);
                (exit, cycle)
            })?
    };
    let granted = granted_rx.recv().unwrap_or_default();
    for w in granted.warnings() {
        tracing::warn!(thread = name, "real-time set-up: {w}");
    }
    Ok(ServoHandle {
        thread: Some(thread),
        stop,
        stats,
        granted,
    })
}

impl<C> ServoHandle<C> {
    /// The loop's timing statistics (shared, lock-free).
    pub fn stats(&self) -> &Arc<LoopStats> {
        &self.stats
    }

    /// What the kernel granted of the real-time request.
    pub fn granted(&self) -> &RtGranted {
        &self.granted
    }

    /// Whether the loop has ended.
    pub fn is_finished(&self) -> bool {
        self.thread.as_ref().is_none_or(JoinHandle::is_finished)
    }

    /// Asks the loop to end after its current tick and waits for it; returns how it ended and
    /// the cycle (`None` if the cycle panicked).
    pub fn stop(mut self) -> Option<(LoopExit, C)> {
        self.stop.store(true, Ordering::Relaxed);
        self.thread.take()?.join().ok()
    }
}

impl<C> Drop for ServoHandle<C> {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}
