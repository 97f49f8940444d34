//! The live loop (the `onav-loop` process): config, and the tick that turns the newest mocap frame
//! into a DriveCommand, a NavState and a TickTiming, with the watchdog in between.
//!
//! Config keys (TOML, [`LoopConfig`]):
//!
//! | key | meaning | default |
//! |---|---|---|
//! | `rate_hz` or `period_s` | loop rate (at most 1 kHz); the law's dt is the period | 100 Hz |
//! | `robot` | robot body name | required |
//! | `humans` | human body names | every other body |
//! | `goal` | `[x, y]` in the lab frame, m | required |
//! | `stale_after_s` | watchdog: no fresh frame this long -> failsafe (never below 3 periods) | 0.05 |
//! | `mode` | `"periodic"` (own timer) or `"frame-triggered"` (tick on each new frame) | periodic |
//! | `stop_after_arrival_s` | the loop stops (Stop event) this long after the goal is reached | never |
//! | `[nav]` | the law's parameters ([`NavConfig`]) | preset `deadlock` |
//! | `[safety]` | the speed governor ([`SafetyConfig`], `onav_nav::safety`) | off |
//! | `[rt]` | real-time settings ([`RtSettings`]) | none |
//!
//! Per tick: the newest frame (non-blocking), the watchdog, the observation, the law's step, then
//! DriveCommand, NavState and TickTiming; TrialEvents on start (first valid frame), goal reached,
//! failsafe entered/left and stop. Before the first valid frame the mode is hold; after arrival it
//! stays arrived with a zero command until stopped. Nothing on the per-tick path allocates.
//! What a tick does with the law's state (hold, failsafe reset, arrival latch) is the pure
//! [`LoopLaw::step`], which `onav-replay resim` calls too, so a logged trial re-simulates
//! through the very code that ran.
//!
//! In frame-triggered mode the loop sleeps on the mocap service's event (the subscriber's
//! listener, [`onav_bus::Subscriber::wait`]) and ticks on each new frame, or after `stale_after`
//! without one so the watchdog still trips; `TickTiming.deadline_ns` is then the wake time.
//!
//! # Every exit commands zero
//!
//! Whatever ends [`LiveLoop::run`] (the stop flag, the duration, arrival, an error, a panic), it
//! publishes a zero DriveCommand (mode hold) and a Stop event naming why ([`StopReason`],
//! `error: ...`, `panic`) on its way out; a panic does it from a guard's `Drop` while the stack
//! unwinds (the release profile keeps `panic = "unwind"` for it). Only a failed DriveCommand
//! publish ends the loop (the robot no longer hears it), and even then the zero is tried. A
//! failed NavState, TickTiming or TrialEvent publish, a failed receive of the frames (the tick
//! goes on without a fresh frame: the watchdog judges) and a failed wait on their event (the
//! loop sleeps its timeout instead) are counted in [`BusFaults`], the first of each kind
//! reported as a warning, never fatal (docs/loop.md).
//!
//! Built with the `fault-injection` feature (the root package's tests enable it; release
//! builds do not), `ONAV_LOOP_FAULT` makes one of these happen on purpose: see
//! [`fault`](mod@fault).

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use nalgebra::Vector2;
use onav_bus::ipc::{IpcService, Service};
use onav_bus::{
    monotonic_ns, Bus, BusError, DriveCommand, DriveMode, MocapFrame, NavState, Origin, Publisher,
    Subscriber, TickTiming, TrialEvent, TrialEventKind, MAX_BODIES,
};
use serde::{Deserialize, Serialize};

use onav_nav::law::{Human, RobotPose};
use onav_nav::observe::{ObserveError, Observer, NO_HUMANS};
use onav_nav::params::{NavConfig, NavParams, ParamError};
use onav_nav::safety::SafetyConfig;
use onav_nav::tick::{HeldInput, LoopLaw};
use onav_nav::watchdog::{FrameCheck, Health, NewFrame, Transition, Watchdog, WatchdogConfig};
use onav_rt::sched::{sleep_until_ns, PeriodicTimer, RtSettings, RtSettingsError, TimerError};

