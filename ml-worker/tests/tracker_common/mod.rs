//! Shared by the tracker tests: the official EfficientTAM oracle
//! (python/crosscheck/tracker_efficienttam.py in the venv of
//! python/crosscheck/setup-tracker-venv), run once per version of the script and cached in
//! cargo's target tmpdir, and the comparison used by every parity check.

#![allow(dead_code)]

use std::collections::HashMap;
use std::hash::{DefaultHasher, Hash, Hasher};
use std::path::{Path, PathBuf};
use std::process::Command;

use tch::{Kind, Tensor};

pub(crate) fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .to_path_buf()
}

/// The tracker venv's python, or `None` when `VCA_SKIP_PY_ORACLES=1` asks to skip.
pub(crate) fn tracker_python() -> Option<PathBuf> {
    vca_test_support::oracle_venv_python("setup-tracker-venv", "the EfficientTAM parity check")
}

/// Runs `tracker_efficienttam.py <args...> DIR` once (keyed by the script's content and the
/// arguments; `flock` lets one test process make it while the others wait); returns DIR.
pub(crate) fn oracle(args: &[&str]) -> Option<PathBuf> {
    oracle_script("tracker_efficienttam.py", args)
}

/// As [`oracle`] for another oracle script of python/crosscheck (the SAM 2.1 one,
/// `tracker_sam21.py`); the key also covers the shared `tracker_util.py`.
pub(crate) fn oracle_script(script: &str, args: &[&str]) -> Option<PathBuf> {
    let python = tracker_python()?;
    let script_name = script;
    let script = workspace_root().join("python/crosscheck").join(script_name);
    let convert = workspace_root().join("python/tools/convert-tracker-checkpoint");
    let util = workspace_root().join("python/crosscheck/tracker_util.py");
    let mut hasher = DefaultHasher::new();
    std::fs::read(&script).unwrap().hash(&mut hasher);
    std::fs::read(&convert).unwrap().hash(&mut hasher);
    if script_name != "tracker_efficienttam.py" {
        std::fs::read(&util).unwrap().hash(&mut hasher);
    }
    python.hash(&mut hasher);
    args.hash(&mut hasher);
    let stem = script_name.trim_end_matches(".py");
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!(
        "{stem}-{}-{:016x}",
        args[0],
        hasher.finish()
    ));
    let make = r#"d="$1"; shift; [ -f "$d/done" ] || { rm -rf "$d" && "$@" && touch "$d/done"; }"#;
    let mut cmd = Command::new("flock");
    cmd.arg(dir.with_extension("lock"))
        .args(["sh", "-c", make, "sh"])
        .arg(&dir)
        .arg(&python)
        .arg(&script);
    cmd.arg(args[0]).arg(&dir).args(&args[1..]);
    let out = cmd
        .env("OMP_NUM_THREADS", "2")
        .output()
        .expect("run flock (util-linux)");
    assert!(
        out.status.success(),
        "{script_name} {args:?} failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    Some(dir)
}

