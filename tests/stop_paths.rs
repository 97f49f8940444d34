//! However a trial's stop arrives, the real launcher stops the stack in order and the robot is
//! left commanded to zero (docs/faults.md, "Every trial ends with the robot stopped"): a real
//! terminal's Ctrl-C (a pseudo-terminal whose foreground group is the launcher's, `\x03` written
//! to its master, twice), the terminal hanging up (its master closed), SIGTERM to the
//! launcher's whole process group (`kill -TERM -- -PGID`, what `systemctl stop` and container
//! runtimes send), SIGHUP to the launcher (the ssh session drops), and `kill -9` of the
//! launcher (its children hear of it from the kernel).
//!
//! Each on `configs/sim.toml` while the robot drives, and on `configs/sim-ros2.toml` with a DDS
//! peer we did not write (Python `cyclonedds`) inside a loopback-only network namespace. In
//! every one: the trial's MCAP has its footer and its last `/onav/robot/cmd` is zero, after
//! the robot drove; the loop's Stop event is there; the peer's last Twist is zero; no process of
//! the stack runs any more (by pid, and no iceoryx2 node is left under the test's prefix); no
//! shared memory is left under the prefix but iceoryx2's node counter (`*.global_mgmt`, which
//! iceoryx2 keeps for a prefix by design); and the launcher said it stopped the processes in
//! order (where its output can still be read).

mod common;
mod support;

use std::fs::File;
use std::io::{Read, Write};
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd};
use std::os::unix::process::{CommandExt, ExitStatusExt};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant};

use common::*;
use onav_bus::DriveMode;
use onav_proc::{Output, Process, Spec};
use serde_json::Value;
use support::{mode, Probe};

/// Longest wait for the whole stack's READY (the logger, the loop, the drive, ingest, the sim)
/// on a loaded machine.
const START_WAIT: Duration = Duration::from_secs(120);
/// Longest wait for the robot to drive, the peer to hear it, a line of the launcher.
const WAIT: Duration = Duration::from_secs(30);
/// Longest wait for the launcher to exit, or its children to be gone, after the stop: the
/// launcher's own bound on its ordered stop (20 s) and more.
const STOP_WAIT: Duration = Duration::from_secs(60);

/// How the stop arrives.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum StopPath {
    /// `\x03` written to the master of the launcher's terminal, twice (the second during the
    /// stop).
    CtrlC,
    /// The terminal's master closed.
    HangUp,
    /// `kill -TERM -- -PGID` of the launcher's group.
    GroupTerm,
    /// SIGHUP to the launcher.
    Hup,
    /// `kill -9` of the launcher.
    Kill9,
}

impl StopPath {
    fn on_a_terminal(self) -> bool {
        matches!(self, StopPath::CtrlC | StopPath::HangUp)
    }
}

/// Lines of output read on a thread, waited on.
#[derive(Default)]
struct Shared {
    state: Mutex<(Vec<String>, bool)>,
    changed: Condvar,
}

impl Shared {
    fn push(&self, line: String) {
        self.state.lock().expect("lines").0.push(line);
        self.changed.notify_all();
    }

    fn close(&self) {
        self.state.lock().expect("lines").1 = true;
        self.changed.notify_all();
    }

    fn all(&self) -> Vec<String> {
        self.state.lock().expect("lines").0.clone()
    }

    fn wait_for(&self, timeout: Duration, pred: &dyn Fn(&str) -> bool) -> Option<String> {
        let end = Instant::now() + timeout;
        let mut state = self.state.lock().expect("lines");
        loop {
            if let Some(l) = state.0.iter().find(|l| pred(l)) {
                return Some(l.clone());
            }
            let left = end.saturating_duration_since(Instant::now());
            if state.1 || left.is_zero() {
                return None;
            }
            state = self.changed.wait_timeout(state, left).expect("lines").0;
        }
    }
}

