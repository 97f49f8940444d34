//! `onav-loop`: the control loop process (config in, commands out on the bus; see `onav_rt_loop::live`).
//!
//! Prints its `rt: ...` report, a `loop: ...` line and `READY` on stdout once its ports are
//! open; on SIGINT, SIGTERM or SIGHUP (or at the end of `--duration`, or after arrival) it
//! commands zero, publishes its Stop event, prints `stopped: REASON` and exits 0. An error ends
//! it with the zero and the Stop event too, the error on stderr, exit 1; a panic likewise
//! (exit 101). Bus failures that do not end the loop are warned about on stderr when they first
//! happen and summed up at the exit (`loop bus faults: ...`).
//!
//! `--check` only reads and validates the config (and `--duration`): prints `ok` and exits 0,
//! or prints the refusal (naming the field) on stderr and exits 2; it opens no bus.

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use anyhow::Context;
use clap::Parser;
use onav_bus::Bus;
use onav_rt::sched::apply_rt_settings;
use onav_rt_loop::live::{LiveLoop, LoopConfig};

/// The onav control loop: newest mocap frame -> watchdog -> opinion-navigation law -> DriveCommand.
#[derive(Parser, Debug)]
#[command(version)]
struct Args {
    /// Loop config (TOML: rate_hz, robot, humans, goal, stale_after_s, mode, stop_after_arrival_s, tables nav and rt).
    #[arg(long)]
    config: PathBuf,
    /// Stop after this many seconds (default: run until SIGINT, SIGTERM or SIGHUP).
    #[arg(long)]
    duration: Option<f64>,
    /// iceoryx2 node name.
    #[arg(long, default_value = "onav-loop")]
    node: String,
    /// Only validate the config and the flags: print `ok` (exit 0) or the refusal (exit 2).
    #[arg(long)]
    check: bool,
}

/// The config and the duration, validated.
fn checked(args: &Args) -> anyhow::Result<(LoopConfig, Option<Duration>)> {
    let text = std::fs::read_to_string(&args.config)
        .with_context(|| format!("reading {}", args.config.display()))?;
    let config = LoopConfig::from_toml_str(&text)
        .with_context(|| format!("in {}", args.config.display()))?;
    let duration = args
        .duration
        .map(|s| {
            Duration::try_from_secs_f64(s).map_err(|e| {
                anyhow::anyhow!(
                    "--duration must be a non-negative number of seconds, got {s:?} ({e})"
                )
            })
        })
        .transpose()?;
    Ok((config, duration))
}

fn run(args: Args) -> anyhow::Result<()> {
    let (config, duration) = checked(&args)?;
    let stop = Arc::new(AtomicBool::new(false));
    let flag = Arc::clone(&stop);
    // ctrlc's `termination` feature: SIGINT, SIGTERM and SIGHUP all set the flag.
    ctrlc::set_handler(move || flag.store(true, Ordering::Relaxed))
        .context("installing the SIGINT/SIGTERM/SIGHUP handler")?;

    let bus = Bus::open(&args.node)?;
    let mut live = LiveLoop::open(&config, &bus)?;
    let report = apply_rt_settings(&config.rt);
    let mut out = std::io::stdout();
    writeln!(out, "{report}")?;
    writeln!(
        out,
        "loop: {} Hz, {:?}, bus prefix {}",
        1e9 / live.period_ns() as f64,
        config.mode,
        bus.prefix()
    )?;
    writeln!(out, "READY")?;
    out.flush()?;
    let ran = live.run(&stop, duration);
    let faults = live.faults();
    if !faults.is_empty() {
        let _ = writeln!(std::io::stderr(), "onav-loop: loop bus faults: {faults}");
    }
    let reason = ran?;
    // The launcher may be gone (its pipe closed): the stop is done, whatever this write does.
    let _ = writeln!(out, "stopped: {}", reason.as_str());
    let _ = out.flush();
    Ok(())
}

fn main() -> ExitCode {
    onav::cli::init_tracing("info");
    let args = Args::parse();
    if args.check {
        return onav::cli::check_exit("onav-loop", checked(&args));
    }
    onav::cli::run_exit("onav-loop", run(args))
}
