//! The drive process: `onav/robot/cmd` in, velocity commands out on DDS, with the stream rules
//! of [`crate::stream`].
//!
//! The loop sleeps on the command service's event (never busy-polling), bounded by the next
//! keep-alive and by a short idle bound so a shutdown request is seen within 20 ms. Each new
//! command is decided and written at once; with no new command for one stream period
//! (`1 / rate_hz`) the current output is decided again and re-written, which is also when a
//! loss of the loop is noticed (zero once, then silence). On shutdown a zero is written, and
//! the process waits (up to 0.5 s) for the matched readers to acknowledge it.
//!
//! Every velocity written to DDS is published, as written, on `onav/robot/sent`
//! ([`SentCommand`]: the velocity after the limits, why it was sent (stream, keep-alive, zero
//! on failsafe, on loss of the loop, on shutdown), the DriveCommand it came from, the header
//! stamp of a `TwistStamped`), so the log's `/cmd_vel` is what the robot was sent. A write that
//! fails sent nothing and publishes nothing (it is counted in [`RunStats::write_failures`]).
//!
//! `TwistStamped` stamps are Unix time: the write's CLOCK_MONOTONIC stamp plus one clock offset
//! the drive measures itself when it starts ([`WallClock::measure`]) and holds, so the stamps
//! never step if NTP or PTP slews the clock. Its own, not the logger's: the drive must stamp
//! right whether or not a logger runs, and however the two are started or restarted, with no
//! channel between them; two offsets measured on one host differ only by what the clock was
//! slewed between the two measurements. The stamp it wrote is in each [`SentCommand`].
//!
//! Trial events (`onav/trial/events`, origin `drive`, kind `note`) mark the start, a loss of
//! the loop, its return and the shutdown; when the event service has no room for another
//! publisher the drive runs without them.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use onav_bus::clock::WallClock;
use onav_bus::ipc::{Bus, BusError, Publisher, Subscriber};
use onav_bus::{
    monotonic_ns, Actuator, DriveCommand, DriveMode, Origin, SentCommand, SentWhy, TrialEvent,
    TrialEventKind,
};

use crate::config::{DriveConfig, MessageType};
use crate::dds::{CmdVelPublisher, DdsOpenError};
use crate::stream::{decide, limit_interval, Latest, StreamState, Velocity, Why};

/// The drive's iceoryx2 node name.
pub const NODE_NAME: &str = "onav-drive";
/// Longest sleep between two looks at the shutdown flag.
pub const IDLE_WAIT: Duration = Duration::from_millis(20);
/// Failed sleeps in a row (each interrupted by a signal) before the drive gives up.
const MAX_WAIT_FAILURES: u32 = 100;
/// Longest wait for the readers' acknowledgement of the last zero.
pub const SHUTDOWN_ACK_WAIT: Duration = Duration::from_millis(500);

/// Why the drive could not run.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The DDS writer could not be opened.
    #[error(transparent)]
    Dds(#[from] DdsOpenError),
    /// The command subscriber could not be opened or read.
    #[error(transparent)]
    Bus(#[from] BusError),
}

/// Counters of one run, printed at exit.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RunStats {
    /// Commands received from the loop.
    pub commands: u64,
    /// Commands lost on the bus (seq gaps).
    pub gaps: u64,
    /// Velocities written to DDS (including keep-alives and zeros).
    pub written: u64,
    /// Of those, re-sent with no new command (keep-alives).
    pub keep_alives: u64,
    /// Zeros written because of a stop mode, an unknown mode or a non-finite command.
    pub stop_zeros: u64,
    /// Outputs held to the speed or acceleration limits.
    pub limited: u64,
    /// Losses of the loop (zero, then silence).
    pub losses: u64,
    /// DDS writes that failed.
    pub write_failures: u64,
    /// Readers matched when the run ended.
    pub matched_readers: u64,
}

impl std::fmt::Display for RunStats {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "commands={} gaps={} written={} keep_alives={} stop_zeros={} limited={} losses={} write_failures={} matched_readers={}",
            self.commands,
            self.gaps,
            self.written,
            self.keep_alives,
            self.stop_zeros,
            self.limited,
            self.losses,
            self.write_failures,
            self.matched_readers
        )
    }
}

fn seconds(ns: u64) -> f64 {
    ns as f64 * 1e-9
}

/// The drive's loop state around the pure [`decide`].
struct Drive<'a> {
    config: &'a DriveConfig,
    publisher: &'a CmdVelPublisher,
    events: Option<Publisher<TrialEvent>>,
    sent: Publisher<SentCommand>,
    actuator: Actuator,
    clock: WallClock,
    period_ns: u64,
    state: StreamState,
    newest: Option<(DriveCommand, u64)>,
    value_since_ns: u64,
    due_ns: Option<u64>,
    last_why: Option<Why>,
    stats: RunStats,
}

