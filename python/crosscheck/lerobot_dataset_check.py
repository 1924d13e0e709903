"""LeRobot 0.4.4's own LeRobotDataset against our LeRobot v3 interchange (recorder/src/lerobot/).

Run with the LeRobot venv's python (python/crosscheck/setup-lerobot-venv), offline:

  check DATASET_ROOT DUMP.json   loads our export with LeRobotDataset(repo_id, root=...) (plain,
                                 then with delta_timestamps for the action chunk) and compares
                                 every frame to what our reader dumped: state, action, the
                                 action chunk t..t+K with its padding flags, episode and frame
                                 indices, the task, and the SHA-256 of every image and mask
                                 (HWC uint8, masks 0/255). Exits non-zero on the first mismatch.
  check-video PNG_ROOT VIDEO_ROOT MIN_PSNR
                                 loads our lossless export (PNG image features) and our export of
                                 the same episodes with video features (mp4) with LeRobotDataset;
                                 every frame's non-camera values equal, every camera frame
                                 decoded from the video within MIN_PSNR dB of the PNG one (also
                                 through a delta_timestamps query of the previous and this
                                 frame), masks equal; info.json's video info equal to what
                                 LeRobot's get_video_info reads from each file; a keyframe
                                 every 2 frames, as LeRobot's encoder writes them (seeks decode
                                 from the nearest one).
  make DATASET_ROOT DUMP.json [VCODEC [STATE_DIM [ACTION_DIM]]]
                                 writes a dataset with LeRobotDataset.create / add_frame /
                                 save_episode / finalize (two cameras, a mask as a grey PIL
                                 image, a 10-value state, 7 actions, two tasks; or STATE_DIM
                                 and ACTION_DIM values, e.g. 6 and 6 as an SO-100 arm's joint
                                 positions) and dumps what it
                                 wrote, for our import to be compared against. With VCODEC
                                 (h264, libsvtav1): the cameras as video features encoded by
                                 LeRobot with that codec, 128x96 frames of a scene a camera could
                                 see (shading, a moving object), their raw RGB bytes in
                                 DUMP.json.frames (frame by frame, head then wrist_left).
  frames DATASET_ROOT OUT        the camera frames as LeRobotDataset decodes them (HWC uint8,
                                 round(255 x)), frame by frame in the order of meta's camera
                                 keys (observation.images.* only), raw bytes to OUT.
  rewrite SRC_ROOT DST_ROOT       writes the frames of a dataset again with LeRobot's own writer
                                 (LeRobotDataset.create with use_videos=True: cameras as video
                                 features, LeRobot's encoder settings; masks stay images), the
                                 same content as LeRobot would store it.
  bench DATASET_ROOT K N SEED    samples/s of LeRobotDataset with delta_timestamps for an action
                                 chunk of K, N random indices (images decoded), printed as
                                 `name value unit`.
"""

import hashlib
import json
import os
import random
import sys
import time

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("HF_DATASETS_OFFLINE", "1")

import numpy as np  # noqa: E402
import torch  # noqa: E402
from lerobot.datasets.lerobot_dataset import LeRobotDataset  # noqa: E402

REPO_ID = "local/vca_interchange"


def chw_to_hwc_u8(t: torch.Tensor) -> np.ndarray:
    """LeRobot's image tensor (C, H, W float in [0, 1], from PIL through ToTensor) to HWC uint8."""
    return (t.permute(1, 2, 0) * 255.0).round().to(torch.uint8).numpy()


def sha(a: np.ndarray) -> str:
    return hashlib.sha256(np.ascontiguousarray(a).tobytes()).hexdigest()


def fail(msg: str) -> None:
    print(f"MISMATCH: {msg}", file=sys.stderr)
    sys.exit(1)


