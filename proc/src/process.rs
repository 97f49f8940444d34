//! A started child: [`Process`], with the READY handshake, signals, bounded waits and the
//! ordered stop, each with its own error.

use std::fs::File;
use std::io;
use std::os::unix::process::{CommandExt, ExitStatusExt};
use std::path::PathBuf;
use std::process::{Child, ChildStdin, Command, ExitStatus, Stdio};
use std::sync::Arc;
use std::time::{Duration, Instant};

use crate::lines::{read_lines, unread, Lines, ReadyWait};
use crate::spec::{Output, Spec};
use crate::Signal;

/// How often a bounded wait for an exit looks (`try_wait`); the exit has no event to sleep on.
const EXIT_POLL: Duration = Duration::from_millis(5);
/// How often [`Process::wait_ready`] also looks whether the child exited (its stdout may be held
/// open by something it started).
const READY_POLL: Duration = Duration::from_millis(50);
/// How long, at most, a wait that saw the child exit still waits for its output to reach the
/// end of the pipes (a grandchild holding a pipe must not hold the caller).
const OUTPUT_DRAIN: Duration = Duration::from_secs(2);

/// The child could not be started.
#[derive(Debug, thiserror::Error)]
pub enum SpawnError {
    /// The executable could not be started.
    #[error("{name}: cannot start {}: {source}", program.display())]
    Start {
        /// The process.
        name: String,
        /// The executable.
        program: PathBuf,
        /// The OS error.
        source: io::Error,
    },
    /// A file for its output could not be created.
    #[error("{name}: cannot create its output file {}: {source}", path.display())]
    OutputFile {
        /// The process.
        name: String,
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: io::Error,
    },
    /// The thread that reads its output could not be started.
    #[error("{name}: cannot start the thread that reads its output: {source}")]
    Reader {
        /// The process.
        name: String,
        /// The OS error.
        source: io::Error,
    },
}

/// The child did not print READY (see the crate docs on the protocol).
#[derive(Debug, thiserror::Error)]
pub enum ReadyError {
    /// It exited first.
    #[error("{name}: not ready after {waited:?} (exited: {status})")]
    Exited {
        /// The process.
        name: String,
        /// How long the caller waited.
        waited: Duration,
        /// How it ended.
        status: ExitStatus,
    },
    /// It closed its stdout without READY and is still running.
    #[error("{name}: not ready after {waited:?} (closed its stdout)")]
    Closed {
        /// The process.
        name: String,
        /// How long the caller waited.
        waited: Duration,
    },
    /// The bound passed.
    #[error("{name}: not ready after {waited:?}")]
    TimedOut {
        /// The process.
        name: String,
        /// How long the caller waited.
        waited: Duration,
    },
    /// Its stdout is not read line by line ([`Output::Lines`]), so READY cannot be seen.
    #[error("{name}: its stdout is not read, so READY cannot be seen")]
    NotWatched {
        /// The process.
        name: String,
    },
    /// Its state could not be read.
    #[error("{name}: cannot tell whether it still runs: {source}")]
    Wait {
        /// The process.
        name: String,
        /// The OS error.
        source: io::Error,
    },
}

/// A signal could not be sent.
#[derive(Debug, thiserror::Error)]
pub enum SignalError {
    /// kill(2) refused.
    #[error("{name}: cannot send signal {signal}: {source}")]
    Kill {
        /// The process.
        name: String,
        /// The signal.
        signal: Signal,
        /// The OS error.
        source: io::Error,
    },
    /// The child's pid does not fit a `pid_t`.
    #[error("{name}: pid {pid} is not a pid_t")]
    Pid {
        /// The process.
        name: String,
        /// The pid.
        pid: u32,
    },
}

/// A bounded wait for the exit did not end in an exit.
#[derive(Debug, thiserror::Error)]
pub enum WaitError {
    /// The bound passed (the child still runs).
    #[error("{name}: did not exit within {waited:?}")]
    TimedOut {
        /// The process.
        name: String,
        /// How long the caller waited.
        waited: Duration,
    },
    /// Its state could not be read.
    #[error("{name}: cannot wait for it: {source}")]
    Wait {
        /// The process.
        name: String,
        /// The OS error.
        source: io::Error,
    },
}

