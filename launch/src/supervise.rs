//! Checking, starting, watching and stopping the stack's processes, on [`onav_proc`]: each
//! process's `--check` run before anything starts, each process started in a process group of
//! its own with a parent-death signal, bounded waits for `READY`, each process's output
//! forwarded line by line as `[name] line`.
//!
//! Why a group of its own: a terminal's Ctrl-C goes to its foreground process group, and a
//! `kill -TERM -- -PGID` (what `systemctl stop` with `KillMode=control-group` and container
//! runtimes send) to a whole group; either would reach every process at once, and the
//! outcome would be a race (the logger finishing its file before the loop's zero). In groups
//! of their own the children hear only the launcher, which stops them in order.
//!
//! Why the parent-death signal (SIGTERM, which every process of the stack takes as a stop): a
//! launcher killed with SIGKILL cannot stop anything; the kernel then sends each child SIGTERM,
//! so the loop still commands zero and publishes its Stop, the logger still finishes its file
//! (waiting, bounded, for that Stop: `--await-stop`), and nothing runs on. The kernel may send
//! it more than once (again each time the dying launcher's orphans pass from one of its threads
//! to the next): every process takes the repeats as the same one stop.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use onav_proc::{Forward, Output, Process, ReadyError, SpawnError, Spec};

use crate::plan::ProcessSpec;

/// The signal the kernel sends a child when the launcher dies (see the module docs).
pub const PARENT_DEATH_SIGNAL: onav_proc::Signal = libc::SIGTERM;
/// How long one process's `--check` may take.
pub const CHECK_TIMEOUT: Duration = Duration::from_secs(30);
/// How often a wait for READY also looks whether a stop was asked for.
const READY_SLICE: Duration = Duration::from_millis(50);

/// A process that failed to start.
#[derive(Debug, thiserror::Error)]
pub enum SuperviseError {
    /// The executable could not be started.
    #[error(transparent)]
    Spawn(#[from] SpawnError),
    /// It did not print READY in time.
    #[error(transparent)]
    NotReady(#[from] ReadyError),
}

/// A table refused by its process's own `--check`, or a check that could not be run.
#[derive(Debug, thiserror::Error)]
pub enum CheckError {
    /// The check ran and refused the table (its stderr says why, naming the field).
    #[error("{name} refuses its table: {reason}")]
    Refused {
        /// The process.
        name: &'static str,
        /// What it printed on stderr.
        reason: String,
    },
    /// The check could not be run to its end.
    #[error("{name}: its --check could not run: {reason}")]
    NotRun {
        /// The process.
        name: &'static str,
        /// Why.
        reason: String,
    },
}

/// A running process of the stack.
#[derive(Debug)]
pub struct Running {
    /// What was started.
    pub spec: ProcessSpec,
    /// The process (killed if dropped while it runs).
    pub process: Process,
    /// How many times it was restarted.
    pub restarts: u32,
}

/// How a child of the stack is started: its own process group, the parent-death signal, the
/// run's environment, no colour codes (the output is piped through the launcher).
fn child_spec(name: &str, program: &Path, args: &[String], env: &[(String, String)]) -> Spec {
    let mut spec = Spec::new(name, program)
        .args(args)
        .env("NO_COLOR", "1")
        .own_process_group(true)
        .parent_death_signal(Some(PARENT_DEATH_SIGNAL));
    for (k, v) in env {
        spec = spec.env(k, v);
    }
    spec
}

/// Runs `spec`'s process with `--check` added (bounded by [`CHECK_TIMEOUT`]): it parses and
/// validates its table, opens no bus, writes no file, and prints `ok` (exit 0) or its refusal
/// on stderr (exit 2).
pub fn check(spec: &ProcessSpec, env: &[(String, String)]) -> Result<(), CheckError> {
    let mut args = spec.args.clone();
    args.push("--check".into());
    let child = child_spec(spec.name, &spec.program, &args, env)
        .stdout(Output::keep())
        .stderr(Output::keep());
    let not_run = |reason: String| CheckError::NotRun {
        name: spec.name,
        reason,
    };
    let mut process = Process::spawn(&child).map_err(|e| not_run(e.to_string()))?;
    let status = process
        .wait_exit(CHECK_TIMEOUT)
        .map_err(|e| not_run(e.to_string()))?;
    let ok = process.stdout().all().iter().any(|l| l.trim() == "ok");
    if status.success() && ok {
        return Ok(());
    }
    let stderr = process.stderr().text();
    let reason = if stderr.trim().is_empty() {
        format!("exit {status} without a reason")
    } else {
        stderr.trim().to_owned()
    };
    Err(CheckError::Refused {
        name: spec.name,
        reason,
    })
}

/// Starts a process with the run's environment (see [`child_spec`]); its stdout and stderr are
/// forwarded line by line with a `[name]` prefix to the launcher's own.
pub fn spawn(spec: &ProcessSpec, env: &[(String, String)]) -> Result<Running, SuperviseError> {
    let child = child_spec(spec.name, &spec.program, &spec.args, env)
        .stdout(Output::forward(Forward::Stdout))
        .stderr(Output::forward(Forward::Stderr));
    Ok(Running {
        spec: spec.clone(),
        process: Process::spawn(&child)?,
        restarts: 0,
    })
}

/// Waits (bounded by `timeout`) for `running`'s READY: `Ok(true)` when it came, `Ok(false)`
/// when `cancel` said stop first (looked at every 50 ms).
pub fn wait_ready(
    running: &mut Running,
    timeout: Duration,
    cancel: &dyn Fn() -> bool,
) -> Result<bool, ReadyError> {
    let end = Instant::now() + timeout;
    loop {
        if cancel() {
            return Ok(false);
        }
        let left = end.saturating_duration_since(Instant::now());
        match running.process.wait_ready(left.min(READY_SLICE)) {
            Ok(()) => return Ok(true),
            Err(ReadyError::TimedOut { .. }) if !left.is_zero() && left > READY_SLICE => {}
            Err(ReadyError::TimedOut { name, .. }) => {
                return Err(ReadyError::TimedOut {
                    name,
                    waited: timeout,
                })
            }
            Err(e) => return Err(e),
        }
    }
}

/// [`spawn`] and [`wait_ready`] (a restart: no stop can cancel it, the supervisor looks at
/// stops between its polls).
pub fn start(
    spec: &ProcessSpec,
    env: &[(String, String)],
    ready_timeout: Duration,
) -> Result<Running, SuperviseError> {
    let mut running = spawn(spec, env)?;
    // On an error `running` is dropped here: killed and reaped.
    wait_ready(&mut running, ready_timeout, &|| false)?;
    Ok(running)
}

/// The folder of the launcher's own executable, where cargo puts the stack's other binaries.
pub fn bin_dir() -> PathBuf {
    std::env::current_exe()
        .ok()
        .and_then(|p| p.parent().map(Path::to_path_buf))
        .unwrap_or_else(|| PathBuf::from("."))
}
