//! Injectable time: the real monotonic clock for deployments, a manual clock for tests.
//!
//! Transports timestamp frames and model bit times in nanoseconds read from a [`Clock`]. With
//! [`MonotonicClock`] those are nanoseconds of `CLOCK_MONOTONIC` since a process-wide origin (so
//! timestamps of different transports in one process compare); with [`ManualClock`] they are
//! simulated nanoseconds that only move when a test (or a simulated wait) moves them.

use std::fmt;
use std::sync::OnceLock;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

/// A monotonic nanosecond clock.
///
/// Real-time safety: `now_ns` must be callable from the cyclic path: no allocation, no blocking.
pub trait Clock: Send + Sync + fmt::Debug {
    /// Nanoseconds since this clock's origin; never decreases.
    fn now_ns(&self) -> u64;

    /// `Some` for a simulated clock: waits on it then advance simulated time instead of
    /// sleeping (see [`ManualClock`]).
    fn as_manual(&self) -> Option<&ManualClock> {
        None
    }
}

/// The process-wide origin of [`MonotonicClock`], fixed on first use.
fn origin() -> Instant {
    static ORIGIN: OnceLock<Instant> = OnceLock::new();
    *ORIGIN.get_or_init(Instant::now)
}

/// `CLOCK_MONOTONIC` (`std::time::Instant`), in nanoseconds since a process-wide origin.
#[derive(Clone, Copy, Debug, Default)]
pub struct MonotonicClock;

impl MonotonicClock {
    /// The clock (the origin is fixed the first time any `MonotonicClock` is read).
    pub fn new() -> Self {
        let _ = origin();
        Self
    }

    /// The `Instant` a timestamp of this clock stands for.
    pub fn instant_at(ns: u64) -> Instant {
        origin() + Duration::from_nanos(ns)
    }

    /// The timestamp of an `Instant` (0 for instants before the origin).
    pub fn ns_of(instant: Instant) -> u64 {
        saturating_ns(instant.saturating_duration_since(origin()))
    }
}

impl Clock for MonotonicClock {
    fn now_ns(&self) -> u64 {
        saturating_ns(origin().elapsed())
    }
}

/// `d` in nanoseconds, saturating at `u64::MAX` (584 years).
pub(crate) fn saturating_ns(d: Duration) -> u64 {
    u64::try_from(d.as_nanos()).unwrap_or(u64::MAX)
}

/// Simulated time that moves only when told to. Shared between threads (atomic), never goes
/// backwards.
///
/// Transports on a manual clock do not sleep: a `recv(timeout)` that finds nothing ready
/// advances the clock to the next modelled delivery or to the deadline, whichever is first (like
/// tokio's paused time). That makes lock-step, single-threaded tests fast and deterministic.
/// Several threads may share a manual clock, but then which thread's wait moves time first is
/// up to the scheduler: use it from one thread, or drive it from one place and only `try_recv`.
#[derive(Debug, Default)]
pub struct ManualClock {
    ns: AtomicU64,
}

impl ManualClock {
    /// A clock reading `start_ns`.
    pub fn new(start_ns: u64) -> Self {
        Self {
            ns: AtomicU64::new(start_ns),
        }
    }

    /// Moves time forward by `d`.
    pub fn advance(&self, d: Duration) {
        self.ns.fetch_add(saturating_ns(d), Ordering::AcqRel);
    }

    /// Moves time forward to `ns` (no effect if the clock is already past it).
    pub fn advance_to(&self, ns: u64) {
        self.ns.fetch_max(ns, Ordering::AcqRel);
    }
}

impl Clock for ManualClock {
    fn now_ns(&self) -> u64 {
        self.ns.load(Ordering::Acquire)
    }

    fn as_manual(&self) -> Option<&ManualClock> {
        Some(self)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn manual_clock_is_monotonic() {
        let c = ManualClock::new(10);
        c.advance(Duration::from_nanos(5));
        assert_eq!(c.now_ns(), 15);
        c.advance_to(12);
        assert_eq!(c.now_ns(), 15);
        c.advance_to(100);
        assert_eq!(c.now_ns(), 100);
        assert!(c.as_manual().is_some());
    }

    #[test]
    fn monotonic_clock_moves() {
        let c = MonotonicClock::new();
        let a = c.now_ns();
        std::thread::sleep(Duration::from_millis(2));
        let b = c.now_ns();
        assert!(b >= a + 1_000_000);
        let i = MonotonicClock::instant_at(b);
        assert_eq!(MonotonicClock::ns_of(i), b);
        assert!(c.as_manual().is_none());
    }
}
