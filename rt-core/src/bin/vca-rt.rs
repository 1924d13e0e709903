//! `vca-rt`: the real-time controller. Reads the robot config, starts every drive on every CAN
//! bus (CiA 402, cyclic synchronous position), then runs the servo loop on a real-time thread
//! under rt-core's lifecycle: it starts `Disabled` (power stages off) and needs an operator
//! `Enable` (the first one homes the arms to the config's home pose), then executes the action
//! chunks that arrive on zenoh through inference gaps while the operator's console sends
//! heartbeats (without them it holds), and publishes Proprio, the commanded Action, JointState
//! and RtStatus.

use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use clap::Parser;
use vca_bus::{Bus, BusConfig, topics};
use vca_hw_drivers::can::{CanTransport, Clock, MonotonicClock, UdpEndpoint};
use vca_hw_drivers::canopen::BusMaster;
use vca_protocol::msg::*;
use vca_robot::config::RobotConfig;
use vca_robot::kinematics::ArmKinematics;
use vca_robot::proprio;
use vca_rt_core::assemble;
use vca_rt_core::capacity::MAX_AXES;
use vca_rt_core::controller::Controller;
use vca_rt_core::handoff;

use vca_rt_core::rt::RtRequest;
use vca_rt_core::servo_loop;
use vca_rt_core::snapshot::ServoSnapshot;
use vca_rt_core::teleop_gello::GelloTeleop;

#[derive(Debug, Parser)]
#[command(
    version,
    about = "The VCA-rs real-time controller: drives on CAN, chunks from zenoh",
    long_about = "The VCA-rs real-time controller.\n\n\
        Starts every drive of the robot config (CiA 402, cyclic synchronous position), then runs \
        the servo loop at rates.servo_hz on a real-time thread (SCHED_FIFO and mlockall where \
        permitted, a warning where not). It starts Disabled (power stages off): an operator \
        Enable powers the drives (the first one homes to the config's home pose), then it \
        follows the action chunks published on vca/<robot>/chunk and holds position when they \
        run out, when the operator's heartbeats stop, or after the ml-worker's health reports \
        stop and its chunks finished. Publishes Proprio and the commanded Action at the policy \
        rate, JointState, and RtStatus at 5 Hz; takes OperatorCommand (enable, disable, home, \
        e-stop, clear fault, heartbeat, follow policy / teleop). Every command is kept inside the \
        joint limits, the [safety] workspace and table and the minimum distance between the \
        arms; end-effector chunks go through a bounded IK. ClearFault resets faulted drives, or \
        re-runs the start-up of a bus whose drive was lost.\n\n\
        A CAN bus is named in the config by its interface: `can0` (SocketCAN) or \
        `udp:HOST:PORT` (the simulated drives' UDP bus, see vca-sim-drives)."
)]
struct Args {
    /// Robot config (TOML).
    #[arg(long, value_name = "FILE")]
    config: PathBuf,
    /// SCHED_FIFO priority of the servo thread (0: ordinary scheduling).
    #[arg(long, default_value_t = 50)]
    rt_priority: i32,
    /// Pin the servo thread to this CPU.
    #[arg(long)]
    cpu: Option<usize>,
    /// Do not lock memory (mlockall).
    #[arg(long)]
    no_mlock: bool,
    /// Stop after this many seconds (default: until Ctrl-C or SIGTERM).
    #[arg(long)]
    duration_s: Option<f64>,
    /// Seconds to wait for every drive to reach operation enabled.
    #[arg(long, default_value_t = 20.0)]
    startup_timeout_s: f64,
}

fn open_transport(interface: &str) -> Result<Box<dyn CanTransport + Send>> {
    if let Some(addr) = interface.strip_prefix("udp:") {
        let remote = addr
            .parse()
            .with_context(|| format!("interface {interface:?}: {addr:?} is not HOST:PORT"))?;
        let ep = UdpEndpoint::connect("127.0.0.1:0".parse()?, remote)
            .with_context(|| format!("joining the UDP CAN bus at {addr}"))?;
        return Ok(Box::new(ep));
    }
    #[cfg(all(feature = "socketcan", target_os = "linux"))]
    {
        let s = vca_hw_drivers::can::SocketCan::open(interface)
            .with_context(|| format!("opening SocketCAN interface {interface}"))?;
        Ok(Box::new(s))
    }
    #[cfg(not(all(feature = "socketcan", target_os = "linux")))]
    bail!("interface {interface:?}: this build has no SocketCAN; use udp:HOST:PORT")
}

