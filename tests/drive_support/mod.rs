//! Test support for the DDS tests: a loopback-only network namespace per test, the Cyclone DDS
//! peer (`cmd_vel_peer.py`), the `onav-drive` process, and a stand-in for the loop on the bus.
#![allow(dead_code)]

use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, Command, ExitStatus, Stdio};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError};
use std::time::{Duration, Instant};

use onav_bus::ipc::{Bus, Publisher};
use onav_bus::{DriveCommand, DriveMode};

/// Set inside the namespace, so the re-executed test knows it is there.
pub const NETNS_ENV: &str = "ONAV_DRIVE_TEST_NETNS";
/// The longest any one wait of these tests lasts.
pub const WAIT: Duration = Duration::from_secs(20);

/// The network interfaces of this process's network namespace (from `/proc/self/net/dev`,
/// which follows the namespace; `/sys/class/net` shows the namespace sysfs was mounted in).
pub fn interfaces() -> Vec<String> {
    let dev = std::fs::read_to_string("/proc/self/net/dev").expect("/proc/self/net/dev");
    let mut names: Vec<String> = dev
        .lines()
        .skip(2)
        .filter_map(|l| l.split(':').next())
        .map(|n| n.trim().to_owned())
        .collect();
    names.sort();
    names
}

/// The flags of `lo` as `ip` shows them (`LOOPBACK,MULTICAST,UP,...`).
pub fn lo_flags() -> String {
    let out = Command::new("ip")
        .args(["-o", "link", "show", "lo"])
        .output()
        .expect("ip (iproute2)");
    let text = String::from_utf8_lossy(&out.stdout).into_owned();
    text.split('<')
        .nth(1)
        .and_then(|r| r.split('>').next())
        .unwrap_or("")
        .to_owned()
}

/// Runs the calling test inside its own network namespace with only loopback (up, multicast
/// on): returns true when already inside (run the body), else re-executes this test binary
/// for `name` alone under `unshare -n`, asserts it passed and returns false.
pub fn in_loopback_netns(name: &str) -> bool {
    if std::env::var(NETNS_ENV).as_deref() == Ok("1") {
        assert_eq!(
            interfaces(),
            ["lo"],
            "DDS tests run only where loopback is the only interface"
        );
        let flags = lo_flags();
        let flags: Vec<&str> = flags.split(',').collect();
        assert!(flags.contains(&"UP"), "lo is up: {flags:?}");
        assert!(
            flags.contains(&"MULTICAST"),
            "lo has multicast on: {flags:?}"
        );
        return true;
    }
    let exe = std::env::current_exe().expect("test binary");
    let mut child = Command::new("unshare")
        .args([
            "-n",
            "--",
            "sh",
            "-c",
            "ip link set lo up && ip link set lo multicast on && exec \"$@\"",
            "sh",
        ])
        .arg(&exe)
        .args([name, "--exact", "--nocapture", "--test-threads=1"])
        .env(NETNS_ENV, "1")
        .stdout(Stdio::piped())
        .spawn()
        .expect("unshare -n (util-linux) and ip (iproute2) are needed, as root");
    // The inner test runner's own summary stays out of this one's output (stderr, with the
    // test's reports and logs, passes through).
    let stdout = child.stdout.take().expect("stdout");
    let summary = std::thread::spawn(move || {
        let mut text = String::new();
        let _ = std::io::Read::read_to_string(&mut BufReader::new(stdout), &mut text);
        text
    });
    let status = wait_bounded(&mut child, Duration::from_secs(180));
    let summary = summary.join().unwrap_or_default();
    assert!(
        status.is_some_and(|s| s.success()),
        "{name} inside its network namespace: {status:?}\n{summary}"
    );
    false
}

