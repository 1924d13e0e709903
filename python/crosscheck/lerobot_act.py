"""LeRobot's own ACT as the oracle for ml-worker's ACT (ml-worker/tests/lerobot_parity.rs and
ml-worker/benches/act_latency.rs).

    lerobot_act.py parity OUT_DIR     two small ACTs with random weights and non-trivial normaliser
                                      stats, each saved by LeRobot (save_pretrained of the policy
                                      and of both processors) to OUT_DIR/<name>/policy, reloaded from
                                      disk by LeRobot and run on seeded inputs; inputs and actions
                                      go to OUT_DIR/<name>/io.safetensors. `small`: post-norm, ReLU,
                                      one camera, resnet18, CVAE. `variant`: pre-norm, GELU, two
                                      cameras, resnet34, no CVAE, two decoder layers, min/max state.
    lerobot_act.py train OUT_DIR      one training pass of the `small` and `variant` ACTs (saved
                                      to OUT_DIR/<name>/policy as `parity` saves them) as
                                      LeRobot's training runs it: ACTPolicy.forward in train mode
                                      on a seeded normalised batch with padded actions, the CVAE
                                      noise fixed (torch.randn_like patched to return `noise`),
                                      dropout 0 so that the pass is exact; its loss terms, every
                                      parameter's gradient (`grad/<name>`) and the batch go to
                                      OUT_DIR/<name>/train.safetensors, and the parameter groups
                                      of get_optim_params (names and learning rates) to
                                      OUT_DIR/<name>/groups.json.
    lerobot_act.py robot OUT_DIR      a small ACT with random weights fitted to the simulated robot
                                      (config/sim.toml): cameras head, wrist_left, wrist_right at
                                      3x48x64, state 14 (joint positions and grippers), action 14,
                                      chunk 10, saved by LeRobot to OUT_DIR/policy; one observation
                                      whose images are 8-bit values / 255 (as a camera gives them)
                                      and LeRobot's actions for it go to OUT_DIR/io.safetensors
                                      (ml-worker/tests/lerobot_serving.rs: vca-ml serving it).
    lerobot_act.py bench OUT_DIR N T  LeRobot's default ACT (one camera 3x480x640, state 14,
                                      action 14, chunk 100) saved to OUT_DIR/policy; prints the
                                      median of N timed predict_action_chunk calls on T threads as
                                      `lerobot_ms <value>`; inputs go to OUT_DIR/io.safetensors.

    lerobot_act.py time OUT_DIR N T   times OUT_DIR/policy again as `bench` does (for interleaved
                                      rounds), printing `lerobot_ms <median>`.
    lerobot_act.py run POLICY_DIR IO_IN IO_OUT
                                      LeRobot loads POLICY_DIR (e.g. one ml-worker saved), runs the
                                      observation `obs/<key>` of IO_IN and writes `actions` to IO_OUT.

Runs in the oracle venv of python/crosscheck/setup-lerobot-venv (lerobot 0.4.4 beside torch 2.13).
"""

import statistics
import sys
import time
from pathlib import Path

import torch
from safetensors.torch import save_file

from lerobot.configs.types import FeatureType, NormalizationMode, PolicyFeature
from lerobot.policies.act.configuration_act import ACTConfig
from lerobot.policies.act.modeling_act import ACTPolicy
from lerobot.policies.act.processor_act import make_act_pre_post_processors
from lerobot.processor import PolicyProcessorPipeline
from lerobot.processor.converters import policy_action_to_transition, transition_to_policy_action

STATE, ACTION, CAM = "observation.state", "action", "observation.images.top"
WRIST = "observation.images.wrist"


ROBOT_CAMERAS = ["observation.images.head", "observation.images.wrist_left", "observation.images.wrist_right"]


def make_config(kind: str) -> ACTConfig:
    """`default` (LeRobot's defaults), `small`, `variant` or `robot` (see the module doc)."""
    image_shape = {"default": (3, 480, 640), "small": (3, 64, 96), "variant": (3, 64, 64), "robot": (3, 48, 64)}[kind]
    cameras = {"variant": [CAM, WRIST], "robot": ROBOT_CAMERAS}.get(kind, [CAM])
    features = dict(
        input_features={
            STATE: PolicyFeature(type=FeatureType.STATE, shape=(14,)),
            **{c: PolicyFeature(type=FeatureType.VISUAL, shape=image_shape) for c in cameras},
        },
        output_features={ACTION: PolicyFeature(type=FeatureType.ACTION, shape=(14,))},
        device="cpu",
        pretrained_backbone_weights=None,
    )
    if kind == "default":
        return ACTConfig(**features)
    small = dict(chunk_size=10, n_action_steps=10, dim_model=64, n_heads=4, dim_feedforward=128)
    if kind in ("small", "robot"):
        return ACTConfig(
            **features,
            **small,
            n_encoder_layers=2,
            n_decoder_layers=1,
            n_vae_encoder_layers=1,
            latent_dim=16,
            vision_backbone="resnet18",
        )
    config = ACTConfig(
        **features,
        **small,
        n_encoder_layers=1,
        n_decoder_layers=2,
        use_vae=False,
        pre_norm=True,
        feedforward_activation="gelu",
        vision_backbone="resnet34",
    )
    config.normalization_mapping = {**config.normalization_mapping, "STATE": NormalizationMode.MIN_MAX}
    return config


