//! One trial to one MCAP file ([`TrialWriter`]), and back ([`read_trial`], [`TrialReader`]).
//!
//! A trial file holds:
//! - every [`Channel`] (schemas and channels registered once, at creation, so even a silent
//!   channel is listed), each message with log time = publish time = the payload's publish
//!   stamp ([`Logged::log_time_ns`], CLOCK_MONOTONIC ns) and sequence = the payload's `seq`
//!   truncated to `u32` (it wraps after 2^32 messages of one publisher: about 500 days at
//!   100 Hz; the full `seq` is in the message itself);
//! - metadata record `onav` (scenario, name, host, software version, start time as UTC text,
//!   Unix ns and CLOCK_MONOTONIC ns, writer options), `parameters` (the configuration as
//!   dotted key/values) and, written by [`TrialWriter::finish`], `onav_counts` (per channel:
//!   written, drops, restarts, lost);
//! - the configuration file as an attachment.
//!
//! Chunks are zstd by default, 128 KiB uncompressed target, and [`TrialWriter::maybe_flush`]
//! closes the open chunk at most every 100 ms, so a `kill -9` loses at most that much: the
//! closed chunks of an unfinished file (no footer) still stream out of [`TrialReader`] and of
//! Python's `NonSeekingReader(..., log_time_order=False)`.
//!
//! Drops: per channel, the writer counts the gaps in `seq` it sees (per publisher: trial
//! events by origin). A `seq` that goes back, or repeats, is a publisher restart, counted in
//! `restarts`, not a gap. A write error (disk full, file gone) never panics: the first one is
//! returned as a [`WriteError`] naming the path and the OS error, the writer is then failed and
//! counts every later message as `lost` instead of writing it.

use crate::schema::{encode_tf, Channel, Logged, LoggedMessage, Sample, Twist};
use crate::schema::{DecodeError, DEFAULT_TF_FRAME, MESSAGE_ENCODING, SCHEMA_ENCODING};
use onav_bus::{DriveCommand, MocapFrame, NavState, TickTiming, TrialEvent};
use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufReader, BufWriter, Read, Write};
use std::path::{Path, PathBuf};
use std::time::{Duration, SystemTime, UNIX_EPOCH};

/// Default uncompressed chunk size target, bytes.
pub const DEFAULT_CHUNK_SIZE: u64 = 128 * 1024;
/// Default interval between timed flushes.
pub const DEFAULT_FLUSH_INTERVAL: Duration = Duration::from_millis(100);

/// Chunk compression of a trial file.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Compression {
    /// zstd (the default).
    Zstd,
    /// lz4 (faster, larger).
    Lz4,
    /// No compression.
    None,
}

impl Compression {
    /// The name written in the `onav` metadata.
    pub fn as_str(self) -> &'static str {
        match self {
            Compression::Zstd => "zstd",
            Compression::Lz4 => "lz4",
            Compression::None => "none",
        }
    }

    fn to_mcap(self) -> Option<mcap::Compression> {
        match self {
            Compression::Zstd => Some(mcap::Compression::Zstd),
            Compression::Lz4 => Some(mcap::Compression::Lz4),
            Compression::None => None,
        }
    }
}

/// How a [`TrialWriter`] writes.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WriterOptions {
    /// Uncompressed chunk size target, bytes (default 128 KiB; 4 KiB to 16 MiB accepted, 64 to
    /// 256 KiB recommended).
    pub chunk_size: u64,
    /// Interval of the timed flush, ms (default 100; 0 flushes at every `maybe_flush`).
    pub flush_ms: u64,
    /// Chunk compression (default zstd).
    pub compression: Compression,
    /// Parent frame of the `/tf` transforms (default "world").
    pub tf_frame_id: String,
    /// Also write `/cmd_vel` (Twist) and `/tf` (TFMessage) for Foxglove (default true).
    pub ros_channels: bool,
}

impl Default for WriterOptions {
    fn default() -> Self {
        WriterOptions {
            chunk_size: DEFAULT_CHUNK_SIZE,
            flush_ms: DEFAULT_FLUSH_INTERVAL.as_millis() as u64,
            compression: Compression::Zstd,
            tf_frame_id: DEFAULT_TF_FRAME.to_owned(),
            ros_channels: true,
        }
    }
}

/// A [`WriterOptions`] field out of range.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("writer option `{field}`: {reason}")]
pub struct OptionsError {
    /// The field.
    pub field: &'static str,
    /// What is wrong with it.
    pub reason: String,
}

