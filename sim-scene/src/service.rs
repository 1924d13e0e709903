//! What the `vca-sim-scene` process does with each message, without the bus (so it is tested
//! in-process): the arms' measured positions in (Proprio from rt-core), camera Images, the
//! ground-truth Masks of prompted classes and the scripted expert's ActionChunks and
//! WorkerHealth out.
//!
//! The scene follows the **real** arms: every Proprio's joint positions (what rt-core measured
//! from the simulated drives over CAN) pose the arms and drive the grasp rules. A Prompt's first
//! positive point, in head-camera pixels, picks the instance under it in the newest head frame's
//! id buffer; that instance becomes the class's mask (published every frame while present) and
//! the expert's target. A reset clears the class and sends the expert home.
//!
//! Which prompted class the expert works on is the rule every process shares
//! ([`vca_robot::targets`], `[policy] targets`): with `last` each click retargets it (a click
//! while an object is held waits for the current task), with `queue` the clicks are worked in
//! click order, the next one starting when the arms rest at home after the current task.

use std::collections::BTreeMap;
use std::time::Instant;

use vca_protocol::msg::{
    ActionChunk, ActionSpace, ClassMask, Header, Image, LatencyStats, Masks, Prompt, PromptKind,
    Proprio, Time, WorkerHealth, WorkerRole,
};
use vca_protocol::rle;

use vca_robot::targets::{TargetMode, TargetSelector};

use crate::expert::{Expert, ExpertConfig, MODEL_ID};
use crate::render::{Frame, PinholeCamera};
use crate::scene::{Place, Scene, SceneError, SceneEvent};
use crate::task::{self, TaskSpec};

/// What the process reports as the tracker: there is none, masks come from the renderer.
pub const MASK_SOURCE: &str = "simulator-ground-truth";

/// Settings of the service.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ServiceConfig {
    /// Policy ticks between chunks (>= 1).
    pub chunk_every: u64,
    /// Rendered size (width, height), pixels; `None`: each camera's configured size.
    pub resolution: Option<(u32, u32)>,
    /// How clicks become the expert's targets (`[policy] targets`).
    pub targets: TargetMode,
}

impl Default for ServiceConfig {
    fn default() -> Self {
        ServiceConfig {
            chunk_every: 5,
            resolution: None,
            targets: TargetMode::Last,
        }
    }
}

/// The outcome of a prompt.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum PromptOutcome {
    /// Class `class` now tracks instance `instance`, and the expert picks it.
    Target {
        /// Class id.
        class: u8,
        /// Instance id.
        instance: u16,
    },
    /// Class `class` waits in the target queue for instance `instance` (`ahead` classes
    /// before it, the one driving included).
    Queued {
        /// Class id.
        class: u8,
        /// Instance id.
        instance: u16,
        /// Classes before it.
        ahead: usize,
    },
    /// Class reset; the expert goes home (or, in the queue, on to the next class).
    Reset(u8),
    /// Not acted on, and why.
    Ignored(String),
}

/// Renders camera Images and ground-truth Masks from a snapshot of the scene, so a process
/// can render on its own thread while the control path (Proprio in, chunks out) runs on.
#[derive(Debug)]
pub struct Renderer {
    cameras: Vec<PinholeCamera>,
    frames: Vec<Frame>,
    head: usize,
}

impl Renderer {
    /// A renderer for `scene`'s cameras, at `resolution` (or their configured sizes).
    pub fn new(scene: &Scene, resolution: Option<(u32, u32)>) -> Self {
        let cameras: Vec<PinholeCamera> = scene
            .cameras
            .iter()
            .map(|c| match resolution {
                Some((w, h)) => c.camera.resized(w, h),
                None => c.camera,
            })
            .collect();
        let frames = cameras
            .iter()
            .map(|c| Frame::new(c.width, c.height))
            .collect();
        Renderer {
            cameras,
            frames,
            head: scene.camera_index("head").unwrap_or(0),
        }
    }

