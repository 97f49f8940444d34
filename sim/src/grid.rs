//! The paper's deadlock experiment (section IV-B) in the virtual lab: 9 configurations (robot bias L/U/R =
//! +0.5/0/-0.5 x human L/U/R = bears to their own left / walks straight / bears to their own right) x beta
//! {pi/4, pi/6} x N seeded trials.
//!
//! The human walks from (0, 6.1) to (0, -1), the goal shifted 1 m sideways when bearing, at 1.09 m/s; the robot
//! drives from (0, 0) heading +y to (0, 6.1) at the preset's speed (0.7 m/s). Trial i of every configuration uses
//! the noise seed S + i. A human bearing to their own left drifts to the robot's right (+x), so the paper's
//! conflict cases are LR and RL.

use crate::trial::{run_trial, TrialError, TrialResult};
use onav_nav::params::{NavConfig, NavParams};
use onav_world::metrics::{Metrics, Side};
use onav_world::scenario::{Behaviour, HumanConfig, MocapConfig, RobotConfig, Scenario};
use serde::{Deserialize, Serialize};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

/// The collision radius of the grid's trials, m.
pub const COLLISION_RADIUS_M: f64 = 0.4;

/// The two values of beta of the experiment, degrees (pi/4, pi/6).
pub const BETAS_DEG: [f64; 2] = [45.0, 30.0];

/// Left, unbiased/unaware, right: a robot's bias or a human's action.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Lean {
    /// Robot biased left (b = +0.5) / human bears to their own left.
    L,
    /// Robot unbiased / human walks straight (unaware).
    U,
    /// Robot biased right (b = -0.5) / human bears to their own right.
    R,
}

impl Lean {
    /// L, U, R.
    pub const ALL: [Lean; 3] = [Lean::L, Lean::U, Lean::R];

    /// "L", "U" or "R".
    pub fn as_str(self) -> &'static str {
        match self {
            Lean::L => "L",
            Lean::U => "U",
            Lean::R => "R",
        }
    }

    /// The robot bias b of this lean: +0.5, 0, -0.5.
    pub fn bias(self) -> f64 {
        match self {
            Lean::L => 0.5,
            Lean::U => 0.0,
            Lean::R => -0.5,
        }
    }

    /// The human behaviour of this lean.
    pub fn behaviour(self) -> Behaviour {
        match self {
            Lean::L => Behaviour::BearLeft,
            Lean::U => Behaviour::Straight,
            Lean::R => Behaviour::BearRight,
        }
    }

    /// Parses "L", "U" or "R".
    pub fn parse(s: &str) -> Option<Lean> {
        Lean::ALL
            .into_iter()
            .find(|l| l.as_str().eq_ignore_ascii_case(s))
    }
}

/// How the grid's human walks when prompted to bear: the angle off the course from the first step
/// (or after an onset) and the lane cap ([`Behaviour::BearLeft`]).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct HumanModel {
    /// The angle off the course, degrees.
    pub bear_deg: f64,
    /// Walking time before the bearing starts, s.
    pub onset_s: f64,
    /// The lane cap, m.
    pub lane_m: f64,
}

impl Default for HumanModel {
    /// The prompted participant: 15 degrees from the first step, 1 m lane cap.
    fn default() -> Self {
        HumanModel {
            bear_deg: onav_world::scenario::DEFAULT_BEAR_DEG,
            onset_s: 0.0,
            lane_m: 1.0,
        }
    }
}

impl HumanModel {
    /// "bear 15° from t = 0 (lane cap 1 m)".
    pub fn describe(&self) -> String {
        format!(
            "bear {}° from t = {} s (lane cap {} m)",
            self.bear_deg, self.onset_s, self.lane_m
        )
    }
}

/// `base` with every key `top` sets replaced (the `[nav]` overrides of a grid or sweep).
pub fn overlay_nav(base: &NavConfig, top: &NavConfig) -> Result<NavConfig, TrialError> {
    let fail = |e: &dyn std::fmt::Display| {
        TrialError::Scenario(onav_world::scenario::ScenarioError::Invalid {
            field: "nav".into(),
            message: e.to_string(),
        })
    };
    let mut table = toml::Table::try_from(base).map_err(|e| fail(&e))?;
    for (k, v) in toml::Table::try_from(top).map_err(|e| fail(&e))? {
        table.insert(k, v);
    }
    table.try_into().map_err(|e| fail(&e))
}

