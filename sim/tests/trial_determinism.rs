//! The same scenario and seed give byte-identical trial files; exact symmetry keeps z = 0 and noise breaks it.

use onav_sim::files::write_trial;
use onav_sim::grid::{grid_scenario, Lean};
use onav_sim::trial::run_trial;
use onav_world::scenario::Scenario;
use std::path::Path;

fn head_on() -> Scenario {
    Scenario::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/scenarios/head-on.toml"))
        .expect("head-on")
}

#[test]
fn same_scenario_and_seed_give_byte_identical_trajectory_files() {
    let scenario = head_on();
    let (a, b) = (
        tempfile::tempdir().expect("tmp"),
        tempfile::tempdir().expect("tmp"),
    );
    write_trial(&run_trial(&scenario).expect("trial"), a.path()).expect("write");
    write_trial(&run_trial(&scenario).expect("trial"), b.path()).expect("write");
    for file in ["trajectory.csv", "summary.json"] {
        let x = std::fs::read(a.path().join(file)).expect("read");
        let y = std::fs::read(b.path().join(file)).expect("read");
        assert!(!x.is_empty());
        assert!(x == y, "{file} differs between two runs");
    }
    assert!(a.path().join("trial.png").metadata().expect("png").len() > 10_000);

    let mut other = scenario.clone();
    other.mocap.seed += 1;
    let c = run_trial(&other).expect("trial").trajectory_csv();
    assert_ne!(
        c.as_bytes(),
        std::fs::read(a.path().join("trajectory.csv")).expect("read"),
        "the seed matters"
    );
}

#[test]
fn the_trajectory_has_the_documented_columns_and_a_row_per_tick_from_the_start() {
    let result = run_trial(&head_on()).expect("trial");
    let csv = result.trajectory_csv();
    let mut lines = csv.lines();
    assert_eq!(
        lines.next(),
        Some("t,x,y,theta,v,omega,z,u,focal_id,eta_h,chi,h1_x,h1_y")
    );
    let first: Vec<f64> = lines
        .next()
        .expect("row 0")
        .split(',')
        .map(|v| v.parse().expect("number"))
        .collect();
    assert_eq!(first[..3], [0.0, 0.0, 0.0], "row 0 is the start");
    assert_eq!(first[11..], [0.0, 6.1]);
    let rows = csv.lines().count() - 1;
    assert_eq!(rows, result.rows.len());
    // Stopped at the goal: the last tick is the arrival.
    let t_goal = result.metrics.time_to_goal_s.expect("arrives");
    assert_eq!(result.rows.last().expect("rows").t, t_goal);
    assert_eq!(rows, (t_goal / 0.01).round() as usize + 1);
}

/// The head-on setup along the x axis: headings 0 and pi survive the mocap quaternion exactly, so with no noise
/// and no bias nothing in the arithmetic tells left from right. (Along the y axis, as in the paper's lab, the
/// quaternion round trip of +-pi/2 is off by one ulp, and that alone breaks the symmetry, a few seconds in.)
fn head_on_along_x(noise_m: f64) -> Scenario {
    let mut s = grid_scenario(Lean::U, Lean::U, 45.0, 1);
    s.robot.heading_deg = 0.0;
    s.robot.goal = [6.1, 0.0];
    s.humans[0].start = [6.1, 0.0];
    s.humans[0].goal = [-1.0, 0.0];
    s.mocap.noise_m = noise_m;
    s
}

#[test]
fn exact_symmetry_keeps_the_opinion_at_zero_and_drives_into_the_human() {
    let result = run_trial(&head_on_along_x(0.0)).expect("trial");
    assert!(result.rows.iter().all(|r| r.z == 0.0), "z stays exactly 0");
    assert!(
        result.rows.iter().all(|r| r.y == 0.0),
        "the robot never leaves the centre line"
    );
    assert!(
        result.rows.iter().any(|r| r.u > 5.0),
        "even far above the critical attention"
    );
    assert!(result.metrics.deadlock);
    assert!(result.metrics.collided);
}

#[test]
fn vicon_noise_breaks_the_symmetry() {
    let result = run_trial(&head_on_along_x(0.0005)).expect("trial");
    assert!(result.rows.iter().any(|r| r.z.abs() > 0.1));
    assert!(!result.metrics.deadlock);
    assert!(!result.metrics.collided);
    assert_ne!(result.metrics.side, onav_world::metrics::Side::None);
}

#[test]
fn a_slower_vicon_holds_each_frame_for_several_ticks() {
    let mut scenario = head_on();
    scenario.mocap.rate_hz = 50.0;
    let result = run_trial(&scenario).expect("trial");
    // The law sees frame k at ticks 2k and 2k + 1: the observed distance chi is held.
    for pair in result.rows.chunks_exact(2).take(100) {
        assert_eq!(pair[0].chi, pair[1].chi);
    }
    assert_ne!(result.rows[0].chi, result.rows[2].chi);
    assert!(result.metrics.time_to_goal_s.is_some());
}
