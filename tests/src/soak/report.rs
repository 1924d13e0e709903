//! What a soak saw, its pass/fail checks, and the summary it prints (`name value unit` lines,
//! then a table per process).

use std::collections::BTreeMap;
use std::fmt::Write as _;

use vca_hw_drivers::can::HubStats;
use vca_protocol::msg::{Proprio, RtStatus};
use vca_robot::config::RobotConfig;

use super::Options;
use super::episodes::{DESCRIBED_MAX, Episodes, Excursion};
use super::procs::RssTrack;

/// Position and speed limits of every axis (arm by arm: joints, then the gripper).
#[derive(Debug, Clone)]
pub struct Limits {
    /// `(min, max, max_velocity)` per axis: rad and rad/s (gripper: 0..1 and 1/s).
    pub axes: Vec<(f64, f64, f64)>,
    /// The CAN hubs lose or delay frames: measured speeds up to [`CATCH_UP_FACTOR`] x the limit
    /// are the drives' catch-up after a missed target, not violations.
    pub catch_up: bool,
}

/// Slack on measured positions, rad: the drives' position loop may overshoot a command at the
/// limit by its following error (the commands themselves are exact: see the fuzz target
/// `chunk_executor` and rt-core's limiter tests).
pub const POSITION_SLACK: f64 = 0.02;
/// Slack on measured gripper openings (stroke fractions): the simulated gripper's position loop
/// overshoots its open end stop by up to 0.03 when commanded fully open (measured), as a
/// real jaw against its stop would show compliance.
pub const GRIPPER_SLACK: f64 = 0.05;
/// Slack on measured speeds: a fraction of `max_velocity` plus this many rad/s (the drives'
/// velocity actual carries their position loop's corrections, which the command does not).
/// A measured speed over it is a violation unless it falls in a fault or e-stop episode's window
/// (see [`super::episodes`] for why).
pub const SPEED_SLACK_FRACTION: f64 = 0.15;
/// See [`SPEED_SLACK_FRACTION`].
pub const SPEED_SLACK_ABS: f64 = 0.05;
/// Measured speed, as a multiple of the limit (plus [`SPEED_SLACK_ABS`]), that a drive may
/// reach catching up after a target it missed at its SYNC (a frame lost, or a packet delayed by
/// more than a period: the hubs' noise). The commanded step is at the limit; a drive that missed
/// one or two targets is one or two periods behind, and its position loop closes that
/// following error `e` at up to `sqrt(2 a e)` above the feed-forward. For the simulated drives
/// (`vca-sim-mock`: joints 20 rad/s^2 and 2 rad/s at most, grippers 40 strokes/s^2) at the
/// limits of config/sim.toml (1.5 rad/s, 2 strokes/s) and two missed 4 ms periods: joints
/// 1.5 + sqrt(2 * 20 * 0.012) > 2.0, so the drive's own 2.0 rad/s (1.33 x); grippers
/// 2 + sqrt(2 * 40 * 0.016) = 3.13 strokes/s (1.57 x). Measured, not commanded: the commands are
/// checked exactly ([`COMMAND_TOLERANCE`]).
pub const CATCH_UP_FACTOR: f64 = 1.6;
/// Bins of [`Report::period_p99_bins`] (0.1 ms each).
pub const PERIOD_BINS: usize = 1000;
/// Relative tolerance on *commanded* speeds (from consecutive `Action`s): the limiter keeps
/// them at or below the limit exactly; this covers the `f32` of the message only.
pub const COMMAND_TOLERANCE: f64 = 1e-3;
/// Absolute tolerance on commanded speeds, rad/s: `f32` rounding of positions up to ~3 rad
/// (2.4e-7 rad) over one 20 ms policy tick, with a margin.
pub const COMMAND_TOLERANCE_ABS: f64 = 1e-4;

