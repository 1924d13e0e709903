//! `vca collect`: a data-collection session (demonstrations by teleoperation, as the paper
//! collects them) as separate processes over zenoh:
//!
//! - the drives: `vca-sim-drives` for every `udp:` CAN bus of the config (simulated), nothing
//!   for real buses;
//! - the master arms: the config's `[teleop] masters` (GELLO calibrations naming their serial
//!   ports), or simulated ones ([`crate::sim_masters`]) when it names none or with
//!   `--sim-masters`;
//! - `vca-rt` following the master arms from the first Enable (`start_in_teleop`);
//! - `vca-camera` (V4L2 per `[camera_capture.*]`, synthetic frames otherwise);
//! - `vca-ml --role tracker` as the mask server (masks of the clicked classes at every frame);
//! - `vca-record` (one MCAP file per episode into `--out`).
//!
//! It plays the present operator (Enable, heartbeats every 200 ms) so that rt-core follows the
//! masters; episodes are started, stopped and discarded with `vca episode` (or the console),
//! prompts sent with `vca prompt`. It prints `ready` once rt-core follows the masters, rt-core's
//! state every 5 s, and at the end `name value unit` figures: the master arms' loop rate (with
//! simulated masters) and the lag from the master arm to the commanded action (with the
//! scripted motion). Session files (the derived configs, simulated calibrations) go to
//! `<out>/.session/`.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use clap::Args;
use toml::{Table, Value};
use vca_bus::topics;
use vca_protocol::msg::*;

use super::sim_drives;
use crate::process::{self, Output, Process, sibling};
use crate::sim_masters::{Motion, SimMasters, scripted_pose};

/// `vca collect`: record demonstrations by teleoperation.
#[derive(Debug, Args)]
pub(crate) struct CollectArgs {
    /// Robot config. Its `[teleop] masters` name the GELLO calibrations (hardware); without
    /// them the master arms are simulated.
    #[arg(long, default_value = "config/sim.toml")]
    config: PathBuf,
    /// Folder of the recorded episodes (one MCAP file each).
    #[arg(long, default_value = "episodes")]
    out: PathBuf,
    /// Simulated master arms even when the config names real ones.
    #[arg(long)]
    sim_masters: bool,
    /// Baud rate of the simulated master arms (their answers take the wire time of this rate).
    #[arg(long, default_value_t = 1_000_000)]
    master_baud: u32,
    /// What the simulated master arms do: `sine` (the scripted motion) or `still`.
    #[arg(long, value_enum, default_value_t = Motion::Sine)]
    master_motion: Motion,
    /// Run the tracker with random weights (no checkpoint needed; the masks are meaningless).
    #[arg(long)]
    tracker_random_weights: bool,
    /// Start no tracker (no masks are recorded).
    #[arg(long)]
    no_tracker: bool,
    /// Synthetic camera frames whatever the config says (no video devices needed).
    #[arg(long)]
    synthetic_cameras: bool,
    /// Seconds to run; 0 runs until Ctrl-C or SIGTERM.
    #[arg(long, default_value_t = 0.0)]
    duration_s: f64,
    /// Ask for SCHED_FIFO and mlockall for rt-core's servo thread (needs the permissions).
    #[arg(long)]
    realtime: bool,
}

/// `[[arm]] home` of every arm (joints, rad, then the gripper opening), in config order.
fn arm_homes(table: &Table, config: &Path) -> Result<Vec<Vec<f64>>> {
    let arms = table
        .get("arm")
        .and_then(Value::as_array)
        .with_context(|| format!("{}: no [[arm]]", config.display()))?;
    arms.iter()
        .enumerate()
        .map(|(i, arm)| {
            let joints = arm
                .get("joint")
                .and_then(Value::as_array)
                .map_or(0, Vec::len);
            let home: Vec<f64> = arm
                .get("home")
                .and_then(Value::as_array)
                .with_context(|| {
                    format!(
                        "{}: arm {i} has no home (the simulated master arms start there)",
                        config.display()
                    )
                })?
                .iter()
                .map(|v| v.as_float().or_else(|| v.as_integer().map(|i| i as f64)))
                .collect::<Option<_>>()
                .with_context(|| format!("{}: arm {i}: home must be numbers", config.display()))?;
            if home.len() != joints + 1 {
                bail!(
                    "{}: arm {i}: home has {} values for {joints} joints and the gripper",
                    config.display(),
                    home.len()
                );
            }
            Ok(home)
        })
        .collect()
}

