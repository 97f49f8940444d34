//! Where the robot follows the human's cue: one configuration of the deadlock grid (e.g. LR, the
//! robot biased left and the human bearing to their own right) over a range of the human's bearing
//! angle and its onset, at each beta, N seeds a cell. Each trial is classed as **adapt** (passed
//! opposite its bias, as the human asks, without collision), **keep** (passed on its bias's side
//! without collision), **collide** (came within the collision radius) or **other** (no pass, or
//! deadlock); for an unbiased robot, "its bias" is the side the human leaves it less room on.
//! The table is written as CSV and Markdown, the heat map by [`crate::plot::sweep_plot`].

use crate::grid::{GridSpec, HumanModel, Lean, BETAS_DEG};
use crate::trial::{run_trial, TrialError};
use onav_world::metrics::{Metrics, Side};
use serde::Serialize;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

/// What a trial of the sweep did.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Outcome {
    /// Passed opposite its bias, as the human asked, without collision.
    Adapt,
    /// Passed on the side of its bias without collision.
    Keep,
    /// Came within the collision radius.
    Collide,
    /// No pass or deadlock.
    Other,
}

impl Outcome {
    /// The outcome of a trial with the robot biased `robot_bias` and the human bearing `human`.
    pub fn of(metrics: &Metrics, robot_bias: Lean, human: Lean) -> Outcome {
        // The side the human asks for: bearing to their own left leaves the robot room on its left.
        let asked = match human {
            Lean::L => Side::Left,
            Lean::R => Side::Right,
            Lean::U => match robot_bias {
                Lean::L => Side::Right,
                _ => Side::Left,
            },
        };
        let bias = match robot_bias {
            Lean::L => Side::Left,
            Lean::R => Side::Right,
            Lean::U => match asked {
                Side::Left => Side::Right,
                _ => Side::Left,
            },
        };
        if metrics.collided {
            Outcome::Collide
        } else if metrics.deadlock || metrics.side == Side::None {
            Outcome::Other
        } else if metrics.side == asked && asked != bias {
            Outcome::Adapt
        } else if metrics.side == bias {
            Outcome::Keep
        } else {
            Outcome::Other
        }
    }
}

/// A range `from:to:step` (inclusive).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Range {
    /// First value.
    pub from: f64,
    /// Last value (included when a whole number of steps away).
    pub to: f64,
    /// Step (> 0).
    pub step: f64,
}

impl Range {
    /// Parses `from:to:step` (or a single value).
    pub fn parse(text: &str) -> Option<Range> {
        let parts: Vec<f64> = text
            .split(':')
            .map(|p| p.trim().parse::<f64>().ok())
            .collect::<Option<Vec<f64>>>()?;
        let r = match parts[..] {
            [v] => Range {
                from: v,
                to: v,
                step: 1.0,
            },
            [from, to, step] => Range { from, to, step },
            _ => return None,
        };
        (r.from.is_finite() && r.to >= r.from && r.step > 0.0 && r.step.is_finite()).then_some(r)
    }

    /// The values, from + k step up to to (with a little slack for rounding).
    pub fn values(&self) -> Vec<f64> {
        let n = ((self.to - self.from) / self.step + 1e-9).floor() as usize;
        (0..=n)
            .map(|k| {
                let v = self.from + k as f64 * self.step;
                (v * 1e9).round() / 1e9
            })
            .collect()
    }
}

/// What to sweep.
#[derive(Clone, Debug, PartialEq)]
pub struct SweepSpec {
    /// The grid it is a slice of (preset, trials per cell, first seed, `[nav]` overrides).
    pub grid: GridSpec,
    /// The robot's bias.
    pub robot_bias: Lean,
    /// The human's prompt (L or R).
    pub human: Lean,
    /// The bearing angles, degrees.
    pub bear_deg: Range,
    /// The onsets, s.
    pub onset_s: Range,
    /// The betas, degrees.
    pub betas_deg: Vec<f64>,
}

/// One cell of the sweep.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SweepCell {
    /// beta, degrees.
    pub beta_deg: f64,
    /// The human's bearing angle, degrees.
    pub bear_deg: f64,
    /// Its onset, s.
    pub onset_s: f64,
    /// Trials run.
    pub trials: usize,
    /// Trials that adapted.
    pub adapt: usize,
    /// Trials that kept the bias.
    pub keep: usize,
    /// Trials that collided.
    pub collide: usize,
    /// Trials with no pass or in deadlock.
    pub other: usize,
    /// Mean minimum distance, m.
    pub mean_min_distance_m: f64,
}

