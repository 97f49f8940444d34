//! The real `onav-ingest` binary over real UDP on loopback and a real iceoryx2 bus in its own prefix.

#![allow(clippy::unwrap_used)] // Tests may unwrap (shop rule).

use std::io::{BufRead, BufReader};
use std::net::{SocketAddr, UdpSocket};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError};
use std::time::{Duration, Instant};

use onav_bus::ipc::{Bus, Subscriber, PREFIX_ENV};
use onav_bus::{Body, MocapFrame};
use onav_wire::vicon::{self, ViconObject};

const BUFFER_SIZE: usize = 512;
const STARTUP: Duration = Duration::from_secs(30);
const FRAME_WAIT: Duration = Duration::from_secs(10);

/// A running `onav-ingest`, killed if the test fails before stopping it (its log is then printed).
struct Ingest {
    child: Child,
    lines: Receiver<String>,
    log: std::path::PathBuf,
}

impl Ingest {
    /// Starts the binary; its stderr goes to `log.txt` next to the config.
    fn start(prefix: &str, config: &std::path::Path, port: u16) -> Ingest {
        let log = config.with_file_name("log.txt");
        let stderr = std::fs::File::create(&log).expect("log file");
        let mut child = Command::new(env!("CARGO_BIN_EXE_onav-ingest"))
            .arg("--config")
            .arg(config)
            .arg("--port")
            .arg(port.to_string())
            .env(PREFIX_ENV, prefix)
            .env("RUST_LOG", "info")
            .stdout(Stdio::piped())
            .stderr(stderr)
            .spawn()
            .expect("spawn onav-ingest");
        let stdout = child.stdout.take().expect("stdout piped");
        let (tx, lines) = mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines().map_while(Result::ok) {
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
        Ingest { child, lines, log }
    }

    /// The next stdout line that starts with `prefix`, within `timeout`.
    fn line_starting(&self, prefix: &str, timeout: Duration) -> String {
        let deadline = Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match self.lines.recv_timeout(left) {
                Ok(line) if line.starts_with(prefix) => return line,
                Ok(_) => {}
                Err(RecvTimeoutError::Timeout) => panic!("no {prefix:?} line within {timeout:?}"),
                Err(RecvTimeoutError::Disconnected) => {
                    panic!("onav-ingest closed stdout before {prefix:?}")
                }
            }
        }
    }

    /// Sends `signal`, then returns the exit code and the stats line within a bounded wait.
    fn stop(mut self, signal: libc::c_int) -> (i32, String) {
        // SAFETY: kill(2) on our own child's pid; no memory is involved.
        let rc = unsafe { libc::kill(self.child.id() as libc::pid_t, signal) };
        assert_eq!(rc, 0, "kill({signal}) failed");
        let stats = self.line_starting("onav-ingest stats:", FRAME_WAIT);
        // Stdout closes when the process exits.
        loop {
            match self.lines.recv_timeout(FRAME_WAIT) {
                Ok(_) => {}
                Err(RecvTimeoutError::Disconnected) => break,
                Err(RecvTimeoutError::Timeout) => panic!("onav-ingest did not exit after SIGTERM"),
            }
        }
        let status = self.child.wait().expect("wait");
        (status.code().unwrap_or(-1), stats)
    }
}

impl Drop for Ingest {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
        if std::thread::panicking() {
            let log = std::fs::read_to_string(&self.log).unwrap_or_default();
            eprintln!("--- onav-ingest stderr ---\n{log}");
        }
    }
}

fn free_udp_port() -> u16 {
    UdpSocket::bind("127.0.0.1:0")
        .and_then(|s| s.local_addr())
        .map(|a| a.port())
        .expect("a free UDP port")
}

fn datagram(frame_number: u32, objects: &[ViconObject]) -> Vec<u8> {
    let mut buf = vec![0u8; BUFFER_SIZE];
    let len = vicon::encode(frame_number, objects, BUFFER_SIZE, &mut buf).expect("encode");
    buf.truncate(len);
    buf
}

