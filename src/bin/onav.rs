//! `onav`: start, supervise and stop the processes of a stack configuration (see the `onav` library docs).

use anyhow::{bail, Context, Result};
use clap::{Parser, Subcommand};
use onav_launch::config::StackConfig;
use onav_launch::supervise::{bin_dir, start, stop, ProcessSpec, Running};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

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
    /// Print the embedded default configuration.
    ShowDefault,
}

fn write_table(dir: &Path, name: &str, table: &toml::Table) -> Result<PathBuf> {
    let path = dir.join(format!("{name}.toml"));
    std::fs::write(
        &path,
        toml::to_string(table).context("encoding a process table")?,
    )
    .with_context(|| format!("writing {}", path.display()))?;
    Ok(path)
}

/// The `[logger]` table as onav-logger flags: checked here by the logger's own table type (a
/// bad key is refused by name before anything starts), written to `dir/logger.toml` and passed
/// with `--config-table`.
fn logger_flags(dir: &Path, table: &toml::Table) -> Result<Vec<String>> {
    onav_logger::LoggerTable::from_table(table)?;
    let path = write_table(dir, "logger", table)?;
    Ok(vec![
        "--config-table".into(),
        path.to_string_lossy().into_owned(),
    ])
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    match cli.command {
        Cmd::ShowDefault => {
            print!("{}", onav_launch::EMBEDDED_SIM);
            Ok(())
        }
        Cmd::Run {
            config,
            duration,
            out,
            ready_timeout,
        } => run(
            config,
            duration,
            &out,
            Duration::from_secs_f64(ready_timeout.max(0.1)),
        ),
    }
}

