"""Oracle for the SAM 2.1 (Hiera) parity tests: the official sam2 1.1.0 models built by its own
builder from the official hydra configs (configs/sam2.1/sam2.1_hiera_*.yaml), random weights,
seeded inputs.

    tracker_sam21.py parity DIR          Hiera-T at 256x256: weights, image encoder (trunk +
                                         FPN neck), SAM heads with high-resolution features,
                                         memory encoder with no_obj_embed_spatial, pointer
                                         temporal encodings
    tracker_sam21.py parity DIR NAME SIZE   the same for config NAME at SIZE (the slow tier:
                                         Hiera-S/B+/L at 1024, tracker_sam21_full.rs)
    tracker_sam21.py keys DIR            key -> shape of every official model at 1024 (JSON)
    tracker_sam21.py stream DIR N        Hiera-T at 128: a synthetic stream with a click at
                                         frame 0, N frames, the official video predictor
    tracker_sam21.py time DIR CONFIG SIZE CLASSES N   official per-frame latency (benchmark)

Runs in the venv of python/crosscheck/setup-tracker-venv, with sam2 1.1.0 (installed in
$venv/sam2-1.1.0, whose package name `sam2` clashes with efficient-track-anything's) put first
on sys.path here. Weights are written as DIR/<name>/model.pt ({"model": state_dict}, the
official layout) and converted to DIR/<name>/model.safetensors.
"""

import json
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(sys.prefix) / "sam2-1.1.0"))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import torch  # noqa: E402
from safetensors.torch import save_file  # noqa: E402

import sam2  # noqa: E402
import sam2.sam2_video_predictor as svp  # noqa: E402
from sam2.build_sam import build_sam2_video_predictor  # noqa: E402
from tracker_util import patch_loader, randomize, save_model, synthetic_frames  # noqa: E402

assert "sam2-1.1.0" in sam2.__file__, sam2.__file__

CONFIGS = {
    "sam2.1_hiera_t": "configs/sam2.1/sam2.1_hiera_t.yaml",
    "sam2.1_hiera_s": "configs/sam2.1/sam2.1_hiera_s.yaml",
    "sam2.1_hiera_b+": "configs/sam2.1/sam2.1_hiera_b+.yaml",
    "sam2.1_hiera_l": "configs/sam2.1/sam2.1_hiera_l.yaml",
}


def build(name: str, image_size: int = 1024):
    """The official video predictor of config `name` at `image_size`, eval mode, on the CPU.
    build_sam2_video_predictor's post-processing is applied except `fill_hole_area=8` (set to
    0: hole filling needs the CUDA extension, skipped without it anyway, and ours has none)."""
    overrides = [
        f"++model.image_size={image_size}",
        "++model.sam_mask_decoder_extra_args.dynamic_multimask_via_stability=true",
        "++model.sam_mask_decoder_extra_args.dynamic_multimask_stability_delta=0.05",
        "++model.sam_mask_decoder_extra_args.dynamic_multimask_stability_thresh=0.98",
        "++model.binarize_mask_from_pts_for_mem_enc=true",
        "++model.fill_hole_area=0",
    ]
    return build_sam2_video_predictor(CONFIGS[name], ckpt_path=None, device="cpu", mode="eval",
                                      hydra_overrides_extra=overrides, apply_postprocessing=False)


def made(name: str, image_size: int, seed: int, out: Path):
    torch.manual_seed(seed)
    model = build(name, image_size)
    randomize(model, seed + 1)
    save_model(model, out)
    return model


