//! [`export()`]: a folder of MCAP episodes to a LeRobot v3 dataset (see the module
//! documentation of [`crate::lerobot`] for the layout).
//!
//! The frames are the samples of a [`Dataset`] over the folder (idle timesteps included,
//! timesteps without a recent frame of every camera left out, as the trainer sees them): the
//! images decoded to RGB (raw or JPEG in the recording) and stored as mp4 video features
//! (LeRobot's usual form, [`super::video`]; lossy, needs the `video` feature) or as PNG image
//! features in the parquet files (lossless), the mask of
//! `mask_class` of each masked view as a grey PNG (0/255), the proprio state and the commanded
//! action of the tick. The rate (`fps`) is the median interval between consecutive timesteps
//! unless given. Each episode's task is the `task_name` of its `vca_episode` metadata.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use arrow_schema::DataType;
use serde_json::{Value, json};

use super::info::{Dtype, Feature, Info, format_path};
use super::stats::Running;
use super::table::{Column, ROW_GROUP_ROWS, TableWriter, image_type, vector_type};
use super::video::{VideoOptions, VideoSpan, feature_info};
use super::{
    ACTION, CODEBASE_VERSION, DEFAULT_CHUNKS_SIZE, DEFAULT_DATA_FILE_SIZE_IN_MB, DEFAULT_DATA_PATH,
    DEFAULT_EPISODES_PATH, DEFAULT_VIDEO_FILE_SIZE_IN_MB, DEFAULT_VIDEO_PATH, IMAGES_PREFIX,
    LeRobotError, MASK_PREFIX, STATE, STATS_PATH, TASKS_PATH,
};
use crate::dataset::file::McapFile;
use crate::dataset::{Dataset, DatasetOptions, Hwc};
use crate::session::EPISODE_METADATA;

#[cfg(feature = "video")]
use super::mp4::CameraVideo;

/// Without the `video` feature no camera video is ever opened ([`export()`] refuses first).
#[cfg(not(feature = "video"))]
enum CameraVideo {}

#[cfg(not(feature = "video"))]
impl CameraVideo {
    fn start_episode(&mut self) -> Result<VideoSpan, LeRobotError> {
        match *self {}
    }
    fn push(&mut self, _: &Hwc) -> Result<(), LeRobotError> {
        match *self {}
    }
    fn finish(self) -> Result<usize, LeRobotError> {
        match self {}
    }
}

/// How camera frames are stored.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ImageStorage {
    /// mp4 video features under `videos/`, as LeRobot stores cameras by default (lossy; needs
    /// this crate's `video` feature).
    Video(VideoOptions),
    /// PNG image features inside the parquet files: lossless, a round trip is bit-exact.
    Png,
}

impl Default for ImageStorage {
    /// Video (LeRobot's defaults) where this build has FFmpeg (the `video` feature), PNG
    /// otherwise.
    fn default() -> Self {
        if cfg!(feature = "video") {
            ImageStorage::Video(VideoOptions::default())
        } else {
            ImageStorage::Png
        }
    }
}

/// What to export.
#[derive(Debug, Clone, PartialEq)]
pub struct ExportOptions {
    /// Cameras, exported as `observation.images.<camera>` in this order.
    pub cameras: Vec<String>,
    /// Views whose masks are exported as `observation.mask.<view>`.
    pub masked_views: Vec<String>,
    /// The class whose masks are exported.
    pub mask_class: u8,
    /// Frames per second; `None`: the median interval between consecutive timesteps.
    pub fps: Option<u32>,
    /// `robot_type` in info.json; `None`: the `robot` of the first episode's metadata.
    pub robot_type: Option<String>,
    /// A data file is closed once it passes this many MB.
    pub data_file_size_mb: u64,
    /// How the cameras are stored (masks are always lossless PNG image features).
    pub images: ImageStorage,
    /// A video file is closed once it passes this many MB (at an episode's start).
    pub video_file_size_mb: u64,
}

