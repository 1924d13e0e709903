//! The dataset against what was recorded: a synthetic episode (two cameras, one raw and one
//! JPEG, masks of two classes, proprio at 50 Hz, commanded actions, a prompt ending the idle
//! segment) recorded through the recorder's own `Recorder`, read back through `Dataset`:
//! every sample equal to what was recorded. Plus idle filtering, the split by episode, the
//! statistics file, and a truncated and a corrupt file skipped with their offsets while the
//! rest loads.

mod common;

use std::path::{Path, PathBuf};

use common::*;
use vca_hw_drivers::camera::jpeg::{decode_rgb, encode_rgb};
use vca_protocol::msg::*;
use vca_protocol::{AnyMessage, Keys, rle};
use vca_recorder::dataset::{Dataset, DatasetError, DatasetOptions, NormStats, STATS_FILE};
use vca_recorder::{Event, Recorder, WriterOptions};

const STEPS: usize = 30;
const PROMPT_AT: usize = 10;
const K: usize = 5;
const W: u32 = 16;
const H: u32 = 12;
const T0: u64 = 1_765_650_000_000_000_000;
const DT: u64 = 20_000_000; // 50 Hz

fn t_step(i: usize) -> u64 {
    T0 + 1_000_000_000 + i as u64 * DT
}

fn pixels(i: usize, cam: u32) -> Vec<u8> {
    (0..W * H * 3)
        .map(|p| ((p * 7 + i as u32 * 13 + cam * 101) % 251) as u8)
        .collect()
}

fn square(i: usize, class: u8) -> Vec<u8> {
    let (x0, y0) = ((i % 10) as u32 + u32::from(class) * 3, (i % 6) as u32);
    (0..W * H)
        .map(|p| {
            let (x, y) = (p % W, p / W);
            u8::from(x >= x0 && x < x0 + 4 && y >= y0 && y < y0 + 3)
        })
        .collect()
}

fn state(i: usize) -> Vec<f32> {
    (0..10)
        .map(|d| {
            if d == 9 {
                0.5
            } else {
                i as f32 * 0.1 + d as f32
            }
        })
        .collect()
}

fn action(i: usize) -> Vec<f32> {
    (0..7).map(|d| i as f32 * -0.25 + d as f32 * 0.5).collect()
}

/// What the frames were: per step index of the newest frame (frames at even steps, 5 ms
/// before the step) and the expected decoded pixels of each camera at that frame.
fn frame_step(i: usize) -> usize {
    i - i % 2
}

/// Records the episode; returns the file and the JPEG bytes sent per frame step (wrist).
fn record(dir: &Path) -> (PathBuf, Vec<Option<Vec<u8>>>) {
    let keys = Keys::new(ROBOT).unwrap();
    let mut rec = Recorder::new(config(dir, WriterOptions::default()));
    let feed = |rec: &mut Recorder, msg: AnyMessage, t: u64| {
        let (tag, payload) = wire(&msg);
        rec.handle(&key_of(&keys, &msg), Some(&tag), &payload, t)
            .unwrap()
    };
    assert!(matches!(
        feed(
            &mut rec,
            command(CommandKind::StartEpisode, "pick cube"),
            T0
        ),
        Event::Started(_)
    ));
    let mut jpegs = Vec::with_capacity(STEPS);
    for i in 0..STEPS {
        let t = t_step(i);
        jpegs.push(None);
        if i % 2 == 0 {
            let stamp = Time::from_nanos((t - 5_000_000) as i64);
            feed(
                &mut rec,
                Image {
                    header: Header::new(stamp, "head"),
                    height: H,
                    width: W,
                    encoding: "rgb8".into(),
                    is_bigendian: 0,
                    step: W * 3,
                    data: pixels(i, 0),
                }
                .into(),
                t - 4_000_000,
            );
            let jpeg = encode_rgb(&pixels(i, 1), W, H, 90).unwrap();
            jpegs[i] = Some(jpeg.clone());
            feed(
                &mut rec,
                CompressedImage {
                    header: Header::new(stamp, "wrist_left"),
                    format: "jpeg".into(),
                    data: jpeg,
                }
                .into(),
                t - 4_000_000,
            );
            let classes = [0u8, 1]
                .iter()
                .map(|&c| ClassMask {
                    class_id: c,
                    present: i >= PROMPT_AT,
                    score: 0.9,
                    rle: rle::encode(&if i >= PROMPT_AT {
                        square(i, c)
                    } else {
                        vec![0; (W * H) as usize]
                    }),
                })
                .collect();
            feed(
                &mut rec,
                Masks {
                    header: Header::new(stamp, "head"),
                    height: H,
                    width: W,
                    tracker_latency_us: 1000,
                    classes,
                }
                .into(),
                t - 3_000_000,
            );
        }
        if i == PROMPT_AT {
            let mut p = vca_protocol::sample::all()
                .into_iter()
                .find_map(|m| match m {
                    AnyMessage::Prompt(p) => Some(p),
                    _ => None,
                })
                .unwrap();
            p.header = Header::new(Time::from_nanos(t as i64), "head");
            assert_eq!(feed(&mut rec, p.into(), t - 1), Event::IdleEnded);
        }
        feed(
            &mut rec,
            Proprio {
                header: Header::new(Time::from_nanos(t as i64), "robot"),
                t_obs: i as u64,
                num_arms: 1,
                state: state(i),
                joint_positions: vec![0.1; 7],
                joint_velocities: vec![],
            }
            .into(),
            t,
        );
        feed(
            &mut rec,
            Action {
                header: Header::new(Time::from_nanos(t as i64 + 1000), "robot"),
                t_obs: i as u64,
                action_space: ActionSpace::JointPositions,
                source: ActionSource::Teleop,
                values: action(i),
                handover: false,
            }
            .into(),
            t + 1000,
        );
    }
    let Event::Stopped(path) = feed(
        &mut rec,
        command(CommandKind::StopEpisode, ""),
        t_step(STEPS) + 1,
    ) else {
        panic!("stop")
    };
    (path, jpegs)
}

