//! `onav-ingest`: a mocap source in, `onav/mocap/frames` out: the Vicon Tracker UDP object
//! stream (`source_kind = "vicon-udp"`, the default) or a VRPN tracker client
//! (`source_kind = "vrpn"`).
//!
//! ```text
//! onav-ingest --config configs/lab.toml [--port 51001] [--bind 0.0.0.0] [--vrpn-server host:port]
//! ```
//!
//! The config file is a stack config whose `[ingest]` table is read (or a bare ingest config);
//! see `onav_ingest::config`. Prints `READY` on stdout once the UDP socket is bound (Vicon) or the
//! client is started (VRPN; the server need not be up yet) and the publisher open, after one
//! `rt: ...` line saying which `[ingest.rt]` settings took effect (as `onav-loop` prints); on
//! SIGINT, SIGTERM or SIGHUP it stops, prints one `onav-ingest stats: ...` line and exits 0.
//! Logs go to stderr (`RUST_LOG`, default `info`).
//!
//! `--check` only reads and validates the config with the flags: prints `ok` and exits 0, or
//! prints the refusal (naming the field) and exits 2; it binds no socket and opens no bus.

use std::io::Write;
use std::net::IpAddr;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use anyhow::Context;
use clap::Parser;
use onav_bus::ipc::Bus;
use onav_ingest::config::{IngestConfig, SourceKind};
use onav_ingest::run::{run, NODE_NAME};
use onav_ingest::vrpn_client;
use onav_rt::sched::apply_rt_settings;

/// Vicon Tracker UDP object stream or VRPN trackers -> onav/mocap/frames.
#[derive(Parser, Debug)]
#[command(version, about)]
struct Args {
    /// Stack config with an [ingest] table, or a bare ingest config.
    #[arg(long)]
    config: PathBuf,
    /// UDP port, overriding the config's `port`.
    #[arg(long)]
    port: Option<u16>,
    /// Bind address, overriding the config's `bind`.
    #[arg(long)]
    bind: Option<IpAddr>,
    /// VRPN server `host:port`, overriding `[vrpn] server` (source_kind = "vrpn").
    #[arg(long)]
    vrpn_server: Option<String>,
    /// Only validate the config and the flags: print `ok` (exit 0) or the refusal (exit 2).
    #[arg(long)]
    check: bool,
}

fn main() -> ExitCode {
    onav::cli::init_tracing("info");
    let args = Args::parse();
    if args.check {
        return onav::cli::check_exit("onav-ingest", checked(&args));
    }
    onav::cli::run_exit("onav-ingest", main_inner(args))
}

/// The config with the flags over it, validated.
fn checked(args: &Args) -> anyhow::Result<IngestConfig> {
    let mut config = IngestConfig::load(&args.config)?;
    if let Some(port) = args.port {
        config.port = port;
    }
    if let Some(bind) = args.bind {
        config.bind = bind;
    }
    if let (Some(server), Some(vrpn)) = (&args.vrpn_server, config.vrpn.as_mut()) {
        vrpn.server = server.clone();
    }
    config.validate()?;
    Ok(config)
}

fn main_inner(args: Args) -> anyhow::Result<()> {
    let config = checked(&args)?;

    let shutdown = Arc::new(AtomicBool::new(false));
    let flag = Arc::clone(&shutdown);
    ctrlc::set_handler(move || flag.store(true, Ordering::SeqCst))
        .context("cannot install the SIGINT/SIGTERM/SIGHUP handler")?;

    let bus = Bus::open(NODE_NAME)?;
    // [ingest.rt]: on this (the only ingest) thread, reported like the loop's before READY.
    let report = apply_rt_settings(&config.rt);
    {
        let mut out = std::io::stdout().lock();
        let _ = writeln!(out, "{report}");
        let _ = out.flush();
    }
    let stats = match config.source_kind {
        SourceKind::ViconUdp => run(&config, &bus, &shutdown, |_| ready())?.to_string(),
        SourceKind::Vrpn => vrpn_client::run(&config, &bus, &shutdown, ready)?.to_string(),
    };
    // The launcher may be gone (its pipe closed): the stop is done, whatever this write does.
    let mut out = std::io::stdout().lock();
    let _ = writeln!(out, "onav-ingest stats: {stats}");
    let _ = out.flush();
    Ok(())
}

fn ready() {
    let mut out = std::io::stdout().lock();
    // A closed stdout must not stop ingest; the launcher then just does not see READY.
    let _ = writeln!(out, "READY");
    let _ = out.flush();
}
