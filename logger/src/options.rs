//! How a trial file is written ([`WriterOptions`], [`Compression`]) and the `[logger]` table of
//! a stack file ([`LoggerTable`]: the writer options plus the queue capacity), each checked
//! field by field, the refusal naming the field.

use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::time::Duration;

use crate::schema::DEFAULT_TF_FRAME;

/// Default uncompressed chunk size target, bytes.
pub const DEFAULT_CHUNK_SIZE: u64 = 128 * 1024;
/// Default interval between timed flushes.
pub const DEFAULT_FLUSH_INTERVAL: Duration = Duration::from_millis(100);
/// Default capacity of the queue between the drain and write threads, samples.
pub const DEFAULT_QUEUE_CAPACITY: usize = 4096;
/// Largest queue capacity accepted, samples (a minute of every channel at 1 kHz, about).
pub const MAX_QUEUE_CAPACITY: usize = 1 << 20;

/// Chunk compression of a trial file.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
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

    pub(crate) fn to_mcap(self) -> Option<mcap::Compression> {
        match self {
            Compression::Zstd => Some(mcap::Compression::Zstd),
            Compression::Lz4 => Some(mcap::Compression::Lz4),
            Compression::None => None,
        }
    }
}

/// How a [`TrialWriter`](crate::TrialWriter) writes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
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
    /// Also write `/cmd_vel` (Twist), `/tf` (TFMessage) and `/onav/control/goal` (PoseStamped)
    /// for Foxglove (default true).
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

/// A [`WriterOptions`] or [`LoggerTable`] field out of range.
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

/// The `[logger]` table of a stack file, as `onav-logger --config-table FILE` reads it: the
/// [`WriterOptions`] under their own names, plus the capacity of the queue between the bus and
/// the disk. Every key is optional; the keys and defaults are listed in the
/// [crate docs](crate#the-logger-table).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LoggerTable {
    /// [`WriterOptions::chunk_size`], bytes.
    pub chunk_size: u64,
    /// [`WriterOptions::flush_ms`], ms.
    pub flush_ms: u64,
    /// [`WriterOptions::compression`].
    pub compression: Compression,
    /// [`WriterOptions::tf_frame_id`].
    pub tf_frame_id: String,
    /// [`WriterOptions::ros_channels`].
    pub ros_channels: bool,
    /// Capacity of the drain-to-write queue, samples (default 4096; 1 to 2^20).
    pub queue_capacity: usize,
}

impl Default for LoggerTable {
    fn default() -> Self {
        LoggerTable::new(&WriterOptions::default(), DEFAULT_QUEUE_CAPACITY)
    }
}

/// A `[logger]` table that cannot be used, naming the key.
#[derive(Debug, thiserror::Error)]
pub enum TableError {
    /// The file could not be read.
    #[error("cannot read the logger table {path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// The text is not TOML.
    #[error("the logger table {origin} is not TOML: {message}")]
    Toml {
        /// The file, or "text".
        origin: String,
        /// The parser's message (line and column).
        message: String,
    },
    /// A key is unknown, of the wrong type or out of range.
    #[error("logger.{key}: {reason}")]
    Key {
        /// The key.
        key: String,
        /// What is wrong with it.
        reason: String,
    },
}

impl From<OptionsError> for TableError {
    fn from(e: OptionsError) -> TableError {
        TableError::Key {
            key: e.field.to_owned(),
            reason: e.reason,
        }
    }
}

impl LoggerTable {
    /// The table of these writer options and this queue capacity.
    pub fn new(writer: &WriterOptions, queue_capacity: usize) -> LoggerTable {
        LoggerTable {
            chunk_size: writer.chunk_size,
            flush_ms: writer.flush_ms,
            compression: writer.compression,
            tf_frame_id: writer.tf_frame_id.clone(),
            ros_channels: writer.ros_channels,
            queue_capacity,
        }
    }

    /// The writer's part of the table.
    pub fn writer_options(&self) -> WriterOptions {
        WriterOptions {
            chunk_size: self.chunk_size,
            flush_ms: self.flush_ms,
            compression: self.compression,
            tf_frame_id: self.tf_frame_id.clone(),
            ros_channels: self.ros_channels,
        }
    }