#[cfg(feature = "fault-injection")]
pub mod fault;

/// Fastest loop rate, Hz.
pub const MAX_RATE_HZ: f64 = 1000.0;
/// Loop rate when neither `rate_hz` nor `period_s` is given, Hz.
pub const DEFAULT_RATE_HZ: f64 = 100.0;

/// How the loop is clocked.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum LoopMode {
    /// Its own fixed-period timer on absolute deadlines.
    #[default]
    Periodic,
    /// One tick per new mocap frame (lowest latency).
    FrameTriggered,
}

/// The loop's configuration (see the module docs for the keys).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LoopConfig {
    /// Loop rate, Hz (exclusive with `period_s`).
    #[serde(default)]
    pub rate_hz: Option<f64>,
    /// Loop period, s (exclusive with `rate_hz`).
    #[serde(default)]
    pub period_s: Option<f64>,
    /// The robot body's name.
    pub robot: String,
    /// The human bodies' names; unset: every body but the robot.
    #[serde(default)]
    pub humans: Option<Vec<String>>,
    /// The goal, `[x, y]`, m.
    pub goal: [f64; 2],
    /// Watchdog timeout, s (default 0.05, raised to 3 periods).
    #[serde(default)]
    pub stale_after_s: Option<f64>,
    /// Stop this long after the goal is reached, s; unset: keep commanding zero until stopped.
    #[serde(default)]
    pub stop_after_arrival_s: Option<f64>,
    /// Periodic or frame-triggered.
    #[serde(default)]
    pub mode: LoopMode,
    /// The law's parameters.
    #[serde(default)]
    pub nav: NavConfig,
    /// The speed governor.
    #[serde(default)]
    pub safety: SafetyConfig,
    /// Real-time settings.
    #[serde(default)]
    pub rt: RtSettings,
}

