//! Playing frames onto the bus at their recorded timing, on absolute deadlines.
//!
//! Frame k of a source, at time `t_k` after the source's first frame, is published at the
//! absolute CLOCK_MONOTONIC deadline `start + (t_k - t_first) / speed` (slept to with
//! [`sleep_until_ns`], `clock_nanosleep(TIMER_ABSTIME)`: never a relative sleep, so the
//! playback does not drift with the work of publishing). `speed = 0` publishes as fast as
//! possible. `--start S` skips the source's first S seconds, `--duration S` plays S seconds,
//! `--loop` starts over (one frame period after the last frame) until stopped.
//!
//! Each published frame keeps its bodies and `frame_number`; its `seq` and `publish_time_ns`
//! are the publisher's, and `receive_time_ns` is set to the publish moment (replay "received"
//! it then), so the loop's hop and latency measures start at the replayed publish. How late
//! each publish was against its deadline is kept in an HdrHistogram.
//!
//! Frames nobody uses are a mistake a user does not see: `onav-replay play` first waits, a
//! bounded time, for a loop to be there ([`wait_for_loop`]: an `onav-loop` ticking under the
//! same iceoryx2 prefix, seen by its `onav/control/timing`), and when none is, warns saying
//! what to start and exits non-zero without playing.
//!
//! The `[replay]` table of a stack config ([`PlayTable`]) makes replay the stack's mocap source
//! under the launcher (`onav run`, in place of ingest and the sim):
//!
//! | key | type | default | meaning |
//! |---|---|---|---|
//! | `file` | path | required | the trial (`.mcap`), ETH/UCY file (`.txt`) or scenario (`.toml`) to play; relative to the stack file |
//! | `speed` | float | `1.0` | playback speed (0 = as fast as possible) |
//! | `start` | float | `0.0` | skip the source's first seconds |
//! | `duration` | float | none | play this many seconds |
//! | `loop` | bool | `false` | start over at the end, until the stack stops |
//! | `rate_hz` | float | `100` | frame rate for ETH/UCY files |
//! | `wait_for_loop_s` | float | `5` | how long to wait for the loop before refusing to play (0 = do not wait) |
//!
//! ```
//! use onav_replay::play::PlayTable;
//! let table = PlayTable::from_toml_str("file = \"trials/t.mcap\"\nspeed = 2.0\nloop = true\n").unwrap();
//! assert_eq!((table.options().speed, table.options().looped), (2.0, true));
//! assert!(PlayTable::from_toml_str("file = \"t.mcap\"\nsped = 2.0\n").unwrap_err().to_string().contains("sped"));
//! assert!(PlayTable::from_toml_str("file = \"t.mcap\"\nspeed = -1.0\n").unwrap_err().to_string().contains("speed"));
//! ```

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use hdrhistogram::Histogram;
use onav_bus::ipc::{Bus, BusError};
use onav_bus::{monotonic_ns, MocapFrame};
use onav_logger::Recovery;
use onav_rt::sched::sleep_until_ns;
use serde::Deserialize;

use crate::source::FrameSource;

/// How long `onav-replay play` waits for a loop by default, s.
pub const DEFAULT_WAIT_FOR_LOOP_S: f64 = 5.0;

/// The `[replay]` table of a stack config (see the module doc), validated.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlayTable {
    /// The source to play.
    pub file: PathBuf,
    /// Playback speed (1 = recorded timing, 0 = as fast as possible).
    #[serde(default = "default_speed")]
    pub speed: f64,
    /// Skip this much of the source's start, s.
    #[serde(default)]
    pub start: f64,
    /// Play at most this long, s.
    #[serde(default)]
    pub duration: Option<f64>,
    /// Start over at the end, until stopped.
    #[serde(default, rename = "loop")]
    pub looped: bool,
    /// Frame rate for ETH/UCY files, Hz.
    #[serde(default = "default_rate_hz")]
    pub rate_hz: f64,
    /// How long to wait for a loop before refusing to play, s (0: do not wait).
    #[serde(default = "default_wait_for_loop_s")]
    pub wait_for_loop_s: f64,
}

fn default_speed() -> f64 {
    1.0
}
fn default_rate_hz() -> f64 {
    100.0
}
fn default_wait_for_loop_s() -> f64 {
    DEFAULT_WAIT_FOR_LOOP_S
}

/// A refused `[replay]` table.
#[derive(Debug, thiserror::Error)]
pub enum PlayTableError {
    /// The file could not be read.
    #[error("replay table {path}: {source}")]
    Read {
        /// The file.
        path: String,
        /// The OS error.
        source: std::io::Error,
    },
    /// Not TOML of this shape (an unknown key, a wrong type), as the parser says it.
    #[error("replay table: {0}")]
    Parse(String),
    /// `rate_hz` is not a positive rate.
    #[error("replay table: rate_hz must be a positive rate, got {0}")]
    Rate(f64),
    /// `wait_for_loop_s` is negative or not a number of seconds.
    #[error("replay table: wait_for_loop_s must be zero or positive seconds, got {0}")]
    WaitForLoop(f64),
}

