//! `onav-sim`: the virtual lab's command line (trial, grid, bifurcation, live, crowd); the work is in the `onav_sim`
//! library.

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use onav_nav::params::NavParams;
use onav_sim::grid::{format_table, grid_stats, run_grid, GridSpec};
use onav_sim::plot;
use onav_sim::trial::run_trial;
use onav_world::scenario::Scenario;
use std::path::{Path, PathBuf};
use std::time::Instant;

#[derive(Parser)]
#[command(
    name = "onav-sim",
    about = "The virtual lab: lockstep trials, the deadlock grid, the pitchfork"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Runs one scenario in lockstep; writes summary.json, trajectory.csv and trial.png.
    Trial {
        /// The scenario file (TOML).
        scenario: PathBuf,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
    },
    /// The paper's deadlock experiment: 9 configurations x beta {pi/4, pi/6} x N seeded trials.
    Grid {
        /// The law preset.
        #[arg(long, default_value = "deadlock")]
        preset: String,
        /// Trials per configuration and beta.
        #[arg(long, default_value_t = 5)]
        trials: usize,
        /// The first seed (trial i uses seed + i).
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Worker threads.
        #[arg(long, default_value_t = 2)]
        threads: usize,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
    },
    /// The lab as a process: films the scenario's world at the mocap rate (on the bus or as Vicon UDP) and
    /// drives its Jackal from onav/robot/cmd, until Ctrl-C.
    Live {
        /// The `[sim]` table: a bare file or a stack config (e.g. configs/sim.toml).
        config: PathBuf,
        /// Override where frames go: `bus`, or `vicon-udp ADDR:PORT`.
        #[arg(long, num_args = 1..=2, value_names = ["KIND", "ADDR"])]
        emit: Option<Vec<String>>,
    },
    /// Beyond the paper: crosses the robot through a recorded ETH/UCY scene in N time windows, as a
    /// straight line, with the law, and with the law and the speed governor; counts the people
    /// each passed within the collision radius. Writes summary.json, windows.csv, table.md and
    /// crowd.png.
    Crowd {
        /// The ETH/UCY file (`frame ped_id x y`).
        #[arg(long)]
        scene: PathBuf,
        /// How many time windows, spread over the recording.
        #[arg(long, default_value_t = 10)]
        windows: usize,
        /// The law preset.
        #[arg(long, default_value = "two-human")]
        preset: String,
        /// A robot-human distance below this counts as passing within it, m.
        #[arg(long, default_value_t = 0.4)]
        collision_radius: f64,
        /// The course: `across` the main walking direction (crossing the stream) or `along` it.
        #[arg(long, default_value = "across")]
        course: String,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
    },
    /// The pitchfork of the reduced opinion dynamics for b = 0 and b = 0.5 (the paper's Fig. 4a/4b).
    Bifurcation {
        /// The law preset (d and alpha).
        #[arg(long, default_value = "deadlock")]
        preset: String,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
    },
}

