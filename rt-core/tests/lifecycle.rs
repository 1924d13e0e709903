//! The lifecycle state machine: every transition, every command in every state (accepted,
//! ignored or refused with its reason), and a property test over random input sequences.

use proptest::prelude::*;
use vca_protocol::msg::{CommandKind, EStopSource, RtState};
use vca_rt_core::lifecycle::{
    Blocker, Cause, CommandOutcome, DriveConditions, Event, ExecutorConditions, Lifecycle,
    LifecycleConfig, RefusalReason, SafetyConditions, ServoSource, TickInput,
};

fn config() -> LifecycleConfig {
    LifecycleConfig {
        motion_speed: 0.01,
        still_ticks: 3,
        enable_timeout_ticks: 5,
        disable_hold_ticks: 2,
    }
}

/// Drives communicating (and enabled when `enabled`), nothing else.
fn drives(enabled: bool) -> TickInput {
    TickInput {
        drives: DriveConditions {
            communicating: true,
            all_enabled: enabled,
            ..Default::default()
        },
        ..Default::default()
    }
}

/// Enabled drives and a chunk covering the tick at `speed` rad/s.
fn chunk(speed: f64) -> TickInput {
    TickInput {
        executor: ExecutorConditions {
            chunk_covers_tick: true,
            commanded_speed: speed,
        },
        ..drives(true)
    }
}

fn with_drives(f: impl FnOnce(&mut DriveConditions)) -> TickInput {
    let mut i = drives(true);
    f(&mut i.drives);
    i
}

fn with_safety(f: impl FnOnce(&mut SafetyConditions)) -> TickInput {
    let mut i = drives(true);
    f(&mut i.safety);
    i
}

fn ok(l: &mut Lifecycle, c: CommandKind) {
    assert_eq!(l.command(c), Ok(CommandOutcome::Accepted), "{c:?}");
}

/// A lifecycle brought to `state` the ordinary way (homed once already for the enabled states).
fn in_state(state: RtState) -> Lifecycle {
    let mut l = Lifecycle::new(config()).unwrap();
    let go = |l: &mut Lifecycle, input: TickInput| l.tick(&input).state;
    if state == RtState::Init {
        return l;
    }
    assert_eq!(go(&mut l, drives(false)), RtState::Disabled);
    if state == RtState::Disabled {
        return l;
    }
    if state == RtState::EStop {
        ok(&mut l, CommandKind::EStop);
        assert_eq!(go(&mut l, drives(false)), RtState::EStop);
        return l;
    }
    ok(&mut l, CommandKind::Enable);
    if state == RtState::Enabling {
        assert_eq!(go(&mut l, drives(false)), RtState::Enabling);
        return l;
    }
    assert_eq!(go(&mut l, drives(true)), RtState::Homing);
    if state == RtState::Homing {
        return l;
    }
    let mut done = drives(true);
    done.homing_done = true;
    assert_eq!(go(&mut l, done), RtState::Idle);
    match state {
        RtState::Idle => {}
        RtState::Executing => assert_eq!(go(&mut l, chunk(0.5)), RtState::Executing),
        RtState::Starved => {
            assert_eq!(go(&mut l, chunk(0.5)), RtState::Executing);
            assert_eq!(go(&mut l, drives(true)), RtState::Starved);
        }
        RtState::Fault => {
            let mut f = drives(false);
            f.drives.any_fault = true;
            assert_eq!(go(&mut l, f), RtState::Fault);
        }
        _ => unreachable!(),
    }
    assert_eq!(l.state(), state);
    l
}

fn transition_of(out: &vca_rt_core::lifecycle::TickOutput) -> Option<(RtState, RtState, Cause)> {
    out.events.as_slice().iter().rev().find_map(|e| match *e {
        Event::Transition { from, to, cause } => Some((from, to, cause)),
        _ => None,
    })
}

