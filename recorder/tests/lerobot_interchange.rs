//! LeRobot v3 interchange (`vca_recorder::lerobot`):
//! - MCAP -> LeRobot -> MCAP: every sample of the re-imported episodes equals the original's
//!   (states, actions and action chunks, images bit-exact through PNG, masks exact);
//! - LeRobot 0.4.4's own `LeRobotDataset` loads our export and agrees with our reader frame by
//!   frame, plain and with `delta_timestamps` for the action chunk
//!   (`python/crosscheck/lerobot_dataset_check.py check`);
//! - a dataset written by LeRobot itself (`LeRobotDataset.create`, `add_frame`, `save_episode`)
//!   imported by us equals what LeRobot was given;
//! - a bad info.json field is named in the error;
//! - with the `video` feature, the export with video features (mp4 as LeRobot writes them):
//!   LeRobot's `LeRobotDataset` opens it and every decoded frame matches the lossless export's
//!   at PSNR >= 35 dB, through plain and `delta_timestamps` queries
//!   (`lerobot_dataset_check.py check-video`), and our import of it gives every sample back
//!   (states, actions and masks exact, images at 35 dB or better); and datasets LeRobot writes with video features
//!   (H.264 and AV1, its own encoder) import exactly as LeRobotDataset itself decodes them.
//!
//! The Python checks need the LeRobot venv (`python/crosscheck/setup-lerobot-venv`, run here);
//! it failing to build is a test failure. `VCA_SKIP_PY_ORACLES=1` skips them deliberately.

mod lerobot_support;

use std::path::{Path, PathBuf};
use std::process::Command;

use lerobot_support::{Shape, record};
use serde_json::{Value, json};
use vca_recorder::dataset::{Dataset, DatasetOptions, Hwc};
use vca_recorder::lerobot::{
    ExportOptions, ImageStorage, ImportOptions, LeRobotError, export, import,
};
use vca_recorder::sha256_hex;

const SHAPE: Shape = Shape {
    width: 16,
    height: 12,
    steps: 24,
    prompt_at: 6,
    wrists: 1,
};
const K: usize = 5;

fn cameras() -> Vec<String> {
    vec!["head".into(), "wrist_left".into()]
}

fn options(mask_class: u8) -> DatasetOptions {
    DatasetOptions {
        cameras: cameras(),
        masked_views: vec!["head".into()],
        mask_class,
        chunk_len: K,
        ..DatasetOptions::default()
    }
}

fn export_options() -> ExportOptions {
    ExportOptions {
        cameras: cameras(),
        masked_views: vec!["head".into()],
        mask_class: 1,
        // Bit-exact: the round trips below compare digests.
        images: ImageStorage::Png,
        ..ExportOptions::default()
    }
}

/// Three recorded episodes (two tasks, the last one shorter) in `dir/episodes`, exported to
/// `dir/lerobot`.
fn recorded_and_exported(dir: &Path) -> (PathBuf, PathBuf) {
    let episodes = dir.join("episodes");
    std::fs::create_dir_all(&episodes).unwrap();
    record(&episodes, 0, "pick cube", SHAPE);
    record(&episodes, 1, "open drawer", SHAPE);
    record(&episodes, 2, "pick cube", Shape { steps: 9, ..SHAPE });
    let out = dir.join("lerobot");
    let s = export(&episodes, &out, &export_options(), &mut |_, _| {}).unwrap();
    assert_eq!((s.episodes, s.frames, s.tasks, s.fps), (3, 57, 2, 50));
    assert!(s.skipped.is_empty(), "{:?}", s.skipped);
    (episodes, out)
}

