//! Bad scenario files are refused with a message naming the field or the line (the binary: tests/sim_cli.rs).

use onav_sim::trial::run_trial;
use onav_world::scenario::Scenario;
use std::path::Path;

const GOOD: &str = r#"name = "t"
period_s = 0.01
duration_s = 5
[robot]
start = [0.0, 0.0]
heading_deg = 90
goal = [0.0, 6.1]
[nav]
preset = "deadlock"
beta_deg = 45
[[human]]
start = [0.0, 6.1]
goal = [0.0, -1.0]
speed = 1.09
"#;

fn write(dir: &Path, name: &str, text: &str) -> std::path::PathBuf {
    let path = dir.join(name);
    std::fs::write(&path, text).expect("write");
    path
}

fn refusal(dir: &Path, text: &str) -> String {
    let path = write(dir, "s.toml", text);
    match Scenario::load(&path) {
        Err(e) => e.to_string(),
        Ok(s) => run_trial(&s).expect_err("refused").to_string(),
    }
}

#[test]
fn each_bad_value_is_refused_naming_its_field() {
    let dir = tempfile::tempdir().expect("tmp");
    let cases = [
        (
            "preset = \"deadlock\"",
            "preset = \"head-on\"",
            "nav.preset",
        ),
        ("beta_deg = 45", "beta_deg = 0", "nav.beta_deg"),
        ("beta_deg = 45", "beta_deg = 90.5", "nav.beta_deg"),
        ("period_s = 0.01", "period_s = 0", "period_s"),
        ("period_s = 0.01", "period_s = -1", "period_s"),
        ("duration_s = 5", "duration_s = 0", "duration_s"),
        ("speed = 1.09", "speed = -1", "human[0].speed"),
    ];
    for (from, to, field) in cases {
        let err = refusal(dir.path(), &GOOD.replacen(from, to, 1));
        assert!(err.starts_with(field), "{to}: {err}");
    }
    let err = refusal(dir.path(), &format!("{GOOD}[mocap]\nrate_hz = -100\n"));
    assert!(err.starts_with("mocap.rate_hz"), "{err}");
}

#[test]
fn a_missing_recorded_file_is_named_resolved_against_the_scenario_folder() {
    let dir = tempfile::tempdir().expect("tmp");
    let err = refusal(
        dir.path(),
        &format!("{GOOD}[[recorded]]\nfile = \"data/gone.txt\"\n"),
    );
    assert!(err.starts_with("recorded[0].file"), "{err}");
    assert!(
        err.contains(&dir.path().join("data/gone.txt").display().to_string()),
        "{err}"
    );
}

#[test]
fn a_malformed_eth_line_is_refused_naming_file_and_line() {
    let dir = tempfile::tempdir().expect("tmp");
    write(
        dir.path(),
        "people.txt",
        "780\t1.0\t8.46\t3.59\n790\t1.0\t9.57\n800\t1.0\t10.67\t3.99\n",
    );
    let err = refusal(
        dir.path(),
        &format!("{GOOD}[[recorded]]\nfile = \"people.txt\"\n"),
    );
    assert!(err.contains("people.txt:2:"), "{err}");
    write(
        dir.path(),
        "people.txt",
        "780\t1.0\t8.46\t3.59\n790\tone\t9.57\t3.79\n",
    );
    let err = refusal(
        dir.path(),
        &format!("{GOOD}[[recorded]]\nfile = \"people.txt\"\n"),
    );
    assert!(
        err.contains("people.txt:2:") && err.contains("one"),
        "{err}"
    );
}
