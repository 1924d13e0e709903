//! What the trainer reads: a [`Dataset`] of [`Sample`]s, plain data that any source (the MCAP
//! episodes of vca-record, a LeRobot dataset, the synthetic generator) can produce.

use crate::policy::vca::VcaConfig;
use crate::policy::vca::observation::{Image, Mask};

/// One training sample: the observation at a policy tick and the chunk that followed it.
#[derive(Debug, Clone, PartialEq)]
pub struct Sample {
    /// One HxWx3 image per camera, in config order.
    pub images: Vec<Image>,
    /// One HxW mask (0 background, non-zero object) per masked view, in config order.
    pub masks: Vec<Mask>,
    /// Proprio features.
    pub proprio: Vec<f32>,
    /// The next K actions, K x A row-major (padded rows hold anything finite).
    pub actions: Vec<f32>,
    /// K flags: `true` where the episode had ended and the action is padding.
    pub action_is_pad: Vec<bool>,
    /// K flags: the action belongs to a handover between the arms (the recorded
    /// `Action.handover`); all `false` where a source has no such label.
    pub action_handover: Vec<bool>,
    /// The system waited for a prompt at this tick (no object selected yet).
    pub idle: bool,
    /// The episode the sample comes from (train/validation splits are by episode).
    pub episode: usize,
}

/// The part of a sample the trainer needs to split and filter without decoding images.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SampleMeta {
    /// The episode.
    pub episode: usize,
    /// Whether the tick was idle.
    pub idle: bool,
}

/// A sample that cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    /// The source failed.
    #[error("sample {index}: {message}")]
    Read {
        /// The sample.
        index: usize,
        /// Why.
        message: String,
    },
    /// The sample does not fit the model config.
    #[error("sample {index} does not fit the config: {message}")]
    Shape {
        /// The sample.
        index: usize,
        /// What is wrong.
        message: String,
    },
}

/// Random-access training samples.
pub trait Dataset {
    /// Number of samples.
    fn len(&self) -> usize;

    /// Whether there are none.
    fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Sample `index` (< len).
    fn get(&self, index: usize) -> Result<Sample, DatasetError>;

    /// Episode and idle flag of sample `index`; override when [`Dataset::get`] is expensive.
    fn meta(&self, index: usize) -> Result<SampleMeta, DatasetError> {
        let s = self.get(index)?;
        Ok(SampleMeta {
            episode: s.episode,
            idle: s.idle,
        })
    }
}

/// Samples held in memory.
#[derive(Debug, Clone, Default)]
pub struct VecDataset(pub Vec<Sample>);

impl Dataset for VecDataset {
    fn len(&self) -> usize {
        self.0.len()
    }

    fn get(&self, index: usize) -> Result<Sample, DatasetError> {
        self.0.get(index).cloned().ok_or(DatasetError::Read {
            index,
            message: format!("out of range ({} samples)", self.0.len()),
        })
    }

    fn meta(&self, index: usize) -> Result<SampleMeta, DatasetError> {
        let s = self.0.get(index).ok_or(DatasetError::Read {
            index,
            message: "out of range".into(),
        })?;
        Ok(SampleMeta {
            episode: s.episode,
            idle: s.idle,
        })
    }
}

/// Every `every`-th sample of a dataset (indices 0, `every`, 2 `every`, ...): consecutive
/// policy ticks of an episode are nearly the same sample, so a stride lets the memory of a
/// preload (or the steps of a run) cover more episodes' scenes. Samples keep their episode, so
/// train/validation splits stay by episode.
#[derive(Clone, Copy)]
pub struct Strided<'a> {
    inner: &'a dyn Dataset,
    every: usize,
}

impl<'a> Strided<'a> {
    /// Every `every`-th sample of `inner` (`every` 0 is taken as 1).
    pub fn new(inner: &'a dyn Dataset, every: usize) -> Self {
        Strided {
            inner,
            every: every.max(1),
        }
    }
}

impl std::fmt::Debug for Strided<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Strided")
            .field("len", &self.inner.len())
            .field("every", &self.every)
            .finish()
    }
}

impl Dataset for Strided<'_> {
    fn len(&self) -> usize {
        self.inner.len().div_ceil(self.every)
    }

    fn get(&self, index: usize) -> Result<Sample, DatasetError> {
        self.inner.get(index * self.every)
    }

    fn meta(&self, index: usize) -> Result<SampleMeta, DatasetError> {
        self.inner.meta(index * self.every)
    }
}

impl VecDataset {
    /// Every sample of `data`, read once in index order (sequential reads: a recorded episode's
    /// MCAP chunks are each decompressed once) and then held in memory, so that a trainer's
    /// random batches cost no decoding. `on_sample` is called after each sample (progress).
    pub fn preload(
        data: &dyn Dataset,
        on_sample: &mut dyn FnMut(usize),
    ) -> Result<VecDataset, DatasetError> {
        let mut samples = Vec::with_capacity(data.len());
        for i in 0..data.len() {
            samples.push(data.get(i)?);
            on_sample(i);
        }
        Ok(VecDataset(samples))
    }
}

