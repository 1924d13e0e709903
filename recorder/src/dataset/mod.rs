//! # The training dataset: a folder of recorded episodes, sampled on demand
//!
//! [`Dataset::open`] indexes every finished episode (`*.mcap`) of a folder
//! ([`index::EpisodeIndex`]: proprio and actions in memory, images and masks as positions in
//! the file), skipping — and reporting in [`Dataset::skipped`] — files that are truncated or
//! corrupt, each error naming the file and the byte offset. [`Dataset::get`] builds one
//! [`Sample`]: the images of every configured camera (the newest frame at or before the
//! timestep, decoded from rgb8 or JPEG), the masks of the masked views (0/1, the selected
//! class), the proprio state, and the action chunk `t..t+K` with padding flags past the end of
//! the episode. Chunks are read and decompressed when a sample needs them and kept in a small
//! LRU cache ([`cache::ChunkCache`]), so memory stays bounded by the index plus a few chunks,
//! whatever the dataset's size.
//!
//! Also: normalisation statistics ([`Dataset::compute_stats`], stored as JSON beside the data,
//! [`stats::STATS_FILE`]), idle timesteps kept or left out ([`DatasetOptions::keep_idle`]), and
//! a train/validation split by episode ([`Dataset::split`]).

pub mod cache;
pub mod dropped;
pub mod error;
pub mod file;
pub mod index;
pub mod stats;

use std::path::{Path, PathBuf};
use std::sync::Mutex;

use vca_protocol::msg::{CompressedImage, Image, Masks};
use vca_protocol::{DecodeLimits, rle};

pub use dropped::Dropped;
pub use error::DatasetError;
pub use stats::{FieldStats, NormStats, STATS_FILE};

use cache::ChunkCache;
use index::{EpisodeIndex, MessageRef};

/// The episode files (`*.mcap`) of `dir`, in name order (vca-record names them by start time).
pub fn episode_files(dir: &Path) -> Result<Vec<PathBuf>, DatasetError> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(|source| DatasetError::Io {
            file: dir.to_owned(),
            source,
        })?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "mcap"))
        .collect();
    files.sort();
    Ok(files)
}

/// What to sample.
#[derive(Debug, Clone, PartialEq)]
pub struct DatasetOptions {
    /// Camera names, in the order of [`Sample::images`] (the robot config's order).
    pub cameras: Vec<String>,
    /// Cameras whose masks are sampled, in the order of [`Sample::masks`].
    pub masked_views: Vec<String>,
    /// The class whose mask is sampled.
    pub mask_class: u8,
    /// Action chunk length `K`.
    pub chunk_len: usize,
    /// Keep idle timesteps (before the first prompt) as samples: VCA keeps them, vanilla ACT
    /// leaves them out (the policy issue). They are action targets either way.
    pub keep_idle: bool,
    /// Decompressed chunks kept in memory.
    pub cache_chunks: usize,
    /// A timestep whose newest frame of some camera is older than this (ns) is no sample.
    pub max_image_age_ns: u64,
    /// Decoding limits for the recorded messages.
    pub limits: DecodeLimits,
}

impl Default for DatasetOptions {
    /// Cameras `head`, `wrist_left`, `wrist_right`; masks of `head`, class 0; K = 100 (ACT's
    /// default); idle timesteps kept; 8 cached chunks; frames up to 200 ms old.
    fn default() -> Self {
        DatasetOptions {
            cameras: vec!["head".into(), "wrist_left".into(), "wrist_right".into()],
            masked_views: vec!["head".into()],
            mask_class: 0,
            chunk_len: 100,
            keep_idle: true,
            cache_chunks: 8,
            max_image_age_ns: 200_000_000,
            limits: DecodeLimits::DEFAULT,
        }
    }
}

/// A `height x width x channels` u8 array, row-major, channels last.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Hwc {
    /// Rows.
    pub height: usize,
    /// Columns.
    pub width: usize,
    /// 3 for images (RGB), 1 for masks.
    pub channels: usize,
    /// `height * width * channels` bytes.
    pub data: Vec<u8>,
}

