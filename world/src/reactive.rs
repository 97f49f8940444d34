//! Humans that react to the robot and to each other, stepped with the world every
//! [`STEP_NS`] (10 ms): each step sees every agent (robot, scripted and recorded people, the
//! other reactive humans) as it is at the step's time, and all reactive humans take their new
//! velocity at once. Between steps a human moves at its step's velocity. No randomness, no
//! clock: the same scenario gives the same bits.
//!
//! - **keep-side**: walks to its goal at its speed, committed to passing the robot on its own
//!   `side`; while the robot is ahead (within [`KEEP_SIDE_LOOKAHEAD_M`]) and nearer the human's
//!   course than `clearance_m` on that side, it heads for the point `clearance_m` beside the
//!   robot, at most [`KEEP_SIDE_MAX_DEG`] off the goal direction; it turns at most
//!   [`TURN_RATE_MAX`].
//! - **social-force** (Helbing and Molnar, Phys. Rev. E 51, 4282, 1995): dv/dt = (v0 e - v) / tau
//!   plus, from every other agent b, the repulsion -grad V(b) with V(b) = V0 exp(-b / sigma),
//!   b the semi-minor axis of the ellipse through the human with the other at one focus and the
//!   other's position one step `dt_sf` ahead at the other: 2b = sqrt((|r| + |r - v_b dt_sf|)^2 -
//!   (v_b dt_sf)^2); forces from behind (outside 2 phi = 200 degrees) weigh c = 0.5; the speed is
//!   capped at 1.3 v0. The paper's values: tau = 0.5 s, V0 = 2.1 m^2/s^2, sigma = 0.3 m,
//!   dt_sf = 2 s.
//! - **orca** ([`crate::orca`]): the velocity nearest the preferred one (to the goal at its
//!   speed) that avoids every other agent for a 2 s horizon; the robot and the scripted people do
//!   not reciprocate, so the human takes the whole avoidance of them and half against another
//!   ORCA human.
//!
//! Every reactive human stops within [`ARRIVE_M`] of its goal.

use crate::orca::{avoiding_velocity, Avoidance, Neighbour};
use crate::scenario::{Behaviour, HumanConfig, DEFAULT_CLEARANCE_M};
use nalgebra::Vector2;

/// The step of the reactive humans, ns.
pub const STEP_NS: u64 = 10_000_000;
/// A reactive human stands once this close to its goal, m.
pub const ARRIVE_M: f64 = 0.3;
/// The radius of a human (shoulders) for ORCA, m.
pub const HUMAN_RADIUS_M: f64 = 0.3;
/// The radius of the robot (a Jackal is 0.51 x 0.43 m) for ORCA, m.
pub const ROBOT_RADIUS_M: f64 = 0.3;
/// How far ahead a keep-side human minds the robot, m.
pub const KEEP_SIDE_LOOKAHEAD_M: f64 = 5.0;
/// The most a keep-side human turns off its goal direction, degrees.
pub const KEEP_SIDE_MAX_DEG: f64 = 60.0;
/// The fastest a keep-side human turns, rad/s.
pub const TURN_RATE_MAX: f64 = 2.0;

/// Helbing and Molnar's relaxation time tau, s.
pub const SF_TAU_S: f64 = 0.5;
/// Their repulsion strength V0, m^2/s^2.
pub const SF_V0: f64 = 2.1;
/// Their repulsion range sigma, m.
pub const SF_SIGMA_M: f64 = 0.3;
/// Their step time of the other's motion in the ellipse, s.
pub const SF_STEP_S: f64 = 2.0;
/// Their half angle of sight, degrees (2 phi = 200).
pub const SF_SIGHT_DEG: f64 = 100.0;
/// Their weight of forces from outside the sight.
pub const SF_BEHIND_WEIGHT: f64 = 0.5;
/// Their speed cap over the preferred speed.
pub const SF_MAX_SPEED_RATIO: f64 = 1.3;
/// ORCA's time horizon, s.
pub const ORCA_HORIZON_S: f64 = 2.0;
/// Agents farther than this are no ORCA neighbours, m.
pub const ORCA_NEIGHBOUR_M: f64 = 10.0;

/// How a reactive human chooses its velocity.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Model {
    /// Passes the robot on its own left (`sign` = 1) or right (-1) with `clearance` m.
    KeepSide {
        /// +1 left, -1 right.
        sign: f64,
        /// The clearance, m.
        clearance: f64,
    },
    /// Helbing and Molnar's social force.
    SocialForce,
    /// ORCA.
    Orca,
}

/// Another agent as a reactive human sees it at a step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Agent {
    /// Position, m.
    pub position: Vector2<f64>,
    /// Velocity, m/s.
    pub velocity: Vector2<f64>,
    /// The robot (else a human).
    pub robot: bool,
    /// Another ORCA human (it takes half of the avoidance).
    pub orca: bool,
}

