//! The stack's child processes, written once: spawn, the READY handshake with a bounded wait,
//! line-by-line output forwarding, and the ordered stop. The launcher (`onav run`), the loop
//! benchmark (`onav-replay bench`) and the whole-process tests all start their processes
//! through it.
//!
//! - [`Spec`]: what to start (program, arguments, environment, what becomes of stdin, stdout
//!   and stderr, and two switches, off by default: [`Spec::own_process_group`] and
//!   [`Spec::parent_death_signal`]).
//! - [`Process`]: the running child: [`Process::wait_ready`], [`Process::signal`],
//!   [`Process::wait_exit`], [`Process::stop`] (signal, bounded wait, then SIGKILL), and its
//!   output as [`Lines`]. Dropping a `Process` that still runs kills (SIGKILL) and reaps it, so a
//!   failing caller leaves nothing running.
//! - [`Lines`]: a piped stream read line by line on a thread of its own: each line is
//!   forwarded whole (`[name] line`, written under one lock for this process's stdout and
//!   stderr both, so two children's lines are never spliced into one, even where stdout and
//!   stderr are one pipe) and/or kept for the caller to wait on; [`write_line`] writes the
//!   starter's own lines under the same lock. The pipe is always drained to its end, so a child never blocks on a full pipe;
//!   bytes that are not UTF-8 are kept lossily, never end the reading.
//!
//! Every wait is bounded, and every operation has its own error ([`SpawnError`],
//! [`ReadyError`], [`SignalError`], [`WaitError`], [`StopError`]).
//!
//! # The READY protocol
//!
//! A process of the stack tells whoever started it that it is usable by printing the line
//! `READY` on stdout (surrounding white space is ignored) and flushing stdout. It prints it once,
//! after it has opened everything another process relies on: its iceoryx2 publishers (opened
//! before READY, because iceoryx2 0.10 can lose what a new cross-process publisher sends before
//! a subscriber first looks: a consumer looks once a producer printed READY, and the launcher
//! starts consumers first) and subscribers, its sockets and its first file. Before READY it may
//! print other lines (the loop prints its `rt: ...` report and `loop: ...`), after it too
//! (`FINISHED`, `COUNTS`, `stopped: ...`, a stats line). A process that cannot start prints no
//! READY: it says why on stderr and exits non-zero.
//!
//! | process | READY once |
//! |---|---|
//! | `onav-loop` | its ports are open and its real-time settings applied (after its `rt:` and `loop:` lines) |
//! | `onav-logger` | its subscribers are open and the first trial file exists |
//! | `onav-ingest` | the publisher is open and the UDP socket bound (Vicon) or the client started (VRPN; the server need not be up) |
//! | `onav-drive` | the DDS writer and the bus subscriber are open |
//! | `onav-sim live` | its ports (and its UDP socket) are open, before its first frame |
//! | `onav-replay play` | its publisher is open, `--lead-in` before its first frame |
//!
//! The starter waits a bounded time ([`Process::wait_ready`]): a process that exits, or stays
//! silent past the bound, failed to start ([`ReadyError`]); the caller then stops it.
//!
//! # Stopping
//!
//! [`Process::stop`] sends SIGINT (every process of the stack handles SIGINT and SIGTERM the
//! same way: the loop commands zero and publishes its Stop, the logger finishes its file),
//! waits up to a grace period, then sends SIGKILL, and returns the exit status and whether it
//! had to kill. The launcher stops its processes in order with it (the loop first, the logger
//! last).
//!
//! ```
//! use onav_proc::{Output, Process, Spec};
//! use std::time::Duration;
//!
//! let spec = Spec::new("greeter", "/bin/sh")
//!     .args(["-c", "echo hello; echo READY; read line"])
//!     .stdin_piped()
//!     .stdout(Output::keep());
//! let mut p = Process::spawn(&spec)?;
//! p.wait_ready(Duration::from_secs(10))?;
//! assert_eq!(p.stdout().all(), ["hello", "READY"]);
//! let stopped = p.stop(Duration::from_secs(10))?;
//! assert!(!stopped.killed);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

mod lines;
mod process;
mod spec;

pub use lines::{write_line, Lines};
pub use process::{Process, ReadyError, SignalError, SpawnError, StopError, Stopped, WaitError};
pub use spec::{Forward, Output, Spec};

/// A signal number (`libc::SIGINT`, `libc::SIGTERM`, ...).
pub type Signal = libc::c_int;
