//! The crowd runner's lockstep robots (the loop's own tick, the Jackal model): the speed governor
//! avoids a collision the law alone has, and a recorded scene's windows are deterministic.

use nalgebra::Vector2;
use onav_nav::params::NavParams;
use onav_nav::safety::SafetyParams;
use onav_sim::crowd::{run_crowd, run_law, run_straight, Course, CourseAxis, CrowdOptions};
use onav_world::movers::{Track, TrackPoint};
use std::path::Path;

/// A person walking from `from` to `to` over `seconds`, annotated at 2.5 Hz as ETH/UCY does.
fn walker(id: u32, from: [f64; 2], to: [f64; 2], seconds: f64) -> Track {
    let (a, b) = (Vector2::new(from[0], from[1]), Vector2::new(to[0], to[1]));
    let n = (seconds / 0.4).round() as usize;
    let points = (0..=n)
        .map(|k| {
            let s = k as f64 / n as f64;
            TrackPoint {
                t: s * seconds,
                position: a + (b - a) * s,
            }
        })
        .collect();
    Track::new(id, points)
}

#[test]
fn the_governor_avoids_a_collision_the_law_alone_has() {
    // The robot drives from (0, 0) to (0, 8) at V_r 0.75 m/s (the two-human preset, +-60 degree
    // field of view). A person crosses from the left at 1.5 m/s on a collision course: both at
    // (0, 3) after 4 s, seen all along at 63 degrees off the robot's heading, outside the law's
    // field of view. The law drives straight into them; the governor lets them pass.
    let crosser = walker(1, [-6.0, 3.0], [9.0, 3.0], 10.0);
    let tracks = [&crosser];
    let course = Course {
        start: [0.0, 0.0],
        goal: [0.0, 8.0],
    };
    let law = NavParams::two_human();
    let mut governed = law;
    governed.safety = SafetyParams::LAB;
    let (radius, dt, limit) = (0.4, 0.01, 30.0);

    let straight = run_straight(&tracks, 0.0, &course, law.speed, radius, dt, limit);
    let alone = run_law(&tracks, 0.0, &course, &law, radius, dt, limit);
    let with = run_law(&tracks, 0.0, &course, &governed, radius, dt, limit);

    let closest = |r: &onav_sim::crowd::RobotRun| r.min_distance_m.expect("the person was there");
    assert!(closest(&straight) < radius, "the straight line collides");
    assert_eq!(
        alone.passed_within.len(),
        1,
        "the law alone collides: {alone:?}"
    );
    assert!(
        closest(&alone) < 0.2,
        "head on into the person: {}",
        closest(&alone)
    );
    assert!(
        with.passed_within.is_empty() && closest(&with) > 0.8,
        "the governor keeps clear: {with:?}"
    );
    // It waited and then went on to the goal.
    let (t_alone, t_with) = (
        alone.time_to_goal_s.expect("arrives"),
        with.time_to_goal_s.expect("arrives"),
    );
    assert!(t_with > t_alone + 0.5, "it gave way: {t_with} vs {t_alone}");
    // A robot braking a second earlier would not have been reached: the law's was avoidable.
    assert!(!alone.passed_within[0].walked_into, "{alone:?}");
}

#[test]
fn a_scene_crossed_twice_gives_the_same_bits_and_a_course_through_the_crowd() {
    let scene = Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/eth-ucy/crowds_zara01.txt");
    let mut options = CrowdOptions::new(scene, 2);
    options.axis = CourseAxis::Across;
    let a = run_crowd(&options).expect("runs");
    let b = run_crowd(&options).expect("runs");
    assert_eq!(
        serde_json::to_string(&a).expect("json"),
        serde_json::to_string(&b).expect("json")
    );
    assert_eq!(a.windows.len(), 2);
    // Zara's shoppers walk along x: across is along y, through the street (y 2.8 to 7.4 m).
    let c = a.course;
    assert!((c.goal[0] - c.start[0]).abs() < 1.0, "{c:?}");
    assert!(c.start[1] < 3.5 && c.goal[1] > 6.5, "{c:?}");
    // The second window drives it back.
    assert_eq!(a.windows[1].course.start, c.goal);
    for w in &a.windows {
        assert!(w.people > 0);
        assert!(w.straight.time_to_goal_s.is_some());
    }
}
