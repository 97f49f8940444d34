//! What `onav top` knows of a running stack: every bus service drained, and the figures it
//! shows computed from what arrived ([`Monitor::snapshot`]).
//!
//! - per channel: the rate (messages with a publish stamp in the last 2 s, per second), the
//!   messages received, and the seq gaps `onav top`'s own subscriber saw; for the mocap frames,
//!   also the frames the loop's subscriber lost (`TickTiming::input_gaps`);
//! - the loop's wake-up lateness (wake - deadline of each `TickTiming`) over the last 10 s:
//!   p50, p99, max, and its overrun count;
//! - the law: mode, the watchdog's state (tripped, with the reason of the last failsafe
//!   event), z, u and the focal human (named from the newest mocap frame);
//! - the processes as the launcher sees them (`ProcessHealth`).

use std::collections::{HashMap, VecDeque};

use onav_bus::ipc::{BusError, Subscriber};
use onav_bus::{
    monotonic_ns, Bus, DriveMode, MocapFrame, NavState, Payload, ProcessHealth, ProcessState,
    TickTiming, TrialEvent, TrialEventKind, NO_FOCAL,
};

/// The window of the rates, ns.
const RATE_WINDOW_NS: u64 = 2_000_000_000;
/// The window of the lateness figures, ns.
const LATENESS_WINDOW_NS: u64 = 10_000_000_000;
/// A loop silent this long is shown as such, ns.
const SILENT_NS: u64 = 500_000_000;

/// The channels shown, in order (bus services).
pub const TOPICS: [&str; 5] = [
    "/onav/mocap/frames",
    "/onav/robot/cmd",
    "/onav/control/state",
    "/onav/control/timing",
    "/onav/trial/events",
];

/// One channel's figures.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ChannelRow {
    /// The topic.
    pub topic: &'static str,
    /// Messages per second over the last 2 s.
    pub rate_hz: f64,
    /// Messages received since `onav top` started.
    pub received: u64,
    /// Seq gaps `onav top`'s subscriber saw (samples it lost).
    pub gaps: u64,
    /// Samples the stack's own consumer lost (the loop's input gaps, for mocap frames).
    pub drops: Option<u64>,
}

/// The loop's timing figures.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LoopFigures {
    /// Ticks in the window.
    pub ticks: usize,
    /// Wake-up lateness p50, p99 and max over the last 10 s, ns.
    pub lateness_ns: Option<(u64, u64, u64)>,
    /// Missed deadlines since the loop started.
    pub overruns: Option<u64>,
    /// The loop's rate, Hz (ticks over the last 2 s).
    pub rate_hz: f64,
}

/// The law's state.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LawFigures {
    /// The mode (`run`, `hold`, `failsafe`, `arrived`), or why there is none.
    pub mode: String,
    /// The watchdog: `ok`, or `TRIPPED (reason)`, or `loop silent`.
    pub watchdog: String,
    /// Opinion z.
    pub z: Option<f64>,
    /// Attention u.
    pub u: Option<f64>,
    /// The focal human (name and id, distance) or `none`.
    pub focal: String,
}

/// One process as the launcher sees it.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ProcessRow {
    /// Its name.
    pub name: String,
    /// Its state (`running`, `restarting`, ...).
    pub state: String,
    /// Its pid (0: not running).
    pub pid: u32,
    /// Times restarted.
    pub restarts: u32,
    /// Last exit code (-1: none, or a signal).
    pub exit_code: i32,
    /// Seconds in its state.
    pub for_s: f64,
}

/// Everything one screen shows.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Snapshot {
    /// The iceoryx2 prefix watched.
    pub prefix: String,
    /// Per channel.
    pub channels: Vec<ChannelRow>,
    /// The loop's timing.
    pub loop_figures: LoopFigures,
    /// The law's state.
    pub law: LawFigures,
    /// The processes (empty: no launcher seen).
    pub processes: Vec<ProcessRow>,
    /// The launcher's pid, when one was seen.
    pub launcher_pid: Option<u32>,
    /// Seconds since the launcher's last health message.
    pub health_age_s: Option<f64>,
}

/// Publish stamps of one channel in the rate window, and its counts.
#[derive(Default)]
struct Rate {
    stamps: VecDeque<u64>,
    received: u64,
    first: Option<u64>,
}

impl Rate {
    fn note(&mut self, stamp: u64) {
        self.received += 1;
        self.first.get_or_insert(stamp);
        self.stamps.push_back(stamp);
    }