impl PlayTable {
    /// Parses and validates the table's text (the `[replay]` table as its own file).
    pub fn from_toml_str(text: &str) -> Result<PlayTable, PlayTableError> {
        let table: PlayTable =
            toml::from_str(text).map_err(|e| PlayTableError::Parse(e.to_string()))?;
        table.validate()?;
        Ok(table)
    }

    /// Reads, parses and validates a table file.
    pub fn load(path: &Path) -> Result<PlayTable, PlayTableError> {
        let text = std::fs::read_to_string(path).map_err(|source| PlayTableError::Read {
            path: path.display().to_string(),
            source,
        })?;
        PlayTable::from_toml_str(&text)
    }

    /// Checks every value, naming the bad key.
    pub fn validate(&self) -> Result<(), PlayTableError> {
        self.options().validate().map_err(|e| {
            // The table's keys are named without the command line's dashes.
            PlayTableError::Parse(e.to_string().replace("--", ""))
        })?;
        if !(self.rate_hz.is_finite() && self.rate_hz > 0.0) {
            return Err(PlayTableError::Rate(self.rate_hz));
        }
        self.wait_for_loop()?;
        Ok(())
    }

    /// The play options the table gives.
    pub fn options(&self) -> PlayOptions {
        PlayOptions {
            speed: self.speed,
            start_s: self.start,
            duration_s: self.duration,
            looped: self.looped,
        }
    }

    /// `wait_for_loop_s` as a duration.
    pub fn wait_for_loop(&self) -> Result<Duration, PlayTableError> {
        Duration::try_from_secs_f64(self.wait_for_loop_s)
            .map_err(|_| PlayTableError::WaitForLoop(self.wait_for_loop_s))
    }
}

/// Waits up to `timeout` for an `onav-loop` ticking on `bus` (a TickTiming published on
/// `onav/control/timing` no earlier than a second before the wait began), or until `stop` is
/// set; returns whether one was seen.
pub fn wait_for_loop(bus: &Bus, timeout: Duration, stop: &AtomicBool) -> Result<bool, BusError> {
    let mut timing = bus.timing_subscriber()?;
    let started = monotonic_ns();
    let recent = started.saturating_sub(1_000_000_000);
    let end = started.saturating_add(u64::try_from(timeout.as_nanos()).unwrap_or(u64::MAX));
    loop {
        while let Some(t) = timing.try_recv()? {
            if t.publish_ns >= recent {
                return Ok(true);
            }
        }
        let now = monotonic_ns();
        if now >= end || stop.load(Ordering::Relaxed) {
            return Ok(false);
        }
        timing.wait(Duration::from_nanos((end - now).min(50_000_000)))?;
    }
}

/// How to play.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlayOptions {
    /// Playback speed (1 = recorded timing, 0 = as fast as possible).
    pub speed: f64,
    /// Skip this much of the source's start, s.
    pub start_s: f64,
    /// Play at most this long (source time), s.
    pub duration_s: Option<f64>,
    /// Start over at the end, until stopped.
    pub looped: bool,
}

impl Default for PlayOptions {
    fn default() -> Self {
        PlayOptions {
            speed: 1.0,
            start_s: 0.0,
            duration_s: None,
            looped: false,
        }
    }
}

/// A refused option.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum PlayOptionsError {
    /// `--speed` negative or not finite.
    #[error("--speed must be 0 (as fast as possible) or positive, got {0}")]
    Speed(f64),
    /// `--start` negative or not finite.
    #[error("--start must be zero or positive seconds, got {0}")]
    Start(f64),
    /// `--duration` not positive.
    #[error("--duration must be positive seconds, got {0}")]
    Duration(f64),
}

impl PlayOptions {
    /// Checks every option, naming the bad one.
    pub fn validate(&self) -> Result<(), PlayOptionsError> {
        if !(self.speed.is_finite() && self.speed >= 0.0) {
            return Err(PlayOptionsError::Speed(self.speed));
        }
        if !(self.start_s.is_finite() && self.start_s >= 0.0) {
            return Err(PlayOptionsError::Start(self.start_s));
        }
        if let Some(d) = self.duration_s {
            if !(d.is_finite() && d > 0.0) {
                return Err(PlayOptionsError::Duration(d));
            }
        }
        Ok(())
    }
}

/// Where the playback is (handed to the progress callback after each frame).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Progress {
    /// Frames published.
    pub frames: u64,
    /// Source time of the last frame, relative to `--start`, s.
    pub position_s: f64,
    /// Publish rate so far, frames per second of wall time.
    pub rate_hz: f64,
    /// How late the last publish was against its deadline, ns.
    pub lateness_ns: u64,
    /// The latest so far, ns.
    pub max_lateness_ns: u64,
    /// Completed passes (with `--loop`).
    pub loops: u64,
}

