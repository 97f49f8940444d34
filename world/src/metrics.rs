//! Trial metrics, accumulated tick by tick (so a live lab can use them too): passing side, minimum robot-human
//! distance, path length, maximum curvature, time to goal, collision and deadlock.
//!
//! Definitions:
//! - **side**: at the closest approach to the nearest human, the human's lateral offset from the robot relative
//!   to the robot's start-to-goal course. A human on the robot's right means the robot passed on its left
//!   (`"left"`, the side of z > 0); `"none"` if no human came within `pass_radius_m`.
//! - **min_distance_m**: the least true robot-human distance over the trial (null with no human present).
//! - **path_length_m**: the length of the robot's path, tick to tick.
//! - **max_curvature**: the most abs(omega) / v of the commands while v > 0.05 m/s, 1/m.
//! - **time_to_goal_s**: the first tick the law reports arrival (null if never).
//! - **collided**: min_distance_m < collision_radius_m.
//! - **deadlock**: a focal human came within 1 m while the opinion had not exceeded abs(z) > 0.1 since that
//!   human became focal.

use nalgebra::Vector2;
use serde::{Deserialize, Serialize};

/// Commands slower than this (m/s) give no curvature.
pub const CURVATURE_MIN_SPEED: f64 = 0.05;
/// The opinion strength that counts as a decision.
pub const DECISION_Z: f64 = 0.1;
/// A focal human this close (m) with no decision is a deadlock.
pub const DEADLOCK_DISTANCE_M: f64 = 1.0;

/// Which side the robot passed a human on.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Side {
    /// The robot went left (the human on its right), z > 0.
    Left,
    /// The robot went right (the human on its left), z < 0.
    Right,
    /// No human came within the pass radius.
    None,
}

impl Side {
    /// "left", "right" or "none".
    pub fn as_str(self) -> &'static str {
        match self {
            Side::Left => "left",
            Side::Right => "right",
            Side::None => "none",
        }
    }
}

/// The metrics of one trial (`summary.json` "metrics").
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Metrics {
    /// Passing side at the nearest human.
    pub side: Side,
    /// Least robot-human distance, m.
    pub min_distance_m: Option<f64>,
    /// Robot path length, m.
    pub path_length_m: f64,
    /// Most curvature of the robot's path, 1/m.
    pub max_curvature: f64,
    /// Time to goal, s.
    pub time_to_goal_s: Option<f64>,
    /// A human came closer than the collision radius.
    pub collided: bool,
    /// A focal human came within 1 m before the robot decided.
    pub deadlock: bool,
}

/// How the robot passed one human.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct HumanPass {
    /// The human's body id.
    pub id: u32,
    /// Passing side (none if it never came within the pass radius).
    pub side: Side,
    /// Least distance, m (null if never present).
    pub min_distance_m: Option<f64>,
    /// When the closest approach happened, s.
    pub closest_t_s: Option<f64>,
}

/// One tick as the metrics see it.
#[derive(Clone, Copy, Debug)]
pub struct TickSample<'a> {
    /// Time, s.
    pub t: f64,
    /// The robot's true position.
    pub position: Vector2<f64>,
    /// Commanded forward speed.
    pub v: f64,
    /// Commanded turn rate.
    pub omega: f64,
    /// Opinion after the tick.
    pub z: f64,
    /// The focal human's body id, if any.
    pub focal_id: Option<u32>,
    /// The law reports arrival.
    pub arrived: bool,
    /// Every human's body id and true position (None when not present).
    pub humans: &'a [(u32, Option<Vector2<f64>>)],
}

#[derive(Clone, Debug)]
struct Closest {
    id: u32,
    distance: f64,
    lateral: f64,
    t: f64,
}

/// Accumulates [`Metrics`] tick by tick.
#[derive(Clone, Debug)]
pub struct MetricsRecorder {
    course: Vector2<f64>,
    collision_radius_m: f64,
    pass_radius_m: f64,
    last_position: Option<Vector2<f64>>,
    path_length_m: f64,
    max_curvature: f64,
    time_to_goal_s: Option<f64>,
    closest: Vec<Closest>,
    episode_focal: Option<u32>,
    decided: bool,
    deadlock: bool,
}

impl MetricsRecorder {
    /// A recorder for a robot going from `start` to `goal`.
    pub fn new(
        start: Vector2<f64>,
        goal: Vector2<f64>,
        collision_radius_m: f64,
        pass_radius_m: f64,
    ) -> Self {
        let d = goal - start;
        let n = d.norm();
        MetricsRecorder {
            course: if n > 0.0 {
                d / n
            } else {
                Vector2::new(1.0, 0.0)
            },
            collision_radius_m,
            pass_radius_m,
            last_position: None,
            path_length_m: 0.0,
            max_curvature: 0.0,
            time_to_goal_s: None,
            closest: Vec::new(),
            episode_focal: None,
            decided: false,
            deadlock: false,
        }
    }

