//! What the bench reports: `report.json` ([`BenchReport`]), the settings as reported
//! ([`Settings`]), the `.hgrm` files and plots ([`write_outputs`]), the stdout table
//! ([`summary_table`]).

use std::path::Path;

use hdrhistogram::Histogram;
use onav_rt::sched::{RtReport, RtSettings, SettingOutcome};
use serde::Serialize;

use crate::play::PlayStats;
use crate::plot::{latency_plot, timeline_plot, Series, BASELINE, CYCLICTEST, LOOP, OTHER};
use crate::stats::{hgrm, percentile_curve, ratio, Summary};

use super::machine::Machine;
use super::measure::{Baseline, LoopMeasures};
use super::options::BenchOptions;
use super::windows::Windows;
use super::BenchError;

/// Which real-time settings took effect, as reported.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize)]
pub struct Settings {
    /// SCHED_FIFO: `ok`, `off` or `refused (...)`.
    pub fifo: String,
    /// The priority asked for.
    pub fifo_priority: Option<i32>,
    /// `mlockall`.
    pub mlock: String,
    /// CPU affinity.
    pub affinity: String,
    /// The CPU asked for.
    pub cpu: Option<usize>,
    /// Timer slack 1 ns.
    pub slack: String,
    /// The PM QoS wake-up latency request: `ok`, `off` or `refused (...)`.
    pub dma_latency: String,
    /// The report line as printed.
    pub line: String,
}

impl Settings {
    /// From an [`RtReport`].
    pub fn of(report: &RtReport) -> Settings {
        let s = |o: &SettingOutcome| o.to_string();
        Settings {
            fifo: s(&report.fifo),
            fifo_priority: report.fifo_priority,
            mlock: s(&report.mlockall),
            affinity: s(&report.affinity),
            cpu: report.cpu,
            slack: s(&report.timer_slack),
            dma_latency: s(&report.cpu_dma_latency),
            line: report.to_string(),
        }
    }

    /// From the `rt: ...` line `onav-loop` prints at start (its [`RtReport`]'s Display).
    pub fn parse(line: &str, asked: &RtSettings) -> Settings {
        let body = line.trim().strip_prefix("rt: ").unwrap_or(line.trim());
        let mut out = Settings {
            fifo_priority: asked.fifo_priority,
            cpu: asked.cpu,
            line: line.trim().to_owned(),
            dma_latency: "off".to_owned(),
            ..Settings::default()
        };
        for part in split_top(body) {
            let part = part.trim();
            let outcome = |rest: &str| {
                let rest = rest.trim();
                ["ok", "off"]
                    .into_iter()
                    .find(|w| rest.ends_with(w) && !rest.contains("refused"))
                    .map(str::to_owned)
                    .unwrap_or_else(|| {
                        rest.find("refused")
                            .map_or(rest.to_owned(), |i| rest[i..].to_owned())
                    })
            };
            if let Some(rest) = part.strip_prefix("SCHED_FIFO") {
                out.fifo = outcome(rest);
            } else if let Some(rest) = part.strip_prefix("mlockall") {
                out.mlock = outcome(rest);
            } else if let Some(rest) = part.strip_prefix("cpu") {
                out.affinity = if rest.trim() == "any" {
                    "off".to_owned()
                } else {
                    outcome(rest)
                };
            } else if let Some(rest) = part.strip_prefix("timer slack 1 ns") {
                out.slack = outcome(rest);
            } else if let Some(rest) = part.strip_prefix("dma latency") {
                out.dma_latency = outcome(rest);
            }
        }
        out
    }
}

/// Splits at commas outside parentheses (an OS error text may hold commas).
fn split_top(text: &str) -> Vec<&str> {
    let mut parts = Vec::new();
    let (mut depth, mut start) = (0i32, 0usize);
    for (i, c) in text.char_indices() {
        match c {
            '(' => depth += 1,
            ')' => depth -= 1,
            ',' if depth == 0 => {
                parts.push(&text[start..i]);
                start = i + 1;
            }
            _ => {}
        }
    }
    parts.push(&text[start..]);
    parts
}

