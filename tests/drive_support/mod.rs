//! Test support for the DDS tests: the Cyclone DDS peer (`cmd_vel_peer.py`), the `onav-drive`
//! process, and a stand-in for the loop on the bus. Each test runs in its own loopback-only
//! network namespace (tests/common's `in_loopback_netns`).
#![allow(dead_code)]

use std::io::Write;
use std::process::ExitStatus;
use std::time::{Duration, Instant};

use onav_bus::ipc::{Bus, Publisher};
use onav_bus::{DriveCommand, DriveMode};
use onav_proc::{Output, Process, Spec};

pub use super::common::{in_loopback_netns, python, root as workspace, Prefix};

/// The longest any one wait of these tests lasts.
pub const WAIT: Duration = Duration::from_secs(20);

/// A unique iceoryx2 prefix for one test (its files removed when dropped).
pub fn prefix(test: &str) -> Prefix {
    Prefix::unique(&format!("drv{test}"))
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

/// The Cyclone DDS peer.
pub struct Peer {
    process: Process,
    cursor: usize,
}

impl Peer {
    /// Starts the peer on `topic` (`rt/...`) for `message` (`Twist` or `TwistStamped`) in
    /// `domain`, and waits for its `ready`.
    pub fn start(topic: &str, message: &str, domain: u16) -> Peer {
        let script = workspace().join("tests/py/cmd_vel_peer.py");
        let python = python();
        let ok = std::process::Command::new(&python)
            .args(["-c", "import cyclonedds.domain"])
            .stderr(std::process::Stdio::null())
            .status()
            .is_ok_and(|s| s.success());
        assert!(
            ok,
            "{} has no `cyclonedds`: run scripts/test.sh, or `{} -m pip install -r scripts/requirements-test.txt`",
            python.display(),
            python.display()
        );
        let spec = Spec::new("peer", &python)
            .arg(script)
            .args(["--topic", topic, "--type", message, "--domain"])
            .arg(domain.to_string())
            .args(["--max-seconds", "150"])
            .stdin_piped()
            .stdout(Output::keep());
        let mut peer = Peer {
            process: Process::spawn(&spec).expect("the DDS peer starts"),
            cursor: 0,
        };
        match peer.next(WAIT) {
            Some(PeerEvent::Ready) => peer,
            other => panic!("the peer did not get ready: {other:?}"),
        }
    }

    /// The next event, waiting at most `timeout` (lines that are not events are passed over).
    pub fn next(&mut self, timeout: Duration) -> Option<PeerEvent> {
        let line = self
            .process
            .stdout()
            .wait_next(&mut self.cursor, timeout, |l| parse_peer_line(l).is_some())?;
        parse_peer_line(&line)
    }

    /// The next sample, waiting at most `timeout` (match events are skipped).
    pub fn next_sample(&mut self, timeout: Duration) -> Option<Sample> {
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
        &mut self,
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
    pub fn samples_for(&mut self, window: Duration) -> Vec<Sample> {
        let deadline = Instant::now() + window;
        let mut got = Vec::new();
        while let Some(s) = self.next_sample(deadline.saturating_duration_since(Instant::now())) {
            got.push(s);
        }
        got
    }

    /// Closes the peer's stdin; it exits.
    pub fn stop(mut self) {
        self.process.close_stdin();
        let _ = self.process.wait_exit(WAIT);
    }
}

/// The `onav-drive` process.
pub struct DriveProcess {
    process: Process,
    /// The config file's folder (kept until the process ends).
    pub _dir: tempfile::TempDir,
}

impl DriveProcess {
    /// Writes `table` (a `[drive]` table body) to a file, starts `onav-drive --config FILE`
    /// under `prefix`, and waits for `READY`.
    pub fn start(prefix: &Prefix, table: &str) -> DriveProcess {
        let dir = tempfile::tempdir().expect("tempdir");
        let config = dir.path().join("drive.toml");
        std::fs::write(&config, table).expect("config");
        let spec = Spec::new("drive", env!("CARGO_BIN_EXE_onav-drive"))
            .arg("--config")
            .arg(&config)
            .env(onav_bus::PREFIX_ENV, prefix.as_str())
            .env(
                "RUST_LOG",
                "info,rustdds=warn,ros2_client=warn,ros2_client::distributions=error",
            )
            .stdout(Output::keep());
        let mut process = Process::spawn(&spec).expect("onav-drive starts");
        if let Err(e) = process.wait_ready(WAIT) {
            panic!(
                "onav-drive did not print READY: {e}: {:?}",
                process.stdout().all()
            );
        }
        DriveProcess { process, _dir: dir }
    }

    /// Sends SIGINT, waits (bounded) for the exit, returns the status and the stdout lines.
    pub fn interrupt(mut self) -> (Option<ExitStatus>, Vec<String>) {
        self.process.signal(libc::SIGINT).expect("SIGINT");
        let status = self.process.wait_exit(WAIT).ok();
        (status, self.process.stdout().all())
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
    pub fn open(prefix: &Prefix) -> FakeLoop {
        let bus = Bus::open_with_prefix("drive-test-loop", prefix.as_str()).expect("bus");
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
        peer: &mut Peer,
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