#[test]
fn every_tick_transition() {
    use RtState as S;
    let fault = with_drives(|d| d.any_fault = true);
    let dropped = with_drives(|d| d.all_enabled = false);
    let bus_off = with_drives(|d| d.bus_off = true);
    let lost = with_drives(|d| d.feedback_lost = true);
    let mut lost_silent = TickInput::default();
    lost_silent.drives.feedback_lost = true;
    let contact = with_safety(|s| s.contact = true);
    let limit = with_safety(|s| s.limit_unkeepable = true);
    let internal = with_safety(|s| s.internal = true);
    let mut homed = drives(true);
    homed.homing_done = true;
    let mut held = chunk(0.5);
    held.safety.hold = true;
    let e = |s| Cause::EStop(s);
    // (from, input, to, cause, source after)
    let table: Vec<(S, TickInput, S, Option<Cause>, ServoSource)> = vec![
        (
            S::Init,
            drives(false),
            S::Disabled,
            Some(Cause::Communicating),
            ServoSource::FollowFeedback,
        ),
        (
            S::Init,
            TickInput::default(),
            S::Init,
            None,
            ServoSource::FollowFeedback,
        ),
        (
            S::Init,
            fault,
            S::Fault,
            Some(Cause::DriveFault),
            ServoSource::QuickStop,
        ),
        (
            S::Init,
            lost_silent,
            S::Init,
            None,
            ServoSource::FollowFeedback,
        ),
        (
            S::Disabled,
            drives(false),
            S::Disabled,
            None,
            ServoSource::FollowFeedback,
        ),
        (
            S::Disabled,
            fault,
            S::Fault,
            Some(Cause::DriveFault),
            ServoSource::QuickStop,
        ),
        (
            S::Disabled,
            bus_off,
            S::EStop,
            Some(e(EStopSource::BusOff)),
            ServoSource::QuickStop,
        ),
        (
            S::Enabling,
            drives(false),
            S::Enabling,
            None,
            ServoSource::FollowFeedback,
        ),
        (
            S::Enabling,
            drives(true),
            S::Homing,
            Some(Cause::DrivesEnabled),
            ServoSource::HomeTrajectory,
        ),
        (
            S::Enabling,
            fault,
            S::Fault,
            Some(Cause::DriveFault),
            ServoSource::QuickStop,
        ),
        (
            S::Homing,
            drives(true),
            S::Homing,
            None,
            ServoSource::HomeTrajectory,
        ),
        (
            S::Homing,
            chunk(1.0),
            S::Homing,
            None,
            ServoSource::HomeTrajectory,
        ),
        (
            S::Homing,
            homed,
            S::Idle,
            Some(Cause::HomingDone),
            ServoSource::Hold,
        ),
        (
            S::Homing,
            dropped,
            S::Fault,
            Some(Cause::DriveFault),
            ServoSource::QuickStop,
        ),
        (S::Idle, drives(true), S::Idle, None, ServoSource::Hold),
        (
            S::Idle,
            chunk(0.001),
            S::Idle,
            None,
            ServoSource::FollowChunks,
        ),
        (
            S::Idle,
            chunk(f64::NAN),
            S::Executing,
            Some(Cause::Motion),
            ServoSource::FollowChunks,
        ),
        (
            S::Idle,
            chunk(0.5),
            S::Executing,
            Some(Cause::Motion),
            ServoSource::FollowChunks,
        ),
        (S::Idle, held, S::Idle, None, ServoSource::Hold),
        (
            S::Idle,
            dropped,
            S::Fault,
            Some(Cause::DriveFault),
            ServoSource::QuickStop,
        ),
        (
            S::Executing,
            chunk(0.5),
            S::Executing,
            None,
            ServoSource::FollowChunks,
        ),
        (
            S::Executing,
            drives(true),
            S::Starved,
            Some(Cause::ChunksRanOut),
            ServoSource::Hold,
        ),
        (
            S::Executing,
            held,
            S::Idle,
            Some(Cause::Hold),
            ServoSource::Hold,
        ),
        (
            S::Executing,
            fault,
            S::Fault,
            Some(Cause::DriveFault),
            ServoSource::QuickStop,
        ),
        (
            S::Executing,
            dropped,
            S::Fault,
            Some(Cause::DriveFault),
            ServoSource::QuickStop,
        ),
        (
            S::Executing,
            bus_off,
            S::EStop,
            Some(e(EStopSource::BusOff)),
            ServoSource::QuickStop,
        ),
        (
            S::Executing,
            lost,
            S::EStop,
            Some(e(EStopSource::FeedbackLost)),
            ServoSource::QuickStop,
        ),
        (
            S::Executing,
            contact,
            S::EStop,
            Some(e(EStopSource::Contact)),
            ServoSource::QuickStop,
        ),
        (
            S::Executing,
            limit,
            S::EStop,
            Some(e(EStopSource::SafetyLimit)),
            ServoSource::QuickStop,
        ),
        (
            S::Executing,
            internal,
            S::EStop,
            Some(e(EStopSource::Internal)),
            ServoSource::QuickStop,
        ),
        (
            S::Starved,
            drives(true),
            S::Starved,
            None,
            ServoSource::Hold,
        ),
        (
            S::Starved,
            chunk(0.5),
            S::Executing,
            Some(Cause::Motion),
            ServoSource::FollowChunks,
        ),
        (S::Starved, held, S::Starved, None, ServoSource::Hold),
        (
            S::Starved,
            contact,
            S::EStop,
            Some(e(EStopSource::Contact)),
            ServoSource::QuickStop,
        ),
        (
            S::Fault,
            drives(false),
            S::Fault,
            None,
            ServoSource::QuickStop,
        ),
        (S::Fault, chunk(0.5), S::Fault, None, ServoSource::QuickStop),
        (
            S::Fault,
            contact,
            S::EStop,
            Some(e(EStopSource::Contact)),
            ServoSource::QuickStop,
        ),
        (
            S::EStop,
            drives(true),
            S::EStop,
            None,
            ServoSource::QuickStop,
        ),
        (S::EStop, fault, S::EStop, None, ServoSource::QuickStop),
        (S::EStop, chunk(0.5), S::EStop, None, ServoSource::QuickStop),
    ];
    for (from, input, to, cause, source) in table {
        let mut l = in_state(from);
        let out = l.tick(&input);
        let what = format!("{from:?} + {input:?}");
        assert_eq!(out.state, to, "{what}");
        assert_eq!(out.source, source, "{what}");
        assert_eq!(transition_of(&out).map(|t| t.2), cause, "{what}");
        if let Some((f, t, _)) = transition_of(&out) {
            assert_eq!((f, t), (from, to), "{what}");
        }
        let enabled = matches!(
            to,
            S::Enabling | S::Idle | S::Executing | S::Starved | S::Homing
        );
        assert_eq!(out.drives_enabled, enabled, "{what}");
        match cause {
            Some(Cause::EStop(src)) => assert_eq!(out.estop_source, src, "{what}"),
            _ if to != S::EStop => assert_eq!(out.estop_source, EStopSource::None, "{what}"),
            _ => {}
        }
    }
}

