//! The ingest configuration: the `[ingest]` table of a stack config (or a bare ingest file).
//!
//! | key | type | default | meaning |
//! |---|---|---|---|
//! | `bind` | IP address | `"0.0.0.0"` | address the UDP socket binds (`"127.0.0.1"` in the sim) |
//! | `port` | u16 | `51001` | UDP port Tracker sends to |
//! | `source` | IP address | none | only datagrams from this address are accepted; others are counted and dropped |
//! | `buffer_size` | integer | `1024` | Tracker's UDP buffer size: datagram length, at most 65535; longer datagrams are malformed |
//! | `bodies` | list of names | required | Vicon object names; the position in the list is the body id |
//! | `pass_unconfigured` | bool | `false` | also publish objects not in `bodies` (ids after the configured ones) |
//! | `stats_interval_s` | float | `5.0` | period of the counters line at debug level (0 = never) |
//! | `position_limit_m` | float | `1000` | a body with a coordinate beyond this (m, at most 1 km) has an unusable pose: flagged not tracked, counted, the rest of the frame kept |
//! | `source_kind` | `"vicon-udp"` or `"vrpn"` | `"vicon-udp"` | which mocap source `onav-ingest` runs |
//! | `vrpn` | table | none | the VRPN client (required when `source_kind = "vrpn"`), below |
//! | `rcvbuf_bytes` | integer | kernel default | the UDP socket's receive buffer (`SO_RCVBUF`, at most 1 GiB); what the kernel granted is logged at start (see `onav_ingest::socket`) |
//! | `rt` | table | none | `[ingest.rt]`: `fifo_priority` (1..=99), `cpu`, `mlockall`, as the loop's `[rt]`; each reported at start as taken or refused |
//!
//! With `source_kind = "vrpn"` the UDP keys (`bind`, `port`, `source`, `buffer_size`,
//! `pass_unconfigured`) are not used; `bodies` still names the bodies and fixes their ids, and
//! every body must be mapped by exactly one sensor. The `[ingest.vrpn]` table
//! ([`VrpnConfig`]):
//!
//! | key | type | default | meaning |
//! |---|---|---|---|
//! | `server` | `"host"`, `"host:port"`, `"tcp://host:port"` or `"x-vrpn://host:port"` | required | the VRPN server (Vicon Tracker, Motive), in VRPN's own forms; port 3883 if left out; IPv6 as `[addr]:port`. The client always connects over TCP (`x-vrpn://` is VRPN's default scheme, which would lob a UDP request first: the TCP port serves the same) |
//! | `sensors` | list of `{ tracker, sensor, body }` | required | tracker device name (`"Tracker0"`; a `"name@host"` form is cut at `@`), sensor id (default 0), body name from `bodies` |
//! | `occluded_after_s` | float | `0.1` | a body not reported for this long is flagged not tracked (never removed) |
//! | `rate_hz` | float | `0` | 0: a frame per mocap cycle (the reports of one cycle gathered, see `onav_wire::vrpn_client`); > 0: frames at this fixed rate |
//! | `cycle_wait_s` | float | `0.002` | how long a cycle waits for a tracker that has not reported (occluded, misspelled) before its frame goes out, and how far apart the time stamps of one cycle may lie; at most 0.1 |
//! | `reconnect_min_s` | float | `0.1` | first wait before reconnecting; doubled after each failure |
//! | `reconnect_max_s` | float | `0.25` | longest wait between attempts: a server that comes back is connected to within this (plus the connect) |
//! | `silence_timeout_s` | float | `3.0` | a connection silent this long is dropped and re-made (0 = never); the client pings the server's trackers (VRPN's keep-alive) every third of it, at most every second, so a live but quiet server always answers in time |
//!
//! ```
//! use onav_ingest::config::IngestConfig;
//! let config = IngestConfig::from_toml_str(r#"
//!     [loop]
//!     rate_hz = 100
//!     [ingest]
//!     bind = "127.0.0.1"
//!     bodies = ["jackal", "human1"]
//! "#).unwrap();
//! assert_eq!(config.port, 51001);
//! assert_eq!(config.bodies, ["jackal", "human1"]);
//!
//! let config = IngestConfig::from_toml_str(r#"
//!     [ingest]
//!     source_kind = "vrpn"
//!     bodies = ["jackal", "human1"]
//!     [ingest.vrpn]
//!     server = "192.168.10.1:3883"
//!     sensors = [
//!         { tracker = "jackal", body = "jackal" },
//!         { tracker = "hat1@192.168.10.1", sensor = 0, body = "human1" },
//!     ]
//! "#).unwrap();
//! let vrpn = config.vrpn.as_ref().unwrap();
//! assert_eq!(vrpn.server_host_port().unwrap(), ("192.168.10.1", 3883));
//! assert_eq!(vrpn.sensors[1].tracker_name(), "hat1");
//! ```