#[test]
fn mcap_to_lerobot_to_mcap_is_exact() {
    let dir = tempfile::tempdir().unwrap();
    let (episodes, lerobot) = recorded_and_exported(dir.path());
    for f in [
        "meta/info.json",
        "meta/stats.json",
        "meta/tasks.parquet",
        "meta/episodes/chunk-000/file-000.parquet",
        "data/chunk-000/file-000.parquet",
    ] {
        assert!(lerobot.join(f).is_file(), "{f}");
    }
    let info: Value =
        serde_json::from_str(&std::fs::read_to_string(lerobot.join("meta/info.json")).unwrap())
            .unwrap();
    assert_eq!(info["codebase_version"], "v3.0");
    assert_eq!(info["total_frames"], 57);
    assert_eq!(info["robot_type"], "testbot");
    assert_eq!(
        info["features"]["observation.images.head"]["shape"],
        json!([12, 16, 3])
    );
    assert_eq!(
        info["features"]["observation.mask.head"]["shape"],
        json!([12, 16, 1])
    );
    assert_eq!(info["features"]["observation.state"]["shape"], json!([10]));

    let back = dir.path().join("back");
    let s = import(
        &lerobot,
        &back,
        &ImportOptions {
            robot: None,
            mask_class: 1,
        },
        &mut |_, _| {},
    )
    .unwrap();
    assert_eq!((s.files.len(), s.frames), (3, 57));
    assert_eq!(s.cameras, cameras());
    assert_eq!(s.masked_views, ["head"]);
    assert!(s.ignored.is_empty(), "{:?}", s.ignored);

    let a = Dataset::open(&episodes, options(1)).unwrap();
    let b = Dataset::open(&back, options(1)).unwrap();
    assert_eq!(a.len(), 57);
    assert_eq!(b.len(), a.len());
    assert_eq!(a.dims(), b.dims());
    let mut masked = 0;
    for i in 0..a.len() {
        let (x, y) = (a.get(i).unwrap(), b.get(i).unwrap());
        assert_eq!(x.episode, y.episode, "sample {i}");
        assert_eq!(x.proprio, y.proprio, "state of sample {i}");
        assert_eq!(x.actions, y.actions, "action chunk of sample {i}");
        assert_eq!(x.action_is_pad, y.action_is_pad, "pads of sample {i}");
        assert_eq!(x.images, y.images, "images of sample {i}");
        assert_eq!(x.masks, y.masks, "mask of sample {i}");
        masked += usize::from(x.masks[0].data.contains(&1));
    }
    assert!(masked > 30, "the masks are not all empty ({masked})");
    // Tasks and the robot come back through the episode metadata.
    let names: Vec<String> = b
        .episode_files()
        .iter()
        .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
        .collect();
    assert_eq!(
        names,
        [
            "testbot_lerobot_ep000000_pick_cube.mcap",
            "testbot_lerobot_ep000001_open_drawer.mcap",
            "testbot_lerobot_ep000002_pick_cube.mcap"
        ]
    );
}

/// HWC bytes of a sample's image, masks as 0/255 (what LeRobot's PIL decoding gives).
fn digest(img: &Hwc, mask: bool) -> String {
    if mask {
        let d: Vec<u8> = img
            .data
            .iter()
            .map(|&p| if p != 0 { 255 } else { 0 })
            .collect();
        sha256_hex(&d)
    } else {
        sha256_hex(&img.data)
    }
}

/// The LeRobot venv's python (None when skipped deliberately).
fn lerobot_python() -> Option<PathBuf> {
    vca_test_support::oracle_venv_python("setup-lerobot-venv", "the LeRobotDataset checks")
}