/// A refused configuration, naming the field.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ConfigError {
    /// The TOML does not parse or has unknown keys.
    #[error("loop config: {0}")]
    Parse(String),
    /// Both `rate_hz` and `period_s` are set.
    #[error("loop config: set rate_hz or period_s, not both")]
    RateAndPeriod,
    /// `rate_hz` not in (0, 1000].
    #[error("loop config: rate_hz must be in (0, {MAX_RATE_HZ}], got {0}")]
    Rate(f64),
    /// `period_s` below 1 ms or not finite.
    #[error("loop config: period_s must be at least 0.001 s, got {0}")]
    Period(f64),
    /// `robot` is empty.
    #[error("loop config: robot must name the robot's body")]
    Robot,
    /// A name in `humans` is empty or is the robot's.
    #[error("loop config: humans[{0}] must be a non-empty name other than the robot's")]
    Human(usize),
    /// `goal` is not finite.
    #[error("loop config: goal must be two finite numbers, got {0:?}")]
    Goal([f64; 2]),
    /// `stale_after_s` not positive and finite.
    #[error("loop config: stale_after_s must be positive, got {0}")]
    StaleAfter(f64),
    /// `stop_after_arrival_s` negative or not finite.
    #[error("loop config: stop_after_arrival_s must be zero or positive, got {0}")]
    StopAfterArrival(f64),
    /// The `[nav]` table is refused.
    #[error("loop config: {0}")]
    Nav(#[from] ParamError),
    /// The `[rt]` table is refused.
    #[error("loop config: {0}")]
    Rt(#[from] RtSettingsError),
}

impl LoopConfig {
    /// Parses and validates a TOML config.
    pub fn from_toml_str(text: &str) -> Result<LoopConfig, ConfigError> {
        let config: LoopConfig =
            toml::from_str(text).map_err(|e| ConfigError::Parse(e.to_string()))?;
        config.validate()?;
        Ok(config)
    }

    /// Checks every field, naming the bad one.
    pub fn validate(&self) -> Result<(), ConfigError> {
        match (self.rate_hz, self.period_s) {
            (Some(_), Some(_)) => return Err(ConfigError::RateAndPeriod),
            (Some(r), None) if !(r.is_finite() && r > 0.0 && r <= MAX_RATE_HZ) => {
                return Err(ConfigError::Rate(r))
            }
            (None, Some(p)) if !(p.is_finite() && p >= 1.0 / MAX_RATE_HZ) => {
                return Err(ConfigError::Period(p))
            }
            _ => {}
        }
        if self.robot.is_empty() {
            return Err(ConfigError::Robot);
        }
        if let Some(humans) = &self.humans {
            if let Some(i) = humans.iter().position(|h| h.is_empty() || *h == self.robot) {
                return Err(ConfigError::Human(i));
            }
        }
        if !self.goal.iter().all(|g| g.is_finite()) {
            return Err(ConfigError::Goal(self.goal));
        }
        if let Some(s) = self.stale_after_s {
            if !(s.is_finite() && s > 0.0) {
                return Err(ConfigError::StaleAfter(s));
            }
        }
        if let Some(s) = self.stop_after_arrival_s {
            if !(s.is_finite() && s >= 0.0) {
                return Err(ConfigError::StopAfterArrival(s));
            }
        }
        self.nav_params()?;
        self.rt.validate()?;
        Ok(())
    }

    /// The law's parameters with the governor (`[nav]` and `[safety]`), validated.
    pub fn nav_params(&self) -> Result<NavParams, ParamError> {
        self.nav.resolve_with(&self.safety)
    }

    /// The loop period, ns.
    pub fn period_ns(&self) -> u64 {
        let period_s = match (self.rate_hz, self.period_s) {
            (_, Some(p)) => p,
            (Some(r), None) => 1.0 / r,
            (None, None) => 1.0 / DEFAULT_RATE_HZ,
        };
        (period_s * 1e9).round() as u64
    }

    /// The watchdog settings this config gives.
    pub fn watchdog(&self) -> WatchdogConfig {
        WatchdogConfig::for_period(
            self.period_ns(),
            self.stale_after_s.map(|s| (s * 1e9).round() as u64),
        )
    }
}

/// What stopped the loop (an error or a panic is not a reason [`LiveLoop::run`] returns: the
/// Stop event then says `error: ...` or `panic`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StopReason {
    /// SIGINT, SIGTERM or SIGHUP (the stop flag).
    Signal,
    /// `--duration` elapsed.
    Duration,
    /// `stop_after_arrival_s` passed since the goal was reached.
    Arrived,
}

impl StopReason {
    /// The reason text of the Stop event.
    pub fn as_str(self) -> &'static str {
        match self {
            StopReason::Signal => "signal",
            StopReason::Duration => "duration elapsed",
            StopReason::Arrived => "goal reached",
        }
    }
}

/// A failure of the running loop.
#[derive(Debug, thiserror::Error)]
pub enum LoopError {
    /// The config is refused.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// The bus failed.
    #[error(transparent)]
    Bus(#[from] BusError),
    /// The timer could not be set up.
    #[error(transparent)]
    Timer(#[from] TimerError),
}

/// Bus operations of the loop that failed without ending it (see the module docs), by kind.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct BusFaults {
    /// NavState publishes that failed.
    pub state: u64,
    /// TickTiming publishes that failed.
    pub timing: u64,
    /// TrialEvent publishes that failed (the Stop event's included).
    pub events: u64,
    /// Receives of the mocap frames that failed (those ticks had no fresh frame).
    pub input: u64,
    /// Waits on the frames' event that failed (frame-triggered mode: the loop slept instead).
    pub wait: u64,
}

impl BusFaults {
    /// Whether nothing failed.
    pub fn is_empty(&self) -> bool {
        *self == BusFaults::default()
    }
}

impl std::fmt::Display for BusFaults {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "state={} timing={} events={} input={} wait={}",
            self.state, self.timing, self.events, self.input, self.wait
        )
    }
}