/// The ordered stop failed.
#[derive(Debug, thiserror::Error)]
pub enum StopError {
    /// The stop signal could not be sent (and the child had not exited).
    #[error(transparent)]
    Signal(#[from] SignalError),
    /// Waiting for it failed, or it survived SIGKILL.
    #[error(transparent)]
    Wait(#[from] WaitError),
}

/// How a stopped child ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Stopped {
    /// Its exit status.
    pub status: ExitStatus,
    /// It did not exit within the grace period and was killed (SIGKILL).
    pub killed: bool,
}

/// A started child (see the crate docs). Dropped while it runs: killed (SIGKILL) and reaped.
#[derive(Debug)]
pub struct Process {
    name: String,
    child: Child,
    stdin: Option<ChildStdin>,
    stdout: Arc<Lines>,
    stderr: Arc<Lines>,
    stdout_read: bool,
    stdout_cursor: usize,
    status: Option<ExitStatus>,
}

/// How one stream of the child is set up: what to give `Command`, and how to read it after.
fn stdio_for(name: &str, output: &Output) -> Result<Stdio, SpawnError> {
    Ok(match output {
        Output::Inherit => Stdio::inherit(),
        Output::Null => Stdio::null(),
        Output::File(path) => {
            Stdio::from(File::create(path).map_err(|source| SpawnError::OutputFile {
                name: name.to_owned(),
                path: path.clone(),
                source,
            })?)
        }
        Output::Lines { .. } => Stdio::piped(),
    })
}

/// Sets the parent-death signal in the forked child, and stops the start when the parent
/// (`parent`) died before it was set (the signal would then never come).
fn set_parent_death_signal(signal: Signal, parent: libc::pid_t) -> io::Result<()> {
    // SAFETY: prctl(PR_SET_PDEATHSIG, signal) takes integers and touches no memory of ours.
    let rc = unsafe { libc::prctl(libc::PR_SET_PDEATHSIG, signal as libc::c_ulong, 0, 0, 0) };
    if rc != 0 {
        return Err(io::Error::last_os_error());
    }
    // SAFETY: getppid(2) takes nothing and cannot fail.
    if unsafe { libc::getppid() } != parent {
        return Err(io::Error::from_raw_os_error(libc::ESRCH));
    }
    Ok(())
}

impl Process {
    /// Starts `spec`; its piped streams are read from now on (see [`Lines`]).
    pub fn spawn(spec: &Spec) -> Result<Process, SpawnError> {
        let name = spec.name.clone();
        let mut command = Command::new(&spec.program);
        command
            .args(&spec.args)
            .stdin(if spec.stdin_piped {
                Stdio::piped()
            } else {
                Stdio::null()
            })
            .stdout(stdio_for(&name, &spec.stdout)?)
            .stderr(stdio_for(&name, &spec.stderr)?);
        for (key, value) in &spec.env {
            command.env(key, value);
        }
        if spec.own_process_group {
            command.process_group(0);
        }
        if let Some(signal) = spec.parent_death_signal {
            // SAFETY: getpid(2) takes nothing and cannot fail.
            let parent = unsafe { libc::getpid() };
            // SAFETY: the closure runs in the forked child before exec, where only
            // async-signal-safe calls are allowed: it makes two system calls (prctl, getppid)
            // and builds an io::Error from an errno value, which allocates nothing and takes
            // no lock.
            unsafe {
                command.pre_exec(move || set_parent_death_signal(signal, parent));
            }
        }
        let mut child = command.spawn().map_err(|source| SpawnError::Start {
            name: name.clone(),
            program: spec.program.clone(),
            source,
        })?;
        let reader_error = |source| SpawnError::Reader {
            name: name.clone(),
            source,
        };
        let stdout = match (&spec.stdout, child.stdout.take()) {
            (Output::Lines { forward, keep }, Some(pipe)) => {
                read_lines(&name, pipe, *forward, *keep, true).map_err(reader_error)?
            }
            _ => unread(),
        };
        let stderr = match (&spec.stderr, child.stderr.take()) {
            (Output::Lines { forward, keep }, Some(pipe)) => {
                read_lines(&name, pipe, *forward, *keep, false).map_err(reader_error)?
            }
            _ => unread(),
        };
        Ok(Process {
            stdout_read: matches!(spec.stdout, Output::Lines { .. }),
            stdin: child.stdin.take(),
            name,
            child,
            stdout,
            stderr,
            stdout_cursor: 0,
            status: None,
        })
    }