/// The next frame on the bus within a bounded wait.
fn next_frame(sub: &mut Subscriber<MocapFrame>) -> MocapFrame {
    let deadline = Instant::now() + FRAME_WAIT;
    loop {
        if let Some(frame) = sub.try_recv().expect("receive") {
            return frame;
        }
        let left = deadline.saturating_duration_since(Instant::now());
        assert!(!left.is_zero(), "no mocap frame within {FRAME_WAIT:?}");
        sub.wait(left).expect("wait");
    }
}

/// An iceoryx2 prefix no other test or run shares.
fn unique_prefix(test: &str) -> String {
    format!(
        "onav_test_ingest_{test}_{}_{}_",
        std::process::id(),
        onav_bus::monotonic_ns() % 1_000_000_000
    )
}

fn stat(line: &str, key: &str) -> u64 {
    line.split_whitespace()
        .find_map(|kv| kv.strip_prefix(key)?.strip_prefix('='))
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| panic!("no {key} in {line:?}"))
}

#[test]
fn ingest_publishes_vicon_datagrams_as_frames_and_drops_the_bad_ones() {
    let prefix = unique_prefix("udp");
    let dir = tempfile::tempdir().expect("tempdir");
    let config = dir.path().join("stack.toml");
    std::fs::write(
        &config,
        format!(
            "[loop]\nrate_hz = 100\n\n[ingest]\nbind = \"127.0.0.1\"\nsource = \"127.0.0.1\"\n\
             buffer_size = {BUFFER_SIZE}\nbodies = [\"jackal\", \"human1\"]\n"
        ),
    )
    .expect("write config");
    let port = free_udp_port();
    let ingest = Ingest::start(&prefix, &config, port);
    ingest.line_starting("READY", STARTUP);

    let bus = Bus::open_with_prefix("ingest-test", &prefix).expect("bus");
    let mut sub = bus.mocap_subscriber().expect("subscriber");
    let vicon = UdpSocket::bind("127.0.0.1:0").expect("sender socket");
    let to: SocketAddr = ([127, 0, 0, 1], port).into();
    let send = |bytes: &[u8]| {
        vicon.send_to(bytes, to).expect("send");
    };

    // Two tracked bodies, human first on the wire; heading 90 degrees for the jackal.
    let yaw = std::f64::consts::FRAC_PI_2;
    let jackal = ViconObject::new("jackal", [1500.0, -250.0, 80.0], [0.0, 0.0, yaw]).unwrap();
    let human = ViconObject::new("human1", [4000.0, 1000.0, 0.0], [0.0, 0.0, 0.0]).unwrap();
    send(&datagram(100, &[human, jackal]));
    let f = next_frame(&mut sub);
    assert_eq!(f.frame_number, 100);
    assert_eq!(f.body_count, 2);
    let (j, h) = (f.bodies()[0], f.bodies()[1]);
    assert_eq!((j.id, j.name(), h.id, h.name()), (0, "jackal", 1, "human1"));
    assert_eq!(j.pos, [1.5, -0.25, 0.08]);
    assert_eq!(h.pos, [4.0, 1.0, 0.0]);
    let c = (yaw / 2.0).cos();
    for (got, want) in j.quat.iter().zip([c, 0.0, 0.0, c]) {
        assert!((got - want).abs() < 1e-12, "quat {:?}", j.quat);
    }
    assert_eq!(h.quat, [1.0, 0.0, 0.0, 0.0]);
    assert!(j.is_tracked() && h.is_tracked());
    assert!(f.receive_time_ns > 0 && f.publish_time_ns >= f.receive_time_ns);
    let first_seq = f.seq;

    // The human leaves the stream: still in the frame, occluded, at its last pose.
    send(&datagram(101, &[jackal]));
    let f = next_frame(&mut sub);
    assert_eq!(f.frame_number, 101);
    assert_eq!(f.seq, first_seq + 1);
    let h = f.bodies()[1];
    assert_eq!(
        (h.name(), h.flags, h.pos),
        ("human1", Body::OCCLUDED, [4.0, 1.0, 0.0])
    );
    assert!(!h.is_tracked());

    // A malformed burst, a repeat and a reorder: none may become a frame.
    let good = datagram(102, &[jackal, human]);
    let mut nan = good.clone();
    nan[5 + 3 + 24..5 + 3 + 24 + 8].copy_from_slice(&f64::NAN.to_le_bytes());
    let mut lying = datagram(102, &[jackal]);
    lying[4] = 3;
    let mut bad_size = good.clone();
    bad_size[6] = 71;
    let burst: Vec<Vec<u8>> = vec![
        good[..100].to_vec(),       // truncated mid-object
        nan,                        // NaN trans_x
        lying,                      // claims 3 items, carries 1 (then padding)
        bad_size,                   // data_size 71
        vec![0u8; 3],               // shorter than the header
        vec![0u8; BUFFER_SIZE + 1], // longer than buffer_size
        datagram(101, &[jackal]),   // repeated frame number
        datagram(99, &[jackal]),    // reordered
    ];
    for bytes in &burst {
        send(bytes);
    }
    // From an address other than the configured source, if this host lets us bind one.
    let stranger = UdpSocket::bind("127.0.0.2:0").ok();
    if let Some(s) = &stranger {
        s.send_to(&datagram(102, &[jackal]), to)
            .expect("send from 127.0.0.2");
    } else {
        eprintln!("cannot bind 127.0.0.2: source filtering not exercised over UDP");
    }
    // The next frame is the good 102, so nothing before it was published.
    send(&good);
    let f = next_frame(&mut sub);
    assert_eq!(f.frame_number, 102);
    assert_eq!(f.seq, first_seq + 2);
    assert!(f.bodies().iter().all(Body::is_tracked));
    // Across a gap.
    send(&datagram(110, &[jackal, human]));
    assert_eq!(next_frame(&mut sub).frame_number, 110);
    assert_eq!(sub.try_recv().expect("receive"), None);

    let (code, stats) = ingest.stop(libc::SIGTERM);
    assert_eq!(code, 0, "exit code; stats {stats}");
    assert_eq!(stat(&stats, "frames_published"), 4, "{stats}");
    assert_eq!(stat(&stats, "malformed"), 6, "{stats}");
    assert_eq!(stat(&stats, "repeated"), 1, "{stats}");
    assert_eq!(stat(&stats, "reordered"), 1, "{stats}");
    assert_eq!(stat(&stats, "gaps"), 1, "{stats}");
    assert_eq!(stat(&stats, "missed_frames"), 7, "{stats}");
    let rejected = u64::from(stranger.is_some());
    assert_eq!(stat(&stats, "rejected_source"), rejected, "{stats}");
    assert_eq!(stat(&stats, "datagrams"), 12 + rejected, "{stats}");
}

