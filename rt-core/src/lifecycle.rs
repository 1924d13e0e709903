//! rt-core's lifecycle: the state machine that decides, every servo tick, whether the drives are
//! powered and where the servo command comes from.
//!
//! The states mean hardware conditions, as in ros2_control's hardware lifecycle, and
//! are [`RtState`] of the protocol:
//!
//! | state       | drives                         | servo command source              |
//! |-------------|--------------------------------|-----------------------------------|
//! | `Init`      | not yet communicating          | [`ServoSource::FollowFeedback`]   |
//! | `Disabled`  | feedback read, power stage off | [`ServoSource::FollowFeedback`]   |
//! | `Enabling`  | brought to operation enabled   | [`ServoSource::FollowFeedback`]   |
//! | `Homing`    | enabled                        | [`ServoSource::HomeTrajectory`]   |
//! | `Idle`      | enabled, holding               | chunks (when one covers the tick, commanding no motion) or hold |
//! | `Executing` | enabled, chunks command motion | [`ServoSource::FollowChunks`]     |
//! | `Starved`   | enabled, chunks ran out        | [`ServoSource::Hold`]             |
//! | `Fault`     | quick stop all axes (latched)  | [`ServoSource::QuickStop`]        |
//! | `EStop`     | quick stop all axes (latched)  | [`ServoSource::QuickStop`]        |
//!
//! Transitions (every one is also an [`Event::Transition`] with its [`Cause`]):
//! - `Init -> Disabled` once every drive communicates.
//! - `Disabled -> Enabling` on [`CommandKind::Enable`]; `Enabling -> Homing` once every drive is
//!   operation enabled, the first time since start (rt-core homes by itself only at start-up and
//!   on [`CommandKind::Home`]), `Enabling -> Idle` later times; `Enabling -> Disabled` when the
//!   drives are not all enabled within [`LifecycleConfig::enable_timeout_ticks`].
//! - `Homing -> Idle` when the home trajectory is done.
//! - `Idle -> Executing` as soon as a chunk covers the tick and commands a joint speed above
//!   [`LifecycleConfig::motion_speed`]; `Executing -> Idle` (and `Starved -> Idle`) after
//!   [`LifecycleConfig::still_ticks`] consecutive ticks at or below it; `Executing -> Starved`
//!   when no chunk covers the tick; `Starved -> Executing` when a moving chunk covers it again.
//! - A hold request (operator absent, ml-worker lost after its chunk: see
//!   [`crate::safety::watchdog`]) makes the source [`ServoSource::Hold`] and `Executing -> Idle`;
//!   chunks are followed again once it is withdrawn.
//! - [`CommandKind::Home`] from `Idle`, `Executing` or `Starved` -> `Homing`.
//! - [`CommandKind::Disable`] from an enabled state holds for
//!   [`LifecycleConfig::disable_hold_ticks`] (reported as `Idle`), then `-> Disabled`; from
//!   `Enabling` it is immediate.
//! - A faulted drive, or a drive that leaves operation enabled while it should be enabled ->
//!   `Fault` (quick stop all axes). An e-stop command or condition (bus-off, feedback lost,
//!   contact, a safety limit that cannot be kept, internal) -> `EStop` with its [`EStopSource`]
//!   latched (the first cause is kept; `Fault -> EStop` escalates). Both are left only by
//!   [`CommandKind::ClearFault`], which is refused while any cause is still present, and then go
//!   to `Disabled` (the operator enables again; `Init` when the drives are not communicating).
//!
//! Commands that do not apply are refused with a [`Refused`] (returned and counted); heartbeat,
//! class, episode and follow-mode commands (the controller's) are not the lifecycle's and are [`CommandOutcome::Ignored`].
//!
//! Clock-free: the caller passes one [`TickInput`] per servo tick (durations are tick counts).
//!
//! **Real-time safety**: everything here is real-time safe, construction included: no allocation
//! (events go to a fixed array of [`MAX_EVENTS`]), no locks, no loops (`O(1)` per call).

use vca_protocol::msg::{CommandKind, EStopSource, RtState};

/// Most events one [`TickOutput`] carries (more are dropped and counted).
pub const MAX_EVENTS: usize = 8;

