//! The launcher of the onav stack (`onav`): reads a stack configuration, starts its processes in order
//! (logger, loop, drive, ingest or sim), waits until each is ready, supervises them (restarting the logger
//! and ingest if they die), and on Ctrl-C or the end of the trial stops them all, the loop first so the
//! robot is commanded to zero while the logger still records.
//!
//! The launcher ties nothing together itself: it only starts processes, which meet on the iceoryx2 bus
//! under the run's prefix (`ONAV_IOX_PREFIX`).
//!
//! - [`config`]: the stack configuration ([`config::StackConfig`]).
//! - [`plan`]: the processes in start order with their arguments and tables, and the stop order.
//! - [`health`]: the processes' health as the launcher sees it, published on the bus
//!   (`onav/launch/health`) for `onav top`.
//! - [`supervise`]: one process started (READY awaited, output forwarded) and stopped, on
//!   `onav_proc`.
//! - [`run`](mod@run): the whole run ([`run::run`]): start, supervision with restarts, the ordered
//!   stop; what it says comes out as [`run::Event`]s. The binary `onav` is its arguments, the
//!   Ctrl-C handler and the exit code.

pub mod config;
pub mod health;
pub mod plan;
pub mod run;
pub mod supervise;

/// The embedded default stack: the sim lab's head-on trial, Vicon UDP into ingest, the loop at 100 Hz.
pub const EMBEDDED_SIM: &str = include_str!("../../configs/sim.toml");
/// The head-on scenario the embedded default plays.
pub const EMBEDDED_HEAD_ON: &str = include_str!("../../configs/scenarios/head-on.toml");
