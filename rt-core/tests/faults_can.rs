//! Fault injection across processes, the CAN side (issue 11): `vca-rt` as one process, each
//! arm's seven CiA 402 drives in their own `vca-sim-drives` process, each arm's bus a UDP CAN
//! hub hosted here whose noise, corruption and bus state the test switches at run time (once the
//! drives are started: the faults are about the cyclic exchange, not the start-up's SDOs), this
//! test as the operator's console and the ml-worker on zenoh. Cases:
//! - frame loss of 1 % and 10 % while executing chunks;
//! - frames delayed 20 ms (1 % of the packets, then every packet);
//! - duplicated frames, CRC errors on the wire, damaged datagrams;
//! - the heartbeat of one drive lost while its feedback still flows;
//! - bus-off of one arm's bus for 2 s;
//! - a drive that never reaches operation enabled (start-up).
//!
//! The reaction the design gives (docs/reliability.md "Fault injection"): the servo loop's
//! feedback watchdog counts a drive lost after `ceil(drive_feedback_ms * servo_hz / 1000)`
//! consecutive cycles without both of its TPDOs inside the cycle (5 cycles: 20 ms at 250 Hz),
//! the masters' heartbeat consumers after `drive_heartbeat_ms`; either is
//! `EStop(FeedbackLost)`, a bus-off report `EStop(BusOff)`: a CiA 402 quick stop of both arms,
//! latched until a ClearFault once the cause is gone (a lost drive's bus re-runs its start-up).
//!
//! Throughout every case, every commanded Action rt-core publishes is finite, inside the joint
//! range and moves at most one policy tick's worth of the speed limit per tick, and every servo
//! target on the CAN buses (RPDO1 of the joints, read by a monitor endpoint on each hub) is
//! inside the joint range and moves at most one servo cycle's worth per SYNC (with slack for
//! frames the noise drops, duplicates or delays). Each case prints `FAULT|` rows for
//! `scripts/faults`.

mod common;
use common::cross::{
    Commanded, Console, DrivesProcess, Killed, POSITION_MAX, free_port, max_step, next,
    watch_commands,
};

use std::io::Read;
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use vca_hw_drivers::can::{CanTransport, HubCorruption, HubNoise, HubStats, UdpEndpoint, UdpHub};
use vca_hw_drivers::canopen::pdo;
use vca_protocol::msg::*;

/// Both arms' home: the shoulders panned by 0.3 rad, the rest at 0 where the drives start.
const HOME: [f64; 7] = [0.3, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0];
/// Joint range and speed limit of the rig's joints (common::rig::sim_config): rad, rad/s.
const JOINT_VELOCITY_MAX: f64 = 1.5;
/// The joints' encoder counts per rad (4096 counts, 100:1).
const COUNTS_PER_RAD: f64 = 4096.0 * 100.0 / std::f64::consts::TAU;
const SERVO_HZ: f64 = 250.0;

/// The rig's config: the arms on a pedestal over the table, the given drive feedback
/// watchdog (the design's 20 ms, or relaxed where the case is not about it); the drive
/// heartbeat consumer (design 100 ms), the ml-worker and operator watchdogs relaxed (no case
/// is about their timeout; a process stalled for 100 ms on the loaded 2-core machine trips the
/// 100 ms heartbeat consumer without any CAN fault).
fn extra(drive_feedback_ms: u32) -> String {
    format!(
        "[safety]\ntable_z = -0.6\nworkspace_min = [-1.2, -1.2, -0.7]\n\
         [watchdogs]\nworker_heartbeat_ms = 2000\noperator_heartbeat_ms = 2000\n\
         drive_feedback_ms = {drive_feedback_ms}\ndrive_heartbeat_ms = 500\n"
    )
}

/// `vca-sim-drives` (built by the helper only when missing): it must know `--never-enable`
/// (`scripts/faults` builds it first; by hand: `cargo build -p vca-sim-mock --bin
/// vca-sim-drives`). Building it from here would rebuild under this test's environment.
fn fresh_sim_drives() {
    let out = Command::new(common::cross::sim_drives_exe())
        .arg("--help")
        .output()
        .unwrap();
    assert!(
        String::from_utf8_lossy(&out.stdout).contains("never-enable"),
        "{} is older than its source: cargo build -p vca-sim-mock --bin vca-sim-drives",
        common::cross::sim_drives_exe().display()
    );
}

/// What a monitor endpoint on one hub saw: the joints' servo targets (RPDO1) and the datagrams
/// its parser rejected.
#[derive(Default, Debug)]
struct ServoTargets {
    targets: u64,
    /// Largest distance of a joint's target from its first one, counts.
    max_travel: i64,
    syncs: u64,
    violations: Vec<String>,
    malformed_packets: u64,
    /// Target pairs not step-checked: the monitor's own socket lost datagrams between them
    /// (a sequence gap: the kernel dropped them while this thread was not scheduled).
    unchecked: u64,
}