#[test]
fn still_for_n_ticks_is_idle_and_starved_recovers() {
    let mut l = in_state(RtState::Executing);
    // Two still ticks: still executing; the third: idle.
    assert_eq!(l.tick(&chunk(0.0)).state, RtState::Executing);
    assert_eq!(l.tick(&chunk(0.0)).state, RtState::Executing);
    let out = l.tick(&chunk(0.0));
    assert_eq!(transition_of(&out).unwrap().2, Cause::Still);
    assert_eq!(out.state, RtState::Idle);
    // Motion resets the count.
    let mut l = in_state(RtState::Executing);
    for _ in 0..5 {
        assert_eq!(l.tick(&chunk(0.0)).state, RtState::Executing);
        assert_eq!(l.tick(&chunk(0.0)).state, RtState::Executing);
        assert_eq!(l.tick(&chunk(0.2)).state, RtState::Executing);
    }
    // Starved, then a still chunk for N ticks: idle.
    let mut l = in_state(RtState::Starved);
    assert_eq!(l.tick(&chunk(0.0)).state, RtState::Starved);
    assert_eq!(l.tick(&chunk(0.0)).state, RtState::Starved);
    assert_eq!(l.tick(&chunk(0.0)).state, RtState::Idle);
    assert_eq!(l.counters().starvations, 1);
}

#[test]
fn enabling_times_out_back_to_disabled() {
    let mut l = in_state(RtState::Enabling);
    // One tick spent in in_state; four more reach the 5-tick timeout.
    for _ in 0..3 {
        assert_eq!(l.tick(&drives(false)).state, RtState::Enabling);
    }
    let out = l.tick(&drives(false));
    assert_eq!(out.state, RtState::Disabled);
    assert_eq!(transition_of(&out).unwrap().2, Cause::EnableTimeout);
    assert_eq!(l.counters().enable_timeouts, 1);
}

