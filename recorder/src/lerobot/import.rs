//! [`import()`]: a LeRobot v3 dataset to MCAP episodes, one file per episode, that
//! [`crate::dataset::Dataset`] and the trainer read.
//!
//! Each frame becomes, stamped at a synthetic time (`t0` of the episode + `timestamp`):
//! one rgb8 `Image` per `observation.images.<camera>` feature on `vca/<robot>/camera/<camera>`,
//! one `Masks` message per `observation.mask.<view>` feature (class `mask_class`, present when
//! any pixel is set; also written as a mono8 image for Foxglove), the `Proprio` state from
//! `observation.state` and the `Action` from `action` (any number of values: a state of VCA's
//! layout, 10 values for one arm or 29 for two, becomes a Proprio of that many arms, any other
//! a Proprio of 0 arms, another robot's state carried as it is), both with `t_obs` = the
//! frame's global `index`. The episode's `vca_episode` metadata carries the task (from `meta/tasks.parquet`),
//! the robot type, and an empty outcome (LeRobot records none).
//!
//! Supported: image features stored in the parquet files (PNG or JPEG bytes) and, with the
//! `video` feature, camera video features (mp4 of any codec the system's FFmpeg decodes: each
//! frame found at its episode's `from_timestamp` plus its `timestamp`, within LeRobot's
//! default tolerance, [`VIDEO_TOLERANCE_S`]). Refused, with the file and field named: other
//! versions than v3.0, video features without the `video` feature, masks as video, a missing or
//! non-float state or action, and a state of more than `MAX_OTHER_STATE_DIM` values. Other
//! features are ignored and listed in the summary.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use vca_protocol::msg::{
    Action, ActionSource, ActionSpace, ClassMask, Header, Image, MAX_OTHER_STATE_DIM, Masks,
    Proprio, Time, state_dim,
};
use vca_protocol::{Keys, Message, rle};

use super::info::{Dtype, Info, format_path};
use super::table::{Columns, read_all};
use super::video::VideoSpan;
use super::{ACTION, IMAGES_PREFIX, INFO_PATH, LeRobotError, MASK_PREFIX, STATE, TASKS_PATH};
use crate::dataset::Hwc;
use crate::session::{EPISODE_METADATA, PART_SUFFIX};
use crate::writer::{EpisodeWriter, WriterOptions};

/// Episode `e` starts at `BASE_NS + e * EPISODE_SPACING_NS` (2025-01-01T00:00:00Z plus one hour
/// per episode): LeRobot stores times relative to each episode's start only.
pub const BASE_NS: u64 = 1_735_689_600_000_000_000;
/// Spacing of the synthetic episode start times, ns.
pub const EPISODE_SPACING_NS: u64 = 3_600_000_000_000;
/// How far a video frame's time may be from the time asked for, s (LeRobot's `tolerance_s`).
pub const VIDEO_TOLERANCE_S: f64 = 1e-4;

/// How to import.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ImportOptions {
    /// Robot name of the topics (`vca/<robot>/...`); `None`: the dataset's `robot_type`
    /// (characters outside `A-Z a-z 0-9 _ -` replaced by `_`), else `lerobot`.
    pub robot: Option<String>,
    /// The class id the mask features become.
    pub mask_class: u8,
}

impl Default for ImportOptions {
    /// Robot from the dataset, masks as class 0.
    fn default() -> Self {
        ImportOptions {
            robot: None,
            mask_class: 0,
        }
    }
}

/// What an import wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct ImportSummary {
    /// The episode files written, in episode order.
    pub files: Vec<PathBuf>,
    /// Frames written.
    pub frames: usize,
    /// Cameras found (`observation.images.<camera>`).
    pub cameras: Vec<String>,
    /// Masked views found (`observation.mask.<view>`).
    pub masked_views: Vec<String>,
    /// Features ignored (neither state, action, image, mask nor LeRobot's own columns).
    pub ignored: Vec<String>,
    /// Values of the state, and the `Proprio.num_arms` it was written with (0: another
    /// robot's state, carried as it is).
    pub state: (usize, u8),
    /// Values of each action.
    pub action_dim: usize,
}

