//! Teleoperation end to end with GELLO master arms: two simulated Dynamixel chains (7 XL330
//! each: 6 joints and the gripper trigger) on pseudo-terminals, read by the GELLO driver's
//! reader threads, feed [`GelloTeleop`], which the controller over the 14 simulated CAN drives
//! (`common::rig`) follows from the first Enable (`start_in_teleop`). The test moves the master
//! servos like an operator and asserts that
//! - the robot's measured joints and grippers track the master arms (within 0.02 rad / 0.02),
//! - a jump of the master arm is spread under the joint speed limit (1.5 rad/s),
//! - the robot holds still when the master arms go silent (servos muted: a cut cable),
//! - the servo cycle never allocates with the GELLO source in it;
//!
//! that [`GelloTeleop::open`] from `[teleop] masters` gives the masters' pose without
//! allocating and no sample once they are silent; and that `[teleop] masters` errors (in the
//! config, in `GelloTeleop::open`, at `vca-rt` start-up) name the calibration file or port.

mod common;
use common::rig::{Rig, sim_config};

use std::f64::consts::{FRAC_PI_2, PI};
use std::path::Path;
use std::time::Duration;

use vca_hw_drivers::dynamixel::control_table::MODEL_XL330_M288;
use vca_hw_drivers::dynamixel::{
    Bus, GelloArm, GelloCalibration, GripperCalibration, PtyChain, SerialPort, SimChain, SimServo,
};
use vca_protocol::msg::{CommandKind, RtState};
use vca_robot::config::RobotConfig;
use vca_rt_core::lifecycle::ServoSource;
use vca_rt_core::teleop_gello::{GelloTeleop, TeleopGelloError};

#[global_allocator]
static GLOBAL: vca_test_support::CountingAlloc = vca_test_support::CountingAlloc;

/// Both arms' home (as in `controller_safety`): 6 joints, rad, then the gripper opening.
const HOME: [f64; 7] = [0.0, -FRAC_PI_2, FRAC_PI_2, -FRAC_PI_2, -FRAC_PI_2, 0.0, 1.0];
/// Trigger ticks at opening 1 and 0.
const OPEN_RAW: i32 = 2300;
const CLOSED_RAW: i32 = 1700;

/// The calibration used: ids 1..=6 joints, 7 the trigger, offset pi (2048 ticks = 0 rad).
fn calibration(port: &Path) -> GelloCalibration {
    GelloCalibration {
        port: port.to_owned(),
        baud: 1_000_000,
        joint_ids: (1..=6).collect(),
        joint_names: Vec::new(),
        signs: vec![1.0; 6],
        offsets_rad: vec![PI; 6],
        gripper: Some(GripperCalibration {
            id: 7,
            open_raw: OPEN_RAW,
            closed_raw: CLOSED_RAW,
        }),
    }
}

/// Sets a master chain to `q` (6 joints, rad; gripper opening), as the operator's hand does.
fn pose_master(chain: &PtyChain, q: &[f64; 7]) {
    let mut c = chain.chain();
    for (i, &qi) in q[..6].iter().enumerate() {
        let ticks = ((qi + PI) * 4096.0 / (2.0 * PI)).round() as i32;
        c.set_present_position(i as u8 + 1, ticks);
    }
    let g = f64::from(CLOSED_RAW) + q[6] * f64::from(OPEN_RAW - CLOSED_RAW);
    c.set_present_position(7, g.round() as i32);
}

fn chain() -> PtyChain {
    PtyChain::spawn(SimChain::new(
        (1..=7)
            .map(|id| SimServo::new(id, MODEL_XL330_M288))
            .collect(),
    ))
    .unwrap()
}

/// Largest |measured - master| over the 14 axes.
fn tracking_error(s: &vca_rt_core::snapshot::ServoSnapshot, master: &[[f64; 7]; 2]) -> f64 {
    (0..14)
        .map(|i| (s.position[i] - master[i / 7][i % 7]).abs())
        .fold(0.0, f64::max)
}