/// Bytes one sample of `config` takes in memory (images, masks, proprio, actions, flags): a
/// bound for [`VecDataset::preload`]'s memory, `len` x this.
pub fn sample_bytes(config: &VcaConfig) -> u64 {
    let pixels = |c: &crate::policy::vca::CameraConfig| (c.height * c.width) as u64;
    let images: u64 = config.cameras.iter().map(|c| 3 * pixels(c)).sum();
    let masks: u64 = config.masked_cameras().map(pixels).sum();
    let k = config.chunk_size as u64;
    let floats = config.proprio_dim as u64 + k * config.action_dim as u64;
    images + masks + 4 * floats + 2 * k + std::mem::size_of::<Sample>() as u64
}

/// Checks that `s` fits `config` (counts, sizes, buffer lengths, finite values).
pub fn check_sample(config: &VcaConfig, index: usize, s: &Sample) -> Result<(), DatasetError> {
    let bad = |message: String| Err(DatasetError::Shape { index, message });
    if s.images.len() != config.cameras.len() {
        return bad(format!(
            "{} images for {} cameras",
            s.images.len(),
            config.cameras.len()
        ));
    }
    for (img, cam) in s.images.iter().zip(&config.cameras) {
        if (img.height as i64, img.width as i64) != (cam.height, cam.width)
            || img.data.len() != img.height * img.width * 3
        {
            return bad(format!(
                "image of {} is not {}x{}x3",
                cam.name, cam.height, cam.width
            ));
        }
    }
    let masked: Vec<_> = config.masked_cameras().collect();
    if s.masks.len() != masked.len() {
        return bad(format!(
            "{} masks for {} masked views",
            s.masks.len(),
            masked.len()
        ));
    }
    for (m, cam) in s.masks.iter().zip(masked) {
        if (m.height as i64, m.width as i64) != (cam.height, cam.width)
            || m.data.len() != m.height * m.width
        {
            return bad(format!(
                "mask of {} is not {}x{}",
                cam.name, cam.height, cam.width
            ));
        }
    }
    if s.proprio.len() != config.proprio_dim as usize {
        return bad(format!(
            "proprio has {} values, not {}",
            s.proprio.len(),
            config.proprio_dim
        ));
    }
    let (k, a) = (config.chunk_size as usize, config.action_dim as usize);
    if s.actions.len() != k * a || s.action_is_pad.len() != k || s.action_handover.len() != k {
        return bad(format!(
            "actions must be {k}x{a} with {k} padding and {k} handover flags"
        ));
    }
    if !s.proprio.iter().chain(&s.actions).all(|v| v.is_finite()) {
        return bad("non-finite proprio or action".into());
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::train::synthetic::MaskTask;

    /// A source that fails at one index.
    struct FailsAt(VecDataset, usize);

    impl Dataset for FailsAt {
        fn len(&self) -> usize {
            self.0.len()
        }
        fn get(&self, index: usize) -> Result<Sample, DatasetError> {
            if index == self.1 {
                return Err(DatasetError::Read {
                    index,
                    message: "damaged".into(),
                });
            }
            self.0.get(index)
        }
    }

    #[test]
    fn preload_holds_every_sample_in_index_order() {
        let config = VcaConfig::named("vca-small").unwrap();
        let data = MaskTask::for_config(&config).dataset(&config, 3, 3);
        let mut seen = Vec::new();
        let held = VecDataset::preload(&data, &mut |i| seen.push(i)).unwrap();
        assert_eq!(seen, (0..data.len()).collect::<Vec<_>>());
        assert_eq!(held.len(), data.len());
        for i in 0..data.len() {
            assert_eq!(held.get(i).unwrap(), data.get(i).unwrap());
            assert_eq!(held.meta(i).unwrap(), data.meta(i).unwrap());
        }
        // A bound on what it holds: every buffer of a sample is counted.
        let s = held.get(0).unwrap();
        let buffers = s.images.iter().map(|i| i.data.len()).sum::<usize>()
            + s.masks.iter().map(|m| m.data.len()).sum::<usize>()
            + 4 * (s.proprio.len() + s.actions.len())
            + s.action_is_pad.len()
            + s.action_handover.len();
        assert!(sample_bytes(&config) >= buffers as u64);
    }

    #[test]
    fn preload_stops_at_the_first_bad_sample() {
        let config = VcaConfig::named("vca-small").unwrap();
        let data = MaskTask::for_config(&config).dataset(&config, 2, 3);
        assert!(data.len() > 4);
        let err = VecDataset::preload(&FailsAt(data, 4), &mut |_| {}).unwrap_err();
        assert!(err.to_string().contains("sample 4: damaged"), "{err}");
    }

    #[test]
    fn a_stride_keeps_every_nth_sample_and_its_episode() {
        let config = VcaConfig::named("vca-small").unwrap();
        let data = MaskTask::for_config(&config).dataset(&config, 3, 4);
        let n = data.len();
        let strided = Strided::new(&data, 3);
        assert_eq!(strided.len(), n.div_ceil(3));
        for i in 0..strided.len() {
            let (a, b) = (strided.get(i).unwrap(), data.get(3 * i).unwrap());
            assert_eq!(
                (a.episode, &a.proprio, &a.actions),
                (b.episode, &b.proprio, &b.actions)
            );
            assert_eq!(strided.meta(i).unwrap(), data.meta(3 * i).unwrap());
        }
        assert_eq!(Strided::new(&data, 0).len(), n, "0 is taken as 1");
    }
}