/// Waits for a child up to `limit`, killing it past that.
pub fn wait_bounded(child: &mut Child, limit: Duration) -> Option<ExitStatus> {
    let deadline = Instant::now() + limit;
    loop {
        if let Ok(Some(status)) = child.try_wait() {
            return Some(status);
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            let _ = child.wait();
            return None;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// The workspace root.
pub fn workspace() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The Python with `cyclonedds`: `ONAV_PYTHON`, else the workspace's `.venv`.
pub fn python() -> PathBuf {
    match std::env::var_os("ONAV_PYTHON") {
        Some(p) if !p.is_empty() => PathBuf::from(p),
        _ => workspace().join(".venv/bin/python"),
    }
}

/// A unique iceoryx2 prefix for one test.
pub fn prefix(test: &str) -> String {
    format!("onav_drv_{}_{test}_", std::process::id())
}

/// One sample the peer received.
#[derive(Clone, Debug, PartialEq)]
pub struct Sample {
    /// CLOCK_MONOTONIC at reception, ns.
    pub t_ns: u64,
    /// `linear` x, y, z.
    pub linear: [f64; 3],
    /// `angular` x, y, z.
    pub angular: [f64; 3],
    /// `header.frame_id` (TwistStamped only).
    pub frame_id: Option<String>,
    /// `header.stamp` as (sec, nanosec) (TwistStamped only).
    pub stamp: Option<(i64, u64)>,
}

impl Sample {
    /// (linear.x, angular.z).
    pub fn v_omega(&self) -> (f64, f64) {
        (self.linear[0], self.angular[2])
    }

    /// Whether every field is zero.
    pub fn is_zero(&self) -> bool {
        self.linear
            .iter()
            .chain(self.angular.iter())
            .all(|x| *x == 0.0)
    }
}

/// What the peer said.
#[derive(Clone, Debug, PartialEq)]
pub enum PeerEvent {
    /// The reader exists.
    Ready,
    /// Writers matched now.
    Matched(u64),
    /// A sample.
    Twist(Sample),
    /// The peer is leaving.
    Exit,
}

fn parse_peer_line(line: &str) -> Option<PeerEvent> {
    let v: serde_json::Value = serde_json::from_str(line).ok()?;
    let bits3 = |key: &str| -> Option<[f64; 3]> {
        let a = v.get(key)?.as_array()?;
        let mut out = [0.0; 3];
        for (o, b) in out.iter_mut().zip(a) {
            *o = f64::from_bits(b.as_u64()?);
        }
        Some(out)
    };
    match v.get("event")?.as_str()? {
        "ready" => Some(PeerEvent::Ready),
        "matched" => Some(PeerEvent::Matched(v.get("count")?.as_u64()?)),
        "exit" => Some(PeerEvent::Exit),
        "twist" => Some(PeerEvent::Twist(Sample {
            t_ns: v.get("t_ns")?.as_u64()?,
            linear: bits3("linear")?,
            angular: bits3("angular")?,
            frame_id: v
                .get("frame_id")
                .and_then(|f| f.as_str())
                .map(str::to_owned),
            stamp: match (v.get("sec"), v.get("nanosec")) {
                (Some(s), Some(n)) => Some((s.as_i64()?, n.as_u64()?)),
                _ => None,
            },
        })),
        _ => None,
    }
}

/// Kills a child when dropped (a failing test leaves nothing running).
pub struct Guard(pub Child);

impl Drop for Guard {
    fn drop(&mut self) {
        if let Ok(None) = self.0.try_wait() {
            let _ = self.0.kill();
        }
        let _ = self.0.wait();
    }
}

/// The Cyclone DDS peer.
pub struct Peer {
    child: Guard,
    stdin: Option<ChildStdin>,
    events: Receiver<PeerEvent>,
}

impl Peer {
    /// Starts the peer on `topic` (`rt/...`) for `message` (`Twist` or `TwistStamped`) in
    /// `domain`, and waits for its `ready`.
    pub fn start(topic: &str, message: &str, domain: u16) -> Peer {
        let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/py/cmd_vel_peer.py");
        let python = python();
        let ok = Command::new(&python)
            .args(["-c", "import cyclonedds.domain"])
            .stderr(Stdio::null())
            .status()
            .is_ok_and(|s| s.success());
        assert!(
            ok,
            "{} has no `cyclonedds`: run scripts/test.sh, or `{} -m pip install -r scripts/requirements-test.txt`",
            python.display(),
            python.display()
        );
        let mut child = Command::new(&python)
            .arg(script)
            .args(["--topic", topic, "--type", message, "--domain"])
            .arg(domain.to_string())
            .args(["--max-seconds", "150"])
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("the DDS peer starts");
        let stdin = child.stdin.take();
        let stdout = child.stdout.take().expect("peer stdout");
        let (tx, events) = mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines() {
                let Ok(line) = line else { break };
                match parse_peer_line(&line) {
                    Some(event) => {
                        if tx.send(event).is_err() {
                            break;
                        }
                    }
                    None => eprintln!("peer: {line}"),
                }
            }
        });
        let peer = Peer {
            child: Guard(child),
            stdin,
            events,
        };
        match peer.events.recv_timeout(WAIT) {
            Ok(PeerEvent::Ready) => peer,
            other => panic!("the peer did not get ready: {other:?}"),
        }
    }

    /// The next event, waiting at most `timeout`.
    pub fn next(&self, timeout: Duration) -> Option<PeerEvent> {
        match self.events.recv_timeout(timeout) {
            Ok(e) => Some(e),
            Err(RecvTimeoutError::Timeout) | Err(RecvTimeoutError::Disconnected) => None,
        }
    }

    /// The next sample, waiting at most `timeout` (match events are skipped).
    pub fn next_sample(&self, timeout: Duration) -> Option<Sample> {
        let deadline = Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match self.next(left)? {
                PeerEvent::Twist(s) => return Some(s),
                PeerEvent::Exit => return None,
                PeerEvent::Ready | PeerEvent::Matched(_) => {}
            }
        }
    }

    /// Samples until one satisfies `pred` (returned last), within `timeout`.
    pub fn samples_until(
        &self,
        timeout: Duration,
        mut pred: impl FnMut(&Sample) -> bool,
    ) -> Vec<Sample> {
        let deadline = Instant::now() + timeout;
        let mut got = Vec::new();
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match self.next_sample(left) {
                Some(s) => {
                    let done = pred(&s);
                    got.push(s);
                    if done {
                        return got;
                    }
                }
                None => panic!(
                    "the peer's samples did not reach the expected one within {timeout:?}; last: {:?}",
                    got.last()
                ),
            }
        }
    }

    /// Every sample that arrives within `window`.
    pub fn samples_for(&self, window: Duration) -> Vec<Sample> {
        let deadline = Instant::now() + window;
        let mut got = Vec::new();
        while let Some(s) = self.next_sample(deadline.saturating_duration_since(Instant::now())) {
            got.push(s);
        }
        got
    }

    /// Closes the peer's stdin; it exits.
    pub fn stop(mut self) {
        drop(self.stdin.take());
        let _ = wait_bounded(&mut self.child.0, WAIT);
    }
}