fn create(dir: &Path) -> Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    match cli.command {
        Command::Live { config, emit } => return live(&config, emit),
        Command::Trial { scenario, out } => {
            let scenario = Scenario::load(&scenario)?;
            let result = run_trial(&scenario)?;
            onav_sim::files::write_trial(&result, &out)?;
            let m = &result.metrics;
            println!(
                "{}: side {}, min distance {}, path {:.3} m, max curvature {:.3} 1/m, time to goal {}, collided {}, \
                 deadlock {} -> {}",
                result.scenario,
                m.side.as_str(),
                m.min_distance_m.map_or("-".into(), |d| format!("{d:.3} m")),
                m.path_length_m,
                m.max_curvature,
                m.time_to_goal_s.map_or("-".into(), |t| format!("{t:.2} s")),
                m.collided,
                m.deadlock,
                out.display()
            );
        }
        Command::Grid {
            preset,
            trials,
            seed,
            threads,
            out,
        } => {
            create(&out)?;
            let spec = GridSpec {
                preset,
                trials,
                seed,
            };
            let bar = ProgressBar::new(spec.cases().len() as u64);
            bar.set_style(
                ProgressStyle::with_template("{bar:40} {pos}/{len} trials {elapsed}")
                    .unwrap_or(ProgressStyle::default_bar()),
            );
            let started = Instant::now();
            let run = run_grid(&spec, threads, &|| bar.inc(1))?;
            let trials_s = started.elapsed().as_secs_f64();
            bar.finish_and_clear();
            let summary = out.join("summary.json");
            std::fs::write(&summary, serde_json::to_string_pretty(&run.entries)? + "\n")
                .with_context(|| format!("cannot write {}", summary.display()))?;
            let plotted = Instant::now();
            plot::grid_plot(&run, &out.join("grid.png"))?;
            plot::path_length_plot(&run, &out.join("path_length.png"))?;
            plot::min_distance_plot(&run, &out.join("min_distance.png"))?;
            print!("{}", format_table(&grid_stats(&run.entries)));
            println!(
                "{} trials in {:.2} s on {} threads (plots {:.2} s more) -> {}",
                run.entries.len(),
                trials_s,
                threads,
                plotted.elapsed().as_secs_f64(),
                out.display()
            );
        }
        Command::Crowd {
            scene,
            windows,
            preset,
            collision_radius,
            course,
            out,
        } => {
            let mut options = onav_sim::crowd::CrowdOptions::new(scene, windows);
            options.axis = match course.as_str() {
                "across" => onav_sim::crowd::CourseAxis::Across,
                "along" => onav_sim::crowd::CourseAxis::Along,
                other => anyhow::bail!("--course {other:?}: across or along"),
            };
            options.preset = preset;
            options.collision_radius_m = collision_radius;
            let started = Instant::now();
            let report = onav_sim::crowd::run_crowd(&options)?;
            let ran_s = started.elapsed().as_secs_f64();
            onav_sim::crowd::write_crowd(&report, &out)?;
            print!("{}", report.table());
            println!(
                "{} windows x 3 robots in {:.2} s -> {}",
                report.windows.len(),
                ran_s,
                out.display()
            );
        }
        Command::Bifurcation { preset, out } => {
            create(&out)?;
            let p = NavParams::preset(&preset)?;
            for (b, name) in [(0.0, "pitchfork_b0.png"), (0.5, "pitchfork_b0.5.png")] {
                plot::pitchfork_plot(p.d, p.alpha, b, &out.join(name))?;
            }
            println!(
                "u* = d/alpha = {} -> {}",
                p.critical_attention(),
                out.display()
            );
        }
    }
    Ok(())
}

fn live(config: &Path, emit: Option<Vec<String>>) -> Result<()> {
    use onav_sim::live::{run, Emit, LiveConfig};
    use std::io::Write;
    use std::sync::atomic::{AtomicBool, Ordering};
    use std::sync::Arc;
    let mut cfg = LiveConfig::load(config)?;
    match emit.as_deref() {
        None => {}
        Some([kind]) if kind == "bus" => cfg.emit = Emit::Bus,
        Some([kind, addr]) if kind == "vicon-udp" => {
            cfg.emit = Emit::ViconUdp;
            cfg.target = addr
                .parse()
                .with_context(|| format!("--emit vicon-udp: {addr:?} is not ADDR:PORT"))?;
        }
        Some(other) => {
            anyhow::bail!("--emit: expected `bus` or `vicon-udp ADDR:PORT`, got {other:?}")
        }
    }
    let stop = Arc::new(AtomicBool::new(false));
    {
        let stop = stop.clone();
        ctrlc::set_handler(move || stop.store(true, Ordering::SeqCst))
            .context("installing the signal handler")?;
    }
    let bus = onav_bus::ipc::Bus::open("onav-sim")?;
    let stats = run(&cfg, &bus, &stop, || {
        println!("READY");
        let _ = std::io::stdout().flush();
    })?;
    eprintln!(
        "onav-sim live: {} frames, {} commands, {} late frames, {} ticks without a fresh command, {} send errors",
        stats.frames, stats.commands, stats.late_frames, stats.command_timeouts, stats.send_errors
    );
    Ok(())
}
