//! The soak: a simulated session of the whole robot for a bounded time, with random prompts,
//! resets, worker restarts and CAN noise, watching for leaks, limit violations and states
//! nobody caused.
//!
//! Processes (each a real binary): two `vca-sim-drives` (seven simulated CiA 402 drives per
//! arm) on two UDP CAN hubs hosted by the soak with [`HubNoise`] (frame loss, duplication,
//! delayed packets), `vca-rt` (the controller, not real-time scheduled here) and
//! `vca-sim-scene` (the tabletop, its cameras, ground-truth masks and the scripted expert, in
//! the ml-worker's place). The soak itself is the operator (Enable, heartbeats every 200 ms,
//! ClearFault after a fault) and the console (prompts: clicks on the objects of the seeded
//! scene or anywhere on the head camera; resets), on zenoh like the launcher.
//!
//! Events come from a seeded Poisson schedule ([`Schedule`]); a worker restart kills
//! `vca-sim-scene` with SIGKILL, waits 1-3 s, starts a new one and requires rt-core to report
//! the worker alive and a commanded state (Idle, Executing or Starved) within 40 s.
//!
//! Faults and e-stops: none is injected, so each is unexplained and counted; on a loaded host
//! without real-time scheduling they are the drive feedback watchdog tripping on scheduling
//! stalls, which is the watchdog doing its job. What is asserted is the recovery: every episode
//! leaves `Fault`/`EStop` within [`Options::max_latched_s`] of the soak's first `ClearFault` for
//! it ([`episodes`]), and rt-core follows again after every worker restart. Commanded speeds
//! are checked exactly from the `Action` topic ([`commands`]); measured speeds with slack, and
//! a measured over-speed inside an episode's window is the drive's catch-up after the stall,
//! counted apart ([`episodes`] says why).
//!
//! What is and is not accelerated: the events are (a prompt every few seconds, a worker restart
//! every half minute: a 1-hour soak carries the restarts of weeks of operation); the processes
//! are not (the servo loop, CAN and the drives run at their real rates on the wall clock, as
//! they must across processes). Camera frames run at `--fps` (2 by default, to leave CPU to
//! the servo loop on a shared machine).

pub mod commands;
pub mod episodes;
pub mod procs;
pub mod report;
pub mod rng;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use vca_bus::{Bus, BusConfig, topics};
use vca_hw_drivers::can::{HubNoise, UdpHub};
use vca_protocol::msg::*;
use vca_robot::config::RobotConfig;

use commands::CommandCheck;
use procs::{Proc, RssTrack};
use report::{Limits, Report};
use rng::Rng;

/// What to run.
#[derive(Debug, Clone)]
pub struct Options {
    /// Length of the session after start-up.
    pub duration: Duration,
    /// Seed of the schedule, the CAN noise and the scene.
    pub seed: u64,
    /// Folder of the binaries (`vca-rt`, `vca-sim-drives`, `vca-sim-scene`).
    pub bin_dir: PathBuf,
    /// The robot config to simulate (ports and the URDF path are rewritten).
    pub config: PathBuf,
    /// Noise of both CAN hubs (its seed is offset per hub).
    pub noise: HubNoise,
    /// Mean seconds between prompts, resets and worker restarts (0: never).
    pub prompt_every_s: f64,
    /// Mean seconds between resets.
    pub reset_every_s: f64,
    /// Mean seconds between worker restarts.
    pub restart_every_s: f64,
    /// Camera rate of vca-sim-scene, frames/s.
    pub fps: f64,
    /// Seconds after start-up before the first memory sample.
    pub warmup_s: f64,
    /// Allowed resident-memory growth per process: this many MiB ...
    pub rss_growth_mib: f64,
    /// ... plus this fraction of the process's first sample.
    pub rss_growth_fraction: f64,
    /// rt-core's drive feedback watchdog, ms (config/sim.toml: 20). On a shared host without
    /// real-time scheduling the processes stall for longer than 20 ms now and then (the servo
    /// loop's own period reaches 30 ms at a load of 20 on 2 cores), which trips a 20 ms watchdog
    /// with no fault anywhere: the soak uses 100 ms by default, so that what it reports as
    /// unexplained comes from the software, not from the host's scheduler.
    pub feedback_ms: u32,
    /// Fail on an unexplained fault or e-stop (else it is reported only).
    pub strict: bool,
    /// Longest a fault or e-stop may stay latched after the soak's first `ClearFault` for it,
    /// s (asserted, strict or not). rt-core waits up to 10 s for the drives of a `ClearFault`
    /// to come back (a bus start-up re-run takes 1-3 s, and one that gives up is re-run by the
    /// next `ClearFault`, 200 ms later).
    pub max_latched_s: f64,
    /// Folder for the config and the processes' logs (kept).
    pub work_dir: PathBuf,
}