/// One training sample (the layout the policy trainer reads).
#[derive(Debug, Clone, PartialEq)]
pub struct Sample {
    /// Per camera of [`DatasetOptions::cameras`]: H x W x 3 RGB.
    pub images: Vec<Hwc>,
    /// Per view of [`DatasetOptions::masked_views`]: H x W x 1, values 0 or 1 (all 0 when the
    /// class is absent or no masks were recorded for the view yet).
    pub masks: Vec<Hwc>,
    /// Proprio state at `t`.
    pub proprio: Vec<f32>,
    /// Actions `t..t+K`, K x A row-major; past the episode's end, copies of its last action.
    pub actions: Vec<f32>,
    /// K flags: true where the action is padding.
    pub action_is_pad: Vec<bool>,
    /// K flags: the recorded `Action.handover` of each action (rt-core ran the arm-distance
    /// check with the handover minimum); past the episode's end, the last one's.
    pub action_handover: Vec<bool>,
    /// Whether `t` is an idle timestep.
    pub idle: bool,
    /// Episode number (index into [`Dataset::episode_files`]).
    pub episode: u32,
    /// The proprio stamp of `t`, ns since the epoch.
    pub t_obs_ns: u64,
}

/// An indexed folder of episodes (see the module documentation).
#[derive(Debug)]
pub struct Dataset {
    dir: PathBuf,
    options: DatasetOptions,
    episodes: Vec<EpisodeIndex>,
    /// (episode, step) of every sample.
    samples: Vec<(u32, u32)>,
    cache: Mutex<ChunkCache>,
    skipped: Vec<DatasetError>,
    dropped: Dropped,
    proprio_dim: usize,
    action_dim: usize,
}

impl Dataset {
    /// Indexes every `*.mcap` file of `dir` (in name order). Files that fail are skipped and
    /// listed in [`Dataset::skipped`]; an error only when the folder cannot be read or the
    /// episodes disagree on dimensions.
    pub fn open(dir: &Path, options: DatasetOptions) -> Result<Dataset, DatasetError> {
        if options.chunk_len == 0 || options.cameras.is_empty() {
            return Err(DatasetError::Invalid(
                "chunk_len and the camera list must not be empty".into(),
            ));
        }
        let files = episode_files(dir)?;
        let mut episodes = Vec::new();
        let mut skipped = Vec::new();
        for f in &files {
            match EpisodeIndex::build(f, &options.cameras, &options.masked_views, options.limits) {
                Ok(e) => episodes.push(e),
                Err(e) => {
                    tracing::warn!(error = %e, "episode skipped");
                    skipped.push(e);
                }
            }
        }
        let (mut proprio_dim, mut action_dim) = (None, None);
        let mut samples = Vec::new();
        let mut dropped = Dropped {
            episodes: episodes.len(),
            no_frame: vec![0; options.cameras.len()],
            episodes_without_camera: vec![0; options.cameras.len()],
            episodes_without_class: vec![0; options.masked_views.len()],
            cameras: options.cameras.clone(),
            masked_views: options.masked_views.clone(),
            mask_class: options.mask_class,
            max_image_age_ns: options.max_image_age_ns,
            ..Dropped::default()
        };
        for (ei, ep) in episodes.iter().enumerate() {
            dropped.timesteps += ep.steps.len() + ep.unpaired_proprio;
            dropped.no_action += ep.unpaired_proprio;
            dropped
                .recorded_cameras
                .extend(ep.recorded_cameras.iter().cloned());
            for (c, refs) in ep.images.iter().enumerate() {
                dropped.episodes_without_camera[c] += usize::from(refs.is_empty());
            }
            for (v, classes) in ep.mask_classes.iter().enumerate() {
                dropped.episodes_without_class[v] +=
                    usize::from(!classes.contains(&options.mask_class));
            }
            for (si, step) in ep.steps.iter().enumerate() {
                for (dim, len, what) in [
                    (&mut proprio_dim, step.proprio.len(), "proprio"),
                    (&mut action_dim, step.action.len(), "action"),
                ] {
                    if *dim.get_or_insert(len) != len {
                        return Err(DatasetError::Invalid(format!(
                            "{}: {what} of {len} values, earlier episodes have {}",
                            ep.file.path().display(),
                            dim.unwrap_or(0)
                        )));
                    }
                }
                if step.idle && !options.keep_idle {
                    dropped.idle += 1;
                    continue;
                }
                let mut has_frames = true;
                for (c, refs) in ep.images.iter().enumerate() {
                    let fresh = EpisodeIndex::latest_at(refs, step.t_obs_ns).is_some_and(|i| {
                        step.t_obs_ns - refs[i].stamp_ns <= options.max_image_age_ns
                    });
                    dropped.no_frame[c] += usize::from(!fresh);
                    has_frames &= fresh;
                }
                if has_frames {
                    samples.push((ei as u32, si as u32));
                }
            }
        }
        Ok(Dataset {
            dir: dir.to_owned(),
            cache: Mutex::new(ChunkCache::new(options.cache_chunks)),
            options,
            episodes,
            samples,
            skipped,
            dropped,
            proprio_dim: proprio_dim.unwrap_or(0),
            action_dim: action_dim.unwrap_or(0),
        })
    }

