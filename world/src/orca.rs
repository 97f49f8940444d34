//! ORCA, optimal reciprocal collision avoidance (van den Berg, Guy, Lin and Manocha, "Reciprocal
//! n-body collision avoidance", ISRR 2011), in f64 and deterministic: the half-plane of velocities
//! that avoid each neighbour for a time horizon, and the 2-D linear program (with its fallback
//! when the half-planes leave no room) that picks the velocity nearest the preferred one.
//!
//! The construction and the linear programs follow the authors' RVO2 library. The `dodgy_2d`
//! crate implements the same, but in f32 and with `rand::random()` (the thread's unseeded
//! generator) on the path where two agents overlap with a relative velocity at the centre of the
//! cut-off circle, so a trial with it could not be promised to repeat bit for bit; here that
//! case takes a fixed direction.

use nalgebra::Vector2;

const EPS: f64 = 1e-9;

/// A half-plane of permitted velocities: those on the left of `direction` through `point`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Line {
    /// A point on the boundary.
    pub point: Vector2<f64>,
    /// The boundary's direction (unit).
    pub direction: Vector2<f64>,
}

/// One neighbour as an agent sees it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Neighbour {
    /// Position, m.
    pub position: Vector2<f64>,
    /// Velocity, m/s.
    pub velocity: Vector2<f64>,
    /// Radius, m.
    pub radius: f64,
    /// The share of the avoidance this agent takes (0.5: both avoid; 1: the other does not).
    pub responsibility: f64,
}

fn det(a: Vector2<f64>, b: Vector2<f64>) -> f64 {
    a.x * b.y - a.y * b.x
}

fn normalize_or(v: Vector2<f64>, fallback: Vector2<f64>) -> Vector2<f64> {
    let n = v.norm();
    if n > EPS {
        v / n
    } else {
        fallback
    }
}

/// The ORCA half-plane of an agent at `position` with `velocity` and `radius` against `other`,
/// for `time_horizon` (s); `time_step` (s) resolves an existing overlap.
pub fn orca_line(
    position: Vector2<f64>,
    velocity: Vector2<f64>,
    radius: f64,
    other: &Neighbour,
    time_horizon: f64,
    time_step: f64,
) -> Line {
    let rel_pos = other.position - position;
    let rel_vel = velocity - other.velocity;
    let dist_sq = rel_pos.norm_squared();
    let r = radius + other.radius;
    let r_sq = r * r;
    let (direction, u);
    if dist_sq > r_sq {
        let inv_th = 1.0 / time_horizon;
        // From the cut-off circle's centre to the relative velocity.
        let w = rel_vel - rel_pos * inv_th;
        let w_len_sq = w.norm_squared();
        let dot1 = w.dot(&rel_pos);
        if dot1 < 0.0 && dot1 * dot1 > r_sq * w_len_sq {
            // Project on the cut-off circle.
            let w_len = w_len_sq.sqrt();
            let unit_w = normalize_or(w, Vector2::new(1.0, 0.0));
            direction = Vector2::new(unit_w.y, -unit_w.x);
            u = unit_w * (r * inv_th - w_len);
        } else {
            // Project on a leg of the cone.
            let leg = (dist_sq - r_sq).sqrt();
            direction = if det(rel_pos, w) > 0.0 {
                Vector2::new(
                    rel_pos.x * leg - rel_pos.y * r,
                    rel_pos.x * r + rel_pos.y * leg,
                ) / dist_sq
            } else {
                -Vector2::new(
                    rel_pos.x * leg + rel_pos.y * r,
                    -rel_pos.x * r + rel_pos.y * leg,
                ) / dist_sq
            };
            u = direction * rel_vel.dot(&direction) - rel_vel;
        }
    } else {
        // Overlapping: get apart within one time step.
        let inv_ts = 1.0 / time_step;
        let w = rel_vel - rel_pos * inv_ts;
        let w_len = w.norm();
        // A fixed choice where RVO2 and dodgy_2d leave the direction to chance.
        let unit_w = normalize_or(w, normalize_or(-rel_pos, Vector2::new(1.0, 0.0)));
        direction = Vector2::new(unit_w.y, -unit_w.x);
        u = unit_w * (r * inv_ts - w_len);
    }
    Line {
        point: velocity + u * other.responsibility,
        direction,
    }
}

/// The linear program on one line, within `lines[..line_no]` and the speed circle.
fn linear_program1(
    lines: &[Line],
    line_no: usize,
    radius: f64,
    opt_velocity: Vector2<f64>,
    direction_opt: bool,
    result: &mut Vector2<f64>,
) -> bool {
    let line = lines[line_no];
    let dot = line.point.dot(&line.direction);
    let discriminant = dot * dot + radius * radius - line.point.norm_squared();
    if discriminant < 0.0 {
        return false;
    }
    let sqrt_d = discriminant.sqrt();
    let mut t_left = -dot - sqrt_d;
    let mut t_right = -dot + sqrt_d;
    for other in &lines[..line_no] {
        let denominator = det(line.direction, other.direction);
        let numerator = det(other.direction, line.point - other.point);
        if denominator.abs() <= EPS {
            if numerator < 0.0 {
                return false;
            }
            continue;
        }
        let t = numerator / denominator;
        if denominator >= 0.0 {
            t_right = t_right.min(t);
        } else {
            t_left = t_left.max(t);
        }
        if t_left > t_right {
            return false;
        }
    }
    let t = if direction_opt {
        if opt_velocity.dot(&line.direction) > 0.0 {
            t_right
        } else {
            t_left
        }
    } else {
        line.direction
            .dot(&(opt_velocity - line.point))
            .clamp(t_left, t_right)
    };
    *result = line.point + line.direction * t;
    true
}

