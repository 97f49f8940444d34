//! `onav-logger`: records every onav bus service, one MCAP file per trial (see
//! `onav_logger::run`).
//!
//! Prints `READY` once its subscribers are open and the first file exists, then for each file
//! it finishes `FINISHED <path>` and one `COUNTS <topic> written=N drops=N restarts=N lost=N`
//! line per channel (`FAILED <path>` and its counts for a file that could not be written
//! completely). SIGINT/SIGTERM finish the current file; the exit code is 0, or 1 if the logger
//! could not start, or 2 if a trial file could not be written completely (a write failed, or
//! its footer could not be written: the OS error is on stderr).
//!
//! `--config-table FILE` reads the `[logger]` table (`onav_logger::LoggerTable`: the keys are
//! the library's names, documented in its crate docs); the flags override its keys.
//!
//! `--recover FILE` rewrites a crashed trial file into a finished copy instead, printing
//! `RECOVERED <copy> messages=N complete=BOOL` and the copy's counts.
//!
//! `--await-stop S`: asked to stop (SIGINT, SIGTERM, SIGHUP) while a trial file is open, keep
//! recording up to S seconds for the loop's Stop event, which finishes the file, then finish
//! it anyway. The launcher sets it: when the launcher is killed, the kernel sends every process
//! of the stack SIGTERM at once, and the file must still end with the loop's zero command and
//! its Stop. More signals change nothing: the kernel sends the parent-death signal again each
//! time the dying launcher's orphans pass from one of its threads to the next.
//!
//! `--check` only validates the table, the flags and the `--config` file: prints `ok` and exits
//! 0, or prints the refusal (naming the field or flag) and exits 2; it opens no bus and creates
//! no folder or file.

use anyhow::Context;
use clap::Parser;
use onav_logger::run::{run, LoggerConfig, LoggerEvent};
use onav_logger::{Compression, LoggerTable, TrialMeta, TrialSummary};
use std::io::Write;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Condvar, Mutex, PoisonError};
use std::time::{Duration, Instant};

/// Records the onav bus to MCAP (ros2msg + cdr), one file per trial.
#[derive(Parser, Debug)]
#[command(version, about)]
struct Args {
    /// Directory of the trial files (created if missing).
    #[arg(long)]
    out: PathBuf,
    /// Trial name in the file names (default: the config file's stem, else "trial").
    #[arg(long)]
    name: Option<String>,
    /// Configuration file: attached to every trial file and recorded as parameters.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Scenario recorded in the metadata (default: the config's `scenario`, else the name).
    #[arg(long)]
    scenario: Option<String>,
    /// The `[logger]` table (chunk_size, flush_ms, compression, tf_frame_id, ros_channels,
    /// queue_capacity; see the onav-logger crate docs); the flags below override it.
    #[arg(long, value_name = "FILE")]
    config_table: Option<PathBuf>,
    /// Timed flush interval, ms (what a crash can lose at most) [table: flush_ms, default 100].
    #[arg(long)]
    flush_ms: Option<u64>,
    /// Uncompressed chunk size target, KiB (64 to 256 recommended) [table: chunk_size in
    /// bytes, default 128 KiB].
    #[arg(long)]
    chunk_kib: Option<u64>,
    /// Chunk compression: zstd, lz4 or none [table: compression, default zstd].
    #[arg(long, value_parser = parse_compression)]
    compression: Option<Compression>,
    /// Parent frame of the /tf transforms [table: tf_frame_id, default world].
    #[arg(long)]
    tf_frame: Option<String>,
    /// Capacity of the queue between the bus and the disk, samples [table: queue_capacity,
    /// default 4096].
    #[arg(long)]
    queue: Option<usize>,
    /// Instead of recording: rewrite what can be read of this (crashed) trial file into
    /// `<out>/<stem>-recovered.mcap` with a proper footer, print it, and exit.
    #[arg(long, value_name = "FILE")]
    recover: Option<PathBuf>,
    /// Asked to stop while a trial file is open, wait up to this many seconds for the loop's
    /// Stop event (which finishes the file) before finishing it (see the binary's docs).
    #[arg(long, value_name = "S", default_value_t = 0.0)]
    await_stop: f64,
    /// Only validate the table, the flags and the config file: print `ok` (exit 0) or the
    /// refusal (exit 2).
    #[arg(long)]
    check: bool,
}

