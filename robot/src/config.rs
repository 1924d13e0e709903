//! The robot config rt-core reads from the shared `robot.toml`: arms, joints and their drives,
//! grippers, CAN buses, rates, the policy's action space, ensembling, watchdogs, cameras, and the
//! URDF the kinematics come from. Everything is checked once, at start-up: a config that is
//! inconsistent is refused with a message naming the file and the field
//! (`arm[0].joint[2].velocity_max`), before any drive is touched.
//!
//! Units: positions rad (grippers: the normalised opening in [0, 1]), velocities rad/s,
//! accelerations rad/s², lengths m, angles of poses rad (roll-pitch-yaw, applied as in URDF),
//! times ms, rates Hz, bit rates bit/s. Not real-time: allocates freely.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use serde::Deserialize;
use vca_hw_drivers::can::{CanFrame, Stuffing, classic_frame_bits};
use vca_protocol::Keys;
use vca_protocol::msg::ActionSpace;

pub use crate::settings::{SafetySettings, TeleopSettings};

/// A config that cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The config or a file it names cannot be read.
    #[error("cannot read {}: {source}", path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// Not valid TOML, or a key of the wrong type or missing (the message has line and column).
    #[error("config {file}: {message}")]
    Parse {
        /// The config file.
        file: String,
        /// The parser's message.
        message: String,
    },
    /// A value that cannot work, with the dotted path of its field.
    #[error("config {file}: field `{field}`: {message}")]
    Invalid {
        /// The config file.
        file: String,
        /// Dotted path, e.g. `arm[1].joint[0].node_id`.
        field: String,
        /// What is wrong.
        message: String,
    },
}

/// Bits per servo cycle and load of one CAN bus, as the PDO mapping implies.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BusLoadEstimate {
    /// Frames per servo cycle: SYNC, one RPDO per node, two TPDOs per node.
    pub frames_per_cycle: u32,
    /// Bits per cycle with worst-case bit stuffing.
    pub bits_per_cycle: u32,
    /// `bits_per_cycle * servo_hz / bitrate`, percent.
    pub load_percent: f64,
}

/// Payload bytes of the cyclic PDOs (docs/design.md): RPDO1 controlword (2) + target position (4);
/// TPDO1 statusword (2) + position actual (4); TPDO2 velocity actual (4) + torque actual (2).
pub const CYCLIC_PDO_BYTES: [usize; 3] = [6, 6, 6];

/// Worst-case bus load of `nodes` CiA 402 drives on one bus at `servo_hz`, `bitrate` bit/s.
pub fn bus_load(nodes: u32, servo_hz: f64, bitrate: u32) -> BusLoadEstimate {
    let bits = |len: usize| {
        let frame = CanFrame::standard(0x7FF, &[0xFF; 8][..len]).expect("a classic frame");
        classic_frame_bits(&frame, Stuffing::WorstCase)
    };
    let sync = bits(0);
    let per_node: u32 = CYCLIC_PDO_BYTES.iter().map(|&n| bits(n)).sum();
    let bits_per_cycle = sync + nodes * per_node;
    BusLoadEstimate {
        frames_per_cycle: 1 + 3 * nodes,
        bits_per_cycle,
        load_percent: f64::from(bits_per_cycle) * servo_hz / f64::from(bitrate) * 100.0,
    }
}

/// A pose: translation (m) and roll-pitch-yaw (rad), as URDF origins write them.
#[derive(Debug, Clone, Copy, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Pose {
    /// Translation, m.
    #[serde(default)]
    pub xyz: [f64; 3],
    /// Roll, pitch, yaw, rad (fixed axes x, y, z).
    #[serde(default)]
    pub rpy: [f64; 3],
}

/// One joint and its servo drive.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JointConfig {
    /// The URDF joint this drive moves.
    pub name: String,
    /// CANopen node id on the arm's bus, 1..=127.
    pub node_id: u8,
    /// Encoder counts per motor revolution.
    pub counts_per_rev: u32,
    /// Motor revolutions per joint revolution.
    pub gear_ratio: f64,
    /// +1 or -1: the drive's positive direction against the URDF axis.
    #[serde(default = "one")]
    pub sign: i8,
    /// Joint angle (rad) at drive position 0.
    #[serde(default)]
    pub offset: f64,
    /// Lowest allowed position, rad.
    pub position_min: f64,
    /// Highest allowed position, rad.
    pub position_max: f64,
    /// Largest speed, rad/s.
    pub velocity_max: f64,
    /// Largest acceleration (and deceleration), rad/s².
    pub acceleration_max: f64,
}

fn one() -> i8 {
    1
}

