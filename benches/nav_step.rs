//! Criterion benchmark of the law's step with 1 and 32 humans (docs/targets.md: under 1 us median at 32).
#![allow(missing_docs)] // criterion_group! generates an undocumented pub fn

use criterion::{black_box, criterion_group, criterion_main, Criterion};
use nalgebra::Vector2;
use onav_nav::law::{step, Human, LawState, Observation, RobotPose};
use onav_nav::params::NavParams;

fn crowd(n: usize) -> Vec<Human> {
    (0..n)
        .map(|i| {
            let a = i as f64 * 0.7;
            Human {
                id: i as i64,
                position: Vector2::new(3.0 * libm::cos(a), 4.0 + 3.0 * libm::sin(a)),
                heading: -1.5 + 0.05 * i as f64,
            }
        })
        .collect()
}

fn bench_step(c: &mut Criterion) {
    for (preset, params) in [
        ("deadlock", NavParams::deadlock()),
        ("two-human", NavParams::two_human()),
    ] {
        for n in [1usize, 32] {
            let humans = crowd(n);
            let obs = Observation {
                robot: RobotPose {
                    position: Vector2::new(0.0, 0.0),
                    theta: core::f64::consts::FRAC_PI_2,
                },
                goal: Vector2::new(0.0, 6.1),
                humans: &humans,
            };
            let state = LawState {
                z: 0.3,
                u: 2.0,
                ..LawState::new(Vector2::zeros())
            };
            c.bench_function(&format!("nav_step/{preset}/{n}_humans"), |b| {
                b.iter(|| {
                    step(
                        black_box(&state),
                        black_box(&obs),
                        black_box(&params),
                        0.001,
                    )
                })
            });
        }
    }
}

criterion_group!(benches, bench_step);
criterion_main!(benches);
