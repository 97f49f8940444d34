//! Starting, watching and stopping the stack's processes: bounded waits for `READY`, restarts of the
//! restartable ones, and an ordered stop (the loop first, so it commands zero while the logger still records).

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

/// One process of the stack.
#[derive(Clone, Debug)]
pub struct ProcessSpec {
    /// Short name used in output (`logger`, `loop`, `ingest`, `sim`, `drive`).
    pub name: &'static str,
    /// The executable.
    pub program: PathBuf,
    /// Its arguments.
    pub args: Vec<String>,
    /// Restarted when it dies (logger, ingest); a dead non-restartable process ends the run.
    pub restartable: bool,
}

/// A process that failed to start or died.
#[derive(Debug, thiserror::Error)]
pub enum SuperviseError {
    /// The executable could not be started.
    #[error("{name}: cannot start {program}: {source}")]
    Spawn {
        /// The process.
        name: &'static str,
        /// The executable.
        program: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// It did not print READY in time.
    #[error("{name}: not ready after {waited:?}{exited}")]
    NotReady {
        /// The process.
        name: &'static str,
        /// How long the launcher waited.
        waited: Duration,
        /// How it ended, if it did.
        exited: String,
    },
}

/// A running process with its output forwarded.
pub struct Running {
    /// What was started.
    pub spec: ProcessSpec,
    /// The child.
    pub child: Child,
    /// How many times it was restarted.
    pub restarts: u32,
}

/// Starts a process with the run's environment and waits (bounded) for its `READY` line; its stdout and stderr
/// are forwarded line by line with a `[name]` prefix.
pub fn start(
    spec: &ProcessSpec,
    env: &[(String, String)],
    ready_timeout: Duration,
) -> Result<Running, SuperviseError> {
    let mut cmd = Command::new(&spec.program);
    cmd.args(&spec.args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    // The output is piped through the launcher, not a terminal: no colour codes.
    cmd.env("NO_COLOR", "1");
    for (k, v) in env {
        cmd.env(k, v);
    }
    let mut child = cmd.spawn().map_err(|source| SuperviseError::Spawn {
        name: spec.name,
        program: spec.program.clone(),
        source,
    })?;
    let (ready_tx, ready_rx) = mpsc::channel::<()>();
    if let Some(out) = child.stdout.take() {
        let name = spec.name;
        std::thread::spawn(move || {
            for line in BufReader::new(out).lines().map_while(Result::ok) {
                if line.trim() == "READY" {
                    let _ = ready_tx.send(());
                }
                println!("[{name}] {line}");
            }
        });
    }
    if let Some(err) = child.stderr.take() {
        let name = spec.name;
        std::thread::spawn(move || {
            for line in BufReader::new(err).lines().map_while(Result::ok) {
                eprintln!("[{name}] {line}");
            }
        });
    }
    let started = Instant::now();
    loop {
        match ready_rx.recv_timeout(Duration::from_millis(50)) {
            Ok(()) => {
                return Ok(Running {
                    spec: spec.clone(),
                    child,
                    restarts: 0,
                })
            }
            Err(mpsc::RecvTimeoutError::Timeout) | Err(mpsc::RecvTimeoutError::Disconnected) => {
                if let Ok(Some(status)) = child.try_wait() {
                    return Err(SuperviseError::NotReady {
                        name: spec.name,
                        waited: started.elapsed(),
                        exited: format!(" (exited: {status})"),
                    });
                }
                if started.elapsed() > ready_timeout {
                    let _ = child.kill();
                    let _ = child.wait();
                    return Err(SuperviseError::NotReady {
                        name: spec.name,
                        waited: started.elapsed(),
                        exited: String::new(),
                    });
                }
            }
        }
    }
}

/// Sends SIGINT and waits up to `grace` for the process to exit, then SIGKILL. Returns its exit code, if any.
pub fn stop(running: &mut Running, grace: Duration) -> Option<i32> {
    if let Ok(Some(status)) = running.child.try_wait() {
        return status.code();
    }
    if let Ok(pid) = i32::try_from(running.child.id()) {
        // SAFETY: kill(2) on our own child's pid with a valid signal number has no memory effects.
        unsafe {
            libc::kill(pid, libc::SIGINT);
        }
    }
    let deadline = Instant::now() + grace;
    while Instant::now() < deadline {
        if let Ok(Some(status)) = running.child.try_wait() {
            return status.code();
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    eprintln!(
        "[launcher] {} did not stop within {grace:?}: killing it",
        running.spec.name
    );
    let _ = running.child.kill();
    running.child.wait().ok().and_then(|s| s.code())
}

/// The folder of the launcher's own executable, where cargo puts the stack's other binaries.
pub fn bin_dir() -> PathBuf {
    std::env::current_exe()
        .ok()
        .and_then(|p| p.parent().map(Path::to_path_buf))
        .unwrap_or_else(|| PathBuf::from("."))
}
