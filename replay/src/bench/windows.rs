//! Interleaved windows (`--windows N`): the loop, the bare timer and `cyclictest` take turns in
//! short windows over N rounds, so slow host noise lands on all three alike, and each ratio is
//! also given per round with its interval across rounds ([`Interval`]).
//!
//! The trial plays (looped) from the bench's main thread the whole time; a scheduler thread
//! runs the rounds. In each round, in an order that rotates from round to round: the loop's
//! window (the loop running; its ticks from [`RESUME_MARGIN`] after it was resumed to the
//! window's end are measured, so the tick that finds its deadlines passed after the stop is
//! not); the bare timer's window (the loop stopped with SIGSTOP, so nothing else of the bench
//! runs on its CPU; the baseline thread with the same real-time settings, `window_s / period`
//! wake-ups); cyclictest's window (the loop stopped; the same count). The loop is resumed with
//! SIGCONT after each stop and at the end whatever happens. Overruns and drops are counted
//! within the loop's windows only (the stops' missed deadlines are not the loop's).

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use hdrhistogram::Histogram;
use onav_bus::ipc::Publisher;
use onav_bus::{monotonic_ns, MocapFrame};
use onav_rt::sched::{sleep_until_ns, RtSettings};
use serde::Serialize;

use crate::play::{PlayStats, Progress};
use crate::stats::{ratio, Summary};

use super::machine::Interval;
use super::measure::{
    measure_baseline, play_trial, run_cyclictest, Baseline, Collector, LoopMeasures,
};
use super::options::BenchOptions;
use super::processes::BenchProcess;
use super::BenchError;

/// How long after SIGCONT the loop's window starts: the resumed loop's first tick (late by
/// the stop) and the stale frames it then finds fall before it.
pub const RESUME_MARGIN: Duration = Duration::from_millis(20);

/// One round's figures.
#[derive(Clone, Debug, Default, Serialize)]
pub struct Round {
    /// The round (0-based).
    pub round: usize,
    /// The order its windows ran in (`loop`, `baseline`, `cyclictest`).
    pub order: Vec<&'static str>,
    /// The loop's wake-up lateness in its window.
    pub lateness: Summary,
    /// The bare timer's in its window.
    pub baseline: Summary,
    /// cyclictest's in its window (absent when it did not run).
    pub cyclictest: Option<Summary>,
    /// Loop p99 / baseline p99, this round.
    pub ratio_p99: Option<f64>,
    /// Loop p99.9 / baseline p99.9, this round.
    pub ratio_p999: Option<f64>,
    /// Loop p99 / cyclictest p99, this round.
    pub cyclictest_ratio_p99: Option<f64>,
    /// Loop p99.9 / cyclictest p99.9, this round.
    pub cyclictest_ratio_p999: Option<f64>,
}

/// The rounds, and each ratio's interval across them.
#[derive(Clone, Debug, Default, Serialize)]
pub struct Windows {
    /// Length of each window, s.
    pub window_s: f64,
    /// Every round.
    pub rounds: Vec<Round>,
    /// Loop/baseline p99 across rounds.
    pub ratio_p99: Option<Interval>,
    /// Loop/baseline p99.9 across rounds.
    pub ratio_p999: Option<Interval>,
    /// Loop/cyclictest p99 across rounds.
    pub cyclictest_ratio_p99: Option<Interval>,
    /// Loop/cyclictest p99.9 across rounds.
    pub cyclictest_ratio_p999: Option<Interval>,
}

impl Windows {
    /// The intervals of the rounds' ratios.
    fn of(window_s: f64, rounds: Vec<Round>) -> Windows {
        let iv = |f: fn(&Round) -> Option<f64>| Interval::of(rounds.iter().map(f));
        Windows {
            window_s,
            ratio_p99: iv(|r| r.ratio_p99),
            ratio_p999: iv(|r| r.ratio_p999),
            cyclictest_ratio_p99: iv(|r| r.cyclictest_ratio_p99),
            cyclictest_ratio_p999: iv(|r| r.cyclictest_ratio_p999),
            rounds,
        }
    }
}

/// What the interleaved run measured.
pub(super) struct Interleaved {
    pub(super) stats: PlayStats,
    pub(super) player_cpu: Option<usize>,
    pub(super) measures: Option<LoopMeasures>,
    pub(super) baseline: Baseline,
    pub(super) cyclictest: (Option<Histogram<u64>>, Option<String>),
    pub(super) windows: Windows,
}

/// What the scheduler thread measured: the loop's windows (from, to), the baseline's and
/// cyclictest's windows, per round.
struct Scheduled {
    loop_windows: Vec<(u64, u64)>,
    baselines: Vec<Baseline>,
    cyclictests: Vec<(Option<Histogram<u64>>, Option<String>)>,
    orders: Vec<Vec<&'static str>>,
}

/// SIGCONTs the loop when dropped, whatever way the rounds end.
struct Resume<'a>(&'a mut BenchProcess);

impl Resume<'_> {
    fn stop(&mut self) -> Result<(), BenchError> {
        self.0
            .signal(libc::SIGSTOP)
            .map_err(|e| BenchError::Loop(e.to_string()))
    }
    fn resume(&mut self) -> Result<(), BenchError> {
        self.0
            .signal(libc::SIGCONT)
            .map_err(|e| BenchError::Loop(e.to_string()))
    }
}

impl Drop for Resume<'_> {
    fn drop(&mut self) {
        let _ = self.0.signal(libc::SIGCONT);
    }
}