/// A camera feature: its name, its key, and whether it is a video feature (else an image one).
struct Camera {
    name: String,
    key: String,
    video: bool,
}

/// The features the import reads, checked against info.json.
struct Plan {
    state_dim: usize,
    action_dim: usize,
    cameras: Vec<Camera>,
    masks: Vec<(String, String)>,
    ignored: Vec<String>,
}

fn plan(root: &Path, info: &Info) -> Result<Plan, LeRobotError> {
    let file = root.join(INFO_PATH);
    let bad = |field: String, message: String| LeRobotError::field(&file, field, message);
    let vector = |key: &str| -> Result<usize, LeRobotError> {
        let f = info
            .features
            .get(key)
            .ok_or_else(|| bad(format!("features.{key}"), "missing".into()))?;
        if !matches!(f.dtype, Dtype::Float32 | Dtype::Float64) {
            return Err(bad(
                format!("features.{key}.dtype"),
                format!("{} (float32 or float64)", f.dtype.as_str()),
            ));
        }
        match f.shape.as_slice() {
            [n] if *n > 0 => Ok(*n),
            s => Err(bad(
                format!("features.{key}.shape"),
                format!("{s:?} (one dimension)"),
            )),
        }
    };
    let state_dim = vector(STATE)?;
    if state_dim > MAX_OTHER_STATE_DIM {
        return Err(bad(
            format!("features.{STATE}.shape"),
            format!("[{state_dim}]: at most {MAX_OTHER_STATE_DIM} values"),
        ));
    }
    let action_dim = vector(ACTION)?;
    let (mut cameras, mut masks, mut ignored) = (Vec::new(), Vec::new(), Vec::new());
    for (key, f) in &info.features {
        let (name, is_camera) = if let Some(c) = key.strip_prefix(IMAGES_PREFIX) {
            (c, true)
        } else if let Some(v) = key.strip_prefix(MASK_PREFIX) {
            (v, false)
        } else {
            if ![
                STATE,
                ACTION,
                "timestamp",
                "frame_index",
                "episode_index",
                "index",
                "task_index",
            ]
            .contains(&key.as_str())
            {
                ignored.push(key.clone());
            }
            continue;
        };
        let video = match f.dtype {
            Dtype::Image => false,
            Dtype::Video if !is_camera => {
                return Err(bad(
                    format!("features.{key}.dtype"),
                    "a mask as a video feature (lossy): masks must be image features".into(),
                ));
            }
            Dtype::Video if !cfg!(feature = "video") => {
                return Err(bad(
                    format!("features.{key}.dtype"),
                    super::video::NOT_BUILT.into(),
                ));
            }
            Dtype::Video => {
                if info.video_path.is_none() {
                    return Err(bad(
                        "video_path".into(),
                        format!("missing, but {key} is a video feature"),
                    ));
                }
                true
            }
            d => {
                return Err(bad(
                    format!("features.{key}.dtype"),
                    format!("{} (image)", d.as_str()),
                ));
            }
        };
        if vca_protocol::Keys::new("r")
            .and_then(|k| k.camera(name))
            .is_err()
        {
            return Err(bad(
                format!("features.{key}"),
                format!("{name:?} is no valid camera name (1-64 of A-Z a-z 0-9 _ -)"),
            ));
        }
        if is_camera {
            cameras.push(Camera {
                name: name.to_owned(),
                key: key.clone(),
                video,
            });
        } else {
            masks.push((name.to_owned(), key.clone()));
        }
    }
    Ok(Plan {
        state_dim,
        action_dim,
        cameras,
        masks,
        ignored,
    })
}

/// The `Proprio.num_arms` of a state of `dim` values: 1 or 2 where it is VCA's layout of that
/// many arms, else 0 (another robot's state, carried as it is).
fn num_arms_of(dim: usize) -> u8 {
    (1..=2).find(|&arms| state_dim(arms) == dim).unwrap_or(0)
}

