//! A live trial recorded by the real stack (`onav run` on the sim lab: logger, loop, ingest, sim
//! over real iceoryx2 services and Vicon UDP on 127.0.0.1), then replay's commands on it:
//! `resim` reproduces every tick bit for bit; a copy with one pose moved by 1 mm diverges at the
//! tick that used it; a truncated copy re-simulates what its closed chunks hold and says so;
//! `bench` at 1 kHz with the logger on writes its full report, and its own log re-simulates.
//! The same trial is stamped in Unix time from its first message, and Foxglove's own reader
//! (`@mcap/core`) decodes it whole and cut at 1,000 random bytes. A file in the format of before
//! (monotonic log times, tests/data) still re-simulates and benches.
#![allow(clippy::unwrap_used)]

mod common;
mod replay_support;

use common::*;
use onav_bus::DriveMode;
use onav_logger::schema::Sample;
use onav_logger::{Select, TrialReader};
use onav_replay::recover::rewrite_trial;
use replay_support::*;
use std::path::PathBuf;
use std::sync::OnceLock;

/// One recorded trial for every test of this file (recording takes about 12 s), in cargo's
/// target tmp dir (made afresh by each run, so nothing piles up in /tmp). Recorded under the
/// stack lock: call it before taking the lock yourself.
fn trial() -> &'static PathBuf {
    &recorded().0
}

/// The recorded trial, and the wall clock (Unix ns) just before and just after the stack ran.
fn recorded() -> &'static (PathBuf, u64, u64) {
    static TRIAL: OnceLock<(PathBuf, u64, u64)> = OnceLock::new();
    TRIAL.get_or_init(|| {
        let dir = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join("replay_live_trial");
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let _stack = stack_lock();
        let before = onav_bus::clock::realtime_ns();
        let path = record_live_trial(&dir, "livetrial");
        (path, before, onav_bus::clock::realtime_ns())
    })
}

/// The file of the format before log times moved to the wall clock (CLOCK_MONOTONIC log
/// times; /cmd_vel derived from the loop's commands), recorded by the stack of then: a 2 s
/// head-on trial.
fn old_format_file() -> PathBuf {
    root().join("tests/data/old-format-head-on.mcap")
}

#[test]
fn a_new_trial_is_stamped_in_unix_time_from_its_first_message() {
    let (path, before, after) = recorded();
    let head = onav_logger::TrialHead::read(path).unwrap();
    assert!(head.log_time_is_unix());
    let onav = head.onav().unwrap();
    let start: u64 = onav["start_unix_ns"].parse().unwrap();
    assert!(
        *before <= start && start <= *after,
        "{before} {start} {after}"
    );
    let offset: i64 = onav["clock_offset_ns"].parse().unwrap();
    assert!(onav["clock_offset_gap_ns"].parse::<u64>().unwrap() < 1_000_000);
    for key in ["clock_sync", "clock_est_error_us", "clock_sync_daemon"] {
        assert!(onav.contains_key(key), "{key}: {onav:?}");
    }
    let mut reader = TrialReader::open(path, Select::ALL).unwrap();
    let first = reader.next().unwrap().unwrap();
    assert!(
        first.log_time.abs_diff(start) < 1_000_000_000,
        "first log time {} vs the wall clock at start {start}",
        first.log_time
    );
    // Every log time is its payload's monotonic stamp plus the one offset: no step inside
    // the trial; /tf header stamps are the same Unix time.
    let mut frames = 0;
    for m in reader.by_ref().map(Result::unwrap) {
        match &m.message {
            onav_logger::LoggedMessage::Mocap(f) => {
                frames += 1;
                assert_eq!(
                    m.log_time,
                    f.publish_time_ns.checked_add_signed(offset).unwrap()
                );
            }
            onav_logger::LoggedMessage::Tf(tf) if !tf.is_empty() => {
                let stamp = tf[0].sec as u64 * 1_000_000_000 + u64::from(tf[0].nanosec);
                assert_eq!(stamp, m.log_time);
            }
            _ => assert_eq!(m.publish_time, m.log_time),
        }
    }
    assert!(frames > 300, "{frames}");
    assert!(reader.recovery().complete);
}

