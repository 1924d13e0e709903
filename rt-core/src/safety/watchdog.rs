//! Deadline watchdogs on nanosecond timestamps passed in (no clock is read here): drive feedback
//! (missed PDOs: N consecutive servo cycles), drive heartbeats, the ml-worker heartbeat, the
//! operator's console heartbeat, and chunk age. Each has its timeout from
//! [`vca_robot::config::Watchdogs`], a state ([`Freshness`]) and counted transitions.
//!
//! What each one asks of the rest of rt-core ([`WatchdogReport`]):
//! - **drive feedback / heartbeat** lost: [`WatchdogReport::feedback_lost`], an e-stop condition
//!   of the [`crate::lifecycle`] (`EStopSource::FeedbackLost`); every drive fresh is
//!   [`WatchdogReport::communicating`] (`Init -> Disabled`).
//! - **ml-worker** heartbeat lost: [`WatchdogReport::finish_then_hold`]: the executor path accepts
//!   no new chunk, executes what it has stored (the current chunk finishes), then holds (the
//!   lifecycle sees the chunks run out: `Starved`). It clears when the heartbeat is fresh again.
//! - **operator** heartbeat lost: [`WatchdogReport::hold`], the lifecycle's hold input (the arms
//!   hold; chunks are followed again once the operator is back).
//! - **chunk age**: [`ChunkAgeWatchdog::admit`] rejects a chunk whose observation is older than
//!   the configured age; the newest accepted chunk's age is tracked as a deadline too.
//!
//! Never heard from is [`Freshness::NeverSeen`], which counts as absent (not present, not alive),
//! but is not a *loss*: a drive that never answered keeps rt-core in `Init` rather than
//! e-stopping it. Timestamps are ns on one monotonic clock; one that goes backwards is counted
//! and read as age 0 (a feed older than the newest one is ignored).
//!
//! **Real-time safety**: every method is real-time safe (no allocation, no locks, `O(D)` for `D`
//! drives, `O(1)` otherwise); constructors validate the timeouts and are meant for start-up
//! (they allocate nothing either).

use vca_robot::config;

/// Nanoseconds per millisecond.
const NS_PER_MS: u64 = 1_000_000;

/// Whether a watched source is heard from in time.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Hash)]
pub enum Freshness {
    /// Never heard from since start (or since [`Deadline::reset`]).
    #[default]
    NeverSeen,
    /// Heard from within the timeout.
    Fresh,
    /// Heard from once, but not within the timeout.
    Stale,
}

impl Freshness {
    /// `Fresh`.
    pub fn is_fresh(self) -> bool {
        self == Freshness::Fresh
    }
}

/// A watchdog that cannot be built.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum WatchdogError {
    /// A timeout of zero.
    #[error("watchdog timeout {0} must be > 0")]
    ZeroTimeout(&'static str),
    /// A servo rate of zero.
    #[error("servo rate must be > 0 Hz")]
    ZeroRate,
}

/// Transitions of one watchdog, counted since start.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct DeadlineCounters {
    /// `Fresh -> Stale`: losses.
    pub losses: u64,
    /// `NeverSeen` or `Stale` `-> Fresh`.
    pub recoveries: u64,
    /// Timestamps that went backwards (feeds older than the newest, checks before it).
    pub non_monotonic: u64,
}

/// One deadline: fresh while the newest feed is at most `timeout_ns` old.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Deadline {
    /// Timeout, ns.
    timeout_ns: u64,
    /// Newest feed, ns.
    last_ns: Option<u64>,
    /// State at the last check.
    state: Freshness,
    /// Counters.
    counters: DeadlineCounters,
}

impl Deadline {
    /// A deadline of `timeout_ns` (> 0) named `name` in the error.
    pub fn new(name: &'static str, timeout_ns: u64) -> Result<Self, WatchdogError> {
        if timeout_ns == 0 {
            return Err(WatchdogError::ZeroTimeout(name));
        }
        Ok(Self {
            timeout_ns,
            last_ns: None,
            state: Freshness::NeverSeen,
            counters: DeadlineCounters::default(),
        })
    }

