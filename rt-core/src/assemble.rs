//! The controller's parts built from the robot config (what `vca-rt` runs, and what the tests
//! and benchmarks build the same way): the joint limiter, the supervision (lifecycle,
//! watchdogs, contact detection, Cartesian checks, gripper force limits), the chunk executor
//! and, for end-effector chunks, the IK; with the `servo` feature, the CANopen master's axes and
//! settings. Start-up only (allocates).

#[cfg(feature = "servo")]
use vca_hw_drivers::canopen::{AxisKind, GripperScale, JointScale, MasterConfig, NodeId};
use vca_protocol::msg::ActionSpace;

use crate::capacity::{DIM_CAPACITY, MAX_AXES};
use crate::cartesian::{ArmAxes, CartesianError, CartesianGuard};
use crate::chunk::Executor;
use crate::chunk::{
    ChunkAggregator, ExecutorConfig, InboxConfig, LatestOnly, RtcBlend, TemporalEnsembler,
};
use crate::lifecycle::{Lifecycle, LifecycleConfig, LifecycleError};
use crate::safety::arm_distance::ArmDistanceConfig;
use crate::safety::contact::{ContactConfig, ContactDetector, ContactError};
use crate::safety::watchdog::{SafetyWatchdogs, WatchdogError};
use crate::safety::workspace::WorkspaceConfig;
use crate::safety::{JointLimits, Limiter, LimitsError};
use crate::supervision::Supervision;
use crate::task_space::TaskSpace;
use vca_robot::action_bounds::ActionBounds;
use vca_robot::config::{AggregatorKind, RobotConfig};
use vca_robot::kinematics::ArmKinematics;