#[test]
fn the_robot_follows_the_gello_masters_under_the_limits_and_holds_when_they_go_silent() {
    let chains = [chain(), chain()];
    let mut master = [HOME, HOME];
    for (c, q) in chains.iter().zip(&master) {
        pose_master(c, q);
    }
    // The readers paced at 4 ms (the servo period) to spare the loaded test machine.
    let arms: Vec<GelloArm> = chains
        .iter()
        .map(|c| {
            let bus = Bus::new(SerialPort::open(c.path(), 1_000_000).unwrap());
            GelloArm::start(bus, calibration(c.path()), Some(Duration::from_millis(4))).unwrap()
        })
        .collect();
    let placeholder: std::net::SocketAddr = "127.0.0.1:9".parse().unwrap();
    let cfg = RobotConfig::parse(
        &sim_config([placeholder; 2], 7447, &HOME, ""),
        Path::new("rig.toml"),
    )
    .unwrap();
    let source = GelloTeleop::new(&cfg, arms).unwrap();
    let mut rig = Rig::new_with(&HOME, "[teleop]\nstart_in_teleop = true\n", |c| {
        c.with_teleop(Box::new(source), Duration::from_millis(100), true)
    });
    rig.enable_and_home();
    // start_in_teleop: following begins after the first Enable's homing, with no command.
    let s = rig.until("teleop mode after homing", 500, |s| {
        s.teleop && s.state != RtState::Homing
    });
    assert!(tracking_error(&s, &master) < 0.02, "{s:?}");
    assert_ne!(s.state, RtState::EStop);

    // The operator moves slowly (0.3 rad/s on the left pan, -0.2 rad/s on the right elbow,
    // closing the left trigger) for 1 s.
    let from = master;
    let mut executing = 0;
    for k in 1..=250 {
        let f = f64::from(k) / 250.0;
        master[0][0] = from[0][0] + 0.3 * f;
        master[1][2] = from[1][2] - 0.2 * f;
        master[0][6] = 1.0 - 0.5 * f;
        pose_master(&chains[0], &master[0]);
        pose_master(&chains[1], &master[1]);
        rig.cycle();
        executing += u32::from(rig.last.unwrap().state == RtState::Executing);
    }
    assert!(
        executing > 100,
        "executing in {executing} of 250 cycles of motion"
    );
    let s = rig.until("tracking the slow motion", 500, |s| {
        tracking_error(s, &master) < 0.02
    });
    assert_ne!(s.state, RtState::EStop, "{s:?}");
    let mut worst = 0.0f64;

    // A jump of 0.8 rad on the left wrist 1: spread under the 1.5 rad/s limit.
    master[0][3] += 0.8;
    pose_master(&chains[0], &master[0]);
    let vmax = 1.5;
    let mut prev = rig.last.unwrap();
    let start = rig.snapshots.len();
    rig.until("reaching the jump's target", 1000, |s| {
        tracking_error(s, &master) < 0.02
    });
    for s in &rig.snapshots[start..] {
        if s.servo_tick != prev.servo_tick {
            let dt = (s.servo_tick - prev.servo_tick) as f64 * 0.004;
            for i in 0..14 {
                let v = (s.command[i] - prev.command[i]).abs() / dt;
                worst = worst.max(v);
                assert!(v <= vmax + 1e-6, "axis {i}: commanded {v} rad/s");
            }
            prev = *s;
        }
        assert_ne!(s.state, RtState::EStop);
    }
    // It took at least 0.8 / 1.5 s (the limit), in servo ticks.
    let ticks = rig.snapshots.last().unwrap().servo_tick - rig.snapshots[start].servo_tick;
    assert!(ticks as f64 * 0.004 >= 0.8 / vmax - 0.01, "{ticks} ticks");
    println!("teleop_jump_peak_speed {worst:.3} rad/s; jump_ticks {ticks}");

    // The masters go silent (cut cables) while the operator keeps moving: the robot holds.
    for c in &chains {
        let mut g = c.chain();
        for id in 1..=7 {
            g.servo_mut(id).unwrap().mute = true;
        }
    }
    master[0][0] += 0.5;
    pose_master(&chains[0], &master[0]);
    let held = rig.until("holding when the masters are silent", 200, |s| {
        s.source == ServoSource::Hold
    });
    assert!(matches!(held.state, RtState::Idle | RtState::Starved));
    rig.run(100);
    let s = rig.last.unwrap();
    for i in 0..14 {
        assert!(
            (s.position[i] - held.position[i]).abs() < 2e-3,
            "axis {i} moved while the masters were silent: {} -> {}",
            held.position[i],
            s.position[i]
        );
    }
    assert!(s.teleop && s.source == ServoSource::Hold, "{s:?}");
    assert!((s.position[0] - (master[0][0] - 0.5)).abs() < 0.02);
    assert_eq!(rig.allocations, 0, "the servo cycle called the allocator");
    rig.command(CommandKind::FollowPolicy);
    rig.until("policy", 10, |s| !s.teleop);
}

