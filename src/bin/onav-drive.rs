//! `onav-drive`: `onav/robot/cmd` in, ROS 2 `cmd_vel` (Twist or TwistStamped) out over DDS.
//!
//! ```text
//! onav-drive --config drive.toml      # a [drive] table file (as the launcher writes it) or a stack config
//! ```
//!
//! Refuses to run when the table says `enabled = false`. Prints `READY` on stdout once the DDS
//! writer and the bus subscriber are open; on SIGINT/SIGTERM it writes a zero, waits for its
//! acknowledgement (bounded), prints one `onav-drive stats: ...` line and exits 0. Logs go to
//! stderr (`RUST_LOG`, default `info` with RustDDS and ros2-client at `warn`).

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use anyhow::{bail, Context};
use clap::Parser;
use onav_bus::ipc::Bus;
use onav_drive::config::DriveConfig;
use onav_drive::run::{run, NODE_NAME};

/// The log filter when `RUST_LOG` is unset: RustDDS and ros2-client only warn.
const DEFAULT_LOG: &str = "info,rustdds=warn,ros2_client=warn,ros2_client::distributions=error";

/// onav/robot/cmd -> ROS 2 cmd_vel over DDS (ros2-client).
#[derive(Parser, Debug)]
#[command(version, about)]
struct Args {
    /// A [drive] table file, or a stack config with a [drive] table.
    #[arg(long)]
    config: PathBuf,
}

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(DEFAULT_LOG)),
        )
        .with_writer(std::io::stderr)
        .init();
    match main_inner() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("onav-drive: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn main_inner() -> anyhow::Result<()> {
    let args = Args::parse();
    let config = DriveConfig::load(&args.config)?;
    if !config.enabled {
        bail!(
            "{}: the [drive] table says enabled = false; set enabled = true to drive the robot",
            args.config.display()
        );
    }
    let shutdown = Arc::new(AtomicBool::new(false));
    let flag = Arc::clone(&shutdown);
    ctrlc::set_handler(move || flag.store(true, Ordering::SeqCst))
        .context("cannot install the SIGINT/SIGTERM handler")?;

    let bus = Bus::open(NODE_NAME)?;
    let stats = run(&config, &bus, &shutdown, |_| {
        let mut out = std::io::stdout().lock();
        // A closed stdout must not stop the drive; the launcher then just does not see READY.
        let _ = writeln!(out, "READY");
        let _ = out.flush();
    })?;
    println!("onav-drive stats: {stats}");
    Ok(())
}
