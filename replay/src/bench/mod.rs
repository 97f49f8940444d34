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
//! `--with-view` also starts `onav-view` (any free port) with one client reading every
//! channel ([`onav_view::client`]) and `onav top` in a pseudo-terminal, so the loop's timing is
//! measured with someone watching; [`compare_view`] runs rounds with and without them,
//! interleaved, and reports the jitter ratio of each condition and its spread.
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

pub mod frame;
pub mod machine;
mod measure;
pub mod options;
mod processes;
pub mod report;
pub mod windows;

pub use options::{bench_loop_table, default_loop_exe, BenchOptions};
use report::Measured;
pub use report::{summary_table, write_outputs, BenchReport, BenchRun, Drops, Settings};

use machine::Machine;
use measure::{
    measure_baseline, play_trial, run_cyclictest, settle, warm_up, Collector, LoopMeasures,
};
use processes::{start_logger, start_loop, start_watchers};
use windows::interleave;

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
    let watchers = if options.with_view && !options.attach {
        Some(start_watchers(options, &own_prefix)?)
    } else {
        None
    };
    let machine = Machine::read();
    let (prefix, mut process) = if options.attach {
        (run_prefix(), None)
    } else {
        let p = start_loop(options, &table, &own_prefix)?;
        (own_prefix, Some(p))
    };
    let bus = Bus::open_with_prefix("onav-replay-bench", &prefix)?;
    let mut publisher: Publisher<MocapFrame> = bus.mocap_publisher()?;
    let mut collector = Collector::open(&bus)?;

    warm_up(options, &mut publisher, &mut collector, period_ns, &prefix)?;
    if options.windows > 0 {
        let Some(loop_process) = process.as_mut() else {
            return Err(BenchError::Config(
                "--windows stops and resumes the loop: it needs the bench's own (not --attach)"
                    .into(),
            ));
        };
        let done = interleave(
            options,
            stop,
            &mut publisher,
            &mut collector,
            &mut progress,
            loop_process,
            &rt,
            period_ns,
        )?;
        let (rt_line, logger_ran, view_client) =
            stop_started(process, logger, watchers, options.timeout);
        collector.drain()?;
        let Some(measures) = done.measures else {
            return Err(BenchError::NoTicks(prefix));
        };
        let measured = Measured {
            period_ns,
            stats: done.stats,
            player_cpu: done.player_cpu,
            measures,
            baseline: done.baseline,
            cyclictest: done.cyclictest,
            bus_gaps: (collector.cmds.gaps(), collector.timings.gaps()),
            rt_line,
            with_logger: logger_ran,
            view_client,
            machine,
            windows: Some(done.windows),
        };
        return Ok(measured.into_run(options, Some(prefix)));
    }
    let (stats, player_cpu): (PlayStats, Option<usize>) =
        play_trial(options, stop, &mut publisher, &mut collector, &mut progress)?;
    let play_end = monotonic_ns();
    // The ticks up to the end of the play, then stop what we started.
    settle(&mut collector, period_ns, play_end)?;
    let (rt_line, logger_ran, view_client) =
        stop_started(process, logger, watchers, options.timeout);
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
        view_client,
        machine,
        windows: None,
    };
    Ok(measured.into_run(options, (!options.attach).then_some(prefix)))
}

/// Stops what the bench started, in the stack's order: the loop (its `rt:` line kept), the
/// watchers (what their client received), the logger last. Returns the loop's `rt:` line,
/// whether a logger ran, and the watchers' client report.
fn stop_started(
    process: Option<processes::BenchProcess>,
    logger: Option<processes::BenchProcess>,
    watchers: Option<processes::Watchers>,
    timeout: std::time::Duration,
) -> (
    Option<String>,
    bool,
    Option<Result<onav_view::client::Received, String>>,
) {
    let rt_line = process.as_ref().and_then(|p| p.rt_line.clone());
    if let Some(p) = process {
        p.stop(timeout);
    }
    let logger_ran = logger.is_some();
    let view_client = watchers.map(|w| w.stop(timeout));
    if let Some(l) = logger {
        l.stop(timeout);
    }
    (rt_line, logger_ran, view_client)
}

/// One round of [`compare_view`]: the loop's jitter ratio (lateness over the bare timer's, p99
/// and p99.9) without and with the watchers, measured back to back.
#[derive(Clone, Debug, serde::Serialize)]
pub struct ViewRound {
    /// The round (0-based); even rounds run without the watchers first, odd ones with.
    pub round: usize,
    /// p99 jitter ratio without the watchers.
    pub without_p99: Option<f64>,
    /// p99 jitter ratio with them.
    pub with_p99: Option<f64>,
    /// p99.9 jitter ratio without.
    pub without_p999: Option<f64>,
    /// p99.9 jitter ratio with.
    pub with_p999: Option<f64>,
    /// The loop's overruns without / with.
    pub overruns: (u64, u64),
    /// Messages the viewer's client received (with), all topics.
    pub client_messages: u64,
}

/// The spread of one condition over the rounds.
#[derive(Clone, Copy, Debug, Default, serde::Serialize)]
pub struct Spread {
    /// Median.
    pub median: f64,
    /// Smallest.
    pub min: f64,
    /// Largest.
    pub max: f64,
}