impl SweepCell {
    /// The outcome of most trials (ties: collide, then keep, then adapt).
    pub fn majority(&self) -> Outcome {
        let mut best = (self.collide, Outcome::Collide);
        for (n, o) in [
            (self.keep, Outcome::Keep),
            (self.adapt, Outcome::Adapt),
            (self.other, Outcome::Other),
        ] {
            if n > best.0 {
                best = (n, o);
            }
        }
        best.1
    }
}

/// The cells of a sweep, by beta, then onset, then angle.
#[derive(Clone, Debug, PartialEq)]
pub struct SweepRun {
    /// The configuration's label, e.g. "LR".
    pub config: String,
    /// The cells.
    pub cells: Vec<SweepCell>,
}

impl SweepSpec {
    /// The betas the sweep runs (the grid's two when none given).
    fn betas(&self) -> Vec<f64> {
        if self.betas_deg.is_empty() {
            BETAS_DEG.to_vec()
        } else {
            self.betas_deg.clone()
        }
    }
}

/// Runs the sweep over `threads` threads; the result does not depend on their number.
pub fn run_sweep(spec: &SweepSpec, threads: usize) -> Result<SweepRun, TrialError> {
    let mut cases = Vec::new();
    for beta in spec.betas() {
        for onset in spec.onset_s.values() {
            for bear in spec.bear_deg.values() {
                for i in 0..spec.grid.trials {
                    cases.push((beta, onset, bear, spec.grid.seed.wrapping_add(i as u64)));
                }
            }
        }
    }
    let next = AtomicUsize::new(0);
    let slots: Mutex<Vec<Option<Result<Metrics, TrialError>>>> =
        Mutex::new((0..cases.len()).map(|_| None).collect());
    std::thread::scope(|scope| {
        for _ in 0..threads.max(1) {
            scope.spawn(|| loop {
                let i = next.fetch_add(1, Ordering::Relaxed);
                let Some(&(beta, onset, bear, seed)) = cases.get(i) else {
                    break;
                };
                let grid = GridSpec {
                    human: HumanModel {
                        bear_deg: bear,
                        onset_s: onset,
                        ..spec.grid.human
                    },
                    ..spec.grid.clone()
                };
                let out = grid
                    .scenario(spec.robot_bias, spec.human, beta, seed)
                    .and_then(|s| run_trial(&s))
                    .map(|r| r.metrics);
                if let Ok(mut s) = slots.lock() {
                    s[i] = Some(out);
                }
            });
        }
    });
    let results = slots
        .into_inner()
        .unwrap_or_else(|poisoned| poisoned.into_inner());
    let mut metrics = Vec::with_capacity(results.len());
    for r in results.into_iter().flatten() {
        metrics.push(r?);
    }
    let mut cells = Vec::new();
    for (chunk, case) in metrics
        .chunks(spec.grid.trials.max(1))
        .zip(cases.chunks(spec.grid.trials.max(1)))
    {
        let (beta, onset, bear, _) = case[0];
        let mut cell = SweepCell {
            beta_deg: beta,
            bear_deg: bear,
            onset_s: onset,
            trials: chunk.len(),
            adapt: 0,
            keep: 0,
            collide: 0,
            other: 0,
            mean_min_distance_m: 0.0,
        };
        for m in chunk {
            match Outcome::of(m, spec.robot_bias, spec.human) {
                Outcome::Adapt => cell.adapt += 1,
                Outcome::Keep => cell.keep += 1,
                Outcome::Collide => cell.collide += 1,
                Outcome::Other => cell.other += 1,
            }
            cell.mean_min_distance_m += m.min_distance_m.unwrap_or(f64::NAN) / chunk.len() as f64;
        }
        cells.push(cell);
    }
    Ok(SweepRun {
        config: format!("{}{}", spec.robot_bias.as_str(), spec.human.as_str()),
        cells,
    })
}

