"""Oracle for the tracker parity tests: the official EfficientTAM modules
(efficient-track-anything 1.0, whose wheel names its package `sam2`) built with the hyperparameters
of the official hydra configs, random weights, seeded inputs.

    tracker_efficienttam.py parity DIR    weights and per-component inputs/outputs
    tracker_efficienttam.py stream DIR N  a synthetic stream with a click at frame 0, N frames,
                                          propagated by the official video predictor
    tracker_efficienttam.py time DIR CONFIG CLASSES N   official per-frame latency (benchmark)
    tracker_efficienttam.py stream-weights DIR N CONFIG WEIGHTS
                                          the stream of `stream` with weights trained by ours
                                          (WEIGHTS: model.safetensors under the official names,
                                          loaded strictly into the official model)

Runs in the venv of python/crosscheck/setup-tracker-venv. For each model it writes
DIR/<name>/model.pt ({"model": state_dict}, the official layout) and, through
python/tools/convert-tracker-checkpoint, DIR/<name>/model.safetensors; inputs and outputs go to
DIR/<name>/io.safetensors.
"""

import math
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import torch
from safetensors.torch import save_file

from sam2.modeling.backbones.image_encoder import ImageEncoder, ViTDetNeck
from sam2.modeling.backbones.vitdet import ViT
from sam2.modeling.memory_attention import MemoryAttention, MemoryAttentionLayer
from sam2.modeling.memory_encoder import CXBlock, Fuser, MaskDownSampler, MemoryEncoder
from sam2.modeling.position_encoding import PositionEmbeddingSine
from sam2.modeling.sam.transformer import (
    EfficientRoPEAttention1,
    EfficientRoPEAttention2,
    RoPEAttention,
)
import sam2.sam2_video_predictor as svp
from sam2.sam2_video_predictor import SAM2VideoPredictor

ROOT = Path(__file__).resolve().parents[2]
CONVERT = ROOT / "python" / "tools" / "convert-tracker-checkpoint"

# The official configs (configs/efficienttam/*.yaml), and a tiny one for tests.
CONFIGS = {
    "efficienttam_ti_512x512": dict(image_size=512, embed_dim=192, depth=12, num_heads=3, window_size=14,
                                    window_block_indexes=[0, 1, 3, 4, 6, 7, 9, 10], pretrain_img_size=224,
                                    d_model=256, mem_dim=64, mem_layers=4, ffn=2048),
    "efficienttam_s_512x512": dict(image_size=512, embed_dim=384, depth=12, num_heads=6, window_size=14,
                                   window_block_indexes=[0, 1, 3, 4, 6, 7, 9, 10], pretrain_img_size=224,
                                   d_model=256, mem_dim=64, mem_layers=4, ffn=2048),
    # Ours, sized for two CPU cores (TrackerConfig::efficienttam_sim_256): not a released config.
    "efficienttam_sim_256": dict(image_size=256, embed_dim=192, depth=6, num_heads=3, window_size=8,
                                 window_block_indexes=[0, 1, 3, 4], pretrain_img_size=224,
                                 d_model=256, mem_dim=64, mem_layers=2, ffn=1024),
    # The same network at 512x512 input (32x32 tokens; TrackerConfig::efficienttam_sim_512).
    "efficienttam_sim_512": dict(image_size=512, embed_dim=192, depth=6, num_heads=3, window_size=8,
                                 window_block_indexes=[0, 1, 3, 4], pretrain_img_size=224,
                                 d_model=256, mem_dim=64, mem_layers=2, ffn=1024),
    "tiny": dict(image_size=128, embed_dim=48, depth=3, num_heads=2, window_size=4, window_block_indexes=[0, 1],
                 pretrain_img_size=64, d_model=64, mem_dim=32, mem_layers=2, ffn=128),
}
CROSS = {"": RoPEAttention, "_1": EfficientRoPEAttention1, "_2": EfficientRoPEAttention2}


