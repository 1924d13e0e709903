//! Which class drives the policy: the operator's selected class. By default the last prompted
//! class (`[ml] targets = "last"`); with `targets = "queue"` the prompted classes form a queue
//! executed one after another (the paper's stated future work): the front class drives the
//! policy until its mask, once seen, has been absent for [`ABSENT_TO_ADVANCE`] consecutive
//! `Masks` (the object was placed out of view or reset), then the next one does. In both modes an
//! `OperatorCommand` `SelectClass` selects that class at once, and a `Reset` prompt of a class
//! removes it.

use serde::Deserialize;
use vca_protocol::msg::{CommandKind, Masks, OperatorCommand, Prompt, PromptKind};

/// Consecutive `Masks` without the front class (after it was present) that end its turn in the
/// queue.
pub const ABSENT_TO_ADVANCE: u32 = 5;

/// How the driving class is chosen.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TargetMode {
    /// The last prompted (or `SelectClass`ed) class.
    #[default]
    Last,
    /// Prompted classes one after another, in prompt order.
    Queue,
}

/// The selection state, fed with prompts, commands and masks.
#[derive(Debug, Clone, Default)]
pub struct TargetSelector {
    mode: TargetMode,
    /// Prompted classes still tracked, oldest first (queue order).
    order: Vec<u8>,
    selected: Option<u8>,
    /// The selected class's mask has been present since it was selected.
    seen: bool,
    /// Consecutive masks without it since.
    absent: u32,
}

impl TargetSelector {
    /// No class selected yet.
    pub fn new(mode: TargetMode) -> Self {
        TargetSelector {
            mode,
            ..Default::default()
        }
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
            self.order.retain(|&x| x != c);
            if self.selected == Some(c) {
                self.reselect();
            }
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

    /// A tracker output: in queue mode, ends the front class's turn once its mask has gone.
    pub fn on_masks(&mut self, masks: &Masks) {
        let Some(c) = self.selected else {
            return;
        };
        let present = masks.classes.iter().any(|m| m.class_id == c && m.present);
        if present {
            self.seen = true;
            self.absent = 0;
            return;
        }
        if !self.seen {
            return;
        }
        self.absent += 1;
        if self.mode == TargetMode::Queue && self.absent >= ABSENT_TO_ADVANCE {
            self.order.retain(|&x| x != c);
            tracing::info!(class = c, next = ?self.order.first(), "target done: next in the queue");
            self.reselect();
        }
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

    #[test]
    fn last_prompted_class_drives_and_a_reset_falls_back() {
        let mut s = TargetSelector::new(TargetMode::Last);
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
        // Masks never advance in "last" mode.
        for _ in 0..10 {
            s.on_masks(&masks(&[]));
        }
        assert_eq!(s.selected(), Some(3));
    }

    #[test]
    fn the_queue_advances_when_the_front_mask_is_gone() {
        let mut s = TargetSelector::new(TargetMode::Queue);
        for c in [1, 3, 2] {
            s.on_prompt(&prompt(c, PromptKind::Points));
        }
        assert_eq!((s.selected(), s.queued()), (Some(1), vec![3, 2]));
        // Absent before ever seen: not done (the tracker has not found it yet).
        for _ in 0..10 {
            s.on_masks(&masks(&[3]));
        }
        assert_eq!(s.selected(), Some(1));
        s.on_masks(&masks(&[1, 3]));
        for _ in 0..ABSENT_TO_ADVANCE - 1 {
            s.on_masks(&masks(&[3]));
        }
        assert_eq!(s.selected(), Some(1));
        s.on_masks(&masks(&[3]));
        assert_eq!((s.selected(), s.queued()), (Some(3), vec![2]));
        // A reset of the current target moves on too.
        s.on_prompt(&prompt(3, PromptKind::Reset));
        assert_eq!(s.selected(), Some(2));
    }
}
