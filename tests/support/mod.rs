//! Shared helpers of the whole-process tests: the stack's processes started one by one under a
//! test's own iceoryx2 prefix ([`Proc`], on `onav_proc`), a fake Vicon that sends real UDP
//! datagrams built with `onav_wire::vicon::encode_frame`, a bus probe that records what the loop
//! publishes, and what the loop's own stamps say about its deadlines ([`Trip`], [`Ticking`]).
#![allow(dead_code)]

use std::net::{SocketAddr, UdpSocket};
use std::path::Path;
use std::process::ExitStatus;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use onav_proc::{Forward, Lines, Output, Process, Spec};

#[allow(unused_imports)]
pub use super::common::{bin, Prefix};

use onav_bus::ipc::{Bus, Subscriber};
use onav_bus::{
    monotonic_ns, Body, DriveCommand, DriveMode, MocapFrame, NavState, TickTiming, TrialEvent,
    TrialEventKind,
};

/// CLOCK_MONOTONIC now, ns (the bus's clock).
pub fn monotonic_now() -> u64 {
    monotonic_ns()
}

/// Longest bounded wait of the drills (READY, an expected command or event).
pub const WAIT: Duration = Duration::from_secs(15);

/// A process of the test, on `onav_proc`: stdout and stderr kept (and echoed to the test's
/// stderr as `[name] line` with `ONAV_TEST_ECHO`), stdin a pipe kept open while it lives (the
/// DDS peer exits at its end). Killed (SIGKILL) and reaped when dropped; its stderr is printed
/// then if the test is failing.
pub struct Proc {
    /// Short name for messages.
    pub name: String,
    process: Process,
    echo: bool,
}

impl Proc {
    /// Starts `program` with `args` under `prefix` and does not wait for anything.
    pub fn spawn_raw(name: &str, program: &Path, args: &[&str], prefix: &str) -> Proc {
        Proc::start(Spec::new(name, program).args(args), prefix)
    }

    /// Starts a prepared spec under `prefix` (its stdin, stdout and stderr set as above).
    pub fn start(spec: Spec, prefix: &str) -> Proc {
        let echo = std::env::var_os("ONAV_TEST_ECHO").is_some();
        let lines = Output::Lines {
            forward: echo.then_some(Forward::Stderr),
            keep: true,
        };
        let name = spec.name.clone();
        let spec = spec
            .env(onav_bus::PREFIX_ENV, prefix)
            .env("NO_COLOR", "1")
            .stdin_piped()
            .stdout(lines.clone())
            .stderr(lines);
        let process = Process::spawn(&spec).unwrap_or_else(|e| panic!("{e}"));
        Proc {
            name,
            process,
            echo,
        }
    }

    /// Starts `program` and waits (bounded) for its `READY` line.
    pub fn spawn(name: &str, program: &Path, args: &[&str], prefix: &str) -> Proc {
        let mut p = Proc::spawn_raw(name, program, args, prefix);
        p.wait_ready();
        p
    }

    /// Waits (bounded) for `READY` on stdout; fails the test with the process's output if it
    /// exits or takes too long.
    pub fn wait_ready(&mut self) {
        if let Err(e) = self.process.wait_ready(WAIT) {
            panic!(
                "{e}\nstdout:\n{}\nstderr:\n{}",
                self.stdout().text(),
                self.stderr().text()
            );
        }
    }

    /// Its stdout lines.
    pub fn stdout(&self) -> &Lines {
        self.process.stdout()
    }

    /// Its stderr lines.
    pub fn stderr(&self) -> &Lines {
        self.process.stderr()
    }

    /// The next stdout line (after the last one this returned) matching `pred` within
    /// `limit`, or `None` (timeout or exit).
    pub fn wait_line(&mut self, pred: impl Fn(&str) -> bool, limit: Duration) -> Option<String> {
        self.process.wait_stdout_line(limit, pred)
    }

