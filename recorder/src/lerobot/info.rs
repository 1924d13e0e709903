//! `meta/info.json`: the dataset's version, rate, file layout and features.
//!
//! [`Info::to_json`] writes what LeRobot 0.4.4's `create_empty_dataset_info` writes (plus the
//! totals and splits it fills in); [`Info::load`] reads one back, checking every field this
//! reader relies on and naming the first one that is missing or unsupported.

use std::collections::BTreeMap;
use std::path::Path;

use serde_json::{Value, json};

use super::{CODEBASE_VERSION, INFO_PATH, LeRobotError};

/// The dtype of a feature (`features.<key>.dtype`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Dtype {
    /// 32-bit float.
    Float32,
    /// 64-bit float.
    Float64,
    /// 64-bit signed integer.
    Int64,
    /// 32-bit signed integer.
    Int32,
    /// Boolean.
    Bool,
    /// An image stored in the parquet file (`{bytes, path}`, PNG or JPEG bytes).
    Image,
    /// A frame of an mp4 file under `videos/`.
    Video,
    /// A string.
    String,
}

impl Dtype {
    /// The spelling in info.json.
    pub fn as_str(self) -> &'static str {
        match self {
            Dtype::Float32 => "float32",
            Dtype::Float64 => "float64",
            Dtype::Int64 => "int64",
            Dtype::Int32 => "int32",
            Dtype::Bool => "bool",
            Dtype::Image => "image",
            Dtype::Video => "video",
            Dtype::String => "string",
        }
    }

    fn parse(s: &str) -> Option<Dtype> {
        Some(match s {
            "float32" => Dtype::Float32,
            "float64" => Dtype::Float64,
            "int64" => Dtype::Int64,
            "int32" => Dtype::Int32,
            "bool" => Dtype::Bool,
            "image" => Dtype::Image,
            "video" => Dtype::Video,
            "string" => Dtype::String,
            _ => return None,
        })
    }
}

/// One feature: dtype, shape (`[n]` for vectors, `[height, width, channels]` for images) and
/// optional per-dimension names.
#[derive(Debug, Clone, PartialEq)]
pub struct Feature {
    /// What each element is.
    pub dtype: Dtype,
    /// Dimensions.
    pub shape: Vec<usize>,
    /// Names of the dimensions (vectors: one per value; images: `height, width, channels`).
    pub names: Option<Vec<String>>,
    /// A video feature's `info` (`video.codec`, `video.pix_fmt`, `video.fps`, ...), as written.
    pub info: Option<Value>,
}

impl Feature {
    /// A float32 vector of `names.len()` values.
    pub fn vector(names: Vec<String>) -> Feature {
        Feature {
            dtype: Dtype::Float32,
            shape: vec![names.len()],
            names: Some(names),
            info: None,
        }
    }

    /// An image of `height x width x channels`.
    pub fn image(height: usize, width: usize, channels: usize) -> Feature {
        Feature {
            dtype: Dtype::Image,
            shape: vec![height, width, channels],
            names: Some(vec!["height".into(), "width".into(), "channels".into()]),
            info: None,
        }
    }

    /// A video feature of `height x width x 3` frames, with its `info`
    /// ([`super::video::feature_info`]).
    pub fn video(height: usize, width: usize, info: Value) -> Feature {
        Feature {
            dtype: Dtype::Video,
            info: Some(info),
            ..Feature::image(height, width, 3)
        }
    }

    /// A scalar of `dtype` (shape `[1]`, no names), as LeRobot's default features.
    pub fn scalar(dtype: Dtype) -> Feature {
        Feature {
            dtype,
            shape: vec![1],
            names: None,
            info: None,
        }
    }

    fn to_json(&self) -> Value {
        let mut v = json!({"dtype": self.dtype.as_str(), "shape": self.shape, "names": self.names});
        if let Some(info) = &self.info {
            v["info"] = info.clone();
        }
        v
    }
}

