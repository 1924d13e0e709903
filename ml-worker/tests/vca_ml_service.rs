//! `vca-ml` as a real process over zenoh on a private loopback port: the test is the synthetic
//! camera (rgb8 `Image` and, where asked, JPEG `CompressedImage` frames on `camera/overhead`)
//! and a fake rt-core (Proprio), the worker runs a random-weight tiny tracker and a random
//! vca-small policy (`--random-weights tiny,vca-small`), as one process or as a tracker process
//! and a policy process. Timings are printed, never asserted.

use std::collections::BTreeSet;
use std::io::BufRead;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use vca_bus::{Bus, BusConfig, Queue, topics};
use vca_protocol::msg::{
    ActionChunk, CompressedImage, Header, Image, Masks, Prompt, PromptKind, PromptPoint, Proprio,
    Time, WorkerHealth, WorkerRole, state_dim,
};

const ROBOT: &str = "mlsvc_test";

fn free_endpoint() -> String {
    let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    format!("tcp/127.0.0.1:{}", l.local_addr().unwrap().port())
}

fn write_config(dir: &Path, endpoint: &str, rate_hz: f64) -> std::path::PathBuf {
    let path = dir.join("robot.toml");
    std::fs::write(
        &path,
        format!(
            "[robot]\nname = \"{ROBOT}\"\n\n[zenoh]\nconnect = [\"{endpoint}\"]\n\n\
             [[camera]]\nname = \"overhead\"\nwidth = 64\nheight = 48\n\n\
             [[arm]]\nname = \"left\"\n\n\
             [ml]\ndevice = \"cpu\"\ntracker_camera = \"overhead\"\nclasses = 2\n\
             policy_rate_hz = {rate_hz}\n"
        ),
    )
    .unwrap();
    path
}

fn spawn_worker(config: &Path) -> Child {
    spawn_role(config, "both", &[], "warn").0
}

/// The worker with `role` and `extra` arguments, logging at `log`; its stderr lines are
/// collected (and echoed) in the returned buffer.
fn spawn_role(
    config: &Path,
    role: &str,
    extra: &[&str],
    log: &str,
) -> (Child, Arc<Mutex<Vec<String>>>) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_vca-ml"))
        .args(["--config", config.to_str().unwrap(), "--role", role])
        .args(["--random-weights", "tiny,vca-small"])
        .args(extra)
        .env("RUST_LOG", log)
        .env("NO_COLOR", "1")
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let lines = Arc::new(Mutex::new(Vec::new()));
    let stderr = child.stderr.take().unwrap();
    let sink = lines.clone();
    let role = role.to_owned();
    std::thread::spawn(move || {
        for line in std::io::BufReader::new(stderr).lines() {
            let Ok(line) = line else { break };
            if !line.contains("policy input") {
                eprintln!("[vca-ml {role}] {line}");
            }
            sink.lock().unwrap().push(line);
        }
    });
    (child, lines)
}

/// `line` without ANSI colour sequences.
fn plain(line: &str) -> String {
    let mut out = String::new();
    let mut chars = line.chars();
    while let Some(c) = chars.next() {
        if c == '\u{1b}' {
            for d in chars.by_ref() {
                if d.is_ascii_alphabetic() {
                    break;
                }
            }
        } else {
            out.push(c);
        }
    }
    out
}

/// The integer field `name=` of a log line.
fn field(line: &str, name: &str) -> Option<i64> {
    let line = plain(line);
    let at = line.find(&format!(" {name}="))? + name.len() + 2;
    let rest = &line[at..];
    let end = rest
        .find(|c: char| !(c.is_ascii_digit() || c == '-'))
        .unwrap_or(rest.len());
    rest[..end].parse().ok()
}

fn jpeg(rgb: &[u8], width: u16, height: u16) -> Vec<u8> {
    let mut out = Vec::new();
    jpeg_encoder::Encoder::new(&mut out, 90)
        .encode(rgb, width, height, jpeg_encoder::ColorType::Rgb)
        .unwrap();
    out
}

