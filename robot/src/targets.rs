//! Which prompted class drives the policy, and when a target is done: one rule for every
//! process that acts on the operator's clicks (vca-ml for a learned policy, vca-sim-scene for
//! the scripted expert).
//!
//! `[policy] targets = "last"` (default): the last prompted (or `SelectClass`ed) class drives.
//! `targets = "queue"`: the prompted classes form a queue worked in click order (the paper's
//! stated future work): the front class drives until it is **done**, then the next one does.
//!
//! **Done** is decided from what the real system observes (rt-core's Proprio, the tracker's
//! Masks), not from the simulator's judge: the arms **rest at home** (every axis within
//! [`AT_HOME`] of `[[arm]] home` for [`REST_S`] seconds of policy ticks, `Proprio::t_obs`), and
//! - they have left home since the class began to drive (some axis farther than
//!   [`LEFT_HOME`]): the policies here end every pick and place at home with the grippers open
//!   (the expert by construction, learned policies from its demonstrations), so a rest at home
//!   after moving ends the task's attempt, whether or not the object was sorted; or
//! - its mask has gone (once seen, absent from [`ABSENT_TO_ADVANCE`] consecutive `Masks`): the
//!   object left the view or the tracker lost it, and the policy has nothing to do.
//!
//! A mask that goes while the arms are away (the gripper hiding the object in the grasp, the
//! object carried out of view) ends nothing: the queue moves on only between tasks. Without a
//! home pose (a config that is not a whole robot config) nothing ends a target by itself: a
//! flickering mask must not switch targets; `SelectClass` and a reset still move on.
//!
//! In both modes a `SelectClass` command selects its class at once (in the queue: moves it to
//! the front), and a `Reset` prompt of a class removes it.

use serde::Deserialize;
use vca_protocol::msg::{CommandKind, Masks, OperatorCommand, Prompt, PromptKind, Proprio};

/// Consecutive `Masks` without the front class (after it was present) after which its mask
/// counts as gone.
pub const ABSENT_TO_ADVANCE: u32 = 5;
/// How far from home (rad for joints; the gripper's [0, 1] opening) some axis must have been
/// for the arms to count as having left home for the current target.
pub const LEFT_HOME: f64 = 0.2;
/// Every axis within this of home (same units) counts as at home.
pub const AT_HOME: f64 = 0.1;
/// Seconds at home, after having left it, that end the current target.
pub const REST_S: f64 = 1.0;

/// How the driving class is chosen (`[policy] targets`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TargetMode {
    /// The last prompted (or `SelectClass`ed) class.
    #[default]
    Last,
    /// Prompted classes one after another, in prompt order.
    Queue,
}

impl TargetMode {
    /// The name used in the config.
    pub fn name(self) -> &'static str {
        match self {
            TargetMode::Last => "last",
            TargetMode::Queue => "queue",
        }
    }
}

/// Why the front class's turn ended (queue mode), returned when the queue moves on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Done {
    /// The arms rest at home after having left it for this class.
    Rested,
    /// The arms rest at home and its mask has gone.
    MaskGone,
}

/// The queue moved on: `class` is done (`why`), `next` drives now (`None`: the queue is
/// empty).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Advance {
    /// The class whose turn ended.
    pub class: u8,
    /// Why.
    pub why: Done,
    /// The class driving now.
    pub next: Option<u8>,
}

/// The selection state, fed with prompts, commands, masks and proprio.
#[derive(Debug, Clone, Default)]
pub struct TargetSelector {
    mode: TargetMode,
    /// Home pose in `Proprio::joint_positions` order (arm by arm, joints then gripper); empty:
    /// the rest rule is off.
    home: Vec<f64>,
    /// Policy ticks at home that end a target ([`REST_S`] at the policy rate, at least 1).
    rest_ticks: u64,
    /// Prompted classes still tracked, oldest first (queue order).
    order: Vec<u8>,
    selected: Option<u8>,
    /// The selected class's mask has been present since it was selected.
    seen: bool,
    /// Consecutive masks without it since.
    absent: u32,
    /// The arms have left home since the class was selected.
    left_home: bool,
    /// Policy tick since which the arms are at home (after having left it).
    home_since: Option<u64>,
}