    /// Number of samples.
    pub fn len(&self) -> usize {
        self.samples.len()
    }

    /// Whether there are no samples.
    pub fn is_empty(&self) -> bool {
        self.samples.is_empty()
    }

    /// The files that could not be loaded, with why (file and offset).
    pub fn skipped(&self) -> &[DatasetError] {
        &self.skipped
    }

    /// The timesteps that are no sample, counted by reason (see [`Dropped`]'s `Display`).
    pub fn dropped(&self) -> &Dropped {
        &self.dropped
    }

    /// The loaded episode files, in episode-number order.
    pub fn episode_files(&self) -> Vec<&Path> {
        self.episodes.iter().map(|e| e.file.path()).collect()
    }

    /// The options.
    pub fn options(&self) -> &DatasetOptions {
        &self.options
    }

    /// (proprio dimension, action dimension).
    pub fn dims(&self) -> (usize, usize) {
        (self.proprio_dim, self.action_dim)
    }

    /// (episode, timestep) of sample `index`.
    pub fn locate(&self, index: usize) -> Option<(u32, u32)> {
        self.samples.get(index).copied()
    }

    /// The proprio stamp (ns since the epoch) of sample `index`, from the index alone (no
    /// chunk is read).
    pub fn t_obs_ns(&self, index: usize) -> Option<u64> {
        let (e, s) = self.locate(index)?;
        Some(self.episodes[e as usize].steps[s as usize].t_obs_ns)
    }

    /// Whether sample `index` is an idle timestep, from the index alone (no chunk is read).
    pub fn is_idle(&self, index: usize) -> Option<bool> {
        let (e, s) = self.locate(index)?;
        Some(self.episodes[e as usize].steps[s as usize].idle)
    }

    /// (hits, misses) of the chunk cache.
    pub fn cache_counts(&self) -> (u64, u64) {
        self.cache
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .counts()
    }

    fn message(&self, episode: u32, at: MessageRef) -> Result<Vec<u8>, DatasetError> {
        let ep = &self.episodes[episode as usize];
        let chunk = {
            let mut cache = self.cache.lock().unwrap_or_else(|e| e.into_inner());
            cache.get_or_load((episode, at.chunk), || {
                ep.file
                    .read_chunk(&ep.file.summary.chunk_indexes[at.chunk as usize])
            })?
        };
        chunk
            .get(at.ordinal as usize)
            .map(|m| m.3.clone())
            .ok_or_else(|| DatasetError::Corrupt {
                file: ep.file.path().to_owned(),
                offset: ep.file.summary.chunk_indexes[at.chunk as usize].chunk_start_offset,
                message: format!("chunk changed: no message {}", at.ordinal),
            })
    }