def build(name: str) -> SAM2VideoPredictor:
    """The official video predictor for config `name` (optionally suffixed _1/_2), eval mode."""
    suffix = name[-2:] if name[-2:] in ("_1", "_2") else ""
    c = CONFIGS[name[: len(name) - len(suffix)]]
    s, d, m = c["image_size"], c["d_model"], c["mem_dim"]
    feat = s // 16
    trunk = ViT(patch_size=16, embed_dim=c["embed_dim"], depth=c["depth"], num_heads=c["num_heads"], mlp_ratio=4.0,
                qkv_bias=True, drop_path_rate=0.0, use_rel_pos=False, window_size=c["window_size"],
                window_block_indexes=c["window_block_indexes"], pretrain_img_size=c["pretrain_img_size"])
    neck = ViTDetNeck(position_encoding=PositionEmbeddingSine(num_pos_feats=d, normalize=True, scale=None,
                                                              temperature=10000),
                      d_model=d, backbone_channel_list=[c["embed_dim"]], neck_norm="LN")
    image_encoder = ImageEncoder(trunk=trunk, neck=neck, scalp=0)
    layer = MemoryAttentionLayer(
        activation="relu", dim_feedforward=c["ffn"], dropout=0.1, pos_enc_at_attn=False, d_model=d,
        pos_enc_at_cross_attn_keys=True, pos_enc_at_cross_attn_queries=False,
        self_attention=RoPEAttention(rope_theta=10000.0, feat_sizes=[feat, feat], embedding_dim=d, num_heads=1,
                                     downsample_rate=1, dropout=0.1),
        cross_attention=CROSS[suffix](rope_theta=10000.0, feat_sizes=[feat, feat], rope_k_repeat=True,
                                      embedding_dim=d, num_heads=1, downsample_rate=1, dropout=0.1, kv_in_dim=m),
    )
    memory_attention = MemoryAttention(d_model=d, pos_enc_at_input=True, layer=layer, num_layers=c["mem_layers"])
    memory_encoder = MemoryEncoder(
        out_dim=m,
        position_encoding=PositionEmbeddingSine(num_pos_feats=m, normalize=True, scale=None, temperature=10000),
        mask_downsampler=MaskDownSampler(kernel_size=3, stride=2, padding=1, embed_dim=d),
        fuser=Fuser(layer=CXBlock(dim=d, kernel_size=7, padding=3, layer_scale_init_value=1e-6, use_dwconv=True),
                    num_layers=2),
        in_dim=d,
    )
    model = SAM2VideoPredictor(
        image_encoder=image_encoder, memory_attention=memory_attention, memory_encoder=memory_encoder,
        num_maskmem=7, image_size=s, sigmoid_scale_for_mem_enc=20.0, sigmoid_bias_for_mem_enc=-10.0,
        use_mask_input_as_output_without_sam=True, directly_add_no_mem_embed=True,
        use_high_res_features_in_sam=False, multimask_output_in_sam=True, iou_prediction_use_sigmoid=True,
        use_obj_ptrs_in_encoder=True, add_tpos_enc_to_obj_ptrs=False, only_obj_ptrs_in_the_past_for_eval=True,
        pred_obj_scores=True, pred_obj_scores_mlp=True, fixed_no_obj_ptr=True,
        multimask_output_for_tracking=True, use_multimask_token_for_obj_ptr=True, multimask_min_pt_num=0,
        multimask_max_pt_num=1, use_mlp_for_obj_ptr_proj=True, compile_image_encoder=False,
        # build_efficienttam_video_predictor's post-processing overrides:
        binarize_mask_from_pts_for_mem_enc=True,
        sam_mask_decoder_extra_args=dict(dynamic_multimask_via_stability=True,
                                         dynamic_multimask_stability_delta=0.05,
                                         dynamic_multimask_stability_thresh=0.98),
    )
    return model.eval()