/// The contents of `meta/info.json` this crate reads and writes.
#[derive(Debug, Clone, PartialEq)]
pub struct Info {
    /// `codebase_version`: always [`CODEBASE_VERSION`] once loaded.
    pub codebase_version: String,
    /// `robot_type` (may be null).
    pub robot_type: Option<String>,
    /// `total_episodes`.
    pub total_episodes: u64,
    /// `total_frames`.
    pub total_frames: u64,
    /// `total_tasks`.
    pub total_tasks: u64,
    /// `chunks_size`: files per `chunk-XXX` folder.
    pub chunks_size: u64,
    /// `data_files_size_in_mb`: a data file is closed once it reaches this size.
    pub data_files_size_in_mb: u64,
    /// `video_files_size_in_mb`.
    pub video_files_size_in_mb: u64,
    /// `fps`: frames per second (the policy rate), Hz.
    pub fps: u32,
    /// `splits`, e.g. `train: "0:N"`.
    pub splits: BTreeMap<String, String>,
    /// `data_path`: template with `{chunk_index:03d}` and `{file_index:03d}`.
    pub data_path: String,
    /// `video_path` (null without video features).
    pub video_path: Option<String>,
    /// `features`, by key.
    pub features: BTreeMap<String, Feature>,
}

/// Formats `template` (`data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet`) for a
/// chunk and file: the two placeholders LeRobot's templates use, zero-padded to 3 digits.
pub fn format_path(template: &str, chunk_index: u64, file_index: u64) -> String {
    template
        .replace("{chunk_index:03d}", &format!("{chunk_index:03}"))
        .replace("{file_index:03d}", &format!("{file_index:03}"))
}

impl Info {
    /// The JSON document (as LeRobot writes it).
    pub fn to_json(&self) -> Value {
        let features: serde_json::Map<String, Value> = self
            .features
            .iter()
            .map(|(k, f)| (k.clone(), f.to_json()))
            .collect();
        json!({
            "codebase_version": self.codebase_version,
            "robot_type": self.robot_type,
            "total_episodes": self.total_episodes,
            "total_frames": self.total_frames,
            "total_tasks": self.total_tasks,
            "chunks_size": self.chunks_size,
            "data_files_size_in_mb": self.data_files_size_in_mb,
            "video_files_size_in_mb": self.video_files_size_in_mb,
            "fps": self.fps,
            "splits": self.splits,
            "data_path": self.data_path,
            "video_path": self.video_path,
            "features": features,
        })
    }

    /// Writes `<root>/meta/info.json`.
    pub fn save(&self, root: &Path) -> Result<(), LeRobotError> {
        let path = root.join(INFO_PATH);
        let text = serde_json::to_string_pretty(&self.to_json())
            .map_err(|e| LeRobotError::Invalid(e.to_string()))?;
        std::fs::write(&path, text).map_err(|e| LeRobotError::io(&path, e))
    }

    /// Reads and checks `<root>/meta/info.json`.
    pub fn load(root: &Path) -> Result<Info, LeRobotError> {
        let path = root.join(INFO_PATH);
        let text = std::fs::read_to_string(&path).map_err(|e| LeRobotError::io(&path, e))?;
        Info::parse(&path, &text)
    }

