//! Shared helpers of the fault drills (tests/faults_*.rs, tests/bad_config.rs, tests/load.rs): the
//! stack's processes started one by one under a test's own iceoryx2 prefix, a fake Vicon that
//! sends real UDP datagrams built with `onav_wire::vicon::encode_frame`, and a bus probe that
//! records what the loop publishes.
#![allow(dead_code)]

use std::io::{BufRead, BufReader};
use std::net::{SocketAddr, UdpSocket};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{mpsc, Arc, Mutex};
use std::time::{Duration, Instant};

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

/// A binary of the stack, as cargo built it for this test run from the current source (cargo
/// rebuilds every binary of this package before it runs its tests, so none can be stale).
pub fn bin(name: &str) -> PathBuf {
    PathBuf::from(match name {
        "onav" => env!("CARGO_BIN_EXE_onav"),
        "onav-loop" => env!("CARGO_BIN_EXE_onav-loop"),
        "onav-ingest" => env!("CARGO_BIN_EXE_onav-ingest"),
        "onav-logger" => env!("CARGO_BIN_EXE_onav-logger"),
        "onav-drive" => env!("CARGO_BIN_EXE_onav-drive"),
        "onav-sim" => env!("CARGO_BIN_EXE_onav-sim"),
        "onav-replay" => env!("CARGO_BIN_EXE_onav-replay"),
        other => panic!("{other} is not a binary of the onav package"),
    })
}

/// A test's iceoryx2 prefix; dropping it removes what iceoryx2 left under it in /dev/shm and
/// /tmp/iceoryx2. Declare it before the processes so it is dropped after them.
pub struct Prefix(pub String);

impl Prefix {
    /// A unique prefix for `test` (pid and name).
    pub fn new(test: &str) -> Prefix {
        Prefix(super::common::unique_prefix(test))
    }

    /// The prefix text.
    pub fn as_str(&self) -> &str {
        &self.0
    }

    /// Files iceoryx2 keeps under this prefix right now.
    pub fn shm_files(&self) -> Vec<String> {
        let mut v = Vec::new();
        for dir in ["/dev/shm", "/tmp/iceoryx2"] {
            if let Ok(entries) = std::fs::read_dir(dir) {
                for e in entries.flatten() {
                    let name = e.file_name().to_string_lossy().into_owned();
                    if name.contains(&self.0) {
                        v.push(name);
                    }
                }
            }
        }
        v
    }
}

impl Drop for Prefix {
    fn drop(&mut self) {
        super::common::clean_prefix(&self.0);
        // iceoryx2 also keeps node and service records one level down (/tmp/iceoryx2/nodes/,
        // /tmp/iceoryx2/services/, ...): remove whatever names the prefix, two levels deep.
        // Returns whether it removed anything; a folder emptied of our records goes too.
        fn sweep(dir: &Path, prefix: &str, depth: u32) -> bool {
            let Ok(entries) = std::fs::read_dir(dir) else {
                return false;
            };
            let mut removed = false;
            for e in entries.flatten() {
                let path = e.path();
                if e.file_name().to_string_lossy().contains(prefix) {
                    let _ = std::fs::remove_file(&path).or_else(|_| std::fs::remove_dir_all(&path));
                    removed = true;
                } else if depth > 0 && path.is_dir() && sweep(&path, prefix, depth - 1) {
                    let _ = std::fs::remove_dir(&path);
                    removed = true;
                }
            }
            removed
        }
        sweep(Path::new("/dev/shm"), &self.0, 0);
        sweep(Path::new("/tmp/iceoryx2"), &self.0, 2);
    }
}

/// Output lines of a child, kept for assertions.
#[derive(Clone, Default)]
pub struct Lines(Arc<Mutex<Vec<String>>>);

impl Lines {
    /// Every line so far, joined.
    pub fn text(&self) -> String {
        self.0.lock().map(|v| v.join("\n")).unwrap_or_default()
    }
    /// Every line so far.
    pub fn all(&self) -> Vec<String> {
        self.0.lock().map(|v| v.clone()).unwrap_or_default()
    }
}

/// A process of the stack, killed (SIGKILL) and reaped when dropped.
pub struct Proc {
    /// Short name for messages.
    pub name: String,
    /// The child.
    pub child: Child,
    /// Its stdout lines.
    pub stdout: Lines,
    /// Its stderr lines.
    pub stderr: Lines,
    stdout_rx: mpsc::Receiver<String>,
}

/// Forwards a pipe's lines into `lines` (and `tx`), and echoes them to the test's stderr.
fn pump_lines<R: std::io::Read + Send + 'static>(
    name: String,
    pipe: R,
    lines: Lines,
    tx: Option<mpsc::Sender<String>>,
) {
    std::thread::spawn(move || {
        for line in BufReader::new(pipe).lines().map_while(Result::ok) {
            if std::env::var_os("ONAV_TEST_ECHO").is_some() {
                eprintln!("[{name}] {line}");
            }
            if let Ok(mut v) = lines.0.lock() {
                v.push(line.clone());
            }
            if let Some(tx) = &tx {
                let _ = tx.send(line);
            }
        }
    });
}