    /// The name it was started under.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Its process id.
    pub fn id(&self) -> u32 {
        self.child.id()
    }

    /// Its stdout's lines (kept only with [`Output::Lines`] `keep`).
    pub fn stdout(&self) -> &Lines {
        &self.stdout
    }

    /// Its stderr's lines (kept only with [`Output::Lines`] `keep`).
    pub fn stderr(&self) -> &Lines {
        &self.stderr
    }

    /// The pipe on its stdin ([`Spec::stdin_piped`]), to write to.
    pub fn stdin(&mut self) -> Option<&mut ChildStdin> {
        self.stdin.as_mut()
    }

    /// Closes its stdin (a child that reads stdin to its end then sees the end).
    pub fn close_stdin(&mut self) {
        self.stdin = None;
    }

    /// Waits up to `timeout` for READY on its stdout (see the crate docs). Looks every 50 ms
    /// whether it exited, so a child whose stdout something else holds open is still seen to
    /// end.
    pub fn wait_ready(&mut self, timeout: Duration) -> Result<(), ReadyError> {
        if !self.stdout_read {
            return Err(ReadyError::NotWatched {
                name: self.name.clone(),
            });
        }
        let started = Instant::now();
        let deadline = started + timeout;
        loop {
            let slice = deadline.min(Instant::now() + READY_POLL);
            match self.stdout.wait_ready_until(slice) {
                ReadyWait::Ready => return Ok(()),
                ReadyWait::Closed => {
                    // The child closed stdout: it exited (or is exiting), or closed it on
                    // purpose; wait (bounded) for which.
                    let left = deadline.saturating_duration_since(Instant::now());
                    return match self.wait_exit(left.max(READY_POLL)) {
                        Ok(status) => Err(ReadyError::Exited {
                            name: self.name.clone(),
                            waited: started.elapsed(),
                            status,
                        }),
                        Err(WaitError::TimedOut { .. }) => Err(ReadyError::Closed {
                            name: self.name.clone(),
                            waited: started.elapsed(),
                        }),
                        Err(WaitError::Wait { source, .. }) => Err(ReadyError::Wait {
                            name: self.name.clone(),
                            source,
                        }),
                    };
                }
                ReadyWait::TimedOut => {}
            }
            match self.try_wait() {
                Ok(Some(status)) => {
                    return Err(ReadyError::Exited {
                        name: self.name.clone(),
                        waited: started.elapsed(),
                        status,
                    })
                }
                Ok(None) => {}
                Err(WaitError::Wait { source, .. }) => {
                    return Err(ReadyError::Wait {
                        name: self.name.clone(),
                        source,
                    })
                }
                Err(WaitError::TimedOut { .. }) => {}
            }
            if Instant::now() >= deadline {
                return Err(ReadyError::TimedOut {
                    name: self.name.clone(),
                    waited: started.elapsed(),
                });
            }
        }
    }

    /// The next stdout line (after the last one this returned) that satisfies `pred`, waiting
    /// up to `timeout`; `None` when it did not come in time or stdout ended without it. Needs
    /// kept lines ([`Output::keep`]).
    pub fn wait_stdout_line(
        &mut self,
        timeout: Duration,
        pred: impl FnMut(&str) -> bool,
    ) -> Option<String> {
        self.stdout
            .wait_next(&mut self.stdout_cursor, timeout, pred)
    }