    /// Parses and checks the text of an info.json (`path` names it in errors).
    pub fn parse(path: &Path, text: &str) -> Result<Info, LeRobotError> {
        let bad = |field: &str, message: String| LeRobotError::field(path, field, message);
        let doc: Value =
            serde_json::from_str(text).map_err(|e| bad("(document)", e.to_string()))?;
        let top = doc
            .as_object()
            .ok_or_else(|| bad("(document)", "not a JSON object".into()))?;
        let get = |field: &str| top.get(field).filter(|v| !v.is_null());
        let string = |field: &str| -> Result<String, LeRobotError> {
            match get(field) {
                Some(Value::String(s)) => Ok(s.clone()),
                Some(v) => Err(bad(field, format!("expected a string, found {v}"))),
                None => Err(bad(field, "missing".into())),
            }
        };
        let uint = |field: &str, default: Option<u64>| -> Result<u64, LeRobotError> {
            match get(field) {
                Some(v) => v.as_u64().ok_or_else(|| {
                    bad(field, format!("expected a non-negative integer, found {v}"))
                }),
                None => default.ok_or_else(|| bad(field, "missing".into())),
            }
        };
        let codebase_version = string("codebase_version")?;
        if codebase_version != CODEBASE_VERSION {
            return Err(bad(
                "codebase_version",
                format!(
                    "{codebase_version} is not supported (only {CODEBASE_VERSION}; convert older \
                     datasets with lerobot's convert_dataset_v21_to_v30 first)"
                ),
            ));
        }
        let fps = uint("fps", None)?;
        if fps == 0 || fps > 10_000 {
            return Err(bad("fps", format!("{fps} Hz is out of range (1..=10000)")));
        }
        let data_path = string("data_path")?;
        for placeholder in ["{chunk_index:03d}", "{file_index:03d}"] {
            if !data_path.contains(placeholder) {
                return Err(bad(
                    "data_path",
                    format!("template {data_path:?} lacks {placeholder}"),
                ));
            }
        }
        let video_path = match get("video_path") {
            Some(Value::String(s)) => Some(s.clone()),
            Some(v) => return Err(bad("video_path", format!("expected a string, found {v}"))),
            None => None,
        };
        let robot_type = match get("robot_type") {
            Some(Value::String(s)) => Some(s.clone()),
            Some(v) => return Err(bad("robot_type", format!("expected a string, found {v}"))),
            None => None,
        };
        let splits = match get("splits") {
            Some(Value::Object(m)) => m
                .iter()
                .map(|(k, v)| match v {
                    Value::String(s) => Ok((k.clone(), s.clone())),
                    v => Err(bad(
                        &format!("splits.{k}"),
                        format!("expected a string, found {v}"),
                    )),
                })
                .collect::<Result<_, _>>()?,
            Some(v) => return Err(bad("splits", format!("expected an object, found {v}"))),
            None => BTreeMap::new(),
        };
        let features_json = match get("features") {
            Some(Value::Object(m)) => m,
            Some(v) => return Err(bad("features", format!("expected an object, found {v}"))),
            None => return Err(bad("features", "missing".into())),
        };
        let mut features = BTreeMap::new();
        for (key, f) in features_json {
            let field = |sub: &str| format!("features.{key}.{sub}");
            let obj = f
                .as_object()
                .ok_or_else(|| bad(&format!("features.{key}"), "expected an object".into()))?;
            let dtype = match obj.get("dtype") {
                Some(Value::String(s)) => Dtype::parse(s).ok_or_else(|| {
                    bad(
                        &field("dtype"),
                        format!(
                            "{s:?} is not supported (float32, float64, int64, int32, bool, \
                             image, video, string)"
                        ),
                    )
                })?,
                Some(v) => {
                    return Err(bad(
                        &field("dtype"),
                        format!("expected a string, found {v}"),
                    ));
                }
                None => return Err(bad(&field("dtype"), "missing".into())),
            };
            let shape = match obj.get("shape") {
                Some(Value::Array(a)) => a
                    .iter()
                    .map(|d| {
                        d.as_u64().map(|d| d as usize).ok_or_else(|| {
                            bad(
                                &field("shape"),
                                format!("expected non-negative integers, found {d}"),
                            )
                        })
                    })
                    .collect::<Result<Vec<usize>, _>>()?,
                Some(v) => return Err(bad(&field("shape"), format!("expected a list, found {v}"))),
                None => return Err(bad(&field("shape"), "missing".into())),
            };
            let names = match obj.get("names") {
                Some(Value::Array(a)) => Some(
                    a.iter()
                        .map(|n| {
                            n.as_str()
                                .map(str::to_owned)
                                .unwrap_or_else(|| n.to_string())
                        })
                        .collect(),
                ),
                // LeRobot also writes `{"motors": [...]}` style names: keep the first list.
                Some(Value::Object(m)) => m.values().find_map(|v| {
                    v.as_array().map(|a| {
                        a.iter()
                            .map(|n| {
                                n.as_str()
                                    .map(str::to_owned)
                                    .unwrap_or_else(|| n.to_string())
                            })
                            .collect()
                    })
                }),
                _ => None,
            };
            features.insert(
                key.clone(),
                Feature {
                    dtype,
                    shape,
                    names,
                    info: obj.get("info").filter(|i| i.is_object()).cloned(),
                },
            );
        }
        for key in [
            "index",
            "episode_index",
            "frame_index",
            "timestamp",
            "task_index",
        ] {
            if !features.contains_key(key) {
                return Err(bad(&format!("features.{key}"), "missing".into()));
            }
        }
        Ok(Info {
            codebase_version,
            robot_type,
            total_episodes: uint("total_episodes", None)?,
            total_frames: uint("total_frames", None)?,
            total_tasks: uint("total_tasks", Some(0))?,
            chunks_size: uint("chunks_size", Some(super::DEFAULT_CHUNKS_SIZE))?,
            data_files_size_in_mb: uint(
                "data_files_size_in_mb",
                Some(super::DEFAULT_DATA_FILE_SIZE_IN_MB),
            )?,
            video_files_size_in_mb: uint("video_files_size_in_mb", Some(200))?,
            fps: fps as u32,
            splits,
            data_path,
            video_path,
            features,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> Info {
        let mut features = BTreeMap::new();
        features.insert(
            "observation.state".into(),
            Feature::vector(vec!["a".into()]),
        );
        features.insert("observation.images.head".into(), Feature::image(4, 6, 3));
        for (k, d) in [
            ("timestamp", Dtype::Float32),
            ("frame_index", Dtype::Int64),
            ("episode_index", Dtype::Int64),
            ("index", Dtype::Int64),
            ("task_index", Dtype::Int64),
        ] {
            features.insert(k.into(), Feature::scalar(d));
        }
        Info {
            codebase_version: CODEBASE_VERSION.into(),
            robot_type: Some("vca".into()),
            total_episodes: 2,
            total_frames: 10,
            total_tasks: 1,
            chunks_size: 1000,
            data_files_size_in_mb: 100,
            video_files_size_in_mb: 200,
            fps: 50,
            splits: BTreeMap::from([("train".into(), "0:2".into())]),
            data_path: super::super::DEFAULT_DATA_PATH.into(),
            video_path: None,
            features,
        }
    }

    #[test]
    fn round_trip_and_path_templates() {
        let info = sample();
        let text = info.to_json().to_string();
        assert_eq!(Info::parse(Path::new("i.json"), &text).unwrap(), info);
        assert_eq!(
            format_path(&info.data_path, 1, 23),
            "data/chunk-001/file-023.parquet"
        );
    }

    fn error_of(edit: impl Fn(&mut Value)) -> String {
        let mut doc = sample().to_json();
        edit(&mut doc);
        Info::parse(Path::new("meta/info.json"), &doc.to_string())
            .unwrap_err()
            .to_string()
    }

    #[test]
    fn bad_fields_are_named() {
        let e = error_of(|d| d["codebase_version"] = json!("v2.1"));
        assert!(
            e.contains("meta/info.json: field `codebase_version`: v2.1"),
            "{e}"
        );
        let e = error_of(|d| d["fps"] = json!("fast"));
        assert!(e.contains("field `fps`"), "{e}");
        let e = error_of(|d| {
            d["features"]["observation.state"]["dtype"] = json!("complex64");
        });
        assert!(
            e.contains("field `features.observation.state.dtype`"),
            "{e}"
        );
        let e = error_of(|d| d["features"]["observation.state"]["shape"] = json!([-1]));
        assert!(
            e.contains("field `features.observation.state.shape`"),
            "{e}"
        );
        let e = error_of(|d| {
            d.as_object_mut().unwrap().remove("data_path");
        });
        assert!(e.contains("field `data_path`: missing"), "{e}");
        let e = error_of(|d| {
            d["features"].as_object_mut().unwrap().remove("frame_index");
        });
        assert!(e.contains("field `features.frame_index`: missing"), "{e}");
    }
}