/// The masters, one per bus, in arm order, with the index range of their axes.
fn start_buses(
    cfg: &RobotConfig,
    timeout: Duration,
) -> Result<Vec<BusMaster<Box<dyn CanTransport + Send>>>> {
    let clock: Arc<dyn Clock> = Arc::new(MonotonicClock::new());
    let mut masters = Vec::new();
    for bus in &cfg.buses {
        let arms: Vec<_> = cfg.arms.iter().filter(|a| a.bus == bus.name).collect();
        if arms.is_empty() {
            continue;
        }
        let axes = assemble::bus_axes(cfg, &bus.name)?;
        let transport = open_transport(&bus.interface)?;
        let master_cfg = assemble::master_config(cfg);
        let mut master = BusMaster::new(transport, clock.clone(), master_cfg, &axes)
            .with_context(|| format!("bus {}", bus.name))?;
        tracing::info!(bus = %bus.name, interface = %bus.interface, drives = axes.len(), "starting drives");
        master.run_startup(timeout).with_context(|| {
            format!("bus {}: bringing the drives to operation enabled", bus.name)
        })?;
        masters.push(master);
    }
    Ok(masters)
}

/// Builds the messages of one snapshot.
struct Publishing {
    kinematics: Vec<ArmKinematics>,
    names: Vec<String>,
}

impl Publishing {
    fn proprio(&self, s: &ServoSnapshot) -> Proprio {
        let state = proprio::features(&self.kinematics, &s.position[..s.axes]);
        Proprio {
            header: Header::new(Time::now(), "robot"),
            t_obs: s.policy_tick,
            num_arms: self.kinematics.len() as u8,
            state,
            joint_positions: s.position[..s.axes].to_vec(),
            joint_velocities: s.velocity[..s.axes].to_vec(),
        }
    }
}

async fn shutdown(duration: Option<f64>) {
    let timer = async {
        match duration {
            Some(s) => tokio::time::sleep(Duration::from_secs_f64(s)).await,
            None => std::future::pending().await,
        }
    };
    let mut term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())
        .expect("installing a SIGTERM handler");
    tokio::select! {
        _ = tokio::signal::ctrl_c() => {}
        _ = term.recv() => {}
        _ = timer => {}
    }
}

