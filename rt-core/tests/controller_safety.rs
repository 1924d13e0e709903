//! The servo cycle's safety and command paths over 14 simulated drives on two UDP CAN buses
//! (the rig of `common::rig`, built from a robot config as `vca-rt` builds it), each proven
//! allocation-free with a counting global allocator:
//! - a chunk that would take an arm into the table is held above it (counted), and one that
//!   would bring the arms together is held apart (counted), without an e-stop;
//! - a chunk flagged as a handover lets the wrists and tools come to the handover minimum (and
//!   no closer), its flag ends with the next unflagged chunk, and the table still holds it;
//! - a drive fault on one axis quick-stops both arms, and one ClearFault clears it;
//! - a drive whose heartbeat was lost comes back with ClearFault + Enable (its bus's start-up
//!   re-run), without restarting the controller;
//! - an end-effector chunk brings the tool to its pose (IK in the servo path);
//! - teleoperation is followed under the joint limits after `FollowTeleop`, and the arm holds
//!   (`Starved`) when the master arm goes quiet;
//! - a teleoperated handover gets the handover minimum between the operator's `HandoverBegin`
//!   and `HandoverEnd` (recorded as the snapshot's `handover`), and only under teleoperation.

mod common;
use common::rig::Rig;

use nalgebra::{Isometry3, Vector3};
use vca_protocol::msg::{ActionChunk, ActionSpace, CommandKind, EStopSource, RtState};
use vca_robot::config::RobotConfig;
use vca_robot::kinematics::{ArmKinematics, arm_features};
use vca_rt_core::assemble;
use vca_rt_core::capacity::MAX_AXES;
use vca_rt_core::lifecycle::ServoSource;
use vca_rt_core::safety::arm_distance::{MAX_POINTS, chain_points};
use vca_rt_core::teleop::ScriptedTeleop;

#[global_allocator]
static GLOBAL: vca_test_support::CountingAlloc = vca_test_support::CountingAlloc;

/// Both arms' home: the UR5 "ready" pose (upper arm up, forearm forward, tool down).
const HOME: [f64; 7] = [
    0.0,
    -std::f64::consts::FRAC_PI_2,
    std::f64::consts::FRAC_PI_2,
    -std::f64::consts::FRAC_PI_2,
    -std::f64::consts::FRAC_PI_2,
    0.0,
    1.0,
];

/// A joint-space chunk of `len` actions, all at `q` (14 values), observed at `t_obs`.
fn hold_chunk(seq: u64, t_obs: u64, len: u32, q: &[f64]) -> ActionChunk {
    let f = |_: u64, j: usize| q[j] as f32;
    common::chunk(seq, t_obs, len, q.len() as u32, f)
}

/// A joint-space chunk of `len` actions from `from` to `to` (14 values each, linearly),
/// observed at `t_obs`.
fn lerp_chunk(seq: u64, t_obs: u64, len: u32, from: &[f64], to: &[f64]) -> ActionChunk {
    let f = |t: u64, j: usize| {
        let s = ((t - t_obs) as f64 / f64::from(len - 1)).min(1.0);
        (from[j] + (to[j] - from[j]) * s) as f32
    };
    common::chunk(seq, t_obs, len, from.len() as u32, f)
}

/// Lowest height of an arm's checked points (elbow to tool) at the joint angles `q`, m.
fn lowest_point(kin: &ArmKinematics, q: &[f64]) -> f64 {
    let mut j = [0.0; 7];
    j[..6].copy_from_slice(&q[..6]);
    let mut pts = [Vector3::zeros(); MAX_POINTS];
    let n = chain_points(kin, &j, &mut pts);
    pts[2..n].iter().map(|p| p.z).fold(f64::INFINITY, f64::min)
}

#[test]
fn the_example_home_poses_pass_the_cartesian_checks() {
    for name in ["robot.toml", "sim.toml"] {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../config")
            .join(name);
        let cfg = RobotConfig::load(&path).unwrap();
        let kin: Vec<_> = cfg
            .arms
            .iter()
            .map(|a| ArmKinematics::from_config(&cfg, a).unwrap())
            .collect();
        assemble::supervision(&cfg, &kin).unwrap();
    }
    // A home below the table is refused, naming the settings.
    let text = common::rig::sim_config(
        [
            "127.0.0.1:1".parse().unwrap(),
            "127.0.0.1:2".parse().unwrap(),
        ],
        7447,
        &HOME,
        "[safety]\ntable_z = 0.9\nworkspace_max = [1.2, 1.2, 2.0]\n",
    );
    let cfg = RobotConfig::parse(&text, std::path::Path::new("t.toml")).unwrap();
    let kin: Vec<_> = cfg
        .arms
        .iter()
        .map(|a| ArmKinematics::from_config(&cfg, a).unwrap())
        .collect();
    let e = assemble::supervision(&cfg, &kin).unwrap_err().to_string();
    assert!(e.contains("safety.table_z"), "{e}");
}