impl TargetSelector {
    /// No class selected yet. `home`: the robot's home pose in `Proprio::joint_positions`
    /// order (empty: no target ends by itself); `policy_hz`: the rate of `t_obs`.
    pub fn new(mode: TargetMode, home: Vec<f64>, policy_hz: f64) -> Self {
        TargetSelector {
            mode,
            home,
            rest_ticks: ((REST_S * policy_hz).round() as u64).max(1),
            ..Default::default()
        }
    }

    /// A selector for `config`: its `[policy] targets`, its arms' home poses, its policy rate.
    pub fn for_robot(config: &crate::config::RobotConfig) -> Self {
        let home = config
            .arms
            .iter()
            .flat_map(|a| a.home.iter().copied())
            .collect();
        Self::new(
            config.policy.targets,
            home,
            f64::from(config.rates.policy_hz),
        )
    }

    /// The mode.
    pub fn mode(&self) -> TargetMode {
        self.mode
    }

    /// The class driving the policy, if any.
    pub fn selected(&self) -> Option<u8> {
        self.selected
    }

    /// Classes waiting after the selected one (queue mode), in order.
    pub fn queued(&self) -> Vec<u8> {
        self.order
            .iter()
            .copied()
            .filter(|&c| Some(c) != self.selected)
            .collect()
    }

    fn select(&mut self, class: Option<u8>) {
        if class != self.selected {
            self.seen = false;
            self.absent = 0;
            self.left_home = false;
            self.home_since = None;
        }
        self.selected = class;
    }

    fn reselect(&mut self) {
        let next = match self.mode {
            TargetMode::Last => self.order.last().copied(),
            TargetMode::Queue => self.order.first().copied(),
        };
        self.select(next);
    }

    /// An operator prompt (arrival order).
    pub fn on_prompt(&mut self, p: &Prompt) {
        let c = p.class_id;
        if p.kind == PromptKind::Reset {
            self.remove(c);
            return;
        }
        match self.mode {
            TargetMode::Last => {
                self.order.retain(|&x| x != c);
                self.order.push(c);
                self.select(Some(c));
            }
            TargetMode::Queue => {
                if !self.order.contains(&c) {
                    self.order.push(c);
                }
                if self.selected.is_none() {
                    self.reselect();
                }
            }
        }
    }

    /// Removes class `c` (its reset, or a target that cannot be worked any more); the next
    /// class drives if it was the driving one.
    pub fn remove(&mut self, c: u8) {
        self.order.retain(|&x| x != c);
        if self.selected == Some(c) {
            self.reselect();
        }
    }

    /// An operator command: `SelectClass` selects its class (and moves it to the front of the
    /// queue); other commands are ignored.
    pub fn on_command(&mut self, cmd: &OperatorCommand) {
        if cmd.command != CommandKind::SelectClass {
            return;
        }
        let c = cmd.class_id;
        self.order.retain(|&x| x != c);
        match self.mode {
            TargetMode::Last => self.order.push(c),
            TargetMode::Queue => self.order.insert(0, c),
        }
        self.select(Some(c));
    }

    /// A tracker output: whether the selected class's mask is there (see [`Done::MaskGone`]).
    pub fn on_masks(&mut self, masks: &Masks) {
        let Some(c) = self.selected else {
            return;
        };
        if masks.classes.iter().any(|m| m.class_id == c && m.present) {
            self.seen = true;
            self.absent = 0;
        } else if self.seen {
            self.absent = self.absent.saturating_add(1);
        }
    }

    /// Whether the selected class's mask has gone (seen, then absent long enough).
    fn mask_gone(&self) -> bool {
        self.seen && self.absent >= ABSENT_TO_ADVANCE
    }

    /// The robot's state: in queue mode, ends the front class's turn once the arms rest at
    /// home after its task (or with its mask gone). A Proprio whose joints do not match the
    /// home pose's length is ignored, and so is every Proprio without a home pose.
    pub fn on_proprio(&mut self, p: &Proprio) -> Option<Advance> {
        self.selected?;
        if self.home.is_empty() || p.joint_positions.len() != self.home.len() {
            return None;
        }
        let off = p
            .joint_positions
            .iter()
            .zip(&self.home)
            .map(|(q, h)| (q - h).abs())
            .fold(0.0, f64::max);
        if off > LEFT_HOME {
            self.left_home = true;
        }
        if off > AT_HOME {
            self.home_since = None;
            return None;
        }
        if !self.left_home && !self.mask_gone() {
            self.home_since = None;
            return None;
        }
        let since = *self.home_since.get_or_insert(p.t_obs);
        if p.t_obs.saturating_sub(since) + 1 < self.rest_ticks {
            return None;
        }
        let why = if self.left_home {
            Done::Rested
        } else {
            Done::MaskGone
        };
        self.advance(why)
    }

