//! `onav`: start, supervise and stop the processes of a stack configuration (the body is
//! `onav_launch::run`; this is its arguments, the Ctrl-C handler and the exit code), and
//! `onav top`, the terminal monitor of a running stack (`onav_top::run`).

use anyhow::{bail, Context, Result};
use clap::{Parser, Subcommand};
use onav_launch::run::{run, RunOptions};
use std::path::PathBuf;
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
    /// Start the processes of CONFIG (default: the embedded sim lab), supervise them, stop them at the end.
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

fn main() -> Result<()> {
    let cli = Cli::parse();
    match cli.command {
        Cmd::Top { prefix, refresh_ms } => {
            let prefix = prefix.unwrap_or_else(onav_bus::ipc::run_prefix);
            let stopping = Arc::new(AtomicBool::new(false));
            {
                let stopping = stopping.clone();
                ctrlc::set_handler(move || stopping.store(true, Ordering::SeqCst))
                    .context("installing the signal handler")?;
            }
            let refresh = Duration::from_millis(refresh_ms.clamp(50, 10_000));
            onav_top::run(&prefix, refresh, &stopping)?;
            Ok(())
        }
        Cmd::ShowDefault => {
            print!("{}", onav_launch::EMBEDDED_SIM);
            Ok(())
        }
        Cmd::Run {
            config,
            duration,
            out,
            ready_timeout,
        } => {
            let Ok(ready_timeout) = Duration::try_from_secs_f64(ready_timeout.max(0.1)) else {
                bail!("--ready-timeout: {ready_timeout} is not a number of seconds");
            };
            let stopping = Arc::new(AtomicBool::new(false));
            {
                let stopping = stopping.clone();
                ctrlc::set_handler(move || stopping.store(true, Ordering::SeqCst))
                    .context("installing the Ctrl-C handler")?;
            }
            let options = RunOptions {
                config,
                duration,
                out,
                ready_timeout,
            };
            run(&options, &stopping, |event| {
                if event.is_warning() {
                    eprintln!("[launcher] {event}");
                } else {
                    println!("[launcher] {event}");
                }
            })?;
            Ok(())
        }
    }
}
