//! `onav-drive`: `onav/robot/cmd` in, ROS 2 `cmd_vel` (Twist or TwistStamped) out over DDS.
//!
//! ```text
//! onav-drive --config drive.toml      # a [drive] table file (as the launcher writes it) or a stack config
//! ```
//!
//! Refuses to run when the table says `enabled = false`. Prints `READY` on stdout once the DDS
//! writer and the bus subscriber are open; on SIGINT, SIGTERM or SIGHUP it writes a zero, waits
//! for its acknowledgement (bounded), prints one `onav-drive stats: ...` line and exits 0. Logs
//! go to stderr (`RUST_LOG`, default `info` with RustDDS and ros2-client at `warn`).
//!
//! `--check` only reads and validates the table: prints `ok` and exits 0, or prints the
//! refusal (naming the field) and exits 2; it opens no DDS participant and no bus.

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
    /// Only validate the table: print `ok` (exit 0) or the refusal (exit 2).
    #[arg(long)]
    check: bool,
}

fn main() -> ExitCode {
    onav::cli::init_tracing(DEFAULT_LOG);
    let args = Args::parse();
    if args.check {
        return onav::cli::check_exit("onav-drive", checked(&args));
    }
    onav::cli::run_exit("onav-drive", main_inner(args))
}

/// The table, validated and enabled.
fn checked(args: &Args) -> anyhow::Result<DriveConfig> {
    let config = DriveConfig::load(&args.config)?;
    if !config.enabled {
        bail!(
            "{}: the [drive] table says enabled = false; set enabled = true to drive the robot",
            args.config.display()
        );
    }
    Ok(config)
}

fn main_inner(args: Args) -> anyhow::Result<()> {
    let config = checked(&args)?;
    let shutdown = Arc::new(AtomicBool::new(false));
    let flag = Arc::clone(&shutdown);
    ctrlc::set_handler(move || flag.store(true, Ordering::SeqCst))
        .context("cannot install the SIGINT/SIGTERM/SIGHUP handler")?;

    let bus = Bus::open(NODE_NAME)?;
    let stats = run(&config, &bus, &shutdown, |_| {
        let mut out = std::io::stdout().lock();
        // A closed stdout must not stop the drive; the launcher then just does not see READY.
        let _ = writeln!(out, "READY");
        let _ = out.flush();
    })?;
    // The launcher may be gone (its pipe closed): the zero is sent, whatever this write does.
    let mut out = std::io::stdout().lock();
    let _ = writeln!(out, "onav-drive stats: {stats}");
    let _ = out.flush();
    Ok(())
}
