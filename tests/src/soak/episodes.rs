//! Fault and e-stop episodes as the soak sees them: when each began (the first `RtStatus` in
//! `Fault` or `EStop`), when the operator first sent `ClearFault` for it, and when rt-core left
//! it; and the attribution of measured over-speed samples to them.
//!
//! Why over-speed is attributed: rt-core's commands never exceed the joint speed limits (the
//! soak checks them separately, from the `Action` topic), but the *measured* speed of a drive can.
//! The e-stops of this soak are the drive feedback watchdog tripping on a scheduling stall of
//! the host (the drives', the hubs' or rt-core's threads are not real-time). The same stall holds
//! back the CAN frames in flight; when the stalled thread runs again, the simulated drive takes
//! several queued RPDO targets and SYNCs at one instant, so its CSP interpolation sees one
//! period for the distance of several and closes it at up to its own velocity limit (2 rad/s for
//! a joint, 4 strokes/s for a gripper in `vca-sim-drives`), above the configured limit the
//! commands keep. A measured excursion from 1 s before an episode's first report ([`LEAD_S`]: the
//! stall starts at least one watchdog timeout before the report, and status comes every 200 ms)
//! to its end is therefore counted as the episode's, not as a limit violation; one anywhere else
//! is a violation. All of it is bounded memory: episodes are a short record each, excursions
//! waiting for attribution are a bounded queue.

use std::collections::VecDeque;

use vca_protocol::msg::{EStopSource, RtState};

/// Seconds before an episode's first report in which a measured over-speed belongs to it.
pub const LEAD_S: f64 = 1.0;

/// Most over-speed samples waiting for attribution (older ones are judged at once).
const PENDING_MAX: usize = 256;

/// Most episodes described in full in the summary (all are counted).
pub const DESCRIBED_MAX: usize = 12;

/// One fault or e-stop episode, times in s since the session's start.
#[derive(Debug, Clone, PartialEq)]
pub struct Episode {
    /// First status in `Fault` or `EStop`.
    pub start_s: f64,
    /// That state.
    pub state: RtState,
    /// The latched e-stop source (`None` for `Fault`).
    pub source: EStopSource,
    /// rt-core's reason text (shortened).
    pub reason: String,
    /// First `ClearFault` the soak sent for it.
    pub first_clear_s: Option<f64>,
    /// First status outside `Fault` and `EStop`.
    pub end_s: Option<f64>,
    /// Largest servo period of the status window that reported it, ms (a stall of rt-core's
    /// own thread shows here; one of the drives' or the hubs' threads does not).
    pub window_max_ms: f64,
}

impl Episode {
    /// Seconds from the first `ClearFault` to the end (to `now_s` while still latched).
    pub fn latched_after_clear_s(&self, now_s: f64) -> f64 {
        match self.first_clear_s {
            Some(c) => self.end_s.unwrap_or(now_s) - c,
            None => 0.0,
        }
    }
}

/// A measured speed over its limit (with the slack of [`super::report`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Excursion {
    /// When the Proprio carrying it arrived, s since the session's start.
    pub at_s: f64,
    /// Axis index (arm by arm: joints, then the gripper).
    pub axis: usize,
    /// Measured speed over the limit (1.0: at the limit).
    pub ratio: f64,
    /// Within the catch-up after a missed target (the CAN noise loses or delays frames and the
    /// speed is at most [`super::report::CATCH_UP_FACTOR`] x the limit).
    pub catch_up: bool,
}

/// The episodes of a session and the over-speed samples attributed to them.
#[derive(Debug, Default)]
pub struct Episodes {
    /// Every episode, in order (a few dozen bytes each).
    pub all: Vec<Episode>,
    /// Over-speed samples within an episode's window.
    pub excursions_in_episodes: u64,
    /// Largest ratio of those.
    pub excursion_max_ratio: f64,
    /// Over-speed samples outside every episode's window within the catch-up bound.
    pub catch_ups: u64,
    /// Largest ratio of those.
    pub catch_up_max_ratio: f64,
    /// Over-speed samples outside every episode's window and over the catch-up bound: limit
    /// violations (the first few kept; all counted in [`Self::outside`]).
    pub excursions_outside: Vec<Excursion>,
    /// Count of those.
    pub outside: u64,
    /// Over-speed samples not yet judged (an episode may still claim them).
    pending: VecDeque<Excursion>,
}

impl Episodes {
    /// The open episode (latched now), if any.
    pub fn open(&self) -> Option<&Episode> {
        self.all.last().filter(|e| e.end_s.is_none())
    }

    /// A status in `state` at `now_s`: opens or closes an episode. Returns `true` when this
    /// status opened one.
    pub fn on_status(
        &mut self,
        now_s: f64,
        state: RtState,
        source: EStopSource,
        reason: &str,
        window_max_ms: f64,
    ) -> bool {
        let faulted = matches!(state, RtState::Fault | RtState::EStop);
        match (faulted, self.all.last_mut().filter(|e| e.end_s.is_none())) {
            (true, None) => {
                self.all.push(Episode {
                    start_s: now_s,
                    state,
                    source,
                    reason: reason.chars().take(120).collect(),
                    first_clear_s: None,
                    end_s: None,
                    window_max_ms,
                });
                self.claim(now_s - LEAD_S);
                true
            }
            (true, Some(e)) => {
                // Fault -> EStop escalates within one episode.
                if e.state != state {
                    e.state = state;
                    e.source = source;
                }
                false
            }
            (false, Some(e)) => {
                e.end_s = Some(now_s);
                false
            }
            (false, None) => false,
        }
    }

