//! `onav-replay`: play, bench, resim and recover onav trial files (see the `onav_replay` docs).
//!
//! Exit codes: 0 success (resim: identical; a what-if written), 1 resim diverged, 2 an error (named on stderr),
//! 3 `play` found no loop to play into (no `onav-loop` ticking under the prefix within
//! `--wait-for-loop`; said on stderr, with what to start). `play --check` only validates the
//! flags (or the `--config-table`) and the source: `ok` and 0, or the refusal and 2; no bus.

use std::io::IsTerminal;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use anyhow::Context;
use clap::{Parser, Subcommand};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use onav_bus::ipc::Bus;
use onav_bus::monotonic_ns;
use onav_logger::read::channel_counts;
use onav_replay::bench::frame::{frame_table, run_frame_triggered, write_frame_outputs};
use onav_replay::bench::{
    compare_view, run_bench, summary_table, view_table, write_outputs, BenchOptions,
};
use onav_replay::play::{
    play, wait_for_loop, PlayOptions, PlayTable, Progress, DEFAULT_WAIT_FOR_LOOP_S,
};
use onav_replay::resim::{resim, Verdict};
use onav_replay::source::{open_source, survey, SourceKind};
use onav_replay::whatif::{whatif, write_whatif, WhatIfOptions};
use onav_rt::sched::{apply_rt_settings, sleep_until_ns, RtSettings};

#[derive(Parser)]
#[command(
    name = "onav-replay",
    version,
    about = "Replay, benchmark, re-simulate and recover onav trials"
)]
struct Cli {
    #[command(subcommand)]
    command: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Publish a trial's MocapFrames (or an ETH/UCY file's people, or a scenario's humans: those
    /// frames carry humans only, no robot body) on onav/mocap/frames at their recorded timing,
    /// once a loop is there to use them (exit 3 when none comes within --wait-for-loop).
    Play {
        /// TRIAL.mcap, PEOPLE.txt (ETH/UCY) or SCENARIO.toml (or --config-table).
        #[arg(required_unless_present = "config_table")]
        source: Option<PathBuf>,
        /// A stack config's [replay] table as its own file (file, speed, start, duration,
        /// loop, rate_hz, wait_for_loop_s; see onav_replay::play): what `onav run` starts.
        #[arg(
            long,
            conflicts_with_all = ["source", "speed", "start", "duration", "looped", "rate_hz", "wait_for_loop"]
        )]
        config_table: Option<PathBuf>,
        /// Playback speed (0 = as fast as possible).
        #[arg(long, default_value_t = 1.0)]
        speed: f64,
        /// Skip the first S seconds.
        #[arg(long, default_value_t = 0.0)]
        start: f64,
        /// Play S seconds.
        #[arg(long)]
        duration: Option<f64>,
        /// Start over at the end, until Ctrl-C.
        #[arg(long = "loop")]
        looped: bool,
        /// Frame rate for ETH/UCY files, Hz.
        #[arg(long, default_value_t = 100.0)]
        rate_hz: f64,
        /// Seconds between opening the publisher (READY) and the first frame, so subscribers
        /// connect first (iceoryx2 0.10 can lose what a new publisher sends before that).
        #[arg(long, default_value_t = 0.2)]
        lead_in: f64,
        /// Seconds to wait for an onav-loop ticking under the prefix before playing; none:
        /// a warning and exit 3. 0 plays without waiting (into a logger or Foxglove alone).
        #[arg(long, default_value_t = DEFAULT_WAIT_FOR_LOOP_S)]
        wait_for_loop: f64,
        /// Only validate the flags (or the table) and the source (it opens and is surveyed):
        /// print `ok` (exit 0) or the refusal (exit 2); no bus.
        #[arg(long)]
        check: bool,
    },
    /// Benchmark the loop's timing on a trial against the bare timer and cyclictest.
    Bench {
        /// The trial whose frames are played.
        trial: PathBuf,
        /// Where report.json, *.hgrm, latency.png and timeline.png go.
        #[arg(long)]
        out: PathBuf,
        /// Loop rate, Hz.
        #[arg(long, default_value_t = 1000.0)]
        rate_hz: f64,
        /// SCHED_FIFO priority for the loop, the baseline and cyclictest.
        #[arg(long)]
        fifo: Option<i32>,
        /// CPU to pin all three to.
        #[arg(long)]
        cpu: Option<usize>,
        /// mlockall for all three.
        #[arg(long)]
        mlockall: bool,
        /// Use the loop already running under ONAV_IOX_PREFIX instead of starting one.
        #[arg(long)]
        attach: bool,
        /// The onav-loop executable (default: next to this one).
        #[arg(long)]
        loop_exe: Option<PathBuf>,
        /// Play S seconds of the trial.
        #[arg(long)]
        duration: Option<f64>,
        /// Skip the trial's first S seconds.
        #[arg(long, default_value_t = 0.0)]
        start: f64,
        /// Playback speed.
        #[arg(long, default_value_t = 1.0)]
        speed: f64,
        /// Do not run cyclictest even when installed.
        #[arg(long)]
        no_cyclictest: bool,
        /// Play the trial over and over until --duration (a soak).
        #[arg(long = "loop")]
        looped: bool,
        /// Also run onav-logger, recording into OUT/trial/ (for a soak with the logger on).
        #[arg(long)]
        with_logger: bool,
        /// Compare the loop's timing with and without someone watching: --rounds rounds, each
        /// a run without and a run with onav-view (one client reading every channel) and onav
        /// top (in a pseudo-terminal), in alternating order; writes OUT/view-comparison.json
        /// and each run's report in OUT/round-N-{bare,view}/.
        #[arg(long)]
        with_view: bool,
        /// Rounds of --with-view.
        #[arg(long, default_value_t = 4)]
        rounds: usize,
        /// The loop's mode: periodic (wake-up lateness against the bare timer and
        /// cyclictest) or frame-triggered (frame publish to command publish against a bare
        /// iceoryx2 publisher and listener doing one wake-up; writes OUT/frame-triggered.json).
        #[arg(long, value_enum, default_value_t = BenchMode::Periodic)]
        mode: BenchMode,
        /// Interleave in N rounds of short windows (periodic: the loop, the bare timer and
        /// cyclictest, the loop stopped outside its own window; frame-triggered: the loop and
        /// the bare wake-up), so host noise lands on all alike; each ratio is also given per
        /// round with its 10-90 % interval. 0: one after another (periodic only).
        #[arg(long, default_value_t = 0)]
        windows: usize,
        /// Length of each window, s.
        #[arg(long, default_value_t = 1.0)]
        window_s: f64,
        /// Hold a PM QoS wake-up latency request (/dev/cpu_dma_latency, us) in the loop and the
        /// bench's baseline and bare threads, as cyclictest does (0: idle CPUs poll rather than
        /// halt). System-wide while held.
        #[arg(long, value_name = "US")]
        cpu_dma_latency: Option<u32>,
    },
    /// Recompute every logged tick from the frame it used and compare with the log, bit for bit.
    /// With --set: a what-if instead, the logged humans open loop and the robot closed loop
    /// through the Jackal model with the changed parameters; plots and metrics into --out.
    Resim {
        /// The trial file.
        trial: PathBuf,
        /// A [nav] or [safety] key and its value, e.g. beta_deg=30 (repeatable): a what-if.
        #[arg(long = "set", value_name = "KEY=VALUE")]
        set: Vec<String>,
        /// Where the what-if's whatif.png, trajectory.csv and metrics.json go.
        #[arg(long)]
        out: Option<PathBuf>,
        /// How long the what-if robot may drive on after the log ends, s.
        #[arg(long, default_value_t = 10.0)]
        extend: f64,
    },
    /// Rewrite a crashed trial file (no footer) into a finished one.
    Recover {
        /// The broken file.
        broken: PathBuf,
        /// The finished copy.
        #[arg(short, long)]
        output: PathBuf,
    },
}