/// The kinds of [`BusFaults`], for the first-failure warning.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum FaultKind {
    State,
    Timing,
    Events,
    Input,
    Wait,
}

impl FaultKind {
    fn what(self) -> &'static str {
        match self {
            FaultKind::State => "NavState publish",
            FaultKind::Timing => "TickTiming publish",
            FaultKind::Events => "TrialEvent publish",
            FaultKind::Input => "mocap frame receive",
            FaultKind::Wait => "wait on the mocap frames' event",
        }
    }
}

/// The newest valid observation, held between frames.
#[derive(Debug, Clone, Copy)]
struct Held {
    robot: RobotPose,
    humans: usize,
    frame_number: u64,
    seq: u64,
    published_ns: u64,
}

/// Counts of what one tick did (for tests and the binary's summary).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TickOutcome {
    /// The mode commanded.
    pub mode: DriveMode,
    /// The command's forward speed.
    pub v: f64,
    /// The command's turn rate.
    pub omega: f64,
    /// The watchdog's change at this tick.
    pub transition: Transition,
}

/// The live loop: its ports (on the bus's service type `S`: inter-process in the `onav-loop`
/// process, in-process in tests that drive it), the law's state, the watchdog.
pub struct LiveLoop<S: Service = IpcService> {
    params: NavParams,
    observer: Observer,
    goal: Vector2<f64>,
    period_ns: u64,
    dt: f64,
    mode: LoopMode,
    watchdog: Watchdog,
    core: LoopLaw,
    humans: [Human; MAX_BODIES],
    held: Option<Held>,
    arrived_at_ns: u64,
    stop_after_arrival_ns: Option<u64>,
    tick: u64,
    frames: Subscriber<MocapFrame, S>,
    /// Where the last tick's frame was read: the address of the sample in shared memory that
    /// [`Subscriber::latest_ref`] lent (0 before any). The frame is read there, never copied.
    input_addr: usize,
    cmd: Publisher<DriveCommand, S>,
    state: Publisher<NavState, S>,
    timing: Publisher<TickTiming, S>,
    events: Publisher<TrialEvent, S>,
    faults: BusFaults,
    #[cfg(feature = "fault-injection")]
    injected: Option<fault::Fault>,
}

impl<S: Service> std::fmt::Debug for LiveLoop<S> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LiveLoop")
            .field("tick", &self.tick)
            .field("health", &self.watchdog.health())
            .finish()
    }
}

impl<S: Service> LiveLoop<S> {
    /// Validates `config` and opens the loop's services on `bus`.
    pub fn open(config: &LoopConfig, bus: &Bus<S>) -> Result<LiveLoop<S>, LoopError> {
        config.validate()?;
        let params = config.nav_params().map_err(ConfigError::from)?;
        let period_ns = config.period_ns();
        Ok(LiveLoop {
            params,
            observer: Observer::new(&config.robot, config.humans.clone()),
            goal: Vector2::new(config.goal[0], config.goal[1]),
            period_ns,
            dt: period_ns as f64 * 1e-9,
            mode: config.mode,
            watchdog: Watchdog::new(config.watchdog()),
            core: LoopLaw::default(),
            humans: NO_HUMANS,
            held: None,
            arrived_at_ns: 0,
            stop_after_arrival_ns: config
                .stop_after_arrival_s
                .map(|s| (s * 1e9).round() as u64),
            tick: 0,
            frames: bus.mocap_subscriber()?,
            input_addr: 0,
            cmd: bus.cmd_publisher()?,
            state: bus.state_publisher()?,
            timing: bus.timing_publisher()?,
            events: bus.events_publisher()?,
            faults: BusFaults::default(),
            #[cfg(feature = "fault-injection")]
            injected: fault::Fault::from_env().map_err(ConfigError::Parse)?,
        })
    }