    /// The timeout, ns.
    pub fn timeout_ns(&self) -> u64 {
        self.timeout_ns
    }

    /// Records a sign of life stamped `at_ns`. Real-time safe.
    pub fn feed(&mut self, at_ns: u64) {
        match self.last_ns {
            Some(last) if at_ns < last => self.counters.non_monotonic += 1,
            _ => self.last_ns = Some(at_ns),
        }
    }

    /// The state at `now_ns`, counting a change. Real-time safe.
    pub fn check(&mut self, now_ns: u64) -> Freshness {
        let next = match self.age_ns_counted(now_ns) {
            None => Freshness::NeverSeen,
            Some(age) if age <= self.timeout_ns => Freshness::Fresh,
            Some(_) => Freshness::Stale,
        };
        match (self.state, next) {
            (Freshness::Fresh, Freshness::Stale) => self.counters.losses += 1,
            (Freshness::NeverSeen | Freshness::Stale, Freshness::Fresh) => {
                self.counters.recoveries += 1
            }
            _ => {}
        }
        self.state = next;
        next
    }

    /// The state at the last [`Self::check`].
    pub fn state(&self) -> Freshness {
        self.state
    }

    /// Age of the newest feed at `now_ns`, ns (0 when `now_ns` is before it); `None` before the
    /// first feed.
    pub fn age_ns(&self, now_ns: u64) -> Option<u64> {
        self.last_ns.map(|l| now_ns.saturating_sub(l))
    }

    fn age_ns_counted(&mut self, now_ns: u64) -> Option<u64> {
        if self.last_ns.is_some_and(|l| now_ns < l) {
            self.counters.non_monotonic += 1;
        }
        self.age_ns(now_ns)
    }

    /// Counters.
    pub fn counters(&self) -> &DeadlineCounters {
        &self.counters
    }

    /// Forgets the feeds (back to `NeverSeen`), keeping the counters.
    pub fn reset(&mut self) {
        self.last_ns = None;
        self.state = Freshness::NeverSeen;
    }
}

/// Missed feedback PDOs of `D` drives, counted in servo cycles: a drive whose PDOs are missing
/// for `missed_limit` consecutive cycles is [`Freshness::Stale`] (lost).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FeedbackWatchdog<const D: usize> {
    /// Consecutive missed cycles that make a drive lost, >= 1.
    missed_limit: u32,
    /// Per drive: consecutive cycles without feedback.
    missed: [u32; D],
    /// Per drive: state after the last cycle.
    state: [Freshness; D],
    /// Counters over all drives.
    counters: DeadlineCounters,
}

impl<const D: usize> FeedbackWatchdog<D> {
    /// A drive is lost after `missed_limit` (>= 1) consecutive cycles without feedback.
    pub fn new(missed_limit: u32) -> Result<Self, WatchdogError> {
        if missed_limit == 0 {
            return Err(WatchdogError::ZeroTimeout("drive_feedback"));
        }
        Ok(Self {
            missed_limit,
            missed: [0; D],
            state: [Freshness::NeverSeen; D],
            counters: DeadlineCounters::default(),
        })
    }

    /// The cycle count for a timeout of `timeout_ms` at `servo_hz`: `ceil(timeout * rate)`
    /// (20 ms at 250 Hz: 5 cycles).
    pub fn cycles_for(timeout_ms: u32, servo_hz: u32) -> Result<u32, WatchdogError> {
        if timeout_ms == 0 {
            return Err(WatchdogError::ZeroTimeout("drive_feedback_ms"));
        }
        if servo_hz == 0 {
            return Err(WatchdogError::ZeroRate);
        }
        let c = (u64::from(timeout_ms) * u64::from(servo_hz)).div_ceil(1000);
        Ok(u32::try_from(c).unwrap_or(u32::MAX).max(1))
    }

