//! `vca-rt` as a separate process against 14 simulated CiA 402 drives on two UDP CAN buses (the
//! real protocol, drives in this process), talking zenoh with this test (the operator's console
//! and the ml-worker: heartbeats and health reports): it starts Disabled with the power stages
//! off, enables and homes on the first Enable, publishes Proprio and RtStatus, executes a chunk
//! (the joints arrive where the chunk says), holds when the chunk runs out, holds a new chunk
//! while the operator's heartbeats are missing, latches an operator e-stop, and a ClearFault
//! releases it to Disabled, from where an Enable brings it back to Idle without homing again.

mod common;
use common::sim_arm::any;

use std::net::{SocketAddr, TcpListener};
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use vca_bus::{Bus, BusConfig, Subscriber, topics};
use vca_protocol::msg::*;

struct Killed(Child);
impl Drop for Killed {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// The example robot with the simulated drives' scales and limits, its buses on `hubs`.
fn config(hubs: [SocketAddr; 2], zenoh_port: u16) -> String {
    let urdf = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../config/bimanual_ur5.urdf")
        .canonicalize()
        .unwrap();
    let mut c = format!(
        "[robot]\nname = \"sim_pair\"\nurdf = {urdf:?}\n\
         [zenoh]\nlisten = [\"tcp/127.0.0.1:{zenoh_port}\"]\n\
         [rates]\nservo_hz = 250\npolicy_hz = 50\n\
         [[can_bus]]\nname = \"left\"\ninterface = \"udp:{}\"\n\
         [[can_bus]]\nname = \"right\"\ninterface = \"udp:{}\"\n",
        hubs[0], hubs[1]
    );
    let joints = [
        "shoulder_pan",
        "shoulder_lift",
        "elbow",
        "wrist_1",
        "wrist_2",
        "wrist_3",
    ];
    for arm in ["left", "right"] {
        c += &format!(
            "[[arm]]\nname = \"{arm}\"\nbus = \"{arm}\"\nbase_link = \"{arm}_base_link\"\n\
             tip_link = \"{arm}_tool0\"\nhome = [0.5, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]\n"
        );
        for (i, j) in joints.iter().enumerate() {
            c += &format!(
                "[[arm.joint]]\nname = \"{arm}_{j}\"\nnode_id = {}\ncounts_per_rev = 4096\n\
                 gear_ratio = 100.0\nposition_min = -3.0\nposition_max = 3.0\n\
                 velocity_max = 1.5\nacceleration_max = 15.0\n",
                i + 1
            );
        }
        c += "[arm.gripper]\nnode_id = 7\ncounts_open = 10000\ncounts_closed = 0\n\
              velocity_max = 2.0\ntorque_max_permille = 500\n";
    }
    // Home at zero stretches the arms out at shoulder height, and the test's chunk tilts them
    // 0.3 rad down: the arms stand on a pedestal 0.6 m above the table.
    c + "[safety]\ntable_z = -0.6\nworkspace_min = [-1.2, -1.2, -0.7]\n"
}

async fn command(commands: &vca_bus::Publisher<OperatorCommand>, seq: u64, c: CommandKind) {
    commands
        .put(&OperatorCommand {
            header: Header::new(Time::now(), "test"),
            seq,
            operator_id: "test".into(),
            command: c,
            ..OperatorCommand::default()
        })
        .await
        .unwrap();
}

/// The next RtStatus that satisfies `pred`, within 15 s.
async fn status_until(
    status: &Subscriber<RtStatus>,
    what: &str,
    pred: impl Fn(&RtStatus) -> bool,
) -> RtStatus {
    let deadline = Instant::now() + Duration::from_secs(15);
    loop {
        assert!(Instant::now() < deadline, "no RtStatus with {what}");
        let s = next(status, "RtStatus").await;
        if pred(&s) {
            return s;
        }
    }
}

async fn next<M: vca_protocol::Message>(sub: &Subscriber<M>, what: &str) -> M {
    tokio::time::timeout(Duration::from_secs(20), sub.recv())
        .await
        .unwrap_or_else(|_| panic!("no {what} within 20 s"))
        .unwrap()
        .msg
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn vca_rt_executes_chunks_on_simulated_drives_and_latches_an_estop() {
    let stop = Arc::new(AtomicBool::new(false));
    let (left, lt) = common::sim_arm::arm_on_udp(stop.clone());
    let (right, rt) = common::sim_arm::arm_on_udp(stop.clone());
    let zenoh_port = TcpListener::bind(any())
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let dir = tempfile::tempdir().unwrap();
    let cfg_path = dir.path().join("robot.toml");
    std::fs::write(
        &cfg_path,
        config([left.local_addr(), right.local_addr()], zenoh_port),
    )
    .unwrap();

    let _rt_core = Killed(
        Command::new(env!("CARGO_BIN_EXE_vca-rt"))
            .arg("--config")
            .arg(&cfg_path)
            .args(["--rt-priority", "0", "--no-mlock", "--duration-s", "40"])
            .stdin(Stdio::null())
            .spawn()
            .unwrap(),
    );
    let bus = Bus::open(
        &BusConfig::loopback("sim_pair", &[], &[format!("tcp/127.0.0.1:{zenoh_port}")]).unwrap(),
    )
    .await
    .unwrap();
    let k = bus.keys().clone();
    let proprio = bus.subscriber(topics::proprio(&k)).unwrap();
    let status = bus.subscriber(topics::status(&k)).unwrap();
    let chunks = bus.publisher(topics::chunk(&k)).unwrap();
    let commands = bus.publisher(topics::command(&k)).unwrap();

    // The console's heartbeats (while `operator` is set) and the ml-worker's health reports,
    // every 200 ms.
    let operator = Arc::new(AtomicBool::new(true));
    let beats = {
        let operator = operator.clone();
        let heartbeats = bus.publisher(topics::command(&k)).unwrap();
        let health = bus.publisher(topics::worker_health(&k)).unwrap();
        tokio::spawn(async move {
            let mut seq = 1000;
            loop {
                if operator.load(Ordering::Relaxed) {
                    seq += 1;
                    let beat = OperatorCommand {
                        header: Header::new(Time::now(), "test"),
                        seq,
                        operator_id: "test".into(),
                        command: CommandKind::Heartbeat,
                        ..OperatorCommand::default()
                    };
                    if heartbeats.put(&beat).await.is_err() {
                        break; // the session closed: the test is over
                    }
                }
                let report = WorkerHealth {
                    header: Header::new(Time::now(), "test"),
                    ..WorkerHealth::default()
                };
                if health.put(&report).await.is_err() {
                    break;
                }
                tokio::time::sleep(Duration::from_millis(200)).await;
            }
        })
    };

    // Up: Disabled (power stages off) until an Enable; Proprio with 29 features and 14 joints.
    let p0 = next(&proprio, "Proprio").await;
    assert_eq!(p0.num_arms, 2);
    assert_eq!(p0.state.len(), 29);
    assert_eq!(p0.joint_positions.len(), 14);
    let s0 = status_until(&status, "Disabled", |s| s.state == RtState::Disabled).await;
    assert_eq!(s0.joints.len(), 14);
    let s0 = status_until(&status, "every drive disabled", |s| {
        s.joints.iter().all(|j| !j.enabled)
    })
    .await;
    assert_eq!(s0.state, RtState::Disabled);
    // Enable: the first one homes (to the config's home pose: the shoulders panned by 0.5 rad,
    // the other joints at 0 where the drives start, the grippers open).
    assert!(
        commands
            .wait_for_subscribers(Duration::from_secs(10))
            .await
            .unwrap()
    );
    command(&commands, 1, CommandKind::Enable).await;
    status_until(&status, "Homing", |s| s.state == RtState::Homing).await;
    let s1 = status_until(&status, "Idle after homing", |s| s.state == RtState::Idle).await;
    assert!(s1.joints.iter().all(|j| j.enabled), "{:?}", s1.joints);
    assert!(s1.operator_present && s1.worker_alive);
    let p0 = newest(&proprio).await;
    for (i, q) in p0.joint_positions.iter().enumerate() {
        let home = match i % 7 {
            0 => 0.5,
            6 => 1.0,
            _ => 0.0,
        };
        assert!((q - home).abs() < 0.02, "axis {i} at {q}, not home {home}");
    }

    // A chunk: 50 actions (1 s) moving every joint by +0.3 rad, gripper to half open.
    assert!(
        chunks
            .wait_for_subscribers(Duration::from_secs(10))
            .await
            .unwrap()
    );
    let t_obs = newest(&proprio).await.t_obs;
    let (len, dim) = (50u32, 14u32);
    let start = p0.joint_positions.clone();
    let goal: Vec<f64> = (0..14)
        .map(|i| if i % 7 == 6 { 0.5 } else { start[i] + 0.3 })
        .collect();
    let mut actions = Vec::new();
    for a in 0..len {
        let f = (f64::from(a) + 1.0) / f64::from(len);
        for i in 0..14 {
            actions.push((start[i] + (goal[i] - start[i]) * f) as f32);
        }
    }
    chunks
        .put(&ActionChunk {
            header: Header::new(Time::now(), "robot"),
            seq: 1,
            t_obs,
            policy_rate_hz: 50.0,
            length: len,
            dim,
            action_space: ActionSpace::JointPositions,
            actions,
            model_id: "test-ramp".into(),
            inference_time_us: 0,
            handover: false,
        })
        .await
        .unwrap();

    // Executing while it moves, then the joints rest at the chunk's last action.
    let deadline = Instant::now() + Duration::from_secs(15);
    let mut saw_executing = false;
    loop {
        assert!(Instant::now() < deadline, "the joints never arrived");
        if let Ok(Some(s)) = status.try_recv() {
            saw_executing |= s.msg.state == RtState::Executing;
        }
        let p = next(&proprio, "Proprio").await;
        let err = p
            .joint_positions
            .iter()
            .zip(&goal)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        if err < 0.01 {
            break;
        }
    }
    assert!(saw_executing, "RtStatus never said Executing");
    // Held at the chunk's last action after the chunk ran out: at the goal, and still.
    async fn newest<M: vca_protocol::Message>(sub: &Subscriber<M>) -> M {
        loop {
            let p = next(sub, "the newest message").await;
            if sub.try_recv().unwrap().is_none() {
                return p;
            }
        }
    }
    tokio::time::sleep(Duration::from_millis(500)).await;
    let later = newest(&proprio).await;
    tokio::time::sleep(Duration::from_millis(300)).await;
    let still = newest(&proprio).await;
    for ((a, b), g) in later
        .joint_positions
        .iter()
        .zip(&still.joint_positions)
        .zip(&goal)
    {
        assert!((a - g).abs() < 0.005, "held at {a}, not at the goal {g}");
        assert!((a - b).abs() < 0.001, "moved from {a} to {b} while holding");
    }
    let s = loop {
        let s = newest(&status).await;
        if s.servo_tick > 0 && s.chunks_accepted >= 1 {
            break s;
        }
    };
    assert_eq!(s.rejected.total(), 0, "{:?}", s.rejected);
    assert!(
        matches!(s.state, RtState::Idle | RtState::Starved),
        "{:?}",
        s.state
    );

    // The console goes silent: a new chunk (every joint back by 0.3 rad) is held, not followed.
    operator.store(false, Ordering::Relaxed);
    status_until(&status, "the operator absent", |s| !s.operator_present).await;
    let t_obs = newest(&proprio).await.t_obs;
    let mut back = Vec::new();
    for a in 0..len {
        let f = (f64::from(a) + 1.0) / f64::from(len);
        back.extend(goal.iter().map(|g| (g - 0.3 * f) as f32));
    }
    chunks
        .put(&ActionChunk {
            header: Header::new(Time::now(), "robot"),
            seq: 2,
            t_obs,
            policy_rate_hz: 50.0,
            length: len,
            dim,
            action_space: ActionSpace::JointPositions,
            actions: back,
            model_id: "test-ramp".into(),
            inference_time_us: 0,
            handover: false,
        })
        .await
        .unwrap();
    let held_from = Instant::now();
    while held_from.elapsed() < Duration::from_millis(800) {
        let p = next(&proprio, "Proprio").await;
        for (q, g) in p.joint_positions.iter().zip(&goal) {
            assert!(
                (q - g).abs() < 0.005,
                "moved to {q} from {g} without the operator"
            );
        }
    }
    let s = status_until(&status, "chunk 2 accepted", |s| s.chunks_accepted >= 2).await;
    // Held: Starved (the first chunk ran out) or Idle, never Executing.
    assert!(
        matches!(s.state, RtState::Idle | RtState::Starved),
        "{:?}",
        s.state
    );
    assert!(!s.operator_present);
    operator.store(true, Ordering::Relaxed);

    // E-stop latches.
    command(&commands, 2, CommandKind::EStop).await;
    let s = status_until(&status, "EStop", |s| s.state == RtState::EStop).await;
    assert_eq!(s.estop_source, EStopSource::Operator);
    // ClearFault releases it to Disabled (power stages off), Enable back to Idle (homed once).
    command(&commands, 3, CommandKind::ClearFault).await;
    let s = status_until(&status, "Disabled after the clear", |s| {
        s.state != RtState::EStop
    })
    .await;
    assert_eq!(s.state, RtState::Disabled);
    assert_eq!(s.estop_source, EStopSource::None);
    command(&commands, 4, CommandKind::Enable).await;
    let s = status_until(&status, "Idle again", |s| {
        !matches!(s.state, RtState::Disabled | RtState::Enabling)
    })
    .await;
    assert_eq!(s.state, RtState::Idle);
    beats.abort();

    bus.close().await.unwrap();
    stop.store(true, Ordering::Relaxed);
    lt.join().unwrap();
    rt.join().unwrap();
}