    /// What failed on the bus so far without ending the loop.
    pub fn faults(&self) -> BusFaults {
        self.faults
    }

    /// Counts a failure that does not end the loop; the first of its kind is reported (on
    /// stderr, through `tracing`), the rest only counted (and summed up at the exit).
    fn count(&mut self, kind: FaultKind, error: &BusError) {
        let n = match kind {
            FaultKind::State => &mut self.faults.state,
            FaultKind::Timing => &mut self.faults.timing,
            FaultKind::Events => &mut self.faults.events,
            FaultKind::Input => &mut self.faults.input,
            FaultKind::Wait => &mut self.faults.wait,
        };
        *n += 1;
        if *n == 1 {
            tracing::warn!(
                "{} failed at tick {}: {error}; counted, the loop goes on (later ones are \
                 only counted)",
                kind.what(),
                self.tick
            );
        }
    }

    /// An injected failure at this point of this tick, if the fault plan says so.
    #[cfg(feature = "fault-injection")]
    fn injected(&self, at: fault::Point) -> Option<BusError> {
        self.injected.as_ref().and_then(|f| f.at(at, self.tick))
    }

    /// Never, without the `fault-injection` feature.
    #[cfg(not(feature = "fault-injection"))]
    #[inline(always)]
    fn injected(&self, _at: fault::Point) -> Option<BusError> {
        None
    }

    /// The address at which the last tick that took a frame read it: inside the sample in
    /// shared memory its publisher wrote (0 before any frame). Only for checking that the frame
    /// was not copied on its way to the law (the copy-count test).
    pub fn input_addr(&self) -> usize {
        self.input_addr
    }

    /// The loop period, ns.
    pub fn period_ns(&self) -> u64 {
        self.period_ns
    }

    /// The watchdog's verdict.
    pub fn health(&self) -> Health {
        self.watchdog.health()
    }

    /// Publishes a TrialEvent; a failure is counted, never returned.
    fn event(&mut self, kind: TrialEventKind, reason: &str) {
        let mut event = TrialEvent::new(kind, Origin::Loop, self.tick, reason);
        let result = match self.injected(fault::Point::Event) {
            Some(e) => Err(e),
            None => self.events.publish(&mut event).map(|_| ()),
        };
        if let Err(e) = result {
            self.count(FaultKind::Events, &e);
        }
    }