#[test]
fn masters_in_the_config_resolve_next_to_it_and_errors_name_the_file_or_port() {
    let dir = tempfile::tempdir().unwrap();
    let placeholder: std::net::SocketAddr = "127.0.0.1:9".parse().unwrap();
    let text = sim_config(
        [placeholder; 2],
        7447,
        &HOME,
        "[teleop]\nmasters = [\"gello/left.toml\", \"gello/right.toml\"]\n",
    );
    let cfg = RobotConfig::parse(&text, &dir.path().join("robot.toml")).unwrap();
    assert_eq!(cfg.teleop.masters[0], dir.path().join("gello/left.toml"));
    // No calibration file: named.
    let e = GelloTeleop::open(&cfg).unwrap_err();
    assert!(
        matches!(e, TeleopGelloError::Calibration { arm: 0, .. }),
        "{e}"
    );
    assert!(e.to_string().contains("gello/left.toml"), "{e}");
    // A calibration naming a port that does not exist: the port named.
    std::fs::create_dir(dir.path().join("gello")).unwrap();
    let port = dir.path().join("no-such-tty");
    calibration(&port)
        .save(&dir.path().join("gello/left.toml"))
        .unwrap();
    let e = GelloTeleop::open(&cfg).unwrap_err();
    assert!(matches!(e, TeleopGelloError::Open { arm: 0, .. }), "{e}");
    assert!(e.to_string().contains("no-such-tty"), "{e}");
    // One file for two arms: rejected by the config check.
    let one = sim_config(
        [placeholder; 2],
        7447,
        &HOME,
        "[teleop]\nmasters = [\"left.toml\"]\n",
    );
    let e = RobotConfig::parse(&one, &dir.path().join("robot.toml")).unwrap_err();
    assert!(e.to_string().contains("teleop.masters"), "{e}");
    // No masters: no source.
    let none = sim_config([placeholder; 2], 7447, &HOME, "");
    let cfg = RobotConfig::parse(&none, &dir.path().join("robot.toml")).unwrap();
    assert!(GelloTeleop::open(&cfg).unwrap().is_none());
}

#[test]
fn vca_rt_stops_at_start_up_naming_a_missing_master_calibration() {
    let dir = tempfile::tempdir().unwrap();
    let placeholder: std::net::SocketAddr = "127.0.0.1:9".parse().unwrap();
    let run = |extra: &str| {
        let cfg = dir.path().join("robot.toml");
        std::fs::write(&cfg, sim_config([placeholder; 2], 7447, &HOME, extra)).unwrap();
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_vca-rt"))
            .arg("--config")
            .arg(&cfg)
            .args(["--rt-priority", "0", "--no-mlock", "--duration-s", "5"])
            .stdin(std::process::Stdio::null())
            .output()
            .unwrap();
        (
            out.status,
            String::from_utf8_lossy(&out.stderr).into_owned(),
        )
    };
    let (status, err) = run("[teleop]\nmasters = [\"gello_l.toml\", \"gello_r.toml\"]\n");
    assert!(!status.success());
    assert!(err.contains("gello_l.toml"), "{err}");
    let (status, err) = run("[teleop]\nstart_in_teleop = true\n");
    assert!(!status.success());
    assert!(err.contains("start_in_teleop"), "{err}");
}

#[test]
fn gello_teleop_opened_from_the_config_gives_the_masters_pose_without_allocating() {
    use vca_hw_drivers::can::Clock;
    use vca_rt_core::teleop::TeleopSource;
    let chains = [chain(), chain()];
    let mut master = [HOME, HOME];
    master[0][1] += 0.25;
    master[1][6] = 0.0;
    for (c, q) in chains.iter().zip(&master) {
        pose_master(c, q);
    }
    let dir = tempfile::tempdir().unwrap();
    for (c, name) in chains.iter().zip(["left.toml", "right.toml"]) {
        calibration(c.path()).save(&dir.path().join(name)).unwrap();
    }
    let placeholder: std::net::SocketAddr = "127.0.0.1:9".parse().unwrap();
    let text = sim_config(
        [placeholder; 2],
        7447,
        &HOME,
        "[teleop]\nmasters = [\"left.toml\", \"right.toml\"]\n",
    );
    let cfg = RobotConfig::parse(&text, &dir.path().join("robot.toml")).unwrap();
    let mut source = GelloTeleop::open(&cfg).unwrap().unwrap();
    // The controller's clock, which the samples are stamped on.
    let clock = vca_hw_drivers::can::MonotonicClock::new();
    let deadline = std::time::Instant::now() + Duration::from_secs(10);
    let sample = loop {
        let before = vca_test_support::allocator_calls();
        let s = source.latest(clock.now_ns());
        assert_eq!(
            vca_test_support::allocator_calls(),
            before,
            "latest() allocated"
        );
        if let Some(s) = s {
            break s;
        }
        assert!(
            std::time::Instant::now() < deadline,
            "no master sample in 10 s"
        );
        std::thread::sleep(Duration::from_millis(1));
    };
    assert_eq!(sample.axes, 14);
    for i in 0..14 {
        let want = master[i / 7][i % 7];
        // One tick is 1.5 mrad; the trigger maps exactly.
        assert!(
            (sample.positions[i] - want).abs() < 2e-3,
            "axis {i}: {} vs {want}",
            sample.positions[i]
        );
    }
    assert!(Duration::from_nanos(clock.now_ns() - sample.stamp_ns) < Duration::from_secs(5));
    // Silent masters: no new sample is returned.
    for c in &chains {
        let mut g = c.chain();
        for id in 1..=7 {
            g.servo_mut(id).unwrap().mute = true;
        }
    }
    std::thread::sleep(Duration::from_millis(300));
    let _ = source.latest(clock.now_ns());
    std::thread::sleep(Duration::from_millis(300));
    assert!(
        source.latest(clock.now_ns()).is_none(),
        "a sample with the masters silent"
    );
}
