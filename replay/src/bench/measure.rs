//! What the bench measures: the loop's outputs drained while the trial plays ([`Collector`]),
//! the warm-up, the play itself, the measures over the window of ticks ([`LoopMeasures`]), the
//! bare-timer baseline and `cyclictest`.

use std::path::Path;
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};

use hdrhistogram::Histogram;
use onav_bus::ipc::{BusError, Publisher, Subscriber};
use onav_bus::{monotonic_ns, DriveCommand, MocapFrame, TickTiming};
use onav_rt::sched::{allowed_cpus, apply_rt_settings, baseline, RtReport, RtSettings};

use crate::cyclictest::{self, CyclictestRun};
use crate::play::{ns_histogram, play, PlayOptions, PlayStats, Progress};
use crate::source::{FrameSource, McapFrames};

use super::options::BenchOptions;
use super::BenchError;

/// The loop's outputs as the bench drains them.
pub(super) struct Collector {
    pub(super) cmds: Subscriber<DriveCommand>,
    pub(super) timings: Subscriber<TickTiming>,
    pub(super) ticks: Vec<TickTiming>,
    used_input: bool,
}

impl Collector {
    /// Subscribes to the loop's commands and timing, and looks once so the loop's publishers
    /// are connected (iceoryx2 0.10: see onav_bus::ipc).
    pub(super) fn open(bus: &onav_bus::Bus) -> Result<Collector, BusError> {
        let collector = Collector {
            cmds: bus.cmd_subscriber()?,
            timings: bus.timing_subscriber()?,
            ticks: Vec::new(),
            used_input: false,
        };
        collector.cmds.has_samples()?;
        collector.timings.has_samples()?;
        Ok(collector)
    }

    /// Takes everything pending: the timing records kept, whether a command used a frame.
    pub(super) fn drain(&mut self) -> Result<(), BusError> {
        while let Some(c) = self.cmds.try_recv()? {
            self.used_input |= c.input_seq != u64::MAX;
        }
        while let Some(t) = self.timings.try_recv()? {
            self.ticks.push(t);
        }
        Ok(())
    }
}

/// Warm-up: the trial's first frame, every period, until the loop has used one (bounded by
/// the options' timeout); the ticks so far are then forgotten.
pub(super) fn warm_up(
    options: &BenchOptions,
    publisher: &mut Publisher<MocapFrame>,
    collector: &mut Collector,
    period_ns: u64,
    prefix: &str,
) -> Result<(), BenchError> {
    let first = McapFrames::open(&options.trial)
        .map_err(|e| BenchError::Play(e.to_string()))?
        .next()
        .ok_or_else(|| BenchError::Play("the trial holds no mocap frame".into()))?;
    let warm_deadline = Instant::now() + options.timeout;
    while !collector.used_input {
        let mut frame = first.frame;
        frame.receive_time_ns = monotonic_ns();
        publisher.publish(&mut frame)?;
        collector.cmds.wait(Duration::from_nanos(period_ns * 2))?;
        collector.drain()?;
        if Instant::now() > warm_deadline {
            return Err(BenchError::Loop(format!(
                "the loop used no frame within {:?} (prefix {prefix:?})",
                options.timeout
            )));
        }
    }
    collector.drain()?;
    collector.ticks.clear();
    Ok(())
}

/// The CPU the player takes, off the loop's (`--cpu`): the next one this process may run on.
pub(super) fn player_cpu_for(loop_cpu: usize) -> Option<usize> {
    let allowed = allowed_cpus().ok()?;
    allowed
        .iter()
        .copied()
        .find(|&c| c > loop_cpu)
        .or_else(|| allowed.first().copied())
        .filter(|&c| c != loop_cpu)
}