#[test]
fn a_chunk_into_the_table_is_held_above_it() {
    let mut rig = Rig::new(&HOME, "");
    rig.enable_and_home();
    let kin = rig.kin[0].clone();
    let s = rig.last.unwrap();
    let home: Vec<f64> = s.command[..14].to_vec();
    // The shoulder-lift direction that lowers the left tool, far enough to hit the table.
    let mut down = home.clone();
    let mut up = home.clone();
    down[1] += 1.2;
    up[1] -= 1.2;
    let target = if lowest_point(&kin, &down) < lowest_point(&kin, &up) {
        down
    } else {
        up
    };
    assert!(
        lowest_point(&kin, &target) < -0.05,
        "the target goes below the table"
    );
    let floor = rig.cfg.safety.table_z + rig.cfg.safety.table_clearance;
    let t0 = rig.tick / 5;
    rig.chunk(hold_chunk(1, t0, 100, &target));
    let mut lowest = f64::INFINITY;
    for _ in 0..500 {
        rig.cycle();
        let s = rig.last.unwrap();
        assert_ne!(s.state, RtState::EStop, "{:?}", s.estop);
        lowest = lowest.min(lowest_point(&kin, &s.command[..6]));
    }
    let s = rig.last.unwrap();
    assert!(s.workspace_holds > 0, "held and counted");
    assert!(
        lowest >= floor - 1e-3,
        "commanded points stay above the table: {lowest} m, floor {floor} m"
    );
    assert!(
        lowest_point(&kin, &s.position[..6]) >= floor - 0.01,
        "and so do the measured ones"
    );
    assert_eq!(rig.allocations, 0, "the servo cycle called the allocator");
}

#[test]
fn arms_moving_into_each_other_are_held_apart() {
    let mut rig = Rig::new(&HOME, "");
    rig.enable_and_home();
    let s = rig.last.unwrap();
    let home: Vec<f64> = s.command[..14].to_vec();
    let (guard, _) = arm_distance_guards(&rig);
    // Both shoulder pans turned toward the other arm.
    let mut target = home.clone();
    let mut best = f64::INFINITY;
    for (l, r) in [(1.2, -1.2), (-1.2, 1.2), (1.2, 1.2), (-1.2, -1.2)] {
        let mut q = home.clone();
        q[0] += l;
        q[7] += r;
        if margin(&guard, &q) < best {
            best = margin(&guard, &q);
            target = q;
        }
    }
    assert!(best < -0.05, "the target brings the arms together: {best}");
    let min_clearance = rig.cfg.safety.min_arm_distance;
    let t0 = rig.tick / 5;
    rig.chunk(hold_chunk(1, t0, 100, &target));
    let mut worst = f64::INFINITY;
    for _ in 0..500 {
        rig.cycle();
        let s = rig.last.unwrap();
        assert_ne!(s.state, RtState::EStop, "{:?}", s.estop);
        worst = worst.min(margin(&guard, &s.command[..14]));
    }
    let s = rig.last.unwrap();
    assert!(s.arm_distance_holds > 0, "held and counted");
    assert!(
        worst >= -0.01,
        "the commanded arms keep (nearly) {min_clearance} m: margin {worst} m"
    );
    assert_eq!(rig.allocations, 0, "the servo cycle called the allocator");
}

/// The rig's arm-distance guards: the normal one and one with the handover minimum applied.
fn arm_distance_guards(
    rig: &Rig,
) -> (
    vca_rt_core::cartesian::CartesianGuard,
    vca_rt_core::cartesian::CartesianGuard,
) {
    let normal = assemble::supervision(&rig.cfg, &rig.kin).unwrap().cartesian;
    let mut handover = normal.clone();
    handover.set_handover(true);
    (normal, handover)
}

/// The guard's margin (m; negative: closer than its minimum) for the 14 commanded positions `q`.
fn margin(guard: &vca_rt_core::cartesian::CartesianGuard, q: &[f64]) -> f64 {
    let mut a = [0.0; MAX_AXES];
    a[..14].copy_from_slice(q);
    guard.check(&a).1
}