struct Kill(Child);
impl Drop for Kill {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// The synthetic camera and the fake rt-core, publishing until dropped.
struct Sources {
    stop: Arc<AtomicBool>,
    frames: Arc<Mutex<Vec<i64>>>,
    /// Stamps of the frames sent as JPEG.
    jpeg_frames: Arc<Mutex<BTreeSet<i64>>>,
    t_obs: Arc<Mutex<BTreeSet<u64>>>,
    published: Arc<AtomicU64>,
    threads: Vec<std::thread::JoinHandle<()>>,
}

impl Sources {
    /// Frames at `frame_hz` on average, in bursts of `burst` back to back.
    fn start(bus: &Arc<Bus>, frame_hz: f64, burst: u32, proprio_hz: f64) -> Sources {
        Self::start_with_jpeg(bus, frame_hz, burst, proprio_hz, false)
    }

    /// As [`Sources::start`]; with `jpeg`, every other frame goes out as a JPEG
    /// `CompressedImage` on the same camera.
    fn start_with_jpeg(
        bus: &Arc<Bus>,
        frame_hz: f64,
        burst: u32,
        proprio_hz: f64,
        jpeg_too: bool,
    ) -> Sources {
        let stop = Arc::new(AtomicBool::new(false));
        let frames = Arc::new(Mutex::new(Vec::new()));
        let jpeg_frames = Arc::new(Mutex::new(BTreeSet::new()));
        let t_obs = Arc::new(Mutex::new(BTreeSet::new()));
        let published = Arc::new(AtomicU64::new(0));
        let mut threads = Vec::new();
        {
            let (bus, stop, frames, published, jpeg_frames) = (
                bus.clone(),
                stop.clone(),
                frames.clone(),
                published.clone(),
                jpeg_frames.clone(),
            );
            threads.push(std::thread::spawn(move || {
                let p = bus
                    .publisher(topics::camera_raw(bus.keys(), "overhead").unwrap())
                    .unwrap();
                let pj = bus
                    .publisher(topics::camera_compressed(bus.keys(), "overhead").unwrap())
                    .unwrap();
                let mut next = Instant::now();
                let mut i = 0u32;
                while !stop.load(Ordering::Relaxed) {
                    let stamp = Time::now();
                    let data: Vec<u8> = (0..64 * 48 * 3)
                        .map(|k| ((k as u32 + i) % 251) as u8)
                        .collect();
                    let header = Header::new(stamp, "overhead");
                    if jpeg_too && i % 2 == 1 {
                        let msg = CompressedImage {
                            header,
                            format: "jpeg".into(),
                            data: jpeg(&data, 64, 48),
                        };
                        pj.put_blocking(&msg).unwrap();
                        jpeg_frames.lock().unwrap().insert(stamp.as_nanos());
                    } else {
                        p.put_blocking(&Image::rgb8(header, 64, 48, data)).unwrap();
                    }
                    frames.lock().unwrap().push(stamp.as_nanos());
                    published.fetch_add(1, Ordering::Relaxed);
                    i += 1;
                    if i % burst != 0 {
                        continue;
                    }
                    next += Duration::from_secs_f64(f64::from(burst) / frame_hz);
                    std::thread::sleep(next.saturating_duration_since(Instant::now()));
                }
            }));
        }
        {
            let (bus, stop, t_obs) = (bus.clone(), stop.clone(), t_obs.clone());
            threads.push(std::thread::spawn(move || {
                let p = bus.publisher(topics::proprio(bus.keys())).unwrap();
                let mut next = Instant::now();
                for t in 1000u64.. {
                    if stop.load(Ordering::Relaxed) {
                        break;
                    }
                    let mut state = vec![0.1f32; state_dim(1)];
                    state[state_dim(1) - 1] = 0.5;
                    let msg = Proprio {
                        header: Header::new(Time::now(), "robot"),
                        t_obs: t,
                        num_arms: 1,
                        state,
                        joint_positions: vec![0.0; 7],
                        joint_velocities: vec![],
                    };
                    p.put_blocking(&msg).unwrap();
                    t_obs.lock().unwrap().insert(t);
                    next += Duration::from_secs_f64(1.0 / proprio_hz);
                    std::thread::sleep(next.saturating_duration_since(Instant::now()));
                }
            }));
        }
        Sources {
            stop,
            frames,
            jpeg_frames,
            t_obs,
            published,
            threads,
        }
    }
}

impl Drop for Sources {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}

fn open_bus(endpoint: &str) -> Arc<Bus> {
    let config = BusConfig::loopback(ROBOT, &[endpoint.to_owned()], &[]).unwrap();
    Arc::new(Bus::open_blocking(&config).unwrap())
}

/// Waits (up to `timeout`) for a message on `sub` that `pred` accepts.
fn wait_for<M: vca_protocol::Message>(
    sub: &vca_bus::Subscriber<M>,
    timeout: Duration,
    mut pred: impl FnMut(&M) -> bool,
) -> Option<M> {
    let deadline = Instant::now() + timeout;
    while Instant::now() < deadline {
        if let Ok(Some(r)) = sub.recv_timeout(Duration::from_millis(100))
            && pred(&r.msg)
        {
            return Some(r.msg);
        }
    }
    None
}

fn rss_kib(pid: u32) -> u64 {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap_or_default();
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
        .unwrap_or(0)
}

#[test]
fn a_prompt_gives_masks_and_chunks_follow_proprio() {
    let dir = tempfile::tempdir().unwrap();
    let endpoint = free_endpoint();
    let bus = open_bus(&endpoint);
    let keys = bus.keys().clone();
    let masks = bus
        .subscriber(topics::masks(&keys).with_queue(Queue::Fifo(256)))
        .unwrap();
    let chunks = bus
        .subscriber(topics::chunk(&keys).with_queue(Queue::Fifo(256)))
        .unwrap();
    let health = bus.subscriber(topics::worker_health(&keys)).unwrap();
    let prompts = bus.publisher(topics::prompt(&keys)).unwrap();
    // The clicks form a queue (`[policy] targets`): the first drives, later ones wait.
    let config = write_config(dir.path(), &endpoint, 20.0);
    let text = std::fs::read_to_string(&config).unwrap();
    std::fs::write(&config, format!("{text}\n[policy]\ntargets = \"queue\"\n")).unwrap();
    let _worker = Kill(spawn_worker(&config));
    let sources = Sources::start(&bus, 15.0, 1, 20.0);

    let h = wait_for(&health, Duration::from_secs(60), |_| true).expect("no WorkerHealth");
    assert_eq!(h.fallback, "random-weights");
    assert!(h.tracker_model_id.contains("random") && h.policy_model_id.contains("random"));
    let first = wait_for(&masks, Duration::from_secs(30), |_| true).unwrap_or_else(|| {
        panic!(
            "no Masks; health: {:?}",
            wait_for(&health, Duration::from_secs(1), |_| true)
        )
    });
    assert_eq!(
        (first.width, first.height, first.classes.len()),
        (64, 48, 0),
        "no prompt yet: no class is tracked"
    );

    // Click class 1 on a frame already published (not the newest by the time it arrives).
    let clicked = *sources.frames.lock().unwrap().last().unwrap();
    let prompt = Prompt {
        header: Header::new(Time::from_nanos(clicked), "overhead"),
        seq: 1,
        class_id: 1,
        kind: PromptKind::Points,
        points: vec![PromptPoint {
            x: 32.0,
            y: 24.0,
            positive: true,
        }],
        box_xyxy: [0.0; 4],
    };
    std::thread::sleep(Duration::from_millis(200));
    prompts.put_blocking(&prompt).unwrap();
    let mut after = 0;
    // The clicked frame's Masks from before the prompt (no class) may still be queued here: the
    // one after the prompt carries a class.
    let on_clicked = wait_for(&masks, Duration::from_secs(30), |m| {
        after += 1;
        m.header.stamp.as_nanos() == clicked && !m.classes.is_empty()
    })
    .expect("no Masks on the clicked frame");
    println!("masks on the clicked frame after {after} Masks messages");
    let ids = |m: &Masks| m.classes.iter().map(|c| c.class_id).collect::<Vec<_>>();
    assert_eq!(
        ids(&on_clicked),
        vec![1],
        "class 1 should be the only tracked class"
    );
    let c = &on_clicked.classes[0];
    assert!((0.0..=1.0).contains(&c.score));
    assert_eq!(
        vca_protocol::rle::pixel_count(&c.rle),
        64 * 48,
        "mask not at frame size"
    );
    // Later frames keep tracking class 1.
    let later = wait_for(&masks, Duration::from_secs(30), |m| {
        m.header.stamp.as_nanos() > clicked
    })
    .unwrap();
    assert_eq!(ids(&later), vec![1]);

    // Chunks: increasing seq, t_obs of a published Proprio, the model's dimensions.
    let mut got: Vec<ActionChunk> = Vec::new();
    let deadline = Instant::now() + Duration::from_secs(30);
    while got.len() < 10 && Instant::now() < deadline {
        if let Ok(Some(r)) = chunks.recv_timeout(Duration::from_millis(100)) {
            got.push(r.msg);
        }
    }
    assert_eq!(got.len(), 10, "too few chunks");
    let t_obs = sources.t_obs.lock().unwrap().clone();
    for w in got.windows(2) {
        assert!(w[1].seq > w[0].seq, "seq {} then {}", w[0].seq, w[1].seq);
        assert!(w[1].t_obs > w[0].t_obs);
    }
    for c in &got {
        assert!(
            t_obs.contains(&c.t_obs),
            "t_obs {} never published",
            c.t_obs
        );
        assert_eq!((c.length, c.dim), (4, 7));
        assert_eq!(c.actions.len(), 28);
        assert!(c.actions.iter().all(|a| a.is_finite()));
        assert!(c.model_id.contains("vca-small"));
    }
    let h = wait_for(&health, Duration::from_secs(10), |h| {
        h.selected_class == 1 && h.chunks_published >= 10
    })
    .expect("health never showed class 1 selected");
    println!(
        "tracker p50 {:.1} ms p99 {:.1} ms; policy p50 {:.1} ms p99 {:.1} ms; skew {:.1} ms",
        h.tracker_latency.p50_ms,
        h.tracker_latency.p99_ms,
        h.policy_latency.p50_ms,
        h.policy_latency.p99_ms,
        h.input_skew_ms
    );
    assert!(h.chunks_published >= 10 && h.frames_received > 0);
    assert!(h.queued_classes.is_empty());

    // A second click, class 0: queued behind class 1, which keeps driving (this config has no
    // home pose, so class 1 is never done by itself).
    prompts
        .put_blocking(&Prompt {
            seq: 2,
            class_id: 0,
            ..prompt
        })
        .unwrap();
    wait_for(&health, Duration::from_secs(10), |h| {
        h.selected_class == 1 && h.queued_classes == [0]
    })
    .expect("health never showed class 0 queued behind class 1");
}

#[test]
fn backpressure_newest_frame_then_kill_and_restart() {
    let dir = tempfile::tempdir().unwrap();
    let endpoint = free_endpoint();
    let bus = open_bus(&endpoint);
    let keys = bus.keys().clone();
    let masks = bus
        .subscriber(topics::masks(&keys).with_queue(Queue::Fifo(1024)))
        .unwrap();
    let health = bus
        .subscriber(topics::worker_health(&keys).with_queue(Queue::Fifo(1024)))
        .unwrap();
    let config = write_config(dir.path(), &endpoint, 5.0);
    let mut worker = Kill(spawn_worker(&config));
    wait_for(&health, Duration::from_secs(60), |_| true).expect("no WorkerHealth");
    let sources = Sources::start(&bus, 60.0, 6, 20.0);
    wait_for(&masks, Duration::from_secs(30), |_| true).expect("no Masks");

    let pid = worker.0.id();
    let rss_start = rss_kib(pid);
    let (mut n_masks, mut last_stamp) = (0u64, 0i64);
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_secs(8) {
        if let Ok(Some(r)) = masks.recv_timeout(Duration::from_millis(100)) {
            let s = r.msg.header.stamp.as_nanos();
            assert!(s > last_stamp, "masks went back in time");
            last_stamp = s;
            n_masks += 1;
        }
    }
    let rss_end = rss_kib(pid);
    let h = std::iter::from_fn(|| health.try_recv().ok().flatten())
        .last()
        .map(|r| r.msg)
        .unwrap();
    let published = sources.published.load(Ordering::Relaxed);
    println!(
        "published {published} frames, worker received {} dropped {}, {n_masks} masks in 8 s; \
         RSS {rss_start} -> {rss_end} KiB",
        h.frames_received, h.frames_dropped
    );
    // Every received frame is tracked or dropped (a few may be in flight); bursts of six frames
    // into a tracker that takes milliseconds per frame must drop some.
    assert!(h.frames_dropped + n_masks <= h.frames_received + 16);
    assert!(h.frames_received <= published);
    assert!(h.frames_dropped > 0, "no frame dropped: {h:?}");
    assert!(
        rss_end < 2 * rss_start + 512 * 1024,
        "RSS {rss_start} -> {rss_end} KiB"
    );
    // Once the bursts stop, a last frame on its own is served (the tracker is not behind).
    drop(sources);
    std::thread::sleep(Duration::from_millis(300));
    let newest = Time::now();
    let data = vec![7u8; 64 * 48 * 3];
    bus.publisher(topics::camera_raw(&keys, "overhead").unwrap())
        .unwrap()
        .put_blocking(&Image::rgb8(Header::new(newest, "overhead"), 64, 48, data))
        .unwrap();
    let newest = newest.as_nanos();
    let served = wait_for(&masks, Duration::from_secs(30), |m| {
        m.header.stamp.as_nanos() == newest
    });
    assert!(served.is_some(), "the newest frame was never served");
    last_stamp = newest;

    // kill -9: the health stream stops, then resumes from a fresh process.
    worker.0.kill().unwrap();
    worker.0.wait().unwrap();
    let killed = Instant::now();
    while health.try_recv().ok().flatten().is_some() {}
    assert!(
        wait_for(&health, Duration::from_millis(1500), |_| true).is_none(),
        "health while the worker is dead"
    );
    worker = Kill(spawn_worker(&config));
    let back = wait_for(&health, Duration::from_secs(60), |_| true).expect("no recovery");
    println!(
        "health gap {:.1} s across the restart",
        killed.elapsed().as_secs_f64()
    );
    // A fresh process: its counters start again.
    assert!(back.frames_received < h.frames_received, "{back:?}");
    let _sources = Sources::start(&bus, 15.0, 1, 20.0);
    wait_for(&masks, Duration::from_secs(30), |m| {
        m.header.stamp.as_nanos() > last_stamp
    })
    .expect("no masks after the restart");
    drop(worker);
}

#[test]
fn a_missing_checkpoint_is_a_clear_error_at_start() {
    let dir = tempfile::tempdir().unwrap();
    let config = write_config(dir.path(), &free_endpoint(), 5.0);
    let out = Command::new(env!("CARGO_BIN_EXE_vca-ml"))
        .args(["--config", config.to_str().unwrap(), "--role", "tracker"])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        stderr.contains("tracker checkpoint") && stderr.contains("convert-tracker-checkpoint"),
        "{stderr}"
    );
}