def randomize(model: torch.nn.Module, seed: int) -> None:
    """Random weights that exercise every parameter: constant-initialised tensors (norms, layer
    scales, biases) get noise, so that swapped or ignored parameters change the outputs."""
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for name, t in model.state_dict().items():
            if not t.is_floating_point():
                continue
            noise = torch.randn(t.shape, generator=g)
            if t.numel() > 1 and float(t.std()) > 0:
                continue
            if name.endswith("gamma"):
                t.copy_(0.5 + 0.2 * noise)
            elif "norm" in name and name.endswith("weight"):
                t.copy_(1.0 + 0.2 * noise)
            else:
                t.copy_(t + 0.05 * noise)


def save_model(model, out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    torch.save({"model": model.state_dict()}, out / "model.pt")
    subprocess.run([sys.executable, str(CONVERT), str(out / "model.pt"), str(out / "model.safetensors")],
                   check=True)


def made(name: str, seed: int, out: Path):
    torch.manual_seed(seed)
    model = build(name)
    randomize(model, seed + 1)
    save_model(model, out)
    return model


@torch.no_grad()
def components(model, out: Path, seed: int, with_image_encoder: bool = True) -> None:
    g = torch.Generator().manual_seed(seed)
    rn = lambda *s: torch.randn(*s, generator=g)
    s = model.image_size
    h = s // 16
    d = model.hidden_dim
    m = model.mem_dim
    io = {}
    if with_image_encoder:
        img = rn(1, 3, s, s)
        enc = model.image_encoder(img)
        io.update({"img.in": img, "img.features": enc["vision_features"], "img.pos": enc["vision_pos_enc"][0]})
    # Prompt encoder: points with every label, points with a box, a mask input.
    pe = model.sam_prompt_encoder
    coords = torch.rand(2, 5, 2, generator=g) * s
    labels = torch.tensor([[1, 0, -1, 2, 3], [0, 1, 1, -1, 1]], dtype=torch.int32)
    boxes = torch.tensor([[10.0, 20.0, 60.0, 90.0], [3.0, 5.0, 40.0, 30.0]]) * s / 128
    masks = rn(2, 1, 4 * h, 4 * h)
    sp, de = pe(points=(coords, labels), boxes=None, masks=None)
    io.update({"pe.coords": coords, "pe.labels": labels.long(), "pe.boxes": boxes, "pe.masks": masks,
               "pe.pts.sparse": sp, "pe.pts.dense": de})
    sp, de = pe(points=(coords, labels), boxes=boxes, masks=masks)
    io.update({"pe.all.sparse": sp, "pe.all.dense": de, "pe.dense_pe": pe.get_dense_pe()})
    # Mask decoder on random features with those prompts.
    feats = rn(2, d, h, h)
    for mm in (True, False):
        masks_o, iou, tokens, score = model.sam_mask_decoder(
            image_embeddings=feats, image_pe=pe.get_dense_pe(), sparse_prompt_embeddings=sp,
            dense_prompt_embeddings=de, multimask_output=mm, repeat_image=False)
        k = f"md.{int(mm)}"
        io.update({f"{k}.masks": masks_o, f"{k}.iou": iou, f"{k}.tokens": tokens, f"{k}.score": score})
    io["md.feats"] = feats
    # SAM heads (prompt encoder + decoder + object pointer), with and without points.
    feats3 = rn(3, d, h, h)
    pts = torch.rand(3, 1, 2, generator=g) * s
    lab = torch.ones(3, 1, dtype=torch.int32)
    io.update({"heads.feats": feats3, "heads.coords": pts, "heads.labels": lab.long()})
    for tag, point_inputs, mm in (("p1", {"point_coords": pts, "point_labels": lab}, True),
                                   ("p0", None, True), ("p0s", None, False)):
        o = model._forward_sam_heads(backbone_features=feats3, point_inputs=point_inputs, mask_inputs=None,
                                     high_res_features=None, multimask_output=mm)
        names = ["low_res_multimasks", "high_res_multimasks", "ious", "low_res_masks", "high_res_masks",
                 "obj_ptr", "object_score_logits"]
        for n, t in zip(names, o):
            if n != "high_res_multimasks":
                io[f"heads.{tag}.{n}"] = t
    # Memory encoder (through _encode_new_memory: binarised from points, sigmoid otherwise).
    pix = rn(2, d, h, h)
    hr = rn(2, 1, s, s) * 4
    io.update({"me.pix": pix, "me.masks": hr})
    for tag, from_pts in (("pts", True), ("sig", False)):
        f, p = model._encode_new_memory(current_vision_feats=[pix.flatten(2).permute(2, 0, 1)],
                                        feat_sizes=[(h, h)], pred_masks_high_res=hr, is_mask_from_pts=from_pts)
        io.update({f"me.{tag}.features": f, f"me.{tag}.pos": p[-1]})
    save_file({k: v.clone().contiguous().float() if v.is_floating_point() else v.clone().contiguous()
               for k, v in io.items()},
              out / "io.safetensors")


@torch.no_grad()
def memory_attention_io(model, out: Path, seed: int) -> None:
    """Memory attention alone: 3 spatial memory frames and 4 object pointers (16 tokens)."""
    g = torch.Generator().manual_seed(seed)
    rn = lambda *s: torch.randn(*s, generator=g)
    h = model.image_size // 16
    d, m = model.hidden_dim, model.mem_dim
    b = 2
    n_ptr = 4 * (d // m)
    curr = rn(h * h, b, d)
    curr_pos = rn(h * h, b, d)
    memory = rn(3 * h * h + n_ptr, b, m)
    memory_pos = rn(3 * h * h + n_ptr, b, m)
    y = model.memory_attention(curr=[curr], curr_pos=[curr_pos], memory=memory, memory_pos=memory_pos,
                               num_obj_ptr_tokens=n_ptr)
    # And with no object pointers (the pooled path without pointer tokens).
    memory0 = memory[: 3 * h * h]
    pos0 = memory_pos[: 3 * h * h]
    y0 = model.memory_attention(curr=[curr], curr_pos=[curr_pos], memory=memory0, memory_pos=pos0,
                                num_obj_ptr_tokens=0)
    bf = lambda t: t.transpose(0, 1).contiguous()
    save_file({"ma.curr": bf(curr), "ma.curr_pos": bf(curr_pos), "ma.memory": bf(memory),
               "ma.memory_pos": bf(memory_pos), "ma.out": bf(y), "ma.out0": bf(y0),
               "ma.n_ptr": torch.tensor([n_ptr])}, out / "io_ma.safetensors")


def parity(out: Path) -> None:
    torch.set_num_threads(int(os.environ.get("OMP_NUM_THREADS", "2")))
    for i, name in enumerate(["tiny", "tiny_1", "tiny_2", "efficienttam_ti_512x512",
                              "efficienttam_ti_512x512_1"]):
        model = made(name, 10 * i, out / name)
        if not name.endswith(("_1", "_2")):
            components(model, out / name, 100 + i)
        memory_attention_io(model, out / name, 200 + i)


def synthetic_frames(n: int, size: int, seed: int = 0) -> torch.Tensor:
    """n x size x size x 3 uint8: a textured background with a red disc and a blue square moving."""
    g = torch.Generator().manual_seed(seed)
    yy, xx = torch.meshgrid(torch.arange(size).float(), torch.arange(size).float(), indexing="ij")
    base = torch.rand(3, size // 8, size // 8, generator=g)
    bg = torch.nn.functional.interpolate(base[None], size=(size, size), mode="bilinear", align_corners=False)[0]
    frames = []
    for t in range(n):
        img = bg.clone() * 0.6
        cx, cy, r = size * (0.3 + 0.02 * t), size * (0.4 + 0.01 * t), size * 0.12
        disc = (xx - cx) ** 2 + (yy - cy) ** 2 <= r * r
        img[:, disc] = torch.tensor([0.9, 0.1, 0.1])[:, None]
        sx, sy = size * (0.7 - 0.015 * t), size * 0.65
        sq = ((xx - sx).abs() <= size * 0.09) & ((yy - sy).abs() <= size * 0.09)
        img[:, sq] = torch.tensor([0.1, 0.2, 0.9])[:, None]
        frames.append((img.permute(1, 2, 0) * 255).round().clamp(0, 255).to(torch.uint8))
    return torch.stack(frames)


def _patch_loader(frames_u8: torch.Tensor, image_size: int):
    """The official predictor reads a JPEG folder; hand it our exact frames instead (same
    normalisation as load_video_frames, frames already at the model size)."""
    mean = torch.tensor([0.485, 0.456, 0.406])[:, None, None]
    std = torch.tensor([0.229, 0.224, 0.225])[:, None, None]

    def load_video_frames(video_path, image_size, async_loading_frames=False, device="cpu", **_):
        imgs = frames_u8.permute(0, 3, 1, 2).float() / 255.0
        imgs = (imgs - mean) / std
        return imgs, frames_u8.shape[1], frames_u8.shape[2]

    svp.load_video_frames = load_video_frames


@torch.inference_mode()
def stream(out: Path, n: int, name: str = "tiny", seed: int = 0, weights: Path | None = None) -> None:
    torch.set_num_threads(int(os.environ.get("OMP_NUM_THREADS", "2")))
    if weights is None:
        model = made(name, seed, out / name)
    else:
        from safetensors.torch import load_file

        model = build(name)
        model.load_state_dict(load_file(str(weights)), strict=True)
        (out / name).mkdir(parents=True, exist_ok=True)
    s = model.image_size
    frames = synthetic_frames(n, s, seed)
    _patch_loader(frames, s)
    state = model.init_state(video_path="<synthetic>")
    click = torch.tensor([[s * 0.3, s * 0.4]])
    _, _, m0 = model.add_new_points(state, frame_idx=0, obj_id=1, points=click,
                                    labels=torch.tensor([1], dtype=torch.int32))
    logits = {}
    for fi, _, masks in model.propagate_in_video(state):
        logits[fi] = masks[0, 0].float()
    out_d = {"frames": frames.contiguous(), "click": click.float(),
             "logits": torch.stack([logits[i] for i in range(n)]).contiguous(),
             "click_logits": m0[0, 0].float().contiguous()}
    scores = []
    for i in range(n):
        o = state["output_dict"]["cond_frame_outputs"].get(i) or state["output_dict"]["non_cond_frame_outputs"][i]
        scores.append(float((o["pred_masks"] > 0).float().mean()))
    save_file(out_d, out / name / "stream.safetensors")


@torch.inference_mode()
def timing(out: Path, name: str, classes: int, n: int) -> None:
    """Official per-frame propagation latency (ms): `classes` objects clicked at frame 0, n frames
    after 2 warm-up ones; prints `official_ms <median>` and `official_rss_mb_growth <MB>`."""
    torch.set_num_threads(int(os.environ.get("OMP_NUM_THREADS", str(os.cpu_count()))))
    model = made(name, 0, out / name) if not (out / name / "model.pt").exists() else build(name)
    if (out / name / "model.pt").exists():
        model.load_state_dict(torch.load(out / name / "model.pt", weights_only=True)["model"])
    s = model.image_size
    frames = synthetic_frames(n + 3, s)
    _patch_loader(frames, s)
    state = model.init_state(video_path="<synthetic>")
    for c in range(classes):
        model.add_new_points(state, frame_idx=0, obj_id=c + 1,
                             points=torch.tensor([[s * (0.2 + 0.15 * c), s * 0.4]]),
                             labels=torch.tensor([1], dtype=torch.int32))
    times = []
    rss = []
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
        parity(out)
    elif cmd == "stream":
        stream(out, int(sys.argv[3]))
    elif cmd == "stream-weights":
        stream(out, int(sys.argv[3]), sys.argv[4], weights=Path(sys.argv[5]))
    elif cmd == "time":
        timing(out, sys.argv[3], int(sys.argv[4]), int(sys.argv[5]))
    else:
        raise SystemExit(f"unknown command {cmd}")


if __name__ == "__main__":
    main()
