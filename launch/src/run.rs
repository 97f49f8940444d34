//! The launcher's body (`onav run`): the stack configuration in, every process's table run
//! through that process's own `--check` (so a refused table starts nothing and leaves no file),
//! its processes started in order, supervised (the logger and ingest restarted when they die)
//! until the loop ends the trial, a stop is asked for or a process that cannot be restarted
//! dies, then stopped in order. What it has to say comes out as [`Event`]s for the binary to
//! print.
//!
//! # Stopping
//!
//! Every child runs in a process group of its own (see [`crate::supervise`]), so a stop reaches
//! the launcher alone, however it comes: Ctrl-C at a terminal, SIGINT, SIGTERM or SIGHUP to the
//! launcher, SIGTERM to its whole group. The binary counts them ([`StopRequests`]); the launcher
//! then stops its children one at a time in [`STOP_ORDER`]: the loop first (its zero command
//! and Stop event logged), the mocap sources, the drive (which sends zero as it stops), the
//! viewer, the logger last. Each gets SIGINT and up to [`STOP_GRACE`] to exit, then SIGKILL. A
//! second request during the stop changes nothing (the launcher says so); a third, or a stop
//! that takes longer than [`STOP_BOUND`], kills (SIGKILL) every process still running at once
//! and says so. `configs/onav.service` gives systemd a `TimeoutStopSec` longer than
//! [`STOP_BOUND`].

use std::fmt;
use std::path::{Path, PathBuf};
use std::process::ExitStatus;
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::{Duration, Instant};

use onav_proc::WaitError;

use crate::config::{ConfigError, StackConfig};
use crate::health::HealthBoard;
use crate::plan::{ends_trial, plan, PlanError, PlanOptions, STOP_ORDER};
use crate::supervise::{bin_dir, check, spawn, start, wait_ready, CheckError, Running};
use onav_bus::ProcessState;

/// How often the supervisor looks whether a process exited.
const SUPERVISE_POLL: Duration = Duration::from_millis(20);
/// How often a process's stop looks whether another stop request came.
const STOP_POLL: Duration = Duration::from_millis(20);
/// How long each process may take to stop after SIGINT before it is killed.
pub const STOP_GRACE: Duration = Duration::from_secs(5);
/// How long the whole ordered stop may take before every process still running is killed.
pub const STOP_BOUND: Duration = Duration::from_secs(20);
/// The stop request that kills the rest at once (the third: a second one is only noted).
pub const ESCALATING_REQUEST: u32 = 3;
/// How much longer than `--duration` the loop may take to end the trial.
const DURATION_SLACK_S: f64 = 10.0;
/// The variable that carries the run's iceoryx2 prefix to every process (`onav_bus::PREFIX_ENV`).
const PREFIX_ENV: &str = "ONAV_IOX_PREFIX";

/// What to run.
#[derive(Clone, Debug)]
pub struct RunOptions {
    /// The stack configuration; the embedded sim lab when `None`.
    pub config: Option<PathBuf>,
    /// End the trial after this many seconds (the loop stops, commanding zero).
    pub duration: Option<f64>,
    /// Where the logger writes the trial's MCAP file.
    pub out: PathBuf,
    /// How long to wait for each process's READY.
    pub ready_timeout: Duration,
}

/// The stop requests the launcher had (the binary's signal handler adds one per SIGINT,
/// SIGTERM or SIGHUP): the first stops the stack in order, the second is only noted, the third
/// ([`ESCALATING_REQUEST`]) kills every process still running.
#[derive(Debug, Default)]
pub struct StopRequests(AtomicU32);

impl StopRequests {
    /// None yet.
    pub const fn new() -> StopRequests {
        StopRequests(AtomicU32::new(0))
    }

    /// One more (from a signal handler's thread); how many there are now.
    pub fn request(&self) -> u32 {
        self.0.fetch_add(1, Ordering::SeqCst).saturating_add(1)
    }

    /// How many there are.
    pub fn count(&self) -> u32 {
        self.0.load(Ordering::SeqCst)
    }
}