/// A position-controlled gripper drive, commanded by its opening in [0, 1] (0 closed, 1 open).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GripperConfig {
    /// CANopen node id on the arm's bus, 1..=127.
    pub node_id: u8,
    /// Drive position (counts) when fully open (opening 1).
    pub counts_open: i32,
    /// Drive position (counts) when fully closed (opening 0).
    pub counts_closed: i32,
    /// Largest opening speed, 1/s (full strokes per second).
    pub velocity_max: f64,
    /// Largest gripping torque, per mille of the drive's rated torque (0x6072).
    pub torque_max_permille: u16,
}

/// One arm.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ArmConfig {
    /// Arm name (`left`, `right`), prefix of its joint names in topics.
    pub name: String,
    /// Name of the CAN bus ([`CanBusConfig::name`]) its drives are on.
    pub bus: String,
    /// URDF link the arm's chain starts at.
    pub base_link: String,
    /// URDF link of the end effector (the tool frame the proprio and EE actions refer to).
    pub tip_link: String,
    /// The joints from base to tip, in chain order.
    pub joint: Vec<JointConfig>,
    /// The gripper.
    pub gripper: GripperConfig,
    /// Home pose: one angle per joint (rad), then the gripper opening.
    pub home: Vec<f64>,
}

/// One CAN bus (one per arm).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CanBusConfig {
    /// Name arms refer to.
    pub name: String,
    /// Interface: `can0` (SocketCAN), or `udp:<hub host:port>` for the virtual bus.
    pub interface: String,
    /// Bit rate, bit/s.
    #[serde(default = "default_bitrate")]
    pub bitrate: u32,
    /// Largest bus load the validator accepts, percent.
    #[serde(default = "default_max_load")]
    pub max_load_percent: f64,
}

fn default_bitrate() -> u32 {
    1_000_000
}
fn default_max_load() -> f64 {
    70.0
}

/// Loop rates.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Rates {
    /// Servo loop, Hz (default 250).
    #[serde(default = "default_servo")]
    pub servo_hz: u32,
    /// Policy ticks (actions inside a chunk), Hz (default 50). Must divide `servo_hz`.
    #[serde(default = "default_policy")]
    pub policy_hz: u32,
}

fn default_servo() -> u32 {
    250
}
fn default_policy() -> u32 {
    50
}

impl Default for Rates {
    fn default() -> Self {
        Rates {
            servo_hz: default_servo(),
            policy_hz: default_policy(),
        }
    }
}

/// How chunks become commands.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PolicyConfig {
    /// `joint_positions` (default) or `end_effector_pose`.
    #[serde(default, with = "action_space")]
    pub action_space: ActionSpace,
    /// Temporal ensembling coefficient m (weights exp(-m k), k = 0 the oldest chunk), at
    /// least [`MIN_ENSEMBLING_COEFFICIENT`]: m > 0 favours the older chunks (ACT: 0.01), 0 is a
    /// plain mean, m < 0 favours the newest (faster to take in what the cameras show now).
    #[serde(default = "default_m")]
    pub ensembling_coefficient: f64,
    /// How the stored chunks become one target per policy tick (default: ACT's temporal
    /// ensembling).
    #[serde(default)]
    pub aggregator: AggregatorKind,
    /// `rtc-blend`: each new chunk's frozen prefix, ms from its `t_obs` (the inference delay it
    /// is expected to arrive after): the previous plan executes there. A multiple of the policy
    /// period.
    #[serde(default = "default_rtc_delay_ms")]
    pub rtc_delay_ms: u32,
    /// `rtc-blend`: how long, after the frozen prefix, the new chunk's weight rises linearly
    /// from the previous plan to itself, ms. A multiple of the policy period.
    #[serde(default = "default_rtc_horizon_ms")]
    pub rtc_horizon_ms: u32,
    /// Which prompted class drives the policy: `last` (default: the last clicked) or `queue`
    /// (the clicked classes in click order, each until it is done; [`crate::targets`]).
    #[serde(default)]
    pub targets: crate::targets::TargetMode,
}

/// How rt-core turns the stored action chunks into one target per policy tick.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum AggregatorKind {
    /// ACT's temporal ensembling: a weighted mean of every stored chunk's action for the
    /// tick, weights `exp(-m k)` (`ensembling_coefficient`).
    #[default]
    TemporalEnsembling,
    /// The newest chunk that covers the tick, alone.
    Latest,
    /// Real-time-chunking-style: each newer chunk laid over the plan before it after a frozen
    /// prefix (`rtc_delay_ms`), blended in over `rtc_horizon_ms`.
    RtcBlend,
}

impl AggregatorKind {
    /// The name used in the config.
    pub fn name(self) -> &'static str {
        match self {
            AggregatorKind::TemporalEnsembling => "temporal-ensembling",
            AggregatorKind::Latest => "latest",
            AggregatorKind::RtcBlend => "rtc-blend",
        }
    }
}

impl std::str::FromStr for AggregatorKind {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        [
            AggregatorKind::TemporalEnsembling,
            AggregatorKind::Latest,
            AggregatorKind::RtcBlend,
        ]
        .into_iter()
        .find(|k| k.name() == s)
        .ok_or_else(|| {
            format!("unknown aggregator {s:?}: use temporal-ensembling, latest or rtc-blend")
        })
    }
}