/// Settings of the [`Lifecycle`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LifecycleConfig {
    /// Commanded joint speed, rad/s, above which chunks "command motion" (largest over joints).
    pub motion_speed: f64,
    /// Consecutive ticks at or below [`Self::motion_speed`] before `Executing -> Idle`.
    pub still_ticks: u32,
    /// Ticks `Enabling` may take before it gives up (`-> Disabled`).
    pub enable_timeout_ticks: u32,
    /// Ticks the arms hold after a disable command before the power stages go off.
    pub disable_hold_ticks: u32,
}

impl LifecycleConfig {
    /// Defaults for a servo rate of `servo_hz`: motion above 0.01 rad/s, still for 100 ms,
    /// enabling within 2 s, holding 200 ms before disabling.
    pub fn for_servo_rate(servo_hz: u32) -> Self {
        let ticks = |ms: u32| (u64::from(servo_hz) * u64::from(ms)).div_ceil(1000).max(1) as u32;
        Self {
            motion_speed: 0.01,
            still_ticks: ticks(100),
            enable_timeout_ticks: ticks(2000),
            disable_hold_ticks: ticks(200),
        }
    }

    /// Checks the settings.
    pub fn validate(&self) -> Result<(), LifecycleError> {
        if !(self.motion_speed.is_finite() && self.motion_speed >= 0.0) {
            return Err(LifecycleError::MotionSpeed(self.motion_speed));
        }
        if self.still_ticks == 0 {
            return Err(LifecycleError::ZeroTicks("still_ticks"));
        }
        if self.enable_timeout_ticks == 0 {
            return Err(LifecycleError::ZeroTicks("enable_timeout_ticks"));
        }
        Ok(())
    }
}

/// Invalid [`LifecycleConfig`].
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum LifecycleError {
    /// The motion threshold is negative or not finite.
    #[error("motion_speed {0} rad/s must be finite and >= 0")]
    MotionSpeed(f64),
    /// A tick count that must be positive is zero.
    #[error("{0} must be > 0")]
    ZeroTicks(&'static str),
}

/// What the drives report this tick (over all axes of both arms).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct DriveConditions {
    /// Every drive answers (NMT operational, PDOs arriving).
    pub communicating: bool,
    /// Every drive is in CiA 402 "operation enabled".
    pub all_enabled: bool,
    /// Some drive has its CiA 402 fault bit set.
    pub any_fault: bool,
    /// The feedback watchdog says some drive's PDOs stopped arriving.
    pub feedback_lost: bool,
    /// Some CAN bus is bus-off.
    pub bus_off: bool,
}

/// What the chunk executor reports this tick.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ExecutorConditions {
    /// A stored chunk covers this tick (the executor is not starved).
    pub chunk_covers_tick: bool,
    /// Largest commanded joint speed of the chunk target, rad/s (NaN counts as motion).
    pub commanded_speed: f64,
}

/// Conditions from the safety modules this tick.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SafetyConditions {
    /// Contact detected from the torque feedback ([`crate::safety::contact`]).
    pub contact: bool,
    /// A workspace, table or arm-distance limit cannot be kept (the arm is outside already).
    pub limit_unkeepable: bool,
    /// rt-core itself failed (overrun storm, internal inconsistency).
    pub internal: bool,
    /// Hold requested by a watchdog: operator absent, or ml-worker lost and its chunk finished.
    pub hold: bool,
}

/// Everything [`Lifecycle::tick`] reads.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct TickInput {
    /// Drives.
    pub drives: DriveConditions,
    /// Chunk executor.
    pub executor: ExecutorConditions,
    /// Safety modules and watchdogs.
    pub safety: SafetyConditions,
    /// The home trajectory has arrived at the home pose (read in `Homing` only).
    pub homing_done: bool,
}

/// Where the servo loop takes this tick's command from.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Hash)]
pub enum ServoSource {
    /// Targets track the measured positions (drives not enabled: enabling never jumps).
    #[default]
    FollowFeedback,
    /// The chunk executor's target, through the limits.
    FollowChunks,
    /// Hold the last command (the limiter brakes to rest smoothly).
    Hold,
    /// The home trajectory, under the limits.
    HomeTrajectory,
    /// CiA 402 quick stop on every axis of both arms.
    QuickStop,
}

