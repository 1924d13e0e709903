//! Scene, scripted expert and rt-core's chunk executor in one thread on simulated time: the
//! fast path for logic tests, benchmarks and evaluation.
//!
//! Per servo tick (the config's servo rate): rt-core's [`Executor`] (temporal ensembling,
//! interpolation to the servo rate, blend-in) gives the target; sim-mock's [`JointSim`] moves
//! each joint and gripper towards it under the config's velocity and acceleration limits; the
//! scene takes the measured positions (grasp rules). Per policy tick: the chunk source updates;
//! every [`LockstepSim::chunk_every`] policy ticks it gives a chunk for the current tick (after
//! the views it asks for are rendered), which the executor takes at once, or
//! [`LockstepSim::latency_ticks`] policy ticks later (an inference latency on the simulated
//! clock: the chunk keeps its `t_obs`, so the aggregator aligns it as rt-core does a late one).
//! The executor's aggregator is the config's `[policy] aggregator`; what the executed plan
//! asks of the arms is measured before the limiter ([`LockstepSim::command_stats`]).
//!
//! The chunk source is a [`ChunkSource`]: the scripted expert ([`LockstepSim::expert`]) unless
//! [`LockstepSim::set_source`] put a learned policy in its place. Prompts take the operator's
//! path: a [`Prompt`] with a clicked head-camera pixel, resolved through the ground-truth id
//! buffer of the head camera to the instance under it ([`LockstepSim::prompt`]).
//!
//! rt-core's checks of the command run on every servo tick through the chain its servo cycle
//! uses ([`vca_rt_core::safety::chain`]): the Cartesian guard (the workspace, and the arms'
//! distance with the handover minimum while a chunk flagged as a handover is executed), the
//! joint limiter (position, velocity and acceleration limits of the config), then the guard
//! again. A plan that the real rt-core would hold (arms too close, a joint past its limit) is held here too,
//! and counted ([`LockstepSim::safety`]).
//!
//! What this leaves out: the CAN protocol, rt-core's lifecycle and watchdogs, and zenoh (the
//! cross-process tests cover them).

use vca_protocol::msg::{ActionChunk, ActionSpace, Header, Prompt, PromptKind, Time};
use vca_robot::config::RobotConfig;
use vca_robot::kinematics::ArmKinematics;
use vca_robot::proprio;
use vca_rt_core::assemble::{self, AssembleError};
use vca_rt_core::capacity::MAX_AXES;
use vca_rt_core::cartesian::{CartesianError, CartesianGuard};
use vca_rt_core::chunk::Executor;
use vca_rt_core::safety::arm_distance::ArmDistanceConfig;
use vca_rt_core::safety::chain::{self, Checks};
use vca_rt_core::safety::limiter::Limiter;
use vca_rt_core::safety::workspace::WorkspaceConfig;
use vca_sim_mock::dynamics::{JointSim, MotionLimits};

use crate::command_stats::{CommandStats, CommandSummary};
use crate::eval::source::{ChunkSource, Observation, SourceError, View};
use crate::expert::{Expert, ExpertConfig, ExpertError};
use crate::perturb::Perturbation;
use crate::render::{Frame, PinholeCamera};
use crate::scene::{Scene, SceneError, SceneEvent};
use crate::task::{self, TaskSpec};

/// Gripper acceleration in the simulation, strokes/s^2.
const GRIPPER_ACCELERATION: f64 = 20.0;