/// `path` resolved against the config's folder.
fn resolve(config: &Path, path: &str) -> PathBuf {
    let p = Path::new(path);
    if p.is_absolute() {
        p.to_owned()
    } else {
        config
            .parent()
            .unwrap_or(Path::new("."))
            .join(p)
            .canonicalize()
            .unwrap_or_else(|_| config.parent().unwrap_or(Path::new(".")).join(p))
    }
}

fn table_mut<'a>(t: &'a mut Table, key: &str) -> &'a mut Table {
    let v = t.entry(key).or_insert_with(|| Value::Table(Table::new()));
    if !v.is_table() {
        *v = Value::Table(Table::new());
    }
    v.as_table_mut().expect("a table")
}

/// The config files of the session, written into `session`: rt-core's (the masters, following
/// them from the first Enable, the URDF path made absolute) and the peers' (joining rt-core's
/// zenoh endpoints instead of listening on them).
struct SessionConfigs {
    rt: PathBuf,
    peer: PathBuf,
    /// rt-core's zenoh listen endpoints.
    rt_endpoints: Vec<String>,
}

fn session_configs(
    config: &Path,
    table: &Table,
    masters: &[PathBuf],
    session: &Path,
) -> Result<SessionConfigs> {
    let mut base = table.clone();
    if let Some(urdf) = base
        .get("robot")
        .and_then(|r| r.get("urdf"))
        .and_then(Value::as_str)
    {
        let abs = resolve(config, urdf).display().to_string();
        table_mut(&mut base, "robot").insert("urdf".into(), Value::String(abs));
    }
    let mut rt = base.clone();
    {
        let teleop = table_mut(&mut rt, "teleop");
        teleop.insert("start_in_teleop".into(), Value::Boolean(true));
        teleop.insert(
            "masters".into(),
            Value::Array(
                masters
                    .iter()
                    .map(|p| Value::String(p.display().to_string()))
                    .collect(),
            ),
        );
    }
    let rt_endpoints: Vec<String> = base
        .get("zenoh")
        .and_then(|z| z.get("listen"))
        .and_then(Value::as_array)
        .map(|a| {
            a.iter()
                .filter_map(Value::as_str)
                .map(str::to_owned)
                .collect()
        })
        .unwrap_or_default();
    if rt_endpoints.is_empty() {
        bail!(
            "{}: [zenoh] listen is empty: the session's processes join rt-core there",
            config.display()
        );
    }
    let mut peer = base;
    {
        let z = table_mut(&mut peer, "zenoh");
        z.insert(
            "connect".into(),
            Value::Array(rt_endpoints.iter().cloned().map(Value::String).collect()),
        );
        z.insert(
            "listen".into(),
            Value::Array(vec![Value::String("tcp/127.0.0.1:0".into())]),
        );
    }
    let write = |name: &str, t: &Table| -> Result<PathBuf> {
        let path = session.join(name);
        std::fs::write(&path, toml::to_string(t)?)
            .with_context(|| format!("writing {}", path.display()))?;
        Ok(path)
    };
    Ok(SessionConfigs {
        rt: write("rt.toml", &rt)?,
        peer: write("peer.toml", &peer)?,
        rt_endpoints,
    })
}

