"""SAM 2's own training loss as the oracle for ml-worker's tracker loss
(ml-worker/tests/tracker_loss.rs): `training.loss_fns.MultiStepMultiMasksAndIous` of sam2
1.1.0 (its source distribution's `training/` package, in $venv/sam2-1.1.0 of
python/crosscheck/setup-tracker-venv) with the settings of
`sam2/configs/sam2.1_training/sam2.1_hiera_b+_MOSE_finetune.yaml`.

    tracker_loss_sam2.py IN OUT

IN (.npz): `targets` (T x B x H x W, 0/1) and per frame t: `masks.<t>` (B x M x H x W mask
logits), `ious.<t>` (B x M), `score.<t>` (B x 1). OUT (.npz): `loss_mask`, `loss_dice`,
`loss_iou`, `loss_class`, `core_loss` and the gradients of `core_loss`: `grad_masks.<t>`,
`grad_ious.<t>`, `grad_score.<t>`.
"""

import sys
import types
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(sys.prefix) / "sam2-1.1.0"))
# loss_fns takes one constant from training.trainer, whose own imports (tensordict, the
# trainer's logging and checkpointing) the loss does not need: provide the constant alone.
trainer = types.ModuleType("training.trainer")
trainer.CORE_LOSS_KEY = "core_loss"
sys.modules["training.trainer"] = trainer

from training.loss_fns import MultiStepMultiMasksAndIous  # noqa: E402


def main() -> None:
    t = {k: torch.from_numpy(v) for k, v in np.load(sys.argv[1]).items()}
    targets = t["targets"].float()
    frames = targets.shape[0]
    inputs = []
    outs = []
    for i in range(frames):
        masks = t[f"masks.{i}"].clone().requires_grad_(True)
        ious = t[f"ious.{i}"].clone().requires_grad_(True)
        score = t[f"score.{i}"].clone().requires_grad_(True)
        inputs.append((masks, ious, score))
        outs.append(
            {
                "multistep_pred_multimasks_high_res": [masks],
                "multistep_pred_ious": [ious],
                "multistep_object_score_logits": [score],
            }
        )
    loss = MultiStepMultiMasksAndIous(
        weight_dict={"loss_mask": 20, "loss_dice": 1, "loss_iou": 1, "loss_class": 1},
        supervise_all_iou=True,
        iou_use_l1_loss=True,
        pred_obj_scores=True,
        focal_gamma_obj_score=0.0,
        focal_alpha_obj_score=-1.0,
    )
    losses = loss(outs, targets)
    losses["core_loss"].backward()
    out = {k: torch.as_tensor(losses[k]).detach().reshape(1) for k in
           ["loss_mask", "loss_dice", "loss_iou", "loss_class", "core_loss"]}
    for i, (masks, ious, score) in enumerate(inputs):
        out[f"grad_masks.{i}"] = masks.grad
        out[f"grad_ious.{i}"] = ious.grad
        out[f"grad_score.{i}"] = score.grad
    np.savez(sys.argv[2], **{k: v.numpy() for k, v in out.items()})


if __name__ == "__main__":
    main()
