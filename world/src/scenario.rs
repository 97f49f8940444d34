//! Scenario files: the TOML description of one trial of the virtual lab, and its validation.
//!
//! Top-level keys (defaults in brackets):
//!
//! | key | meaning |
//! |---|---|
//! | `name` | the trial's name (reported in `summary.json`) |
//! | `period_s` | the loop period, s (> 0, <= 1) |
//! | `duration_s` | the longest the trial runs, s (> 0) |
//! | `collision_radius_m` | a robot-human distance below this is a collision [0.4] |
//! | `pass_radius_m` | a human counts as passed only if it came this close [3.0] |
//! | `stop_at_goal` | end the trial at the tick the robot arrives [true] |
//! | `stale_after_s` | the loop's watchdog: no fresh frame this long is a failsafe, as `[loop] stale_after_s` [0.05, never below 3 periods] |
//! | `[robot]` | `start = [x, y]`, `heading_deg`, `goal = [x, y]`, `name` ["jackal"], and the platform's limits `v_max` [2.0], `omega_max` [4.0], `accel_max` [20], `angular_accel_max` [25] |
//! | `[nav]` | the law's parameters: a preset and overrides ([`onav_nav::params`]) |
//! | `[safety]` | the speed governor ([`onav_nav::safety`]) [off] |
//! | `[mocap]` | the virtual Vicon: `rate_hz` [100], `noise_m` (position std dev) [0.0005], `heading_noise_deg` [0], `seed` [1]; a tracked hat's gait sway `sway_heading_deg` [0], `sway_position_m` [0], `step_hz` [1.9]; occlusions `dropout_per_s` [0], `dropout_frames` [5], `dropout_robot` [false]; latency `latency_s` [0], `latency_jitter_s` [0] (see [`MocapConfig`]) |
//! | `[[human]]` | a human (see [`HumanConfig`] and [`Behaviour`]): `start`, `goal`, `speed`, `behaviour` = `straight` \| `bear-left` \| `bear-right` (`bear_deg` [15], `offset_m` lane cap [1.0], `bear_after_s` [0]) \| `pause` (`pause_at_s`, `pause_s`) \| `keep-side` (`side` = `left` \| `right`, `clearance_m` [1.0]) \| `social-force` \| `orca`; `start_s` [0], `id`, `name` |
//! | `[[recorded]]` | real people from an ETH/UCY file (see [`RecordedConfig`]) |
//!
//! Relative paths are relative to the folder of the scenario file.
//!
//! ```
//! use onav_world::scenario::Scenario;
//! let text = r#"
//! name = "head-on"
//! period_s = 0.01
//! duration_s = 20
//! [robot]
//! start = [0.0, 0.0]
//! heading_deg = 90
//! goal = [0.0, 6.1]
//! [nav]
//! preset = "deadlock"
//! [[human]]
//! start = [0.0, 6.1]
//! goal = [0.0, -1.0]
//! speed = 1.09
//! "#;
//! let scenario = Scenario::from_toml_str(text, std::path::Path::new(".")).unwrap();
//! assert_eq!(scenario.humans.len(), 1);
//! assert_eq!(scenario.mocap.rate_hz, 100.0);
//! ```

use onav_bus::MAX_BODIES;
use onav_nav::params::{NavConfig, NavParams, ParamError, PlatformLimits};
use onav_nav::safety::SafetyConfig;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Most humans a scenario can hold: one mocap frame carries the robot and up to this many more bodies.
pub const MAX_HUMANS: usize = MAX_BODIES - 1;

