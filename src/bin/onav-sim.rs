//! `onav-sim`: the virtual lab's command line (trial, grid, bifurcation, sweep, live, crowd); the work is in the `onav_sim` library.
//!
//! `onav-sim live CONFIG --check` only validates the `[sim]` table and its scenario: prints `ok` and
//! exits 0, or prints the refusal (naming the field) and exits 2; it opens no bus and no socket.

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use onav_nav::params::{NavConfig, NavParams};
use onav_sim::grid::{format_table, grid_stats, run_grid, GridSpec, HumanModel, Lean};
use onav_sim::plot;
use onav_sim::sweep::{run_sweep, Range, SweepSpec};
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
        #[command(flatten)]
        human: HumanArgs,
        /// A `[nav]` key over the preset, as TOML (`--set fov_deg=60 --set reset_without_focal=true`).
        #[arg(long = "set", value_name = "KEY=VALUE")]
        set: Vec<String>,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
    },
    /// One configuration of the grid over the human's bearing angle and onset: where the robot adapts,
    /// keeps its bias or collides (sweep.csv, sweep.md, sweep.png).
    Sweep {
        /// The law preset.
        #[arg(long, default_value = "deadlock")]
        preset: String,
        /// The configuration: robot bias and human prompt, e.g. LR.
        #[arg(long, default_value = "LR")]
        config: String,
        /// The bearing angles, degrees, FROM:TO:STEP.
        #[arg(long, default_value = "5:30:2.5")]
        bear_deg: String,
        /// The onsets, s, FROM:TO:STEP.
        #[arg(long, default_value = "0:1:0.1")]
        onset_s: String,
        /// The betas, degrees (default both of the paper's).
        #[arg(long)]
        beta_deg: Vec<f64>,
        /// Trials (seeds) per cell.
        #[arg(long, default_value_t = 5)]
        trials: usize,
        /// The first seed.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// The lane cap of the bearing, m.
        #[arg(long, default_value_t = 1.0)]
        lane_m: f64,
        /// A `[nav]` key over the preset, as TOML.
        #[arg(long = "set", value_name = "KEY=VALUE")]
        set: Vec<String>,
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
        /// Only validate the table (and its scenario): print `ok` (exit 0) or the refusal
        /// (exit 2); no bus, no socket.
        #[arg(long)]
        check: bool,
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

/// How the prompted human bears (the grid's human model).
#[derive(clap::Args)]
struct HumanArgs {
    /// The angle a prompted human bears off the course, degrees.
    #[arg(long, default_value_t = onav_world::scenario::DEFAULT_BEAR_DEG)]
    bear_deg: f64,
    /// Walking time before the bearing starts, s.
    #[arg(long, default_value_t = 0.0)]
    onset_s: f64,
    /// The lane cap of the bearing, m.
    #[arg(long, default_value_t = 1.0)]
    lane_m: f64,
}

impl HumanArgs {
    fn model(&self) -> HumanModel {
        HumanModel {
            bear_deg: self.bear_deg,
            onset_s: self.onset_s,
            lane_m: self.lane_m,
        }
    }
}

/// `--set KEY=VALUE` lines as a `[nav]` table.
fn nav_overrides(set: &[String]) -> Result<NavConfig> {
    let mut text = String::new();
    for kv in set {
        let (k, v) = kv
            .split_once('=')
            .with_context(|| format!("--set {kv:?}: expected KEY=VALUE"))?;
        text.push_str(&format!("{} = {}\n", k.trim(), v.trim()));
    }
    let nav: NavConfig = toml::from_str(&text).context("--set")?;
    Ok(nav)
}

fn create(dir: &Path) -> Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))
}

fn main() -> std::process::ExitCode {
    match main_inner() {
        Ok(code) => code,
        Err(e) => {
            eprintln!("Error: {e:?}");
            std::process::ExitCode::FAILURE
        }
    }
}

