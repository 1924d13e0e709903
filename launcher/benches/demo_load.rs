//! Whole-demo CPU use and real time: `vca demo` (the simulated drives of both arms, `vca-rt`,
//! `vca-sim-scene` at its default 30 camera frames per second for three cameras, and the
//! operator console when `vca-console` is built beside `vca`) runs for `VCA_BENCH_DEMO_S`
//! seconds (default 60) while this process, on the bus, clicks one block after another (each
//! once the previous one is placed), so the arms keep working.
//!
//! Per process, CPU % of one core over the run (from `/proc/PID/stat` utime + stime, the first
//! and last 5 s left out); whether it keeps real time: servo deadline misses (RtStatus
//! `loop_stats.overruns`, summed over its windows), the servo period p99 (worst window), and
//! the camera frame rate vca-sim-scene achieved (WorkerHealth `frames_received`). Prints
//! `name value unit` lines.
//!
//! `cargo bench -p vca-launcher --bench demo_load` (release; the sibling binaries must be built
//! in release too: `cargo build --release -p vca-launcher -p vca-rt-core -p vca-sim-mock
//! -p vca-sim-scene -p vca-console --bins`). `VCA_BIN_DIR=<folder>` measures the binaries
//! there instead (e.g. a debug-built benchmark measuring `$CARGO_TARGET_DIR/release`).

#[path = "../tests/common/mod.rs"]
mod common;

use std::collections::BTreeMap;
use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::sync::mpsc::channel;
use std::time::{Duration, Instant};

use common::{
    click, click_point, scene_for, sibling, siblings_built, sim_config, sim_config_as_shipped,
};
use vca_bus::{Bus, BusConfig, topics};

/// utime + stime of `pid`, clock ticks; `None` once it is gone.
fn cpu_ticks(pid: u32) -> Option<u64> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // Fields after the command name (which may contain spaces), from field 3 on.
    let rest = &stat[stat.rfind(')')? + 2..];
    let f: Vec<&str> = rest.split_whitespace().collect();
    Some(f.get(11)?.parse::<u64>().ok()? + f.get(12)?.parse::<u64>().ok()?)
}

/// The parent pid of `pid`.
fn ppid(pid: u32) -> Option<u32> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    let rest = &stat[stat.rfind(')')? + 2..];
    rest.split_whitespace().nth(1)?.parse().ok()
}

/// `root` and its children (one level: the demo starts every process itself), with names.
fn family(root: u32) -> Vec<(u32, String)> {
    let mut out = vec![(root, "vca".to_owned())];
    for e in std::fs::read_dir("/proc").unwrap().flatten() {
        let Some(pid) = e.file_name().to_str().and_then(|s| s.parse::<u32>().ok()) else {
            continue;
        };
        if ppid(pid) == Some(root) {
            let name = std::fs::read_to_string(format!("/proc/{pid}/comm"))
                .unwrap_or_default()
                .trim()
                .to_owned();
            out.push((pid, name));
        }
    }
    out
}

/// When, each process's (name, CPU ticks) by pid, and vca-sim-scene's frames so far.
type Sample = (Instant, BTreeMap<u32, (String, u64)>, u64);

fn clock_ticks_per_s() -> f64 {
    Command::new("getconf")
        .arg("CLK_TCK")
        .output()
        .ok()
        .and_then(|o| String::from_utf8(o.stdout).ok())
        .and_then(|s| s.trim().parse().ok())
        .unwrap_or(100.0)
}