/// The `onav-drive` process.
pub struct DriveProcess {
    /// The child.
    pub child: Guard,
    lines: Receiver<String>,
    /// The config file's folder (kept until the process ends).
    pub _dir: tempfile::TempDir,
}

impl DriveProcess {
    /// Writes `table` (a `[drive]` table body) to a file, starts `onav-drive --config FILE`
    /// under `prefix`, and waits for `READY`.
    pub fn start(prefix: &str, table: &str) -> DriveProcess {
        let dir = tempfile::tempdir().expect("tempdir");
        let config = dir.path().join("drive.toml");
        std::fs::write(&config, table).expect("config");
        let mut child = Command::new(env!("CARGO_BIN_EXE_onav-drive"))
            .arg("--config")
            .arg(&config)
            .env(onav_bus::PREFIX_ENV, prefix)
            .env(
                "RUST_LOG",
                "info,rustdds=warn,ros2_client=warn,ros2_client::distributions=error",
            )
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("onav-drive starts");
        let stdout = child.stdout.take().expect("stdout");
        let (tx, lines) = mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines() {
                let Ok(line) = line else { break };
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
        let drive = DriveProcess {
            child: Guard(child),
            lines,
            _dir: dir,
        };
        match drive.lines.recv_timeout(WAIT) {
            Ok(line) if line.trim() == "READY" => drive,
            other => panic!("onav-drive did not print READY: {other:?}"),
        }
    }

    /// Sends SIGINT, waits (bounded) for the exit, returns the status and the stdout lines.
    pub fn interrupt(mut self) -> (Option<ExitStatus>, Vec<String>) {
        let pid = i32::try_from(self.child.0.id()).expect("pid");
        // SAFETY: kill(2) on our own child's pid with a valid signal has no memory effects.
        unsafe {
            libc::kill(pid, libc::SIGINT);
        }
        let status = wait_bounded(&mut self.child.0, WAIT);
        let lines = self.lines.try_iter().collect();
        (status, lines)
    }
}

/// A stand-in for the loop: publishes DriveCommands on `onav/robot/cmd`.
pub struct FakeLoop {
    /// The test's bus node.
    pub bus: Bus,
    publisher: Publisher<DriveCommand>,
    tick: u64,
}

impl FakeLoop {
    /// Opens the command publisher under `prefix`.
    pub fn open(prefix: &str) -> FakeLoop {
        let bus = Bus::open_with_prefix("drive-test-loop", prefix).expect("bus");
        let publisher = bus.cmd_publisher().expect("cmd publisher");
        FakeLoop {
            bus,
            publisher,
            tick: 0,
        }
    }