/// A monitor endpoint on `hub`: every RPDO1 target of the joints (nodes 1..=6) inside the
/// joint range and at most one servo cycle's worth of the joint speed limit per SYNC seen since
/// that node's previous target, plus 10 cycles' slack (the noise drops, duplicates and delays
/// frames, a delayed target arrives after newer ones).
fn watch_servo(hub: &UdpHub, stop: Arc<AtomicBool>) -> JoinHandle<ServoTargets> {
    let mut ep = UdpEndpoint::connect("127.0.0.1:0".parse().unwrap(), hub.local_addr()).unwrap();
    std::thread::spawn(move || {
        let mut out = ServoTargets::default();
        let mut last: [Option<(u64, i32, u64)>; 7] = [None; 7];
        let mut first: [Option<i32>; 7] = [None; 7];
        let range = (POSITION_MAX * COUNTS_PER_RAD).ceil() as i64;
        let step = JOINT_VELOCITY_MAX / SERVO_HZ * COUNTS_PER_RAD * 1.5;
        while !stop.load(Ordering::Relaxed) {
            let Ok(Some(r)) = ep.recv(Duration::from_millis(100)) else {
                continue;
            };
            let id = r.frame.id().as_raw();
            if id == 0x080 {
                out.syncs += 1;
                continue;
            }
            if !(0x201..=0x206).contains(&id) {
                continue;
            }
            let node = (id - 0x200) as usize;
            let Some((_, target)) = pdo::decode_rpdo1(r.frame.data()) else {
                out.violations
                    .push(format!("node {node}: RPDO1 {:?}", r.frame));
                continue;
            };
            out.targets += 1;
            if i64::from(target).abs() > range {
                out.violations
                    .push(format!("node {node}: target {target} counts out of range"));
            }
            let gaps = ep.stats().lost_packets;
            if let Some((_, _, g)) = last[node].filter(|l| l.2 != gaps) {
                let _ = g;
                out.unchecked += 1;
            } else if let Some((s, t, _)) = last[node] {
                let cycles = out.syncs.saturating_sub(s) as f64 + 10.0;
                let moved = f64::from((target - t).abs());
                if moved > step * cycles {
                    out.violations.push(format!(
                        "node {node}: target {t} -> {target} counts over {} SYNCs",
                        out.syncs - s
                    ));
                }
            }
            last[node] = Some((out.syncs, target, gaps));
            let f = *first[node].get_or_insert(target);
            out.max_travel = out.max_travel.max((i64::from(target) - i64::from(f)).abs());
        }
        out.malformed_packets = ep.stats().malformed_packets;
        out
    })
}

/// Two arms on two hubs, their drives, `vca-rt` (its log captured), the console and the
/// ml-worker's policy, and the limit watchers.
struct Rig {
    c: Console,
    hubs: Vec<UdpHub>,
    drives: Vec<DrivesProcess>,
    _rt: Killed,
    _log: LogOnPanic,
    _dir: tempfile::TempDir,
    stop: Arc<AtomicBool>,
    actions: Option<JoinHandle<Commanded>>,
    servo: Vec<JoinHandle<ServoTargets>>,
    policy_on: Arc<AtomicBool>,
    sent: Arc<AtomicU64>,
    policy_task: Option<tokio::task::JoinHandle<()>>,
}

/// Starts everything; `vca-rt` reaches `Disabled` (its start-up done) before this returns.
async fn start(drive_feedback_ms: u32) -> Rig {
    fresh_sim_drives();
    let hubs: Vec<UdpHub> = (0..2)
        .map(|_| UdpHub::bind(common::sim_arm::any()).unwrap())
        .collect();
    let drives = vec![
        DrivesProcess::start(hubs[0].local_addr(), "left"),
        DrivesProcess::start(hubs[1].local_addr(), "right"),
    ];
    let port = free_port();
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("robot.toml");
    let text = common::rig::sim_config(
        [hubs[0].local_addr(), hubs[1].local_addr()],
        port,
        &HOME,
        &extra(drive_feedback_ms),
    );
    std::fs::write(&cfg, text).unwrap();
    let log = dir.path().join("vca-rt.log");
    let rt = spawn_vca_rt(&cfg, &log);
    let stop = Arc::new(AtomicBool::new(false));
    let servo = hubs.iter().map(|h| watch_servo(h, stop.clone())).collect();
    let c = Console::connect("sim_pair", port).await;
    let actions = Some(watch_commands(&c, stop.clone()));
    let r = Rig {
        c,
        hubs,
        drives,
        _rt: rt,
        _log: LogOnPanic(log),
        _dir: dir,
        stop,
        actions,
        servo,
        policy_on: Arc::new(AtomicBool::new(false)),
        sent: Arc::new(AtomicU64::new(0)),
        policy_task: None,
    };
    r.until("Disabled", 30, |s| s.state == RtState::Disabled)
        .await;
    r
}