impl Default for ExportOptions {
    /// The dataset reader's default cameras and masked view, class 0, rate from the data,
    /// 100 MB data files, cameras as [`ImageStorage::default`] stores them in 200 MB video
    /// files.
    fn default() -> Self {
        let d = DatasetOptions::default();
        ExportOptions {
            cameras: d.cameras,
            masked_views: d.masked_views,
            mask_class: 0,
            fps: None,
            robot_type: None,
            data_file_size_mb: DEFAULT_DATA_FILE_SIZE_IN_MB,
            images: ImageStorage::default(),
            video_file_size_mb: DEFAULT_VIDEO_FILE_SIZE_IN_MB,
        }
    }
}

/// What an export wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct ExportSummary {
    /// The dataset's root.
    pub root: PathBuf,
    /// Episodes written (episodes without any sample are left out).
    pub episodes: usize,
    /// Frames written.
    pub frames: usize,
    /// Distinct tasks.
    pub tasks: usize,
    /// Data files written.
    pub data_files: usize,
    /// Video files written (all cameras; 0 with PNG images).
    pub video_files: usize,
    /// The rate written to info.json, Hz.
    pub fps: u32,
    /// Episode files the dataset reader skipped (damaged), with why.
    pub skipped: Vec<String>,
}

/// The frames of one data file being assembled.
struct Rows {
    state: Vec<f32>,
    action: Vec<f32>,
    images: Vec<Vec<(Vec<u8>, String)>>,
    masks: Vec<Vec<(Vec<u8>, String)>>,
    timestamp: Vec<f32>,
    frame_index: Vec<i64>,
    episode_index: Vec<i64>,
    index: Vec<i64>,
    task_index: Vec<i64>,
}

impl Rows {
    fn new(cameras: usize, views: usize) -> Rows {
        Rows {
            state: Vec::new(),
            action: Vec::new(),
            images: vec![Vec::new(); cameras],
            masks: vec![Vec::new(); views],
            timestamp: Vec::new(),
            frame_index: Vec::new(),
            episode_index: Vec::new(),
            index: Vec::new(),
            task_index: Vec::new(),
        }
    }

    fn len(&self) -> usize {
        self.index.len()
    }

    fn take(&mut self, dims: (usize, usize)) -> Vec<Column> {
        let fresh = Rows::new(self.images.len(), self.masks.len());
        let r = std::mem::replace(self, fresh);
        let mut cols = vec![
            Column::Vectors {
                dim: dims.0,
                values: r.state,
            },
            Column::Vectors {
                dim: dims.1,
                values: r.action,
            },
        ];
        cols.extend(r.images.into_iter().map(Column::Images));
        cols.extend(r.masks.into_iter().map(Column::Images));
        cols.extend([
            Column::F32(r.timestamp),
            Column::I64(r.frame_index),
            Column::I64(r.episode_index),
            Column::I64(r.index),
            Column::I64(r.task_index),
        ]);
        cols
    }
}

/// One row of the episodes table.
struct EpisodeRow {
    task: String,
    length: u64,
    chunk_index: u64,
    file_index: u64,
    from: u64,
    source: String,
    /// Per camera with video: where its frames are.
    videos: Vec<VideoSpan>,
}

