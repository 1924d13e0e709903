//! The CiA 402 drive state machine as a pure module: no I/O, no time, no allocation.
//!
//! - Master side: [`State::from_statusword`] decodes the statusword (0x6041) with the masks of
//!   CiA 402 (e.g. operation enabled: `sw & 0x6F == 0x27`, fault: `sw & 0x4F == 0x08`), and
//!   [`controlword_towards`] says which controlword (0x6040) moves a drive one transition
//!   closer to a [`Goal`]; fault reset (0x80) acts on a rising edge of bit 7, so it is preceded
//!   by a controlword with bit 7 clear.
//! - Device side: [`Command::decode`] classifies a received controlword and [`device_transition`]
//!   is the transition table (numbers as in CiA 402 figure "state machine"); the simulated
//!   drives of `vca-sim-mock` run exactly this table.

use std::fmt;

/// A state of the CiA 402 power drive state machine.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum State {
    /// Initialising; the drive leaves it by itself.
    NotReadyToSwitchOn,
    /// Initialised, high voltage may be off; waits for `Shutdown`.
    SwitchOnDisabled,
    /// Waits for `SwitchOn`.
    ReadyToSwitchOn,
    /// Power stage on, no torque.
    SwitchedOn,
    /// Torque on, following commands.
    OperationEnabled,
    /// Quick stop running or finished, torque may be on.
    QuickStopActive,
    /// A fault was detected, the reaction is running.
    FaultReactionActive,
    /// Fault; waits for a fault reset.
    Fault,
}

/// Statusword (0x6041) mask and value that define each state, in the order CiA 402 lists them.
pub const STATE_MASKS: [(State, u16, u16); 8] = [
    (State::NotReadyToSwitchOn, 0x4F, 0x00),
    (State::SwitchOnDisabled, 0x4F, 0x40),
    (State::ReadyToSwitchOn, 0x6F, 0x21),
    (State::SwitchedOn, 0x6F, 0x23),
    (State::OperationEnabled, 0x6F, 0x27),
    (State::QuickStopActive, 0x6F, 0x07),
    (State::FaultReactionActive, 0x4F, 0x0F),
    (State::Fault, 0x4F, 0x08),
];

/// Statusword bits outside the state bits (CiA 402).
pub mod sw {
    /// Bit 4: voltage enabled.
    pub const VOLTAGE_ENABLED: u16 = 1 << 4;
    /// Bit 5: quick stop (active low: 1 = no quick stop).
    pub const QUICK_STOP: u16 = 1 << 5;
    /// Bit 7: warning.
    pub const WARNING: u16 = 1 << 7;
    /// Bit 9: remote (controlword is processed).
    pub const REMOTE: u16 = 1 << 9;
    /// Bit 10: target reached.
    pub const TARGET_REACHED: u16 = 1 << 10;
    /// Bit 11: internal limit active.
    pub const INTERNAL_LIMIT: u16 = 1 << 11;
    /// Bit 12 in CSP: drive follows the command value.
    pub const FOLLOWS_COMMAND: u16 = 1 << 12;
    /// Bit 13 in CSP: following error.
    pub const FOLLOWING_ERROR: u16 = 1 << 13;
}

impl State {
    /// Decodes a statusword; `None` for a bit pattern that is no state (a broken drive or a
    /// corrupted frame).
    pub fn from_statusword(statusword: u16) -> Option<Self> {
        STATE_MASKS
            .iter()
            .find(|(_, mask, value)| statusword & mask == *value)
            .map(|(s, _, _)| *s)
    }

    /// The statusword a drive in this state reports (state bits, plus voltage enabled and
    /// quick stop where CiA 402 defines them; `remote` is added by the caller).
    pub const fn statusword_bits(self) -> u16 {
        match self {
            Self::NotReadyToSwitchOn => 0x00,
            Self::SwitchOnDisabled => 0x40,
            Self::ReadyToSwitchOn => 0x21 | sw::VOLTAGE_ENABLED,
            Self::SwitchedOn => 0x23 | sw::VOLTAGE_ENABLED,
            Self::OperationEnabled => 0x27 | sw::VOLTAGE_ENABLED,
            Self::QuickStopActive => 0x07 | sw::VOLTAGE_ENABLED,
            Self::FaultReactionActive => 0x0F,
            Self::Fault => 0x08,
        }
    }