use std::net::{IpAddr, Ipv4Addr};
use std::path::Path;
use std::time::Duration;

use onav_rt::sched::RtSettings;
use serde::Deserialize;

use onav_wire::vrpn_client::{ClientSettings, TrackerSensor};
use onav_wire::{vicon, vrpn};

/// Largest `rcvbuf_bytes` accepted (1 GiB; the kernel's own limit is `INT_MAX / 2`).
pub const MAX_RCVBUF_BYTES: usize = 1 << 30;

/// The settings of `onav-ingest`.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IngestConfig {
    /// Address the UDP socket binds (default 0.0.0.0, every interface).
    #[serde(default = "default_bind")]
    pub bind: IpAddr,
    /// UDP port (default 51001, Tracker's).
    #[serde(default = "default_port")]
    pub port: u16,
    /// When set, only datagrams from this address are accepted.
    #[serde(default)]
    pub source: Option<IpAddr>,
    /// Datagram buffer size, bytes (default 1024, at most 65535); must match Tracker's setting or exceed it.
    #[serde(default = "default_buffer_size")]
    pub buffer_size: usize,
    /// Vicon object names to publish; the index in this list is the body id.
    pub bodies: Vec<String>,
    /// Also publish objects that are not in `bodies` (default false: ignored).
    #[serde(default)]
    pub pass_unconfigured: bool,
    /// Seconds between counters lines at debug level (default 5; 0 = never).
    #[serde(default = "default_stats_interval_s")]
    pub stats_interval_s: f64,
    /// A coordinate beyond this makes a pose unusable, m (default 1000, at most 1000).
    #[serde(default = "default_position_limit_m")]
    pub position_limit_m: f64,
    /// Which source runs (default the Vicon UDP stream).
    #[serde(default)]
    pub source_kind: SourceKind,
    /// The VRPN client's settings (required for [`SourceKind::Vrpn`]).
    #[serde(default)]
    pub vrpn: Option<VrpnConfig>,
    /// The UDP socket's receive buffer, bytes (`SO_RCVBUF`, see `crate::socket`); unset: the
    /// kernel's default (`net.core.rmem_default`).
    #[serde(default)]
    pub rcvbuf_bytes: Option<usize>,
    /// Real-time settings of the ingest thread (`[ingest.rt]`: SCHED_FIFO priority, CPU,
    /// mlockall), as the loop's `[rt]`; reported at start as taken or refused.
    #[serde(default)]
    pub rt: RtSettings,
}

/// The mocap source `onav-ingest` runs.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SourceKind {
    /// The Vicon Tracker UDP object stream (`"vicon-udp"`).
    #[default]
    ViconUdp,
    /// A VRPN tracker client (`"vrpn"`).
    Vrpn,
}

/// The `[ingest.vrpn]` table: the VRPN server and which tracker sensors are which bodies.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VrpnConfig {
    /// The server, `"host:port"` (or `"host"`, port 3883).
    pub server: String,
    /// Tracker sensors and the bodies they are.
    pub sensors: Vec<VrpnSensor>,
    /// A body not reported for this long is flagged not tracked, seconds (default 0.1).
    #[serde(default = "default_occluded_after_s")]
    pub occluded_after_s: f64,
    /// 0 (default): a frame per mocap cycle; above 0: frames at this fixed rate, Hz.
    #[serde(default)]
    pub rate_hz: f64,
    /// How long a cycle waits for a missing tracker, and how far apart its time stamps may lie,
    /// seconds (default 0.002).
    #[serde(default = "default_cycle_wait_s")]
    pub cycle_wait_s: f64,
    /// First wait before a reconnect, seconds (default 0.1); doubled after each failure.
    #[serde(default = "default_reconnect_min_s")]
    pub reconnect_min_s: f64,
    /// Longest wait between connection attempts, seconds (default 0.25).
    #[serde(default = "default_reconnect_max_s")]
    pub reconnect_max_s: f64,
    /// A connection that delivers no byte for this long is dropped and re-made, seconds
    /// (default 3; 0 = never).
    #[serde(default = "default_silence_timeout_s")]
    pub silence_timeout_s: f64,
}

/// One tracker sensor and the body it is.
#[derive(Clone, Debug, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VrpnSensor {
    /// The tracker device (VRPN sender) name, e.g. `"Tracker0"`, or `"Tracker0@host"` (the part
    /// from `@` on is ignored; the server comes from `server`).
    pub tracker: String,
    /// The sensor id within the tracker (default 0, what Motive and Vicon Tracker send).
    #[serde(default)]
    pub sensor: u32,
    /// The body name (one of `bodies`).
    pub body: String,
}