fn main() {
    if std::env::args().any(|a| a == "--list") {
        return;
    }
    let seconds: f64 = std::env::var("VCA_BENCH_DEMO_S")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(60.0);
    siblings_built(&["vca-rt", "vca-sim-drives", "vca-sim-scene"]);
    let with_console = sibling("vca-console").exists();
    let dir = tempfile::tempdir().unwrap();
    // `VCA_BENCH_RELAXED_WATCHDOGS=1`: the tests' tenfold drive watchdogs (for a machine too
    // loaded for 20 ms feedback), else config/sim.toml as shipped.
    let relaxed = std::env::var_os("VCA_BENCH_RELAXED_WATCHDOGS").is_some_and(|v| v == "1");
    let config = if relaxed {
        sim_config(dir.path())
    } else {
        sim_config_as_shipped(dir.path())
    };
    println!("demo_relaxed_watchdogs {} bool", u8::from(relaxed));
    let mut scene = scene_for(&config, 1);
    let ids: Vec<u16> = scene.objects.iter().map(|o| o.id).collect();
    let clicks: Vec<(f32, f32)> = ids.iter().map(|&id| click_point(&mut scene, id)).collect();

    let mut demo = Command::new(common::vca_exe());
    demo.arg("demo").arg("--config").arg(&config).args([
        "--seed",
        "1",
        "--duration-s",
        &format!("{}", seconds + 10.0),
    ]);
    if with_console {
        demo.args(["--console-bind", "127.0.0.1:0"]);
    } else {
        demo.arg("--no-console");
    }
    let mut child = demo.stdout(Stdio::piped()).spawn().unwrap();
    let (tx, lines) = channel::<String>();
    let out = child.stdout.take().unwrap();
    std::thread::spawn(move || {
        for l in BufReader::new(out).lines().map_while(Result::ok) {
            if tx.send(l).is_err() {
                break;
            }
        }
    });
    // Up: rt-core homed and the scene running.
    let deadline = Instant::now() + Duration::from_secs(90);
    loop {
        let l = lines
            .recv_timeout(deadline.saturating_duration_since(Instant::now()))
            .expect("vca demo did not come up within 90 s");
        if l.starts_with("running:") {
            break;
        }
    }
    let mut bus_cfg = BusConfig::load(&config).unwrap();
    bus_cfg.zenoh.connect = std::mem::take(&mut bus_cfg.zenoh.listen);
    bus_cfg.zenoh.listen = vec!["tcp/127.0.0.1:0".into()];
    let bus = Bus::open_blocking(&bus_cfg).unwrap();
    let k = bus.keys().clone();
    let prompts = bus.publisher(topics::prompt(&k)).unwrap();
    let status = bus.subscriber(topics::status(&k)).unwrap();
    let health = bus.subscriber(topics::worker_health(&k)).unwrap();

    let hz = clock_ticks_per_s();
    let start = Instant::now();
    let warmup = Duration::from_secs(5);
    let end = Duration::from_secs_f64(seconds - 5.0).max(warmup + Duration::from_secs(1));
    let mut first: Option<Sample> = None;
    let mut last: Option<Sample> = None;
    let (mut overruns, mut windows, mut worst_p99, mut p50s) = (0u64, 0u64, 0.0f32, Vec::new());
    let mut frames = 0u64;
    let (mut next_click, mut placed, mut clicked) = (0usize, 0u64, false);
    let sample = |frames: u64, pid: u32| {
        let map: BTreeMap<u32, (String, u64)> = family(pid)
            .into_iter()
            .filter_map(|(p, n)| Some((p, (n, cpu_ticks(p)?))))
            .collect();
        (Instant::now(), map, frames)
    };
    while start.elapsed() < Duration::from_secs_f64(seconds) {
        while let Ok(l) = lines.try_recv() {
            if l.contains("at_goal=true") {
                placed += 1;
                clicked = false;
            }
            if l.contains("no object") || l.contains("prompt ignored") {
                clicked = false;
            }
        }
        if !clicked && next_click < clicks.len() {
            let (x, y) = clicks[next_click];
            next_click += 1;
            prompts
                .put_blocking(&click(next_click as u64, x, y))
                .unwrap();
            clicked = true;
        }
        while let Ok(Some(s)) = status.try_recv() {
            let s = s.msg;
            if start.elapsed() > warmup {
                overruns += s.loop_stats.overruns;
                windows += 1;
                worst_p99 = worst_p99.max(s.loop_stats.period_p99_us);
                p50s.push(s.loop_stats.period_p50_us);
            }
        }
        while let Ok(Some(h)) = health.try_recv() {
            if h.msg.header.frame_id == "vca-sim-scene" {
                frames = h.msg.frames_received;
            }
        }
        if first.is_none() && start.elapsed() >= warmup {
            first = Some(sample(frames, child.id()));
        }
        if start.elapsed() >= end && last.is_none() {
            last = Some(sample(frames, child.id()));
        }
        if let Ok(Some(st)) = child.try_wait() {
            panic!("vca demo exited early ({st})");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let (t0, c0, f0) = first.unwrap();
    let (t1, c1, f1) = last.unwrap_or_else(|| sample(frames, child.id()));
    let dt = (t1 - t0).as_secs_f64();
    let mut total = 0.0;
    let mut per_name: BTreeMap<String, (f64, u32)> = BTreeMap::new();
    for (pid, (name, ticks1)) in &c1 {
        let ticks0 = c0.get(pid).map_or(0, |c| c.1);
        let pct = ticks1.saturating_sub(ticks0) as f64 / hz / dt * 100.0;
        total += pct;
        let e = per_name.entry(name.replace('-', "_")).or_default();
        e.0 += pct;
        e.1 += 1;
    }
    // Percent of one core; a name that runs as several processes (the drives) is their sum.
    for (name, (pct, n)) in &per_name {
        println!("demo_cpu_{name} {pct:.1} %");
        if *n > 1 {
            println!("demo_processes_{name} {n} count");
        }
    }
    println!("demo_cpu_total {total:.1} %");
    println!("demo_cpu_window {dt:.1} s");
    println!("demo_console_running {} bool", u8::from(with_console));
    println!("demo_servo_deadline_misses {overruns} count");
    println!("demo_servo_status_windows {windows} count");
    p50s.sort_by(f32::total_cmp);
    if let Some(p) = p50s.get(p50s.len() / 2) {
        println!("demo_servo_period_p50_median {p:.0} us");
    }
    println!("demo_servo_period_p99_worst_window {worst_p99:.0} us");
    // Three cameras per rendered snapshot.
    println!(
        "demo_camera_fps_achieved {:.1} Hz",
        (f1.saturating_sub(f0)) as f64 / 3.0 / dt
    );
    println!("demo_camera_fps_asked 30 Hz");
    println!("demo_blocks_placed {placed} count");
    drop(bus);
    let _ = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status();
    let _ = child.wait();
}
