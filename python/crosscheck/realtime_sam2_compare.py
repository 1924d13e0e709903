"""Hand-run harness: the VCA authors' streaming predictor (robrosinc/REALTIME_SAM2,
`efficient_track_anything/efficienttam_camera_predictor.py`, driven as `notebooks/tam_app.py`
drives it) on a synthetic stream, on CPU, with seeded random weights that our Rust tracker loads
too (ml-worker/tests/tracker_realtime_sam2.rs compares the two; docs/tracker.md holds the result).

    realtime_sam2_compare.py --repo /path/to/REALTIME_SAM2 --out DIR [--frames 24]
        [--class0-at 1] [--class1-at 12] [--reset0-at 18] [--seed 0] [--threads 1]

`--repo` defaults to $VCA_REALTIME_SAM2. Their code is imported from that path at run time
(put first on sys.path); none of it is copied into this repository. Runs in the venv of
python/crosscheck/setup-tracker-venv (torch, hydra-core, omegaconf, iopath, tqdm, pillow).

What it does (their app's call sequence, `tam_app.py` `generate_frames`, with 2 classes):
  frame 0:  `load_first_frame(frame, 2)` (every class gets a "not a point" click, label -1);
  frame t:  `track(frame)`;
  frame c:  (`--class0-at`, default 1) after `track`, `add_new_prompts_during_track(0,
            [disc centre], [1], first_hit=True, frame=frame)` then `finalize_new_input()` (the
            app's click path; frame 1 is the first frame the app takes a click on);
            with `--class0-at 0` instead, right after `load_first_frame`,
            `add_new_prompts(frame_idx=0, obj_id=0, points=[disc centre], labels=[1])` (their
            SAM-2-style first-frame call: it replaces class 0's label -1 point, but feeds the
            label -1 decode of that frame to the decoder as a mask prompt, `prev_sam_mask_logits`,
            so that frame cannot coincide with ours);
  frame m:  after `track`, `add_new_prompts_during_track(1, [square centre], [1],
            first_hit=True, frame=frame)` then `finalize_new_input()` (the app's click path);
  frame r:  after `track`, `add_new_prompts(frame_idx=r, obj_id=0, points=[[0, 0]],
            labels=[-1], new_input=True)` then `finalize_new_input()` (the app's reset path).
It writes to DIR:
  model.pt           {"model": state_dict}: their EfficientTAM-Ti 512x512 model
                     (configs/efficienttam/efficienttam_ti_512x512.yaml), default-initialised
                     under `torch.manual_seed(seed)`, then tracker_util.randomize(seed); their
                     predictor is built from this file by their own strict loader;
  model.safetensors  the same, through python/tools/convert-tracker-checkpoint (our loader);
  theirs.npz         frames (N x 512 x 512 x 3 uint8), logits (N x 2 x 512 x 512 float32: each
                     class's mask logits at frame size as their predictor returns them, before
                     the non-overlap constraint, see patch 5), object_scores (N x 2), clicks
                     (2 x 2 float32: class 0 at frame c, class 1 at frame m, frame pixels),
                     schedule (4 int64: N, c, m, r), seconds (N float64: their wall time per
                     frame);
  events.json        per frame: what was called and their bank afterwards (the frame indices in
                     output_dict's cond/non-cond outputs, `num_frames`).

Run-time patches (their predictor refuses to run without CUDA or MPS; nothing else changed):
  1. `_init_state` is wrapped: it runs with `torch.cuda.is_available` answering True (its
     device check raises otherwise), then the state's `device` and `storage_device` are set to
     CPU. Every tensor it makes afterwards follows `condition_state["device"]`.
  2. `torch.cuda.memory_allocated` returns 0 (`track` prints it on every frame);
     `torch.cuda.empty_cache` is left as is (a no-op without CUDA).
  3. `torch.Tensor.cuda` is replaced by `.to("cpu")` (reached in `add_new_prompts` only when a
     class gets a second prompt on the same frame before tracking moves on: with
     `--class0-at 0`, the click after `load_first_frame`'s label -1 prompt).
  4. A stand-in `cv2` module whose `resize` accepts only the identity size: the stream is
     made at the model's 512x512, so their `prepare_data` resize is a copy (the venv has no
     OpenCV; their camera frames would be resized by `cv2.resize`).
  5. After the build: `fill_hole_area = 0` (their build sets 8, which needs their CUDA
     extension `_C`; ours has no hole filling, docs/tracker.md) and `non_overlap_masks = False`
     (an output-only post-processing of their app: at each pixel only the highest class keeps
     its logit, the others are clamped to <= -10; ours returns every class's logits).
  Their app runs under `torch.autocast(bfloat16)` on CUDA and float32 elsewhere: this run is
  float32 (no autocast), as their app on a non-CUDA device.
"""

