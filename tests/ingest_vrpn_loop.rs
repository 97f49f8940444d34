//! The whole edge: a VRPN test server -> the real `onav-ingest` -> the real `onav-loop`, on one
//! iceoryx2 prefix. The loop must go to failsafe while the VRPN server is gone and run again after
//! it is back (its DriveCommand mode, read off the bus).
//!
//! `onav-loop` belongs to the rt-loop crate; this test uses the binary next to `onav-ingest` in the
//! target directory (a workspace build puts it there) and says so and passes when it is missing.

#![allow(clippy::unwrap_used)] // Tests may unwrap (shop rule).

mod vrpn_support;

use std::io::{BufRead, BufReader};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Arc};
use std::time::{Duration, Instant};

use onav_bus::ipc::{Bus, Subscriber, PREFIX_ENV};
use onav_bus::{DriveCommand, DriveMode};
use vrpn_support::*;

/// `onav-loop`, as cargo built it for this test run.
fn loop_binary() -> Option<PathBuf> {
    Some(PathBuf::from(env!("CARGO_BIN_EXE_onav-loop")))
}

/// A running `onav-loop`, killed on drop.
struct Loop {
    child: Child,
}

impl Drop for Loop {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn start_loop(binary: &PathBuf, prefix: &str, dir: &std::path::Path) -> Loop {
    let config = dir.join("loop.toml");
    std::fs::write(
        &config,
        "rate_hz = 100\nrobot = \"jackal\"\ngoal = [0.0, 6.1]\nstale_after_s = 0.05\n",
    )
    .unwrap();
    let mut child = Command::new(binary)
        .arg("--config")
        .arg(&config)
        .env(PREFIX_ENV, prefix)
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("spawn onav-loop");
    let stdout = child.stdout.take().unwrap();
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(stdout).lines().map_while(Result::ok) {
            if tx.send(line).is_err() {
                break;
            }
        }
    });
    let deadline = Instant::now() + STARTUP;
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        match rx.recv_timeout(left) {
            Ok(line) if line == "READY" => break,
            Ok(_) => {}
            Err(e) => panic!("onav-loop not READY within {STARTUP:?}: {e}"),
        }
    }
    Loop { child }
}

/// The next command in `mode`, within [`WAIT`].
fn command_in(sub: &mut Subscriber<DriveCommand>, mode: DriveMode) -> DriveCommand {
    let deadline = Instant::now() + WAIT;
    loop {
        while let Some(c) = sub.try_recv().expect("receive") {
            if DriveMode::try_from(c.mode) == Ok(mode) {
                return c;
            }
        }
        let left = deadline.saturating_duration_since(Instant::now());
        assert!(!left.is_zero(), "no {mode:?} command within {WAIT:?}");
        sub.wait(left.min(Duration::from_millis(200)))
            .expect("wait");
    }
}

#[test]
fn the_loop_goes_to_failsafe_while_the_vrpn_server_is_gone_and_resumes_after() {
    let Some(binary) = loop_binary() else {
        eprintln!("onav-loop is not built next to onav-ingest: loop failsafe test not run");
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let prefix = unique_prefix("loop");
    let server = Server::bind();
    let port = server.port;
    let extra = "reconnect_min_s = 0.05\nreconnect_max_s = 0.2\n";
    let config = write_config(dir.path(), port, extra);
    let ingest = Ingest::start(&prefix, &config);
    ingest.line_starting("READY", STARTUP);
    let _loop = start_loop(&binary, &prefix, dir.path());
    let bus = Bus::open_with_prefix("vrpn-loop-test", &prefix).unwrap();
    let mut commands = bus.cmd_subscriber().unwrap();

    // Set by the test once the loop runs: the server then goes away.
    let leave = Arc::new(AtomicBool::new(false));
    let leave_server = Arc::clone(&leave);
    // Set by the server once its connection and listener are closed.
    let gone = Arc::new(AtomicBool::new(false));
    let gone_server = Arc::clone(&gone);
    let (back_tx, back_rx) = mpsc::channel::<()>();
    let stop = Arc::new(AtomicBool::new(false));
    let stop_server = Arc::clone(&stop);
    let server_thread = std::thread::spawn(move || {
        let mut peer = server.accept();
        assert!(peer.describe());
        let next = peer.stream_until(1, &|_| leave_server.load(Ordering::SeqCst));
        drop(peer);
        drop(server);
        gone_server.store(true, Ordering::SeqCst);
        back_rx.recv_timeout(WAIT).expect("told to come back");
        let server = Server::rebind(port);
        let mut peer = server.accept();
        assert!(peer.describe());
        peer.stream_until(next, &|_| stop_server.load(Ordering::SeqCst));
    });

    command_in(&mut commands, DriveMode::Run);
    leave.store(true, Ordering::SeqCst);
    let failsafe = command_in(&mut commands, DriveMode::Failsafe);
    assert_eq!(
        (failsafe.v, failsafe.omega),
        (0.0, 0.0),
        "failsafe commands zero"
    );
    assert!(
        gone.load(Ordering::SeqCst),
        "failsafe only once the server is gone"
    );
    back_tx.send(()).unwrap();
    let resumed = command_in(&mut commands, DriveMode::Run);
    assert!(resumed.seq > failsafe.seq);
    stop.store(true, Ordering::SeqCst);
    server_thread.join().unwrap();

    let (code, stats) = ingest.stop();
    assert_eq!(code, 0, "{stats}");
    assert_eq!(stat(&stats, "connects"), 2, "{stats}");
}