    /// Renders camera `c` of `scene` into its frame.
    pub fn render(&mut self, scene: &mut Scene, c: usize) -> &Frame {
        let mut cam = self.cameras[c];
        cam.pose = scene.world_camera(c).pose;
        scene.render_with(&cam, &mut self.frames[c]);
        &self.frames[c]
    }

    /// The newest frame of camera `c`.
    pub fn frame(&self, c: usize) -> &Frame {
        &self.frames[c]
    }

    /// The head camera's index.
    pub fn head(&self) -> usize {
        self.head
    }

    /// Renders camera `c` and returns its Image (rgb8) stamped `stamp`.
    pub fn image(&mut self, scene: &mut Scene, c: usize, stamp: Time) -> Image {
        let name = scene.cameras[c].name.clone();
        let f = self.render(scene, c);
        Image {
            header: Header::new(stamp, name),
            height: f.height,
            width: f.width,
            encoding: "rgb8".into(),
            is_bigendian: 0,
            step: f.width * 3,
            data: f.rgb.clone(),
        }
    }

    /// The ground-truth masks of `classes` (class -> instance) on the newest head frame,
    /// stamped `stamp`.
    pub fn masks(&self, scene: &Scene, classes: &BTreeMap<u8, u16>, stamp: Time) -> Masks {
        let f = &self.frames[self.head];
        let classes = classes
            .iter()
            .map(|(&class_id, &instance)| {
                let mask = f.mask_of(instance);
                let present = mask.contains(&1);
                ClassMask {
                    class_id,
                    present,
                    score: if present { 1.0 } else { 0.0 },
                    rle: rle::encode(&mask),
                }
            })
            .collect();
        Masks {
            header: Header::new(stamp, scene.cameras[self.head].name.clone()),
            height: f.height,
            width: f.width,
            tracker_latency_us: 0,
            classes,
        }
    }
}

/// The simulator service (see the [module docs](self)).
#[derive(Debug)]
pub struct SimService {
    /// The scene.
    pub scene: Scene,
    /// The expert.
    pub expert: Expert,
    config: ServiceConfig,
    renderer: Renderer,
    classes: BTreeMap<u8, u16>,
    targets: TargetSelector,
    /// Lines about the target queue since the last [`SimService::take_queue_events`].
    queue_events: Vec<String>,
    newest: Option<(u64, Vec<f64>)>,
    seq: u64,
    chunks: u64,
    frames_rendered: u64,
    last_error: String,
    started: Instant,
    events: Vec<SceneEvent>,
}

impl SimService {
    /// A service over `scene` (already populated for `spec`).
    pub fn new(mut scene: Scene, spec: &TaskSpec, config: ServiceConfig) -> Self {
        task::populate(&mut scene, spec);
        let expert = Expert::new(ExpertConfig::default(), spec.kind, &scene);
        let renderer = Renderer::new(&scene, config.resolution);
        // The home pose in Proprio's joint order: arm by arm, joints then gripper.
        let home = scene
            .arms
            .iter()
            .flat_map(|a| a.home.iter().copied())
            .collect();
        let targets = TargetSelector::new(config.targets, home, expert.config().policy_hz);
        SimService {
            scene,
            expert,
            config,
            renderer,
            classes: BTreeMap::new(),
            targets,
            queue_events: Vec::new(),
            newest: None,
            seq: 0,
            chunks: 0,
            frames_rendered: 0,
            last_error: String::new(),
            started: Instant::now(),
            events: Vec::new(),
        }
    }

    /// The newest Proprio: poses the arms; returns the chunk to publish on this tick, if any.
    /// Scene events (grasps, handovers, releases) go to [`SimService::take_events`].
    pub fn on_proprio(&mut self, p: &Proprio) -> Result<Option<ActionChunk>, SceneError> {
        self.scene.set_positions(&p.joint_positions)?;
        self.events.extend(self.scene.take_events());
        self.expert.update(&self.scene, p.t_obs, &p.joint_positions);
        if let Some(a) = self.targets.on_proprio(p) {
            self.queue_events.push(format!(
                "target_done class={} why={:?} next={}",
                a.class,
                a.why,
                a.next.map_or("none".into(), |c| c.to_string())
            ));
            self.start_selected(p.t_obs, &p.joint_positions);
        }
        let first = self.newest.is_none();
        self.newest = Some((p.t_obs, p.joint_positions.clone()));
        if first || p.t_obs % self.config.chunk_every.max(1) == 0 {
            return Ok(Some(self.chunk(p.t_obs)));
        }
        Ok(None)
    }