fn run_check(python: &Path, args: &[&std::ffi::OsStr]) -> String {
    let out = Command::new(python)
        .arg(crosscheck_script("lerobot_dataset_check.py"))
        .args(args)
        .env("OMP_NUM_THREADS", "1")
        .output()
        .expect("run python");
    assert!(
        out.status.success(),
        "lerobot_dataset_check.py {:?} failed:\n{}",
        args,
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

#[test]
fn lerobot_dataset_reads_our_export_as_our_reader_does() {
    let Some(python) = lerobot_python() else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let (episodes, lerobot) = recorded_and_exported(dir.path());
    let ds = Dataset::open(&episodes, options(1)).unwrap();
    let tasks = ["pick cube", "open drawer", "pick cube"];
    let mut frames = Vec::new();
    let mut frame_index = 0;
    for i in 0..ds.len() {
        let s = ds.get(i).unwrap();
        if i > 0 && ds.locate(i - 1).unwrap().0 != s.episode {
            frame_index = 0;
        }
        let mut images = serde_json::Map::new();
        let mut shapes = serde_json::Map::new();
        for (c, img) in s.images.iter().enumerate() {
            let key = format!("observation.images.{}", cameras()[c]);
            images.insert(key.clone(), json!(digest(img, false)));
            shapes.insert(key, json!([img.height, img.width, 3]));
        }
        images.insert(
            "observation.mask.head".into(),
            json!(digest(&s.masks[0], true)),
        );
        shapes.insert(
            "observation.mask.head".into(),
            json!([s.masks[0].height, s.masks[0].width, 1]),
        );
        frames.push(json!({
            "index": i,
            "episode_index": s.episode,
            "frame_index": frame_index,
            "task": tasks[s.episode as usize],
            "state": s.proprio,
            "action": s.actions[..7],
            "action_chunk": s.actions,
            "action_is_pad": s.action_is_pad,
            "images": images,
            "shapes": shapes,
        }));
        frame_index += 1;
    }
    let dump = dir.path().join("dump.json");
    std::fs::write(
        &dump,
        json!({"fps": 50, "chunk": K, "episodes": 3, "frames": frames}).to_string(),
    )
    .unwrap();
    let out = run_check(
        &python,
        &["check".as_ref(), lerobot.as_os_str(), dump.as_os_str()],
    );
    assert!(out.contains("57 frames of 3 episodes equal"), "{out}");
}

#[test]
fn a_dataset_written_by_lerobot_imports_equal() {
    let Some(python) = lerobot_python() else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("made");
    let dump = dir.path().join("made.json");
    // Another robot's state: an SO-100 arm's 6 joint positions (angles up to 3 rad, no
    // gripper opening in [0, 1]) and 6 actions, not VCA's end-effector layout.
    run_check(
        &python,
        &[
            "make".as_ref(),
            root.as_os_str(),
            dump.as_os_str(),
            "png".as_ref(),
            "6".as_ref(),
            "6".as_ref(),
        ],
    );
    let want: Value = serde_json::from_str(&std::fs::read_to_string(&dump).unwrap()).unwrap();
    let frames = want["frames"].as_array().unwrap();
    let out = dir.path().join("episodes");
    let s = import(&root, &out, &ImportOptions::default(), &mut |_, _| {}).unwrap();
    assert_eq!((s.files.len(), s.frames), (3, frames.len()));
    assert_eq!(s.cameras, ["head", "wrist_left"]);
    assert_eq!(
        (s.state, s.action_dim),
        ((6, 0), 6),
        "another robot's layout"
    );
    assert!(
        frames
            .iter()
            .any(|f| f["state"]
                .as_array()
                .unwrap()
                .iter()
                .any(|q| q.as_f64().unwrap().abs() > 1.0)),
        "the fixture has values no gripper rule would take"
    );
    let ds = Dataset::open(&out, options(0)).unwrap();
    assert_eq!(ds.len(), frames.len());
    for (i, f) in frames.iter().enumerate() {
        let s = ds.get(i).unwrap();
        assert_eq!(i64::from(s.episode), f["episode_index"].as_i64().unwrap());
        let floats = |v: &Value| -> Vec<f32> {
            v.as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_f64().unwrap() as f32)
                .collect()
        };
        assert_eq!(s.proprio, floats(&f["state"]), "state of frame {i}");
        assert_eq!(
            &s.actions[..6],
            floats(&f["action"]).as_slice(),
            "frame {i}"
        );
        assert_eq!(
            digest(&s.images[0], false),
            f["images"]["head"],
            "frame {i}"
        );
        assert_eq!(
            digest(&s.images[1], false),
            f["images"]["wrist_left"],
            "frame {i}"
        );
        assert_eq!(
            sha256_hex(&s.masks[0].data),
            f["mask_head"],
            "mask of frame {i}"
        );
    }
    // Each episode's task is in its metadata.
    let tasks: Vec<String> = ds
        .episode_files()
        .iter()
        .map(|p| {
            vca_recorder::dataset::file::McapFile::open(p)
                .unwrap()
                .metadata("vca_episode")
                .unwrap()
                .unwrap()["task_name"]
                .clone()
        })
        .collect();
    assert_eq!(tasks, ["pick the cube", "open the drawer", "pick the cube"]);
    // The robot type became the robot name of the topics and files.
    assert!(
        s.files[0]
            .file_name()
            .unwrap()
            .to_string_lossy()
            .starts_with("so100_lerobot_ep000000_pick_the_cube")
    );
}

/// Camera frames as a camera sees a scene (smooth shading, an object moving across it), a
/// video codec's kind of content, at a size SVT-AV1 takes (64x64 at least) where the object's
/// edges are the share of the frame they are in a camera's view.
#[cfg(feature = "video")]
const VIDEO_SHAPE: Shape = Shape {
    width: 160,
    height: 128,
    steps: 30,
    prompt_at: 6,
    wrists: 1,
};

#[cfg(feature = "video")]
#[test]
fn lerobot_dataset_decodes_our_video_export_close_to_the_lossless_one() {
    use vca_recorder::lerobot::video::psnr;
    use vca_recorder::lerobot::{VideoCodec, VideoOptions};
    let python = lerobot_python();
    let dir = tempfile::tempdir().unwrap();
    let episodes = dir.path().join("episodes");
    std::fs::create_dir_all(&episodes).unwrap();
    record(&episodes, 0, "pick cube", VIDEO_SHAPE);
    record(&episodes, 1, "open drawer", VIDEO_SHAPE);
    record(
        &episodes,
        2,
        "pick cube",
        Shape {
            steps: 11,
            ..VIDEO_SHAPE
        },
    );
    let png = dir.path().join("png");
    export(&episodes, &png, &export_options(), &mut |_, _| {}).unwrap();
    for codec in [VideoCodec::Av1, VideoCodec::H264] {
        let video = dir.path().join(format!("{codec:?}"));
        let video_options = ExportOptions {
            images: ImageStorage::Video(VideoOptions {
                codec: Some(codec),
                ..VideoOptions::default()
            }),
            // Small files: the episodes spread over several mp4 files per camera.
            video_file_size_mb: 0,
            ..export_options()
        };
        let s = export(&episodes, &video, &video_options, &mut |_, _| {}).unwrap();
        assert_eq!((s.episodes, s.frames), (3, 71));
        assert_eq!(s.video_files, 2 * 3, "a file per camera per episode");
        let info: Value =
            serde_json::from_str(&std::fs::read_to_string(video.join("meta/info.json")).unwrap())
                .unwrap();
        let head = &info["features"]["observation.images.head"];
        assert_eq!(head["dtype"], "video");
        assert_eq!(head["info"]["video.codec"], codec.canonical_name());
        assert!(
            video
                .join("videos/observation.images.wrist_left/chunk-000/file-002.mp4")
                .is_file()
        );
        // Back through our import: every sample as recorded but for the codec's loss.
        let back = dir.path().join(format!("{codec:?}-back"));
        import(&video, &back, &ImportOptions::default(), &mut |_, _| {}).unwrap();
        let original = Dataset::open(&episodes, options(1)).unwrap();
        let again = Dataset::open(&back, options(0)).unwrap();
        assert_eq!(again.len(), original.len());
        for i in 0..original.len() {
            let (a, b) = (original.get(i).unwrap(), again.get(i).unwrap());
            assert_eq!(a.proprio, b.proprio, "{codec:?}: state of sample {i}");
            assert_eq!(a.actions, b.actions, "{codec:?}: actions of sample {i}");
            assert_eq!(a.masks, b.masks, "{codec:?}: masks of sample {i}");
            for (x, y) in a.images.iter().zip(&b.images) {
                let p = psnr(&x.data, &y.data);
                assert!(p >= 35.0, "{codec:?}: sample {i}: {p:.1} dB");
            }
        }
        let Some(python) = &python else {
            continue;
        };
        let out = run_check(
            python,
            &[
                "check-video".as_ref(),
                png.as_os_str(),
                video.as_os_str(),
                "35".as_ref(),
            ],
        );
        assert!(out.contains("71 frames of 3 episodes"), "{codec:?}: {out}");
        eprintln!("{codec:?}: {out}");
    }
}

#[cfg(feature = "video")]
#[test]
fn a_video_dataset_written_by_lerobot_imports_as_lerobot_decodes_it() {
    use vca_recorder::lerobot::video::psnr;
    let Some(python) = lerobot_python() else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    for vcodec in ["h264", "libsvtav1"] {
        let root = dir.path().join(vcodec);
        let dump = dir.path().join(format!("{vcodec}.json"));
        run_check(
            &python,
            &[
                "make".as_ref(),
                root.as_os_str(),
                dump.as_os_str(),
                vcodec.as_ref(),
            ],
        );
        let want: Value = serde_json::from_str(&std::fs::read_to_string(&dump).unwrap()).unwrap();
        let frames = want["frames"].as_array().unwrap();
        let (h, w) = (
            want["height"].as_u64().unwrap() as usize,
            want["width"].as_u64().unwrap() as usize,
        );
        let given = std::fs::read(dir.path().join(format!("{vcodec}.json.frames"))).unwrap();
        assert_eq!(given.len(), frames.len() * 2 * h * w * 3);
        // The oracle: the frames as LeRobotDataset (torchcodec) decodes LeRobot's videos.
        let decoded = dir.path().join(format!("{vcodec}.decoded"));
        run_check(
            &python,
            &["frames".as_ref(), root.as_os_str(), decoded.as_os_str()],
        );
        let theirs = std::fs::read(&decoded).unwrap();
        assert_eq!(theirs.len(), given.len());
        let out = dir.path().join(format!("{vcodec}-episodes"));
        let s = import(&root, &out, &ImportOptions::default(), &mut |_, _| {}).unwrap();
        assert_eq!((s.files.len(), s.frames), (3, frames.len()), "{vcodec}");
        let ds = Dataset::open(&out, options(0)).unwrap();
        assert_eq!(ds.len(), frames.len(), "{vcodec}");
        let mut worst = f64::INFINITY;
        for (i, f) in frames.iter().enumerate() {
            let s = ds.get(i).unwrap();
            assert_eq!(i64::from(s.episode), f["episode_index"].as_i64().unwrap());
            let state: Vec<f32> = f["state"]
                .as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_f64().unwrap() as f32)
                .collect();
            assert_eq!(s.proprio, state, "{vcodec}: state of frame {i}");
            for c in 0..2 {
                let off = (i * 2 + c) * h * w * 3;
                let img = &s.images[c];
                assert_eq!((img.height, img.width), (h, w));
                assert!(
                    theirs[off..off + h * w * 3] == img.data[..],
                    "{vcodec}: camera {c} of frame {i} differs from LeRobot's decoding"
                );
                worst = worst.min(psnr(&given[off..off + h * w * 3], &img.data));
            }
            assert_eq!(
                sha256_hex(&s.masks[0].data),
                f["mask_head"],
                "{vcodec}: mask of frame {i}"
            );
        }
        // LeRobot's own encoding loss, for the record (its AV1 at preset 12 repeats a frame
        // between keyframes of this scene nearly as it was).
        eprintln!(
            "{vcodec}: {} frames imported as LeRobot decodes them; worst PSNR against the \
             frames it was given {worst:.1} dB",
            frames.len()
        );
    }
}