/// What the stop waits for: the signals so far, whether a trial file is open, whether the
/// logger is done.
#[derive(Default)]
struct Gate {
    state: Mutex<GateState>,
    changed: Condvar,
}

#[derive(Default)]
struct GateState {
    signals: u32,
    file_open: bool,
    done: bool,
}

impl Gate {
    fn update(&self, f: impl FnOnce(&mut GateState)) {
        f(&mut self.state.lock().unwrap_or_else(PoisonError::into_inner));
        self.changed.notify_all();
    }

    /// Sets `stop` once a signal came and (with `await_stop`) no trial file is open any more or
    /// `await_stop` passed since the first signal; returns when the logger is done.
    fn stop_when_due(&self, stop: &AtomicBool, await_stop: Duration) {
        let mut state = self.state.lock().unwrap_or_else(PoisonError::into_inner);
        while state.signals == 0 && !state.done {
            state = self
                .changed
                .wait(state)
                .unwrap_or_else(PoisonError::into_inner);
        }
        let end = Instant::now() + await_stop;
        while !state.done && state.file_open {
            let left = end.saturating_duration_since(Instant::now());
            if left.is_zero() {
                stop.store(true, Ordering::Relaxed);
                tracing::warn!(
                    "no Stop event within {await_stop:?} of the stop signal: finishing the trial file"
                );
                return;
            }
            state = self
                .changed
                .wait_timeout(state, left)
                .unwrap_or_else(PoisonError::into_inner)
                .0;
        }
        stop.store(true, Ordering::Relaxed);
    }
}

fn parse_compression(s: &str) -> Result<Compression, String> {
    match s {
        "zstd" => Ok(Compression::Zstd),
        "lz4" => Ok(Compression::Lz4),
        "none" => Ok(Compression::None),
        other => Err(format!("unknown compression {other:?} (zstd, lz4, none)")),
    }
}

fn print_summary(tag: &str, summary: &TrialSummary) {
    let mut out = std::io::stdout().lock();
    let _ = writeln!(out, "{tag} {}", summary.path.display());
    for line in summary.count_lines() {
        let _ = writeln!(out, "{line}");
    }
    let _ = out.flush();
}

fn main() -> std::process::ExitCode {
    onav::cli::init_tracing("info");
    let args = Args::parse();
    if args.check {
        return onav::cli::check_exit("onav-logger", checked(&args).map_err(|e| error_text(&e)));
    }
    match real_main(args) {
        Ok(true) => std::process::ExitCode::SUCCESS,
        Ok(false) => std::process::ExitCode::from(2),
        Err(e) => {
            onav::cli::say_error("onav-logger", error_text(&e));
            std::process::ExitCode::from(1)
        }
    }
}

/// The error and its causes on one line, each cause once (our errors already quote their OS
/// error in their own text).
fn error_text(e: &anyhow::Error) -> String {
    let mut text = e.to_string();
    for cause in e.chain().skip(1) {
        let cause = cause.to_string();
        if !text.contains(&cause) {
            text.push_str(": ");
            text.push_str(&cause);
        }
    }
    text
}

/// The `[logger]` table of `--config-table` (validated, naming its keys), with the flags given
/// on top (a refusal names the flag).
fn logger_table(args: &Args) -> anyhow::Result<LoggerTable> {
    let mut table = match &args.config_table {
        Some(path) => LoggerTable::load(path)?,
        None => LoggerTable::default(),
    };
    if let Some(ms) = args.flush_ms {
        table.flush_ms = ms;
    }
    if let Some(kib) = args.chunk_kib {
        table.chunk_size = kib.saturating_mul(1024);
    }
    if let Some(c) = args.compression {
        table.compression = c;
    }
    if let Some(frame) = &args.tf_frame {
        table.tf_frame_id = frame.clone();
    }
    if let Some(q) = args.queue {
        table.queue_capacity = q;
    }
    table.validate().map_err(|e| {
        let flag = match e.field {
            "chunk_size" if args.chunk_kib.is_some() => "--chunk-kib".to_owned(),
            "flush_ms" if args.flush_ms.is_some() => "--flush-ms".to_owned(),
            "tf_frame_id" if args.tf_frame.is_some() => "--tf-frame".to_owned(),
            "queue_capacity" if args.queue.is_some() => "--queue".to_owned(),
            other => format!("logger.{other}"),
        };
        anyhow::anyhow!("{flag}: {}", e.reason)
    })?;
    Ok(table)
}