/// A human that reacts: its state at its last step.
#[derive(Clone, Debug, PartialEq)]
pub struct ReactiveHuman {
    /// The model.
    pub model: Model,
    /// Where it goes.
    pub goal: Vector2<f64>,
    /// Its preferred speed, m/s.
    pub speed: f64,
    /// When it sets off, s.
    pub depart_s: f64,
    /// Position at `t_s`.
    pub position: Vector2<f64>,
    /// Velocity from `t_s`.
    pub velocity: Vector2<f64>,
    /// Heading (the direction of travel; kept while standing).
    pub heading: f64,
    /// The time of the last step, s.
    pub t_s: f64,
    /// It reached its goal and stands.
    pub arrived: bool,
}

impl ReactiveHuman {
    /// The reactive human of a `[[human]]` table (None for a scripted behaviour).
    pub fn from_config(cfg: &HumanConfig) -> Option<ReactiveHuman> {
        let model = match cfg.behaviour {
            Behaviour::KeepSide => Model::KeepSide {
                sign: cfg.side.map_or(1.0, |s| s.sign()),
                clearance: cfg.clearance_m.unwrap_or(DEFAULT_CLEARANCE_M),
            },
            Behaviour::SocialForce => Model::SocialForce,
            Behaviour::Orca => Model::Orca,
            _ => return None,
        };
        let start = Vector2::new(cfg.start[0], cfg.start[1]);
        let goal = Vector2::new(cfg.goal[0], cfg.goal[1]);
        let d = goal - start;
        Some(ReactiveHuman {
            model,
            goal,
            speed: cfg.speed,
            depart_s: cfg.start_s,
            position: start,
            velocity: Vector2::zeros(),
            heading: libm::atan2(d.y, d.x),
            t_s: 0.0,
            arrived: false,
        })
    }

    /// Where it is at time t (moving at its step's velocity since its last step).
    pub fn position_at(&self, t: f64) -> Vector2<f64> {
        self.position + self.velocity * (t - self.t_s).max(0.0)
    }

    /// Moves to time t at its velocity and takes its next velocity, seeing `others`.
    pub fn step(&mut self, t: f64, others: &[Agent]) {
        self.position = self.position_at(t);
        self.t_s = t;
        let to_goal = self.goal - self.position;
        let dist = to_goal.norm();
        if self.arrived || dist < ARRIVE_M {
            self.arrived = true;
            self.velocity = Vector2::zeros();
            return;
        }
        if t < self.depart_s {
            self.velocity = Vector2::zeros();
            return;
        }
        let e = to_goal / dist;
        let h = STEP_NS as f64 * 1e-9;
        self.velocity = match self.model {
            Model::KeepSide { sign, clearance } => self.keep_side(e, sign, clearance, others, h),
            Model::SocialForce => self.social_force(e, others, h),
            Model::Orca => {
                let neighbours: Vec<Neighbour> = others
                    .iter()
                    .filter(|a| (a.position - self.position).norm() < ORCA_NEIGHBOUR_M)
                    .map(|a| Neighbour {
                        position: a.position,
                        velocity: a.velocity,
                        radius: if a.robot {
                            ROBOT_RADIUS_M
                        } else {
                            HUMAN_RADIUS_M
                        },
                        responsibility: if a.orca { 0.5 } else { 1.0 },
                    })
                    .collect();
                let preferred = e * self.speed.min(dist / ORCA_HORIZON_S.min(1.0));
                let me = Neighbour {
                    position: self.position,
                    velocity: self.velocity,
                    radius: HUMAN_RADIUS_M,
                    responsibility: 0.5,
                };
                let how = Avoidance {
                    max_speed: self.speed,
                    time_horizon: ORCA_HORIZON_S,
                    time_step: h,
                };
                avoiding_velocity(&me, &neighbours, preferred, &how)
            }
        };
        if self.velocity.norm() > 0.05 {
            self.heading = libm::atan2(self.velocity.y, self.velocity.x);
        }
    }