/// Exports the episodes of `episodes` to a new LeRobot v3 dataset at `out` (which must not
/// exist or be empty). `progress(done, total)` is called after every frame.
pub fn export(
    episodes: &Path,
    out: &Path,
    options: &ExportOptions,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<ExportSummary, LeRobotError> {
    let video = match options.images {
        ImageStorage::Video(v) => Some(v),
        ImageStorage::Png => None,
    };
    if video.is_some() && !cfg!(feature = "video") {
        return Err(LeRobotError::Invalid(format!(
            "{}; or store the cameras as PNG images",
            super::video::NOT_BUILT
        )));
    }
    check_empty(out)?;
    let ds = Dataset::open(
        episodes,
        DatasetOptions {
            cameras: options.cameras.clone(),
            masked_views: options.masked_views.clone(),
            mask_class: options.mask_class,
            chunk_len: 1,
            keep_idle: true,
            ..DatasetOptions::default()
        },
    )?;
    if ds.is_empty() {
        return Err(LeRobotError::Invalid(format!(
            "{}: no sample to export ({} episode files, {} skipped)",
            episodes.display(),
            ds.episode_files().len(),
            ds.skipped().len()
        )));
    }
    let fps = match options.fps {
        Some(f) if f > 0 => f,
        Some(_) => return Err(LeRobotError::Invalid("fps must be positive".into())),
        None => median_rate(&ds),
    };
    let files: Vec<PathBuf> = ds.episode_files().iter().map(|p| p.to_path_buf()).collect();
    let mut metadata = Vec::with_capacity(files.len());
    for f in &files {
        metadata.push(
            McapFile::open(f)?
                .metadata(EPISODE_METADATA)?
                .unwrap_or_default(),
        );
    }
    let dims = ds.dims();

    // The first sample fixes the image sizes.
    let first = ds.get(0)?;
    let image_shapes: Vec<(usize, usize)> =
        first.images.iter().map(|i| (i.height, i.width)).collect();
    let mask_shapes: Vec<(usize, usize)> =
        first.masks.iter().map(|m| (m.height, m.width)).collect();
    let image_keys: Vec<String> = options
        .cameras
        .iter()
        .map(|c| format!("{IMAGES_PREFIX}{c}"))
        .collect();
    let mask_keys: Vec<String> = options
        .masked_views
        .iter()
        .map(|v| format!("{MASK_PREFIX}{v}"))
        .collect();
    let mut features = BTreeMap::new();
    features.insert(
        STATE.to_owned(),
        Feature::vector((0..dims.0).map(|i| format!("state_{i}")).collect()),
    );
    features.insert(
        ACTION.to_owned(),
        Feature::vector((0..dims.1).map(|i| format!("action_{i}")).collect()),
    );
    for (k, &(h, w)) in image_keys.iter().zip(&image_shapes) {
        let feature = match video {
            Some(v) => Feature::video(h, w, feature_info(w, h, fps, v.codec_for(w, h))),
            None => Feature::image(h, w, 3),
        };
        features.insert(k.clone(), feature);
    }
    for (k, &(h, w)) in mask_keys.iter().zip(&mask_shapes) {
        features.insert(k.clone(), Feature::image(h, w, 1));
    }
    let scalars = [
        ("timestamp", Dtype::Float32),
        ("frame_index", Dtype::Int64),
        ("episode_index", Dtype::Int64),
        ("index", Dtype::Int64),
        ("task_index", Dtype::Int64),
    ];
    for (k, d) in scalars {
        features.insert(k.to_owned(), Feature::scalar(d));
    }
    let mut columns: Vec<(String, DataType)> = vec![
        (STATE.to_owned(), vector_type(dims.0)),
        (ACTION.to_owned(), vector_type(dims.1)),
    ];
    // Video features live in their mp4 files, not in the data tables.
    let image_columns: &[String] = if video.is_some() { &[] } else { &image_keys };
    for k in image_columns.iter().chain(&mask_keys) {
        columns.push((k.clone(), image_type()));
    }
    columns.push(("timestamp".into(), DataType::Float32));
    for k in ["frame_index", "episode_index", "index", "task_index"] {
        columns.push((k.into(), DataType::Int64));
    }
    let hf_metadata = HashMap::from([(
        "huggingface".to_owned(),
        hf_features(&columns, dims).to_string(),
    )]);

    let mut stats: BTreeMap<String, Running> = BTreeMap::new();
    stats.insert(STATE.into(), Running::vector(dims.0));
    stats.insert(ACTION.into(), Running::vector(dims.1));
    for k in &image_keys {
        stats.insert(k.clone(), Running::image(3));
    }
    for k in &mask_keys {
        stats.insert(k.clone(), Running::image(1));
    }
    for (k, _) in scalars {
        stats.insert(k.into(), Running::vector(1));
    }

    let mut tasks: Vec<String> = Vec::new();
    let mut episode_rows: Vec<EpisodeRow> = Vec::new();
    let (mut chunk_index, mut file_index) = (0u64, 0u64);
    let data_path = |c: u64, f: u64| out.join(format_path(DEFAULT_DATA_PATH, c, f));
    let mut writer = TableWriter::create(
        &data_path(chunk_index, file_index),
        &columns,
        hf_metadata.clone(),
    )?;
    let mut data_files = 1;
    let mut rows = Rows::new(image_columns.len(), mask_keys.len());
    #[cfg(feature = "video")]
    let mut cameras: Vec<CameraVideo> = match video {
        Some(v) => image_keys
            .iter()
            .zip(&image_shapes)
            .map(|(k, &(h, w))| {
                CameraVideo::new(
                    out,
                    k,
                    w,
                    h,
                    fps,
                    v,
                    options.video_file_size_mb,
                    DEFAULT_CHUNKS_SIZE,
                )
            })
            .collect(),
        None => Vec::new(),
    };
    #[cfg(not(feature = "video"))]
    let mut cameras: Vec<CameraVideo> = Vec::new();
    let mut current: Option<u32> = None;
    let mut frame_in_episode = 0u64;
    let total = ds.len();
    for i in 0..total {
        let s = if i == 0 { first.clone() } else { ds.get(i)? };
        if current != Some(s.episode) {
            // A new episode: close the previous one, and the data file when it is full.
            if rows.len() > 0 {
                writer.write(rows.take(dims))?;
            }
            if current.is_some()
                && writer.bytes_written() as u64 >= options.data_file_size_mb * 1_000_000
            {
                writer.finish()?;
                file_index += 1;
                if file_index >= DEFAULT_CHUNKS_SIZE {
                    file_index = 0;
                    chunk_index += 1;
                }
                writer = TableWriter::create(
                    &data_path(chunk_index, file_index),
                    &columns,
                    hf_metadata.clone(),
                )?;
                data_files += 1;
            }
            let meta = &metadata[s.episode as usize];
            let task = meta
                .get("task_name")
                .filter(|t| !t.is_empty())
                .cloned()
                .unwrap_or_else(|| "unnamed task".to_owned());
            if !tasks.contains(&task) {
                tasks.push(task.clone());
            }
            let videos = cameras
                .iter_mut()
                .map(CameraVideo::start_episode)
                .collect::<Result<Vec<_>, _>>()?;
            episode_rows.push(EpisodeRow {
                task,
                length: 0,
                chunk_index,
                file_index,
                from: i as u64,
                source: files[s.episode as usize]
                    .file_name()
                    .unwrap_or_default()
                    .to_string_lossy()
                    .into_owned(),
                videos,
            });
            current = Some(s.episode);
            frame_in_episode = 0;
        }
        let ep_index = episode_rows.len() as i64 - 1;
        let ep = episode_rows.last_mut().expect("an episode is open");
        let task_index = tasks.iter().position(|t| *t == ep.task).unwrap_or(0) as i64;
        let file = &files[s.episode as usize];
        let name = format!("frame-{frame_in_episode:06}.png");
        for (c, img) in s.images.iter().enumerate() {
            check_shape(file, &image_keys[c], img, image_shapes[c])?;
            if let Some(r) = stats.get_mut(&image_keys[c]) {
                r.push_image(&img.data);
            }
            match cameras.get_mut(c) {
                Some(camera) => camera.push(img)?,
                None => {
                    let png =
                        super::image::encode_png(img).map_err(|message| LeRobotError::Image {
                            file: file.clone(),
                            field: image_keys[c].clone(),
                            frame: i as u64,
                            message,
                        })?;
                    rows.images[c].push((png, name.clone()));
                }
            }
        }
        for (v, mask) in s.masks.iter().enumerate() {
            check_shape(file, &mask_keys[v], mask, mask_shapes[v])?;
            let grey = Hwc {
                data: mask
                    .data
                    .iter()
                    .map(|&p| if p != 0 { 255 } else { 0 })
                    .collect(),
                ..mask.clone()
            };
            let png = super::image::encode_png(&grey).map_err(|message| LeRobotError::Image {
                file: file.clone(),
                field: mask_keys[v].clone(),
                frame: i as u64,
                message,
            })?;
            if let Some(r) = stats.get_mut(&mask_keys[v]) {
                r.push_image(&grey.data);
            }
            rows.masks[v].push((png, name.clone()));
        }
        let action = &s.actions[..dims.1];
        let timestamp = frame_in_episode as f32 / fps as f32;
        rows.state.extend_from_slice(&s.proprio);
        rows.action.extend_from_slice(action);
        rows.timestamp.push(timestamp);
        rows.frame_index.push(frame_in_episode as i64);
        rows.episode_index.push(ep_index);
        rows.index.push(i as i64);
        rows.task_index.push(task_index);
        let f64s = |v: &[f32]| v.iter().map(|&x| f64::from(x)).collect::<Vec<f64>>();
        for (k, v) in [
            (STATE, f64s(&s.proprio)),
            (ACTION, f64s(action)),
            ("timestamp", vec![f64::from(timestamp)]),
            ("frame_index", vec![frame_in_episode as f64]),
            ("episode_index", vec![ep_index as f64]),
            ("index", vec![i as f64]),
            ("task_index", vec![task_index as f64]),
        ] {
            if let Some(r) = stats.get_mut(k) {
                r.push(&v);
            }
        }
        ep.length += 1;
        frame_in_episode += 1;
        if rows.len() >= ROW_GROUP_ROWS {
            writer.write(rows.take(dims))?;
        }
        progress(i + 1, total);
    }
    if rows.len() > 0 {
        writer.write(rows.take(dims))?;
    }
    writer.finish()?;
    let mut video_files = 0;
    for camera in cameras {
        video_files += camera.finish()?;
    }

    let video_keys: &[String] = if video.is_some() { &image_keys } else { &[] };
    write_episodes(out, &episode_rows, video_keys, fps)?;
    write_tasks(out, &tasks)?;
    let stats_json: serde_json::Map<String, Value> = stats
        .iter()
        .map(|(k, r)| (k.clone(), r.to_json()))
        .collect();
    let stats_path = out.join(STATS_PATH);
    std::fs::write(
        &stats_path,
        serde_json::to_string_pretty(&stats_json)
            .map_err(|e| LeRobotError::Invalid(e.to_string()))?,
    )
    .map_err(|e| LeRobotError::io(&stats_path, e))?;
    let robot_type = options
        .robot_type
        .clone()
        .or_else(|| metadata.first().and_then(|m| m.get("robot").cloned()));
    let info = Info {
        codebase_version: CODEBASE_VERSION.into(),
        robot_type,
        total_episodes: episode_rows.len() as u64,
        total_frames: total as u64,
        total_tasks: tasks.len() as u64,
        chunks_size: DEFAULT_CHUNKS_SIZE,
        data_files_size_in_mb: options.data_file_size_mb,
        video_files_size_in_mb: options.video_file_size_mb,
        fps,
        splits: BTreeMap::from([("train".into(), format!("0:{}", episode_rows.len()))]),
        data_path: DEFAULT_DATA_PATH.into(),
        video_path: video.map(|_| DEFAULT_VIDEO_PATH.into()),
        features,
    };
    info.save(out)?;
    tracing::info!(
        root = %out.display(), episodes = episode_rows.len(), frames = total, fps, video_files,
        "LeRobot dataset written"
    );
    Ok(ExportSummary {
        root: out.to_owned(),
        episodes: episode_rows.len(),
        frames: total,
        tasks: tasks.len(),
        data_files,
        video_files,
        fps,
        skipped: ds.skipped().iter().map(|e| e.to_string()).collect(),
    })
}

/// `out` must not exist or be an empty folder; creates `out/meta`.
fn check_empty(out: &Path) -> Result<(), LeRobotError> {
    if out.exists() {
        let mut entries = std::fs::read_dir(out).map_err(|e| LeRobotError::io(out, e))?;
        if entries.next().is_some() {
            return Err(LeRobotError::Invalid(format!(
                "{}: exists and is not empty (export writes a new dataset)",
                out.display()
            )));
        }
    }
    let meta = out.join("meta");
    std::fs::create_dir_all(&meta).map_err(|e| LeRobotError::io(&meta, e))
}

fn check_shape(
    file: &Path,
    key: &str,
    img: &Hwc,
    (h, w): (usize, usize),
) -> Result<(), LeRobotError> {
    if (img.height, img.width) != (h, w) {
        return Err(LeRobotError::Invalid(format!(
            "{}: {key} is {}x{} but the first frame of the dataset is {w}x{h} (one size per \
             feature)",
            file.display(),
            img.width,
            img.height
        )));
    }
    Ok(())
}

/// The median rate of consecutive timesteps of the same episode, rounded to whole Hz (at
/// least 1).
fn median_rate(ds: &Dataset) -> u32 {
    let mut dts: Vec<u64> = (1..ds.len())
        .filter_map(|i| {
            let (a, b) = (ds.locate(i - 1)?, ds.locate(i)?);
            if a.0 != b.0 {
                return None;
            }
            Some(ds.t_obs_ns(i)?.saturating_sub(ds.t_obs_ns(i - 1)?))
        })
        .filter(|&dt| dt > 0)
        .collect();
    if dts.is_empty() {
        return 1;
    }
    dts.sort_unstable();
    let dt = dts[dts.len() / 2] as f64;
    (1e9 / dt).round().max(1.0) as u32
}

/// The `huggingface` schema metadata of the data table (`datasets.Features` as JSON), so that
/// `datasets` reads the image columns as images and the vectors as fixed-length lists.
fn hf_features(columns: &[(String, DataType)], dims: (usize, usize)) -> Value {
    let mut f = serde_json::Map::new();
    for (name, ty) in columns {
        let v = match ty {
            DataType::Struct(_) => json!({"_type": "Image"}),
            DataType::FixedSizeList(_, _) => {
                let len = if name == STATE { dims.0 } else { dims.1 };
                json!({"feature": {"dtype": "float32", "_type": "Value"}, "length": len,
                       "_type": "List"})
            }
            DataType::Float32 => json!({"dtype": "float32", "_type": "Value"}),
            _ => json!({"dtype": "int64", "_type": "Value"}),
        };
        f.insert(name.clone(), v);
    }
    json!({"info": {"features": f}})
}

/// The episodes table; `video_keys[c]` is the feature of `EpisodeRow::videos[c]`, whose
/// episode ends `length / fps` after it starts.
fn write_episodes(
    out: &Path,
    rows: &[EpisodeRow],
    video_keys: &[String],
    fps: u32,
) -> Result<(), LeRobotError> {
    use arrow_array::{ArrayRef, Float64Array, Int64Array, RecordBatch, StringArray};
    use std::sync::Arc;
    let path = out.join(format_path(DEFAULT_EPISODES_PATH, 0, 0));
    let i64s = |f: &dyn Fn(usize, &EpisodeRow) -> u64| -> ArrayRef {
        Arc::new(Int64Array::from_iter_values(
            rows.iter().enumerate().map(|(i, r)| f(i, r) as i64),
        ))
    };
    let mut columns: Vec<(String, ArrayRef)> = vec![
        ("episode_index".into(), i64s(&|i, _| i as u64)),
        (
            "tasks".into(),
            super::table::string_lists(
                &rows
                    .iter()
                    .map(|r| vec![r.task.clone()])
                    .collect::<Vec<_>>(),
            ),
        ),
        ("length".into(), i64s(&|_, r| r.length)),
        ("data/chunk_index".into(), i64s(&|_, r| r.chunk_index)),
        ("data/file_index".into(), i64s(&|_, r| r.file_index)),
        ("dataset_from_index".into(), i64s(&|_, r| r.from)),
        ("dataset_to_index".into(), i64s(&|_, r| r.from + r.length)),
    ];
    for (c, key) in video_keys.iter().enumerate() {
        let span = |r: &EpisodeRow| r.videos[c];
        let f64s = |f: &dyn Fn(&EpisodeRow) -> f64| -> ArrayRef {
            Arc::new(Float64Array::from_iter_values(rows.iter().map(f)))
        };
        columns.extend([
            (
                format!("videos/{key}/chunk_index"),
                i64s(&|_, r| span(r).chunk_index),
            ),
            (
                format!("videos/{key}/file_index"),
                i64s(&|_, r| span(r).file_index),
            ),
            (
                format!("videos/{key}/from_timestamp"),
                f64s(&|r| span(r).from_timestamp),
            ),
            (
                format!("videos/{key}/to_timestamp"),
                f64s(&|r| span(r).from_timestamp + r.length as f64 / f64::from(fps)),
            ),
        ]);
    }
    columns.extend([
        ("meta/episodes/chunk_index".into(), i64s(&|_, _| 0)),
        ("meta/episodes/file_index".into(), i64s(&|_, _| 0)),
        (
            "vca/source_file".into(),
            Arc::new(StringArray::from_iter_values(
                rows.iter().map(|r| r.source.as_str()),
            )) as ArrayRef,
        ),
    ]);
    let schema: Vec<(String, DataType)> = columns
        .iter()
        .map(|(n, a)| (n.clone(), a.data_type().clone()))
        .collect();
    let mut w = TableWriter::create(&path, &schema, HashMap::new())?;
    let batch = RecordBatch::try_new(w.schema(), columns.into_iter().map(|(_, a)| a).collect())
        .map_err(|e| LeRobotError::parquet(&path, e))?;
    w.write_batch(&batch)?;
    w.finish()?;
    Ok(())
}

/// `meta/tasks.parquet` as pandas writes a DataFrame indexed by the task string: a
/// `task_index` column and the index column `__index_level_0__`, with the `pandas` schema
/// metadata that makes it the index again (LeRobot looks tasks up by `tasks.iloc[i].name`).
fn write_tasks(out: &Path, tasks: &[String]) -> Result<(), LeRobotError> {
    let path = out.join(TASKS_PATH);
    let pandas = json!({
        "index_columns": ["__index_level_0__"],
        "column_indexes": [{"name": null, "field_name": null, "pandas_type": "unicode",
                            "numpy_type": "object", "metadata": {"encoding": "UTF-8"}}],
        "columns": [
            {"name": "task_index", "field_name": "task_index", "pandas_type": "int64",
             "numpy_type": "int64", "metadata": null},
            {"name": null, "field_name": "__index_level_0__", "pandas_type": "unicode",
             "numpy_type": "object", "metadata": null}
        ],
        "creator": {"library": "vca-recorder", "version": env!("CARGO_PKG_VERSION")},
        "pandas_version": "2.2.0"
    });
    let mut w = TableWriter::create(
        &path,
        &[
            ("task_index".into(), DataType::Int64),
            ("__index_level_0__".into(), DataType::Utf8),
        ],
        HashMap::from([("pandas".to_owned(), pandas.to_string())]),
    )?;
    use arrow_array::{Int64Array, RecordBatch, StringArray};
    use std::sync::Arc;
    let batch = RecordBatch::try_new(
        w.schema(),
        vec![
            Arc::new(Int64Array::from_iter_values(0..tasks.len() as i64)),
            Arc::new(StringArray::from_iter_values(tasks.iter())),
        ],
    )
    .map_err(|e| LeRobotError::parquet(&path, e))?;
    w.write_batch(&batch)?;
    w.finish()?;
    Ok(())
}