/// The scenario of one trial of the grid with the law preset `preset` and the prompted human.
pub fn grid_scenario_for(
    preset: &str,
    robot_bias: Lean,
    human: Lean,
    beta_deg: f64,
    seed: u64,
) -> Scenario {
    grid_scenario_with(
        preset,
        robot_bias,
        human,
        beta_deg,
        seed,
        &HumanModel::default(),
    )
}

/// The scenario of one trial of the grid with the law preset `preset` and the human model `model`.
pub fn grid_scenario_with(
    preset: &str,
    robot_bias: Lean,
    human: Lean,
    beta_deg: f64,
    seed: u64,
    model: &HumanModel,
) -> Scenario {
    let bearing = human != Lean::U;
    Scenario {
        name: format!(
            "deadlock-{}{}-beta{}-seed{}",
            robot_bias.as_str(),
            human.as_str(),
            beta_deg,
            seed
        ),
        period_s: 0.01,
        duration_s: 20.0,
        collision_radius_m: COLLISION_RADIUS_M,
        pass_radius_m: 3.0,
        stop_at_goal: true,
        stale_after_s: None,
        robot: RobotConfig {
            start: [0.0, 0.0],
            heading_deg: 90.0,
            goal: [0.0, 6.1],
            name: "jackal".to_string(),
            v_max: None,
            omega_max: None,
            accel_max: None,
            angular_accel_max: None,
        },
        nav: NavConfig {
            preset: Some(preset.to_string()),
            bias: Some(robot_bias.bias()),
            beta_deg: Some(beta_deg),
            ..NavConfig::default()
        },
        safety: Default::default(),
        mocap: MocapConfig {
            seed,
            ..MocapConfig::default()
        },
        humans: vec![HumanConfig {
            id: Some(1),
            name: None,
            start: [0.0, 6.1],
            goal: [0.0, -1.0],
            speed: 1.09,
            behaviour: human.behaviour(),
            offset_m: model.lane_m,
            bear_deg: bearing.then_some(model.bear_deg),
            bear_after_s: bearing.then_some(model.onset_s),
            side: None,
            clearance_m: None,
            pause_at_s: None,
            pause_s: None,
            start_s: 0.0,
        }],
        recorded: Vec::new(),
        base_dir: Default::default(),
    }
}

/// The scenario of one trial of the grid (the `deadlock` preset).
pub fn grid_scenario(robot_bias: Lean, human: Lean, beta_deg: f64, seed: u64) -> Scenario {
    grid_scenario_for("deadlock", robot_bias, human, beta_deg, seed)
}

/// One trial of the grid (an element of the grid's `summary.json`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GridEntry {
    /// The robot's bias.
    pub robot_bias: Lean,
    /// The human's action.
    pub human: Lean,
    /// beta, degrees.
    pub beta_deg: f64,
    /// The noise seed.
    pub seed: u64,
    /// The scenario's name.
    pub scenario: String,
    /// The law's parameters.
    pub params: NavParams,
    /// The trial's metrics.
    pub metrics: Metrics,
    /// How the human bore when prompted.
    pub human_model: HumanModel,
}

/// The paths of one trial, thinned for plotting.
#[derive(Clone, Debug, PartialEq)]
pub struct GridPaths {
    /// The robot's path.
    pub robot: Vec<(f64, f64)>,
    /// The human's path.
    pub human: Vec<(f64, f64)>,
}

/// The whole grid: entries and paths in the same order.
#[derive(Clone, Debug, PartialEq)]
pub struct GridRun {
    /// One per trial, ordered by robot bias, human, beta, trial.
    pub entries: Vec<GridEntry>,
    /// The paths of each entry.
    pub paths: Vec<GridPaths>,
}

/// What to run.
#[derive(Clone, Debug, PartialEq)]
pub struct GridSpec {
    /// The law preset.
    pub preset: String,
    /// Trials per configuration and beta.
    pub trials: usize,
    /// The first seed (trial i uses seed + i).
    pub seed: u64,
    /// How the human bears when prompted.
    pub human: HumanModel,
    /// `[nav]` keys set over the preset (bias and beta are the grid's own).
    pub nav: NavConfig,
}

