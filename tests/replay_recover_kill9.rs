//! `onav-replay recover` on the file of a real `onav-logger` killed with SIGKILL mid-trial: every
//! message of the closed chunks comes back, and the copy opens in Python mcap's seeking reader
//! (which refuses the crashed original); and Foxglove's own streaming reader (`@mcap/core`)
//! reads the crashed file as it is, to its last closed chunk, with no error, also when the
//! kill lands while the logger writes. Also: play of ETH/UCY-style and scenario humans.
#![allow(clippy::unwrap_used)]

mod common;
mod replay_support;

use common::*;
use onav_bus::ipc::Bus;
use onav_bus::TrialEventKind;
use onav_bus::{
    Actuator, Body, DriveCommand, MocapFrame, NavState, Origin, SentCommand, SentWhy, TickTiming,
    TrialEvent,
};
use onav_logger::schema::Channel;
use onav_logger::{Select, TrialReader};
use onav_proc::{Output, Process, Spec};
use replay_support::*;
use std::time::{Duration, Instant};

const WAIT: Duration = Duration::from_secs(30);

#[test]
fn recover_brings_back_every_closed_chunk_of_a_logger_killed_with_sigkill() {
    let _stack = stack_lock();
    let prefix = Prefix::unique("kill9");
    let dir = tempfile::tempdir().unwrap();
    let mut logger = Process::spawn(
        &Spec::new("logger", bin("onav-logger"))
            .env("ONAV_IOX_PREFIX", prefix.as_str())
            .args([
                "--out",
                dir.path().to_str().unwrap(),
                "--name",
                "killed",
                "--flush-ms",
                "20",
            ])
            .stdout(Output::keep()),
    )
    .unwrap();
    logger.wait_ready(WAIT).unwrap();
    let file = mcaps_in(dir.path())
        .pop()
        .expect("the trial file exists at READY");

    let bus = Bus::open_with_prefix("replay-kill-test", prefix.as_str()).unwrap();
    let mut events = bus.events_publisher().unwrap();
    let mut mocap = bus.mocap_publisher().unwrap();
    let mut cmds = bus.cmd_publisher().unwrap();
    let mut states = bus.state_publisher().unwrap();
    let mut timings = bus.timing_publisher().unwrap();
    let mut sent = bus.sent_publisher().unwrap();
    events
        .publish(&mut TrialEvent::new(
            TrialEventKind::Start,
            Origin::Replay,
            0,
            "to be killed",
        ))
        .unwrap();
    const N: u64 = 300;
    let start = Instant::now();
    for k in 0..N {
        let mut f = MocapFrame::EMPTY;
        f.frame_number = k;
        f.push(Body::tracked(
            0,
            "jackal",
            [k as f64 * 0.01, 0.0, 0.0],
            [1.0, 0.0, 0.0, 0.0],
        ));
        mocap.publish(&mut f).unwrap();
        cmds.publish(&mut DriveCommand {
            tick: k,
            ..DriveCommand::default()
        })
        .unwrap();
        states
            .publish(&mut NavState {
                tick: k,
                ..NavState::default()
            })
            .unwrap();
        timings
            .publish(&mut TickTiming {
                tick: k,
                publish_ns: onav_bus::monotonic_ns(),
                ..TickTiming::default()
            })
            .unwrap();
        let mut velocity = SentCommand::new(Actuator::Ros2Twist, SentWhy::Stream, 0.5, -0.25);
        velocity.stamp_ns = onav_bus::monotonic_ns();
        sent.publish(&mut velocity).unwrap();
        // A publisher's pace (about 1 kHz), not a synchronisation.
        let next = start + Duration::from_millis(k + 1);
        std::thread::sleep(next.saturating_duration_since(Instant::now()));
    }
    // Bounded wait until the timed flush has closed a chunk holding every state.
    let deadline = Instant::now() + WAIT;
    loop {
        let mut stream = TrialReader::open(&file, Select::PAYLOADS).unwrap();
        stream.by_ref().for_each(drop);
        if stream.recovery().counts[Channel::ControlState.index()] == N {
            break;
        }
        assert!(
            Instant::now() < deadline,
            "the logger never flushed all {N} states"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
    logger.kill().unwrap();
    drop(Bus::open_with_prefix("replay-kill-cleanup", prefix.as_str()).unwrap());

    // Foxglove's own reader streams the crashed file as it is: every message, no error.
    let bytes = std::fs::read(&file).unwrap();
    let chunks = whole_chunks(&bytes);
    let report = &foxglove_stream(&file, None)[0];
    assert_eq!(report["error"], serde_json::Value::Null, "{report}");
    assert_eq!(report["done"], false, "no footer: {report}");
    assert_eq!(
        report["messages"],
        messages_before(&chunks, bytes.len() as u64)
    );
    for topic in ["/onav/control/state", "/onav/robot/sent", "/cmd_vel", "/tf"] {
        assert_eq!(report["topics"][topic], N, "{topic}: {report}");
    }

    let fixed = dir.path().join("fixed.mcap");
    let out = replay(
        &[
            "recover",
            file.to_str().unwrap(),
            "-o",
            fixed.to_str().unwrap(),
        ],
        &[],
    );
    let text = stdout(&out);
    assert!(out.status.success(), "{text}{}", out.stderr);
    assert!(text.contains("unfinished or damaged file"), "{text}");
    for topic in [
        "/onav/mocap/frames",
        "/onav/robot/cmd",
        "/onav/control/state",
        "/onav/control/timing",
        "/onav/robot/sent",
        "/tf",
        "/cmd_vel",
    ] {
        assert!(
            text.contains(&format!("saved {topic} {N}\n")),
            "{topic}: {text}"
        );
    }
    let py = python_seeking_counts(&fixed);
    for topic in [
        "/onav/mocap/frames",
        "/onav/robot/cmd",
        "/onav/control/state",
        "/onav/control/timing",
        "/onav/robot/sent",
        "/tf",
        "/cmd_vel",
    ] {
        assert_eq!(py["decoded"][topic], N, "{topic}: {py}");
        assert_eq!(py["summary"][topic], N, "{topic}: {py}");
    }
    assert_eq!(py["decoded"]["/onav/trial/events"], 1, "{py}");
}

#[test]
fn a_logger_killed_while_it_writes_leaves_a_file_foxglove_streams_to_its_last_chunk() {
    let _stack = stack_lock();
    let prefix = Prefix::unique("kill9mid");
    let dir = tempfile::tempdir().unwrap();
    // Three kills at different moments of a stream of 32-body frames at about 2 kHz, with
    // 4 KiB chunks and a 5 ms flush: the logger closes and writes chunks all the time.
    for (round, after_ms) in [150u64, 333, 517].into_iter().enumerate() {
        let out = dir.path().join(format!("round{round}"));
        std::fs::create_dir_all(&out).unwrap();
        let mut logger = Process::spawn(
            &Spec::new("logger", bin("onav-logger"))
                .env("ONAV_IOX_PREFIX", prefix.as_str())
                .args([
                    "--out",
                    out.to_str().unwrap(),
                    "--name",
                    "killed",
                    "--flush-ms",
                    "5",
                    "--chunk-kib",
                    "4",
                ])
                .stdout(Output::keep()),
        )
        .unwrap();
        logger.wait_ready(WAIT).unwrap();
        let file = mcaps_in(&out)
            .pop()
            .expect("the trial file exists at READY");
        let bus = Bus::open_with_prefix("replay-kill-mid", prefix.as_str()).unwrap();
        let mut mocap = bus.mocap_publisher().unwrap();
        let mut sent = bus.sent_publisher().unwrap();
        let start = Instant::now();
        let mut k = 0u64;
        while start.elapsed() < Duration::from_millis(after_ms) {
            let mut f = MocapFrame::EMPTY;
            f.frame_number = k;
            for b in 0..32 {
                f.push(Body::tracked(
                    b,
                    &format!("body_{b}"),
                    [k as f64 * 1e-3, b as f64, 0.0],
                    [1.0, 0.0, 0.0, 0.0],
                ));
            }
            mocap.publish(&mut f).unwrap();
            let mut v = SentCommand::new(Actuator::Sim, SentWhy::Stream, 1.0 / 3.0, 0.1);
            v.stamp_ns = onav_bus::monotonic_ns();
            sent.publish(&mut v).unwrap();
            k += 1;
            // A publisher's pace (about 2 kHz), not a synchronisation.
            let next = start + Duration::from_micros(k * 500);
            std::thread::sleep(next.saturating_duration_since(Instant::now()));
        }
        // Killed while frames still arrive and chunks are being written.
        logger.kill().unwrap();
        drop(mocap);
        drop(sent);
        drop(bus);
        drop(Bus::open_with_prefix("replay-kill-cleanup", prefix.as_str()).unwrap());
        let bytes = std::fs::read(&file).unwrap();
        let chunks = whole_chunks(&bytes);
        let want = messages_before(&chunks, bytes.len() as u64);
        assert!(want > 0, "round {round}: nothing closed in {after_ms} ms");
        let report = &foxglove_stream(&file, None)[0];
        assert_eq!(
            report["error"],
            serde_json::Value::Null,
            "round {round}: {report}"
        );
        assert_eq!(report["messages"], want, "round {round}: {report}");
        assert_eq!(report["decoded"], want, "round {round}: {report}");
        // Ours agrees.
        let ours = TrialReader::open(&file, Select::ALL).unwrap().count() as u64;
        assert_eq!(ours, want, "round {round}");
    }
}

/// Plays a source at full speed into a subscriber of this test (drained while it plays);
/// returns the frames received.
fn play_into_subscriber(source: &std::path::Path, extra: &[&str]) -> Vec<MocapFrame> {
    let prefix = Prefix::unique(&format!(
        "play{}",
        source.file_stem().unwrap().to_string_lossy()
    ));
    let bus = Bus::open_with_prefix("replay-play-test", prefix.as_str()).unwrap();
    let mut sub = bus.mocap_subscriber().unwrap();
    let mut child = Process::spawn(
        &Spec::new("play", bin("onav-replay"))
            // The test's own subscriber, no loop: --wait-for-loop 0.
            .args([
                "play",
                source.to_str().unwrap(),
                "--speed",
                "0",
                "--wait-for-loop",
                "0",
            ])
            .args(extra)
            .env("ONAV_IOX_PREFIX", prefix.as_str())
            .stdout(Output::keep()),
    )
    .unwrap();
    let mut frames = Vec::new();
    let deadline = Instant::now() + WAIT;
    let status = loop {
        // Wakes on the player's publisher appearing (its lead-in leaves time to connect) and
        // on every frame.
        sub.wait(Duration::from_millis(50)).unwrap();
        while let Some(f) = sub.try_recv().unwrap() {
            frames.push(f);
        }
        if let Some(status) = child.try_wait().unwrap() {
            break status;
        }
        assert!(Instant::now() < deadline, "play did not finish");
    };
    while let Some(f) = sub.try_recv().unwrap() {
        frames.push(f);
    }
    child.wait_exit(WAIT).unwrap();
    let text = child.stdout().text();
    assert!(status.success(), "{text}");
    assert!(text.contains("humans only"), "{text}");
    assert_eq!(sub.gaps(), 0, "frames lost on the way");
    frames
}

#[test]
fn play_turns_a_scenario_and_an_eth_file_into_human_only_frames() {
    // The test drains what the player publishes as fast as it can: nothing else heavy at once.
    let _stack = stack_lock();
    let frames = play_into_subscriber(&root().join("configs/scenarios/head-on.toml"), &[]);
    assert!(frames.len() > 100, "{} frames", frames.len());
    assert!(frames.iter().all(|f| f.body_by_name("jackal").is_none()));
    assert!(
        frames.iter().all(|f| f.body_count == 1),
        "one human in head-on"
    );

    // An ETH/UCY file: `frame ped_id x y`, 25 fps, frames stepping by 10 (0.4 s).
    let dir = tempfile::tempdir().unwrap();
    let eth = dir.path().join("two.txt");
    std::fs::write(
        &eth,
        "0 1 0.0 0.0\n0 2 5.0 0.0\n10 1 0.4 0.0\n10 2 5.0 0.4\n20 1 0.8 0.0\n30 2 5.0 1.2\n",
    )
    .unwrap();
    let frames = play_into_subscriber(&eth, &["--rate-hz", "10"]);
    // 1.2 s of recording at 10 Hz: frames at 0.0 .. 1.2 s.
    assert_eq!(frames.len(), 13, "{frames:?}");
    assert_eq!(frames[0].body_count, 2);
    assert_eq!(frames[0].bodies[0].name(), "p1");
    assert_eq!(frames[12].body_count, 1, "person 1 left at 0.8 s");
    assert!((frames[4].bodies[0].pos[0] - 0.4).abs() < 1e-9);
}