/// Why a transition happened.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Cause {
    /// An operator command.
    Command(CommandKind),
    /// Every drive now communicates.
    Communicating,
    /// Every drive reached operation enabled.
    DrivesEnabled,
    /// The drives did not all reach operation enabled in time.
    EnableTimeout,
    /// The home trajectory finished.
    HomingDone,
    /// A chunk commands motion.
    Motion,
    /// Commanded speed at or below the threshold long enough.
    Still,
    /// No chunk covers the tick any more.
    ChunksRanOut,
    /// A watchdog asked to hold.
    Hold,
    /// The disable hold elapsed.
    DisableHoldDone,
    /// A drive faulted (or left operation enabled).
    DriveFault,
    /// An e-stop condition or command, with its source.
    EStop(EStopSource),
}

/// A condition that keeps `Fault` or `EStop` from being cleared.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Blocker {
    /// A drive still has its fault bit set.
    DriveFault,
    /// Drive feedback is still missing.
    FeedbackLost,
    /// A bus is still bus-off.
    BusOff,
    /// Contact is still detected.
    Contact,
    /// A safety limit still cannot be kept.
    SafetyLimit,
    /// rt-core still reports an internal failure.
    Internal,
}

/// Why a command was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum RefusalReason {
    /// `Init`: the drives are not communicating yet.
    Starting,
    /// `Fault` or `EStop` is latched: clear it first.
    Latched,
    /// Enable while already enabled or enabling.
    AlreadyEnabled,
    /// Disable while disabled (or already disabling).
    AlreadyDisabled,
    /// Home while the drives are not enabled.
    NotEnabled,
    /// Home while homing.
    AlreadyHoming,
    /// E-stop while the e-stop is latched.
    AlreadyEStopped,
    /// Clear fault with nothing latched.
    NothingLatched,
    /// Clear fault while its cause is still present.
    CauseStillPresent(Blocker),
}

impl RefusalReason {
    /// Number of reasons (the length of [`LifecycleCounters::refused`]).
    pub const COUNT: usize = 9;

    /// Index into [`LifecycleCounters::refused`].
    pub fn index(self) -> usize {
        match self {
            RefusalReason::Starting => 0,
            RefusalReason::Latched => 1,
            RefusalReason::AlreadyEnabled => 2,
            RefusalReason::AlreadyDisabled => 3,
            RefusalReason::NotEnabled => 4,
            RefusalReason::AlreadyHoming => 5,
            RefusalReason::AlreadyEStopped => 6,
            RefusalReason::NothingLatched => 7,
            RefusalReason::CauseStillPresent(_) => 8,
        }
    }
}

/// A refused command: what, in which state, and why.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, thiserror::Error)]
#[error("{command:?} refused in {state:?}: {reason:?}")]
pub struct Refused {
    /// The command.
    pub command: CommandKind,
    /// The state it arrived in.
    pub state: RtState,
    /// Why it does not apply.
    pub reason: RefusalReason,
}

/// What an accepted command did.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum CommandOutcome {
    /// The command applies and took effect.
    Accepted,
    /// Not a lifecycle command (heartbeat, class selection, episodes): nothing to do here.
    Ignored,
}

/// Something to log, without allocating.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Event {
    /// The state changed.
    Transition {
        /// From.
        from: RtState,
        /// To.
        to: RtState,
        /// Why.
        cause: Cause,
    },
    /// A command was refused.
    Refused(Refused),
    /// A disable command started the hold before the power stages go off.
    DisableRequested,
}

/// The events of one tick, in order, in a fixed array.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Events {
    /// Storage; the first `len` are valid.
    buf: [Event; MAX_EVENTS],
    /// Valid events.
    len: usize,
}

impl Default for Events {
    fn default() -> Self {
        Self {
            buf: [Event::DisableRequested; MAX_EVENTS],
            len: 0,
        }
    }
}

impl Events {
    /// The events, oldest first.
    pub fn as_slice(&self) -> &[Event] {
        &self.buf[..self.len]
    }

    /// Number of events.
    pub fn len(&self) -> usize {
        self.len
    }

    /// No events.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Appends `e`; `false` when full (the event is dropped).
    fn push(&mut self, e: Event) -> bool {
        if self.len == MAX_EVENTS {
            return false;
        }
        self.buf[self.len] = e;
        self.len += 1;
        true
    }
}