#[test]
fn a_handover_chunk_gets_the_handover_minimum_and_nothing_else() {
    let mut rig = Rig::new(&HOME, "");
    rig.enable_and_home();
    let s = rig.last.unwrap();
    let home: Vec<f64> = s.command[..14].to_vec();
    let (normal, handover) = arm_distance_guards(&rig);
    let (min, hand) = (
        rig.cfg.safety.min_arm_distance,
        rig.cfg.safety.handover_min_arm_distance,
    );
    assert!(
        hand < min - 0.02,
        "the config relaxes handovers: {hand} < {min}"
    );
    // Both arms reach forward with wrist 1 at `wrist`, then swing their shoulder pans toward
    // each other by 0.6 rad in a flagged chunk (the guard brakes the swing where the margin
    // ends). Returns the worst normal and handover margins of the commands during the swing.
    let mut seq = 0;
    let mut swing = |rig: &mut Rig, wrist: f64| {
        let from: Vec<f64> = rig.last.unwrap().command[..14].to_vec();
        let mut reach = home.clone();
        for arm in 0..2 {
            reach[arm * 7..arm * 7 + 6].copy_from_slice(&[0.0, -1.2, 1.5, wrist, 0.0, 0.0]);
        }
        assert!(margin(&normal, &reach) > 0.0, "apart when reaching forward");
        seq += 1;
        rig.chunk(lerp_chunk(seq, rig.tick / 5, 100, &from, &reach));
        for _ in 0..700 {
            rig.cycle();
        }
        let mut swung = reach.clone();
        swung[0] -= 0.6;
        swung[7] += 0.6;
        assert!(
            margin(&handover, &swung) < -0.02,
            "the swing breaks every minimum"
        );
        seq += 1;
        let mut flagged = lerp_chunk(seq, rig.tick / 5, 100, &reach, &swung);
        flagged.handover = true;
        rig.chunk(flagged);
        let (mut worst_normal, mut worst_handover) = (f64::INFINITY, f64::INFINITY);
        for _ in 0..700 {
            rig.cycle();
            let s = rig.last.unwrap();
            assert_ne!(s.state, RtState::EStop, "{:?}", s.estop);
            worst_normal = worst_normal.min(margin(&normal, &s.command[..14]));
            worst_handover = worst_handover.min(margin(&handover, &s.command[..14]));
        }
        (worst_normal, worst_handover)
    };
    // Wrists bent down: the first pair to meet is a forearm and the other arm's tool segment, a
    // handover pair. The tools come closer than the normal minimum, down to the handover one.
    let holds = rig.last.unwrap().arm_distance_holds;
    let (worst_normal, worst_handover) = swing(&mut rig, -1.5);
    let s = rig.last.unwrap();
    assert!(s.handover_ticks > 0, "the flag was applied");
    assert!(s.arm_distance_holds > holds, "held at the handover minimum");
    assert!(
        worst_normal < -(min - hand) / 2.0,
        "the tools came closer than {min} m: margin {worst_normal} m"
    );
    assert!(
        worst_handover >= -0.005,
        "the commanded arms keep (nearly) {hand} m: margin {worst_handover} m"
    );
    // Wrists straight: the first pair to meet is a forearm and the other arm's first wrist
    // segment, not a handover pair: the flag relaxes nothing, the normal minimum holds.
    let holds = rig.last.unwrap().arm_distance_holds;
    let (worst_normal, _) = swing(&mut rig, -0.3);
    let s = rig.last.unwrap();
    assert!(s.arm_distance_holds > holds, "held at the normal minimum");
    assert!(
        worst_normal >= -0.005,
        "a pair without a wrist or tool keeps (nearly) {min} m: margin {worst_normal} m"
    );
    // An unflagged chunk takes over: the flag ends (going back home apart passes).
    let ticks = s.handover_ticks;
    let t2 = rig.tick / 5;
    let now: Vec<f64> = s.command[..14].to_vec();
    rig.chunk(lerp_chunk(5, t2, 100, &now, &home));
    for _ in 0..20 {
        rig.cycle();
    }
    let after = rig.last.unwrap().handover_ticks;
    assert!(
        after - ticks <= 2,
        "the flag ended with the unflagged chunk"
    );
    for _ in 0..600 {
        rig.cycle();
    }
    assert_eq!(rig.last.unwrap().handover_ticks, after);
    assert!(margin(&normal, &rig.last.unwrap().command[..14]) >= 0.0);
    // The table still holds a flagged chunk (only the arm distance is relaxed).
    let kin = rig.kin[0].clone();
    let s = rig.last.unwrap();
    let home: Vec<f64> = s.command[..14].to_vec();
    let mut down = home.clone();
    let mut up = home.clone();
    down[1] += 1.2;
    up[1] -= 1.2;
    let into_table = if lowest_point(&kin, &down) < lowest_point(&kin, &up) {
        down
    } else {
        up
    };
    assert!(lowest_point(&kin, &into_table) < -0.05);
    let floor = rig.cfg.safety.table_z + rig.cfg.safety.table_clearance;
    let holds = s.workspace_holds;
    let t3 = rig.tick / 5;
    let mut flagged = hold_chunk(6, t3, 100, &into_table);
    flagged.handover = true;
    rig.chunk(flagged);
    let mut lowest = f64::INFINITY;
    for _ in 0..500 {
        rig.cycle();
        let s = rig.last.unwrap();
        assert_ne!(s.state, RtState::EStop, "{:?}", s.estop);
        lowest = lowest.min(lowest_point(&kin, &s.command[..6]));
    }
    let s = rig.last.unwrap();
    assert!(s.handover_ticks > after, "flagged");
    assert!(s.workspace_holds > holds, "held for the table");
    assert!(
        lowest >= floor - 1e-3,
        "{lowest} m above the floor {floor} m"
    );
    assert_eq!(rig.allocations, 0, "the servo cycle called the allocator");
}

