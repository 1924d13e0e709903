//! The paper's data-collection session end to end, with real processes: `vca collect` starts the
//! simulated drives (`vca-sim-drives` on UDP CAN), `vca-rt` following two simulated GELLO
//! master arms (Dynamixel chains on ptys, 1 Mbaud wire timing, the scripted motion of
//! `launcher/src/sim_masters.rs`), `vca-camera` (synthetic frames), `vca-ml --role tracker`
//! (random-weight tiny tracker) and `vca-record`. The test starts an episode with
//! `vca episode start`, teleoperates (the scripted masters move), clicks class 0 with
//! `vca prompt`, stops the episode; starts a second one and discards it; then reads the
//! recorded MCAP through the recorder's dataset reader and checks that
//! - the commanded Action stream follows the master trajectory (fitted lag and error printed),
//! - Proprio is recorded at every policy tick, images of every camera, and the dataset yields
//!   samples with fresh frames,
//! - masks of the clicked class exist at every timestep after the prompt, none before it, and
//!   the timesteps before it are marked idle,
//! - the episode metadata holds task, notes and outcome; the discarded episode is absent;
//! - `vca-train --robot` fits vca-small to the robot and the recording and its checkpoint
//!   predicts chunks the robot's action bounds hold (the workflow's plumbing, two steps); in the
//!   slow tier (`VCA_SLOW=1`) `vca demo --policy ml` serves it through vca-ml to vca-rt, which
//!   accepts its chunks,
//! - the Python `mcap` stream reader decodes every message
//!   (python/crosscheck/mcap_truncated_read.py).
//!
//! Figures (rates, lag) are printed, never asserted. Needs the project venv for the Python
//! check (`VCA_SKIP_PY_ORACLES=1` skips it on purpose).

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc::Receiver;
use std::time::{Duration, Instant};

use vca_ml_worker::policy::vca::{Observation, VcaPolicy};
use vca_ml_worker::train::{Dataset as _, EpisodeDataset, EpisodeOptions};
use vca_protocol::msg::{Masks, Proprio};
use vca_protocol::{DecodeLimits, decode};
use vca_recorder::dataset::index::EpisodeIndex;
use vca_recorder::dataset::{Dataset, DatasetOptions};
use vca_robot::action_bounds::ActionBounds;
use vca_robot::config::RobotConfig;

/// The scripted master motion's period and amplitude (launcher/src/sim_masters.rs).
const PERIOD_NS: u64 = 4_000_000_000;
const AMPLITUDE_RAD: f64 = 0.15;

/// The scripted pose of one arm at `t_ns`, as documented by `sim_masters::scripted_pose`.
fn scripted_pose(home: &[f64], t_ns: u64) -> Vec<f64> {
    let p = 2.0 * std::f64::consts::PI * (t_ns % PERIOD_NS) as f64 / PERIOD_NS as f64;
    let n = home.len();
    home.iter()
        .enumerate()
        .map(|(j, h)| {
            if j + 1 == n {
                0.8 + 0.2 * p.cos()
            } else if j < 3 {
                h + AMPLITUDE_RAD * (p + j as f64).sin()
            } else {
                *h
            }
        })
        .collect()
}

fn free_tcp() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

