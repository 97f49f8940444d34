//! Replay as a source (docs/replay.md): `onav-replay play` with no loop to play into warns,
//! saying what to start, and exits non-zero without playing; with a loop (even one started
//! while it waits) it plays into it; and `onav run` with a `[replay]` table feeds a logged
//! trial through the launcher (replay in place of ingest and the sim, the trial over when the
//! file is), its table judged by replay's own parser, never with a robot drive.
#![allow(clippy::unwrap_used)]

mod common;
mod replay_support;

use std::path::{Path, PathBuf};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

use common::*;
use onav_bus::ipc::Bus;
use onav_bus::DriveMode;
use onav_logger::schema::Sample;
use onav_logger::{Select, TrialReader};
use onav_proc::{Output, Process, Spec};
use replay_support::*;

const WAIT: Duration = Duration::from_secs(60);

/// One recorded trial for the tests of this file (recorded under the stack lock: call it
/// before taking the lock yourself).
fn trial() -> &'static PathBuf {
    static TRIAL: OnceLock<PathBuf> = OnceLock::new();
    TRIAL.get_or_init(|| {
        let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("replay_source");
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let _stack = stack_lock();
        record_live_trial(&dir, "replaysrc")
    })
}

fn scenario() -> PathBuf {
    root().join("configs/scenarios/head-on.toml")
}

/// `onav-replay play ARGS` under `prefix`, not waited for.
fn spawn_play(prefix: &Prefix, args: &[&str]) -> Process {
    Process::spawn(
        &Spec::new("play", bin("onav-replay"))
            .arg("play")
            .args(args)
            .env("ONAV_IOX_PREFIX", prefix.as_str())
            .stdout(Output::keep())
            .stderr(Output::keep()),
    )
    .unwrap()
}

/// A loop config for the sim trial's robot.
fn loop_config(dir: &Path) -> PathBuf {
    let path = dir.join("loop.toml");
    std::fs::write(
        &path,
        "rate_hz = 100\nrobot = \"jackal\"\ngoal = [0.0, 6.1]\nstale_after_s = 0.05\n",
    )
    .unwrap();
    path
}

#[test]
fn play_with_no_loop_to_play_into_warns_what_to_start_and_exits_3() {
    let prefix = Prefix::unique("noloop");
    let bus = Bus::open_with_prefix("noloop-test", prefix.as_str()).unwrap();
    let mut frames = bus.mocap_subscriber().unwrap();
    let source = scenario();
    let started = Instant::now();
    let mut play = spawn_play(&prefix, &[source.to_str().unwrap(), "--wait-for-loop", "1"]);
    let status = play.wait_exit(WAIT).unwrap();
    let stderr = play.stderr().text();
    assert_eq!(status.code(), Some(3), "{stderr}");
    assert!(
        started.elapsed() >= Duration::from_secs(1),
        "it waited the second it was given"
    );
    for what in [
        "no onav-loop",
        prefix.as_str(),
        "onav-loop --config",
        "[replay]",
    ] {
        assert!(stderr.contains(what), "{what:?} not in {stderr}");
    }
    assert!(!play.stdout().text().contains("played "));
    // Not a frame was sent.
    frames.has_samples().unwrap();
    assert_eq!(frames.try_recv().unwrap(), None);
}

#[test]
fn play_waits_for_a_loop_started_after_it_and_plays_into_it() {
    let recorded = trial();
    let _stack = stack_lock();
    let prefix = Prefix::unique("lateloop");
    let dir = tempfile::tempdir().unwrap();
    let bus = Bus::open_with_prefix("lateloop-test", prefix.as_str()).unwrap();
    let mut timing = bus.timing_subscriber().unwrap();
    // Play first (waiting up to 30 s), the loop a moment later.
    let mut play = spawn_play(
        &prefix,
        &[
            recorded.to_str().unwrap(),
            "--speed",
            "2",
            "--wait-for-loop",
            "30",
        ],
    );
    play.wait_ready(WAIT).unwrap();
    std::thread::sleep(Duration::from_millis(300));
    let mut onav_loop = Process::spawn(
        &Spec::new("loop", bin("onav-loop"))
            .args(["--config", loop_config(dir.path()).to_str().unwrap()])
            .env("ONAV_IOX_PREFIX", prefix.as_str())
            .stdout(Output::keep())
            .stderr(Output::keep()),
    )
    .unwrap();
    onav_loop.wait_ready(WAIT).unwrap();
    timing.has_samples().unwrap();
    // The loop's ticks while play plays: those that used a played frame name it.
    let mut used = 0;
    let end = Instant::now() + WAIT;
    while play.try_wait().unwrap().is_none() {
        assert!(Instant::now() < end, "play did not finish");
        while let Some(t) = timing.try_recv().unwrap() {
            used += u64::from(t.input_published_ns > 0);
        }
        timing.wait(Duration::from_millis(50)).unwrap();
    }
    let status = play.wait_exit(WAIT).unwrap();
    assert!(
        status.success(),
        "{status}\n{}{}",
        play.stdout().text(),
        play.stderr().text()
    );
    assert!(play.stdout().text().contains("played "));
    assert!(used > 100, "{used} ticks used a played frame");
    onav_loop.stop(Duration::from_secs(10)).unwrap();
}