/// One trial of the virtual lab.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// The trial's name.
    pub name: String,
    /// The loop period (the law's step), s.
    pub period_s: f64,
    /// The longest the trial runs, s.
    pub duration_s: f64,
    /// A robot-human distance below this is a collision, m.
    #[serde(default = "default_collision_radius")]
    pub collision_radius_m: f64,
    /// A human farther than this at closest approach was not passed (side "none"), m.
    #[serde(default = "default_pass_radius")]
    pub pass_radius_m: f64,
    /// End the trial at the tick the robot arrives at its goal.
    #[serde(default = "default_true")]
    pub stop_at_goal: bool,
    /// The watchdog's timeout, s (the loop's default when unset).
    #[serde(default)]
    pub stale_after_s: Option<f64>,
    /// The robot.
    pub robot: RobotConfig,
    /// The law's parameters.
    #[serde(default)]
    pub nav: NavConfig,
    /// The speed governor.
    #[serde(default)]
    pub safety: SafetyConfig,
    /// The virtual Vicon.
    #[serde(default)]
    pub mocap: MocapConfig,
    /// Scripted humans.
    #[serde(default, rename = "human")]
    pub humans: Vec<HumanConfig>,
    /// Recorded people.
    #[serde(default)]
    pub recorded: Vec<RecordedConfig>,
    /// The folder relative paths are resolved against (the scenario file's folder).
    #[serde(skip)]
    pub base_dir: PathBuf,
}

fn default_collision_radius() -> f64 {
    0.4
}
fn default_pass_radius() -> f64 {
    3.0
}
fn default_true() -> bool {
    true
}

/// The robot's start, goal and platform.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotConfig {
    /// Start position `[x, y]`, m.
    pub start: [f64; 2],
    /// Start heading, degrees counter-clockwise from +x.
    #[serde(default)]
    pub heading_deg: f64,
    /// Goal position `[x, y]`, m.
    pub goal: [f64; 2],
    /// The robot's mocap body name.
    #[serde(default = "default_robot_name")]
    pub name: String,
    /// Platform speed limit, m/s (Jackal 2.0).
    pub v_max: Option<f64>,
    /// Platform turn-rate limit, rad/s (Jackal 4.0).
    pub omega_max: Option<f64>,
    /// Platform acceleration limit, m/s² (Jackal 20).
    pub accel_max: Option<f64>,
    /// Platform angular acceleration limit, rad/s² (Jackal 25).
    pub angular_accel_max: Option<f64>,
}

fn default_robot_name() -> String {
    "jackal".to_string()
}

impl RobotConfig {
    /// The platform's limits (the Jackal's where not given).
    pub fn limits(&self) -> PlatformLimits {
        let j = PlatformLimits::JACKAL;
        PlatformLimits {
            v_max: self.v_max.unwrap_or(j.v_max),
            omega_max: self.omega_max.unwrap_or(j.omega_max),
            accel_max: self.accel_max.unwrap_or(j.accel_max),
            angular_accel_max: self.angular_accel_max.unwrap_or(j.angular_accel_max),
        }
    }
}

/// The virtual Vicon. Beyond the noise, what a tracked hat looks like (each off by default; all
/// seeded by `seed`, each from its own stream so switching one on leaves the others' numbers alone):
/// gait sway of a walking human's heading (`sway_heading_deg`, at the step frequency `step_hz`) and
/// position (`sway_position_m` sideways, at half the step frequency: one side-to-side per stride),
/// occlusion dropouts (a body flagged occluded for `dropout_frames` frames, starting at a rate of
/// `dropout_per_s` per body; the robot too if `dropout_robot`), and latency (every frame delivered
/// `latency_s` late plus up to `latency_jitter_s` more, in the order filmed; the lockstep trial
/// honours it, the live lab's transport has its own).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MocapConfig {
    /// Frame rate, Hz.
    #[serde(default = "default_rate")]
    pub rate_hz: f64,
    /// Standard deviation of the Gaussian position noise, m (Vicon: about 0.5 mm).
    #[serde(default = "default_noise")]
    pub noise_m: f64,
    /// Standard deviation of the Gaussian heading noise, degrees.
    #[serde(default)]
    pub heading_noise_deg: f64,
    /// Seed of the noise (ChaCha8).
    #[serde(default = "default_seed")]
    pub seed: u64,
    /// Amplitude of a walking human's heading sway, degrees.
    #[serde(default)]
    pub sway_heading_deg: f64,
    /// Amplitude of a walking human's sideways sway, m.
    #[serde(default)]
    pub sway_position_m: f64,
    /// Step frequency of the sway, Hz (each human's own within +-0.1 Hz of it).
    #[serde(default = "default_step_hz")]
    pub step_hz: f64,
    /// Occlusions starting per body per second.
    #[serde(default)]
    pub dropout_per_s: f64,
    /// Frames an occlusion lasts.
    #[serde(default = "default_dropout_frames")]
    pub dropout_frames: u32,
    /// The robot's body is occluded too (its loop then fails safe).
    #[serde(default)]
    pub dropout_robot: bool,
    /// Delay from filming to delivery, s.
    #[serde(default)]
    pub latency_s: f64,
    /// Extra delay, uniform in [0, this], s.
    #[serde(default)]
    pub latency_jitter_s: f64,
}

