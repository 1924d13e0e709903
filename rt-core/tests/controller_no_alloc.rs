//! The servo cycle allocates and frees nothing: a counting global allocator (per thread) around
//! 600 cycles of [`Controller::cycle`] over a real CiA 402 master on the UDP CAN bus, with seven
//! simulated drives on another thread, chunks arriving through the hand-off, the operator's
//! commands (heartbeats, Enable, EStop, ClearFault) driving the lifecycle through homing,
//! execution, a latched e-stop and its clear, and snapshots going out.

mod common;
use common::sim_arm::any;

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use vca_hw_drivers::can::{CanTransport, Clock, MonotonicClock, UdpEndpoint};
use vca_hw_drivers::canopen::{
    AxisKind, BusMaster, GripperScale, JointScale, MasterConfig, NodeId,
};
use vca_protocol::msg::EStopSource;
use vca_protocol::msg::{ActionChunk, ActionSpace, CommandKind, Header, RtState, Time};
use vca_robot::config::Watchdogs;
use vca_rt_core::capacity::MAX_AXES;
use vca_rt_core::cartesian::CartesianGuard;
use vca_rt_core::chunk::{ExecutorConfig, InboxConfig, TemporalEnsembler};
use vca_rt_core::controller::Controller;
use vca_rt_core::handoff;
use vca_rt_core::lifecycle::{Lifecycle, LifecycleConfig};
use vca_rt_core::safety::contact::{ContactConfig, ContactDetector};
use vca_rt_core::safety::watchdog::SafetyWatchdogs;
use vca_rt_core::safety::{JointLimits, Limiter};
use vca_rt_core::servo_loop::Cycle;
use vca_rt_core::supervision::Supervision;

#[global_allocator]
static GLOBAL: vca_test_support::CountingAlloc = vca_test_support::CountingAlloc;

/// Allocator calls (allocations, reallocations, frees) this thread made so far.
fn calls() -> u64 {
    vca_test_support::allocator_calls()
}

fn chunk(seq: u64, t_obs: u64, base: &[f64]) -> Box<ActionChunk> {
    let (len, dim) = (20u32, 7u32);
    let mut actions = Vec::new();
    for a in 0..len {
        for (i, b) in base.iter().enumerate().take(7) {
            let v = if i == 6 {
                0.5
            } else {
                b + 0.002 * f64::from(a)
            };
            actions.push(v as f32);
        }
    }
    Box::new(ActionChunk {
        header: Header::new(Time::now(), "robot"),
        seq,
        t_obs,
        policy_rate_hz: 50.0,
        length: len,
        dim,
        action_space: ActionSpace::JointPositions,
        actions,
        model_id: "no-alloc".into(),
        inference_time_us: 0,
        handover: false,
    })
}

