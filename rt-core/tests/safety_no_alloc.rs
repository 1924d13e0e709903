//! Proves that once constructed, the lifecycle and the safety modules allocate nothing: 800
//! servo ticks through every one of them (commands accepted and refused, faults and
//! e-stops, watchdog losses, workspace scale-backs, arm-distance holds, contact), counted by a
//! global allocator that counts only on the measuring thread.

use std::hint::black_box;
use std::path::Path;

use vca_protocol::msg::{CommandKind, RtState};
use vca_robot::config::RobotConfig;
use vca_robot::kinematics::{ArmKinematics, MAX_JOINTS};
use vca_rt_core::lifecycle::{
    DriveConditions, ExecutorConditions, Lifecycle, LifecycleConfig, SafetyConditions, TickInput,
};
use vca_rt_core::safety::arm_distance::{ArmDistanceConfig, ArmDistanceGuard};
use vca_rt_core::safety::contact::{ContactConfig, ContactDetector};
use vca_rt_core::safety::watchdog::SafetyWatchdogs;
use vca_rt_core::safety::workspace::{Aabb, WorkspaceConfig, WorkspaceLimiter};

#[global_allocator]
static GLOBAL: vca_test_support::CountingAlloc = vca_test_support::CountingAlloc;

use vca_test_support::allocations_in;

#[test]
fn the_counter_counts() {
    // Without this the test below could pass by measuring nothing.
    let n = allocations_in(|| drop(black_box(vec![1u8; 32])));
    assert_eq!(n, 1);
}

#[test]
fn lifecycle_and_safety_modules_never_allocate_after_construction() {
    let cfg =
        RobotConfig::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/robot.toml"))
            .unwrap();
    let left = ArmKinematics::from_config(&cfg, &cfg.arms[0]).unwrap();
    let right = ArmKinematics::from_config(&cfg, &cfg.arms[1]).unwrap();
    let mut life = Lifecycle::new(LifecycleConfig::for_servo_rate(250)).unwrap();
    let mut dogs = SafetyWatchdogs::<14>::new(&cfg.watchdogs, 250).unwrap();
    let bounds = Aabb {
        min: [-0.3, -0.9, -0.5],
        max: [0.8, 0.9, 0.9],
    };
    let mut ws = WorkspaceLimiter::new(left.clone(), WorkspaceConfig::new(bounds, 0.0)).unwrap();
    let mut dist =
        ArmDistanceGuard::new([left, right], ArmDistanceConfig::uniform(0.05, 0.05, 0.0)).unwrap();
    let mut contact = ContactDetector::<6>::new(ContactConfig::uniform(50.0, 250)).unwrap();
    let commands = CommandKind::ALL;
    let mut q = [[0.0; MAX_JOINTS]; 2];
    q[0][..6].copy_from_slice(&[-0.3, -1.2, 1.5, -1.9, -1.57, 0.0]);
    q[1][..6].copy_from_slice(&[0.3, -1.2, 1.5, -1.9, -1.57, 0.0]);
    let mut states = 0u64;
    let mut refused = 0u64;
    let n = allocations_in(|| {
        for t in 0..800u64 {
            let now = t * 4_000_000;
            // Watchdogs: heartbeats with gaps, one drive dropping PDOs for a while.
            if t % 700 < 400 {
                dogs.operator.feed(now);
                dogs.worker.feed(now);
            }
            dogs.drive_heartbeat.iter_mut().for_each(|d| d.feed(now));
            let mut pdo = [true; 14];
            pdo[3] = !(500..520).contains(&t);
            let _ = dogs.chunk.admit(now.saturating_sub(8_000_000), now);
            let report = dogs.tick(now, &pdo);
            // Motion toward the other arm and down toward the table.
            let mut want = q;
            want[0][0] -= 0.004 * ((t % 200) as f64 - 60.0).signum();
            want[0][1] += 0.003;
            if t % 97 == 0 {
                want[0][2] = f64::NAN;
            }
            want[1][0] += 0.004;
            if t % 101 == 0 {
                want[1][3] = f64::NAN;
            }
            let w = ws.enforce(&q[0], &want[0]);
            want[0] = w.command;
            let d = dist.enforce(&q, &want, t % 500 < 100);
            q = d.command;
            // Torque: a load with a hit now and then.
            let hit = if t % 400 > 390 { 300.0 } else { 0.0 };
            let torque: [f64; 6] =
                std::array::from_fn(|j| 100.0 * ((t as f64) * 0.01 + j as f64).sin() + hit);
            let c = contact.update(&torque, &[0.05; 6]);
            if t % 300 == 299 {
                contact.disarm();
                contact.rearm();
            }
            // Lifecycle: a command every 37 ticks, cycling through all of them.
            if t % 37 == 0
                && life
                    .command(commands[(t / 37) as usize % commands.len()])
                    .is_err()
            {
                refused += 1;
            }
            let input = TickInput {
                drives: DriveConditions {
                    communicating: report.communicating,
                    all_enabled: life.state() != RtState::Disabled,
                    any_fault: t % 600 == 599,
                    feedback_lost: report.feedback_lost,
                    bus_off: false,
                },
                executor: ExecutorConditions {
                    chunk_covers_tick: t % 300 < 200,
                    commanded_speed: if t % 150 < 100 { 0.5 } else { 0.0 },
                },
                safety: SafetyConditions {
                    contact: c.contact,
                    limit_unkeepable: w.unkeepable() || d.unkeepable(),
                    internal: false,
                    hold: report.hold,
                },
                homing_done: t % 50 == 0,
            };
            let out = life.tick(&input);
            states += u64::from(out.state.as_u8()) + out.events.len() as u64;
            black_box(&out);
        }
    });
    assert_eq!(n, 0, "allocations in the loop");
    // The loop did exercise the modules.
    assert!(refused > 0);
    assert!(life.counters().transitions > 10, "{:?}", life.counters());
    assert!(
        ws.counters().scaled + ws.counters().held > 0,
        "{:?}",
        ws.counters()
    );
    assert!(ws.counters().non_finite > 0);
    assert!(
        dist.counters().held > 0 && dist.counters().non_finite > 0,
        "{:?}",
        dist.counters()
    );
    assert!(contact.counters().over_threshold > 0);
    assert!(dogs.operator.counters().losses > 0);
    assert!(dogs.feedback.counters().losses > 0);
    black_box(states);
}