    /// Sample `index` (reads and decodes its images and masks).
    pub fn get(&self, index: usize) -> Result<Sample, DatasetError> {
        let (e, s) = self.locate(index).ok_or(DatasetError::OutOfRange {
            index,
            len: self.len(),
        })?;
        let ep = &self.episodes[e as usize];
        let step = &ep.steps[s as usize];
        let t = step.t_obs_ns;
        let path = ep.file.path();
        let bad = |topic: &str, message: String| DatasetError::BadMessage {
            file: path.to_owned(),
            topic: topic.to_owned(),
            log_time: t,
            message,
        };
        let mut images = Vec::with_capacity(ep.images.len());
        for (c, refs) in ep.images.iter().enumerate() {
            let name = &self.options.cameras[c];
            let i = EpisodeIndex::latest_at(refs, t).expect("samples have a frame per camera");
            let bytes = self.message(e, refs[i])?;
            let img = if ep.compressed[c][i] {
                let m: CompressedImage = vca_protocol::decode(&bytes, self.options.limits)
                    .map_err(|err| bad(name, err.to_string()))?;
                decode_jpeg(&m.data).map_err(|err| bad(name, err))?
            } else {
                let m: Image = vca_protocol::decode(&bytes, self.options.limits)
                    .map_err(|err| bad(name, err.to_string()))?;
                image_to_rgb(&m).map_err(|err| bad(name, err))?
            };
            images.push(img);
        }
        let mut masks = Vec::with_capacity(ep.masks.len());
        for (v, refs) in ep.masks.iter().enumerate() {
            let view = &self.options.masked_views[v];
            let shape = self
                .options
                .cameras
                .iter()
                .position(|c| c == view)
                .map(|c| (images[c].height, images[c].width));
            let mask = match EpisodeIndex::latest_at(refs, t) {
                Some(i) => {
                    let bytes = self.message(e, refs[i])?;
                    let m: Masks = vca_protocol::decode(&bytes, self.options.limits)
                        .map_err(|err| bad("masks", err.to_string()))?;
                    let (h, w) = (m.height as usize, m.width as usize);
                    let mut data = vec![0u8; h * w];
                    if let Some(class) = m
                        .classes
                        .iter()
                        .find(|c| c.class_id == self.options.mask_class && c.present)
                    {
                        rle::decode_into(&class.rle, &mut data)
                            .map_err(|err| bad("masks", err.to_string()))?;
                        for p in &mut data {
                            *p = u8::from(*p != 0);
                        }
                    }
                    Hwc {
                        height: h,
                        width: w,
                        channels: 1,
                        data,
                    }
                }
                None => {
                    let (h, w) = shape.ok_or_else(|| {
                        DatasetError::Invalid(format!(
                            "masked view {view} is no configured camera and has no masks yet"
                        ))
                    })?;
                    Hwc {
                        height: h,
                        width: w,
                        channels: 1,
                        data: vec![0; h * w],
                    }
                }
            };
            masks.push(mask);
        }
        let k = self.options.chunk_len;
        let n = ep.steps.len();
        let mut actions = Vec::with_capacity(k * self.action_dim);
        let mut action_is_pad = Vec::with_capacity(k);
        let mut action_handover = Vec::with_capacity(k);
        for j in 0..k {
            let idx = s as usize + j;
            action_is_pad.push(idx >= n);
            let next = &ep.steps[idx.min(n - 1)];
            actions.extend_from_slice(&next.action);
            action_handover.push(next.handover);
        }
        Ok(Sample {
            images,
            masks,
            proprio: step.proprio.clone(),
            actions,
            action_is_pad,
            action_handover,
            idle: step.idle,
            episode: e,
            t_obs_ns: t,
        })
    }

    /// Train and validation sample indices, split by episode: an episode goes to validation
    /// when a hash of its file name and `seed` falls below `val_fraction` (at least one
    /// validation episode when there are two or more and `val_fraction > 0`).
    pub fn split(&self, val_fraction: f64, seed: u64) -> (Vec<usize>, Vec<usize>) {
        let score = |p: &Path| {
            // FNV-1a of the name with the seed: stable across runs and machines.
            let mut h = 0xcbf2_9ce4_8422_2325u64 ^ seed;
            for b in p
                .file_name()
                .map(|n| n.as_encoded_bytes())
                .unwrap_or_default()
            {
                h = (h ^ u64::from(*b)).wrapping_mul(0x0100_0000_01b3);
            }
            (h >> 11) as f64 / (1u64 << 53) as f64
        };
        let scores: Vec<f64> = self.episodes.iter().map(|e| score(e.file.path())).collect();
        let mut val: Vec<bool> = scores.iter().map(|&s| s < val_fraction).collect();
        if val_fraction > 0.0 && self.episodes.len() >= 2 && !val.contains(&true) {
            let lowest = (0..scores.len())
                .min_by(|&a, &b| scores[a].total_cmp(&scores[b]))
                .expect("two or more episodes");
            val[lowest] = true;
        }
        if !val.contains(&false) && self.episodes.len() >= 2 {
            let highest = (0..scores.len())
                .max_by(|&a, &b| scores[a].total_cmp(&scores[b]))
                .expect("two or more episodes");
            val[highest] = false;
        }
        let (mut train, mut valid) = (Vec::new(), Vec::new());
        for (i, &(e, _)) in self.samples.iter().enumerate() {
            if val[e as usize] {
                &mut valid
            } else {
                &mut train
            }
            .push(i);
        }
        (train, valid)
    }