    /// One servo cycle: `received[i]` says whether drive `i`'s feedback PDOs arrived. Returns
    /// the index of the first lost drive, if any. Real-time safe, `O(D)`.
    pub fn cycle(&mut self, received: &[bool; D]) -> Option<usize> {
        let drives = received
            .iter()
            .zip(self.missed.iter_mut())
            .zip(self.state.iter_mut());
        for ((&got, missed), state) in drives {
            let next = if got {
                *missed = 0;
                Freshness::Fresh
            } else if *state == Freshness::NeverSeen {
                Freshness::NeverSeen
            } else {
                *missed = missed.saturating_add(1);
                if *missed >= self.missed_limit {
                    Freshness::Stale
                } else {
                    *state
                }
            };
            match (*state, next) {
                (Freshness::Fresh, Freshness::Stale) => self.counters.losses += 1,
                (Freshness::NeverSeen | Freshness::Stale, Freshness::Fresh) => {
                    self.counters.recoveries += 1
                }
                _ => {}
            }
            *state = next;
        }
        self.first_lost()
    }

    /// The first drive that is lost.
    pub fn first_lost(&self) -> Option<usize> {
        self.state.iter().position(|s| *s == Freshness::Stale)
    }

    /// Every drive is fresh.
    pub fn all_fresh(&self) -> bool {
        self.state.iter().all(|s| s.is_fresh())
    }

    /// Per-drive state.
    pub fn states(&self) -> &[Freshness; D] {
        &self.state
    }

    /// Per-drive consecutive missed cycles.
    pub fn missed(&self) -> &[u32; D] {
        &self.missed
    }

    /// Counters over all drives.
    pub fn counters(&self) -> &DeadlineCounters {
        &self.counters
    }
}

/// A chunk was too old to execute.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("chunk observed {age_ns} ns ago, over the {max_age_ns} ns limit")]
pub struct StaleChunk {
    /// Its age, ns.
    pub age_ns: u64,
    /// The limit, ns.
    pub max_age_ns: u64,
}

/// Chunk age: chunks are admitted only while their observation is at most `max_age_ns` old, and
/// the newest admitted chunk's age is a deadline.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ChunkAgeWatchdog {
    /// Fed with the observation time of each admitted chunk.
    newest: Deadline,
    /// Chunks rejected as too old.
    rejected: u64,
}

impl ChunkAgeWatchdog {
    /// Chunks older than `max_age_ns` (> 0) are stale.
    pub fn new(max_age_ns: u64) -> Result<Self, WatchdogError> {
        Ok(Self {
            newest: Deadline::new("chunk_max_age", max_age_ns)?,
            rejected: 0,
        })
    }

    /// Admits a chunk observed at `observed_ns` arriving at `now_ns`: `Ok` (and recorded as the
    /// newest) when its age is within the limit, else the counted [`StaleChunk`]. Real-time safe.
    pub fn admit(&mut self, observed_ns: u64, now_ns: u64) -> Result<(), StaleChunk> {
        let age_ns = now_ns.saturating_sub(observed_ns);
        if age_ns > self.newest.timeout_ns() {
            self.rejected += 1;
            return Err(StaleChunk {
                age_ns,
                max_age_ns: self.newest.timeout_ns(),
            });
        }
        self.newest.feed(observed_ns);
        Ok(())
    }

    /// Whether the newest admitted chunk is still within the age limit at `now_ns`.
    pub fn check(&mut self, now_ns: u64) -> Freshness {
        self.newest.check(now_ns)
    }

    /// Age of the newest admitted chunk at `now_ns`, ns.
    pub fn age_ns(&self, now_ns: u64) -> Option<u64> {
        self.newest.age_ns(now_ns)
    }

    /// Chunks rejected as too old.
    pub fn rejected(&self) -> u64 {
        self.rejected
    }

    /// The deadline's counters (newest chunk fresh/stale transitions).
    pub fn counters(&self) -> &DeadlineCounters {
        self.newest.counters()
    }
}

