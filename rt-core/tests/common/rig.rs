//! Two simulated arms (14 CiA 402 drives on two UDP CAN buses, each polled on its own thread
//! and reachable for fault injection) under a [`Controller`] built from a robot config the way
//! `vca-rt` builds it ([`vca_rt_core::assemble`]), cycled by the test at the servo period.

use std::net::SocketAddr;
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{Sender, channel};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use vca_hw_drivers::can::{CanTransport, Clock, MonotonicClock, UdpEndpoint, UdpHub};
use vca_hw_drivers::canopen::{BusMaster, NodeId};
use vca_protocol::msg::{ActionChunk, CommandKind};
use vca_robot::config::RobotConfig;
use vca_robot::kinematics::ArmKinematics;
use vca_rt_core::assemble;
use vca_rt_core::controller::Controller;
use vca_rt_core::handoff::{self, BusEnds};
use vca_rt_core::servo_loop::Cycle;
use vca_rt_core::snapshot::ServoSnapshot;
use vca_sim_mock::{SimBus, SimDrive, SimDriveConfig};

use super::sim_arm::any;

/// Something to do to one arm's simulated drives, on their thread.
pub type Job = Box<dyn FnOnce(&mut SimBus<UdpEndpoint>) + Send>;

/// The example robot with the simulated drives' scales and limits (4096-count encoders, 100:1,
/// joints within +-3 rad at 1.5 rad/s and 15 rad/s^2; grippers 0..10,000 counts), its buses on
/// `hubs`, both arms' home `home` (6 joints, gripper), and `extra` TOML appended (sections).
pub fn sim_config(hubs: [SocketAddr; 2], zenoh_port: u16, home: &[f64; 7], extra: &str) -> String {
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
    let home: Vec<String> = home.iter().map(|v| format!("{v:?}")).collect();
    for arm in ["left", "right"] {
        c += &format!(
            "[[arm]]\nname = \"{arm}\"\nbus = \"{arm}\"\nbase_link = \"{arm}_base_link\"\n\
             tip_link = \"{arm}_tool0\"\nhome = [{}]\n",
            home.join(", ")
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
    c + extra
}

/// Seven drives (6 joints at 0 rad, gripper on node 7) behind a new hub, polled on a thread
/// until `stop`; jobs sent on the returned channel run on that thread between polls.
pub fn controllable_arm(stop: Arc<AtomicBool>) -> (UdpHub, Sender<Job>, JoinHandle<()>) {
    let hub = UdpHub::bind(any()).unwrap();
    let ep = UdpEndpoint::connect(any(), hub.local_addr()).unwrap();
    let (tx, rx) = channel::<Job>();
    let t = std::thread::spawn(move || {
        let drives = (1..=7u8)
            .map(|n| {
                let node = NodeId::new(n).unwrap();
                SimDrive::new(if n == 7 {
                    SimDriveConfig::gripper(node)
                } else {
                    SimDriveConfig::joint(node, 0.0)
                })
            })
            .collect();
        let mut bus = SimBus::new(Arc::new(MonotonicClock::new()), drives, vec![ep]);
        while !stop.load(Ordering::Relaxed) {
            while let Ok(job) = rx.try_recv() {
                job(&mut bus);
            }
            bus.wait_and_poll(Duration::from_micros(200)).unwrap();
        }
    });
    (hub, tx, t)
}

/// The two-arm rig.
pub struct Rig {
    /// The controller under test.
    pub ctl: Controller<Box<dyn CanTransport + Send>>,
    /// The bus side's ends of the hand-off.
    pub ends: BusEnds,
    /// The config it was built from.
    pub cfg: RobotConfig,
    /// Each arm's kinematics.
    pub kin: Vec<ArmKinematics>,
    /// The newest snapshot.
    pub last: Option<ServoSnapshot>,
    /// Every snapshot so far.
    pub snapshots: Vec<ServoSnapshot>,
    /// Allocator calls made inside `cycle` so far (0 unless the test installs the counter).
    pub allocations: u64,
    /// Next servo tick.
    pub tick: u64,
    /// Operator heartbeats and ml-worker health are sent while this is set.
    pub alive: bool,
    jobs: [Sender<Job>; 2],
    stop: Arc<AtomicBool>,
    threads: Vec<JoinHandle<()>>,
    _hubs: [UdpHub; 2],
}

impl Rig {
    /// Both arms homed to `home`, with `extra` config sections; the drives started.
    pub fn new(home: &[f64; 7], extra: &str) -> Rig {
        Self::new_with(home, extra, |c| c)
    }

    /// As [`Rig::new`], with `f` applied to the controller before the first cycle.
    pub fn new_with(
        home: &[f64; 7],
        extra: &str,
        f: impl FnOnce(
            Controller<Box<dyn CanTransport + Send>>,
        ) -> Controller<Box<dyn CanTransport + Send>>,
    ) -> Rig {
        let stop = Arc::new(AtomicBool::new(false));
        let (h0, j0, t0) = controllable_arm(stop.clone());
        let (h1, j1, t1) = controllable_arm(stop.clone());
        // Feedback and heartbeat watchdogs with room for a loaded test machine (this thread
        // paces the cycles with sleeps), unless the test sets its own.
        let mut extra = extra.to_string();
        if !extra.contains("[watchdogs]") {
            extra += "[watchdogs]\ndrive_feedback_ms = 100\ndrive_heartbeat_ms = 300\n";
        }
        let text = sim_config([h0.local_addr(), h1.local_addr()], 7447, home, &extra);
        let cfg = RobotConfig::parse(&text, Path::new("rig.toml")).unwrap();
        let kin: Vec<ArmKinematics> = cfg
            .arms
            .iter()
            .map(|a| ArmKinematics::from_config(&cfg, a).unwrap())
            .collect();
        let clock: Arc<dyn Clock> = Arc::new(MonotonicClock::new());
        let mut masters = Vec::new();
        for (bus, hub) in cfg.buses.iter().zip([&h0, &h1]) {
            let ep: Box<dyn CanTransport + Send> =
                Box::new(UdpEndpoint::connect(any(), hub.local_addr()).unwrap());
            let axes = assemble::bus_axes(&cfg, &bus.name).unwrap();
            let mut m =
                BusMaster::new(ep, clock.clone(), assemble::master_config(&cfg), &axes).unwrap();
            m.run_startup(Duration::from_secs(10)).unwrap();
            masters.push(m);
        }
        let positions: Vec<f64> = masters
            .iter()
            .flat_map(|m| m.axes().iter().map(|a| a.feedback().position))
            .collect();
        let task_space = assemble::task_space(&cfg, &kin).unwrap();
        let initial = assemble::initial_command(task_space.as_ref(), &positions);
        let (handoff, ends) = handoff::handoff(clock.clone());
        let mut ctl = Controller::new(
            masters,
            assemble::executor(&cfg, &initial),
            assemble::limiter(&cfg).unwrap(),
            assemble::supervision(&cfg, &kin).unwrap(),
            cfg.substeps(),
            1_000_000_000 / u64::from(cfg.rates.servo_hz),
            handoff,
        );
        if let Some(ts) = task_space {
            ctl = ctl.with_task_space(ts);
        }
        let ctl = f(ctl);
        Rig {
            ctl,
            ends,
            cfg,
            kin,
            last: None,
            snapshots: Vec::new(),
            allocations: 0,
            tick: 0,
            alive: true,
            jobs: [j0, j1],
            stop,
            threads: vec![t0, t1],
            _hubs: [h0, h1],
        }
    }

    /// Runs `job` on arm `arm`'s drive thread.
    pub fn sim(&self, arm: usize, job: impl FnOnce(&mut SimBus<UdpEndpoint>) + Send + 'static) {
        self.jobs[arm].send(Box::new(job)).unwrap();
    }

    /// Sends an operator command (taken at the next cycle).
    pub fn command(&self, c: CommandKind) {
        self.ends.commands.try_send(c).unwrap();
    }

    /// Sends a chunk (taken at the next cycle).
    pub fn chunk(&self, c: ActionChunk) {
        self.ends.chunks.try_send(Box::new(c)).unwrap();
    }

    /// One servo cycle at the servo period (4 ms), with heartbeats while `alive`.
    pub fn cycle(&mut self) {
        let t = Instant::now();
        if self.alive {
            if self.tick % 25 == 0 {
                let _ = self.ends.commands.try_send(CommandKind::Heartbeat);
            }
            self.ends.worker.mark();
        }
        let before = vca_test_support::allocator_calls();
        assert!(self.ctl.cycle(self.tick, 0));
        self.allocations += vca_test_support::allocator_calls() - before;
        self.tick += 1;
        while let Ok(s) = self.ends.snapshots.try_recv() {
            self.last = Some(s);
            self.snapshots.push(s);
        }
        while self.ends.chunks_back.try_recv().is_ok() {}
        if let Some(rest) = Duration::from_millis(4).checked_sub(t.elapsed()) {
            std::thread::sleep(rest);
        }
    }

    /// Cycles until a snapshot satisfies `pred` (panics naming `what` after `max` cycles).
    pub fn until(
        &mut self,
        what: &str,
        max: u64,
        pred: impl Fn(&ServoSnapshot) -> bool,
    ) -> ServoSnapshot {
        for _ in 0..max {
            self.cycle();
            if let Some(s) = self.last.filter(|s| pred(s)) {
                return s;
            }
        }
        panic!(
            "{what}: not within {max} cycles; last {:?}",
            self.last.map(|s| (s.state, s.estop))
        );
    }

    /// Cycles `n` times.
    pub fn run(&mut self, n: u64) {
        for _ in 0..n {
            self.cycle();
        }
    }

    /// Enables the drives and waits for the start-up homing to end in Idle.
    pub fn enable_and_home(&mut self) {
        use vca_protocol::msg::RtState;
        self.until("Disabled", 250, |s| s.state == RtState::Disabled);
        self.command(CommandKind::Enable);
        self.until("Homing", 500, |s| s.state == RtState::Homing);
        self.until("Idle after homing", 3000, |s| s.state == RtState::Idle);
    }
}

impl Drop for Rig {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}