    /// The first stderr line matching `pred` within `limit`, or `None`.
    pub fn wait_stderr(&self, pred: impl Fn(&str) -> bool, limit: Duration) -> Option<String> {
        self.stderr().wait_for(0, limit, pred).map(|(_, l)| l)
    }

    /// The first stdout line so far that starts with `start` (a failed test when there is
    /// none).
    pub fn first_line(&self, start: &str) -> String {
        self.stdout()
            .all()
            .into_iter()
            .find(|l| l.starts_with(start))
            .unwrap_or_else(|| {
                panic!(
                    "{}: no {start:?} line: {:?}",
                    self.name,
                    self.stdout().all()
                )
            })
    }

    /// Its exit status, if it has exited.
    pub fn try_wait(&mut self) -> Option<ExitStatus> {
        self.process.try_wait().unwrap_or_else(|e| panic!("{e}"))
    }

    /// The process id.
    pub fn pid(&self) -> libc::pid_t {
        self.process.id() as libc::pid_t
    }

    /// Sends `signal` to the process.
    pub fn signal(&mut self, signal: libc::c_int) {
        self.process
            .signal(signal)
            .unwrap_or_else(|e| panic!("{e}"));
    }

    /// `kill -9` and reap; returns the CLOCK_MONOTONIC time just before the signal.
    pub fn kill9(&mut self) -> u64 {
        let at = monotonic_ns();
        self.process.kill().unwrap_or_else(|e| panic!("{e}"));
        at
    }

    /// SIGINT, then waits up to `limit` for the exit (SIGKILL and a failed test past that).
    pub fn interrupt(&mut self, limit: Duration) -> ExitStatus {
        self.signal(libc::SIGINT);
        self.wait_exit(limit)
    }

    /// Waits up to `limit` for the process to exit by itself (SIGKILL and a failed test past
    /// that); its output is all in [`Proc::stdout`] and [`Proc::stderr`] then.
    pub fn wait_exit(&mut self, limit: Duration) -> ExitStatus {
        match self.process.wait_exit(limit) {
            Ok(status) => status,
            Err(e) => {
                let _ = self.process.kill();
                panic!("{e}\nstderr:\n{}", self.stderr().text());
            }
        }
    }

    /// Closes its stdin.
    pub fn close_stdin(&mut self) {
        self.process.close_stdin();
    }

    /// Lines of stderr that report an error: tracing `ERROR`/`WARN`, iceoryx2's `[E]`/`[F]`/`[W]`, panics.
    pub fn error_lines(&self) -> Vec<String> {
        self.stderr()
            .all()
            .into_iter()
            .filter(|l| {
                l.contains("ERROR")
                    || l.contains(" WARN ")
                    || l.contains("[E]")
                    || l.contains("[F]")
                    || l.contains("[W]")
                    || l.contains("panicked")
            })
            .collect()
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.process.kill();
        if std::thread::panicking() && !self.echo {
            eprintln!("--- {} stderr ---\n{}", self.name, self.stderr().text());
        }
    }
}

/// The logger's `COUNTS <topic> written=N drops=N restarts=N lost=N` lines so far.
pub struct Counts(pub Vec<String>);

impl Counts {
    /// The COUNTS lines `logger` printed.
    pub fn of(logger: &Proc) -> Counts {
        Counts(
            logger
                .stdout()
                .all()
                .into_iter()
                .filter(|l| l.starts_with("COUNTS "))
                .collect(),
        )
    }

    /// The value of `key` for `topic` (a failed test when there is none).
    pub fn get(&self, topic: &str, key: &str) -> u64 {
        self.0
            .iter()
            .find(|l| l.split_whitespace().nth(1) == Some(topic))
            .and_then(|l| field(l, key))
            .unwrap_or_else(|| panic!("no {key} for {topic}: {:?}", self.0))
    }
}

