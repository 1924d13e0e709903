//! The `[ml]` section of the robot config, and the parts of the rest of the file the worker
//! checks its models against (`[[camera]]`, `[[arm]]`, `[rates] policy_hz`), and `[policy]
//! targets`.

use std::path::{Path, PathBuf};

use serde::Deserialize;
use vca_robot::targets::TargetMode;

/// Why the worker's configuration cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum MlConfigError {
    /// The file cannot be read.
    #[error("reading {path}: {source}")]
    Read {
        /// The config file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The file is not valid TOML or a field has the wrong type.
    #[error("parsing {path}: {source}")]
    Parse {
        /// The config file.
        path: PathBuf,
        /// The parser's message.
        source: Box<toml::de::Error>,
    },
    /// A value is out of range.
    #[error("{path}: {message}")]
    Invalid {
        /// The config file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
}

/// The `[ml]` section (every field optional).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MlSection {
    /// Tracker weights (`model.safetensors` as `convert-tracker-checkpoint` writes them),
    /// relative to the config file.
    #[serde(default)]
    pub tracker_checkpoint: Option<PathBuf>,
    /// Tracker architecture by name (`TrackerConfig::by_name`), default `efficienttam_ti_512x512`.
    #[serde(default = "default_tracker_config")]
    pub tracker_config: String,
    /// Policy checkpoint directory (config.json, model.safetensors, stats.json), relative to
    /// the config file.
    #[serde(default)]
    pub policy_checkpoint: Option<PathBuf>,
    /// `auto`, `cpu`, `cuda`, `cuda:N`.
    #[serde(default = "default_device")]
    pub device: String,
    /// Precision of both models: `f32`, `f16` (`autocast-f16` too) or `bf16`
    /// (`service::precision` says what runs where). Unset: f32 for the tracker, the
    /// checkpoint's for the policy.
    #[serde(default)]
    pub precision: Option<String>,
    /// Camera the tracker follows (default `head`).
    #[serde(default = "default_tracker_camera")]
    pub tracker_camera: String,
    /// Number of tracker classes (1..=16, default 4).
    #[serde(default = "default_classes")]
    pub classes: usize,
    /// Most policy steps per second (default `[rates] policy_hz`, else 10).
    #[serde(default)]
    pub policy_rate_hz: Option<f64>,
    /// Serve the policy with its inference rewrites (batch norm folded into the convolutions,
    /// channels-last convolutions; equal to the plain network within float rounding). On by
    /// default; `false` serves the network as trained (`vca-ml --no-inference-rewrites`).
    #[serde(default = "default_inference_rewrites")]
    pub inference_rewrites: bool,
    /// A LeRobot ACT policy's `observation.state`: `joints` (the measured joint positions and
    /// grippers, 7 per arm; default) or `proprio` (the 29 proprio features); see
    /// `service::served`.
    #[serde(default)]
    pub lerobot_state: super::served::LerobotState,
}

fn default_tracker_config() -> String {
    "efficienttam_ti_512x512".into()
}
fn default_device() -> String {
    "auto".into()
}
fn default_tracker_camera() -> String {
    "head".into()
}
fn default_classes() -> usize {
    4
}
fn default_inference_rewrites() -> bool {
    true
}

impl Default for MlSection {
    fn default() -> Self {
        MlSection {
            tracker_checkpoint: None,
            tracker_config: default_tracker_config(),
            policy_checkpoint: None,
            device: default_device(),
            precision: None,
            tracker_camera: default_tracker_camera(),
            classes: default_classes(),
            policy_rate_hz: None,
            inference_rewrites: default_inference_rewrites(),
            lerobot_state: Default::default(),
        }
    }
}

/// One `[[camera]]` of the robot config, as far as the worker needs it.
#[derive(Debug, Clone, PartialEq, Eq, Deserialize)]
pub struct RobotCamera {
    /// Name (topic `vca/{robot}/camera/{name}`).
    pub name: String,
    /// Columns, pixels.
    pub width: u32,
    /// Rows, pixels.
    pub height: u32,
}

#[derive(Debug, Deserialize)]
struct Rates {
    policy_hz: Option<f64>,
}

/// `[policy]`, as far as the worker reads it (rt-core checks the rest).
#[derive(Debug, Deserialize)]
struct Policy {
    #[serde(default)]
    targets: TargetMode,
}

