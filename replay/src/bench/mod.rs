//! The loop timing benchmark (`onav-replay bench`): a real `onav-loop` process fed a logged
//! trial's frames at their recorded timing, measured from its TickTiming, against the bare
//! timer (same timer, same settings, no work) and `cyclictest`, in one invocation.
//!
//! 1. The loop: `onav-loop` next to this executable (or `--loop-exe`), with the trial's
//!    attached config's `[loop]` table, `rate_hz` overridden (`period_s` and
//!    `stop_after_arrival_s` dropped, so the loop runs until the bench stops it) and `[rt]`
//!    from `--fifo`, `--cpu`, `--mlockall`; under a unique iceoryx2 prefix. Or `--attach`: a
//!    loop already running under `ONAV_IOX_PREFIX` (its settings are then not known here).
//! 2. Warm-up: the first frame is published every period until the loop has used one (a
//!    bounded wait), so no measured frame is lost to iceoryx2's connection race.
//! 3. The trial's frames are played ([`crate::play`]), and the loop's DriveCommand and
//!    TickTiming drained after each frame. Measured, over the ticks from the play's start:
//!    - `hop`: `input_received_ns - input_published_ns`, at each tick that took a new frame
//!      (publish to the loop's receive: in periodic mode this includes waiting for the tick);
//!    - `input_to_command`: `publish_ns - input_published_ns`, at the same ticks;
//!    - `lateness`: `wake_ns - deadline_ns`, every tick;
//!    - `period_error`: `|(wake_k - wake_{k-1}) - period|` of successive ticks;
//!    - `compute`: `compute_done_ns - input_received_ns`, every tick;
//!    - `overruns` (the loop's count over the window) and `drops` (seq gaps on the command and
//!      timing subscribers, and the loop's own `input_gaps` over the window).
//! 4. The baseline: [`onav_rt::sched::baseline`] in a thread with the same
//!    [`RtSettings`](onav_rt::sched::RtSettings) applied by
//!    [`apply_rt_settings`](onav_rt::sched::apply_rt_settings), as many wake-ups as loop ticks measured.
//! 5. `cyclictest` when installed, with the same priority, CPU, mlockall, interval and count.
//!
//! `--loop` plays the trial over and over until `--duration` (a soak), and `--with-logger` also
//! starts `onav-logger` on the same prefix, recording into `DIR/trial/` with `DIR/stack.toml`
//! (the run's `[loop]` table) attached, so the loop's timing is measured with the logger on, as
//! in the lab, and the benchmark's own log can be re-simulated (`onav-replay resim`).
//!
//! `jitter_ratio_p99` and `jitter_ratio_p999` are the loop's lateness percentiles over the
//! baseline's: benchmark figures, never test assertions.
//!
//! The modules: [`options`] (what to run), `processes` (the loop and the logger, on
//! `onav_proc`), `measure` (draining, warm-up, play, the measures, baseline, cyclictest),
//! [`report`] (`report.json`, `.hgrm` files, plots, the stdout table); [`run_bench`] puts them
//! in order.

use std::path::PathBuf;
use std::sync::atomic::AtomicBool;

use onav_bus::ipc::{run_prefix, Bus, BusError, Publisher};
use onav_bus::prefix::OwnedPrefix;
use onav_bus::{monotonic_ns, MocapFrame};

use crate::loop_config::{loop_config_of, LoopConfigError};
use crate::play::{PlayStats, Progress};
use onav_logger::TrialHead;

mod measure;
pub mod options;
mod processes;
pub mod report;

pub use options::{bench_loop_table, default_loop_exe, BenchOptions};
use report::Measured;
pub use report::{summary_table, write_outputs, BenchReport, BenchRun, Drops, Settings};

use measure::{
    measure_baseline, play_trial, run_cyclictest, settle, warm_up, Collector, LoopMeasures,
};
use processes::{start_logger, start_loop};