impl Drive<'_> {
    fn note(&mut self, text: &str) {
        let tick = self.newest.map_or(0, |(c, _)| c.tick);
        if let Some(events) = self.events.as_mut() {
            let mut event = TrialEvent::new(TrialEventKind::Note, Origin::Drive, tick, text);
            if let Err(e) = events.publish(&mut event) {
                tracing::warn!("cannot publish a trial event: {e}");
            }
        }
    }

    /// Writes one velocity and publishes what was written; a failure is counted (and logged
    /// now and then), and the stream goes on: the next keep-alive tries again.
    fn write(&mut self, velocity: Velocity, why: SentWhy, limited: bool) {
        let stamp_ns = monotonic_ns();
        match self
            .publisher
            .publish_stamped(velocity, self.clock.to_unix_ns(stamp_ns))
        {
            Ok(header_stamp_ns) => {
                self.stats.written += 1;
                let mut sent = SentCommand::new(self.actuator, why, velocity.v, velocity.omega);
                if let Some((command, _)) = &self.newest {
                    sent = sent.from_command(command);
                }
                sent.limited = u32::from(limited);
                sent.header_stamp_ns = header_stamp_ns;
                sent.stamp_ns = stamp_ns;
                if let Err(e) = self.sent.publish(&mut sent) {
                    tracing::warn!("cannot publish what was sent: {e}");
                }
            }
            Err(e) => {
                self.stats.write_failures += 1;
                if self.stats.write_failures == 1 || self.stats.write_failures.is_multiple_of(1000)
                {
                    tracing::warn!("{e} ({} failed so far)", self.stats.write_failures);
                }
            }
        }
    }

    /// Decides and writes the output at `now`; `fresh` when a new command just arrived.
    fn step(&mut self, now: u64, fresh: bool) {
        let latest = self.newest.map(|(command, received)| Latest {
            command,
            age_s: seconds(now.saturating_sub(received)),
        });
        let since_change = match self.state {
            StreamState::Streaming(_) => Some(seconds(now.saturating_sub(self.value_since_ns))),
            StreamState::Silent => None,
        };
        let dt_s = limit_interval(since_change, self.config.period_s());
        let step = decide(
            &self.config.limits(),
            self.config.command_timeout_s,
            latest.as_ref(),
            self.state,
            dt_s,
        );
        if let Some(velocity) = step.publish {
            let same = match self.state {
                StreamState::Streaming(previous) => {
                    previous.v.to_bits() == velocity.v.to_bits()
                        && previous.omega.to_bits() == velocity.omega.to_bits()
                }
                StreamState::Silent => false,
            };
            if !same {
                self.value_since_ns = now;
            }
            let why = match step.why {
                Why::LossOfLoop => SentWhy::ZeroOnLoss,
                Why::Stop(DriveMode::Failsafe) | Why::UnknownMode(_) | Why::NonFinite => {
                    SentWhy::ZeroOnFailsafe
                }
                _ if !fresh => SentWhy::KeepAlive,
                _ => SentWhy::Stream,
            };
            self.write(velocity, why, step.why == Why::Limited);
            if !fresh {
                self.stats.keep_alives += 1;
            }
        }
        match step.why {
            Why::Stop(_) | Why::UnknownMode(_) | Why::NonFinite => self.stats.stop_zeros += 1,
            Why::Limited => self.stats.limited += 1,
            Why::LossOfLoop => self.stats.losses += 1,
            Why::Follow | Why::Lost | Why::NoCommand => {}
        }
        if self.last_why != Some(step.why) {
            self.report(step.why);
            self.last_why = Some(step.why);
        }
        self.state = step.next;
        self.schedule(now, fresh);
    }

    fn report(&mut self, why: Why) {
        match why {
            Why::LossOfLoop => {
                let text = format!(
                    "loss of the loop: no command for {} s; zero sent, stream stopped",
                    self.config.command_timeout_s
                );
                tracing::warn!("{text}");
                self.note("drive: loss of the loop, zero sent, stream stopped");
            }
            Why::Follow | Why::Limited if matches!(self.last_why, Some(Why::Lost)) => {
                tracing::info!("the loop is back: streaming again");
                self.note("drive: the loop is back, streaming");
            }
            Why::Follow => tracing::debug!("following the loop's command"),
            Why::Limited => tracing::debug!("command held to the platform limits"),
            Why::Stop(mode) => tracing::info!("mode {}: streaming zero", mode.as_str()),
            Why::UnknownMode(code) => {
                tracing::warn!("unknown drive mode code {code}: streaming zero")
            }
            Why::NonFinite => tracing::warn!("non-finite velocity in a run command: zero"),
            Why::Lost | Why::NoCommand => {}
        }
    }

    /// The next moment something is due without a new command (keep-alive or loss check).
    fn due(&self) -> Option<u64> {
        self.due_ns
    }

    /// Schedules the next keep-alive after a step at `now`: one period after a new command
    /// (the stream follows the loop's phase), else one period after the last keep-alive was due
    /// (late wake-ups do not stretch the stream), never in the past. None while silent.
    fn schedule(&mut self, now: u64, fresh: bool) {
        self.due_ns = match self.state {
            StreamState::Silent => None,
            StreamState::Streaming(_) => Some(match self.due_ns {
                Some(due) if !fresh && due + self.period_ns > now => due + self.period_ns,
                _ => now + self.period_ns,
            }),
        };
    }
}

