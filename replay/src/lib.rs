//! onav replay: logged trials back onto the bus, the loop's timing measured against the bare
//! timer and `cyclictest`, bit-exact re-simulation, and crash recovery (docs/replay.md).
//! The binary `onav-replay` is a thin shell over these modules.
//!
//! - [`loop_config`]: the [`LoopConfig`] a trial ran with, from the stack config attached to
//!   its file.
//!
//! Trial files are read with the logger's one reader ([`onav_logger::read`]: streaming with a
//! channel selection, the head, recovery), so replay and the logger cannot disagree on the
//! format.
//! - [`source`], [`play`]: frames from a trial, an ETH/UCY file or a scenario, published at
//!   their recorded timing on absolute deadlines (`onav-replay play`).
//! - [`bench`](mod@bench), [`stats`], [`cyclictest`], [`plot`]: the loop timing benchmark and its report,
//!   `.hgrm` files and plots (`onav-replay bench`).
//! - [`resim`]: every logged tick recomputed through the loop's own pure tick and compared bit
//!   for bit (`onav-replay resim`).
//! - [`whatif`]: a logged trial's humans open loop, the robot closed loop through the Jackal
//!   model with other parameters (`onav-replay resim --set KEY=VALUE --out DIR`).
//! - [`recover`]: a crashed file rewritten with a footer (the logger's implementation), and a
//!   trial copied with an edit (`onav-replay recover`).
//!
//! ```
//! use onav_replay::stats::{ratio, Summary};
//! let mut h = onav_replay::play::ns_histogram();
//! h.record(1_000).unwrap();
//! assert_eq!(Summary::of(&h).count, 1);
//! assert_eq!(ratio(12, 10), Some(1.2));
//! ```
//!
//! [`LoopConfig`]: onav_rt_loop::live::LoopConfig

pub mod bench;
pub mod cyclictest;
pub mod loop_config;
pub mod play;
pub mod plot;
pub mod recover;
pub mod resim;
pub mod source;
pub mod stats;
pub mod whatif;
