//! Training from recorded episodes: [`EpisodeDataset`] adapts the episode dataset of
//! vca-record (a folder of MCAP files, [`vca_recorder::dataset::Dataset`]) to the trainer's
//! [`Dataset`] of plain [`Sample`]s.
//!
//! The adapter asks the recorder's reader for exactly what the model config describes: the
//! config's cameras in config order, the masks of its masked cameras (0/1 of one selected
//! class), and action chunks of the config's `chunk_size` with their padding flags. It checks
//! the proprio and action dimensions against the config when the folder is opened. Images and
//! masks recorded at another size than the config's camera are resized to it by the functions
//! vca-ml resizes live frames with ([`resize_image`] bilinear, [`resize_mask`] nearest), so a
//! recorded frame is the same network input in training and in serving.
//!
//! Episodes are numbered in file-name order (vca-record names them by start time), so the
//! trainer's split, which holds out the last episodes, validates on the newest recordings.
//! Idle timesteps are all offered; the trainer keeps or removes them (`keep_idle`) through
//! [`Dataset::meta`], which reads no image.
//!
//! Normalisation: the trainer computes its own statistics from the training split (see
//! [`crate::train::Trainer::new`]), not the recorder's `vca_stats.json`: the model also needs
//! per-camera image statistics, which the recorder's file does not hold, and statistics from
//! the training episodes alone (without padded actions) keep the validation episodes unseen.
//! The checkpoint's `stats.json` then normalises inference alike.

use std::path::{Path, PathBuf};

use vca_protocol::DecodeLimits;
use vca_recorder::dataset::index::EpisodeIndex;
use vca_recorder::dataset::{
    Dataset as RecordedEpisodes, DatasetError as RecordError, DatasetOptions, Hwc, episode_files,
};

use super::dataset::{Dataset, DatasetError, Sample, SampleMeta};
use crate::policy::vca::observation::{Image, Mask};
use crate::policy::vca::{CameraConfig, VcaConfig};
use crate::service::frames::{resize_image, resize_mask};

/// How to read the episodes (what the model config does not say).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct EpisodeOptions {
    /// The class whose mask the masked views get (the `class_id` of the recorded `Masks`).
    pub mask_class: u8,
    /// Decompressed MCAP chunks kept in memory (bounds the reader's memory).
    pub cache_chunks: usize,
    /// A timestep whose newest frame of some camera is older than this (ns) is no sample.
    pub max_image_age_ns: u64,
}

impl Default for EpisodeOptions {
    /// Class 0, 8 cached chunks, frames up to 200 ms old (the recorder's defaults).
    fn default() -> Self {
        let d = DatasetOptions::default();
        EpisodeOptions {
            mask_class: d.mask_class,
            cache_chunks: d.cache_chunks,
            max_image_age_ns: d.max_image_age_ns,
        }
    }
}

/// Why a folder of episodes cannot be trained on.
#[derive(Debug, thiserror::Error)]
pub enum EpisodeError {
    /// The folder does not exist or is not a folder.
    #[error("episode folder {0} does not exist or is not a folder")]
    NoFolder(PathBuf),
    /// The folder holds no `*.mcap` file.
    #[error("episode folder {0} holds no *.mcap episode")]
    NoEpisodes(PathBuf),
    /// Every episode was skipped, or none has a usable timestep.
    #[error(
        "no training sample in {dir}: {loaded} episodes loaded, {skipped} skipped{why}{dropped}"
    )]
    NoSamples {
        /// The folder.
        dir: PathBuf,
        /// Episodes that loaded.
        loaded: usize,
        /// Episodes skipped as damaged.
        skipped: usize,
        /// The skip reasons, `; `-separated, with a leading `: ` (empty when none).
        why: String,
        /// Why the loaded episodes' timesteps are no sample, by reason, with a leading `. `
        /// (empty when no episode loaded); see [`vca_recorder::dataset::Dropped`].
        dropped: String,
    },
    /// The recorder's reader failed.
    #[error(transparent)]
    Read(#[from] RecordError),
    /// The recorded proprio or action dimension is not the config's.
    #[error(
        "{dir}: the episodes record {what} of {found} values, config {config} expects {expected}"
    )]
    Dimension {
        /// The folder.
        dir: PathBuf,
        /// `proprio` or `action`.
        what: &'static str,
        /// Recorded dimension.
        found: usize,
        /// Config's dimension.
        expected: i64,
        /// Config name.
        config: String,
    },
}

