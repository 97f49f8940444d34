//! The launcher's body (`onav run`): the stack configuration in, its processes started in
//! order, supervised (the logger and ingest restarted when they die) until the loop ends the
//! trial, a stop is asked for or a process that cannot be restarted dies, then stopped in order.
//! What it has to say comes out as [`Event`]s for the binary to print.

use std::fmt;
use std::path::{Path, PathBuf};
use std::process::ExitStatus;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use crate::config::{ConfigError, StackConfig};
use crate::health::HealthBoard;
use crate::plan::{plan, PlanError, PlanOptions, STOP_ORDER};
use crate::supervise::{bin_dir, start, stop, Running};
use onav_bus::ProcessState;

/// How often the supervisor looks whether a process exited.
const SUPERVISE_POLL: Duration = Duration::from_millis(20);
/// How long each process may take to stop after SIGINT before it is killed.
const STOP_GRACE: Duration = Duration::from_secs(5);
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
    /// `--duration` is not a positive number of seconds.
    #[error("--duration: {0} is not a positive number of seconds")]
    Duration(f64),
    /// A process failed to start or died, or the trial did not end in time (the stack was
    /// stopped in order first).
    #[error("{0}")]
    Failed(String),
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
    /// A process printed READY.
    Ready {
        /// The process.
        name: &'a str,
        /// Its pid.
        pid: u32,
    },
    /// The loop exited 0: the trial is over.
    TrialOver,
    /// A restartable process died and is started again.
    Restarting {
        /// The process.
        name: &'a str,
        /// How it ended.
        status: ExitStatus,
    },
    /// A process did not stop within the grace period and was killed.
    Killed {
        /// The process.
        name: &'a str,
        /// The grace period.
        grace: Duration,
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
                | Event::Exited { .. }
                | Event::NoHealth { .. }
        )
    }
}

impl fmt::Display for Event<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Event::Trial { name, path } => write!(f, "trial {name:?} from {}", path.display()),
            Event::Ready { name, pid } => write!(f, "{name} ready (pid {pid})"),
            Event::TrialOver => write!(f, "the loop ended the trial"),
            Event::Restarting { name, status } => {
                write!(f, "{name} died ({status}): restarting it")
            }
            Event::Killed { name, grace } => {
                write!(f, "{name} did not stop within {grace:?}: killed")
            }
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

/// Runs the stack (see the module docs) until the trial ends or `stopping` is set (the binary's
/// Ctrl-C handler); `report` sees every [`Event`].
pub fn run(
    options: &RunOptions,
    stopping: &AtomicBool,
    mut report: impl FnMut(Event<'_>),
) -> Result<(), LaunchError> {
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
    let out = &options.out;
    std::fs::create_dir_all(out).map_err(|source| LaunchError::Io {
        what: "creating the output folder",
        path: out.clone(),
        source,
    })?;
    let out = std::fs::canonicalize(out).map_err(|source| LaunchError::Io {
        what: "resolving the output folder",
        path: out.clone(),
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

    let names: Vec<&str> = specs.iter().map(|s| s.name).collect();
    let (mut health, problem) = HealthBoard::open(&names);
    if let Some(reason) = &problem {
        report(Event::NoHealth { reason });
    }
    let mut running: Vec<Running> = Vec::new();
    let mut failure: Option<String> = None;
    for spec in &specs {
        if stopping.load(Ordering::SeqCst) {
            break;
        }
        health.set(spec.name, ProcessState::Starting, 0, None);
        health.publish_due();
        match start(spec, &env, options.ready_timeout) {
            Ok(r) => {
                report(Event::Ready {
                    name: spec.name,
                    pid: r.process.id(),
                });
                health.set(spec.name, ProcessState::Running, r.process.id(), None);
                health.publish_due();
                running.push(r);
            }
            Err(e) => {
                health.set(spec.name, ProcessState::Failed, 0, None);
                health.publish_due();
                failure = Some(e.to_string());
                break;
            }
        }
    }
    if failure.is_none() {
        failure = supervise(
            &mut running,
            &stack.name,
            &env,
            options,
            stopping,
            &mut report,
            &mut health,
        );
    }
    stop_in_order(&mut running, &mut report, &mut health);
    drop(run_dir);
    if let Some(f) = failure {
        return Err(LaunchError::Failed(f));
    }
    report(Event::Done {
        name: &stack.name,
        out: &out,
    });
    Ok(())
}

/// Watches the processes until the loop ends the trial, `stopping`, or a failure (returned).
fn supervise(
    running: &mut [Running],
    trial: &str,
    env: &[(String, String)],
    options: &RunOptions,
    stopping: &AtomicBool,
    report: &mut impl FnMut(Event<'_>),
    health: &mut HealthBoard,
) -> Option<String> {
    let started = Instant::now();
    let overall = overall_bound(options.duration);
    while !stopping.load(Ordering::SeqCst) {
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

/// The ordered stop ([`STOP_ORDER`]); reports a kill, and an exit other than 0 of a process
/// that is not a mocap source.
fn stop_in_order(
    running: &mut [Running],
    report: &mut impl FnMut(Event<'_>),
    health: &mut HealthBoard,
) {
    let mut codes = Vec::new();
    for name in STOP_ORDER {
        for r in running.iter_mut().filter(|r| r.spec.name == name) {
            health.set(name, ProcessState::Stopping, r.process.id(), None);
            health.publish_due();
            let stopped = stop(r, STOP_GRACE);
            let code = stopped.as_ref().map_or(-1, |s| exit_code(s.status));
            health.set(name, ProcessState::Stopped, 0, Some(code));
            health.publish_due();
            if stopped.is_some_and(|s| s.killed) {
                report(Event::Killed {
                    name,
                    grace: STOP_GRACE,
                });
            }
            codes.push((name, stopped.and_then(|s| s.status.code())));
        }
    }
    for (name, code) in codes {
        if code != Some(0) && name != "sim" && name != "ingest" {
            report(Event::Exited { name, code });
        }
    }
}