/// What [`Lifecycle::tick`] decides for this tick.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TickOutput {
    /// The state after this tick.
    pub state: RtState,
    /// The drives must be (kept) in operation enabled; `false`: power stage off or quick stop.
    pub drives_enabled: bool,
    /// Where the command comes from.
    pub source: ServoSource,
    /// The latched e-stop source ([`EStopSource::None`] unless `state` is `EStop`).
    pub estop_source: EStopSource,
    /// Transitions and refusals since the previous tick (commands in between included).
    pub events: Events,
}

/// Counters since start.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LifecycleCounters {
    /// State changes.
    pub transitions: u64,
    /// Commands accepted.
    pub accepted: u64,
    /// Commands ignored (not lifecycle commands).
    pub ignored: u64,
    /// Commands refused, by [`RefusalReason::index`].
    pub refused: [u64; RefusalReason::COUNT],
    /// Entries into `Starved`.
    pub starvations: u64,
    /// Entries into `Fault`.
    pub faults: u64,
    /// Entries into `EStop`.
    pub estops: u64,
    /// Enabling attempts that timed out.
    pub enable_timeouts: u64,
    /// Events dropped because a tick had more than [`MAX_EVENTS`].
    pub events_dropped: u64,
}

impl LifecycleCounters {
    /// All refusals.
    pub fn refused_total(&self) -> u64 {
        self.refused.iter().sum()
    }
}

/// rt-core's state machine (see the module doc).
#[derive(Debug, Clone)]
pub struct Lifecycle {
    /// Settings.
    config: LifecycleConfig,
    /// Current state.
    state: RtState,
    /// Latched e-stop source (`EStop` only).
    estop_source: EStopSource,
    /// Homed since start (the start-up homing is done).
    homed: bool,
    /// A disable command is holding: ticks left before the power stages go off.
    disabling: Option<u32>,
    /// Ticks spent in `Enabling`.
    enabling_ticks: u32,
    /// Consecutive ticks at or below the motion speed.
    still: u32,
    /// The conditions of the last tick (what commands are judged against).
    last: TickInput,
    /// Events since the last tick output.
    events: Events,
    /// Counters.
    counters: LifecycleCounters,
}

impl Lifecycle {
    /// A lifecycle in `Init`, after checking `config`. Real-time safe.
    pub fn new(config: LifecycleConfig) -> Result<Self, LifecycleError> {
        config.validate()?;
        Ok(Self {
            config,
            state: RtState::Init,
            estop_source: EStopSource::None,
            homed: false,
            disabling: None,
            enabling_ticks: 0,
            still: 0,
            last: TickInput::default(),
            events: Events::default(),
            counters: LifecycleCounters::default(),
        })
    }

    /// The current state.
    pub fn state(&self) -> RtState {
        self.state
    }

    /// The latched e-stop source ([`EStopSource::None`] outside `EStop`).
    pub fn estop_source(&self) -> EStopSource {
        self.estop_source
    }

    /// Counters since start.
    pub fn counters(&self) -> &LifecycleCounters {
        &self.counters
    }

    /// Whether the start-up homing has been done.
    pub fn homed(&self) -> bool {
        self.homed
    }