#[cfg(not(feature = "video"))]
#[test]
fn video_without_the_feature_is_refused_saying_how_to_build_it() {
    let dir = tempfile::tempdir().unwrap();
    let (episodes, lerobot) = recorded_and_exported(dir.path());
    let options = ExportOptions {
        images: ImageStorage::Video(Default::default()),
        ..export_options()
    };
    let err = export(&episodes, &dir.path().join("v"), &options, &mut |_, _| {}).unwrap_err();
    assert!(
        err.to_string().contains("--features vca-recorder/video"),
        "{err}"
    );
    assert_eq!(ExportOptions::default().images, ImageStorage::Png);
    // A dataset with a video feature is refused by the import, naming the field.
    let info_path = lerobot.join("meta/info.json");
    let mut doc: Value =
        serde_json::from_str(&std::fs::read_to_string(&info_path).unwrap()).unwrap();
    doc["features"]["observation.images.head"]["dtype"] = json!("video");
    std::fs::write(&info_path, doc.to_string()).unwrap();
    let err = import(
        &lerobot,
        &dir.path().join("back"),
        &ImportOptions::default(),
        &mut |_, _| {},
    )
    .unwrap_err();
    assert!(
        matches!(&err, LeRobotError::Field { field, .. } if field == "features.observation.images.head.dtype"),
        "{err}"
    );
}