/// The task strings by task index (`meta/tasks.parquet`: `task_index` and the index column).
fn load_tasks(root: &Path) -> Result<HashMap<i64, String>, LeRobotError> {
    let path = root.join(TASKS_PATH);
    let mut out = HashMap::new();
    for batch in read_all(&path)? {
        let cols = Columns {
            file: &path,
            batch: &batch,
        };
        let index = cols.i64s("task_index")?;
        let name = ["__index_level_0__", "task"]
            .into_iter()
            .find(|n| batch.column_by_name(n).is_some())
            .ok_or_else(|| LeRobotError::field(&path, "task", "no task string column"))?;
        for (i, t) in index.into_iter().zip(cols.strings(name)?) {
            out.insert(i, t);
        }
    }
    Ok(out)
}

/// The parquet files under `root/dir`, `chunk-*/file-*.parquet` in name order.
fn parquet_files(root: &Path, dir: &str) -> Result<Vec<PathBuf>, LeRobotError> {
    let base = root.join(dir);
    let mut out = Vec::new();
    let rd = |p: &Path| std::fs::read_dir(p).map_err(|e| LeRobotError::io(p, e));
    for chunk in rd(&base)? {
        let chunk = chunk.map_err(|e| LeRobotError::io(&base, e))?.path();
        if !chunk.is_dir() {
            continue;
        }
        for f in rd(&chunk)? {
            let f = f.map_err(|e| LeRobotError::io(&chunk, e))?.path();
            if f.extension().is_some_and(|x| x == "parquet") {
                out.push(f);
            }
        }
    }
    out.sort();
    if out.is_empty() {
        return Err(LeRobotError::Invalid(format!(
            "{}: no parquet file under chunk-*/",
            base.display()
        )));
    }
    Ok(out)
}

/// Characters outside `A-Z a-z 0-9 _ -` replaced by `_`, at most 64.
fn sanitize(name: &str) -> String {
    let s: String = name
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '_' || c == '-' {
                c
            } else {
                '_'
            }
        })
        .take(64)
        .collect();
    if s.is_empty() { "lerobot".into() } else { s }
}

/// The episode being written.
struct Open {
    writer: EpisodeWriter,
    part: PathBuf,
    done: PathBuf,
    episode: i64,
    task: String,
    start_ns: u64,
    last_ns: u64,
    frames: u64,
}

