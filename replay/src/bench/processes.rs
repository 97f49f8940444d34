//! The processes the bench starts, on [`onav_proc`]: the loop under test and, with
//! `--with-logger`, the logger, both under the bench's own iceoryx2 prefix.

use std::ffi::OsString;
use std::path::Path;
use std::time::Duration;

use onav_proc::{Output, Process, Spec};

use super::options::{default_loop_exe, BenchOptions};
use super::report::write;
use super::BenchError;

/// A process the bench started: READY awaited, the `rt:` line it printed before kept. Killed if
/// dropped while it runs.
pub(super) struct BenchProcess {
    process: Process,
    /// The `rt: ...` line (the loop's real-time report), if it printed one.
    pub(super) rt_line: Option<String>,
}

impl BenchProcess {
    /// Starts `exe` with `args` under `prefix` (stdout read, stderr inherited) and waits up to
    /// `timeout` for its READY.
    fn start(
        name: &str,
        exe: &Path,
        args: &[OsString],
        prefix: &str,
        timeout: Duration,
    ) -> Result<BenchProcess, BenchError> {
        let spec = Spec::new(name, exe)
            .args(args)
            .env(onav_bus::PREFIX_ENV, prefix)
            .stdout(Output::keep());
        let mut process = Process::spawn(&spec)?;
        if let Err(error) = process.wait_ready(timeout) {
            return Err(BenchError::NotReady {
                error,
                stdout: process.stdout().all(),
            });
        }
        let rt_line = process
            .stdout()
            .all()
            .into_iter()
            .find(|l| l.starts_with("rt: "));
        Ok(BenchProcess { process, rt_line })
    }

    /// The ordered stop: SIGINT, up to `timeout` for the exit, then SIGKILL.
    pub(super) fn stop(mut self, timeout: Duration) {
        let _ = self.process.stop(timeout);
    }
}

/// Starts the loop on `table` (written to `DIR/loop.toml`) under `prefix`.
pub(super) fn start_loop(
    options: &BenchOptions,
    table: &toml::Table,
    prefix: &str,
) -> Result<BenchProcess, BenchError> {
    let loop_toml = options.out.join("loop.toml");
    let text = toml::to_string(table).map_err(|e| BenchError::Config(e.to_string()))?;
    write(&loop_toml, text.as_bytes())?;
    let exe = options.loop_exe.clone().unwrap_or_else(default_loop_exe);
    let args = [
        "--config".into(),
        loop_toml.into_os_string(),
        "--node".into(),
        "onav-loop-bench".into(),
    ];
    BenchProcess::start("onav-loop", &exe, &args, prefix, options.timeout)
}

/// Starts `onav-logger` (next to this executable) under `prefix`, recording into `DIR/trial/`
/// with `DIR/stack.toml` (the run's `[loop]` table) attached, so that `onav-replay resim` can
/// re-simulate the benchmark's own trial.
pub(super) fn start_logger(
    options: &BenchOptions,
    table: &toml::Table,
    prefix: &str,
) -> Result<BenchProcess, BenchError> {
    let exe = default_loop_exe().with_file_name("onav-logger");
    let logs = options.out.join("trial");
    let mut stack = toml::Table::new();
    stack.insert("name".into(), toml::Value::String("bench".into()));
    stack.insert("loop".into(), toml::Value::Table(table.clone()));
    let stack_toml = options.out.join("stack.toml");
    let text = toml::to_string(&stack).map_err(|e| BenchError::Config(e.to_string()))?;
    write(&stack_toml, text.as_bytes())?;
    let args = [
        "--out".into(),
        logs.into_os_string(),
        "--name".into(),
        "bench".into(),
        "--config".into(),
        stack_toml.into_os_string(),
    ];
    BenchProcess::start("onav-logger", &exe, &args, prefix, options.timeout)
}
