//! Random-shift augmentation of a training batch (as DrQ does for pixel-based control): each
//! view of each sample is padded by `pad` pixels (edges replicated) and cropped back to its
//! size at a random offset, a masked view's mask at the same offset as its image, so the
//! pair still agrees pixel for pixel. A policy trained on a few nearly identical recordings
//! otherwise keys on exact pixel positions, and a wrist view moved by a fraction of a pixel
//! changes its answer. Training only: inference and the train = eval comparison
//! ([`super::Trainer::inputs`]) see unshifted views.

use rand::Rng;
use tch::Tensor;

use crate::policy::vca::model::ModelInputs;

/// Shifts `inputs` in place. `masked_views[j]` is the view (index into `inputs.images`) whose
/// mask is `inputs.masks[j]`. `pad` <= 0 leaves the inputs alone.
pub fn random_shift(
    inputs: &mut ModelInputs,
    masked_views: &[usize],
    pad: i64,
    rng: &mut impl Rng,
) {
    if pad <= 0 {
        return;
    }
    let Some(first) = inputs.images.first() else {
        return;
    };
    let batch = first.size()[0];
    for (v, image) in inputs.images.iter_mut().enumerate() {
        let offsets: Vec<(i64, i64)> = (0..batch)
            .map(|_| (rng.random_range(0..=2 * pad), rng.random_range(0..=2 * pad)))
            .collect();
        *image = shift(image, pad, &offsets);
        for (j, _) in masked_views.iter().enumerate().filter(|(_, m)| **m == v) {
            if let Some(mask) = inputs.masks.get_mut(j) {
                *mask = shift(mask, pad, &offsets);
            }
        }
    }
}

/// `x` (B, C, H, W), each sample cropped at `(dx, dy)` of its padded copy.
fn shift(x: &Tensor, pad: i64, offsets: &[(i64, i64)]) -> Tensor {
    let size = x.size();
    let (h, w) = (size[2], size[3]);
    let padded = x.replication_pad2d([pad, pad, pad, pad]);
    let crops: Vec<Tensor> = offsets
        .iter()
        .enumerate()
        .map(|(b, &(dx, dy))| padded.get(b as i64).narrow(1, dy, h).narrow(2, dx, w))
        .collect();
    Tensor::stack(&crops, 0)
}

#[cfg(test)]
mod tests {
    use rand::SeedableRng;
    use rand::rngs::StdRng;
    use tch::{Device, Kind};

    use super::*;

    #[test]
    fn images_and_their_masks_move_together_and_keep_their_size() {
        let (b, h, w) = (4, 6, 8);
        // A ramp image whose value says where a pixel came from, and a mask equal to it.
        let ramp = Tensor::arange(h * w, (Kind::Float, Device::Cpu)).view([1, 1, h, w]);
        let images = ramp.repeat([b, 3, 1, 1]);
        let masks = ramp.repeat([b, 1, 1, 1]);
        let other = ramp.repeat([b, 3, 1, 1]) * 2.0;
        let mut inputs = ModelInputs {
            images: vec![other.shallow_clone(), images.shallow_clone()],
            masks: vec![masks],
            proprio: Tensor::zeros([b, 2], (Kind::Float, Device::Cpu)),
        };
        let mut rng = StdRng::seed_from_u64(3);
        random_shift(&mut inputs, &[1], 2, &mut rng);
        assert_eq!(inputs.images[1].size(), vec![b, 3, h, w]);
        assert_eq!(inputs.masks[0].size(), vec![b, 1, h, w]);
        // The mask follows its own view's image, channel 0.
        let diff = (&inputs.images[1].narrow(1, 0, 1) - &inputs.masks[0])
            .abs()
            .max()
            .double_value(&[]);
        assert_eq!(diff, 0.0);
        // Something moved, and only values of the original image (replicated edges) appear.
        assert!(!inputs.images[1].equal(&images));
        let (lo, hi) = (
            inputs.images[1].min().double_value(&[]),
            inputs.images[1].max().double_value(&[]),
        );
        assert!(lo >= 0.0 && hi <= (h * w - 1) as f64);
        // No padding: nothing changes.
        let before = inputs.images[0].shallow_clone().copy();
        random_shift(&mut inputs, &[1], 0, &mut rng);
        assert!(inputs.images[0].equal(&before));
    }
}