    /// Applies an operator command, judged against the conditions of the last tick. Its
    /// transition shows in the next [`TickOutput`]'s events. Real-time safe.
    pub fn command(&mut self, kind: CommandKind) -> Result<CommandOutcome, Refused> {
        use RtState as S;
        let refuse = |reason| Err(reason);
        let result = match kind {
            CommandKind::Heartbeat
            | CommandKind::SelectClass
            | CommandKind::StartEpisode
            | CommandKind::StopEpisode
            | CommandKind::DiscardEpisode
            | CommandKind::FollowPolicy
            | CommandKind::FollowTeleop
            | CommandKind::HandoverBegin
            | CommandKind::HandoverEnd => {
                self.counters.ignored += 1;
                return Ok(CommandOutcome::Ignored);
            }
            CommandKind::Enable => match self.state {
                S::Init => refuse(RefusalReason::Starting),
                S::Disabled => {
                    self.enabling_ticks = 0;
                    self.go(S::Enabling, Cause::Command(kind));
                    Ok(())
                }
                S::Enabling | S::Idle | S::Executing | S::Starved | S::Homing => {
                    refuse(RefusalReason::AlreadyEnabled)
                }
                S::Fault | S::EStop => refuse(RefusalReason::Latched),
            },
            CommandKind::Disable => match self.state {
                S::Init => refuse(RefusalReason::Starting),
                S::Disabled => refuse(RefusalReason::AlreadyDisabled),
                S::Enabling => {
                    self.go(S::Disabled, Cause::Command(kind));
                    Ok(())
                }
                S::Idle | S::Executing | S::Starved | S::Homing => {
                    if self.disabling.is_some() {
                        refuse(RefusalReason::AlreadyDisabled)
                    } else if self.config.disable_hold_ticks == 0 {
                        self.go(S::Disabled, Cause::Command(kind));
                        Ok(())
                    } else {
                        self.disabling = Some(self.config.disable_hold_ticks);
                        self.event(Event::DisableRequested);
                        self.go(S::Idle, Cause::Command(kind));
                        Ok(())
                    }
                }
                S::Fault | S::EStop => refuse(RefusalReason::Latched),
            },
            CommandKind::Home => match self.state {
                S::Init => refuse(RefusalReason::Starting),
                S::Disabled | S::Enabling => refuse(RefusalReason::NotEnabled),
                S::Homing => refuse(RefusalReason::AlreadyHoming),
                S::Idle | S::Executing | S::Starved => {
                    if self.disabling.is_some() {
                        refuse(RefusalReason::NotEnabled)
                    } else {
                        self.go(S::Homing, Cause::Command(kind));
                        Ok(())
                    }
                }
                S::Fault | S::EStop => refuse(RefusalReason::Latched),
            },
            CommandKind::EStop => match self.state {
                S::EStop => refuse(RefusalReason::AlreadyEStopped),
                _ => {
                    self.latch_estop(EStopSource::Operator, Cause::Command(kind));
                    Ok(())
                }
            },
            CommandKind::ClearFault => match self.state {
                S::Fault | S::EStop => match blocker(&self.last) {
                    Some(b) => refuse(RefusalReason::CauseStillPresent(b)),
                    None => {
                        // Back to where the drives are: disabled, or not yet communicating.
                        let to = if self.last.drives.communicating {
                            S::Disabled
                        } else {
                            S::Init
                        };
                        self.estop_source = EStopSource::None;
                        self.go(to, Cause::Command(kind));
                        Ok(())
                    }
                },
                _ => refuse(RefusalReason::NothingLatched),
            },
        };
        match result {
            Ok(()) => {
                self.counters.accepted += 1;
                Ok(CommandOutcome::Accepted)
            }
            Err(reason) => {
                let r = Refused {
                    command: kind,
                    state: self.state,
                    reason,
                };
                self.counters.refused[reason.index()] += 1;
                self.event(Event::Refused(r));
                Err(r)
            }
        }
    }

    /// Advances one servo tick with this tick's conditions and says what to do. Real-time safe.
    pub fn tick(&mut self, input: &TickInput) -> TickOutput {
        use RtState as S;
        self.last = *input;
        let d = &input.drives;
        let powered = matches!(self.state, S::Idle | S::Executing | S::Starved | S::Homing);

        // E-stop conditions first (they outrank a fault), then drive faults.
        let estop = if d.bus_off {
            Some(EStopSource::BusOff)
        } else if d.feedback_lost && self.state != S::Init {
            Some(EStopSource::FeedbackLost)
        } else if input.safety.contact {
            Some(EStopSource::Contact)
        } else if input.safety.limit_unkeepable {
            Some(EStopSource::SafetyLimit)
        } else if input.safety.internal {
            Some(EStopSource::Internal)
        } else {
            None
        };
        if let Some(src) = estop {
            if self.state != S::EStop {
                self.latch_estop(src, Cause::EStop(src));
            }
        } else if (d.any_fault || (powered && !d.all_enabled))
            && !matches!(self.state, S::Fault | S::EStop)
        {
            self.disabling = None;
            self.counters.faults += 1;
            self.go(S::Fault, Cause::DriveFault);
        } else {
            self.advance(input);
        }

        let source = self.source(input);
        let out = TickOutput {
            state: self.state,
            drives_enabled: matches!(
                self.state,
                S::Enabling | S::Idle | S::Executing | S::Starved | S::Homing
            ),
            source,
            estop_source: self.estop_source,
            events: self.events,
        };
        self.events = Events::default();
        out
    }