/// The rounds (see the module doc), on the scheduler thread.
fn schedule(
    options: &BenchOptions,
    rt: &RtSettings,
    period_ns: u64,
    process: &mut BenchProcess,
    stop: &AtomicBool,
) -> Result<Scheduled, BenchError> {
    let window_ns = (options.window_s * 1e9) as u64;
    let samples = usize::try_from(window_ns / period_ns).unwrap_or(1).max(10);
    let mut loop_proc = Resume(process);
    let mut out = Scheduled {
        loop_windows: Vec::new(),
        baselines: Vec::new(),
        cyclictests: Vec::new(),
        orders: Vec::new(),
    };
    const ORDERS: [[&str; 3]; 3] = [
        ["loop", "baseline", "cyclictest"],
        ["baseline", "cyclictest", "loop"],
        ["cyclictest", "loop", "baseline"],
    ];
    for round in 0..options.windows {
        if stop.load(Ordering::Relaxed) {
            break;
        }
        let order = ORDERS[round % 3];
        for what in order {
            match what {
                "loop" => {
                    loop_proc.resume()?;
                    let from = monotonic_ns() + RESUME_MARGIN.as_nanos() as u64;
                    let to = from + window_ns;
                    sleep_until_ns(to);
                    out.loop_windows.push((from, to));
                }
                "baseline" => {
                    loop_proc.stop()?;
                    out.baselines
                        .push(measure_baseline(rt, period_ns, samples)?);
                }
                _ => {
                    loop_proc.stop()?;
                    let dir = options.out.join(format!("cyclictest-{round}"));
                    std::fs::create_dir_all(&dir).map_err(|error| BenchError::Write {
                        path: dir.clone(),
                        error,
                    })?;
                    out.cyclictests
                        .push(run_cyclictest(options, samples, period_ns, &dir));
                }
            }
        }
        out.orders.push(order.to_vec());
    }
    loop_proc.resume()?;
    Ok(out)
}

/// The interleaved run: the trial played looped from this thread while the scheduler runs the
/// rounds; then each round's figures and the windows' sums.
#[allow(clippy::too_many_arguments)]
pub(super) fn interleave(
    options: &BenchOptions,
    stop: &AtomicBool,
    publisher: &mut Publisher<MocapFrame>,
    collector: &mut Collector,
    progress: &mut impl FnMut(&Progress),
    process: &mut BenchProcess,
    rt: &RtSettings,
    period_ns: u64,
) -> Result<Interleaved, BenchError> {
    let mut play_options = options.clone();
    play_options.looped = true;
    play_options.duration_s = None;
    let player_stop = AtomicBool::new(false);
    let (scheduled, played) = std::thread::scope(|scope| {
        let scheduler = scope.spawn(|| {
            let done = schedule(options, rt, period_ns, process, stop);
            player_stop.store(true, Ordering::Relaxed);
            done
        });
        // The user's Ctrl-C reaches the scheduler through `stop`; the player stops when the
        // scheduler is done.
        let played = play_trial(&play_options, &player_stop, publisher, collector, progress);
        let scheduled = scheduler
            .join()
            .unwrap_or_else(|_| Err(BenchError::Loop("the window scheduler panicked".into())));
        (scheduled, played)
    });
    let scheduled = scheduled?;
    let (stats, player_cpu) = played?;
    // The last window's ticks.
    let end = scheduled.loop_windows.last().map_or(0, |w| w.1);
    super::measure::settle(collector, period_ns, end)?;
    collector.drain()?;

    let mut rounds = Vec::new();
    let mut measures: Option<LoopMeasures> = None;
    let mut baseline: Option<Baseline> = None;
    let mut cyclictest: Option<Histogram<u64>> = None;
    let mut cyclictest_note = None;
    let windows = scheduled
        .loop_windows
        .iter()
        .zip(scheduled.baselines)
        .zip(scheduled.cyclictests)
        .zip(scheduled.orders);
    for (round, (((&(from, to), base), (ct, note)), order)) in windows.enumerate() {
        let Some(m) = LoopMeasures::of(&collector.ticks, from, to, period_ns) else {
            continue;
        };
        let lat = Summary::of(&m.lateness);
        let base_s = Summary::of(&base.lateness);
        let ct_s = ct.as_ref().map(Summary::of);
        rounds.push(Round {
            round,
            order,
            lateness: lat,
            baseline: base_s,
            cyclictest: ct_s,
            ratio_p99: ratio(lat.p99, base_s.p99),
            ratio_p999: ratio(lat.p999, base_s.p999),
            cyclictest_ratio_p99: ct_s.and_then(|c| ratio(lat.p99, c.p99)),
            cyclictest_ratio_p999: ct_s.and_then(|c| ratio(lat.p999, c.p999)),
        });
        match &mut measures {
            Some(all) => all.merge(m),
            None => measures = Some(m),
        }
        match &mut baseline {
            Some(all) => all.merge(base),
            None => baseline = Some(base),
        }
        match (&mut cyclictest, ct) {
            (Some(all), Some(h)) => {
                let _ = all.add(&h);
            }
            (None, Some(h)) => cyclictest = Some(h),
            (_, None) => cyclictest_note = note,
        }
    }
    let baseline = baseline.ok_or_else(|| BenchError::NoTicks("no round completed".into()))?;
    Ok(Interleaved {
        stats,
        player_cpu,
        measures,
        baseline,
        cyclictest: (cyclictest, cyclictest_note),
        windows: Windows::of(options.window_s, rounds),
    })
}