def check(root: str, dump_path: str) -> None:
    dump = json.load(open(dump_path))
    frames = dump["frames"]
    k = dump["chunk"]
    ds = LeRobotDataset(REPO_ID, root=root)
    if ds.fps != dump["fps"]:
        fail(f"fps {ds.fps} != {dump['fps']}")
    if len(ds) != len(frames):
        fail(f"{len(ds)} frames, our reader has {len(frames)}")
    if ds.meta.total_episodes != dump["episodes"]:
        fail(f"{ds.meta.total_episodes} episodes != {dump['episodes']}")
    delta = {"action": [i / ds.fps for i in range(k)]}
    chunked = LeRobotDataset(REPO_ID, root=root, delta_timestamps=delta)
    for i, want in enumerate(frames):
        got = ds[i]
        for key in ("index", "episode_index", "frame_index"):
            if int(got[key]) != want[key]:
                fail(f"frame {i}: {key} {int(got[key])} != {want[key]}")
        if got["task"] != want["task"]:
            fail(f"frame {i}: task {got['task']!r} != {want['task']!r}")
        for key, ours in (("observation.state", want["state"]), ("action", want["action"])):
            theirs = got[key].numpy()
            if theirs.dtype != np.float32 or not np.array_equal(theirs, np.float32(ours)):
                fail(f"frame {i}: {key} {theirs} != {ours}")
        for key, digest in want["images"].items():
            img = chw_to_hwc_u8(got[key])
            if list(img.shape) != want["shapes"][key]:
                fail(f"frame {i}: {key} shape {img.shape} != {want['shapes'][key]}")
            if sha(img) != digest:
                fail(f"frame {i}: {key} pixels differ")
        c = chunked[i]
        theirs = c["action"].numpy()
        ours = np.float32(want["action_chunk"]).reshape(theirs.shape)
        if not np.array_equal(theirs, ours):
            fail(f"frame {i}: action chunk differs:\n{theirs}\n{ours}")
        if c["action_is_pad"].tolist() != want["action_is_pad"]:
            fail(f"frame {i}: action_is_pad {c['action_is_pad'].tolist()} != {want['action_is_pad']}")
    stats = ds.meta.stats
    for key in ("observation.state", "action"):
        vals = np.float64([f["state" if key == "observation.state" else "action"] for f in frames])
        if not np.allclose(stats[key]["mean"], vals.mean(0), rtol=1e-6, atol=1e-9):
            fail(f"stats.json {key} mean {stats[key]['mean']} != {vals.mean(0)}")
        if not np.allclose(stats[key]["std"], vals.std(0), rtol=1e-6, atol=1e-9):
            fail(f"stats.json {key} std {stats[key]['std']} != {vals.std(0)}")
    print(f"lerobot_dataset_check: {len(frames)} frames of {ds.meta.total_episodes} episodes equal")


def psnr(a: torch.Tensor, b: torch.Tensor) -> float:
    """PSNR in dB of two images as LeRobot gives them (float in [0, 1]), on the 8-bit scale."""
    a8 = (a * 255.0).round()
    b8 = (b * 255.0).round()
    mse = float(((a8 - b8) ** 2).mean())
    return float("inf") if mse == 0 else 10.0 * np.log10(255.0**2 / mse)


GOP = 2  # LeRobot's encode_video_frames default `g`: a keyframe every 2 frames


def keyframes(path) -> list[bool]:
    """Whether each frame of the mp4's video stream is a keyframe (a sync sample a decoder can
    seek to), in decoding order."""
    import av

    with av.open(str(path)) as c:
        s = c.streams.video[0]
        return [p.is_keyframe for p in c.demux(s) if p.size]


def check_video(png_root: str, video_root: str, min_psnr: str) -> None:
    from lerobot.datasets.video_utils import get_video_info

    floor = float(min_psnr)
    png = LeRobotDataset(REPO_ID, root=png_root)
    vid = LeRobotDataset(REPO_ID, root=video_root)
    if len(png) != len(vid) or png.fps != vid.fps:
        fail(f"{len(vid)} frames at {vid.fps} fps, the PNG export {len(png)} at {png.fps}")
    cams = list(vid.meta.video_keys)
    png_cams = [k for k in png.meta.camera_keys if k.startswith("observation.images.")]
    if not cams or sorted(cams) != sorted(png_cams):
        fail(f"video keys {cams}, the PNG export's cameras {png_cams}")
    for key in cams:
        want = vid.meta.features[key]["info"]
        for ep in range(vid.meta.total_episodes):
            path = vid.root / vid.meta.get_video_file_path(ep, key)
            got = get_video_info(path)
            for field in ("video.height", "video.width", "video.codec", "video.pix_fmt", "video.fps", "video.channels"):
                if got[field] != want[field]:
                    fail(f"{path}: {field} {got[field]!r}, info.json says {want[field]!r}")
            keys = keyframes(path)
            if keys[::GOP] != [True] * len(keys[::GOP]):
                fail(f"{path}: keyframes {[int(k) for k in keys]}, LeRobot's encoding has one every {GOP} frames")
    delta = {k: [-1 / vid.fps, 0.0] for k in cams}
    delta["action"] = [0.0, 1 / vid.fps]
    chunked = LeRobotDataset(REPO_ID, root=video_root, delta_timestamps=delta)
    worst = float("inf")
    for i in range(len(png)):
        a, b = png[i], vid[i]
        for key in ("index", "episode_index", "frame_index", "task_index"):
            if int(a[key]) != int(b[key]):
                fail(f"frame {i}: {key} {int(b[key])} != {int(a[key])}")
        for key in ("observation.state", "action"):
            if not torch.equal(a[key], b[key]):
                fail(f"frame {i}: {key} differs")
        for key in png.meta.camera_keys:
            if key in cams:
                continue
            if not torch.equal(a[key], b[key]):
                fail(f"frame {i}: {key} (an image feature in both) differs")
        c = chunked[i]
        for key in cams:
            if a[key].shape != b[key].shape:
                fail(f"frame {i}: {key} shape {tuple(b[key].shape)} != {tuple(a[key].shape)}")
            p = psnr(a[key], b[key])
            worst = min(worst, p)
            if p < floor:
                fail(f"frame {i}: {key} PSNR {p:.1f} dB < {floor}")
            if not torch.equal(c[key][1], b[key]):
                fail(f"frame {i}: {key} through delta_timestamps differs from the plain query")
            first = int(a["frame_index"]) == 0
            if bool(c[f"{key}_is_pad"][0]) != first:
                fail(f"frame {i}: {key}_is_pad {c[f'{key}_is_pad'].tolist()}")
            if not first and psnr(png[i - 1][key], c[key][0]) < floor:
                fail(f"frame {i}: {key} at -1/fps through delta_timestamps is not frame {i - 1}")
    print(
        f"lerobot_dataset_check: {len(png)} frames of {vid.meta.total_episodes} episodes, "
        f"{len(cams)} video features, worst PSNR {worst:.1f} dB"
    )


