"""Helpers shared by the tracker oracles (tracker_sam21.py; torch only, no model package):
random weights that exercise every parameter, the official checkpoint layout plus its
conversion, synthetic frames, and handing frames to an official video predictor."""

import subprocess
import sys
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[2]
CONVERT = ROOT / "python" / "tools" / "convert-tracker-checkpoint"


def randomize(model: torch.nn.Module, seed: int) -> None:
    """Constant-initialised tensors (norms, layer scales, biases, zero-initialised position
    embeddings) get noise, so that swapped or ignored parameters change the outputs."""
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
            elif "pos_embed" in name:
                t.copy_(0.1 * noise)
            else:
                t.copy_(t + 0.05 * noise)


def save_model(model: torch.nn.Module, out: Path) -> None:
    """DIR/model.pt ({"model": state_dict}, the official layout) and DIR/model.safetensors."""
    out.mkdir(parents=True, exist_ok=True)
    torch.save({"model": model.state_dict()}, out / "model.pt")
    subprocess.run([sys.executable, str(CONVERT), str(out / "model.pt"), str(out / "model.safetensors")],
                   check=True)


def synthetic_frames(n: int, size: int, seed: int = 0) -> torch.Tensor:
    """n x size x size x 3 uint8: a textured background with a red disc moving right and a blue
    square moving left."""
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


def patch_loader(module, frames_u8: torch.Tensor) -> None:
    """The official predictors read a JPEG folder; `module.load_video_frames` is replaced by one
    returning our exact frames (already at the model size), normalised as the official loader."""
    mean = torch.tensor([0.485, 0.456, 0.406])[:, None, None]
    std = torch.tensor([0.229, 0.224, 0.225])[:, None, None]

    def load_video_frames(video_path, image_size, *_, **__):
        imgs = frames_u8.permute(0, 3, 1, 2).float() / 255.0
        imgs = (imgs - mean) / std
        return imgs, frames_u8.shape[1], frames_u8.shape[2]

    module.load_video_frames = load_video_frames
