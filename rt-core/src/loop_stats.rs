//! Servo loop timing statistics, written by the servo thread and read by any other thread
//! without locks: a histogram of measured periods in 1 µs buckets (atomic counters, preallocated
//! at construction), the largest period, and the overrun count.
//!
//! [`LoopStats::record`] is real-time safe (a few relaxed atomic adds, no allocation).
//! [`LoopStats::snapshot`] and [`LoopSnapshot::summary`] are not (they copy the histogram); the
//! reader takes a snapshot now and then and [`LoopSnapshot::since`] gives the window between two.

use std::sync::atomic::{AtomicU64, Ordering};

/// Periods up to this many µs get their own bucket; longer ones share the last.
pub const MAX_BUCKET_US: usize = 100_000;

/// Shared timing statistics of one loop.
#[derive(Debug)]
pub struct LoopStats {
    buckets: Box<[AtomicU64]>,
    max_ns: AtomicU64,
    overruns: AtomicU64,
    cycles: AtomicU64,
}

/// A copy of the counters at one moment.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LoopSnapshot {
    buckets: Vec<u64>,
    /// Largest period since start, ns.
    pub max_ns: u64,
    /// Deadlines missed since start.
    pub overruns: u64,
    /// Cycles since start.
    pub cycles: u64,
}

/// Percentiles of the periods in a snapshot or window, µs (bucket upper bounds).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Summary {
    /// Periods counted.
    pub samples: u64,
    /// Median, µs.
    pub p50_us: f64,
    /// 99th percentile, µs.
    pub p99_us: f64,
    /// 99.9th percentile, µs.
    pub p999_us: f64,
    /// Largest bucket with a count, µs (for the exact maximum since start see
    /// [`LoopSnapshot::max_ns`]).
    pub max_us: f64,
}

impl Default for LoopStats {
    fn default() -> Self {
        Self::new()
    }
}

impl LoopStats {
    /// Empty statistics (allocates the histogram: call before the loop).
    pub fn new() -> Self {
        LoopStats {
            buckets: (0..=MAX_BUCKET_US).map(|_| AtomicU64::new(0)).collect(),
            max_ns: AtomicU64::new(0),
            overruns: AtomicU64::new(0),
            cycles: AtomicU64::new(0),
        }
    }

    /// Records one measured period (ns) and the deadlines missed before it. Real-time safe.
    pub fn record(&self, period_ns: u64, missed: u64) {
        let us = ((period_ns + 500) / 1000).min(MAX_BUCKET_US as u64) as usize;
        self.buckets[us].fetch_add(1, Ordering::Relaxed);
        self.max_ns.fetch_max(period_ns, Ordering::Relaxed);
        self.overruns.fetch_add(missed, Ordering::Relaxed);
        self.cycles.fetch_add(1, Ordering::Relaxed);
    }

    /// Copies the counters (allocates; not for the servo thread).
    pub fn snapshot(&self) -> LoopSnapshot {
        LoopSnapshot {
            buckets: self
                .buckets
                .iter()
                .map(|b| b.load(Ordering::Relaxed))
                .collect(),
            max_ns: self.max_ns.load(Ordering::Relaxed),
            overruns: self.overruns.load(Ordering::Relaxed),
            cycles: self.cycles.load(Ordering::Relaxed),
        }
    }
}

impl LoopSnapshot {
    /// The periods recorded between `earlier` and this snapshot (its `max_ns` stays the maximum
    /// since start).
    pub fn since(&self, earlier: &LoopSnapshot) -> LoopSnapshot {
        LoopSnapshot {
            buckets: self
                .buckets
                .iter()
                .zip(&earlier.buckets)
                .map(|(a, b)| a.saturating_sub(*b))
                .collect(),
            max_ns: self.max_ns,
            overruns: self.overruns.saturating_sub(earlier.overruns),
            cycles: self.cycles.saturating_sub(earlier.cycles),
        }
    }

    /// Percentiles of the recorded periods.
    pub fn summary(&self) -> Summary {
        let samples: u64 = self.buckets.iter().sum();
        let pct = |p: f64| -> f64 {
            if samples == 0 {
                return 0.0;
            }
            // The tiny bias keeps e.g. 99.9 % of 1000 samples at rank 999 despite rounding.
            let rank = ((p * samples as f64 / 100.0) - 1e-9).ceil().max(1.0) as u64;
            let mut seen = 0;
            for (us, &n) in self.buckets.iter().enumerate() {
                seen += n;
                if seen >= rank {
                    return us as f64;
                }
            }
            MAX_BUCKET_US as f64
        };
        let max_us = self
            .buckets
            .iter()
            .rposition(|&n| n > 0)
            .map_or(0.0, |us| us as f64);
        Summary {
            samples,
            p50_us: pct(50.0),
            p99_us: pct(99.0),
            p999_us: pct(99.9),
            max_us,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_of_known_periods() {
        let s = LoopStats::new();
        for i in 0..1000u64 {
            // 990 periods of 4000 us, 9 of 4100 us, 1 of 9000 us.
            let us = match i {
                0..990 => 4000,
                990..999 => 4100,
                _ => 9000,
            };
            s.record(us * 1000, u64::from(us > 8000));
        }
        let snap = s.snapshot();
        let sum = snap.summary();
        assert_eq!(sum.samples, 1000);
        assert_eq!(sum.p50_us, 4000.0);
        assert_eq!(sum.p99_us, 4000.0);
        assert_eq!(sum.p999_us, 4100.0);
        assert_eq!(sum.max_us, 9000.0);
        assert_eq!(snap.overruns, 1);
        assert_eq!(snap.max_ns, 9_000_000);

        s.record(5_000_000, 0);
        let window = s.snapshot().since(&snap);
        assert_eq!(window.summary().samples, 1);
        assert_eq!(window.summary().p50_us, 5000.0);
        assert_eq!(window.cycles, 1);
    }

    #[test]
    fn huge_periods_land_in_the_last_bucket() {
        let s = LoopStats::new();
        s.record(10_000_000_000, 2500);
        let sum = s.snapshot().summary();
        assert_eq!(sum.max_us, MAX_BUCKET_US as f64);
        assert_eq!(s.snapshot().max_ns, 10_000_000_000);
    }
}