/// The (proprio, action) dimensions the episodes of `dir` record, from the first episode (in
/// name order) that loads and has a timestep: what a model fitted to the recording takes
/// ([`VcaConfig::fitted`]). [`EpisodeDataset::open`] then checks every episode against them.
pub fn recorded_dims(dir: &Path) -> Result<(usize, usize), EpisodeError> {
    if !dir.is_dir() {
        return Err(EpisodeError::NoFolder(dir.to_owned()));
    }
    let files = episode_files(dir)?;
    if files.is_empty() {
        return Err(EpisodeError::NoEpisodes(dir.to_owned()));
    }
    let mut why = Vec::new();
    for f in &files {
        match EpisodeIndex::build(f, &[], &[], DecodeLimits::DEFAULT) {
            Ok(index) => {
                if let Some(step) = index.steps.first() {
                    return Ok((step.proprio.len(), step.action.len()));
                }
                why.push(format!("{}: no timestep", f.display()));
            }
            Err(e) => why.push(e.to_string()),
        }
    }
    Err(EpisodeError::NoSamples {
        dir: dir.to_owned(),
        loaded: 0,
        skipped: files.len(),
        why: format!(": {}", why.join("; ")),
        dropped: String::new(),
    })
}

/// The recorded episodes of one folder as the trainer's [`Dataset`] for one model config.
#[derive(Debug)]
pub struct EpisodeDataset {
    inner: RecordedEpisodes,
    config: VcaConfig,
    skipped: Vec<String>,
}

impl EpisodeDataset {
    /// Indexes the `*.mcap` episodes of `dir` for `config`. Damaged files are skipped with a
    /// warning naming the file and the byte offset (see [`EpisodeDataset::skipped`]); an error
    /// when the folder is missing or empty, when nothing usable is left, or when the episodes
    /// do not fit the config.
    pub fn open(
        dir: &Path,
        config: &VcaConfig,
        options: &EpisodeOptions,
    ) -> Result<Self, EpisodeError> {
        if !dir.is_dir() {
            return Err(EpisodeError::NoFolder(dir.to_owned()));
        }
        if episode_files(dir)?.is_empty() {
            return Err(EpisodeError::NoEpisodes(dir.to_owned()));
        }
        let dataset_options = DatasetOptions {
            cameras: config.cameras.iter().map(|c| c.name.clone()).collect(),
            masked_views: config.masked_cameras().map(|c| c.name.clone()).collect(),
            mask_class: options.mask_class,
            chunk_len: usize::try_from(config.chunk_size).unwrap_or(0),
            keep_idle: true,
            cache_chunks: options.cache_chunks,
            max_image_age_ns: options.max_image_age_ns,
            ..DatasetOptions::default()
        };
        let inner = RecordedEpisodes::open(dir, dataset_options)?;
        let skipped: Vec<String> = inner.skipped().iter().map(ToString::to_string).collect();
        if inner.is_empty() {
            return Err(EpisodeError::NoSamples {
                dir: dir.to_owned(),
                loaded: inner.episode_files().len(),
                skipped: skipped.len(),
                why: if skipped.is_empty() {
                    String::new()
                } else {
                    format!(": {}", skipped.join("; "))
                },
                dropped: if inner.episode_files().is_empty() {
                    String::new()
                } else {
                    format!(". {}", inner.dropped())
                },
            });
        }
        let (proprio, action) = inner.dims();
        for (what, found, expected) in [
            ("proprio", proprio, config.proprio_dim),
            ("action", action, config.action_dim),
        ] {
            if i64::try_from(found).ok() != Some(expected) {
                return Err(EpisodeError::Dimension {
                    dir: dir.to_owned(),
                    what,
                    found,
                    expected,
                    config: config.name.clone(),
                });
            }
        }
        let data = EpisodeDataset {
            inner,
            config: config.clone(),
            skipped,
        };
        // Said once, from the first sample: training on frames resized from another size is
        // what serving does too, but the user should know it happens.
        let first = data.inner.get(0)?;
        for (img, cam) in first.images.iter().zip(&config.cameras) {
            if (img.height as i64, img.width as i64) != (cam.height, cam.width) {
                tracing::info!(
                    camera = %cam.name,
                    recorded = %format!("{}x{}", img.width, img.height),
                    model = %format!("{}x{}", cam.width, cam.height),
                    "frames resized to the model's size (bilinear; masks nearest), as vca-ml resizes live frames"
                );
            }
        }
        Ok(data)
    }