    /// One tick: `deadline_ns` is what the loop slept until, `wake_ns` when it woke,
    /// `overruns` the deadlines missed so far. Fails only when the DriveCommand cannot be
    /// published; every other bus failure is counted ([`LiveLoop::faults`]).
    pub fn tick(
        &mut self,
        deadline_ns: u64,
        wake_ns: u64,
        overruns: u64,
    ) -> Result<TickOutcome, LoopError> {
        #[cfg(feature = "fault-injection")]
        if let Some(f) = &self.injected {
            f.panic_at(self.tick);
        }
        let received = match self.injected(fault::Point::Input) {
            Some(e) => Err(e),
            // The newest frame, lent in place from shared memory: read there, never copied.
            None => self.frames.latest_ref(),
        };
        let newest = match received {
            Ok(newest) => newest,
            Err(e) => {
                // No fresh frame this tick: the watchdog judges the input's age as for any
                // tick without one.
                self.count(FaultKind::Input, &e);
                None
            }
        };
        let input_received_ns = monotonic_ns();
        // A new frame received more than stale_after ago is not fresh: judged (and held) as no
        // frame at all (docs/loop.md, the watchdog).
        let received_ns = newest.as_ref().map_or(0, |f| f.receive_time_ns);
        let young = self.watchdog.is_young(input_received_ns, received_ns);
        let frame: Option<&MocapFrame> = newest.as_deref().filter(|_| young);
        if let Some(frame) = frame {
            self.input_addr = frame as *const MocapFrame as usize;
        }
        let check = frame.map(
            |frame| match self.observer.observe(frame, &mut self.humans) {
                Ok((robot, humans)) => {
                    self.held = Some(Held {
                        robot,
                        humans: humans.len(),
                        frame_number: frame.frame_number,
                        seq: frame.seq,
                        published_ns: frame.publish_time_ns,
                    });
                    FrameCheck::Valid
                }
                Err(ObserveError::RobotNotFinite) => FrameCheck::NonFinitePose,
                Err(ObserveError::RobotMissing | ObserveError::RobotNotTracked) => {
                    FrameCheck::RobotNotTracked
                }
            },
        );
        // The sample goes back to its publisher now: what the tick needs of it is in `held`.
        drop(newest);
        let new = check.map(|check| NewFrame::new(check, received_ns));
        let transition = self.watchdog.update(input_received_ns, new);
        if !self.core.arrived {
            match transition {
                Transition::Started => self.event(TrialEventKind::Start, "first valid frame"),
                Transition::Entered(cause) => {
                    self.event(TrialEventKind::FailsafeEntered, cause.as_str())
                }
                Transition::Left => self.event(TrialEventKind::FailsafeLeft, "fresh valid frames"),
                Transition::None => {}
            }
        }

        let input = self.held.map(|held| HeldInput {
            robot: held.robot,
            humans: &self.humans[..held.humans],
            frame_number: held.frame_number,
            seq: held.seq,
        });
        let out = self.core.step(
            self.tick,
            self.watchdog.health(),
            input,
            self.goal,
            &self.params,
            self.dt,
        );
        let (mut command, mut nav) = (out.command, out.nav);
        if out.arrived_now {
            self.arrived_at_ns = input_received_ns;
            self.event(TrialEventKind::GoalReached, "goal reached");
        }
        let compute_done_ns = monotonic_ns();
        if let Some(e) = self.injected(fault::Point::Command) {
            return Err(e.into());
        }
        self.cmd.publish(&mut command)?;
        let publish_ns = command.stamp_ns;
        let published = match self.injected(fault::Point::State) {
            Some(e) => Err(e),
            None => self.state.publish(&mut nav),
        };
        if let Err(e) = published {
            self.count(FaultKind::State, &e);
        }
        let mut timing = TickTiming {
            tick: self.tick,
            deadline_ns,
            wake_ns,
            input_received_ns,
            input_published_ns: self.held.map_or(0, |h| h.published_ns),
            compute_done_ns,
            publish_ns,
            overruns,
            input_gaps: self.frames.gaps(),
            lateness_ns: wake_ns.saturating_sub(deadline_ns),
            ..TickTiming::default()
        };
        let published = match self.injected(fault::Point::Timing) {
            Some(e) => Err(e),
            None => self.timing.publish(&mut timing),
        };
        if let Err(e) = published {
            self.count(FaultKind::Timing, &e);
        }
        self.tick += 1;
        let mode = DriveMode::try_from(command.mode).unwrap_or(DriveMode::Hold);
        Ok(TickOutcome {
            mode,
            v: command.v,
            omega: command.omega,
            transition,
        })
    }

    /// Whether the goal was reached at least `stop_after_arrival_s` ago.
    pub fn arrival_done(&self) -> bool {
        self.core.arrived
            && self
                .stop_after_arrival_ns
                .is_some_and(|after| monotonic_ns() >= self.arrived_at_ns.saturating_add(after))
    }

    /// Whether the goal was reached (the command stays zero, mode arrived).
    pub fn arrived(&self) -> bool {
        self.core.arrived
    }

    /// Commands zero (hold) and, one period later, publishes the Stop event with `reason`:
    /// both are tried; a failed zero is the error returned, a failed event is counted.
    ///
    /// Why the period between them: the logger takes each service's samples in turn (frames,
    /// commands, states, timings, events) and finishes the trial file at the Stop; a Stop
    /// published right behind the zero can be taken in the same pass as the zero, after the
    /// commands were taken, and would close the file without the zero in it.
    pub fn stop(&mut self, reason: &str) -> Result<(), LoopError> {
        let mut command = DriveCommand::zero(DriveMode::Hold);
        command.tick = self.tick;
        let zero = self.cmd.publish(&mut command);
        sleep_until_ns(monotonic_ns().saturating_add(self.period_ns));
        self.event(TrialEventKind::Stop, reason);
        zero?;
        Ok(())
    }

