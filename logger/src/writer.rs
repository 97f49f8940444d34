//! One trial to one MCAP file: [`TrialWriter`], its per-channel counts and drops, and its
//! errors.
//!
//! A trial file holds (docs/logging.md):
//! - every [`Channel`] (schemas and channels registered once, at creation, so even a silent
//!   channel is listed), each message with log time = publish time = the payload's publish
//!   stamp ([`Logged::log_time_ns`], CLOCK_MONOTONIC) moved to Unix ns by the trial's one clock
//!   offset ([`TrialStart::clock`], measured when the trial starts and held for the whole
//!   trial, so times never step inside it), and sequence = the payload's `seq` truncated to
//!   `u32` (it wraps after 2^32 messages of one publisher: about 500 days at 100 Hz; the full
//!   `seq` is in the message itself). The payloads keep their CLOCK_MONOTONIC stamps;
//! - `/cmd_vel` from each [`SentCommand`] (what the actuator sent the robot), `/tf` from each
//!   [`MocapFrame`] (header stamps in Unix time too), when `ros_channels` is on;
//! - metadata record `onav` (scenario, name, host, software version, start time as UTC text,
//!   Unix ns and CLOCK_MONOTONIC ns, the clock offset, how closely it was measured and the
//!   clock's synchronisation state, writer options), `parameters` (the configuration as
//!   dotted key/values) and, written by [`TrialWriter::finish`], `onav_counts` (per channel:
//!   written, drops, restarts, lost);
//! - the configuration file as an attachment.
//!
//! **Chunks.** zstd by default, 128 KiB uncompressed target. The bus payloads and the derived
//! channels (`/tf`, `/cmd_vel`, [`ChunkGroup`]) go in chunks of their own: the payloads through
//! the `mcap` writer's open chunk, the derived messages held here until the payload chunk
//! closes, then written as a chunk right after it. So a pair of chunks covers each stretch of
//! the trial, and a reader that needs only payloads (resim, play, recover) skips the derived
//! chunks unopened. [`TrialWriter::maybe_flush`] closes both at most every 100 ms, so a
//! `kill -9` loses at most that much.
//!
//! **Whole chunks.** The `mcap` writer runs with seeking disabled: it buffers each chunk in
//! memory and writes it once, with its real length, when it closes (then its message indexes),
//! instead of writing a placeholder header it seeks back to fix. The file is then only ever
//! appended to, so a file cut at any byte (a crash) ends at a record boundary or inside its
//! last record, never at a placeholder, and every streaming reader (ours, Python's, Foxglove's
//! `@mcap/core`) reads it cleanly to its last closed chunk.
//!
//! Drops: per channel, the writer counts the gaps in `seq` it sees (per publisher: trial
//! events by origin). A `seq` that goes back, or repeats, is a publisher restart, counted in
//! `restarts`, not a gap. A write error (disk full, file gone) never panics: the first one is
//! returned as a [`WriteError`] naming the path and the OS error, the writer is then failed and
//! counts every later message as `lost` instead of writing it.

use crate::meta::{trial_file_name, utc_text, TrialMeta, TrialStart};
use crate::options::{OptionsError, WriterOptions};
use crate::schema::{encode_goal, encode_tf, Channel, ChunkGroup, Logged, Sample, Twist};
use crate::schema::{MESSAGE_ENCODING, SCHEMA_ENCODING};
use onav_bus::clock::{ClockSync, WallClock};
use onav_bus::{MocapFrame, NavState, SentCommand};
use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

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
    pub counts: [ChannelCounts; Channel::COUNT],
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
    /// The counts (the file is incomplete: read it with [`TrialReader`](crate::TrialReader)).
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

/// Derived messages (`/tf`, `/cmd_vel`) waiting for their chunk: headers and the CDR bytes,
/// one after the other (buffers reused: nothing allocates once warm).
#[derive(Default)]
struct HeldChunk {
    messages: Vec<(Channel, mcap::records::MessageHeader, usize)>,
    data: Vec<u8>,
}