def randomise_frozen_batch_norms(policy: ACTPolicy, gen: torch.Generator) -> None:
    """FrozenBatchNorm2d starts as the identity; give it stats so the test sees it."""
    for name, buf in policy.model.backbone.named_buffers():
        if name.endswith("running_var"):
            buf.copy_(0.5 + torch.rand(buf.shape, generator=gen))
        elif name.endswith("running_mean") or name.endswith("bias"):
            buf.copy_(0.1 * torch.randn(buf.shape, generator=gen))
        elif name.endswith("weight"):
            buf.copy_(0.8 + 0.4 * torch.rand(buf.shape, generator=gen))


def make_stats(config: ACTConfig, gen: torch.Generator) -> dict:
    low = torch.randn(14, generator=gen)
    stats = {
        STATE: {
            "mean": torch.randn(14, generator=gen),
            "std": 0.5 + torch.rand(14, generator=gen),
            "min": low,
            "max": low + 1.0 + torch.rand(14, generator=gen),
        },
        ACTION: {"mean": torch.randn(14, generator=gen), "std": 0.5 + torch.rand(14, generator=gen)},
    }
    for cam, feature in config.image_features.items():
        c = feature.shape[0]
        stats[cam] = {
            "mean": 0.4 + 0.2 * torch.rand(c, 1, 1, generator=gen),
            "std": 0.2 + 0.1 * torch.rand(c, 1, 1, generator=gen),
        }
    return stats


def save(config: ACTConfig, out: Path, seed: int) -> Path:
    torch.manual_seed(seed)
    gen = torch.Generator().manual_seed(seed)
    policy = ACTPolicy(config)
    with torch.no_grad():
        randomise_frozen_batch_norms(policy, gen)
    pre, post = make_act_pre_post_processors(config, dataset_stats=make_stats(config, gen))
    path = out / "policy"
    policy.save_pretrained(path)
    pre.save_pretrained(path)
    post.save_pretrained(path)
    return path


def load(path: Path):
    policy = ACTPolicy.from_pretrained(path)
    policy.eval()
    pre = PolicyProcessorPipeline.from_pretrained(path, config_filename="policy_preprocessor.json")
    post = PolicyProcessorPipeline.from_pretrained(
        path,
        config_filename="policy_postprocessor.json",
        to_transition=policy_action_to_transition,
        to_output=transition_to_policy_action,
    )
    return policy, pre, post


def inputs(config: ACTConfig, batch: int, seed: int) -> dict:
    gen = torch.Generator().manual_seed(seed + 1)
    obs = {STATE: torch.randn(batch, 14, generator=gen)}
    for cam, feature in config.image_features.items():
        obs[cam] = torch.rand(batch, *feature.shape, generator=gen)
    return obs


@torch.no_grad()
def run(policy, pre, post, obs: dict) -> tuple[torch.Tensor, torch.Tensor]:
    normalised = policy.predict_action_chunk(pre(dict(obs)))
    return normalised, post(normalised)


def parity(out: Path) -> None:
    for seed, kind in enumerate(["small", "variant"], start=7):
        config = make_config(kind)
        path = save(config, out / kind, seed=seed)
        policy, pre, post = load(path)
        obs = inputs(config, batch=2, seed=seed)
        normalised, actions = run(policy, pre, post, obs)
        tensors = {
            "actions_normalised": normalised.contiguous(),
            "actions": actions.contiguous(),
            **{f"obs/{k}": v.contiguous() for k, v in obs.items()},
        }
        save_file(tensors, str(out / kind / "io.safetensors"))
        print(f"parity {kind}: actions", tuple(actions.shape), "mean |a|", actions.abs().mean().item())