/// Prints the end of vca-rt's log when the test fails (before its folder is removed).
struct LogOnPanic(PathBuf);

impl Drop for LogOnPanic {
    fn drop(&mut self) {
        if std::thread::panicking() {
            let text = std::fs::read_to_string(&self.0).unwrap_or_default();
            let lines: Vec<&str> = text.lines().collect();
            eprintln!("--- vca-rt log (last 60 lines) ---");
            for l in &lines[lines.len().saturating_sub(60)..] {
                eprintln!("{l}");
            }
        }
    }
}

fn spawn_vca_rt(cfg: &std::path::Path, log: &std::path::Path) -> Killed {
    let file = std::fs::File::create(log).unwrap();
    Killed(
        Command::new(env!("CARGO_BIN_EXE_vca-rt"))
            .arg("--config")
            .arg(cfg)
            .args(["--rt-priority", "0", "--no-mlock", "--duration-s", "90"])
            .env("RUST_LOG", "info")
            .env("NO_COLOR", "1")
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(file)
            .spawn()
            .unwrap(),
    )
}

/// The task: the left shoulder pan follows `home + 0.25 sin(w t)`, the right one
/// `home + 0.25 cos(w t)` (`w`: one turn in 3 s, `t` in policy ticks), so that one of them always
/// moves (at least 0.37 rad/s), the other joints stay home.
fn task(t: u64, j: usize) -> f32 {
    let home = HOME[j % 7];
    let phase = std::f64::consts::TAU * t as f64 / 150.0;
    match j {
        0 => (home + 0.25 * phase.sin()) as f32,
        7 => (home + 0.25 * phase.cos()) as f32,
        _ => home as f32,
    }
}

impl Rig {
    /// Drops the queued Proprio messages: a full subscriber queue (256) blocks the delivery of
    /// every other message to this process, RtStatus included.
    fn drain_proprio(&self) {
        while let Ok(Some(_)) = self.c.proprio.try_recv() {}
    }

    /// The next RtStatus that satisfies `pred`, within `secs` s (Proprio drained meanwhile).
    async fn until(&self, what: &str, secs: u64, pred: impl Fn(&RtStatus) -> bool) -> RtStatus {
        let deadline = Instant::now() + Duration::from_secs(secs);
        let mut last = None;
        loop {
            assert!(
                Instant::now() < deadline,
                "no RtStatus with {what}; the last: {last:?}"
            );
            self.drain_proprio();
            let s = next(&self.c.status, "RtStatus").await;
            if pred(&s) {
                return s;
            }
            last = Some((s.state, s.estop_source, s.estop_reason));
        }
    }

    /// The newest RtStatus (Proprio drained).
    async fn newest_status(&self) -> RtStatus {
        self.drain_proprio();
        self.c.newest_status().await
    }

    /// Enable (the first one homes), then the policy: a 50-action chunk of [`task`] every
    /// 100 ms from the newest Proprio's `t_obs`; returns once `Executing`.
    async fn enable_and_execute(&mut self) {
        self.c.command(CommandKind::Enable).await;
        self.until("Idle after homing", 30, |s| s.state == RtState::Idle)
            .await;
        if self.policy_task.is_none() {
            self.policy_task = Some(self.policy());
        }
        self.policy_on.store(true, Ordering::Relaxed);
        self.until("Executing", 15, |s| s.state == RtState::Executing)
            .await;
    }

    fn policy(&self) -> tokio::task::JoinHandle<()> {
        let k = self.c.bus.keys().clone();
        let proprio = self.c.bus.subscriber(vca_bus::topics::proprio(&k)).unwrap();
        let chunks = self.c.bus.publisher(vca_bus::topics::chunk(&k)).unwrap();
        let (on, sent) = (self.policy_on.clone(), self.sent.clone());
        tokio::spawn(async move {
            let mut seq = 0;
            loop {
                let mut t_obs = None;
                while let Ok(Some(p)) = proprio.try_recv() {
                    t_obs = Some(p.msg.t_obs);
                }
                if let (true, Some(t)) = (on.load(Ordering::Relaxed), t_obs) {
                    seq += 1;
                    let mut chunk = common::chunk(seq, t, 50, 14, task);
                    chunk.header = Header::new(Time::now(), "policy");
                    if chunks.put(&chunk).await.is_err() {
                        break;
                    }
                    sent.fetch_add(1, Ordering::Relaxed);
                }
                tokio::time::sleep(Duration::from_millis(100)).await;
            }
        })
    }

    /// Watches RtStatus for `d`: the states seen (in order, without repeats), the first e-stop
    /// source, and the last status.
    async fn observe(&self, d: Duration) -> Observed {
        let until = Instant::now() + d;
        let mut o = Observed::default();
        while Instant::now() < until {
            self.drain_proprio();
            let s = next(&self.c.status, "RtStatus").await;
            if o.states.last() != Some(&s.state) {
                o.states.push(s.state);
            }
            if s.state == RtState::EStop && o.estop.is_none() {
                o.estop = Some(s.estop_source);
                o.estop_after = Some(d - until.saturating_duration_since(Instant::now()));
            }
            o.last = Some(s);
        }
        o
    }

