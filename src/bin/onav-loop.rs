//! `onav-loop`: the control loop process (config in, commands out on the bus; see `onav_rt_loop::live`).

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
    /// Stop after this many seconds (default: run until SIGINT/SIGTERM).
    #[arg(long)]
    duration: Option<f64>,
    /// iceoryx2 node name.
    #[arg(long, default_value = "onav-loop")]
    node: String,
}

fn run(args: Args) -> anyhow::Result<()> {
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
    let stop = Arc::new(AtomicBool::new(false));
    let flag = Arc::clone(&stop);
    ctrlc::set_handler(move || flag.store(true, Ordering::Relaxed))
        .context("installing the SIGINT/SIGTERM handler")?;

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
    let reason = live.run(&stop, duration)?;
    writeln!(out, "stopped: {}", reason.as_str())?;
    Ok(())
}

fn main() -> ExitCode {
    match run(Args::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("onav-loop: {e:#}");
            ExitCode::FAILURE
        }
    }
}