/// `onav-loop --config CONFIG` under `prefix`, READY awaited.
pub fn start_loop(config: &str, prefix: &str) -> Proc {
    Proc::spawn("loop", &bin("onav-loop"), &["--config", config], prefix)
}

/// A running `onav-ingest` (its log at `info`), READY awaited.
pub struct Ingest(pub Proc);

impl Ingest {
    /// Starts `onav-ingest --config CONFIG ARGS...` under `prefix` and waits for its READY.
    pub fn start(prefix: &str, config: &Path, args: &[&str]) -> Ingest {
        let spec = Spec::new("ingest", bin("onav-ingest"))
            .arg("--config")
            .arg(config)
            .args(args)
            .env("RUST_LOG", "info");
        let mut p = Proc::start(spec, prefix);
        p.wait_ready();
        Ingest(p)
    }

    /// Sends `signal`; returns the exit code and the `onav-ingest stats:` line it printed
    /// (bounded waits).
    pub fn stop(mut self, signal: libc::c_int) -> (i32, String) {
        self.0.signal(signal);
        let stats = self
            .0
            .wait_line(|l| l.starts_with("onav-ingest stats:"), WAIT)
            .unwrap_or_else(|| panic!("no stats line after signal {signal}"));
        let status = self.0.wait_exit(WAIT);
        (status.code().unwrap_or(-1), stats)
    }

    /// Its stderr (the log) so far.
    pub fn log(&self) -> String {
        self.0.stderr().text()
    }
}

/// Writes `text` to `dir/name` and returns the path as text.
pub fn write_file(dir: &Path, name: &str, text: &str) -> String {
    let path = dir.join(name);
    std::fs::write(&path, text).expect("write config");
    path.to_string_lossy().into_owned()
}

/// A loop config at `rate_hz` for the robot `jackal` driving to (100, 0), plus `extra` lines.
pub fn loop_toml(rate_hz: f64, extra: &str) -> String {
    format!(
        "rate_hz = {rate_hz}\nrobot = \"jackal\"\ngoal = [100.0, 0.0]\nstale_after_s = 0.05\n{extra}"
    )
}

/// An ingest config on 127.0.0.1:`port` for `bodies`, plus `extra` lines.
pub fn ingest_toml(port: u16, bodies: &[&str], extra: &str) -> String {
    let names: Vec<String> = bodies.iter().map(|b| format!("{b:?}")).collect();
    format!(
        "bind = \"127.0.0.1\"\nport = {port}\nbodies = [{}]\n{extra}",
        names.join(", ")
    )
}

/// The lab frame of the drills: the robot at the origin facing +x, and humans standing to its
/// left at (6, 2 + i) facing -x (in range, in view, approaching).
pub fn lab_frame(humans: usize) -> MocapFrame {
    let mut frame = MocapFrame::EMPTY;
    frame.push(Body::tracked(
        0,
        "jackal",
        [0.0, 0.0, 0.0],
        [1.0, 0.0, 0.0, 0.0],
    ));
    for i in 0..humans {
        frame.push(Body::tracked(
            1 + i as u32,
            &format!("h{}", i + 1),
            [6.0 + 0.1 * i as f64, 2.0 + i as f64, 0.0],
            [0.0, 0.0, 0.0, 1.0],
        ));
    }
    frame
}

/// The names of `lab_frame(humans)`'s bodies.
pub fn lab_bodies(humans: usize) -> Vec<String> {
    let mut v = vec!["jackal".to_string()];
    v.extend((1..=humans).map(|i| format!("h{i}")));
    v
}

/// A fake Vicon Tracker: real UDP datagrams to ingest, built with the shipped encoder.
pub struct Vicon {
    socket: UdpSocket,
    target: SocketAddr,
    buffer_size: usize,
    buf: Vec<u8>,
}