    /// The faster shoulder pan's largest speed over Proprio for `d`, rad/s.
    async fn pan_speed_over(&self, d: Duration) -> f64 {
        self.speed_over(d, &[0, 7]).await
    }

    /// The largest speed of the axes `axes` over Proprio for `d`, rad/s.
    async fn speed_over(&self, d: Duration, axes: &[usize]) -> f64 {
        while let Ok(Some(_)) = self.c.proprio.try_recv() {}
        let until = Instant::now() + d;
        let mut max = 0.0f64;
        while Instant::now() < until {
            let p = next(&self.c.proprio, "Proprio").await;
            for &i in axes {
                max = max.max(p.joint_velocities[i].abs());
            }
        }
        max
    }

    /// After an e-stop: the arms stand still (quick stop) within 2 s.
    async fn assert_quick_stopped(&self) -> f64 {
        self.assert_stopped(&[0, 7]).await
    }

    /// After an e-stop: the axes `axes` stand still within 2 s.
    async fn assert_stopped(&self, axes: &[usize]) -> f64 {
        let t = Instant::now();
        loop {
            let v = self.speed_over(Duration::from_millis(200), axes).await;
            if v < 0.01 {
                return v;
            }
            assert!(
                t.elapsed() < Duration::from_secs(2),
                "still moving: {v} rad/s"
            );
        }
    }

    /// ClearFault (repeated every 3 s while it does not take: a lost drive's bus re-runs its
    /// start-up first), then Enable, then executing again.
    async fn recover(&mut self) -> Duration {
        let t = Instant::now();
        let deadline = t + Duration::from_secs(25);
        'clear: loop {
            self.c.command(CommandKind::ClearFault).await;
            let again = Instant::now() + Duration::from_secs(3);
            while Instant::now() < again {
                self.drain_proprio();
                let s = next(&self.c.status, "RtStatus").await;
                if s.state == RtState::Disabled {
                    break 'clear;
                }
            }
            assert!(Instant::now() < deadline, "never Disabled after ClearFault");
        }
        self.c.command(CommandKind::Enable).await;
        self.until("executing again", 20, |s| {
            s.state == RtState::Executing && s.joints.iter().all(|j| j.enabled)
        })
        .await;
        t.elapsed()
    }

    /// Stops the watchers and asserts that no commanded value left the limits; returns a
    /// summary of what was checked.
    async fn finish(mut self) -> (String, Vec<ServoTargets>) {
        self.policy_on.store(false, Ordering::Relaxed);
        self.stop.store(true, Ordering::Relaxed);
        let a = self.actions.take().unwrap().join().unwrap();
        let servo: Vec<ServoTargets> = self.servo.drain(..).map(|h| h.join().unwrap()).collect();
        assert!(a.actions > 50, "{} actions seen", a.actions);
        assert!(
            a.violations.is_empty(),
            "commanded actions outside the limits: {:?}",
            &a.violations[..a.violations.len().min(5)]
        );
        for (b, s) in servo.iter().enumerate() {
            assert!(s.targets > 100, "bus {b}: {} servo targets seen", s.targets);
            assert!(
                s.violations.is_empty(),
                "bus {b}: servo targets outside the limits: {:?}",
                &s.violations[..s.violations.len().min(5)]
            );
        }
        let text = format!(
            "commanded actions checked: {} (finite, |q| <= {POSITION_MAX} rad, step <= {:.3} \
             rad/tick), servo targets on CAN: {} + {} (|q| <= {POSITION_MAX} rad, step <= 1.5 x \
             {JOINT_VELOCITY_MAX} rad/s per SYNC + 10 cycles' slack; {} + {} pairs not step-checked \
             after the monitor's own socket lost datagrams): 0 violations",
            a.actions,
            max_step(),
            servo[0].targets,
            servo[1].targets,
            servo[0].unchecked,
            servo[1].unchecked,
        );
        self.c.close().await;
        (text, servo)
    }
}

/// What [`Rig::observe`] saw.
#[derive(Default, Debug)]
struct Observed {
    states: Vec<RtState>,
    estop: Option<EStopSource>,
    estop_after: Option<Duration>,
    last: Option<RtStatus>,
}

impl Observed {
    /// No e-stop and no fault: the CAN fault was ridden through (a moment of `Starved` is the
    /// policy's chunks arriving late on the loaded machine, not a reaction to the CAN).
    fn rode_through(&self) -> bool {
        self.states
            .iter()
            .all(|s| matches!(s, RtState::Executing | RtState::Starved))
            && self
                .last
                .as_ref()
                .is_some_and(|s| s.state == RtState::Executing)
    }

