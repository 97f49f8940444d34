//! The real `onav-logger` process over real iceoryx2 services: two trials published from the
//! test, SIGINT, and the files checked with the independent Python reader.

#![allow(clippy::unwrap_used)]

#[path = "../logger/tests/common/mod.rs"]
mod logger_common;

mod common;
mod support;

use common::{bin, stack_lock, Prefix};
use logger_common::*;
use onav_bus::ipc::Bus;
use onav_bus::{monotonic_ns, Origin, TrialEvent, TrialEventKind};
use std::path::PathBuf;
use std::time::{Duration, Instant};
use support::Proc;

/// Bounded wait for everything the tests wait on.
const WAIT: Duration = Duration::from_secs(30);

/// Starts `onav-logger` (trial name `live`, flush every 20 ms) into `out` under `prefix`, READY
/// awaited.
fn start_logger(prefix: &Prefix, out: &std::path::Path) -> Proc {
    Proc::spawn(
        "logger",
        &bin("onav-logger"),
        &[
            "--out",
            out.to_str().unwrap(),
            "--name",
            "live",
            "--flush-ms",
            "20",
        ],
        prefix.as_str(),
    )
}

/// The next stdout line of `logger` starting with `start` (bounded).
fn expect_line(logger: &mut Proc, start: &str) -> String {
    logger
        .wait_line(|l| l.starts_with(start), WAIT)
        .unwrap_or_else(|| {
            panic!(
                "no {start:?} line from onav-logger; saw {:?}",
                logger.stdout().all()
            )
        })
}

/// Publishes `ticks` ticks of every loop and mocap payload at about 1 kHz (the loop's top
/// rate: a publisher's pace, not a synchronisation).
fn publish_ticks(bus: &Bus, first: u64, ticks: u64) {
    let mut mocap = bus.mocap_publisher().unwrap();
    let mut cmds = bus.cmd_publisher().unwrap();
    let mut states = bus.state_publisher().unwrap();
    let mut timings = bus.timing_publisher().unwrap();
    let mut sents = bus.sent_publisher().unwrap();
    let start = Instant::now();
    for i in 0..ticks {
        let k = first + i;
        mocap.publish(&mut frame(k)).unwrap();
        states.publish(&mut state(k)).unwrap();
        cmds.publish(&mut cmd(k)).unwrap();
        let mut t = timing(k);
        t.publish_ns = monotonic_ns();
        timings.publish(&mut t).unwrap();
        let mut v = sent(k);
        v.stamp_ns = monotonic_ns();
        sents.publish(&mut v).unwrap();
        let next = start + Duration::from_millis(i + 1);
        std::thread::sleep(next.saturating_duration_since(Instant::now()));
    }
}

fn event(kind: TrialEventKind, reason: &str) -> TrialEvent {
    TrialEvent::new(kind, Origin::Launcher, 0, reason)
}