impl Spread {
    fn of(values: impl Iterator<Item = Option<f64>>) -> Option<Spread> {
        let mut v: Vec<f64> = values.flatten().filter(|x| x.is_finite()).collect();
        if v.is_empty() {
            return None;
        }
        v.sort_by(f64::total_cmp);
        let n = v.len();
        let median = if n % 2 == 1 {
            v[n / 2]
        } else {
            (v[n / 2 - 1] + v[n / 2]) / 2.0
        };
        Some(Spread {
            median,
            min: v[0],
            max: v[n - 1],
        })
    }
}

/// `DIR/view-comparison.json`: every round, and each condition's spread.
#[derive(Clone, Debug, serde::Serialize)]
pub struct ViewComparison {
    /// Every round.
    pub rounds: Vec<ViewRound>,
    /// p99 jitter ratio without the watchers, over the rounds.
    pub without_p99: Option<Spread>,
    /// p99 jitter ratio with them.
    pub with_p99: Option<Spread>,
    /// p99.9 without.
    pub without_p999: Option<Spread>,
    /// p99.9 with.
    pub with_p999: Option<Spread>,
    /// Median p99 ratio with / median without (the figure the issue bounds at 1.1).
    pub with_over_without_p99: Option<f64>,
    /// The same at p99.9.
    pub with_over_without_p999: Option<f64>,
}

/// The loop's timing with and without someone watching (`--with-view`): `rounds` rounds, each
/// one run without the watchers and one with them ([`BenchOptions::with_view`]), in
/// alternating order so a drift of the machine's load falls on both; each run's report goes to
/// `DIR/round-N-{bare,view}/`.
pub fn compare_view(
    options: &BenchOptions,
    rounds: usize,
    stop: &AtomicBool,
    mut progress: impl FnMut(&Progress),
) -> Result<ViewComparison, BenchError> {
    use std::sync::atomic::Ordering;
    let mut out = Vec::new();
    for round in 0..rounds.max(1) {
        if stop.load(Ordering::Relaxed) {
            break;
        }
        let order = if round % 2 == 0 {
            [false, true]
        } else {
            [true, false]
        };
        let mut runs: [Option<BenchReport>; 2] = [None, None];
        for with in order {
            let mut o = options.clone();
            o.with_view = with;
            o.out = options.out.join(format!(
                "round-{round}-{}",
                if with { "view" } else { "bare" }
            ));
            let run = run_bench(&o, stop, &mut progress)?;
            write_outputs(&run, &o.out)?;
            runs[usize::from(with)] = Some(run.report);
        }
        let [Some(bare), Some(view)] = runs else {
            break;
        };
        let client_messages = match &view.view_client {
            Some(Ok(m)) => m.values().sum(),
            _ => 0,
        };
        out.push(ViewRound {
            round,
            without_p99: bare.jitter_ratio_p99,
            with_p99: view.jitter_ratio_p99,
            without_p999: bare.jitter_ratio_p999,
            with_p999: view.jitter_ratio_p999,
            overruns: (bare.overruns, view.overruns),
            client_messages,
        });
    }
    let spread = |f: fn(&ViewRound) -> Option<f64>| Spread::of(out.iter().map(f));
    let (wo99, wi99) = (spread(|r| r.without_p99), spread(|r| r.with_p99));
    let (wo999, wi999) = (spread(|r| r.without_p999), spread(|r| r.with_p999));
    let over = |a: Option<Spread>, b: Option<Spread>| Some(b?.median / a?.median);
    Ok(ViewComparison {
        with_over_without_p99: over(wo99, wi99),
        with_over_without_p999: over(wo999, wi999),
        without_p99: wo99,
        with_p99: wi99,
        without_p999: wo999,
        with_p999: wi999,
        rounds: out,
    })
}

/// The comparison as a table for stdout.
pub fn view_table(c: &ViewComparison) -> String {
    let f = |v: Option<f64>| v.map_or("-".to_owned(), |v| format!("{v:.2}"));
    let mut s = String::from(
        "round | p99 ratio bare | p99 ratio view | p99.9 bare | p99.9 view | overruns bare/view | client msgs\n",
    );
    for r in &c.rounds {
        s += &format!(
            "{} | {} | {} | {} | {} | {}/{} | {}\n",
            r.round,
            f(r.without_p99),
            f(r.with_p99),
            f(r.without_p999),
            f(r.with_p999),
            r.overruns.0,
            r.overruns.1,
            r.client_messages
        );
    }
    let sp = |s: Option<Spread>| {
        s.map_or("-".to_owned(), |s| {
            format!("{:.2} (min {:.2}, max {:.2})", s.median, s.min, s.max)
        })
    };
    s += &format!(
        "p99 jitter ratio: bare {}, view {}; view/bare {}\n",
        sp(c.without_p99),
        sp(c.with_p99),
        f(c.with_over_without_p99)
    );
    s += &format!(
        "p99.9 jitter ratio: bare {}, view {}; view/bare {}\n",
        sp(c.without_p999),
        sp(c.with_p999),
        f(c.with_over_without_p999)
    );
    s
}
