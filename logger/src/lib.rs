//! The onav logger: every bus channel recorded to one MCAP file per trial, readable with no
//! code of ours (`ros2msg` schemas, `cdr` messages), and read back bit for bit by replay.
//!
//! One job per module:
//! - [`schema`]: the channels, their `ros2msg` schemas and each payload's CDR, both ways.
//! - [`options`]: how a file is written ([`WriterOptions`], [`Compression`]) and the
//!   `[logger]` table ([`LoggerTable`]), validated field by field.
//! - [`meta`]: what is known of a trial before its first message ([`TrialMeta`]: name,
//!   scenario, host, parameters, the attached config, the start time), file names, UTC text.
//! - [`writer`]: [`TrialWriter`] (one trial to one MCAP file), its counts and drops.
//! - [`read`]: the one reader of the format: [`TrialReader`] (streaming in file order, only
//!   the selected channels decoded, an unfinished file yielding its closed chunks),
//!   [`TrialHead`] (metadata and attachment, from the file's start) and [`read_trial`] (a
//!   whole file).
//! - [`recover`]: [`recover_trial`], a crashed file rewritten into a finished one.
//! - [`run`]: the `onav-logger` process: a drain thread on the bus, a write thread on the disk.
//!
//! ```
//! use onav_logger::{read_trial, schema::Channel, TrialMeta, TrialWriter, WriterOptions};
//! use onav_bus::NavState;
//! let dir = tempfile::tempdir().unwrap();
//! let meta = TrialMeta::new("doc");
//! let mut writer = TrialWriter::create(dir.path(), &meta, &WriterOptions::default()).unwrap();
//! writer.write(&NavState { z: 0.1 + 0.2, stamp_ns: 1, ..NavState::default() }).unwrap();
//! let summary = writer.finish().unwrap();
//! let trial = read_trial(&summary.path).unwrap();
//! assert!(trial.complete);
//! assert_eq!(trial.states[0].z, 0.1 + 0.2);
//! assert_eq!(trial.counts[Channel::ControlState.index()], 1);
//! ```
//!
//! # The `[logger]` table
//!
//! The `[logger]` table of a stack file (what `onav run` hands to `onav-logger` with
//! `--config-table`) names its keys as [`WriterOptions`] does, plus the queue capacity
//! ([`LoggerTable`]). Every key is optional; an unknown key, a value of the wrong type or out
//! of range is refused at start, naming the key (`logger.<key>: ...`).
//!
//! | key | default | meaning |
//! |---|---|---|
//! | `chunk_size` | `131072` | uncompressed chunk size target, bytes (4 KiB to 16 MiB; 64 to 256 KiB recommended) |
//! | `flush_ms` | `100` | the timed flush closes the open chunk at most this often, ms: what a crash can lose (0 to 60000) |
//! | `compression` | `"zstd"` | chunk compression: `"zstd"`, `"lz4"` or `"none"` |
//! | `tf_frame_id` | `"world"` | parent frame of the `/tf` transforms |
//! | `ros_channels` | `true` | also write `/cmd_vel` (Twist), `/tf` (TFMessage) and `/onav/control/goal` (PoseStamped), for Foxglove |
//! | `queue_capacity` | `4096` | samples the queue between the bus and the disk holds (1 to 2^20); a full queue drops, counted per channel |
//!
//! ```
//! use onav_logger::LoggerTable;
//! let documented = "chunk_size = 131072\nflush_ms = 100\ncompression = \"zstd\"\n\
//!                   tf_frame_id = \"world\"\nros_channels = true\nqueue_capacity = 4096\n";
//! assert_eq!(LoggerTable::from_toml_str(documented, "doc").unwrap(), LoggerTable::default());
//! let e = LoggerTable::from_toml_str("chunk_kib = 128\n", "doc").unwrap_err();
//! assert!(e.to_string().starts_with("logger.chunk_kib: unknown field"));
//! ```

#![cfg_attr(test, allow(clippy::unwrap_used))]

pub mod meta;
pub mod options;
pub mod read;
pub mod recover;
pub mod run;
pub mod schema;
pub mod subscribe;
pub mod writer;

pub use meta::{AttachedFile, TrialMeta, TrialStart};
pub use options::{Compression, LoggerTable, OptionsError, TableError, WriterOptions};
pub use read::{
    read_trial, ReadError, ReadMessage, Recovery, Select, Trial, TrialHead, TrialReader,
};
pub use recover::{recover_trial, RecoverError};
pub use schema::{Channel, Logged, LoggedMessage, Sample};
pub use writer::{FinishError, TrialSummary, TrialWriter, WriteError};