#[test]
fn a_bad_config_is_refused_naming_the_field() {
    let dir = tempfile::tempdir().expect("tempdir");
    let config = dir.path().join("bad.toml");
    std::fs::write(&config, "[ingest]\nbodies = [\"jackal\", \"jackal\"]\n").expect("write");
    let out = Command::new(env!("CARGO_BIN_EXE_onav-ingest"))
        .arg("--config")
        .arg(&config)
        .env(
            PREFIX_ENV,
            format!("onav_test_badcfg_{}_", std::process::id()),
        )
        .output()
        .expect("run onav-ingest");
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("bodies[1]"), "{stderr}");
    assert!(!String::from_utf8_lossy(&out.stdout).contains("READY"));
}

#[test]
fn sigint_stops_ingest_with_exit_0_and_its_counters() {
    let dir = tempfile::tempdir().expect("tempdir");
    let config = dir.path().join("ingest.toml");
    // A bare ingest config (what the launcher writes from the stack's [ingest] table).
    std::fs::write(&config, "bind = \"127.0.0.1\"\nbodies = [\"jackal\"]\n").expect("write");
    let ingest = Ingest::start(&unique_prefix("sigint"), &config, free_udp_port());
    ingest.line_starting("READY", STARTUP);
    let (code, stats) = ingest.stop(libc::SIGINT);
    assert_eq!(code, 0, "{stats}");
    assert_eq!(stat(&stats, "datagrams"), 0, "{stats}");
}
