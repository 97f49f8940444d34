//! The onav logger: every bus channel recorded to one MCAP file per trial, readable with no
//! code of ours (`ros2msg` schemas, `cdr` messages), and read back bit for bit by replay.
//!
//! - [`schema`]: the channels, their `ros2msg` schemas and each payload's CDR, both ways.
//! - [`writer`]: [`TrialWriter`] (one trial to one MCAP file) and [`read_trial`] /
//!   [`TrialReader`] (streaming, so an unfinished file yields its closed chunks).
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

#![cfg_attr(test, allow(clippy::unwrap_used))]

pub mod run;
pub mod schema;
pub mod writer;

pub use schema::{Channel, Logged, LoggedMessage, Sample};
pub use writer::{
    read_trial, recover_trial, Trial, TrialMeta, TrialReader, TrialSummary, TrialWriter,
    WriteError, WriterOptions,
};
