//! Recorded ETH people as movers: 20 of them through a whole trial, and the shipped demo excerpt.

use onav_sim::trial::run_trial;
use onav_world::scenario::Scenario;
use std::path::Path;

/// The ETH file shipped in the repository (data/eth-ucy/).
fn eth() -> String {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/eth-ucy/biwi_eth.txt");
    assert!(
        path.exists(),
        "the ETH/UCY data is missing at {}",
        path.display()
    );
    path.to_string_lossy().into_owned()
}

fn crowd(extra: &str) -> String {
    let eth = eth();
    format!(
        "name = \"eth\"\nperiod_s = 0.01\nduration_s = 20\nstop_at_goal = false\n[robot]\nstart = [12.0, 3.0]\n\
         heading_deg = 180\ngoal = [-2.0, 3.0]\n[nav]\npreset = \"two-human\"\n[[recorded]]\nfile = \"{eth}\"\n\
         start_s = 410.0\nmax_people = 20\n{extra}"
    )
}

#[test]
fn twenty_recorded_people_run_to_the_end_with_a_meaningful_summary() {
    let scenario = Scenario::from_toml_str(&crowd(""), Path::new("/")).expect("scenario");
    let result = run_trial(&scenario).expect("trial");
    assert_eq!(result.human_ids.len(), 20);
    assert_eq!(
        result.rows.len(),
        2001,
        "every tick of 20 s, row 0 the start"
    );
    let m = &result.metrics;
    let d = m.min_distance_m.expect("people were present");
    assert!(d.is_finite() && d > 0.0 && d < 5.0, "{d}");
    assert!(
        m.path_length_m > 10.0 && m.path_length_m < 20.0,
        "{}",
        m.path_length_m
    );
    assert!(m.time_to_goal_s.is_some());
    assert_eq!(result.passes.len(), 20);
    assert!(
        result.rows.iter().any(|r| r.focal_id > 0),
        "the law attended to someone"
    );
    // People come and go: some cells are empty (not yet or no longer in the scene).
    let csv = result.trajectory_csv();
    assert!(csv.lines().skip(1).any(|l| l.contains(",,")));
    let json: serde_json::Value = serde_json::from_str(&result.summary_json()).expect("json");
    assert!(["left", "right", "none"].contains(&json["metrics"]["side"].as_str().expect("side")));
}

#[test]
fn offset_and_rotation_move_the_recorded_people() {
    let plain = run_trial(&Scenario::from_toml_str(&crowd(""), Path::new("/")).expect("ok"))
        .expect("trial");
    let moved = crowd("offset = [1.0, -2.0]\nrotate_deg = 90.0\n");
    let moved =
        run_trial(&Scenario::from_toml_str(&moved, Path::new("/")).expect("ok")).expect("trial");
    let row = (0..plain.rows.len())
        .find(|&i| plain.human_position(i, 0).is_some())
        .expect("present");
    let p = plain.human_position(row, 0).expect("p");
    let q = moved.human_position(row, 0).expect("q");
    // (x + 1, y - 2) rotated by +90 degrees: (-(y - 2), x + 1).
    assert!(
        (q.x + (p.y - 2.0)).abs() < 1e-9 && (q.y - (p.x + 1.0)).abs() < 1e-9,
        "{p:?} -> {q:?}"
    );
}

#[test]
fn the_shipped_crowd_demo_runs_from_its_own_excerpt() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/scenarios/eth-crowd.toml");
    let scenario = Scenario::load(&path).expect("eth-crowd");
    let excerpt =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/scenarios/data/eth-crowd.txt");
    assert!(excerpt.metadata().expect("excerpt").len() < 100_000);
    let result = run_trial(&scenario).expect("trial");
    assert_eq!(result.human_ids.len(), 20);
    assert!(result.metrics.time_to_goal_s.is_some());
}
