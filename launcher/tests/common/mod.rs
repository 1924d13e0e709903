//! Helpers of the cross-process tests and benchmarks: `config/sim.toml` on free ports, the
//! scene `vca-sim-scene` builds, and [`SimRig`]: the simulated drives, `vca-rt` and
//! `vca-sim-scene` as separate processes with this process as the operator on the bus (Enable,
//! heartbeats, prompts), reading rt-core's Proprio, Action and RtStatus and the scene's events.
//! Needs the sibling binaries (`vca-rt`, `vca-sim-drives`, `vca-sim-scene`) built beside `vca`,
//! as a workspace test run does.

#![allow(dead_code, unreachable_pub)]

pub mod bad;

use std::collections::VecDeque;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{Receiver, channel};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use vca_bus::{Bus, BusConfig, Publisher, topics};
use vca_protocol::msg::{
    Action, CommandKind, Header, OperatorCommand, Prompt, PromptKind, PromptPoint, Proprio,
    RtState, RtStatus, Time,
};
use vca_robot::config::RobotConfig;
use vca_sim_scene::scene::Scene;
use vca_sim_scene::task::{self, TaskKind, TaskSpec, Variant};

/// The workspace root.
pub fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap()
}

pub use vca_test_support::sim_config::{sim_config, sim_config_as_shipped};

/// The folder of the binaries under test: `VCA_BIN_DIR` if set (e.g. `$CARGO_TARGET_DIR/release`
/// for a measurement of release builds from a debug-built benchmark), else the one of `vca`
/// (the same target folder and profile as this test).
pub fn bin_dir() -> PathBuf {
    match std::env::var_os("VCA_BIN_DIR") {
        Some(d) => PathBuf::from(d),
        None => Path::new(env!("CARGO_BIN_EXE_vca"))
            .parent()
            .unwrap()
            .to_path_buf(),
    }
}

/// `vca` (see [`bin_dir`]).
pub fn vca_exe() -> PathBuf {
    bin_dir().join("vca")
}

/// A binary beside `vca` (see [`bin_dir`]).
pub fn sibling(name: &str) -> PathBuf {
    bin_dir().join(name)
}

/// Fails clearly when a sibling binary is not built.
pub fn siblings_built(names: &[&str]) {
    for name in names {
        let path = sibling(name);
        assert!(
            path.exists(),
            "{name} is not built at {}: run the workspace's tests (scripts/test), or build it \
             with the same profile",
            path.display()
        );
    }
}

/// The block-sorting scene `vca-sim-scene --seed seed` builds, at the home pose.
pub fn scene_for(config: &Path, seed: u64) -> Scene {
    let cfg = RobotConfig::load(config).unwrap();
    let mut scene = Scene::from_config(&cfg).unwrap();
    let spec = TaskSpec {
        kind: TaskKind::BlockSorting,
        variant: Variant::Basic,
        seed,
    };
    task::populate(&mut scene, &spec);
    scene
}

/// Whether block `id` of `scene` needs a handover (its bin is on the other arm's side).
pub fn needs_handover(scene: &Scene, id: u16) -> bool {
    let o = &scene.objects[scene.object_index(id).unwrap()];
    let bin = scene
        .bins
        .iter()
        .find(|b| b.color == o.color.bin_class())
        .unwrap();
    task::arm_on_side(scene, o.center().y) != task::arm_on_side(scene, bin.center[1])
}

/// The head-camera pixel to click for object `id` of `scene`.
pub fn click_point(scene: &mut Scene, id: u16) -> (f32, f32) {
    let mut frame = vca_sim_scene::Frame::new(1, 1);
    let head = scene.camera_index("head").unwrap();
    scene.render(head, &mut frame);
    frame.click_point(id).unwrap()
}

/// A click prompt for class 0 at head-camera pixel (x, y), as the console sends it.
pub fn click(seq: u64, x: f32, y: f32) -> Prompt {
    Prompt {
        header: Header::new(Time::now(), "head"),
        seq,
        class_id: 0,
        kind: PromptKind::Points,
        points: vec![PromptPoint {
            x,
            y,
            positive: true,
        }],
        box_xyxy: [0.0; 4],
    }
}

/// A reset prompt for class 0.
pub fn reset(seq: u64) -> Prompt {
    Prompt {
        header: Header::new(Time::now(), "head"),
        seq,
        class_id: 0,
        kind: PromptKind::Reset,
        ..Prompt::default()
    }
}