fn default_occluded_after_s() -> f64 {
    0.1
}
fn default_reconnect_min_s() -> f64 {
    0.1
}
fn default_reconnect_max_s() -> f64 {
    0.25
}
fn default_cycle_wait_s() -> f64 {
    0.002
}
fn default_position_limit_m() -> f64 {
    1000.0
}
fn default_silence_timeout_s() -> f64 {
    3.0
}

impl VrpnSensor {
    /// A sensor mapping.
    pub fn new(tracker: &str, sensor: u32, body: &str) -> VrpnSensor {
        VrpnSensor {
            tracker: tracker.to_owned(),
            sensor,
            body: body.to_owned(),
        }
    }

    /// The VRPN sender name: `tracker` up to any `@`.
    pub fn tracker_name(&self) -> &str {
        self.tracker
            .split_once('@')
            .map_or(self.tracker.as_str(), |(name, _)| name)
    }
}

impl VrpnConfig {
    /// A config for this server and these sensors with every default.
    pub fn new(server: &str, sensors: Vec<VrpnSensor>) -> VrpnConfig {
        VrpnConfig {
            server: server.to_owned(),
            sensors,
            occluded_after_s: default_occluded_after_s(),
            rate_hz: 0.0,
            cycle_wait_s: default_cycle_wait_s(),
            reconnect_min_s: default_reconnect_min_s(),
            reconnect_max_s: default_reconnect_max_s(),
            silence_timeout_s: default_silence_timeout_s(),
        }
    }

    /// What the VRPN protocol state ([`onav_wire::vrpn_client::VrpnClient`]) is configured
    /// with: the sensors by tracker sender name (cut at `@`), `occluded_after_s`, a frame per
    /// mocap cycle when `rate_hz` is 0 with `cycle_wait_s`, poses within 1 km (ingest sets
    /// its `position_limit_m`), and a ping every third of `silence_timeout_s`, at most every
    /// second.
    pub fn client_settings(&self) -> ClientSettings {
        let second = 1_000_000_000;
        let ping_interval_ns = match self.silence_timeout_s {
            t if t > 0.0 => ((t * 1e9 / 3.0) as u64).clamp(1, second),
            _ => second,
        };
        ClientSettings {
            sensors: self
                .sensors
                .iter()
                .map(|s| TrackerSensor::new(s.tracker_name(), s.sensor, &s.body))
                .collect(),
            occluded_after_ns: (self.occluded_after_s * 1e9) as u64,
            per_cycle: self.rate_hz <= 0.0,
            cycle_wait_ns: (self.cycle_wait_s * 1e9) as u64,
            max_position_m: vrpn::MAX_POSITION_M,
            ping_interval_ns,
        }
    }

    /// `occluded_after_s` as a duration.
    pub fn occluded_after(&self) -> Result<Duration, ConfigError> {
        duration("vrpn.occluded_after_s", self.occluded_after_s)
    }

    /// `reconnect_min_s` as a duration.
    pub fn reconnect_min(&self) -> Result<Duration, ConfigError> {
        duration("vrpn.reconnect_min_s", self.reconnect_min_s)
    }

    /// `reconnect_max_s` as a duration.
    pub fn reconnect_max(&self) -> Result<Duration, ConfigError> {
        duration("vrpn.reconnect_max_s", self.reconnect_max_s)
    }

    /// `silence_timeout_s` as a duration; `None` when 0 (never).
    pub fn silence_timeout(&self) -> Result<Option<Duration>, ConfigError> {
        let timeout = duration("vrpn.silence_timeout_s", self.silence_timeout_s)?;
        Ok((!timeout.is_zero()).then_some(timeout))
    }

    /// The period of `rate_hz`; `None` when 0 (a frame per report batch).
    pub fn rate_period(&self) -> Result<Option<Duration>, ConfigError> {
        if self.rate_hz <= 0.0 {
            return Ok(None);
        }
        duration("vrpn.rate_hz", 1.0 / self.rate_hz).map(Some)
    }