/// The run could not be made, or failed.
#[derive(Debug, thiserror::Error)]
pub enum LaunchError {
    /// A file or folder of the run could not be made.
    #[error("{what} {}: {source}", path.display())]
    Io {
        /// What was being made.
        what: &'static str,
        /// Where.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// The stack configuration is unusable.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// The plan could not be made.
    #[error(transparent)]
    Plan(#[from] PlanError),
    /// A process refused its table (nothing was started).
    #[error(transparent)]
    Check(#[from] CheckError),
    /// `--duration` is not a positive number of seconds.
    #[error("--duration: {0} is not a positive number of seconds")]
    Duration(f64),
    /// A process failed to start or died, or the trial did not end in time (the stack was
    /// stopped in order first).
    #[error("{0}")]
    Failed(String),
    /// The ordered stop was cut short: the processes still running were killed (SIGKILL).
    #[error("the stop was cut short ({0}): processes were killed (SIGKILL)")]
    Escalated(&'static str),
}

/// What the launcher says while it runs (printed as `[launcher] ...`).
#[derive(Debug)]
pub enum Event<'a> {
    /// The trial and where its configuration came from.
    Trial {
        /// The trial name.
        name: &'a str,
        /// The stack configuration.
        path: &'a Path,
    },
    /// Every process's `--check` accepted its table.
    Checked {
        /// The processes, in start order.
        names: Vec<&'a str>,
    },
    /// A process printed READY.
    Ready {
        /// The process.
        name: &'a str,
        /// Its pid.
        pid: u32,
    },
    /// The loop exited 0: the trial is over.
    TrialOver,
    /// The mocap source (replay) reached the end of what it plays: the trial is over.
    SourceEnded {
        /// The process.
        name: &'a str,
    },
    /// A restartable process died and is started again.
    Restarting {
        /// The process.
        name: &'a str,
        /// How it ended.
        status: ExitStatus,
    },
    /// The ordered stop begins.
    Stopping {
        /// The processes, in the order they are stopped.
        order: Vec<&'a str>,
        /// Whether a stop request (a signal) began it.
        asked: bool,
    },
    /// Another stop request came during the stop: nothing changes.
    StillStopping {
        /// The process being stopped.
        waiting_for: &'a str,
    },
    /// A process stopped.
    Stopped {
        /// The process.
        name: &'a str,
        /// How it ended.
        status: ExitStatus,
        /// It had exited before its turn came (by itself, or on a signal that was not the
        /// launcher's), so it was not stopped in order.
        before_its_turn: bool,
    },
    /// A process did not stop within the grace period and was killed.
    Killed {
        /// The process.
        name: &'a str,
        /// The grace period.
        grace: Duration,
    },
    /// The rest were killed at once.
    Escalated {
        /// Why.
        why: &'static str,
        /// The processes killed.
        killed: Vec<&'a str>,
    },
    /// A process (not a source) exited with something other than 0 at the stop.
    Exited {
        /// The process.
        name: &'a str,
        /// Its exit code (`None`: killed by a signal).
        code: Option<i32>,
    },
    /// The processes' health cannot be published (`onav top` will not see them); the run
    /// goes on.
    NoHealth {
        /// Why.
        reason: &'a str,
    },
    /// The run ended well.
    Done {
        /// The trial name.
        name: &'a str,
        /// The logger's output folder.
        out: &'a Path,
    },
}

impl Event<'_> {
    /// Whether it is a warning (printed on stderr).
    pub fn is_warning(&self) -> bool {
        matches!(
            self,
            Event::Restarting { .. }
                | Event::Killed { .. }
                | Event::Escalated { .. }
                | Event::Exited { .. }
                | Event::NoHealth { .. }
        )
    }
}

impl fmt::Display for Event<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Event::Trial { name, path } => write!(f, "trial {name:?} from {}", path.display()),
            Event::Checked { names } => write!(f, "tables checked: {}", names.join(", ")),
            Event::Ready { name, pid } => write!(f, "{name} ready (pid {pid})"),
            Event::TrialOver => write!(f, "the loop ended the trial"),
            Event::SourceEnded { name } => write!(f, "{name} played its file to the end"),
            Event::Restarting { name, status } => {
                write!(f, "{name} died ({status}): restarting it")
            }
            Event::Stopping { order, asked } => {
                write!(f, "stopping in order: {}", order.join(", "))?;
                if *asked {
                    write!(f, " (stop again twice to kill them at once)")?;
                }
                Ok(())
            }
            Event::StillStopping { waiting_for } => write!(
                f,
                "still stopping in order (waiting for {waiting_for}); stop once more to kill the rest at once"
            ),
            Event::Stopped {
                name,
                status,
                before_its_turn: false,
            } => write!(f, "{name} stopped ({status})"),
            Event::Stopped {
                name,
                status,
                before_its_turn: true,
            } => write!(f, "{name} had exited before its turn ({status})"),
            Event::Killed { name, grace } => {
                write!(f, "{name} did not stop within {grace:?}: killed")
            }
            Event::Escalated { why, killed } => write!(
                f,
                "{why}: killing the rest at once (SIGKILL): {}",
                if killed.is_empty() {
                    "none left".to_owned()
                } else {
                    killed.join(", ")
                }
            ),
            Event::Exited { name, code } => write!(f, "{name} exited with {code:?}"),
            Event::NoHealth { reason } => {
                write!(
                    f,
                    "process health not published (onav top cannot see it): {reason}"
                )
            }
            Event::Done { name, out } => {
                write!(f, "trial {name:?} done; logs in {}", out.display())
            }
        }
    }
}