#[tokio::main(flavor = "multi_thread", worker_threads = 2)]
async fn main() -> Result<()> {
    vca_bus::logging::init();
    let args = Args::parse();
    let cfg = RobotConfig::load(&args.config)?;
    let bus_cfg = BusConfig::load(&args.config)?;
    let kinematics = cfg
        .arms
        .iter()
        .map(|a| ArmKinematics::from_config(&cfg, a))
        .collect::<Result<Vec<_>, _>>()?;
    if cfg.arms.iter().map(|a| a.joint.len() + 1).sum::<usize>() > MAX_AXES {
        bail!("more than {MAX_AXES} axes");
    }

    // The master arms first: a missing calibration file or port fails before the drives start.
    let teleop = tokio::task::block_in_place(|| GelloTeleop::open(&cfg))
        .context("opening the teleop master arms ([teleop] masters)")?;
    if teleop.is_none() && cfg.teleop.start_in_teleop {
        bail!(
            "{}: teleop.start_in_teleop is set but [teleop] names no master arms (masters = [...])",
            args.config.display()
        );
    }
    let timeout = Duration::from_secs_f64(args.startup_timeout_s);
    let masters = tokio::task::block_in_place(|| start_buses(&cfg, timeout))?;
    let positions: Vec<f64> = masters
        .iter()
        .flat_map(|m| m.axes().iter().map(|a| a.feedback().position))
        .collect();
    tracing::info!(
        axes = positions.len(),
        "all drives started; disabled until an operator Enable"
    );

    // The masters' clock (every `MonotonicClock` shares one origin).
    let (handoff, ends) = handoff::handoff(Arc::new(MonotonicClock::new()));
    let period_ns = 1_000_000_000 / u64::from(cfg.rates.servo_hz);
    let supervision = assemble::supervision(&cfg, &kinematics)?;
    let task_space = assemble::task_space(&cfg, &kinematics)?;
    // The executor starts at the measured pose, in its action space.
    let initial = assemble::initial_command(task_space.as_ref(), &positions);
    tracing::info!(
        aggregator = %cfg.policy.aggregator,
        aggregation = ?assemble::aggregator(&cfg),
        "chunk aggregation"
    );
    let mut controller = Controller::new(
        masters,
        assemble::executor(&cfg, &initial),
        assemble::limiter(&cfg)?,
        supervision,
        cfg.substeps(),
        period_ns,
        handoff,
    );
    if let Some(ts) = task_space {
        controller = controller.with_task_space(ts);
    }
    // The master arms (GELLO), when `[teleop] masters` names their calibrations.
    if let Some(source) = teleop {
        tracing::info!(
            arms = source.arms().len(),
            start_in_teleop = cfg.teleop.start_in_teleop,
            "master arms open; teleoperation on an operator FollowTeleop{}",
            if cfg.teleop.start_in_teleop {
                " or after the first Enable"
            } else {
                ""
            }
        );
        controller = controller.with_teleop(
            Box::new(source),
            Duration::from_millis(u64::from(cfg.teleop.max_sample_age_ms)),
            cfg.teleop.start_in_teleop,
        );
    }
    let request = RtRequest {
        lock_memory: !args.no_mlock,
        fifo_priority: (args.rt_priority > 0).then_some(args.rt_priority),
        cpu: args.cpu,
    };
    let servo = servo_loop::spawn(
        "vca-servo",
        request,
        Duration::from_nanos(period_ns),
        controller,
    )?;

    let bus = Bus::open(&bus_cfg).await?;
    let keys = bus.keys().clone();
    let chunks = bus.subscriber(topics::chunk(&keys))?;
    let commands = bus.subscriber(topics::command(&keys))?;
    let health = bus.subscriber(topics::worker_health(&keys))?;
    let proprio_pub = bus.publisher(topics::proprio(&keys))?;
    let action_pub = bus.publisher(topics::action(&keys))?;
    let joints_pub = bus.publisher(topics::joints(&keys))?;
    let status_pub = bus.publisher(topics::status(&keys))?;

    let chunk_tx = ends.chunks.clone();
    // Chunks refused before the inbox (undecodable, another version or type, invalid fields)
    // are counted by the subscriber and reported with the inbox's refusals.
    let chunks_refused_on_arrival = chunks.rejected_shared();
    tokio::spawn(async move {
        loop {
            match chunks.recv().await {
                Ok(r) => {
                    if chunk_tx.try_send(Box::new(r.msg)).is_err() {
                        tracing::warn!("servo thread's chunk queue full: chunk dropped");
                    }
                }
                Err(vca_bus::BusError::Closed) => break,
                Err(e) => tracing::warn!(%e, "chunk rejected"),
            }
        }
    });
    // The ml-worker's health reports reach the servo thread's watchdog through a lock-free
    // "alive" stamp; the operator's commands (heartbeats included) through the command queue.
    let worker = ends.worker.clone();
    tokio::spawn(async move {
        loop {
            match health.recv().await {
                Ok(_) => worker.mark(),
                Err(vca_bus::BusError::Closed) => break,
                Err(e) => tracing::warn!(%e, "worker health rejected"),
            }
        }
    });
    let command_tx = ends.commands.clone();
    tokio::spawn(async move {
        loop {
            match commands.recv().await {
                Ok(r) => {
                    if r.msg.command != CommandKind::Heartbeat {
                        tracing::info!(command = ?r.msg.command, "operator command");
                    }
                    let _ = command_tx.try_send(r.msg.command);
                }
                Err(vca_bus::BusError::Closed) => break,
                Err(e) => tracing::warn!(%e, "command rejected"),
            }
        }
    });

    let publishing = Publishing {
        kinematics,
        names: cfg
            .arms
            .iter()
            .flat_map(|a| {
                a.joint
                    .iter()
                    .map(|j| j.name.clone())
                    .chain([format!("{}_gripper", a.name)])
            })
            .collect(),
    };
    let stop = shutdown(args.duration_s);
    tokio::pin!(stop);
    let mut last_status = Instant::now() - Duration::from_secs(1);
    let mut latest: Option<ServoSnapshot> = None;
    let mut loop_window = servo.stats().snapshot();
    let mut ticker = tokio::time::interval(Duration::from_millis(2));
    loop {
        tokio::select! {
            _ = &mut stop => break,
            _ = ticker.tick() => {}
        }
        while ends.chunks_back.try_recv().is_ok() {}
        while let Ok(s) = ends.snapshots.try_recv() {
            proprio_pub.put(&publishing.proprio(&s)).await?;
            action_pub
                .put(&Action {
                    header: Header::new(Time::now(), "robot"),
                    t_obs: s.policy_tick,
                    action_space: ActionSpace::JointPositions,
                    source: if s.teleop {
                        ActionSource::Teleop
                    } else {
                        ActionSource::Policy
                    },
                    values: s.command[..s.axes].iter().map(|&v| v as f32).collect(),
                    handover: s.handover,
                })
                .await?;
            joints_pub
                .put(&JointState {
                    header: Header::new(Time::now(), "robot"),
                    name: publishing.names.clone(),
                    position: s.position[..s.axes].to_vec(),
                    velocity: s.velocity[..s.axes].to_vec(),
                    effort: vec![],
                })
                .await?;
            latest = Some(s);
        }
        if let Some(s) = latest.filter(|_| last_status.elapsed() >= Duration::from_millis(200)) {
            last_status = Instant::now();
            let now = servo.stats().snapshot();
            let window = now.since(&loop_window);
            loop_window = now;
            let sum = window.summary();
            let mut joints = Vec::with_capacity(s.axes);
            let mut axis = 0;
            for (b, arm_bus) in cfg.arms.iter().map(|a| a.bus.as_str()).enumerate() {
                let bus_index = cfg
                    .buses
                    .iter()
                    .position(|x| x.name == arm_bus)
                    .unwrap_or(b);
                let arm = &cfg.arms[b];
                let ids = arm
                    .joint
                    .iter()
                    .map(|j| j.node_id)
                    .chain([arm.gripper.node_id]);
                for node_id in ids {
                    joints.push(JointHealth {
                        name: publishing.names[axis].clone(),
                        bus: bus_index as u8,
                        node_id,
                        enabled: s.enabled[axis],
                        fault: s.fault[axis],
                        statusword: s.statusword[axis],
                        fault_code: 0,
                        position: s.position[axis] as f32,
                        following_error: (s.command[axis] - s.position[axis]) as f32,
                        torque_permille: f32::from(s.torque_permille[axis]),
                        feedback_age_ms: (s.feedback_age_ns[axis] as f64 / 1e6) as f32,
                    });
                    axis += 1;
                }
            }
            let buses = cfg
                .buses
                .iter()
                .enumerate()
                .take(s.buses)
                .map(|(b, bus)| {
                    let [cycles, _expected, received, _lost] = s.bus_feedback[b];
                    let est = cfg.bus_load(&bus.name).expect("bus of the config");
                    let bits_per_frame =
                        f64::from(est.bits_per_cycle) / f64::from(est.frames_per_cycle);
                    // Frames this master saw since start: per cycle SYNC + one RPDO per axis
                    // sent, and the TPDOs received; over the time those cycles took.
                    let axes_on_bus = (est.frames_per_cycle - 1) / 3;
                    let frames = cycles * (1 + u64::from(axes_on_bus)) + received;
                    let seconds = cycles as f64 / f64::from(cfg.rates.servo_hz);
                    let measured = if seconds > 0.0 {
                        frames as f64 * bits_per_frame / seconds / f64::from(bus.bitrate) * 100.0
                    } else {
                        0.0
                    };
                    BusLoad {
                        name: bus.name.clone(),
                        configured_load_percent: est.load_percent as f32,
                        measured_load_percent: measured as f32,
                        tx_frames: cycles * (1 + u64::from(axes_on_bus)),
                        rx_frames: received,
                        // The master counts lost feedback, not CAN error frames.
                        error_frames: 0,
                        bus_off: s.bus_off[b],
                    }
                })
                .collect();
            status_pub
                .put(&RtStatus {
                    header: Header::new(Time::now(), "robot"),
                    state: s.state,
                    servo_tick: s.servo_tick,
                    policy_tick: s.policy_tick,
                    chunk_latency_ticks: s.chunk_latency_ticks.map_or(-1, |t| t as i64),
                    chunk_age_ms: s.chunk_age_ticks.map_or(-1.0, |t| {
                        (t as f64 * 1000.0 / f64::from(cfg.rates.policy_hz)) as f32
                    }),
                    chunks_accepted: s.chunks_accepted,
                    starvation_events: s.starvation_events,
                    rejected: {
                        let mut r = s.rejected;
                        chunks_refused_on_arrival.add_to(&mut r);
                        r
                    },
                    limit_interventions: s.limit_interventions,
                    joints,
                    loop_stats: LoopStats {
                        period_target_us: (period_ns / 1000) as f32,
                        period_p50_us: sum.p50_us as f32,
                        period_p99_us: sum.p99_us as f32,
                        period_max_us: sum.max_us as f32,
                        overruns: window.overruns,
                        window: sum.samples as u32,
                    },
                    buses,
                    estop_source: s.estop,
                    estop_reason: if s.state == RtState::EStop {
                        format!("{:?}", s.estop)
                    } else {
                        String::new()
                    },
                    operator_present: s.operator_present,
                    worker_alive: s.worker_alive,
                    workspace_holds: s.workspace_holds,
                    arm_distance_holds: s.arm_distance_holds,
                    teleop: s.teleop,
                })
                .await?;
        }
    }
    tracing::info!("stopping the servo loop");
    let (_, controller) = servo.stop().context("the servo thread panicked")?;
    tracing::info!(
        state = ?controller.state(),
        refused = controller.lifecycle().counters().refused_total(),
        "stopped; the drives hold their last target"
    );
    bus.close().await?;
    Ok(())
}