/// Bytes a message record takes in a chunk besides its data (opcode, length, header).
const MESSAGE_RECORD_OVERHEAD: usize = 1 + 8 + 2 + 4 + 8 + 8;

/// Writes one trial into one MCAP file (see the [module docs](self)).
pub struct TrialWriter<W: Sink = BufWriter<File>> {
    path: PathBuf,
    mcap: mcap::Writer<W>,
    channel_ids: [u16; Channel::COUNT],
    buf: Vec<u8>,
    counts: [ChannelCounts; Channel::COUNT],
    gaps: [GapTracker; Channel::COUNT],
    clock: WallClock,
    held: HeldChunk,
    open_bytes: usize,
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
        let start = meta.start.unwrap_or_else(TrialStart::now);
        let base = trial_file_name(start.system_time(), &meta.name);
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
        let start = meta.start.unwrap_or_else(TrialStart::now);
        TrialWriter::start(path.to_owned(), sink, start, meta, options)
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
        let start = meta.start.unwrap_or_else(TrialStart::now);
        TrialWriter::start(path.to_owned(), sink, start, meta, options)
    }

    fn start(
        path: PathBuf,
        sink: W,
        start: TrialStart,
        meta: &TrialMeta,
        options: &WriterOptions,
    ) -> Result<TrialWriter<W>, WriteError> {
        // The file's own creation, for the flush timing (the trial's start is `start`).
        let start_monotonic_ns = onav_bus::monotonic_ns();
        let mcap_options = mcap::WriteOptions::new()
            .compression(options.compression.to_mcap())
            // Chunks are closed here (the payload and derived groups together), never by the
            // mcap writer on its own.
            .chunk_size(None)
            // Each chunk buffered and written whole when it closes: the file is only appended
            // to (module docs, "Whole chunks").
            .disable_seeking(true)
            .profile("ros2")
            .library(concat!("onav-logger ", env!("CARGO_PKG_VERSION")))
            // No zstd worker threads: the write thread is the logger's one compressing core.
            .compression_threads(0);
        let fail = |e| WriteError::from_mcap(&path, e);
        let mut mcap = mcap_options.create(sink).map_err(fail)?;
        let mut channel_ids = [0u16; Channel::COUNT];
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
        let sync = ClockSync::read();
        let or_unknown = |v: Option<String>| v.unwrap_or_else(|| "unknown".to_owned());
        let mut onav = BTreeMap::new();
        for (k, v) in [
            ("name", meta.name.clone()),
            ("scenario", meta.scenario.clone()),
            ("host", meta.host.clone()),
            ("software", "onav-logger".to_owned()),
            ("software_version", env!("CARGO_PKG_VERSION").to_owned()),
            ("start_time_utc", utc_text(start.unix_ns)),
            ("start_unix_ns", start.unix_ns.to_string()),
            ("start_monotonic_ns", start.monotonic_ns.to_string()),
            (
                "clock",
                "log and publish times, /tf stamps: Unix ns = CLOCK_MONOTONIC + clock_offset_ns; \
                 payload stamps: CLOCK_MONOTONIC ns"
                    .to_owned(),
            ),
            ("log_time", "unix".to_owned()),
            ("clock_offset_ns", start.clock().offset_ns().to_string()),
            ("clock_offset_gap_ns", start.gap_ns.to_string()),
            ("clock_sync", sync.state.to_owned()),
            ("clock_sync_status", or_unknown(sync.status.map(|s| format!("{s:#x}")))),
            ("clock_est_error_us", or_unknown(sync.est_error_us.map(|e| e.to_string()))),
            ("clock_max_error_us", or_unknown(sync.max_error_us.map(|e| e.to_string()))),
            ("clock_sync_daemon", sync.daemon.clone()),
            (
                "chunk_layout",
                "payloads and derived channels (/tf, /cmd_vel) in chunks of their own, each written whole"
                    .to_owned(),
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
                log_time: start.monotonic_ns,
                create_time: start.unix_ns,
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
            counts: [ChannelCounts::default(); Channel::COUNT],
            gaps: [GapTracker::default(); Channel::COUNT],
            clock: start.clock(),
            held: HeldChunk::default(),
            open_bytes: 0,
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

    /// CLOCK_MONOTONIC when the file was created, ns (the baseline of the timed flush; the
    /// trial's start, in the metadata, is [`TrialMeta::start`] when it is given).
    pub fn start_monotonic_ns(&self) -> u64 {
        self.start_monotonic_ns
    }

    /// The counts so far, indexed by [`Channel::index`].
    pub fn counts(&self) -> &[ChannelCounts; Channel::COUNT] {
        &self.counts
    }

    /// The trial's clock offset, applied to every log time, publish time and `/tf` stamp.
    pub fn clock(&self) -> WallClock {
        self.clock
    }

    /// The first write error, once the writer has failed.
    pub fn error(&self) -> Option<&WriteError> {
        self.error.as_ref()
    }

    /// Writes a payload on its channel (and `/tf` or `/cmd_vel` for frames and sent commands).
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
            Sample::Sent(m) => self.write_logged(m),
        }
    }

    fn write_logged<M: Logged>(&mut self, msg: &M) -> Result<(), WriteError> {
        let seq = msg.log_seq();
        let stamp = msg.log_time_ns();
        let time = self.clock.to_unix_ns(stamp);
        msg.encode_cdr(&mut self.buf);
        self.put(M::CHANNEL, msg.publisher_key(), seq, time)?;
        if self.options.ros_channels {
            // Downcast by channel: the derived ROS messages of frames, sent commands and states.
            match M::CHANNEL {
                Channel::MocapFrames => {
                    if let Some(frame) = as_frame(msg) {
                        encode_tf(frame, time, &self.options.tf_frame_id, &mut self.buf);
                        self.put(Channel::Tf, 0, seq, time)?;
                    }
                }
                Channel::RobotSent => {
                    if let Some(sent) = as_sent(msg) {
                        Twist::from_sent(sent).encode_cdr(&mut self.buf);
                        self.put(Channel::CmdVel, 0, seq, time)?;
                    }
                }
                Channel::ControlState => {
                    if let Some(state) = as_state(msg) {
                        encode_goal(state, time, &self.options.tf_frame_id, &mut self.buf);
                        self.put(Channel::Goal, 0, seq, time)?;
                    }
                }
                _ => {}
            }
        }
        if self.open_bytes.max(self.held.data.len()) >= self.options.chunk_size as usize {
            self.close_chunks()?;
        }
        Ok(())
    }

    /// Writes `self.buf` as one message of `channel` (a derived one is held for its chunk).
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
        self.unflushed = true;
        if channel.group() == ChunkGroup::Derived {
            self.held.data.extend_from_slice(&self.buf);
            self.held
                .messages
                .push((channel, header, self.buf.len() + MESSAGE_RECORD_OVERHEAD));
            self.counts[i].written += 1;
            return Ok(());
        }
        match self.mcap.write_to_known_channel(&header, &self.buf) {
            Ok(()) => {
                self.counts[i].written += 1;
                self.open_bytes += self.buf.len() + MESSAGE_RECORD_OVERHEAD;
                Ok(())
            }
            Err(e) => {
                self.counts[i].lost += 1;
                Err(self.fail(e))
            }
        }
    }

    /// Closes the open payload chunk, then writes the held derived messages as a chunk of their
    /// own and closes it too; each reaches the file whole.
    fn close_chunks(&mut self) -> Result<(), WriteError> {
        self.open_bytes = 0;
        if self.error.is_some() {
            return Ok(());
        }
        self.mcap.flush().map_err(|e| self.fail(e))?;
        if self.held.messages.is_empty() {
            return Ok(());
        }
        let mut held = std::mem::take(&mut self.held);
        let mut at = 0;
        let mut result = Ok(());
        for (n, (_, header, record)) in held.messages.iter().enumerate() {
            let len = record - MESSAGE_RECORD_OVERHEAD;
            if let Err(e) = self
                .mcap
                .write_to_known_channel(header, &held.data[at..at + len])
            {
                // This one and the rest were counted written: they are lost.
                for (c, _, _) in &held.messages[n..] {
                    self.counts[c.index()].written -= 1;
                    self.counts[c.index()].lost += 1;
                }
                result = Err(self.fail(e));
                break;
            }
            at += len;
        }
        held.messages.clear();
        held.data.clear();
        self.held = held;
        result?;
        self.mcap.flush().map_err(|e| self.fail(e))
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
        self.close_chunks()
    }

    /// Writes the `onav_counts` metadata, the summary and the footer, flushes and syncs the file.
    pub fn finish(mut self) -> Result<TrialSummary, FinishError> {
        // The held derived messages are the file's last chunk; an error here is the file's.
        let _ = self.close_chunks();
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

/// The sent command, when `M` is [`SentCommand`].
fn as_sent<M: Logged>(msg: &M) -> Option<&SentCommand> {
    (msg as &dyn std::any::Any).downcast_ref::<SentCommand>()
}

/// The state, when `M` is [`NavState`].
fn as_state<M: Logged>(msg: &M) -> Option<&NavState> {
    (msg as &dyn std::any::Any).downcast_ref::<NavState>()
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::read::{read_trial, Select, TrialReader};
    use crate::schema::tests::{
        sample_cmd, sample_frame, sample_sent, sample_state, sample_timing,
    };
    use onav_bus::{Origin, TrialEvent, TrialEventKind};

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
            w.write(&sample_sent(seq)).unwrap();
        }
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
        assert_eq!(trial.sent[4], sample_sent(4));
        assert_eq!(trial.cmd_vel.len(), 50);
        assert_eq!(trial.cmd_vel[0].linear[0], sample_sent(0).v);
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

        // Log times are the payload stamps moved to Unix time by the trial's one offset,
        // recorded with how it was measured and the clock's state.
        let offset: i64 = onav["clock_offset_ns"].parse().unwrap();
        let start_unix: u64 = onav["start_unix_ns"].parse().unwrap();
        let start_mono: u64 = onav["start_monotonic_ns"].parse().unwrap();
        assert_eq!(offset, start_unix as i64 - start_mono as i64);
        assert!(onav["clock_offset_gap_ns"].parse::<u64>().unwrap() < 1_000_000);
        assert_eq!(onav["log_time"], "unix");
        for key in [
            "clock_sync",
            "clock_sync_status",
            "clock_est_error_us",
            "clock_sync_daemon",
        ] {
            assert!(!onav[key].is_empty(), "{key}");
        }
        let wall = |mono: u64| mono.checked_add_signed(offset).unwrap();
        assert_eq!(
            trial.tf[0][0].sec as u64,
            wall(sample_frame(0).publish_time_ns) / 1_000_000_000
        );
        // The streaming reader agrees, in file order, with MCAP header fields filled.
        let mut reader = TrialReader::open(&summary.path, Select::ALL).unwrap();
        let first = reader.next().unwrap().unwrap();
        assert_eq!(first.channel, Channel::MocapFrames);
        assert_eq!(first.log_time, wall(sample_frame(0).publish_time_ns));
        assert_eq!(first.publish_time, first.log_time);
        // Eight channels of 50 (frames, /tf, commands, sent commands, /cmd_vel, states, goals,
        // timings) and one event, the first message taken above.
        assert_eq!(reader.by_ref().count(), 50 * 8 + 1 - 1);
        assert!(reader.recovery().complete);
        assert_eq!(reader.recovery().messages(), 401);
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
        let got = TrialReader::new(&bytes[..], Select::ALL)
            .filter_map(Result::ok)
            .count();
        // Two states and their goals.
        assert_eq!(got, 4);
        w.finish().unwrap();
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