    /// What went wrong, for an assertion message: states, e-stop, servo loop timing.
    fn why(&self) -> String {
        let l = self.last.as_ref();
        format!(
            "states {:?}, e-stop {:?} after {:?} ({:?}), servo loop: max period {:?} us, overruns {:?}",
            self.states,
            self.estop,
            self.estop_after,
            l.map(|s| s.estop_reason.clone()),
            l.map(|s| s.loop_stats.period_max_us),
            l.map(|s| s.loop_stats.overruns)
        )
    }
}

fn row(fault: &str, expected: &str, observed: &str) {
    println!("FAULT|{fault}|{expected}|{observed}|yes|none (nothing recorded)");
}

/// Feedback counters of RtStatus over a phase, both buses: (TPDOs expected, received). vca-rt
/// reports per bus the frames it sent (per cycle a SYNC and 7 RPDOs) and the TPDOs it received
/// (2 per drive and cycle expected).
fn feedback(a: &RtStatus, b: &RtStatus) -> (u64, u64) {
    let (mut expected, mut received) = (0, 0);
    for (x, y) in a.buses.iter().zip(&b.buses) {
        expected += y.tx_frames.saturating_sub(x.tx_frames) / 8 * 14;
        received += y.rx_frames.saturating_sub(x.rx_frames);
    }
    (expected, received)
}

/// The CAN feedback the noise cost: `lost / expected` in %, and the hub's counters.
fn loss_text(a: &RtStatus, b: &RtStatus) -> String {
    let (e, r) = feedback(a, b);
    format!(
        "TPDOs received {r} of {e} ({:.1} % missing from their cycle)",
        100.0 * e.saturating_sub(r) as f64 / e.max(1) as f64
    )
}

fn hub_text(s: &HubStats) -> String {
    format!(
        "hub: {} dropped, {} duplicated, {} delayed, {} CRC errors, {} damaged",
        s.noise_dropped, s.noise_duplicated, s.noise_delayed, s.crc_errors, s.damaged_datagrams
    )
}

fn loss(p: f64, seed: u64) -> HubNoise {
    HubNoise {
        drop_probability: p,
        seed,
        ..HubNoise::NONE
    }
}