impl WriterOptions {
    /// Checks every field, naming the first bad one.
    pub fn validate(&self) -> Result<(), OptionsError> {
        if !(4 * 1024..=16 * 1024 * 1024).contains(&self.chunk_size) {
            return Err(OptionsError {
                field: "chunk_size",
                reason: format!("{} bytes is outside 4 KiB ..= 16 MiB", self.chunk_size),
            });
        }
        if self.flush_ms > 60_000 {
            return Err(OptionsError {
                field: "flush_ms",
                reason: format!("{} ms is more than a minute", self.flush_ms),
            });
        }
        if self.tf_frame_id.is_empty() {
            return Err(OptionsError {
                field: "tf_frame_id",
                reason: "must not be empty".to_owned(),
            });
        }
        Ok(())
    }
}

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
    /// A trial named `name` on this host, scenario = name, no parameters, no config.
    pub fn new(name: &str) -> TrialMeta {
        TrialMeta {
            name: name.to_owned(),
            scenario: name.to_owned(),
            parameters: BTreeMap::new(),
            host: host_name(),
            config: None,
            notes: BTreeMap::new(),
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

/// Unix seconds and nanoseconds of a wall-clock time (before 1970 counts as 1970).
fn unix_ns(t: SystemTime) -> u64 {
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

/// ISO 8601 UTC text of a wall-clock time, to the nanosecond.
fn utc_text(t: SystemTime) -> String {
    let ns = unix_ns(t);
    let (y, mo, d, h, mi, s) = utc_civil((ns / 1_000_000_000) as i64);
    format!(
        "{y:04}-{mo:02}-{d:02}T{h:02}:{mi:02}:{s:02}.{:09}Z",
        ns % 1_000_000_000
    )
}

/// A trial file could not be created or written.
#[derive(Debug, thiserror::Error)]
pub enum WriteError {
    /// The options are out of range.
    #[error(transparent)]
    Options(#[from] OptionsError),
    /// The file could not be created (directory missing, no permission, read-only disk).
    #[error("cannot create trial file {path}: {source}")]
    Create {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// Writing failed (disk full, I/O error): the OS error.
    #[error("cannot write trial file {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// The MCAP writer refused (not an OS error).
    #[error("MCAP error writing {path}: {source}")]
    Mcap {
        /// The file.
        path: PathBuf,
        /// The MCAP crate's error.
        source: mcap::McapError,
    },
}

impl WriteError {
    fn from_mcap(path: &Path, err: mcap::McapError) -> WriteError {
        match err {
            mcap::McapError::Io(source) => WriteError::Io {
                path: path.to_owned(),
                source,
            },
            source => WriteError::Mcap {
                path: path.to_owned(),
                source,
            },
        }
    }

    /// The OS error, when there is one (`ENOSPC` for a full disk).
    pub fn os_error(&self) -> Option<&std::io::Error> {
        match self {
            WriteError::Create { source, .. } | WriteError::Io { source, .. } => Some(source),
            _ => None,
        }
    }
}

/// Per-channel counts of one trial file.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct ChannelCounts {
    /// Messages written.
    pub written: u64,
    /// Messages missing from the publishers' `seq` (gaps), seen by the logger.
    pub drops: u64,
    /// Times a publisher's `seq` went back or repeated (a restarted publisher).
    pub restarts: u64,
    /// Messages not written because of an earlier write error.
    pub lost: u64,
}

/// Last `seq` seen per publisher of one channel (keys above 7 share the last slot).
#[derive(Clone, Copy, Debug, Default)]
struct GapTracker {
    last: [Option<u64>; 8],
}

impl GapTracker {
    /// Notes `seq` from publisher `key`: returns (missing messages, restarted).
    fn note(&mut self, key: u32, seq: u64) -> (u64, bool) {
        let slot = &mut self.last[(key as usize).min(7)];
        let out = match *slot {
            None => (0, false),
            Some(last) if seq > last => (seq - last - 1, false),
            Some(_) => (0, true),
        };
        *slot = Some(seq);
        out
    }
}

/// What [`TrialWriter::finish`] reports.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct TrialSummary {
    /// The file.
    pub path: PathBuf,
    /// Counts per channel, indexed by [`Channel::index`].
    pub counts: [ChannelCounts; 7],
}

impl TrialSummary {
    /// The counts of one channel.
    pub fn channel(&self, channel: Channel) -> ChannelCounts {
        self.counts[channel.index()]
    }

    /// Lines `COUNTS <topic> written=N drops=N restarts=N lost=N`, one per channel.
    pub fn count_lines(&self) -> Vec<String> {
        Channel::ALL
            .iter()
            .map(|&c| {
                let n = self.channel(c);
                format!(
                    "COUNTS {} written={} drops={} restarts={} lost={}",
                    c.topic(),
                    n.written,
                    n.drops,
                    n.restarts,
                    n.lost
                )
            })
            .collect()
    }
}

/// [`TrialWriter::finish`] failed: the error, and the counts up to it.
#[derive(Debug, thiserror::Error)]
#[error("{error}")]
pub struct FinishError {
    /// The first write error of the file.
    pub error: WriteError,
    /// The counts (the file is incomplete: read it with [`TrialReader`]).
    pub summary: Box<TrialSummary>,
}

/// Where a [`TrialWriter`] writes: a file (the default), or anything seekable for tests and
/// benchmarks.
pub trait Sink: Write + std::io::Seek {
    /// Flushes and makes the bytes durable (for a file: `fsync` of the data).
    fn sync(self) -> std::io::Result<()>;
}

impl Sink for BufWriter<File> {
    fn sync(self) -> std::io::Result<()> {
        let file = self.into_inner().map_err(|e| e.into_error())?;
        file.sync_data()
    }
}

impl Sink for std::io::Cursor<Vec<u8>> {
    fn sync(self) -> std::io::Result<()> {
        Ok(())
    }
}

/// Writes one trial into one MCAP file (see the [module docs](self)).
pub struct TrialWriter<W: Sink = BufWriter<File>> {
    path: PathBuf,
    mcap: mcap::Writer<W>,
    channel_ids: [u16; 7],
    buf: Vec<u8>,
    counts: [ChannelCounts; 7],
    gaps: [GapTracker; 7],
    options: WriterOptions,
    flush_interval_ns: u64,
    last_flush_ns: u64,
    unflushed: bool,
    error: Option<WriteError>,
    start_monotonic_ns: u64,
}

impl TrialWriter<BufWriter<File>> {
    /// Creates `dir/trial-YYYYmmdd-HHMMSS-<name>.mcap` (UTC now; `-2`, `-3`, ... appended if the
    /// name is taken) and writes the header, schemas, channels, metadata and attachment.
    pub fn create(
        dir: &Path,
        meta: &TrialMeta,
        options: &WriterOptions,
    ) -> Result<TrialWriter, WriteError> {
        options.validate()?;
        let start = SystemTime::now();
        let base = trial_file_name(start, &meta.name);
        let stem = base.trim_end_matches(".mcap");
        let mut n = 1;
        loop {
            let path = if n == 1 {
                dir.join(&base)
            } else {
                dir.join(format!("{stem}-{n}.mcap"))
            };
            match std::fs::OpenOptions::new()
                .write(true)
                .create_new(true)
                .open(&path)
            {
                Ok(file) => {
                    let sink = BufWriter::with_capacity(256 * 1024, file);
                    return TrialWriter::start(path, sink, start, meta, options);
                }
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists && n < 1000 => n += 1,
                Err(source) => return Err(WriteError::Create { path, source }),
            }
        }
    }

    /// Creates (or truncates) the file at exactly `path`.
    pub fn create_at(
        path: &Path,
        meta: &TrialMeta,
        options: &WriterOptions,
    ) -> Result<TrialWriter, WriteError> {
        options.validate()?;
        let file = File::create(path).map_err(|source| WriteError::Create {
            path: path.to_owned(),
            source,
        })?;
        let sink = BufWriter::with_capacity(256 * 1024, file);
        TrialWriter::start(path.to_owned(), sink, SystemTime::now(), meta, options)
    }
}

impl<W: Sink> TrialWriter<W> {
    /// Writes into any [`Sink`]; `path` only names it in errors and the summary.
    pub fn with_sink(
        path: &Path,
        sink: W,
        meta: &TrialMeta,
        options: &WriterOptions,
    ) -> Result<TrialWriter<W>, WriteError> {
        options.validate()?;
        TrialWriter::start(path.to_owned(), sink, SystemTime::now(), meta, options)
    }

    fn start(
        path: PathBuf,
        sink: W,
        start: SystemTime,
        meta: &TrialMeta,
        options: &WriterOptions,
    ) -> Result<TrialWriter<W>, WriteError> {
        let start_monotonic_ns = onav_bus::monotonic_ns();
        let mcap_options = mcap::WriteOptions::new()
            .compression(options.compression.to_mcap())
            .chunk_size(Some(options.chunk_size))
            .profile("ros2")
            .library(concat!("onav-logger ", env!("CARGO_PKG_VERSION")))
            // No zstd worker threads: the write thread is the logger's one compressing core.
            .compression_threads(0);
        let fail = |e| WriteError::from_mcap(&path, e);
        let mut mcap = mcap_options.create(sink).map_err(fail)?;
        let mut channel_ids = [0u16; 7];
        for channel in Channel::ALL {
            let schema = mcap
                .add_schema(
                    channel.schema_name(),
                    SCHEMA_ENCODING,
                    channel.schema_text().as_bytes(),
                )
                .map_err(fail)?;
            channel_ids[channel.index()] = mcap
                .add_channel(schema, channel.topic(), MESSAGE_ENCODING, &BTreeMap::new())
                .map_err(fail)?;
        }
        let start_unix_ns = unix_ns(start);
        let mut onav = BTreeMap::new();
        for (k, v) in [
            ("name", meta.name.clone()),
            ("scenario", meta.scenario.clone()),
            ("host", meta.host.clone()),
            ("software", "onav-logger".to_owned()),
            ("software_version", env!("CARGO_PKG_VERSION").to_owned()),
            ("start_time_utc", utc_text(start)),
            ("start_unix_ns", start_unix_ns.to_string()),
            ("start_monotonic_ns", start_monotonic_ns.to_string()),
            (
                "clock",
                "CLOCK_MONOTONIC ns (log and publish times)".to_owned(),
            ),
            ("chunk_size", options.chunk_size.to_string()),
            ("flush_ms", options.flush_ms.to_string()),
            ("compression", options.compression.as_str().to_owned()),
            ("tf_frame_id", options.tf_frame_id.clone()),
        ] {
            onav.insert(k.to_owned(), v);
        }
        if let Some(config) = &meta.config {
            onav.insert("config_file".to_owned(), config.name.clone());
        }
        for (k, v) in &meta.notes {
            onav.entry(k.clone()).or_insert_with(|| v.clone());
        }
        mcap.write_metadata(&mcap::records::Metadata {
            name: "onav".to_owned(),
            metadata: onav,
        })
        .map_err(fail)?;
        mcap.write_metadata(&mcap::records::Metadata {
            name: "parameters".to_owned(),
            metadata: meta.parameters.clone(),
        })
        .map_err(fail)?;
        if let Some(config) = &meta.config {
            mcap.attach(&mcap::Attachment {
                log_time: start_monotonic_ns,
                create_time: start_unix_ns,
                name: config.name.clone(),
                media_type: config.media_type.clone(),
                data: std::borrow::Cow::Borrowed(&config.data),
            })
            .map_err(fail)?;
        }
        // Header, schemas and metadata on disk before the first message.
        mcap.flush().map_err(fail)?;
        Ok(TrialWriter {
            path,
            mcap,
            channel_ids,
            buf: Vec::with_capacity(4096),
            counts: [ChannelCounts::default(); 7],
            gaps: [GapTracker::default(); 7],
            flush_interval_ns: options.flush_ms * 1_000_000,
            options: options.clone(),
            last_flush_ns: start_monotonic_ns,
            unflushed: false,
            error: None,
            start_monotonic_ns,
        })
    }

    /// The file being written.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// CLOCK_MONOTONIC when the file was created, ns.
    pub fn start_monotonic_ns(&self) -> u64 {
        self.start_monotonic_ns
    }

    /// The counts so far, indexed by [`Channel::index`].
    pub fn counts(&self) -> &[ChannelCounts; 7] {
        &self.counts
    }

    /// The first write error, once the writer has failed.
    pub fn error(&self) -> Option<&WriteError> {
        self.error.as_ref()
    }

    /// Writes a payload on its channel (and `/tf` or `/cmd_vel` for frames and commands).
    pub fn write<M: Logged>(&mut self, msg: &M) -> Result<(), WriteError> {
        self.write_logged(msg)?;
        Ok(())
    }

    /// Writes any bus sample (see [`TrialWriter::write`]).
    pub fn write_sample(&mut self, sample: &Sample) -> Result<(), WriteError> {
        match sample {
            Sample::Mocap(m) => self.write_logged(m),
            Sample::Cmd(m) => self.write_logged(m),
            Sample::State(m) => self.write_logged(m),
            Sample::Timing(m) => self.write_logged(m),
            Sample::Event(m) => self.write_logged(m),
        }
    }

    fn write_logged<M: Logged>(&mut self, msg: &M) -> Result<(), WriteError> {
        let seq = msg.log_seq();
        let time = msg.log_time_ns();
        msg.encode_cdr(&mut self.buf);
        self.put(M::CHANNEL, msg.publisher_key(), seq, time)?;
        if self.options.ros_channels {
            // Downcast by channel: the derived ROS messages of frames and commands.
            match M::CHANNEL {
                Channel::MocapFrames => {
                    if let Some(frame) = as_frame(msg) {
                        encode_tf(frame, &self.options.tf_frame_id, &mut self.buf);
                        self.put(Channel::Tf, 0, seq, time)?;
                    }
                }
                Channel::RobotCmd => {
                    if let Some(cmd) = as_cmd(msg) {
                        Twist::from_command(cmd).encode_cdr(&mut self.buf);
                        self.put(Channel::CmdVel, 0, seq, time)?;
                    }
                }
                _ => {}
            }
        }
        Ok(())
    }

    /// Writes `self.buf` as one message of `channel`.
    fn put(&mut self, channel: Channel, key: u32, seq: u64, time: u64) -> Result<(), WriteError> {
        let i = channel.index();
        let (missing, restarted) = self.gaps[i].note(key, seq);
        self.counts[i].drops += missing;
        self.counts[i].restarts += u64::from(restarted);
        if self.error.is_some() {
            self.counts[i].lost += 1;
            return Ok(());
        }
        let header = mcap::records::MessageHeader {
            channel_id: self.channel_ids[i],
            // Wraps after 2^32 messages of one publisher (module docs).
            sequence: seq as u32,
            log_time: time,
            publish_time: time,
        };
        match self.mcap.write_to_known_channel(&header, &self.buf) {
            Ok(()) => {
                self.counts[i].written += 1;
                self.unflushed = true;
                Ok(())
            }
            Err(e) => {
                self.counts[i].lost += 1;
                Err(self.fail(e))
            }
        }
    }

    /// Records the first error and returns a copy of it for the caller.
    fn fail(&mut self, e: mcap::McapError) -> WriteError {
        let err = WriteError::from_mcap(&self.path, e);
        let copy = copy_error(&err);
        self.error = Some(err);
        copy
    }

    /// Closes the open chunk and flushes to the OS when the flush interval has passed since the
    /// last flush (and something was written). `now_ns` is CLOCK_MONOTONIC. Returns whether it
    /// flushed.
    pub fn maybe_flush(&mut self, now_ns: u64) -> Result<bool, WriteError> {
        if self.error.is_some()
            || !self.unflushed
            || now_ns.saturating_sub(self.last_flush_ns) < self.flush_interval_ns
        {
            return Ok(false);
        }
        self.flush_at(now_ns)?;
        Ok(true)
    }

    /// Closes the open chunk and flushes to the OS now.
    pub fn flush(&mut self) -> Result<(), WriteError> {
        self.flush_at(onav_bus::monotonic_ns())
    }

    fn flush_at(&mut self, now_ns: u64) -> Result<(), WriteError> {
        self.last_flush_ns = now_ns;
        if self.error.is_some() {
            return Ok(());
        }
        self.unflushed = false;
        self.mcap.flush().map_err(|e| self.fail(e))
    }

    /// Writes the `onav_counts` metadata, the summary and the footer, flushes and syncs the file.
    pub fn finish(mut self) -> Result<TrialSummary, FinishError> {
        let summary = TrialSummary {
            path: self.path.clone(),
            counts: self.counts,
        };
        if let Some(error) = self.error.take() {
            return Err(FinishError {
                error,
                summary: Box::new(summary),
            });
        }
        let mut counts = BTreeMap::new();
        for channel in Channel::ALL {
            let n = self.counts[channel.index()];
            for (k, v) in [
                ("written", n.written),
                ("drops", n.drops),
                ("restarts", n.restarts),
                ("lost", n.lost),
            ] {
                counts.insert(format!("{}.{k}", channel.topic()), v.to_string());
            }
        }
        let path = self.path.clone();
        let result = self
            .mcap
            .write_metadata(&mcap::records::Metadata {
                name: "onav_counts".to_owned(),
                metadata: counts,
            })
            .and_then(|()| self.mcap.finish().map(|_| ()))
            .map_err(|e| WriteError::from_mcap(&path, e))
            .and_then(|()| {
                let io = |source| WriteError::Io {
                    path: path.clone(),
                    source,
                };
                self.mcap.into_inner().sync().map_err(io)
            });
        match result {
            Ok(()) => Ok(summary),
            Err(error) => Err(FinishError {
                error,
                summary: Box::new(summary),
            }),
        }
    }
}

/// The frame, when `M` is [`MocapFrame`].
fn as_frame<M: Logged>(msg: &M) -> Option<&MocapFrame> {
    (msg as &dyn std::any::Any).downcast_ref::<MocapFrame>()
}

/// The command, when `M` is [`DriveCommand`].
fn as_cmd<M: Logged>(msg: &M) -> Option<&DriveCommand> {
    (msg as &dyn std::any::Any).downcast_ref::<DriveCommand>()
}

/// A second [`WriteError`] with the same meaning (io::Error is not Clone).
fn copy_error(err: &WriteError) -> WriteError {
    let io = |e: &std::io::Error| match e.raw_os_error() {
        Some(code) => std::io::Error::from_raw_os_error(code),
        None => std::io::Error::new(e.kind(), e.to_string()),
    };
    match err {
        WriteError::Options(o) => WriteError::Options(o.clone()),
        WriteError::Create { path, source } => WriteError::Create {
            path: path.clone(),
            source: io(source),
        },
        WriteError::Io { path, source } => WriteError::Io {
            path: path.clone(),
            source: io(source),
        },
        WriteError::Mcap { path, source } => WriteError::Io {
            path: path.clone(),
            source: std::io::Error::other(source.to_string()),
        },
    }
}

/// A trial file could not be read (to the end).
#[derive(Debug, thiserror::Error)]
pub enum ReadError {
    /// The file could not be opened or read.
    #[error("cannot read {path}: {source}")]
    Open {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// The MCAP structure ends or breaks here (an unfinished file ends this way).
    #[error("MCAP stream ended: {0}")]
    Mcap(#[from] mcap::McapError),
    /// One message could not be decoded.
    #[error("message {sequence} on {topic}: {source}")]
    Decode {
        /// Its topic.
        topic: String,
        /// Its MCAP sequence.
        sequence: u32,
        /// Why.
        source: DecodeError,
    },
}

/// One decoded message with its MCAP header fields.
#[derive(Clone, Debug, PartialEq)]
pub struct ReadMessage {
    /// The channel.
    pub channel: Channel,
    /// MCAP sequence (the payload seq, truncated to u32).
    pub sequence: u32,
    /// MCAP log time (the publish stamp, CLOCK_MONOTONIC ns).
    pub log_time: u64,
    /// MCAP publish time (the same).
    pub publish_time: u64,
    /// The decoded message.
    pub message: LoggedMessage,
}

/// How much of a file a reader got out.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Recovery {
    /// Messages decoded, per channel ([`Channel::index`]).
    pub counts: [u64; 7],
    /// Messages on topics that are not onav channels (skipped).
    pub foreign: u64,
    /// Messages that failed to decode (skipped).
    pub undecodable: u64,
    /// The stream reached the end magic with no error (false for an unfinished file).
    pub complete: bool,
    /// What ended the stream early, if anything.
    pub error: Option<String>,
}

impl Recovery {
    /// All messages decoded.
    pub fn messages(&self) -> u64 {
        self.counts.iter().sum()
    }
}

/// Streams the messages of an onav MCAP file, decoded, in file order, with
/// `mcap::io::MessageReader` (the `Read` form of `mcap::MessageStream`): an unfinished file
/// yields every message of its closed chunks, then ends; [`TrialReader::recovery`] then says how
/// much came out and why it ended. A message that fails to decode is yielded as an error and
/// the stream goes on.
pub struct TrialReader<R: Read> {
    inner: mcap::io::MessageReader<R>,
    recovery: Recovery,
    done: bool,
}

impl TrialReader<BufReader<File>> {
    /// Opens a file.
    pub fn open(path: &Path) -> Result<Self, ReadError> {
        let file = File::open(path).map_err(|source| ReadError::Open {
            path: path.to_owned(),
            source,
        })?;
        Ok(TrialReader::new(BufReader::with_capacity(256 * 1024, file)))
    }
}

impl<R: Read> TrialReader<R> {
    /// Reads from any byte source.
    pub fn new(source: R) -> Self {
        TrialReader {
            inner: mcap::io::MessageReader::new(source),
            recovery: Recovery::default(),
            done: false,
        }
    }

    /// What has been read so far (final once the iterator returned `None`).
    pub fn recovery(&self) -> &Recovery {
        &self.recovery
    }
}

/// Decodes one MCAP message, updating the recovery counts.
fn decode_message(
    message: &mcap::Message<'_>,
    recovery: &mut Recovery,
) -> Option<Result<ReadMessage, ReadError>> {
    let Some(channel) = Channel::from_topic(&message.channel.topic) else {
        recovery.foreign += 1;
        return None;
    };
    Some(match LoggedMessage::decode(channel, &message.data) {
        Ok(decoded) => {
            recovery.counts[channel.index()] += 1;
            Ok(ReadMessage {
                channel,
                sequence: message.sequence,
                log_time: message.log_time,
                publish_time: message.publish_time,
                message: decoded,
            })
        }
        Err(source) => {
            recovery.undecodable += 1;
            Err(ReadError::Decode {
                topic: message.channel.topic.clone(),
                sequence: message.sequence,
                source,
            })
        }
    })
}

impl<R: Read> Iterator for TrialReader<R> {
    type Item = Result<ReadMessage, ReadError>;

    fn next(&mut self) -> Option<Self::Item> {
        while !self.done {
            match self.inner.next() {
                None => {
                    self.done = true;
                    self.recovery.complete = self.recovery.error.is_none();
                }
                Some(Err(e)) => {
                    self.done = true;
                    self.recovery.error = Some(e.to_string());
                }
                Some(Ok(message)) => {
                    if let Some(item) = decode_message(&message, &mut self.recovery) {
                        return Some(item);
                    }
                }
            }
        }
        None
    }
}

/// A whole trial file, decoded (see [`read_trial`]).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Trial {
    /// The file.
    pub path: PathBuf,
    /// `/onav/mocap/frames`, in file order.
    pub frames: Vec<MocapFrame>,
    /// `/onav/robot/cmd`.
    pub cmds: Vec<DriveCommand>,
    /// `/onav/control/state`.
    pub states: Vec<NavState>,
    /// `/onav/control/timing`.
    pub timings: Vec<TickTiming>,
    /// `/onav/trial/events`.
    pub events: Vec<TrialEvent>,
    /// `/cmd_vel`.
    pub cmd_vel: Vec<Twist>,
    /// `/tf`, one list of transforms per message.
    pub tf: Vec<Vec<crate::schema::Transform>>,
    /// Messages per channel ([`Channel::index`]).
    pub counts: [u64; 7],
    /// Metadata records by name (`onav`, `parameters`, `onav_counts`).
    pub metadata: BTreeMap<String, BTreeMap<String, String>>,
    /// Attachments (the configuration).
    pub attachments: Vec<AttachedFile>,
    /// The file ended properly (summary, footer, end magic); false for an unfinished file.
    pub complete: bool,
    /// What ended the stream early, for an unfinished or damaged file.
    pub error: Option<String>,
    /// Messages that failed to decode (skipped).
    pub undecodable: u64,
}

impl Trial {
    /// Messages recovered, all channels.
    pub fn messages(&self) -> u64 {
        self.counts.iter().sum()
    }
}

/// Reads a whole trial file into memory and decodes every message (with `mcap::MessageStream`,
/// streaming through the file, so an unfinished file gives every message of its closed
/// chunks: see [`Trial::complete`] and [`Trial::error`]), plus its metadata and attachments.
pub fn read_trial(path: &Path) -> Result<Trial, ReadError> {
    let bytes = std::fs::read(path).map_err(|source| ReadError::Open {
        path: path.to_owned(),
        source,
    })?;
    let mut trial = Trial {
        path: path.to_owned(),
        ..Trial::default()
    };
    let mut recovery = Recovery::default();
    let stream = mcap::MessageStream::new(&bytes)?;
    for message in stream {
        let message = match message {
            Ok(m) => m,
            Err(e) => {
                recovery.error = Some(e.to_string());
                break;
            }
        };
        match decode_message(&message, &mut recovery) {
            Some(Ok(read)) => match read.message {
                LoggedMessage::Mocap(m) => trial.frames.push(m),
                LoggedMessage::Cmd(m) => trial.cmds.push(m),
                LoggedMessage::State(m) => trial.states.push(m),
                LoggedMessage::Timing(m) => trial.timings.push(m),
                LoggedMessage::Event(m) => trial.events.push(m),
                LoggedMessage::CmdVel(m) => trial.cmd_vel.push(m),
                LoggedMessage::Tf(m) => trial.tf.push(m),
            },
            Some(Err(e)) => tracing::warn!("{e}"),
            None => {}
        }
    }
    // Metadata and attachments: the raw records, chunks skipped (not decompressed).
    let records = records_of(&bytes)?;
    trial.metadata = records.metadata;
    trial.attachments = records.attachments;
    trial.counts = recovery.counts;
    trial.complete = recovery.error.is_none();
    trial.error = recovery.error;
    trial.undecodable = recovery.undecodable;
    Ok(trial)
}

/// A recovered copy could not be made.
#[derive(Debug, thiserror::Error)]
pub enum RecoverError {
    /// The damaged file could not be read.
    #[error(transparent)]
    Read(#[from] ReadError),
    /// The copy could not be written.
    #[error(transparent)]
    Write(#[from] WriteError),
    /// The copy could not be finished.
    #[error(transparent)]
    Finish(#[from] FinishError),
}

/// Rewrites what can be read of a trial file (typically one left without footer by a crash)
/// into a proper MCAP file at `dst`: every recovered onav message in file order (`/tf` and
/// `/cmd_vel` regenerated from them), the original's metadata (`onav` keys kept as notes,
/// with `recovered_from`, `recovered_messages` and `recovery_error`), parameters and
/// attachment. Returns the copy's summary and how much was recovered.
pub fn recover_trial(src: &Path, dst: &Path) -> Result<(TrialSummary, Recovery), RecoverError> {
    let trial_info = read_trial_records(src)?;
    let onav = trial_info.metadata.get("onav").cloned().unwrap_or_default();
    let get = |k: &str, default: &str| onav.get(k).cloned().unwrap_or_else(|| default.to_owned());
    let mut meta = TrialMeta::new(&get("name", "recovered"));
    meta.scenario = get("scenario", &meta.name);
    meta.host = get("host", &meta.host);
    meta.parameters = trial_info
        .metadata
        .get("parameters")
        .cloned()
        .unwrap_or_default();
    meta.config = trial_info.attachments.into_iter().next();
    for (k, v) in &onav {
        meta.notes.insert(format!("original_{k}"), v.clone());
    }
    let options = WriterOptions {
        tf_frame_id: get("tf_frame_id", DEFAULT_TF_FRAME),
        ..WriterOptions::default()
    };
    // A first pass counts what comes back (for the notes), a second one copies it: both
    // stream, so a long trial is never held in memory.
    let mut counter = TrialReader::open(src)?;
    counter.by_ref().for_each(drop);
    let recovery = counter.recovery().clone();
    meta.notes
        .insert("recovered_from".to_owned(), src.display().to_string());
    meta.notes.insert(
        "recovered_messages".to_owned(),
        recovery.messages().to_string(),
    );
    if let Some(e) = &recovery.error {
        meta.notes.insert("recovery_error".to_owned(), e.clone());
    }
    let mut writer = TrialWriter::create_at(dst, &meta, &options)?;
    for read in TrialReader::open(src)?.flatten() {
        if let Some(sample) = read.message.sample() {
            writer.write_sample(&sample)?;
        }
    }
    Ok((writer.finish()?, recovery))
}

/// Metadata and attachments of a file (what precedes and follows its chunks).
struct TrialRecords {
    metadata: BTreeMap<String, BTreeMap<String, String>>,
    attachments: Vec<AttachedFile>,
}

/// Reads the metadata and attachment records of a file in memory, chunks skipped, up to the
/// first damage.
fn records_of(bytes: &[u8]) -> Result<TrialRecords, ReadError> {
    let mut out = TrialRecords {
        metadata: BTreeMap::new(),
        attachments: Vec::new(),
    };
    let records = mcap::read::LinearReader::new_with_options(
        bytes,
        mcap::read::Options::IgnoreEndMagic.into(),
    )?;
    for record in records {
        match record {
            Ok(mcap::records::Record::Metadata(m)) => {
                out.metadata.insert(m.name, m.metadata);
            }
            Ok(mcap::records::Record::Attachment { header, data, .. }) => {
                out.attachments.push(AttachedFile {
                    name: header.name,
                    media_type: header.media_type,
                    data: data.into_owned(),
                })
            }
            Ok(_) => {}
            Err(_) => break,
        }
    }
    Ok(out)
}

fn read_trial_records(path: &Path) -> Result<TrialRecords, ReadError> {
    let bytes = std::fs::read(path).map_err(|source| ReadError::Open {
        path: path.to_owned(),
        source,
    })?;
    records_of(&bytes)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::schema::tests::{sample_cmd, sample_frame, sample_state, sample_timing};
    use onav_bus::{Origin, TrialEventKind};

    fn event(seq: u64, kind: TrialEventKind, origin: Origin) -> TrialEvent {
        let mut e = TrialEvent::new(kind, origin, seq, "test");
        e.seq = seq;
        e.stamp_ns = 5_000_000_000 + seq;
        e
    }

    /// Writes `n` ticks of every payload.
    fn write_ticks(w: &mut TrialWriter, n: u64) {
        for seq in 0..n {
            w.write(&sample_frame(seq)).unwrap();
            w.write(&sample_cmd(seq)).unwrap();
            w.write(&sample_state(seq)).unwrap();
            w.write(&sample_timing(seq)).unwrap();
        }
    }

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
    }

    #[test]
    fn a_trial_reads_back_bit_exact_with_metadata() {
        let dir = tempfile::tempdir().unwrap();
        let cfg = dir.path().join("sim.toml");
        std::fs::write(
            &cfg,
            "scenario = \"head_on\"\n[law]\nd = 0.1\nbeta = [1, 2]\n",
        )
        .unwrap();
        let meta = TrialMeta::new("head_on").with_config_file(&cfg).unwrap();
        let mut w = TrialWriter::create(dir.path(), &meta, &WriterOptions::default()).unwrap();
        let name = w.path().file_name().unwrap().to_string_lossy().into_owned();
        assert!(
            name.starts_with("trial-") && name.ends_with("-head_on.mcap"),
            "{name}"
        );
        write_ticks(&mut w, 50);
        w.write(&event(0, TrialEventKind::Start, Origin::Loop))
            .unwrap();
        let summary = w.finish().unwrap();
        assert_eq!(summary.channel(Channel::MocapFrames).written, 50);
        assert_eq!(summary.channel(Channel::Tf).written, 50);
        assert_eq!(summary.channel(Channel::CmdVel).written, 50);

        let trial = read_trial(&summary.path).unwrap();
        assert!(trial.complete, "{:?}", trial.error);
        assert_eq!(trial.frames.len(), 50);
        assert_eq!(trial.frames[7], sample_frame(7));
        assert_eq!(trial.states[3], sample_state(3));
        assert_eq!(trial.states[3].z.to_bits(), (0.1f64 + 0.2).to_bits());
        assert_eq!(trial.cmds[9], sample_cmd(9));
        assert_eq!(trial.timings[0], sample_timing(0));
        assert_eq!(trial.events.len(), 1);
        assert_eq!(trial.cmd_vel[0].angular[2], 0.1 + 0.2);
        assert_eq!(trial.tf[0][0].child_frame_id, "jackal");
        let onav = &trial.metadata["onav"];
        assert_eq!(onav["scenario"], "head_on");
        assert_eq!(onav["software_version"], env!("CARGO_PKG_VERSION"));
        assert!(onav["start_time_utc"].ends_with('Z'));
        assert_eq!(trial.metadata["parameters"]["law.d"], "0.1");
        assert_eq!(trial.metadata["parameters"]["law.beta"], "[1,2]");
        assert_eq!(
            trial.metadata["onav_counts"]["/onav/mocap/frames.written"],
            "50"
        );
        assert_eq!(trial.attachments.len(), 1);
        assert_eq!(trial.attachments[0].name, "sim.toml");
        assert_eq!(trial.attachments[0].data, std::fs::read(&cfg).unwrap());

        // The streaming reader agrees, in file order, with MCAP header fields filled.
        let mut reader = TrialReader::open(&summary.path).unwrap();
        let first = reader.next().unwrap().unwrap();
        assert_eq!(first.channel, Channel::MocapFrames);
        assert_eq!(first.log_time, sample_frame(0).publish_time_ns);
        assert_eq!(first.publish_time, first.log_time);
        assert_eq!(reader.by_ref().count(), 50 * 6 + 1 - 1);
        assert!(reader.recovery().complete);
        assert_eq!(reader.recovery().messages(), 301);
    }

    #[test]
    fn seq_gaps_are_drops_and_going_back_is_a_restart() {
        let dir = tempfile::tempdir().unwrap();
        let mut w = TrialWriter::create(
            dir.path(),
            &TrialMeta::new("gaps"),
            &WriterOptions::default(),
        )
        .unwrap();
        for seq in [0, 1, 2, 5, 6, 10, 0, 1, 3] {
            w.write(&sample_state(seq)).unwrap();
        }
        // Two publishers of events, each without gaps, interleaved: no drops.
        for seq in 0..5 {
            w.write(&event(seq, TrialEventKind::Note, Origin::Loop))
                .unwrap();
            w.write(&event(seq, TrialEventKind::Note, Origin::Sim))
                .unwrap();
        }
        w.write(&event(7, TrialEventKind::Note, Origin::Sim))
            .unwrap();
        let s = w.finish().unwrap();
        let state = s.channel(Channel::ControlState);
        assert_eq!(
            (state.written, state.drops, state.restarts),
            (9, 2 + 3 + 1, 1)
        );
        let events = s.channel(Channel::TrialEvents);
        assert_eq!((events.written, events.drops, events.restarts), (11, 2, 0));
        assert!(s.count_lines()[2].starts_with("COUNTS /onav/control/state written=9 drops=6"));
    }

    #[test]
    fn timed_flush_waits_for_the_interval() {
        let dir = tempfile::tempdir().unwrap();
        let mut w = TrialWriter::create(
            dir.path(),
            &TrialMeta::new("flush"),
            &WriterOptions::default(),
        )
        .unwrap();
        let t0 = w.start_monotonic_ns();
        assert!(
            !w.maybe_flush(t0 + 200_000_000).unwrap(),
            "nothing to flush"
        );
        w.write(&sample_state(0)).unwrap();
        assert!(!w.maybe_flush(t0 + 50_000_000).unwrap());
        assert!(w.maybe_flush(t0 + 100_000_000).unwrap());
        w.write(&sample_state(1)).unwrap();
        assert!(!w.maybe_flush(t0 + 150_000_000).unwrap());
        assert!(w.maybe_flush(t0 + 200_000_000).unwrap());
        // Flushed chunks are readable before the footer exists.
        let bytes = std::fs::read(w.path()).unwrap();
        let got = TrialReader::new(&bytes[..]).filter_map(Result::ok).count();
        assert_eq!(got, 2);
        w.finish().unwrap();
    }

    #[test]
    fn an_unfinished_file_yields_its_closed_chunks() {
        let dir = tempfile::tempdir().unwrap();
        let opts = WriterOptions {
            chunk_size: 4096,
            ..WriterOptions::default()
        };
        let mut w = TrialWriter::create(dir.path(), &TrialMeta::new("crash"), &opts).unwrap();
        write_ticks(&mut w, 200);
        let summary = w.finish().unwrap();
        let full = std::fs::read(&summary.path).unwrap();
        let all = read_trial(&summary.path).unwrap().messages();
        // Cut in the middle: everything of the chunks before the cut comes back.
        let cut = dir.path().join("cut.mcap");
        std::fs::write(&cut, &full[..full.len() / 2]).unwrap();
        let trial = read_trial(&cut).unwrap();
        assert!(!trial.complete);
        assert!(trial.error.is_some());
        assert!(
            trial.messages() > 0 && trial.messages() < all,
            "{}",
            trial.messages()
        );
        assert_eq!(trial.metadata["onav"]["name"], "crash");
        for (i, frame) in trial.frames.iter().enumerate() {
            assert_eq!(*frame, sample_frame(i as u64));
        }
        let mut reader = TrialReader::open(&cut).unwrap();
        let streamed = reader.by_ref().filter_map(Result::ok).count() as u64;
        assert_eq!(streamed, trial.messages());
        assert!(!reader.recovery().complete);
    }

    #[test]
    fn a_crashed_file_is_rewritten_into_a_finished_copy() {
        let dir = tempfile::tempdir().unwrap();
        let cfg = dir.path().join("lab.toml");
        std::fs::write(&cfg, "scenario = \"crossing\"\n").unwrap();
        let meta = TrialMeta::new("crash").with_config_file(&cfg).unwrap();
        let opts = WriterOptions {
            chunk_size: 4096,
            ..WriterOptions::default()
        };
        let mut w = TrialWriter::create(dir.path(), &meta, &opts).unwrap();
        write_ticks(&mut w, 300);
        let full = std::fs::read(w.finish().unwrap().path).unwrap();
        let cut = dir.path().join("cut.mcap");
        std::fs::write(&cut, &full[..full.len() / 2]).unwrap();

        let copy = dir.path().join("recovered.mcap");
        let (summary, recovery) = recover_trial(&cut, &copy).unwrap();
        assert!(!recovery.complete);
        let trial = read_trial(&copy).unwrap();
        assert!(trial.complete);
        // The onav channels as recovered; /tf and /cmd_vel are regenerated from them.
        for c in &Channel::ALL[..5] {
            assert_eq!(trial.counts[c.index()], recovery.counts[c.index()], "{c:?}");
        }
        assert_eq!(trial.counts[Channel::Tf.index()], trial.frames.len() as u64);
        assert_eq!(
            summary.channel(Channel::MocapFrames).written,
            trial.frames.len() as u64
        );
        assert_eq!(trial.frames[5], sample_frame(5));
        let onav = &trial.metadata["onav"];
        assert_eq!(onav["scenario"], "crossing");
        assert_eq!(onav["recovered_from"], cut.display().to_string());
        assert!(onav.contains_key("original_start_time_utc"));
        assert_eq!(trial.attachments[0].name, "lab.toml");
    }

    #[test]
    fn a_full_disk_at_creation_is_an_error_naming_the_path_and_the_os_error() {
        let full = Path::new("/dev/full");
        if !full.exists() {
            return;
        }
        let err = TrialWriter::create_at(full, &TrialMeta::new("full"), &WriterOptions::default())
            .err()
            .expect("/dev/full takes no bytes");
        let text = err.to_string();
        assert!(text.contains("/dev/full"), "{text}");
        assert_eq!(
            err.os_error().and_then(|e| e.raw_os_error()),
            Some(libc::ENOSPC),
            "{text}"
        );
    }

    /// A sink that accepts `room` bytes, then fails every write with ENOSPC.
    struct FillsUp {
        inner: std::io::Cursor<Vec<u8>>,
        room: u64,
    }

    impl Write for FillsUp {
        fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
            let left = self.room.saturating_sub(self.inner.position());
            if left == 0 {
                return Err(std::io::Error::from_raw_os_error(libc::ENOSPC));
            }
            let n = buf.len().min(left as usize);
            self.inner.write(&buf[..n])
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }

    impl std::io::Seek for FillsUp {
        fn seek(&mut self, pos: std::io::SeekFrom) -> std::io::Result<u64> {
            self.inner.seek(pos)
        }
    }

    impl Sink for FillsUp {
        fn sync(self) -> std::io::Result<()> {
            Ok(())
        }
    }

    #[test]
    fn a_disk_filling_up_mid_trial_counts_the_rest_as_lost() {
        let sink = FillsUp {
            inner: std::io::Cursor::new(Vec::new()),
            room: 64 * 1024,
        };
        let opts = WriterOptions {
            chunk_size: 4096,
            ..WriterOptions::default()
        };
        let path = Path::new("/media/usb/trial.mcap");
        let mut w = TrialWriter::with_sink(path, sink, &TrialMeta::new("full"), &opts).unwrap();
        let mut errors = Vec::new();
        for seq in 0..2000 {
            if let Err(e) = w.write(&sample_state(seq)) {
                errors.push(e);
            }
        }
        assert_eq!(errors.len(), 1, "the first error is returned once");
        let text = errors[0].to_string();
        assert!(text.contains("/media/usb/trial.mcap"), "{text}");
        // ENOSPC by its number (the OS's text for it is not ours to match).
        assert!(
            text.contains(&format!("(os error {})", libc::ENOSPC)),
            "{text}"
        );
        assert!(w.error().is_some());
        assert!(
            !w.maybe_flush(u64::MAX).unwrap(),
            "a failed writer does not flush"
        );
        let fin = w.finish().unwrap_err();
        let n = fin.summary.channel(Channel::ControlState);
        assert!(n.written > 0 && n.lost > 0, "{n:?}");
        assert_eq!(n.written + n.lost, 2000);
        assert_eq!(n.drops, 0);
    }

    #[test]
    fn a_missing_directory_is_a_create_error() {
        let err = TrialWriter::create(
            Path::new("/nonexistent/onav"),
            &TrialMeta::new("x"),
            &WriterOptions::default(),
        )
        .err()
        .unwrap();
        assert!(matches!(err, WriteError::Create { .. }), "{err}");
        assert!(
            err.to_string().contains("/nonexistent/onav/trial-"),
            "{err}"
        );
    }

    #[test]
    fn bad_options_name_the_field() {
        let opts = WriterOptions {
            chunk_size: 10,
            ..WriterOptions::default()
        };
        assert_eq!(opts.validate().unwrap_err().field, "chunk_size");
    }

    #[test]
    fn two_trials_in_one_second_get_two_files() {
        let dir = tempfile::tempdir().unwrap();
        let meta = TrialMeta::new("same");
        let a = TrialWriter::create(dir.path(), &meta, &WriterOptions::default()).unwrap();
        let b = TrialWriter::create(dir.path(), &meta, &WriterOptions::default()).unwrap();
        assert_ne!(a.path(), b.path());
        a.finish().unwrap();
        b.finish().unwrap();
    }
}