fn default_step_hz() -> f64 {
    1.9
}
fn default_dropout_frames() -> u32 {
    5
}

fn default_rate() -> f64 {
    100.0
}
fn default_noise() -> f64 {
    0.0005
}
fn default_seed() -> u64 {
    1
}

impl Default for MocapConfig {
    fn default() -> Self {
        MocapConfig {
            rate_hz: default_rate(),
            noise_m: default_noise(),
            heading_noise_deg: 0.0,
            seed: default_seed(),
            sway_heading_deg: 0.0,
            sway_position_m: 0.0,
            step_hz: default_step_hz(),
            dropout_per_s: 0.0,
            dropout_frames: default_dropout_frames(),
            dropout_robot: false,
            latency_s: 0.0,
            latency_jitter_s: 0.0,
        }
    }
}

/// How a human walks. The first four are scripted (a path in time, blind to the robot, as the
/// paper's participants were prompted); the last three react to the robot and to each other.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Behaviour {
    /// Straight from start to goal.
    #[default]
    Straight,
    /// As a participant told "bear to the left": straight for `bear_after_s`, then `bear_deg` off the
    /// course to their own left until `offset_m` sideways (the lane cap), then parallel to the course
    /// until level with the goal.
    BearLeft,
    /// The same to their own right.
    BearRight,
    /// Straight, standing still for `pause_s` from `pause_at_s`.
    Pause,
    /// Commits to passing the robot on its own `side` and keeps `clearance_m` from it, else walks to
    /// the goal.
    KeepSide,
    /// Helbing and Molnar's (1995) social force: relaxation to the goal at `speed`, exponential
    /// repulsion from every other agent, the robot included.
    SocialForce,
    /// ORCA (van den Berg et al. 2011): the velocity nearest the preferred one that avoids every
    /// other agent, the robot included, for a time horizon.
    Orca,
}

impl Behaviour {
    /// The behaviour reacts to the robot and to the other humans (stepped with the world).
    pub fn is_reactive(self) -> bool {
        matches!(
            self,
            Behaviour::KeepSide | Behaviour::SocialForce | Behaviour::Orca
        )
    }
}

/// A side of the human's own direction of travel.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum HumanSide {
    /// The human's own left.
    Left,
    /// The human's own right.
    Right,
}

impl HumanSide {
    /// +1 for left, -1 for right.
    pub fn sign(self) -> f64 {
        match self {
            HumanSide::Left => 1.0,
            HumanSide::Right => -1.0,
        }
    }
}