fn health_of(sub: &vca_bus::Subscriber<WorkerHealth>, role: WorkerRole) -> Option<WorkerHealth> {
    wait_for(sub, Duration::from_secs(60), |h| h.role == role)
}

#[test]
fn tracker_and_policy_processes_share_masks_over_the_bus_from_raw_and_jpeg_frames() {
    let dir = tempfile::tempdir().unwrap();
    let endpoint = free_endpoint();
    let bus = open_bus(&endpoint);
    let keys = bus.keys().clone();
    let masks = bus
        .subscriber(topics::masks(&keys).with_queue(Queue::Fifo(4096)))
        .unwrap();
    let chunks = bus
        .subscriber(topics::chunk(&keys).with_queue(Queue::Fifo(4096)))
        .unwrap();
    let health = bus
        .subscriber(topics::worker_health(&keys).with_queue(Queue::Fifo(1024)))
        .unwrap();
    let prompts = bus.publisher(topics::prompt(&keys)).unwrap();
    let config = write_config(dir.path(), &endpoint, 20.0);
    // Peers do not relay for each other: the policy links to the tracker process as well.
    let tracker_endpoint = free_endpoint();
    let (tracker, _) = spawn_role(&config, "tracker", &["--listen", &tracker_endpoint], "warn");
    let _tracker = Kill(tracker);
    let links = ["--connect", &endpoint, "--connect", &tracker_endpoint];
    let (policy, log) = spawn_role(&config, "policy", &links, "warn,vca_ml::policy_input=debug");
    let _policy = Kill(policy);
    let h = health_of(&health, WorkerRole::Tracker).expect("no tracker health");
    assert!(h.policy_model_id.is_empty() && h.tracker_model_id.contains("tiny"));
    let h = health_of(&health, WorkerRole::Policy).expect("no policy health");
    assert!(h.tracker_model_id.is_empty() && h.policy_model_id.contains("vca-small"));
    let sources = Sources::start_with_jpeg(&bus, 10.0, 1, 20.0, true);

    // Masks come for raw and for JPEG frames, at frame size.
    let (mut raw_seen, mut jpeg_seen) = (0, 0);
    let deadline = Instant::now() + Duration::from_secs(30);
    while (raw_seen == 0 || jpeg_seen == 0) && Instant::now() < deadline {
        if let Ok(Some(r)) = masks.recv_timeout(Duration::from_millis(100)) {
            assert_eq!((r.msg.width, r.msg.height), (64, 48));
            let stamp = r.msg.header.stamp.as_nanos();
            if sources.jpeg_frames.lock().unwrap().contains(&stamp) {
                jpeg_seen += 1;
            } else {
                raw_seen += 1;
            }
        }
    }
    assert!(
        raw_seen > 0 && jpeg_seen > 0,
        "raw {raw_seen} jpeg {jpeg_seen}"
    );

    // Before any prompt the policy runs on the empty mask (class -1, no mask stamp).
    let clicked = *sources.frames.lock().unwrap().last().unwrap();
    let prompt = Prompt {
        header: Header::new(Time::from_nanos(clicked), "overhead"),
        seq: 1,
        class_id: 1,
        kind: PromptKind::Points,
        points: vec![PromptPoint {
            x: 32.0,
            y: 24.0,
            positive: true,
        }],
        box_xyxy: [0.0; 4],
    };
    prompts.put_blocking(&prompt).unwrap();

    // Stamps of the tracker's Masks that carry class 1, as the test receives them.
    let mut class1: BTreeSet<i64> = BTreeSet::new();
    let mut chunk_t_obs: BTreeSet<u64> = BTreeSet::new();
    let conditioned = |log: &[String]| {
        log.iter()
            .filter(|l| l.contains("policy input"))
            .filter(|l| field(l, "class") == Some(1) && field(l, "mask_stamp_ns") > Some(0))
            .count()
    };
    let deadline = Instant::now() + Duration::from_secs(40);
    while conditioned(&log.lock().unwrap()[..]) < 5 && Instant::now() < deadline {
        while let Ok(Some(r)) = masks.try_recv() {
            if r.msg.classes.iter().any(|c| c.class_id == 1) {
                class1.insert(r.msg.header.stamp.as_nanos());
            }
        }
        while let Ok(Some(r)) = chunks.try_recv() {
            chunk_t_obs.insert(r.msg.t_obs);
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    // Let the last masks and chunks in flight arrive.
    std::thread::sleep(Duration::from_millis(500));
    while let Ok(Some(r)) = masks.try_recv() {
        if r.msg.classes.iter().any(|c| c.class_id == 1) {
            class1.insert(r.msg.header.stamp.as_nanos());
        }
    }
    while let Ok(Some(r)) = chunks.try_recv() {
        chunk_t_obs.insert(r.msg.t_obs);
    }
    drop(sources);
    let log = log.lock().unwrap().clone();
    let steps: Vec<(i64, i64, i64)> = log
        .iter()
        .filter(|l| l.contains("policy input"))
        .filter_map(|l| {
            Some((
                field(l, "t_obs")?,
                field(l, "class")?,
                field(l, "mask_stamp_ns")?,
            ))
        })
        .collect();
    let n_cond = steps.iter().filter(|&&(_, c, s)| c == 1 && s > 0).count();
    println!(
        "{} policy steps, {n_cond} on a class-1 mask; {} Masks with class 1; {} chunks",
        steps.len(),
        class1.len(),
        chunk_t_obs.len()
    );
    let tail = &steps[steps.len().saturating_sub(10)..];
    assert!(
        n_cond >= 5,
        "the policy never used the tracker's mask: last steps {tail:?}"
    );
    assert!(
        steps.iter().any(|&(_, c, s)| c == -1 && s == 0),
        "no step before the prompt ran on the empty mask"
    );
    for &(t_obs, class, stamp) in &steps {
        if stamp != 0 {
            assert_eq!(class, 1);
            assert!(
                class1.contains(&stamp),
                "step t_obs {t_obs} used mask stamp {stamp}, not one of the tracker's class-1 Masks"
            );
        }
    }
    // The conditioned steps were published as chunks with their Proprio's t_obs.
    let published = steps
        .iter()
        .filter(|&&(t, c, s)| c == 1 && s > 0 && chunk_t_obs.contains(&(t as u64)))
        .count();
    assert!(published >= 3, "{published} conditioned steps published");
}

#[test]
fn a_fatal_policy_error_is_reported_and_the_tracker_keeps_running() {
    let dir = tempfile::tempdir().unwrap();
    let endpoint = free_endpoint();
    let bus = open_bus(&endpoint);
    let keys = bus.keys().clone();
    let masks = bus
        .subscriber(topics::masks(&keys).with_queue(Queue::Fifo(1024)))
        .unwrap();
    let health = bus
        .subscriber(topics::worker_health(&keys).with_queue(Queue::Fifo(1024)))
        .unwrap();
    let config = write_config(dir.path(), &endpoint, 20.0);
    let fault = ["--inject-fault", "policy"];
    let (both, _) = spawn_role(&config, "both", &fault, "warn");
    let mut both = Kill(both);
    let _sources = Sources::start(&bus, 10.0, 1, 20.0);
    let h = wait_for(&health, Duration::from_secs(60), |h| {
        h.last_error.contains("policy: fatal")
    })
    .expect("no fatal policy error in WorkerHealth");
    println!("reported: {}", h.last_error);
    assert!(h.last_error.contains("injected fault"));
    assert_eq!(h.chunks_published, 0);
    // The tracker serves on: masks of frames published after the report.
    let after = Time::now().as_nanos();
    wait_for(&masks, Duration::from_secs(30), |m| {
        m.header.stamp.as_nanos() > after
    })
    .expect("the tracker stopped with the policy");
    assert!(both.0.try_wait().unwrap().is_none(), "the process exited");
    drop(both);

    // A policy-only process has nothing left: it reports, then exits non-zero.
    let (policy, _) = spawn_role(&config, "policy", &fault, "warn");
    let mut policy = Kill(policy);
    let deadline = Instant::now() + Duration::from_secs(60);
    let status = loop {
        if let Some(s) = policy.0.try_wait().unwrap() {
            break s;
        }
        assert!(
            Instant::now() < deadline,
            "the policy-only worker did not exit"
        );
        std::thread::sleep(Duration::from_millis(100));
    };
    assert_eq!(status.code(), Some(3), "{status:?}");
}