    /// The server's host and port (3883 when `server` names no port), from VRPN's own forms:
    /// `host`, `host:port`, `tcp://host:port`, `x-vrpn://host:port` (a trailing `/` allowed;
    /// `[v6]:port` for IPv6).
    pub fn server_host_port(&self) -> Result<(&str, u16), ConfigError> {
        let mut server = self.server.trim();
        if server.is_empty() {
            return Err(invalid("vrpn.server", "empty"));
        }
        if let Some((scheme, rest)) = server.split_once("://") {
            if !(scheme.eq_ignore_ascii_case("tcp") || scheme.eq_ignore_ascii_case("x-vrpn")) {
                return Err(invalid(
                    "vrpn.server",
                    format!(
                        "{scheme:?} in {:?}: the forms are host, host:port, tcp://host:port \
                         and x-vrpn://host:port",
                        self.server
                    ),
                ));
            }
            server = rest.strip_suffix('/').unwrap_or(rest);
        }
        // "[v6]:port", "host:port", "v4:port", or a bare host (a bare IPv6 address has 2+ colons).
        let (host, port) = match server.rsplit_once(':') {
            Some((host, port)) if !host.contains(':') || host.starts_with('[') => {
                let port: u16 = port.parse().map_err(|_| {
                    invalid(
                        "vrpn.server",
                        format!("{port:?} in {server:?} is not a port"),
                    )
                })?;
                (host.trim_start_matches('[').trim_end_matches(']'), port)
            }
            _ => (server, vrpn::DEFAULT_PORT),
        };
        if host.is_empty() {
            return Err(invalid("vrpn.server", format!("{server:?} names no host")));
        }
        if port == 0 {
            return Err(invalid("vrpn.server", "port 0"));
        }
        Ok((host, port))
    }

    /// Checks the table against the body list, naming the first bad field.
    pub fn validate(&self, bodies: &[String]) -> Result<(), ConfigError> {
        self.server_host_port()?;
        if self.sensors.is_empty() {
            return Err(invalid("vrpn.sensors", "at least one sensor is needed"));
        }
        for (i, s) in self.sensors.iter().enumerate() {
            let name = s.tracker_name();
            if name.is_empty() || name.len() > vrpn::MAX_NAME_LEN || name.as_bytes().contains(&0) {
                return Err(invalid(
                    format!("vrpn.sensors[{i}].tracker"),
                    format!(
                        "{:?} is not a VRPN sender name (1 to {} bytes, no NUL)",
                        s.tracker,
                        vrpn::MAX_NAME_LEN
                    ),
                ));
            }
            if s.sensor > i32::MAX as u32 {
                return Err(invalid(
                    format!("vrpn.sensors[{i}].sensor"),
                    format!("{} exceeds {}", s.sensor, i32::MAX),
                ));
            }
            if !bodies.contains(&s.body) {
                return Err(invalid(
                    format!("vrpn.sensors[{i}].body"),
                    format!("{:?} is not one of `bodies`", s.body),
                ));
            }
            if let Some(j) = self.sensors[..i]
                .iter()
                .position(|t| t.tracker_name() == name && t.sensor == s.sensor)
            {
                return Err(invalid(
                    format!("vrpn.sensors[{i}]"),
                    format!(
                        "tracker {name:?} sensor {} repeats vrpn.sensors[{j}]",
                        s.sensor
                    ),
                ));
            }
            if let Some(j) = self.sensors[..i].iter().position(|t| t.body == s.body) {
                return Err(invalid(
                    format!("vrpn.sensors[{i}].body"),
                    format!("{:?} is already vrpn.sensors[{j}]", s.body),
                ));
            }
        }
        if let Some(i) = bodies
            .iter()
            .position(|b| !self.sensors.iter().any(|s| &s.body == b))
        {
            return Err(invalid(
                format!("bodies[{i}]"),
                format!("no vrpn.sensors entry maps to {:?}", bodies[i]),
            ));
        }
        let positive = |field: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(invalid(
                    format!("vrpn.{field}"),
                    format!("{v} is not a positive number"),
                ))
            }
        };
        positive("occluded_after_s", self.occluded_after_s)?;
        positive("reconnect_min_s", self.reconnect_min_s)?;
        positive("reconnect_max_s", self.reconnect_max_s)?;
        if self.reconnect_max_s < self.reconnect_min_s {
            return Err(invalid(
                "vrpn.reconnect_max_s",
                format!(
                    "{} is below reconnect_min_s = {}",
                    self.reconnect_max_s, self.reconnect_min_s
                ),
            ));
        }
        if !(self.cycle_wait_s.is_finite() && self.cycle_wait_s > 0.0 && self.cycle_wait_s <= 0.1) {
            return Err(invalid(
                "vrpn.cycle_wait_s",
                format!(
                    "{} is not a number of seconds in (0, 0.1]",
                    self.cycle_wait_s
                ),
            ));
        }
        if !(self.rate_hz.is_finite() && (0.0..=10_000.0).contains(&self.rate_hz)) {
            return Err(invalid(
                "vrpn.rate_hz",
                format!(
                    "{} is not 0 (per batch) or a rate up to 10 kHz",
                    self.rate_hz
                ),
            ));
        }
        if !(self.silence_timeout_s.is_finite() && self.silence_timeout_s >= 0.0) {
            return Err(invalid(
                "vrpn.silence_timeout_s",
                format!("{} is not a non-negative number", self.silence_timeout_s),
            ));
        }
        // What passed the checks above is also a Duration (none is too long for one).
        self.occluded_after()?;
        self.reconnect_min()?;
        self.reconnect_max()?;
        self.silence_timeout()?;
        self.rate_period()?;
        Ok(())
    }
}