    /// Runs until `stop` is set or `duration` elapses (or arrival, see `stop_after_arrival_s`),
    /// then commands zero and publishes Stop. On an error it commands zero and publishes Stop
    /// (`error: ...`) too before returning it; on a panic a guard does it while unwinding
    /// (`panic`). See the module docs.
    pub fn run(
        &mut self,
        stop: &AtomicBool,
        duration: Option<Duration>,
    ) -> Result<StopReason, LoopError> {
        let guard = ZeroOnUnwind { live: self };
        let ran = guard.live.ticks(stop, duration);
        std::mem::forget(guard);
        match ran {
            Ok(reason) => {
                self.stop(reason.as_str())?;
                Ok(reason)
            }
            Err(e) => {
                // The reason fits the event's text (64 bytes): the whole error goes to stderr.
                let mut reason = String::from("error: ");
                reason.push_str(&e.to_string());
                // The error that ended the loop is the one to return, even if the zero fails.
                let _ = self.stop(&reason);
                Err(e)
            }
        }
    }

    /// The ticks of [`LiveLoop::run`], until a stop reason or an error.
    fn ticks(
        &mut self,
        stop: &AtomicBool,
        duration: Option<Duration>,
    ) -> Result<StopReason, LoopError> {
        let started = monotonic_ns();
        let end = duration
            .map(|d| started.saturating_add(u64::try_from(d.as_nanos()).unwrap_or(u64::MAX)));
        let done = |live: &LiveLoop<S>| {
            if stop.load(Ordering::Relaxed) {
                Some(StopReason::Signal)
            } else if end.is_some_and(|e| monotonic_ns() >= e) {
                Some(StopReason::Duration)
            } else if live.arrival_done() {
                Some(StopReason::Arrived)
            } else {
                None
            }
        };
        match self.mode {
            LoopMode::Periodic => {
                let mut timer = PeriodicTimer::new(Duration::from_nanos(self.period_ns))?;
                loop {
                    if let Some(reason) = done(self) {
                        return Ok(reason);
                    }
                    let wake = timer.wait();
                    self.tick(wake.deadline_ns, wake.wake_ns, timer.overruns())?;
                }
            }
            LoopMode::FrameTriggered => {
                let timeout_ns = self.watchdog.config().stale_after_ns;
                let timeout = Duration::from_nanos(timeout_ns);
                loop {
                    if let Some(reason) = done(self) {
                        return Ok(reason);
                    }
                    let waited = match self.injected(fault::Point::Wait) {
                        Some(e) => Err(e),
                        None => self.frames.wait(timeout),
                    };
                    if let Err(e) = waited {
                        // No event to sleep on: sleep the timeout, so the watchdog still
                        // judges on time and the loop does not spin.
                        self.count(FaultKind::Wait, &e);
                        sleep_until_ns(monotonic_ns().saturating_add(timeout_ns));
                    }
                    let wake_ns = monotonic_ns();
                    self.tick(wake_ns, wake_ns, 0)?;
                }
            }
        }
    }
}

/// Commands zero and publishes Stop (`panic`) when dropped, which [`LiveLoop::run`] lets happen
/// only while a panic unwinds through it (it forgets the guard on every return).
struct ZeroOnUnwind<'a, S: Service> {
    live: &'a mut LiveLoop<S>,
}

impl<S: Service> Drop for ZeroOnUnwind<'_, S> {
    fn drop(&mut self) {
        // Whatever state the panic left the law in, the ports are whole: command zero.
        let _ = self.live.stop("panic");
    }
}