impl std::fmt::Display for AggregatorKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// The lowest ensembling coefficient: at -1 the newest chunk already weighs e times the one
/// before it, and the weights of a 100-chunk ensemble stay far inside f64.
pub const MIN_ENSEMBLING_COEFFICIENT: f64 = -1.0;

fn default_m() -> f64 {
    0.01
}

fn default_rtc_delay_ms() -> u32 {
    100
}

fn default_rtc_horizon_ms() -> u32 {
    200
}

/// The longest frozen prefix or blend of `rtc-blend`, ms (longer than any chunk rt-core stores).
pub const MAX_RTC_MS: u32 = 10_000;

impl Default for PolicyConfig {
    fn default() -> Self {
        PolicyConfig {
            action_space: ActionSpace::JointPositions,
            ensembling_coefficient: default_m(),
            aggregator: AggregatorKind::default(),
            rtc_delay_ms: default_rtc_delay_ms(),
            rtc_horizon_ms: default_rtc_horizon_ms(),
            targets: Default::default(),
        }
    }
}

mod action_space {
    use serde::{Deserialize, Deserializer};
    use vca_protocol::msg::ActionSpace;

    pub(super) fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<ActionSpace, D::Error> {
        match String::deserialize(d)?.as_str() {
            "joint_positions" => Ok(ActionSpace::JointPositions),
            "end_effector_pose" => Ok(ActionSpace::EndEffectorPose),
            other => Err(serde::de::Error::custom(format!(
                "unknown action space {other:?}: use joint_positions or end_effector_pose"
            ))),
        }
    }
}

/// Watchdog timeouts, ms.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Watchdogs {
    /// No feedback from a drive for this long: fault (default 20 ms, five cycles at 250 Hz).
    #[serde(default = "d20")]
    pub drive_feedback_ms: u32,
    /// No heartbeat from a drive for this long: drive lost (default 100 ms).
    #[serde(default = "d100")]
    pub drive_heartbeat_ms: u32,
    /// No ml-worker health report for this long: finish the chunks, then hold (default 2000).
    #[serde(default = "d2000")]
    pub worker_heartbeat_ms: u32,
    /// No operator console heartbeat for this long: hold (default 1000).
    #[serde(default = "d1000")]
    pub operator_heartbeat_ms: u32,
    /// Chunks older than this (since their `t_obs`) are rejected as stale (default 2500).
    #[serde(default = "d2500")]
    pub chunk_max_age_ms: u32,
}

fn d20() -> u32 {
    20
}
fn d100() -> u32 {
    100
}
fn d1000() -> u32 {
    1000
}
fn d2000() -> u32 {
    2000
}
fn d2500() -> u32 {
    2500
}

impl Default for Watchdogs {
    fn default() -> Self {
        Watchdogs {
            drive_feedback_ms: d20(),
            drive_heartbeat_ms: d100(),
            worker_heartbeat_ms: d2000(),
            operator_heartbeat_ms: d1000(),
            chunk_max_age_ms: d2500(),
        }
    }
}

/// A pinhole camera.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraConfig {
    /// Name (`head`, `wrist_left`, ...): its topic is `vca/{robot}/camera/{name}`.
    pub name: String,
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// Focal lengths and principal point, pixels: fx, fy, cx, cy.
    pub intrinsics: [f64; 4],
    /// URDF link the camera is mounted on (`world` for a fixed head camera).
    pub parent_link: String,
    /// Pose of the camera frame (x right, y down, z forward) in the parent link.
    #[serde(default)]
    pub pose: Pose,
}

#[derive(Debug, Deserialize)]
struct RobotSection {
    name: String,
    urdf: PathBuf,
}

#[derive(Debug, Deserialize)]
struct File {
    robot: RobotSection,
    #[serde(default)]
    rates: Rates,
    #[serde(default)]
    policy: PolicyConfig,
    #[serde(default)]
    watchdogs: Watchdogs,
    #[serde(default)]
    can_bus: Vec<CanBusConfig>,
    #[serde(default)]
    arm: Vec<ArmConfig>,
    #[serde(default)]
    camera: Vec<CameraConfig>,
    #[serde(default)]
    safety: SafetySettings,
    #[serde(default)]
    teleop: TeleopSettings,
}

/// The checked robot config.
#[derive(Debug, Clone)]
pub struct RobotConfig {
    /// Topics of the robot named in `[robot] name`.
    pub keys: Keys,
    /// The URDF, resolved against the config file's folder.
    pub urdf_path: PathBuf,
    /// The parsed URDF.
    pub urdf: urdf_rs::Robot,
    /// Loop rates.
    pub rates: Rates,
    /// Action space and ensembling.
    pub policy: PolicyConfig,
    /// Watchdog timeouts.
    pub watchdogs: Watchdogs,
    /// CAN buses.
    pub buses: Vec<CanBusConfig>,
    /// Arms (one or two).
    pub arms: Vec<ArmConfig>,
    /// Cameras.
    pub cameras: Vec<CameraConfig>,
    /// Contact threshold, workspace and table, arm distance (`[safety]`).
    pub safety: SafetySettings,
    /// Teleoperation (`[teleop]`).
    pub teleop: TeleopSettings,
}