def camera_scene(h: int, w: int, i: int, cam: int) -> np.ndarray:
    """A frame a camera could see: shading and an object with soft edges moving across it."""
    y, x = np.mgrid[0:h, 0:w].astype(np.float64)
    x0 = (2.0 * i + 7.0 * cam) % (w / 2)
    y0 = h / 4 + cam
    ramp = lambda d: np.clip(d / 3.0 + 0.5, 0.0, 1.0)  # noqa: E731
    a = ramp(np.minimum(x - x0, x0 + w / 4 - x)) * ramp(np.minimum(y - y0, y0 + h / 4 - y))
    base = np.stack([30 + x * 160 / w, 50 + y * 150 / h, np.full_like(x, 90.0 + 30 * cam + i)], -1)
    obj = np.array([200.0, 40.0 + 40 * cam, 30.0])
    return np.clip(np.round(base * (1 - a[..., None]) + obj * a[..., None]), 0, 255).astype(np.uint8)


def make(root: str, dump_path: str, vcodec: str = "png", state_dim: str = "10", action_dim: str = "7") -> None:
    """A dataset of 3 episodes by LeRobotDataset.create: cameras as PNG images (vcodec png) or
    videos of that codec, a state of state_dim values (10: VCA's one-arm layout; SO-100's is 6
    joint positions) and actions of action_dim."""
    from PIL import Image

    video = vcodec != "png"
    ns, na = int(state_dim), int(action_dim)
    h, w = (96, 128) if video else (12, 16)
    cam = "video" if video else "image"
    feats = {
        "observation.state": {"dtype": "float32", "shape": (ns,), "names": [f"s{i}" for i in range(ns)]},
        "action": {"dtype": "float32", "shape": (na,), "names": [f"a{i}" for i in range(na)]},
        "observation.images.head": {"dtype": cam, "shape": (h, w, 3), "names": ["height", "width", "channels"]},
        "observation.images.wrist_left": {"dtype": cam, "shape": (h, w, 3), "names": ["height", "width", "channels"]},
        "observation.mask.head": {"dtype": "image", "shape": (h, w, 1), "names": ["height", "width", "channels"]},
    }
    extra = {"vcodec": vcodec} if video else {}
    ds = LeRobotDataset.create(
        REPO_ID, fps=30, root=root, features=feats, use_videos=video, robot_type="so100", **extra
    )
    raw = open(dump_path + ".frames", "wb") if video else None
    rng = np.random.default_rng(7)
    frames = []
    index = 0
    for ep, (task, n) in enumerate([("pick the cube", 9), ("open the drawer", 6), ("pick the cube", 4)]):
        for f in range(n):
            state = rng.random(ns, dtype=np.float32)
            if ns != 10:
                state = (state - 0.5) * 6.0  # joint angles in rad, not grippers in [0, 1]
            action = rng.standard_normal(na).astype(np.float32)
            if video:
                head, wrist = camera_scene(h, w, f + 10 * ep, 0), camera_scene(h, w, f + 10 * ep, 1)
                raw.write(head.tobytes())
                raw.write(wrist.tobytes())
            else:
                head = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
                wrist = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
            mask = np.zeros((h, w), dtype=np.uint8)
            mask[f % 6 : f % 6 + 4, ep * 3 : ep * 3 + 5] = 255
            ds.add_frame({
                "observation.state": state,
                "action": action,
                "observation.images.head": head,
                "observation.images.wrist_left": wrist,
                "observation.mask.head": Image.fromarray(mask, mode="L"),
                "task": task,
            })
            frames.append({
                "index": index, "episode_index": ep, "frame_index": f, "task": task,
                "state": state.tolist(), "action": action.tolist(),
                "images": {"head": sha(head), "wrist_left": sha(wrist)},
                "mask_head": sha((mask != 0).astype(np.uint8)),
            })
            index += 1
        ds.save_episode()
    ds.finalize()
    if raw is not None:
        raw.close()
    json.dump({"fps": 30, "episodes": 3, "frames": frames, "height": h, "width": w}, open(dump_path, "w"))
    print(f"lerobot_dataset_check: wrote {index} frames with LeRobotDataset.create to {root}")