/// A child process stopped (SIGTERM, then SIGKILL) when dropped.
pub struct Proc {
    pub name: &'static str,
    pub child: Child,
}

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = Command::new("kill")
            .arg(self.child.id().to_string())
            .status();
        let deadline = Instant::now() + Duration::from_secs(3);
        while Instant::now() < deadline {
            if let Ok(Some(_)) = self.child.try_wait() {
                return;
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Starts `cmd` with stdout piped and waits for its `ready` line; the later lines go to the
/// returned channel.
fn start_ready(name: &'static str, cmd: &mut Command) -> (Proc, Receiver<String>) {
    let mut child = cmd
        .stdout(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("starting {name}: {e}"));
    let mut lines = BufReader::new(child.stdout.take().unwrap()).lines();
    let p = Proc { name, child };
    loop {
        match lines.next() {
            Some(Ok(l)) if l == "ready" => break,
            Some(Ok(_)) => continue,
            _ => panic!("{name} ended before it was ready"),
        }
    }
    let (tx, rx) = channel();
    std::thread::spawn(move || {
        for line in lines.map_while(Result::ok) {
            if tx.send(line).is_err() {
                break;
            }
        }
    });
    (p, rx)
}

/// What the rig's receiving threads saw last.
#[derive(Default)]
pub struct Seen {
    /// The newest Proprio.
    pub proprio: Option<Proprio>,
    /// The newest RtStatus.
    pub status: Option<RtStatus>,
    /// Servo-loop overruns summed over every RtStatus window received.
    pub overruns: u64,
    /// RtStatus messages received.
    pub statuses: u64,
    /// The newest Actions (what rt-core commanded per policy tick), newest last, with their
    /// stamps (ns since the epoch); at most 2,000.
    pub actions: VecDeque<(i64, Vec<f32>)>,
}

impl Seen {
    /// Whether the newest Proprio is within `tol` (rad, gripper strokes) of `home` on every axis
    /// and the last 10 commands (Actions) moved by less than 1e-5 (at rest).
    pub fn at_rest_home(&self, home: &[f64], tol: f64) -> bool {
        let at_home = self.proprio.as_ref().is_some_and(|p| {
            p.joint_positions.len() == home.len()
                && p.joint_positions
                    .iter()
                    .zip(home)
                    .all(|(q, h)| (q - h).abs() < tol)
        });
        let n = self.actions.len();
        at_home
            && n >= 10
            && self.actions.range(n - 10..).all(|(_, v)| {
                v.iter()
                    .zip(&self.actions[n - 1].1)
                    .all(|(a, b)| (a - b).abs() < 1e-5)
            })
    }
}

/// The simulated robot as separate processes, this process being the operator.
pub struct SimRig {
    /// The config (free ports).
    pub config: PathBuf,
    /// The scene vca-sim-scene built (at the home pose, as populated from the seed).
    pub scene: Scene,
    /// The home pose, per axis (arm by arm: joints, then the gripper).
    pub home: Vec<f64>,
    /// vca-sim-scene's event lines (`event grasped object=3 arm=0`, ...), the prefix removed.
    pub events: Receiver<String>,
    /// Every event line taken so far by [`SimRig::wait_event`] or [`SimRig::drain_events`].
    pub log: Vec<String>,
    /// What the receivers saw.
    pub seen: Arc<Mutex<Seen>>,
    prompts: Publisher<Prompt>,
    seq: u64,
    stop: Arc<AtomicBool>,
    threads: Vec<JoinHandle<()>>,
    bus: Option<Bus>,
    // Last: the processes stop after the bus is closed.
    processes: Vec<Proc>,
    _dir: tempfile::TempDir,
}

impl SimRig {
    /// Starts the drives of both arms, vca-rt and vca-sim-scene (`seed`, `fps` camera frames
    /// per second), enables rt-core and waits until it is homed and Idle.
    pub fn start(seed: u64, fps: f64) -> SimRig {
        Self::start_with(seed, fps, true)
    }

    /// [`SimRig::start`], with the drive watchdogs relaxed ([`sim_config`]) or as shipped
    /// ([`sim_config_as_shipped`]: the benchmarks).
    pub fn start_with(seed: u64, fps: f64, relaxed: bool) -> SimRig {
        siblings_built(&["vca-rt", "vca-sim-drives", "vca-sim-scene"]);
        let dir = tempfile::tempdir().unwrap();
        let config = if relaxed {
            sim_config(dir.path())
        } else {
            sim_config_as_shipped(dir.path())
        };
        let cfg = RobotConfig::load(&config).unwrap();
        let home: Vec<f64> = cfg.arms.iter().flat_map(|a| a.home.clone()).collect();
        let scene = scene_for(&config, seed);
        let mut processes = Vec::new();
        let text = std::fs::read_to_string(&config).unwrap();
        for (bus, line) in ["left", "right"].iter().zip(
            text.lines()
                .filter(|l| l.trim_start().starts_with("interface = \"udp:")),
        ) {
            let hub = line.split("udp:").nth(1).unwrap().trim_end_matches('"');
            let (p, _) = start_ready(
                "vca-sim-drives",
                Command::new(sibling("vca-sim-drives"))
                    .args(["--listen", hub, "--nodes", "1-7", "--bus", bus]),
            );
            processes.push(p);
        }
        processes.push(Proc {
            name: "vca-rt",
            child: Command::new(sibling("vca-rt"))
                .arg("--config")
                .arg(&config)
                .args(["--rt-priority", "0", "--no-mlock"])
                .stdout(Stdio::null())
                .spawn()
                .unwrap(),
        });
        let (scene_proc, lines) = start_ready(
            "vca-sim-scene",
            Command::new(sibling("vca-sim-scene"))
                .arg("--config")
                .arg(&config)
                .args(["--seed", &seed.to_string(), "--fps", &fps.to_string()]),
        );
        processes.push(scene_proc);
        let (etx, events) = channel();
        std::thread::spawn(move || {
            for l in lines {
                if let Some(e) = l.strip_prefix("event ")
                    && etx.send(e.to_owned()).is_err()
                {
                    break;
                }
            }
        });

        let mut bus_cfg = BusConfig::load(&config).unwrap();
        bus_cfg.zenoh.connect = std::mem::take(&mut bus_cfg.zenoh.listen);
        bus_cfg.zenoh.listen = vec!["tcp/127.0.0.1:0".into()];
        let bus = Bus::open_blocking(&bus_cfg).unwrap();
        let k = bus.keys().clone();
        let prompts = bus.publisher(topics::prompt(&k)).unwrap();
        let commands = bus.publisher(topics::command(&k)).unwrap();
        let proprio = bus.subscriber(topics::proprio(&k)).unwrap();
        let status = bus.subscriber(topics::status(&k)).unwrap();
        let action = bus.subscriber(topics::action(&k)).unwrap();
        let seen = Arc::new(Mutex::new(Seen::default()));
        let stop = Arc::new(AtomicBool::new(false));
        let mut threads = Vec::new();
        let tick = Duration::from_millis(100);
        {
            let (seen, stop) = (seen.clone(), stop.clone());
            threads.push(std::thread::spawn(move || {
                while !stop.load(Ordering::Relaxed) {
                    if let Ok(Some(p)) = proprio.recv_timeout(tick) {
                        seen.lock().unwrap().proprio = Some(p.msg);
                    }
                }
            }));
        }
        {
            let (seen, stop) = (seen.clone(), stop.clone());
            threads.push(std::thread::spawn(move || {
                while !stop.load(Ordering::Relaxed) {
                    if let Ok(Some(s)) = status.recv_timeout(tick) {
                        let mut seen = seen.lock().unwrap();
                        seen.overruns += s.msg.loop_stats.overruns;
                        seen.statuses += 1;
                        seen.status = Some(s.msg);
                    }
                }
            }));
        }
        {
            let (seen, stop) = (seen.clone(), stop.clone());
            threads.push(std::thread::spawn(move || {
                while !stop.load(Ordering::Relaxed) {
                    if let Ok(Some(a)) = action.recv_timeout(tick) {
                        let Action { header, values, .. } = a.msg;
                        let mut seen = seen.lock().unwrap();
                        seen.actions.push_back((header.stamp.as_nanos(), values));
                        if seen.actions.len() > 2000 {
                            seen.actions.pop_front();
                        }
                    }
                }
            }));
        }
        {
            // The operator: Enable until rt-core is Idle (homed), heartbeats every 200 ms.
            let (seen, stop) = (seen.clone(), stop.clone());
            threads.push(std::thread::spawn(move || {
                let mut seq = 0;
                while !stop.load(Ordering::Relaxed) {
                    seq += 1;
                    let enabled = seen.lock().unwrap().status.as_ref().is_some_and(|s| {
                        matches!(
                            s.state,
                            RtState::Idle | RtState::Executing | RtState::Starved
                        )
                    });
                    let _ = commands.put_blocking(&OperatorCommand {
                        header: Header::new(Time::now(), "test-operator"),
                        seq,
                        operator_id: "test-operator".into(),
                        command: if enabled {
                            CommandKind::Heartbeat
                        } else {
                            CommandKind::Enable
                        },
                        ..OperatorCommand::default()
                    });
                    std::thread::sleep(Duration::from_millis(200));
                }
            }));
        }
        let mut rig = SimRig {
            config,
            scene,
            home,
            events,
            log: Vec::new(),
            seen,
            prompts,
            seq: 0,
            stop,
            threads,
            bus: Some(bus),
            processes,
            _dir: dir,
        };
        rig.wait_for(
            Duration::from_secs(60),
            "rt-core enabled and homed (Idle)",
            |s| s.status.as_ref().is_some_and(|s| s.state == RtState::Idle),
        );
        rig
    }

    /// Waits until `pred` holds for what was seen, at most `timeout`; panics (with `what`)
    /// otherwise. Checks that every process is still running.
    pub fn wait_for(&mut self, timeout: Duration, what: &str, pred: impl Fn(&Seen) -> bool) {
        let deadline = Instant::now() + timeout;
        loop {
            if pred(&self.seen.lock().unwrap()) {
                return;
            }
            self.check_alive();
            if Instant::now() >= deadline {
                let status = self.seen.lock().unwrap().status.clone().map(|s| {
                    (
                        s.state,
                        s.estop_source,
                        s.estop_reason,
                        s.arm_distance_holds,
                        s.workspace_holds,
                    )
                });
                panic!(
                    "not within {timeout:?}: {what}; rt-core (state, e-stop, reason, arm-distance \
                     holds, workspace holds): {status:?}; events: {:?}",
                    self.log
                );
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    /// Panics if a child process has exited.
    pub fn check_alive(&mut self) {
        for p in &mut self.processes {
            if let Ok(Some(st)) = p.child.try_wait() {
                panic!("{} exited ({st})", p.name);
            }
        }
    }

    /// Publishes `prompt` (after waiting for vca-sim-scene to subscribe).
    pub fn send(&mut self, prompt: &Prompt) {
        assert!(
            pollster_wait(&self.prompts, Duration::from_secs(20)),
            "nobody subscribes to prompts (vca-sim-scene not linked?)"
        );
        self.prompts.put_blocking(prompt).unwrap();
    }

    /// Clicks object `id`'s pixel in the head camera (class 0), returns the prompt's send time
    /// (ns since the epoch).
    pub fn click_object(&mut self, id: u16) -> i64 {
        let (x, y) = click_point(&mut self.scene, id);
        self.seq += 1;
        let p = click(self.seq, x, y);
        let t = p.header.stamp.as_nanos();
        self.send(&p);
        t
    }

    /// Resets class 0.
    pub fn reset(&mut self) {
        self.seq += 1;
        let p = reset(self.seq);
        self.send(&p);
    }

    /// The next event line matching `pred` within `timeout` (earlier lines are logged), or
    /// `None`.
    pub fn wait_event(&mut self, timeout: Duration, pred: impl Fn(&str) -> bool) -> Option<String> {
        let deadline = Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return None;
            }
            match self
                .events
                .recv_timeout(left.min(Duration::from_millis(200)))
            {
                Ok(l) => {
                    self.log.push(l.clone());
                    if pred(&l) {
                        return Some(l);
                    }
                }
                Err(_) => self.check_alive(),
            }
        }
    }

    /// Takes every queued event line into the log; returns them.
    pub fn drain_events(&mut self) -> Vec<String> {
        let new: Vec<String> = self.events.try_iter().collect();
        self.log.extend(new.iter().cloned());
        new
    }

    /// The newest commanded positions (Action values), if any.
    pub fn command(&self) -> Option<Vec<f32>> {
        self.seen
            .lock()
            .unwrap()
            .actions
            .back()
            .map(|a| a.1.clone())
    }

    /// The stamp (ns) of the first Action stamped after `after_ns` whose values differ from
    /// `base` by more than `threshold` (rad, gripper strokes) on some axis, if one arrived.
    pub fn first_motion_after(&self, after_ns: i64, base: &[f32], threshold: f32) -> Option<i64> {
        self.seen
            .lock()
            .unwrap()
            .actions
            .iter()
            .filter(|(t, _)| *t > after_ns)
            .find(|(_, v)| v.iter().zip(base).any(|(a, b)| (a - b).abs() > threshold))
            .map(|(t, _)| *t)
    }

    /// Largest |measured - home| over the axes of the newest Proprio, rad.
    pub fn distance_from_home(&self) -> f64 {
        let seen = self.seen.lock().unwrap();
        let p = seen.proprio.as_ref().expect("a Proprio");
        p.joint_positions
            .iter()
            .zip(&self.home)
            .map(|(q, h)| (q - h).abs())
            .fold(0.0, f64::max)
    }

    /// The newest RtStatus.
    pub fn status(&self) -> RtStatus {
        self.seen
            .lock()
            .unwrap()
            .status
            .clone()
            .expect("an RtStatus")
    }

    /// PIDs of the child processes, with their names.
    pub fn pids(&self) -> Vec<(&'static str, u32)> {
        self.processes
            .iter()
            .map(|p| (p.name, p.child.id()))
            .collect()
    }
}

/// Waits for a subscriber of `publisher` (blocking).
fn pollster_wait(publisher: &Publisher<Prompt>, timeout: Duration) -> bool {
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    rt.block_on(publisher.wait_for_subscribers(timeout))
        .unwrap_or(false)
}

impl Drop for SimRig {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
        drop(self.bus.take());
    }
}