#[test]
fn a_drive_fault_quick_stops_both_arms_and_one_clear_fault_clears_it() {
    let mut rig = Rig::new(&HOME, "");
    rig.enable_and_home();
    rig.sim(1, |bus| bus.inject_fault(3, 0x2310));
    let s = rig.until("Fault", 250, |s| s.state == RtState::Fault);
    let _ = s;
    // Both arms: quick stop active (0x07 under mask 0x6F) or already off; none enabled.
    let s = rig.until("both arms stopped", 250, |s| {
        s.enabled[..14].iter().all(|e| !e)
    });
    assert!(s.fault[7 + 2], "the faulted axis reports its fault");
    rig.command(CommandKind::ClearFault);
    let s = rig.until("Disabled after one ClearFault", 500, |s| {
        s.state == RtState::Disabled
    });
    assert!(s.fault.iter().all(|f| !f));
    rig.command(CommandKind::Enable);
    rig.until("Idle", 1000, |s| s.state == RtState::Idle);
    assert_eq!(rig.ctl.lifecycle().counters().refused_total(), 0);
    assert_eq!(rig.allocations, 0, "the servo cycle called the allocator");
}

#[test]
fn a_drive_whose_heartbeat_was_lost_recovers_with_clear_fault_and_enable() {
    let mut rig = Rig::new(&HOME, "");
    rig.enable_and_home();
    rig.sim(0, |bus| {
        bus.drive_mut(2).unwrap().faults_mut().heartbeat_silent = true
    });
    let s = rig.until("EStop", 500, |s| s.state == RtState::EStop);
    assert_eq!(s.estop, EStopSource::FeedbackLost);
    rig.sim(0, |bus| {
        bus.drive_mut(2).unwrap().faults_mut().heartbeat_silent = false
    });
    rig.run(50);
    rig.command(CommandKind::ClearFault);
    let s = rig.until("restarting", 50, |s| s.restarting[0]);
    assert!(!s.restarting[1], "only the lost drive's bus");
    rig.until("Disabled after one ClearFault", 2500, |s| {
        s.state == RtState::Disabled
    });
    rig.command(CommandKind::Enable);
    let s = rig.until("Idle", 1000, |s| s.state == RtState::Idle);
    assert!(s.enabled[..14].iter().all(|e| *e));
    // Chunks are followed again.
    let mut q = s.command[..14].to_vec();
    q[3] += 0.2;
    let t0 = rig.tick / 5;
    rig.chunk(hold_chunk(1, t0, 100, &q));
    rig.until("moved", 500, |s| (s.position[3] - q[3]).abs() < 0.01);
    rig.until("Idle at the chunk's pose", 250, |s| {
        s.state == RtState::Idle
    });
    // The bus's start-up re-run in non-blocking steps on the servo thread allocates nothing
    // either.
    assert_eq!(rig.allocations, 0, "the servo cycle called the allocator");
}

