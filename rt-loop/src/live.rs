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
use onav_nav::watchdog::{FrameCheck, Health, Transition, Watchdog, WatchdogConfig};
use onav_rt::sched::{PeriodicTimer, RtSettings, RtSettingsError, TimerError};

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

/// What stopped the loop.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StopReason {
    /// SIGINT or SIGTERM (the stop flag).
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
    /// The newest frame, copied straight out of shared memory by
    /// [`Subscriber::latest_into`] (one 3 KiB copy per tick, none through return values).
    frame: MocapFrame,
    cmd: Publisher<DriveCommand, S>,
    state: Publisher<NavState, S>,
    timing: Publisher<TickTiming, S>,
    events: Publisher<TrialEvent, S>,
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
            frame: MocapFrame::EMPTY,
            cmd: bus.cmd_publisher()?,
            state: bus.state_publisher()?,
            timing: bus.timing_publisher()?,
            events: bus.events_publisher()?,
        })
    }

    /// The loop period, ns.
    pub fn period_ns(&self) -> u64 {
        self.period_ns
    }

    /// The watchdog's verdict.
    pub fn health(&self) -> Health {
        self.watchdog.health()
    }

    fn event(&mut self, kind: TrialEventKind, reason: &str) -> Result<(), BusError> {
        let mut event = TrialEvent::new(kind, Origin::Loop, self.tick, reason);
        self.events.publish(&mut event).map(|_| ())
    }

    /// One tick: `deadline_ns` is what the loop slept until, `wake_ns` when it woke,
    /// `overruns` the deadlines missed so far.
    pub fn tick(
        &mut self,
        deadline_ns: u64,
        wake_ns: u64,
        overruns: u64,
    ) -> Result<TickOutcome, LoopError> {
        let fresh = self.frames.latest_into(&mut self.frame)?;
        let input_received_ns = monotonic_ns();
        let frame = fresh.then_some(&self.frame);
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
        let transition = self.watchdog.update(input_received_ns, check);
        if !self.core.arrived {
            match transition {
                Transition::Started => self.event(TrialEventKind::Start, "first valid frame")?,
                Transition::Entered(cause) => {
                    self.event(TrialEventKind::FailsafeEntered, cause.as_str())?
                }
                Transition::Left => {
                    self.event(TrialEventKind::FailsafeLeft, "fresh valid frames")?
                }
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
            self.event(TrialEventKind::GoalReached, "goal reached")?;
        }
        let compute_done_ns = monotonic_ns();
        self.cmd.publish(&mut command)?;
        let publish_ns = command.stamp_ns;
        self.state.publish(&mut nav)?;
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
            ..TickTiming::default()
        };
        self.timing.publish(&mut timing)?;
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

    /// Commands zero (hold) and publishes the Stop event with `reason`.
    pub fn stop(&mut self, reason: &str) -> Result<(), LoopError> {
        let mut command = DriveCommand::zero(DriveMode::Hold);
        command.tick = self.tick;
        self.cmd.publish(&mut command)?;
        self.event(TrialEventKind::Stop, reason)?;
        Ok(())
    }

    /// Runs until `stop` is set or `duration` elapses, then commands zero and publishes Stop.
    pub fn run(
        &mut self,
        stop: &AtomicBool,
        duration: Option<Duration>,
    ) -> Result<StopReason, LoopError> {
        let started = monotonic_ns();
        let end = duration
            .map(|d| started.saturating_add(u64::try_from(d.as_nanos()).unwrap_or(u64::MAX)));
        let reason = match self.mode {
            LoopMode::Periodic => {
                let mut timer = PeriodicTimer::new(Duration::from_nanos(self.period_ns))?;
                loop {
                    if stop.load(Ordering::Relaxed) {
                        break StopReason::Signal;
                    }
                    if end.is_some_and(|e| monotonic_ns() >= e) {
                        break StopReason::Duration;
                    }
                    if self.arrival_done() {
                        break StopReason::Arrived;
                    }
                    let wake = timer.wait();
                    self.tick(wake.deadline_ns, wake.wake_ns, timer.overruns())?;
                }
            }
            LoopMode::FrameTriggered => {
                let timeout = Duration::from_nanos(self.watchdog.config().stale_after_ns);
                loop {
                    if stop.load(Ordering::Relaxed) {
                        break StopReason::Signal;
                    }
                    if end.is_some_and(|e| monotonic_ns() >= e) {
                        break StopReason::Duration;
                    }
                    if self.arrival_done() {
                        break StopReason::Arrived;
                    }
                    self.frames.wait(timeout)?;
                    let wake_ns = monotonic_ns();
                    self.tick(wake_ns, wake_ns, 0)?;
                }
            }
        };
        self.stop(reason.as_str())?;
        Ok(reason)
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
