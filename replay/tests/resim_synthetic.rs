//! `resim` on trials written here with the logger's writer (no processes): ticks computed by the
//! loop's own pure tick are identical; a log that lacks tick 0, a tick, or a frame is refused
//! with the reason; the config must be attached.
#![allow(clippy::unwrap_used)]

use nalgebra::Vector2;
use onav_bus::{Body, DriveMode, MocapFrame, NavState};
use onav_logger::{TrialMeta, TrialWriter, WriterOptions};
use onav_nav::observe::{quat_of_yaw, Observer, NO_HUMANS};
use onav_nav::params::NavParams;
use onav_nav::tick::{HeldInput, LoopLaw};
use onav_nav::watchdog::Health;
use onav_replay::resim::{resim, ResimError, Verdict};
use std::path::{Path, PathBuf};

const CONFIG: &str =
    "name = \"synthetic\"\n[loop]\nrate_hz = 100\nrobot = \"jackal\"\ngoal = [0.0, 6.0]\n";

/// A frame: the robot walking up the y axis, a human coming down it.
fn frame(seq: u64) -> MocapFrame {
    let mut f = MocapFrame::EMPTY;
    f.seq = seq;
    f.frame_number = 100 + seq;
    f.publish_time_ns = 1_000_000_000 + seq * 10_000_000;
    let y = seq as f64 * 0.007;
    f.push(Body::tracked(
        0,
        "jackal",
        [0.001, y, 0.3],
        quat_of_yaw(core::f64::consts::FRAC_PI_2),
    ));
    f.push(Body::tracked(
        1,
        "h1",
        [0.05, 6.0 - seq as f64 * 0.011, 1.7],
        quat_of_yaw(-core::f64::consts::FRAC_PI_2),
    ));
    f
}

/// Writes `ticks` ticks (one frame each) as the loop would, minus what `skip` rejects.
fn write_trial(dir: &Path, ticks: u64, attach: bool, skip: impl Fn(&str, u64) -> bool) -> PathBuf {
    let cfg = dir.join("stack.toml");
    std::fs::write(&cfg, CONFIG).unwrap();
    let mut meta = TrialMeta::new("synthetic");
    if attach {
        meta = meta.with_config_file(&cfg).unwrap();
    }
    let path = dir.join("trial.mcap");
    let mut w = TrialWriter::create_at(&path, &meta, &WriterOptions::default()).unwrap();
    let observer = Observer::new("jackal", None);
    let params = NavParams::deadlock();
    let mut core = LoopLaw::default();
    for tick in 0..ticks {
        let f = frame(tick);
        if !skip("frame", tick) {
            w.write(&f).unwrap();
        }
        let mut humans = NO_HUMANS;
        let (robot, list) = observer.observe(&f, &mut humans).unwrap();
        let held = HeldInput {
            robot,
            humans: list,
            frame_number: f.frame_number,
            seq: f.seq,
        };
        let out = core.step(
            tick,
            Health::Ok,
            Some(held),
            Vector2::new(0.0, 6.0),
            &params,
            0.01,
        );
        let (mut cmd, mut nav): (_, NavState) = (out.command, out.nav);
        cmd.seq = tick;
        nav.seq = tick;
        cmd.stamp_ns = f.publish_time_ns + 1000;
        nav.stamp_ns = f.publish_time_ns + 1000;
        if !skip("cmd", tick) {
            w.write(&cmd).unwrap();
        }
        if !skip("state", tick) {
            w.write(&nav).unwrap();
        }
    }
    // The loop's stop command: the next tick number, hold, no state.
    let mut stop = onav_bus::DriveCommand::zero(DriveMode::Hold);
    stop.tick = ticks;
    stop.seq = ticks;
    w.write(&stop).unwrap();
    w.finish().unwrap();
    path
}

#[test]
fn ticks_of_the_loops_own_pure_tick_resimulate_identically() {
    let dir = tempfile::tempdir().unwrap();
    let path = write_trial(dir.path(), 200, true, |_, _| false);
    let report = resim(&path).unwrap();
    assert_eq!(report.verdict, Verdict::Identical);
    assert_eq!(report.ticks, 200);
    assert_eq!(report.stop_commands, 1);
    assert_eq!(report.cut_off, 0);
    assert!(report.recovery.complete);
    assert_eq!(report.trial_ns, 200 * 10_000_000);
}

#[test]
fn a_log_missing_its_start_a_tick_or_a_frame_is_refused_with_the_reason() {
    let dir = tempfile::tempdir().unwrap();
    let late = write_trial(dir.path(), 50, true, |what, t| what != "frame" && t == 0);
    assert!(
        matches!(resim(&late), Err(ResimError::StartsLate(1))),
        "{:?}",
        resim(&late)
    );

    let dir = tempfile::tempdir().unwrap();
    let gap = write_trial(dir.path(), 50, true, |what, t| what == "state" && t == 20);
    match resim(&gap) {
        Err(ResimError::MissingTick { tick: 20, .. }) => {}
        other => panic!("{other:?}"),
    }

    let dir = tempfile::tempdir().unwrap();
    let no_frame = write_trial(dir.path(), 50, true, |what, t| what == "frame" && t == 30);
    match resim(&no_frame) {
        Err(e @ ResimError::MissingFrame { tick: 30, seq: 30 }) => {
            assert!(e.to_string().contains("frame seq 30"), "{e}")
        }
        other => panic!("{other:?}"),
    }

    let dir = tempfile::tempdir().unwrap();
    let bare = write_trial(dir.path(), 10, false, |_, _| false);
    let err = resim(&bare).unwrap_err().to_string();
    assert!(err.contains("no attached config"), "{err}");
}
