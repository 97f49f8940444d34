//! What is known about a trial before its first message ([`TrialMeta`]: name, scenario, host,
//! parameters, the attached configuration, the start time), and the text forms the file
//! carries: trial file names and UTC times (no calendar crate: the conversion is Howard
//! Hinnant's `civil_from_days`).

use onav_bus::clock::WallClock;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::{Duration, SystemTime, UNIX_EPOCH};

/// A file attached to the trial (the configuration).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct AttachedFile {
    /// The file's name (no directories).
    pub name: String,
    /// Its media type (`application/toml`, `application/json`, `text/plain`).
    pub media_type: String,
    /// Its bytes.
    pub data: Vec<u8>,
}

/// When a trial started, on both clocks (the `onav` metadata's `start_unix_ns` and
/// `start_monotonic_ns`), read back to back: the pair is the trial's one clock offset
/// (`clock_offset_ns` = unix - monotonic), applied to every stamp that leaves the stack (log
/// and publish times, `/tf` header stamps), so times never step inside a trial.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TrialStart {
    /// Wall-clock time, Unix ns.
    pub unix_ns: u64,
    /// CLOCK_MONOTONIC, ns (the clock of the payloads' stamps).
    pub monotonic_ns: u64,
    /// How closely the pair was read: the gap between the two monotonic reads around the
    /// wall-clock read, ns ([`WallClock::gap_ns`]; 0 when not known).
    pub gap_ns: u64,
}

impl TrialStart {
    /// Now, on both clocks: the best of a few back-to-back reads ([`WallClock::measure`]).
    pub fn now() -> TrialStart {
        TrialStart::from_clock(WallClock::measure())
    }

    /// The start of a measured wall clock.
    pub fn from_clock(clock: WallClock) -> TrialStart {
        TrialStart {
            unix_ns: clock.unix_ns,
            monotonic_ns: clock.monotonic_ns,
            gap_ns: clock.gap_ns,
        }
    }

    /// The trial's clock offset (CLOCK_MONOTONIC to Unix ns).
    pub fn clock(&self) -> WallClock {
        WallClock {
            unix_ns: self.unix_ns,
            monotonic_ns: self.monotonic_ns,
            gap_ns: self.gap_ns,
        }
    }

    /// The wall-clock time.
    pub fn system_time(&self) -> SystemTime {
        UNIX_EPOCH + Duration::from_nanos(self.unix_ns)
    }
}

/// What is known about a trial before it starts: written as metadata and attachment.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct TrialMeta {
    /// Short name, part of the file name (sanitised to `[A-Za-z0-9._-]`).
    pub name: String,
    /// The scenario (the config's `scenario` / `scenario.name` if it has one, else the name).
    pub scenario: String,
    /// Parameters as dotted key/values (the config file flattened).
    pub parameters: BTreeMap<String, String>,
    /// The host name.
    pub host: String,
    /// The configuration file, attached as it is.
    pub config: Option<AttachedFile>,
    /// More key/values for the `onav` metadata record (a recovered copy notes its source).
    pub notes: BTreeMap<String, String>,
    /// When the trial started; None: when its file is created (a recovered copy keeps the
    /// start of the trial it copies).
    pub start: Option<TrialStart>,
}

/// The configuration file could not be read or parsed.
#[derive(Debug, thiserror::Error)]
pub enum ConfigFileError {
    /// The file could not be read.
    #[error("cannot read config {path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// A `.toml` file that is not TOML.
    #[error("config {path} is not valid TOML: {source}")]
    Toml {
        /// The file.
        path: PathBuf,
        /// The parse error.
        source: toml::de::Error,
    },
    /// A `.json` file that is not JSON.
    #[error("config {path} is not valid JSON: {source}")]
    Json {
        /// The file.
        path: PathBuf,
        /// The parse error.
        source: serde_json::Error,
    },
}

impl TrialMeta {
    /// A trial named `name` on this host, scenario = name, no parameters, no config, starting
    /// when its file is created.
    pub fn new(name: &str) -> TrialMeta {
        TrialMeta {
            name: name.to_owned(),
            scenario: name.to_owned(),
            parameters: BTreeMap::new(),
            host: host_name(),
            config: None,
            notes: BTreeMap::new(),
            start: None,
        }
    }