#[test]
fn an_end_effector_chunk_brings_the_tool_to_its_pose() {
    let mut rig = Rig::new(&HOME, "[policy]\naction_space = \"end_effector_pose\"\n");
    rig.enable_and_home();
    let s = rig.last.unwrap();
    let tools: Vec<Isometry3<f64>> = (0..2)
        .map(|a| rig.kin[a].forward(&s.position[a * 7..a * 7 + 6]))
        .collect();
    // The left tool 5 cm forward, 3 cm sideways, 4 cm down, same orientation; gripper half
    // closed; the right arm where it is.
    let mut goal = tools[0];
    goal.translation.vector += Vector3::new(0.05, 0.03, -0.04);
    let mut action = Vec::new();
    action.extend(arm_features(&goal, 0.5));
    action.extend(arm_features(&tools[1], 1.0));
    let len = 50u32;
    let mut seq = 0;
    for k in 0..8u64 {
        let t0 = rig.tick / 5;
        seq += 1;
        let f = |_: u64, j: usize| action[j] as f32;
        let mut c = common::chunk(seq, t0, len, 20, f);
        c.action_space = ActionSpace::EndEffectorPose;
        rig.chunk(c);
        rig.run(if k == 0 { 50 } else { 100 });
    }
    let s = rig.last.unwrap();
    assert_ne!(s.state, RtState::EStop);
    let reached = rig.kin[0].forward(&s.position[..6]);
    let err = (reached.translation.vector - goal.translation.vector).norm();
    let rot = (reached.rotation.inverse() * goal.rotation).angle();
    assert!(err < 2e-3, "tool within 2 mm of the goal: {err} m");
    assert!(rot < 5e-3, "and its orientation: {rot} rad");
    assert!(
        (s.position[6] - 0.5).abs() < 0.02,
        "gripper {}",
        s.position[6]
    );
    let right = rig.kin[1].forward(&s.position[7..13]);
    assert!((right.translation.vector - tools[1].translation.vector).norm() < 2e-3);
    assert_eq!(rig.allocations, 0, "the servo cycle called the allocator");
}

#[test]
fn teleoperation_is_followed_under_the_limits_and_holds_when_it_stops() {
    let mut start = [0.0; MAX_AXES];
    start[..7].copy_from_slice(&HOME);
    start[7..14].copy_from_slice(&HOME);
    let mut end = start;
    // A jump of 0.6 rad on the left shoulder pan in one sample: the limiter spreads it.
    end[0] += 0.6;
    end[7 + 3] -= 0.3;
    // 200 samples at the start pose, then 600 at the end pose (one per servo tick).
    let mut waypoints = vec![start; 200];
    waypoints.extend(std::iter::repeat_n(end, 600));
    let source = ScriptedTeleop::new(waypoints, 14, 1);
    let mut rig = Rig::new_with(&HOME, "", |c| {
        c.with_teleop(
            Box::new(source),
            std::time::Duration::from_millis(100),
            false,
        )
    });
    rig.enable_and_home();
    // The script starts once teleoperation is selected (the source plays one sample per poll).
    rig.command(CommandKind::FollowTeleop);
    rig.until("teleop", 10, |s| s.teleop);
    let s = rig.until("Executing", 200, |s| s.state == RtState::Executing);
    let mut prev = s;
    let vmax = 1.5;
    for _ in 0..1000 {
        rig.cycle();
        let s = rig.last.unwrap();
        if s.servo_tick != prev.servo_tick {
            let dt = (s.servo_tick - prev.servo_tick) as f64 * 0.004;
            for i in 0..14 {
                let v = (s.command[i] - prev.command[i]).abs() / dt;
                assert!(v <= vmax + 1e-6, "axis {i}: {v} rad/s");
            }
            prev = s;
        }
        if s.source == ServoSource::Hold {
            break;
        }
    }
    // Quiet: the arm holds (Idle once it had come to rest at the last sample; Starved when the
    // samples stop mid-motion).
    let s = rig.until("holding once the master arm is quiet", 200, |s| {
        s.source == ServoSource::Hold
    });
    assert!(matches!(s.state, RtState::Idle | RtState::Starved));
    assert!((s.position[0] - end[0]).abs() < 0.01, "{}", s.position[0]);
    assert!(
        (s.position[10] - end[10]).abs() < 0.01,
        "{}",
        s.position[10]
    );
    rig.command(CommandKind::FollowPolicy);
    let s = rig.until("policy", 10, |s| !s.teleop);
    assert!(matches!(s.state, RtState::Starved | RtState::Idle));
    assert_eq!(rig.allocations, 0, "the servo cycle called the allocator");
}

