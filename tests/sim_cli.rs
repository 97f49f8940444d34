//! `onav-sim` as a user runs it: the grid, sweep and bifurcation commands write their tables and plots,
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
fn the_sweep_command_writes_its_table_and_heat_map() {
    let dir = tempfile::tempdir().expect("tmp");
    let out = Command::new(env!("CARGO_BIN_EXE_onav-sim"))
        .args([
            "sweep",
            "--config",
            "LR",
            "--bear-deg",
            "5:15:10",
            "--onset-s",
            "0:0.6:0.6",
            "--beta-deg",
            "45",
            "--trials",
            "1",
            "--out",
        ])
        .arg(dir.path())
        .output()
        .expect("runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let csv = std::fs::read_to_string(dir.path().join("sweep.csv")).expect("csv");
    let rows: Vec<&str> = csv.lines().collect();
    assert_eq!(rows.len(), 1 + 4, "{csv}");
    // 15 degrees from the first step: the robot adapts to the human; 5 degrees: it keeps its bias.
    assert!(
        rows.iter()
            .any(|r| r.starts_with("LR,45,15,0,1,1,0,0,0,adapt")),
        "{csv}"
    );
    assert!(
        rows.iter()
            .any(|r| r.starts_with("LR,45,5,0,1,0,1,0,0,keep")),
        "{csv}"
    );
    let md = std::fs::read_to_string(dir.path().join("sweep.md")).expect("md");
    assert!(md.contains("beta 45°, onset 0 s: from 15°"), "{md}");
    assert!(
        dir.path().join("sweep.png").metadata().expect("png").len() > 10_000,
        "sweep.png"
    );
    // A bad range is refused by name.
    let bad = Command::new(env!("CARGO_BIN_EXE_onav-sim"))
        .args(["sweep", "--bear-deg", "30:5:1", "--out"])
        .arg(dir.path().join("bad"))
        .output()
        .expect("runs");
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("--bear-deg"));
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