#[test]
fn foxglove_reads_the_trial_whole_and_cut_at_1000_random_bytes() {
    let path = trial();
    let bytes = std::fs::read(path).unwrap();
    let chunks = whole_chunks(&bytes);
    let total: u64 = chunks.iter().map(|(_, n)| n).sum();
    let whole = &foxglove_stream(path, None)[0];
    assert_eq!(whole["error"], serde_json::Value::Null, "{whole}");
    assert_eq!(whole["done"], true, "{whole}");
    assert_eq!(whole["messages"], total, "{whole}");
    assert_eq!(whole["decoded"], total, "{whole}");
    for topic in ["/tf", "/cmd_vel", "/onav/robot/sent", "/onav/control/state"] {
        assert!(
            whole["topics"][topic].as_u64().unwrap() > 0,
            "{topic}: {whole}"
        );
    }
    // 1,000 cuts at random bytes (seeded): each reads, with no error, exactly the messages of
    // the chunks that closed before the cut.
    let mut x = 0x9e37_79b9_7f4a_7c15u64;
    let cuts: Vec<u64> = (0..1000)
        .map(|_| {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            x % bytes.len() as u64
        })
        .collect();
    let reports = foxglove_stream(path, Some(&cuts));
    assert_eq!(reports.len(), cuts.len());
    let mut partial = 0;
    for (cut, report) in cuts.iter().zip(&reports) {
        assert_eq!(
            report["error"],
            serde_json::Value::Null,
            "cut at {cut}: {report}"
        );
        let want = messages_before(&chunks, *cut);
        assert_eq!(report["messages"], want, "cut at {cut}: {report}");
        assert_eq!(report["decoded"], want, "cut at {cut}: {report}");
        partial += u64::from(want > 0 && want < total);
    }
    assert!(
        partial > 900,
        "{partial} of the cuts fall inside the messages"
    );
    // Our reader agrees on a cut in the middle.
    let cut = cuts[0] as usize;
    let ours = TrialReader::new(&bytes[..cut], Select::ALL).count() as u64;
    assert_eq!(ours, messages_before(&chunks, cut as u64));
}

#[test]
fn an_old_format_file_still_resims_and_benches() {
    let old = old_format_file();
    let head = onav_logger::TrialHead::read(&old).unwrap();
    assert!(
        !head.log_time_is_unix(),
        "the old format: monotonic log times"
    );
    let out = replay(&["resim", old.to_str().unwrap()], &[]);
    let text = stdout(&out);
    assert!(out.status.success(), "{text}{}", out.stderr);
    assert!(text.contains("identical: 200 ticks"), "{text}");
    let _stack = stack_lock();
    let dir = tempfile::tempdir().unwrap();
    let out_dir = dir.path().join("bench");
    let out = replay(
        &[
            "bench",
            old.to_str().unwrap(),
            "--out",
            out_dir.to_str().unwrap(),
            "--rate-hz",
            "500",
            "--duration",
            "1",
        ],
        &[],
    );
    assert!(out.status.success(), "{}{}", stdout(&out), out.stderr);
    let report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out_dir.join("report.json")).unwrap()).unwrap();
    assert!(report["hop"]["count"].as_u64().unwrap() > 0, "{report}");
}

#[test]
fn resim_of_a_recorded_live_trial_is_identical_bit_for_bit() {
    let out = replay(&["resim", trial().to_str().unwrap()], &[]);
    let text = stdout(&out);
    assert!(out.status.success(), "{text}{}", out.stderr);
    let line = text
        .lines()
        .find(|l| l.starts_with("identical: "))
        .unwrap_or_else(|| panic!("no verdict: {text}"));
    let ticks: u64 = line["identical: ".len()..]
        .trim_end_matches(" ticks")
        .parse()
        .unwrap();
    // The head-on trial runs for several seconds at 100 Hz.
    assert!(ticks > 300, "{line}");
    assert!(text.contains("(file complete)"), "{text}");
}

#[test]
fn one_pose_moved_by_a_millimetre_is_named_at_the_tick_that_used_it() {
    // The frame used by a tick in the middle of the run, while the law drives.
    let cmds: Vec<_> = TrialReader::open(trial(), Select::RESIM)
        .unwrap()
        .samples()
        .filter_map(|s| match s {
            Sample::Cmd(c) if c.mode == DriveMode::Run as u32 => Some(c),
            _ => None,
        })
        .collect();
    let target = cmds[cmds.len() / 2];
    let seq = target.input_seq;
    let first_use = cmds.iter().find(|c| c.input_seq == seq).unwrap().tick;
    let dir = tempfile::tempdir().unwrap();
    let altered = dir.path().join("altered.mcap");
    let mut changed = 0;
    rewrite_trial(trial(), &altered, |s| {
        if let Sample::Mocap(f) = s {
            if f.seq == seq {
                let robot = f.bodies.iter_mut().find(|b| b.name() == "jackal").unwrap();
                robot.pos[0] += 0.001;
                changed += 1;
            }
        }
    })
    .unwrap();
    assert_eq!(changed, 1);

    let out = replay(&["resim", altered.to_str().unwrap()], &[]);
    let text = stdout(&out);
    assert_eq!(out.status.code(), Some(1), "{text}");
    let verdict = text
        .lines()
        .find(|l| l.starts_with("diverged at tick "))
        .unwrap();
    assert!(
        verdict.starts_with(&format!("diverged at tick {first_use}: ")),
        "expected tick {first_use} (frame seq {seq}): {verdict}"
    );
    assert!(
        verdict.contains("logged") && verdict.contains("resim gives"),
        "{verdict}"
    );
    assert!(
        verdict.contains(&format!("input frame seq {seq}")),
        "{verdict}"
    );
}