/// The benchmark failed.
#[derive(Debug, thiserror::Error)]
pub enum BenchError {
    /// The trial's head (config) is unusable.
    #[error(transparent)]
    Head(#[from] LoopConfigError),
    /// The rate is refused by the loop's config rules, or another loop setting is.
    #[error("the benchmark's loop config: {0}")]
    Config(String),
    /// A file of the report could not be written.
    #[error("cannot write {path}: {error}")]
    Write {
        /// The file.
        path: PathBuf,
        /// The OS error.
        error: std::io::Error,
    },
    /// The loop did not use the frames it was given.
    #[error("onav-loop: {0}")]
    Loop(String),
    /// A process of the bench (the loop, the logger) could not be started.
    #[error(transparent)]
    Spawn(#[from] onav_proc::SpawnError),
    /// A process of the bench did not get ready (it is killed).
    #[error("{error}; its stdout: {stdout:?}")]
    NotReady {
        /// What went wrong.
        error: onav_proc::ReadyError,
        /// What it printed on stdout.
        stdout: Vec<String>,
    },
    /// The bus failed.
    #[error(transparent)]
    Bus(#[from] BusError),
    /// Playing failed.
    #[error("play: {0}")]
    Play(String),
    /// The loop produced no tick while the trial played.
    #[error("no TickTiming from the loop while the trial played (is a loop running under prefix {0:?}?)")]
    NoTicks(String),
    /// A plot failed.
    #[error(transparent)]
    Plot(#[from] crate::plot::PlotError),
    /// The baseline thread failed.
    #[error("baseline: {0}")]
    Baseline(String),
}

/// Runs the benchmark (see the module docs); `progress` sees the playback.
pub fn run_bench(
    options: &BenchOptions,
    stop: &AtomicBool,
    mut progress: impl FnMut(&Progress),
) -> Result<BenchRun, BenchError> {
    std::fs::create_dir_all(&options.out).map_err(|error| BenchError::Write {
        path: options.out.clone(),
        error,
    })?;
    let head = TrialHead::read(&options.trial).map_err(LoopConfigError::from)?;
    let table = bench_loop_table(&head, options)?;
    let config = loop_config_of(&table).map_err(|e| BenchError::Config(e.to_string()))?;
    let period_ns = config.period_ns();
    let rt = options.rt();

    // The processes: the logger first (it records the loop from its first tick), then the loop.
    let own_prefix = format!("onavbench{}_", std::process::id());
    // Declared before the ports and processes, so dropped after them: whatever way this
    // returns, the files of the bench's own prefix go.
    let _own_files = (!options.attach).then(|| OwnedPrefix::new(own_prefix.clone()));
    let logger = if options.with_logger && !options.attach {
        Some(start_logger(options, &table, &own_prefix)?)
    } else {
        None
    };
    let (prefix, process) = if options.attach {
        (run_prefix(), None)
    } else {
        let p = start_loop(options, &table, &own_prefix)?;
        (own_prefix, Some(p))
    };
    let bus = Bus::open_with_prefix("onav-replay-bench", &prefix)?;
    let mut publisher: Publisher<MocapFrame> = bus.mocap_publisher()?;
    let mut collector = Collector::open(&bus)?;

    warm_up(options, &mut publisher, &mut collector, period_ns, &prefix)?;
    let (stats, player_cpu): (PlayStats, Option<usize>) =
        play_trial(options, stop, &mut publisher, &mut collector, &mut progress)?;
    let play_end = monotonic_ns();
    // The ticks up to the end of the play, then stop what we started.
    settle(&mut collector, period_ns, play_end)?;
    let rt_line = process.as_ref().and_then(|p| p.rt_line.clone());
    if let Some(p) = process {
        p.stop(options.timeout);
    }
    let logger_ran = logger.is_some();
    if let Some(l) = logger {
        l.stop(options.timeout);
    }
    collector.drain()?;

    let Some(measures) = LoopMeasures::of(&collector.ticks, stats.started_ns, play_end, period_ns)
    else {
        return Err(BenchError::NoTicks(prefix));
    };
    let samples = usize::try_from(measures.ticks)
        .unwrap_or(usize::MAX)
        .max(100);
    let baseline = measure_baseline(&rt, period_ns, samples)?;
    let cyclictest = run_cyclictest(options, samples, period_ns, &options.out);
    let measured = Measured {
        period_ns,
        stats,
        player_cpu,
        measures,
        baseline,
        cyclictest,
        bus_gaps: (collector.cmds.gaps(), collector.timings.gaps()),
        rt_line,
        with_logger: logger_ran,
    };
    Ok(measured.into_run(options, (!options.attach).then_some(prefix)))
}