impl Vicon {
    /// A sender on 127.0.0.1 (any port) to `127.0.0.1:port`, padding datagrams to `buffer_size`.
    pub fn new(port: u16, buffer_size: usize) -> Vicon {
        Vicon {
            socket: UdpSocket::bind("127.0.0.1:0").expect("bind sender"),
            target: SocketAddr::from(([127, 0, 0, 1], port)),
            buffer_size,
            buf: vec![0; onav_wire::vicon::MAX_BUFFER_SIZE + 1024],
        }
    }

    /// Sends `frame` as Tracker would (tracked bodies only) with this frame number.
    pub fn send_frame(&mut self, frame_number: u32, frame: &MocapFrame) {
        let n =
            onav_wire::vicon::encode_frame(frame_number, frame, self.buffer_size, &mut self.buf)
                .expect("encode frame");
        // A dead ingest refuses nothing we need to know about: UDP to a closed port is dropped.
        let _ = self.socket.send_to(&self.buf[..n], self.target);
    }

    /// Sends raw bytes.
    pub fn send_raw(&self, bytes: &[u8]) {
        let _ = self.socket.send_to(bytes, self.target);
    }
}

/// A fake Vicon streaming `frame` at `rate_hz` on absolute deadlines from a thread of the test,
/// frame numbers counting up from 1, until dropped.
pub struct ViconStream {
    stop: Arc<AtomicBool>,
    sent: Arc<AtomicU64>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl ViconStream {
    /// Starts streaming `frame` to `127.0.0.1:port`.
    pub fn start(port: u16, buffer_size: usize, rate_hz: f64, frame: MocapFrame) -> ViconStream {
        let stop = Arc::new(AtomicBool::new(false));
        let sent = Arc::new(AtomicU64::new(0));
        let (s, n) = (stop.clone(), sent.clone());
        let thread = std::thread::spawn(move || {
            let mut vicon = Vicon::new(port, buffer_size);
            let period = (1e9 / rate_hz) as u64;
            let mut next = monotonic_ns();
            let mut number = 1u32;
            while !s.load(Ordering::Relaxed) {
                vicon.send_frame(number, &frame);
                number = number.wrapping_add(1);
                n.fetch_add(1, Ordering::Relaxed);
                next += period;
                onav_rt::sched::sleep_until_ns(next);
            }
        });
        ViconStream {
            stop,
            sent,
            thread: Some(thread),
        }
    }

    /// Datagrams sent so far.
    pub fn sent(&self) -> u64 {
        self.sent.load(Ordering::Relaxed)
    }

    /// Stops and joins the sender; returns how many datagrams it sent.
    pub fn stop(mut self) -> u64 {
        self.halt();
        self.sent()
    }

    fn halt(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl Drop for ViconStream {
    fn drop(&mut self) {
        self.halt();
    }
}

/// The test's own node on the bus: subscribers to everything the loop publishes (and the
/// frames), recording what it sees.
pub struct Probe {
    /// The node.
    pub bus: Bus,
    /// `onav/robot/cmd`.
    pub cmd: Subscriber<DriveCommand>,
    /// `onav/control/state`.
    pub state: Subscriber<NavState>,
    /// `onav/control/timing`.
    pub timing: Subscriber<TickTiming>,
    /// `onav/trial/events`.
    pub events: Subscriber<TrialEvent>,
    /// `onav/mocap/frames`.
    pub mocap: Subscriber<MocapFrame>,
    /// Every command seen.
    pub cmds: Vec<DriveCommand>,
    /// Every state seen.
    pub states: Vec<NavState>,
    /// Every timing record seen, by tick (a restarted loop starts again at tick 0: cleared then).
    pub timings: std::collections::BTreeMap<u64, TickTiming>,
    /// Every event seen.
    pub event_log: Vec<TrialEvent>,
    /// Every frame seen (only when `keep_frames`).
    pub frames: Vec<MocapFrame>,
    /// Keep every frame in `frames`.
    pub keep_frames: bool,
    /// Frames seen.
    pub frames_seen: u64,
    /// A frame seen with a non-finite number or over 32 bodies.
    pub bad_frames: u64,
    /// Commands or states seen with a non-finite number.
    pub non_finite_outputs: u64,
}

fn frame_is_valid(f: &MocapFrame) -> bool {
    f.body_count as usize <= onav_bus::MAX_BODIES
        && f.bodies()
            .iter()
            .all(|b| b.pos.iter().chain(&b.quat).all(|v| v.is_finite()))
}

fn state_is_finite(s: &NavState) -> bool {
    [
        s.z,
        s.u,
        s.eta_h,
        s.chi,
        s.kappa,
        s.phi,
        s.robot_x,
        s.robot_y,
        s.robot_theta,
    ]
    .iter()
    .all(|v| v.is_finite())
}

impl Probe {
    /// Opens the probe's node and subscribers under `prefix`.
    pub fn open(prefix: &str) -> Probe {
        let bus = Bus::open_with_prefix("probe", prefix).expect("probe bus");
        Probe {
            cmd: bus.cmd_subscriber().expect("cmd sub"),
            state: bus.state_subscriber().expect("state sub"),
            timing: bus.timing_subscriber().expect("timing sub"),
            events: bus.events_subscriber().expect("events sub"),
            mocap: bus.mocap_subscriber().expect("mocap sub"),
            bus,
            cmds: Vec::new(),
            states: Vec::new(),
            timings: Default::default(),
            event_log: Vec::new(),
            frames: Vec::new(),
            keep_frames: false,
            frames_seen: 0,
            bad_frames: 0,
            non_finite_outputs: 0,
        }
    }

    /// Looks at every subscriber once, which connects them to publishers that appeared since
    /// (see `onav_bus::ipc` on connecting): call after a process printed READY.
    pub fn connect(&mut self) {
        for ok in [
            self.cmd.has_samples(),
            self.state.has_samples(),
            self.timing.has_samples(),
            self.events.has_samples(),
            self.mocap.has_samples(),
        ] {
            ok.expect("connect");
        }
    }

    /// Takes everything pending into the records; returns the new commands.
    pub fn pump(&mut self) -> Vec<DriveCommand> {
        let mut new = Vec::new();
        while let Some(c) = self.cmd.try_recv().expect("cmd") {
            if !(c.v.is_finite() && c.omega.is_finite()) {
                self.non_finite_outputs += 1;
            }
            new.push(c);
        }
        self.cmds.extend_from_slice(&new);
        while let Some(s) = self.state.try_recv().expect("state") {
            if !state_is_finite(&s) {
                self.non_finite_outputs += 1;
            }
            self.states.push(s);
        }
        while let Some(t) = self.timing.try_recv().expect("timing") {
            self.timings.insert(t.tick, t);
        }
        while let Some(e) = self.events.try_recv().expect("events") {
            self.event_log.push(e);
        }
        while let Some(f) = self.mocap.try_recv().expect("mocap") {
            self.frames_seen += 1;
            if !frame_is_valid(&f) {
                self.bad_frames += 1;
            }
            if self.keep_frames {
                self.frames.push(f);
            }
        }
        new
    }

    /// Takes what comes in (woken by the commands) until CLOCK_MONOTONIC reaches `until_ns`.
    pub fn pump_until_ns(&mut self, until_ns: u64) {
        while monotonic_ns() < until_ns {
            self.pump();
            let left = until_ns.saturating_sub(monotonic_ns());
            self.cmd.wait(Duration::from_nanos(left)).expect("wait");
        }
    }

    /// Pumps until a new command matches `pred` (or `limit` passes: `None`).
    pub fn cmd_until(
        &mut self,
        limit: Duration,
        mut pred: impl FnMut(&DriveCommand) -> bool,
    ) -> Option<DriveCommand> {
        let end = Instant::now() + limit;
        while Instant::now() < end {
            for c in self.pump() {
                if pred(&c) {
                    return Some(c);
                }
            }
            self.cmd.wait(Duration::from_millis(20)).expect("wait");
        }
        None
    }

    /// Pumps until an event of `kind` with index >= `from` in the event log exists; returns it.
    pub fn event_until(
        &mut self,
        limit: Duration,
        from: usize,
        kind: TrialEventKind,
    ) -> Option<TrialEvent> {
        self.event_where(limit, from, |e| e.event_kind() == Ok(kind))
    }

    /// Pumps until an event with index >= `from` in the event log satisfies `pred`; returns it.
    pub fn event_where(
        &mut self,
        limit: Duration,
        from: usize,
        pred: impl Fn(&TrialEvent) -> bool,
    ) -> Option<TrialEvent> {
        let end = Instant::now() + limit;
        loop {
            self.pump();
            if let Some(e) = self.event_log[from.min(self.event_log.len())..]
                .iter()
                .find(|e| pred(e))
            {
                return Some(*e);
            }
            if Instant::now() >= end {
                return None;
            }
            self.events.wait(Duration::from_millis(20)).expect("wait");
        }
    }

    /// The timing record of `tick`, waiting for it (bounded).
    pub fn timing_of(&mut self, tick: u64) -> TickTiming {
        let end = Instant::now() + WAIT;
        loop {
            self.pump();
            if let Some(t) = self.timings.get(&tick) {
                return *t;
            }
            assert!(Instant::now() < end, "no timing record for tick {tick}");
            self.timing.wait(Duration::from_millis(20)).expect("wait");
        }
    }

    /// Events seen of `kind`.
    pub fn events_of(&self, kind: TrialEventKind) -> Vec<TrialEvent> {
        self.event_log
            .iter()
            .filter(|e| e.event_kind() == Ok(kind))
            .copied()
            .collect()
    }
}

/// The mode of a command.
pub fn mode(c: &DriveCommand) -> DriveMode {
    c.drive_mode().expect("valid mode code")
}

/// How long after the last fresh frame the watchdog tripped, on the loop's own clock.
#[derive(Debug, Clone, Copy)]
pub struct Trip {
    /// From the tick that took the last fresh frame off the bus to the failsafe tick, both at
    /// their `input_received_ns` (the watchdog's clock), ns.
    pub after_ns: u64,
    /// How late the failsafe tick read its input after its deadline, ns (wake-up lateness).
    pub lateness_ns: u64,
    /// Deadlines the loop missed in between (TickTiming.overruns).
    pub overruns: u64,
}

impl Trip {
    /// The latest the watchdog may trip: `stale_after` + one period, + one period per missed
    /// deadline, + the failsafe tick's own wake-up lateness (ticks are on the grid; the watchdog
    /// trips at the first tick more than `stale_after` after the fresh one).
    pub fn bound_ns(&self, stale_after_ns: u64, period_ns: u64) -> u64 {
        stale_after_ns + period_ns * (1 + self.overruns) + self.lateness_ns
    }
}

/// The trip of the failsafe at `failsafe_tick`: `fresh` is the first tick that used the frame
/// the failsafe tick still holds (same `input_published_ns`).
pub fn trip_delay(probe: &mut Probe, failsafe_tick: u64) -> Trip {
    probe.timing_of(failsafe_tick);
    probe.timing_of(failsafe_tick - 1);
    trip_of(&probe.timings, failsafe_tick)
}

/// [`trip_delay`] over timing records by tick (the failsafe tick's and the one before it
/// present).
pub fn trip_of(timings: &std::collections::BTreeMap<u64, TickTiming>, failsafe_tick: u64) -> Trip {
    let trip = timings[&failsafe_tick];
    let mut fresh = timings[&(failsafe_tick - 1)];
    for tick in (0..failsafe_tick - 1).rev() {
        let Some(earlier) = timings.get(&tick).copied() else {
            break;
        };
        if earlier.input_published_ns != trip.input_published_ns {
            break;
        }
        fresh = earlier;
    }
    Trip {
        after_ns: trip
            .input_received_ns
            .saturating_sub(fresh.input_received_ns),
        lateness_ns: trip.input_received_ns.saturating_sub(trip.deadline_ns),
        overruns: trip.overruns.saturating_sub(fresh.overruns),
    }
}

/// The robot's command timeout as `onav-drive` applies it by default (`command_timeout_s`
/// 0.25 s): a longer stretch without a command stops the robot.
pub const ROBOT_COMMAND_TIMEOUT_NS: u64 = 250_000_000;

/// How the loop ticked over a stretch of time, from its own stamps (TickTiming, DriveCommand)
/// as the probe recorded them.
#[derive(Debug, Clone, Copy)]
pub struct Ticking {
    /// Ticks whose deadline falls in the stretch.
    pub ticks: u64,
    /// Tick numbers missing on the bus between the stretch's first and last tick.
    pub missing_ticks: u64,
    /// Deadlines the loop missed in the stretch (TickTiming.overruns).
    pub overruns: u64,
    /// Mean interval between successive ticks' wake-ups, ns.
    pub mean_interval_ns: f64,
    /// Longest stretch between two successive commands (their stamps), ns.
    pub longest_command_gap_ns: u64,
}

impl Ticking {
    /// The loop's ticking with deadlines in `from_ns..=to_ns` (CLOCK_MONOTONIC).
    pub fn of(probe: &Probe, from_ns: u64, to_ns: u64) -> Ticking {
        let window: Vec<&TickTiming> = probe
            .timings
            .values()
            .filter(|t| t.deadline_ns >= from_ns && t.deadline_ns <= to_ns)
            .collect();
        let (first, last) = match (window.first(), window.last()) {
            (Some(f), Some(l)) => (**f, **l),
            _ => panic!("no tick of the loop between {from_ns} and {to_ns}"),
        };
        let ticks = window.len() as u64;
        let stamps: Vec<u64> = probe
            .cmds
            .iter()
            .map(|c| c.stamp_ns)
            .filter(|s| (from_ns..=to_ns).contains(s))
            .collect();
        Ticking {
            ticks,
            missing_ticks: (last.tick - first.tick + 1) - ticks,
            overruns: last.overruns - first.overruns,
            mean_interval_ns: (last.wake_ns - first.wake_ns) as f64 / (ticks.max(2) - 1) as f64,
            longest_command_gap_ns: stamps.windows(2).map(|w| w[1] - w[0]).max().unwrap_or(0),
        }
    }

    /// What a user relies on: the loop kept its period on average (the mean interval between
    /// ticks within 10 % of the period: at most one deadline in ten missed), kept ticking
    /// (every tick on the bus), and its commands never stopped for as long as the robot's
    /// command timeout. The overruns themselves are for the caller to print, never to assert: a
    /// loaded machine can always cause one.
    pub fn assert_kept(&self, period_ns: u64, what: &str) {
        assert!(self.ticks > 1, "{what}: the loop did not tick ({self:?})");
        assert_eq!(
            self.missing_ticks, 0,
            "{what}: ticks missing on the bus ({self:?})"
        );
        assert!(
            self.mean_interval_ns <= 1.1 * period_ns as f64,
            "{what}: the loop did not keep its period: mean interval {:.2} ms for {:.2} ms ({self:?})",
            self.mean_interval_ns / 1e6,
            period_ns as f64 / 1e6
        );
        assert!(
            self.longest_command_gap_ns < ROBOT_COMMAND_TIMEOUT_NS,
            "{what}: no command for {:.0} ms, long enough to stop the robot ({self:?})",
            self.longest_command_gap_ns as f64 / 1e6
        );
    }
}

/// The value of `key=N` in a `k=v k=v` line.
pub fn field(line: &str, key: &str) -> Option<u64> {
    line.split_whitespace()
        .find_map(|kv| kv.strip_prefix(key)?.strip_prefix('='))
        .and_then(|v| v.parse().ok())
}