    /// Why each damaged episode file was skipped (file and byte offset), in name order.
    pub fn skipped(&self) -> &[String] {
        &self.skipped
    }

    /// The episode files trained on; episode `n` of [`Sample::episode`] is the `n`-th.
    pub fn episode_files(&self) -> Vec<&Path> {
        self.inner.episode_files()
    }

    /// The recorder's dataset underneath (for its statistics, cache counts, ...).
    pub fn recorded(&self) -> &RecordedEpisodes {
        &self.inner
    }
}

/// A recorded frame as the network takes it for `cam`: resized to its size when it has another.
fn image_for(h: Hwc, cam: &CameraConfig) -> Image {
    let img = Image {
        height: h.height,
        width: h.width,
        data: h.data,
    };
    let (height, width) = (cam.height as usize, cam.width as usize);
    if (img.height, img.width) == (height, width) {
        img
    } else {
        resize_image(&img, height, width)
    }
}

/// A recorded mask (0/1) as the network takes it for `cam`: resized to its size when it has
/// another.
fn mask_for(h: Hwc, cam: &CameraConfig) -> Mask {
    let mask = Mask {
        height: h.height,
        width: h.width,
        data: h.data,
    };
    let (height, width) = (cam.height as usize, cam.width as usize);
    if (mask.height, mask.width) == (height, width) {
        mask
    } else {
        resize_mask(&mask, height, width)
    }
}

impl Dataset for EpisodeDataset {
    fn len(&self) -> usize {
        self.inner.len()
    }

    fn get(&self, index: usize) -> Result<Sample, DatasetError> {
        let s = self.inner.get(index).map_err(|e| DatasetError::Read {
            index,
            message: e.to_string(),
        })?;
        Ok(Sample {
            images: s
                .images
                .into_iter()
                .zip(&self.config.cameras)
                .map(|(h, cam)| image_for(h, cam))
                .collect(),
            masks: s
                .masks
                .into_iter()
                .zip(self.config.masked_cameras())
                .map(|(h, cam)| mask_for(h, cam))
                .collect(),
            proprio: s.proprio,
            actions: s.actions,
            action_is_pad: s.action_is_pad,
            action_handover: s.action_handover,
            idle: s.idle,
            episode: s.episode as usize,
        })
    }

    fn meta(&self, index: usize) -> Result<SampleMeta, DatasetError> {
        let out_of_range = || DatasetError::Read {
            index,
            message: format!("out of range ({} samples)", self.inner.len()),
        };
        let (episode, _) = self.inner.locate(index).ok_or_else(out_of_range)?;
        let idle = self.inner.is_idle(index).ok_or_else(out_of_range)?;
        Ok(SampleMeta {
            episode: episode as usize,
            idle,
        })
    }
}