/// The launcher on a pseudo-terminal of its own: the session leader, the terminal its
/// controlling terminal, its process group the terminal's foreground group.
struct OnTerminal {
    child: Child,
    lines: Arc<Shared>,
    /// The master, for writing (closed at the hang-up).
    master: Option<File>,
    /// Wakes the reader to close its master (the hang-up).
    wake: Option<File>,
    reader: Option<std::thread::JoinHandle<()>>,
}

fn os_error(what: &str) -> std::io::Error {
    let e = std::io::Error::last_os_error();
    std::io::Error::new(e.kind(), format!("{what}: {e}"))
}

impl OnTerminal {
    fn start(args: &[&str], env: &[(&str, &str)]) -> OnTerminal {
        let (mut master_fd, mut slave_fd) = (-1, -1);
        // SAFETY: openpty(3) writes two descriptors into the two ints; the name, termios and
        // window size may be null (defaults: cooked mode, ISIG on, VINTR = ^C).
        let rc = unsafe {
            libc::openpty(
                &mut master_fd,
                &mut slave_fd,
                std::ptr::null_mut(),
                std::ptr::null(),
                std::ptr::null(),
            )
        };
        assert_eq!(rc, 0, "{}", os_error("openpty"));
        for fd in [master_fd, slave_fd] {
            // openpty's descriptors are inherited across exec: without close-on-exec the
            // launcher and its children would hold the master too, and closing it here would
            // hang nothing up.
            // SAFETY: fcntl(2) on a descriptor openpty just made.
            let rc = unsafe { libc::fcntl(fd, libc::F_SETFD, libc::FD_CLOEXEC) };
            assert_eq!(rc, 0, "{}", os_error("fcntl FD_CLOEXEC"));
        }
        // SAFETY: openpty just made both descriptors; each is owned once from here on.
        let (master, slave) = unsafe {
            (
                OwnedFd::from_raw_fd(master_fd),
                OwnedFd::from_raw_fd(slave_fd),
            )
        };
        let mut command = Command::new(bin("onav"));
        command
            .args(args)
            .stdin(Stdio::from(slave.try_clone().expect("dup")))
            .stdout(Stdio::from(slave.try_clone().expect("dup")))
            .stderr(Stdio::from(slave));
        for (k, v) in env {
            command.env(k, v);
        }
        // SAFETY: runs in the forked child before exec: setsid(2) and ioctl(2) are
        // async-signal-safe system calls on integers; the error is built from errno, no lock,
        // no allocation.
        unsafe {
            command.pre_exec(|| {
                if libc::setsid() < 0 {
                    return Err(std::io::Error::last_os_error());
                }
                // stdin (the slave) becomes the controlling terminal of the new session.
                if libc::ioctl(0, libc::TIOCSCTTY, 0) < 0 {
                    return Err(std::io::Error::last_os_error());
                }
                Ok(())
            });
        }
        let child = command.spawn().expect("start onav on a terminal");
        // The slave's copies in this process go with `command`: only the launcher holds it.
        drop(command);
        let lines = Arc::new(Shared::default());
        let (wake_read, wake_write) = std::io::pipe().expect("pipe");
        let reader_master = File::from(master.try_clone().expect("dup"));
        let shared = Arc::clone(&lines);
        let reader = std::thread::spawn(move || read_terminal(reader_master, wake_read, &shared));
        OnTerminal {
            child,
            lines,
            master: Some(File::from(master)),
            wake: Some(File::from(OwnedFd::from(wake_write))),
            reader: Some(reader),
        }
    }

    /// Types `bytes` at the terminal.
    fn type_in(&mut self, bytes: &[u8]) {
        let master = self.master.as_mut().expect("the terminal is up");
        master.write_all(bytes).expect("write to the terminal");
    }

    /// Closes every descriptor of the master: the kernel hangs the terminal up (SIGHUP to the
    /// session leader, the launcher).
    fn hang_up(&mut self) {
        self.master = None;
        self.wake = None; // the reader wakes, closes its copy and ends
        if let Some(r) = self.reader.take() {
            r.join().expect("the terminal reader");
        }
    }
}

impl Drop for OnTerminal {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
        self.hang_up();
    }
}

