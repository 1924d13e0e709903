//! Synthetic episodes for the LeRobot interchange test and the sampling bench: recorded through
//! the recorder's own `Recorder` (so they carry its metadata), with a raw rgb8 head camera,
//! JPEG wrist cameras, masks of two classes, proprio and commanded actions at the policy rate.

#![allow(dead_code, unreachable_pub)]

use std::path::{Path, PathBuf};

use vca_hw_drivers::camera::jpeg::encode_rgb;
use vca_protocol::msg::*;
use vca_protocol::{AnyMessage, DecodeLimits, Keys, rle, version};
use vca_recorder::{Event, Recorder, RecorderConfig, WriterOptions};

pub const ROBOT: &str = "testbot";
/// Policy period, ns (50 Hz).
pub const DT: u64 = 20_000_000;

/// The shape of the synthetic episodes.
#[derive(Debug, Clone, Copy)]
pub struct Shape {
    pub width: u32,
    pub height: u32,
    pub steps: usize,
    /// Steps before the first prompt (idle).
    pub prompt_at: usize,
    /// Wrist cameras (JPEG), besides the raw head camera.
    pub wrists: usize,
}

/// Frame `i` of camera `cam`: shading and an object moving across it whose edges blur over a
/// few pixels, as a camera sees a scene (what a video codec is made for), different for every
/// frame and camera.
pub fn pixels(shape: Shape, i: usize, cam: u32) -> Vec<u8> {
    let (w, h) = (f64::from(shape.width), f64::from(shape.height));
    let x0 = (i as f64 * 2.0 + f64::from(cam) * 5.0) % (w / 2.0);
    let (x1, y0) = (x0 + w / 4.0, h / 4.0 + f64::from(cam % 2));
    let y1 = y0 + h / 4.0;
    let ramp = |d: f64| (d / 3.0 + 0.5).clamp(0.0, 1.0);
    let object = [200.0, 40.0 + f64::from(cam) * 40.0, 30.0];
    let mut out = Vec::with_capacity((shape.width * shape.height * 3) as usize);
    for y in 0..shape.height {
        for x in 0..shape.width {
            let (fx, fy) = (f64::from(x), f64::from(y));
            let a = ramp((fx - x0).min(x1 - fx)) * ramp((fy - y0).min(y1 - fy));
            let base = [
                30.0 + fx * 160.0 / w,
                50.0 + fy * 150.0 / h,
                90.0 + f64::from(cam) * 30.0 + i as f64,
            ];
            for c in 0..3 {
                out.push((base[c] * (1.0 - a) + object[c] * a).round().min(255.0) as u8);
            }
        }
    }
    out
}

pub fn square(shape: Shape, i: usize, class: u8) -> Vec<u8> {
    let (w, h) = (shape.width, shape.height);
    let (x0, y0) = (
        (i as u32 % (w / 2)) + u32::from(class) * 3,
        i as u32 % (h / 2),
    );
    (0..w * h)
        .map(|p| {
            let (x, y) = (p % w, p / w);
            u8::from(x >= x0 && x < x0 + w / 4 && y >= y0 && y < y0 + h / 4)
        })
        .collect()
}

pub fn state(ep: usize, i: usize) -> Vec<f32> {
    (0..10)
        .map(|d| {
            if d == 9 {
                (i % 10) as f32 / 10.0
            } else {
                i as f32 * 0.01 + d as f32 - ep as f32 * 0.5
            }
        })
        .collect()
}

pub fn action(ep: usize, i: usize) -> Vec<f32> {
    (0..7)
        .map(|d| i as f32 * -0.025 + d as f32 * 0.5 + ep as f32)
        .collect()
}

pub const WRISTS: [&str; 2] = ["wrist_left", "wrist_right"];