    fn chunk(&mut self, t_obs: u64) -> ActionChunk {
        let started = Instant::now();
        let actions = self.expert.chunk(t_obs);
        self.seq += 1;
        self.chunks += 1;
        ActionChunk {
            header: Header::new(Time::now(), "robot"),
            seq: self.seq,
            t_obs,
            policy_rate_hz: self.expert.config().policy_hz as f32,
            length: self.expert.config().chunk_len as u32,
            dim: self.scene.dim() as u32,
            action_space: ActionSpace::JointPositions,
            actions,
            model_id: MODEL_ID.into(),
            inference_time_us: started.elapsed().as_micros() as u32,
            handover: self.expert.handover(t_obs),
        }
    }

    /// A prompt from the console or the CLI. A target prompt (or reset) also returns a chunk to
    /// publish at once, so the arms react without waiting for the next chunk tick.
    pub fn on_prompt(&mut self, p: &Prompt) -> (PromptOutcome, Option<ActionChunk>) {
        let Some((t, q)) = self.newest.clone() else {
            return (
                PromptOutcome::Ignored("no Proprio from rt-core yet".into()),
                None,
            );
        };
        let outcome = match p.kind {
            PromptKind::Reset => {
                self.classes.remove(&p.class_id);
                let before = self.targets.selected();
                self.targets.on_prompt(p);
                self.expert.on_reset(&self.scene, t, &q);
                if self.targets.mode() == TargetMode::Queue && self.targets.selected() != before {
                    // The reset cancelled the current target: on to the next one from here.
                    self.start_selected(t, &q);
                }
                PromptOutcome::Reset(p.class_id)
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
                    });
                let Some((x, y)) = point else {
                    return (PromptOutcome::Ignored("no positive point".into()), None);
                };
                let head = self.renderer.head();
                self.frames_rendered += 1;
                let instance = self
                    .renderer
                    .render(&mut self.scene, head)
                    .id_at(x, y)
                    .unwrap_or(0);
                let planned = match self.targets.mode() {
                    TargetMode::Last => self.expert.on_prompt(&self.scene, instance, t, &q),
                    TargetMode::Queue => Expert::check_target(&self.scene, instance),
                };
                if let Err(e) = planned {
                    self.last_error = e.to_string();
                    return (PromptOutcome::Ignored(e.to_string()), None);
                }
                self.classes.insert(p.class_id, instance);
                self.targets.on_prompt(p);
                let front = self.targets.selected() == Some(p.class_id);
                if self.targets.mode() == TargetMode::Queue {
                    if !front {
                        let ahead = 1 + self
                            .targets
                            .queued()
                            .iter()
                            .take_while(|&&c| c != p.class_id)
                            .count();
                        return (
                            PromptOutcome::Queued {
                                class: p.class_id,
                                instance,
                                ahead,
                            },
                            None,
                        );
                    }
                    // The queue's front: a new first target, or the driving class clicked
                    // onto another object.
                    if !self.start_selected(t, &q) {
                        return (PromptOutcome::Ignored(self.last_error.clone()), None);
                    }
                }
                PromptOutcome::Target {
                    class: p.class_id,
                    instance,
                }
            }
        };
        (outcome, Some(self.chunk(t)))
    }

    /// Starts the expert on the selected class's object at tick `t` (arms at `q`). A class
    /// whose object cannot be picked any more (already sorted, say) leaves the queue, and the
    /// next one is tried. Returns whether the expert started on one.
    fn start_selected(&mut self, t: u64, q: &[f64]) -> bool {
        while let Some(c) = self.targets.selected() {
            let Some(&instance) = self.classes.get(&c) else {
                self.targets.remove(c);
                continue;
            };
            match self.expert.on_prompt(&self.scene, instance, t, q) {
                Ok(()) => {
                    self.queue_events
                        .push(format!("target class={c} object={instance}"));
                    return true;
                }
                Err(e) => {
                    self.last_error = e.to_string();
                    self.queue_events.push(format!(
                        "target_skipped class={c} object={instance} why={e}"
                    ));
                    self.targets.remove(c);
                }
            }
        }
        false
    }

    /// Lines about the target queue since the last call (`target class=C object=I` when the
    /// expert starts on a class, `target_done class=C why=W next=N`, `target_skipped ...`).
    pub fn take_queue_events(&mut self) -> Vec<String> {
        std::mem::take(&mut self.queue_events)
    }

    /// The class driving the expert, and the classes queued after it.
    pub fn targets(&self) -> (Option<u8>, Vec<u8>) {
        (self.targets.selected(), self.targets.queued())
    }

    /// Names of the cameras, in order.
    pub fn camera_names(&self) -> Vec<String> {
        self.scene.cameras.iter().map(|c| c.name.clone()).collect()
    }

    /// The prompted classes and their instances.
    pub fn classes(&self) -> &BTreeMap<u8, u16> {
        &self.classes
    }

    /// Counts `n` frames rendered elsewhere (for WorkerHealth).
    pub fn count_frames(&mut self, n: u64) {
        self.frames_rendered += n;
    }

    /// Renders camera `c` and returns its Image (rgb8) stamped `stamp`.
    pub fn image(&mut self, c: usize, stamp: Time) -> Image {
        self.frames_rendered += 1;
        self.renderer.image(&mut self.scene, c, stamp)
    }

    /// The ground-truth masks of every prompted class on the newest head frame (render it with
    /// [`SimService::image`] first), stamped like that frame.
    pub fn masks(&self, stamp: Time) -> Masks {
        self.renderer.masks(&self.scene, &self.classes, stamp)
    }

    /// The WorkerHealth report: labelled as the scripted expert with simulator masks.
    pub fn health(&self) -> WorkerHealth {
        WorkerHealth {
            header: Header::new(Time::now(), "vca-sim-scene"),
            role: WorkerRole::Both,
            tracker_model_id: MASK_SOURCE.into(),
            policy_model_id: MODEL_ID.into(),
            device: "cpu (simulator)".into(),
            tracker_latency: LatencyStats::default(),
            policy_latency: LatencyStats::default(),
            frames_received: self.frames_rendered,
            frames_dropped: 0,
            chunks_published: self.chunks,
            input_skew_ms: 0.0,
            selected_class: self
                .targets
                .selected()
                .unwrap_or(vca_protocol::msg::NO_CLASS),
            fallback: "scripted expert; masks: simulator ground truth".into(),
            last_error: self.last_error.clone(),
            queued_classes: self.targets.queued(),
        }
    }

    /// Scene events since the last call, each with a one-line description for logs (whether
    /// a released object landed at its goal included).
    pub fn take_events(&mut self) -> Vec<(SceneEvent, String)> {
        let kind = self.expert.task();
        std::mem::take(&mut self.events)
            .into_iter()
            .map(|e| {
                let line = match e {
                    SceneEvent::Grasped { arm, object } => {
                        format!("grasped object={object} arm={arm}")
                    }
                    SceneEvent::HandedOver { from, to, object } => {
                        format!("handed_over object={object} from={from} to={to}")
                    }
                    SceneEvent::Released { arm, object, place } => {
                        let at = match place {
                            Place::InBin(b) => format!("bin={}", b),
                            Place::OnRod => "rod".into(),
                            Place::Table => "table".into(),
                            Place::Held(a) => format!("arm={a}"),
                        };
                        format!(
                            "released object={object} arm={arm} place={at} at_goal={}",
                            task::at_goal(kind, &self.scene, object)
                        )
                    }
                };
                (e, line)
            })
            .collect()
    }

    /// Seconds since the service started.
    pub fn uptime_s(&self) -> f64 {
        self.started.elapsed().as_secs_f64()
    }
}