/// Plays the trial (ingest's role) from this thread, draining the loop's outputs after each
/// frame; returns the play's figures and the CPU the player was pinned to.
pub(super) fn play_trial(
    options: &BenchOptions,
    stop: &AtomicBool,
    publisher: &mut Publisher<MocapFrame>,
    collector: &mut Collector,
    progress: &mut impl FnMut(&Progress),
) -> Result<(PlayStats, Option<usize>), BenchError> {
    // The player stays off the loop's CPU, so it never preempts the loop there; timer slack
    // 1 ns for it too (the default 50 us would be its own lateness).
    let wanted = options.cpu.and_then(player_cpu_for);
    let report = apply_rt_settings(&RtSettings {
        cpu: wanted,
        ..RtSettings::default()
    });
    let player_cpu = wanted.filter(|_| report.affinity.applied());
    let play_options = PlayOptions {
        speed: options.speed,
        start_s: options.start_s,
        duration_s: options.duration_s,
        looped: options.looped,
    };
    let trial = options.trial.clone();
    let mut drain_error = None;
    let stats = play(
        || {
            McapFrames::open(&trial)
                .map(|s| Box::new(s) as Box<dyn FrameSource>)
                .map_err(|e| e.to_string())
        },
        &play_options,
        stop,
        |frame| {
            publisher.publish(frame)?;
            if let Err(e) = collector.drain() {
                drain_error.get_or_insert(e);
            }
            Ok::<(), BusError>(())
        },
        progress,
    )
    .map_err(|e| BenchError::Play(e.to_string()))?;
    if let Some(e) = drain_error {
        return Err(e.into());
    }
    Ok((stats, player_cpu))
}

/// Drains until the loop's ticks reach `play_end` (bounded by 20 periods).
pub(super) fn settle(
    collector: &mut Collector,
    period_ns: u64,
    play_end: u64,
) -> Result<(), BenchError> {
    let settle = Instant::now() + Duration::from_nanos(period_ns * 20);
    while Instant::now() < settle
        && collector
            .ticks
            .last()
            .is_none_or(|t| t.deadline_ns < play_end)
    {
        collector
            .timings
            .wait(Duration::from_nanos(period_ns * 2))?;
        collector.drain()?;
    }
    Ok(())
}

/// The loop's measures over the window of ticks (see the module docs of `bench`).
pub(super) struct LoopMeasures {
    pub(super) hop: Histogram<u64>,
    pub(super) input_to_command: Histogram<u64>,
    pub(super) lateness: Histogram<u64>,
    pub(super) period_error: Histogram<u64>,
    pub(super) compute: Histogram<u64>,
    /// `(s since the window's first deadline, lateness ns)` of each tick.
    pub(super) timeline: Vec<(f64, f64)>,
    /// The window's first and last tick.
    pub(super) first: TickTiming,
    pub(super) last: TickTiming,
    /// Ticks in the window.
    pub(super) ticks: u64,
    /// Deadlines the loop missed within the window (of windows, summed).
    pub(super) overruns: u64,
    /// Frames the loop's subscriber lost within the window (of windows, summed).
    pub(super) input_gaps: u64,
}

impl LoopMeasures {
    /// The measures of the ticks whose deadline falls in `from_ns..=to_ns` (frames published
    /// from `from_ns` count as fresh); `None` when no tick does.
    pub(super) fn of(
        ticks: &[TickTiming],
        from_ns: u64,
        to_ns: u64,
        period_ns: u64,
    ) -> Option<LoopMeasures> {
        let window: Vec<TickTiming> = ticks
            .iter()
            .copied()
            .filter(|t| t.deadline_ns >= from_ns && t.deadline_ns <= to_ns)
            .collect();
        let (first, last) = (*window.first()?, *window.last()?);
        let mut m = LoopMeasures {
            hop: ns_histogram(),
            input_to_command: ns_histogram(),
            lateness: ns_histogram(),
            period_error: ns_histogram(),
            compute: ns_histogram(),
            timeline: Vec::with_capacity(window.len()),
            first,
            last,
            ticks: window.len() as u64,
            overruns: last.overruns.saturating_sub(first.overruns),
            input_gaps: last.input_gaps.saturating_sub(first.input_gaps),
        };
        let t0 = first.deadline_ns;
        let mut prev: Option<TickTiming> = None;
        for t in &window {
            let late = t.wake_ns.saturating_sub(t.deadline_ns);
            let _ = m.lateness.record(late.max(1));
            m.timeline
                .push(((t.deadline_ns - t0) as f64 * 1e-9, late as f64));
            let _ = m
                .compute
                .record(t.compute_done_ns.saturating_sub(t.input_received_ns).max(1));
            let fresh = t.input_published_ns != 0
                && t.input_published_ns >= from_ns
                && prev.is_none_or(|p| p.input_published_ns != t.input_published_ns);
            if fresh {
                let _ = m.hop.record(
                    t.input_received_ns
                        .saturating_sub(t.input_published_ns)
                        .max(1),
                );
                let _ = m
                    .input_to_command
                    .record(t.publish_ns.saturating_sub(t.input_published_ns).max(1));
            }
            if let Some(p) = prev.filter(|p| p.tick + 1 == t.tick) {
                let interval = t.wake_ns.saturating_sub(p.wake_ns);
                let _ = m.period_error.record(interval.abs_diff(period_ns).max(1));
            }
            prev = Some(*t);
        }
        Some(m)
    }
}