    fn advance(&mut self, why: Done) -> Option<Advance> {
        if self.mode != TargetMode::Queue {
            return None;
        }
        let class = self.selected?;
        self.order.retain(|&x| x != class);
        self.reselect();
        Some(Advance {
            class,
            why,
            next: self.selected,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use vca_protocol::msg::ClassMask;

    fn prompt(class_id: u8, kind: PromptKind) -> Prompt {
        Prompt {
            class_id,
            kind,
            ..Default::default()
        }
    }

    fn masks(present: &[u8]) -> Masks {
        Masks {
            classes: present
                .iter()
                .map(|&class_id| ClassMask {
                    class_id,
                    present: true,
                    ..Default::default()
                })
                .collect(),
            ..Default::default()
        }
    }

    fn proprio(t_obs: u64, joints: &[f64]) -> Proprio {
        Proprio {
            t_obs,
            joint_positions: joints.to_vec(),
            ..Default::default()
        }
    }

    #[test]
    fn last_prompted_class_drives_and_a_reset_falls_back() {
        let mut s = TargetSelector::new(TargetMode::Last, vec![0.0, 1.0], 50.0);
        assert_eq!(s.selected(), None);
        s.on_prompt(&prompt(2, PromptKind::Points));
        s.on_prompt(&prompt(0, PromptKind::Box));
        assert_eq!(s.selected(), Some(0));
        s.on_prompt(&prompt(0, PromptKind::Reset));
        assert_eq!(s.selected(), Some(2));
        s.on_command(&OperatorCommand {
            command: CommandKind::SelectClass,
            class_id: 3,
            ..Default::default()
        });
        assert_eq!(s.selected(), Some(3));
        // Neither masks nor a rest at home advance in "last" mode.
        for _ in 0..10 {
            s.on_masks(&masks(&[]));
        }
        assert_eq!(s.on_proprio(&proprio(0, &[1.0, 1.0])), None);
        for t in 1..200 {
            assert_eq!(s.on_proprio(&proprio(t, &[0.0, 1.0])), None);
        }
        assert_eq!(s.selected(), Some(3));
    }

    #[test]
    fn a_gone_mask_ends_a_queued_target_only_with_the_arms_at_rest() {
        let home = [0.0, 1.0];
        let mut s = TargetSelector::new(TargetMode::Queue, home.to_vec(), 50.0);
        for c in [1, 3, 2] {
            s.on_prompt(&prompt(c, PromptKind::Points));
        }
        assert_eq!((s.selected(), s.queued()), (Some(1), vec![3, 2]));
        // Absent before ever seen: not gone (the tracker has not found it yet).
        for t in 0..100 {
            s.on_masks(&masks(&[3]));
            assert_eq!(s.on_proprio(&proprio(t, &home)), None);
        }
        // Seen, then absent: gone; but while the arms are away (the gripper hiding it in the
        // grasp, say) nothing ends.
        s.on_masks(&masks(&[1, 3]));
        for _ in 0..ABSENT_TO_ADVANCE {
            s.on_masks(&masks(&[3]));
        }
        for t in 100..300 {
            assert_eq!(s.on_proprio(&proprio(t, &[AT_HOME * 1.5, 1.0])), None);
        }
        assert_eq!(s.selected(), Some(1));
        // Back at rest: the 50th tick at home ends it.
        for t in 300..349 {
            assert_eq!(s.on_proprio(&proprio(t, &home)), None);
        }
        assert_eq!(
            s.on_proprio(&proprio(349, &home)),
            Some(Advance {
                class: 1,
                why: Done::MaskGone,
                next: Some(3)
            })
        );
        assert_eq!((s.selected(), s.queued()), (Some(3), vec![2]));
        // A mask seen again resets the count: present, then fewer than ABSENT_TO_ADVANCE
        // misses, at rest: nothing ends.
        s.on_masks(&masks(&[3]));
        for _ in 0..ABSENT_TO_ADVANCE - 1 {
            s.on_masks(&masks(&[]));
        }
        for t in 350..500 {
            assert_eq!(s.on_proprio(&proprio(t, &home)), None);
        }
        // A reset of the current target moves on too.
        s.on_prompt(&prompt(3, PromptKind::Reset));
        assert_eq!(s.selected(), Some(2));
        // Without a home pose (not a complete robot config) nothing ends a target by itself,
        // a gone mask included: the operator's SelectClass moves on.
        let mut s = TargetSelector::new(TargetMode::Queue, Vec::new(), 50.0);
        s.on_prompt(&prompt(0, PromptKind::Points));
        s.on_prompt(&prompt(1, PromptKind::Points));
        s.on_masks(&masks(&[0]));
        for _ in 0..ABSENT_TO_ADVANCE {
            s.on_masks(&masks(&[]));
        }
        for t in 0..200 {
            assert_eq!(s.on_proprio(&proprio(t, &[0.0, 1.0])), None);
        }
        assert_eq!((s.selected(), s.queued()), (Some(0), vec![1]));
        s.on_command(&OperatorCommand {
            command: CommandKind::SelectClass,
            class_id: 1,
            ..Default::default()
        });
        assert_eq!(s.selected(), Some(1));
    }

    #[test]
    fn the_queue_advances_when_the_arms_rest_at_home_after_the_task() {
        // Two axes: a joint homed at 0 rad, a gripper homed open (1). 50 Hz: a 1 s rest is 50
        // ticks.
        let home = [0.0, 1.0];
        let mut s = TargetSelector::new(TargetMode::Queue, home.to_vec(), 50.0);
        // No target: resting at home ends nothing.
        assert_eq!(s.on_proprio(&proprio(0, &home)), None);
        s.on_prompt(&prompt(0, PromptKind::Points));
        s.on_prompt(&prompt(1, PromptKind::Points));
        // At home before having left it (the policy has not started moving): not done.
        for t in 1..=200 {
            assert_eq!(s.on_proprio(&proprio(t, &home)), None);
        }
        // Out (farther than LEFT_HOME), then a pause near home but outside AT_HOME (the
        // grasp's approach, say): not done either.
        assert_eq!(s.on_proprio(&proprio(201, &[0.5, 0.0])), None);
        for t in 202..=400 {
            assert_eq!(s.on_proprio(&proprio(t, &[AT_HOME * 1.5, 1.0])), None);
        }
        // Back within AT_HOME: the 50th tick there ends class 0's turn.
        for t in 401..450 {
            assert_eq!(s.on_proprio(&proprio(t, &[AT_HOME * 0.5, 0.98])), None);
        }
        assert_eq!(
            s.on_proprio(&proprio(450, &[0.0, 1.0])),
            Some(Advance {
                class: 0,
                why: Done::Rested,
                next: Some(1)
            })
        );
        assert_eq!((s.selected(), s.queued()), (Some(1), vec![]));
        // The next class starts over: it must leave home first; a rest interrupted by motion
        // restarts its count.
        for t in 451..=600 {
            assert_eq!(s.on_proprio(&proprio(t, &home)), None);
        }
        s.on_proprio(&proprio(601, &[-0.3, 1.0]));
        for t in 602..640 {
            assert_eq!(s.on_proprio(&proprio(t, &home)), None);
        }
        assert_eq!(s.on_proprio(&proprio(640, &[0.15, 1.0])), None);
        for t in 641..690 {
            assert_eq!(s.on_proprio(&proprio(t, &home)), None);
        }
        assert_eq!(
            s.on_proprio(&proprio(690, &home))
                .map(|a| (a.class, a.next)),
            Some((1, None))
        );
        assert_eq!(s.selected(), None);
        // A Proprio of another robot (other length) is ignored.
        s.on_prompt(&prompt(2, PromptKind::Points));
        assert_eq!(s.on_proprio(&proprio(700, &[5.0])), None);
        assert_eq!(s.selected(), Some(2));
    }
}
