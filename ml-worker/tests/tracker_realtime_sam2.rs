//! Our streaming tracker against the VCA authors' own predictor (robrosinc/REALTIME_SAM2's
//! `EfficientTAMCameraPredictor`, driven as their `notebooks/tam_app.py` drives it), run by
//! python/crosscheck/realtime_sam2_compare.py from a checkout outside this repository.
//!
//! `realtime_sam2_stream` runs only where `VCA_REALTIME_SAM2` names such a checkout (CI cannot
//! reach their code; it prints why it skips otherwise). Both sides load the same seeded random
//! EfficientTAM-Ti 512x512 weights (the harness writes them in the official layout and
//! converts them) and see the same 24 synthetic frames: their app's `load_first_frame` at frame
//! 0 (ours: `track`, nothing prompted), a click on class 0 at frame 1 and on class 1 at frame
//! 12 (their `add_new_prompts_during_track` + `finalize_new_input`, ours `prompt`), a reset of
//! class 0 at frame 18 (their app's label -1 prompt, ours `reset`).
//! `VCA_REALTIME_SAM2_CLASS0_AT=0` clicks class 0 at frame 0 instead (their
//! `add_new_prompts` after `load_first_frame`, which decodes the click with that frame's label
//! -1 mask as a mask prompt: no frame of class 0 is then expected to coincide).
//!
//! Where the semantics coincide (from their code, see [`expectation`]): class 0 on frames
//! 1..=9 and class 1 on frames 12 and 13. Those frames must agree (logits within `1e-4`
//! absolute + `1e-4` relative, IoU of the binarised masks over pixels with |their logit| >
//! 1e-3 above 0.99); every other frame is printed with the documented difference that explains
//! it (docs/tracker.md, "The VCA authors' streaming predictor"), and ours must be absent where
//! our semantics say so.
//!
//! `harness_differences_are_documented_and_tested` (CI, no Python) checks that every difference
//! the harness names has its test in tracker_semantics.rs and its wording in docs/tracker.md.

mod tracker_common;

use std::hash::{DefaultHasher, Hash, Hasher};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use tch::{Device, Kind, Tensor};
use tracker_common::{tracker_python, workspace_root};
use vca_ml_worker::tracker::{EfficientTam, Tracker, TrackerConfig, TrackerPrompt};

const HARNESS: &str = "python/crosscheck/realtime_sam2_compare.py";

/// Whether class `class` on frame `t` is expected to agree (`Ok`) or the key of the
/// difference (the harness's `DIFFERENCES`) that makes it differ. `c`, `m`: the frames of the
/// clicks on classes 0 and 1, `r`: the frame of the reset of class 0; `num_maskmem`: theirs
/// keeps that many non-conditioning outputs (`_manage_memory_obj`), so their frame `t` sees
/// the pointers of frames `t - num_maskmem ..= t - 1` after the conditioning frame `c`, while
/// ours sees up to `max_obj_ptrs - 1` (15): the sets coincide up to frame
/// `k = c + 1 + num_maskmem` (9 for `c` = 1), whose oldest pointer (frame `c + 1`) both keep.
/// A difference is named by its first cause on that frame: after the restart at `m` (or `r`)
/// theirs attends the tracked classes' re-encoded memories of the restart frame, and after
/// the restart at `m` no non-conditioning pointer (the pointer distance window).
fn expectation(
    class: usize,
    t: i64,
    [c, m, r]: [i64; 3],
    num_maskmem: i64,
) -> Result<(), &'static str> {
    let k = c + 1 + num_maskmem;
    assert!(
        k < m && m + 1 < r,
        "the rule below is written for k < m < m + 1 < r"
    );
    match class {
        0 if t >= r => Err("reset"),
        0 if c == 0 || t < c => Err("label -1 at frame 0"),
        0 if t <= k => Ok(()),
        0 if t <= m => Err("pointer window"),
        0 => Err("restart re-encoding"),
        _ if t < m => Err("label -1 at frame 0"),
        _ if t <= m + 1 => Ok(()),
        _ if t <= r => Err("pointer distance window"),
        _ => Err("restart re-encoding"),
    }
}

/// Ours is absent exactly where nothing prompted the class yet or it was reset.
fn ours_absent(class: usize, t: i64, [c, m, r]: [i64; 3]) -> bool {
    if class == 0 { t < c || t >= r } else { t < m }
}