    /// `true` where the drive applies torque and follows targets.
    pub const fn is_enabled(self) -> bool {
        matches!(self, Self::OperationEnabled)
    }

    /// `true` in fault or fault reaction.
    pub const fn is_fault(self) -> bool {
        matches!(self, Self::Fault | Self::FaultReactionActive)
    }
}

impl fmt::Display for State {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::NotReadyToSwitchOn => "not ready to switch on",
            Self::SwitchOnDisabled => "switch on disabled",
            Self::ReadyToSwitchOn => "ready to switch on",
            Self::SwitchedOn => "switched on",
            Self::OperationEnabled => "operation enabled",
            Self::QuickStopActive => "quick stop active",
            Self::FaultReactionActive => "fault reaction active",
            Self::Fault => "fault",
        })
    }
}

/// Controlword (0x6040) values the master sends.
pub mod cw {
    /// Shutdown: to ready to switch on.
    pub const SHUTDOWN: u16 = 0x06;
    /// Switch on: to switched on (also "disable operation").
    pub const SWITCH_ON: u16 = 0x07;
    /// Enable operation (switch on + enable operation).
    pub const ENABLE_OPERATION: u16 = 0x0F;
    /// Quick stop.
    pub const QUICK_STOP: u16 = 0x02;
    /// Disable voltage: to switch on disabled.
    pub const DISABLE_VOLTAGE: u16 = 0x00;
    /// Fault reset (acts on the rising edge of bit 7).
    pub const FAULT_RESET: u16 = 0x80;
}

/// A controlword command as a drive classifies it (CiA 402 table "device control commands").
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Command {
    /// `xxxx xxxx 0xxx x110`.
    Shutdown,
    /// `0xxx 0111`: switch on, or disable operation from operation enabled.
    SwitchOn,
    /// `0xxx 1111`: switch on + enable operation.
    EnableOperation,
    /// `0xxx xx0x`.
    DisableVoltage,
    /// `0xxx x01x`.
    QuickStop,
    /// Bit 7 rose (`0 -> 1`).
    FaultReset,
    /// Bit 7 held high, or a pattern that is no command: no transition.
    None,
}

impl Command {
    /// Classifies `controlword`, given the previous one (fault reset needs the edge).
    pub const fn decode(controlword: u16, previous: u16) -> Self {
        if controlword & 0x80 != 0 {
            return if previous & 0x80 == 0 {
                Self::FaultReset
            } else {
                Self::None
            };
        }
        if controlword & 0x02 == 0 {
            Self::DisableVoltage
        } else if controlword & 0x04 == 0 {
            Self::QuickStop
        } else if controlword & 0x0F == 0x0F {
            Self::EnableOperation
        } else if controlword & 0x0F == 0x07 {
            Self::SwitchOn
        } else if controlword & 0x07 == 0x06 {
            Self::Shutdown
        } else {
            Self::None
        }
    }
}

/// What the drive reacts to besides the controlword.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Event {
    /// A controlword command.
    Command(Command),
    /// The drive finished initialising (transition 1).
    Initialised,
    /// The drive detected a fault (transition 13).
    FaultDetected,
    /// The fault reaction finished (transition 14).
    FaultReactionDone,
    /// The quick stop ramp finished and the option code leaves it (transition 12).
    QuickStopDone,
}