impl Limits {
    /// The limits of `cfg`; `catch_up`: the CAN noise loses or delays frames (see
    /// [`CATCH_UP_FACTOR`]).
    pub fn from_config(cfg: &RobotConfig, catch_up: bool) -> Self {
        let axes = cfg
            .arms
            .iter()
            .flat_map(|a| {
                a.joint
                    .iter()
                    .map(|j| (j.position_min, j.position_max, j.velocity_max))
                    .chain(std::iter::once((0.0, 1.0, a.gripper.velocity_max)))
            })
            .collect();
        Self { axes, catch_up }
    }

    /// Counts the axes of `p` outside their position limits (with the slack above) into
    /// `report`, and hands its speeds over the limit to the episodes' attribution (`at_s`: when
    /// it arrived, s since the session's start).
    pub fn check(&self, p: &Proprio, report: &mut Report, at_s: f64) {
        for (i, &(lo, hi, vmax)) in self.axes.iter().enumerate() {
            let (Some(&q), Some(&v)) = (p.joint_positions.get(i), p.joint_velocities.get(i)) else {
                continue;
            };
            let over = (lo - q).max(q - hi).max(0.0);
            let gripper = (lo, hi) == (0.0, 1.0);
            let slack = if gripper {
                report.max_gripper_excess = report.max_gripper_excess.max(over);
                GRIPPER_SLACK
            } else {
                report.max_position_excess = report.max_position_excess.max(over);
                POSITION_SLACK
            };
            if over > slack || !q.is_finite() {
                report.violations += 1;
                if report.violation_examples.len() < 5 {
                    report
                        .violation_examples
                        .push(format!("axis {i} at {q:.4} outside [{lo}, {hi}]"));
                }
            }
            let ratio = v.abs() / vmax;
            report.max_speed_ratio = report.max_speed_ratio.max(ratio);
            if !v.is_finite() {
                report.violations += 1;
            } else if v.abs() > vmax * (1.0 + SPEED_SLACK_FRACTION) + SPEED_SLACK_ABS {
                report.episodes.on_excursion(Excursion {
                    at_s,
                    axis: i,
                    ratio,
                    catch_up: self.catch_up && v.abs() <= vmax * CATCH_UP_FACTOR + SPEED_SLACK_ABS,
                });
            }
        }
    }

    /// Checks the commands of two `Action`s `ticks` policy ticks of `tick_s` seconds apart
    /// against the speed limits (exactly, up to [`COMMAND_TOLERANCE`]); counts into `report`.
    pub fn check_command(
        &self,
        before: &[f32],
        after: &[f32],
        ticks: u64,
        tick_s: f64,
        report: &mut Report,
    ) {
        if ticks == 0 {
            return;
        }
        let dt = ticks as f64 * tick_s;
        report.command_pairs_checked += 1;
        for (i, (&(_, _, vmax), (&a, &b))) in
            self.axes.iter().zip(before.iter().zip(after)).enumerate()
        {
            let v = (f64::from(b) - f64::from(a)).abs() / dt;
            report.max_command_ratio = report.max_command_ratio.max(v / vmax);
            if v > vmax * (1.0 + COMMAND_TOLERANCE) + COMMAND_TOLERANCE_ABS || !v.is_finite() {
                report.command_violations += 1;
                if report.violation_examples.len() < 5 {
                    report.violation_examples.push(format!(
                        "axis {i} commanded at {v:.3} rad/s over {ticks} policy ticks, limit {vmax}"
                    ));
                }
            }
        }
    }
}