/// Starts `cmd` as `name`, its stderr forwarded; when `ready_marker` is given, waits (up to
/// `wait`) for a line of its stderr containing it, and goes on with a warning without one.
fn spawn(
    name: &'static str,
    cmd: Command,
    ready_marker: Option<&str>,
    wait: Duration,
) -> Result<Process> {
    let started = process::start(name, cmd, Output::Stderr, wait, |l| {
        ready_marker.is_some_and(|m| l.contains(m))
    })?;
    if ready_marker.is_some() && started.ready.is_none() {
        tracing::warn!(
            process = name,
            "no ready line within {} s; going on",
            wait.as_secs()
        );
    }
    Ok(started.process)
}

/// `udp:` CAN buses of the config: (name, hub address).
fn udp_buses(table: &Table) -> Vec<(String, String)> {
    table
        .get("can_bus")
        .and_then(Value::as_array)
        .map(|buses| {
            buses
                .iter()
                .filter_map(|b| {
                    let name = b.get("name")?.as_str()?;
                    let hub = b.get("interface")?.as_str()?.strip_prefix("udp:")?;
                    Some((name.to_owned(), hub.to_owned()))
                })
                .collect()
        })
        .unwrap_or_default()
}

/// Best lag (ns, 0..=500 ms in 1 ms steps) and RMS error (rad and opening units) between the
/// commanded actions `(stamp_ns, values)` and the scripted master pose at `stamp - lag`.
pub(crate) fn fit_lag(actions: &[(u64, Vec<f32>)], homes: &[Vec<f64>]) -> Option<(u64, f64)> {
    if actions.is_empty() {
        return None;
    }
    let mut pose: Vec<Vec<f64>> = homes.iter().map(|h| vec![0.0; h.len()]).collect();
    let mut best: Option<(u64, f64)> = None;
    for lag_ms in 0..=500u64 {
        let lag = lag_ms * 1_000_000;
        let (mut sum, mut n) = (0.0, 0usize);
        for (stamp, values) in actions {
            let t = stamp.saturating_sub(lag);
            let mut at = 0;
            for (h, p) in homes.iter().zip(pose.iter_mut()) {
                scripted_pose(h, t, p);
                for &q in p.iter() {
                    if let Some(&v) = values.get(at) {
                        sum += (f64::from(v) - q).powi(2);
                        n += 1;
                    }
                    at += 1;
                }
            }
        }
        let rms = (sum / n.max(1) as f64).sqrt();
        if best.is_none_or(|(_, b)| rms < b) {
            best = Some((lag, rms));
        }
    }
    best
}

/// An error naming the first child process that has exited.
fn exited(processes: &mut [Process]) -> Result<()> {
    for p in processes.iter_mut() {
        if let Ok(Some(st)) = p.child.try_wait() {
            bail!("{} exited ({st}); stopping the session", p.name);
        }
    }
    Ok(())
}