/// Reads the terminal's master into `lines` until the terminal ends (EIO once no one holds the
/// slave) or `wake` closes (then the master is closed here, which hangs the terminal up).
fn read_terminal(master: File, wake: std::io::PipeReader, lines: &Shared) {
    let mut master = master;
    let mut partial = Vec::new();
    let mut buf = [0u8; 4096];
    loop {
        let mut fds = [
            libc::pollfd {
                fd: master.as_raw_fd(),
                events: libc::POLLIN,
                revents: 0,
            },
            libc::pollfd {
                fd: wake.as_raw_fd(),
                events: libc::POLLIN,
                revents: 0,
            },
        ];
        // SAFETY: poll(2) on two pollfds of descriptors this thread keeps open.
        let rc = unsafe { libc::poll(fds.as_mut_ptr(), 2, -1) };
        if rc < 0 {
            if std::io::Error::last_os_error().kind() == std::io::ErrorKind::Interrupted {
                continue;
            }
            break;
        }
        if fds[1].revents != 0 {
            break; // the hang-up: `master` is dropped below
        }
        match master.read(&mut buf) {
            Ok(0) | Err(_) => break,
            Ok(n) => {
                partial.extend_from_slice(&buf[..n]);
                while let Some(at) = partial.iter().position(|&b| b == b'\n') {
                    let line: Vec<u8> = partial.drain(..=at).collect();
                    let text = String::from_utf8_lossy(&line);
                    lines.push(text.trim_end_matches(['\n', '\r']).to_owned());
                }
            }
        }
    }
    lines.close();
}

/// The launcher under test, on a terminal or with piped output in a process group of its own.
enum Launcher {
    Terminal(OnTerminal),
    Piped(Process),
}

impl Launcher {
    fn start(on_terminal: bool, args: &[&str], env: &[(&str, &str)]) -> Launcher {
        if on_terminal {
            return Launcher::Terminal(OnTerminal::start(args, env));
        }
        let mut spec = Spec::new("onav", bin("onav"))
            .args(args)
            .own_process_group(true)
            .stdout(Output::keep())
            .stderr(Output::keep());
        for (k, v) in env {
            spec = spec.env(k, v);
        }
        Launcher::Piped(Process::spawn(&spec).unwrap_or_else(|e| panic!("{e}")))
    }

    fn pid(&self) -> libc::pid_t {
        match self {
            Launcher::Terminal(t) => t.child.id() as libc::pid_t,
            Launcher::Piped(p) => p.id() as libc::pid_t,
        }
    }

    /// Everything it printed so far (stdout, then stderr when they are apart).
    fn lines(&self) -> Vec<String> {
        match self {
            Launcher::Terminal(t) => t.lines.all(),
            Launcher::Piped(p) => {
                let mut all = p.stdout().all();
                all.extend(p.stderr().all());
                all
            }
        }
    }

    /// The first line (stdout or the terminal) satisfying `pred`, waited for up to `timeout`.
    fn wait_line(&self, timeout: Duration, pred: impl Fn(&str) -> bool) -> Option<String> {
        match self {
            Launcher::Terminal(t) => t.lines.wait_for(timeout, &pred),
            Launcher::Piped(p) => p.stdout().wait_for(0, timeout, pred).map(|(_, l)| l),
        }
    }

    fn signal(&self, signal: libc::c_int) {
        // SAFETY: kill(2) with our own, not yet reaped child's pid and a signal number.
        assert_eq!(
            unsafe { libc::kill(self.pid(), signal) },
            0,
            "kill {signal}"
        );
    }

    /// Waits (bounded) for it to exit.
    fn wait_exit(&mut self, timeout: Duration) -> ExitStatus {
        let name = "the launcher";
        match self {
            Launcher::Piped(p) => p
                .wait_exit(timeout)
                .unwrap_or_else(|e| panic!("{name}: {e}\n{}", p.stderr().text())),
            Launcher::Terminal(t) => {
                let end = Instant::now() + timeout;
                loop {
                    if let Some(status) = t.child.try_wait().expect("wait") {
                        return status;
                    }
                    assert!(
                        Instant::now() < end,
                        "{name} did not exit within {timeout:?}:\n{}",
                        t.lines.all().join("\n")
                    );
                    // An exit has no event to wait on here (the child is not ours to
                    // waitid(2) for in a loop without polling either).
                    std::thread::sleep(Duration::from_millis(10));
                }
            }
        }
    }
}