/// The device-side transition table: the next state and the CiA 402 transition number, or
/// `None` when the event changes nothing in `state`.
///
/// `EnableOperation` from ready to switch on goes to switched on only (transition 3); the next
/// evaluation of the same controlword continues with transition 4, as CiA 402 allows ("3 + 4").
/// From quick stop active, enable operation returns to operation enabled (transition 16, quick
/// stop option codes 5..8).
pub const fn device_transition(state: State, event: Event) -> Option<(State, u8)> {
    use Command as C;
    use State as S;
    match (state, event) {
        (S::Fault | S::FaultReactionActive, Event::FaultDetected) => None,
        (_, Event::FaultDetected) => Some((S::FaultReactionActive, 13)),
        (S::FaultReactionActive, Event::FaultReactionDone) => Some((S::Fault, 14)),
        (S::Fault, Event::Command(C::FaultReset)) => Some((S::SwitchOnDisabled, 15)),
        (S::NotReadyToSwitchOn, Event::Initialised) => Some((S::SwitchOnDisabled, 1)),
        (S::SwitchOnDisabled, Event::Command(C::Shutdown)) => Some((S::ReadyToSwitchOn, 2)),
        (S::ReadyToSwitchOn, Event::Command(C::SwitchOn | C::EnableOperation)) => {
            Some((S::SwitchedOn, 3))
        }
        (S::SwitchedOn, Event::Command(C::EnableOperation)) => Some((S::OperationEnabled, 4)),
        (S::OperationEnabled, Event::Command(C::SwitchOn)) => Some((S::SwitchedOn, 5)),
        (S::SwitchedOn, Event::Command(C::Shutdown)) => Some((S::ReadyToSwitchOn, 6)),
        (S::ReadyToSwitchOn, Event::Command(C::QuickStop | C::DisableVoltage)) => {
            Some((S::SwitchOnDisabled, 7))
        }
        (S::OperationEnabled, Event::Command(C::Shutdown)) => Some((S::ReadyToSwitchOn, 8)),
        (S::OperationEnabled, Event::Command(C::DisableVoltage)) => Some((S::SwitchOnDisabled, 9)),
        (S::SwitchedOn, Event::Command(C::DisableVoltage | C::QuickStop)) => {
            Some((S::SwitchOnDisabled, 10))
        }
        (S::OperationEnabled, Event::Command(C::QuickStop)) => Some((S::QuickStopActive, 11)),
        (S::QuickStopActive, Event::Command(C::DisableVoltage) | Event::QuickStopDone) => {
            Some((S::SwitchOnDisabled, 12))
        }
        (S::QuickStopActive, Event::Command(C::EnableOperation)) => Some((S::OperationEnabled, 16)),
        _ => None,
    }
}

/// Where the master wants a drive to be.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Goal {
    /// Operation enabled (torque on, following targets). Does not reset faults.
    OperationEnabled,
    /// Operation enabled, resetting a fault on the way (an explicit operator decision).
    ResetAndEnable,
    /// Switch on disabled (power stage off).
    Disabled,
    /// Quick stop while enabled; disabled otherwise.
    QuickStop,
}

