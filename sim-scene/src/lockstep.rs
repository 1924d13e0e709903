//! Scene, scripted expert and rt-core's chunk executor in one thread on simulated time: the
//! fast path for logic tests, benchmarks and evaluation.
//!
//! Per servo tick (the config's servo rate): rt-core's [`Executor`] (temporal ensembling,
//! interpolation to the servo rate, blend-in) gives the target; sim-mock's [`JointSim`] moves
//! each joint and gripper towards it under the config's velocity and acceleration limits; the
//! scene takes the measured positions (grasp rules). Per policy tick: the expert updates; every
//! [`LockstepSim::chunk_every`] policy ticks it publishes a chunk for the current tick, which the
//! executor takes at once (zero latency). What this leaves out: the CAN protocol, rt-core's
//! lifecycle, limiter and watchdogs, and zenoh (the cross-process test covers them).

use vca_protocol::msg::{ActionChunk, ActionSpace, Header, Time};
use vca_rt_core::chunk::{ExecutorConfig, InboxConfig, TemporalEnsembler};
use vca_rt_core::config::RobotConfig;
use vca_rt_core::controller::Executor;
use vca_sim_mock::dynamics::{JointLimits, JointSim};

use crate::expert::{Expert, ExpertConfig, ExpertError, MODEL_ID};
use crate::render::Frame;
use crate::scene::{Scene, SceneError, SceneEvent};
use crate::task::{self, TaskSpec};

/// Gripper acceleration in the simulation, strokes/s^2.
const GRIPPER_ACCELERATION: f64 = 20.0;

/// The in-process simulation (see the [module docs](self)).
#[derive(Debug)]
pub struct LockstepSim {
    /// The scene.
    pub scene: Scene,
    /// The expert.
    pub expert: Expert,
    /// Policy ticks between chunks (>= 1).
    pub chunk_every: u64,
    executor: Box<Executor>,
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
    moved: bool,
}

impl LockstepSim {
    /// The robot of `config` at its home pose, with `spec`'s scene.
    pub fn new(config: &RobotConfig, spec: &TaskSpec) -> Result<Self, SceneError> {
        let mut scene = Scene::from_config(config)?;
        task::populate(&mut scene, spec);
        let expert = Expert::new(ExpertConfig::default(), spec.kind, &scene);
        let dim = scene.dim();
        let executor = Box::new(Executor::new(
            ExecutorConfig::new(
                InboxConfig::new(
                    dim,
                    ActionSpace::JointPositions,
                    f64::from(config.rates.policy_hz),
                ),
                config.substeps(),
            ),
            TemporalEnsembler::new(config.policy.ensembling_coefficient),
            scene.positions(),
        ));
        let mut joints = Vec::with_capacity(dim);
        for (a, arm) in config.arms.iter().enumerate() {
            let p = scene.arm_slice(scene.positions(), a).to_vec();
            for (j, jc) in arm.joint.iter().enumerate() {
                joints.push(JointSim::new(
                    p[j],
                    JointLimits {
                        max_velocity: jc.velocity_max,
                        max_acceleration: jc.acceleration_max,
                    },
                    1.0,
                ));
            }
            joints.push(JointSim::new(
                p[arm.joint.len()],
                JointLimits {
                    max_velocity: arm.gripper.velocity_max,
                    max_acceleration: GRIPPER_ACCELERATION,
                },
                1.0,
            ));
        }
        let head = scene.camera_index("head").unwrap_or(0);
        let cam = scene.world_camera(head);
        Ok(LockstepSim {
            last_command: scene.positions().to_vec(),
            prompt_command: scene.positions().to_vec(),
            scene,
            expert,
            chunk_every: 5,
            executor,
            joints,
            substeps: config.substeps(),
            servo_dt: 1.0 / f64::from(config.rates.servo_hz),
            servo_tick: 0,
            seq: 0,
            events: Vec::new(),
            head: Frame::new(cam.width, cam.height),
            moved: false,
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

    /// The operator's click at head-camera pixel `(x, y)`: the instance under it in the
    /// ground-truth id buffer becomes the expert's target. Returns the instance id.
    pub fn click(&mut self, x: f32, y: f32) -> Result<u16, ExpertError> {
        let id = self.render_head().id_at(x, y).unwrap_or(0);
        self.prompt_instance(id)?;
        Ok(id)
    }

    /// A prompt for instance `id` (as if clicked).
    pub fn prompt_instance(&mut self, id: u16) -> Result<(), ExpertError> {
        let t = self.policy_tick();
        let m = self.measured();
        self.moved = false;
        self.prompt_command.clone_from(&self.last_command);
        self.expert.on_prompt(&self.scene, id, t, &m)?;
        self.send_chunk();
        Ok(())
    }

    /// A reset prompt.
    pub fn reset(&mut self) {
        let t = self.policy_tick();
        let m = self.measured();
        self.moved = false;
        self.prompt_command.clone_from(&self.last_command);
        self.expert.on_reset(&self.scene, t, &m);
        self.send_chunk();
    }

    /// Whether any commanded position has left the command of the last prompt or reset by more
    /// than 0.1 mrad (0.1 mrad, not zero: chunks carry `f32`); before any prompt, the command
    /// at start.
    pub fn moved_since_prompt(&self) -> bool {
        self.moved
    }

    fn send_chunk(&mut self) {
        let t = self.policy_tick();
        let actions = self.expert.chunk(t);
        self.seq += 1;
        let chunk = ActionChunk {
            header: Header::new(Time::default(), "robot"),
            seq: self.seq,
            t_obs: t,
            policy_rate_hz: self.expert.config().policy_hz as f32,
            length: self.expert.config().chunk_len as u32,
            dim: self.scene.dim() as u32,
            action_space: ActionSpace::JointPositions,
            actions,
            model_id: MODEL_ID.into(),
            inference_time_us: 0,
            handover: self.expert.handover(t),
        };
        if let Err(e) = self.executor.on_chunk(&chunk, t) {
            tracing::warn!(?e, "lockstep: chunk rejected");
        }
    }

    /// Runs one servo tick.
    pub fn servo_tick(&mut self) {
        let n = u64::from(self.substeps);
        if self.servo_tick % n == 0 {
            let t = self.policy_tick();
            let m = self.measured();
            self.expert.update(&self.scene, t, &m);
            if t % self.chunk_every == 0 {
                self.send_chunk();
            }
        }
        let target: Vec<f64> = match self.executor.target(self.servo_tick) {
            Some(t) => t.to_vec(),
            None => self.executor.held().to_vec(),
        };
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

    /// Runs until the expert is idle again (after a prompt or reset) or `max_s` simulated
    /// seconds pass; returns whether it became idle.
    pub fn run_until_idle(&mut self, max_s: f64) -> bool {
        let end = self.time_s() + max_s;
        // At least one policy tick so a fresh plan is seen.
        self.run_for(0.02);
        while self.time_s() < end {
            if self.expert.is_idle() {
                // Let the last motion settle.
                self.run_for(0.3);
                return true;
            }
            self.run_for(0.02);
        }
        false
    }
}