/// Why a lock-step simulation could not be built.
#[derive(Debug, thiserror::Error)]
pub enum LockstepError {
    /// The scene (arms, cameras) from the config.
    #[error(transparent)]
    Scene(#[from] SceneError),
    /// rt-core's joint limiter from the config.
    #[error("rt-core's joint limits: {0}")]
    Limits(#[from] AssembleError),
    /// rt-core's Cartesian checks (workspace, arm distance) from the config.
    #[error("rt-core's Cartesian checks: {0}")]
    Cartesian(#[from] CartesianError),
    /// More axes than rt-core's servo loop takes.
    #[error("{0} axes; rt-core takes at most {MAX_AXES}")]
    Axes(usize),
    /// The simulation follows joint-position chunks only.
    #[error("policy.action_space = {0:?}: the lock-step simulation follows joint_positions only")]
    ActionSpace(ActionSpace),
}

/// What rt-core's checks did to the commands, counted over servo ticks since the start.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SafetyCounts {
    /// Ticks the command was held or scaled to keep the workspace.
    pub workspace_holds: u64,
    /// Ticks the command was held to keep the arms apart.
    pub arm_distance_holds: u64,
    /// Ticks the joint limiter changed the command (position, velocity or acceleration).
    pub limiter_interventions: u64,
    /// Ticks the arm-distance check ran with the handover minimum.
    pub handover_ticks: u64,
    /// Of those, ticks at which no gripper held an object: flagged outside any handover (a
    /// learned flag relaxing the margin for nothing).
    pub handover_ticks_unheld: u64,
}

/// rt-core's servo-side checks of the command (see the [module docs](self)).
#[derive(Debug)]
struct Safety {
    guard: CartesianGuard,
    limiter: Limiter<MAX_AXES>,
    dim: usize,
    command: [f64; MAX_AXES],
    velocity: [f64; MAX_AXES],
    counts: SafetyCounts,
}

impl Safety {
    fn new(
        config: &RobotConfig,
        kinematics: &[ArmKinematics],
        start: &[f64],
    ) -> Result<Self, LockstepError> {
        if start.len() > MAX_AXES {
            return Err(LockstepError::Axes(start.len()));
        }
        let s = &config.safety;
        let guard = CartesianGuard::new(
            &assemble::arm_layout(config, kinematics),
            Some(WorkspaceConfig::from_settings(s)),
            Some(ArmDistanceConfig::from_settings(s)),
        )?;
        let mut command = [0.0; MAX_AXES];
        command[..start.len()].copy_from_slice(start);
        Ok(Safety {
            guard,
            limiter: assemble::limiter(config)?,
            dim: start.len(),
            command,
            velocity: [0.0; MAX_AXES],
            counts: SafetyCounts::default(),
        })
    }

    /// The command rt-core sends the drives for `target` (scene layout), `handover`: the
    /// executing chunk's flag.
    fn enforce(&mut self, target: &[f64], handover: bool, dt: f64) -> &[f64] {
        let mut d = self.command;
        d[..self.dim].copy_from_slice(target);
        self.guard.set_handover(handover);
        self.counts.handover_ticks += u64::from(handover);
        let o = chain::enforce(
            &mut self.guard,
            &mut self.limiter,
            &self.command,
            &self.velocity,
            &d,
            Checks::ALL,
            dt,
        );
        self.counts.limiter_interventions += u64::from(o.limited);
        self.counts.workspace_holds += u64::from(o.workspace_held);
        self.counts.arm_distance_holds += u64::from(o.distance_held);
        chain::advance(
            &mut self.command,
            &mut self.velocity,
            &o.command,
            self.dim,
            dt,
        );
        &self.command[..self.dim]
    }
}

/// The in-process simulation (see the [module docs](self)).
#[derive(Debug)]
pub struct LockstepSim {
    /// The scene.
    pub scene: Scene,
    /// The scripted expert (the chunk source unless [`LockstepSim::set_source`] replaced it).
    pub expert: Expert,
    /// Policy ticks between chunks (>= 1).
    pub chunk_every: u64,
    /// Policy ticks from a chunk's observation to its arrival at the executor (0: at once).
    pub latency_ticks: u64,
    /// Chunks computed but not yet arrived (with `latency_ticks > 0`), oldest first.
    in_flight: std::collections::VecDeque<ActionChunk>,
    command_stats: CommandStats,
    source: Option<Box<dyn ChunkSource>>,
    /// The source's views: scene camera index, the camera at the view's resolution, its frame.
    views: Vec<(usize, PinholeCamera)>,
    frames: Vec<Frame>,
    target: Option<u16>,
    kinematics: Vec<ArmKinematics>,
    policy_hz: f64,
    rejected: u64,
    executor: Box<Executor>,
    safety: Box<Safety>,
    joints: Vec<JointSim>,
    substeps: u32,
    servo_dt: f64,
    servo_tick: u64,
    seq: u64,
    events: Vec<SceneEvent>,
    head: Frame,
    /// The command when the last prompt or reset arrived (motion detection).
    prompt_command: Vec<f64>,
    last_command: Vec<f64>,
    /// The executor's target of the last servo tick, before any perturbation.
    last_planned: Vec<f64>,
    /// Offsets added to the executor's target before rt-core's checks (collection only).
    perturbation: Option<Perturbation>,
    /// The executing chunk's handover flag at the last servo tick.
    last_handover: bool,
    moved: bool,
    /// The positions at start: the arms' home, their waiting pose.
    home: Vec<f64>,
}

impl LockstepSim {
    /// The robot of `config` at its home pose, with `spec`'s scene.
    pub fn new(config: &RobotConfig, spec: &TaskSpec) -> Result<Self, LockstepError> {
        let mut scene = Scene::from_config(config)?;
        task::populate(&mut scene, spec);
        let expert = Expert::new(ExpertConfig::default(), spec.kind, &scene);
        let dim = scene.dim();
        if config.policy.action_space != ActionSpace::JointPositions || config.action_dim() != dim {
            return Err(LockstepError::ActionSpace(config.policy.action_space));
        }
        // rt-core's own executor from the same config: the chunk inbox rejects what vca-rt
        // rejects (joint and gripper ranges, chunk age, shape), so a policy is judged on what
        // the deployed controller would execute.
        let executor = Box::new(assemble::executor(config, scene.positions()));
        let mut joints = Vec::with_capacity(dim);
        for (a, arm) in config.arms.iter().enumerate() {
            let p = scene.arm_slice(scene.positions(), a).to_vec();
            for (j, jc) in arm.joint.iter().enumerate() {
                joints.push(JointSim::new(
                    p[j],
                    MotionLimits {
                        max_velocity: jc.velocity_max,
                        max_acceleration: jc.acceleration_max,
                    },
                    1.0,
                ));
            }
            joints.push(JointSim::new(
                p[arm.joint.len()],
                MotionLimits {
                    max_velocity: arm.gripper.velocity_max,
                    max_acceleration: GRIPPER_ACCELERATION,
                },
                1.0,
            ));
        }
        let head = scene.camera_index("head").unwrap_or(0);
        let cam = scene.world_camera(head);
        // The scene was built from the same config, so its arms' kinematics exist.
        let kinematics = config
            .arms
            .iter()
            .filter_map(|a| ArmKinematics::from_config(config, a).ok())
            .collect::<Vec<_>>();
        let safety = Box::new(Safety::new(config, &kinematics, scene.positions())?);
        let home = scene.positions().to_vec();
        let joint_axes: Vec<bool> = (0..scene.arms.len())
            .flat_map(|a| {
                let n = scene.arm_slice(&home, a).len();
                (0..n).map(move |j| j + 1 < n)
            })
            .collect();
        let command_stats = CommandStats::new(1.0 / f64::from(config.rates.policy_hz), joint_axes);
        Ok(LockstepSim {
            source: None,
            views: Vec::new(),
            frames: Vec::new(),
            target: None,
            kinematics,
            policy_hz: f64::from(config.rates.policy_hz),
            rejected: 0,
            last_command: scene.positions().to_vec(),
            last_planned: scene.positions().to_vec(),
            perturbation: None,
            last_handover: false,
            prompt_command: scene.positions().to_vec(),
            scene,
            expert,
            chunk_every: 5,
            latency_ticks: 0,
            in_flight: std::collections::VecDeque::new(),
            command_stats,
            executor,
            safety,
            joints,
            substeps: config.substeps(),
            servo_dt: 1.0 / f64::from(config.rates.servo_hz),
            servo_tick: 0,
            seq: 0,
            events: Vec::new(),
            head: Frame::new(cam.width, cam.height),
            moved: false,
            home,
        })
    }

    /// The current policy tick.
    pub fn policy_tick(&self) -> u64 {
        self.servo_tick / u64::from(self.substeps)
    }

    /// Simulated time since start, s.
    pub fn time_s(&self) -> f64 {
        self.servo_tick as f64 * self.servo_dt
    }

    /// Measured positions (per arm: joints, gripper).
    pub fn measured(&self) -> Vec<f64> {
        self.joints.iter().map(|j| j.position).collect()
    }

    /// Whether the arms are at their waiting pose: every measured joint within `tol_rad` of
    /// its home position and every gripper at least as open as at home, less 0.1 of its stroke.
    pub fn at_home(&self, tol_rad: f64) -> bool {
        let mut i = 0;
        for a in 0..self.scene.arms.len() {
            let n = self.scene.arm_slice(&self.home, a).len();
            for j in 0..n {
                let (p, h) = (self.joints[i + j].position, self.home[i + j]);
                let ok = if j + 1 == n {
                    p >= h - 0.1
                } else {
                    (p - h).abs() <= tol_rad
                };
                if !ok {
                    return false;
                }
            }
            i += n;
        }
        true
    }

    /// Every scene event since the start (or the last [`LockstepSim::take_events`]).
    pub fn take_events(&mut self) -> Vec<SceneEvent> {
        self.events.extend(self.scene.take_events());
        std::mem::take(&mut self.events)
    }

    /// Renders the head camera (camera "head", else the first) at the current state.
    pub fn render_head(&mut self) -> &Frame {
        let c = self.scene.camera_index("head").unwrap_or(0);
        let mut frame = std::mem::replace(&mut self.head, Frame::new(1, 1));
        self.scene.render(c, &mut frame);
        self.head = frame;
        &self.head
    }

    /// Puts `source` in the expert's place: chunks, prompts and resets go to it from now on.
    /// Errors when it asks for a camera the scene does not have.
    pub fn set_source(&mut self, source: Box<dyn ChunkSource>) -> Result<(), SourceError> {
        let mut views = Vec::new();
        for View {
            camera,
            width,
            height,
        } in source.views()
        {
            let c = self.scene.camera_index(&camera).ok_or_else(|| {
                SourceError::Policy(format!(
                    "the policy wants camera {camera:?}, the scene has {:?}",
                    self.scene
                        .cameras
                        .iter()
                        .map(|c| c.name.as_str())
                        .collect::<Vec<_>>()
                ))
            })?;
            views.push((c, self.scene.cameras[c].camera.resized(width, height)));
        }
        self.frames = views
            .iter()
            .map(|(_, cam)| Frame::new(cam.width, cam.height))
            .collect();
        self.views = views;
        self.source = Some(source);
        Ok(())
    }

    /// Takes the learned policy of [`LockstepSim::set_source`] out (the expert is the source
    /// again).
    pub fn take_source(&mut self) -> Option<Box<dyn ChunkSource>> {
        self.views.clear();
        self.frames.clear();
        self.source.take()
    }

    /// The position command of the last servo tick (scene layout), what vca-rt publishes as
    /// the commanded Action.
    pub fn commanded(&self) -> &[f64] {
        &self.last_command
    }

    /// The executor's target of the last servo tick (scene layout) before the
    /// [`LockstepSim::set_perturbation`] offsets: what the chunk source asked for. Without a
    /// perturbation it is [`LockstepSim::commanded`] before rt-core's checks.
    pub fn planned(&self) -> &[f64] {
        &self.last_planned
    }

    /// From now on, adds `p`'s offsets to every executed target before rt-core's checks (which
    /// still bound the result): the arms leave the source's plan smoothly ([`crate::perturb`]).
    /// The scripted expert is then given its own unperturbed command as the arms' position, so
    /// it plans from the path, not from where the offset pushed the arms. `None`: no offsets.
    pub fn set_perturbation(&mut self, p: Option<Perturbation>) {
        self.perturbation = p;
    }

    /// Whether the last servo tick ran the arm-distance check with the handover minimum (the
    /// executing chunk's flag), what vca-rt records as `Action.handover`.
    pub fn handover(&self) -> bool {
        self.last_handover
    }

    /// Runs servo ticks up to the start of the next policy tick.
    pub fn policy_step(&mut self) {
        let next = self.policy_tick() + 1;
        while self.policy_tick() < next {
            self.servo_tick();
        }
    }

    /// The chunk source in use: the learned policy of [`LockstepSim::set_source`], else the
    /// expert.
    pub fn source(&self) -> &dyn ChunkSource {
        match &self.source {
            Some(s) => s.as_ref(),
            None => &self.expert,
        }
    }

    /// The instance the last prompt selected (`None` before one and after a reset).
    pub fn target(&self) -> Option<u16> {
        self.target
    }

    /// What rt-core's checks did to the commands since the start (holds for the workspace and
    /// the arms' distance, limiter interventions, handover ticks).
    pub fn safety(&self) -> SafetyCounts {
        self.safety.counts
    }

    /// What the executed plan asked of the arms since the start, before rt-core's limiter
    /// (largest acceleration and jerk, tracking error at chunk switches).
    pub fn command_stats(&self) -> CommandSummary {
        self.command_stats.summary()
    }

    /// Chunks the executor refused (wrong size, NaN, ...), since the start.
    pub fn rejected_chunks(&self) -> u64 {
        self.rejected
    }

    /// vca-robot's proprio features of the measured positions (what vca-rt publishes as
    /// `Proprio.state`: per arm tool position m, 6-D rotation and gripper 0..1, then for two
    /// arms the relative pose; 29 values).
    pub fn proprio(&self) -> Vec<f32> {
        proprio::features(&self.kinematics, &self.measured())
    }

    /// The operator's click at head-camera pixel `(x, y)`: the instance under it in the
    /// ground-truth id buffer becomes the target. Returns the instance id.
    pub fn click(&mut self, x: f32, y: f32) -> Result<u16, ExpertError> {
        let id = self.render_head().id_at(x, y).unwrap_or(0);
        self.prompt_instance(id)?;
        Ok(id)
    }

    /// A Prompt as the console sends it: a reset, or a click (the first positive point, else
    /// a box's centre) in head-camera pixels, resolved to the instance under it in the head
    /// camera's ground-truth id buffer. Returns the selected instance (None for a reset).
    pub fn prompt(&mut self, p: &Prompt) -> Result<Option<u16>, SourceError> {
        match p.kind {
            PromptKind::Reset => {
                self.reset();
                Ok(None)
            }
            PromptKind::Points | PromptKind::Box => {
                let point = p
                    .points
                    .iter()
                    .find(|pt| pt.positive)
                    .map(|pt| (pt.x, pt.y))
                    .or_else(|| {
                        let [x0, y0, x1, y1] = p.box_xyxy;
                        (p.kind == PromptKind::Box).then_some(((x0 + x1) / 2.0, (y0 + y1) / 2.0))
                    })
                    .ok_or_else(|| {
                        SourceError::Policy("the prompt has no positive point".into())
                    })?;
                let id = self.render_head().id_at(point.0, point.1).unwrap_or(0);
                self.prompt_target(id)?;
                Ok(Some(id))
            }
        }
    }

    /// A prompt for instance `id` (as if clicked).
    pub fn prompt_instance(&mut self, id: u16) -> Result<(), ExpertError> {
        match self.prompt_target(id) {
            Ok(()) => Ok(()),
            Err(SourceError::Expert(e)) => Err(e),
            // Only a learned source fails otherwise; it keeps its previous target.
            Err(SourceError::Policy(m)) => {
                tracing::warn!(%m, "lockstep: prompt refused by the policy");
                Ok(())
            }
        }
    }

    fn prompt_target(&mut self, id: u16) -> Result<(), SourceError> {
        self.moved = false;
        self.prompt_command.clone_from(&self.last_command);
        self.with_observation(false, |source, obs| source.on_prompt(obs, id))?;
        self.target = Some(id);
        self.send_chunk();
        Ok(())
    }

    /// A reset prompt.
    pub fn reset(&mut self) {
        self.moved = false;
        self.prompt_command.clone_from(&self.last_command);
        self.target = None;
        self.with_observation(false, |source, obs| source.on_reset(obs));
        self.send_chunk();
    }

    /// Whether any commanded position has left the command of the last prompt or reset by more
    /// than 0.1 mrad (0.1 mrad, not zero: chunks carry `f32`); before any prompt, the command
    /// at start.
    pub fn moved_since_prompt(&self) -> bool {
        self.moved
    }

    /// Calls `f` with the chunk source and the current observation (the source's views
    /// rendered first when `render`).
    fn with_observation<R>(
        &mut self,
        render: bool,
        f: impl FnOnce(&mut dyn ChunkSource, &Observation<'_>) -> R,
    ) -> R {
        let rendered = render && !self.views.is_empty();
        if rendered {
            for ((c, cam), frame) in self.views.iter().zip(&mut self.frames) {
                let mut cam = *cam;
                cam.pose = self.scene.world_camera(*c).pose;
                self.scene.render_with(&cam, frame);
            }
        }
        // Under a perturbation the scripted expert plans from its own unperturbed command, the
        // path the offsets push the arms off: its plans (the recorded labels) stay that path
        // instead of starting wherever the offset had the arms at a prompt. A learned source
        // always sees the measured arms.
        let measured = if self.perturbation.is_some() && self.source.is_none() {
            self.last_planned.clone()
        } else {
            self.measured()
        };
        let proprio = self.proprio();
        let obs = Observation {
            tick: self.policy_tick(),
            scene: &self.scene,
            measured: &measured,
            proprio: &proprio,
            frames: if rendered { &self.frames } else { &[] },
            target: self.target,
        };
        let source: &mut dyn ChunkSource = match &mut self.source {
            Some(s) => s.as_mut(),
            None => &mut self.expert,
        };
        f(source, &obs)
    }

    fn send_chunk(&mut self) {
        let t = self.policy_tick();
        let (len, actions) =
            self.with_observation(true, |source, obs| (source.chunk_len(), source.chunk(obs)));
        let actions = match actions {
            Ok(a) => a,
            Err(e) => {
                tracing::warn!(%e, "lockstep: no chunk");
                self.rejected += 1;
                return;
            }
        };
        self.seq += 1;
        let chunk = ActionChunk {
            header: Header::new(Time::default(), "robot"),
            seq: self.seq,
            t_obs: t,
            policy_rate_hz: self.policy_hz as f32,
            length: len as u32,
            dim: self.scene.dim() as u32,
            action_space: ActionSpace::JointPositions,
            actions,
            model_id: self.source().model_id(),
            inference_time_us: (self.latency_ticks as f64 * 1e6 / self.policy_hz) as u32,
            handover: self.source().handover(t),
        };
        if self.latency_ticks == 0 {
            self.deliver(&chunk, t);
        } else {
            self.in_flight.push_back(chunk);
        }
    }

    /// The chunks in flight whose latency has passed at policy tick `t` reach the executor.
    fn deliver_arrived(&mut self, t: u64) {
        while let Some(c) = self.in_flight.front() {
            if c.t_obs + self.latency_ticks > t {
                break;
            }
            let c = self.in_flight.pop_front().expect("front exists");
            self.deliver(&c, t);
        }
    }

    /// `chunk` reaches the executor at policy tick `t`; a chunk that meets an earlier plan
    /// covering `t` is a switch, measured against where the arms are.
    fn deliver(&mut self, chunk: &ActionChunk, t: u64) {
        let dim = chunk.dim as usize;
        let row = t.saturating_sub(chunk.t_obs) as usize;
        let mut plan = [0.0; MAX_AXES];
        if dim <= MAX_AXES
            && row < chunk.length as usize
            && self.executor.plan(t, &mut plan[..dim])
            && let Some(action) = chunk.actions.get(row * dim..(row + 1) * dim)
        {
            let action: Vec<f64> = action.iter().map(|&a| f64::from(a)).collect();
            let measured = self.measured();
            self.command_stats.switch(&action, &measured);
        }
        if let Err(e) = self.executor.on_chunk(chunk, t) {
            tracing::warn!(?e, "lockstep: chunk rejected");
            self.rejected += 1;
        }
    }

    /// Runs one servo tick.
    pub fn servo_tick(&mut self) {
        let n = u64::from(self.substeps);
        if self.servo_tick % n == 0 {
            let t = self.policy_tick();
            self.deliver_arrived(t);
            self.with_observation(false, |source, obs| source.update(obs));
            if t % self.chunk_every.max(1) == 0 {
                self.send_chunk();
            }
        }
        let mut desired: Vec<f64> = match self.executor.target(self.servo_tick) {
            Some(t) => t.to_vec(),
            None => self.executor.held().to_vec(),
        };
        if self.servo_tick % n == 0 {
            self.command_stats.sample(&desired);
        }
        self.last_planned.copy_from_slice(&desired);
        if let Some(p) = &self.perturbation {
            p.apply(self.time_s(), &mut desired);
        }
        let handover = self.executor.handover();
        self.last_handover = handover;
        if handover
            && !self
                .scene
                .objects
                .iter()
                .any(|o| matches!(o.place, crate::scene::Place::Held(_)))
        {
            self.safety.counts.handover_ticks_unheld += 1;
        }
        let target = self
            .safety
            .enforce(&desired, handover, self.servo_dt)
            .to_vec();
        if target
            .iter()
            .zip(&self.prompt_command)
            .any(|(a, b)| (a - b).abs() > 1e-4)
        {
            self.moved = true;
        }
        self.last_command.copy_from_slice(&target);
        for (j, &x) in self.joints.iter_mut().zip(&target) {
            j.set_target(x, self.servo_dt);
            j.step(self.servo_dt);
        }
        let m = self.measured();
        self.scene
            .set_positions(&m)
            .expect("the simulation's dimension is the scene's");
        self.servo_tick += 1;
        self.events.extend(self.scene.take_events());
    }

    /// Runs `seconds` of simulated time.
    pub fn run_for(&mut self, seconds: f64) {
        let ticks = (seconds / self.servo_dt).round() as u64;
        for _ in 0..ticks {
            self.servo_tick();
        }
    }

    /// Runs until the chunk source is idle again (after a prompt or reset) or `max_s`
    /// simulated seconds pass; returns whether it became idle (never for a source that cannot
    /// tell, a learned policy).
    pub fn run_until_idle(&mut self, max_s: f64) -> bool {
        let end = self.time_s() + max_s;
        // At least one policy tick so a fresh plan is seen.
        self.run_for(0.02);
        while self.time_s() < end {
            if self.source().is_idle().unwrap_or(false) {
                // Let the last motion settle.
                self.run_for(0.3);
                return true;
            }
            self.run_for(0.02);
        }
        false
    }
}