/// What a playback did.
#[derive(Debug, Clone)]
pub struct PlayStats {
    /// Frames published.
    pub frames: u64,
    /// Passes over the source (1 without `--loop`).
    pub loops: u64,
    /// Lateness of each publish against its deadline, ns.
    pub lateness: Histogram<u64>,
    /// Wall time from the first deadline to the last publish, ns.
    pub elapsed_ns: u64,
    /// CLOCK_MONOTONIC of the first deadline.
    pub started_ns: u64,
    /// How much of the last pass's file was read (MCAP sources).
    pub recovery: Option<Recovery>,
    /// Stopped by the stop flag.
    pub interrupted: bool,
    /// Stopped at `duration_s` or by the stop flag before the source's end (the recovery then
    /// counts what was read so far, not the whole file).
    pub stopped_early: bool,
}

/// Playback failed.
#[derive(Debug, thiserror::Error)]
pub enum PlayError<E: std::error::Error + 'static> {
    /// An option is refused.
    #[error(transparent)]
    Options(#[from] PlayOptionsError),
    /// Opening the source failed.
    #[error("opening the source: {0}")]
    Source(String),
    /// Publishing failed.
    #[error("publishing a frame: {0}")]
    Publish(#[source] E),
}

/// A fresh histogram for nanosecond values from 1 ns to 1 hour, 3 significant digits.
pub fn ns_histogram() -> Histogram<u64> {
    // Constant bounds within hdrhistogram's limits (not input): creation cannot fail.
    Histogram::new_with_bounds(1, 3_600_000_000_000, 3).expect("valid constant bounds")
}

/// Plays the frames of `open()` (called again for each `--loop` pass) through `publish`,
/// calling `progress` after each frame, until the source ends, `options.duration_s` is
/// played, or `stop` is set.
pub fn play<E, O, P, G>(
    mut open: O,
    options: &PlayOptions,
    stop: &AtomicBool,
    mut publish: P,
    mut progress: G,
) -> Result<PlayStats, PlayError<E>>
where
    E: std::error::Error + 'static,
    O: FnMut() -> Result<Box<dyn FrameSource>, String>,
    P: FnMut(&mut MocapFrame) -> Result<(), E>,
    G: FnMut(&Progress),
{
    options.validate()?;
    let skip_ns = (options.start_s * 1e9).round() as u64;
    let end_ns = options.duration_s.map(|d| (d * 1e9).round() as u64);
    let started_ns = monotonic_ns();
    let mut stats = PlayStats {
        frames: 0,
        loops: 0,
        lateness: ns_histogram(),
        elapsed_ns: 0,
        started_ns,
        recovery: None,
        interrupted: false,
        stopped_early: false,
    };
    let mut max_late = 0u64;
    // Source time (after the skip) where the current pass starts, ns.
    let mut pass_offset_ns = 0u64;
    'passes: loop {
        let mut source = open().map_err(PlayError::Source)?;
        let mut last_t = 0u64;
        let mut period = 0u64;
        let mut any = false;
        for timed in source.by_ref() {
            if timed.t_ns < skip_ns {
                continue;
            }
            let t = timed.t_ns - skip_ns;
            if end_ns.is_some_and(|e| pass_offset_ns + t > e) {
                stats.stopped_early = true;
                stats.recovery = source.recovery().cloned();
                break 'passes;
            }
            if stop.load(Ordering::Relaxed) {
                stats.interrupted = true;
                stats.stopped_early = true;
                stats.recovery = source.recovery().cloned();
                break 'passes;
            }
            if any {
                period = t.saturating_sub(last_t).max(1);
            }
            last_t = t;
            any = true;
            let source_t = pass_offset_ns + t;
            let deadline = if options.speed > 0.0 {
                started_ns + (source_t as f64 / options.speed) as u64
            } else {
                monotonic_ns()
            };
            sleep_until_ns(deadline);
            let mut frame = timed.frame;
            let now = monotonic_ns();
            frame.receive_time_ns = now;
            publish(&mut frame).map_err(PlayError::Publish)?;
            let late = now.saturating_sub(deadline);
            max_late = max_late.max(late);
            let _ = stats.lateness.record(late.max(1));
            stats.frames += 1;
            let elapsed = now.saturating_sub(started_ns).max(1);
            stats.elapsed_ns = elapsed;
            progress(&Progress {
                frames: stats.frames,
                position_s: source_t as f64 * 1e-9,
                rate_hz: stats.frames as f64 / (elapsed as f64 * 1e-9),
                lateness_ns: late,
                max_lateness_ns: max_late,
                loops: stats.loops,
            });
        }
        stats.loops += 1;
        stats.recovery = source.recovery().cloned();
        if !options.looped || !any || stop.load(Ordering::Relaxed) {
            stats.interrupted = stop.load(Ordering::Relaxed);
            break;
        }
        pass_offset_ns += last_t + period.max(1);
    }
    Ok(stats)
}
