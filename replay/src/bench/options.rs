//! What the bench runs: [`BenchOptions`], and the loop's table and executable they give.

use std::path::PathBuf;
use std::time::Duration;

use onav_rt::sched::RtSettings;

use crate::loop_config::{loop_config_of, loop_table};
use onav_logger::TrialHead;

use super::BenchError;

/// How to benchmark.
#[derive(Clone, Debug)]
pub struct BenchOptions {
    /// The trial whose frames are played.
    pub trial: PathBuf,
    /// Where the report goes.
    pub out: PathBuf,
    /// Loop rate, Hz.
    pub rate_hz: f64,
    /// SCHED_FIFO priority for the loop, the baseline and cyclictest.
    pub fifo: Option<i32>,
    /// CPU for all three.
    pub cpu: Option<usize>,
    /// `mlockall` for all three.
    pub mlockall: bool,
    /// Use the loop already running under `ONAV_IOX_PREFIX` instead of starting one.
    pub attach: bool,
    /// The `onav-loop` executable (default: next to this one).
    pub loop_exe: Option<PathBuf>,
    /// Play this much of the trial, s (default: all of it).
    pub duration_s: Option<f64>,
    /// Skip this much of the trial's start, s.
    pub start_s: f64,
    /// Playback speed.
    pub speed: f64,
    /// Run cyclictest when installed.
    pub cyclictest: bool,
    /// Play the trial over and over (until `duration_s`, or Ctrl-C): a soak.
    pub looped: bool,
    /// Also start `onav-logger` (next to this executable), recording into `DIR/trial/`.
    pub with_logger: bool,
    /// Also start `onav-view` with one client reading every channel, and `onav top` in a
    /// pseudo-terminal, both attached to the loop's bus.
    pub with_view: bool,
    /// Bounded waits (READY, warm-up, the loop's exit).
    pub timeout: Duration,
    /// A PM QoS wake-up latency request (`/dev/cpu_dma_latency`, us) for the loop, the bench's
    /// baseline and bare threads (cyclictest makes its own, 0 by default; see
    /// [`RtSettings::cpu_dma_latency_us`]).
    pub cpu_dma_latency_us: Option<u32>,
    /// Interleaved rounds (0: one run of each, one after another). Periodic: each round is a
    /// window of the loop, one of the bare timer and one of cyclictest (the loop stopped with
    /// SIGSTOP outside its own), in rotating order; frame-triggered: a window of the loop and
    /// one of the bare wake-up, alternating. Ratios are then also given per round, with their
    /// interval across rounds.
    pub windows: usize,
    /// Length of each window, s.
    pub window_s: f64,
    /// Benchmark the frame-triggered loop (`--mode frame-triggered`): frame publish to command
    /// publish against a bare iceoryx2 publisher and listener.
    pub frame_triggered: bool,
}

impl BenchOptions {
    /// Defaults: 1 kHz, no real-time settings, all of the trial, cyclictest when installed.
    pub fn new(trial: PathBuf, out: PathBuf) -> BenchOptions {
        BenchOptions {
            trial,
            out,
            rate_hz: 1000.0,
            fifo: None,
            cpu: None,
            mlockall: false,
            attach: false,
            loop_exe: None,
            duration_s: None,
            start_s: 0.0,
            speed: 1.0,
            cyclictest: true,
            looped: false,
            with_logger: false,
            with_view: false,
            timeout: Duration::from_secs(20),
            cpu_dma_latency_us: None,
            windows: 0,
            window_s: 1.0,
            frame_triggered: false,
        }
    }

    /// The real-time settings asked for.
    pub fn rt(&self) -> RtSettings {
        RtSettings {
            fifo_priority: self.fifo,
            mlockall: self.mlockall,
            cpu: self.cpu,
            cpu_dma_latency_us: self.cpu_dma_latency_us,
        }
    }
}

/// The `onav-loop` next to this executable.
pub fn default_loop_exe() -> PathBuf {
    std::env::current_exe()
        .ok()
        .and_then(|p| p.parent().map(|d| d.join("onav-loop")))
        .unwrap_or_else(|| PathBuf::from("onav-loop"))
}

/// The benchmark's `[loop]` table: the trial's, with the rate and the rt settings replaced.
pub fn bench_loop_table(
    head: &TrialHead,
    options: &BenchOptions,
) -> Result<toml::Table, BenchError> {
    let mut table = loop_table(head)?;
    table.remove("period_s");
    table.remove("stop_after_arrival_s");
    table.insert("rate_hz".into(), toml::Value::Float(options.rate_hz));
    let mut rt = toml::Table::new();
    if let Some(p) = options.fifo {
        rt.insert("fifo_priority".into(), toml::Value::Integer(p.into()));
    }
    if let Some(c) = options.cpu {
        rt.insert("cpu".into(), toml::Value::Integer(c as i64));
    }
    rt.insert("mlockall".into(), toml::Value::Boolean(options.mlockall));
    if let Some(us) = options.cpu_dma_latency_us {
        rt.insert("cpu_dma_latency_us".into(), toml::Value::Integer(us.into()));
    }
    table.insert("rt".into(), toml::Value::Table(rt));
    let mode = if options.frame_triggered {
        "frame-triggered"
    } else {
        "periodic"
    };
    table.insert("mode".into(), toml::Value::String(mode.into()));
    loop_config_of(&table).map_err(|e| BenchError::Config(e.to_string()))?;
    Ok(table)
}