#[test]
fn homes_at_the_first_enable_only_and_on_command() {
    let mut l = in_state(RtState::Idle);
    assert!(l.homed());
    ok(&mut l, CommandKind::Disable);
    l.tick(&drives(true));
    assert_eq!(l.tick(&drives(true)).state, RtState::Disabled);
    ok(&mut l, CommandKind::Enable);
    // Second enable since start: straight to Idle.
    assert_eq!(l.tick(&drives(true)).state, RtState::Idle);
    // Home while executing (a reset): Homing, then Idle.
    assert_eq!(l.tick(&chunk(0.5)).state, RtState::Executing);
    ok(&mut l, CommandKind::Home);
    let out = l.tick(&chunk(0.5));
    assert_eq!(out.state, RtState::Homing);
    assert_eq!(out.source, ServoSource::HomeTrajectory);
    assert_eq!(
        transition_of(&out).unwrap().2,
        Cause::Command(CommandKind::Home)
    );
}

#[test]
fn disable_holds_then_switches_off() {
    let mut l = in_state(RtState::Executing);
    ok(&mut l, CommandKind::Disable);
    let out = l.tick(&chunk(0.5));
    assert!(out.events.as_slice().contains(&Event::DisableRequested));
    assert_eq!(out.state, RtState::Idle);
    assert_eq!(out.source, ServoSource::Hold);
    assert!(out.drives_enabled);
    let out = l.tick(&chunk(0.5));
    assert_eq!(out.state, RtState::Disabled);
    assert!(!out.drives_enabled);
    assert_eq!(transition_of(&out).unwrap().2, Cause::DisableHoldDone);
    // Immediately without a hold.
    let mut cfg = config();
    cfg.disable_hold_ticks = 0;
    let mut l = Lifecycle::new(cfg).unwrap();
    l.tick(&drives(false));
    ok(&mut l, CommandKind::Enable);
    l.tick(&drives(true));
    ok(&mut l, CommandKind::Disable);
    assert_eq!(l.state(), RtState::Disabled);
}

#[test]
fn every_command_in_every_state() {
    use CommandKind as C;
    use RefusalReason as R;
    use RtState as S;
    type Expect = Result<Option<S>, R>; // Ok(Some(new state)), Ok(None) ignored
    let latched = |s: S| -> [(C, Expect); 5] {
        [
            (C::Enable, Err(R::Latched)),
            (C::Disable, Err(R::Latched)),
            (C::Home, Err(R::Latched)),
            (
                C::EStop,
                if s == S::EStop {
                    Err(R::AlreadyEStopped)
                } else {
                    Ok(Some(S::EStop))
                },
            ),
            (C::ClearFault, Ok(Some(S::Disabled))),
        ]
    };
    let enabled = |s: S| -> [(C, Expect); 5] {
        [
            (C::Enable, Err(R::AlreadyEnabled)),
            (C::Disable, Ok(Some(S::Idle))),
            (
                C::Home,
                if s == S::Homing {
                    Err(R::AlreadyHoming)
                } else {
                    Ok(Some(S::Homing))
                },
            ),
            (C::EStop, Ok(Some(S::EStop))),
            (C::ClearFault, Err(R::NothingLatched)),
        ]
    };
    let table: Vec<(S, [(C, Expect); 5])> = vec![
        (
            S::Init,
            [
                (C::Enable, Err(R::Starting)),
                (C::Disable, Err(R::Starting)),
                (C::Home, Err(R::Starting)),
                (C::EStop, Ok(Some(S::EStop))),
                (C::ClearFault, Err(R::NothingLatched)),
            ],
        ),
        (
            S::Disabled,
            [
                (C::Enable, Ok(Some(S::Enabling))),
                (C::Disable, Err(R::AlreadyDisabled)),
                (C::Home, Err(R::NotEnabled)),
                (C::EStop, Ok(Some(S::EStop))),
                (C::ClearFault, Err(R::NothingLatched)),
            ],
        ),
        (
            S::Enabling,
            [
                (C::Enable, Err(R::AlreadyEnabled)),
                (C::Disable, Ok(Some(S::Disabled))),
                (C::Home, Err(R::NotEnabled)),
                (C::EStop, Ok(Some(S::EStop))),
                (C::ClearFault, Err(R::NothingLatched)),
            ],
        ),
        (S::Homing, enabled(S::Homing)),
        (S::Idle, enabled(S::Idle)),
        (S::Executing, enabled(S::Executing)),
        (S::Starved, enabled(S::Starved)),
        (S::Fault, latched(S::Fault)),
        (S::EStop, latched(S::EStop)),
    ];
    let mut covered = 0;
    for (state, cases) in &table {
        for (cmd, expect) in cases {
            let mut l = in_state(*state);
            // In Fault the drive has been reset by now: the cause is gone.
            if *state == S::Fault {
                l.tick(&drives(false));
            }
            assert_eq!(l.state(), *state, "set-up of {state:?}");
            let before = *l.counters();
            let got = l.command(*cmd);
            match expect {
                Ok(Some(to)) => {
                    assert_eq!(got, Ok(CommandOutcome::Accepted), "{cmd:?} in {state:?}");
                    assert_eq!(l.state(), *to, "{cmd:?} in {state:?}");
                    assert_eq!(l.counters().accepted, before.accepted + 1);
                }
                Ok(None) => unreachable!(),
                Err(reason) => {
                    let r = got.expect_err(&format!("{cmd:?} in {state:?} must be refused"));
                    assert_eq!(r.reason, *reason, "{cmd:?} in {state:?}");
                    assert_eq!((r.command, r.state), (*cmd, *state));
                    assert_eq!(l.state(), *state, "a refusal changes nothing");
                    assert_eq!(
                        l.counters().refused[reason.index()],
                        before.refused[reason.index()] + 1
                    );
                    assert_eq!(l.counters().refused_total(), before.refused_total() + 1);
                    let out = l.tick(&drives(!matches!(
                        state,
                        S::Init | S::Disabled | S::Enabling
                    )));
                    assert!(out.events.as_slice().contains(&Event::Refused(r)));
                    assert!(!r.to_string().is_empty());
                }
            }
            covered += 1;
        }
        // Commands that are not the lifecycle's are ignored in every state.
        for cmd in [
            C::Heartbeat,
            C::SelectClass,
            C::StartEpisode,
            C::StopEpisode,
            C::DiscardEpisode,
            C::FollowPolicy,
            C::FollowTeleop,
            C::HandoverBegin,
            C::HandoverEnd,
        ] {
            let mut l = in_state(*state);
            assert_eq!(l.command(cmd), Ok(CommandOutcome::Ignored));
            assert_eq!(l.state(), *state);
            assert_eq!(l.counters().ignored, 1);
            covered += 1;
        }
    }
    assert_eq!(covered, 9 * CommandKind::ALL.len());
}