@torch.no_grad()
def components(model, out: Path, seed: int) -> None:
    g = torch.Generator().manual_seed(seed)
    rn = lambda *s: torch.randn(*s, generator=g)
    s = model.image_size
    h = s // 16
    d, m = model.hidden_dim, model.mem_dim
    io = {}
    # Image encoder (trunk + FPN neck, scalp 1) and forward_image's conv_s0 / conv_s1.
    img = rn(1, 3, s, s)
    trunk = model.image_encoder.trunk(img)
    for i, t in enumerate(trunk):
        io[f"trunk.{i}"] = t
    enc = model.image_encoder(img)
    io.update({"img.in": img, "img.features": enc["vision_features"], "img.pos": enc["vision_pos_enc"][-1]})
    for i, (f, p) in enumerate(zip(enc["backbone_fpn"], enc["vision_pos_enc"])):
        io[f"img.fpn.{i}"] = f
        io[f"img.fpn_pos.{i}"] = p
    fi = model.forward_image(img)
    io["img.hr.0"] = fi["backbone_fpn"][0]
    io["img.hr.1"] = fi["backbone_fpn"][1]
    # SAM heads with high-resolution features, with and without points.
    feats3 = rn(3, d, h, h)
    hr = [rn(3, d // 8, 4 * h, 4 * h), rn(3, d // 4, 2 * h, 2 * h)]
    pts = torch.rand(3, 1, 2, generator=g) * s
    lab = torch.ones(3, 1, dtype=torch.int32)
    io.update({"heads.feats": feats3, "heads.hr0": hr[0], "heads.hr1": hr[1], "heads.coords": pts,
               "heads.labels": lab.long()})
    for tag, point_inputs, mm in (("p1", {"point_coords": pts, "point_labels": lab}, True),
                                   ("p0", None, True), ("p0s", None, False)):
        o = model._forward_sam_heads(backbone_features=feats3, point_inputs=point_inputs, mask_inputs=None,
                                     high_res_features=hr, multimask_output=mm)
        names = ["low_res_multimasks", "high_res_multimasks", "ious", "low_res_masks", "high_res_masks",
                 "obj_ptr", "object_score_logits"]
        for n, t in zip(names, o):
            if n != "high_res_multimasks":
                io[f"heads.{tag}.{n}"] = t
    # Memory encoder with no_obj_embed_spatial (one object present, one absent).
    pix = rn(2, d, h, h)
    masks = rn(2, 1, s, s) * 4
    score = torch.tensor([[2.0], [-3.0]])
    io.update({"me.pix": pix, "me.masks": masks, "me.score": score})
    for tag, from_pts in (("pts", True), ("sig", False)):
        f, p = model._encode_new_memory(current_vision_feats=[pix.flatten(2).permute(2, 0, 1)],
                                        feat_sizes=[(h, h)], pred_masks_high_res=masks,
                                        object_score_logits=score, is_mask_from_pts=from_pts)
        io.update({f"me.{tag}.features": f, f"me.{tag}.pos": p[-1]})
    # Pointer temporal encodings as _prepare_memory_conditioned_features makes them (signed
    # distances / (max_obj_ptrs - 1), projected), for the cond frame 40 frames back and 15 recent.
    from sam2.modeling.sam2_utils import get_1d_sine_pe
    rel = torch.tensor([40] + list(range(1, 16)))
    pos = model.obj_ptr_tpos_proj(get_1d_sine_pe(rel / (model.max_obj_ptrs_in_encoder - 1), dim=d))
    io.update({"ptr.rel": rel, "ptr.pos": pos})
    save_file({k: v.clone().contiguous().float() if v.is_floating_point() else v.clone().contiguous()
               for k, v in io.items()}, out / "io.safetensors")


def parity(out: Path, name: str = "sam2.1_hiera_t", size: int = 256) -> None:
    torch.set_num_threads(int(os.environ.get("OMP_NUM_THREADS", "2")))
    model = made(name, size, 0, out / name)
    components(model, out / name, 100)


def keys(out: Path) -> None:
    """Key -> shape of the official models (no forward pass) for the key-matching test."""
    shapes = {}
    for name in CONFIGS:
        model = build(name, 1024)
        shapes[name] = {k: list(v.shape) for k, v in model.state_dict().items()}
        del model
    (out / "keys.json").write_text(json.dumps(shapes))


@torch.inference_mode()
def stream(out: Path, n: int, name: str = "sam2.1_hiera_t", size: int = 128, seed: int = 0) -> None:
    torch.set_num_threads(int(os.environ.get("OMP_NUM_THREADS", "2")))
    model = made(name, size, seed, out / name)
    frames = synthetic_frames(n, size, seed)
    patch_loader(svp, frames)
    state = model.init_state(video_path="<synthetic>")
    click = torch.tensor([[size * 0.3, size * 0.4]])
    _, _, m0 = model.add_new_points_or_box(state, frame_idx=0, obj_id=1, points=click,
                                           labels=torch.tensor([1], dtype=torch.int32))
    logits = {}
    for fi, _, masks in model.propagate_in_video(state):
        logits[fi] = masks[0, 0].float()
    save_file({"frames": frames.contiguous(), "click": click.float(),
               "logits": torch.stack([logits[i] for i in range(n)]).contiguous(),
               "click_logits": m0[0, 0].float().contiguous()}, out / name / "stream.safetensors")


@torch.inference_mode()
def timing(out: Path, name: str, size: int, classes: int, n: int) -> None:
    """Official per-frame propagation latency (ms): `classes` objects clicked at frame 0, n frames
    after 2 warm-up ones; prints `official_ms <median>` and the RSS at the first and last frame."""
    torch.set_num_threads(int(os.environ.get("OMP_NUM_THREADS", str(os.cpu_count()))))
    model = build(name, size)
    weights = out / name / "model.pt"
    if weights.exists():
        model.load_state_dict(torch.load(weights, weights_only=True)["model"])
    else:
        torch.manual_seed(0)
        randomize(model, 1)
        save_model(model, out / name)
    frames = synthetic_frames(n + 3, size)
    patch_loader(svp, frames)
    state = model.init_state(video_path="<synthetic>")
    for c in range(classes):
        model.add_new_points_or_box(state, frame_idx=0, obj_id=c + 1,
                                    points=torch.tensor([[size * (0.2 + 0.15 * c), size * 0.4]]),
                                    labels=torch.tensor([1], dtype=torch.int32))
    times, rss = [], []
    last = time.perf_counter()
    for fi, _, _ in model.propagate_in_video(state):
        now = time.perf_counter()
        if fi >= 3:
            times.append((now - last) * 1000)
        with open("/proc/self/statm") as f:
            rss.append(int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20)
        last = time.perf_counter()
    times.sort()
    print(f"official_ms {times[len(times) // 2]:.3f}")
    print(f"official_rss_mb_first {rss[3]:.1f}")
    print(f"official_rss_mb_last {rss[-1]:.1f}")


def main() -> None:
    cmd, out = sys.argv[1], Path(sys.argv[2])
    out.mkdir(parents=True, exist_ok=True)
    if cmd == "parity":
        parity(out, *(sys.argv[3:4] + [int(a) for a in sys.argv[4:5]]))
    elif cmd == "keys":
        keys(out)
    elif cmd == "stream":
        stream(out, int(sys.argv[3]))
    elif cmd == "time":
        timing(out, sys.argv[3], int(sys.argv[4]), int(sys.argv[5]), int(sys.argv[6]))
    else:
        raise SystemExit(f"unknown command {cmd}")


if __name__ == "__main__":
    main()