/// When the next event of each kind is due.
#[derive(Debug)]
struct Schedule {
    rng: Rng,
    prompt: Option<Instant>,
    reset: Option<Instant>,
    restart: Option<Instant>,
}

impl Schedule {
    fn next(rng: &mut Rng, mean_s: f64, from: Instant) -> Option<Instant> {
        (mean_s > 0.0).then(|| from + Duration::from_secs_f64(rng.interval_s(mean_s)))
    }
}

/// Where the worker (vca-sim-scene) is in its restart cycle.
#[derive(Debug)]
enum Worker {
    /// Running.
    Up(Proc),
    /// Killed at `since`; a new one starts at `start_at`.
    Down { since: Instant, start_at: Instant },
    /// A new one is starting (its `ready` awaited on a blocking thread).
    Starting {
        since: Instant,
        job: tokio::task::JoinHandle<Result<Proc>>,
    },
}

/// `config` with both CAN buses on the hubs, zenoh on a free port, the drive feedback watchdog
/// at `feedback_ms` and the URDF by absolute path, written to `dir/sim.toml`.
fn write_config(
    config: &Path,
    hubs: &[String; 2],
    feedback_ms: u32,
    dir: &Path,
) -> Result<PathBuf> {
    let text =
        std::fs::read_to_string(config).with_context(|| format!("reading {}", config.display()))?;
    let folder = config.parent().unwrap_or(Path::new("."));
    let zenoh = crate::free_loopback_port();
    let mut out = String::new();
    let mut bus = 0;
    for line in text.lines() {
        let t = line.trim_start();
        if t.starts_with("interface") && t.contains("\"udp:") {
            out.push_str(&format!("interface = \"udp:{}\"\n", hubs[bus.min(1)]));
            bus += 1;
        } else if t.starts_with("listen") && t.contains("tcp/") {
            out.push_str(&format!("listen = [\"tcp/127.0.0.1:{zenoh}\"]\n"));
        } else if t.starts_with("drive_feedback_ms") {
            out.push_str(&format!("drive_feedback_ms = {feedback_ms}\n"));
        } else if let Some(rest) = t.strip_prefix("urdf") {
            let name = rest.trim_start_matches([' ', '=']).trim().trim_matches('"');
            let urdf = std::fs::canonicalize(folder.join(name))
                .with_context(|| format!("the URDF {name} next to {}", config.display()))?;
            out.push_str(&format!("urdf = {:?}\n", urdf.display().to_string()));
        } else {
            out.push_str(line);
            out.push('\n');
        }
    }
    if bus != 2 {
        bail!(
            "{}: expected two udp: CAN buses, found {bus}",
            config.display()
        );
    }
    let path = dir.join("sim.toml");
    std::fs::write(&path, out)?;
    Ok(path)
}

/// Head-camera pixels of every object of the seeded scene (what a click on it sends).
fn click_points(cfg: &RobotConfig, seed: u64) -> Result<Vec<(f32, f32)>> {
    use vca_sim_scene::scene::Scene;
    use vca_sim_scene::task::{self, TaskKind, TaskSpec, Variant};
    let mut scene = Scene::from_config(cfg)?;
    let spec = TaskSpec {
        kind: TaskKind::BlockSorting,
        variant: Variant::Basic,
        seed,
    };
    task::populate(&mut scene, &spec);
    let head = scene.camera_index("head").context("no head camera")?;
    let mut frame = vca_sim_scene::Frame::new(1, 1);
    scene.render(head, &mut frame);
    let ids: Vec<u16> = scene.objects.iter().map(|o| o.id).collect();
    Ok(ids.iter().filter_map(|&id| frame.click_point(id)).collect())
}

fn click(seq: u64, class: u8, x: f32, y: f32) -> Prompt {
    Prompt {
        header: Header::new(Time::now(), "head"),
        seq,
        class_id: class,
        kind: PromptKind::Points,
        points: vec![PromptPoint {
            x,
            y,
            positive: true,
        }],
        box_xyxy: [0.0; 4],
    }
}