/// The relaxed drive feedback watchdog of the cases that ride through: on the shared 2-core
/// development machine (load 10-20) scheduling stalls of the processes alone trip the design's
/// 20 ms without any CAN fault (docs/reliability.md), which would hide what the fault does.
const RELAXED_FEEDBACK_MS: u32 = 200;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn frame_loss_of_1_percent_rides_through() {
    let mut r = start(RELAXED_FEEDBACK_MS).await;
    r.enable_and_execute().await;

    // 1 %: the chance that one drive misses 5 cycles in a row is about (3 %)^5 per cycle.
    let before = r.newest_status().await;
    for h in &r.hubs {
        h.set_noise(loss(0.01, 1)).unwrap();
    }
    let o = r.observe(Duration::from_secs(8)).await;
    let after = o.last.clone().unwrap();
    let moving = r.pan_speed_over(Duration::from_millis(400)).await;
    let hub = r.hubs[0].stats();
    assert!(hub.noise_dropped > 0, "{hub:?}");
    assert!(o.rode_through(), "1 % loss: {}", o.why());
    assert!(moving > 0.1, "kept moving: {moving} rad/s");
    assert!(after.chunks_accepted > before.chunks_accepted + 40);
    row(
        "CAN: 1 % frame loss (both buses, 8 s, executing; drive_feedback_ms relaxed to 200)",
        "rides through (a drive is lost only after drive_feedback_ms of cycles in a row without feedback)",
        &format!(
            "kept Executing; {}; {}",
            loss_text(&before, &after),
            hub_text(&hub)
        ),
    );
    let (text, _) = r.finish().await;
    println!("FAULT_NOTE|1 % frame loss: {text}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn frame_loss_of_10_percent_quick_stops_on_lost_feedback() {
    // The design's watchdog: this case is about it.
    let mut r = start(20).await;
    r.enable_and_execute().await;

    // 10 %: about 27 % of a drive's cycles miss a TPDO (SYNC and two TPDOs each 10 %): 5 in a
    // row within a fraction of a second. The design: EStop(FeedbackLost), quick stop.
    let before = r.newest_status().await;
    for h in &r.hubs {
        h.set_noise(loss(0.10, 2)).unwrap();
    }
    let o = r.observe(Duration::from_secs(4)).await;
    assert_eq!(
        o.estop,
        Some(EStopSource::FeedbackLost),
        "10 % loss: {:?}",
        o.states
    );
    let still = r.assert_quick_stopped().await;
    let after = r.newest_status().await;
    assert_eq!(after.state, RtState::EStop, "latched");
    for h in &r.hubs {
        h.set_noise(HubNoise::NONE).unwrap();
    }
    let took = r.recover().await;
    row(
        "CAN: 10 % frame loss (both buses, executing; drive_feedback_ms 20, the design's)",
        "EStop(FeedbackLost) within a second, quick stop of both arms, latched; ClearFault + Enable recover once the loss stops",
        &format!(
            "EStop(FeedbackLost) after {:.1} s; arms still ({still:.4} rad/s); {}; recovered in {:.1} s",
            o.estop_after.unwrap().as_secs_f64(),
            loss_text(&before, &after),
            took.as_secs_f64()
        ),
    );
    let (text, _) = r.finish().await;
    println!("FAULT_NOTE|10 % frame loss: {text}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn one_percent_of_the_frames_delayed_20_ms_rides_through() {
    let mut r = start(RELAXED_FEEDBACK_MS).await;
    r.enable_and_execute().await;

    // 1 % of the packets held 20 ms: each is a TPDO missing from its cycle, isolated.
    let before = r.newest_status().await;
    let delay = |p: f64| HubNoise {
        delay_probability: p,
        delay: Duration::from_millis(20),
        seed: 3,
        ..HubNoise::NONE
    };
    for h in &r.hubs {
        h.set_noise(delay(0.01)).unwrap();
    }
    let o = r.observe(Duration::from_secs(6)).await;
    let after = o.last.clone().unwrap();
    let hub = r.hubs[1].stats();
    assert!(hub.noise_delayed > 0, "{hub:?}");
    assert!(
        o.rode_through(),
        "1 % delayed: {:?} ({:?})",
        o.states,
        o.estop
    );
    row(
        "CAN: 1 % of the frames delayed 20 ms (both buses, 6 s, executing; drive_feedback_ms relaxed to 200)",
        "rides through (a late TPDO is one missed cycle; 5 in a row are needed)",
        &format!(
            "kept Executing; {}; {}",
            loss_text(&before, &after),
            hub_text(&hub)
        ),
    );

    let (text, _) = r.finish().await;
    println!("FAULT_NOTE|1 % delayed frames: {text}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_frame_delayed_20_ms_trips_the_feedback_watchdog_at_its_onset() {
    // The design's watchdog: this case is about it.
    let mut r = start(20).await;
    r.enable_and_execute().await;
    let delay = |p: f64| HubNoise {
        delay_probability: p,
        delay: Duration::from_millis(20),
        seed: 3,
        ..HubNoise::NONE
    };
    // Every packet 20 ms late on the right arm's bus: the TPDOs answering a SYNC arrive 40 ms
    // after it; at the onset no TPDO arrives for 40 ms (10 cycles), more than
    // drive_feedback_ms (5 cycles).
    let before = r.newest_status().await;
    r.hubs[1].set_noise(delay(1.0)).unwrap();
    let o = r.observe(Duration::from_secs(3)).await;
    assert_eq!(
        o.estop,
        Some(EStopSource::FeedbackLost),
        "every frame late: {}",
        o.why()
    );
    let still = r.assert_quick_stopped().await;
    let after = r.newest_status().await;
    r.hubs[1].set_noise(HubNoise::NONE).unwrap();
    let took = r.recover().await;
    row(
        "CAN: every frame delayed 20 ms (right arm's bus, executing)",
        "EStop(FeedbackLost) at the onset (no TPDO for 40 ms > drive_feedback_ms 20), quick stop of both arms; ClearFault + Enable recover once the delay ends",
        &format!(
            "EStop(FeedbackLost) after {:.1} s; arms still ({still:.4} rad/s); {}; recovered in {:.1} s",
            o.estop_after.unwrap().as_secs_f64(),
            loss_text(&before, &after),
            took.as_secs_f64()
        ),
    );
    let (text, _) = r.finish().await;
    println!("FAULT_NOTE|every frame delayed: {text}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn duplicated_and_corrupted_frames_are_ignored_dropped_or_rejected_and_counted() {
    let mut r = start(RELAXED_FEEDBACK_MS).await;
    r.enable_and_execute().await;

    // 5 % duplicated: the masters count and ignore the second copy.
    let before = r.newest_status().await;
    for h in &r.hubs {
        h.set_noise(HubNoise {
            duplicate_probability: 0.05,
            seed: 4,
            ..HubNoise::NONE
        })
        .unwrap();
    }
    let o = r.observe(Duration::from_secs(5)).await;
    let after = o.last.clone().unwrap();
    let hub = r.hubs[0].stats();
    assert!(hub.noise_duplicated > 0, "{hub:?}");
    assert!(
        o.rode_through(),
        "duplicates: {:?} ({:?})",
        o.states,
        o.estop
    );
    row(
        "CAN: 5 % of the frames duplicated (both buses, 5 s, executing; drive_feedback_ms relaxed to 200)",
        "rides through (the second copy is ignored)",
        &format!(
            "kept Executing; {}; {}",
            loss_text(&before, &after),
            hub_text(&hub)
        ),
    );

    // 1 % of the data frames corrupted on the wire: the CRC drops them (counted by the hub).
    for h in &r.hubs {
        h.set_noise(HubNoise::NONE).unwrap();
        h.set_corruption(HubCorruption {
            crc_error_probability: 0.01,
            ..HubCorruption::NONE
        })
        .unwrap();
    }
    let before = r.newest_status().await;
    let crc0 = r.hubs[0].stats().crc_errors;
    let o = r.observe(Duration::from_secs(5)).await;
    let after = o.last.clone().unwrap();
    let hub = r.hubs[0].stats();
    assert!(hub.crc_errors > crc0, "{hub:?}");
    assert!(
        o.rode_through(),
        "CRC errors: {:?} ({:?})",
        o.states,
        o.estop
    );
    row(
        "CAN: 1 % of the data frames corrupted on the wire (flipped payload bits; both buses, 5 s)",
        "the CRC drops them (counted as CRC errors): rides through like 1 % loss",
        &format!(
            "kept Executing; {} CRC errors counted on the left bus; {}",
            hub.crc_errors - crc0,
            loss_text(&before, &after)
        ),
    );

    // 1 % of the datagrams damaged: every receiver's parser rejects them (the monitor
    // endpoints count them), their frames are lost.
    for h in &r.hubs {
        h.set_corruption(HubCorruption {
            damaged_datagram_probability: 0.01,
            ..HubCorruption::NONE
        })
        .unwrap();
    }
    let before = r.newest_status().await;
    let damaged0: Vec<u64> = r.hubs.iter().map(|h| h.stats().damaged_datagrams).collect();
    let o = r.observe(Duration::from_secs(5)).await;
    let after = o.last.clone().unwrap();
    for h in &r.hubs {
        h.set_corruption(HubCorruption::NONE).unwrap();
    }
    tokio::time::sleep(Duration::from_millis(300)).await;
    let damaged: Vec<u64> = r.hubs.iter().map(|h| h.stats().damaged_datagrams).collect();
    assert!(damaged[0] > damaged0[0], "{damaged:?}");
    assert!(
        o.rode_through(),
        "damaged datagrams: {:?} ({:?})",
        o.states,
        o.estop
    );
    let (text, servo) = r.finish().await;
    for (b, s) in servo.iter().enumerate() {
        // Every damaged datagram (relayed to every peer, the monitor included) was rejected.
        assert_eq!(s.malformed_packets, damaged[b], "bus {b}");
    }
    row(
        "CAN: 1 % of the UDP datagrams damaged (truncated, bad version or frame count; both buses, 5 s)",
        "every receiver's cannelloni parser rejects them (counted); their frames are lost: rides through",
        &format!(
            "kept Executing; {} + {} damaged, all rejected and counted by the monitor endpoints' parser; {}",
            damaged[0] - damaged0[0],
            damaged[1] - damaged0[1],
            loss_text(&before, &after)
        ),
    );
    println!("FAULT_NOTE|duplicated/corrupted frames: {text}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_drive_whose_heartbeat_stops_quick_stops_both_arms_and_clear_fault_recovers() {
    // About the heartbeat consumer (drive_heartbeat_ms relaxed to 500), not the feedback
    // watchdog.
    let mut r = start(RELAXED_FEEDBACK_MS).await;
    r.enable_and_execute().await;

    // The right elbow's heartbeats stop; its PDOs keep flowing.
    let before = r.newest_status().await;
    r.drives[1].inject("silence 3");
    let o = r.observe(Duration::from_secs(3)).await;
    assert_eq!(o.estop, Some(EStopSource::FeedbackLost), "{}", o.why());
    let still = r.assert_quick_stopped().await;
    let during = r.newest_status().await;
    let (e, got) = feedback(&before, &during);
    assert!(got > e / 2, "the PDOs kept flowing: {got} of {e}");
    // Still silent: ClearFault re-runs the bus's start-up, which cannot finish without it.
    r.c.command(CommandKind::ClearFault).await;
    tokio::time::sleep(Duration::from_secs(2)).await;
    let held = r.newest_status().await;
    assert_ne!(
        held.state,
        RtState::Disabled,
        "cleared while the heartbeat is missing"
    );
    r.drives[1].inject("unsilence 3");
    let took = r.recover().await;
    row(
        "CAN: heartbeat of one drive lost (right elbow; its PDOs still flowing)",
        "the heartbeat consumer trips: EStop(FeedbackLost), quick stop of both arms; not cleared while silent; ClearFault after the heartbeat is back recovers",
        &format!(
            "EStop(FeedbackLost) after {:.1} s; arms still ({still:.4} rad/s); PDOs kept flowing ({got} of {e} TPDOs); still {:?} 2 s after a ClearFault while silent; recovered in {:.1} s once back",
            o.estop_after.unwrap().as_secs_f64(),
            held.state,
            took.as_secs_f64()
        ),
    );
    let (text, _) = r.finish().await;
    println!("FAULT_NOTE|heartbeat loss: {text}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bus_off_of_one_arm_quick_stops_both_and_recovers_when_the_bus_is_back() {
    // About the bus state, not the feedback watchdog.
    let mut r = start(RELAXED_FEEDBACK_MS).await;
    r.enable_and_execute().await;

    r.hubs[1].set_bus_off(true);
    let off_at = Instant::now();
    let o = r.observe(Duration::from_secs(2)).await;
    assert_eq!(o.estop, Some(EStopSource::BusOff), "{}", o.why());
    // The left arm's drives get the quick stop; the right arm's bus carries nothing (its
    // drives hold their last target; its Proprio is the last feedback).
    let still = r.assert_stopped(&[0, 1, 2]).await;
    // While the bus is off, ClearFault does not clear.
    r.c.command(CommandKind::ClearFault).await;
    tokio::time::sleep(Duration::from_millis(1000)).await;
    let held = r.newest_status().await;
    assert_eq!(held.state, RtState::EStop, "cleared while bus-off");
    let off_for = off_at.elapsed();
    r.hubs[1].set_bus_off(false);
    let took = r.recover().await;
    let hub = r.hubs[1].stats();
    assert!(hub.bus_off_dropped > 0, "{hub:?}");
    row(
        &format!(
            "CAN: bus-off of the right arm's bus for {:.1} s (every endpoint told, nothing relayed)",
            off_for.as_secs_f64()
        ),
        "EStop(BusOff), quick stop (of the arm still reachable); not cleared while off; ClearFault + Enable recover when the bus is back",
        &format!(
            "EStop({:?}) after {:.1} s; the left arm quick-stopped ({still:.4} rad/s), the right one unreachable; {:?} after a ClearFault while off; {} frames not relayed; recovered in {:.1} s once back",
            o.estop.unwrap(),
            o.estop_after.unwrap().as_secs_f64(),
            held.state,
            hub.bus_off_dropped,
            took.as_secs_f64()
        ),
    );
    let (text, _) = r.finish().await;
    println!("FAULT_NOTE|bus-off: {text}");
}

#[test]
fn a_drive_that_never_reaches_operation_enabled_fails_the_start_up_naming_it_without_motion() {
    fresh_sim_drives();
    let hubs: Vec<UdpHub> = (0..2)
        .map(|_| UdpHub::bind(common::sim_arm::any()).unwrap())
        .collect();
    let stop = Arc::new(AtomicBool::new(false));
    let servo: Vec<_> = hubs.iter().map(|h| watch_servo(h, stop.clone())).collect();
    let _drives = [
        DrivesProcess::start(hubs[0].local_addr(), "left"),
        DrivesProcess::start_with(hubs[1].local_addr(), "right", &["--never-enable", "4"]),
    ];
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("robot.toml");
    let text = common::rig::sim_config(
        [hubs[0].local_addr(), hubs[1].local_addr()],
        free_port(),
        &HOME,
        &extra(20),
    );
    std::fs::write(&cfg, text).unwrap();
    let log = dir.path().join("vca-rt.log");
    let t = Instant::now();
    let mut rt = spawn_vca_rt(&cfg, &log);
    let status = loop {
        if let Some(s) = rt.0.try_wait().unwrap() {
            break s;
        }
        assert!(
            t.elapsed() < Duration::from_secs(45),
            "vca-rt still running with a drive that never enables"
        );
        std::thread::sleep(Duration::from_millis(50));
    };
    let took = t.elapsed();
    stop.store(true, Ordering::Relaxed);
    let servo: Vec<ServoTargets> = servo.into_iter().map(|h| h.join().unwrap()).collect();
    let mut text = String::new();
    std::fs::File::open(&log)
        .unwrap()
        .read_to_string(&mut text)
        .unwrap();
    assert!(!status.success(), "vca-rt exited with {status}:\n{text}");
    assert!(
        text.contains("bus right: bringing the drives to operation enabled"),
        "{text}"
    );
    let line = text
        .lines()
        .find(|l| l.contains("not operation enabled"))
        .unwrap_or_else(|| panic!("no enable error in the log:\n{text}"))
        .trim()
        .to_owned();
    assert!(line.contains("node 4"), "{line}");
    assert!(line.contains("SwitchedOn"), "{line}");
    // No motion was commanded: every joint target either bus saw stayed where the drive was
    // (a count of rounding at most).
    for (b, s) in servo.iter().enumerate() {
        assert!(s.violations.is_empty(), "bus {b}: {:?}", s.violations);
        assert!(
            s.max_travel <= 1,
            "bus {b}: a target moved {} counts",
            s.max_travel
        );
    }
    println!(
        "FAULT|CAN: a drive that never reaches operation enabled (right arm node 4 stays in switched on)|\
         vca-rt fails its start-up within a bounded time with an error naming the bus, the node and its state; no motion commanded|\
         exited ({status}) after {:.1} s: `bus right: bringing the drives to operation enabled: {}`; {} + {} servo targets on CAN, none moving|yes (no motion)|none (nothing recorded)",
        took.as_secs_f64(),
        line.replace('|', "/"),
        servo[0].targets,
        servo[1].targets
    );
}