    /// Takes one tick.
    pub fn record(&mut self, s: &TickSample<'_>) {
        if let Some(last) = self.last_position {
            self.path_length_m += (s.position - last).norm();
        }
        self.last_position = Some(s.position);
        if s.v.abs() > CURVATURE_MIN_SPEED {
            self.max_curvature = self.max_curvature.max(s.omega.abs() / s.v.abs());
        }
        if s.arrived && self.time_to_goal_s.is_none() {
            self.time_to_goal_s = Some(s.t);
        }
        for &(id, pos) in s.humans {
            let Some(pos) = pos else { continue };
            let rel = pos - s.position;
            let distance = rel.norm();
            let lateral = self.course.x * rel.y - self.course.y * rel.x;
            match self.closest.iter_mut().find(|c| c.id == id) {
                Some(c) if distance < c.distance => {
                    *c = Closest {
                        id,
                        distance,
                        lateral,
                        t: s.t,
                    }
                }
                Some(_) => {}
                None => self.closest.push(Closest {
                    id,
                    distance,
                    lateral,
                    t: s.t,
                }),
            }
        }
        // Deadlock: a focal episode that reaches 1 m without a decision.
        if s.focal_id != self.episode_focal {
            self.episode_focal = s.focal_id;
            self.decided = false;
        }
        if s.z.abs() > DECISION_Z {
            self.decided = true;
        }
        if let Some(focal) = s.focal_id {
            let near = s
                .humans
                .iter()
                .find(|(id, _)| *id == focal)
                .and_then(|(_, p)| *p)
                .is_some_and(|p| (p - s.position).norm() < DEADLOCK_DISTANCE_M);
            if near && !self.decided {
                self.deadlock = true;
            }
        }
    }

    fn side_of(&self, c: &Closest) -> Side {
        if c.distance > self.pass_radius_m || c.lateral == 0.0 {
            Side::None
        } else if c.lateral < 0.0 {
            Side::Left
        } else {
            Side::Right
        }
    }

    /// How the robot passed each human seen, in order of first appearance.
    pub fn passes(&self) -> Vec<HumanPass> {
        self.closest
            .iter()
            .map(|c| HumanPass {
                id: c.id,
                side: self.side_of(c),
                min_distance_m: Some(c.distance),
                closest_t_s: Some(c.t),
            })
            .collect()
    }

    /// The metrics so far.
    pub fn metrics(&self) -> Metrics {
        let nearest = self
            .closest
            .iter()
            .min_by(|a, b| a.distance.total_cmp(&b.distance));
        let min_distance_m = nearest.map(|c| c.distance);
        Metrics {
            side: nearest.map_or(Side::None, |c| self.side_of(c)),
            min_distance_m,
            path_length_m: self.path_length_m,
            max_curvature: self.max_curvature,
            time_to_goal_s: self.time_to_goal_s,
            collided: min_distance_m.is_some_and(|d| d < self.collision_radius_m),
            deadlock: self.deadlock,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample<'a>(
        t: f64,
        x: f64,
        y: f64,
        z: f64,
        focal: Option<u32>,
        humans: &'a [(u32, Option<Vector2<f64>>)],
    ) -> TickSample<'a> {
        TickSample {
            t,
            position: Vector2::new(x, y),
            v: 0.7,
            omega: 0.0,
            z,
            focal_id: focal,
            arrived: false,
            humans,
        }
    }

    #[test]
    fn a_robot_swerving_left_of_a_human_passed_left() {
        let mut m = MetricsRecorder::new(Vector2::zeros(), Vector2::new(0.0, 6.1), 0.4, 3.0);
        let h = [(1, Some(Vector2::new(0.0, 3.0)))];
        m.record(&sample(0.0, 0.0, 0.0, 0.0, Some(1), &h));
        m.record(&sample(1.0, -1.0, 3.0, 1.0, Some(1), &h));
        let r = m.metrics();
        assert_eq!(r.side, Side::Left);
        assert_eq!(r.min_distance_m, Some(1.0));
        assert!((r.path_length_m - 10f64.sqrt()).abs() < 1e-12);
        assert!(!r.deadlock && !r.collided);
    }

    #[test]
    fn an_undecided_robot_reaching_the_focal_human_is_a_deadlock_and_a_far_human_is_no_pass() {
        let mut m = MetricsRecorder::new(Vector2::zeros(), Vector2::new(0.0, 6.1), 0.4, 3.0);
        let h = [
            (1, Some(Vector2::new(0.0, 3.0))),
            (2, Some(Vector2::new(9.0, 0.0))),
        ];
        m.record(&sample(0.0, 0.0, 2.7, 0.0, Some(1), &h));
        let r = m.metrics();
        assert!(r.deadlock && r.collided);
        assert_eq!(r.side, Side::None, "exactly ahead");
        let passes = m.passes();
        assert_eq!(passes[1].side, Side::None);
    }
}