fn options() -> DatasetOptions {
    DatasetOptions {
        cameras: vec!["head".into(), "wrist_left".into()],
        masked_views: vec!["head".into()],
        mask_class: 1,
        chunk_len: K,
        keep_idle: true,
        cache_chunks: 2,
        ..DatasetOptions::default()
    }
}

#[test]
fn every_sample_equals_what_was_recorded() {
    let dir = tempfile::tempdir().unwrap();
    let (path, jpegs) = record(dir.path());
    let ds = Dataset::open(dir.path(), options()).unwrap();
    assert!(ds.skipped().is_empty(), "{:?}", ds.skipped());
    assert_eq!(ds.episode_files(), [path.as_path()]);
    assert_eq!(ds.len(), STEPS);
    assert_eq!(ds.dims(), (10, 7));
    for i in 0..STEPS {
        let s = ds.get(i).unwrap();
        let f = frame_step(i);
        assert_eq!(s.t_obs_ns, t_step(i));
        assert_eq!(s.episode, 0);
        assert_eq!(s.idle, i < PROMPT_AT, "step {i}");
        assert_eq!((s.images.len(), s.masks.len()), (2, 1));
        let head = &s.images[0];
        assert_eq!(
            (head.height, head.width, head.channels),
            (H as usize, W as usize, 3)
        );
        assert_eq!(head.data, pixels(f, 0), "head frame of step {i}");
        let (jw, jh, jpeg_rgb) = decode_rgb(jpegs[f].as_ref().unwrap()).unwrap();
        assert_eq!(
            (s.images[1].width, s.images[1].height),
            (jw as usize, jh as usize)
        );
        assert_eq!(s.images[1].data, jpeg_rgb, "wrist frame of step {i}");
        let expected_mask = if f >= PROMPT_AT {
            square(f, 1)
        } else {
            vec![0; (W * H) as usize]
        };
        assert_eq!(s.masks[0].data, expected_mask, "class 1 mask of step {i}");
        assert_eq!(s.proprio, state(i));
        assert_eq!(s.action_is_pad.len(), K);
        for j in 0..K {
            let src = (i + j).min(STEPS - 1);
            assert_eq!(s.action_is_pad[j], i + j >= STEPS, "pad {i}+{j}");
            assert_eq!(
                &s.actions[j * 7..(j + 1) * 7],
                action(src).as_slice(),
                "action {i}+{j}"
            );
        }
    }
    let (hits, misses) = ds.cache_counts();
    assert!(hits > 0 && misses > 0, "({hits}, {misses})");
    assert!(matches!(
        ds.get(STEPS),
        Err(DatasetError::OutOfRange { .. })
    ));

    let no_idle = Dataset::open(
        dir.path(),
        DatasetOptions {
            keep_idle: false,
            ..options()
        },
    )
    .unwrap();
    assert_eq!(no_idle.len(), STEPS - PROMPT_AT);
    assert!(!no_idle.get(0).unwrap().idle);
    assert_eq!(no_idle.get(0).unwrap().t_obs_ns, t_step(PROMPT_AT));

    // Statistics beside the data, and back.
    let (stats, file) = ds.store_stats(None).unwrap();
    assert_eq!(file, dir.path().join(STATS_FILE));
    let back = NormStats::load(&file).unwrap();
    // JSON keeps f64 to within one unit in the last place.
    let close = |a: &[f64], b: &[f64]| {
        a.iter()
            .zip(b)
            .all(|(x, y)| (x - y).abs() <= 1e-12 * x.abs().max(1.0))
    };
    assert!(
        close(&back.proprio.mean, &stats.proprio.mean)
            && close(&back.action.std, &stats.action.std)
    );
    assert_eq!(
        (back.proprio.count, &back.episodes),
        (stats.proprio.count, &stats.episodes)
    );
    let mean0 = (0..STEPS).map(|i| f64::from(state(i)[0])).sum::<f64>() / STEPS as f64;
    assert!((stats.proprio.mean[0] - mean0).abs() < 1e-6);
    assert_eq!(stats.action.min[0], f64::from(action(STEPS - 1)[0]));
    assert_eq!(stats.proprio.std[9], 0.0);
    assert_eq!(stats.proprio.count, STEPS as u64);
}

