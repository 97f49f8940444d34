//! The whole edge: a VRPN test server -> the real `onav-ingest` -> the real `onav-loop`, on one
//! iceoryx2 prefix. The loop must go to failsafe while the VRPN server is gone and run again after
//! it is back (its DriveCommand mode, read off the bus).

#![allow(clippy::unwrap_used)] // Tests may unwrap (shop rule).

mod common;
mod support;
mod vrpn_support;

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Arc};
use std::time::{Duration, Instant};

use common::Prefix;
use onav_bus::ipc::{Bus, Subscriber};
use onav_bus::{DriveCommand, DriveMode};
use support::{Ingest, Proc};
use vrpn_support::*;

/// Starts `onav-loop` (100 Hz, stale after 50 ms) under `prefix`, READY awaited.
fn start_loop(prefix: &str, dir: &std::path::Path) -> Proc {
    let config = dir.join("loop.toml");
    std::fs::write(
        &config,
        "rate_hz = 100\nrobot = \"jackal\"\ngoal = [0.0, 6.1]\nstale_after_s = 0.05\n",
    )
    .unwrap();
    Proc::spawn(
        "loop",
        &support::bin("onav-loop"),
        &["--config", config.to_str().unwrap()],
        prefix,
    )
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
    // The loop's watchdog against a server going away: one stack at a time.
    let _stack = common::stack_lock();
    let dir = tempfile::tempdir().unwrap();
    let prefix = Prefix::unique("loop");
    let server = Server::bind();
    let port = server.port;
    let extra = "reconnect_min_s = 0.05\nreconnect_max_s = 0.2\n";
    let config = write_config(dir.path(), port, extra);
    let ingest = Ingest::start(prefix.as_str(), &config, &[]);
    let _loop = start_loop(prefix.as_str(), dir.path());
    let bus = Bus::open_with_prefix("vrpn-loop-test", prefix.as_str()).unwrap();
    let mut commands = bus.cmd_subscriber().unwrap();

    // Set by the test once the loop runs: the server then goes away.
    let leave = Arc::new(AtomicBool::new(false));
    let leave_server = Arc::clone(&leave);
    // Said by the server once its connection and listener are closed.
    let (gone_tx, gone_rx) = mpsc::channel::<()>();
    let (back_tx, back_rx) = mpsc::channel::<()>();
    let stop = Arc::new(AtomicBool::new(false));
    let stop_server = Arc::clone(&stop);
    let server_thread = std::thread::spawn(move || {
        let mut peer = server.accept();
        assert!(peer.describe());
        let next = peer.stream_until(1, &|_| leave_server.load(Ordering::SeqCst));
        drop(peer);
        drop(server);
        let _ = gone_tx.send(());
        back_rx.recv_timeout(WAIT).expect("told to come back");
        let server = Server::rebind(port);
        let mut peer = server.accept();
        assert!(peer.describe());
        peer.stream_until(next, &|_| stop_server.load(Ordering::SeqCst));
    });

    command_in(&mut commands, DriveMode::Run);
    // Until now the server streams: a failsafe stamped before this would be one the loop
    // entered while frames were coming.
    let leaving_at = onav_bus::monotonic_ns();
    leave.store(true, Ordering::SeqCst);
    let failsafe = command_in(&mut commands, DriveMode::Failsafe);
    assert_eq!(
        (failsafe.v, failsafe.omega),
        (0.0, 0.0),
        "failsafe commands zero"
    );
    assert!(
        failsafe.stamp_ns > leaving_at,
        "failsafe only once the server is going: {} ms before",
        (leaving_at - failsafe.stamp_ns) as f64 / 1e6
    );
    // The server has gone (its connection and listener closed) before it is told to come back.
    gone_rx.recv_timeout(WAIT).expect("the server went");
    back_tx.send(()).unwrap();
    let resumed = command_in(&mut commands, DriveMode::Run);
    assert!(resumed.seq > failsafe.seq);
    stop.store(true, Ordering::SeqCst);
    server_thread.join().unwrap();

    let (code, stats) = ingest.stop(libc::SIGTERM);
    assert_eq!(code, 0, "{stats}");
    assert_eq!(stat(&stats, "connects"), 2, "{stats}");
}
