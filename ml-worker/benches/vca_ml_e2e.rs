//! End-to-end latency of `vca-ml` over loopback zenoh, random-weight tiny tracker and vca-small
//! policy on the CPU: frame published -> Masks received, Proprio published -> ActionChunk
//! received, each split into the worker's own time (tracker latency as the Masks report it,
//! model inference time as the chunk reports it) and the rest (glue and transport: zenoh both
//! ways, CDR decode, frame conversion, observation assembly, the hand-over between threads).
//! Prints `name value unit`, and whether glue+transport p99 is under the 2 ms target.
//! `VCA_ML_BENCH_SECONDS` (default 10) sets the duration; `VCA_ML_BIN` runs another `vca-ml`
//! binary (e.g. an older build, for before/after figures). The receiving side blocks on its
//! subscribers in threads of its own (no polling interval in the figures).

use std::collections::HashMap;
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use vca_bus::{Bus, BusConfig, Queue, topics};
use vca_protocol::msg::{Header, Image, Proprio, Time, state_dim};

const ROBOT: &str = "mlsvc_bench";

fn percentile(v: &mut [f64], p: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let i = (p * v.len() as f64).ceil() as usize;
    v[i.clamp(1, v.len()) - 1]
}

fn report(name: &str, v: &mut [f64]) {
    println!("{name}_p50 {:.2} ms", percentile(v, 0.5));
    println!("{name}_p99 {:.2} ms", percentile(v, 0.99));
}

/// Glue and transport p99 beside the total's, against the 2 ms target.
fn verdict(name: &str, total: &mut [f64], rest: &mut [f64]) {
    let (t, r) = (percentile(total, 0.99), percentile(rest, 0.99));
    println!(
        "{name}: glue+transport p99 {r:.2} ms of total p99 {t:.2} ms: {} the 2 ms target",
        if r < 2.0 { "under" } else { "NOT under" }
    );
}