/// The controlword that moves a drive in `state` towards `goal`, given the controlword sent
/// last (`previous`), or `None` when the drive must be left alone to move by itself (not ready
/// to switch on, fault reaction) or a fault is present and the goal does not reset it.
///
/// Fault reset needs a rising edge of bit 7: if `previous` has bit 7 set the answer is
/// [`cw::DISABLE_VOLTAGE`] first, then [`cw::FAULT_RESET`].
pub const fn controlword_towards(state: State, goal: Goal, previous: u16) -> Option<u16> {
    use State as S;
    match state {
        S::NotReadyToSwitchOn | S::FaultReactionActive => None,
        S::Fault => match goal {
            Goal::ResetAndEnable => {
                if previous & cw::FAULT_RESET != 0 {
                    Some(cw::DISABLE_VOLTAGE)
                } else {
                    Some(cw::FAULT_RESET)
                }
            }
            _ => Some(cw::DISABLE_VOLTAGE),
        },
        S::SwitchOnDisabled => match goal {
            Goal::OperationEnabled | Goal::ResetAndEnable => Some(cw::SHUTDOWN),
            Goal::Disabled | Goal::QuickStop => Some(cw::DISABLE_VOLTAGE),
        },
        S::ReadyToSwitchOn => match goal {
            Goal::OperationEnabled | Goal::ResetAndEnable => Some(cw::SWITCH_ON),
            Goal::Disabled | Goal::QuickStop => Some(cw::DISABLE_VOLTAGE),
        },
        S::SwitchedOn | S::OperationEnabled => match goal {
            Goal::OperationEnabled | Goal::ResetAndEnable => Some(cw::ENABLE_OPERATION),
            Goal::Disabled => Some(cw::DISABLE_VOLTAGE),
            Goal::QuickStop => Some(cw::QUICK_STOP),
        },
        S::QuickStopActive => match goal {
            Goal::QuickStop => Some(cw::QUICK_STOP),
            _ => Some(cw::DISABLE_VOLTAGE),
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every state, its canonical statusword, and variations of the don't-care bits.
    #[test]
    fn statusword_table() {
        let table: [(u16, Option<State>); 20] = [
            (0x0000, Some(State::NotReadyToSwitchOn)),
            (0x0020, Some(State::NotReadyToSwitchOn)), // bit 5 is don't care
            (0x0040, Some(State::SwitchOnDisabled)),
            (0x0260, Some(State::SwitchOnDisabled)), // remote + bit 5
            (0x0021, Some(State::ReadyToSwitchOn)),
            (0x0231, Some(State::ReadyToSwitchOn)),
            (0x0023, Some(State::SwitchedOn)),
            (0x0233, Some(State::SwitchedOn)),
            (0x0027, Some(State::OperationEnabled)),
            (0x1637, Some(State::OperationEnabled)), // remote, target reached, follows cmd
            (0x00A7, Some(State::OperationEnabled)), // warning
            (0x0007, Some(State::QuickStopActive)),
            (0x0217, Some(State::QuickStopActive)),
            (0x000F, Some(State::FaultReactionActive)),
            (0x002F, Some(State::FaultReactionActive)),
            (0x0008, Some(State::Fault)),
            (0x0228, Some(State::Fault)),
            (0x0001, None), // ready bit alone with bit 5 clear: no state
            (0x0048, None), // fault + switch on disabled
            (0x0061, None), // switch on disabled + ready
        ];
        for (sw, want) in table {
            assert_eq!(State::from_statusword(sw), want, "statusword {sw:#06x}");
        }
        for (state, mask, value) in STATE_MASKS {
            assert_eq!(value & !mask, 0);
            let bits = state.statusword_bits();
            assert_eq!(State::from_statusword(bits), Some(state));
            assert_eq!(State::from_statusword(bits | sw::REMOTE), Some(state));
        }
        assert_eq!(STATE_MASKS[4], (State::OperationEnabled, 0x6F, 0x27));
        assert_eq!(STATE_MASKS[7], (State::Fault, 0x4F, 0x08));
    }

    #[test]
    fn controlword_commands() {
        let table = [
            (cw::SHUTDOWN, 0, Command::Shutdown),
            (0x0E, 0, Command::Shutdown),
            (cw::SWITCH_ON, 0, Command::SwitchOn),
            (cw::ENABLE_OPERATION, 0, Command::EnableOperation),
            (0x1F, 0, Command::EnableOperation), // bit 4 (operation specific) ignored
            (cw::QUICK_STOP, 0, Command::QuickStop),
            (0x0B, 0, Command::QuickStop),
            (cw::DISABLE_VOLTAGE, 0, Command::DisableVoltage),
            (0x0D, 0, Command::DisableVoltage),
            (cw::FAULT_RESET, 0, Command::FaultReset),
            (cw::FAULT_RESET, cw::SHUTDOWN, Command::FaultReset),
            (cw::FAULT_RESET, cw::FAULT_RESET, Command::None), // no edge
            (0x8F, 0x80, Command::None),
        ];
        for (word, prev, want) in table {
            assert_eq!(Command::decode(word, prev), want, "controlword {word:#04x}");
        }
    }

    #[test]
    fn device_transition_table() {
        use Command as C;
        use Event as E;
        use State as S;
        type Row = (S, E, Option<(S, u8)>);
        let table: [Row; 24] = [
            (
                S::NotReadyToSwitchOn,
                E::Initialised,
                Some((S::SwitchOnDisabled, 1)),
            ),
            (
                S::SwitchOnDisabled,
                E::Command(C::Shutdown),
                Some((S::ReadyToSwitchOn, 2)),
            ),
            (
                S::ReadyToSwitchOn,
                E::Command(C::SwitchOn),
                Some((S::SwitchedOn, 3)),
            ),
            (
                S::ReadyToSwitchOn,
                E::Command(C::EnableOperation),
                Some((S::SwitchedOn, 3)),
            ),
            (
                S::SwitchedOn,
                E::Command(C::EnableOperation),
                Some((S::OperationEnabled, 4)),
            ),
            (
                S::OperationEnabled,
                E::Command(C::SwitchOn),
                Some((S::SwitchedOn, 5)),
            ),
            (
                S::SwitchedOn,
                E::Command(C::Shutdown),
                Some((S::ReadyToSwitchOn, 6)),
            ),
            (
                S::ReadyToSwitchOn,
                E::Command(C::QuickStop),
                Some((S::SwitchOnDisabled, 7)),
            ),
            (
                S::ReadyToSwitchOn,
                E::Command(C::DisableVoltage),
                Some((S::SwitchOnDisabled, 7)),
            ),
            (
                S::OperationEnabled,
                E::Command(C::Shutdown),
                Some((S::ReadyToSwitchOn, 8)),
            ),
            (
                S::OperationEnabled,
                E::Command(C::DisableVoltage),
                Some((S::SwitchOnDisabled, 9)),
            ),
            (
                S::SwitchedOn,
                E::Command(C::DisableVoltage),
                Some((S::SwitchOnDisabled, 10)),
            ),
            (
                S::SwitchedOn,
                E::Command(C::QuickStop),
                Some((S::SwitchOnDisabled, 10)),
            ),
            (
                S::OperationEnabled,
                E::Command(C::QuickStop),
                Some((S::QuickStopActive, 11)),
            ),
            (
                S::QuickStopActive,
                E::QuickStopDone,
                Some((S::SwitchOnDisabled, 12)),
            ),
            (
                S::QuickStopActive,
                E::Command(C::DisableVoltage),
                Some((S::SwitchOnDisabled, 12)),
            ),
            (
                S::OperationEnabled,
                E::FaultDetected,
                Some((S::FaultReactionActive, 13)),
            ),
            (
                S::SwitchOnDisabled,
                E::FaultDetected,
                Some((S::FaultReactionActive, 13)),
            ),
            (
                S::FaultReactionActive,
                E::FaultReactionDone,
                Some((S::Fault, 14)),
            ),
            (
                S::Fault,
                E::Command(C::FaultReset),
                Some((S::SwitchOnDisabled, 15)),
            ),
            (
                S::QuickStopActive,
                E::Command(C::EnableOperation),
                Some((S::OperationEnabled, 16)),
            ),
            // No transition:
            (S::Fault, E::Command(C::EnableOperation), None),
            (S::SwitchOnDisabled, E::Command(C::EnableOperation), None),
            (S::Fault, E::FaultDetected, None),
        ];
        for (state, event, want) in table {
            assert_eq!(
                device_transition(state, event),
                want,
                "{state} on {event:?}"
            );
        }
    }

    /// Driving the device table with the master's controlwords reaches every goal from every
    /// state, and faults are only left with `ResetAndEnable`.
    #[test]
    fn master_reaches_goals_from_every_state() {
        let all = STATE_MASKS.map(|(s, _, _)| s);
        for start in all {
            for goal in [Goal::OperationEnabled, Goal::ResetAndEnable, Goal::Disabled] {
                let mut state = start;
                let mut prev = 0x80; // worst case: bit 7 still high from an earlier reset
                for _ in 0..10 {
                    // The drive finishes what it does by itself.
                    for e in [Event::Initialised, Event::FaultReactionDone] {
                        if let Some((s, _)) = device_transition(state, e) {
                            state = s;
                        }
                    }
                    let Some(word) = controlword_towards(state, goal, prev) else {
                        break;
                    };
                    if let Some((s, _)) =
                        device_transition(state, Event::Command(Command::decode(word, prev)))
                    {
                        state = s;
                    }
                    prev = word;
                }
                let want = match (goal, start.is_fault()) {
                    (Goal::Disabled, _) if start.is_fault() => State::Fault,
                    (Goal::Disabled, _) => State::SwitchOnDisabled,
                    (Goal::OperationEnabled, true) => State::Fault,
                    _ => State::OperationEnabled,
                };
                assert_eq!(state, want, "from {start} towards {goal:?}");
            }
        }
    }

    #[test]
    fn fault_reset_makes_an_edge() {
        assert_eq!(
            controlword_towards(State::Fault, Goal::ResetAndEnable, 0x80),
            Some(0x00)
        );
        assert_eq!(
            controlword_towards(State::Fault, Goal::ResetAndEnable, 0x00),
            Some(0x80)
        );
        assert_eq!(
            controlword_towards(State::Fault, Goal::OperationEnabled, 0x0F),
            Some(0x00)
        );
        assert_eq!(
            controlword_towards(State::NotReadyToSwitchOn, Goal::OperationEnabled, 0),
            None
        );
        assert_eq!(
            controlword_towards(State::OperationEnabled, Goal::QuickStop, 0x0F),
            Some(0x02)
        );
    }
}
