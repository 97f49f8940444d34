//! The lab's heaviest load (docs/targets.md, docs/faults.md): Vicon UDP at 2 kHz with 32 bodies into
//! ingest, the loop at 1 kHz, the logger recording everything, for `ONAV_LOAD_S` seconds (default
//! 60). The figures come from the trial's own MCAP: the loop's overruns
//! (TickTiming.overruns), the logger's per-channel drops (COUNTS lines) and what ingest counted.
//!
//! The 10-minute run (release build, figures printed):
//!
//! ```text
//! cargo build --release --workspace --bins
//! ONAV_LOAD_S=600 ONAV_LOAD_FIFO=80 cargo test --release -p onav --test load -- --nocapture
//! ```
//!
//! (`ONAV_LOAD_FIFO=80` runs the loop at SCHED_FIFO 80 and ingest at 79 (`[ingest.rt]`), as in
//! the lab; it needs root. Ingest's socket asks for `rcvbuf_bytes` = `ONAV_LOAD_RCVBUF`, default
//! 4 MiB. Datagrams lost at the socket are the kernel's own count for ingest's socket, which
//! ingest reads at its end: `socket_drops` in its stats line.)
//!
//! The test asserts what must hold whatever the machine: every datagram parsed, every frame
//! ingest published (by its own count) accounted for in the log (written or counted as
//! dropped), a complete file. Zero drops and zero
//! overruns are asserted only with `ONAV_LOAD_STRICT=1` (a quiet machine, release build): on a
//! shared 2-core VM running debug binaries they are measured and printed, not promised.

mod common;
mod support;

use std::time::{Duration, Instant};

use onav_logger::{read_trial, schema::Channel};
use support::*;

const BODIES: usize = 32;
const MOCAP_HZ: f64 = 2000.0;
const BUFFER: usize = 4096;