    /// The soak sent `ClearFault` at `now_s`.
    pub fn on_clear_sent(&mut self, now_s: f64) {
        if let Some(e) = self.all.last_mut().filter(|e| e.end_s.is_none()) {
            e.first_clear_s.get_or_insert(now_s);
        }
    }

    /// A measured over-speed sample.
    pub fn on_excursion(&mut self, x: Excursion) {
        if self.open().is_some() {
            self.count_in(x);
            return;
        }
        if self.pending.len() == PENDING_MAX
            && let Some(old) = self.pending.pop_front()
        {
            self.judge_outside(old);
        }
        self.pending.push_back(x);
        self.judge_before(x.at_s - LEAD_S);
    }

    /// Judges what no episode can claim any more at `now_s` (and everything at the end).
    pub fn judge_before(&mut self, before_s: f64) {
        while let Some(x) = self.pending.front().copied() {
            if x.at_s >= before_s {
                break;
            }
            self.pending.pop_front();
            self.judge_outside(x);
        }
    }

    /// `x` belongs to no episode: a catch-up, or a violation.
    fn judge_outside(&mut self, x: Excursion) {
        if x.catch_up {
            self.catch_ups += 1;
            self.catch_up_max_ratio = self.catch_up_max_ratio.max(x.ratio);
        } else {
            self.outside += 1;
            if self.excursions_outside.len() < 8 {
                self.excursions_outside.push(x);
            }
        }
    }

    /// The session ended: pending samples are violations (no episode followed them).
    pub fn finish(&mut self) {
        self.judge_before(f64::INFINITY);
    }

    /// Pending samples at or after `from_s` belong to the episode that just opened.
    fn claim(&mut self, from_s: f64) {
        self.judge_before(from_s);
        while let Some(x) = self.pending.pop_front() {
            self.count_in(x);
        }
    }

    fn count_in(&mut self, x: Excursion) {
        self.excursions_in_episodes += 1;
        self.excursion_max_ratio = self.excursion_max_ratio.max(x.ratio);
    }

    /// Clear times (first `ClearFault` to leaving the episode) of the closed episodes, s.
    pub fn clear_times_s(&self) -> Vec<f64> {
        self.all
            .iter()
            .filter(|e| e.end_s.is_some() && e.first_clear_s.is_some())
            .map(|e| e.latched_after_clear_s(0.0))
            .collect()
    }

    /// Episodes still latched more than `max_s` after their first `ClearFault` (at `now_s`
    /// for the open one).
    pub fn latched_longer_than(&self, max_s: f64, now_s: f64) -> Vec<&Episode> {
        self.all
            .iter()
            .filter(|e| e.latched_after_clear_s(now_s) > max_s)
            .collect()
    }

    /// Episodes by latched source (`Fault` for drive faults), counted.
    pub fn by_source(&self) -> Vec<(String, u64)> {
        let mut m = std::collections::BTreeMap::<String, u64>::new();
        for e in &self.all {
            let k = if e.state == RtState::Fault {
                "Fault".to_string()
            } else {
                format!("{:?}", e.source)
            };
            *m.entry(k).or_default() += 1;
        }
        m.into_iter().collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn x(at_s: f64) -> Excursion {
        Excursion {
            at_s,
            axis: 3,
            ratio: 1.3,
            catch_up: false,
        }
    }

    #[test]
    fn an_episode_claims_the_excursions_of_its_lead_in_and_its_duration_only() {
        let mut e = Episodes::default();
        e.on_excursion(x(1.0)); // 9 s before the episode: a violation
        e.on_excursion(x(9.5)); // in the lead-in
        assert!(e.on_status(
            10.0,
            RtState::EStop,
            EStopSource::FeedbackLost,
            "feedback",
            4.0
        ));
        e.on_excursion(x(10.1)); // during
        e.on_clear_sent(10.2);
        e.on_clear_sent(10.4);
        assert!(!e.on_status(11.0, RtState::Disabled, EStopSource::None, "", 4.0));
        e.on_excursion(x(13.0)); // after, and no episode follows
        e.on_excursion(Excursion {
            catch_up: true,
            ..x(20.0)
        }); // within the catch-up bound: counted apart
        e.finish();
        assert_eq!((e.catch_ups, e.outside), (1, 2));
        assert_eq!(e.excursions_in_episodes, 2);
        assert_eq!(
            e.excursions_outside
                .iter()
                .map(|x| x.at_s)
                .collect::<Vec<_>>(),
            vec![1.0, 13.0]
        );
        let t = e.clear_times_s();
        assert_eq!(t.len(), 1);
        assert!((t[0] - 0.8).abs() < 1e-9, "{t:?}");
    }

    #[test]
    fn a_latched_episode_is_reported_once_past_its_bound() {
        let mut e = Episodes::default();
        e.on_status(5.0, RtState::Fault, EStopSource::None, "drive fault", 4.0);
        e.on_status(5.2, RtState::EStop, EStopSource::FeedbackLost, "", 4.0);
        e.on_clear_sent(5.4);
        assert_eq!(e.all.len(), 1, "escalation stays one episode");
        assert_eq!(e.all[0].source, EStopSource::FeedbackLost);
        assert!(e.latched_longer_than(30.0, 35.0).is_empty());
        assert_eq!(e.latched_longer_than(30.0, 35.5).len(), 1);
        assert!(e.clear_times_s().is_empty(), "still open");
        assert_eq!(e.by_source(), vec![("FeedbackLost".to_string(), 1)]);
    }
}