import argparse
import contextlib
import json
import os
import sys
import time
import types
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
import tracker_util  # noqa: E402

CONFIG = "configs/efficienttam/efficienttam_ti_512x512.yaml"
SIZE = 512
NUM_CLASSES = 2

# The semantic differences between their predictor and ours that this stream exercises (the
# restart of every class's bank at a mid-stream prompt or reset is common to both), each
# with the test of ours that pins our side down (ml-worker/tests/tracker_semantics.rs) and the
# docs/tracker.md wording it is documented under. ml-worker/tests/tracker_realtime_sam2.rs
# (`harness_differences_are_documented_and_tested`, a CI test) checks both references exist.
DIFFERENCES = {
    "label -1 at frame 0": ("class_never_prompted_is_absent_and_costs_nothing",
                            "prompts every class at frame 0"),
    "pointer window": ("window_bounds_the_memory_bank", "at most 7 recent object pointers"),
    "prompt replaces": ("a_prompt_replaces_the_earlier_prompt_of_its_class", "clicks accumulate"),
    "restart re-encoding": ("restart_keeps_tracked_memories_as_encoded",
                            "re-encode every class"),
    "pointer distance window": ("pointers_after_a_restart_are_kept",
                                "never attends a non-conditioning pointer again"),
    "reset": ("reset_removes_a_class_and_it_stays_removed", "their issue #4"),
}


def install_patches() -> None:
    """Patches 1-4 of the module docstring (5 is applied to the built predictor)."""
    cv2 = types.ModuleType("cv2")

    def resize(img, size):
        if tuple(img.shape[1::-1]) != tuple(size):
            raise ValueError(f"stand-in cv2.resize: only the identity size, got {img.shape} -> {size}")
        return img.copy()

    cv2.resize = resize
    sys.modules["cv2"] = cv2
    torch.cuda.memory_allocated = lambda *_, **__: 0
    torch.Tensor.cuda = lambda self, *_, **__: self.to("cpu")

    from efficient_track_anything import efficienttam_camera_predictor as ecp

    original = ecp.EfficientTAMCameraPredictor._init_state

    def init_state_on_cpu(self, *args, **kwargs):
        real = torch.cuda.is_available
        torch.cuda.is_available = lambda: True
        try:
            state = original(self, *args, **kwargs)
        finally:
            torch.cuda.is_available = real
        state["device"] = torch.device("cpu")
        state["storage_device"] = torch.device("cpu")
        return state

    ecp.EfficientTAMCameraPredictor._init_state = init_state_on_cpu


def make_checkpoint(out: Path, seed: int) -> Path:
    """Their model with seeded random weights, saved in the official layout and converted."""
    from efficient_track_anything.build_efficienttam import build_efficienttam_camera_predictor

    torch.manual_seed(seed)
    with contextlib.redirect_stdout(sys.stderr):
        model = build_efficienttam_camera_predictor(CONFIG, None, device="cpu")
    tracker_util.randomize(model, seed)
    tracker_util.save_model(model, out)
    return out / "model.pt"


def bank(p) -> dict:
    s = p.condition_state
    return {
        "cond": sorted(int(k) for k in s["output_dict"]["cond_frame_outputs"]),
        "non_cond": sorted(int(k) for k in s["output_dict"]["non_cond_frame_outputs"]),
        "num_frames": int(s["num_frames"]),
    }


def disc_centre(t: int) -> list:
    """The red disc's centre on frame t (tracker_util.synthetic_frames), frame pixels."""
    return [SIZE * (0.3 + 0.02 * t), SIZE * (0.4 + 0.01 * t)]