/// The pids of the stack's processes, from the launcher's `NAME ready (pid N)` lines.
fn ready_pids(lines: &[String]) -> Vec<(String, libc::pid_t)> {
    lines
        .iter()
        .filter_map(|l| {
            let rest = l.strip_prefix("[launcher] ")?;
            let (name, pid) = rest.split_once(" ready (pid ")?;
            Some((name.to_owned(), pid.strip_suffix(')')?.parse().ok()?))
        })
        .collect()
}

/// Whether `pid` no longer runs: gone, or a zombie (reaped here when it is ours: the test is
/// the subreaper of the launcher's orphans).
fn no_longer_runs(pid: libc::pid_t) -> bool {
    let Ok(stat) = std::fs::read_to_string(format!("/proc/{pid}/stat")) else {
        return true;
    };
    let state = stat.rsplit_once(") ").and_then(|(_, r)| r.chars().next());
    if state == Some('Z') {
        let mut status = 0;
        // SAFETY: waitpid(2) on one pid with WNOHANG; reaps it if it is our child.
        unsafe { libc::waitpid(pid, &mut status, libc::WNOHANG) };
        return true;
    }
    false
}

/// The process group of `pid` (`/proc/PID/stat`, the fifth field).
fn process_group(pid: libc::pid_t) -> libc::pid_t {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).expect("/proc/PID/stat");
    let (_, after_name) = stat.rsplit_once(") ").expect("stat");
    after_name
        .split_whitespace()
        .nth(2)
        .and_then(|g| g.parse().ok())
        .expect("pgrp")
}

/// The iceoryx2 nodes under `prefix` (alive or not).
fn nodes_under(prefix: &str) -> Vec<String> {
    use iceoryx2::prelude::*;
    let mut config = iceoryx2::config::Config::default();
    config.global.prefix = iceoryx2::prelude::FileName::new(prefix.as_bytes()).expect("prefix");
    let mut found = Vec::new();
    let _ = Node::<ipc::Service>::list(&config, |state| {
        found.push(format!("{state:?}"));
        CallbackProgression::Continue
    });
    found
}

/// The shared memory left under `prefix`, but iceoryx2's node counter (kept for a prefix by
/// design, removed by the test's `Prefix` when it is dropped).
fn shared_memory_under(prefix: &Prefix) -> Vec<PathBuf> {
    prefix
        .files()
        .into_iter()
        .filter(|p| p.starts_with("/dev/shm"))
        .filter(|p| !p.to_string_lossy().ends_with(".global_mgmt"))
        .collect()
}

/// The cyclonedds peer on `rt/cmd_vel` (tests/py/cmd_vel_peer.py).
struct Peer(Process);

fn peer_event(line: &str) -> Option<Value> {
    serde_json::from_str::<Value>(line).ok()
}

impl Peer {
    fn start() -> Peer {
        let mut p = Process::spawn(
            &Spec::new("peer", python())
                .arg(root().join("tests/py/cmd_vel_peer.py"))
                .args(["--topic", "rt/cmd_vel", "--type", "Twist", "--domain", "0"])
                .args(["--max-seconds", "600"])
                .stdin_piped()
                .stdout(Output::keep())
                .stderr(Output::keep()),
        )
        .expect("start the cyclonedds peer (scripts/test.sh makes the venv)");
        p.wait_stdout_line(WAIT, |l| {
            peer_event(l).is_some_and(|v| v["event"] == "ready")
        })
        .expect("the peer is ready");
        Peer(p)
    }