/// A safetensors file as a map.
pub(crate) fn read(path: &Path) -> HashMap<String, Tensor> {
    Tensor::read_safetensors(path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .into_iter()
        .collect()
}

/// Asserts `ours` equals `theirs` elementwise within `1e-4 + 1e-4 * |theirs|` (absolute
/// below magnitude 1, relative above); prints the largest absolute and relative differences.
pub(crate) fn assert_close(name: &str, ours: &Tensor, theirs: &Tensor) {
    assert_close_tol(name, ours, theirs, 1e-4)
}

/// As [`assert_close`] with tolerance `tol`.
pub(crate) fn assert_close_tol(name: &str, ours: &Tensor, theirs: &Tensor, tol: f64) {
    let ours = ours.to_kind(Kind::Double);
    let theirs = theirs.to_kind(Kind::Double);
    assert_eq!(ours.size(), theirs.size(), "{name}: shape");
    let diff = (&ours - &theirs).abs();
    let max_abs = diff.max().double_value(&[]);
    let excess = (&diff - (theirs.abs() * tol + tol)).max().double_value(&[]);
    let scale = theirs.abs().max().double_value(&[]);
    eprintln!("{name}: max |diff| {max_abs:.3e} (max |ref| {scale:.3e})");
    assert!(
        excess <= 0.0,
        "{name}: differs beyond {tol} (abs + rel): max |diff| {max_abs:.3e}, max |ref| {scale:.3e}"
    );
}

/// Runs the official `stream` oracle's frames (`io`: `frames`, `click`, `logits` of
/// python/crosscheck/tracker_efficienttam.py `stream` / `stream-weights`) through our streaming
/// tracker on `model` with one class clicked at frame 0, and asserts each frame's logits
/// ([`assert_close`]) and the IoU of the binarised masks over the pixels where the official
/// |logit| exceeds 1e-3 (> 0.99). Returns the worst IoU.
pub(crate) fn assert_stream_matches(
    model: vca_ml_worker::tracker::EfficientTam,
    io: &HashMap<String, Tensor>,
) -> f64 {
    use vca_ml_worker::tracker::{Tracker, TrackerPrompt};
    let frames = &io["frames"];
    let theirs = &io["logits"];
    let click = &io["click"];
    let (cx, cy) = (
        click.double_value(&[0, 0]) as f32,
        click.double_value(&[0, 1]) as f32,
    );
    let mut tracker = Tracker::new(model, 1);
    let mut worst_iou = 1.0f64;
    for i in 0..frames.size()[0] {
        let mut out = tracker.track(&frames.get(i)).unwrap();
        if i == 0 {
            out = tracker
                .prompt(0, &TrackerPrompt::Points(vec![(cx, cy, true)]))
                .unwrap();
        }
        let ours = out.mask_logits.get(0);
        let reference = theirs.get(i);
        assert_close(&format!("frame {i} logits"), &ours, &reference);
        let sure = reference.abs().gt(1e-3);
        let a = ours.gt(0.0).logical_and(&sure);
        let b = reference.gt(0.0).logical_and(&sure);
        let inter = a.logical_and(&b).sum(Kind::Float).double_value(&[]);
        let union = a.logical_or(&b).sum(Kind::Float).double_value(&[]);
        let iou = if union > 0.0 { inter / union } else { 1.0 };
        eprintln!(
            "frame {i}: IoU {iou:.5} over {} confident pixels",
            sure.sum(Kind::Int64).int64_value(&[])
        );
        worst_iou = worst_iou.min(iou);
        assert!(iou > 0.99, "frame {i}: IoU {iou}");
    }
    worst_iou
}

const DISC_W: i64 = 160;
const DISC_H: i64 = 120;

/// A clip of `n` frames (`DISC_W x DISC_H`, resized to the model's 128 x 128 by the trainer and the
/// stream alike): a red disc moving right from `x0` and a blue square moving left over a
/// smooth gradient, the disc's mask, a click on the disc's centre.
pub(crate) fn moving_disc_clip(x0: f64, n: usize) -> vca_ml_worker::train::tracker::Clip {
    let opts = (Kind::Float, tch::Device::Cpu);
    let y = Tensor::arange(DISC_H, opts)
        .view([DISC_H, 1])
        .expand([DISC_H, DISC_W], false);
    let x = Tensor::arange(DISC_W, opts)
        .view([1, DISC_W])
        .expand([DISC_H, DISC_W], false);
    let mut frames = Vec::new();
    let mut masks = Vec::new();
    for t in 0..n as i64 {
        let (cx, cy) = (x0 + 9.0 * t as f64, 45.0 + 2.0 * t as f64);
        let disc = ((&x - cx).square() + (&y - cy).square())
            .le(15.0 * 15.0)
            .to_kind(Kind::Float);
        let (sx, sy) = (125.0 - 8.0 * t as f64, 85.0);
        let square = (&x - sx)
            .abs()
            .le(13.0)
            .logical_and(&(&y - sy).abs().le(13.0))
            .to_kind(Kind::Float);
        let keep = 1.0 - (&disc + &square).clamp_max(1.0);
        let r = (&x / DISC_W as f64 * 60.0 + 40.0) * &keep + &disc * 220.0 + &square * 30.0;
        let g = (&y / DISC_H as f64 * 80.0 + 60.0) * &keep + &disc * 40.0 + &square * 50.0;
        let b = ((&x + &y) / (DISC_W + DISC_H) as f64 * 70.0 + 50.0) * &keep
            + &disc * 30.0
            + &square * 210.0;
        let rgb = Tensor::stack(&[r, g, b], 2).round().to_kind(Kind::Uint8);
        frames.push(Vec::<u8>::try_from(rgb.flatten(0, -1)).unwrap());
        masks.push(Vec::<u8>::try_from(disc.to_kind(Kind::Uint8).flatten(0, -1)).unwrap());
    }
    vca_ml_worker::train::tracker::Clip {
        width: DISC_W as u32,
        height: DISC_H as u32,
        frames,
        masks,
        click: (x0 as f32 + 0.5, 45.5),
    }
}