    /// Its exit status, if it has exited (reaps it then).
    pub fn try_wait(&mut self) -> Result<Option<ExitStatus>, WaitError> {
        if self.status.is_none() {
            self.status = self.child.try_wait().map_err(|source| WaitError::Wait {
                name: self.name.clone(),
                source,
            })?;
        }
        Ok(self.status)
    }

    /// Whether it still runs.
    pub fn is_running(&mut self) -> bool {
        matches!(self.try_wait(), Ok(None))
    }

    /// Sends `signal` (nothing when it has already been reaped).
    pub fn signal(&mut self, signal: Signal) -> Result<(), SignalError> {
        if self.status.is_some() {
            return Ok(());
        }
        let pid = libc::pid_t::try_from(self.child.id()).map_err(|_| SignalError::Pid {
            name: self.name.clone(),
            pid: self.child.id(),
        })?;
        // SAFETY: kill(2) on our own, not yet reaped child's pid (so the pid cannot have been
        // reused), with a signal number; no memory is involved.
        if unsafe { libc::kill(pid, signal) } != 0 {
            return Err(SignalError::Kill {
                name: self.name.clone(),
                signal,
                source: io::Error::last_os_error(),
            });
        }
        Ok(())
    }

    /// Waits up to `timeout` for it to exit by itself, then (bounded by the same deadline, and
    /// by 2 s at least) for its output to reach the end of the pipes, so every line it wrote is
    /// in [`Process::stdout`] and [`Process::stderr`]. Does not kill it when the bound passes.
    pub fn wait_exit(&mut self, timeout: Duration) -> Result<ExitStatus, WaitError> {
        let started = Instant::now();
        let deadline = started + timeout;
        let status = loop {
            if let Some(status) = self.try_wait()? {
                break status;
            }
            let now = Instant::now();
            if now >= deadline {
                return Err(WaitError::TimedOut {
                    name: self.name.clone(),
                    waited: started.elapsed(),
                });
            }
            std::thread::sleep(EXIT_POLL.min(deadline - now));
        };
        let drain = deadline
            .saturating_duration_since(Instant::now())
            .max(OUTPUT_DRAIN);
        let drain_end = Instant::now() + drain;
        for lines in [&self.stdout, &self.stderr] {
            lines.wait_closed(drain_end.saturating_duration_since(Instant::now()));
        }
        Ok(status)
    }

    /// Kills it (SIGKILL) and reaps it; its exit status.
    pub fn kill(&mut self) -> Result<ExitStatus, WaitError> {
        if let Some(status) = self.try_wait()? {
            return Ok(status);
        }
        // ESRCH cannot happen before reaping; any other refusal shows in the wait.
        let _ = self.child.kill();
        let status = self.child.wait().map_err(|source| WaitError::Wait {
            name: self.name.clone(),
            source,
        })?;
        self.status = Some(status);
        Ok(status)
    }

    /// The ordered stop: SIGINT, a wait of up to `grace` for the exit, then SIGKILL.
    pub fn stop(&mut self, grace: Duration) -> Result<Stopped, StopError> {
        self.stop_with(libc::SIGINT, grace)
    }

    /// [`Process::stop`] with another first signal (e.g. SIGTERM).
    pub fn stop_with(&mut self, signal: Signal, grace: Duration) -> Result<Stopped, StopError> {
        if let Some(status) = self.try_wait()? {
            return Ok(Stopped {
                status,
                killed: false,
            });
        }
        if let Err(e) = self.signal(signal) {
            // It may have exited between the look and the signal.
            if self.try_wait()?.is_none() {
                return Err(e.into());
            }
        }
        match self.wait_exit(grace) {
            Ok(status) => Ok(Stopped {
                status,
                killed: false,
            }),
            Err(WaitError::TimedOut { .. }) => {
                let status = self.kill()?;
                Ok(Stopped {
                    status,
                    killed: status.signal() == Some(libc::SIGKILL),
                })
            }
            Err(e) => Err(e.into()),
        }
    }
}

impl Drop for Process {
    fn drop(&mut self) {
        let _ = self.kill();
    }
}