/// Records episode `ep` of `shape` with task `task` into `dir`; returns the file.
pub fn record(dir: &Path, ep: usize, task: &str, shape: Shape) -> PathBuf {
    let keys = Keys::new(ROBOT).unwrap();
    let mut rec = Recorder::new(RecorderConfig {
        dir: dir.to_owned(),
        robot: ROBOT.into(),
        config_sha256: "00ff".into(),
        writer: WriterOptions::default(),
        limits: DecodeLimits::DEFAULT,
    });
    let t0 = 1_765_650_000_000_000_000 + ep as u64 * 3_600_000_000_000;
    let mut feed = |msg: AnyMessage, key: String, t: u64| {
        let tag = version::tag(msg.type_name());
        rec.handle(&key, Some(&tag), &msg.encode().unwrap(), t)
            .unwrap()
    };
    let cmd = |kind: CommandKind| -> AnyMessage {
        OperatorCommand {
            header: Header::new(Time::from_nanos(t0 as i64), "console"),
            seq: 1,
            operator_id: "op".into(),
            command: kind,
            class_id: 0,
            task_name: task.into(),
            outcome: if kind == CommandKind::StopEpisode {
                EpisodeOutcome::Success
            } else {
                EpisodeOutcome::None
            },
            failure_category: FailureCategory::None,
            note: String::new(),
        }
        .into()
    };
    assert!(matches!(
        feed(cmd(CommandKind::StartEpisode), keys.command(), t0),
        Event::Started(_)
    ));
    let (w, h) = (shape.width, shape.height);
    for i in 0..shape.steps {
        let t = t0 + 1_000_000_000 + i as u64 * DT;
        let stamp = Time::from_nanos((t - 5_000_000) as i64);
        feed(
            Image {
                header: Header::new(stamp, "head"),
                height: h,
                width: w,
                encoding: "rgb8".into(),
                is_bigendian: 0,
                step: w * 3,
                data: pixels(shape, i, 0),
            }
            .into(),
            keys.camera("head").unwrap(),
            t - 4_000_000,
        );
        for (c, name) in WRISTS.iter().take(shape.wrists).enumerate() {
            let jpeg = encode_rgb(&pixels(shape, i, c as u32 + 1), w, h, 90).unwrap();
            feed(
                CompressedImage {
                    header: Header::new(stamp, *name),
                    format: "jpeg".into(),
                    data: jpeg,
                }
                .into(),
                keys.camera(name).unwrap(),
                t - 4_000_000,
            );
        }
        let present = i >= shape.prompt_at;
        let classes = [0u8, 1]
            .iter()
            .map(|&c| ClassMask {
                class_id: c,
                present,
                score: 0.9,
                rle: rle::encode(&if present {
                    square(shape, i, c)
                } else {
                    vec![0; (w * h) as usize]
                }),
            })
            .collect();
        feed(
            Masks {
                header: Header::new(stamp, "head"),
                height: h,
                width: w,
                tracker_latency_us: 1000,
                classes,
            }
            .into(),
            keys.masks(),
            t - 3_000_000,
        );
        if i == shape.prompt_at {
            let mut p = vca_protocol::sample::all()
                .into_iter()
                .find_map(|m| match m {
                    AnyMessage::Prompt(p) => Some(p),
                    _ => None,
                })
                .unwrap();
            p.header = Header::new(Time::from_nanos(t as i64), "head");
            feed(p.into(), keys.prompt(), t - 1);
        }
        feed(
            Proprio {
                header: Header::new(Time::from_nanos(t as i64), "robot"),
                t_obs: i as u64,
                num_arms: 1,
                state: state(ep, i),
                joint_positions: vec![0.1; 7],
                joint_velocities: vec![],
            }
            .into(),
            keys.proprio(),
            t,
        );
        feed(
            Action {
                header: Header::new(Time::from_nanos(t as i64 + 1000), "robot"),
                t_obs: i as u64,
                action_space: ActionSpace::JointPositions,
                source: ActionSource::Teleop,
                values: action(ep, i),
                handover: false,
            }
            .into(),
            keys.action(),
            t + 1000,
        );
    }
    let t_end = t0 + 1_000_000_000 + shape.steps as u64 * DT;
    let Event::Stopped(path) = feed(cmd(CommandKind::StopEpisode), keys.command(), t_end) else {
        panic!("stop")
    };
    path
}
