//! Dataset sampling rate for training, ours against LeRobot's `LeRobotDataset`, on the same
//! data in one run: synthetic episodes (3 cameras: a raw rgb8 head camera and two JPEG wrist
//! cameras, the head masks, proprio and actions at 50 Hz) recorded through `Recorder`, exported
//! with `vca_recorder::lerobot::export` (PNG image features) and imported back (rgb8); with
//! the `video` feature also exported with video features (mp4, LeRobot's defaults), and the
//! same content written by LeRobot itself (`LeRobotDataset.create(use_videos=True)` fed the
//! frames of the PNG export: `lerobot_dataset_check.py rewrite`), each sampled by
//! `LeRobotDataset` in the same run.
//! A sample is the observation at t (every image decoded, the mask, the state) and the action
//! chunk t..t+K with its padding flags; indices are drawn at random (seeded, the same count on
//! both sides), one thread each.
//!
//! `cargo bench -p vca-recorder --bench lerobot_sampling [--features video]` prints `name value
//! unit` lines.
//! Sizes: `VCA_BENCH_WIDTH` x `VCA_BENCH_HEIGHT` (default 320 x 240), `VCA_BENCH_EPISODES` (4)
//! of `VCA_BENCH_STEPS` (150) steps, `VCA_BENCH_SAMPLES` (300), K = `VCA_BENCH_K` (100).
//! Needs the LeRobot venv (`python/crosscheck/setup-lerobot-venv`, run here).

#[path = "../tests/lerobot_support/mod.rs"]
mod lerobot_support;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use lerobot_support::{Shape, record};
use vca_recorder::dataset::{Dataset, DatasetOptions};
use vca_recorder::lerobot::{ExportOptions, ImageStorage, ImportOptions, export, import};

fn env(name: &str, default: usize) -> usize {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

/// `n` indices below `len` from a 64-bit LCG seeded with `seed`.
fn indices(n: usize, len: usize, seed: u64) -> Vec<usize> {
    let mut x = seed;
    (0..n)
        .map(|_| {
            x = x
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            ((x >> 33) as usize) % len
        })
        .collect()
}

fn ours(name: &str, dir: &Path, options: &DatasetOptions, n: usize) {
    let ds = Dataset::open(dir, options.clone()).expect("open");
    let idx = indices(n, ds.len(), 7);
    for &i in idx.iter().take(8) {
        ds.get(i).expect("warm-up sample");
    }
    let t = Instant::now();
    for &i in &idx {
        let s = ds.get(i).expect("sample");
        assert_eq!(s.action_is_pad.len(), options.chunk_len);
    }
    let dt = t.elapsed().as_secs_f64();
    println!("{name} {:.1} samples/s", n as f64 / dt);
    println!("{name}_us {:.0} us/sample", dt / n as f64 * 1e6);
}

fn main() {
    let shape = Shape {
        width: env("VCA_BENCH_WIDTH", 320) as u32,
        height: env("VCA_BENCH_HEIGHT", 240) as u32,
        steps: env("VCA_BENCH_STEPS", 150),
        prompt_at: 10,
        wrists: 2,
    };
    let episodes = env("VCA_BENCH_EPISODES", 4);
    let n = env("VCA_BENCH_SAMPLES", 300);
    let k = env("VCA_BENCH_K", 100);
    let dir = tempfile::tempdir().expect("tempdir");
    let mcap = dir.path().join("episodes");
    std::fs::create_dir_all(&mcap).expect("mkdir");
    for e in 0..episodes {
        record(&mcap, e, "pick cube", shape);
    }
    let cameras: Vec<String> = ["head", "wrist_left", "wrist_right"]
        .map(String::from)
        .to_vec();
    let lerobot = dir.path().join("lerobot");
    let t = Instant::now();
    let s = export(
        &mcap,
        &lerobot,
        &ExportOptions {
            cameras: cameras.clone(),
            images: ImageStorage::Png,
            ..ExportOptions::default()
        },
        &mut |_, _| {},
    )
    .expect("export");
    let dt = t.elapsed().as_secs_f64();
    println!(
        "# {} episodes, {} frames, {} cameras {}x{}, K = {k}, {n} random samples",
        s.episodes,
        s.frames,
        cameras.len(),
        shape.width,
        shape.height
    );
    println!(
        "export_png_frames_per_s {:.1} frames/s",
        s.frames as f64 / dt
    );
    let video = dir.path().join("lerobot_video");
    if cfg!(feature = "video") {
        let t = Instant::now();
        let v = export(
            &mcap,
            &video,
            &ExportOptions {
                cameras: cameras.clone(),
                images: ImageStorage::Video(Default::default()),
                ..ExportOptions::default()
            },
            &mut |_, _| {},
        )
        .expect("video export");
        println!(
            "export_video_frames_per_s {:.1} frames/s",
            v.frames as f64 / t.elapsed().as_secs_f64()
        );
    }
    let back = dir.path().join("back");
    let t = Instant::now();
    let imported =
        import(&lerobot, &back, &ImportOptions::default(), &mut |_, _| {}).expect("import");
    println!(
        "import_frames_per_s {:.1} frames/s",
        imported.frames as f64 / t.elapsed().as_secs_f64()
    );
    let options = DatasetOptions {
        cameras,
        chunk_len: k,
        ..DatasetOptions::default()
    };
    ours("ours_sample_random_recorded", &mcap, &options, n);
    ours("ours_sample_random_imported_rgb8", &back, &options, n);

    let skip = std::env::var_os("VCA_SKIP_PY_ORACLES").is_some_and(|v| v == "1");
    let python = (!skip).then(|| {
        let setup = crosscheck_script("setup-lerobot-venv");
        let out = Command::new(&setup)
            .output()
            .expect("run setup-lerobot-venv");
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let venv = String::from_utf8(out.stdout).expect("utf-8");
        Path::new(venv.lines().last().expect("venv path").trim()).join("bin/python")
    });
    let Some(python) = python else {
        return;
    };
    let check = |args: &[&std::ffi::OsStr]| {
        let out = Command::new(&python)
            .arg(crosscheck_script("lerobot_dataset_check.py"))
            .args(args)
            .env("OMP_NUM_THREADS", "1")
            .output()
            .expect("run lerobot_dataset_check.py");
        assert!(
            out.status.success(),
            "{args:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        String::from_utf8_lossy(&out.stdout).into_owned()
    };
    let (k, n) = (k.to_string(), n.to_string());
    let bench = |root: &Path, name: &str| {
        let out = check(&[
            "bench".as_ref(),
            root.as_os_str(),
            k.as_ref(),
            n.as_ref(),
            "7".as_ref(),
        ]);
        print!(
            "{}",
            out.replace("lerobot_dataset_", &format!("lerobot_dataset_{name}_"))
        );
    };
    bench(&lerobot, "ours_png");
    if cfg!(feature = "video") {
        bench(&video, "ours_video");
        let theirs = dir.path().join("lerobot_written_video");
        check(&["rewrite".as_ref(), lerobot.as_os_str(), theirs.as_os_str()]);
        bench(&theirs, "lerobot_written_video");
    }
}

/// A script of `python/crosscheck/` (this crate sits in the workspace root).
fn crosscheck_script(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("the workspace root")
        .join("python/crosscheck")
        .join(name)
}