fn main() {
    let seconds: f64 = std::env::var("VCA_ML_BENCH_SECONDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(10.0);
    let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let endpoint = format!("tcp/127.0.0.1:{}", l.local_addr().unwrap().port());
    drop(l);
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("robot.toml");
    std::fs::write(
        &config,
        format!(
            "[robot]\nname = \"{ROBOT}\"\n[zenoh]\nconnect = [\"{endpoint}\"]\n\
             [[camera]]\nname = \"overhead\"\nwidth = 64\nheight = 48\n[[arm]]\nname = \"left\"\n\
             [ml]\ndevice = \"cpu\"\ntracker_camera = \"overhead\"\nclasses = 2\npolicy_rate_hz = 50\n"
        ),
    )
    .unwrap();
    let bus = Arc::new(
        Bus::open_blocking(&BusConfig::loopback(ROBOT, &[endpoint], &[]).unwrap()).unwrap(),
    );
    let keys = bus.keys().clone();
    let masks = bus
        .subscriber(topics::masks(&keys).with_queue(Queue::Fifo(1024)))
        .unwrap();
    let chunks = bus
        .subscriber(topics::chunk(&keys).with_queue(Queue::Fifo(1024)))
        .unwrap();
    let health = bus.subscriber(topics::worker_health(&keys)).unwrap();
    let bin = std::env::var("VCA_ML_BIN").unwrap_or_else(|_| env!("CARGO_BIN_EXE_vca-ml").into());
    let mut worker = Command::new(bin)
        .args(["--config", config.to_str().unwrap(), "--role", "both"])
        .args(["--random-weights", "tiny,vca-small"])
        .env("RUST_LOG", "warn")
        .stdout(Stdio::null())
        .spawn()
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(60);
    while health
        .recv_timeout(Duration::from_millis(100))
        .ok()
        .flatten()
        .is_none()
    {
        assert!(Instant::now() < deadline, "the worker did not start");
    }

    let frames_sent: Arc<Mutex<HashMap<i64, Instant>>> = Arc::default();
    let proprio_sent: Arc<Mutex<HashMap<u64, Instant>>> = Arc::default();
    let stop_at = Instant::now() + Duration::from_secs_f64(seconds);
    let sender = {
        let (bus, frames_sent, proprio_sent) =
            (bus.clone(), frames_sent.clone(), proprio_sent.clone());
        std::thread::spawn(move || {
            let cam = bus
                .publisher(topics::camera_raw(bus.keys(), "overhead").unwrap())
                .unwrap();
            let prop = bus.publisher(topics::proprio(bus.keys())).unwrap();
            let mut state = vec![0.1f32; state_dim(1)];
            state[state_dim(1) - 1] = 0.5;
            // 10 Hz frames (the tracker keeps up), 20 Hz Proprio.
            for t in 0u64.. {
                if Instant::now() > stop_at {
                    break;
                }
                if t % 2 == 0 {
                    let stamp = Time::now();
                    frames_sent
                        .lock()
                        .unwrap()
                        .insert(stamp.as_nanos(), Instant::now());
                    let img = Image::rgb8(
                        Header::new(stamp, "overhead"),
                        64,
                        48,
                        vec![(t % 251) as u8; 64 * 48 * 3],
                    );
                    cam.put_blocking(&img).unwrap();
                }
                let p = Proprio {
                    header: Header::new(Time::now(), "robot"),
                    t_obs: t + 1,
                    num_arms: 1,
                    state: state.clone(),
                    joint_positions: vec![0.0; 7],
                    joint_velocities: vec![],
                };
                proprio_sent.lock().unwrap().insert(p.t_obs, Instant::now());
                prop.put_blocking(&p).unwrap();
                std::thread::sleep(Duration::from_millis(50));
            }
        })
    };
    // (end to end, worker's own, rest) per message, received in threads blocking on the bus.
    type Samples = Arc<Mutex<Vec<(f64, f64, f64)>>>;
    let (mask_samples, chunk_samples): (Samples, Samples) = Default::default();
    let done = Arc::new(AtomicBool::new(false));
    let mask_rx = {
        let (done, out, sent) = (done.clone(), mask_samples.clone(), frames_sent.clone());
        std::thread::spawn(move || {
            while !done.load(Ordering::Relaxed) {
                if let Ok(Some(r)) = masks.recv_timeout(Duration::from_millis(50)) {
                    let now = Instant::now();
                    let stamp = r.msg.header.stamp.as_nanos();
                    if let Some(t) = sent.lock().unwrap().get(&stamp) {
                        let e2e = (now - *t).as_secs_f64() * 1e3;
                        let own = f64::from(r.msg.tracker_latency_us) / 1e3;
                        out.lock().unwrap().push((e2e, own, e2e - own));
                    }
                }
            }
        })
    };
    let chunk_rx = {
        let (done, out, sent) = (done.clone(), chunk_samples.clone(), proprio_sent.clone());
        std::thread::spawn(move || {
            while !done.load(Ordering::Relaxed) {
                if let Ok(Some(r)) = chunks.recv_timeout(Duration::from_millis(50)) {
                    let now = Instant::now();
                    if let Some(t) = sent.lock().unwrap().get(&r.msg.t_obs) {
                        let e2e = (now - *t).as_secs_f64() * 1e3;
                        let model = f64::from(r.msg.inference_time_us) / 1e3;
                        out.lock().unwrap().push((e2e, model, e2e - model));
                    }
                }
            }
        })
    };
    std::thread::sleep(stop_at.saturating_duration_since(Instant::now()) + Duration::from_secs(1));
    done.store(true, Ordering::Relaxed);
    mask_rx.join().unwrap();
    chunk_rx.join().unwrap();
    let split = |s: &Samples| {
        let s = s.lock().unwrap();
        (
            s.iter().map(|x| x.0).collect::<Vec<_>>(),
            s.iter().map(|x| x.1).collect::<Vec<_>>(),
            s.iter().map(|x| x.2).collect::<Vec<_>>(),
        )
    };
    let (mut mask_e2e, mut mask_model, mut mask_rest) = split(&mask_samples);
    let (mut chunk_e2e, mut chunk_model, mut chunk_rest) = split(&chunk_samples);
    sender.join().unwrap();
    let _ = worker.kill();
    let _ = worker.wait();
    println!("masks_samples {} count", mask_e2e.len());
    report("frame_to_masks", &mut mask_e2e);
    report("frame_to_masks_tracker", &mut mask_model);
    report("frame_to_masks_glue_transport", &mut mask_rest);
    println!("chunks_samples {} count", chunk_e2e.len());
    report("proprio_to_chunk", &mut chunk_e2e);
    report("proprio_to_chunk_model", &mut chunk_model);
    report("proprio_to_chunk_glue_transport", &mut chunk_rest);
    verdict("frame_to_masks", &mut mask_e2e, &mut mask_rest);
    verdict("proprio_to_chunk", &mut chunk_e2e, &mut chunk_rest);
}