#[test]
fn clear_fault_only_when_the_cause_is_gone() {
    use EStopSource as E;
    let cases: [(TickInput, Blocker); 6] = [
        (with_drives(|d| d.any_fault = true), Blocker::DriveFault),
        (with_drives(|d| d.bus_off = true), Blocker::BusOff),
        (
            with_drives(|d| d.feedback_lost = true),
            Blocker::FeedbackLost,
        ),
        (with_safety(|s| s.contact = true), Blocker::Contact),
        (
            with_safety(|s| s.limit_unkeepable = true),
            Blocker::SafetyLimit,
        ),
        (with_safety(|s| s.internal = true), Blocker::Internal),
    ];
    for (cause, blocker) in cases {
        let mut l = in_state(RtState::Executing);
        let out = l.tick(&cause);
        assert!(matches!(out.state, RtState::Fault | RtState::EStop));
        assert_eq!(out.source, ServoSource::QuickStop);
        for _ in 0..3 {
            let r = l.command(CommandKind::ClearFault).unwrap_err();
            assert_eq!(r.reason, RefusalReason::CauseStillPresent(blocker));
            l.tick(&cause);
        }
        // The cause goes away: one tick later the clear applies.
        l.tick(&drives(false));
        ok(&mut l, CommandKind::ClearFault);
        let out = l.tick(&drives(false));
        assert_eq!(out.state, RtState::Disabled);
        assert_eq!(out.estop_source, E::None);
    }
    // An e-stop before the drives communicate clears back to Init.
    let mut l = Lifecycle::new(config()).unwrap();
    ok(&mut l, CommandKind::EStop);
    assert_eq!(l.tick(&TickInput::default()).state, RtState::EStop);
    ok(&mut l, CommandKind::ClearFault);
    assert_eq!(l.tick(&TickInput::default()).state, RtState::Init);
    // The first e-stop source is latched; a later one does not overwrite it.
    let mut l = in_state(RtState::Executing);
    ok(&mut l, CommandKind::EStop);
    assert_eq!(
        l.tick(&with_safety(|s| s.contact = true)).estop_source,
        E::Operator
    );
    assert_eq!(l.estop_source(), E::Operator);
    // A fault escalates to an e-stop; the e-stop keeps quick-stopping.
    let mut l = in_state(RtState::Fault);
    let out = l.tick(&with_drives(|d| d.bus_off = true));
    assert_eq!((out.state, out.estop_source), (RtState::EStop, E::BusOff));
    assert_eq!(l.counters().faults, 1);
    assert_eq!(l.counters().estops, 1);
}