impl RobotConfig {
    /// Reads and checks the config at `path` and the URDF it names.
    pub fn load(path: &Path) -> Result<RobotConfig, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            path: path.to_owned(),
            source,
        })?;
        Self::parse(&text, path)
    }

    /// Parses and checks config text as if read from `path` (relative file names in it are
    /// resolved against `path`'s folder).
    pub fn parse(text: &str, path: &Path) -> Result<RobotConfig, ConfigError> {
        let file_name = path.display().to_string();
        let file: File = toml::from_str(text).map_err(|e| ConfigError::Parse {
            file: file_name.clone(),
            message: e.to_string(),
        })?;
        let invalid = |field: String, message: String| ConfigError::Invalid {
            file: file_name.clone(),
            field,
            message,
        };
        let keys =
            Keys::new(&file.robot.name).map_err(|e| invalid("robot.name".into(), e.to_string()))?;
        let urdf_path = path
            .parent()
            .unwrap_or(Path::new("."))
            .join(&file.robot.urdf);
        let urdf_text =
            std::fs::read_to_string(&urdf_path).map_err(|source| ConfigError::Read {
                path: urdf_path.clone(),
                source,
            })?;
        let urdf = urdf_rs::read_from_string(&urdf_text)
            .map_err(|e| invalid("robot.urdf".into(), format!("{}: {e}", urdf_path.display())))?;
        let mut teleop = file.teleop;
        let dir = path.parent().unwrap_or(Path::new("."));
        for m in &mut teleop.masters {
            *m = dir.join(&*m);
        }
        let cfg = RobotConfig {
            keys,
            urdf_path,
            urdf,
            rates: file.rates,
            policy: file.policy,
            watchdogs: file.watchdogs,
            buses: file.can_bus,
            arms: file.arm,
            cameras: file.camera,
            safety: file.safety,
            teleop,
        };
        cfg.check()
            .map_err(|(field, message)| invalid(field, message))?;
        Ok(cfg)
    }

    /// Servo ticks per policy tick.
    pub fn substeps(&self) -> u32 {
        self.rates.servo_hz / self.rates.policy_hz
    }

    /// Values per action in the configured action space (all arms).
    pub fn action_dim(&self) -> usize {
        self.arms
            .iter()
            .map(|a| self.policy.action_space.dim_per_arm(a.joint.len()))
            .sum()
    }

    /// The estimated load of bus `name` (worst-case stuffing) at the servo rate.
    pub fn bus_load(&self, name: &str) -> Option<BusLoadEstimate> {
        let bus = self.buses.iter().find(|b| b.name == name)?;
        let nodes: u32 = self
            .arms
            .iter()
            .filter(|a| a.bus == name)
            .map(|a| a.joint.len() as u32 + 1)
            .sum();
        Some(bus_load(nodes, f64::from(self.rates.servo_hz), bus.bitrate))
    }

    /// The URDF joints on the chain from `base` to `tip`, in order (fixed joints included).
    pub fn chain(&self, base: &str, tip: &str) -> Option<Vec<&urdf_rs::Joint>> {
        let mut chain = Vec::new();
        let mut link = tip;
        while link != base {
            let joint = self.urdf.joints.iter().find(|j| j.child.link == link)?;
            chain.push(joint);
            link = &joint.parent.link;
        }
        chain.reverse();
        Some(chain)
    }

    fn check(&self) -> Result<(), (String, String)> {
        let err = |field: String, message: String| Err((field, message));
        let r = self.rates;
        if r.servo_hz == 0 || r.policy_hz == 0 || r.servo_hz % r.policy_hz != 0 {
            return err(
                "rates.policy_hz".into(),
                format!(
                    "{} Hz must be positive and divide rates.servo_hz = {} Hz",
                    r.policy_hz, r.servo_hz
                ),
            );
        }
        if r.servo_hz > 8000 {
            return err(
                "rates.servo_hz".into(),
                format!("{} Hz is above 8 kHz", r.servo_hz),
            );
        }
        let m = self.policy.ensembling_coefficient;
        if !(m.is_finite() && m >= MIN_ENSEMBLING_COEFFICIENT) {
            return err(
                "policy.ensembling_coefficient".into(),
                format!("{m} must be finite and >= {MIN_ENSEMBLING_COEFFICIENT}"),
            );
        }
        let period_ms = 1000 / r.policy_hz.max(1);
        for (name, v) in [
            ("rtc_delay_ms", self.policy.rtc_delay_ms),
            ("rtc_horizon_ms", self.policy.rtc_horizon_ms),
        ] {
            if v > MAX_RTC_MS || (1000 % r.policy_hz == 0 && v % period_ms != 0) {
                return err(
                    format!("policy.{name}"),
                    format!(
                        "{v} ms must be at most {MAX_RTC_MS} ms and a multiple of the policy \
                         period ({period_ms} ms at rates.policy_hz = {} Hz)",
                        r.policy_hz
                    ),
                );
            }
        }
        let w = self.watchdogs;
        for (name, v) in [
            ("drive_feedback_ms", w.drive_feedback_ms),
            ("drive_heartbeat_ms", w.drive_heartbeat_ms),
            ("worker_heartbeat_ms", w.worker_heartbeat_ms),
            ("operator_heartbeat_ms", w.operator_heartbeat_ms),
            ("chunk_max_age_ms", w.chunk_max_age_ms),
        ] {
            if v == 0 {
                return err(format!("watchdogs.{name}"), "must be > 0".into());
            }
        }
        let servo_period_ms = 1000.0 / f64::from(r.servo_hz);
        if f64::from(w.drive_feedback_ms) < 2.0 * servo_period_ms {
            return err(
                "watchdogs.drive_feedback_ms".into(),
                format!(
                    "{} ms is under two servo periods ({servo_period_ms:.1} ms each)",
                    w.drive_feedback_ms
                ),
            );
        }

        let mut bus_names = BTreeSet::new();
        for (i, b) in self.buses.iter().enumerate() {
            if !bus_names.insert(b.name.as_str()) {
                return err(
                    format!("can_bus[{i}].name"),
                    format!("{:?} appears twice", b.name),
                );
            }
            if b.interface.is_empty() {
                return err(format!("can_bus[{i}].interface"), "empty".into());
            }
            if !(10_000..=1_000_000).contains(&b.bitrate) {
                return err(
                    format!("can_bus[{i}].bitrate"),
                    format!(
                        "{} bit/s is outside classic CAN's 10 kbit/s..1 Mbit/s",
                        b.bitrate
                    ),
                );
            }
            if !(b.max_load_percent > 0.0 && b.max_load_percent <= 100.0) {
                return err(
                    format!("can_bus[{i}].max_load_percent"),
                    format!("{} is outside (0, 100]", b.max_load_percent),
                );
            }
        }

        if !(1..=2).contains(&self.arms.len()) {
            return err(
                "arm".into(),
                format!(
                    "{} arms configured; VCA-rs drives one or two",
                    self.arms.len()
                ),
            );
        }
        let mut arm_names = BTreeSet::new();
        for (a, arm) in self.arms.iter().enumerate() {
            let at = |f: &str| format!("arm[{a}].{f}");
            if !arm_names.insert(arm.name.as_str()) {
                return err(at("name"), format!("{:?} appears twice", arm.name));
            }
            if vca_protocol::Keys::new(&arm.name).is_err() {
                return err(at("name"), format!("{:?}: use A-Z a-z 0-9 _ -", arm.name));
            }
            if !bus_names.contains(arm.bus.as_str()) {
                return err(
                    at("bus"),
                    format!("no can_bus named {:?} (have {:?})", arm.bus, bus_names),
                );
            }
            let Some(chain) = self.chain(&arm.base_link, &arm.tip_link) else {
                return err(
                    at("tip_link"),
                    format!(
                        "no URDF chain from {:?} to {:?} in {}",
                        arm.base_link,
                        arm.tip_link,
                        self.urdf_path.display()
                    ),
                );
            };
            let moving: Vec<&urdf_rs::Joint> = chain
                .into_iter()
                .filter(|j| !matches!(j.joint_type, urdf_rs::JointType::Fixed))
                .collect();
            if moving.len() != arm.joint.len() {
                return err(
                    at("joint"),
                    format!(
                        "{} joints configured but the URDF chain {} -> {} has {} ({})",
                        arm.joint.len(),
                        arm.base_link,
                        arm.tip_link,
                        moving.len(),
                        moving
                            .iter()
                            .map(|j| j.name.as_str())
                            .collect::<Vec<_>>()
                            .join(", ")
                    ),
                );
            }
            let mut nodes = BTreeSet::new();
            for (j, (joint, urdf_joint)) in arm.joint.iter().zip(&moving).enumerate() {
                let jf = |f: &str| format!("arm[{a}].joint[{j}].{f}");
                if joint.name != urdf_joint.name {
                    return err(
                        jf("name"),
                        format!(
                            "{:?}, but joint {j} of the URDF chain is {:?}",
                            joint.name, urdf_joint.name
                        ),
                    );
                }
                check_node(&mut nodes, joint.node_id).map_err(|m| (jf("node_id"), m))?;
                if joint.counts_per_rev == 0 {
                    return err(jf("counts_per_rev"), "must be > 0".into());
                }
                if !(joint.gear_ratio.is_finite() && joint.gear_ratio > 0.0) {
                    return err(
                        jf("gear_ratio"),
                        format!("{} must be > 0", joint.gear_ratio),
                    );
                }
                if joint.sign != 1 && joint.sign != -1 {
                    return err(jf("sign"), format!("{} must be 1 or -1", joint.sign));
                }
                if !joint.offset.is_finite() {
                    return err(jf("offset"), "not finite".into());
                }
                if !(joint.position_min.is_finite()
                    && joint.position_max.is_finite()
                    && joint.position_min < joint.position_max)
                {
                    return err(
                        jf("position_max"),
                        format!(
                            "limits inverted or not finite: position_min = {}, position_max = {}",
                            joint.position_min, joint.position_max
                        ),
                    );
                }
                let lim = &urdf_joint.limit;
                if joint.position_min < lim.lower - 1e-9 || joint.position_max > lim.upper + 1e-9 {
                    return err(
                        jf("position_min"),
                        format!(
                            "[{}, {}] leaves the URDF limits [{}, {}] of {}",
                            joint.position_min,
                            joint.position_max,
                            lim.lower,
                            lim.upper,
                            joint.name
                        ),
                    );
                }
                for (f, v) in [
                    ("velocity_max", joint.velocity_max),
                    ("acceleration_max", joint.acceleration_max),
                ] {
                    if !(v.is_finite() && v > 0.0) {
                        return err(jf(f), format!("{v} must be finite and > 0"));
                    }
                }
                if lim.velocity > 0.0 && joint.velocity_max > lim.velocity + 1e-9 {
                    return err(
                        jf("velocity_max"),
                        format!(
                            "{} rad/s is above the URDF's {}",
                            joint.velocity_max, lim.velocity
                        ),
                    );
                }
            }
            let g = &arm.gripper;
            check_node(&mut nodes, g.node_id).map_err(|m| (at("gripper.node_id"), m))?;
            if g.counts_open == g.counts_closed {
                return err(
                    at("gripper.counts_closed"),
                    "equals counts_open: no stroke".into(),
                );
            }
            if !(g.velocity_max.is_finite() && g.velocity_max > 0.0) {
                return err(at("gripper.velocity_max"), "must be finite and > 0".into());
            }
            if g.torque_max_permille == 0 || g.torque_max_permille > 3000 {
                return err(
                    at("gripper.torque_max_permille"),
                    format!("{} is outside 1..=3000", g.torque_max_permille),
                );
            }
            if arm.home.len() != arm.joint.len() + 1 {
                return err(
                    at("home"),
                    format!(
                        "{} values; needs one per joint ({}) and the gripper",
                        arm.home.len(),
                        arm.joint.len()
                    ),
                );
            }
            for (j, (q, joint)) in arm.home.iter().zip(&arm.joint).enumerate() {
                if !(q.is_finite() && *q >= joint.position_min && *q <= joint.position_max) {
                    return err(
                        format!("arm[{a}].home[{j}]"),
                        format!(
                            "{q} is outside [{}, {}] of {}",
                            joint.position_min, joint.position_max, joint.name
                        ),
                    );
                }
            }
            let grip = arm.home[arm.joint.len()];
            if !(0.0..=1.0).contains(&grip) {
                return err(
                    format!("arm[{a}].home[{}]", arm.joint.len()),
                    format!("gripper {grip} is outside [0, 1]"),
                );
            }
        }
        // Two arms on one bus share its node ids.
        for (i, b) in self.buses.iter().enumerate() {
            let mut nodes = BTreeSet::new();
            for arm in self.arms.iter().filter(|a| a.bus == b.name) {
                for id in arm
                    .joint
                    .iter()
                    .map(|j| j.node_id)
                    .chain([arm.gripper.node_id])
                {
                    if !nodes.insert(id) {
                        return err(
                            format!("can_bus[{i}]"),
                            format!("node id {id} is used twice on bus {:?}", b.name),
                        );
                    }
                }
            }
            let load = self.bus_load(&b.name).expect("bus exists");
            if load.load_percent > b.max_load_percent {
                return err(
                    format!("can_bus[{i}].max_load_percent"),
                    format!(
                        "bus {:?} would run at {:.1} % ({} bits per cycle at {} Hz, {} bit/s), \
                         over the {} % ceiling: lower rates.servo_hz, raise the bit rate or \
                         spread the drives over more buses",
                        b.name,
                        load.load_percent,
                        load.bits_per_cycle,
                        self.rates.servo_hz,
                        b.bitrate,
                        b.max_load_percent
                    ),
                );
            }
        }
        let joints: Vec<usize> = self.arms.iter().map(|a| a.joint.len()).collect();
        self.safety.check(&joints)?;
        self.teleop.check()?;
        if !self.teleop.masters.is_empty() && self.teleop.masters.len() != self.arms.len() {
            return Err((
                "teleop.masters".into(),
                format!(
                    "{} calibration files; needs one per arm ({}), in the arms' order",
                    self.teleop.masters.len(),
                    self.arms.len()
                ),
            ));
        }
        let mut cams = BTreeSet::new();
        for (c, cam) in self.cameras.iter().enumerate() {
            let cf = |f: &str| format!("camera[{c}].{f}");
            if Keys::new(&cam.name).is_err() || !cams.insert(cam.name.as_str()) {
                return err(
                    cf("name"),
                    format!("{:?} is not a unique valid name", cam.name),
                );
            }
            if cam.width == 0 || cam.height == 0 {
                return err(cf("width"), "image size must be > 0".into());
            }
            let [fx, fy, cx, cy] = cam.intrinsics;
            if !(fx > 0.0 && fy > 0.0 && cx.is_finite() && cy.is_finite()) {
                return err(
                    cf("intrinsics"),
                    "fx and fy must be > 0, cx and cy finite".into(),
                );
            }
            if !self.urdf.links.iter().any(|l| l.name == cam.parent_link) {
                return err(
                    cf("parent_link"),
                    format!("{:?} is not a link of the URDF", cam.parent_link),
                );
            }
        }
        Ok(())
    }
}