fn default_bind() -> IpAddr {
    IpAddr::V4(Ipv4Addr::UNSPECIFIED)
}
fn default_port() -> u16 {
    vicon::DEFAULT_PORT
}
fn default_buffer_size() -> usize {
    vicon::DEFAULT_BUFFER_SIZE
}
fn default_stats_interval_s() -> f64 {
    5.0
}

/// Why a configuration was refused.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("cannot read ingest config {path}: {source}")]
    Read {
        /// The file.
        path: String,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The text is not TOML of the expected shape.
    #[error("ingest config {origin}: {message}")]
    Parse {
        /// The file, or "text".
        origin: String,
        /// What the TOML parser said.
        message: String,
    },
    /// A field has a value ingest cannot run with.
    #[error("ingest config: field `{field}`: {reason}")]
    Invalid {
        /// The field (`bodies[2]`, `port`, ...).
        field: String,
        /// What is wrong.
        reason: String,
    },
}

fn invalid(field: impl Into<String>, reason: impl Into<String>) -> ConfigError {
    ConfigError::Invalid {
        field: field.into(),
        reason: reason.into(),
    }
}

/// The `seconds` of `field` as a [`Duration`], or an error naming the field (negative, NaN,
/// infinite, or more than a `Duration` holds).
fn duration(field: &str, seconds: f64) -> Result<Duration, ConfigError> {
    Duration::try_from_secs_f64(seconds).map_err(|e| {
        invalid(
            field,
            format!("{seconds:?} is not a duration in seconds ({e})"),
        )
    })
}

impl IngestConfig {
    /// A config for these bodies with every default.
    pub fn with_bodies<S: AsRef<str>>(bodies: &[S]) -> IngestConfig {
        IngestConfig {
            bind: default_bind(),
            port: default_port(),
            source: None,
            buffer_size: default_buffer_size(),
            bodies: bodies.iter().map(|b| b.as_ref().to_owned()).collect(),
            pass_unconfigured: false,
            stats_interval_s: default_stats_interval_s(),
            position_limit_m: default_position_limit_m(),
            source_kind: SourceKind::ViconUdp,
            vrpn: None,
            rcvbuf_bytes: None,
            rt: RtSettings::default(),
        }
    }

    /// A VRPN config for these bodies and this `[vrpn]` table, every other key at its default.
    pub fn with_vrpn<S: AsRef<str>>(bodies: &[S], vrpn: VrpnConfig) -> IngestConfig {
        IngestConfig {
            source_kind: SourceKind::Vrpn,
            vrpn: Some(vrpn),
            ..IngestConfig::with_bodies(bodies)
        }
    }

    /// Parses TOML text: a stack config's `[ingest]` table when there is one, else the whole text
    /// as a bare ingest config. The result is validated.
    pub fn from_toml_str(text: &str) -> Result<IngestConfig, ConfigError> {
        Self::parse_toml(text, "text")
    }

