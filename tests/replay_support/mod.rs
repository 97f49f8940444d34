//! Helpers of the replay tests (tests/replay_*.rs): recording a live trial through `onav run`,
//! running `onav-replay` bounded, and Python mcap's seeking reader on a file. The generic
//! helpers (prefixes, ports, bounded waits) are tests/common's.
#![allow(dead_code, clippy::unwrap_used)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::Duration;

use super::common::{
    clean_prefix, free_udp_port, mcaps_in, python, root, unique_prefix, wait_bounded,
};

/// Records the shipped sim trial (head-on, 100 Hz) with the real processes through
/// `onav run`, under a prefix and UDP port of the test's own; returns the MCAP file.
pub fn record_live_trial(dir: &Path, test: &str) -> PathBuf {
    let prefix = unique_prefix(test);
    let out = dir.join("trials");
    let port = free_udp_port();
    let text = std::fs::read_to_string(root().join("configs/sim.toml"))
        .unwrap()
        .replace("51001", &port.to_string())
        .replace(
            "scenarios/head-on.toml",
            &root()
                .join("configs/scenarios/head-on.toml")
                .to_string_lossy(),
        );
    let cfg = dir.join("sim.toml");
    std::fs::write(&cfg, text).unwrap();
    let mut child = Command::new(PathBuf::from(env!("CARGO_BIN_EXE_onav")))
        .args(["run", cfg.to_str().unwrap(), "--duration", "20", "--out"])
        .arg(&out)
        .env("ONAV_IOX_PREFIX", &prefix)
        .stdout(Stdio::null())
        .stderr(Stdio::inherit())
        .spawn()
        .unwrap();
    let status = wait_bounded(&mut child, Duration::from_secs(90));
    clean_prefix(&prefix);
    assert!(status.success(), "onav run failed: {status}");
    let files = mcaps_in(&out);
    assert_eq!(files.len(), 1, "one MCAP for the trial: {files:?}");
    files[0].clone()
}

/// Runs onav-replay with `args`, bounded.
pub fn replay(args: &[&str], env: &[(&str, &str)]) -> Output {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_onav-replay"));
    cmd.args(args).stdout(Stdio::piped()).stderr(Stdio::piped());
    for (k, v) in env {
        cmd.env(k, v);
    }
    let child = cmd.spawn().unwrap();
    let pid = child.id();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let _ = tx.send(child.wait_with_output());
    });
    match rx.recv_timeout(Duration::from_secs(180)) {
        Ok(out) => out.unwrap(),
        Err(_) => {
            // SAFETY: kill(2) on our own child's pid with a valid signal number.
            unsafe {
                libc::kill(pid as libc::pid_t, libc::SIGKILL);
            }
            panic!("onav-replay {args:?} did not finish within 180 s");
        }
    }
}

/// Text of stdout.
pub fn stdout(out: &Output) -> String {
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// Opens `file` with Python mcap's seeking reader (`make_reader`: needs the summary and footer)
/// and decodes every message with `mcap-ros2-support`; returns `{topic: count}` and the
/// summary's counts.
pub fn python_seeking_counts(file: &Path) -> serde_json::Value {
    let out = Command::new(python())
        .arg(root().join("tests/py/seek_counts.py"))
        .arg(file)
        .output()
        .expect("run the Python MCAP reader (make the venv with scripts/test.sh)");
    assert!(
        out.status.success(),
        "seek_counts.py failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}