/// Drops counted during the benchmark.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct Drops {
    /// Mocap frames the loop's subscriber lost (its `input_gaps` over the window).
    pub input_gaps: u64,
    /// DriveCommands lost on the way to the bench (seq gaps).
    pub cmd_gaps: u64,
    /// TickTimings lost on the way to the bench (seq gaps).
    pub timing_gaps: u64,
}

/// `DIR/report.json`.
#[derive(Clone, Debug, Serialize)]
pub struct BenchReport {
    /// The trial played.
    pub trial: String,
    /// Loop rate, Hz.
    pub rate_hz: f64,
    /// Loop period, ns.
    pub period_ns: u64,
    /// Loop ticks measured.
    pub ticks: u64,
    /// Frames played.
    pub frames_played: u64,
    /// How late the player's publishes were.
    pub play_lateness: Summary,
    /// Publish-to-receive hop.
    pub hop: Summary,
    /// Input-to-command latency.
    pub input_to_command: Summary,
    /// Wake-up lateness of the loop.
    pub lateness: Summary,
    /// Period error.
    pub period_error: Summary,
    /// Compute time.
    pub compute: Summary,
    /// The bare-timer baseline's wake-up lateness.
    pub baseline: Summary,
    /// cyclictest's latency (null when not installed or not run).
    pub cyclictest: Option<Summary>,
    /// Why cyclictest is null.
    pub cyclictest_note: Option<String>,
    /// Loop lateness p99 / baseline p99.
    pub jitter_ratio_p99: Option<f64>,
    /// Loop lateness p99.9 / baseline p99.9.
    pub jitter_ratio_p999: Option<f64>,
    /// Loop lateness p99 / cyclictest p99.
    pub cyclictest_ratio_p99: Option<f64>,
    /// Loop lateness p99.9 / cyclictest p99.9.
    pub cyclictest_ratio_p999: Option<f64>,
    /// Missed deadlines of the loop during the window.
    pub overruns: u64,
    /// All drops.
    pub drops: u64,
    /// Drops by kind.
    pub drops_detail: Drops,
    /// The loop's real-time settings as it reported them (null with `--attach`).
    pub settings: Option<Settings>,
    /// The baseline's real-time settings.
    pub baseline_settings: Settings,
    /// The CPU the player (and the bench's draining) ran on, away from the loop's (with `--cpu`).
    pub player_cpu: Option<usize>,
    /// The trial was played over and over (`--loop`, a soak).
    pub looped: bool,
    /// `onav-logger` recorded during the run (`--with-logger`).
    pub with_logger: bool,
    /// `onav-view` with one client, and `onav top`, watched the run (`--with-view`): the
    /// messages the client received per topic, or why it failed. Absent without.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub view_client: Option<Result<std::collections::BTreeMap<String, u64>, String>>,
    /// The trial file was read to its end magic (false: an unfinished file whose closed chunks
    /// were played, or `--duration` stopped before the end).
    pub trial_complete: bool,
    /// The machine the bench ran on.
    pub machine: Machine,
    /// `--windows`: the interleaved rounds and each ratio's interval across them (absent when
    /// the three ran one after another).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub windows: Option<Windows>,
}