    /// Every Twist so far: (linear.x, angular.z, every field zero).
    fn twists(&self) -> Vec<(f64, f64, bool)> {
        self.0
            .stdout()
            .all()
            .iter()
            .filter_map(|l| peer_event(l))
            .filter(|v| v["event"] == "twist")
            .map(|v| {
                let bits = |k: &str, i: usize| f64::from_bits(v[k][i].as_u64().expect("bits"));
                let zero = (0..3).all(|i| bits("linear", i) == 0.0 && bits("angular", i) == 0.0);
                (bits("linear", 0), bits("angular", 2), zero)
            })
            .collect()
    }

    /// Waits (bounded) until the robot heard a moving Twist.
    fn wait_moving(&self) {
        let moving = self.0.stdout().wait_for(0, WAIT, |l| {
            peer_event(l).is_some_and(|v| {
                v["event"] == "twist" && v["linear"][0].as_u64().is_some_and(|b| b != 0)
            })
        });
        assert!(moving.is_some(), "the peer heard no moving Twist");
    }

    /// Ends the peer (its stdin closed) and returns every Twist it heard.
    fn finish(mut self) -> Vec<(f64, f64, bool)> {
        self.0.close_stdin();
        self.0
            .wait_stdout_line(WAIT, |l| {
                peer_event(l).is_some_and(|v| v["event"] == "exit")
            })
            .expect("the peer exits");
        let _ = self.0.wait_exit(WAIT);
        self.twists()
    }
}

/// `configs/sim-ros2.toml` on the test's port, its scenario by absolute path.
fn ros2_stack(dir: &Path, port: u16) -> PathBuf {
    let text = std::fs::read_to_string(root().join("configs/sim-ros2.toml"))
        .expect("configs/sim-ros2.toml")
        .replace("51001", &port.to_string())
        .replace(
            "scenarios/head-on.toml",
            &root()
                .join("configs/scenarios/head-on.toml")
                .to_string_lossy(),
        );
    let path = dir.join("sim-ros2.toml");
    std::fs::write(&path, text).expect("write the stack config");
    path
}

fn number(v: &Value) -> f64 {
    match v {
        Value::String(s) => s.parse().expect("a float's text"),
        Value::Number(n) => n.as_f64().expect("a number"),
        other => panic!("not a number: {other}"),
    }
}

/// What the log must show: commands that drove, the last one zero (the loop's and what the robot
/// was sent), a Stop of the loop's as its last event (only the actuator's note after it). Returns a line saying what it showed.
fn check_log(report: &Value, what: &str) -> String {
    let channels = &report["channels"];
    let cmds = channels["/onav/robot/cmd"]["messages"]
        .as_array()
        .unwrap_or_else(|| panic!("{what}: no /onav/robot/cmd"));
    assert!(
        cmds.iter().any(|c| number(&c["v"]) > 0.0),
        "{what}: the robot never drove in the log"
    );
    let last = cmds.last().expect("a command");
    assert_eq!(
        (number(&last["v"]), number(&last["omega"])),
        (0.0, 0.0),
        "{what}: the last command in the log is not zero: {last}\nthe last commands: {:?}\nthe events: {}",
        &cmds[cmds.len().saturating_sub(3)..],
        channels["/onav/trial/events"]
    );
    let events = channels["/onav/trial/events"]["messages"]
        .as_array()
        .unwrap_or_else(|| panic!("{what}: no /onav/trial/events"));
    // The loop's Stop is the last word of the loop; after it only the actuator may speak (the
    // drive's note that it sent zero on shutdown: the file stays open for it).
    let at = events
        .iter()
        .rposition(|e| e["kind"].as_u64() == Some(4) && e["origin"].as_u64() == Some(0))
        .unwrap_or_else(|| panic!("{what}: no Stop of the loop's in the events: {events:?}"));
    let stop = &events[at];
    for later in &events[at + 1..] {
        assert!(
            later["kind"].as_u64() == Some(5) && matches!(later["origin"].as_u64(), Some(2 | 6)),
            "{what}: an event after the loop's Stop that is not the actuator's note: {later}"
        );
    }
    // What the robot was sent last (`/cmd_vel`, from the actuator's SentCommand) is zero too.
    if let Some(sent) = channels["/cmd_vel"]["messages"].as_array() {
        if let Some(last_sent) = sent.last() {
            assert_eq!(
                (
                    number(&last_sent["linear"]["x"]),
                    number(&last_sent["angular"]["z"])
                ),
                (0.0, 0.0),
                "{what}: the last /cmd_vel in the log is not zero: {last_sent}"
            );
        }
    }
    let reason: Vec<u8> = stop["reason"]
        .as_array()
        .map(|b| {
            b.iter()
                .filter_map(|x| x.as_u64())
                .map(|x| x as u8)
                .collect()
        })
        .unwrap_or_else(|| stop["reason"].as_str().unwrap_or("").as_bytes().to_vec());
    assert!(
        reason.starts_with(b"signal"),
        "{what}: the Stop's reason is not the signal: {stop}"
    );
    // The Stop is the loop's last word: no command after it.
    let stop_ns = stop["stamp_ns"].as_u64().expect("stamp");
    assert!(
        number(&last["stamp_ns"]) as u64 <= stop_ns,
        "{what}: a command after the Stop"
    );
    let moving = cmds.iter().filter(|c| number(&c["v"]) > 0.0).count();
    format!(
        "{} commands ({moving} moving), the last at tick {} v={} omega={}; the last event a Stop \
         ({:?}) at tick {}",
        cmds.len(),
        last["tick"],
        number(&last["v"]),
        number(&last["omega"]),
        String::from_utf8_lossy(&reason).trim_end_matches('\0'),
        stop["tick"]
    )
}

