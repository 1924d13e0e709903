//! Recorder throughput and dataset sampling rate (issue 8's benchmarks), `name value unit`.
//!
//! 1. Recording: 3 cameras at 640x480 rgb8 30 Hz plus proprio and commanded actions at 50 Hz,
//!    `VCA_BENCH_SECONDS` (default 4) simulated seconds, fed through the `Recorder` as fast as
//!    it takes them (CDR payloads encoded beforehand, as they arrive from zenoh). Reported: the
//!    real-time factor (simulated / wall seconds: the headroom), the CPU share one recorder
//!    thread needs at the real rate (its CPU time / simulated seconds), the input rate, and
//!    the MB/s written to disk at the real rate (zstd level 3).
//! 2. Sampling: the dataset over that episode (3 cameras, K = 100): samples/s with decoding,
//!    in a shuffled order (a stride through the samples) and in order.
//!
//! `cargo bench -p vca-recorder --bench throughput`

use std::time::Instant;

use vca_hw_drivers::camera::{FrameSource, SyntheticSource};
use vca_protocol::msg::*;
use vca_protocol::{AnyMessage, DecodeLimits, Keys, version};
use vca_recorder::dataset::{Dataset, DatasetOptions};
use vca_recorder::{Recorder, RecorderConfig, WriterOptions};

/// CPU time of the calling thread, s (`/proc/thread-self/schedstat`, ns resolution).
fn thread_cpu_s() -> f64 {
    std::fs::read_to_string("/proc/thread-self/schedstat")
        .ok()
        .and_then(|s| s.split_whitespace().next()?.parse::<f64>().ok())
        .map_or(0.0, |ns| ns * 1e-9)
}

fn main() {
    let seconds: u64 = std::env::var("VCA_BENCH_SECONDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(4);
    let dir = std::env::temp_dir().join(format!("vca-throughput-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let keys = Keys::new("bench").unwrap();
    let cameras = ["head", "wrist_left", "wrist_right"];

    // 30 distinct frames per camera, cycled (synthetic scenes with moving shapes).
    let frames: Vec<Vec<Vec<u8>>> = (0..3)
        .map(|c| {
            let mut s = SyntheticSource::new(640, 480, 0.0, c);
            (0..30).map(|_| s.next_frame().unwrap().rgb).collect()
        })
        .collect();
    let t0 = 1_765_650_000_000_000_000u64;
    // (receive time, key, tag, payload), in time order.
    let mut samples: Vec<(u64, String, Vec<u8>, Vec<u8>)> = Vec::new();
    let mut push = |t: u64, key: String, msg: AnyMessage| {
        samples.push((t, key, version::tag(msg.type_name()), msg.encode().unwrap()));
    };
    let start = OperatorCommand {
        header: Header::new(Time::from_nanos(t0 as i64), "console"),
        seq: 1,
        operator_id: "bench".into(),
        command: CommandKind::StartEpisode,
        class_id: 0,
        task_name: "bench".into(),
        outcome: EpisodeOutcome::None,
        failure_category: FailureCategory::None,
        note: String::new(),
    };
    push(t0, keys.command(), start.clone().into());
    for k in 0..seconds * 30 {
        let t = t0 + 1_000_000 + k * 1_000_000_000 / 30;
        for (c, name) in cameras.iter().enumerate() {
            let img = Image {
                header: Header::new(Time::from_nanos(t as i64), *name),
                height: 480,
                width: 640,
                encoding: "rgb8".into(),
                is_bigendian: 0,
                step: 640 * 3,
                data: frames[c][(k % 30) as usize].clone(),
            };
            push(t + c as u64, keys.camera(name).unwrap(), img.into());
        }
    }
    for k in 0..seconds * 50 {
        let t = t0 + 2_000_000 + k * 20_000_000;
        let state: Vec<f32> = (0..29)
            .map(|d| {
                if d % 10 == 9 {
                    0.5
                } else {
                    k as f32 * 1e-3 + d as f32
                }
            })
            .collect();
        push(
            t,
            keys.proprio(),
            Proprio {
                header: Header::new(Time::from_nanos(t as i64), "robot"),
                t_obs: k,
                num_arms: 2,
                state,
                joint_positions: vec![0.1; 14],
                joint_velocities: vec![0.0; 14],
            }
            .into(),
        );
        push(
            t + 1000,
            keys.action(),
            Action {
                header: Header::new(Time::from_nanos(t as i64), "robot"),
                t_obs: k,
                action_space: ActionSpace::JointPositions,
                source: ActionSource::Teleop,
                values: vec![k as f32 * 1e-3; 14],
                handover: false,
            }
            .into(),
        );
    }
    let stop = OperatorCommand {
        command: CommandKind::StopEpisode,
        outcome: EpisodeOutcome::Success,
        ..start
    };
    let t_end = t0 + seconds * 1_000_000_000 + 5_000_000;
    push(t_end, keys.command(), stop.into());
    samples.sort_by_key(|s| s.0);
    let input_bytes: usize = samples.iter().map(|s| s.3.len()).sum();

    let mut rec = Recorder::new(RecorderConfig {
        dir: dir.clone(),
        robot: "bench".into(),
        config_sha256: "00".into(),
        writer: WriterOptions::default(),
        limits: DecodeLimits::DEFAULT,
    });
    let (wall0, cpu0) = (Instant::now(), thread_cpu_s());
    for (t, key, tag, payload) in &samples {
        rec.handle(key, Some(tag), payload, *t).unwrap();
    }
    let (wall, cpu) = (wall0.elapsed().as_secs_f64(), thread_cpu_s() - cpu0);
    let file = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.extension().is_some_and(|x| x == "mcap"))
        .expect("the episode file");
    let written = std::fs::metadata(&file).unwrap().len() as f64;
    let sim = seconds as f64;
    println!(
        "recorder_input_rate_needed {:.1} MB/s (3 x 640x480 rgb8 at 30 Hz + proprio/action at 50 Hz)",
        input_bytes as f64 / sim / 1e6
    );
    println!(
        "recorder_input_rate_achieved {:.1} MB/s",
        input_bytes as f64 / wall / 1e6
    );
    println!(
        "recorder_realtime_factor {:.2} x (headroom; target >= 3)",
        sim / wall
    );
    println!(
        "recorder_cpu_share_at_realtime {:.1} % of one core",
        100.0 * cpu / sim
    );
    println!(
        "recorder_written_at_realtime {:.1} MB/s (zstd 3; ratio {:.2})",
        written / sim / 1e6,
        input_bytes as f64 / written
    );

    // Sampling.
    let ds = Dataset::open(
        &dir,
        DatasetOptions {
            cameras: cameras.iter().map(|c| c.to_string()).collect(),
            masked_views: vec![],
            chunk_len: 100,
            ..DatasetOptions::default()
        },
    )
    .unwrap();
    let n = ds.len();
    assert!(n > 0 && ds.skipped().is_empty());
    for (name, order) in [
        (
            "shuffled",
            (0..n).map(|i| (i * 7919) % n).collect::<Vec<_>>(),
        ),
        ("sequential", (0..n).collect()),
    ] {
        let t = Instant::now();
        let mut bytes = 0usize;
        for &i in &order {
            let s = ds.get(i).unwrap();
            bytes += s.images.iter().map(|im| im.data.len()).sum::<usize>();
        }
        let dt = t.elapsed().as_secs_f64();
        println!(
            "dataset_samples_per_s_{name} {:.0} samples/s ({} samples of 3 x 640x480 rgb8, {:.0} MB/s of pixels)",
            order.len() as f64 / dt,
            order.len(),
            bytes as f64 / dt / 1e6
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}