/// `vca collect` (see the module documentation).
pub(crate) async fn run(a: CollectArgs) -> Result<()> {
    let config = a.config.as_path();
    let text =
        std::fs::read_to_string(config).with_context(|| format!("reading {}", config.display()))?;
    let table: Table =
        toml::from_str(&text).with_context(|| format!("parsing {}", config.display()))?;
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    let out = std::path::absolute(&a.out)?;
    let session = out.join(".session");
    std::fs::create_dir_all(&session).with_context(|| format!("creating {}", session.display()))?;

    let configured: Vec<PathBuf> = table
        .get("teleop")
        .and_then(|t| t.get("masters"))
        .and_then(Value::as_array)
        .map(|a| {
            a.iter()
                .filter_map(Value::as_str)
                .map(|p| resolve(config, p))
                .collect()
        })
        .unwrap_or_default();
    let homes = arm_homes(&table, config)?;
    let sim = a.sim_masters || configured.is_empty();
    let masters = if sim {
        Some(SimMasters::start(
            &session,
            &homes,
            a.master_motion,
            a.master_baud,
        )?)
    } else {
        None
    };
    let master_files = masters
        .as_ref()
        .map_or(configured, |m| m.calibrations().to_vec());
    let cfgs = session_configs(config, &table, &master_files, &session)?;

    let mut processes = Vec::new();
    for (name, hub) in udp_buses(&table) {
        tracing::info!(bus = %name, %hub, "starting 7 simulated drives");
        processes.push(sim_drives(&hub, &name)?);
    }
    let mut rt = Command::new(sibling("vca-rt")?);
    rt.arg("--config").arg(&cfgs.rt);
    if !a.realtime {
        rt.args(["--rt-priority", "0", "--no-mlock"]);
    }
    processes.push(spawn("vca-rt", rt, None, Duration::ZERO)?);
    let mut rec = Command::new(sibling("vca-record")?);
    rec.arg("--config").arg(&cfgs.peer).arg("--out").arg(&out);
    for e in &cfgs.rt_endpoints {
        rec.arg("--connect").arg(e);
    }
    processes.push(spawn(
        "vca-record",
        rec,
        Some("waiting for StartEpisode"),
        Duration::from_secs(30),
    )?);
    let mut cam = Command::new(sibling("vca-camera")?);
    cam.arg("--config").arg(&cfgs.peer);
    if a.synthetic_cameras {
        cam.arg("--synthetic");
    }
    processes.push(spawn("vca-camera", cam, None, Duration::ZERO)?);
    if !a.no_tracker {
        let mut ml = Command::new(sibling("vca-ml").context(
            "vca-ml is built with libtorch: scripts/cargo-torch build -p vca-ml-worker --bin vca-ml \
             (or pass --no-tracker)",
        )?);
        ml.arg("--config").arg(config).args(["--role", "tracker"]);
        for e in &cfgs.rt_endpoints {
            ml.args(["--connect", e]);
        }
        ml.args(["--listen", "tcp/127.0.0.1:0"]);
        if a.tracker_random_weights {
            ml.args(["--random-weights", "tiny"]);
        }
        processes.push(spawn("vca-ml", ml, None, Duration::ZERO)?);
    }

    let bus = crate::episode::join(config).await?;
    let k = bus.keys().clone();
    let proprio = bus.subscriber(topics::proprio(&k))?;
    let status = bus.subscriber(topics::status(&k))?;
    let commands = bus.publisher(topics::command(&k))?;
    let up = Instant::now();
    loop {
        exited(&mut processes)?;
        if tokio::time::timeout(Duration::from_secs(1), proprio.next())
            .await
            .is_ok_and(|r| r.is_ok())
        {
            break;
        }
        if up.elapsed() > Duration::from_secs(60) {
            bail!("rt-core did not come up within 60 s");
        }
    }

    // The present operator: Enable with every heartbeat until rt-core is enabled.
    let enabled = Arc::new(AtomicBool::new(false));
    let beats_enabled = enabled.clone();
    let beats = tokio::spawn(async move {
        for seq in 1u64.. {
            let beat = OperatorCommand {
                header: Header::new(Time::now(), "vca-collect"),
                seq,
                operator_id: "vca-collect".into(),
                command: if beats_enabled.load(Ordering::Relaxed) {
                    CommandKind::Heartbeat
                } else {
                    CommandKind::Enable
                },
                ..OperatorCommand::default()
            };
            if let Err(e) = commands.put(&beat).await {
                tracing::warn!(%e, "operator heartbeat not sent");
            }
            tokio::time::sleep(Duration::from_millis(200)).await;
        }
    });
    let mut last_state = None;
    let following = loop {
        exited(&mut processes)?;
        if let Ok(s) = tokio::time::timeout(Duration::from_secs(1), status.next()).await {
            let s = s?.msg;
            if last_state != Some((s.state, s.teleop)) {
                tracing::info!(state = ?s.state, teleop = s.teleop, "rt-core");
                last_state = Some((s.state, s.teleop));
            }
            if s.teleop && matches!(s.state, RtState::Idle | RtState::Executing) {
                break s;
            }
            if s.state == RtState::EStop {
                bail!(
                    "rt-core latched EStop while starting ({:?}: {}); a loaded machine can miss \
                     the drive feedback deadline: try again, or with --realtime",
                    s.estop_source,
                    s.estop_reason
                );
            }
        }
        if up.elapsed() > Duration::from_secs(120) {
            bail!("rt-core did not follow the master arms within 120 s of its start");
        }
    };
    enabled.store(true, Ordering::Relaxed);
    tracing::info!(state = ?following.state, "rt-core follows the master arms");
    if !a.no_tracker {
        // The tracker loads its model before it subscribes: ready only once it reports.
        let health = bus.subscriber(topics::worker_health(&k))?;
        loop {
            exited(&mut processes)?;
            if tokio::time::timeout(Duration::from_secs(1), health.next())
                .await
                .is_ok_and(|r| r.is_ok())
            {
                break;
            }
            if up.elapsed() > Duration::from_secs(240) {
                bail!("vca-ml sent no WorkerHealth within 240 s of the start");
            }
        }
        tracing::info!("the tracker is up");
    }
    // Subscribed only now and drained every 5 ms: a full FIFO would hold zenoh's receive task.
    let actions = bus.subscriber(topics::action(&k))?;
    println!(
        "masters: {}",
        if sim {
            format!(
                "simulated ({:?} motion, {} baud)",
                a.master_motion, a.master_baud
            )
        } else {
            format!("{}", master_files.len())
        }
    );
    println!("recording into {}", a.out.display());
    println!(
        "episodes: vca episode start --config {c} --task NAME [--note TEXT]; \
         vca episode stop --config {c} [--outcome success|failure|aborted]; \
         vca episode discard --config {c}",
        c = config.display()
    );
    println!(
        "prompts: vca prompt --config {} --class 0 --xy X,Y",
        config.display()
    );
    println!("ready");

    let start = Instant::now();
    let sim_sine = sim && a.master_motion == Motion::Sine;
    let mut teleop_actions: Vec<(u64, Vec<f32>)> = Vec::new();
    let mut last_status: Option<RtStatus> = None;
    let mut last_print = Instant::now();
    let duration = (a.duration_s > 0.0).then(|| Duration::from_secs_f64(a.duration_s));
    let mut sigterm = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())
        .context("installing the SIGTERM handler")?;
    let mut interrupted = std::pin::pin!(tokio::signal::ctrl_c());
    loop {
        if duration.is_some_and(|d| start.elapsed() >= d) {
            break;
        }
        exited(&mut processes)?;
        while let Ok(Some(s)) = status.try_recv() {
            last_status = Some(s.msg);
        }
        while let Ok(Some(act)) = actions.try_recv() {
            // The last minute of teleoperated actions, for the lag fit.
            if sim_sine && act.msg.source == ActionSource::Teleop {
                let stamp = u64::try_from(act.msg.header.stamp.as_nanos()).unwrap_or(0);
                teleop_actions.push((stamp, act.msg.values));
                if teleop_actions.len() > 3000 {
                    teleop_actions.drain(..1000);
                }
            }
        }
        if let Some(s) = &last_status
            && s.state == RtState::EStop
        {
            bail!(
                "rt-core latched EStop ({:?}: {}); stopping the session",
                s.estop_source,
                s.estop_reason
            );
        }
        if last_print.elapsed() >= Duration::from_secs(5) {
            last_print = Instant::now();
            if let Some(s) = &last_status {
                println!(
                    "t={:5.1}s state={:?} teleop={} loop p99={:.0} us",
                    start.elapsed().as_secs_f64(),
                    s.state,
                    s.teleop,
                    s.loop_stats.period_p99_us
                );
            }
        }
        tokio::select! {
            _ = tokio::time::sleep(Duration::from_millis(5)) => {}
            _ = &mut interrupted => {
                tracing::info!("interrupted; stopping the session");
                break;
            }
            _ = sigterm.recv() => {
                tracing::info!("SIGTERM; stopping the session");
                break;
            }
        }
    }
    println!("collect_duration {:.1} s", start.elapsed().as_secs_f64());
    if let Some(m) = &masters {
        for (arm, (rate, n)) in m
            .sync_read_rates_hz()
            .iter()
            .zip(m.sync_reads())
            .enumerate()
        {
            println!(
                "collect_master_loop_rate_arm{arm} {rate:.1} Hz ({n} sync reads at {} baud)",
                a.master_baud
            );
        }
    }
    if let Some((lag, rms)) = fit_lag(&teleop_actions, &homes) {
        println!(
            "collect_master_to_action_lag {:.0} ms (fit over {} actions)",
            lag as f64 / 1e6,
            teleop_actions.len()
        );
        println!("collect_master_to_action_rms {rms:.4} rad");
    }
    if let Some(s) = &last_status {
        println!(
            "collect_servo_period_p99 {:.0} us",
            s.loop_stats.period_p99_us
        );
    }
    beats.abort();
    if let Err(e) = bus.close().await {
        tracing::warn!(%e, "closing the zenoh session");
    }
    // In reverse start order: the tracker, the cameras, the recorder (SIGTERM finishes an
    // open episode as aborted), rt-core, the drives.
    while let Some(p) = processes.pop() {
        drop(p);
    }
    drop(masters);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_lag_fit_finds_the_delay_of_a_delayed_script() {
        let homes = vec![vec![0.0, -1.5, 1.5, -1.0, -1.5, 0.5, 1.0]];
        let delay = 37_000_000u64;
        let actions: Vec<(u64, Vec<f32>)> = (0..200u64)
            .map(|i| {
                let t = 1_000_000_000_000 + i * 20_000_000;
                let mut q = vec![0.0; 7];
                scripted_pose(&homes[0], t - delay, &mut q);
                (t, q.iter().map(|&v| v as f32).collect())
            })
            .collect();
        let (lag, rms) = fit_lag(&actions, &homes).unwrap();
        assert_eq!(lag, delay);
        assert!(rms < 1e-6, "{rms}");
    }

    #[test]
    fn session_configs_follow_the_masters_and_join_rt_core() {
        let dir = tempfile::tempdir().unwrap();
        let config = dir.path().join("robot.toml");
        let text = "[robot]\nname = \"r\"\nurdf = \"x.urdf\"\n[zenoh]\nlisten = [\"tcp/127.0.0.1:7000\"]\n\
                    [teleop]\nstart_in_teleop = false\nmax_sample_age_ms = 100\n";
        let table: Table = toml::from_str(text).unwrap();
        let m = vec![dir.path().join("a.toml"), dir.path().join("b.toml")];
        let c = session_configs(&config, &table, &m, dir.path()).unwrap();
        let rt: Table = toml::from_str(&std::fs::read_to_string(&c.rt).unwrap()).unwrap();
        assert_eq!(rt["teleop"]["start_in_teleop"].as_bool(), Some(true));
        assert_eq!(rt["teleop"]["max_sample_age_ms"].as_integer(), Some(100));
        assert_eq!(rt["teleop"]["masters"].as_array().unwrap().len(), 2);
        assert_eq!(
            rt["robot"]["urdf"].as_str().unwrap(),
            dir.path().join("x.urdf").display().to_string()
        );
        assert_eq!(
            rt["zenoh"]["listen"][0].as_str(),
            Some("tcp/127.0.0.1:7000")
        );
        let peer: Table = toml::from_str(&std::fs::read_to_string(&c.peer).unwrap()).unwrap();
        assert_eq!(
            peer["zenoh"]["connect"][0].as_str(),
            Some("tcp/127.0.0.1:7000")
        );
        assert_eq!(peer["zenoh"]["listen"][0].as_str(), Some("tcp/127.0.0.1:0"));
        assert_eq!(c.rt_endpoints, vec!["tcp/127.0.0.1:7000".to_owned()]);
    }
}
