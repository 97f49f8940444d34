//! Runs the law's step N times with 32 humans, for instruction counts under callgrind:
//! `valgrind --tool=callgrind target/release/examples/step_count 10000` minus the same with 0.

use nalgebra::Vector2;
use onav_nav::law::{step, Human, LawState, Observation, RobotPose};
use onav_nav::params::NavParams;

fn main() {
    let n: u64 = std::env::args()
        .nth(1)
        .and_then(|a| a.parse().ok())
        .unwrap_or(10_000);
    let humans: Vec<Human> = (0..32)
        .map(|i| {
            let a = f64::from(i) * 0.7;
            Human {
                id: i64::from(i),
                position: Vector2::new(3.0 * libm::cos(a), 4.0 + 3.0 * libm::sin(a)),
                heading: -1.5 + 0.05 * f64::from(i),
            }
        })
        .collect();
    let params = NavParams::deadlock();
    let obs = Observation {
        robot: RobotPose {
            position: Vector2::new(0.0, 0.0),
            theta: core::f64::consts::FRAC_PI_2,
        },
        goal: Vector2::new(0.0, 6.1),
        humans: &humans,
    };
    let mut state = LawState::new(Vector2::zeros());
    for _ in 0..n {
        state =
            std::hint::black_box(step(std::hint::black_box(&state), &obs, &params, 0.001)).state;
    }
    println!("z = {}, u = {}", state.z, state.u);
}