/// Both arms teleoperated from home to a forward reach with the wrists bent down, then their
/// shoulder pans swung toward each other by 0.6 rad (as the handover chunk above), with the
/// operator's `HandoverBegin` sent before `FollowTeleop` (policy mode: ignored) and, when
/// `label`, again once following. Returns the rig and the worst normal and handover margins of
/// the commands during the motion.
fn teleoperated_swing(label: bool) -> (Rig, f64, f64) {
    let mut home = [0.0; MAX_AXES];
    home[..7].copy_from_slice(&HOME);
    home[7..14].copy_from_slice(&HOME);
    let mut reach = home;
    for arm in 0..2 {
        reach[arm * 7..arm * 7 + 6].copy_from_slice(&[0.0, -1.2, 1.5, -1.5, 0.0, 0.0]);
    }
    let mut swung = reach;
    swung[0] -= 0.6;
    swung[7] += 0.6;
    // 400 samples a segment; the last pose held long past the motion (the arms keep following).
    let source = ScriptedTeleop::new(
        vec![home, reach, reach, swung, swung, swung, swung],
        14,
        400,
    );
    let mut rig = Rig::new_with(&HOME, "", |c| {
        c.with_teleop(
            Box::new(source),
            std::time::Duration::from_millis(100),
            false,
        )
    });
    rig.enable_and_home();
    let (normal, handover) = arm_distance_guards(&rig);
    rig.command(CommandKind::HandoverBegin);
    rig.command(CommandKind::FollowTeleop);
    rig.until("teleop", 10, |s| s.teleop);
    if label {
        rig.command(CommandKind::HandoverBegin);
    }
    let (mut worst_normal, mut worst_handover) = (f64::INFINITY, f64::INFINITY);
    for _ in 0..1700 {
        rig.cycle();
        let s = rig.last.unwrap();
        assert_ne!(s.state, RtState::EStop, "{:?}", s.estop);
        worst_normal = worst_normal.min(margin(&normal, &s.command[..14]));
        worst_handover = worst_handover.min(margin(&handover, &s.command[..14]));
    }
    (rig, worst_normal, worst_handover)
}

#[test]
fn a_teleoperated_handover_gets_the_handover_minimum_between_the_operators_begin_and_end() {
    // Unlabelled (the Begin came while following the policy): the normal minimum holds.
    let (rig, worst_normal, _) = teleoperated_swing(false);
    let (min, hand) = (
        rig.cfg.safety.min_arm_distance,
        rig.cfg.safety.handover_min_arm_distance,
    );
    let s = rig.last.unwrap();
    assert_eq!(
        s.handover_ticks, 0,
        "a Begin outside teleoperation labels nothing"
    );
    assert!(s.arm_distance_holds > 0, "held at the normal minimum");
    assert!(
        worst_normal >= -0.005,
        "the arms keep (nearly) {min} m: margin {worst_normal} m"
    );
    assert_eq!(rig.allocations, 0, "the servo cycle called the allocator");

    // Labelled: the tools come closer than the normal minimum, down to the handover one; the
    // flag is on every following tick until the operator's End.
    let (mut rig, worst_normal, worst_handover) = teleoperated_swing(true);
    let s = rig.last.unwrap();
    assert!(s.handover, "flagged at this tick");
    assert!(
        s.handover_ticks > 1000,
        "{} ticks flagged",
        s.handover_ticks
    );
    assert!(s.arm_distance_holds > 0, "held at the handover minimum");
    assert!(
        worst_normal < -(min - hand) / 2.0,
        "the tools came closer than {min} m: margin {worst_normal} m"
    );
    assert!(
        worst_handover >= -0.005,
        "the commanded arms keep (nearly) {hand} m: margin {worst_handover} m"
    );
    rig.command(CommandKind::HandoverEnd);
    let s = rig.until("the flag off", 5, |s| !s.handover);
    rig.run(50);
    assert_eq!(rig.last.unwrap().handover_ticks, s.handover_ticks);
    // Labelled again, then back to the policy: the switch ends the handover.
    rig.command(CommandKind::HandoverBegin);
    rig.until("flagged again", 5, |s| s.handover);
    rig.command(CommandKind::FollowPolicy);
    rig.until("the policy, unflagged", 5, |s| !s.teleop && !s.handover);
    assert_eq!(rig.allocations, 0, "the servo cycle called the allocator");
}