/// Everything a soak saw.
#[derive(Debug)]
pub struct Report {
    /// The limits checked.
    pub limits: Limits,
    /// Whether an unexplained fault or e-stop fails the soak (otherwise it is reported only:
    /// on a loaded host without real-time scheduling a stall of the processes trips the drive
    /// feedback watchdog with no fault in the software).
    pub strict: bool,
    /// Allowed RSS growth: MiB, and fraction of the first sample.
    pub rss_growth: (f64, f64),
    /// Start-up time (hubs, drives, rt-core, the scene), s.
    pub startup_s: f64,
    /// Length of the session, s.
    pub duration_s: f64,
    /// When the soak stopped watching (the session and the time given to a recovery or a
    /// latched episode under way at its end), s since the session's start.
    pub ended_s: f64,
    /// rt-core was enabled at least once.
    pub enabled: bool,
    /// Proprio messages checked against the limits.
    pub proprio_checked: u64,
    /// Measured positions or speeds outside the limits.
    pub violations: u64,
    /// The first few violations.
    pub violation_examples: Vec<String>,
    /// Largest distance outside a position range, rad.
    pub max_position_excess: f64,
    /// Largest distance outside a gripper's range, stroke fraction.
    pub max_gripper_excess: f64,
    /// Largest measured speed over its limit (1.0: at the limit).
    pub max_speed_ratio: f64,
    /// RtStatus samples per state.
    pub state_samples: BTreeMap<String, u64>,
    /// State changes seen.
    pub transitions: u64,
    /// Fault and e-stop episodes (none is injected: each is unexplained), their clear times,
    /// and the measured over-speed attributed to them.
    pub episodes: Episodes,
    /// Longest an episode may stay latched after the first `ClearFault`, s.
    pub max_latched_s: f64,
    /// Pairs of consecutive `Action`s whose commanded speeds were checked.
    pub command_pairs_checked: u64,
    /// Commanded speeds over the limit (must be 0).
    pub command_violations: u64,
    /// Largest commanded speed over its limit (1.0: at the limit).
    pub max_command_ratio: f64,
    /// Action pairs not judged (their statuses were not kept).
    pub commands_unjudged: u64,
    /// Servo period p99 of each status window (about 200 ms) after the warm-up, in 0.1 ms
    /// bins up to 100 ms (the last bin holds everything above): a fixed array.
    pub period_p99_bins: Box<[u32; PERIOD_BINS]>,
    /// Largest servo period of any status window after the warm-up, us.
    pub period_max_us: f64,
    /// Prompts sent.
    pub prompts: u64,
    /// Resets sent.
    pub resets: u64,
    /// Worker restarts done.
    pub restarts: u64,
    /// Seconds from each kill to rt-core following with the worker alive again.
    pub recoveries_s: Vec<f64>,
    /// Restarts after which rt-core did not return to a commanded state within 40 s.
    pub not_recovered: u64,
    /// Processes that died unexpectedly (with their log).
    pub died: Vec<String>,
    /// Operator commands that could not be published.
    pub bus_errors: u64,
    /// Scene events: prompts taken, grasps, objects placed at their goal.
    pub scene_prompts: u64,
    /// See [`Report::scene_prompts`].
    pub grasps: u64,
    /// See [`Report::scene_prompts`].
    pub placed: u64,
    /// Resident memory per process role, KiB (vca-sim-scene: its last instance).
    pub rss: BTreeMap<String, RssTrack>,
    /// RSS of each killed vca-sim-scene instance just before the kill, KiB.
    pub scene_rss_before_kill: Vec<u64>,
    /// The first RtStatus after the warm-up, and the last.
    pub first_status: Option<RtStatus>,
    /// See [`Report::first_status`].
    pub last_status: Option<RtStatus>,
    /// The two CAN hubs' counters (noise included).
    pub hubs: Vec<HubStats>,
}

impl Report {
    /// An empty report for `opts`.
    pub fn new(opts: &Options, limits: Limits) -> Self {
        Self {
            limits,
            strict: opts.strict,
            rss_growth: (opts.rss_growth_mib, opts.rss_growth_fraction),
            startup_s: 0.0,
            duration_s: 0.0,
            ended_s: 0.0,
            enabled: false,
            proprio_checked: 0,
            violations: 0,
            violation_examples: Vec::new(),
            max_position_excess: 0.0,
            max_gripper_excess: 0.0,
            max_speed_ratio: 0.0,
            state_samples: BTreeMap::new(),
            transitions: 0,
            episodes: Episodes::default(),
            max_latched_s: opts.max_latched_s,
            command_pairs_checked: 0,
            command_violations: 0,
            max_command_ratio: 0.0,
            commands_unjudged: 0,
            period_p99_bins: Box::new([0; PERIOD_BINS]),
            period_max_us: 0.0,
            prompts: 0,
            resets: 0,
            restarts: 0,
            recoveries_s: Vec::new(),
            not_recovered: 0,
            died: Vec::new(),
            bus_errors: 0,
            scene_prompts: 0,
            grasps: 0,
            placed: 0,
            rss: BTreeMap::new(),
            scene_rss_before_kill: Vec::new(),
            first_status: None,
            last_status: None,
            hubs: Vec::new(),
        }
    }