/// The run's own folder (the process tables, the embedded configuration), removed when
/// dropped.
struct RunDir(PathBuf);

impl RunDir {
    fn create() -> Result<RunDir, LaunchError> {
        let path = std::env::temp_dir().join(format!("onav-run-{}", std::process::id()));
        std::fs::create_dir_all(&path).map_err(|source| LaunchError::Io {
            what: "creating",
            path: path.clone(),
            source,
        })?;
        Ok(RunDir(path))
    }

    /// Writes the embedded sim lab (and its scenario) here; its path.
    fn embedded_stack(&self) -> Result<PathBuf, LaunchError> {
        let write = |rel: &str, text: &str| {
            let path = self.0.join(rel);
            if let Some(parent) = path.parent() {
                std::fs::create_dir_all(parent).map_err(|source| LaunchError::Io {
                    what: "creating",
                    path: parent.to_path_buf(),
                    source,
                })?;
            }
            std::fs::write(&path, text).map_err(|source| LaunchError::Io {
                what: "writing",
                path: path.clone(),
                source,
            })?;
            Ok::<PathBuf, LaunchError>(path)
        };
        write("scenarios/head-on.toml", crate::EMBEDDED_HEAD_ON)?;
        // Not named like a process table (those are written beside it as <process>.toml).
        write("stack.toml", crate::EMBEDDED_SIM)
    }
}

impl Drop for RunDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// How long the loop may take to end a trial of `duration` s.
fn overall_bound(duration: Option<f64>) -> Option<Duration> {
    duration.and_then(|d| Duration::try_from_secs_f64(d + DURATION_SLACK_S).ok())
}

/// A run made ready to start: its folder, its stack, its processes (every table checked).
struct Prepared {
    run_dir: RunDir,
    stack: StackConfig,
    out: PathBuf,
    env: Vec<(String, String)>,
    specs: Vec<crate::plan::ProcessSpec>,
}