fn scene_command(opts: &Options, config: &Path) -> Command {
    let mut c = Command::new(opts.bin_dir.join("vca-sim-scene"));
    c.arg("--config")
        .arg(config)
        .args(["--seed", &opts.seed.to_string()])
        .args(["--fps", &opts.fps.to_string()]);
    c
}

/// A state the controller reaches only through a fault (none is injected by the soak: every
/// such state is unexplained).
fn faulted(s: RtState) -> bool {
    matches!(s, RtState::Fault | RtState::EStop)
}

/// A state in which rt-core follows commands (the state it must return to after a worker
/// restart).
fn commanded(s: RtState) -> bool {
    matches!(s, RtState::Idle | RtState::Executing | RtState::Starved)
}

/// Runs the soak and returns what it saw. Errors are set-up failures (a process that never
/// came up); what goes wrong during the session is in the [`Report`].
pub async fn run(opts: &Options) -> Result<Report> {
    let started = Instant::now();
    std::fs::create_dir_all(&opts.work_dir)?;
    for bin in ["vca-rt", "vca-sim-drives", "vca-sim-scene"] {
        if !opts.bin_dir.join(bin).exists() {
            bail!(
                "{bin} is not in {} (build it: scripts/soak does)",
                opts.bin_dir.display()
            );
        }
    }
    let hubs: Vec<UdpHub> = (0..2u64)
        .map(|i| {
            let noise = HubNoise {
                seed: opts.noise.seed.wrapping_add(i),
                ..opts.noise
            };
            UdpHub::bind_with_noise("127.0.0.1:0".parse().expect("an address"), &[], noise)
        })
        .collect::<Result<_, _>>()?;
    let addrs = [
        hubs[0].local_addr().to_string(),
        hubs[1].local_addr().to_string(),
    ];
    let config = write_config(&opts.config, &addrs, opts.feedback_ms, &opts.work_dir)?;
    let cfg = RobotConfig::load(&config)?;
    let noise = &opts.noise;
    let catch_up =
        noise.drop_probability > 0.0 || (noise.delay_probability > 0.0 && !noise.delay.is_zero());
    let limits = Limits::from_config(&cfg, catch_up);
    let clicks = click_points(&cfg, opts.seed)?;
    let up = Duration::from_secs(60);

    let mut fixed: Vec<Proc> = Vec::new();
    for (i, bus) in ["left", "right"].iter().enumerate() {
        let mut c = Command::new(opts.bin_dir.join("vca-sim-drives"));
        c.args(["--hub", &addrs[i], "--nodes", "1-7", "--bus", bus]);
        fixed.push(Proc::start(
            &format!("drives-{bus}"),
            c,
            &opts.work_dir,
            Some("ready"),
            up,
        )?);
    }
    let mut rt = Command::new(opts.bin_dir.join("vca-rt"));
    rt.arg("--config")
        .arg(&config)
        .args(["--rt-priority", "0", "--no-mlock"]);
    fixed.push(Proc::start("vca-rt", rt, &opts.work_dir, None, up)?);

    // The operator and console: a client of rt-core's endpoint that also listens, so the
    // others link to it directly (as the launcher does).
    let mut bus_cfg = BusConfig::load(&config)?;
    bus_cfg.join_running();
    let bus = Bus::open(&bus_cfg).await?;
    let k = bus.keys().clone();
    let proprio = bus.subscriber(topics::proprio(&k))?;
    let actions = bus.subscriber(topics::action(&k))?;
    let status = bus.subscriber(topics::status(&k))?;
    let commands = bus.publisher(topics::command(&k))?;
    let prompts = bus.publisher(topics::prompt(&k))?;
    tokio::time::timeout(up, proprio.recv())
        .await
        .context("rt-core published no Proprio within 60 s")??;

    let scene = Proc::start(
        "vca-sim-scene",
        scene_command(opts, &config),
        &opts.work_dir,
        Some("ready"),
        up,
    )?;
    let mut worker = Worker::Up(scene);
    let mut report = Report::new(opts, limits.clone());
    report.startup_s = started.elapsed().as_secs_f64();

    let t0 = Instant::now();
    let end = t0 + opts.duration;
    let warm = t0 + Duration::from_secs_f64(opts.warmup_s);
    let mut rng = Rng::new(opts.seed);
    let mut sched = Schedule {
        prompt: Schedule::next(&mut rng, opts.prompt_every_s, t0),
        reset: Schedule::next(&mut rng, opts.reset_every_s, t0),
        // The first restart by half-time at the latest, so that every session has one.
        restart: Schedule::next(&mut rng, opts.restart_every_s, t0 + Duration::from_secs(5))
            .map(|t| t.min(t0 + opts.duration / 2)),
        rng,
    };
    let mut cmd_seq = 0u64;
    let mut prompt_seq = 1_000u64;
    let mut next_command = t0;
    let mut next_rss = warm;
    let mut watch = Watch {
        t0,
        warm,
        tick_s: 1.0 / f64::from(cfg.rates.policy_hz),
        last: None,
        enabled_once: false,
        recovering: None,
        commands: CommandCheck::default(),
    };
    let mut rss: BTreeMap<String, RssTrack> = BTreeMap::new();

    while Instant::now() < end {
        let now = Instant::now();
        watch.drain(&proprio, &actions, &status, &limits, &mut report);

        // The operator: Enable until enabled (and after a fault was cleared), heartbeats,
        // ClearFault after a fault.
        if now >= next_command {
            next_command = now + Duration::from_millis(200);
            cmd_seq += 1;
            watch.operator(&commands, cmd_seq, &mut report).await;
        }
        let enabled_once = watch.enabled_once;
        let recovering = watch.recovering;

        // Events, once rt-core has been enabled.
        let scene_up = matches!(worker, Worker::Up(_));
        if enabled_once && scene_up && sched.prompt.is_some_and(|t| now >= t) {
            sched.prompt = Schedule::next(&mut sched.rng, opts.prompt_every_s, now);
            prompt_seq += 1;
            // Mostly on an object; sometimes anywhere on the 640x480 head image.
            let (x, y) = if !clicks.is_empty() && sched.rng.uniform() < 0.8 {
                clicks[sched.rng.below(clicks.len())]
            } else {
                (
                    (sched.rng.uniform() * 640.0) as f32,
                    (sched.rng.uniform() * 480.0) as f32,
                )
            };
            let class = sched.rng.below(2) as u8;
            if prompts.put(&click(prompt_seq, class, x, y)).await.is_ok() {
                report.prompts += 1;
            }
        }
        if enabled_once && scene_up && sched.reset.is_some_and(|t| now >= t) {
            sched.reset = Schedule::next(&mut sched.rng, opts.reset_every_s, now);
            prompt_seq += 1;
            let reset = Prompt {
                header: Header::new(Time::now(), "head"),
                seq: prompt_seq,
                class_id: sched.rng.below(2) as u8,
                kind: PromptKind::Reset,
                ..Prompt::default()
            };
            if prompts.put(&reset).await.is_ok() {
                report.resets += 1;
            }
        }
        // Worker restarts: kill, wait 1-3 s, start, wait for rt-core to follow again.
        worker = match worker {
            Worker::Up(p)
                if enabled_once
                    && recovering.is_none()
                    && sched.restart.is_some_and(|t| now >= t) =>
            {
                sched.restart = Schedule::next(&mut sched.rng, opts.restart_every_s, now);
                report.scene_rss_before_kill.push(p.rss_kib().unwrap_or(0));
                drop(p); // SIGKILL
                rss.remove("vca-sim-scene");
                report.restarts += 1;
                tracing::info!(restart = report.restarts, "worker (vca-sim-scene) killed");
                let down = Duration::from_secs_f64(1.0 + 2.0 * sched.rng.uniform());
                Worker::Down {
                    since: now,
                    start_at: now + down,
                }
            }
            Worker::Down { since, start_at } if now >= start_at => {
                let (cmd, dir) = (scene_command(opts, &config), opts.work_dir.clone());
                let job = tokio::task::spawn_blocking(move || {
                    Proc::start("vca-sim-scene", cmd, &dir, Some("ready"), up)
                });
                Worker::Starting { since, job }
            }
            Worker::Starting { since, job } if job.is_finished() => {
                match job.await.context("joining the worker start")? {
                    Ok(p) => {
                        tracing::info!(pid = p.pid(), "worker (vca-sim-scene) started again");
                        watch.recovering = Some(since);
                        Worker::Up(p)
                    }
                    Err(e) => {
                        // Ends the session below (a death).
                        report
                            .died
                            .push(format!("vca-sim-scene did not restart: {e:#}"));
                        Worker::Down {
                            since,
                            start_at: now + Duration::from_secs(24 * 3600),
                        }
                    }
                }
            }
            w => w,
        };
        if let Some(since) = watch.recovering
            && since.elapsed() > Duration::from_secs(40)
        {
            report.not_recovered += 1;
            watch.recovering = None;
        }

        // Processes that died, and their events.
        for p in fixed.iter_mut() {
            // Their stdout is not used after "ready"; drained so that nothing queues up.
            drop(p.new_lines());
            if let Some(st) = p.exited() {
                report.died.push(format!(
                    "{} exited ({st}); log:\n{}",
                    p.name,
                    p.log_tail(15)
                ));
            }
        }
        if let Worker::Up(p) = &mut worker {
            for line in p.new_lines() {
                report.scene_line(&line);
            }
            if let Some(st) = p.exited() {
                report.died.push(format!(
                    "vca-sim-scene exited ({st}); log:\n{}",
                    p.log_tail(15)
                ));
            }
        }
        if !report.died.is_empty() {
            break;
        }

        if now >= next_rss {
            next_rss = now + Duration::from_secs(2);
            for p in &fixed {
                if let Some(kib) = p.rss_kib() {
                    rss.entry(p.name.clone()).or_default().sample(kib);
                }
            }
            if let Worker::Up(p) = &worker
                && watch.recovering.is_none()
                && let Some(kib) = p.rss_kib()
            {
                rss.entry(p.name.clone()).or_default().sample(kib);
            }
            if let Some(kib) = procs::rss_kib(std::process::id()) {
                rss.entry("vca-soak".into()).or_default().sample(kib);
            }
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    report.duration_s = t0.elapsed().as_secs_f64();
    // A restart under way when the session ended is finished and waited for like the others.
    let worker = match worker {
        Worker::Down { since, .. } if report.died.is_empty() => {
            let (cmd, dir) = (scene_command(opts, &config), opts.work_dir.clone());
            let job = tokio::task::spawn_blocking(move || {
                Proc::start("vca-sim-scene", cmd, &dir, Some("ready"), up)
            });
            Worker::Starting { since, job }
        }
        w => w,
    };
    let _worker = match worker {
        Worker::Starting { since, job } => match job.await.context("joining the worker start")? {
            Ok(p) => {
                watch.recovering = Some(since);
                Some(p)
            }
            Err(e) => {
                report
                    .died
                    .push(format!("vca-sim-scene did not restart: {e:#}"));
                None
            }
        },
        Worker::Up(p) => Some(p),
        Worker::Down { .. } => None,
    };
    // The session ended during a worker recovery or a latched episode: give them their
    // remaining time (the operator goes on: ClearFault, Enable, heartbeats).
    let recovery_deadline = Instant::now() + Duration::from_secs(30);
    // Bounded however many episodes come and go meanwhile.
    let hard_end = Instant::now() + Duration::from_secs_f64(opts.max_latched_s.max(30.0) + 2.0);
    while Instant::now() < hard_end {
        let now = Instant::now();
        let latched_until = report.episodes.open().map(|e| {
            t0 + Duration::from_secs_f64(
                e.first_clear_s.unwrap_or(t0.elapsed().as_secs_f64()) + opts.max_latched_s + 1.0,
            )
        });
        let waiting_recovery = watch.recovering.is_some() && now < recovery_deadline;
        let waiting_clear = latched_until.is_some_and(|t| now < t);
        if !waiting_recovery && !waiting_clear {
            break;
        }
        watch.drain(&proprio, &actions, &status, &limits, &mut report);
        if now >= next_command {
            next_command = now + Duration::from_millis(200);
            cmd_seq += 1;
            watch.operator(&commands, cmd_seq, &mut report).await;
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    if watch.recovering.is_some() {
        report.not_recovered += 1;
    }
    report.ended_s = t0.elapsed().as_secs_f64();
    report.episodes.finish();
    report.last_status = watch.last.take();
    report.rss = rss;
    report.hubs = hubs.iter().map(UdpHub::stats).collect();
    report.enabled = watch.enabled_once;
    // The report does not depend on a clean close (zenoh's can time out on a loaded host).
    if let Err(e) = bus.close().await {
        tracing::warn!(%e, "closing the zenoh session");
    }
    drop(fixed);
    Ok(report)
}

/// The soak's view of rt-core while the session runs: the newest status, whether rt-core was
/// ever enabled, a worker recovery under way, and the commanded-speed check.
struct Watch {
    t0: Instant,
    warm: Instant,
    /// Seconds per policy tick.
    tick_s: f64,
    last: Option<RtStatus>,
    enabled_once: bool,
    /// A worker restart (killed at this instant) waiting for rt-core to follow again.
    recovering: Option<Instant>,
    commands: CommandCheck,
}

impl Watch {
    /// Takes what arrived: Proprio (measured positions and speeds against the limits), Action
    /// (commanded speeds) and RtStatus (states, episodes, recoveries).
    fn drain(
        &mut self,
        proprio: &vca_bus::Subscriber<Proprio>,
        actions: &vca_bus::Subscriber<Action>,
        status: &vca_bus::Subscriber<RtStatus>,
        limits: &Limits,
        report: &mut Report,
    ) {
        let at = || self.t0.elapsed().as_secs_f64();
        while let Ok(Some(p)) = proprio.try_recv() {
            report.proprio_checked += 1;
            limits.check(&p.msg, report, at());
        }
        while let Ok(Some(a)) = actions.try_recv() {
            self.commands.on_action(a.msg.t_obs, a.msg.values);
        }
        while let Ok(Some(s)) = status.try_recv() {
            let s = s.msg;
            *report
                .state_samples
                .entry(format!("{:?}", s.state))
                .or_default() += 1;
            if let Some(prev) = &self.last
                && prev.state != s.state
            {
                report.transitions += 1;
            }
            report.episodes.on_status(
                at(),
                s.state,
                s.estop_source,
                &s.estop_reason,
                f64::from(s.loop_stats.period_max_us) / 1000.0,
            );
            self.commands.on_status(s.policy_tick, s.state);
            if commanded(s.state) {
                self.enabled_once = true;
            }
            if let Some(since) = self.recovering
                && s.worker_alive
                && commanded(s.state)
            {
                report.recoveries_s.push(since.elapsed().as_secs_f64());
                self.recovering = None;
            }
            if Instant::now() >= self.warm {
                report.period_window(
                    f64::from(s.loop_stats.period_p99_us),
                    f64::from(s.loop_stats.period_max_us),
                );
            }
            if report.first_status.is_none() && Instant::now() >= self.warm {
                report.first_status = Some(s.clone());
            }
            self.last = Some(s);
        }
        self.commands.judge(limits, self.tick_s, report);
        report.commands_unjudged = self.commands.unjudged;
    }

    /// The operator's command for now: ClearFault while latched (noted for the episode's
    /// clear time), Enable while disabled, heartbeats otherwise.
    async fn operator(
        &mut self,
        commands: &vca_bus::Publisher<OperatorCommand>,
        seq: u64,
        report: &mut Report,
    ) {
        let kind = match self.last.as_ref().map(|s| s.state) {
            Some(s) if faulted(s) => CommandKind::ClearFault,
            Some(RtState::Disabled) | None => CommandKind::Enable,
            _ => CommandKind::Heartbeat,
        };
        let c = OperatorCommand {
            header: Header::new(Time::now(), "vca-soak"),
            seq,
            operator_id: "vca-soak".into(),
            command: kind,
            ..OperatorCommand::default()
        };
        if commands.put(&c).await.is_err() {
            report.bus_errors += 1;
        } else if kind == CommandKind::ClearFault {
            report
                .episodes
                .on_clear_sent(self.t0.elapsed().as_secs_f64());
        }
    }
}

#[cfg(test)]
pub(crate) mod tests_support {
    use super::*;

    /// Options for the unit tests of the soak's modules (nothing is run with them).
    pub(crate) fn options() -> Options {
        Options {
            duration: Duration::from_secs(1),
            seed: 1,
            bin_dir: PathBuf::from("."),
            config: PathBuf::from("sim.toml"),
            noise: HubNoise::default(),
            prompt_every_s: 0.0,
            reset_every_s: 0.0,
            restart_every_s: 0.0,
            fps: 1.0,
            warmup_s: 0.0,
            rss_growth_mib: 16.0,
            rss_growth_fraction: 0.1,
            feedback_ms: 100,
            strict: false,
            max_latched_s: 30.0,
            work_dir: PathBuf::from("."),
        }
    }
}
