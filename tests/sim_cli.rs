//! `onav-sim` as a user runs it: the grid and bifurcation commands write their tables and plots,
//! and a bad scenario is refused with the field named and a failure code.

use std::path::Path;
use std::process::Command;

/// The shipped head-on scenario (the bad ones are edits of it).
fn head_on() -> String {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/scenarios/head-on.toml");
    std::fs::read_to_string(path).expect("the shipped head-on scenario")
}

fn write(dir: &Path, name: &str, text: &str) -> std::path::PathBuf {
    let path = dir.join(name);
    std::fs::write(&path, text).expect("write");
    path
}

#[test]
fn the_grid_command_writes_its_summary_and_plots() {
    let dir = tempfile::tempdir().expect("tmp");
    let out = Command::new(env!("CARGO_BIN_EXE_onav-sim"))
        .args([
            "grid", "--preset", "deadlock", "--trials", "1", "--seed", "3", "--out",
        ])
        .arg(dir.path())
        .output()
        .expect("runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("| UU | 45° | 1 |"), "{stdout}");
    let summary: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("summary.json")).expect("summary"))
            .expect("json");
    let entries = summary.as_array().expect("a list");
    assert_eq!(entries.len(), 18);
    for key in [
        "robot_bias",
        "human",
        "beta_deg",
        "seed",
        "scenario",
        "params",
        "metrics",
    ] {
        assert!(entries[0].get(key).is_some(), "{key}");
    }
    assert_eq!(entries[0]["seed"], 3);
    for png in ["grid.png", "path_length.png", "min_distance.png"] {
        assert!(
            dir.path().join(png).metadata().expect(png).len() > 10_000,
            "{png}"
        );
    }
}

#[test]
fn the_bifurcation_command_draws_both_pitchforks() {
    let dir = tempfile::tempdir().expect("tmp");
    let out = Command::new(env!("CARGO_BIN_EXE_onav-sim"))
        .args(["bifurcation", "--preset", "deadlock", "--out"])
        .arg(dir.path())
        .output()
        .expect("runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(String::from_utf8_lossy(&out.stdout).contains("u* = d/alpha = 5"));
    for png in ["pitchfork_b0.png", "pitchfork_b0.5.png"] {
        assert!(
            dir.path().join(png).metadata().expect(png).len() > 10_000,
            "{png}"
        );
    }
}

#[test]
fn the_binary_refuses_a_bad_scenario_with_the_field_and_a_failure_code() {
    let dir = tempfile::tempdir().expect("tmp");
    let path = write(
        dir.path(),
        "bad.toml",
        &head_on().replacen("beta_deg = 45", "beta_deg = 0", 1),
    );
    let out = Command::new(env!("CARGO_BIN_EXE_onav-sim"))
        .args(["trial", path.to_str().expect("utf-8"), "--out"])
        .arg(dir.path().join("out"))
        .output()
        .expect("runs");
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("nav.beta_deg"), "{stderr}");
    assert!(!dir.path().join("out").exists(), "nothing written");
}