/// Everything the measurement keeps besides the report (for the plots and .hgrm files).
pub struct BenchRun {
    /// The report.
    pub report: BenchReport,
    /// Histograms by measure name (`hop`, `input_to_command`, `lateness`, `period_error`,
    /// `compute`, `baseline`, `cyclictest`).
    pub histograms: Vec<(&'static str, Histogram<u64>)>,
    /// `(s since start, lateness ns)` of the loop's ticks.
    pub loop_timeline: Vec<(f64, f64)>,
    /// `(s since start, lateness ns)` of the baseline's wake-ups.
    pub baseline_timeline: Vec<(f64, f64)>,
    /// How much of the trial file was read.
    pub recovery_line: String,
    /// The iceoryx2 prefix the bench made for its own loop (None with `--attach`); its
    /// shared-memory files are gone when [`super::run_bench`] returns.
    pub own_prefix: Option<String>,
}

/// Everything a run measured, before it becomes the report.
pub(super) struct Measured {
    pub(super) period_ns: u64,
    pub(super) stats: PlayStats,
    pub(super) player_cpu: Option<usize>,
    pub(super) measures: LoopMeasures,
    pub(super) baseline: Baseline,
    /// cyclictest's histogram, or why there is none.
    pub(super) cyclictest: (Option<Histogram<u64>>, Option<String>),
    /// Seq gaps on the bench's command and timing subscribers.
    pub(super) bus_gaps: (u64, u64),
    /// The loop's `rt:` line (None with `--attach`).
    pub(super) rt_line: Option<String>,
    pub(super) with_logger: bool,
    /// What the `--with-view` client received (None without).
    pub(super) view_client: Option<Result<onav_view::client::Received, String>>,
    pub(super) machine: Machine,
    pub(super) windows: Option<Windows>,
}

impl Measured {
    /// The report and what the plots and `.hgrm` files need.
    pub(super) fn into_run(self, options: &BenchOptions, own_prefix: Option<String>) -> BenchRun {
        let Measured {
            period_ns,
            stats,
            player_cpu,
            measures,
            baseline,
            cyclictest: (ct, ct_note),
            bus_gaps: (cmd_gaps, timing_gaps),
            rt_line,
            with_logger,
            view_client,
            machine,
            windows,
        } = self;
        let lat = Summary::of(&measures.lateness);
        let base_s = Summary::of(&baseline.lateness);
        let ct_s = ct.as_ref().map(Summary::of);
        let drops_detail = Drops {
            input_gaps: measures.input_gaps,
            cmd_gaps,
            timing_gaps,
        };
        let recovery = stats.recovery.clone().unwrap_or_default();
        let report = BenchReport {
            trial: options.trial.display().to_string(),
            rate_hz: 1e9 / period_ns as f64,
            period_ns,
            ticks: measures.ticks,
            frames_played: stats.frames,
            play_lateness: Summary::of(&stats.lateness),
            hop: Summary::of(&measures.hop),
            input_to_command: Summary::of(&measures.input_to_command),
            lateness: lat,
            period_error: Summary::of(&measures.period_error),
            compute: Summary::of(&measures.compute),
            baseline: base_s,
            cyclictest: ct_s,
            cyclictest_note: ct_note,
            jitter_ratio_p99: ratio(lat.p99, base_s.p99),
            jitter_ratio_p999: ratio(lat.p999, base_s.p999),
            cyclictest_ratio_p99: ct_s.and_then(|c| ratio(lat.p99, c.p99)),
            cyclictest_ratio_p999: ct_s.and_then(|c| ratio(lat.p999, c.p999)),
            overruns: measures.overruns,
            drops: drops_detail.input_gaps + drops_detail.cmd_gaps + drops_detail.timing_gaps,
            drops_detail,
            settings: rt_line.map(|l| Settings::parse(&l, &options.rt())),
            baseline_settings: Settings::of(&baseline.report),
            trial_complete: recovery.complete,
            player_cpu,
            looped: options.looped,
            with_logger,
            view_client: view_client.map(|r| r.map(|got| got.messages)),
            machine,
            windows,
        };
        let mut histograms = vec![
            ("hop", measures.hop),
            ("input_to_command", measures.input_to_command),
            ("lateness", measures.lateness),
            ("period_error", measures.period_error),
            ("compute", measures.compute),
            ("baseline", baseline.lateness),
        ];
        if let Some(h) = ct {
            histograms.push(("cyclictest", h));
        }
        BenchRun {
            report,
            histograms,
            loop_timeline: measures.timeline,
            baseline_timeline: baseline.timeline,
            recovery_line: recovery.to_string(),
            own_prefix,
        }
    }
}

pub(super) fn write(path: &Path, data: &[u8]) -> Result<(), BenchError> {
    std::fs::write(path, data).map_err(|error| BenchError::Write {
        path: path.to_owned(),
        error,
    })
}

/// Writes `report.json`, one `.hgrm` per measure, `latency.png` and `timeline.png` into `dir`.
pub fn write_outputs(run: &BenchRun, dir: &Path) -> Result<(), BenchError> {
    let json = serde_json::to_vec_pretty(&run.report).map_err(|e| BenchError::Write {
        path: dir.join("report.json"),
        error: std::io::Error::other(e),
    })?;
    write(&dir.join("report.json"), &json)?;
    for (name, h) in &run.histograms {
        write(&dir.join(format!("{name}.hgrm")), hgrm(h).as_bytes())?;
    }
    let curve = |name: &str| {
        run.histograms
            .iter()
            .find(|(n, _)| *n == name)
            .map(|(_, h)| percentile_curve(h))
            .unwrap_or_default()
    };
    let (lat, base, ct, i2c) = (
        curve("lateness"),
        curve("baseline"),
        curve("cyclictest"),
        curve("input_to_command"),
    );
    let mut series = vec![
        Series {
            name: "loop wake-up lateness",
            points: &lat,
            colour: LOOP,
        },
        Series {
            name: "bare timer baseline",
            points: &base,
            colour: BASELINE,
        },
    ];
    if !ct.is_empty() {
        series.push(Series {
            name: "cyclictest",
            points: &ct,
            colour: CYCLICTEST,
        });
    }
    series.push(Series {
        name: "input to command",
        points: &i2c,
        colour: OTHER,
    });
    let title = format!(
        "onav-loop at {:.0} Hz: latency by percentile ({} ticks)",
        run.report.rate_hz, run.report.ticks
    );
    latency_plot(&title, &series, &dir.join("latency.png"))?;
    timeline_plot(
        &format!("wake-up lateness over time at {:.0} Hz", run.report.rate_hz),
        &[
            Series {
                name: "loop",
                points: &run.loop_timeline,
                colour: LOOP,
            },
            Series {
                name: "bare timer baseline",
                points: &run.baseline_timeline,
                colour: BASELINE,
            },
        ],
        &dir.join("timeline.png"),
    )?;
    Ok(())
}

/// The stdout summary table: one row per measure, microseconds.
pub fn summary_table(report: &BenchReport) -> String {
    let mut rows: Vec<(&str, Summary)> = vec![
        ("hop (publish->receive)", report.hop),
        ("input->command", report.input_to_command),
        ("wake-up lateness", report.lateness),
        ("period error", report.period_error),
        ("compute", report.compute),
        ("baseline lateness", report.baseline),
    ];
    if let Some(c) = report.cyclictest {
        rows.push(("cyclictest", c));
    }
    let us = |ns: u64| format!("{:.1}", ns as f64 / 1000.0);
    let mut out = String::from(
        "| measure (us) | count | min | p50 | p90 | p99 | p99.9 | max |\n|---|---:|---:|---:|---:|---:|---:|---:|\n",
    );
    for (name, s) in rows {
        out.push_str(&format!(
            "| {name} | {} | {} | {} | {} | {} | {} | {} |\n",
            s.count,
            us(s.min),
            us(s.p50),
            us(s.p90),
            us(s.p99),
            us(s.p999),
            us(s.max)
        ));
    }
    let r = |v: Option<f64>| v.map_or("n/a".to_owned(), |x| format!("{x:.2}"));
    out.push_str(&format!(
        "\njitter ratio to baseline: p99 {} p99.9 {}; to cyclictest: p99 {} p99.9 {}; overruns {}; drops {}\n",
        r(report.jitter_ratio_p99),
        r(report.jitter_ratio_p999),
        r(report.cyclictest_ratio_p99),
        r(report.cyclictest_ratio_p999),
        report.overruns,
        report.drops
    ));
    if let Some(w) = &report.windows {
        let iv = |i: &Option<super::machine::Interval>| {
            i.as_ref().map_or("n/a".to_owned(), ToString::to_string)
        };
        out.push_str(&format!(
            "interleaved, {} rounds of {} s windows: per-round ratio to baseline p99 {}, p99.9 {}; \
             to cyclictest p99 {}, p99.9 {}\n",
            w.rounds.len(),
            w.window_s,
            iv(&w.ratio_p99),
            iv(&w.ratio_p999),
            iv(&w.cyclictest_ratio_p99),
            iv(&w.cyclictest_ratio_p999)
        ));
    }
    out.push_str(&format!("{}\n", report.machine));
    if let Some(s) = &report.settings {
        out.push_str(&format!("loop {}\n", s.line));
    }
    out.push_str(&format!("baseline {}\n", report.baseline_settings.line));
    if let Some(n) = &report.cyclictest_note {
        out.push_str(&format!("cyclictest: {n}\n"));
    }
    out
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // Tests may unwrap (shop rule).
mod tests {
    use super::*;

    /// The OS's own text of `errno`, as a refused setting carries it.
    fn os_error(errno: i32) -> SettingOutcome {
        SettingOutcome::Refused(std::io::Error::from_raw_os_error(errno).to_string())
    }

    /// Reports as `onav-loop` prints them (the `rt: ...` line is an [`RtReport`]'s Display),
    /// with every kind of outcome, an OS error text holding a comma among them.
    fn reports() -> Vec<(RtReport, RtSettings)> {
        let asked = RtSettings {
            fifo_priority: Some(80),
            mlockall: true,
            cpu: Some(1),
            cpu_dma_latency_us: Some(0),
        };
        vec![
            (
                RtReport {
                    fifo: os_error(libc::EPERM),
                    fifo_priority: Some(80),
                    mlockall: SettingOutcome::Applied,
                    affinity: SettingOutcome::Applied,
                    cpu: Some(1),
                    timer_slack: SettingOutcome::Applied,
                    cpu_dma_latency: SettingOutcome::Applied,
                    cpu_dma_latency_us: Some(0),
                },
                asked.clone(),
            ),
            (
                RtReport {
                    fifo: SettingOutcome::Applied,
                    fifo_priority: Some(80),
                    mlockall: os_error(libc::ENOMEM),
                    affinity: os_error(libc::EINVAL),
                    cpu: Some(1),
                    timer_slack: os_error(libc::EPERM),
                    cpu_dma_latency: os_error(libc::EACCES),
                    cpu_dma_latency_us: Some(0),
                },
                asked,
            ),
            (
                RtReport {
                    fifo: SettingOutcome::NotRequested,
                    fifo_priority: None,
                    mlockall: SettingOutcome::NotRequested,
                    affinity: SettingOutcome::NotRequested,
                    cpu: None,
                    timer_slack: SettingOutcome::Applied,
                    cpu_dma_latency: SettingOutcome::NotRequested,
                    cpu_dma_latency_us: None,
                },
                RtSettings::default(),
            ),
        ]
    }

    #[test]
    fn the_loops_rt_line_parses_into_the_settings_its_report_holds() {
        for (report, asked) in reports() {
            let line = report.to_string();
            let parsed = Settings::parse(&line, &asked);
            assert_eq!(parsed, Settings::of(&report), "{line}");
        }
        // And the one this machine gives (timer slack at least applies).
        let real = onav_rt::sched::apply_rt_settings(&RtSettings::default());
        let parsed = Settings::parse(&real.to_string(), &RtSettings::default());
        assert_eq!(parsed, Settings::of(&real));
        assert_eq!(parsed.slack, "ok");
        assert_eq!(
            (
                parsed.fifo.as_str(),
                parsed.mlock.as_str(),
                parsed.affinity.as_str()
            ),
            ("off", "off", "off")
        );
    }
}
