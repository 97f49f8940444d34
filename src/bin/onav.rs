//! `onav`: start, supervise and stop the processes of a stack configuration (the body is
//! `onav_launch::run`; this is its arguments, the signal handler and the exit code),
//! and `onav top`, the terminal monitor of a running stack (`onav_top::run`).
//!
//! SIGINT (Ctrl-C), SIGTERM and SIGHUP each count as a stop request: the first stops the stack
//! in order (the loop first, the logger last), the second is only noted, the third kills every
//! process still running at once (see `onav_launch::run`). Exit codes: 0 the trial ran and
//! the stack stopped in order (however the stop came), 1 a process failed or the stop was cut
//! short, 2 a refused stack file or table (nothing was started, no file written).
//!
//! What the launcher says is written line by line (`[launcher] ...`) under the same lock as
//! the children's forwarded lines, and a closed stdout (a hung-up terminal, a dropped ssh
//! session) never stops it: the stop goes on in order.

use clap::{Parser, Subcommand};
use onav_launch::run::{check_stack, run, Event, LaunchError, RunOptions, StopRequests};
use onav_proc::{write_line, Forward};
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

#[derive(Parser)]
#[command(
    name = "onav",
    version,
    about = "The onav real-time stack: run a trial on the robot or in the sim lab"
)]
struct Cli {
    #[command(subcommand)]
    command: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Start the processes of CONFIG (default: the embedded sim lab), supervise them, stop them at
    /// the end. Ctrl-C (or SIGTERM, SIGHUP) stops them in order; a third one kills them at once.
    Run {
        /// The stack configuration (e.g. configs/sim.toml, configs/lab.toml); the embedded sim lab if omitted.
        config: Option<PathBuf>,
        /// End the trial after this many seconds (the loop stops, commanding zero).
        #[arg(long)]
        duration: Option<f64>,
        /// Where the logger writes the trial's MCAP file.
        #[arg(long, default_value = "trials")]
        out: PathBuf,
        /// How long to wait for each process's READY.
        #[arg(long, default_value_t = 20.0)]
        ready_timeout: f64,
        /// Only check the stack file and every table (each by its own process's `--check`):
        /// print `ok` (exit 0) or the refusal (exit 2); nothing is started, no file written.
        #[arg(long)]
        check: bool,
    },
    /// Watch a running stack in this terminal (rates, gaps, the loop's lateness, the law, the
    /// processes); q quits.
    Top {
        /// The stack's iceoryx2 prefix [default: ONAV_IOX_PREFIX, else onav_].
        #[arg(long)]
        prefix: Option<String>,
        /// Milliseconds between two screens.
        #[arg(long, default_value_t = 250)]
        refresh_ms: u64,
    },
    /// Print the embedded default configuration.
    ShowDefault,
}

/// Prints one of the launcher's events as a whole line; a failed write is let go.
fn say(event: Event<'_>) {
    let to = if event.is_warning() {
        Forward::Stderr
    } else {
        Forward::Stdout
    };
    let _ = write_line(to, &format!("[launcher] {event}"));
}

/// The exit code of a failed run: 2 when nothing was started because of the configuration.
fn failed(e: &LaunchError) -> ExitCode {
    let _ = write_line(Forward::Stderr, &format!("onav: {e}"));
    match e {
        LaunchError::Config(_) | LaunchError::Check(_) | LaunchError::Duration(_) => {
            ExitCode::from(2)
        }
        _ => ExitCode::FAILURE,
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match cli.command {
        Cmd::Top { prefix, refresh_ms } => {
            let prefix = prefix.unwrap_or_else(onav_bus::ipc::run_prefix);
            let stopping = Arc::new(AtomicBool::new(false));
            {
                let stopping = stopping.clone();
                if let Err(e) = ctrlc::set_handler(move || stopping.store(true, Ordering::SeqCst)) {
                    let _ = write_line(
                        Forward::Stderr,
                        &format!("onav top: installing the signal handler: {e}"),
                    );
                    return ExitCode::FAILURE;
                }
            }
            let refresh = Duration::from_millis(refresh_ms.clamp(50, 10_000));
            match onav_top::run(&prefix, refresh, &stopping) {
                Ok(()) => ExitCode::SUCCESS,
                Err(e) => {
                    let _ = write_line(Forward::Stderr, &format!("onav top: {e:#}"));
                    ExitCode::FAILURE
                }
            }
        }
        Cmd::ShowDefault => {
            print!("{}", onav_launch::EMBEDDED_SIM);
            ExitCode::SUCCESS
        }
        Cmd::Run {
            config,
            duration,
            out,
            ready_timeout,
            check,
        } => {
            let Ok(ready_timeout) = Duration::try_from_secs_f64(ready_timeout.max(0.1)) else {
                let _ = write_line(
                    Forward::Stderr,
                    &format!("onav: --ready-timeout: {ready_timeout} is not a number of seconds"),
                );
                return ExitCode::from(2);
            };
            let options = RunOptions {
                config,
                duration,
                out,
                ready_timeout,
            };
            if check {
                return match check_stack(&options, say) {
                    Ok(()) => {
                        let _ = write_line(Forward::Stdout, "ok");
                        ExitCode::SUCCESS
                    }
                    Err(e) => failed(&e),
                };
            }
            let requests = Arc::new(StopRequests::new());
            {
                let requests = Arc::clone(&requests);
                // ctrlc's `termination` feature: SIGINT, SIGTERM and SIGHUP each call this (on
                // ctrlc's own thread, not in the signal handler).
                let installed = ctrlc::set_handler(move || {
                    requests.request();
                });
                if let Err(e) = installed {
                    let _ = write_line(
                        Forward::Stderr,
                        &format!("onav: installing the SIGINT/SIGTERM/SIGHUP handler: {e}"),
                    );
                    return ExitCode::FAILURE;
                }
            }
            match run(&options, &requests, say) {
                Ok(()) => ExitCode::SUCCESS,
                Err(e) => failed(&e),
            }
        }
    }
}