impl LoopMeasures {
    /// Adds another window's measures to these (histograms summed, timelines joined, counts
    /// summed; `last` becomes the other's).
    pub(super) fn merge(&mut self, other: LoopMeasures) {
        let _ = self.hop.add(&other.hop);
        let _ = self.input_to_command.add(&other.input_to_command);
        let _ = self.lateness.add(&other.lateness);
        let _ = self.period_error.add(&other.period_error);
        let _ = self.compute.add(&other.compute);
        let t0 = self.first.deadline_ns;
        let shift = other.first.deadline_ns.saturating_sub(t0) as f64 * 1e-9;
        let other_t0 = other.timeline.first().map_or(0.0, |p| p.0);
        self.timeline.extend(
            other
                .timeline
                .iter()
                .map(|&(t, late)| (t - other_t0 + shift, late)),
        );
        self.last = other.last;
        self.ticks += other.ticks;
        self.overruns += other.overruns;
        self.input_gaps += other.input_gaps;
    }
}

impl Baseline {
    /// Adds another window's wake-ups (timeline shifted to follow these).
    pub(super) fn merge(&mut self, other: Baseline) {
        let _ = self.lateness.add(&other.lateness);
        let shift = self.timeline.last().map_or(0.0, |p| p.0);
        self.timeline
            .extend(other.timeline.iter().map(|&(t, late)| (t + shift, late)));
    }
}

/// The bare baseline's results.
pub(super) struct Baseline {
    /// Which of the settings took effect in its thread.
    pub(super) report: RtReport,
    /// Its wake-up lateness.
    pub(super) lateness: Histogram<u64>,
    /// `(s since start, lateness ns)` of each wake-up.
    pub(super) timeline: Vec<(f64, f64)>,
}

/// The bare baseline: the same timer, the same settings, no work, in a thread of its own,
/// `samples` wake-ups at the period.
pub(super) fn measure_baseline(
    rt: &RtSettings,
    period_ns: u64,
    samples: usize,
) -> Result<Baseline, BenchError> {
    let period = Duration::from_nanos(period_ns);
    let rt_for_thread = rt.clone();
    let (report, lateness) = std::thread::spawn(move || {
        let report = apply_rt_settings(&rt_for_thread);
        baseline(period, samples).map(|l| (report, l))
    })
    .join()
    .map_err(|_| BenchError::Baseline("the baseline thread panicked".into()))?
    .map_err(|e| BenchError::Baseline(e.to_string()))?;
    let mut histogram = ns_histogram();
    let mut timeline = Vec::with_capacity(lateness.len());
    for (k, late) in lateness.iter().enumerate() {
        let _ = histogram.record((*late).max(1));
        timeline.push((k as f64 * period_ns as f64 * 1e-9, *late as f64));
    }
    Ok(Baseline {
        report,
        lateness: histogram,
        timeline,
    })
}

/// `cyclictest` with the same priority, CPU, mlockall, interval and count, when asked for and
/// installed (its JSON into `out`); the histogram, or why there is none.
pub(super) fn run_cyclictest(
    options: &BenchOptions,
    samples: usize,
    period_ns: u64,
    out: &Path,
) -> (Option<Histogram<u64>>, Option<String>) {
    match (options.cyclictest, cyclictest::find()) {
        (false, _) => (None, Some("not asked for".to_owned())),
        (true, None) => (
            None,
            Some("cyclictest not installed (Debian package rt-tests)".to_owned()),
        ),
        (true, Some(program)) => {
            let run = CyclictestRun {
                loops: samples as u64,
                interval_us: (period_ns / 1000).max(1),
                priority: options.fifo,
                cpu: options.cpu,
                mlockall: options.mlockall,
            };
            match run.run(&program, &out.join("cyclictest.json")) {
                Ok(h) => (Some(h), None),
                Err(e) => (None, Some(e.to_string())),
            }
        }
    }
}