/// The loop mode `onav-replay bench` measures.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
enum BenchMode {
    /// Its own timer: wake-up lateness.
    Periodic,
    /// A tick per frame: frame publish to command publish.
    FrameTriggered,
}

fn stop_flag() -> anyhow::Result<Arc<AtomicBool>> {
    let stop = Arc::new(AtomicBool::new(false));
    let flag = Arc::clone(&stop);
    ctrlc::set_handler(move || flag.store(true, Ordering::Relaxed))
        .context("installing the Ctrl-C handler")?;
    Ok(stop)
}

fn bar(len: u64, unit: &str) -> ProgressBar {
    let bar = ProgressBar::new(len);
    if std::io::stderr().is_terminal() {
        let style =
            ProgressStyle::with_template(&format!("{{bar:30}} {{pos}}/{{len}} {unit} {{msg}}"))
                .unwrap_or_else(|_| ProgressStyle::default_bar());
        bar.set_style(style);
    } else {
        bar.set_draw_target(ProgressDrawTarget::hidden());
    }
    bar
}

fn show(bar: &ProgressBar, p: &Progress) {
    if p.frames.is_multiple_of(16) {
        bar.set_position(p.frames);
        bar.set_message(format!(
            "t {:.1} s, {:.0} Hz, late {:.0} us (max {:.0} us){}",
            p.position_s,
            p.rate_hz,
            p.lateness_ns as f64 / 1e3,
            p.max_lateness_ns as f64 / 1e3,
            if p.loops > 0 {
                format!(", pass {}", p.loops + 1)
            } else {
                String::new()
            }
        ));
    }
}