#[test]
fn ingest_at_2_khz_with_32_bodies_into_the_loop_at_1_khz_with_the_logger_on() {
    let seconds: f64 = std::env::var("ONAV_LOAD_S")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(60.0);
    let strict = std::env::var_os("ONAV_LOAD_STRICT").is_some();
    let _stack = common::stack_lock();
    let prefix = Prefix::unique("load");
    let dir = tempfile::tempdir().expect("tempdir");
    let port = common::free_udp_port();
    let bodies = lab_bodies(BODIES - 1);
    let names: Vec<&str> = bodies.iter().map(String::as_str).collect();
    // ONAV_LOAD_FIFO=80: the loop at SCHED_FIFO 80 (needs root; reported refused otherwise).
    let rt = std::env::var("ONAV_LOAD_FIFO")
        .ok()
        .map_or(String::new(), |p| format!("[rt]\nfifo_priority = {p}\n"));
    let loop_cfg = write_file(dir.path(), "loop.toml", &loop_toml(1000.0, &rt));
    // Ingest's socket buffer (ONAV_LOAD_RCVBUF bytes, default 4 MiB: about a second of this
    // stream) and, with ONAV_LOAD_FIFO=P, ingest at SCHED_FIFO P-1 (just under the loop).
    let rcvbuf: usize = std::env::var("ONAV_LOAD_RCVBUF")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(4 << 20);
    let ingest_rt = std::env::var("ONAV_LOAD_FIFO")
        .ok()
        .and_then(|p| p.parse::<i32>().ok())
        .map_or(String::new(), |p| {
            format!("[rt]\nfifo_priority = {}\n", (p - 1).max(1))
        });
    let ingest_cfg = write_file(
        dir.path(),
        "ingest.toml",
        &ingest_toml(
            port,
            &names,
            &format!("buffer_size = {BUFFER}\nrcvbuf_bytes = {rcvbuf}\n{ingest_rt}"),
        ),
    );
    let out = dir.path().join("trials");
    let mut logger = Proc::spawn(
        "logger",
        &bin("onav-logger"),
        &["--out", &out.to_string_lossy(), "--name", "load"],
        prefix.as_str(),
    );
    let mut onav_loop = start_loop(&loop_cfg, prefix.as_str());
    let mut ingest = Proc::spawn(
        "ingest",
        &bin("onav-ingest"),
        &["--config", &ingest_cfg],
        prefix.as_str(),
    );

    let vicon = ViconStream::start(port, BUFFER, MOCAP_HZ, lab_frame(BODIES - 1));
    let started = Instant::now();
    // The run's length is the point of this test: wait it out, watching the processes.
    while started.elapsed() < Duration::from_secs_f64(seconds) {
        for p in [&mut logger, &mut onav_loop, &mut ingest] {
            assert!(
                p.try_wait().is_none(),
                "{} died\n{}",
                p.name,
                p.stderr().text()
            );
        }
        std::thread::sleep(Duration::from_millis(200));
    }
    let sent = vicon.stop();
    // Ingest first: its count of what it published is then final, and every frame of it came
    // before the loop's Stop, which ends the trial file.
    let ingest_status = ingest.interrupt(WAIT);
    assert!(ingest_status.success());
    assert!(onav_loop.interrupt(WAIT).success());
    let finished = logger
        .wait_line(|l| l.starts_with("FINISHED "), WAIT)
        .unwrap_or_else(|| {
            panic!(
                "the trial file was not finished\n{}",
                logger.stderr().text()
            )
        });
    let logger_status = logger.interrupt(WAIT);
    assert!(
        logger_status.success(),
        "logger: {logger_status}\n{}",
        logger.stderr().text()
    );
    let stats = ingest.first_line("onav-ingest stats:");
    let counts = Counts::of(&logger);
    let count = |topic: &str, key: &str| counts.get(topic, key);
    let queue_warnings: Vec<String> = logger
        .stderr()
        .all()
        .into_iter()
        .filter(|l| l.contains("dropped on a full queue"))
        .collect();

    let trial = read_trial(std::path::Path::new(
        finished.trim_start_matches("FINISHED ").trim(),
    ))
    .expect("read the trial");
    assert!(trial.complete, "the trial file is complete");
    let last_timing = trial.timings.last().expect("timings");
    let overruns = last_timing.overruns;
    let ticks = trial.timings.len() as u64;

    // Ingest: every datagram that reached its socket parsed and published.
    let datagrams = field(&stats, "datagrams").expect("datagrams");
    assert_eq!(field(&stats, "malformed"), Some(0), "{stats}");
    assert_eq!(
        field(&stats, "frames_published"),
        Some(datagrams),
        "{stats}"
    );
    // The loop used 32-body frames: every state saw the 31 humans' frame (not a partial one).
    assert!(trial.frames.iter().all(|f| f.body_count as usize == BODIES));
    // Every frame ingest published (its own count; its seq counts them from 0) is in the log or
    // counted as dropped by the logger: no silent loss. Frames sent before the logger first
    // looked at ingest's new publisher (iceoryx2 0.10 can lose those, see onav_bus::ipc) are
    // the `first_seq` ones before the log's first frame: printed, and none with
    // ONAV_LOAD_STRICT.
    let published = field(&stats, "frames_published").expect("frames_published");
    let frames_dropped = count("/onav/mocap/frames", "drops");
    let frames_written = count("/onav/mocap/frames", "written");
    assert_eq!(frames_written, trial.frames.len() as u64, "COUNTS written");
    let first_seq = trial.frames.first().map_or(0, |f| f.seq);
    let last_seq = trial.frames.last().map(|f| f.seq);
    assert_eq!(
        last_seq.map(|s| s + 1),
        Some(published),
        "the log ends with the last frame ingest published"
    );
    assert_eq!(
        frames_written + frames_dropped,
        published - first_seq,
        "frames ingest published that are neither in the log nor counted dropped"
    );
    let cmd_dropped = count("/onav/robot/cmd", "drops");
    let timing_dropped = count("/onav/control/timing", "drops");
    let state_dropped = count("/onav/control/state", "drops");
    let kernel_lost = sent.saturating_sub(datagrams);
    // The kernel's own count of datagrams dropped on ingest's socket (its receive buffer full),
    // read by ingest from /proc/net/udp at its end: what was sent is what ingest read, what the
    // kernel dropped, and what was still queued when ingest stopped.
    let socket_drops = field(&stats, "socket_drops").expect("socket_drops");
    assert!(
        datagrams + socket_drops <= sent,
        "read {datagrams} + dropped {socket_drops} > sent {sent}"
    );
    let rcvbuf_line = ingest
        .stderr()
        .all()
        .into_iter()
        .find(|l| l.contains("rcvbuf requested"))
        .unwrap_or_default();
    eprintln!(
        "load {seconds} s: {sent} datagrams sent at {MOCAP_HZ} Hz x {BODIES} bodies, {datagrams} read by ingest \
         ({kernel_lost} not read: {socket_drops} dropped at the socket by the kernel's count), \
         {} frames in the log ({frames_dropped} dropped); \
         loop {ticks} ticks at 1 kHz, {overruns} overruns; log drops: cmd {cmd_dropped}, state {state_dropped}, \
         timing {timing_dropped}; queue: {queue_warnings:?}; input gaps at the loop {}; \
         {first_seq} frames published before the logger first looked\n{rcvbuf_line}",
        trial.frames.len(),
        last_timing.input_gaps
    );
    if strict {
        assert_eq!(
            first_seq, 0,
            "frames published before the logger first looked"
        );
        assert_eq!(overruns, 0, "loop overruns");
        for c in [
            Channel::MocapFrames,
            Channel::RobotCmd,
            Channel::ControlState,
            Channel::ControlTiming,
        ] {
            assert_eq!(count(c.topic(), "drops"), 0, "{} drops", c.topic());
        }
        assert!(queue_warnings.is_empty(), "{queue_warnings:?}");
        assert_eq!(
            socket_drops, 0,
            "datagrams the kernel dropped at ingest's socket"
        );
        assert_eq!(kernel_lost, 0, "datagrams lost before ingest read them");
    }
}