/// What the watchdogs say at one servo tick.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct WatchdogReport {
    /// Every drive's feedback and heartbeat are fresh.
    pub communicating: bool,
    /// Some drive's feedback or heartbeat was lost (the first such drive in
    /// [`Self::lost_drive`]): the lifecycle's `feedback_lost`.
    pub feedback_lost: bool,
    /// Index of the first lost drive.
    pub lost_drive: Option<usize>,
    /// The ml-worker heartbeat is fresh.
    pub worker_alive: bool,
    /// The ml-worker is not alive: accept no new chunk, finish the stored ones, then hold.
    pub finish_then_hold: bool,
    /// The operator's console heartbeat is fresh.
    pub operator_present: bool,
    /// The operator is absent: hold (the lifecycle's hold input).
    pub hold: bool,
    /// The newest chunk is older than the age limit (or none was admitted yet).
    pub chunk_stale: bool,
}

/// All of rt-core's watchdogs for `D` drives, with the timeouts of the robot config.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SafetyWatchdogs<const D: usize> {
    /// Missed feedback PDOs.
    pub feedback: FeedbackWatchdog<D>,
    /// CANopen heartbeat of each drive.
    pub drive_heartbeat: [Deadline; D],
    /// ml-worker health reports.
    pub worker: Deadline,
    /// Operator console heartbeats.
    pub operator: Deadline,
    /// Chunk age.
    pub chunk: ChunkAgeWatchdog,
}

impl<const D: usize> SafetyWatchdogs<D> {
    /// The watchdogs of `w` at `servo_hz`.
    pub fn new(w: &config::Watchdogs, servo_hz: u32) -> Result<Self, WatchdogError> {
        let ms = |v: u32| u64::from(v) * NS_PER_MS;
        let hb = Deadline::new("drive_heartbeat_ms", ms(w.drive_heartbeat_ms))?;
        Ok(Self {
            feedback: FeedbackWatchdog::new(FeedbackWatchdog::<D>::cycles_for(
                w.drive_feedback_ms,
                servo_hz,
            )?)?,
            drive_heartbeat: [hb; D],
            worker: Deadline::new("worker_heartbeat_ms", ms(w.worker_heartbeat_ms))?,
            operator: Deadline::new("operator_heartbeat_ms", ms(w.operator_heartbeat_ms))?,
            chunk: ChunkAgeWatchdog::new(ms(w.chunk_max_age_ms))?,
        })
    }

    /// One servo tick at `now_ns`: `pdo_received[i]` says whether drive `i`'s feedback arrived
    /// this cycle (feed heartbeats, worker and operator with their own `feed` beforehand).
    /// Real-time safe, `O(D)`.
    pub fn tick(&mut self, now_ns: u64, pdo_received: &[bool; D]) -> WatchdogReport {
        let lost_pdo = self.feedback.cycle(pdo_received);
        let mut lost_hb = None;
        let mut all_hb = true;
        for (i, d) in self.drive_heartbeat.iter_mut().enumerate() {
            let s = d.check(now_ns);
            all_hb &= s.is_fresh();
            if s == Freshness::Stale && lost_hb.is_none() {
                lost_hb = Some(i);
            }
        }
        let lost_drive = match (lost_pdo, lost_hb) {
            (Some(a), Some(b)) => Some(a.min(b)),
            (a, b) => a.or(b),
        };
        let worker_alive = self.worker.check(now_ns).is_fresh();
        let operator_present = self.operator.check(now_ns).is_fresh();
        let chunk_stale = !self.chunk.check(now_ns).is_fresh();
        WatchdogReport {
            communicating: self.feedback.all_fresh() && all_hb,
            feedback_lost: lost_drive.is_some(),
            lost_drive,
            worker_alive,
            finish_then_hold: !worker_alive,
            operator_present,
            hold: !operator_present,
            chunk_stale,
        }
    }
}
