//! Starting, watching and stopping the stack's processes, on [`onav_proc`]: bounded waits for
//! `READY`, each process's output forwarded line by line as `[name] line`, and the stop of one
//! process (SIGINT, a bounded wait, then SIGKILL).

use std::path::{Path, PathBuf};
use std::time::Duration;

use onav_proc::{Forward, Output, Process, ReadyError, SpawnError, Spec, Stopped};

use crate::plan::ProcessSpec;

/// A process that failed to start.
#[derive(Debug, thiserror::Error)]
pub enum SuperviseError {
    /// The executable could not be started.
    #[error(transparent)]
    Spawn(#[from] SpawnError),
    /// It did not print READY in time (it is killed).
    #[error(transparent)]
    NotReady(#[from] ReadyError),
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

/// Starts a process with the run's environment and waits (bounded) for its `READY` line; its
/// stdout and stderr are forwarded line by line with a `[name]` prefix to the launcher's own.
/// A process that does not get ready is killed.
pub fn start(
    spec: &ProcessSpec,
    env: &[(String, String)],
    ready_timeout: Duration,
) -> Result<Running, SuperviseError> {
    let mut child = Spec::new(spec.name, &spec.program)
        .args(&spec.args)
        // The output is piped through the launcher, not a terminal: no colour codes.
        .env("NO_COLOR", "1")
        .stdout(Output::forward(Forward::Stdout))
        .stderr(Output::forward(Forward::Stderr));
    for (k, v) in env {
        child = child.env(k, v);
    }
    let mut process = Process::spawn(&child)?;
    // On an error `process` is dropped here: killed and reaped.
    process.wait_ready(ready_timeout)?;
    Ok(Running {
        spec: spec.clone(),
        process,
        restarts: 0,
    })
}

/// The ordered stop of one process: SIGINT, up to `grace` for it to exit, then SIGKILL. How it
/// ended (`None` when it could not be waited for).
pub fn stop(running: &mut Running, grace: Duration) -> Option<Stopped> {
    running.process.stop(grace).ok()
}

/// The folder of the launcher's own executable, where cargo puts the stack's other binaries.
pub fn bin_dir() -> PathBuf {
    std::env::current_exe()
        .ok()
        .and_then(|p| p.parent().map(Path::to_path_buf))
        .unwrap_or_else(|| PathBuf::from("."))
}