    /// The ordinary transitions of a tick with no fault or e-stop condition.
    fn advance(&mut self, input: &TickInput) {
        use RtState as S;
        let e = &input.executor;
        // NaN speed counts as motion (never mistaken for still).
        let moving = e.chunk_covers_tick
            && (e.commanded_speed > self.config.motion_speed || e.commanded_speed.is_nan());
        if moving {
            self.still = 0;
        } else {
            self.still = self.still.saturating_add(1);
        }
        if let Some(left) = self.disabling {
            if left <= 1 {
                self.disabling = None;
                self.go(S::Disabled, Cause::DisableHoldDone);
            } else {
                self.disabling = Some(left - 1);
                if self.state != S::Idle {
                    self.go(S::Idle, Cause::Command(CommandKind::Disable));
                }
            }
            return;
        }
        let hold = input.safety.hold;
        match self.state {
            S::Init => {
                if input.drives.communicating {
                    self.go(S::Disabled, Cause::Communicating);
                }
            }
            S::Disabled | S::Fault | S::EStop => {}
            S::Enabling => {
                if input.drives.all_enabled {
                    if self.homed {
                        self.go(S::Idle, Cause::DrivesEnabled);
                    } else {
                        self.go(S::Homing, Cause::DrivesEnabled);
                    }
                } else {
                    self.enabling_ticks += 1;
                    if self.enabling_ticks >= self.config.enable_timeout_ticks {
                        self.counters.enable_timeouts += 1;
                        self.go(S::Disabled, Cause::EnableTimeout);
                    }
                }
            }
            S::Homing => {
                if input.homing_done {
                    self.homed = true;
                    self.go(S::Idle, Cause::HomingDone);
                }
            }
            S::Idle => {
                if moving && !hold {
                    self.go(S::Executing, Cause::Motion);
                }
            }
            S::Executing => {
                if hold {
                    self.go(S::Idle, Cause::Hold);
                } else if !e.chunk_covers_tick {
                    self.counters.starvations += 1;
                    self.go(S::Starved, Cause::ChunksRanOut);
                } else if self.still >= self.config.still_ticks {
                    self.go(S::Idle, Cause::Still);
                }
            }
            S::Starved => {
                if moving && !hold {
                    self.go(S::Executing, Cause::Motion);
                } else if e.chunk_covers_tick && self.still >= self.config.still_ticks {
                    self.go(S::Idle, Cause::Still);
                }
            }
        }
    }

    /// The command source in the current state.
    fn source(&self, input: &TickInput) -> ServoSource {
        use RtState as S;
        match self.state {
            S::Init | S::Disabled | S::Enabling => ServoSource::FollowFeedback,
            S::Homing => ServoSource::HomeTrajectory,
            S::Fault | S::EStop => ServoSource::QuickStop,
            S::Starved => ServoSource::Hold,
            S::Idle | S::Executing => {
                if self.disabling.is_none()
                    && !input.safety.hold
                    && input.executor.chunk_covers_tick
                {
                    ServoSource::FollowChunks
                } else {
                    ServoSource::Hold
                }
            }
        }
    }

    fn latch_estop(&mut self, src: EStopSource, cause: Cause) {
        self.disabling = None;
        self.estop_source = src;
        self.counters.estops += 1;
        self.go(RtState::EStop, cause);
    }

    fn go(&mut self, to: RtState, cause: Cause) {
        let from = self.state;
        if from == to {
            return;
        }
        self.state = to;
        self.still = 0;
        if to != RtState::EStop {
            self.estop_source = EStopSource::None;
        }
        self.counters.transitions += 1;
        self.event(Event::Transition { from, to, cause });
    }

    fn event(&mut self, e: Event) {
        if !self.events.push(e) {
            self.counters.events_dropped += 1;
        }
    }
}

/// The first condition in `input` that keeps a latched state from clearing.
fn blocker(input: &TickInput) -> Option<Blocker> {
    let d = &input.drives;
    let s = &input.safety;
    if d.any_fault {
        Some(Blocker::DriveFault)
    } else if d.bus_off {
        Some(Blocker::BusOff)
    } else if d.feedback_lost {
        Some(Blocker::FeedbackLost)
    } else if s.contact {
        Some(Blocker::Contact)
    } else if s.limit_unkeepable {
        Some(Blocker::SafetyLimit)
    } else if s.internal {
        Some(Blocker::Internal)
    } else {
        None
    }
}