def frames(root: str, out: str) -> None:
    ds = LeRobotDataset(REPO_ID, root=root)
    cams = [k for k in ds.meta.camera_keys if k.startswith("observation.images.")]
    with open(out, "wb") as f:
        for i in range(len(ds)):
            item = ds[i]
            for key in cams:
                f.write(np.ascontiguousarray(chw_to_hwc_u8(item[key])).tobytes())
    print(f"lerobot_dataset_check: {len(ds)} frames of {cams} decoded by LeRobotDataset ({ds.video_backend})")


def rewrite(src_root: str, dst_root: str) -> None:
    src = LeRobotDataset(REPO_ID, root=src_root)
    own = {"timestamp", "frame_index", "episode_index", "index", "task_index"}
    feats = {}
    for key, f in src.meta.features.items():
        if key in own:
            continue
        f = {"dtype": f["dtype"], "shape": tuple(f["shape"]), "names": f["names"]}
        if key.startswith("observation.images."):
            f["dtype"] = "video"
        feats[key] = f
    dst = LeRobotDataset.create(
        REPO_ID, fps=src.fps, root=dst_root, features=feats, use_videos=True, robot_type=src.meta.robot_type
    )
    for i in range(len(src)):
        item = src[i]
        frame = {"task": item["task"]}
        for key, f in feats.items():
            v = item[key]
            if f["dtype"] in ("image", "video"):
                v = (v.permute(1, 2, 0) * 255.0).round().to(torch.uint8).numpy()
                if v.shape[2] == 1:  # a mask: a grey PIL image, as LeRobot's image writer takes one
                    from PIL import Image

                    v = Image.fromarray(v[..., 0], mode="L")
            else:
                v = v.numpy()
            frame[key] = v
        dst.add_frame(frame)
        last = i + 1 == len(src) or int(src[i + 1]["episode_index"]) != int(item["episode_index"])
        if last:
            dst.save_episode()
    dst.finalize()
    print(f"lerobot_dataset_check: rewrote {len(src)} frames with LeRobot's writer to {dst_root}")


def bench(root: str, k: int, n: int, seed: int) -> None:
    torch.set_num_threads(1)
    meta = LeRobotDataset(REPO_ID, root=root)
    delta = {"action": [i / meta.fps for i in range(k)]}
    ds = LeRobotDataset(REPO_ID, root=root, delta_timestamps=delta)
    rng = random.Random(seed)
    idx = [rng.randrange(len(ds)) for _ in range(n)]
    for i in idx[:8]:
        ds[i]  # warm up (memory map, decoders)
    t0 = time.perf_counter()
    for i in idx:
        item = ds[i]
        assert item["action"].shape[0] == k
    dt = time.perf_counter() - t0
    print(f"lerobot_dataset_sample_random {n / dt:.1f} samples/s")
    print(f"lerobot_dataset_sample_random_us {dt / n * 1e6:.0f} us/sample")


if __name__ == "__main__":
    cmd, args = sys.argv[1], sys.argv[2:]
    if cmd == "check":
        check(*args)
    elif cmd == "check-video":
        check_video(*args)
    elif cmd == "make":
        make(*args)
    elif cmd == "frames":
        frames(*args)
    elif cmd == "rewrite":
        rewrite(*args)
    elif cmd == "bench":
        bench(args[0], int(args[1]), int(args[2]), int(args[3]))
    else:
        sys.exit(f"unknown command {cmd}")