/// An edit of info.json.
type Edit = fn(&mut Value);

#[test]
fn bad_info_json_fields_are_named() {
    let dir = tempfile::tempdir().unwrap();
    let (_, lerobot) = recorded_and_exported(dir.path());
    let info_path = lerobot.join("meta/info.json");
    let original = std::fs::read_to_string(&info_path).unwrap();
    let cases: [(&str, Edit); 5] = [
        ("codebase_version", |d| {
            d["codebase_version"] = json!("v2.1")
        }),
        ("features.observation.mask.head.dtype", |d| {
            d["features"]["observation.mask.head"]["dtype"] = json!("video")
        }),
        ("features.observation.images.head.dtype", |d| {
            d["features"]["observation.images.head"]["dtype"] = json!("audio")
        }),
        ("features.observation.state.shape", |d| {
            d["features"]["observation.state"]["shape"] = json!([1025])
        }),
        ("features.action", |d| {
            d["features"].as_object_mut().unwrap().remove("action");
        }),
    ];
    for (field, edit) in cases {
        let mut doc: Value = serde_json::from_str(&original).unwrap();
        edit(&mut doc);
        std::fs::write(&info_path, doc.to_string()).unwrap();
        let err = import(
            &lerobot,
            &dir.path().join("never"),
            &ImportOptions::default(),
            &mut |_, _| {},
        )
        .unwrap_err();
        assert!(
            matches!(&err, LeRobotError::Field { field: f, file, .. }
                if f == field && file.ends_with("meta/info.json")),
            "{field}: {err}"
        );
        let text = err.to_string();
        assert!(
            text.contains("meta/info.json") && text.contains(field),
            "{text}"
        );
    }
    // A column of the wrong type in a data file is named with the file.
    std::fs::write(&info_path, &original).unwrap();
    let mut doc: Value = serde_json::from_str(&original).unwrap();
    doc["features"]["observation.state"]["shape"] = json!([29]);
    std::fs::write(&info_path, doc.to_string()).unwrap();
    let err = import(
        &lerobot,
        &dir.path().join("never2"),
        &ImportOptions::default(),
        &mut |_, _| {},
    )
    .unwrap_err()
    .to_string();
    assert!(
        err.contains("data/chunk-000/file-000.parquet")
            && err.contains("observation.state")
            && err.contains("info.json says 29"),
        "{err}"
    );
    // Exporting onto a non-empty folder is refused.
    let again = export(
        &dir.path().join("episodes"),
        &lerobot,
        &export_options(),
        &mut |_, _| {},
    );
    assert!(matches!(again, Err(LeRobotError::Invalid(m)) if m.contains("not empty")));
}

/// A script of `python/crosscheck/` (this crate sits in the workspace root).
fn crosscheck_script(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("the workspace root")
        .join("python/crosscheck")
        .join(name)
}