/// A scripted human: walks from `start` to `goal` at `speed`, then stands at the goal.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HumanConfig {
    /// Mocap body id (default: the next free one from 1).
    pub id: Option<u32>,
    /// Mocap body name (default `h<id>`).
    pub name: Option<String>,
    /// Start position `[x, y]`, m.
    pub start: [f64; 2],
    /// Goal position `[x, y]`, m (before any bearing offset).
    pub goal: [f64; 2],
    /// Walking speed, m/s.
    pub speed: f64,
    /// How the human walks.
    #[serde(default)]
    pub behaviour: Behaviour,
    /// The lane cap when bearing left or right: the human stops drifting sideways this far from
    /// the course, m.
    #[serde(default = "default_offset")]
    pub offset_m: f64,
    /// The angle off the course when bearing left or right, degrees in (0, 90) [15].
    pub bear_deg: Option<f64>,
    /// When the bearing starts, s of walking [0: from the first step, as a prompted participant].
    pub bear_after_s: Option<f64>,
    /// The side a keep-side human passes the robot on (its own left or right).
    pub side: Option<HumanSide>,
    /// The clearance a keep-side human keeps from the robot, m [1.0].
    pub clearance_m: Option<f64>,
    /// When the pause starts, s (behaviour "pause").
    pub pause_at_s: Option<f64>,
    /// How long the pause lasts, s (behaviour "pause").
    pub pause_s: Option<f64>,
    /// When the human sets off, s.
    #[serde(default)]
    pub start_s: f64,
}

fn default_offset() -> f64 {
    1.0
}

/// The default angle of a bearing human, degrees.
pub const DEFAULT_BEAR_DEG: f64 = 15.0;
/// The default clearance of a keep-side human, m.
pub const DEFAULT_CLEARANCE_M: f64 = 1.0;

/// Real people: the tracks of an ETH/UCY file (`frame ped_id x y`, 25 frames/s) in the trial's time window.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RecordedConfig {
    /// The file, relative to the scenario's folder.
    pub file: PathBuf,
    /// The file time that maps to scenario t = 0, s.
    #[serde(default)]
    pub start_s: f64,
    /// Shift `[x, y]` applied first, m.
    #[serde(default)]
    pub offset: [f64; 2],
    /// Rotation about the origin applied after the shift, degrees.
    #[serde(default)]
    pub rotate_deg: f64,
    /// Keep at most this many people (the first to appear).
    pub max_people: Option<usize>,
    /// Keep only these pedestrian ids of the file.
    pub ids: Option<Vec<u32>>,
}

/// A scenario that cannot be loaded or run.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    /// The file could not be read.
    #[error("{path}: {source}")]
    Read {
        /// The scenario file.
        path: PathBuf,
        /// The IO error.
        source: std::io::Error,
    },
    /// The TOML is malformed or has an unknown or mistyped key (the message names it and its line).
    #[error("{path}: {message}")]
    Parse {
        /// The scenario file.
        path: PathBuf,
        /// The parser's message.
        message: String,
    },
    /// A value is out of its bound.
    #[error("{field}: {message}")]
    Invalid {
        /// The key at fault, e.g. `period_s` or `human[1].speed`.
        field: String,
        /// What is wrong.
        message: String,
    },
    /// A referenced file does not exist.
    #[error("{field}: file {path} not found")]
    MissingFile {
        /// The key, e.g. `recorded[0].file`.
        field: String,
        /// The resolved path.
        path: PathBuf,
    },
    /// The `[nav]` table is invalid (the message names the key).
    #[error(transparent)]
    Nav(#[from] ParamError),
}

fn invalid(field: impl Into<String>, message: impl Into<String>) -> ScenarioError {
    ScenarioError::Invalid {
        field: field.into(),
        message: message.into(),
    }
}

fn check(
    ok: bool,
    field: impl Into<String>,
    message: impl Into<String>,
) -> Result<(), ScenarioError> {
    if ok {
        Ok(())
    } else {
        Err(invalid(field, message))
    }
}

fn finite_point(p: &[f64; 2], field: String) -> Result<(), ScenarioError> {
    check(p.iter().all(|v| v.is_finite()), field, "must be finite")
}