    /// Publishes one command; returns CLOCK_MONOTONIC just before the publish, ns.
    pub fn send(&mut self, v: f64, omega: f64, mode: DriveMode) -> u64 {
        let mut command = DriveCommand::zero(mode);
        command.v = v;
        command.omega = omega;
        command.tick = self.tick;
        self.tick += 1;
        let t = onav_bus::monotonic_ns();
        self.publisher.publish(&mut command).expect("publish");
        t
    }

    /// Hands the last command to subscribers that connected since (iceoryx2 history), as a
    /// publisher does on its next publish or connection update.
    pub fn hand_over_history(&self) {
        self.publisher
            .update_connections()
            .expect("update connections");
    }

    /// Publishes the command every `period` (as the loop would) until `until` says stop or
    /// `timeout` passes; `until` sees each new peer sample. Returns the samples seen.
    pub fn stream_until(
        &mut self,
        peer: &Peer,
        command: (f64, f64, DriveMode),
        period: Duration,
        timeout: Duration,
        mut until: impl FnMut(&Sample) -> bool,
    ) -> Vec<Sample> {
        let deadline = Instant::now() + timeout;
        let mut got = Vec::new();
        let mut next = Instant::now();
        loop {
            assert!(
                Instant::now() < deadline,
                "the peer did not see {command:?} within {timeout:?}; last: {:?}",
                got.last()
            );
            if Instant::now() >= next {
                self.send(command.0, command.1, command.2);
                next += period;
            }
            // The loop's period is the bound of this wait: the peer's samples are the event.
            let left = next.saturating_duration_since(Instant::now());
            if let Some(sample) = peer.next_sample(left) {
                let done = until(&sample);
                got.push(sample);
                if done {
                    return got;
                }
            }
        }
    }
}

/// Writes to stderr what a test measured (shown with --nocapture).
pub fn report(text: &str) {
    let mut err = std::io::stderr().lock();
    let _ = writeln!(err, "{text}");
}