/// The trial's metadata and the `[logger]` table with the flags, validated (no file written,
/// no folder made).
fn checked(args: &Args) -> anyhow::Result<(TrialMeta, LoggerTable, Duration)> {
    let await_stop = Duration::try_from_secs_f64(args.await_stop).map_err(|_| {
        anyhow::anyhow!(
            "--await-stop: {} is not a number of seconds (zero or more)",
            args.await_stop
        )
    })?;
    if let Some(src) = &args.recover {
        std::fs::metadata(src).with_context(|| format!("--recover {}", src.display()))?;
    }
    let name = args.name.clone().unwrap_or_else(|| {
        args.config
            .as_ref()
            .and_then(|c| c.file_stem())
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "trial".to_owned())
    });
    let mut meta = TrialMeta::new(&name);
    if let Some(config) = &args.config {
        meta = meta.with_config_file(config)?;
    }
    if let Some(scenario) = &args.scenario {
        meta.scenario = scenario.clone();
    }
    Ok((meta, logger_table(args)?, await_stop))
}

/// Ok(true) when every trial file was written completely.
fn real_main(args: Args) -> anyhow::Result<bool> {
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("cannot create output directory {}", args.out.display()))?;
    if let Some(src) = &args.recover {
        let stem = src
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "trial".to_owned());
        let dst = args.out.join(format!("{stem}-recovered.mcap"));
        let (summary, recovery) = onav_logger::recover_trial(src, &dst)?;
        println!(
            "RECOVERED {} messages={} complete={}",
            dst.display(),
            recovery.messages(),
            recovery.complete
        );
        if let Some(e) = &recovery.error {
            tracing::info!("{} ended early: {e}", src.display());
        }
        print_summary("FINISHED", &summary);
        return Ok(true);
    }
    let (meta, table, await_stop) = checked(&args)?;
    let config = LoggerConfig::new(args.out.clone(), meta).with_table(&table);

    // A signal (ctrlc's `termination` feature: SIGINT, SIGTERM, SIGHUP) opens the gate; the
    // gate sets `stop` when it is due (see `--await-stop`).
    let stop = AtomicBool::new(false);
    let gate = Arc::new(Gate::default());
    let signalled = Arc::clone(&gate);
    ctrlc::set_handler(move || signalled.update(|s| s.signals += 1))
        .context("cannot install the SIGINT/SIGTERM/SIGHUP handler")?;

    let mut all_complete = true;
    let report = std::thread::scope(|scope| {
        scope.spawn(|| gate.stop_when_due(&stop, await_stop));
        let report = run(&config, &stop, |event| match event {
            LoggerEvent::Ready { path } => {
                gate.update(|s| s.file_open = true);
                tracing::info!("recording to {}", path.display());
                let mut out = std::io::stdout().lock();
                let _ = writeln!(out, "READY");
                let _ = out.flush();
            }
            LoggerEvent::Opened { path } => {
                gate.update(|s| s.file_open = true);
                tracing::info!("new trial file {}", path.display())
            }
            LoggerEvent::Finished(summary) => {
                gate.update(|s| s.file_open = false);
                print_summary("FINISHED", &summary)
            }
            LoggerEvent::Failed(e) => {
                gate.update(|s| s.file_open = false);
                // The footer could not be written (disk full at the end), or an earlier write
                // failed: either way the file is incomplete, and the exit code says so.
                all_complete = false;
                tracing::error!("{}: the trial file is incomplete", e.error);
                print_summary("FAILED", &e.summary);
            }
            LoggerEvent::WriteFailed(e) => {
                all_complete = false;
                tracing::error!("{e}; later messages of this trial are counted lost");
            }
            LoggerEvent::CreateFailed(e) => {
                gate.update(|s| s.file_open = false);
                all_complete = false;
                tracing::error!("{e}; nothing is recorded until the next trial start");
            }
        });
        gate.update(|s| s.done = true);
        report
    })?;
    for channel in onav_logger::schema::Channel::ALL {
        let i = channel.index();
        if report.queue_drops[i] > 0 || report.bus_gaps[i] > 0 {
            tracing::warn!(
                "{}: {} dropped on a full queue, {} lost on the bus",
                channel.topic(),
                report.queue_drops[i],
                report.bus_gaps[i]
            );
        }
    }
    Ok(all_complete)
}