/// Runs the harness once per version of it (and of the checkpoint tools), checkout path and
/// `extra` arguments; returns its output directory.
fn harness_output(repo: &Path, extra: &[String]) -> Option<PathBuf> {
    let python = tracker_python()?;
    let root = workspace_root();
    let mut hasher = DefaultHasher::new();
    for f in [
        HARNESS,
        "python/crosscheck/tracker_util.py",
        "python/tools/convert-tracker-checkpoint",
    ] {
        std::fs::read(root.join(f)).unwrap().hash(&mut hasher);
    }
    repo.hash(&mut hasher);
    extra.hash(&mut hasher);
    python.hash(&mut hasher);
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR"))
        .join(format!("realtime_sam2-{:016x}", hasher.finish()));
    let make = r#"d="$1"; shift; [ -f "$d/done" ] || { rm -rf "$d" && "$@" --out "$d" && touch "$d/done"; }"#;
    let out = Command::new("flock")
        .arg(dir.with_extension("lock"))
        .args(["sh", "-c", make, "sh"])
        .arg(&dir)
        .arg(&python)
        .arg(root.join(HARNESS))
        .arg("--repo")
        .arg(repo)
        .args(extra)
        .output()
        .expect("run flock (util-linux)");
    assert!(
        out.status.success(),
        "{HARNESS} failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    Some(dir)
}

fn npz(path: &Path) -> std::collections::HashMap<String, Tensor> {
    Tensor::read_npz(path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .into_iter()
        .collect()
}

/// IoU of the binarised masks over the pixels where |theirs| > 1e-3, and the number of them.
fn iou(ours: &Tensor, theirs: &Tensor) -> (f64, i64) {
    let sure = theirs.abs().gt(1e-3);
    let a = ours.gt(0.0).logical_and(&sure);
    let b = theirs.gt(0.0).logical_and(&sure);
    let inter = a.logical_and(&b).sum(Kind::Float).double_value(&[]);
    let union = a.logical_or(&b).sum(Kind::Float).double_value(&[]);
    let n = sure.sum(Kind::Int64).int64_value(&[]);
    (if union > 0.0 { inter / union } else { 1.0 }, n)
}

#[test]
fn realtime_sam2_stream() {
    let Some(repo) = std::env::var_os("VCA_REALTIME_SAM2") else {
        eprintln!(
            "VCA_REALTIME_SAM2 is not set: skipping the hand-run comparison with \
             robrosinc/REALTIME_SAM2 (set it to a checkout of that repository to run it)"
        );
        return;
    };
    let extra: Vec<String> = std::env::var("VCA_REALTIME_SAM2_CLASS0_AT")
        .map(|c| vec!["--class0-at".to_string(), c])
        .unwrap_or_default();
    let Some(dir) = harness_output(Path::new(&repo), &extra) else {
        return;
    };
    tch::set_num_threads(1);
    let config = TrackerConfig::efficienttam_ti_512();
    let num_maskmem = config.num_maskmem;
    let (_vs, model) =
        EfficientTam::load(&dir.join("model.safetensors"), config, Device::Cpu).unwrap();
    let io = npz(&dir.join("theirs.npz"));
    let frames = &io["frames"];
    let theirs = &io["logits"];
    let their_seconds = &io["seconds"];
    let schedule: Vec<i64> = Vec::try_from(&io["schedule"]).unwrap();
    let clicks: Vec<f32> = Vec::try_from(io["clicks"].flatten(0, -1)).unwrap();
    let (n, c0, m, r) = (schedule[0], schedule[1], schedule[2], schedule[3]);
    let plan = [c0, m, r];

    let mut tracker = Tracker::new(model, 2);
    let mut ours = Vec::new();
    let mut failures = Vec::new();
    eprintln!(
        "| frame | class | expected | IoU | confident px | max abs diff | max abs diff / max abs ref |"
    );
    eprintln!("|---|---|---|---|---|---|---|");
    let (mut our_total, mut their_total) = (0.0, 0.0);
    for t in 0..n {
        let start = Instant::now();
        let mut out = tracker.track(&frames.get(t)).unwrap();
        if t == c0 {
            let p = TrackerPrompt::Points(vec![(clicks[0], clicks[1], true)]);
            out = tracker.prompt(0, &p).unwrap();
        }
        if t == m {
            let p = TrackerPrompt::Points(vec![(clicks[2], clicks[3], true)]);
            out = tracker.prompt(1, &p).unwrap();
        }
        if t == r {
            out = tracker.reset(0).unwrap();
        }
        let seconds = start.elapsed().as_secs_f64();
        if t > 0 {
            our_total += seconds;
            their_total += their_seconds.double_value(&[t]);
        }
        for c in 0..2usize {
            let o = out.mask_logits.get(c as i64);
            let th = theirs.get(t).get(c as i64);
            let (iou, confident) = iou(&o, &th);
            let max_abs = (&o - &th).abs().max().double_value(&[]);
            let rel = max_abs / th.abs().max().double_value(&[]).max(1e-12);
            let expected = expectation(c, t, plan, num_maskmem);
            let label = match expected {
                Ok(()) => "agree".to_string(),
                Err(why) => format!("differ: {why}"),
            };
            eprintln!(
                "| {t} | {c} | {label} | {iou:.4} | {confident} | {max_abs:.2e} | {rel:.2e} |"
            );
            let tolerance = (&o - &th).abs() - (th.abs() * 1e-4 + 1e-4);
            if expected.is_ok() && (iou <= 0.99 || tolerance.max().double_value(&[]) > 0.0) {
                failures.push(format!(
                    "frame {t} class {c}: IoU {iou}, max |diff| {max_abs:.3e}"
                ));
            }
            let absent = !out.present[c] && o.max().double_value(&[]) == -1024.0;
            if absent != ours_absent(c, t, plan) {
                failures.push(format!("frame {t} class {c}: ours absent {absent}"));
            }
        }
        ours.push(out.mask_logits);
    }
    let frames_timed = (n - 1) as f64;
    eprintln!(
        "per frame (frames 1..{n}, 1 thread, 2 classes): ours {:.3} s, theirs {:.3} s",
        our_total / frames_timed,
        their_total / frames_timed
    );
    Tensor::write_npz(&[("logits", Tensor::stack(&ours, 0))], dir.join("ours.npz")).unwrap();
    eprintln!("theirs and ours in {}", dir.display());
    assert!(failures.is_empty(), "{failures:#?}");
}

/// The quoted strings of the harness's `DIFFERENCES = { ... }` block, in order.
fn harness_differences() -> Vec<(String, String, String)> {
    let text = std::fs::read_to_string(workspace_root().join(HARNESS)).unwrap();
    let start = text
        .find("DIFFERENCES = {")
        .expect("DIFFERENCES in the harness");
    let block = &text[start..start + text[start..].find("\n}\n").expect("end of DIFFERENCES")];
    let strings: Vec<String> = block
        .split('"')
        .skip(1)
        .step_by(2)
        .map(str::to_string)
        .collect();
    assert_eq!(
        strings.len() % 3,
        0,
        "key, test, doc phrase per entry: {strings:?}"
    );
    strings
        .chunks(3)
        .map(|c| (c[0].clone(), c[1].clone(), c[2].clone()))
        .collect()
}

#[test]
fn harness_differences_are_documented_and_tested() {
    let root = workspace_root();
    let semantics =
        std::fs::read_to_string(root.join("ml-worker/tests/tracker_semantics.rs")).unwrap();
    let docs = std::fs::read_to_string(root.join("docs/tracker.md")).unwrap();
    let section = &docs[docs
        .find("## The VCA authors' streaming predictor")
        .expect("docs/tracker.md section")..];
    let section = section.split_whitespace().collect::<Vec<_>>().join(" ");
    let differences = harness_differences();
    assert!(differences.len() >= 5, "{differences:?}");
    for (key, test, phrase) in &differences {
        assert!(
            semantics.contains(&format!("#[test]\nfn {test}()")),
            "{key}: no test `{test}` in tracker_semantics.rs"
        );
        assert!(
            section.contains(&phrase.split_whitespace().collect::<Vec<_>>().join(" ")),
            "{key}: docs/tracker.md's REALTIME_SAM2 section does not say \"{phrase}\""
        );
    }
    // Every reason the stream comparison gives is one of them.
    for class in 0..2 {
        for (t, c) in (0..24).flat_map(|t| [(t, 0), (t, 1)]) {
            if let Err(why) = expectation(class, t, [c, 12, 18], 7) {
                assert!(
                    differences.iter().any(|(k, _, _)| k == why),
                    "frame {t} class {class}: `{why}` is not in the harness's DIFFERENCES"
                );
            }
        }
    }
}