    /// Records one status window's servo period p99 and max (us).
    pub fn period_window(&mut self, p99_us: f64, max_us: f64) {
        if p99_us.is_finite() && p99_us >= 0.0 {
            let bin = ((p99_us / 100.0) as usize).min(PERIOD_BINS - 1);
            self.period_p99_bins[bin] += 1;
        }
        if max_us.is_finite() {
            self.period_max_us = self.period_max_us.max(max_us);
        }
    }

    /// The `q` quantile of the windows' p99 (us, the upper edge of its 0.1 ms bin).
    pub fn period_p99_quantile_us(&self, q: f64) -> f64 {
        let total: u64 = self.period_p99_bins.iter().map(|&n| u64::from(n)).sum();
        if total == 0 {
            return 0.0;
        }
        let rank = ((q * total as f64).ceil() as u64).max(1);
        let mut seen = 0;
        for (i, &n) in self.period_p99_bins.iter().enumerate() {
            seen += u64::from(n);
            if seen >= rank {
                return (i as f64 + 1.0) * 100.0;
            }
        }
        PERIOD_BINS as f64 * 100.0
    }

    /// Counts one stdout line of vca-sim-scene.
    pub fn scene_line(&mut self, line: &str) {
        if line.contains("event prompt") {
            self.scene_prompts += 1;
        }
        if line.contains("event grasped") {
            self.grasps += 1;
        }
        if line.contains("at_goal=true") {
            self.placed += 1;
        }
    }

    /// Allowed growth of a process whose first sample was `start_kib`, KiB.
    pub fn rss_bound_kib(&self, start_kib: u64) -> i64 {
        (self.rss_growth.0 * 1024.0 + self.rss_growth.1 * start_kib as f64) as i64
    }

    /// Why the soak failed (empty: it passed).
    pub fn failures(&self) -> Vec<String> {
        let mut f = Vec::new();
        f.extend(self.died.iter().map(|d| format!("died: {d}")));
        if !self.enabled {
            f.push("rt-core was never enabled".into());
        }
        let violations = self.limit_violations();
        if violations > 0 {
            let speeds = self.episodes.excursions_outside.iter().take(5).map(|x| {
                format!(
                    "axis {} measured at {:.2} x its speed limit at t={:.1}s, outside every e-stop and over the catch-up bound",
                    x.axis, x.ratio, x.at_s
                )
            });
            let examples: Vec<String> = self
                .violation_examples
                .iter()
                .cloned()
                .chain(speeds)
                .collect();
            f.push(format!(
                "{violations} limit violations: {}",
                examples.join("; ")
            ));
        }
        if self.strict {
            f.extend(
                self.episodes
                    .all
                    .iter()
                    .map(|e| format!("unexplained state: {}", describe(e))),
            );
        }
        for e in self
            .episodes
            .latched_longer_than(self.max_latched_s, self.ended_s)
        {
            f.push(format!(
                "latched {:.1} s after the first ClearFault (bound {:.0} s): {}",
                e.latched_after_clear_s(self.ended_s),
                self.max_latched_s,
                describe(e)
            ));
        }
        if let Some(e) = self
            .episodes
            .all
            .iter()
            .find(|e| e.end_s.is_none() && e.first_clear_s.is_none())
        {
            f.push(format!("never sent ClearFault for: {}", describe(e)));
        }
        if self.not_recovered > 0 {
            f.push(format!(
                "{} worker restarts without rt-core back in a commanded state",
                self.not_recovered
            ));
        }
        for (name, t) in &self.rss {
            if let Some(start) = t.start
                && t.growth() > self.rss_bound_kib(start)
            {
                f.push(format!(
                    "{name}: RSS grew {} KiB (from {start} KiB), bound {} KiB",
                    t.growth(),
                    self.rss_bound_kib(start)
                ));
            }
        }
        if let Some(s) = &self.last_status {
            let r = &s.rejected;
            let bad = r.malformed + r.non_finite + r.wrong_dimension + r.unknown_version;
            if bad > 0 {
                f.push(format!(
                    "rt-core rejected {bad} malformed, non-finite or wrong-dimension chunks from the scripted expert"
                ));
            }
        } else {
            f.push("no RtStatus received".into());
        }
        f
    }