/// Imports the LeRobot v3 dataset at `root` into MCAP episodes in `out` (created if missing;
/// existing files of the same names are refused). `progress(done, total)` is called after
/// every frame.
pub fn import(
    root: &Path,
    out: &Path,
    options: &ImportOptions,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<ImportSummary, LeRobotError> {
    let info = Info::load(root)?;
    let plan = plan(root, &info)?;
    for (view, _) in &plan.masks {
        if !plan.cameras.iter().any(|c| &c.name == view) {
            tracing::warn!(view, "mask feature without a camera of the same name");
        }
    }
    if !plan.ignored.is_empty() {
        tracing::warn!(features = ?plan.ignored, "features not imported");
    }
    let tasks = load_tasks(root)?;
    let robot = sanitize(
        options
            .robot
            .as_deref()
            .or(info.robot_type.as_deref())
            .unwrap_or("lerobot"),
    );
    let keys = Keys::new(&robot).map_err(|e| LeRobotError::Invalid(e.to_string()))?;
    std::fs::create_dir_all(out).map_err(|e| LeRobotError::io(out, e))?;
    let num_arms = num_arms_of(plan.state_dim);
    if num_arms == 0 {
        tracing::info!(
            state = plan.state_dim,
            "the state is not VCA's proprio layout (10 values for one arm, 29 for two): carried \
             as another robot's state (Proprio.num_arms 0)"
        );
    }
    let spans = if plan.cameras.iter().any(|c| c.video) {
        video_spans(root, &plan)?
    } else {
        HashMap::new()
    };
    let mut videos: Vec<Option<VideoFrames>> = plan.cameras.iter().map(|_| None).collect();
    let total = info.total_frames as usize;
    let mut done_frames = 0usize;
    let mut files = Vec::new();
    let mut finished: std::collections::BTreeSet<i64> = Default::default();
    let mut open: Option<Open> = None;
    for path in parquet_files(root, super::DATA_DIR)? {
        for batch in read_all(&path)? {
            let cols = Columns {
                file: &path,
                batch: &batch,
            };
            let n = batch.num_rows();
            let episode = cols.i64s("episode_index")?;
            let index = cols.i64s("index")?;
            let task_index = cols.i64s("task_index")?;
            let timestamp = cols.f64s("timestamp")?;
            let state = cols.vectors(STATE, plan.state_dim)?;
            let action = cols.vectors(ACTION, plan.action_dim)?;
            let images = plan
                .cameras
                .iter()
                .map(|c| {
                    if c.video {
                        Ok(Vec::new())
                    } else {
                        cols.image_bytes(&c.key)
                    }
                })
                .collect::<Result<Vec<_>, _>>()?;
            let masks = plan
                .masks
                .iter()
                .map(|(_, k)| cols.image_bytes(k))
                .collect::<Result<Vec<_>, _>>()?;
            for r in 0..n {
                let ep = episode[r];
                if open.as_ref().is_none_or(|o| o.episode != ep) {
                    if let Some(o) = open.take() {
                        finished.insert(o.episode);
                        files.push(finish(o, root, &robot)?);
                    }
                    if ep < 0 || finished.contains(&ep) {
                        return Err(LeRobotError::field(
                            &path,
                            "episode_index",
                            format!("row {r}: episode {ep} is not contiguous"),
                        ));
                    }
                    let task = tasks.get(&task_index[r]).cloned().unwrap_or_default();
                    let stem = format!("{robot}_lerobot_ep{ep:06}_{}", sanitize(&task));
                    let part = out.join(format!("{stem}{PART_SUFFIX}"));
                    let done = out.join(format!("{stem}.mcap"));
                    if done.exists() {
                        return Err(LeRobotError::Invalid(format!(
                            "{}: exists (import into an empty folder)",
                            done.display()
                        )));
                    }
                    let start_ns = BASE_NS + ep as u64 * EPISODE_SPACING_NS;
                    open = Some(Open {
                        writer: EpisodeWriter::create(&part, WriterOptions::default())?,
                        part,
                        done,
                        episode: ep,
                        task,
                        start_ns,
                        last_ns: start_ns,
                        frames: 0,
                    });
                }
                let o = open.as_mut().expect("an episode is open");
                let ts = timestamp[r];
                if !ts.is_finite() || ts < 0.0 {
                    return Err(LeRobotError::field(
                        &path,
                        "timestamp",
                        format!("row {r}: {ts} s"),
                    ));
                }
                let t = o.start_ns + (ts * 1e9).round() as u64;
                o.last_ns = t;
                let stamp = Time::from_nanos(t as i64);
                let frame = index[r] as u64;
                for (c, camera) in plan.cameras.iter().enumerate() {
                    let img = if camera.video {
                        let span = spans.get(&(c, ep)).ok_or_else(|| {
                            LeRobotError::Invalid(format!(
                                "{}: episode {ep} has no videos/{}/... columns in the \
                                 episodes table",
                                root.join(super::EPISODES_DIR).display(),
                                camera.key
                            ))
                        })?;
                        let file = root.join(
                            format_path(
                                info.video_path.as_deref().unwrap_or_default(),
                                span.chunk_index,
                                span.file_index,
                            )
                            .replace("{video_key}", &camera.key),
                        );
                        video_frame(&mut videos[c], &file, span.from_timestamp + ts)?
                    } else {
                        super::image::decode(&images[c][r], 3).map_err(|message| {
                            LeRobotError::Image {
                                file: path.clone(),
                                field: camera.key.clone(),
                                frame,
                                message,
                            }
                        })?
                    };
                    let msg = Image {
                        header: Header::new(stamp, camera.name.clone()),
                        height: img.height as u32,
                        width: img.width as u32,
                        encoding: "rgb8".into(),
                        is_bigendian: 0,
                        step: img.width as u32 * 3,
                        data: img.data,
                    };
                    let topic = keys
                        .camera(&camera.name)
                        .map_err(|e| LeRobotError::Invalid(e.to_string()))?;
                    o.writer
                        .write_raw(&topic, Image::DEF.name, &encode(&msg)?, t, t)?;
                }
                for (v, (view, key)) in plan.masks.iter().enumerate() {
                    let img = super::image::decode(&masks[v][r], 1).map_err(|message| {
                        LeRobotError::Image {
                            file: path.clone(),
                            field: key.clone(),
                            frame,
                            message,
                        }
                    })?;
                    let bits: Vec<u8> = img.data.iter().map(|&p| u8::from(p != 0)).collect();
                    let msg = Masks {
                        header: Header::new(stamp, view.clone()),
                        height: img.height as u32,
                        width: img.width as u32,
                        tracker_latency_us: 0,
                        classes: vec![ClassMask {
                            class_id: options.mask_class,
                            present: bits.contains(&1),
                            score: 1.0,
                            rle: rle::encode(&bits),
                        }],
                    };
                    o.writer
                        .write_raw(&keys.masks(), Masks::DEF.name, &encode(&msg)?, t, t)?;
                    o.writer.write_mask_images(&keys.masks(), &msg, t)?;
                }
                let s = &state[r * plan.state_dim..(r + 1) * plan.state_dim];
                let proprio = Proprio {
                    header: Header::new(stamp, "robot"),
                    t_obs: frame,
                    num_arms,
                    state: s.to_vec(),
                    joint_positions: Vec::new(),
                    joint_velocities: Vec::new(),
                };
                let msg = Action {
                    header: Header::new(stamp, "robot"),
                    t_obs: frame,
                    action_space: ActionSpace::JointPositions,
                    source: ActionSource::Teleop,
                    values: action[r * plan.action_dim..(r + 1) * plan.action_dim].to_vec(),
                    handover: false,
                };
                o.writer.write_raw(
                    &keys.proprio(),
                    Proprio::DEF.name,
                    &encode(&proprio).map_err(|e| row_error(&path, STATE, r, e))?,
                    t,
                    t,
                )?;
                o.writer.write_raw(
                    &keys.action(),
                    Action::DEF.name,
                    &encode(&msg).map_err(|e| row_error(&path, ACTION, r, e))?,
                    t,
                    t,
                )?;
                o.frames += 1;
                done_frames += 1;
                progress(done_frames, total.max(done_frames));
            }
        }
    }
    if let Some(o) = open.take() {
        files.push(finish(o, root, &robot)?);
    }
    if files.is_empty() {
        return Err(LeRobotError::Invalid(format!(
            "{}: no frame",
            root.display()
        )));
    }
    Ok(ImportSummary {
        files,
        frames: done_frames,
        cameras: plan.cameras.into_iter().map(|c| c.name).collect(),
        masked_views: plan.masks.into_iter().map(|(v, _)| v).collect(),
        ignored: plan.ignored,
        state: (plan.state_dim, num_arms),
        action_dim: plan.action_dim,
    })
}

/// Where each episode's frames are in each video feature's files, by (the camera's index in
/// [`Plan::cameras`], episode).
type Spans = HashMap<(usize, i64), VideoSpan>;

/// The [`Spans`] of the episodes tables.
fn video_spans(root: &Path, plan: &Plan) -> Result<Spans, LeRobotError> {
    let mut out = HashMap::new();
    for path in parquet_files(root, super::EPISODES_DIR)? {
        for batch in read_all(&path)? {
            let cols = Columns {
                file: &path,
                batch: &batch,
            };
            let episodes = cols.i64s("episode_index")?;
            for (c, camera) in plan.cameras.iter().enumerate().filter(|(_, c)| c.video) {
                let k = &camera.key;
                let chunk = cols.i64s(&format!("videos/{k}/chunk_index"))?;
                let file = cols.i64s(&format!("videos/{k}/file_index"))?;
                let from = cols.f64s(&format!("videos/{k}/from_timestamp"))?;
                for (i, &ep) in episodes.iter().enumerate() {
                    if chunk[i] < 0 || file[i] < 0 || !from[i].is_finite() || from[i] < 0.0 {
                        return Err(LeRobotError::field(
                            &path,
                            format!("videos/{k}"),
                            format!(
                                "episode {ep}: chunk {}, file {}, from {} s",
                                chunk[i], file[i], from[i]
                            ),
                        ));
                    }
                    out.insert(
                        (c, ep),
                        VideoSpan {
                            chunk_index: chunk[i] as u64,
                            file_index: file[i] as u64,
                            from_timestamp: from[i],
                        },
                    );
                }
            }
        }
    }
    Ok(out)
}

#[cfg(feature = "video")]
type VideoFrames = super::mp4::VideoReader;

/// Without the `video` feature no video feature gets past [`plan`].
#[cfg(not(feature = "video"))]
enum VideoFrames {}

/// The frame of `file` shown at `t` s, through the camera's open reader (reopened when the
/// file changes).
#[cfg(feature = "video")]
fn video_frame(reader: &mut Option<VideoFrames>, file: &Path, t: f64) -> Result<Hwc, LeRobotError> {
    if reader.as_ref().is_none_or(|r| r.path() != file) {
        *reader = Some(VideoFrames::open(file)?);
    }
    let r = reader.as_mut().expect("opened above");
    Ok(r.frame_at(t, VIDEO_TOLERANCE_S)?.clone())
}

#[cfg(not(feature = "video"))]
fn video_frame(reader: &mut Option<VideoFrames>, _: &Path, _: f64) -> Result<Hwc, LeRobotError> {
    match reader {
        Some(r) => match *r {},
        None => Err(LeRobotError::Invalid(super::video::NOT_BUILT.into())),
    }
}

fn row_error(path: &Path, field: &str, row: usize, e: LeRobotError) -> LeRobotError {
    LeRobotError::field(path, field, format!("row {row}: {e}"))
}

/// The CDR encoding of a message the import writes (validated as the recorder validates).
fn encode<M: Message>(m: &M) -> Result<Vec<u8>, LeRobotError> {
    vca_protocol::encode(m).map_err(|e| LeRobotError::Invalid(e.to_string()))
}

fn finish(o: Open, root: &Path, robot: &str) -> Result<PathBuf, LeRobotError> {
    let mut w = o.writer;
    let meta: BTreeMap<String, String> = [
        ("task_name", o.task.clone()),
        (
            "operator_note",
            format!(
                "imported from the LeRobot dataset {} (episode {})",
                root.display(),
                o.episode
            ),
        ),
        ("operator_id", String::new()),
        ("robot", robot.to_owned()),
        ("config_sha256", String::new()),
        ("start_ns", o.start_ns.to_string()),
        ("end_ns", o.last_ns.to_string()),
        ("start_utc", crate::session::utc_compact(o.start_ns)),
        ("end_utc", crate::session::utc_compact(o.last_ns)),
        ("outcome", String::new()),
        ("failure_category", "none".to_owned()),
        ("first_prompt_ns", String::new()),
        ("messages", w.messages().to_string()),
        (
            "protocol_version",
            vca_protocol::PROTOCOL_VERSION.to_string(),
        ),
        ("lerobot_episode_index", o.episode.to_string()),
        ("lerobot_frames", o.frames.to_string()),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_owned(), v))
    .collect();
    w.write_metadata(EPISODE_METADATA, meta)?;
    let part = w.finish()?;
    std::fs::rename(&part, &o.done).map_err(|e| LeRobotError::io(&part, e))?;
    debug_assert_eq!(part, o.part);
    Ok(o.done)
}
