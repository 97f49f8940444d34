//! The paper's deadlock experiment with 10 seeded trials per configuration and beta: the properties of its
//! section IV-B that the virtual lab must reproduce.

use onav_sim::grid::{grid_stats, run_grid, GridSpec, Lean, BETAS_DEG};
use onav_world::metrics::Side;

#[test]
fn the_grid_reproduces_the_papers_deadlock_findings() {
    let spec = GridSpec {
        preset: "deadlock".into(),
        trials: 10,
        seed: 1,
    };
    let run = run_grid(&spec, 2, &|| {}).expect("grid");
    assert_eq!(run.entries.len(), 9 * 2 * 10);

    // Every unbiased trial breaks deadlock and none collides.
    for e in run.entries.iter().filter(|e| e.robot_bias == Lean::U) {
        assert!(!e.metrics.deadlock, "{}", e.scenario);
        assert!(
            !e.metrics.collided,
            "{}: {:?}",
            e.scenario, e.metrics.min_distance_m
        );
        assert_ne!(e.metrics.side, Side::None, "{}", e.scenario);
    }
    // UU goes both ways across seeds, for each beta.
    for beta in BETAS_DEG {
        let sides: Vec<Side> = run
            .entries
            .iter()
            .filter(|e| e.robot_bias == Lean::U && e.human == Lean::U && e.beta_deg == beta)
            .map(|e| e.metrics.side)
            .collect();
        assert!(
            sides.contains(&Side::Left) && sides.contains(&Side::Right),
            "beta {beta}: {sides:?}"
        );
    }
    // With the human's cue alone, the robot passes the way the human leaves it room.
    for e in &run.entries {
        match (e.robot_bias, e.human) {
            (Lean::U, Lean::L) => assert_eq!(e.metrics.side, Side::Left, "{}", e.scenario),
            (Lean::U, Lean::R) => assert_eq!(e.metrics.side, Side::Right, "{}", e.scenario),
            _ => {}
        }
    }
    // beta = pi/4 gives a longer mean path and a larger mean minimum distance than pi/6.
    let mean = |beta: f64, f: &dyn Fn(&onav_world::metrics::Metrics) -> f64| {
        let sel: Vec<f64> = run
            .entries
            .iter()
            .filter(|e| e.beta_deg == beta)
            .map(|e| f(&e.metrics))
            .collect();
        sel.iter().sum::<f64>() / sel.len() as f64
    };
    let path = |m: &onav_world::metrics::Metrics| m.path_length_m;
    let dist = |m: &onav_world::metrics::Metrics| m.min_distance_m.unwrap_or(f64::NAN);
    assert!(
        mean(45.0, &path) > mean(30.0, &path),
        "{} vs {}",
        mean(45.0, &path),
        mean(30.0, &path)
    );
    assert!(
        mean(45.0, &dist) > mean(30.0, &dist),
        "{} vs {}",
        mean(45.0, &dist),
        mean(30.0, &dist)
    );
    // ... configuration by configuration too.
    let stats = grid_stats(&run.entries);
    for pair in stats.chunks_exact(2) {
        let (a, b) = (&pair[0], &pair[1]);
        assert_eq!((a.beta_deg, b.beta_deg), (45.0, 30.0));
        assert!(a.mean_path_length_m > b.mean_path_length_m, "{a:?} {b:?}");
        assert!(a.mean_min_distance_m > b.mean_min_distance_m, "{a:?} {b:?}");
    }

    // The result does not depend on the number of threads.
    let single = run_grid(
        &GridSpec {
            trials: 2,
            ..spec.clone()
        },
        1,
        &|| {},
    )
    .expect("grid");
    let double = run_grid(&GridSpec { trials: 2, ..spec }, 2, &|| {}).expect("grid");
    assert_eq!(single, double);
}