/// Runs the stack (`ros2`: with the drive and a DDS peer), stops it by `path` while the robot
/// drives, and checks everything the module docs list.
fn drill(path: StopPath, ros2: bool) {
    // The test is this process's only one (see in_loopback_netns, and the lock): it may be the
    // subreaper of the launcher's orphans, so a `kill -9` leaves no zombie behind.
    // SAFETY: prctl(2) with integer arguments.
    unsafe { libc::prctl(libc::PR_SET_CHILD_SUBREAPER, 1, 0, 0, 0) };
    let what = format!("{path:?}{}", if ros2 { " (ROS 2 drive)" } else { "" });
    let _stack = stack_lock();
    let prefix = Prefix::unique(&format!("stop{path:?}{}", u8::from(ros2)));
    let dir = tempfile::tempdir().expect("tempdir");
    let port = free_udp_port();
    let peer = ros2.then(Peer::start);
    let config = if ros2 {
        ros2_stack(dir.path(), port)
    } else {
        sim_stack(dir.path(), "sim.toml", port, &[])
    };
    let out = dir.path().join("trials");
    let (config_text, out_text) = (config.to_string_lossy(), out.to_string_lossy());
    // The launcher's run folder (its process tables) in the test's own folder: a launcher
    // killed with SIGKILL cannot remove it.
    let tmp = dir.path().to_string_lossy().into_owned();
    let mut launcher = Launcher::start(
        path.on_a_terminal(),
        &["run", &config_text, "--duration", "60", "--out", &out_text],
        &[
            ("ONAV_IOX_PREFIX", prefix.as_str()),
            ("NO_COLOR", "1"),
            ("TMPDIR", &tmp),
        ],
    );
    let started = launcher.wait_line(START_WAIT, |l| l.starts_with("[launcher] sim ready"));
    assert!(
        started.is_some(),
        "{what}: the stack did not start:\n{}",
        launcher.lines().join("\n")
    );
    let pids = ready_pids(&launcher.lines());
    let names: Vec<&str> = pids.iter().map(|(n, _)| n.as_str()).collect();
    let expected: &[&str] = if ros2 {
        &["logger", "loop", "drive", "ingest", "sim"]
    } else {
        &["logger", "view", "loop", "ingest", "sim"]
    };
    assert_eq!(names, expected, "{what}: the processes started");
    // Each in a process group of its own: neither a terminal's Ctrl-C nor a group's SIGTERM
    // reaches it but through the launcher.
    let launcher_group = process_group(launcher.pid());
    for (name, pid) in &pids {
        let group = process_group(*pid);
        assert!(
            group == *pid && group != launcher_group,
            "{what}: {name} (pid {pid}) is in process group {group}, the launcher's is {launcher_group}"
        );
    }

    // The robot drives (and the peer hears it) before the stop comes.
    {
        let mut probe = Probe::open(prefix.as_str());
        probe.connect();
        let driving = probe.cmd_until(WAIT, |c| mode(c) == DriveMode::Run && c.v > 0.0);
        assert!(driving.is_some(), "{what}: the robot never drove");
    }
    if let Some(peer) = &peer {
        peer.wait_moving();
    }

    match path {
        StopPath::CtrlC => {
            let Launcher::Terminal(t) = &mut launcher else {
                unreachable!()
            };
            t.type_in(b"\x03");
            // The terminal echoes the Ctrl-C as `^C` before the launcher's line.
            let stopping = t
                .lines
                .wait_for(WAIT, &|l| l.contains("[launcher] stopping in order"));
            assert!(
                stopping.is_some(),
                "{what}: the launcher did not start stopping (exit {:?}):\n{}",
                t.child.try_wait(),
                t.lines.all().join("\n")
            );
            // A second Ctrl-C while it stops: noted, the order goes on.
            t.type_in(b"\x03");
        }
        StopPath::HangUp => {
            let Launcher::Terminal(t) = &mut launcher else {
                unreachable!()
            };
            t.hang_up();
        }
        StopPath::GroupTerm => {
            let pgid = launcher.pid();
            // SAFETY: kill(2) of the launcher's own group (it leads it), a signal number.
            assert_eq!(
                unsafe { libc::kill(-pgid, libc::SIGTERM) },
                0,
                "kill -TERM -- -{pgid}"
            );
        }
        StopPath::Hup => launcher.signal(libc::SIGHUP),
        StopPath::Kill9 => launcher.signal(libc::SIGKILL),
    }
    let status = launcher.wait_exit(STOP_WAIT);
    let said = launcher.lines();
    if path == StopPath::Kill9 {
        assert_eq!(status.signal(), Some(libc::SIGKILL), "{what}: {status}");
    } else {
        assert!(
            status.success(),
            "{what}: the launcher exited with {status}:\n{}",
            said.join("\n")
        );
    }

    // Nothing of the stack runs any more.
    let end = Instant::now() + STOP_WAIT;
    loop {
        let running: Vec<&(String, libc::pid_t)> = pids
            .iter()
            .filter(|(_, pid)| !no_longer_runs(*pid))
            .collect();
        if running.is_empty() {
            break;
        }
        assert!(
            Instant::now() < end,
            "{what}: still running {STOP_WAIT:?} after the stop: {running:?}"
        );
        // A process's end has no event this test can wait on (they are not all its children).
        std::thread::sleep(Duration::from_millis(20));
    }
    let nodes = nodes_under(prefix.as_str());
    assert!(nodes.is_empty(), "{what}: iceoryx2 nodes left: {nodes:?}");
    let shm = shared_memory_under(&prefix);
    assert!(shm.is_empty(), "{what}: shared memory left: {shm:?}");

    // The launcher stopped them in order (when its output could still be read).
    if !matches!(path, StopPath::Kill9 | StopPath::HangUp) {
        let order: Vec<&str> = said
            .iter()
            .filter_map(|l| {
                let rest = l.strip_prefix("[launcher] ")?;
                let (name, _) = rest.split_once(" stopped (")?;
                Some(name)
            })
            .collect();
        let in_order: &[&str] = if ros2 {
            &["loop", "ingest", "sim", "drive", "logger"]
        } else {
            &["loop", "ingest", "sim", "view", "logger"]
        };
        assert_eq!(
            order,
            in_order,
            "{what}: the stop order:\n{}",
            said.join("\n")
        );
        assert!(
            !said.iter().any(|l| l.contains("killing the rest")
                || l.contains(": killed")
                || l.contains("had exited before its turn")),
            "{what}: a process was killed, or not stopped in its turn:\n{}",
            said.join("\n")
        );
        if path == StopPath::CtrlC {
            let noted = said.iter().any(|l| l.contains("still stopping in order"));
            eprintln!("{what}: the second Ctrl-C came during the stop and was noted: {noted}");
        }
    }

    // The log: one file, with its footer, ending with the zero and the Stop.
    let files = mcaps_in(&out);
    assert_eq!(files.len(), 1, "{what}: one trial file: {files:?}");
    let report = read_mcap_with_python(&files[0], &["--all"]);
    let cmds = report["channels"]["/onav/robot/cmd"]["count"].as_u64();
    assert_eq!(
        report["summary_counts"]["/onav/robot/cmd"].as_u64(),
        cmds,
        "{what}: the file has no footer (no summary)"
    );
    let mut showed = check_log(&report, &what);
    if path == StopPath::Kill9 {
        let streamed = read_mcap_with_python(&files[0], &["--stream", "--all"]);
        assert!(
            streamed["error"].is_null(),
            "{what}: the streaming reader stopped early: {}",
            streamed["error"]
        );
        check_log(&streamed, &format!("{what}, streamed"));
        showed.push_str("; streams to its end");
    }

    // The robot's last word: zero.
    if let Some(peer) = peer {
        let twists = peer.finish();
        assert!(
            twists.iter().any(|t| !t.2),
            "{what}: the peer heard no moving Twist"
        );
        let last = twists.last().expect("a twist");
        assert!(
            last.2,
            "{what}: the peer's last Twist is not zero: {last:?}"
        );
        let zeros_at_end = twists.iter().rev().take_while(|t| t.2).count();
        showed.push_str(&format!(
            "; peer: {} Twists, the last {zeros_at_end} zero",
            twists.len()
        ));
    }
    let order: Vec<&str> = said
        .iter()
        .filter_map(|l| {
            let rest = l.strip_prefix("[launcher] ")?;
            rest.split_once(" stopped (").map(|(n, _)| n)
        })
        .collect();
    let order = if order.is_empty() {
        "(its output gone)".to_owned()
    } else {
        order.join(" > ")
    };
    eprintln!(
        "STOP {what}: launcher {status}; stopped {order}; log: {showed}; footer; \
         nothing left running, no node, no shared memory"
    );
}

