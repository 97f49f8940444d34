//! The processes the bench starts, on [`onav_proc`]: the loop under test and, with
//! `--with-logger`, the logger, and with `--with-view` the live viewer (one client reading every
//! channel) and `onav top` (in a pseudo-terminal, by `script`), all under the bench's own
//! iceoryx2 prefix.

use std::ffi::OsString;
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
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

    /// Sends `signal` to it (SIGSTOP and SIGCONT around the other windows of `--windows`).
    pub(super) fn signal(&mut self, signal: libc::c_int) -> Result<(), onav_proc::SignalError> {
        self.process.signal(signal)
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

/// The live viewer with one client, and `onav top`, watching the loop (`--with-view`).
pub(super) struct Watchers {
    view: BenchProcess,
    top: Process,
    client_stop: Arc<AtomicBool>,
    client: std::thread::JoinHandle<Result<onav_view::client::Received, String>>,
}

impl Watchers {
    /// Stops the client, `onav top` and the viewer; what the client received, or why it
    /// failed.
    pub(super) fn stop(mut self, timeout: Duration) -> Result<onav_view::client::Received, String> {
        self.client_stop.store(true, Ordering::Relaxed);
        let received = self
            .client
            .join()
            .unwrap_or_else(|_| Err("the client thread panicked".into()));
        let _ = self.top.stop(timeout);
        self.view.stop(timeout);
        received
    }
}

/// Starts `onav-view` (next to this executable, any free port) with one client reading every
/// channel, and `onav top` in an 80 x 24 pseudo-terminal (`script`, util-linux), under
/// `prefix`.
pub(super) fn start_watchers(options: &BenchOptions, prefix: &str) -> Result<Watchers, BenchError> {
    let exe = default_loop_exe().with_file_name("onav-view");
    let args = ["--port".into(), "0".into()];
    let view = BenchProcess::start("onav-view", &exe, &args, prefix, options.timeout)?;
    let addr = view
        .process
        .stdout()
        .all()
        .iter()
        .find_map(|l| l.strip_prefix("VIEW listening ws://")?.parse().ok())
        .ok_or_else(|| BenchError::Config("onav-view did not say where it listens".into()))?;
    let client_stop = Arc::new(AtomicBool::new(false));
    let client = {
        let stop = client_stop.clone();
        std::thread::spawn(move || onav_view::client::watch(addr, &stop).map_err(|e| e.to_string()))
    };
    let onav = default_loop_exe().with_file_name("onav");
    let command = format!(
        "stty cols 80 rows 24; exec '{}' top --prefix '{prefix}'",
        onav.to_string_lossy().replace('\'', "'\\''")
    );
    let spec = Spec::new("onav-top", "script")
        .args(["-qfec", &command, "/dev/null"])
        .stdout(Output::keep())
        .stderr(Output::keep());
    let top = Process::spawn(&spec)?;
    Ok(Watchers {
        view,
        top,
        client_stop,
        client,
    })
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
