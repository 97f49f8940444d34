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
//!    [`RtSettings`] applied by [`apply_rt_settings`], as many wake-ups as loop ticks measured.
//! 5. `cyclictest` when installed, with the same priority, CPU, mlockall, interval and count.
//!
//! `--loop` plays the trial over and over until `--duration` (a soak), and `--with-logger` also
//! starts `onav-logger` on the same prefix, recording into `DIR/trial/` with `DIR/stack.toml`
//! (the run's `[loop]` table) attached, so the loop's timing is measured with the logger on, as
//! in the lab, and the benchmark's own log can be re-simulated (`onav-replay resim`).
//!
//! `jitter_ratio_p99` and `jitter_ratio_p999` are the loop's lateness percentiles over the
//! baseline's: benchmark figures, never test assertions.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::AtomicBool;
use std::sync::mpsc;
use std::time::{Duration, Instant};

use hdrhistogram::Histogram;
use onav_bus::ipc::{run_prefix, Bus, BusError, Publisher, Subscriber};
use onav_bus::{monotonic_ns, DriveCommand, MocapFrame, TickTiming};
use onav_rt::sched::{apply_rt_settings, baseline, RtReport, RtSettings, SettingOutcome};
use serde::Serialize;

use crate::cyclictest::{self, CyclictestRun};
use crate::loop_config::{loop_config_of, loop_table, LoopConfigError};
use crate::play::{ns_histogram, play, PlayOptions, PlayStats, Progress};
use crate::plot::{latency_plot, timeline_plot, Series, BASELINE, CYCLICTEST, LOOP, OTHER};
use crate::source::{FrameSource, McapFrames};
use crate::stats::{hgrm, percentile_curve, ratio, Summary};
use onav_logger::TrialHead;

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
    /// Bounded waits (READY, warm-up, the loop's exit).
    pub timeout: Duration,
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
            timeout: Duration::from_secs(20),
        }
    }

    /// The real-time settings asked for.
    pub fn rt(&self) -> RtSettings {
        RtSettings {
            fifo_priority: self.fifo,
            mlockall: self.mlockall,
            cpu: self.cpu,
        }
    }
}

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
    /// The loop could not be started or did not get ready.
    #[error("onav-loop: {0}")]
    Loop(String),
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
    /// The trial file was read to its end magic (false: an unfinished file whose closed chunks
    /// were played, or `--duration` stopped before the end).
    pub trial_complete: bool,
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
    /// The iceoryx2 prefix the bench made for its own loop (None with `--attach`): its
    /// shared-memory files are removed with [`remove_prefix_files`] once the run is over.
    pub own_prefix: Option<String>,
}

/// Removes the iceoryx2 files (in /dev/shm and /tmp/iceoryx2) of a prefix this process made
/// for itself, once every port under it is closed; returns how many went.
pub fn remove_prefix_files(prefix: &str) -> usize {
    let mut removed = 0;
    for dir in ["/dev/shm", "/tmp/iceoryx2"] {
        let Ok(entries) = std::fs::read_dir(dir) else {
            continue;
        };
        for e in entries.flatten() {
            let name = e.file_name().to_string_lossy().into_owned();
            if name.starts_with(prefix) || name.starts_with(&format!("iox2_{prefix}")) {
                let path = e.path();
                if std::fs::remove_file(&path)
                    .or_else(|_| std::fs::remove_dir_all(&path))
                    .is_ok()
                {
                    removed += 1;
                }
            }
        }
    }
    removed
}

/// A process the bench started (the loop, the logger): READY awaited, its `rt:` line kept.
struct LoopProcess {
    child: Child,
    rt_line: Option<String>,
}