impl GridSpec {
    /// The paper's grid: `trials` seeds from `seed`, the prompted human, the preset as it is.
    pub fn new(preset: &str, trials: usize, seed: u64) -> GridSpec {
        GridSpec {
            preset: preset.to_string(),
            trials,
            seed,
            human: HumanModel::default(),
            nav: NavConfig::default(),
        }
    }

    /// The scenario of one trial.
    pub fn scenario(
        &self,
        robot_bias: Lean,
        human: Lean,
        beta_deg: f64,
        seed: u64,
    ) -> Result<Scenario, TrialError> {
        let mut s =
            grid_scenario_with(&self.preset, robot_bias, human, beta_deg, seed, &self.human);
        s.nav = overlay_nav(&self.nav, &s.nav)?;
        Ok(s)
    }

    /// Every trial's (robot bias, human, beta, seed), in result order.
    pub fn cases(&self) -> Vec<(Lean, Lean, f64, u64)> {
        let mut out = Vec::with_capacity(18 * self.trials);
        for rb in Lean::ALL {
            for h in Lean::ALL {
                for beta in BETAS_DEG {
                    for i in 0..self.trials {
                        out.push((rb, h, beta, self.seed.wrapping_add(i as u64)));
                    }
                }
            }
        }
        out
    }
}

/// What one trial of the grid gives.
type TrialOutcome = Result<(GridEntry, GridPaths), TrialError>;

fn paths_of(result: &TrialResult) -> GridPaths {
    const EVERY: usize = 5;
    let keep = |i: usize| i.is_multiple_of(EVERY) || i + 1 == result.rows.len();
    GridPaths {
        robot: result
            .rows
            .iter()
            .enumerate()
            .filter(|(i, _)| keep(*i))
            .map(|(_, r)| (r.x, r.y))
            .collect(),
        human: (0..result.rows.len())
            .filter(|i| keep(*i))
            .filter_map(|i| result.human_position(i, 0).map(|p| (p.x, p.y)))
            .collect(),
    }
}

/// Runs the grid over `threads` worker threads; `on_done` is called after each trial (for a progress bar).
/// The result does not depend on the number of threads.
pub fn run_grid(
    spec: &GridSpec,
    threads: usize,
    on_done: &(dyn Fn() + Sync),
) -> Result<GridRun, TrialError> {
    spec.scenario(Lean::U, Lean::U, BETAS_DEG[0], spec.seed)?
        .nav_params()?;
    let cases = spec.cases();
    let next = AtomicUsize::new(0);
    let results: Mutex<Vec<Option<TrialOutcome>>> =
        Mutex::new((0..cases.len()).map(|_| None).collect());
    std::thread::scope(|scope| {
        for _ in 0..threads.max(1) {
            scope.spawn(|| loop {
                let i = next.fetch_add(1, Ordering::Relaxed);
                let Some(&(rb, h, beta, seed)) = cases.get(i) else {
                    break;
                };
                let out = spec
                    .scenario(rb, h, beta, seed)
                    .and_then(|s| run_trial(&s))
                    .map(|r| {
                        let entry = GridEntry {
                            robot_bias: rb,
                            human: h,
                            beta_deg: beta,
                            seed,
                            scenario: r.scenario.clone(),
                            params: r.params,
                            metrics: r.metrics.clone(),
                            human_model: spec.human,
                        };
                        (entry, paths_of(&r))
                    });
                if let Ok(mut slots) = results.lock() {
                    slots[i] = Some(out);
                }
                on_done();
            });
        }
    });
    let slots = results
        .into_inner()
        .unwrap_or_else(|poisoned| poisoned.into_inner());
    let mut run = GridRun {
        entries: Vec::with_capacity(cases.len()),
        paths: Vec::with_capacity(cases.len()),
    };
    for slot in slots.into_iter().flatten() {
        let (entry, paths) = slot?;
        run.entries.push(entry);
        run.paths.push(paths);
    }
    Ok(run)
}