fn run(
    config: Option<PathBuf>,
    duration: Option<f64>,
    out: &Path,
    ready_timeout: Duration,
) -> Result<()> {
    let run_dir = std::env::temp_dir().join(format!("onav-run-{}", std::process::id()));
    std::fs::create_dir_all(&run_dir).with_context(|| format!("creating {}", run_dir.display()))?;
    let config_path = match config {
        Some(p) => p,
        None => {
            std::fs::create_dir_all(run_dir.join("scenarios"))?;
            std::fs::write(
                run_dir.join("scenarios/head-on.toml"),
                onav_launch::EMBEDDED_HEAD_ON,
            )?;
            // Not named like a process table (those are written beside it as <process>.toml).
            let p = run_dir.join("stack.toml");
            std::fs::write(&p, onav_launch::EMBEDDED_SIM)?;
            p
        }
    };
    let stack = StackConfig::load(&config_path)?;
    if let Some(d) = duration {
        if !(d.is_finite() && d > 0.0) {
            bail!("--duration: {d} is not a positive number of seconds");
        }
    }
    std::fs::create_dir_all(out)
        .with_context(|| format!("creating the output folder {}", out.display()))?;
    let out = std::fs::canonicalize(out)?;
    let bins = bin_dir();
    let exe = |name: &str| bins.join(name);
    let mut env: Vec<(String, String)> = Vec::new();
    if let Ok(prefix) = std::env::var("ONAV_IOX_PREFIX") {
        env.push(("ONAV_IOX_PREFIX".into(), prefix));
    }
    println!(
        "[launcher] trial {:?} from {}",
        stack.name,
        stack.path.display()
    );

    let stopping = Arc::new(AtomicBool::new(false));
    {
        let stopping = stopping.clone();
        ctrlc::set_handler(move || stopping.store(true, Ordering::SeqCst))
            .context("installing the Ctrl-C handler")?;
    }

    // Specs, in start order: the logger first (it records everything), the loop, the drive (so the robot hears
    // the first commands), then the mocap sources.
    let mut specs: Vec<ProcessSpec> = Vec::new();
    if let Some(table) = &stack.logger {
        let mut args: Vec<String> = vec![
            "--out".into(),
            out.to_string_lossy().into_owned(),
            "--name".into(),
            stack.name.clone(),
            "--config".into(),
            stack.path.to_string_lossy().into_owned(),
        ];
        if let Some(scenario) = stack
            .sim
            .as_ref()
            .and_then(|t| t.get("scenario"))
            .and_then(|v| v.as_str())
        {
            args.push("--scenario".into());
            args.push(scenario.to_string());
        }
        args.extend(logger_flags(&run_dir, table)?);
        specs.push(ProcessSpec {
            name: "logger",
            program: exe("onav-logger"),
            args,
            restartable: true,
        });
    }
    let loop_cfg = write_table(&run_dir, "loop", &stack.loop_table)?;
    let mut loop_args = vec!["--config".into(), loop_cfg.to_string_lossy().into_owned()];
    if let Some(d) = duration {
        loop_args.push("--duration".into());
        loop_args.push(d.to_string());
    }
    specs.push(ProcessSpec {
        name: "loop",
        program: exe("onav-loop"),
        args: loop_args,
        restartable: false,
    });
    if let Some(table) = &stack.drive {
        let cfg = write_table(&run_dir, "drive", table)?;
        specs.push(ProcessSpec {
            name: "drive",
            program: exe("onav-drive"),
            args: vec!["--config".into(), cfg.to_string_lossy().into_owned()],
            restartable: false,
        });
    }

    if let Some(table) = &stack.ingest {
        let cfg = write_table(&run_dir, "ingest", table)?;
        specs.push(ProcessSpec {
            name: "ingest",
            program: exe("onav-ingest"),
            args: vec!["--config".into(), cfg.to_string_lossy().into_owned()],
            restartable: true,
        });
    }
    if let Some(table) = &stack.sim {
        let cfg = write_table(&run_dir, "sim", table)?;
        specs.push(ProcessSpec {
            name: "sim",
            program: exe("onav-sim"),
            args: vec!["live".into(), cfg.to_string_lossy().into_owned()],
            restartable: false,
        });
    }
    let mut running: Vec<Running> = Vec::new();
    let mut failure: Option<String> = None;
    for spec in &specs {
        if stopping.load(Ordering::SeqCst) {
            break;
        }
        match start(spec, &env, ready_timeout) {
            Ok(r) => {
                println!("[launcher] {} ready (pid {})", spec.name, r.child.id());
                running.push(r);
            }
            Err(e) => {
                failure = Some(e.to_string());
                break;
            }
        }
    }

    // Supervise until the loop ends the trial, Ctrl-C, or a critical process dies.
    let started = Instant::now();
    let overall = duration.map(|d| Duration::from_secs_f64(d + 10.0));
    while failure.is_none() && !stopping.load(Ordering::SeqCst) {
        let mut trial_over = false;
        for r in running.iter_mut() {
            let Ok(Some(status)) = r.child.try_wait() else {
                continue;
            };
            if r.spec.name == "loop" {
                if status.success() {
                    println!("[launcher] the loop ended the trial");
                    trial_over = true;
                } else {
                    failure = Some(format!("the loop died: {status}"));
                }
            } else if r.spec.restartable {
                eprintln!("[launcher] {} died ({status}): restarting it", r.spec.name);
                let mut spec = r.spec.clone();
                if spec.name == "logger" {
                    // A new file for the rest of the trial, never the crashed one.
                    if let Some(i) = spec.args.iter().position(|a| a == "--name") {
                        spec.args[i + 1] = format!("{}-r{}", stack.name, r.restarts + 1);
                    }
                }
                match start(&spec, &env, ready_timeout) {
                    Ok(mut fresh) => {
                        fresh.restarts = r.restarts + 1;
                        fresh.spec = r.spec.clone();
                        *r = fresh;
                    }
                    Err(e) => failure = Some(e.to_string()),
                }
            } else {
                failure = Some(format!("{} died: {status}", r.spec.name));
            }
        }
        if trial_over {
            break;
        }
        if overall.is_some_and(|o| started.elapsed() > o) {
            failure = Some("the loop did not end the trial in time".into());
        }
        std::thread::sleep(Duration::from_millis(20));
    }

    // Ordered stop: the loop (commands zero, publishes Stop), the drive, the sources, the logger last.
    let order = ["loop", "drive", "sim", "ingest", "logger"];
    let mut codes = Vec::new();
    for name in order {
        for r in running.iter_mut().filter(|r| r.spec.name == name) {
            let code = stop(r, Duration::from_secs(5));
            codes.push((name, code));
        }
    }
    let _ = std::fs::remove_dir_all(&run_dir);
    for (name, code) in &codes {
        if *code != Some(0) && *name != "sim" && *name != "ingest" {
            eprintln!("[launcher] {name} exited with {code:?}");
        }
    }
    if let Some(f) = failure {
        bail!("{f}");
    }
    println!(
        "[launcher] trial {:?} done; logs in {}",
        stack.name,
        out.display()
    );
    Ok(())
}
