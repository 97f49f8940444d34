//! Helpers of the replay tests (tests/replay_*.rs): recording a live trial through `onav run`,
//! running `onav-replay` bounded, and Python mcap's seeking reader on a file. The generic
//! helpers (prefixes, ports, the stack lock) are tests/common's.
#![allow(dead_code, clippy::unwrap_used)]

use std::path::{Path, PathBuf};
use std::time::Duration;

pub use super::common::Ran;
use super::common::{
    bin, free_udp_port, mcaps_in, onav_run, python_json, run_bounded, sim_stack, Prefix,
};

/// Records the shipped sim trial (head-on, 100 Hz) with the real processes through
/// `onav run`, under a prefix and UDP port of the test's own; returns the MCAP file. The
/// caller holds the stack lock.
pub fn record_live_trial(dir: &Path, test: &str) -> PathBuf {
    let prefix = Prefix::unique(test);
    let out = dir.join("trials");
    let cfg = sim_stack(dir, "sim.toml", free_udp_port(), &[]);
    onav_run(&cfg, &out, &prefix, Duration::from_secs(90));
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
    python_json("seek_counts.py", &[file.as_os_str()])
}