    /// Messages per second over the window, or over the time since the first message when
    /// that is shorter (a channel that just started is not shown slow).
    fn rate(&mut self, now: u64) -> f64 {
        let start = now.saturating_sub(RATE_WINDOW_NS);
        while self.stamps.front().is_some_and(|&t| t < start) {
            self.stamps.pop_front();
        }
        let span = self.first.map_or(RATE_WINDOW_NS, |f| {
            now.saturating_sub(f).clamp(1, RATE_WINDOW_NS)
        });
        // Under a tenth of a second the count says little: use the whole window.
        let span = if span < RATE_WINDOW_NS / 20 {
            RATE_WINDOW_NS
        } else {
            span
        };
        self.stamps.len() as f64 * 1e9 / span as f64
    }
}

/// The subscribers of `onav top` and what they brought.
pub struct Monitor {
    prefix: String,
    _bus: Bus,
    mocap: Subscriber<MocapFrame>,
    cmd: Subscriber<onav_bus::DriveCommand>,
    state: Subscriber<NavState>,
    timing: Subscriber<TickTiming>,
    events: Subscriber<TrialEvent>,
    health: Subscriber<ProcessHealth>,
    rates: [Rate; 5],
    /// (wake, lateness) of the ticks in the lateness window.
    lateness: VecDeque<(u64, u64)>,
    last_timing: Option<TickTiming>,
    last_state: Option<NavState>,
    last_health: Option<(u64, ProcessHealth)>,
    failsafe_reason: Option<String>,
    names: HashMap<u32, String>,
}

fn drain<T: Payload + Default>(
    sub: &mut Subscriber<T>,
    mut each: impl FnMut(&T),
) -> Result<(), BusError> {
    let mut value = T::default();
    while sub.try_recv_into(&mut value)? {
        each(&value);
    }
    Ok(())
}

impl Monitor {
    /// Subscribes to every service of the stack under `prefix`.
    pub fn open(prefix: &str) -> Result<Monitor, BusError> {
        let node = format!("onav-top-{}", std::process::id());
        let bus = Bus::open_with_prefix(&node, prefix)?;
        Ok(Monitor {
            prefix: prefix.to_owned(),
            mocap: bus.mocap_subscriber()?,
            cmd: bus.cmd_subscriber()?,
            state: bus.state_subscriber()?,
            timing: bus.timing_subscriber()?,
            events: bus.events_subscriber()?,
            health: bus.health_subscriber()?,
            _bus: bus,
            rates: Default::default(),
            lateness: VecDeque::new(),
            last_timing: None,
            last_state: None,
            last_health: None,
            failsafe_reason: None,
            names: HashMap::new(),
        })
    }

    /// Takes everything pending on every service.
    pub fn poll(&mut self) -> Result<(), BusError> {
        let [mocap_rate, cmd_rate, state_rate, timing_rate, event_rate] = &mut self.rates;
        let names = &mut self.names;
        drain(&mut self.mocap, |f| {
            mocap_rate.note(f.publish_time_ns);
            for body in f.bodies() {
                names
                    .entry(body.id)
                    .or_insert_with(|| body.name().to_owned());
            }
        })?;
        drain(&mut self.cmd, |c| cmd_rate.note(c.stamp_ns))?;
        let last_state = &mut self.last_state;
        drain(&mut self.state, |s| {
            state_rate.note(s.stamp_ns);
            *last_state = Some(*s);
        })?;
        let (lateness, last_timing) = (&mut self.lateness, &mut self.last_timing);
        drain(&mut self.timing, |t| {
            timing_rate.note(t.publish_ns);
            lateness.push_back((t.wake_ns, t.wake_ns.saturating_sub(t.deadline_ns)));
            *last_timing = Some(*t);
        })?;
        let reason = &mut self.failsafe_reason;
        drain(&mut self.events, |e| {
            event_rate.note(e.stamp_ns);
            match e.event_kind() {
                Ok(TrialEventKind::FailsafeEntered) => *reason = Some(e.reason().to_owned()),
                Ok(TrialEventKind::FailsafeLeft | TrialEventKind::Start) => *reason = None,
                _ => {}
            }
        })?;
        let last_health = &mut self.last_health;
        drain(&mut self.health, |h| {
            *last_health = Some((monotonic_ns(), *h))
        })?;
        Ok(())
    }