#[derive(Debug, Deserialize)]
struct File {
    #[serde(default)]
    ml: Option<MlSection>,
    #[serde(default)]
    camera: Vec<RobotCamera>,
    #[serde(default)]
    arm: Vec<toml::Value>,
    #[serde(default)]
    rates: Option<Rates>,
    #[serde(default)]
    policy: Option<Policy>,
}

/// What the worker reads from the robot config.
#[derive(Debug, Clone, PartialEq)]
pub struct MlConfig {
    /// The `[ml]` section, paths made absolute (relative to the config file).
    pub ml: MlSection,
    /// The robot's cameras.
    pub cameras: Vec<RobotCamera>,
    /// Number of `[[arm]]` tables (0 when the file has none: dimensions are then not checked).
    pub arms: usize,
    /// Policy steps per second at most, Hz (> 0).
    pub policy_rate_hz: f64,
    /// `[policy] targets`: which prompted class drives the policy.
    pub targets: TargetMode,
}

impl MlConfig {
    /// Reads the config file at `path`.
    pub fn load(path: &Path) -> Result<MlConfig, MlConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| MlConfigError::Read {
            path: path.to_owned(),
            source,
        })?;
        Self::parse(&text, path)
    }

    /// Parses `text`, the contents of the file at `path` (relative paths resolve against its
    /// folder).
    pub fn parse(text: &str, path: &Path) -> Result<MlConfig, MlConfigError> {
        let file: File = toml::from_str(text).map_err(|e| MlConfigError::Parse {
            path: path.to_owned(),
            source: Box::new(e),
        })?;
        let base = path.parent().unwrap_or(Path::new("."));
        let mut ml = file.ml.unwrap_or_default();
        ml.tracker_checkpoint = ml.tracker_checkpoint.map(|p| base.join(p));
        ml.policy_checkpoint = ml.policy_checkpoint.map(|p| base.join(p));
        let invalid = |message: String| MlConfigError::Invalid {
            path: path.to_owned(),
            message,
        };
        if ml.classes == 0 || ml.classes > usize::from(vca_protocol::msg::MAX_CLASSES) {
            return Err(invalid(format!(
                "[ml] classes = {} is not in 1..=16",
                ml.classes
            )));
        }
        let policy_rate_hz = ml
            .policy_rate_hz
            .or(file.rates.and_then(|r| r.policy_hz))
            .unwrap_or(10.0);
        if !(policy_rate_hz.is_finite() && policy_rate_hz > 0.0) {
            return Err(invalid(format!(
                "policy rate {policy_rate_hz} Hz is not positive"
            )));
        }
        Ok(MlConfig {
            ml,
            cameras: file.camera,
            arms: file.arm.len(),
            policy_rate_hz,
            targets: file.policy.map(|p| p.targets).unwrap_or_default(),
        })
    }

    /// The camera named `name`, if the robot has it.
    pub fn camera(&self, name: &str) -> Option<&RobotCamera> {
        self.cameras.iter().find(|c| c.name == name)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_and_relative_paths() {
        let c = MlConfig::parse(
            "[ml]\npolicy_checkpoint = \"ckpt\"\n[rates]\npolicy_hz = 50\n\
             [[camera]]\nname = \"head\"\nwidth = 64\nheight = 48\n",
            Path::new("/etc/vca/robot.toml"),
        )
        .unwrap();
        assert_eq!(
            c.ml.policy_checkpoint.as_deref(),
            Some(Path::new("/etc/vca/ckpt"))
        );
        assert_eq!(c.ml.tracker_camera, "head");
        assert_eq!(c.policy_rate_hz, 50.0);
        assert_eq!(c.camera("head").unwrap().height, 48);
        assert_eq!(c.arms, 0);
        assert_eq!(c.targets, TargetMode::Last);
        // `[policy] targets` is read, the rest of `[policy]` left to rt-core.
        let c = MlConfig::parse(
            "[policy]\ntargets = \"queue\"\naggregator = \"latest\"\n",
            Path::new("/etc/vca/robot.toml"),
        )
        .unwrap();
        assert_eq!(c.targets, TargetMode::Queue);
    }

    #[test]
    fn rejects_bad_class_count_and_unknown_keys() {
        let p = Path::new("r.toml");
        assert!(MlConfig::parse("[ml]\nclasses = 0\n", p).is_err());
        assert!(MlConfig::parse("[ml]\nclases = 2\n", p).is_err());
    }
}