/// Runs the drive until `shutdown` becomes true: opens the DDS writer and the command
/// subscriber, calls `on_ready` (the binary prints `READY` there), streams, and on shutdown
/// writes a zero and waits for its acknowledgement. Returns the run's counters.
pub fn run(
    config: &DriveConfig,
    bus: &Bus,
    shutdown: &AtomicBool,
    on_ready: impl FnOnce(&CmdVelPublisher),
) -> Result<RunStats, RunError> {
    let publisher = CmdVelPublisher::open(config)?;
    run_with(config, bus, &publisher, shutdown, on_ready)
}

/// [`run`] with a writer opened by the caller (benchmarks keep the DDS side in their hands).
pub fn run_with(
    config: &DriveConfig,
    bus: &Bus,
    publisher: &CmdVelPublisher,
    shutdown: &AtomicBool,
    on_ready: impl FnOnce(&CmdVelPublisher),
) -> Result<RunStats, RunError> {
    let mut commands: Subscriber<DriveCommand> = bus.cmd_subscriber()?;
    let sent = bus.sent_publisher()?;
    let events = match bus.events_publisher() {
        Ok(p) => Some(p),
        Err(e) => {
            tracing::warn!("running without trial events: {e}");
            None
        }
    };
    let mut drive = Drive {
        config,
        publisher,
        events,
        sent,
        actuator: match publisher.message() {
            MessageType::Twist => Actuator::Ros2Twist,
            MessageType::TwistStamped => Actuator::Ros2TwistStamped,
        },
        clock: WallClock::measure(),
        period_ns: (1e9 / config.rate_hz) as u64,
        state: StreamState::Silent,
        newest: None,
        value_since_ns: 0,
        due_ns: None,
        last_why: None,
        stats: RunStats::default(),
    };
    let start = format!(
        "drive: {} on {} (DDS {}, domain {}), at least {} Hz",
        config.message.ros_type(),
        config.ros_topic(),
        publisher.topic(),
        config.domain_id,
        config.rate_hz
    );
    tracing::info!("{start}");
    // Trial event reasons hold 64 bytes.
    drive.note(&format!(
        "drive: {} on {}, domain {}",
        config.message.name(),
        config.ros_topic(),
        config.domain_id
    ));
    on_ready(publisher);

    // Whatever ends the stream (shutdown, or a bus failure), the last output is a zero.
    let streamed = stream(&mut drive, &mut commands, shutdown);
    drive.write(Velocity::ZERO, SentWhy::ZeroOnShutdown, false);
    match publisher.wait_for_acknowledgments(SHUTDOWN_ACK_WAIT) {
        Ok(true) => {}
        Ok(false) => {
            tracing::warn!("the final zero was not acknowledged within {SHUTDOWN_ACK_WAIT:?}")
        }
        Err(e) => tracing::warn!("waiting for the final zero's acknowledgement: {e}"),
    }
    drive.note(if streamed.is_ok() {
        "drive: shutdown, zero sent"
    } else {
        "drive: bus failure, zero sent, stopping"
    });
    drive.stats.commands = commands.received();
    drive.stats.gaps = commands.gaps();
    drive.stats.matched_readers = publisher.matched_readers() as u64;
    streamed.map(|()| drive.stats)
}

/// The stream loop of [`run_with`], until `shutdown` (Ok) or a bus failure (Err).
fn stream(
    drive: &mut Drive<'_>,
    commands: &mut Subscriber<DriveCommand>,
    shutdown: &AtomicBool,
) -> Result<(), RunError> {
    let mut wait_failures = 0u32;
    while !shutdown.load(Ordering::SeqCst) {
        let now = monotonic_ns();
        let due = drive.due();
        let wait = due
            .map_or(IDLE_WAIT, |d| Duration::from_nanos(d.saturating_sub(now)))
            .min(IDLE_WAIT);
        if !wait.is_zero() {
            match commands.wait(wait) {
                Ok(_) => wait_failures = 0,
                // A signal (SIGINT, SIGTERM) interrupts the sleep: look at the flag again.
                Err(BusError::Wait { .. }) if wait_failures < MAX_WAIT_FAILURES => {
                    wait_failures += 1;
                    continue;
                }
                Err(e) => return Err(e.into()),
            }
        }
        let received = commands.latest()?;
        let now = monotonic_ns();
        let fresh = match received {
            Some(command) => {
                // Its age counts from the loop's publish stamp (CLOCK_MONOTONIC, this host), so
                // a command handed over as history by a loop that has since died is stale at
                // once, not replayed for a timeout. A stamp from the future counts as now.
                drive.newest = Some((command, command.stamp_ns.min(now)));
                true
            }
            None => false,
        };
        if fresh || due.is_some_and(|d| now >= d) {
            drive.step(now, fresh);
        }
        // Takes the writer's status events: logs readers matching, leaving, or asking for an
        // incompatible QoS.
        drive.publisher.matched_readers();
    }

    Ok(())
}