def run(repo: Path, out: Path, n: int, c: int, m: int, r: int, seed: int) -> None:
    sys.path.insert(0, str(repo))
    install_patches()
    from efficient_track_anything.build_efficienttam import build_efficienttam_camera_predictor

    ckpt = make_checkpoint(out, seed)
    with contextlib.redirect_stdout(sys.stderr):
        p = build_efficienttam_camera_predictor(CONFIG, str(ckpt), device="cpu")
    p.fill_hole_area = 0
    p.non_overlap_masks = False

    frames = tracker_util.synthetic_frames(n, SIZE, seed)
    np_frames = [f.numpy() for f in frames]
    click0 = disc_centre(c)
    click1 = [SIZE * (0.7 - 0.015 * m), SIZE * 0.65]  # the square's centre at frame m
    no_obj = np.array([[0, 0]], dtype=np.float32)
    minus1 = np.array([-1], dtype=np.int32)
    logits, scores, seconds, events = [], [], [], []
    for t in range(n):
        start = time.perf_counter()
        with contextlib.redirect_stdout(sys.stderr), torch.inference_mode():
            if t == 0:
                masks = p.load_first_frame(np_frames[0], NUM_CLASSES)
                done = ["load_first_frame(2 classes, label -1 each)"]
                if c == 0:
                    _, _, masks = p.add_new_prompts(frame_idx=0, obj_id=0,
                                                    points=np.array([click0], dtype=np.float32),
                                                    labels=np.array([1], dtype=np.int32))
                    done += ["add_new_prompts(0, class 0, click)"]
            else:
                _, masks = p.track(np_frames[t])
                done = ["track"]
                if t == c:
                    p.add_new_prompts_during_track(0, np.array([click0], dtype=np.float32),
                                                   np.array([1], dtype=np.int32),
                                                   first_hit=np.array([True])[0], frame=np_frames[t])
                    _, _, masks = p.finalize_new_input()
                    done += ["add_new_prompts_during_track(class 0, click, first_hit)", "finalize_new_input"]
                if t == m:
                    p.add_new_prompts_during_track(1, np.array([click1], dtype=np.float32),
                                                   np.array([1], dtype=np.int32),
                                                   first_hit=np.array([True])[0], frame=np_frames[t])
                    _, _, masks = p.finalize_new_input()
                    done += ["add_new_prompts_during_track(class 1, click, first_hit)", "finalize_new_input"]
                if t == r:
                    p.add_new_prompts(frame_idx=t, obj_id=0, points=no_obj, labels=minus1, new_input=True)
                    _, _, masks = p.finalize_new_input()
                    done += ["add_new_prompts(class 0, label -1, new_input) [reset]", "finalize_new_input"]
        seconds.append(time.perf_counter() - start)
        logits.append(masks[:, 0].float().cpu().numpy())
        s = p.condition_state
        obj_scores = []
        for c in range(NUM_CLASSES):
            per = s["output_dict_per_obj"][c]
            temp = s["temp_output_dict_per_obj"][c]  # frame 0's outputs until the first track
            o = (per["cond_frame_outputs"].get(t) or per["non_cond_frame_outputs"].get(t)
                 or temp["cond_frame_outputs"].get(t))
            obj_scores.append(float(o["object_score_logits"].reshape(-1)[0]) if o is not None else float("nan"))
        scores.append(obj_scores)
        events.append({"frame": t, "calls": done, "bank": bank(p), "seconds": seconds[-1]})
        print(f"frame {t}: {', '.join(done)}; bank {events[-1]['bank']}; {seconds[-1]:.2f} s", file=sys.stderr)
    np.savez(out / "theirs.npz", frames=frames.numpy(), logits=np.stack(logits).astype(np.float32),
             object_scores=np.array(scores, dtype=np.float32),
             clicks=np.array([click0, click1], dtype=np.float32),
             schedule=np.array([n, c, m, r], dtype=np.int64), seconds=np.array(seconds))
    (out / "events.json").write_text(json.dumps(events, indent=1))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repo", type=Path, default=os.environ.get("VCA_REALTIME_SAM2"),
                    help="checkout of robrosinc/REALTIME_SAM2 (default $VCA_REALTIME_SAM2)")
    ap.add_argument("--out", type=Path, required=True, help="output directory")
    ap.add_argument("--frames", type=int, default=24, help="stream length N")
    ap.add_argument("--class0-at", type=int, default=1, help="frame c of the click on class 0 (0 or 1..m-1)")
    ap.add_argument("--class1-at", type=int, default=12, help="frame m of the click on class 1")
    ap.add_argument("--reset0-at", type=int, default=18, help="frame r of the reset of class 0")
    ap.add_argument("--seed", type=int, default=0, help="weights and frames seed")
    ap.add_argument("--threads", type=int, default=1, help="torch threads")
    a = ap.parse_args()
    if a.repo is None:
        ap.error("--repo or VCA_REALTIME_SAM2 is required")
    if not (a.repo / "efficient_track_anything" / "efficienttam_camera_predictor.py").is_file():
        ap.error(f"{a.repo}: no efficient_track_anything/efficienttam_camera_predictor.py")
    if not 0 <= a.class0_at < a.class1_at < a.reset0_at < a.frames:
        ap.error("need 0 <= --class0-at < --class1-at < --reset0-at < --frames")
    torch.set_num_threads(a.threads)
    a.out.mkdir(parents=True, exist_ok=True)
    run(a.repo.resolve(), a.out, a.frames, a.class0_at, a.class1_at, a.reset0_at, a.seed)


if __name__ == "__main__":
    main()
