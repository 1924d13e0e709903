//! The tracker's training loss, as SAM 2.1's training configuration sets it
//! (`training.loss_fns.MultiStepMultiMasksAndIous` with `sam2.1_hiera_b+_MOSE_finetune.yaml`'s
//! settings): per frame, the sigmoid focal loss (alpha 0.25, gamma 2) and the dice loss of each
//! candidate mask against the ground truth; only the candidate with the smallest
//! `mask_weight * focal + dice_weight * dice` is back-propagated; the L1 loss of every
//! candidate's predicted IoU against its actual IoU, averaged over the candidates
//! (`supervise_all_iou`); the mask and IoU terms count only where the object is present; and
//! the binary cross-entropy of the object-score logit against "the object is present". Each
//! term is divided by the number of objects in the batch and summed over objects and frames.
//!
//! Checked against the official `MultiStepMultiMasksAndIous` (values and gradients) by
//! `ml-worker/tests/tracker_loss.rs`.

use tch::{Kind, Reduction, Tensor};

/// Focal-loss weighting of positives against negatives (`focal_alpha`).
pub const FOCAL_ALPHA: f64 = 0.25;
/// Focal-loss exponent of the modulating factor (`focal_gamma`).
pub const FOCAL_GAMMA: f64 = 2.0;

/// Weights of the four terms in the total (`weight_dict`).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LossWeights {
    /// Focal loss of the chosen mask (`loss_mask`, 20).
    pub mask: f64,
    /// Dice loss of the chosen mask (`loss_dice`, 1).
    pub dice: f64,
    /// L1 loss of the predicted IoUs (`loss_iou`, 1).
    pub iou: f64,
    /// Object-score cross-entropy (`loss_class`, 1).
    pub class: f64,
}

impl Default for LossWeights {
    fn default() -> Self {
        Self {
            mask: 20.0,
            dice: 1.0,
            iou: 1.0,
            class: 1.0,
        }
    }
}

/// The terms of the loss (scalar tensors, summed over the frames given), and their weighted
/// sum.
#[derive(Debug)]
pub struct LossParts {
    /// Focal loss of the chosen masks.
    pub mask: Tensor,
    /// Dice loss of the chosen masks.
    pub dice: Tensor,
    /// L1 loss of the IoU predictions.
    pub iou: Tensor,
    /// Object-score cross-entropy.
    pub class: Tensor,
    /// `weights . (mask, dice, iou, class)`: what is back-propagated.
    pub total: Tensor,
}

/// What the network predicted on one frame for a batch of `B` objects.
#[derive(Debug)]
pub struct FramePrediction {
    /// Candidate mask logits at the ground truth's size, `B x M x H x W`.
    pub masks: Tensor,
    /// Their predicted IoUs, `B x M`.
    pub ious: Tensor,
    /// Object-score logits, `B x 1` (> 0: present).
    pub object_score: Tensor,
}

/// The loss of `frames` (one prediction per frame) against `targets`, `T x B x H x W` with
/// values 0 or 1 (frame `t` of object `b`); an object without a pixel in a frame is absent
/// there.
///
/// # Panics
/// If the number of frames or any shape disagrees with `targets` (a programming error of the
/// caller, which builds both).
pub fn clip_loss(frames: &[FramePrediction], targets: &Tensor, weights: &LossWeights) -> LossParts {
    let (t, b, _, _) = targets.size4().expect("targets T x B x H x W");
    assert_eq!(frames.len() as i64, t, "one prediction per target frame");
    let num_objects = b.max(1) as f64;
    // Per frame: the four terms, summed over the objects.
    let (mut mask, mut dice, mut iou, mut class) = (vec![], vec![], vec![], vec![]);
    for (i, f) in frames.iter().enumerate() {
        let target = targets.get(i as i64).unsqueeze(1).to_kind(Kind::Float);
        let target = target.expand_as(&f.masks);
        let focal_m = focal_per_mask(&f.masks, &target) / num_objects;
        let dice_m = dice_per_mask(&f.masks, &target) / num_objects;
        let iou_m = iou_l1_per_mask(&f.masks, &target, &f.ious) / num_objects;
        // Present: any ground-truth pixel, B x 1.
        let present = target
            .select(1, 0)
            .flatten(1, -1)
            .gt(0.0)
            .any_dim(-1, true)
            .to_kind(Kind::Float);
        let class_f = f
            .object_score
            .binary_cross_entropy_with_logits::<Tensor>(&present, None, None, Reduction::None)
            .mean_dim(1, false, Kind::Float)
            .sum(Kind::Float)
            / num_objects;
        let (m, d) = if focal_m.size()[1] > 1 {
            let combo = &focal_m * weights.mask + &dice_m * weights.dice;
            let best = combo.argmin(-1, true);
            (
                focal_m.gather(1, &best, false),
                dice_m.gather(1, &best, false),
            )
        } else {
            (focal_m, dice_m)
        };
        let io = iou_m.mean_dim(-1, true, Kind::Float);
        mask.push((m * &present).sum(Kind::Float));
        dice.push((d * &present).sum(Kind::Float));
        iou.push((io * &present).sum(Kind::Float));
        class.push(class_f);
    }
    let over_frames = |terms: Vec<Tensor>| Tensor::stack(&terms, 0).sum(Kind::Float);
    let (mask, dice, iou, class) = (
        over_frames(mask),
        over_frames(dice),
        over_frames(iou),
        over_frames(class),
    );
    let total =
        &mask * weights.mask + &dice * weights.dice + &iou * weights.iou + &class * weights.class;
    LossParts {
        mask,
        dice,
        iou,
        class,
        total,
    }
}