impl Proc {
    /// Starts `program` with `args` under `prefix` and does not wait for anything.
    pub fn spawn_raw(name: &str, program: &Path, args: &[&str], prefix: &str) -> Proc {
        Proc::spawn_with(name, Command::new(program).args(args), prefix)
    }

    /// Starts a prepared command under `prefix` (stdout and stderr captured).
    pub fn spawn_with(name: &str, command: &mut Command, prefix: &str) -> Proc {
        let mut child = command
            .env(onav_bus::PREFIX_ENV, prefix)
            .env("NO_COLOR", "1")
            .stdin(Stdio::piped()) // kept open while the process lives (the DDS peer exits on EOF)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap_or_else(|e| panic!("cannot start {name}: {e}"));
        let stdout = Lines::default();
        let stderr = Lines::default();
        let (tx, stdout_rx) = mpsc::channel();
        if let Some(out) = child.stdout.take() {
            pump_lines(name.to_string(), out, stdout.clone(), Some(tx));
        }
        if let Some(err) = child.stderr.take() {
            pump_lines(name.to_string(), err, stderr.clone(), None);
        }
        Proc {
            name: name.to_string(),
            child,
            stdout,
            stderr,
            stdout_rx,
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
        if self.wait_line(|l| l.trim() == "READY", WAIT).is_none() {
            panic!(
                "{} not READY within {WAIT:?} (exit {:?})\nstdout:\n{}\nstderr:\n{}",
                self.name,
                self.child.try_wait().ok().flatten(),
                self.stdout.text(),
                self.stderr.text()
            );
        }
    }

    /// The next stdout line matching `pred` within `limit`, or `None` (timeout or exit).
    pub fn wait_line(&mut self, pred: impl Fn(&str) -> bool, limit: Duration) -> Option<String> {
        let end = Instant::now() + limit;
        loop {
            let left = end.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return None;
            }
            match self.stdout_rx.recv_timeout(left) {
                Ok(line) if pred(&line) => return Some(line),
                Ok(_) => {}
                Err(mpsc::RecvTimeoutError::Timeout) => return None,
                Err(mpsc::RecvTimeoutError::Disconnected) => return None,
            }
        }
    }

    /// The first stderr line matching `pred` within `limit` (polled), or `None`.
    pub fn wait_stderr(&self, pred: impl Fn(&str) -> bool, limit: Duration) -> Option<String> {
        let end = Instant::now() + limit;
        loop {
            if let Some(l) = self.stderr.all().into_iter().find(|l| pred(l)) {
                return Some(l);
            }
            if Instant::now() >= end {
                return None;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    /// The process id.
    pub fn pid(&self) -> libc::pid_t {
        self.child.id() as libc::pid_t
    }

    /// Sends `signal` to the process.
    pub fn signal(&self, signal: libc::c_int) {
        // SAFETY: kill(2) on our own child's pid with a standard signal touches no memory.
        unsafe {
            libc::kill(self.pid(), signal);
        }
    }

    /// `kill -9` and reap; returns the CLOCK_MONOTONIC time just before the signal.
    pub fn kill9(&mut self) -> u64 {
        let at = monotonic_ns();
        self.signal(libc::SIGKILL);
        let _ = self.child.wait();
        at
    }

    /// SIGINT, then waits up to `limit` for the exit (SIGKILL and a failed test past that).
    pub fn interrupt(&mut self, limit: Duration) -> ExitStatus {
        self.signal(libc::SIGINT);
        self.wait_exit(limit)
    }

    /// Waits up to `limit` for the process to exit by itself.
    pub fn wait_exit(&mut self, limit: Duration) -> ExitStatus {
        let end = Instant::now() + limit;
        loop {
            if let Some(status) = self.child.try_wait().expect("try_wait") {
                // Let the output threads reach the end of the pipes.
                std::thread::sleep(Duration::from_millis(20));
                return status;
            }
            if Instant::now() > end {
                let _ = self.child.kill();
                let _ = self.child.wait();
                panic!(
                    "{} did not exit within {limit:?}\nstderr:\n{}",
                    self.name,
                    self.stderr.text()
                );
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    /// Lines of stderr that report an error: tracing `ERROR`/`WARN`, iceoryx2's `[E]`/`[F]`/`[W]`, panics.
    pub fn error_lines(&self) -> Vec<String> {
        self.stderr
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
        if let Ok(None) = self.child.try_wait() {
            let _ = self.child.kill();
        }
        let _ = self.child.wait();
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
        let end = Instant::now() + limit;
        loop {
            self.pump();
            if let Some(e) = self.event_log[from.min(self.event_log.len())..]
                .iter()
                .find(|e| e.event_kind() == Ok(kind))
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
    let trip = probe.timing_of(failsafe_tick);
    let mut fresh = probe.timing_of(failsafe_tick - 1);
    for tick in (0..failsafe_tick - 1).rev() {
        let Some(earlier) = probe.timings.get(&tick).copied() else {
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

/// The value of `key=N` in a `k=v k=v` line.
pub fn field(line: &str, key: &str) -> Option<u64> {
    line.split_whitespace()
        .find_map(|kv| kv.strip_prefix(key)?.strip_prefix('='))
        .and_then(|v| v.parse().ok())
}