    /// The summary: `name value unit` lines, then the per-process memory table and the state
    /// table.
    pub fn summary(&self) -> String {
        let mut o = String::new();
        let mut line = |name: &str, value: String, unit: &str| {
            let _ = writeln!(o, "soak_{name} {value} {unit}");
        };
        line("duration", format!("{:.1}", self.duration_s), "s");
        line("startup", format!("{:.1}", self.startup_s), "s");
        line("prompts", self.prompts.to_string(), "count");
        line("resets", self.resets.to_string(), "count");
        line("worker_restarts", self.restarts.to_string(), "count");
        line(
            "worker_recovered",
            self.recoveries_s.len().to_string(),
            "count",
        );
        let (mean, max) = if self.recoveries_s.is_empty() {
            (0.0, 0.0)
        } else {
            (
                self.recoveries_s.iter().sum::<f64>() / self.recoveries_s.len() as f64,
                self.recoveries_s.iter().copied().fold(0.0, f64::max),
            )
        };
        line("worker_recovery_mean", format!("{mean:.2}"), "s");
        line("worker_recovery_max", format!("{max:.2}"), "s");
        line(
            "worker_not_recovered",
            self.not_recovered.to_string(),
            "count",
        );
        line(
            "scene_prompts_taken",
            self.scene_prompts.to_string(),
            "count",
        );
        line("scene_grasps", self.grasps.to_string(), "count");
        line("scene_objects_placed", self.placed.to_string(), "count");
        line("proprio_checked", self.proprio_checked.to_string(), "count");
        line(
            "limit_violations",
            self.limit_violations().to_string(),
            "count",
        );
        line("position_violations", self.violations.to_string(), "count");
        line(
            "speed_violations_outside_estops",
            self.episodes.outside.to_string(),
            "count",
        );
        line(
            "speed_catch_ups",
            self.episodes.catch_ups.to_string(),
            "count",
        );
        line(
            "speed_catch_up_max_ratio",
            format!("{:.3}", self.episodes.catch_up_max_ratio),
            "ratio",
        );
        line(
            "speed_excursions_in_estops",
            self.episodes.excursions_in_episodes.to_string(),
            "count",
        );
        line(
            "speed_excursion_max_ratio",
            format!("{:.3}", self.episodes.excursion_max_ratio),
            "ratio",
        );
        line(
            "command_pairs_checked",
            self.command_pairs_checked.to_string(),
            "count",
        );
        line(
            "command_speed_violations",
            self.command_violations.to_string(),
            "count",
        );
        line(
            "command_pairs_unjudged",
            self.commands_unjudged.to_string(),
            "count",
        );
        line(
            "max_command_speed_ratio",
            format!("{:.4}", self.max_command_ratio),
            "ratio",
        );
        line(
            "max_position_excess",
            format!("{:.4}", self.max_position_excess),
            "rad",
        );
        line(
            "max_gripper_excess",
            format!("{:.4}", self.max_gripper_excess),
            "stroke",
        );
        line(
            "max_speed_ratio",
            format!("{:.3}", self.max_speed_ratio),
            "ratio",
        );
        let eps = &self.episodes;
        line("unexplained_states", eps.all.len().to_string(), "count");
        line("estops", eps.all.len().to_string(), "count");
        let by: Vec<String> = eps
            .by_source()
            .iter()
            .map(|(k, n)| format!("{k}={n}"))
            .collect();
        line("estops_by_source", format!("[{}]", by.join(",")), "counts");
        let clears = eps.clear_times_s();
        line("estops_cleared", clears.len().to_string(), "count");
        let (cmean, cmax) = mean_max(&clears);
        line("estop_clear_mean", format!("{cmean:.2}"), "s");
        line("estop_clear_max", format!("{cmax:.2}"), "s");
        line(
            "estop_clear_p95",
            format!("{:.2}", quantile(&clears, 0.95)),
            "s",
        );
        let longest = eps
            .all
            .iter()
            .map(|e| e.latched_after_clear_s(self.ended_s))
            .fold(0.0, f64::max);
        line(
            "estop_latched_after_clear_max",
            format!("{longest:.2}"),
            "s",
        );
        line(
            "estops_over_bound",
            eps.latched_longer_than(self.max_latched_s, self.ended_s)
                .len()
                .to_string(),
            "count",
        );
        let latched_s: f64 = eps
            .all
            .iter()
            .map(|e| e.end_s.unwrap_or(self.ended_s) - e.start_s)
            .sum();
        let mut stall: Vec<f64> = eps.all.iter().map(|e| e.window_max_ms).collect();
        stall.sort_by(f64::total_cmp);
        line(
            "estop_window_period_max_median",
            format!("{:.1}", stall.get(stall.len() / 2).copied().unwrap_or(0.0)),
            "ms",
        );
        line(
            "estop_time_share",
            format!("{:.1}", 100.0 * latched_s / self.ended_s.max(1e-9)),
            "%",
        );
        line("state_transitions", self.transitions.to_string(), "count");
        line("processes_died", self.died.len().to_string(), "count");
        if let Some(s) = &self.last_status {
            let first = self.first_status.as_ref();
            let since = |f: fn(&RtStatus) -> u64| f(s).saturating_sub(first.map_or(0, f));
            line("rt_state_end", format!("{:?}", s.state), "state");
            line("rt_chunks_accepted", s.chunks_accepted.to_string(), "count");
            line(
                "rt_chunks_rejected",
                s.rejected.total().to_string(),
                "count",
            );
            let reasons: Vec<String> = s
                .rejected
                .by_reason()
                .iter()
                .map(|(name, n)| format!("{name}={n}"))
                .collect();
            line("rt_rejected_by_reason", reasons.join(","), "counts");
            line(
                "rt_starvation_events",
                s.starvation_events.to_string(),
                "count",
            );
            line(
                "rt_limit_interventions",
                s.limit_interventions.to_string(),
                "count",
            );
            line("rt_workspace_holds", s.workspace_holds.to_string(), "count");
            line(
                "rt_arm_distance_holds",
                s.arm_distance_holds.to_string(),
                "count",
            );
            line(
                "rt_deadline_misses",
                s.loop_stats.overruns.to_string(),
                "count",
            );
            line(
                "rt_deadline_misses_after_warmup",
                since(|s| s.loop_stats.overruns).to_string(),
                "count",
            );
            line("rt_servo_ticks", s.servo_tick.to_string(), "ticks");
            line(
                "rt_period_p99",
                format!("{:.0}", s.loop_stats.period_p99_us),
                "us",
            );
            line(
                "rt_period_max",
                format!("{:.0}", s.loop_stats.period_max_us),
                "us",
            );
            line(
                "rt_period_p99_window_median",
                format!("{:.0}", self.period_p99_quantile_us(0.5)),
                "us",
            );
            line(
                "rt_period_p99_window_p99",
                format!("{:.0}", self.period_p99_quantile_us(0.99)),
                "us",
            );
            line(
                "rt_period_max_session",
                format!("{:.0}", self.period_max_us),
                "us",
            );
            let errors: u64 = s.buses.iter().map(|b| b.error_frames).sum();
            line("rt_can_error_frames", errors.to_string(), "count");
        }
        let sum = |f: fn(&HubStats) -> u64| self.hubs.iter().map(f).sum::<u64>();
        line(
            "can_packets_relayed",
            sum(|h| h.packets_out).to_string(),
            "count",
        );
        line(
            "can_frames_dropped",
            sum(|h| h.noise_dropped).to_string(),
            "count",
        );
        line(
            "can_frames_duplicated",
            sum(|h| h.noise_duplicated).to_string(),
            "count",
        );
        line(
            "can_packets_delayed",
            sum(|h| h.noise_delayed).to_string(),
            "count",
        );
        for (name, t) in &self.rss {
            let n = name.replace('-', "_");
            line(
                &format!("rss_start_{n}"),
                format!("{:.1}", t.start.unwrap_or(0) as f64 / 1024.0),
                "MiB",
            );
            line(
                &format!("rss_end_{n}"),
                format!("{:.1}", t.end.unwrap_or(0) as f64 / 1024.0),
                "MiB",
            );
        }
        let _ = writeln!(
            o,
            "\n{:<16} {:>11} {:>11} {:>11} {:>11} {:>11}",
            "process", "rss start", "rss end", "rss max", "growth", "bound"
        );
        for (name, t) in &self.rss {
            let start = t.start.unwrap_or(0);
            let _ = writeln!(
                o,
                "{:<16} {:>7.1} MiB {:>7.1} MiB {:>7.1} MiB {:>7.1} MiB {:>7.1} MiB",
                name,
                start as f64 / 1024.0,
                t.end.unwrap_or(0) as f64 / 1024.0,
                t.max as f64 / 1024.0,
                t.growth() as f64 / 1024.0,
                self.rss_bound_kib(start) as f64 / 1024.0
            );
        }
        if !self.scene_rss_before_kill.is_empty() {
            let mib: Vec<String> = self
                .scene_rss_before_kill
                .iter()
                .map(|k| format!("{:.1}", *k as f64 / 1024.0))
                .collect();
            let _ = writeln!(o, "vca-sim-scene RSS at each kill: {} MiB", mib.join(", "));
        }
        let total: u64 = self.state_samples.values().sum();
        let _ = writeln!(o, "\n{:<12} {:>8} {:>7}", "rt state", "samples", "share");
        for (state, n) in &self.state_samples {
            let _ = writeln!(
                o,
                "{:<12} {:>8} {:>6.1}%",
                state,
                n,
                100.0 * *n as f64 / total.max(1) as f64
            );
        }
        for e in self.episodes.all.iter().take(DESCRIBED_MAX) {
            let _ = writeln!(o, "episode: {}", describe(e));
        }
        if self.episodes.all.len() > DESCRIBED_MAX {
            let _ = writeln!(
                o,
                "episode: ... {} more (counted above)",
                self.episodes.all.len() - DESCRIBED_MAX
            );
        }
        o
    }