/// Sigmoid focal loss of each candidate, averaged over its pixels: `B x M`.
fn focal_per_mask(logits: &Tensor, target: &Tensor) -> Tensor {
    let prob = logits.sigmoid();
    let ce = logits.binary_cross_entropy_with_logits::<Tensor>(target, None, None, Reduction::None);
    let p_t: Tensor = &prob * target + (1.0 - &prob) * (1.0 - target);
    let alpha_t: Tensor = target * FOCAL_ALPHA + (1.0 - target) * (1.0 - FOCAL_ALPHA);
    let miss: Tensor = 1.0 - p_t;
    (alpha_t * ce * miss.pow_tensor_scalar(FOCAL_GAMMA))
        .flatten(2, -1)
        .mean_dim(-1, false, Kind::Float)
}

/// Dice loss of each candidate (`1 - (2|X.Y| + 1) / (|X| + |Y| + 1)` on probabilities): `B x M`.
fn dice_per_mask(logits: &Tensor, target: &Tensor) -> Tensor {
    let p = logits.sigmoid().flatten(2, -1);
    let t = target.flatten(2, -1);
    let numerator = (&p * &t).sum_dim_intlist(-1, false, Kind::Float) * 2.0;
    let denominator =
        p.sum_dim_intlist(-1, false, Kind::Float) + t.sum_dim_intlist(-1, false, Kind::Float);
    1.0 - (numerator + 1.0) / (denominator + 1.0)
}

/// `|predicted IoU - actual IoU|` of each candidate (the actual IoU of its mask, logits > 0,
/// with the ground truth; no gradient through it): `B x M`.
fn iou_l1_per_mask(logits: &Tensor, target: &Tensor, predicted: &Tensor) -> Tensor {
    let actual = mask_iou(&logits.detach().gt(0.0), &target.gt(0.0));
    (predicted - actual).abs()
}

/// IoU of boolean masks `... x H x W` over their last two dimensions (an empty union counts
/// as 1 pixel, so two empty masks have IoU 0 as in SAM 2's loss).
pub fn mask_iou(a: &Tensor, b: &Tensor) -> Tensor {
    let a = a.flatten(-2, -1);
    let b = b.flatten(-2, -1);
    let inter = a.logical_and(&b).sum_dim_intlist(-1, false, Kind::Float);
    let union = a.logical_or(&b).sum_dim_intlist(-1, false, Kind::Float);
    inter / union.clamp_min(1.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(masks: Tensor) -> FramePrediction {
        let (b, m) = (masks.size()[0], masks.size()[1]);
        FramePrediction {
            masks,
            ious: Tensor::full([b, m], 1.0, (Kind::Float, tch::Device::Cpu)),
            object_score: Tensor::full([b, 1], 10.0, (Kind::Float, tch::Device::Cpu)),
        }
    }

    #[test]
    fn a_perfect_candidate_is_the_one_chosen_and_costs_almost_nothing() {
        let target = Tensor::zeros([1, 1, 8, 8], (Kind::Float, tch::Device::Cpu));
        let _ = target.narrow(2, 2, 4).narrow(3, 2, 4).fill_(1.0);
        // Candidate 1 is the target with confident logits; 0 and 2 are wrong.
        let good = (target.get(0) * 2.0 - 1.0) * 20.0;
        let masks = Tensor::stack(
            &[-&good, good.shallow_clone(), Tensor::zeros_like(&good)],
            1,
        );
        let parts = clip_loss(&[frame(masks)], &target, &LossWeights::default());
        assert!(parts.mask.double_value(&[]) < 1e-6, "{parts:?}");
        assert!(parts.dice.double_value(&[]) < 1e-3, "{parts:?}");
        // The IoU term averages every candidate: 1.0 predicted, actual 0, 1, 0.
        let iou = parts.iou.double_value(&[]);
        assert!((iou - 2.0 / 3.0).abs() < 1e-6, "{iou}");
    }

    #[test]
    fn an_absent_object_costs_only_its_object_score() {
        let target = Tensor::zeros([1, 1, 8, 8], (Kind::Float, tch::Device::Cpu));
        let masks = Tensor::full([1, 3, 8, 8], 5.0, (Kind::Float, tch::Device::Cpu));
        let parts = clip_loss(&[frame(masks)], &target, &LossWeights::default());
        assert_eq!(parts.mask.double_value(&[]), 0.0);
        assert_eq!(parts.dice.double_value(&[]), 0.0);
        assert_eq!(parts.iou.double_value(&[]), 0.0);
        // Score logit 10 against "absent": BCE = 10 + ln(1 + e^-10).
        let class = parts.class.double_value(&[]);
        assert!((class - 10.0000454).abs() < 1e-4, "{class}");
    }

    #[test]
    fn iou_of_masks() {
        let a = Tensor::from_slice(&[1u8, 1, 0, 0]).view([2, 2]).gt(0);
        let b = Tensor::from_slice(&[1u8, 0, 1, 0]).view([2, 2]).gt(0);
        assert!((mask_iou(&a, &b).double_value(&[]) - 1.0 / 3.0).abs() < 1e-6);
        let empty = Tensor::zeros([2, 2], (Kind::Bool, tch::Device::Cpu));
        assert_eq!(mask_iou(&empty, &empty).double_value(&[]), 0.0);
    }
}