/// The samples of a trial file.
fn samples(path: &Path) -> Vec<Sample> {
    TrialReader::open(path, Select::ALL)
        .unwrap()
        .samples()
        .collect()
}

/// A stack that replays `file` through the loop and the logger; `extra` lines in `[replay]`,
/// `tail` appended.
fn replay_stack(dir: &Path, file: &Path, extra: &str, tail: &str) -> PathBuf {
    let path = dir.join("replay-stack.toml");
    std::fs::write(
        &path,
        format!(
            "name = \"replayed\"\n\n[logger]\nflush_ms = 100\n\n[loop]\nrate_hz = 100\n\
             robot = \"jackal\"\ngoal = [0.0, 6.1]\nstale_after_s = 0.05\n\n\
             [replay]\nfile = {:?}\nspeed = 2.0\n{extra}\n{tail}",
            file.to_string_lossy()
        ),
    )
    .unwrap();
    path
}

#[test]
fn onav_run_with_a_replay_table_feeds_a_logged_trial_through_the_launcher() {
    let recorded = trial();
    let _stack = stack_lock();
    let dir = tempfile::tempdir().unwrap();
    let prefix = Prefix::unique("runreplay");
    let out = dir.path().join("trials");
    let stack = replay_stack(dir.path(), recorded, "", "");
    let ran = run_bounded(
        &bin("onav"),
        &[
            "run",
            stack.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ],
        &[("ONAV_IOX_PREFIX", prefix.as_str())],
        WAIT * 2,
    );
    assert!(
        ran.status.success(),
        "{}\n{}{}",
        ran.status,
        ran.stdout,
        ran.stderr
    );
    // Replay was the source (no ingest, no sim), and its file's end ended the trial.
    assert!(
        ran.stdout.contains("[launcher] replay ready"),
        "{}",
        ran.stdout
    );
    assert!(
        ran.stdout
            .contains("[launcher] replay played its file to the end"),
        "{}",
        ran.stdout
    );
    for absent in ["ingest ready", "sim ready"] {
        assert!(!ran.stdout.contains(absent), "{absent}: {}", ran.stdout);
    }
    let files = mcaps_in(&out);
    assert_eq!(files.len(), 1, "{files:?}");

    // The new log holds the recorded frames (the same bodies, frame for frame) and the loop
    // driving on them.
    let original: Vec<_> = samples(recorded)
        .into_iter()
        .filter_map(|s| match s {
            Sample::Mocap(f) => Some(f),
            _ => None,
        })
        .collect();
    let replayed = samples(&files[0]);
    let frames: Vec<_> = replayed
        .iter()
        .filter_map(|s| match s {
            Sample::Mocap(f) => Some(*f),
            _ => None,
        })
        .collect();
    assert!(
        frames.len() as f64 >= 0.95 * original.len() as f64,
        "{} of {} frames replayed",
        frames.len(),
        original.len()
    );
    for f in frames.iter().step_by(50) {
        let o = original
            .iter()
            .find(|o| o.frame_number == f.frame_number)
            .unwrap();
        assert_eq!(f.bodies(), o.bodies(), "frame {}", f.frame_number);
    }
    let driving = replayed
        .iter()
        .filter(|s| matches!(s, Sample::Cmd(c) if c.mode == DriveMode::Run as u32))
        .count();
    assert!(driving > 100, "{driving} commands in run mode");
}

#[test]
fn a_bad_replay_table_is_refused_by_replays_parser_and_a_replay_never_drives() {
    // The first start runs the logger and the loop before replay refuses its table.
    let _stack = stack_lock();
    let dir = tempfile::tempdir().unwrap();
    let prefix = Prefix::unique("badreplay");
    let out = dir.path().join("trials");
    let source = scenario();
    let run = |stack: &Path| {
        run_bounded(
            &bin("onav"),
            &[
                "run",
                stack.to_str().unwrap(),
                "--out",
                out.to_str().unwrap(),
            ],
            &[("ONAV_IOX_PREFIX", prefix.as_str())],
            WAIT,
        )
    };
    let stack = replay_stack(dir.path(), &source, "sped = 3.0\n", "");
    let ran = run(&stack);
    assert!(!ran.status.success());
    let text = format!("{}{}", ran.stdout, ran.stderr);
    assert!(text.contains("sped"), "the key is named: {text}");
    let stack = replay_stack(
        dir.path(),
        &source,
        "",
        "\n[drive]\nenabled = true\nmessage = \"Twist\"\n",
    );
    let ran = run(&stack);
    assert!(!ran.status.success());
    let text = format!("{}{}", ran.stdout, ran.stderr);
    assert!(
        text.contains("drive") && text.contains("[replay]"),
        "refused naming drive: {text}"
    );
}