#[test]
fn ctrl_c_at_a_terminal_twice_stops_the_stack_in_order() {
    drill(StopPath::CtrlC, false);
}

#[test]
fn the_terminal_hanging_up_stops_the_stack_in_order() {
    drill(StopPath::HangUp, false);
}

#[test]
fn sigterm_to_the_launchers_group_stops_the_stack_in_order() {
    drill(StopPath::GroupTerm, false);
}

#[test]
fn sighup_to_the_launcher_stops_the_stack_in_order() {
    drill(StopPath::Hup, false);
}

#[test]
fn kill_9_of_the_launcher_still_leaves_zero_logged_and_nothing_running() {
    drill(StopPath::Kill9, false);
}

/// The ROS 2 variants run inside a loopback-only network namespace (the test re-executes
/// itself there, see `common::in_loopback_netns`).
macro_rules! with_the_ros2_drive {
    ($($name:ident: $path:expr;)*) => {$(
        #[test]
        fn $name() {
            if in_loopback_netns(stringify!($name)) {
                drill($path, true);
            }
        }
    )*};
}

with_the_ros2_drive! {
    ctrl_c_at_a_terminal_stops_the_ros2_stack_with_a_zero_twist_last: StopPath::CtrlC;
    the_terminal_hanging_up_stops_the_ros2_stack_with_a_zero_twist_last: StopPath::HangUp;
    sigterm_to_the_group_stops_the_ros2_stack_with_a_zero_twist_last: StopPath::GroupTerm;
    sighup_stops_the_ros2_stack_with_a_zero_twist_last: StopPath::Hup;
    kill_9_of_the_launcher_leaves_the_ros2_stack_with_a_zero_twist_last: StopPath::Kill9;
}