#[test]
fn timesteps_that_are_no_sample_are_counted_by_reason_with_what_to_change() {
    let dir = tempfile::tempdir().unwrap();
    record(dir.path());
    let ds = Dataset::open(dir.path(), options()).unwrap();
    let d = ds.dropped();
    assert_eq!((d.timesteps, d.no_action, d.idle), (STEPS, 0, 0));
    assert_eq!(d.no_frame, [0, 0]);
    assert_eq!(d.episodes_without_class, [0]);
    assert!(!d.any());
    assert_eq!(d.to_string(), "no timestep dropped");
    let recorded: Vec<&str> = d.recorded_cameras.iter().map(String::as_str).collect();
    assert_eq!(recorded, ["head", "wrist_left"]);

    // A camera nobody recorded, frames allowed 1 ms of age (the head's are 5 ms old), a class
    // never recorded, idle timesteps left out: nothing is left, and each reason is counted.
    let none = Dataset::open(
        dir.path(),
        DatasetOptions {
            cameras: vec!["overhead".into(), "head".into()],
            mask_class: 2,
            keep_idle: false,
            max_image_age_ns: 1_000_000,
            ..options()
        },
    )
    .unwrap();
    assert!(none.is_empty());
    let d = none.dropped();
    let active = STEPS - PROMPT_AT;
    assert_eq!((d.timesteps, d.idle), (STEPS, PROMPT_AT));
    assert_eq!(d.no_frame, [active, active]);
    assert_eq!(d.episodes_without_camera, [1, 0]);
    assert_eq!(d.episodes_without_class, [1]);
    let text = d.to_string();
    for clause in [
        format!(
            "{active} of {STEPS} timesteps have no frame of camera overhead within 1 ms (no \
             episode records it; they record head, wrist_left: name the model's cameras as \
             recorded)"
        ),
        format!(
            "{active} of {STEPS} timesteps have no frame of camera head within 1 ms (its frames \
             are older than that"
        ),
        format!("{PROMPT_AT} idle timesteps left out"),
        "1 of 1 episodes have no mask of class 2 in view head".to_owned(),
    ] {
        assert!(text.contains(&clause), "{clause:?} not in {text:?}");
    }
}

#[test]
fn split_by_episode_and_damaged_files_are_skipped_with_their_offsets() {
    let dir = tempfile::tempdir().unwrap();
    let (path, _) = record(dir.path());
    let bytes = std::fs::read(&path).unwrap();
    for n in 1..5 {
        std::fs::write(dir.path().join(format!("copy_{n}.mcap")), &bytes).unwrap();
    }
    let truncated = dir.path().join("truncated.mcap");
    std::fs::write(&truncated, &bytes[..bytes.len() / 2]).unwrap();
    let mut flipped = bytes.clone();
    // Damage the first chunk's compressed data (its index still points at it).
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    let chunk = &summary.chunk_indexes[0];
    let at = (chunk.chunk_start_offset + chunk.chunk_length / 2) as usize;
    for b in &mut flipped[at..at + 64] {
        *b ^= 0x5A;
    }
    let corrupt = dir.path().join("corrupt.mcap");
    std::fs::write(&corrupt, &flipped).unwrap();
    std::fs::write(dir.path().join("empty.mcap"), b"").unwrap();

    let ds = Dataset::open(dir.path(), options()).unwrap();
    assert_eq!(ds.episode_files().len(), 5, "the original and its 4 copies");
    assert_eq!(ds.len(), 5 * STEPS);
    let skipped: Vec<String> = ds.skipped().iter().map(|e| e.to_string()).collect();
    assert_eq!(skipped.len(), 3, "{skipped:?}");
    let find = |name: &str| {
        skipped
            .iter()
            .find(|s| s.contains(name))
            .unwrap_or_else(|| panic!("{name} not in {skipped:?}"))
            .clone()
    };
    let t = find("truncated.mcap");
    assert!(
        t.contains(&format!("offset {}", bytes.len() / 2 - 8)),
        "{t}"
    );
    let c = find("corrupt.mcap");
    assert!(
        c.contains(&format!("offset {}", chunk.chunk_start_offset)),
        "{c}"
    );
    assert!(find("empty.mcap").contains("offset 0"));

    let (train, val) = ds.split(0.3, 7);
    assert_eq!(train.len() + val.len(), ds.len());
    assert!(!train.is_empty() && !val.is_empty());
    let episodes = |ix: &[usize]| {
        let mut e: Vec<u32> = ix.iter().map(|&i| ds.locate(i).unwrap().0).collect();
        e.dedup();
        e
    };
    let (te, ve) = (episodes(&train), episodes(&val));
    assert!(
        te.iter().all(|e| !ve.contains(e)),
        "no episode on both sides"
    );
    assert_eq!(ds.split(0.3, 7), (train, val), "deterministic");
}
