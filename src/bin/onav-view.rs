//! `onav-view`: serves the onav bus live to Foxglove over its WebSocket protocol (see
//! `onav_view::run`).
//!
//! Prints `VIEW listening ws://ADDR` and `READY` once its subscribers are open and the server
//! listens; `VIEW client ADDR connected` for each client; on SIGINT/SIGTERM it stops and prints
//! one `VIEW <topic> served=N capped=N bus_gaps=N` line per channel and one `VIEW client ADDR
//! sent=N dropped=N` line per client (data frames written to it, and dropped from its queue
//! because it fell behind). SIGHUP stops it too. Exit code 0, 1 if it could not start, 2 a
//! refused table (named on stderr); `--check` only validates (prints `ok`).
//!
//! `--config FILE` reads the `[view]` table (`onav_view::ViewTable`, documented in its crate
//! docs); `--bind` and `--port` override its keys.

use anyhow::Context;
use clap::Parser;
use onav_view::{run, ViewConfig, ViewEvent, ViewTable};
use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

/// Serves the onav bus live to Foxglove (WebSocket, ros2msg + cdr, the trial file's topics).
#[derive(Parser, Debug)]
#[command(version, about)]
struct Args {
    /// The `[view]` table (bind, port, client_queue, tf_frame_id, ros_channels, rate_hz; see
    /// the onav-view crate docs).
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Address to listen on [table: bind, default 127.0.0.1; the protocol has no
    /// authentication: reach it through an SSH tunnel rather than binding wider].
    #[arg(long)]
    bind: Option<String>,
    /// TCP port [table: port, default 8765; 0: any free port].
    #[arg(long)]
    port: Option<u16>,
    /// Only validate the table and flags: print `ok` (exit 0) or the refusal naming the field
    /// (exit 2); no bus, no socket.
    #[arg(long)]
    check: bool,
}

fn main() -> ExitCode {
    onav::cli::init_tracing("info");
    let args = Args::parse();
    let table = match checked(&args) {
        Ok(table) => table,
        Err(e) => {
            onav::cli::say_error("onav-view", e);
            return ExitCode::from(2);
        }
    };
    if args.check {
        return onav::cli::check_exit("onav-view", Ok::<_, anyhow::Error>(table));
    }
    onav::cli::run_exit("onav-view", serve(table))
}

/// The `[view]` table with the flags applied, validated.
fn checked(args: &Args) -> anyhow::Result<ViewTable> {
    let mut table = match &args.config {
        Some(path) => ViewTable::load(path)?,
        None => ViewTable::default(),
    };
    if let Some(bind) = &args.bind {
        table.bind = bind.clone();
    }
    if let Some(port) = args.port {
        table.port = port;
    }
    table.validate()?;
    Ok(table)
}

fn serve(table: ViewTable) -> anyhow::Result<()> {
    let stop = Arc::new(AtomicBool::new(false));
    let flag = stop.clone();
    // ctrlc's `termination` feature: SIGINT, SIGTERM and SIGHUP each stop the viewer.
    ctrlc::set_handler(move || flag.store(true, Ordering::Relaxed))
        .context("installing the signal handler")?;
    let report = run(&ViewConfig::new(table), &stop, |event| {
        let mut out = std::io::stdout().lock();
        match event {
            ViewEvent::Ready { addr } => {
                let _ = writeln!(out, "VIEW listening ws://{addr}");
                let _ = writeln!(out, "READY");
            }
            ViewEvent::Client { addr } => {
                let _ = writeln!(out, "VIEW client {addr} connected");
            }
        }
        let _ = out.flush();
    })?;
    // The launcher may be gone (its pipe closed): a failed write changes nothing.
    let mut out = std::io::stdout().lock();
    for line in report.lines() {
        let _ = writeln!(out, "{line}");
    }
    let _ = out.flush();
    Ok(())
}
