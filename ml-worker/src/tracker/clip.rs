//! The tracking loop over a short clip with gradients, for training (SAM 2's `SAM2Train` on a
//! clip with one conditioning frame): the first frame is prompted, every later frame is
//! tracked from the memory bank exactly as [`super::Tracker`] tracks a stream after a prompt
//! (the prompt frame's memory first, a window of the `num_maskmem - 1` most recent frames, the
//! object pointers of the `max_obj_ptrs - 1` most recent ones; [`EfficientTam::memory_tokens`]
//! is the one place that assembles them), batched over clips.
//!
//! Where training differs from the stream, it does as the official training does: memory
//! features stay in f32 (the stream stores them in bfloat16, as the official video predictor
//! does), and the prompt frame's mask enters the memory through a sigmoid rather than
//! binarised (`_encode_new_memory` binarises only outside training), so the gradient flows
//! from every frame's loss back through the memories into the frames before it.

use std::collections::VecDeque;

use tch::Tensor;

use super::image_encoder::ImageFeatures;
use super::loss::FramePrediction;
use super::model::EfficientTam;

/// Predictions for each frame of a batch of `B` clips of `T` frames: `frames` `T x B x 3 x S x
/// S` normalised model input ([`EfficientTam::normalize`]), the prompt on frame 0 as points
/// `B x N x 2` in model-input pixels with labels `B x N`
/// ([`super::prompt_encoder::label`]). One click (`N = 1`) asks for three candidate masks, as
/// the stream does; every tracked frame has three. Masks are returned at `S x S`.
///
/// # Panics
/// If `frames` is not `T x B x 3 x S x S` with `T >= 1` (the caller builds it).
pub fn track_clip(
    model: &EfficientTam,
    frames: &Tensor,
    points: &Tensor,
    labels: &Tensor,
) -> Vec<FramePrediction> {
    let size = frames.size();
    assert!(
        size.len() == 5 && size[0] >= 1,
        "frames T x B x 3 x S x S, got {size:?}"
    );
    let (t, b) = (size[0], size[1]);
    let cfg = model.config();
    let s = cfg.image_size;
    let window = (cfg.num_maskmem - 1).max(0) as usize;
    let ptr_window = (cfg.max_obj_ptrs - 1).max(0) as usize;
    // One image-encoder pass over every frame of every clip.
    let all = model.encode_image(&frames.flatten(0, 1));
    let frame = |i: i64| ImageFeatures {
        features: all.features.narrow(0, i * b, b),
        pos: all.pos.narrow(0, i * b, b),
        high_res: all.high_res.iter().map(|h| h.narrow(0, i * b, b)).collect(),
    };
    let single_click = labels.size()[1] == 1;
    let mut out = Vec::with_capacity(t as usize);
    let mut first: Option<(Tensor, Tensor)> = None;
    let mut mem_pos: Option<Tensor> = None;
    let mut recent: VecDeque<(u64, Tensor)> = VecDeque::new();
    let mut ptrs: VecDeque<(u64, Tensor)> = VecDeque::new();
    for i in 0..t {
        let image = frame(i);
        let sam = match (&first, &mem_pos) {
            (Some((features, ptr)), Some(pos)) => {
                let (memory, memory_pos, n_ptr) = model.memory_tokens(
                    i as u64,
                    (0, features, ptr),
                    recent.make_contiguous(),
                    ptrs.make_contiguous(),
                    pos,
                );
                let feats = model.condition_on_memory(&image, Some((&memory, &memory_pos, n_ptr)));
                model.forward_sam_heads_hr(&feats, &image.high_res, None, None, true)
            }
            _ => {
                let feats = model.condition_on_memory(&image, None);
                model.forward_sam_heads_hr(
                    &feats,
                    &image.high_res,
                    Some((points, labels)),
                    None,
                    single_click,
                )
            }
        };
        let mem = model.encode_memory_scored(
            &image.features,
            &sam.high_res_masks,
            false,
            &sam.object_score,
        );
        if first.is_none() {
            mem_pos = Some(mem.pos.narrow(0, 0, 1).flatten(2, -1).permute([0, 2, 1]));
            first = Some((mem.features, sam.obj_ptr.shallow_clone()));
        } else {
            recent.push_back((i as u64, mem.features));
            while recent.len() > window {
                recent.pop_front();
            }
            ptrs.push_back((i as u64, sam.obj_ptr.shallow_clone()));
            while ptrs.len() > ptr_window {
                ptrs.pop_front();
            }
        }
        out.push(FramePrediction {
            masks: sam
                .low_res_multimasks
                .upsample_bilinear2d([s, s], false, None, None),
            ious: sam.ious,
            object_score: sam.object_score,
        });
    }
    out
}