#[test]
fn the_servo_cycle_neither_allocates_nor_frees() {
    let before = calls();
    drop(std::hint::black_box(vec![0u8; 8]));
    assert!(calls() > before, "the counter sees this thread");

    let stop = Arc::new(AtomicBool::new(false));
    let (hub, sims) = common::sim_arm::arm_on_udp(stop.clone());
    let clock: Arc<dyn Clock> = Arc::new(MonotonicClock::new());
    let axes: Vec<(NodeId, AxisKind)> = (1..=7u8)
        .map(|n| {
            let kind = if n == 7 {
                AxisKind::Gripper(GripperScale::new(0, 10_000).unwrap())
            } else {
                AxisKind::Joint(JointScale::new(4096, 100.0, false, 0.0).unwrap())
            };
            (NodeId::new(n).unwrap(), kind)
        })
        .collect();
    let ep: Box<dyn CanTransport + Send> =
        Box::new(UdpEndpoint::connect(any(), hub.local_addr()).unwrap());
    let mut master = BusMaster::new(ep, clock.clone(), MasterConfig::default(), &axes).unwrap();
    master.run_startup(Duration::from_secs(10)).unwrap();
    let start: Vec<f64> = master
        .axes()
        .iter()
        .map(|a| a.feedback().position)
        .collect();

    let mut limits = [JointLimits::new(-1.0, 1.0, 1.0, 1.0); MAX_AXES];
    for l in limits.iter_mut().take(6) {
        *l = JointLimits::new(-3.0, 3.0, 1.5, 15.0);
    }
    limits[6] = JointLimits::gripper(2.0, 40.0);
    let inbox = InboxConfig::new(7, ActionSpace::JointPositions, 50.0);
    let executor = vca_rt_core::chunk::Executor::new(
        ExecutorConfig::new(inbox, 5),
        TemporalEnsembler::new(0.01).into(),
        &start,
    );
    let (handoff, ends) = handoff::handoff(clock.clone());
    // Home 0.1 rad from where joint 0 is: the start-up homing moves it there first.
    let mut home = [0.0; MAX_AXES];
    home[..7].copy_from_slice(&start);
    home[0] += 0.1;
    let supervision = Supervision {
        lifecycle: Lifecycle::new(LifecycleConfig::for_servo_rate(250)).unwrap(),
        watchdogs: SafetyWatchdogs::new(&Watchdogs::default(), 250).unwrap(),
        contact: ContactDetector::new(ContactConfig::uniform(2000.0, 250)).unwrap(),
        home,
        home_tolerance: 0.01,
        rest_speed: 0.02,
        // One arm without kinematics here (the two-arm rig of controller_safety.rs covers the
        // Cartesian checks, IK and teleoperation, allocation-free as well).
        cartesian: CartesianGuard::disabled(),
        gripper_force_permille: [0.0; MAX_AXES],
    };
    let mut ctl = Controller::new(
        vec![master],
        executor,
        Limiter::new(limits).unwrap(),
        supervision,
        5,
        4_000_000,
        handoff,
    );

    // Chunks and commands are made (allocated) here, on this thread, before counting starts;
    // the cycle only moves the boxes back and forth.
    let prepared: Vec<Box<ActionChunk>> = (0..12).map(|i| chunk(i + 1, i * 10, &start)).collect();
    let mut prepared = prepared.into_iter();
    let mut allocations = 0;
    let mut snapshots = 0;
    let mut states: Vec<RtState> = Vec::with_capacity(1000);
    let mut estop_source = EStopSource::None;
    let ticks = 900u64;
    for tick in 0..ticks {
        if tick % 50 == 0 {
            if let Some(c) = prepared.next() {
                ends.chunks.try_send(c).unwrap();
            }
        }
        if tick % 25 == 0 {
            ends.commands.try_send(CommandKind::Heartbeat).unwrap();
        }
        let command = match tick {
            5 => Some(CommandKind::Enable),
            560 => Some(CommandKind::EStop),
            // One clears (judged once the drives have run down).
            640 => Some(CommandKind::ClearFault),
            700 => Some(CommandKind::Enable),
            _ => None,
        };
        if let Some(c) = command {
            ends.commands.try_send(c).unwrap();
        }
        ends.worker.mark();
        let t = std::time::Instant::now();
        let before = calls();
        assert!(ctl.cycle(tick, 0));
        allocations += calls() - before;
        while let Ok(s) = ends.snapshots.try_recv() {
            snapshots += 1;
            if states.last() != Some(&s.state) {
                states.push(s.state);
            }
            if s.state == RtState::EStop {
                estop_source = s.estop;
            }
            assert!(s.operator_present || tick < 5, "tick {tick}");
        }
        // Keep the period roughly (the drives run in real time).
        if let Some(rest) = Duration::from_millis(4).checked_sub(t.elapsed()) {
            std::thread::sleep(rest);
        }
    }
    assert_eq!(allocations, 0, "the servo cycle called the allocator");
    assert_eq!(snapshots, ticks / 5);
    // Disabled at start, enabled and homed, chunks executed, e-stopped, cleared, enabled again
    // (no second homing).
    let want = [
        RtState::Disabled,
        RtState::Enabling,
        RtState::Homing,
        RtState::Idle,
        RtState::Executing,
    ];
    assert!(states.starts_with(&want[..1]), "{states:?}");
    let mut rest = states.iter();
    for w in want.iter().chain(&[
        RtState::EStop,
        RtState::Disabled,
        RtState::Enabling,
        RtState::Idle,
    ]) {
        assert!(
            rest.any(|s| s == w),
            "{w:?} missing or out of order in {states:?}"
        );
    }
    assert_eq!(estop_source, EStopSource::Operator);
    assert_eq!(states.iter().filter(|s| **s == RtState::Homing).count(), 1);
    assert_eq!(ctl.state(), RtState::Idle);
    let returned = std::iter::from_fn(|| ends.chunks_back.try_recv().ok()).count();
    assert_eq!(
        returned, 12,
        "every chunk went back to the bus side to be freed"
    );
    stop.store(true, Ordering::Relaxed);
    sims.join().unwrap();
}