    fn keep_side(
        &self,
        e: Vector2<f64>,
        sign: f64,
        clearance: f64,
        others: &[Agent],
        h: f64,
    ) -> Vector2<f64> {
        let left = Vector2::new(-e.y, e.x);
        let mut want = e;
        if let Some(robot) = others.iter().find(|a| a.robot) {
            let r = robot.position - self.position;
            let ahead = r.dot(&e);
            // The robot's offset to the human's own left; passing on side `sign` needs
            // -sign * offset >= clearance.
            let offset = r.dot(&left);
            if ahead > 0.0 && ahead < KEEP_SIDE_LOOKAHEAD_M && -sign * offset < clearance {
                let beside = robot.position + left * (sign * clearance) - self.position;
                let limit = KEEP_SIDE_MAX_DEG.to_radians();
                let off = libm::atan2(beside.dot(&left), beside.dot(&e)).clamp(-limit, limit);
                want = e * libm::cos(off) + left * libm::sin(off);
            }
        }
        // Turn towards `want` at most TURN_RATE_MAX.
        let target = libm::atan2(want.y, want.x);
        let turn =
            onav_nav::law::wrap(target - self.heading).clamp(-TURN_RATE_MAX * h, TURN_RATE_MAX * h);
        let heading = self.heading + turn;
        Vector2::new(libm::cos(heading), libm::sin(heading)) * self.speed
    }

    fn social_force(&self, e: Vector2<f64>, others: &[Agent], h: f64) -> Vector2<f64> {
        let mut accel = (e * self.speed - self.velocity) / SF_TAU_S;
        let cos_sight = libm::cos(SF_SIGHT_DEG.to_radians());
        for other in others {
            let r = self.position - other.position;
            let step = other.velocity * SF_STEP_S;
            let rn = r.norm();
            let rs = r - step;
            let rsn = rs.norm();
            if rn < 1e-9 || rsn < 1e-9 {
                continue;
            }
            let sum = rn + rsn;
            let b = 0.5 * (sum * sum - step.norm_squared()).max(0.0).sqrt();
            if b < 1e-9 {
                continue;
            }
            // -grad V(b) = (V0 / sigma) exp(-b / sigma) grad b, grad b = sum (r^ + rs^) / (4 b).
            let grad_b = (r / rn + rs / rsn) * (sum / (4.0 * b));
            let force = grad_b * (SF_V0 / SF_SIGMA_M * libm::exp(-b / SF_SIGMA_M));
            let f = force.norm();
            // In sight when the source (against the force) lies within phi of the walking direction.
            let weight = if e.dot(&-force) >= f * cos_sight {
                1.0
            } else {
                SF_BEHIND_WEIGHT
            };
            accel += force * weight;
        }
        let v = self.velocity + accel * h;
        let cap = SF_MAX_SPEED_RATIO * self.speed;
        let n = v.norm();
        if n > cap {
            v * (cap / n)
        } else {
            v
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn walker(model: Model) -> ReactiveHuman {
        ReactiveHuman {
            model,
            goal: Vector2::new(0.0, -1.0),
            speed: 1.09,
            depart_s: 0.0,
            position: Vector2::new(0.0, 6.1),
            velocity: Vector2::zeros(),
            heading: -core::f64::consts::FRAC_PI_2,
            t_s: 0.0,
            arrived: false,
        }
    }

    /// Walks `human` towards a robot standing 5 cm off its course for `secs`; the least distance.
    /// (Exactly on the course, the social force pushes straight back: nothing tells left from right.)
    fn closest_to_a_standing_robot(mut human: ReactiveHuman, secs: f64) -> (f64, ReactiveHuman) {
        let robot = Agent {
            position: Vector2::new(0.05, 0.0),
            velocity: Vector2::zeros(),
            robot: true,
            orca: false,
        };
        let mut least = f64::INFINITY;
        let steps = (secs / 0.01) as usize;
        for k in 0..steps {
            human.step(k as f64 * 0.01, &[robot]);
            least = least.min((human.position - robot.position).norm());
        }
        (least, human)
    }

    #[test]
    fn every_model_walks_round_a_robot_in_its_way_and_reaches_its_goal() {
        for model in [
            Model::KeepSide {
                sign: 1.0,
                clearance: 1.0,
            },
            Model::SocialForce,
            Model::Orca,
        ] {
            let (least, human) = closest_to_a_standing_robot(walker(model), 15.0);
            // The 1995 social force lets a walker come close to one who stands in its way (the
            // repulsion has a 0.3 m range and balances the drive at about a quarter metre).
            let floor = if model == Model::SocialForce {
                0.2
            } else {
                0.5
            };
            assert!(least > floor, "{model:?}: {least}");
            assert!(human.arrived, "{model:?}: at {:?}", human.position);
        }
    }

    #[test]
    fn keep_side_passes_on_its_own_side() {
        // Walking down (-y), its own left is +x.
        let mut human = walker(Model::KeepSide {
            sign: 1.0,
            clearance: 1.0,
        });
        let robot = Agent {
            position: Vector2::new(0.0, 0.0),
            velocity: Vector2::zeros(),
            robot: true,
            orca: false,
        };
        for k in 0..600 {
            human.step(k as f64 * 0.01, &[robot]);
            if human.position.y.abs() < 0.05 {
                assert!(human.position.x > 0.7, "{:?}", human.position);
                return;
            }
        }
        panic!("never came abreast");
    }
}