/// Reads the stack, plans its processes and runs each table through its process's own
/// `--check`; creates nothing outside the run's own folder.
fn prepare(
    options: &RunOptions,
    report: &mut impl FnMut(Event<'_>),
) -> Result<Prepared, LaunchError> {
    let run_dir = RunDir::create()?;
    let config_path = match &options.config {
        Some(p) => p.clone(),
        None => run_dir.embedded_stack()?,
    };
    let stack = StackConfig::load(&config_path)?;
    if let Some(d) = options.duration {
        if !(d.is_finite() && d > 0.0) {
            return Err(LaunchError::Duration(d));
        }
    }
    // Absolute, but not made yet: a refused table must leave nothing behind.
    let out = std::path::absolute(&options.out).map_err(|source| LaunchError::Io {
        what: "resolving the output folder",
        path: options.out.clone(),
        source,
    })?;
    let mut env: Vec<(String, String)> = Vec::new();
    if let Ok(prefix) = std::env::var(PREFIX_ENV) {
        env.push((PREFIX_ENV.into(), prefix));
    }
    report(Event::Trial {
        name: &stack.name,
        path: &stack.path,
    });
    let specs = plan(
        &stack,
        &PlanOptions {
            run_dir: run_dir.0.clone(),
            out: out.clone(),
            duration: options.duration,
            bin_dir: bin_dir(),
        },
    )?;
    for spec in &specs {
        check(spec, &env)?;
    }
    report(Event::Checked {
        names: specs.iter().map(|s| s.name).collect(),
    });
    Ok(Prepared {
        run_dir,
        stack,
        out,
        env,
        specs,
    })
}

/// `onav run --check`: reads the stack and runs every table through its process's own
/// `--check`, starting nothing and writing nothing (see [`run`]).
pub fn check_stack(
    options: &RunOptions,
    mut report: impl FnMut(Event<'_>),
) -> Result<(), LaunchError> {
    prepare(options, &mut report).map(|_| ())
}

/// Runs the stack (see the module docs) until the trial ends or a stop is requested
/// (`requests`, counted by the binary's signal handler); `report` sees every [`Event`]. A table
/// refused by its process's `--check` starts nothing and leaves the output folder untouched.
pub fn run(
    options: &RunOptions,
    requests: &StopRequests,
    mut report: impl FnMut(Event<'_>),
) -> Result<(), LaunchError> {
    let Prepared {
        run_dir,
        stack,
        out,
        env,
        specs,
    } = prepare(options, &mut report)?;
    std::fs::create_dir_all(&out).map_err(|source| LaunchError::Io {
        what: "creating the output folder",
        path: out.clone(),
        source,
    })?;

    let asked = || requests.count() > 0;
    let names: Vec<&str> = specs.iter().map(|s| s.name).collect();
    let (mut health, problem) = HealthBoard::open(&names);
    if let Some(reason) = &problem {
        report(Event::NoHealth { reason });
    }
    let mut running: Vec<Running> = Vec::new();
    let mut failure: Option<String> = None;
    for spec in &specs {
        if asked() {
            break;
        }
        health.set(spec.name, ProcessState::Starting, 0, None);
        health.publish_due();
        let mut r = match spawn(spec, &env) {
            Ok(r) => r,
            Err(e) => {
                health.set(spec.name, ProcessState::Failed, 0, None);
                health.publish_due();
                failure = Some(e.to_string());
                break;
            }
        };
        let ready = wait_ready(&mut r, options.ready_timeout, &asked);
        let pid = r.process.id();
        // Started, ready or not: from now on it is stopped in order like the others.
        running.push(r);
        match ready {
            Ok(true) => {
                report(Event::Ready {
                    name: spec.name,
                    pid,
                });
                health.set(spec.name, ProcessState::Running, pid, None);
                health.publish_due();
            }
            Ok(false) => break,
            Err(e) => {
                health.set(spec.name, ProcessState::Failed, 0, None);
                health.publish_due();
                failure = Some(e.to_string());
                break;
            }
        }
    }
    if failure.is_none() && !asked() {
        failure = supervise(
            &mut running,
            &stack.name,
            &env,
            options,
            requests,
            &mut report,
            &mut health,
        );
    }
    let escalated = stop_in_order(
        &mut running,
        requests,
        STOP_BOUND,
        &mut report,
        Some(&mut health),
    );
    drop(run_dir);
    if let Some(f) = failure {
        return Err(LaunchError::Failed(f));
    }
    if let Some(why) = escalated {
        return Err(LaunchError::Escalated(why));
    }
    report(Event::Done {
        name: &stack.name,
        out: &out,
    });
    Ok(())
}

/// Watches the processes until the loop ends the trial, a stop request, or a failure
/// (returned).
fn supervise(
    running: &mut [Running],
    trial: &str,
    env: &[(String, String)],
    options: &RunOptions,
    requests: &StopRequests,
    report: &mut impl FnMut(Event<'_>),
    health: &mut HealthBoard,
) -> Option<String> {
    let started = Instant::now();
    let overall = overall_bound(options.duration);
    while requests.count() == 0 {
        let mut trial_over = false;
        for r in running.iter_mut() {
            let Ok(Some(status)) = r.process.try_wait() else {
                continue;
            };
            if r.spec.name == "loop" {
                if status.success() {
                    health.set("loop", ProcessState::Stopped, 0, status.code());
                    report(Event::TrialOver);
                    trial_over = true;
                } else {
                    health.set("loop", ProcessState::Failed, 0, status.code());
                    health.publish_due();
                    return Some(format!("the loop died: {status}"));
                }
            } else if status.success() && ends_trial(r.spec.name) {
                health.set(r.spec.name, ProcessState::Stopped, 0, status.code());
                report(Event::SourceEnded { name: r.spec.name });
                trial_over = true;
            } else if r.spec.restartable {
                report(Event::Restarting {
                    name: r.spec.name,
                    status,
                });
                health.set(
                    r.spec.name,
                    ProcessState::Restarting,
                    0,
                    Some(exit_code(status)),
                );
                health.restarted(r.spec.name);
                health.publish_due();
                let mut spec = r.spec.clone();
                if spec.name == "logger" {
                    // A new file for the rest of the trial, never the crashed one.
                    if let Some(i) = spec.args.iter().position(|a| a == "--name") {
                        spec.args[i + 1] = format!("{trial}-r{}", r.restarts + 1);
                    }
                }
                match start(&spec, env, options.ready_timeout) {
                    Ok(mut fresh) => {
                        fresh.restarts = r.restarts + 1;
                        fresh.spec = r.spec.clone();
                        health.set(r.spec.name, ProcessState::Running, fresh.process.id(), None);
                        *r = fresh;
                    }
                    Err(e) => {
                        health.set(r.spec.name, ProcessState::Failed, 0, None);
                        health.publish_due();
                        return Some(e.to_string());
                    }
                }
            } else {
                health.set(
                    r.spec.name,
                    ProcessState::Failed,
                    0,
                    Some(exit_code(status)),
                );
                health.publish_due();
                return Some(format!("{} died: {status}", r.spec.name));
            }
        }
        health.publish_due();
        if trial_over {
            return None;
        }
        if overall.is_some_and(|o| started.elapsed() > o) {
            return Some("the loop did not end the trial in time".into());
        }
        std::thread::sleep(SUPERVISE_POLL);
    }
    None
}

/// An exit status as the health board's code (-1: ended by a signal).
fn exit_code(status: ExitStatus) -> i32 {
    status.code().unwrap_or(-1)
}

/// How one process's stop ended.
enum StopOutcome {
    /// It exited: after the launcher's SIGINT (false), or before its turn came (true).
    Exited(ExitStatus, bool),
    /// Its grace passed: killed.
    Killed(ExitStatus),
    /// The whole stop is escalated: this one and the rest are to be killed at once.
    Escalate(&'static str),
}

/// The ordered stop ([`STOP_ORDER`], see the module docs); `bound` is the longest it may take
/// ([`STOP_BOUND`]). Reports each stop, a kill, an exit other than 0 of a process that is not
/// a mocap source, and an escalation, whose cause it returns; `health`, when given, follows each
/// process's stop.
pub fn stop_in_order(
    running: &mut [Running],
    requests: &StopRequests,
    bound: Duration,
    report: &mut impl FnMut(Event<'_>),
    mut health: Option<&mut HealthBoard>,
) -> Option<&'static str> {
    let end = Instant::now() + bound;
    let mut order: Vec<usize> = Vec::new();
    for name in STOP_ORDER {
        order.extend((0..running.len()).filter(|&i| running[i].spec.name == name));
    }
    // A process whose name has no place in the order (none should) goes just before the logger.
    let logger_at = order
        .iter()
        .position(|&i| running[i].spec.name == "logger")
        .unwrap_or(order.len());
    let unplaced: Vec<usize> = (0..running.len()).filter(|i| !order.contains(i)).collect();
    for (k, i) in unplaced.into_iter().enumerate() {
        order.insert(logger_at + k, i);
    }
    if order.is_empty() {
        return None;
    }
    // The requests that began the stop: any later one is noted (or escalates).
    let asked = requests.count();
    let mut seen = asked.max(1);
    report(Event::Stopping {
        order: order.iter().map(|&i| running[i].spec.name).collect(),
        asked: asked > 0,
    });
    let mut codes = Vec::new();
    let mut escalated = None;
    for (at, &i) in order.iter().enumerate() {
        let r = &mut running[i];
        let name = r.spec.name;
        if let Some(h) = health.as_deref_mut() {
            h.set(name, ProcessState::Stopping, r.process.id(), None);
            h.publish_due();
        }
        let outcome = stop_one(r, requests, &mut seen, end, report);
        if let (Some(h), StopOutcome::Exited(status, _) | StopOutcome::Killed(status)) =
            (health.as_deref_mut(), &outcome)
        {
            h.set(name, ProcessState::Stopped, 0, Some(exit_code(*status)));
            h.publish_due();
        }
        match outcome {
            StopOutcome::Exited(status, before_its_turn) => {
                report(Event::Stopped {
                    name,
                    status,
                    before_its_turn,
                });
                codes.push((name, status.code()));
            }
            StopOutcome::Killed(status) => {
                report(Event::Killed {
                    name,
                    grace: STOP_GRACE,
                });
                codes.push((name, status.code()));
            }
            StopOutcome::Escalate(why) => {
                escalated = Some(why);
                let rest: Vec<usize> = order[at..]
                    .iter()
                    .copied()
                    .filter(|&j| running[j].process.is_running())
                    .collect();
                // Every one of them at once, then each reaped.
                for &j in &rest {
                    let _ = running[j].process.signal(libc::SIGKILL);
                }
                let killed = rest
                    .iter()
                    .map(|&j| {
                        let _ = running[j].process.kill();
                        running[j].spec.name
                    })
                    .collect();
                report(Event::Escalated { why, killed });
                break;
            }
        }
    }
    for (name, code) in codes {
        if code != Some(0) && !matches!(name, "sim" | "ingest" | "replay") {
            report(Event::Exited { name, code });
        }
    }
    escalated
}

/// Stops one process: SIGINT, then waits (in slices, looking at the stop requests) up to
/// [`STOP_GRACE`], then SIGKILL; escalates on the third request or past `end`.
fn stop_one(
    r: &mut Running,
    requests: &StopRequests,
    seen: &mut u32,
    end: Instant,
    report: &mut impl FnMut(Event<'_>),
) -> StopOutcome {
    let killed = |r: &mut Running| match r.process.kill() {
        Ok(status) => StopOutcome::Killed(status),
        Err(_) => StopOutcome::Escalate("a process could not be killed"),
    };
    match r.process.try_wait() {
        Ok(Some(status)) => return StopOutcome::Exited(status, true),
        Ok(None) => {}
        Err(_) => return killed(r),
    }
    // It may exit between the look and the signal; the wait below sees that.
    let _ = r.process.signal(libc::SIGINT);
    let grace_end = Instant::now() + STOP_GRACE;
    loop {
        match r.process.wait_exit(STOP_POLL) {
            Ok(status) => return StopOutcome::Exited(status, false),
            Err(WaitError::TimedOut { .. }) => {}
            Err(WaitError::Wait { .. }) => return killed(r),
        }
        let n = requests.count();
        if n >= ESCALATING_REQUEST {
            return StopOutcome::Escalate("a third stop request");
        }
        if n > *seen {
            *seen = n;
            report(Event::StillStopping {
                waiting_for: r.spec.name,
            });
        }
        let now = Instant::now();
        if now >= end {
            return StopOutcome::Escalate("the stop took longer than its bound");
        }
        if now >= grace_end {
            return killed(r);
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // Tests may unwrap (shop rule).
mod tests {
    use super::*;
    use crate::plan::ProcessSpec;
    use crate::supervise::{spawn, wait_ready};

    /// A stand-in for a process of the stack: a shell that prints READY and sleeps; `deaf`
    /// ignores SIGINT (only SIGKILL ends it).
    fn stand_in(name: &'static str, deaf: bool) -> Running {
        let script = if deaf {
            "trap '' INT; echo READY; exec sleep 1000"
        } else {
            "echo READY; exec sleep 1000"
        };
        let spec = ProcessSpec {
            name,
            program: PathBuf::from("/bin/sh"),
            args: vec!["-c".into(), script.into()],
            restartable: false,
        };
        let mut r = spawn(&spec, &[]).unwrap();
        assert!(wait_ready(&mut r, Duration::from_secs(20), &|| false).unwrap());
        r
    }

    /// What the stop said, as text.
    fn stop(
        running: &mut [Running],
        requests: &StopRequests,
        bound: Duration,
    ) -> (Option<&'static str>, Vec<String>) {
        let mut said = Vec::new();
        let escalated = stop_in_order(
            running,
            requests,
            bound,
            &mut |e| said.push(e.to_string()),
            None,
        );
        (escalated, said)
    }

    #[test]
    fn the_stop_goes_in_order_and_kills_one_that_does_not_stop_within_its_grace() {
        // Started in the start order; stopped loop, ingest, logger.
        let mut running = [
            stand_in("logger", false),
            stand_in("ingest", true),
            stand_in("loop", false),
        ];
        let requests = StopRequests::new();
        requests.request();
        let (escalated, said) = stop(&mut running, &requests, STOP_BOUND);
        assert_eq!(escalated, None, "{said:?}");
        let order: Vec<&str> = said
            .iter()
            .filter_map(|l| {
                l.split_once(" stopped (")
                    .map(|(n, _)| n)
                    .or_else(|| l.split_once(" did not stop").map(|(n, _)| n))
            })
            .collect();
        assert_eq!(order, ["loop", "ingest", "logger"], "{said:?}");
        assert!(
            said.iter()
                .any(|l| l == "ingest did not stop within 5s: killed"),
            "{said:?}"
        );
        assert!(running.iter_mut().all(|r| !r.process.is_running()));
    }

    #[test]
    fn a_second_request_is_only_noted_and_a_third_kills_the_rest_at_once() {
        let mut running = [stand_in("logger", false), stand_in("loop", true)];
        let requests = StopRequests::new();
        requests.request();
        let mut said = Vec::new();
        let started = Instant::now();
        let escalated = stop_in_order(
            &mut running,
            &requests,
            STOP_BOUND,
            &mut |e| {
                match &e {
                    // The second request once the stop began, the third once the second was noted.
                    Event::Stopping { .. } | Event::StillStopping { .. } => {
                        requests.request();
                    }
                    _ => {}
                }
                said.push(e.to_string());
            },
            None,
        );
        assert_eq!(escalated, Some("a third stop request"), "{said:?}");
        assert_eq!(
            said[1],
            "still stopping in order (waiting for loop); stop once more to kill the rest at once"
        );
        assert_eq!(
            said[2],
            "a third stop request: killing the rest at once (SIGKILL): loop, logger"
        );
        // At once: the loop's grace did not run out first.
        assert!(started.elapsed() < STOP_GRACE, "{:?}", started.elapsed());
        assert!(running.iter_mut().all(|r| !r.process.is_running()));
    }

    #[test]
    fn a_stop_longer_than_its_bound_kills_the_rest_at_once() {
        let mut running = [stand_in("logger", false), stand_in("loop", true)];
        let requests = StopRequests::new();
        let (escalated, said) = stop(&mut running, &requests, Duration::from_millis(300));
        assert_eq!(
            escalated,
            Some("the stop took longer than its bound"),
            "{said:?}"
        );
        assert!(
            said.iter()
                .any(|l| l.ends_with("killing the rest at once (SIGKILL): loop, logger")),
            "{said:?}"
        );
        assert!(running.iter_mut().all(|r| !r.process.is_running()));
    }

    #[test]
    fn the_robots_systemd_unit_signals_the_launcher_alone_and_waits_longer_than_its_stop() {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../configs/onav.service");
        let unit = std::fs::read_to_string(path).unwrap();
        let values = |key: &str| -> Vec<String> {
            unit.lines()
                .filter_map(|l| l.trim().strip_prefix(key)?.strip_prefix('='))
                .map(|v| v.trim().to_owned())
                .collect()
        };
        assert_eq!(values("KillMode"), ["mixed"]);
        assert_eq!(values("KillSignal"), ["SIGTERM"]);
        assert_eq!(values("Restart"), ["no"]);
        let timeout: u64 = values("TimeoutStopSec")[0].parse().unwrap();
        assert!(
            Duration::from_secs(timeout) > STOP_BOUND + STOP_GRACE,
            "TimeoutStopSec={timeout} must outlast the launcher's own stop bound {STOP_BOUND:?}"
        );
        assert!(values("Environment")
            .iter()
            .any(|e| e.starts_with("ONAV_IOX_PREFIX=")));
        assert!(!values("User").is_empty());
        assert!(values("ExecStart")[0].contains(" run "));
        assert!(
            !unit.lines().any(|l| l.trim() == "[Install]"),
            "the unit must not be enabled at boot"
        );
    }
}