#[test]
fn the_logger_records_two_trials_and_finishes_on_sigint() {
    let _stack = stack_lock();
    let prefix = Prefix::unique("logtest");
    let dir = tempfile::tempdir().unwrap();
    let mut logger = start_logger(&prefix, dir.path());

    let bus = Bus::open_with_prefix("logger-test", prefix.as_str()).unwrap();
    let mut events = bus.events_publisher().unwrap();
    // Trial 1: start, 300 ticks, stop.
    events
        .publish(&mut event(TrialEventKind::Start, "trial one"))
        .unwrap();
    publish_ticks(&bus, 0, 300);
    events
        .publish(&mut event(TrialEventKind::Stop, "done"))
        .unwrap();
    let first: PathBuf = expect_line(&mut logger, "FINISHED ")["FINISHED ".len()..].into();
    let counts = expect_line(&mut logger, "COUNTS /onav/mocap/frames");
    assert_eq!(
        counts,
        "COUNTS /onav/mocap/frames written=300 drops=0 restarts=0 lost=0"
    );

    // Trial 2: start, 50 ticks, then SIGINT mid-trial.
    events
        .publish(&mut event(TrialEventKind::Start, "trial two"))
        .unwrap();
    publish_ticks(&bus, 300, 50);
    // The publishers' samples are in the logger's buffers once publish returned; SIGINT now.
    logger.signal(libc::SIGINT);
    let second: PathBuf = expect_line(&mut logger, "FINISHED ")["FINISHED ".len()..].into();
    let status = logger.wait_exit(WAIT);
    assert!(status.success(), "{status}");

    assert_ne!(first, second);
    let files: Vec<_> = std::fs::read_dir(dir.path()).unwrap().collect();
    assert_eq!(files.len(), 2, "one file per trial");

    let r1 = python_report(&first, &[]);
    for topic in [
        "/onav/mocap/frames",
        "/onav/robot/cmd",
        "/onav/control/state",
        "/onav/control/timing",
        "/onav/robot/sent",
        "/cmd_vel",
        "/tf",
    ] {
        assert_eq!(r1["channels"][topic]["count"], 300, "{topic}");
        assert_eq!(r1["channels"][topic]["seq_gaps"], 0, "{topic}");
        assert_eq!(r1["channels"][topic]["log_time_is_stamp"], true, "{topic}");
    }
    assert_eq!(r1["channels"]["/onav/trial/events"]["count"], 2);
    assert_eq!(
        r1["channels"]["/onav/trial/events"]["first"]["reason"],
        "trial one"
    );
    let s = &r1["channels"]["/onav/control/state"]["last"];
    assert_eq!(s["seq"], 299);
    assert_eq!(f64_of(&s["z"]).to_bits(), (0.1f64 + 0.2).to_bits());
    assert_eq!(f64_of(&s["chi"]).to_bits(), state(299).chi.to_bits());
    assert_eq!(
        r1["channels"]["/tf"]["first"]["transforms"][1]["child_frame_id"],
        "human_1"
    );
    assert_eq!(r1["metadata"]["onav"]["name"], "live");

    let r2 = python_report(&second, &[]);
    assert_eq!(r2["channels"]["/onav/control/state"]["count"], 50);
    // New publishers count seq from 0 again; the tick goes on.
    assert_eq!(r2["channels"]["/onav/control/state"]["first"]["seq"], 0);
    assert_eq!(r2["channels"]["/onav/control/state"]["first"]["tick"], 300);
    assert_eq!(r2["channels"]["/onav/trial/events"]["count"], 1);
}

#[test]
fn after_kill_9_the_flushed_chunks_stream_out_and_recover_into_a_finished_copy() {
    let _stack = stack_lock();
    let prefix = Prefix::unique("logkill");
    let dir = tempfile::tempdir().unwrap();
    let mut logger = start_logger(&prefix, dir.path());
    let file = std::fs::read_dir(dir.path())
        .unwrap()
        .next()
        .expect("the first trial file exists at READY")
        .unwrap()
        .path();

    let bus = Bus::open_with_prefix("logger-kill-test", prefix.as_str()).unwrap();
    let mut events = bus.events_publisher().unwrap();
    events
        .publish(&mut event(TrialEventKind::Start, "to be killed"))
        .unwrap();
    publish_ticks(&bus, 0, 200);

    // Bounded wait until the timed flush (20 ms) has put every state in a closed chunk.
    let deadline = Instant::now() + WAIT;
    loop {
        let reader = onav_logger::TrialReader::open(&file, onav_logger::Select::ALL).unwrap();
        let states = reader
            .flatten()
            .filter(|m| m.channel == onav_logger::Channel::ControlState)
            .count();
        if states == 200 {
            break;
        }
        assert!(Instant::now() < deadline, "only {states} states flushed");
        std::thread::sleep(Duration::from_millis(10));
    }
    logger.kill9();
    // Opening a node cleans the dead logger's resources out of the shared memory.
    drop(Bus::open_with_prefix("logger-kill-cleanup", prefix.as_str()).unwrap());

    // No footer: Python's streaming reader gets the closed chunks, and says where it ended.
    let py = python_report(&file, &["--stream"]);
    assert_eq!(py["channels"]["/onav/control/state"]["count"], 200);
    assert_eq!(py["channels"]["/onav/mocap/frames"]["count"], 200);
    assert_eq!(py["channels"]["/onav/control/state"]["seq_gaps"], 0);

    // The logger rewrites a finished copy that the seeking reader accepts.
    let out = common::run_bounded(
        &bin("onav-logger"),
        &[
            "--out",
            dir.path().to_str().unwrap(),
            "--recover",
            file.to_str().unwrap(),
        ],
        &[],
        WAIT,
    );
    assert!(out.status.success(), "{}", out.stderr);
    let line = out
        .stdout
        .lines()
        .find(|l| l.starts_with("RECOVERED "))
        .unwrap();
    assert!(line.ends_with("complete=false"), "{line}");
    let copy: PathBuf = line["RECOVERED ".len()..].split(' ').next().unwrap().into();
    let r = python_report(&copy, &[]);
    assert_eq!(r["channels"]["/onav/control/state"]["count"], 200);
    assert_eq!(r["channels"]["/tf"]["count"], 200);
    assert_eq!(
        r["metadata"]["onav"]["recovered_from"],
        file.display().to_string()
    );
}
