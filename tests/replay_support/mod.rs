//! Helpers of the replay tests (tests/replay_*.rs): recording a live trial through `onav run`,
//! running `onav-replay` bounded, and Python mcap's seeking reader on a file. The generic
//! helpers (prefixes, ports, the stack lock) are tests/common's.
#![allow(dead_code, clippy::unwrap_used)]

use std::path::{Path, PathBuf};
use std::process::ExitStatus;
use std::time::Duration;

use onav_proc::{Output, Process, Spec};

use super::common::{bin, free_udp_port, mcaps_in, python, root, sim_stack, Prefix};

/// How a bounded run of a binary ended, with everything it printed.
pub struct Ran {
    /// Its exit status.
    pub status: ExitStatus,
    /// Its stdout.
    pub stdout: String,
    /// Its stderr.
    pub stderr: String,
}

/// Runs `program` with `args` and `env` to its end, bounded by `limit` (killed and a failed
/// test past that).
pub fn run_bounded(program: &Path, args: &[&str], env: &[(&str, &str)], limit: Duration) -> Ran {
    let mut spec = Spec::new("run", program)
        .args(args)
        .stdout(Output::keep())
        .stderr(Output::keep());
    for (k, v) in env {
        spec = spec.env(k, v);
    }
    let mut p = Process::spawn(&spec).unwrap();
    let status = p
        .wait_exit(limit)
        .unwrap_or_else(|e| panic!("{} {args:?}: {e}\n{}", program.display(), p.stderr().text()));
    Ran {
        status,
        stdout: p.stdout().text() + "\n",
        stderr: p.stderr().text(),
    }
}

/// Records the shipped sim trial (head-on, 100 Hz) with the real processes through
/// `onav run`, under a prefix and UDP port of the test's own; returns the MCAP file. The
/// caller holds the stack lock.
pub fn record_live_trial(dir: &Path, test: &str) -> PathBuf {
    let prefix = Prefix::unique(test);
    let out = dir.join("trials");
    let cfg = sim_stack(dir, "sim.toml", free_udp_port(), &[]);
    let ran = run_bounded(
        &bin("onav"),
        &[
            "run",
            cfg.to_str().unwrap(),
            "--duration",
            "20",
            "--out",
            out.to_str().unwrap(),
        ],
        &[("ONAV_IOX_PREFIX", prefix.as_str())],
        Duration::from_secs(90),
    );
    assert!(
        ran.status.success(),
        "onav run failed: {}\n{}",
        ran.status,
        ran.stderr
    );
    let files = mcaps_in(&out);
    assert_eq!(files.len(), 1, "one MCAP for the trial: {files:?}");
    files[0].clone()
}

/// Runs onav-replay with `args`, bounded.
pub fn replay(args: &[&str], env: &[(&str, &str)]) -> Ran {
    run_bounded(&bin("onav-replay"), args, env, Duration::from_secs(180))
}

/// Text of stdout.
pub fn stdout(out: &Ran) -> String {
    out.stdout.clone()
}

/// Opens `file` with Python mcap's seeking reader (`make_reader`: needs the summary and footer)
/// and decodes every message with `mcap-ros2-support`; returns `{topic: count}` and the
/// summary's counts.
pub fn python_seeking_counts(file: &Path) -> serde_json::Value {
    let out = std::process::Command::new(python())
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
