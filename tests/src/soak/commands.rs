//! The commanded speeds: consecutive `Action`s (the targets rt-core sent at each policy tick)
//! against the joint speed limits, exactly, wherever rt-core's limiter governs the command.
//!
//! The limiter governs in `Homing`, `Idle`, `Executing` and `Starved`. In `Init`, `Disabled`,
//! `Enabling`, `Fault` and `EStop` the command tracks the measured position (the drives are off
//! or quick-stopping, and enabling must not jump), so it moves as the drive does and is not a
//! command of rt-core's. A pair of `Action`s is judged once a status at or after the later one
//! has arrived (the topics are separate queues), and only when every status from the last one
//! at or before the earlier `Action` to the first one at or after the later is in a governed
//! state. Memory is bounded: at most [`PAIRS_MAX`] pairs and [`STATUSES_MAX`] statuses wait.

use std::collections::VecDeque;

use vca_protocol::msg::RtState;

use super::report::{Limits, Report};

/// Most `Action` pairs waiting for their statuses (older ones are dropped unjudged, counted).
pub const PAIRS_MAX: usize = 512;
/// Statuses kept to judge the pairs by (200 ms apart: 12.8 s).
pub const STATUSES_MAX: usize = 64;

/// Whether rt-core's limiter governs the command in `s`.
pub fn governed(s: RtState) -> bool {
    matches!(
        s,
        RtState::Homing | RtState::Idle | RtState::Executing | RtState::Starved
    )
}

/// A pair of consecutive `Action`s.
#[derive(Debug, Clone)]
struct Pair {
    t1: u64,
    t2: u64,
    before: Vec<f32>,
    after: Vec<f32>,
}

/// The commanded-speed check of a session.
#[derive(Debug, Default)]
pub struct CommandCheck {
    prev: Option<(u64, Vec<f32>)>,
    pairs: VecDeque<Pair>,
    /// `(policy tick, governed)` of recent statuses, oldest first.
    statuses: VecDeque<(u64, bool)>,
    /// Pairs dropped unjudged (queue full, or no status before them).
    pub unjudged: u64,
}

impl CommandCheck {
    /// An `Action` of policy tick `t_obs` with joint targets `values`.
    pub fn on_action(&mut self, t_obs: u64, values: Vec<f32>) {
        if let Some((t, before)) = self.prev.take()
            && t_obs > t
        {
            if self.pairs.len() == PAIRS_MAX {
                self.pairs.pop_front();
                self.unjudged += 1;
            }
            self.pairs.push_back(Pair {
                t1: t,
                t2: t_obs,
                before,
                after: values.clone(),
            });
        }
        self.prev = Some((t_obs, values));
    }

    /// A status at policy tick `tick` in `state`.
    pub fn on_status(&mut self, tick: u64, state: RtState) {
        if self.statuses.len() == STATUSES_MAX {
            self.statuses.pop_front();
        }
        self.statuses.push_back((tick, governed(state)));
    }

    /// Judges every pair whose statuses have arrived, `tick_s` seconds per policy tick.
    pub fn judge(&mut self, limits: &Limits, tick_s: f64, report: &mut Report) {
        let Some(&(newest, _)) = self.statuses.back() else {
            return;
        };
        while let Some(p) = self.pairs.front() {
            if p.t2 > newest {
                break;
            }
            let p = self.pairs.pop_front().expect("a front pair");
            // The last status at or before t1, and the first at or after t2.
            let Some(from) = self.statuses.iter().rposition(|&(t, _)| t <= p.t1) else {
                self.unjudged += 1;
                continue;
            };
            let to = self
                .statuses
                .iter()
                .position(|&(t, _)| t >= p.t2)
                .expect("a status at or after t2: checked above");
            if self.statuses.range(from..=to).all(|&(_, g)| g) {
                limits.check_command(&p.before, &p.after, p.t2 - p.t1, tick_s, report);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_pairs_in_governed_states_are_judged_and_a_fast_one_is_a_violation() {
        let limits = Limits {
            axes: vec![(-3.0, 3.0, 1.5)],
            catch_up: false,
        };
        let opts = crate::soak::tests_support::options();
        let mut r = Report::new(&opts, limits.clone());
        let mut c = CommandCheck::default();
        c.on_status(0, RtState::Idle);
        c.on_action(1, vec![0.0]);
        c.on_action(2, vec![0.02]); // 1.0 rad/s over 20 ms: fine
        c.on_action(4, vec![0.08]); // 1.5 rad/s over 2 ticks: at the limit
        c.on_status(4, RtState::Idle);
        c.judge(&limits, 0.02, &mut r);
        assert_eq!((r.command_pairs_checked, r.command_violations), (2, 0));
        assert!(
            (r.max_command_ratio - 1.0).abs() < 1e-5,
            "{}",
            r.max_command_ratio
        );
        // Into EStop: the command follows the measured position, not judged.
        c.on_action(5, vec![0.5]);
        c.on_status(5, RtState::EStop);
        c.on_action(6, vec![0.9]);
        c.on_status(10, RtState::Disabled);
        c.judge(&limits, 0.02, &mut r);
        assert_eq!(r.command_pairs_checked, 2);
        // Governed again, and too fast: counted.
        c.on_status(11, RtState::Idle);
        c.on_action(12, vec![0.0]);
        c.on_action(13, vec![0.04]); // 2 rad/s
        c.on_status(14, RtState::Idle);
        c.judge(&limits, 0.02, &mut r);
        assert_eq!((r.command_pairs_checked, r.command_violations), (3, 1));
    }
}