impl SweepRun {
    /// The betas of the sweep, in order.
    pub fn betas(&self) -> Vec<f64> {
        let mut out: Vec<f64> = Vec::new();
        for c in &self.cells {
            if !out.contains(&c.beta_deg) {
                out.push(c.beta_deg);
            }
        }
        out
    }

    /// For each beta and onset, the smallest angle from which every larger angle of the sweep adapts
    /// in at least `share` of the trials (None: not within the sweep).
    pub fn boundary(&self, share: f64) -> Vec<(f64, f64, Option<f64>)> {
        let mut out = Vec::new();
        for beta in self.betas() {
            let mut onsets: Vec<f64> = Vec::new();
            for c in self.cells.iter().filter(|c| c.beta_deg == beta) {
                if !onsets.contains(&c.onset_s) {
                    onsets.push(c.onset_s);
                }
            }
            for onset in onsets {
                let row: Vec<&SweepCell> = self
                    .cells
                    .iter()
                    .filter(|c| c.beta_deg == beta && c.onset_s == onset)
                    .collect();
                let mut from = None;
                for c in row.iter().rev() {
                    if (c.adapt as f64) >= share * c.trials as f64 {
                        from = Some(c.bear_deg);
                    } else {
                        break;
                    }
                }
                out.push((beta, onset, from));
            }
        }
        out
    }

    /// The table as CSV.
    pub fn csv(&self) -> String {
        let mut s = String::from(
            "config,beta_deg,bear_deg,onset_s,trials,adapt,keep,collide,other,majority,mean_min_distance_m\n",
        );
        for c in &self.cells {
            s.push_str(&format!(
                "{},{},{},{},{},{},{},{},{},{},{:.4}\n",
                self.config,
                c.beta_deg,
                c.bear_deg,
                c.onset_s,
                c.trials,
                c.adapt,
                c.keep,
                c.collide,
                c.other,
                serde_json::to_value(c.majority())
                    .ok()
                    .and_then(|v| v.as_str().map(str::to_string))
                    .unwrap_or_default(),
                c.mean_min_distance_m
            ));
        }
        s
    }

    /// The table as Markdown: one table per beta, onsets down, angles across, each cell
    /// `adapted/trials` with a letter for the majority (A adapt, K keep, C collide, O other).
    pub fn markdown(&self) -> String {
        let mut s = String::new();
        for beta in self.betas() {
            let cells: Vec<&SweepCell> = self.cells.iter().filter(|c| c.beta_deg == beta).collect();
            let mut angles: Vec<f64> = Vec::new();
            let mut onsets: Vec<f64> = Vec::new();
            for c in &cells {
                if !angles.contains(&c.bear_deg) {
                    angles.push(c.bear_deg);
                }
                if !onsets.contains(&c.onset_s) {
                    onsets.push(c.onset_s);
                }
            }
            s.push_str(&format!(
                "{} at beta = {}°: adapted trials per cell (A adapt, K keep bias, C collide, O other: the majority)\n\n| onset s \\ bear ° |",
                self.config, beta
            ));
            for a in &angles {
                s.push_str(&format!(" {a} |"));
            }
            s.push_str("\n|---|");
            for _ in &angles {
                s.push_str("---|");
            }
            s.push('\n');
            for o in &onsets {
                s.push_str(&format!("| {o} |"));
                for a in &angles {
                    match cells.iter().find(|c| c.onset_s == *o && c.bear_deg == *a) {
                        Some(c) => {
                            let letter = match c.majority() {
                                Outcome::Adapt => "A",
                                Outcome::Keep => "K",
                                Outcome::Collide => "C",
                                Outcome::Other => "O",
                            };
                            s.push_str(&format!(" {letter} {}/{} |", c.adapt, c.trials));
                        }
                        None => s.push_str(" |"),
                    }
                }
                s.push('\n');
            }
            s.push('\n');
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranges_parse_inclusive_of_their_end() {
        let r = Range::parse("5:30:2.5").expect("range");
        let v = r.values();
        assert_eq!(v.len(), 11);
        assert_eq!((v[0], v[10]), (5.0, 30.0));
        assert_eq!(Range::parse("0:1:0.1").expect("range").values().len(), 11);
        assert_eq!(Range::parse("7").expect("one").values(), vec![7.0]);
        assert!(Range::parse("3:1:1").is_none());
        assert!(Range::parse("1:2").is_none());
    }
}