/// The points of a tick where the `fault-injection` feature can make the bus fail.
#[cfg(not(feature = "fault-injection"))]
mod fault {
    /// See `fault::Point` with the feature.
    #[derive(Debug, Clone, Copy)]
    pub(super) enum Point {
        Input,
        Command,
        State,
        Timing,
        Event,
        Wait,
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // Tests may unwrap (shop rule).
mod tests {
    use super::*;

    const BASE: &str = "robot = \"jackal\"\ngoal = [10.0, 0.0]\n";

    #[test]
    fn defaults_give_100_hz_and_a_50_ms_watchdog() {
        let c = LoopConfig::from_toml_str(BASE).unwrap();
        assert_eq!(c.period_ns(), 10_000_000);
        assert_eq!(c.watchdog().stale_after_ns, 50_000_000);
        assert_eq!(c.mode, LoopMode::Periodic);
    }

    #[test]
    fn rate_period_and_mode_parse() {
        let c = LoopConfig::from_toml_str(&format!(
            "{BASE}rate_hz = 1000.0\nmode = \"frame-triggered\"\n[rt]\nmlockall = true\n"
        ))
        .unwrap();
        assert_eq!(c.period_ns(), 1_000_000);
        assert_eq!(c.mode, LoopMode::FrameTriggered);
        assert!(c.rt.mlockall);
        let c =
            LoopConfig::from_toml_str(&format!("{BASE}period_s = 0.02\nstale_after_s = 0.01\n"))
                .unwrap();
        assert_eq!(c.watchdog().stale_after_ns, 60_000_000);
    }

    #[test]
    fn bad_configs_name_the_field() {
        let cases = [
            (format!("{BASE}rate_hz = 2000.0\n"), "rate_hz"),
            (
                format!("{BASE}rate_hz = 10.0\nperiod_s = 0.1\n"),
                "rate_hz or period_s",
            ),
            (format!("{BASE}period_s = 0.0\n"), "period_s"),
            ("robot = \"\"\ngoal = [1.0, 0.0]\n".to_string(), "robot"),
            (format!("{BASE}humans = [\"jackal\"]\n"), "humans[0]"),
            (format!("{BASE}stale_after_s = -1.0\n"), "stale_after_s"),
            (
                format!("{BASE}stop_after_arrival_s = -1.0\n"),
                "stop_after_arrival_s",
            ),
            (
                format!("{BASE}[rt]\nfifo_priority = 0\n"),
                "rt.fifo_priority",
            ),
            (format!("{BASE}[nav]\nd = -1.0\n"), "d"),
            (format!("{BASE}speed = 1.0\n"), "speed"),
            (
                format!("{BASE}[safety]\nttc_stop_s = -1.0\n"),
                "safety.ttc_stop_s",
            ),
            (format!("{BASE}[safety]\nenable = true\n"), "enable"),
        ];
        for (text, field) in cases {
            let err = LoopConfig::from_toml_str(&text).unwrap_err().to_string();
            assert!(err.contains(field), "{field}: {err}");
        }
    }

    /// The `[loop]` table of a shipped stack config.
    fn shipped_loop_table(file: &str) -> String {
        let path = format!("{}/../configs/{file}", env!("CARGO_MANIFEST_DIR"));
        let stack: toml::Table = toml::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
        toml::to_string(&stack["loop"]).unwrap()
    }

    #[test]
    fn the_shipped_stack_configs_loop_tables_are_valid() {
        for file in ["sim.toml", "lab.toml", "lab-vrpn.toml"] {
            let config = LoopConfig::from_toml_str(&shipped_loop_table(file))
                .unwrap_or_else(|e| panic!("{file}: {e}"));
            assert_eq!(config.period_ns(), 10_000_000, "{file}");
            assert_eq!(config.robot, "jackal");
            // The governor: on in the lab, off in the paper's head-on trial.
            let governed = config.nav_params().unwrap().safety.enabled;
            assert_eq!(governed, file.starts_with("lab"), "{file}");
        }
    }
}