impl Scenario {
    /// Reads, parses and validates a scenario file.
    pub fn load(path: &Path) -> Result<Scenario, ScenarioError> {
        let text = std::fs::read_to_string(path).map_err(|source| ScenarioError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        let base = path.parent().map(Path::to_path_buf).unwrap_or_default();
        Scenario::from_toml_str(&text, &base).map_err(|e| match e {
            ScenarioError::Parse { message, .. } => ScenarioError::Parse {
                path: path.to_path_buf(),
                message,
            },
            other => other,
        })
    }

    /// Parses and validates a scenario; relative paths are resolved against `base_dir`.
    pub fn from_toml_str(text: &str, base_dir: &Path) -> Result<Scenario, ScenarioError> {
        let mut scenario: Scenario = toml::from_str(text).map_err(|e| ScenarioError::Parse {
            path: PathBuf::from("<scenario>"),
            message: e.to_string(),
        })?;
        scenario.base_dir = base_dir.to_path_buf();
        scenario.validate()?;
        Ok(scenario)
    }

    /// A path of the scenario resolved against its folder.
    pub fn resolve_path(&self, path: &Path) -> PathBuf {
        if path.is_absolute() {
            path.to_path_buf()
        } else {
            self.base_dir.join(path)
        }
    }

    /// The law's parameters (the `[nav]` table resolved, with the `[safety]` table's governor,
    /// validated).
    pub fn nav_params(&self) -> Result<NavParams, ScenarioError> {
        Ok(self.nav.resolve_with(&self.safety)?)
    }

    /// Checks every value; the error names the key at fault.
    pub fn validate(&self) -> Result<(), ScenarioError> {
        check(!self.name.is_empty(), "name", "must not be empty")?;
        check(
            self.period_s.is_finite() && self.period_s > 0.0 && self.period_s <= 1.0,
            "period_s",
            format!("{} is not in (0, 1]", self.period_s),
        )?;
        check(
            self.duration_s.is_finite() && self.duration_s > 0.0 && self.duration_s <= 3600.0,
            "duration_s",
            format!("{} is not in (0, 3600]", self.duration_s),
        )?;
        check(
            self.duration_s >= self.period_s,
            "duration_s",
            format!("{} is shorter than period_s", self.duration_s),
        )?;
        check(
            self.collision_radius_m.is_finite() && self.collision_radius_m >= 0.0,
            "collision_radius_m",
            format!("{} is not >= 0", self.collision_radius_m),
        )?;
        if let Some(v) = self.stale_after_s {
            check(
                v.is_finite() && v > 0.0,
                "stale_after_s",
                format!("{v} is not > 0"),
            )?;
        }
        check(
            self.pass_radius_m.is_finite() && self.pass_radius_m > 0.0,
            "pass_radius_m",
            format!("{} is not > 0", self.pass_radius_m),
        )?;

        let r = &self.robot;
        finite_point(&r.start, "robot.start".into())?;
        finite_point(&r.goal, "robot.goal".into())?;
        check(
            r.heading_deg.is_finite(),
            "robot.heading_deg",
            "must be finite",
        )?;
        check(!r.name.is_empty(), "robot.name", "must not be empty")?;
        check(
            r.start != r.goal,
            "robot.goal",
            "must differ from robot.start",
        )?;
        for (field, v) in [
            ("robot.v_max", r.v_max),
            ("robot.omega_max", r.omega_max),
            ("robot.accel_max", r.accel_max),
            ("robot.angular_accel_max", r.angular_accel_max),
        ] {
            if let Some(v) = v {
                check(v.is_finite() && v > 0.0, field, format!("{v} is not > 0"))?;
            }
        }
        self.nav_params()?;

        let m = &self.mocap;
        check(
            m.rate_hz.is_finite() && m.rate_hz > 0.0 && m.rate_hz <= 10_000.0,
            "mocap.rate_hz",
            format!("{} is not in (0, 10000]", m.rate_hz),
        )?;
        check(
            m.noise_m.is_finite() && m.noise_m >= 0.0,
            "mocap.noise_m",
            format!("{} is not >= 0", m.noise_m),
        )?;
        check(
            m.heading_noise_deg.is_finite() && m.heading_noise_deg >= 0.0,
            "mocap.heading_noise_deg",
            format!("{} is not >= 0", m.heading_noise_deg),
        )?;
        for (field, v, max) in [
            ("mocap.sway_heading_deg", m.sway_heading_deg, 45.0),
            ("mocap.sway_position_m", m.sway_position_m, 0.5),
            ("mocap.latency_s", m.latency_s, 1.0),
            ("mocap.latency_jitter_s", m.latency_jitter_s, 1.0),
        ] {
            check(
                v.is_finite() && (0.0..=max).contains(&v),
                field,
                format!("{v} is not in [0, {max}]"),
            )?;
        }
        check(
            m.step_hz.is_finite() && m.step_hz > 0.1 && m.step_hz <= 5.0,
            "mocap.step_hz",
            format!("{} is not in (0.1, 5]", m.step_hz),
        )?;
        check(
            m.dropout_per_s.is_finite() && m.dropout_per_s >= 0.0 && m.dropout_per_s <= m.rate_hz,
            "mocap.dropout_per_s",
            format!("{} is not in [0, rate_hz]", m.dropout_per_s),
        )?;
        check(
            m.dropout_frames >= 1,
            "mocap.dropout_frames",
            "must be at least 1",
        )?;

        let mut ids = Vec::new();
        for (i, h) in self.humans.iter().enumerate() {
            let f = |key: &str| format!("human[{i}].{key}");
            finite_point(&h.start, f("start"))?;
            finite_point(&h.goal, f("goal"))?;
            check(
                h.speed.is_finite() && h.speed > 0.0,
                f("speed"),
                format!("{} is not > 0", h.speed),
            )?;
            check(
                h.offset_m.is_finite() && h.offset_m >= 0.0,
                f("offset_m"),
                format!("{} is not >= 0", h.offset_m),
            )?;
            check(
                h.start_s.is_finite() && h.start_s >= 0.0,
                f("start_s"),
                format!("{} is not >= 0", h.start_s),
            )?;
            let bearing = matches!(h.behaviour, Behaviour::BearLeft | Behaviour::BearRight);
            if bearing {
                check(
                    h.start != h.goal,
                    f("goal"),
                    "must differ from start to bear left or right",
                )?;
            }
            for (key, given) in [
                ("bear_deg", h.bear_deg.is_some()),
                ("bear_after_s", h.bear_after_s.is_some()),
            ] {
                check(
                    bearing || !given,
                    f(key),
                    "only applies to behaviour \"bear-left\" or \"bear-right\"",
                )?;
            }
            if let Some(b) = h.bear_deg {
                check(
                    b.is_finite() && b > 0.0 && b < 90.0,
                    f("bear_deg"),
                    format!("{b} is not in (0, 90)"),
                )?;
            }
            if let Some(a) = h.bear_after_s {
                check(
                    a.is_finite() && a >= 0.0,
                    f("bear_after_s"),
                    format!("{a} is not >= 0"),
                )?;
            }
            let keep_side = h.behaviour == Behaviour::KeepSide;
            check(
                !keep_side || h.side.is_some(),
                f("side"),
                "required with behaviour \"keep-side\" (\"left\" or \"right\")",
            )?;
            for (key, given) in [
                ("side", h.side.is_some()),
                ("clearance_m", h.clearance_m.is_some()),
            ] {
                check(
                    keep_side || !given,
                    f(key),
                    "only applies to behaviour \"keep-side\"",
                )?;
            }
            if let Some(c) = h.clearance_m {
                check(
                    c.is_finite() && c >= 0.0,
                    f("clearance_m"),
                    format!("{c} is not >= 0"),
                )?;
            }
            if h.behaviour.is_reactive() {
                check(
                    h.start != h.goal,
                    f("goal"),
                    "must differ from start for a reactive human",
                )?;
            }
            match (h.behaviour, h.pause_at_s, h.pause_s) {
                (Behaviour::Pause, Some(at), Some(len)) => {
                    check(
                        at.is_finite() && at >= 0.0,
                        f("pause_at_s"),
                        format!("{at} is not >= 0"),
                    )?;
                    check(
                        len.is_finite() && len >= 0.0,
                        f("pause_s"),
                        format!("{len} is not >= 0"),
                    )?;
                }
                (Behaviour::Pause, None, _) => {
                    return Err(invalid(
                        f("pause_at_s"),
                        "required with behaviour \"pause\"",
                    ))
                }
                (Behaviour::Pause, _, None) => {
                    return Err(invalid(f("pause_s"), "required with behaviour \"pause\""))
                }
                (_, Some(_), _) => {
                    return Err(invalid(
                        f("pause_at_s"),
                        "only applies to behaviour \"pause\"",
                    ))
                }
                (_, _, Some(_)) => {
                    return Err(invalid(f("pause_s"), "only applies to behaviour \"pause\""))
                }
                _ => {}
            }
            if let Some(id) = h.id {
                check(id != 0, f("id"), "0 is the robot's body id")?;
                check(!ids.contains(&id), f("id"), format!("{id} is used twice"))?;
                ids.push(id);
            }
            if let Some(name) = &h.name {
                check(
                    !name.is_empty() && *name != r.name,
                    f("name"),
                    format!("{name:?} is empty or the robot's"),
                )?;
            }
        }
        for (i, rec) in self.recorded.iter().enumerate() {
            let f = |key: &str| format!("recorded[{i}].{key}");
            let path = self.resolve_path(&rec.file);
            if !path.is_file() {
                return Err(ScenarioError::MissingFile {
                    field: f("file"),
                    path,
                });
            }
            check(rec.start_s.is_finite(), f("start_s"), "must be finite")?;
            finite_point(&rec.offset, f("offset"))?;
            check(
                rec.rotate_deg.is_finite(),
                f("rotate_deg"),
                "must be finite",
            )?;
            if let Some(n) = rec.max_people {
                check(
                    n > 0 && n <= MAX_HUMANS,
                    f("max_people"),
                    format!("{n} is not in 1..={MAX_HUMANS}"),
                )?;
            }
            if let Some(ids) = &rec.ids {
                check(
                    !ids.is_empty() && ids.len() <= MAX_HUMANS,
                    f("ids"),
                    format!("needs 1..={MAX_HUMANS} ids"),
                )?;
            }
        }
        check(
            self.humans.len() <= MAX_HUMANS,
            "human",
            format!(
                "{} humans; a mocap frame holds at most {MAX_HUMANS}",
                self.humans.len()
            ),
        )?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const HEAD_ON: &str = r#"
name = "head-on"
period_s = 0.01
duration_s = 20
[robot]
start = [0.0, 0.0]
heading_deg = 90
goal = [0.0, 6.1]
[nav]
preset = "deadlock"
[[human]]
start = [0.0, 6.1]
goal = [0.0, -1.0]
speed = 1.09
"#;

    fn err_of(text: &str) -> String {
        Scenario::from_toml_str(text, Path::new("."))
            .expect_err("refused")
            .to_string()
    }

    #[test]
    fn defaults_fill_in() {
        let s = Scenario::from_toml_str(HEAD_ON, Path::new(".")).expect("ok");
        assert_eq!(s.collision_radius_m, 0.4);
        assert_eq!(s.mocap, MocapConfig::default());
        assert_eq!(s.robot.name, "jackal");
        assert_eq!(s.robot.limits(), PlatformLimits::JACKAL);
        assert_eq!(s.humans[0].behaviour, Behaviour::Straight);
        assert_eq!(s.humans[0].offset_m, 1.0);
    }

    #[test]
    fn bad_values_are_refused_naming_the_field() {
        let cases = [
            ("period_s = 0.01", "period_s = 0", "period_s"),
            ("period_s = 0.01", "period_s = -0.01", "period_s"),
            ("duration_s = 20", "duration_s = 0", "duration_s"),
            (
                "preset = \"deadlock\"",
                "preset = \"deadlok\"",
                "nav.preset",
            ),
            (
                "preset = \"deadlock\"",
                "preset = \"deadlock\"\nbeta_deg = 0",
                "nav.beta_deg",
            ),
            (
                "preset = \"deadlock\"",
                "preset = \"deadlock\"\nbeta_deg = 91",
                "nav.beta_deg",
            ),
            ("speed = 1.09", "speed = 0", "human[0].speed"),
            (
                "speed = 1.09",
                "speed = 1.09\nbehaviour = \"pause\"",
                "human[0].pause_at_s",
            ),
            (
                "goal = [0.0, 6.1]",
                "goal = [0.0, 6.1]\nv_max = -1",
                "robot.v_max",
            ),
        ];
        for (from, to, field) in cases {
            let err = err_of(&HEAD_ON.replacen(from, to, 1));
            assert!(err.starts_with(field), "{to}: {err}");
        }
        let err = err_of(&format!("{HEAD_ON}[mocap]\nrate_hz = 0\n"));
        assert!(err.starts_with("mocap.rate_hz"), "{err}");
        let err = err_of(&format!("{HEAD_ON}[mocap]\nnoise_m = -0.001\n"));
        assert!(err.starts_with("mocap.noise_m"), "{err}");
        for (mocap, field) in [
            ("dropout_frames = 0", "mocap.dropout_frames"),
            ("latency_s = -0.01", "mocap.latency_s"),
            ("sway_heading_deg = 90", "mocap.sway_heading_deg"),
            ("step_hz = 0", "mocap.step_hz"),
        ] {
            let err = err_of(&format!("{HEAD_ON}[mocap]\n{mocap}\n"));
            assert!(err.starts_with(field), "{mocap}: {err}");
        }
        for (human, field) in [
            (
                "behaviour = \"bear-left\"\nbear_deg = 95",
                "human[0].bear_deg",
            ),
            ("bear_deg = 10", "human[0].bear_deg"),
            (
                "behaviour = \"bear-right\"\nbear_after_s = -1",
                "human[0].bear_after_s",
            ),
            ("behaviour = \"keep-side\"", "human[0].side"),
            ("side = \"left\"", "human[0].side"),
            (
                "behaviour = \"keep-side\"\nside = \"left\"\nclearance_m = -1",
                "human[0].clearance_m",
            ),
        ] {
            let err =
                err_of(&HEAD_ON.replacen("speed = 1.09", &format!("speed = 1.09\n{human}"), 1));
            assert!(err.starts_with(field), "{human}: {err}");
        }
        let ok = HEAD_ON.replacen("speed = 1.09", "speed = 1.09\nbehaviour = \"orca\"", 1);
        assert!(Scenario::from_toml_str(&ok, Path::new(".")).is_ok());
        let err = err_of(&format!(
            "{HEAD_ON}[safety]\nenabled = true\nradius_m = 0\n"
        ));
        assert!(err.starts_with("safety.radius_m"), "{err}");
        let on = Scenario::from_toml_str(
            &format!("{HEAD_ON}[safety]\nenabled = true\n"),
            Path::new("."),
        )
        .expect("ok");
        assert!(on.nav_params().expect("ok").safety.enabled);
        let off = Scenario::from_toml_str(HEAD_ON, Path::new(".")).expect("ok");
        assert!(!off.nav_params().expect("ok").safety.enabled);
    }

    #[test]
    fn unknown_keys_and_behaviours_are_refused_by_name() {
        let err = err_of(&HEAD_ON.replacen("duration_s", "durration_s", 1));
        assert!(err.contains("durration_s"), "{err}");
        let err =
            err_of(&HEAD_ON.replacen("speed = 1.09", "speed = 1.09\nbehaviour = \"zigzag\"", 1));
        assert!(err.contains("zigzag"), "{err}");
    }

    #[test]
    fn a_missing_recorded_file_is_named_with_its_resolved_path() {
        let text = format!("{HEAD_ON}[[recorded]]\nfile = \"data/nope.txt\"\n");
        let err = Scenario::from_toml_str(&text, Path::new("/tmp/somewhere"))
            .expect_err("refused")
            .to_string();
        assert!(err.starts_with("recorded[0].file"), "{err}");
        assert!(err.contains("/tmp/somewhere/data/nope.txt"), "{err}");
    }
}
