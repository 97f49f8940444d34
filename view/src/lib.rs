//! The onav live viewer (`onav-view`): the bus served live to Foxglove over its WebSocket
//! protocol, with the same topics, `ros2msg` schemas and `cdr` bytes as the trial file, so one
//! Foxglove layout (`configs/foxglove/`) opens a live run and a recorded trial alike.
//!
//! - [`config`]: the `[view]` table ([`ViewTable`]): bind address (127.0.0.1 by default: the
//!   protocol has no authentication), port (8765), the per-client queue, the rate caps.
//! - [`relay`]: a bounded queue of its own for every client, in front of the SDK's server, that
//!   drops and counts what a slow client cannot take.
//! - [`run`](mod@run): the process body: the bus drained and handed to the SDK's channels.
//! - [`client`]: a plain client (subscribes to everything, counts), for the benchmark.
//!
//! The channel table, the schemas and the encoders are the logger's
//! ([`onav_logger::schema`]): one place says which topics exist and how they are encoded.

pub mod client;
pub mod config;
pub mod relay;
pub mod run;

pub use config::{ViewTable, ViewTableError};
pub use relay::ClientReport;
pub use run::{run, ViewConfig, ViewError, ViewEvent, ViewReport};