    /// Reads and parses a config file (see [`IngestConfig::from_toml_str`]).
    pub fn load(path: &Path) -> Result<IngestConfig, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            path: path.display().to_string(),
            source,
        })?;
        Self::parse_toml(&text, &path.display().to_string())
    }

    fn parse_toml(text: &str, origin: &str) -> Result<IngestConfig, ConfigError> {
        let parse_error = |message: String| ConfigError::Parse {
            origin: origin.to_owned(),
            message,
        };
        let mut table: toml::Table =
            toml::from_str(text).map_err(|e| parse_error(e.to_string()))?;
        let config: IngestConfig = match table.remove("ingest") {
            Some(toml::Value::Table(ingest)) => ingest
                .try_into()
                .map_err(|e: toml::de::Error| parse_error(format!("[ingest]: {e}")))?,
            Some(_) => return Err(parse_error("`ingest` is not a table".into())),
            None => toml::Value::Table(table)
                .try_into()
                .map_err(|e: toml::de::Error| {
                    parse_error(format!(
                        "no [ingest] table, and not a bare ingest config either: {e}"
                    ))
                })?,
        };
        config.validate()?;
        Ok(config)
    }

    /// `stats_interval_s` as a duration (zero: never).
    pub fn stats_interval(&self) -> Result<Duration, ConfigError> {
        duration("stats_interval_s", self.stats_interval_s)
    }

    /// Checks every field, naming the first bad one.
    pub fn validate(&self) -> Result<(), ConfigError> {
        if self.port == 0 {
            return Err(invalid("port", "must not be 0"));
        }
        if let Some(source) = self.source {
            if source.is_unspecified() {
                return Err(invalid(
                    "source",
                    format!("{source} matches no sender; leave `source` out to accept any"),
                ));
            }
        }
        if self.bodies.is_empty() {
            return Err(invalid("bodies", "at least one body is needed"));
        }
        if let Some(bytes) = self.rcvbuf_bytes {
            if bytes == 0 || bytes > MAX_RCVBUF_BYTES {
                return Err(invalid(
                    "rcvbuf_bytes",
                    format!("must be within 1..={MAX_RCVBUF_BYTES}, got {bytes}"),
                ));
            }
        }
        self.rt
            .validate()
            .map_err(|e| invalid("rt", e.to_string()))?;
        if self.bodies.len() > vicon::MAX_OBJECTS {
            return Err(invalid(
                "bodies",
                format!(
                    "{} bodies, at most {} fit a mocap frame",
                    self.bodies.len(),
                    vicon::MAX_OBJECTS
                ),
            ));
        }
        for (i, name) in self.bodies.iter().enumerate() {
            vicon::check_name(name).map_err(|e| invalid(format!("bodies[{i}]"), e.to_string()))?;
            if let Some(j) = self.bodies[..i].iter().position(|b| b == name) {
                return Err(invalid(
                    format!("bodies[{i}]"),
                    format!("{name:?} repeats bodies[{j}]"),
                ));
            }
        }
        let needed = vicon::encoded_len(self.bodies.len());
        if self.buffer_size < needed || self.buffer_size > vicon::MAX_BUFFER_SIZE {
            return Err(invalid(
                "buffer_size",
                format!(
                    "{} bytes; {} bodies need {needed} to {} bytes",
                    self.buffer_size,
                    self.bodies.len(),
                    vicon::MAX_BUFFER_SIZE
                ),
            ));
        }
        if !(self.stats_interval_s.is_finite() && self.stats_interval_s >= 0.0) {
            return Err(invalid(
                "stats_interval_s",
                format!(
                    "{} is not a non-negative number of seconds",
                    self.stats_interval_s
                ),
            ));
        }
        self.stats_interval()?;
        if !(self.position_limit_m.is_finite()
            && self.position_limit_m > 0.0
            && self.position_limit_m <= vrpn::MAX_POSITION_M)
        {
            return Err(invalid(
                "position_limit_m",
                format!(
                    "{} is not a distance in metres in (0, {}]",
                    self.position_limit_m,
                    vrpn::MAX_POSITION_M
                ),
            ));
        }
        match (&self.vrpn, self.source_kind) {
            (Some(vrpn), _) => vrpn.validate(&self.bodies)?,
            (None, SourceKind::Vrpn) => {
                return Err(invalid(
                    "vrpn",
                    "source_kind = \"vrpn\" needs an [ingest.vrpn] table",
                ))
            }
            (None, SourceKind::ViconUdp) => {}
        }
        Ok(())
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // Tests may unwrap (shop rule).
mod tests {
    use super::*;

    fn field_of(text: &str) -> String {
        match IngestConfig::from_toml_str(text) {
            Err(ConfigError::Invalid { field, .. }) => field,
            other => panic!("expected an invalid field, got {other:?}"),
        }
    }

    #[test]
    fn a_bare_config_gets_the_lab_defaults() {
        let c = IngestConfig::from_toml_str(r#"bodies = ["jackal"]"#).unwrap();
        assert_eq!(c.bind, IpAddr::V4(Ipv4Addr::UNSPECIFIED));
        assert_eq!(c.port, 51001);
        assert_eq!(c.buffer_size, 1024);
        assert_eq!(c.source, None);
        assert!(!c.pass_unconfigured);
    }

    #[test]
    fn the_ingest_table_of_a_stack_config_is_read_and_the_rest_ignored() {
        let c = IngestConfig::from_toml_str(
            r#"
            name = "sim"
            [loop]
            rate_hz = 100
            [ingest]
            bind = "127.0.0.1"
            port = 52000
            source = "127.0.0.1"
            buffer_size = 512
            bodies = ["jackal", "human1", "human2"]
            pass_unconfigured = true
            "#,
        )
        .unwrap();
        assert_eq!(c.bind, "127.0.0.1".parse::<IpAddr>().unwrap());
        assert_eq!(c.port, 52000);
        assert_eq!(c.source, Some("127.0.0.1".parse().unwrap()));
        assert_eq!(c.buffer_size, 512);
        assert_eq!(c.bodies.len(), 3);
        assert!(c.pass_unconfigured);
    }

    #[test]
    fn unknown_fields_are_refused() {
        let err =
            IngestConfig::from_toml_str("[ingest]\nbodies = [\"a\"]\nprot = 1\n").unwrap_err();
        assert!(err.to_string().contains("prot"), "{err}");
        let err = IngestConfig::from_toml_str("[loop]\nrate_hz = 1\n").unwrap_err();
        assert!(err.to_string().contains("no [ingest] table"), "{err}");
    }

    #[test]
    fn bad_values_name_their_field() {
        assert_eq!(field_of("bodies = []"), "bodies");
        assert_eq!(field_of(r#"bodies = ["a", "b", "a"]"#), "bodies[2]");
        assert_eq!(field_of(r#"bodies = ["a", ""]"#), "bodies[1]");
        assert_eq!(
            field_of(r#"bodies = ["a_name_that_is_longer_than_24"]"#),
            "bodies[0]"
        );
        assert_eq!(field_of("port = 0\nbodies = [\"a\"]"), "port");
        assert_eq!(
            field_of("buffer_size = 65536\nbodies = [\"a\"]"),
            "buffer_size"
        );
        assert_eq!(
            field_of("buffer_size = 50\nbodies = [\"a\"]"),
            "buffer_size"
        );
        assert_eq!(field_of("source = \"0.0.0.0\"\nbodies = [\"a\"]"), "source");
        for limit in ["0", "-1", "1001", "inf"] {
            assert_eq!(
                field_of(&format!("position_limit_m = {limit}\nbodies = [\"a\"]")),
                "position_limit_m",
                "{limit}"
            );
        }
        let c = IngestConfig::from_toml_str("position_limit_m = 20\nbodies = [\"a\"]").unwrap();
        assert_eq!(c.position_limit_m, 20.0);
        for seconds in ["-1.0", "inf", "nan", "1e300"] {
            assert_eq!(
                field_of(&format!("stats_interval_s = {seconds}\nbodies = [\"a\"]")),
                "stats_interval_s",
                "{seconds}"
            );
        }
        let many: Vec<String> = (0..33).map(|i| format!("\"h{i}\"")).collect();
        assert_eq!(
            field_of(&format!("bodies = [{}]", many.join(","))),
            "bodies"
        );
    }

    const VRPN: &str = r#"
        source_kind = "vrpn"
        bodies = ["jackal", "h1"]
        [vrpn]
        server = "127.0.0.1:3883"
        sensors = [
            { tracker = "Tracker0", sensor = 0, body = "jackal" },
            { tracker = "Tracker0@127.0.0.1", sensor = 1, body = "h1" },
        ]
    "#;

    #[test]
    fn the_source_kind_defaults_to_vicon_udp_and_vrpn_reads_its_table() {
        let c = IngestConfig::from_toml_str(r#"bodies = ["jackal"]"#).unwrap();
        assert_eq!((c.source_kind, c.vrpn), (SourceKind::ViconUdp, None));
        let c = IngestConfig::from_toml_str(VRPN).unwrap();
        assert_eq!(c.source_kind, SourceKind::Vrpn);
        let v = c.vrpn.unwrap();
        assert_eq!(v.server_host_port().unwrap(), ("127.0.0.1", 3883));
        assert_eq!(v.sensors[1], VrpnSensor::new("Tracker0@127.0.0.1", 1, "h1"));
        assert_eq!(v.sensors[1].tracker_name(), "Tracker0");
        assert_eq!(
            (
                v.occluded_after_s,
                v.rate_hz,
                v.reconnect_min_s,
                v.reconnect_max_s,
                v.cycle_wait_s
            ),
            (0.1, 0.0, 0.1, 0.25, 0.002)
        );
        let settings = v.client_settings();
        assert!(settings.per_cycle);
        assert_eq!(settings.cycle_wait_ns, 2_000_000);
        assert_eq!(
            settings.ping_interval_ns, 1_000_000_000,
            "3 s / 3, at most 1 s"
        );
        assert_eq!(v.silence_timeout_s, 3.0);
        // In a stack config too.
        let stack = format!(
            "[loop]\nrate_hz = 100\n[ingest]\n{}",
            VRPN.replace("[vrpn]", "[ingest.vrpn]")
        );
        assert_eq!(
            IngestConfig::from_toml_str(&stack).unwrap().source_kind,
            SourceKind::Vrpn
        );
    }

    #[test]
    fn server_addresses_take_the_default_port_and_ipv6() {
        let host_port = |server: &str| {
            VrpnConfig::new(server, vec![])
                .server_host_port()
                .map(|(h, p)| (h.to_owned(), p))
        };
        assert_eq!(host_port("vicon-pc").unwrap(), ("vicon-pc".into(), 3883));
        assert_eq!(
            host_port("vicon-pc:4000").unwrap(),
            ("vicon-pc".into(), 4000)
        );
        assert_eq!(host_port("[::1]:3884").unwrap(), ("::1".into(), 3884));
        assert_eq!(host_port("::1").unwrap(), ("::1".into(), 3883));
        // VRPN's own forms.
        assert_eq!(
            host_port("tcp://vicon-pc:3884").unwrap(),
            ("vicon-pc".into(), 3884)
        );
        assert_eq!(
            host_port("x-vrpn://192.168.10.1").unwrap(),
            ("192.168.10.1".into(), 3883)
        );
        assert_eq!(
            host_port("TCP://vicon-pc/").unwrap(),
            ("vicon-pc".into(), 3883)
        );
        assert_eq!(host_port("tcp://[::1]:3885").unwrap(), ("::1".into(), 3885));
        assert!(host_port("file://trial.vrpn").is_err());
        assert!(host_port("tcp://").is_err());
        assert!(host_port("").is_err());
        assert!(host_port(":3883").is_err());
        assert!(host_port("host:70000").is_err());
        assert!(host_port("host:0").is_err());
    }

    #[test]
    fn bad_vrpn_values_name_their_field() {
        let with = |from: &str, to: &str| {
            assert!(VRPN.contains(from), "{from}");
            field_of(&VRPN.replace(from, to))
        };
        assert_eq!(field_of("source_kind = \"vrpn\"\nbodies = [\"a\"]"), "vrpn");
        assert!(
            IngestConfig::from_toml_str("source_kind = \"optitrack\"\nbodies = [\"a\"]")
                .unwrap_err()
                .to_string()
                .contains("optitrack")
        );
        assert_eq!(with("127.0.0.1:3883", "127.0.0.1:x"), "vrpn.server");
        assert_eq!(
            with("body = \"h1\"", "body = \"h2\""),
            "vrpn.sensors[1].body"
        );
        assert_eq!(
            with("body = \"h1\"", "body = \"jackal\""),
            "vrpn.sensors[1].body"
        );
        assert_eq!(with("sensor = 1", "sensor = 0"), "vrpn.sensors[1]");
        assert_eq!(
            with("tracker = \"Tracker0\"", "tracker = \"@host\""),
            "vrpn.sensors[0].tracker"
        );
        assert_eq!(
            with("sensor = 1", "sensor = 4294967295"),
            "vrpn.sensors[1].sensor"
        );
        assert_eq!(
            with(
                "bodies = [\"jackal\", \"h1\"]",
                "bodies = [\"jackal\", \"h1\", \"h2\"]"
            ),
            "bodies[2]"
        );
        assert_eq!(
            with("[vrpn]", "[vrpn]\noccluded_after_s = 0"),
            "vrpn.occluded_after_s"
        );
        assert_eq!(with("[vrpn]", "[vrpn]\nrate_hz = -1"), "vrpn.rate_hz");
        for wait in ["0", "0.5", "nan"] {
            assert_eq!(
                with("[vrpn]", &format!("[vrpn]\ncycle_wait_s = {wait}")),
                "vrpn.cycle_wait_s"
            );
        }
        assert_eq!(
            with("127.0.0.1:3883", "udp://127.0.0.1:3883"),
            "vrpn.server"
        );
        assert_eq!(
            with("[vrpn]", "[vrpn]\nreconnect_min_s = 3.0"),
            "vrpn.reconnect_max_s"
        );
        assert_eq!(
            with("[vrpn]", "[vrpn]\nsilence_timeout_s = -1"),
            "vrpn.silence_timeout_s"
        );
        // Seconds beyond what a Duration holds (or infinite) are refused, naming the field,
        // rather than panicking when the client starts.
        for field in ["occluded_after_s", "reconnect_max_s", "silence_timeout_s"] {
            for seconds in ["inf", "1e300"] {
                assert_eq!(
                    with("[vrpn]", &format!("[vrpn]\n{field} = {seconds}")),
                    format!("vrpn.{field}"),
                    "{seconds}"
                );
            }
        }
        let err = IngestConfig::from_toml_str(
            &VRPN.replace("[vrpn]", "[vrpn]\nsilence_timeout_s = 1e300"),
        )
        .unwrap_err();
        assert!(err.to_string().contains("not a duration"), "{err}");
        let err = IngestConfig::from_toml_str(&VRPN.replace("[vrpn]", "[vrpn]\nserver_port = 1"))
            .unwrap_err();
        assert!(err.to_string().contains("server_port"), "{err}");
    }

    #[test]
    fn a_missing_file_is_a_clear_error() {
        let err = IngestConfig::load(Path::new("/nonexistent/ingest.toml")).unwrap_err();
        assert!(
            err.to_string().contains("/nonexistent/ingest.toml"),
            "{err}"
        );
    }
}