/// The statistics of one configuration and beta.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ConfigStats {
    /// The robot's bias.
    pub robot_bias: Lean,
    /// The human's action.
    pub human: Lean,
    /// beta, degrees.
    pub beta_deg: f64,
    /// How many trials.
    pub trials: usize,
    /// Mean path length, m.
    pub mean_path_length_m: f64,
    /// Mean of the per-trial minimum distance, m.
    pub mean_min_distance_m: f64,
    /// Mean of the per-trial maximum curvature, 1/m.
    pub mean_max_curvature: f64,
    /// Mean time to goal over the trials that arrived, s.
    pub mean_time_to_goal_s: Option<f64>,
    /// Trials passed on the left.
    pub left: usize,
    /// Trials passed on the right.
    pub right: usize,
    /// Trials with no pass.
    pub none: usize,
    /// Trials in deadlock.
    pub deadlocks: usize,
    /// Trials with a collision.
    pub collisions: usize,
}

fn mean(values: impl Iterator<Item = f64>) -> Option<f64> {
    let (mut sum, mut n) = (0.0, 0usize);
    for v in values {
        sum += v;
        n += 1;
    }
    (n > 0).then(|| sum / n as f64)
}

/// Per-configuration statistics, ordered by robot bias, human, beta (45 then 30).
pub fn grid_stats(entries: &[GridEntry]) -> Vec<ConfigStats> {
    let mut out = Vec::new();
    for rb in Lean::ALL {
        for h in Lean::ALL {
            for beta in BETAS_DEG {
                let sel: Vec<&Metrics> = entries
                    .iter()
                    .filter(|e| e.robot_bias == rb && e.human == h && e.beta_deg == beta)
                    .map(|e| &e.metrics)
                    .collect();
                if sel.is_empty() {
                    continue;
                }
                let count = |side: Side| sel.iter().filter(|m| m.side == side).count();
                out.push(ConfigStats {
                    robot_bias: rb,
                    human: h,
                    beta_deg: beta,
                    trials: sel.len(),
                    mean_path_length_m: mean(sel.iter().map(|m| m.path_length_m)).unwrap_or(0.0),
                    mean_min_distance_m: mean(sel.iter().filter_map(|m| m.min_distance_m))
                        .unwrap_or(f64::NAN),
                    mean_max_curvature: mean(sel.iter().map(|m| m.max_curvature)).unwrap_or(0.0),
                    mean_time_to_goal_s: mean(sel.iter().filter_map(|m| m.time_to_goal_s)),
                    left: count(Side::Left),
                    right: count(Side::Right),
                    none: count(Side::None),
                    deadlocks: sel.iter().filter(|m| m.deadlock).count(),
                    collisions: sel.iter().filter(|m| m.collided).count(),
                });
            }
        }
    }
    out
}

/// The percent increase of the mean path length for beta = 45 degrees over beta = 30 degrees, per configuration
/// (robot bias, human), in the order of [`grid_stats`].
pub fn path_length_increase(stats: &[ConfigStats]) -> Vec<(Lean, Lean, f64)> {
    let mut out = Vec::new();
    for rb in Lean::ALL {
        for h in Lean::ALL {
            let find = |beta: f64| {
                stats
                    .iter()
                    .find(|s| s.robot_bias == rb && s.human == h && s.beta_deg == beta)
                    .map(|s| s.mean_path_length_m)
            };
            if let (Some(a), Some(b)) = (find(BETAS_DEG[0]), find(BETAS_DEG[1])) {
                out.push((rb, h, 100.0 * (a - b) / b));
            }
        }
    }
    out
}

/// The statistics as a Markdown table.
pub fn format_table(stats: &[ConfigStats]) -> String {
    let mut s = String::from(
        "| config | beta | trials | path m | min dist m | max curv 1/m | time s | left | right | none | deadlock | collision |\n\
         |---|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for c in stats {
        s.push_str(&format!(
            "| {}{} | {:.0}° | {} | {:.3} | {:.3} | {:.3} | {} | {} | {} | {} | {} | {} |\n",
            c.robot_bias.as_str(),
            c.human.as_str(),
            c.beta_deg,
            c.trials,
            c.mean_path_length_m,
            c.mean_min_distance_m,
            c.mean_max_curvature,
            c.mean_time_to_goal_s
                .map_or("-".to_string(), |t| format!("{t:.2}")),
            c.left,
            c.right,
            c.none,
            c.deadlocks,
            c.collisions
        ));
    }
    s
}