    /// Checks every field, naming the first bad one.
    pub fn validate(&self) -> Result<(), OptionsError> {
        self.writer_options().validate()?;
        if !(1..=MAX_QUEUE_CAPACITY).contains(&self.queue_capacity) {
            return Err(OptionsError {
                field: "queue_capacity",
                reason: format!(
                    "{} samples is outside 1 ..= {MAX_QUEUE_CAPACITY}",
                    self.queue_capacity
                ),
            });
        }
        Ok(())
    }

    /// Reads a parsed `[logger]` table, validated; the error names the first bad key (an
    /// unknown one, one of the wrong type, one out of range).
    pub fn from_table(table: &toml::Table) -> Result<LoggerTable, TableError> {
        // Each key alone over the defaults first, so that a refusal names its key.
        for (key, value) in table {
            let alone = toml::Table::from_iter([(key.clone(), value.clone())]);
            if let Err(e) = toml::Value::Table(alone).try_into::<LoggerTable>() {
                return Err(TableError::Key {
                    key: key.clone(),
                    reason: e.message().trim().to_owned(),
                });
            }
        }
        let parsed: LoggerTable =
            toml::Value::Table(table.clone())
                .try_into()
                .map_err(|e: toml::de::Error| TableError::Key {
                    key: String::new(),
                    reason: e.message().trim().to_owned(),
                })?;
        parsed.validate()?;
        Ok(parsed)
    }

    /// Parses and validates TOML text holding the table's keys (`origin` names it in errors).
    pub fn from_toml_str(text: &str, origin: &str) -> Result<LoggerTable, TableError> {
        let table: toml::Table = toml::from_str(text).map_err(|e| TableError::Toml {
            origin: origin.to_owned(),
            message: e.to_string(),
        })?;
        LoggerTable::from_table(&table)
    }

    /// Reads, parses and validates a file holding the table's keys.
    pub fn load(path: &Path) -> Result<LoggerTable, TableError> {
        let text = std::fs::read_to_string(path).map_err(|source| TableError::Read {
            path: path.to_owned(),
            source,
        })?;
        LoggerTable::from_toml_str(&text, &path.display().to_string())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bad_options_name_the_field() {
        let opts = WriterOptions {
            chunk_size: 10,
            ..WriterOptions::default()
        };
        assert_eq!(opts.validate().unwrap_err().field, "chunk_size");
    }

    #[test]
    fn the_table_keys_are_the_writer_options_names_plus_the_queue_capacity() {
        let keys = |v: toml::Value| v.as_table().unwrap().keys().cloned().collect::<Vec<_>>();
        let writer = keys(toml::Value::try_from(WriterOptions::default()).unwrap());
        let mut table = keys(toml::Value::try_from(LoggerTable::default()).unwrap());
        table.retain(|k| k != "queue_capacity");
        assert_eq!(table, writer);
        assert_eq!(
            LoggerTable::default().writer_options(),
            WriterOptions::default()
        );
    }

    #[test]
    fn a_table_reads_with_defaults_for_what_it_leaves_out() {
        let t =
            LoggerTable::from_toml_str("flush_ms = 20\ncompression = \"lz4\"\n", "text").unwrap();
        assert_eq!(t.flush_ms, 20);
        assert_eq!(t.compression, Compression::Lz4);
        assert_eq!(t.chunk_size, DEFAULT_CHUNK_SIZE);
        assert_eq!(t.queue_capacity, DEFAULT_QUEUE_CAPACITY);
    }

    #[test]
    fn a_bad_table_is_refused_naming_the_key() {
        let refused = |text: &str| {
            LoggerTable::from_toml_str(text, "text")
                .unwrap_err()
                .to_string()
        };
        let e = refused("chunk_kib = 128\n");
        assert!(e.starts_with("logger.chunk_kib: unknown field"), "{e}");
        let e = refused("flush_ms = 0.5\n");
        assert!(e.starts_with("logger.flush_ms: "), "{e}");
        let e = refused("compression = \"brotli\"\n");
        assert!(e.starts_with("logger.compression: "), "{e}");
        let e = refused("chunk_size = 1024\n");
        assert!(e.starts_with("logger.chunk_size: 1024 bytes"), "{e}");
        let e = refused("queue_capacity = 0\n");
        assert!(e.starts_with("logger.queue_capacity: "), "{e}");
        let e = refused("tf_frame_id = \"\"\n");
        assert!(e.starts_with("logger.tf_frame_id: "), "{e}");
        let e = refused("flush_ms = \n");
        assert!(e.contains("is not TOML"), "{e}");
    }
}
