//! The paper's deadlock experiment (section IV-B) with 10 seeded trials per configuration and beta,
//! the prompted human (bearing 15 degrees from the first step) and the `deadlock` preset as the
//! section states it: the claims of its results that the virtual lab reproduces.

use onav_sim::grid::{grid_stats, path_length_increase, run_grid, GridSpec, Lean, BETAS_DEG};
use onav_world::metrics::Side;

fn side_of(lean: Lean) -> Side {
    match lean {
        Lean::L => Side::Left,
        Lean::R => Side::Right,
        Lean::U => Side::None,
    }
}

#[test]
fn the_grid_reproduces_the_papers_deadlock_findings() {
    let spec = GridSpec::new("deadlock", 10, 1);
    let run = run_grid(&spec, 2, &|| {}).expect("grid");
    assert_eq!(run.entries.len(), 9 * 2 * 10);

    // "In all the scenarios where the robot was unbiased ... it successfully broke deadlock."
    for e in run.entries.iter().filter(|e| e.robot_bias == Lean::U) {
        assert!(!e.metrics.deadlock, "{}", e.scenario);
        assert!(
            !e.metrics.collided,
            "{}: {:?}",
            e.scenario, e.metrics.min_distance_m
        );
        assert_ne!(e.metrics.side, Side::None, "{}", e.scenario);
    }
    // UU: "the robot chose to go left with about the same frequency that it chose to go right".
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
    for e in &run.entries {
        match (e.robot_bias, e.human) {
            // With the human's cue alone, the robot passes the way the human leaves it room.
            (Lean::U, h @ (Lean::L | Lean::R)) => {
                assert_eq!(e.metrics.side, side_of(h), "{}", e.scenario)
            }
            // Bias and cue agree: the robot passes that way.
            (Lean::L, Lean::L) | (Lean::R, Lean::R) => {
                assert_eq!(e.metrics.side, side_of(e.human), "{}", e.scenario)
            }
            _ => {}
        }
        // No trial of the grid collides.
        assert!(
            !e.metrics.collided,
            "{}: {:?}",
            e.scenario, e.metrics.min_distance_m
        );
    }
    // LR and RL: "quickly adapted to the social cues given by the human and passed them ... in
    // opposition to its bias", in at least 90 % of the trials at each beta.
    for (rb, h) in [(Lean::L, Lean::R), (Lean::R, Lean::L)] {
        for beta in BETAS_DEG {
            let sel: Vec<_> = run
                .entries
                .iter()
                .filter(|e| e.robot_bias == rb && e.human == h && e.beta_deg == beta)
                .collect();
            let adapted = sel.iter().filter(|e| e.metrics.side == side_of(h)).count();
            assert!(
                adapted * 10 >= sel.len() * 9,
                "{}{} beta {beta}: {adapted} of {}",
                rb.as_str(),
                h.as_str(),
                sel.len()
            );
        }
    }

    // Configuration by configuration: beta = pi/4 gives a longer path, a higher maximum curvature
    // ("consistently higher") and a larger minimum distance ("consistently came closer ... for
    // beta = pi/6").
    let stats = grid_stats(&run.entries);
    for pair in stats.chunks_exact(2) {
        let (a, b) = (&pair[0], &pair[1]);
        assert_eq!((a.beta_deg, b.beta_deg), (45.0, 30.0));
        assert!(a.mean_path_length_m > b.mean_path_length_m, "{a:?} {b:?}");
        assert!(a.mean_max_curvature > b.mean_max_curvature, "{a:?} {b:?}");
        assert!(a.mean_min_distance_m > b.mean_min_distance_m, "{a:?} {b:?}");
    }
    // The path length increase is "uniformly positive, at least 4 % on average", and smallest in UU.
    let inc = path_length_increase(&stats);
    let mean_inc = inc.iter().map(|x| x.2).sum::<f64>() / inc.len() as f64;
    assert!(mean_inc >= 4.0, "{inc:?}");
    let least = inc
        .iter()
        .min_by(|a, b| a.2.total_cmp(&b.2))
        .expect("nine configurations");
    assert_eq!((least.0, least.1), (Lean::U, Lean::U), "{inc:?}");
    // "For each set of three configurations grouped by the robot's bias, the robot came closest to
    // the human whenever the human was unaware of the robot (i.e. LU, UU, RU)."
    for rb in Lean::ALL {
        for beta in BETAS_DEG {
            let d = |h: Lean| {
                stats
                    .iter()
                    .find(|s| s.robot_bias == rb && s.human == h && s.beta_deg == beta)
                    .map(|s| s.mean_min_distance_m)
                    .expect("stats")
            };
            assert!(
                d(Lean::U) < d(Lean::L) && d(Lean::U) < d(Lean::R),
                "{} beta {beta}",
                rb.as_str()
            );
        }
    }

    // The result does not depend on the number of threads.
    let single = run_grid(&GridSpec::new("deadlock", 2, 1), 1, &|| {}).expect("grid");
    let double = run_grid(&GridSpec::new("deadlock", 2, 1), 2, &|| {}).expect("grid");
    assert_eq!(single, double);
}

#[test]
fn a_bearing_that_starts_half_a_second_late_comes_too_late_in_the_conflict_cases() {
    // The sweep's boundary: at onset 0.5 s even 30 degrees does not turn the biased robot round
    // cleanly: it keeps its bias or, turning too late, collides.
    let mut spec = GridSpec::new("deadlock", 2, 1);
    spec.human.bear_deg = 30.0;
    spec.human.onset_s = 0.5;
    for beta in BETAS_DEG {
        let s = spec.scenario(Lean::L, Lean::R, beta, 1).expect("scenario");
        let r = onav_sim::trial::run_trial(&s).expect("trial");
        assert!(
            r.metrics.collided || r.metrics.side == Side::Left,
            "beta {beta}: {:?}",
            r.metrics
        );
    }
    // From the first step, 10 degrees is enough.
    spec.human.bear_deg = 10.0;
    spec.human.onset_s = 0.0;
    for beta in BETAS_DEG {
        let s = spec.scenario(Lean::L, Lean::R, beta, 1).expect("scenario");
        let r = onav_sim::trial::run_trial(&s).expect("trial");
        assert_eq!(r.metrics.side, Side::Right, "beta {beta}: {:?}", r.metrics);
        assert!(!r.metrics.collided);
    }
}