    /// Measured positions out of range, non-finite measurements, measured over-speed outside
    /// every e-stop episode's window, and commanded over-speed.
    pub fn limit_violations(&self) -> u64 {
        self.violations + self.episodes.outside + self.command_violations
    }
}

/// One line for an episode.
fn describe(e: &super::episodes::Episode) -> String {
    let opt = |v: Option<f64>| v.map_or("-".to_string(), |t| format!("{t:.1}s"));
    format!(
        "t={:.1}s {:?} ({:?}: {}), servo period max {:.1} ms in its status window, first ClearFault {}, cleared {}",
        e.start_s,
        e.state,
        e.source,
        e.reason,
        e.window_max_ms,
        opt(e.first_clear_s),
        opt(e.end_s)
    )
}

/// Mean and largest of `v` (0 for none).
fn mean_max(v: &[f64]) -> (f64, f64) {
    if v.is_empty() {
        return (0.0, 0.0);
    }
    (
        v.iter().sum::<f64>() / v.len() as f64,
        v.iter().copied().fold(0.0, f64::max),
    )
}

/// The `q` quantile of `v` (nearest rank; 0 for none).
fn quantile(v: &[f64], q: f64) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    s[((q * s.len() as f64).ceil() as usize).clamp(1, s.len()) - 1]
}
