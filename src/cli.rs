//! The binaries' common start and end: logging to stderr that never panics a process in its
//! stop, and the exit codes of `--check` (0 `ok`, 2 the refusal) and of a run (0, or 1 and the
//! error), each written as one whole line whatever became of the launcher's pipes.

use std::fmt::Display;
use std::io::{IsTerminal, Write};
use std::process::ExitCode;

use tracing_subscriber::EnvFilter;

/// Logs to stderr, filtered by `RUST_LOG` or else `default` (e.g. `"info"`), in colour only on
/// a terminal (the launcher's pipe and the journal get plain lines).
pub fn init_tracing(default: &str) {
    tracing_subscriber::fmt()
        .with_env_filter(
            EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new(default)),
        )
        .with_writer(std::io::stderr)
        // A closed stderr (the launcher gone) must not panic the process in the middle of its
        // stop: tracing-subscriber would report the failed write with `eprintln!`, which panics.
        .log_internal_errors(false)
        .with_ansi(std::io::stderr().is_terminal())
        .init();
}

/// Writes `NAME: ERROR` (the error's whole chain) to stderr as one line; a failed write is let
/// go, where `eprintln!` would panic.
pub fn say_error(name: &str, error: impl Display) {
    let _ = writeln!(std::io::stderr(), "{name}: {error:#}");
}

/// The end of `--check`: `ok` on stdout and exit 0, or the refusal (naming the field) on
/// stderr and exit 2. Nothing was opened either way.
pub fn check_exit<T, E: Display>(name: &str, checked: Result<T, E>) -> ExitCode {
    match checked {
        Ok(_) => {
            let mut out = std::io::stdout().lock();
            let _ = writeln!(out, "ok");
            let _ = out.flush();
            ExitCode::SUCCESS
        }
        Err(e) => {
            say_error(name, e);
            ExitCode::from(2)
        }
    }
}

/// The end of a run: exit 0, or the error on stderr and exit 1.
pub fn run_exit<E: Display>(name: &str, ran: Result<(), E>) -> ExitCode {
    match ran {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            say_error(name, e);
            ExitCode::FAILURE
        }
    }
}