/// The linear program on all lines; returns the first line it failed on (`lines.len()`: none).
fn linear_program2(
    lines: &[Line],
    radius: f64,
    opt_velocity: Vector2<f64>,
    direction_opt: bool,
    result: &mut Vector2<f64>,
) -> usize {
    *result = if direction_opt {
        opt_velocity * radius
    } else if opt_velocity.norm_squared() > radius * radius {
        normalize_or(opt_velocity, Vector2::zeros()) * radius
    } else {
        opt_velocity
    };
    for i in 0..lines.len() {
        if det(lines[i].direction, lines[i].point - *result) > 0.0 {
            let previous = *result;
            if !linear_program1(lines, i, radius, opt_velocity, direction_opt, result) {
                *result = previous;
                return i;
            }
        }
    }
    lines.len()
}

/// The fallback when the half-planes leave no room: the velocity that violates them least.
fn linear_program3(lines: &[Line], begin: usize, radius: f64, result: &mut Vector2<f64>) {
    let mut distance = 0.0;
    let mut projected: Vec<Line> = Vec::with_capacity(lines.len());
    for i in begin..lines.len() {
        if det(lines[i].direction, lines[i].point - *result) <= distance {
            continue;
        }
        projected.clear();
        for j in 0..i {
            let determinant = det(lines[i].direction, lines[j].direction);
            let point = if determinant.abs() <= EPS {
                if lines[i].direction.dot(&lines[j].direction) > 0.0 {
                    continue;
                }
                (lines[i].point + lines[j].point) * 0.5
            } else {
                lines[i].point
                    + lines[i].direction
                        * (det(lines[j].direction, lines[i].point - lines[j].point) / determinant)
            };
            projected.push(Line {
                point,
                direction: normalize_or(lines[j].direction - lines[i].direction, Vector2::zeros()),
            });
        }
        let previous = *result;
        let toward = Vector2::new(-lines[i].direction.y, lines[i].direction.x);
        if linear_program2(&projected, radius, toward, true, result) < projected.len() {
            *result = previous;
        }
        distance = det(lines[i].direction, lines[i].point - *result);
    }
}

/// How an agent avoids: its speed limit, the time horizon and the step that resolves an overlap.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Avoidance {
    /// The most speed, m/s.
    pub max_speed: f64,
    /// How far ahead collisions count, s.
    pub time_horizon: f64,
    /// The step an overlap is resolved within, s.
    pub time_step: f64,
}

/// The ORCA velocity of agent `me` (its `responsibility` unused): nearest `preferred` within the
/// speed limit that avoids every neighbour for the time horizon.
pub fn avoiding_velocity(
    me: &Neighbour,
    neighbours: &[Neighbour],
    preferred: Vector2<f64>,
    how: &Avoidance,
) -> Vector2<f64> {
    let lines: Vec<Line> = neighbours
        .iter()
        .map(|n| {
            orca_line(
                me.position,
                me.velocity,
                me.radius,
                n,
                how.time_horizon,
                how.time_step,
            )
        })
        .collect();
    let max_speed = how.max_speed;
    let mut result = Vector2::zeros();
    let failed = linear_program2(&lines, max_speed, preferred, false, &mut result);
    if failed < lines.len() {
        linear_program3(&lines, failed, max_speed, &mut result);
    }
    result
}

#[cfg(test)]
mod tests {
    use super::*;

    fn v(x: f64, y: f64) -> Vector2<f64> {
        Vector2::new(x, y)
    }

    fn me(position: Vector2<f64>, velocity: Vector2<f64>) -> Neighbour {
        Neighbour {
            position,
            velocity,
            radius: 0.3,
            responsibility: 0.5,
        }
    }

    fn how(max_speed: f64) -> Avoidance {
        Avoidance {
            max_speed,
            time_horizon: 2.0,
            time_step: 0.01,
        }
    }

    #[test]
    fn with_no_one_near_the_preferred_velocity_is_kept() {
        let got = avoiding_velocity(&me(v(0.0, 0.0), v(1.0, 0.0)), &[], v(1.0, 0.0), &how(1.3));
        assert_eq!(got, v(1.0, 0.0));
    }

    #[test]
    fn a_head_on_walker_that_will_not_yield_is_avoided_sideways() {
        // The other walks straight at us and takes no share (responsibility 1 for us).
        let other = Neighbour {
            position: v(4.0, 0.01),
            velocity: v(-1.0, 0.0),
            radius: 0.3,
            responsibility: 1.0,
        };
        let got = avoiding_velocity(
            &me(v(0.0, 0.0), v(1.0, 0.0)),
            &[other],
            v(1.0, 0.0),
            &how(1.3),
        );
        assert!(got.y.abs() > 0.1, "{got:?}");
        assert!(got.norm() <= 1.3 + 1e-9);
        // Keeping it for the horizon clears the other by the sum of radii.
        let line = orca_line(v(0.0, 0.0), v(1.0, 0.0), 0.3, &other, 2.0, 0.01);
        assert!(
            det(line.direction, line.point - got) <= 1e-9,
            "inside the half-plane"
        );
    }

    #[test]
    fn overlapping_agents_part_without_chance() {
        let other = Neighbour {
            position: v(0.1, 0.0),
            velocity: v(0.0, 0.0),
            radius: 0.3,
            responsibility: 0.5,
        };
        let a = avoiding_velocity(
            &me(v(0.0, 0.0), v(0.0, 0.0)),
            &[other],
            v(0.0, 0.0),
            &how(1.0),
        );
        let b = avoiding_velocity(
            &me(v(0.0, 0.0), v(0.0, 0.0)),
            &[other],
            v(0.0, 0.0),
            &how(1.0),
        );
        assert_eq!(a, b);
        assert!(a.x < 0.0, "moves away: {a:?}");
    }
}