    /// The figures as of `now` (CLOCK_MONOTONIC ns).
    pub fn snapshot(&mut self, now: u64) -> Snapshot {
        let gaps = [
            self.mocap.gaps(),
            self.cmd.gaps(),
            self.state.gaps(),
            self.timing.gaps(),
            self.events.gaps(),
        ];
        let channels = TOPICS
            .iter()
            .zip(self.rates.iter_mut())
            .zip(gaps)
            .enumerate()
            .map(|(i, ((topic, rate), gaps))| ChannelRow {
                topic,
                rate_hz: rate.rate(now),
                received: rate.received,
                gaps,
                drops: (i == 0)
                    .then(|| self.last_timing.map(|t| t.input_gaps))
                    .flatten(),
            })
            .collect();

        let start = now.saturating_sub(LATENESS_WINDOW_NS);
        while self.lateness.front().is_some_and(|&(wake, _)| wake < start) {
            self.lateness.pop_front();
        }
        let mut late: Vec<u64> = self.lateness.iter().map(|&(_, l)| l).collect();
        late.sort_unstable();
        let pick = |q: f64| late[((late.len() - 1) as f64 * q).round() as usize];
        let loop_figures = LoopFigures {
            ticks: late.len(),
            lateness_ns: (!late.is_empty()).then(|| (pick(0.5), pick(0.99), pick(1.0))),
            overruns: self.last_timing.map(|t| t.overruns),
            rate_hz: self.rates[3].rate(now),
        };

        let silent = self
            .last_state
            .is_none_or(|s| now.saturating_sub(s.stamp_ns) > SILENT_NS);
        let law = match self.last_state {
            None => LawFigures {
                mode: "no loop yet".into(),
                watchdog: "-".into(),
                z: None,
                u: None,
                focal: "-".into(),
            },
            Some(s) => {
                let mode = DriveMode::try_from(s.mode);
                let watchdog = if silent {
                    "loop silent".to_owned()
                } else if mode == Ok(DriveMode::Failsafe) {
                    match &self.failsafe_reason {
                        Some(r) => format!("TRIPPED ({r})"),
                        None => "TRIPPED".to_owned(),
                    }
                } else {
                    "ok".to_owned()
                };
                let focal = if s.focal_id == NO_FOCAL {
                    "none".to_owned()
                } else {
                    let id = u32::try_from(s.focal_id).unwrap_or(u32::MAX);
                    let name = self.names.get(&id).map_or("?", String::as_str);
                    format!("{name} (id {}) chi {:.2} m", s.focal_id, s.chi)
                };
                LawFigures {
                    mode: mode.map_or_else(|e| format!("code {}", e.0), |m| mode_text(m).into()),
                    watchdog,
                    z: Some(s.z),
                    u: Some(s.u),
                    focal,
                }
            }
        };

        let (processes, launcher_pid, health_age_s) = match &self.last_health {
            None => (Vec::new(), None, None),
            Some((at, h)) => (
                h.processes()
                    .iter()
                    .map(|p| ProcessRow {
                        name: p.name().to_owned(),
                        state: p
                            .process_state()
                            .map_or_else(|e| format!("code {}", e.0), |s| state_text(s).into()),
                        pid: p.pid,
                        restarts: p.restarts,
                        exit_code: p.exit_code,
                        for_s: now.saturating_sub(p.since_ns) as f64 / 1e9,
                    })
                    .collect(),
                Some(h.launcher_pid),
                Some(now.saturating_sub(*at) as f64 / 1e9),
            ),
        };
        Snapshot {
            prefix: self.prefix.clone(),
            channels,
            loop_figures,
            law,
            processes,
            launcher_pid,
            health_age_s,
        }
    }
}

/// A mode as `onav top` shows it.
pub fn mode_text(mode: DriveMode) -> &'static str {
    match mode {
        DriveMode::Run => "run",
        DriveMode::Hold => "hold",
        DriveMode::Failsafe => "failsafe",
        DriveMode::Arrived => "arrived",
    }
}

/// A process state as `onav top` shows it.
pub fn state_text(state: ProcessState) -> &'static str {
    match state {
        ProcessState::Waiting => "waiting",
        ProcessState::Starting => "starting",
        ProcessState::Running => "running",
        ProcessState::Restarting => "restarting",
        ProcessState::Stopping => "stopping",
        ProcessState::Stopped => "stopped",
        ProcessState::Failed => "FAILED",
    }
}