#[test]
fn invalid_configs_are_refused() {
    let mut c = config();
    c.motion_speed = f64::NAN;
    assert!(Lifecycle::new(c).is_err());
    let mut c = config();
    c.still_ticks = 0;
    assert!(
        Lifecycle::new(c)
            .unwrap_err()
            .to_string()
            .contains("still_ticks")
    );
    let c = LifecycleConfig::for_servo_rate(250);
    assert_eq!(
        (c.still_ticks, c.enable_timeout_ticks, c.disable_hold_ticks),
        (25, 500, 50)
    );
    assert!(Lifecycle::new(c).is_ok());
}

/// One random step: maybe a command, then a tick with random conditions.
fn step() -> impl Strategy<Value = (Option<CommandKind>, TickInput)> {
    let cmd = prop_oneof![
        3 => Just(None),
        1 => proptest::sample::select(CommandKind::ALL).prop_map(Some),
    ];
    // Faults and e-stop conditions rare, so that long runs reach every state.
    let rare = || proptest::bool::weighted(0.03);
    let input = (
        (
            any::<bool>(),
            proptest::bool::weighted(0.8),
            rare(),
            rare(),
            rare(),
        ),
        (
            any::<bool>(),
            prop_oneof![Just(0.0), Just(0.005), Just(0.5), Just(f64::NAN)],
        ),
        (rare(), rare(), rare(), proptest::bool::weighted(0.1)),
        any::<bool>(),
    )
        .prop_map(|(d, e, s, homing_done)| TickInput {
            drives: DriveConditions {
                communicating: d.0 || d.1,
                all_enabled: d.1,
                any_fault: d.2,
                feedback_lost: d.3,
                bus_off: d.4,
            },
            executor: ExecutorConditions {
                chunk_covers_tick: e.0,
                commanded_speed: e.1,
            },
            safety: SafetyConditions {
                contact: s.0,
                limit_unkeepable: s.1,
                internal: s.2,
                hold: s.3,
            },
            homing_done,
        });
    (cmd, input)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    #[test]
    fn latched_states_leave_only_by_clear_fault_and_chunks_need_enabled_drives(
        steps in proptest::collection::vec(step(), 1..200)
    ) {
        let mut l = Lifecycle::new(config()).unwrap();
        let mut prev = l.state();
        for (cmd, input) in steps {
            let mut cleared = false;
            if let Some(c) = cmd {
                let res = l.command(c);
                cleared = c == CommandKind::ClearFault && res.is_ok();
                if res.is_ok() && c == CommandKind::ClearFault {
                    prop_assert!(matches!(prev, RtState::Fault | RtState::EStop));
                }
            }
            let out = l.tick(&input);
            let latched = |s| matches!(s, RtState::Fault | RtState::EStop);
            if latched(prev) && !latched(out.state) {
                prop_assert!(cleared, "{:?} -> {:?} without ClearFault", prev, out.state);
            }
            if prev == RtState::EStop && out.state == RtState::EStop && !cleared {
                prop_assert_ne!(out.estop_source, EStopSource::None);
            }
            if out.source == ServoSource::FollowChunks {
                prop_assert!(out.drives_enabled);
                prop_assert!(matches!(out.state, RtState::Idle | RtState::Executing));
                prop_assert!(input.drives.all_enabled && !input.drives.any_fault);
                prop_assert!(!input.safety.hold && input.executor.chunk_covers_tick);
            }
            if latched(out.state) {
                prop_assert_eq!(out.source, ServoSource::QuickStop);
                prop_assert!(!out.drives_enabled);
            }
            prop_assert_eq!(out.estop_source != EStopSource::None, out.state == RtState::EStop);
            prev = out.state;
        }
    }
}