/// Why the controller's parts cannot be built from a (checked) config.
#[derive(Debug, thiserror::Error)]
pub enum AssembleError {
    /// Joint limits.
    #[error("joint limits: {0}")]
    Limits(#[from] LimitsError),
    /// Lifecycle settings.
    #[error("lifecycle: {0}")]
    Lifecycle(#[from] LifecycleError),
    /// Watchdog timeouts.
    #[error("watchdogs: {0}")]
    Watchdog(#[from] WatchdogError),
    /// Contact detection settings.
    #[error("safety.contact_threshold_permille: {0}")]
    Contact(#[from] ContactError),
    /// Workspace or arm-distance settings.
    #[error("safety: {0}")]
    Cartesian(#[from] CartesianError),
    /// A drive's scale or node id.
    #[error("drive: {0}")]
    Drive(String),
    /// The home pose breaks a Cartesian limit.
    #[error("config: {0}")]
    Home(String),
}

/// The joint limiter of the config's joints and grippers (grippers: 20 strokes/s^2 per
/// stroke/s of speed).
pub fn limiter(cfg: &RobotConfig) -> Result<Limiter<MAX_AXES>, AssembleError> {
    let mut l = [JointLimits::new(-1.0, 1.0, 1.0, 1.0); MAX_AXES];
    let mut i = 0;
    for arm in &cfg.arms {
        for j in &arm.joint {
            l[i] = JointLimits::new(
                j.position_min,
                j.position_max,
                j.velocity_max,
                j.acceleration_max,
            );
            i += 1;
        }
        let g = &arm.gripper;
        l[i] = JointLimits::gripper(g.velocity_max, g.velocity_max * 20.0);
        i += 1;
    }
    Ok(Limiter::new(l)?)
}

/// Each arm's kinematics and where its axes are (arm by arm: joints, then the gripper).
pub fn arm_layout(
    cfg: &RobotConfig,
    kinematics: &[ArmKinematics],
) -> Vec<(ArmKinematics, ArmAxes)> {
    let mut first = 0;
    cfg.arms
        .iter()
        .zip(kinematics)
        .map(|(a, k)| {
            let axes = ArmAxes {
                first,
                joints: a.joint.len(),
            };
            first += a.joint.len() + 1;
            (k.clone(), axes)
        })
        .collect()
}

/// The lifecycle, watchdogs, contact detector, Cartesian checks and gripper force limits of
/// the config; refuses a home pose outside the workspace or with the arms too close.
pub fn supervision(
    cfg: &RobotConfig,
    kinematics: &[ArmKinematics],
) -> Result<Supervision, AssembleError> {
    let hz = cfg.rates.servo_hz;
    let mut home = [0.0; MAX_AXES];
    for (h, q) in home
        .iter_mut()
        .zip(cfg.arms.iter().flat_map(|a| a.home.iter()))
    {
        *h = *q;
    }
    let safety = &cfg.safety;
    let cartesian = CartesianGuard::new(
        &arm_layout(cfg, kinematics),
        Some(WorkspaceConfig::from_settings(safety)),
        Some(ArmDistanceConfig::from_settings(safety)),
    )?;
    let (violation, margin) = cartesian.check(&home);
    if violation > 0.0 {
        return Err(AssembleError::Home(format!(
            "arm[].home is {violation:.3} m outside the workspace (safety.workspace_min, \
             safety.workspace_max, safety.table_z, safety.table_clearance)"
        )));
    }
    if margin < 0.0 {
        return Err(AssembleError::Home(format!(
            "at arm[].home the arms are {:.3} m closer than safety.min_arm_distance",
            -margin
        )));
    }
    let mut gripper_force_permille = [0.0; MAX_AXES];
    let mut axis = 0;
    for arm in &cfg.arms {
        axis += arm.joint.len();
        gripper_force_permille[axis] = f64::from(arm.gripper.torque_max_permille);
        axis += 1;
    }
    Ok(Supervision {
        lifecycle: Lifecycle::new(LifecycleConfig::for_servo_rate(hz))?,
        watchdogs: SafetyWatchdogs::new(&cfg.watchdogs, hz)?,
        contact: ContactDetector::new(ContactConfig::uniform(
            safety.contact_threshold_permille,
            hz,
        ))?,
        home,
        home_tolerance: 0.01,
        rest_speed: 0.02,
        cartesian,
        gripper_force_permille,
    })
}

/// The executor; `initial` is the current command in the action space.
pub fn executor(cfg: &RobotConfig, initial: &[f64]) -> Executor {
    let dim = cfg.action_dim();
    let mut inbox = InboxConfig::<DIM_CAPACITY>::new(
        dim,
        cfg.policy.action_space,
        f64::from(cfg.rates.policy_hz),
    );
    inbox.max_age_ticks =
        u64::from(cfg.watchdogs.chunk_max_age_ms) * u64::from(cfg.rates.policy_hz) / 1000;
    // The robot's one rule for action ranges (vca-ml and the lock-step eval keep to the same).
    let bounds = ActionBounds::from_config(cfg);
    let limits = bounds.lower.iter().zip(&bounds.upper);
    for ((l, u), (&lo, &hi)) in inbox.lower.iter_mut().zip(&mut inbox.upper).zip(limits) {
        *l = lo as f32;
        *u = hi as f32;
    }
    let exec = ExecutorConfig::new(inbox, cfg.substeps());
    Executor::new(exec, aggregator(cfg), initial)
}

/// The aggregator `[policy] aggregator` selects, with its parameters (the rtc-blend's times in
/// policy ticks, rounded to the nearest).
pub fn aggregator(cfg: &RobotConfig) -> ChunkAggregator {
    let p = &cfg.policy;
    let ticks = |ms: u32| (u64::from(ms) * u64::from(cfg.rates.policy_hz) + 500) / 1000;
    match p.aggregator {
        AggregatorKind::TemporalEnsembling => {
            TemporalEnsembler::new(p.ensembling_coefficient).into()
        }
        AggregatorKind::Latest => LatestOnly.into(),
        AggregatorKind::RtcBlend => RtcBlend {
            delay_ticks: ticks(p.rtc_delay_ms),
            horizon_ticks: ticks(p.rtc_horizon_ms),
        }
        .into(),
    }
}

/// The IK of end-effector chunks when the config's action space is `end_effector_pose`.
pub fn task_space(
    cfg: &RobotConfig,
    kinematics: &[ArmKinematics],
) -> Result<Option<TaskSpace>, AssembleError> {
    Ok(match cfg.policy.action_space {
        ActionSpace::EndEffectorPose => Some(TaskSpace::new(
            &arm_layout(cfg, kinematics),
            TaskSpace::servo_ik(),
        )?),
        _ => None,
    })
}

/// The executor's initial command in the config's action space for joint positions `q`.
pub fn initial_command(task_space: Option<&TaskSpace>, q: &[f64]) -> Vec<f64> {
    match task_space {
        Some(ts) => {
            let mut p = [0.0; MAX_AXES];
            let n = q.len().min(MAX_AXES);
            p[..n].copy_from_slice(&q[..n]);
            let mut a = [0.0; DIM_CAPACITY];
            let n = ts.to_actions(&p, &mut a);
            a[..n].to_vec()
        }
        None => q.to_vec(),
    }
}

/// The axes of bus `bus` (node id and scale), arm by arm: joints, then the gripper.
#[cfg(feature = "servo")]
pub fn bus_axes(cfg: &RobotConfig, bus: &str) -> Result<Vec<(NodeId, AxisKind)>, AssembleError> {
    let drive =
        |what: &str, e: &dyn std::fmt::Display| AssembleError::Drive(format!("{what}: {e}"));
    let mut axes = Vec::new();
    for arm in cfg.arms.iter().filter(|a| a.bus == bus) {
        for j in &arm.joint {
            let scale = JointScale::new(j.counts_per_rev, j.gear_ratio, j.sign < 0, j.offset)
                .map_err(|e| drive(&j.name, &e))?;
            let node = NodeId::new(j.node_id).map_err(|e| drive(&j.name, &e))?;
            axes.push((node, AxisKind::Joint(scale)));
        }
        let g = &arm.gripper;
        let what = format!("gripper of arm {}", arm.name);
        let scale =
            GripperScale::new(g.counts_closed, g.counts_open).map_err(|e| drive(&what, &e))?;
        let node = NodeId::new(g.node_id).map_err(|e| drive(&what, &e))?;
        axes.push((node, AxisKind::Gripper(scale)));
    }
    Ok(axes)
}

/// The CANopen master settings of the config: the servo period, drive heartbeats produced
/// every quarter of the heartbeat watchdog's timeout and consumed with that timeout.
#[cfg(feature = "servo")]
pub fn master_config(cfg: &RobotConfig) -> MasterConfig {
    MasterConfig {
        servo_period_ns: 1_000_000_000 / u64::from(cfg.rates.servo_hz),
        drive_heartbeat_ms: u16::try_from(cfg.watchdogs.drive_heartbeat_ms / 4)
            .unwrap_or(u16::MAX)
            .max(1),
        heartbeat_timeout_ns: u64::from(cfg.watchdogs.drive_heartbeat_ms) * 1_000_000,
        ..MasterConfig::default()
    }
}