    /// Attaches the configuration file at `path` and records its contents as parameters
    /// (`.toml` and `.json` files are parsed and flattened to dotted keys; other files are
    /// only attached). A `scenario` string key, or `scenario.name`, becomes the scenario.
    pub fn with_config_file(mut self, path: &Path) -> Result<TrialMeta, ConfigFileError> {
        let data = std::fs::read(path).map_err(|source| ConfigFileError::Read {
            path: path.to_owned(),
            source,
        })?;
        let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("");
        let (media_type, tree) = match ext {
            "toml" => {
                let text = String::from_utf8_lossy(&data);
                let value: toml::Value =
                    toml::from_str(&text).map_err(|source| ConfigFileError::Toml {
                        path: path.to_owned(),
                        source,
                    })?;
                (
                    "application/toml",
                    serde_json::to_value(value).unwrap_or_default(),
                )
            }
            "json" => {
                let value: serde_json::Value =
                    serde_json::from_slice(&data).map_err(|source| ConfigFileError::Json {
                        path: path.to_owned(),
                        source,
                    })?;
                ("application/json", value)
            }
            _ => ("text/plain", serde_json::Value::Null),
        };
        flatten_into("", &tree, &mut self.parameters);
        if let Some(s) = self
            .parameters
            .get("scenario")
            .or_else(|| self.parameters.get("scenario.name"))
        {
            self.scenario = s.clone();
        }
        let name = path
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| "config".to_owned());
        self.config = Some(AttachedFile {
            name,
            media_type: media_type.to_owned(),
            data,
        });
        Ok(self)
    }
}

/// Flattens a JSON tree into dotted keys (arrays as JSON text, strings unquoted).
fn flatten_into(prefix: &str, value: &serde_json::Value, out: &mut BTreeMap<String, String>) {
    match value {
        serde_json::Value::Null => {}
        serde_json::Value::Object(map) => {
            for (k, v) in map {
                let key = if prefix.is_empty() {
                    k.clone()
                } else {
                    format!("{prefix}.{k}")
                };
                flatten_into(&key, v, out);
            }
        }
        serde_json::Value::String(s) => {
            out.insert(prefix.to_owned(), s.clone());
        }
        other => {
            out.insert(prefix.to_owned(), other.to_string());
        }
    }
}

/// This host's name (`/proc/sys/kernel/hostname`), or "unknown".
pub fn host_name() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .map(|s| s.trim().to_owned())
        .ok()
        .filter(|s| !s.is_empty())
        .unwrap_or_else(|| "unknown".to_owned())
}

/// UTC calendar date and time of a Unix time: (year, month, day, hour, minute, second).
pub fn utc_civil(unix_secs: i64) -> (i64, u32, u32, u32, u32, u32) {
    let days = unix_secs.div_euclid(86_400);
    let secs = unix_secs.rem_euclid(86_400);
    // Howard Hinnant's civil_from_days.
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = (doy - (153 * mp + 2) / 5 + 1) as u32;
    let month = if mp < 10 { mp + 3 } else { mp - 9 } as u32;
    let year = yoe + era * 400 + i64::from(month <= 2);
    (
        year,
        month,
        day,
        (secs / 3600) as u32,
        (secs / 60 % 60) as u32,
        (secs % 60) as u32,
    )
}

/// Unix nanoseconds of a wall-clock time (before 1970 counts as 1970).
pub(crate) fn unix_ns(t: SystemTime) -> u64 {
    t.duration_since(UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(0)
}

/// `trial-YYYYmmdd-HHMMSS-<name>.mcap` for a start time (UTC) and a trial name (characters
/// other than `[A-Za-z0-9._-]` become `_`; an empty name becomes `trial`).
pub fn trial_file_name(start: SystemTime, name: &str) -> String {
    let (y, mo, d, h, mi, s) = utc_civil((unix_ns(start) / 1_000_000_000) as i64);
    let mut clean: String = name
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || matches!(c, '.' | '_' | '-') {
                c
            } else {
                '_'
            }
        })
        .collect();
    if clean.is_empty() {
        clean.push_str("trial");
    }
    format!("trial-{y:04}{mo:02}{d:02}-{h:02}{mi:02}{s:02}-{clean}.mcap")
}

/// ISO 8601 UTC text of a Unix time in ns, to the nanosecond.
pub(crate) fn utc_text(unix_ns: u64) -> String {
    let (y, mo, d, h, mi, s) = utc_civil((unix_ns / 1_000_000_000) as i64);
    format!(
        "{y:04}-{mo:02}-{d:02}T{h:02}:{mi:02}:{s:02}.{:09}Z",
        unix_ns % 1_000_000_000
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn file_names_are_utc_and_sanitised() {
        let t = UNIX_EPOCH + Duration::from_secs(1_709_251_199); // 2024-02-29 23:59:59 UTC
        assert_eq!(
            trial_file_name(t, "head on/1"),
            "trial-20240229-235959-head_on_1.mcap"
        );
        assert_eq!(
            trial_file_name(UNIX_EPOCH, ""),
            "trial-19700101-000000-trial.mcap"
        );
        assert_eq!(utc_civil(951_782_400), (2000, 2, 29, 0, 0, 0));
        assert_eq!(utc_civil(-1), (1969, 12, 31, 23, 59, 59));
        assert_eq!(
            utc_text(1_709_251_199_000_000_007),
            "2024-02-29T23:59:59.000000007Z"
        );
    }
}