def train(out: Path) -> None:
    import json

    for seed, kind in enumerate(["small", "variant"], start=7):
        config = make_config(kind)
        path = save(config, out / kind, seed=seed)
        policy = ACTPolicy.from_pretrained(path)
        for m in policy.modules():
            if isinstance(m, torch.nn.Dropout):
                m.p = 0.0
            elif isinstance(m, torch.nn.MultiheadAttention):
                m.dropout = 0.0
        policy.train()
        gen = torch.Generator().manual_seed(seed + 100)
        b, k = 3, config.chunk_size
        batch = {STATE: torch.randn(b, 14, generator=gen)}
        for cam, feature in config.image_features.items():
            batch[cam] = torch.randn(b, *feature.shape, generator=gen)
        batch[ACTION] = torch.randn(b, k, 14, generator=gen)
        pad = torch.zeros(b, k, dtype=torch.bool)
        pad[1, k - 3 :] = True
        pad[2, k - 7 :] = True
        batch["action_is_pad"] = pad
        noise = torch.randn(b, config.latent_dim, generator=gen)
        real_randn_like = torch.randn_like
        torch.randn_like = lambda t, **kw: noise.clone()
        try:
            loss, terms = policy.forward(dict(batch))
        finally:
            torch.randn_like = real_randn_like
        loss.backward()
        tensors = {f"batch/{key}": v.contiguous() for key, v in batch.items()}
        tensors["batch/action_is_pad"] = pad.to(torch.uint8)
        tensors["noise"] = noise
        tensors["loss"] = loss.detach().reshape(1)
        tensors["l1_loss"] = torch.tensor([terms["l1_loss"]])
        tensors["kld_loss"] = torch.tensor([terms.get("kld_loss", 0.0)])
        for name, param in policy.named_parameters():
            if param.grad is not None:
                tensors[f"grad/{name}"] = param.grad.contiguous()
        save_file(tensors, str(out / kind / "train.safetensors"))
        names = {id(p): n for n, p in policy.named_parameters()}
        groups = [
            {"names": sorted(names[id(p)] for p in g["params"]), "lr": g.get("lr", config.optimizer_lr)}
            for g in policy.get_optim_params()
        ]
        json.dump(
            {"groups": groups, "weight_decay": config.optimizer_weight_decay, "kl_weight": config.kl_weight},
            open(out / kind / "groups.json", "w"),
        )
        print(f"train {kind}: loss {loss.item():.6f}", terms)


def robot(out: Path) -> None:
    config = make_config("robot")
    path = save(config, out, seed=11)
    policy, pre, post = load(path)
    obs = inputs(config, batch=1, seed=11)
    gen = torch.Generator().manual_seed(12)
    for cam in ROBOT_CAMERAS:
        obs[cam] = torch.randint(0, 256, obs[cam].shape, generator=gen).float() / 255.0
    _, actions = run(policy, pre, post, obs)
    tensors = {"actions": actions.contiguous(), **{f"obs/{k}": v.contiguous() for k, v in obs.items()}}
    save_file(tensors, str(out / "io.safetensors"))
    print("robot: actions", tuple(actions.shape), "mean |a|", actions.abs().mean().item())


def time_chunks(policy, pre, obs: dict, n: int) -> list[float]:
    """Milliseconds of n predict_action_chunk calls (after one warm-up), preprocessing excluded."""
    batch = pre(dict(obs))
    with torch.inference_mode():
        policy.predict_action_chunk(batch)
        times = []
        for _ in range(n):
            t0 = time.perf_counter()
            policy.predict_action_chunk(batch)
            times.append((time.perf_counter() - t0) * 1e3)
    return times


def bench(out: Path, n: int, threads: int) -> None:
    torch.set_num_threads(threads)
    config = make_config("default")
    path = save(config, out, seed=3)
    policy, pre, post = load(path)
    obs = inputs(config, batch=1, seed=3)
    _, actions = run(policy, pre, post, obs)
    save_file(
        {"actions": actions.contiguous(), **{f"obs/{k}": v.contiguous() for k, v in obs.items()}},
        str(out / "io.safetensors"),
    )
    times = time_chunks(policy, pre, obs, n)
    print(f"lerobot_ms {statistics.median(times):.3f}")
    print(f"lerobot_threads {torch.get_num_threads()}")


def time_saved(out: Path, n: int, threads: int) -> None:
    from safetensors.torch import load_file

    torch.set_num_threads(threads)
    policy, pre, _ = load(out / "policy")
    obs = {k[4:]: v for k, v in load_file(str(out / "io.safetensors")).items() if k.startswith("obs/")}
    times = time_chunks(policy, pre, obs, n)
    print(f"lerobot_ms {statistics.median(times):.3f}")


if __name__ == "__main__":
    mode, out = sys.argv[1], Path(sys.argv[2])
    if mode != "run":
        out.mkdir(parents=True, exist_ok=True)
    if mode == "parity":
        parity(out)
    elif mode == "train":
        train(out)
    elif mode == "robot":
        robot(out)
    elif mode == "run":
        from safetensors.torch import load_file

        policy, pre, post = load(out)
        obs = {k[4:]: v for k, v in load_file(sys.argv[3]).items() if k.startswith("obs/")}
        _, actions = run(policy, pre, post, obs)
        save_file({"actions": actions.contiguous()}, sys.argv[4])
    elif mode == "bench":
        bench(out, int(sys.argv[3]), int(sys.argv[4]))
    elif mode == "time":
        time_saved(out, int(sys.argv[3]), int(sys.argv[4]))
    else:
        sys.exit(f"unknown mode {mode!r} (parity | robot | run | bench | time)")