fn free_udp() -> u16 {
    std::net::UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// `target/<profile>/` of this test binary.
fn target_dir() -> PathBuf {
    let exe = std::env::current_exe().unwrap();
    exe.parent().unwrap().parent().unwrap().to_owned()
}

/// The session's binaries of other packages, built first when one is missing (a package's
/// tests only get their own package's binaries; the workspace's test run builds them all).
fn build_binaries() {
    let names = [
        "vca",
        "vca-rt",
        "vca-sim-drives",
        "vca-camera",
        "vca-record",
    ];
    if names.iter().any(|n| !target_dir().join(n).exists()) {
        let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
        let status = Command::new(cargo)
            .args([
                "build",
                "-p",
                "vca-launcher",
                "-p",
                "vca-rt-core",
                "-p",
                "vca-sim-mock",
            ])
            .args(["-p", "vca-hw-drivers", "-p", "vca-recorder"])
            .args(["--bin", "vca", "--bin", "vca-rt", "--bin", "vca-sim-drives"])
            .args(["--bin", "vca-camera", "--bin", "vca-record"])
            .status()
            .unwrap();
        assert!(status.success(), "building the session's binaries");
    }
    // vca collect finds vca-ml next to itself: this package's binary, built for this test.
    assert_eq!(
        Path::new(env!("CARGO_BIN_EXE_vca-ml")).parent().unwrap(),
        target_dir()
    );
}

/// config/sim.toml on private ports, with small cameras at 15 Hz and the tracker on the CPU.
fn write_config(dir: &Path) -> PathBuf {
    let root = vca_test_support::workspace_root();
    let text = std::fs::read_to_string(root.join("config/sim.toml")).unwrap();
    let urdf = root.join("config/bimanual_ur5.urdf");
    let mut text = text
        .replace(
            "tcp/127.0.0.1:7447",
            &format!("tcp/127.0.0.1:{}", free_tcp()),
        )
        .replace("127.0.0.1:20001", &format!("127.0.0.1:{}", free_udp()))
        .replace("127.0.0.1:20002", &format!("127.0.0.1:{}", free_udp()))
        .replace(
            "urdf = \"bimanual_ur5.urdf\"",
            &format!("urdf = {:?}", urdf.display().to_string()),
        )
        .replace("width = 640\nheight = 480", "width = 160\nheight = 120");
    for cam in ["head", "wrist_left", "wrist_right"] {
        text.push_str(&format!("\n[camera_capture.{cam}]\nrate_hz = 15.0\n"));
    }
    text.push_str("\n[ml]\ndevice = \"cpu\"\ntracker_camera = \"head\"\nclasses = 2\n");
    let path = dir.join("sim.toml");
    std::fs::write(&path, text).unwrap();
    path
}

/// Every arm's home (joints, then the gripper opening).
fn homes(config: &Path) -> Vec<Vec<f64>> {
    let t: toml::Table = toml::from_str(&std::fs::read_to_string(config).unwrap()).unwrap();
    t["arm"]
        .as_array()
        .unwrap()
        .iter()
        .map(|a| {
            a["home"]
                .as_array()
                .unwrap()
                .iter()
                .map(|v| v.as_float().unwrap())
                .collect()
        })
        .collect()
}

/// `vca collect`, stopped with SIGTERM when dropped.
struct Session {
    child: Child,
    lines: Receiver<String>,
    log: PathBuf,
}

impl Session {
    fn start(config: &Path, out: &Path, log: PathBuf) -> Session {
        let mut child = Command::new(target_dir().join("vca"))
            .arg("collect")
            .arg("--config")
            .arg(config)
            .arg("--out")
            .arg(out)
            .args(["--tracker-random-weights", "--synthetic-cameras"])
            .env("RUST_LOG", "info,zenoh=warn")
            .stdout(Stdio::piped())
            .stderr(std::fs::File::create(&log).unwrap())
            .spawn()
            .unwrap();
        let stdout = child.stdout.take().unwrap();
        let (tx, lines) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines().map_while(Result::ok) {
                println!("collect: {line}");
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
        Session { child, lines, log }
    }

    fn log_tail(&self) -> String {
        let text = std::fs::read_to_string(&self.log).unwrap_or_default();
        let lines: Vec<&str> = text.lines().collect();
        lines[lines.len().saturating_sub(40)..].join("\n")
    }

    fn wait_ready(&self) {
        let deadline = Instant::now() + Duration::from_secs(120);
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match self.lines.recv_timeout(left) {
                Ok(l) if l == "ready" => return,
                Ok(_) => {}
                Err(_) => panic!(
                    "vca collect not ready within 120 s; its log:\n{}",
                    self.log_tail()
                ),
            }
        }
    }

    /// SIGTERM, then the figure lines it prints as it ends.
    fn stop(mut self) -> Vec<String> {
        let _ = Command::new("kill")
            .arg(self.child.id().to_string())
            .status();
        let deadline = Instant::now() + Duration::from_secs(30);
        while Instant::now() < deadline {
            if let Ok(Some(_)) = self.child.try_wait() {
                break;
            }
            std::thread::sleep(Duration::from_millis(100));
        }
        let mut figures = Vec::new();
        while let Ok(l) = self.lines.recv_timeout(Duration::from_millis(500)) {
            if l.starts_with("collect_") {
                figures.push(l);
            }
        }
        figures
    }
}

impl Drop for Session {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// `vca <args>` (episode commands, prompts), which must succeed.
fn vca(args: &[&str], config: &Path) {
    let out = Command::new(target_dir().join("vca"))
        .args(args)
        .arg("--config")
        .arg(config)
        .env("RUST_LOG", "warn")
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "vca {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

fn now_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_nanos() as u64
}

/// The lag (0..=500 ms) that best explains the actions as the script delayed, its RMS and 99th
/// percentile absolute error.
fn fit_lag(actions: &[(u64, &[f32])], homes: &[Vec<f64>]) -> (u64, f64, f64) {
    let errors = |lag: u64| -> Vec<f64> {
        let mut e = Vec::new();
        for (t, values) in actions {
            let want: Vec<f64> = homes
                .iter()
                .flat_map(|h| scripted_pose(h, t - lag))
                .collect();
            assert_eq!(values.len(), want.len(), "action dimension");
            e.extend(
                values
                    .iter()
                    .zip(&want)
                    .map(|(&v, w)| (f64::from(v) - w).abs()),
            );
        }
        e
    };
    let rms = |e: &[f64]| (e.iter().map(|x| x * x).sum::<f64>() / e.len() as f64).sqrt();
    let lag = (0..=500u64)
        .map(|ms| ms * 1_000_000)
        .min_by(|&a, &b| rms(&errors(a)).total_cmp(&rms(&errors(b))))
        .unwrap();
    let mut e = errors(lag);
    let r = rms(&e);
    e.sort_by(f64::total_cmp);
    (lag, r, e[(e.len() * 99 / 100).min(e.len() - 1)])
}

/// `vca demo --policy ml --masks ground-truth` with the checkpoint trained on this session's
/// recording, on the session's config: the simulated drives, vca-rt, the tabletop
/// (`vca-sim-scene --masks-only`: its 160x120 cameras and the simulator's masks of the click)
/// and vca-ml serving the checkpoint (its frames resized to the model's 64x48), all separate
/// processes. rt-core accepts the worker's chunks and refuses none for its contents; the demo
/// names the fitted model.
fn serve_through_rt_core(config: &Path, ckpt: &Path) {
    if !target_dir().join("vca-sim-scene").exists() {
        let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
        let status = Command::new(cargo)
            .args(["build", "-p", "vca-sim-scene", "--bins"])
            .status()
            .unwrap();
        assert!(status.success(), "building vca-sim-scene");
    }
    let out = Command::new(target_dir().join("vca"))
        .arg("demo")
        .arg("--config")
        .arg(config)
        .args(["--policy", "ml", "--masks", "ground-truth"])
        .arg("--policy-checkpoint")
        .arg(ckpt)
        // The middle of the 160x120 head camera: whatever is there, the policy's chunks flow
        // (what this checks is the path, not the task).
        .args([
            "--seed",
            "1",
            "--fps",
            "10",
            "--no-console",
            "--click",
            "80,60",
        ])
        .args(["--duration-s", "20"])
        .output()
        .unwrap();
    let stdout = vca_test_support::succeeded(&out, "vca demo --policy ml");
    assert!(
        stdout.contains(&format!(
            "policy: vca-small:{} (vca-ml on cpu",
            ckpt.display()
        )),
        "{stdout}"
    );
    assert!(
        vca_test_support::figure(&stdout, "demo_chunks_accepted ") >= 10.0,
        "{stdout}"
    );
    vca_test_support::assert_no_chunk_refused_for_its_contents(&stdout);
}

#[test]
fn a_teleoperated_episode_is_recorded_with_masks_after_the_prompt_and_a_discarded_one_is_gone() {
    build_binaries();
    let dir = tempfile::tempdir().unwrap();
    let config = write_config(dir.path());
    let out = dir.path().join("episodes");
    let session = Session::start(&config, &out, dir.path().join("collect.log"));
    session.wait_ready();

    // Episode 1: teleoperate, idle until the click, then masks; kept.
    vca(
        &[
            "episode",
            "start",
            "--task",
            "pick_block",
            "--note",
            "first demo",
        ],
        &config,
    );
    std::thread::sleep(Duration::from_secs(3));
    let before_prompt = now_ns();
    vca(&["prompt", "--class", "0", "--xy", "80,60"], &config);
    std::thread::sleep(Duration::from_secs(5));
    vca(
        &["episode", "stop", "--outcome", "success", "--note", "clean"],
        &config,
    );
    // Episode 2: discarded.
    vca(&["episode", "start", "--task", "discard_me"], &config);
    std::thread::sleep(Duration::from_secs(2));
    vca(&["episode", "discard"], &config);
    std::thread::sleep(Duration::from_secs(1));
    let log = session.log.clone();
    let figures = session.stop();
    for f in &figures {
        println!("{f}");
    }

    // One episode file, the kept one; nothing left of the discarded one.
    let files: Vec<PathBuf> = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.is_file())
        .collect();
    let names: Vec<String> = files
        .iter()
        .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
        .collect();
    assert_eq!(names.len(), 1, "episode files: {names:?}");
    assert!(
        names[0].contains("pick_block") && names[0].ends_with(".mcap"),
        "{names:?}"
    );
    let path = &files[0];

    // Metadata: task, notes, outcome, the first prompt.
    let cameras: Vec<String> = ["head", "wrist_left", "wrist_right"]
        .map(String::from)
        .to_vec();
    let index = EpisodeIndex::build(path, &cameras, &["head".to_owned()], DecodeLimits::DEFAULT)
        .unwrap_or_else(|e| panic!("{e}; collect log in {}", log.display()));
    let meta = index.file.metadata("vca_episode").unwrap().unwrap();
    assert_eq!(meta["task_name"], "pick_block");
    assert_eq!(meta["operator_note"], "first demo\nclean");
    assert_eq!(meta["outcome"], "success");
    let (start_ns, end_ns): (u64, u64) = (
        meta["start_ns"].parse().unwrap(),
        meta["end_ns"].parse().unwrap(),
    );
    let first_prompt: u64 = meta["first_prompt_ns"].parse().unwrap();
    assert!(first_prompt > before_prompt && first_prompt < end_ns);
    let idle = index.file.metadata("vca_idle").unwrap().unwrap();
    assert_eq!(idle["ended_by"], "prompt");
    let seconds = (end_ns - start_ns) as f64 / 1e9;

    // Proprio at every policy tick; the steps before the prompt idle, after it not.
    let recovered = vca_recorder::recover(path).unwrap();
    assert!(recovered.stopped.is_none(), "{:?}", recovered.stopped);
    let proprio: Vec<Proprio> = recovered
        .messages
        .iter()
        .filter(|m| m.type_name == "vca_msgs/msg/Proprio")
        .map(|m| decode(&m.data, DecodeLimits::DEFAULT).unwrap())
        .collect();
    let ticks: Vec<u64> = proprio.iter().map(|p| p.t_obs).collect();
    let span = ticks.last().unwrap() - ticks.first().unwrap() + 1;
    println!(
        "teleop_session_proprio {:.1} Hz ({} of {span} policy ticks over {seconds:.1} s)",
        ticks.len() as f64 / seconds,
        ticks.len()
    );
    assert!(
        ticks.windows(2).all(|w| w[1] > w[0]),
        "policy ticks not increasing"
    );
    // At least 3 in 4 policy ticks (the rate is 50 Hz: a publisher at half the rate or a lost
    // subscription fails this). Not 90 %: in a loaded CI run (nextest running other tests beside
    // this one, servo period p99 ~10 ms) 87 % of the ticks had a recorded Proprio, 99.8 % on a
    // quieter machine; whether rt-core's publisher or the recorder's subscriber misses them under
    // load is not yet known (noted in docs/data.md).
    assert!(
        ticks.len() as u64 * 4 >= span * 3,
        "{} Proprio for {span} policy ticks",
        ticks.len()
    );
    let steps = &index.steps;
    // Timesteps (a Proprio with its commanded Action): the same 3-in-4 floor as above.
    assert!(steps.len() as u64 * 4 >= span * 3, "steps without actions");
    let (idle_steps, busy_steps): (Vec<_>, Vec<_>) = steps.iter().partition(|s| s.idle);
    assert!(!idle_steps.is_empty() && !busy_steps.is_empty());
    for s in steps {
        assert_eq!(s.idle, s.log_ns < first_prompt, "step at {}", s.log_ns);
    }

    // The commanded actions follow the master arms' trajectory.
    let homes = homes(&config);
    let actions: Vec<(u64, &[f32])> = steps
        .iter()
        .map(|s| (s.t_obs_ns, s.action.as_slice()))
        .collect();
    let (lag, rms, p99) = fit_lag(&actions, &homes);
    println!(
        "teleop_session_master_to_action_lag {:.0} ms (rms {rms:.4} rad, p99 {p99:.4} rad, {} actions)",
        lag as f64 / 1e6,
        actions.len()
    );
    assert!(
        rms < 0.02 && p99 < 0.05,
        "the actions do not follow the masters: lag {lag} ns, rms {rms}, p99 {p99}"
    );

    // Frames of every camera; samples with fresh frames.
    for (c, refs) in cameras.iter().zip(&index.images) {
        println!(
            "teleop_session_frames_{c} {:.1} Hz ({} frames)",
            refs.len() as f64 / seconds,
            refs.len()
        );
        assert!(!refs.is_empty(), "no frame of {c}");
    }
    let dataset = Dataset::open(&out, DatasetOptions::default()).unwrap();
    assert!(dataset.skipped().is_empty(), "{:?}", dataset.skipped());
    println!(
        "teleop_session_samples {} of {} timesteps",
        dataset.len(),
        steps.len()
    );
    assert!(
        dataset.len() * 2 >= steps.len(),
        "most timesteps lack a fresh frame"
    );
    let sample = dataset.get(dataset.len() - 1).unwrap();
    assert_eq!(sample.masks[0].height * sample.masks[0].width, 160 * 120);
    assert!(!sample.idle);

    // Masks of the clicked class: none before the prompt, then at every timestep.
    let masks: Vec<Masks> = recovered
        .messages
        .iter()
        .filter(|m| m.type_name == "vca_msgs/msg/Masks")
        .map(|m| decode(&m.data, DecodeLimits::DEFAULT).unwrap())
        .collect();
    let class0: Vec<u64> = masks
        .iter()
        .filter(|m| m.classes.iter().any(|c| c.class_id == 0))
        .map(|m| m.header.stamp.as_nanos() as u64)
        .collect();
    println!(
        "teleop_session_masks {:.1} Hz ({} Masks, {} with class 0)",
        masks.len() as f64 / seconds,
        masks.len(),
        class0.len()
    );
    assert!(!class0.is_empty(), "no mask of the clicked class");
    assert!(
        class0.iter().all(|&t| t + 1_000_000_000 >= before_prompt),
        "a class-0 mask stamped before the click"
    );
    // From the first class-0 mask on, every timestep has a recent one.
    let mut worst = 0u64;
    let mut covered = 0usize;
    for s in steps.iter().filter(|s| s.t_obs_ns >= class0[0]) {
        let newest = class0.iter().rev().find(|&&t| t <= s.t_obs_ns).unwrap();
        worst = worst.max(s.t_obs_ns - newest);
        covered += 1;
    }
    println!(
        "teleop_session_mask_age_max {:.0} ms over {covered} timesteps after the first mask \
         ({:.0} ms after the click)",
        worst as f64 / 1e6,
        (class0[0].saturating_sub(first_prompt)) as f64 / 1e6
    );
    assert!(covered > 0);
    assert!(
        worst < 3_000_000_000,
        "a timestep {worst} ns after its newest mask"
    );
    let mono8 = recovered
        .messages
        .iter()
        .filter(|m| m.topic.ends_with("/masks/class_0"))
        .count();
    // The recorder writes a mono8 image per class marked present (the random tracker's
    // object score decides).
    let present = masks
        .iter()
        .filter(|m| m.classes.iter().any(|c| c.class_id == 0 && c.present))
        .count();
    assert_eq!(mono8, present, "mono8 mask images for Foxglove");

    // From the recording to a policy for this robot, as the README's collecting section says:
    // vca-train fits the named model to the robot config and the recording (no hand-written
    // model config), resizing the 160x120 frames to 64x48; the checkpoint predicts, on a
    // recorded sample, chunks of the robot's 14 actions that its bounds (the rule vca-ml clamps
    // with and vca-rt accepts by) hold once clamped. Two steps: the plumbing, not the task.
    let ckpt = dir.path().join("ckpt");
    let run = Command::new(env!("CARGO_BIN_EXE_vca-train"))
        .args(["--episodes", out.to_str().unwrap()])
        .args(["--robot", config.to_str().unwrap()])
        .args(["--model", "vca-small", "--resolution", "64x48"])
        .args(["--out", ckpt.to_str().unwrap()])
        .args([
            "--steps",
            "2",
            "--batch-size",
            "2",
            "--val-every",
            "2",
            "--quiet",
        ])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(run.status.success(), "vca-train --robot failed:\n{stderr}");
    let policy = VcaPolicy::load(&ckpt, None).unwrap();
    let fitted = policy.config();
    let names: Vec<&str> = fitted.cameras.iter().map(|c| c.name.as_str()).collect();
    assert_eq!(names, cameras);
    assert!(
        fitted
            .cameras
            .iter()
            .all(|c| (c.width, c.height) == (64, 48))
    );
    assert_eq!((fitted.proprio_dim, fitted.action_dim), (29, 14));
    let trained = EpisodeDataset::open(&out, fitted, &EpisodeOptions::default()).unwrap();
    let s = trained.get(trained.len() - 1).unwrap();
    let obs = Observation {
        images: names
            .iter()
            .map(|n| n.to_string())
            .zip(s.images.clone())
            .collect(),
        masks: [("head".to_owned(), s.masks[0].clone())].into(),
        proprio: s.proprio.clone(),
    };
    let mut chunk = policy.predict_chunk(&obs).unwrap();
    let robot = RobotConfig::load(&config).unwrap();
    let bounds = ActionBounds::from_config(&robot);
    assert_eq!(bounds.dim(), 14);
    bounds.clamp(&mut chunk.actions);
    for row in chunk.actions.chunks(14) {
        for ((v, lo), hi) in row.iter().zip(&bounds.lower).zip(&bounds.upper) {
            assert!(
                v.is_finite() && f64::from(*v) >= *lo && f64::from(*v) <= *hi,
                "{v}"
            );
        }
    }
    // The slow tier serves that checkpoint across the real processes (scripts/test --slow).
    if std::env::var_os("VCA_SLOW").is_some() {
        serve_through_rt_core(&config, &ckpt);
    }

    // The Python `mcap` package reads every message and the same policy ticks.
    let Some(python) = vca_test_support::oracle_python("the mcap teleop-session cross-check")
    else {
        return;
    };
    let script = vca_test_support::crosscheck_script("mcap_truncated_read.py");
    let run = Command::new(&python)
        .arg(&script)
        .arg(path)
        .output()
        .unwrap();
    let report = String::from_utf8_lossy(&run.stdout).into_owned();
    assert!(
        run.status.success(),
        "{report}{}",
        String::from_utf8_lossy(&run.stderr)
    );
    assert!(
        report
            .lines()
            .any(|l| l == format!("messages {}", recovered.messages.len())),
        "{report:.300}"
    );
    assert!(
        report.lines().any(|l| l == "stopped: none"),
        "{report:.300}"
    );
    let py_ticks: Vec<u64> = report
        .lines()
        .find_map(|l| l.strip_prefix("t_obs "))
        .unwrap()
        .split_whitespace()
        .map(|t| t.parse().unwrap())
        .collect();
    assert_eq!(py_ticks, ticks, "Proprio t_obs read by Python");
}