fn main_inner() -> Result<std::process::ExitCode> {
    let cli = Cli::parse();
    match cli.command {
        Command::Live {
            config,
            emit,
            check: true,
        } => {
            let checked = live_config(&config, emit)
                .and_then(|cfg| onav_sim::live::check(&cfg).map_err(anyhow::Error::from));
            return Ok(match checked {
                Ok(_) => {
                    println!("ok");
                    std::process::ExitCode::SUCCESS
                }
                Err(e) => {
                    eprintln!("onav-sim live: {e:#}");
                    std::process::ExitCode::from(2)
                }
            });
        }
        Command::Live { config, emit, .. } => {
            live(&config, emit)?;
            return Ok(std::process::ExitCode::SUCCESS);
        }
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
            human,
            set,
            out,
        } => {
            create(&out)?;
            let spec = GridSpec {
                human: human.model(),
                nav: nav_overrides(&set)?,
                ..GridSpec::new(&preset, trials, seed)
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
            println!("human model: {}", spec.human.describe());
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
        Command::Sweep {
            preset,
            config,
            bear_deg,
            onset_s,
            beta_deg,
            trials,
            seed,
            lane_m,
            set,
            threads,
            out,
        } => {
            create(&out)?;
            let lean = |c: Option<char>| c.and_then(|c| Lean::parse(&c.to_string()));
            let mut chars = config.chars();
            let (Some(robot_bias), Some(human), None) =
                (lean(chars.next()), lean(chars.next()), chars.next())
            else {
                anyhow::bail!(
                    "--config {config:?}: expected two of L, U, R (robot bias, human), e.g. LR"
                );
            };
            let range = |name: &str, text: &str| {
                Range::parse(text).with_context(|| {
                    format!("--{name} {text:?}: expected FROM:TO:STEP with TO >= FROM and STEP > 0")
                })
            };
            let spec = SweepSpec {
                grid: GridSpec {
                    human: HumanModel {
                        lane_m,
                        ..HumanModel::default()
                    },
                    nav: nav_overrides(&set)?,
                    ..GridSpec::new(&preset, trials, seed)
                },
                robot_bias,
                human,
                bear_deg: range("bear-deg", &bear_deg)?,
                onset_s: range("onset-s", &onset_s)?,
                betas_deg: beta_deg,
            };
            let started = Instant::now();
            let run = run_sweep(&spec, threads)?;
            let secs = started.elapsed().as_secs_f64();
            let mut md = run.markdown();
            md.push_str("Boundary (smallest angle from which every larger one adapts in >= 90 % of trials):\n\n");
            for (beta, onset, from) in run.boundary(0.9) {
                md.push_str(&format!(
                    "- beta {beta}°, onset {onset} s: {}\n",
                    from.map_or("none in the sweep".to_string(), |a| format!("from {a}°"))
                ));
            }
            for (name, text) in [("sweep.csv", run.csv()), ("sweep.md", md.clone())] {
                let path = out.join(name);
                std::fs::write(&path, text)
                    .with_context(|| format!("cannot write {}", path.display()))?;
            }
            plot::sweep_plot(&run, &out.join("sweep.png"))?;
            print!("{md}");
            println!(
                "{} trials in {secs:.2} s -> {}",
                run.cells.iter().map(|c| c.trials).sum::<usize>(),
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
    Ok(std::process::ExitCode::SUCCESS)
}

/// The `[sim]` table (and its scenario) with `--emit` over it, validated.
fn live_config(config: &Path, emit: Option<Vec<String>>) -> Result<onav_sim::live::LiveConfig> {
    use onav_sim::live::{Emit, LiveConfig};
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
    Ok(cfg)
}

fn live(config: &Path, emit: Option<Vec<String>>) -> Result<()> {
    use onav_sim::live::run;
    use std::io::Write;
    use std::sync::atomic::{AtomicBool, Ordering};
    use std::sync::Arc;
    let cfg = live_config(config, emit)?;
    let stop = Arc::new(AtomicBool::new(false));
    {
        let stop = stop.clone();
        ctrlc::set_handler(move || stop.store(true, Ordering::SeqCst))
            .context("installing the SIGINT/SIGTERM/SIGHUP handler")?;
    }
    let bus = onav_bus::ipc::Bus::open("onav-sim")?;
    let stats = run(&cfg, &bus, &stop, || {
        let mut out = std::io::stdout().lock();
        let _ = writeln!(out, "READY");
        let _ = out.flush();
    })?;
    // The launcher may be gone (its pipe closed): the stop is done, whatever this write does.
    let _ = writeln!(
        std::io::stderr(),
        "onav-sim live: {} frames, {} commands, {} late frames, {} ticks without a fresh command, {} send errors",
        stats.frames, stats.commands, stats.late_frames, stats.command_timeouts, stats.send_errors
    );
    Ok(())
}