#[test]
fn a_truncated_trial_resimulates_its_closed_chunks_and_says_so() {
    let bytes = std::fs::read(trial()).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let cut = dir.path().join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() * 6 / 10]).unwrap();
    let out = replay(&["resim", cut.to_str().unwrap()], &[]);
    let text = stdout(&out);
    assert!(out.status.success(), "{text}{}", out.stderr);
    assert!(text.contains("unfinished or damaged file"), "{text}");
    assert!(text.contains("identical: "), "{text}");

    let prefix = Prefix::unique("cutplay");
    let out = replay(
        // No loop here: the frames are only counted (without --wait-for-loop 0, play refuses).
        &[
            "play",
            cut.to_str().unwrap(),
            "--speed",
            "0",
            "--wait-for-loop",
            "0",
        ],
        &[("ONAV_IOX_PREFIX", prefix.as_str())],
    );
    let text = stdout(&out);
    assert!(out.status.success(), "{text}{}", out.stderr);
    assert!(
        text.contains("played ") && text.contains("unfinished or damaged file"),
        "{text}"
    );
}

#[test]
fn bench_at_1_khz_writes_the_full_report() {
    let trial = trial();
    // The bench starts the loop and the logger: a whole stack's worth of processes.
    let _stack = stack_lock();
    let dir = tempfile::tempdir().unwrap();
    let out_dir = dir.path().join("bench");
    let out = replay(
        &[
            "bench",
            trial.to_str().unwrap(),
            "--out",
            out_dir.to_str().unwrap(),
            "--rate-hz",
            "1000",
            "--duration",
            "1.5",
            "--with-logger",
        ],
        &[],
    );
    let text = stdout(&out);
    assert!(out.status.success(), "{text}{}", out.stderr);
    assert!(text.contains("| wake-up lateness |"), "{text}");
    let report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out_dir.join("report.json")).unwrap()).unwrap();
    for measure in [
        "hop",
        "input_to_command",
        "lateness",
        "period_error",
        "compute",
        "baseline",
    ] {
        for key in ["count", "min", "p50", "p90", "p99", "p999", "max"] {
            assert!(report[measure][key].is_u64(), "{measure}.{key}: {report}");
        }
        assert!(report[measure]["count"].as_u64().unwrap() > 0, "{measure}");
        let hgrm = std::fs::read_to_string(out_dir.join(format!("{measure}.hgrm"))).unwrap();
        assert!(
            hgrm.contains("Percentile") && hgrm.contains("#[Max"),
            "{measure}.hgrm"
        );
    }
    for key in [
        "cyclictest",
        "jitter_ratio_p99",
        "jitter_ratio_p999",
        "overruns",
        "drops",
        "settings",
        "baseline_settings",
    ] {
        assert!(report.get(key).is_some(), "{key} missing: {report}");
    }
    assert_eq!(report["rate_hz"], 1000.0);
    for key in ["fifo", "mlock", "affinity", "slack"] {
        assert!(
            report["settings"][key].is_string(),
            "settings.{key}: {report}"
        );
    }
    // cyclictest is null only when it is not installed.
    if onav_replay::cyclictest::find().is_some() {
        assert!(report["cyclictest"]["p99"].is_u64(), "{report}");
    }
    for png in ["latency.png", "timeline.png"] {
        let bytes = std::fs::read(out_dir.join(png)).unwrap();
        assert_eq!(&bytes[1..4], b"PNG", "{png}");
    }
    // The logger recorded the 1 kHz run with its config: it re-simulates bit for bit too.
    assert_eq!(report["with_logger"], true);
    let logged = mcaps_in(&out_dir.join("trial"));
    assert_eq!(logged.len(), 1, "{logged:?}");
    let out = replay(&["resim", logged[0].to_str().unwrap()], &[]);
    assert!(out.status.success(), "{}", stdout(&out));
    assert!(stdout(&out).contains("identical: "), "{}", stdout(&out));
}