fn run(cli: Cli) -> anyhow::Result<ExitCode> {
    match cli.command {
        Cmd::Play {
            source,
            config_table,
            speed,
            start,
            duration,
            looped,
            rate_hz,
            lead_in,
            wait_for_loop: wait_s,
            check,
        } => {
            let (source, options, rate_hz, wait) = match config_table {
                Some(path) => {
                    let table = PlayTable::load(&path)?;
                    let wait = table.wait_for_loop()?;
                    (table.file.clone(), table.options(), table.rate_hz, wait)
                }
                None => {
                    let options = PlayOptions {
                        speed,
                        start_s: start,
                        duration_s: duration,
                        looped,
                    };
                    let Ok(wait) = std::time::Duration::try_from_secs_f64(wait_s) else {
                        anyhow::bail!(
                            "--wait-for-loop must be zero or positive seconds, got {wait_s}"
                        );
                    };
                    // clap requires the source without --config-table.
                    (source.unwrap_or_default(), options, rate_hz, wait)
                }
            };
            let kind = SourceKind::of(&source)?;
            options.validate()?;
            if !(lead_in.is_finite() && lead_in >= 0.0) {
                anyhow::bail!("--lead-in must be zero or positive seconds, got {lead_in}");
            }
            let (frames, _) = survey(&source, rate_hz)?;
            if check {
                println!("ok");
                return Ok(ExitCode::SUCCESS);
            }
            let stop = stop_flag()?;
            let bus = Bus::open("onav-replay")?;
            let mut publisher = bus.mocap_publisher()?;
            println!(
                "playing {} ({kind:?}, {frames} frames) on {} under prefix {}",
                source.display(),
                publisher.service(),
                bus.prefix()
            );
            if kind != SourceKind::Mcap {
                println!("these frames carry humans only (no robot body)");
            }
            // Timer slack 1 ns (the default 50 us would be the player's own lateness).
            let _ = apply_rt_settings(&RtSettings::default());
            println!("READY");
            if !wait.is_zero() && !wait_for_loop(&bus, wait, &stop)? {
                if stop.load(Ordering::Relaxed) {
                    return Ok(ExitCode::SUCCESS);
                }
                eprintln!(
                    "onav-replay: warning: no onav-loop is ticking under iceoryx2 prefix {:?} \
                     (nothing on onav/control/timing within {:.1} s): the frames would go to \
                     no loop. Start one first (`onav-loop --config LOOP.toml` with the same \
                     ONAV_IOX_PREFIX, or `onav run STACK.toml` with a [replay] table), or pass \
                     --wait-for-loop 0 to play without one.",
                    bus.prefix(),
                    wait.as_secs_f64()
                );
                return Ok(ExitCode::from(3));
            }
            sleep_until_ns(monotonic_ns() + (lead_in * 1e9) as u64);
            let progress = bar(frames, "frames");
            let stats = play(
                || open_source(&source, rate_hz).map_err(|e| e.to_string()),
                &options,
                &stop,
                |frame| publisher.publish(frame).map(|_| ()),
                |p| show(&progress, p),
            )?;
            progress.finish_and_clear();
            let late = onav_replay::stats::Summary::of(&stats.lateness);
            println!(
                "played {} frames in {:.3} s ({} pass{}), publish lateness p50 {:.1} us p99 {:.1} us max {:.1} us{}",
                stats.frames,
                stats.elapsed_ns as f64 * 1e-9,
                stats.loops + u64::from(stats.stopped_early),
                if stats.loops + u64::from(stats.stopped_early) == 1 { "" } else { "es" },
                late.p50 as f64 / 1e3,
                late.p99 as f64 / 1e3,
                late.max as f64 / 1e3,
                if stats.interrupted { " (interrupted)" } else { "" }
            );
            if let Some(r) = &stats.recovery {
                println!("{r}");
            }
            Ok(ExitCode::SUCCESS)
        }
        Cmd::Bench {
            trial,
            out,
            rate_hz,
            fifo,
            cpu,
            mlockall,
            attach,
            loop_exe,
            duration,
            start,
            speed,
            no_cyclictest,
            looped,
            with_logger,
            with_view,
            rounds,
            mode,
            windows,
            window_s,
            cpu_dma_latency,
        } => {
            let mut options = BenchOptions::new(trial, out);
            options.rate_hz = rate_hz;
            options.fifo = fifo;
            options.cpu = cpu;
            options.mlockall = mlockall;
            options.attach = attach;
            options.loop_exe = loop_exe;
            options.duration_s = duration;
            options.start_s = start;
            options.speed = speed;
            options.cyclictest = !no_cyclictest;
            options.looped = looped;
            options.with_logger = with_logger;
            options.windows = windows;
            options.window_s = window_s;
            options.cpu_dma_latency_us = cpu_dma_latency;
            if !(window_s.is_finite() && window_s > 0.0) {
                anyhow::bail!("--window-s must be a positive number of seconds, got {window_s}");
            }
            let stop = stop_flag()?;
            if mode == BenchMode::FrameTriggered {
                if attach || with_view || with_logger || looped {
                    anyhow::bail!(
                        "--mode frame-triggered starts its own loop and times it alone: \
                         --attach, --with-view, --with-logger and --loop do not apply"
                    );
                }
                let run = run_frame_triggered(&options, &stop)?;
                write_frame_outputs(&run, &options.out)?;
                print!("{}", frame_table(&run.report));
                println!(
                    "wrote {}/frame-triggered.json, loop_latency.hgrm, bare_latency.hgrm",
                    options.out.display()
                );
                return Ok(ExitCode::SUCCESS);
            }
            let (frames, _) = survey(&options.trial, 100.0)?;
            let progress = bar(frames, "frames");
            if with_view {
                let comparison = compare_view(&options, rounds, &stop, |p| show(&progress, p))?;
                progress.finish_and_clear();
                let path = options.out.join("view-comparison.json");
                std::fs::write(&path, serde_json::to_vec_pretty(&comparison)?)
                    .with_context(|| format!("writing {}", path.display()))?;
                print!("{}", view_table(&comparison));
                println!("wrote {}", path.display());
                return Ok(ExitCode::SUCCESS);
            }
            // The files of the bench's own iceoryx2 prefix are gone when it returns.
            let run = run_bench(&options, &stop, |p| show(&progress, p))?;
            progress.finish_and_clear();
            write_outputs(&run, &options.out)?;
            println!("{}", run.recovery_line);
            print!("{}", summary_table(&run.report));
            println!(
                "wrote {}/report.json, *.hgrm, latency.png, timeline.png",
                options.out.display()
            );
            Ok(ExitCode::SUCCESS)
        }
        Cmd::Resim {
            trial,
            set,
            out,
            extend,
        } => {
            match (set.is_empty(), out) {
                (true, Some(_)) => anyhow::bail!(
                    "--out is for a what-if: give at least one --set KEY=VALUE (without --set, resim compares the log bit for bit and writes nothing)"
                ),
                (false, None) => anyhow::bail!("--set makes a what-if: give --out DIR for its plots and metrics"),
                (false, Some(out)) => {
                    let mut options = WhatIfOptions::new(set);
                    options.extend_s = extend;
                    let report = whatif(&trial, &options)?;
                    write_whatif(&report, &out)?;
                    print!("{}", report.table());
                    println!(
                        "what-if: {} logged ticks{} -> {}/whatif.png, trajectory.csv, metrics.json",
                        report.logged_ticks,
                        if report.extended_ticks > 0 {
                            format!(", {} more after the log's end", report.extended_ticks)
                        } else {
                            String::new()
                        },
                        out.display()
                    );
                    return Ok(ExitCode::SUCCESS);
                }
                (true, None) => {}
            }
            let report = resim(&trial)?;
            println!("{}", report.recovery);
            if report.cut_off > 0 {
                println!(
                    "{} ticks at the end cut off by the file's end (not compared)",
                    report.cut_off
                );
            }
            println!(
                "speed: {:.3} s of trial in {:.3} ms: {:.0}x real time (ticks alone: {:.3} ms, {:.0}x; the rest is reading the file)",
                report.trial_ns as f64 * 1e-9,
                report.wall_ns as f64 * 1e-6,
                report.speed_factor(),
                report.compute_ns as f64 * 1e-6,
                report.compute_factor()
            );
            match report.verdict {
                Verdict::Identical => {
                    println!("identical: {} ticks", report.ticks);
                    Ok(ExitCode::SUCCESS)
                }
                Verdict::Diverged(d) => {
                    println!("{d} (after {} identical ticks)", report.ticks);
                    Ok(ExitCode::FAILURE)
                }
            }
        }
        Cmd::Recover { broken, output } => {
            let (summary, recovery) = onav_replay::recover::recover(&broken, &output)?;
            println!("{recovery}");
            for (topic, n) in channel_counts(&summary.counts.map(|c| c.written)) {
                println!("saved {topic} {n}");
            }
            println!(
                "RECOVERED {} messages={}",
                summary.path.display(),
                recovery.messages()
            );
            Ok(ExitCode::SUCCESS)
        }
    }
}

fn main() -> ExitCode {
    match run(Cli::parse()) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("onav-replay: {e:#}");
            ExitCode::from(2)
        }
    }
}