impl LoopProcess {
    fn start(
        exe: &Path,
        args: &[std::ffi::OsString],
        prefix: &str,
        timeout: Duration,
    ) -> Result<LoopProcess, BenchError> {
        let mut child = Command::new(exe)
            .args(args)
            .env(onav_bus::PREFIX_ENV, prefix)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .map_err(|e| BenchError::Loop(format!("cannot start {}: {e}", exe.display())))?;
        let (tx, rx) = mpsc::channel::<String>();
        if let Some(out) = child.stdout.take() {
            std::thread::spawn(move || {
                for line in BufReader::new(out).lines().map_while(Result::ok) {
                    if tx.send(line).is_err() {
                        break;
                    }
                }
            });
        }
        let deadline = Instant::now() + timeout;
        let mut rt_line = None;
        let mut seen = Vec::new();
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match rx.recv_timeout(left.min(Duration::from_millis(100))) {
                Ok(line) if line.trim() == "READY" => {
                    return Ok(LoopProcess { child, rt_line });
                }
                Ok(line) => {
                    if line.starts_with("rt: ") {
                        rt_line = Some(line.clone());
                    }
                    seen.push(line);
                }
                Err(_) => {
                    if let Ok(Some(status)) = child.try_wait() {
                        return Err(BenchError::Loop(format!(
                            "exited before READY ({status}): {seen:?}"
                        )));
                    }
                    if left.is_zero() {
                        let _ = child.kill();
                        let _ = child.wait();
                        return Err(BenchError::Loop(format!(
                            "not READY after {timeout:?}: {seen:?}"
                        )));
                    }
                }
            }
        }
    }

    /// SIGINT, then a bounded wait, then SIGKILL.
    fn stop(mut self, timeout: Duration) {
        if let Ok(pid) = libc::pid_t::try_from(self.child.id()) {
            // SAFETY: kill(2) on our own child's pid with a valid signal number.
            unsafe {
                libc::kill(pid, libc::SIGINT);
            }
        }
        let deadline = Instant::now() + timeout;
        while Instant::now() < deadline {
            if let Ok(Some(_)) = self.child.try_wait() {
                return;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

impl Drop for LoopProcess {
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

/// The loop's outputs as the bench drains them.
struct Collector {
    cmds: Subscriber<DriveCommand>,
    timings: Subscriber<TickTiming>,
    ticks: Vec<TickTiming>,
    used_input: bool,
}

impl Collector {
    fn drain(&mut self) -> Result<(), BusError> {
        while let Some(c) = self.cmds.try_recv()? {
            self.used_input |= c.input_seq != u64::MAX;
        }
        while let Some(t) = self.timings.try_recv()? {
            self.ticks.push(t);
        }
        Ok(())
    }
}

fn write(path: &Path, data: &[u8]) -> Result<(), BenchError> {
    std::fs::write(path, data).map_err(|error| BenchError::Write {
        path: path.to_owned(),
        error,
    })
}

/// Pins the calling thread to `cpu`; whether it took effect.
fn pin_this_thread(cpu: usize) -> bool {
    if cpu >= libc::CPU_SETSIZE as usize {
        return false;
    }
    // SAFETY: cpu_set_t is plain data, zeroed is the empty set; CPU_SET is given an index below
    // CPU_SETSIZE; sched_setaffinity reads `size_of::<cpu_set_t>()` bytes of it.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        libc::CPU_SET(cpu, &mut set);
        libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) == 0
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
    table.insert("rt".into(), toml::Value::Table(rt));
    loop_config_of(&table).map_err(|e| BenchError::Config(e.to_string()))?;
    Ok(table)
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

    let logger = if options.with_logger && !options.attach {
        let prefix = format!("onavbench{}_", std::process::id());
        let exe = default_loop_exe().with_file_name("onav-logger");
        let logs = options.out.join("trial");
        // The stack config of this run (its [loop] table), attached to the log so that
        // `onav-replay resim` can re-simulate the benchmark's own trial.
        let mut stack = toml::Table::new();
        stack.insert("name".into(), toml::Value::String("bench".into()));
        stack.insert("loop".into(), toml::Value::Table(table.clone()));
        let stack_toml = options.out.join("stack.toml");
        let text = toml::to_string(&stack).map_err(|e| BenchError::Config(e.to_string()))?;
        write(&stack_toml, text.as_bytes())?;
        let args = [
            "--out".into(),
            logs.into_os_string(),
            "--name".into(),
            "bench".into(),
            "--config".into(),
            stack_toml.into_os_string(),
        ];
        Some(LoopProcess::start(&exe, &args, &prefix, options.timeout)?)
    } else {
        None
    };
    let (prefix, process) = if options.attach {
        (run_prefix(), None)
    } else {
        let prefix = format!("onavbench{}_", std::process::id());
        let loop_toml = options.out.join("loop.toml");
        let text = toml::to_string(&table).map_err(|e| BenchError::Config(e.to_string()))?;
        write(&loop_toml, text.as_bytes())?;
        let exe = options.loop_exe.clone().unwrap_or_else(default_loop_exe);
        let args = [
            "--config".into(),
            loop_toml.into_os_string(),
            "--node".into(),
            "onav-loop-bench".into(),
        ];
        let p = LoopProcess::start(&exe, &args, &prefix, options.timeout)?;
        (prefix, Some(p))
    };
    let bus = Bus::open_with_prefix("onav-replay-bench", &prefix)?;
    let mut publisher: Publisher<MocapFrame> = bus.mocap_publisher()?;
    let mut collector = Collector {
        cmds: bus.cmd_subscriber()?,
        timings: bus.timing_subscriber()?,
        ticks: Vec::new(),
        used_input: false,
    };
    // Look once so the loop's publishers are connected (iceoryx2 0.10: see onav_bus::ipc).
    collector.cmds.has_samples()?;
    collector.timings.has_samples()?;

    // Warm-up: the first frame, every period, until the loop has used one.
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

    // The player (ingest's role) stays off the loop's CPU, so it never preempts the loop there.
    let player_cpu = options.cpu.and_then(|cpu| {
        // SAFETY: sysconf takes a constant and touches no memory.
        let n = usize::try_from(unsafe { libc::sysconf(libc::_SC_NPROCESSORS_ONLN) }).unwrap_or(1);
        let other = (cpu + 1) % n.max(1);
        (n > 1 && other != cpu && pin_this_thread(other)).then_some(other)
    });
    // Timer slack 1 ns for the player too (the default 50 us would be its own lateness).
    let _ = apply_rt_settings(&RtSettings::default());
    let play_options = PlayOptions {
        speed: options.speed,
        start_s: options.start_s,
        duration_s: options.duration_s,
        looped: options.looped,
    };
    let trial = options.trial.clone();
    let mut drain_error = None;
    let stats: PlayStats = play(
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
        &mut progress,
    )
    .map_err(|e| BenchError::Play(e.to_string()))?;
    if let Some(e) = drain_error {
        return Err(e.into());
    }
    let play_end = monotonic_ns();
    // The ticks up to the end of the play, then stop the loop we started.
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
    let rt_line = process.as_ref().and_then(|p| p.rt_line.clone());
    if let Some(p) = process {
        p.stop(options.timeout);
    }
    let logger_ran = logger.is_some();
    if let Some(l) = logger {
        l.stop(options.timeout);
    }
    collector.drain()?;

    let window: Vec<TickTiming> = collector
        .ticks
        .iter()
        .copied()
        .filter(|t| t.deadline_ns >= stats.started_ns && t.deadline_ns <= play_end)
        .collect();
    if window.is_empty() {
        return Err(BenchError::NoTicks(prefix));
    }
    let mut hop = ns_histogram();
    let mut i2c = ns_histogram();
    let mut lateness = ns_histogram();
    let mut period_error = ns_histogram();
    let mut compute = ns_histogram();
    let mut loop_timeline = Vec::with_capacity(window.len());
    let t0 = window[0].deadline_ns;
    let mut prev: Option<TickTiming> = None;
    for t in &window {
        let late = t.wake_ns.saturating_sub(t.deadline_ns);
        let _ = lateness.record(late.max(1));
        loop_timeline.push(((t.deadline_ns - t0) as f64 * 1e-9, late as f64));
        let _ = compute.record(t.compute_done_ns.saturating_sub(t.input_received_ns).max(1));
        let fresh = t.input_published_ns != 0
            && t.input_published_ns >= stats.started_ns
            && prev.is_none_or(|p| p.input_published_ns != t.input_published_ns);
        if fresh {
            let _ = hop.record(
                t.input_received_ns
                    .saturating_sub(t.input_published_ns)
                    .max(1),
            );
            let _ = i2c.record(t.publish_ns.saturating_sub(t.input_published_ns).max(1));
        }
        if let Some(p) = prev.filter(|p| p.tick + 1 == t.tick) {
            let interval = t.wake_ns.saturating_sub(p.wake_ns);
            let _ = period_error.record(interval.abs_diff(period_ns).max(1));
        }
        prev = Some(*t);
    }
    let (first_t, last_t) = (window[0], window[window.len() - 1]);
    let ticks = window.len() as u64;

    // The bare baseline: same timer, same settings, no work, in a thread of its own.
    let samples = usize::try_from(ticks).unwrap_or(usize::MAX).max(100);
    let period = Duration::from_nanos(period_ns);
    let rt_for_thread = rt.clone();
    let (base_report, base_lateness) = std::thread::spawn(move || {
        let report = apply_rt_settings(&rt_for_thread);
        baseline(period, samples).map(|l| (report, l))
    })
    .join()
    .map_err(|_| BenchError::Baseline("the baseline thread panicked".into()))?
    .map_err(|e| BenchError::Baseline(e.to_string()))?;
    let mut base = ns_histogram();
    let mut baseline_timeline = Vec::with_capacity(base_lateness.len());
    for (k, late) in base_lateness.iter().enumerate() {
        let _ = base.record((*late).max(1));
        baseline_timeline.push((k as f64 * period_ns as f64 * 1e-9, *late as f64));
    }

    let (ct, ct_note) = match (options.cyclictest, cyclictest::find()) {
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
            match run.run(&program, &options.out.join("cyclictest.json")) {
                Ok(h) => (Some(h), None),
                Err(e) => (None, Some(e.to_string())),
            }
        }
    };

    let lat = Summary::of(&lateness);
    let base_s = Summary::of(&base);
    let ct_s = ct.as_ref().map(Summary::of);
    let drops_detail = Drops {
        input_gaps: last_t.input_gaps.saturating_sub(first_t.input_gaps),
        cmd_gaps: collector.cmds.gaps(),
        timing_gaps: collector.timings.gaps(),
    };
    let recovery = stats.recovery.clone().unwrap_or_default();
    let report = BenchReport {
        trial: options.trial.display().to_string(),
        rate_hz: 1e9 / period_ns as f64,
        period_ns,
        ticks,
        frames_played: stats.frames,
        play_lateness: Summary::of(&stats.lateness),
        hop: Summary::of(&hop),
        input_to_command: Summary::of(&i2c),
        lateness: lat,
        period_error: Summary::of(&period_error),
        compute: Summary::of(&compute),
        baseline: base_s,
        cyclictest: ct_s,
        cyclictest_note: ct_note,
        jitter_ratio_p99: ratio(lat.p99, base_s.p99),
        jitter_ratio_p999: ratio(lat.p999, base_s.p999),
        cyclictest_ratio_p99: ct_s.and_then(|c| ratio(lat.p99, c.p99)),
        cyclictest_ratio_p999: ct_s.and_then(|c| ratio(lat.p999, c.p999)),
        overruns: last_t.overruns.saturating_sub(first_t.overruns),
        drops: drops_detail.input_gaps + drops_detail.cmd_gaps + drops_detail.timing_gaps,
        drops_detail,
        settings: rt_line.map(|l| Settings::parse(&l, &rt)),
        baseline_settings: Settings::of(&base_report),
        trial_complete: recovery.complete,
        player_cpu,
        looped: options.looped,
        with_logger: logger_ran,
    };
    let mut histograms = vec![
        ("hop", hop),
        ("input_to_command", i2c),
        ("lateness", lateness),
        ("period_error", period_error),
        ("compute", compute),
        ("baseline", base),
    ];
    if let Some(h) = ct {
        histograms.push(("cyclictest", h));
    }
    Ok(BenchRun {
        report,
        histograms,
        loop_timeline,
        baseline_timeline,
        recovery_line: recovery.to_string(),
        own_prefix: (!options.attach).then_some(prefix),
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
mod tests {
    use super::*;

    #[test]
    fn the_loops_rt_line_parses_into_settings() {
        let asked = RtSettings {
            fifo_priority: Some(80),
            mlockall: true,
            cpu: Some(1),
        };
        let s = Settings::parse(
            "rt: SCHED_FIFO 80 refused (Operation not permitted, os error 1), mlockall ok, cpu 1 ok, timer slack 1 ns ok",
            &asked,
        );
        assert_eq!(s.fifo, "refused (Operation not permitted, os error 1)");
        assert_eq!(s.mlock, "ok");
        assert_eq!(s.affinity, "ok");
        assert_eq!(s.slack, "ok");
        let s = Settings::parse(
            "rt: SCHED_FIFO off, mlockall off, cpu any, timer slack 1 ns ok",
            &RtSettings::default(),
        );
        assert_eq!(
            (s.fifo.as_str(), s.mlock.as_str(), s.affinity.as_str()),
            ("off", "off", "off")
        );
    }
}