fn check_node(seen: &mut BTreeSet<u8>, id: u8) -> Result<(), String> {
    if !(1..=127).contains(&id) {
        return Err(format!("{id} is outside CANopen's 1..=127"));
    }
    if !seen.insert(id) {
        return Err(format!("node id {id} is used twice on this arm"));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn example() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/robot.toml")
    }

    #[test]
    fn the_example_config_is_valid() {
        let c = RobotConfig::load(&example()).unwrap();
        assert_eq!(c.keys.robot(), "bimanual_ur5");
        assert_eq!(c.arms.len(), 2);
        assert_eq!(c.substeps(), 5);
        assert_eq!(c.action_dim(), 14);
        let load = c.bus_load("left").unwrap();
        assert_eq!(load.frames_per_cycle, 22);
        // docs/design.md: about 2,400 bits per cycle, about 60 % at 250 Hz on 1 Mbit/s.
        assert!((2300..2500).contains(&load.bits_per_cycle), "{load:?}");
        assert!((57.0..63.0).contains(&load.load_percent), "{load:?}");
    }

    #[test]
    fn the_simulated_robot_config_is_valid() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/sim.toml");
        let c = RobotConfig::load(&path).unwrap();
        assert_eq!(c.keys.robot(), "sim_pair");
        assert!(c.buses.iter().all(|b| b.interface.starts_with("udp:")));
        assert!(
            c.arms
                .iter()
                .all(|a| a.joint.iter().all(|j| j.counts_per_rev == 4096))
        );
    }

    /// The example config with one edit; returns the error text.
    fn refused(from: &str, to: &str) -> String {
        let text = std::fs::read_to_string(example()).unwrap();
        assert!(text.contains(from), "the example has no {from:?}");
        let edited = text.replacen(from, to, 1);
        RobotConfig::parse(&edited, &example())
            .unwrap_err()
            .to_string()
    }

    #[test]
    fn the_aggregator_is_one_of_three_names() {
        let text = std::fs::read_to_string(example()).unwrap();
        let with = |v: &str| {
            text.replacen(
                "aggregator = \"temporal-ensembling\"",
                &format!("aggregator = \"{v}\""),
                1,
            )
        };
        for kind in [
            AggregatorKind::TemporalEnsembling,
            AggregatorKind::Latest,
            AggregatorKind::RtcBlend,
        ] {
            let c = RobotConfig::parse(&with(kind.name()), &example()).unwrap();
            assert_eq!(c.policy.aggregator, kind);
            assert_eq!(kind.name().parse::<AggregatorKind>(), Ok(kind));
        }
        let e = RobotConfig::parse(&with("fastest"), &example())
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("aggregator") && e.contains("fastest") && e.contains("rtc-blend"),
            "{e}"
        );
        assert!("fastest".parse::<AggregatorKind>().is_err());
    }

    #[test]
    fn the_target_mode_is_last_or_queue() {
        use crate::targets::TargetMode;
        let text = std::fs::read_to_string(example()).unwrap();
        assert!(text.contains("targets = \"last\""));
        for mode in [TargetMode::Last, TargetMode::Queue] {
            let edited = text.replacen(
                "targets = \"last\"",
                &format!("targets = \"{}\"", mode.name()),
                1,
            );
            let c = RobotConfig::parse(&edited, &example()).unwrap();
            assert_eq!(c.policy.targets, mode);
        }
        let e = refused("targets = \"last\"", "targets = \"fifo\"");
        assert!(
            e.contains("targets") && e.contains("fifo") && e.contains("queue"),
            "{e}"
        );
    }

    #[test]
    fn inconsistent_configs_are_refused_naming_the_field() {
        let cases = [
            ("policy_hz = 50", "policy_hz = 60", "rates.policy_hz"),
            (
                "position_min = -6.2832",
                "position_min = 7.0",
                "arm[0].joint[0].position_max",
            ),
            ("node_id = 2", "node_id = 1", "arm[0].joint[1].node_id"),
            ("node_id = 2", "node_id = 200", "arm[0].joint[1].node_id"),
            ("bus = \"left\"", "bus = \"nowhere\"", "arm[0].bus"),
            (
                "name = \"left_elbow\"",
                "name = \"left_wrist_1\"",
                "arm[0].joint[2].name",
            ),
            (
                "tip_link = \"left_tool0\"",
                "tip_link = \"left_forearm_link\"",
                "arm[0].joint",
            ),
            (
                "tip_link = \"left_tool0\"",
                "tip_link = \"nolink\"",
                "arm[0].tip_link",
            ),
            (
                "velocity_max = 3.15",
                "velocity_max = 30.0",
                "arm[0].joint[0].velocity_max",
            ),
            (
                "servo_hz = 250",
                "servo_hz = 500",
                "can_bus[0].max_load_percent",
            ),
            (
                "ensembling_coefficient = 0.01",
                "ensembling_coefficient = -1.5",
                "policy.ensembling_coefficient",
            ),
            (
                "rtc_delay_ms = 100",
                "rtc_delay_ms = 30",
                "policy.rtc_delay_ms",
            ),
            (
                "rtc_horizon_ms = 200",
                "rtc_horizon_ms = 20000",
                "policy.rtc_horizon_ms",
            ),
            (
                "drive_feedback_ms = 20",
                "drive_feedback_ms = 4",
                "watchdogs.drive_feedback_ms",
            ),
            (
                "counts_closed = 40000",
                "counts_closed = 0",
                "arm[0].gripper.counts_closed",
            ),
            (
                "parent_link = \"world\"",
                "parent_link = \"nowhere\"",
                "camera[0].parent_link",
            ),
            (
                "contact_threshold_permille = 2000",
                "contact_threshold_permille = 0",
                "safety.contact_threshold_permille",
            ),
            (
                "workspace_max = [1.2, 1.2, 1.6]",
                "workspace_max = [1.2, -1.5, 1.6]",
                "safety.workspace_max",
            ),
            ("table_z = 0.0", "table_z = 1.7", "safety.table_z"),
            (
                "table_clearance = 0.02",
                "table_clearance = -0.01",
                "safety.table_clearance",
            ),
            (
                "min_arm_distance = 0.05",
                "min_arm_distance = -0.05",
                "safety.min_arm_distance",
            ),
            (
                "handover_min_arm_distance = 0.01",
                "handover_min_arm_distance = 0.1",
                "safety.handover_min_arm_distance",
            ),
            (
                "capsule_radius = [0.08, 0.06, 0.05, 0.045, 0.045, 0.04]",
                "capsule_radius = [0.08, 0.06]",
                "safety.capsule_radius",
            ),
            (
                "capsule_radius = [0.08, 0.06, 0.05, 0.045, 0.045, 0.04]",
                "capsule_radius = [0.08, 0.06, 0.05, -0.045, 0.045, 0.04]",
                "safety.capsule_radius[3]",
            ),
            (
                "max_sample_age_ms = 100",
                "max_sample_age_ms = 0",
                "teleop.max_sample_age_ms",
            ),
            (
                "chunk_max_age_ms = 2500",
                "chunk_max_age_ms = 0",
                "watchdogs.chunk_max_age_ms",
            ),
            (
                "torque_max_permille = 500",
                "torque_max_permille = 0",
                "arm[0].gripper.torque_max_permille",
            ),
        ];
        for (from, to, field) in cases {
            let e = refused(from, to);
            assert!(e.contains(&format!("`{field}`")), "{from} -> {to}: {e}");
            assert!(e.contains("robot.toml"), "{e}");
        }
    }

    #[test]
    fn unknown_keys_and_missing_files_are_named() {
        let e = refused("gear_ratio = 101.0", "gear_rato = 101.0");
        assert!(e.contains("gear_rato"), "{e}");
        let e = refused("urdf = \"bimanual_ur5.urdf\"", "urdf = \"missing.urdf\"");
        assert!(e.contains("missing.urdf"), "{e}");
        let e = refused(
            "action_space = \"joint_positions\"",
            "action_space = \"torques\"",
        );
        assert!(e.contains("torques"), "{e}");
        let e = refused("table_clearance = 0.02", "table_clearence = 0.02");
        assert!(e.contains("table_clearence"), "{e}");
    }

    #[test]
    fn bus_load_grows_with_the_rate() {
        let a = bus_load(7, 250.0, 1_000_000);
        let b = bus_load(7, 1000.0, 1_000_000);
        assert!((b.load_percent / a.load_percent - 4.0).abs() < 1e-9);
        assert!(b.load_percent > 100.0);
    }
}
