//! Helpers shared by the logger's integration tests: payload builders and the Python reader.

#![allow(dead_code)]

use onav_bus::{Body, DriveCommand, DriveMode, MocapFrame, NavState, Origin, TickTiming};
use onav_bus::{TrialEvent, TrialEventKind};
use std::path::{Path, PathBuf};
use std::process::Command;

/// The workspace root (this module is also compiled into the root package's tests).
pub fn workspace() -> PathBuf {
    let here = Path::new(env!("CARGO_MANIFEST_DIR"));
    match here.join("Cargo.lock").exists() {
        true => here.to_path_buf(),
        false => here.join(".."),
    }
}

/// The Python with `mcap` and `mcap-ros2-support`: `ONAV_PYTHON`, else the workspace venv.
pub fn python() -> PathBuf {
    if let Some(p) = std::env::var_os("ONAV_PYTHON") {
        return PathBuf::from(p);
    }
    let venv = workspace().join(".venv/bin/python");
    assert!(
        venv.exists(),
        "no Python reader: set ONAV_PYTHON or run scripts/test.sh to make {}",
        venv.display()
    );
    venv
}

/// Runs the workspace's tests/py/read_mcap.py on `file` with extra flags; returns its JSON report.
pub fn python_report(file: &Path, flags: &[&str]) -> serde_json::Value {
    let script = workspace().join("tests/py/read_mcap.py");
    let out = Command::new(python())
        .arg(&script)
        .arg(file)
        .args(flags)
        .output()
        .expect("run python");
    assert!(
        out.status.success(),
        "read_mcap.py failed: {}\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap_or_else(|e| {
        panic!(
            "bad JSON from read_mcap.py ({e}): {}",
            String::from_utf8_lossy(&out.stdout)
        )
    })
}

/// A float printed by the Python reader (repr text), exactly.
pub fn f64_of(v: &serde_json::Value) -> f64 {
    v.as_str()
        .unwrap_or_else(|| panic!("not a float string: {v}"))
        .parse()
        .unwrap()
}

pub const T0: u64 = 7_000_000_000;

pub fn frame(seq: u64) -> MocapFrame {
    let mut f = MocapFrame::EMPTY;
    f.seq = seq;
    f.frame_number = 10_000 + seq;
    f.receive_time_ns = T0 + seq * 10_000_000;
    f.publish_time_ns = T0 + seq * 10_000_000 + 20_000;
    f.push(Body::tracked(
        0,
        "jackal",
        [0.1 + 0.2, 0.5, 0.0],
        [1.0, 0.0, 0.0, 0.0],
    ));
    f.push(Body::tracked(
        1,
        "human_1",
        [6.0 - seq as f64 * 0.01, 0.0, 0.0],
        [0.0, 0.0, 0.0, 1.0],
    ));
    f
}

pub fn cmd(seq: u64) -> DriveCommand {
    DriveCommand {
        seq,
        tick: seq,
        stamp_ns: T0 + seq * 10_000_000 + 90_000,
        v: 0.75,
        omega: 0.1 + 0.2,
        mode: DriveMode::Run as u32,
        reserved: 0,
        input_frame_number: 10_000 + seq,
        input_seq: seq,
    }
}

/// What the drive sent for `cmd(seq)`: the same velocity, stamped when it was written.
pub fn sent(seq: u64) -> onav_bus::SentCommand {
    let mut s = onav_bus::SentCommand::new(
        onav_bus::Actuator::Ros2Twist,
        onav_bus::SentWhy::Stream,
        0.75,
        0.1 + 0.2,
    )
    .from_command(&cmd(seq));
    s.seq = seq;
    s.stamp_ns = T0 + seq * 10_000_000 + 99_000;
    s
}

pub fn state(seq: u64) -> NavState {
    NavState {
        seq,
        tick: seq,
        stamp_ns: T0 + seq * 10_000_000 + 80_000,
        z: 0.1 + 0.2,
        u: seq as f64 / 3.0,
        focal_id: 1,
        eta_h: -0.125,
        chi: 6.0 - seq as f64 * 0.01,
        kappa: 1.0,
        phi: 1.0 / 3.0,
        robot_x: 0.1 + 0.2,
        robot_y: 0.5,
        robot_theta: 0.0,
        mode: DriveMode::Run as u32,
        candidates: 1,
        tanh_z: (0.1f64 + 0.2).tanh(),
        u_star: 5.0,
        goal_x: 0.0,
        goal_y: 6.1,
        speed_scale: 0.5,
        ttc: 2.5 - seq as f64 * 0.01,
        ttc_id: 1,
    }
}

pub fn timing(seq: u64) -> TickTiming {
    let t = T0 + seq * 10_000_000;
    TickTiming {
        seq,
        tick: seq,
        deadline_ns: t,
        wake_ns: t + 30_000,
        input_received_ns: t + 40_000,
        input_published_ns: t + 20_000,
        compute_done_ns: t + 70_000,
        publish_ns: t + 95_000,
        overruns: 0,
        input_gaps: 0,
        lateness_ns: 30_000,
    }
}

pub fn event(seq: u64, kind: TrialEventKind, origin: Origin, reason: &str) -> TrialEvent {
    let mut e = TrialEvent::new(kind, origin, seq, reason);
    e.seq = seq;
    e.stamp_ns = T0 + seq;
    e
}