    /// Normalisation statistics of the proprio and action of every timestep of the given
    /// samples (all samples when `None`), without reading any image.
    pub fn compute_stats(&self, samples: Option<&[usize]>) -> NormStats {
        let mut p = stats::Accumulator::new(self.proprio_dim);
        let mut a = stats::Accumulator::new(self.action_dim);
        let all: Vec<usize>;
        let which = match samples {
            Some(s) => s,
            None => {
                all = (0..self.len()).collect();
                &all
            }
        };
        let mut episodes = std::collections::BTreeSet::new();
        for &i in which {
            let Some((e, s)) = self.locate(i) else {
                continue;
            };
            let step = &self.episodes[e as usize].steps[s as usize];
            p.push(&step.proprio);
            a.push(&step.action);
            episodes.insert(e);
        }
        NormStats {
            proprio: p.finish(),
            action: a.finish(),
            episodes: episodes
                .iter()
                .map(|&e| {
                    let path = self.episodes[e as usize].file.path();
                    path.file_name()
                        .unwrap_or_default()
                        .to_string_lossy()
                        .into_owned()
                })
                .collect(),
        }
    }

    /// Computes the statistics of the given samples and stores them beside the dataset
    /// (`<dir>/`[`STATS_FILE`]); returns them and the file.
    pub fn store_stats(
        &self,
        samples: Option<&[usize]>,
    ) -> Result<(NormStats, PathBuf), DatasetError> {
        let stats = self.compute_stats(samples);
        let path = self.dir.join(STATS_FILE);
        stats.save(&path)?;
        Ok((stats, path))
    }
}

/// rgb8 (or bgr8, mono8) `Image` to H x W x 3 RGB.
fn image_to_rgb(m: &Image) -> Result<Hwc, String> {
    let (h, w, step) = (m.height as usize, m.width as usize, m.step as usize);
    let bpp = match m.encoding.as_str() {
        "rgb8" | "bgr8" => 3,
        "mono8" => 1,
        other => return Err(format!("image encoding {other} (rgb8, bgr8 or mono8)")),
    };
    if step < w * bpp || m.data.len() < step * h {
        return Err(format!(
            "{w}x{h} {} image with step {step} and {} bytes",
            m.encoding,
            m.data.len()
        ));
    }
    let mut data = Vec::with_capacity(h * w * 3);
    for row in m.data.chunks_exact(step).take(h) {
        let row = &row[..w * bpp];
        match m.encoding.as_str() {
            "rgb8" => data.extend_from_slice(row),
            "bgr8" => {
                for p in row.chunks_exact(3) {
                    data.extend_from_slice(&[p[2], p[1], p[0]]);
                }
            }
            _ => {
                for &g in row {
                    data.extend_from_slice(&[g, g, g]);
                }
            }
        }
    }
    Ok(Hwc {
        height: h,
        width: w,
        channels: 3,
        data,
    })
}

/// A JPEG to H x W x 3 RGB (the project's one decoder, [`vca_protocol::jpeg`]).
pub(crate) fn decode_jpeg(jpeg: &[u8]) -> Result<Hwc, String> {
    let img = vca_protocol::jpeg::decode_rgb8(jpeg).map_err(|e| e.to_string())?;
    Ok(Hwc {
        height: img.height,
        width: img.width,
        channels: 3,
        data: img.data,
    })
}
