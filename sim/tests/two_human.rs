//! The paper's two-human experiment (section IV-A, Fig. 5) as the scenarios in
//! `configs/scenarios/two-human-*.toml` stage it: what its results say of the robot.

use onav_sim::trial::{run_trial, TrialResult};
use onav_world::metrics::Side;
use onav_world::scenario::Scenario;
use std::path::Path;

fn run(name: &str) -> TrialResult {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../configs/scenarios")
        .join(format!("{name}.toml"));
    run_trial(&Scenario::load(&path).expect(name)).expect(name)
}

/// The signs (+1 left, -1 right) of the opinion's decisions (abs(z) > 0.1), in order, repeats merged.
fn turns(r: &TrialResult) -> Vec<i8> {
    let mut out: Vec<i8> = Vec::new();
    for row in &r.rows {
        let s = if row.z > 0.1 {
            1
        } else if row.z < -0.1 {
            -1
        } else {
            continue;
        };
        if out.last() != Some(&s) {
            out.push(s);
        }
    }
    out
}

#[test]
fn every_two_human_trial_reaches_the_goal_and_attention_rises_and_falls() {
    for name in [
        "two-human-a",
        "two-human-b",
        "two-human-c",
        "two-human-d",
        "two-human-e",
    ] {
        let r = run(name);
        let m = &r.metrics;
        assert!(m.time_to_goal_s.is_some(), "{name}");
        assert!(!m.collided && !m.deadlock, "{name}: {m:?}");
        // "The robot's attention rises and falls": above u* near a human, back to 0 (the reset)
        // when it sees none.
        let u_star = r.params.d / r.params.alpha;
        assert!(r.rows.iter().any(|row| row.u > u_star), "{name}");
        let last = r.rows.last().expect("rows");
        assert_eq!(
            (last.z, last.u),
            (0.0, 0.0),
            "{name}: reset with no human in view"
        );
    }
}

#[test]
fn the_opinion_switches_sign_as_humans_come_from_either_side() {
    for name in ["two-human-b", "two-human-c"] {
        let t = turns(&run(name));
        assert!(t.contains(&1) && t.contains(&-1), "{name}: {t:?}");
    }
}

#[test]
fn side_by_side_close_together_it_passes_right_of_both_far_apart_between_them() {
    let d = run("two-human-d");
    assert_eq!(
        d.params.attention,
        onav_nav::params::NavParams::two_human().attention
    );
    let sides: Vec<Side> = d.passes.iter().map(|p| p.side).collect();
    assert_eq!(sides, vec![Side::Right, Side::Right], "{:?}", d.passes);

    let e = run("two-human-e");
    assert!(matches!(
        e.params.attention,
        onav_nav::params::Attention::Hill { u_hi, .. } if u_hi == 2.5
    ));
    let mut sides: Vec<Side> = e.passes.iter().map(|p| p.side).collect();
    sides.sort_by_key(|s| s.as_str());
    assert_eq!(sides, vec![Side::Left, Side::Right], "{:?}", e.passes);
}
